"""Linearised E/H tractor steering model of paper 002, Fig. 7, as a 1 ms discrete plant.

Source: Qiu, Zhang, Reid & Wu, "Modeling and simulation of an electrohydraulic
steering system", ASAE paper 993076 (1999): eq (23) (third-order velocity model),
Fig. 7 (SIMULINK model), Figs 8-11 (step responses at +/-4 V and +/-5 V, with and
without the 0.1 s transport delay).  docs/model-reference.md, section "E/H tractor steering".

Signal chain (all blocks of Fig. 7)::

    u [V] -> dead zone (+/-deadband_V) -> saturation (+/-saturation_V)
          -> asymmetric gain (gain_left for u > 0, gain_right for u < 0)
          -> transport delay (delay_s) -> G(s) -> rate [deg/s] -> integrator -> angle [deg]

    G(s) = 94/(s + 12) * 2500/(s^2 + 2*0.7*50 s + 2500)     (deg/s)/V

Conventions (docs/model-reference.md (tractor conventions)): ``u > 0`` steers LEFT, the Ackermann
angle is positive to the left.  The dead zone behaves as Simulink's Dead Zone block
(output ``u - deadband`` above the band, so the steady rate is
``(u - deadband) * 94/12``).

Which direction carries 1.18
----------------------------
Fig. 8 (right turn, +5/+4 V in the paper's sign) has a 0..40 deg/s axis; Fig. 9
(left turn, -5/-4 V) a -50..10 deg/s axis: the left turn is the faster one, and
5 V * 7.833 * 1.18 = 46.2 deg/s only fits the left-turn axis.  The gain 1.18
therefore multiplies the LEFT direction, ``u > 0`` in this project's convention
(the paper's own voltage sign is the opposite; only the physical direction is
carried over).

Dead zone
---------
The paper reports a "large deadband" varying with steering load, but prints no
number, and the curves of Figs 8-11 are not legible in the available text.  The
preset uses 0.5 V, an estimate (5 % of the 10 V span); docs/model-reference.md's figures
4 V -> 31.3 deg/s and 5 V -> 39.2 deg/s hold for ``deadband_V = 0``
(:meth:`LinearEhParams.paper_002_no_deadband`).

Discretisation
--------------
G(s) and the integrator form one 4-state LTI system, discretised once with an
exact zero-order hold (``scipy.signal.cont2discrete``); each 1 ms step is then a
few pure-float multiply-adds.  The transport delay is a ring buffer of
``round(delay_s / dt_s)`` samples (100 at 1 ms) on the input of G.  The delay
commutes with G (both are linear time-invariant) and with the static
nonlinearities placed before it, so putting it before or after G gives the same
output; before G it stores one float per sample instead of the whole state.  With
the input held constant over each step the sampled output equals the
continuous-time response at the sample instants exactly (up to rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy import signal

__all__ = [
    "PAPER_002",
    "PAPER_002_NO_DEADBAND",
    "U_FULL_V",
    "LinearEhModel",
    "LinearEhParams",
    "step_response",
]

#: Full-scale equivalent input voltage of the PWM driver card (contract: duty = |u| / U_FULL) [V].
U_FULL_V: float = 10.0


def _check(name: str, value: float, lo: float, hi: float, *, lo_open: bool = False) -> None:
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        bracket = "(" if lo_open else "["
        raise ValueError(f"Expected {name} in {bracket}{lo}, {hi}], but got {value}.")


@dataclass(frozen=True, slots=True)
class LinearEhParams:
    """Parameters of the Fig. 7 linearised E/H steering model (paper 002).

    Attributes
    ----------
    k_lag : float
        Numerator of the steering-linkage lag ``k_lag / (s + pole_lag)``
        [(deg/s)/V * 1/s]; paper 002 Fig. 7: 94.
    pole_lag_rad_s : float
        Lag pole, 1/T of eq (23) [rad/s]; paper 002 Fig. 7: 12.
    wn_rad_s : float
        Valve natural frequency omega_n of eq (23) [rad/s]; Fig. 7: sqrt(2500) = 50.
    zeta : float
        Valve damping ratio [-]; Fig. 7: 0.7 (``2*0.7*50 s``).
    deadband_V : float
        Half width of the dead zone [V]; estimate 0.5 (not printed, see module doc).
    saturation_V : float
        Saturation limit after the dead zone [V]; U_FULL = 10 V (contract).
    gain_left : float
        Flow-gain factor for ``u > 0`` (left) [-]; Fig. 7: 1.18.
    gain_right : float
        Flow-gain factor for ``u < 0`` (right) [-]; Fig. 7: 1 (Constant block).
    delay_s : float
        Transport delay [s]; paper 002 text: "estimated about 0.1 second".
    """

    k_lag: float = 94.0
    pole_lag_rad_s: float = 12.0
    wn_rad_s: float = 50.0
    zeta: float = 0.7
    deadband_V: float = 0.5
    saturation_V: float = U_FULL_V
    gain_left: float = 1.18
    gain_right: float = 1.0
    delay_s: float = 0.1

    def __post_init__(self) -> None:
        _check("k_lag", self.k_lag, 0.0, 1e4, lo_open=True)
        _check("pole_lag_rad_s", self.pole_lag_rad_s, 0.0, 1e4, lo_open=True)
        _check("wn_rad_s", self.wn_rad_s, 0.0, 1e5, lo_open=True)
        _check("zeta", self.zeta, 0.0, 10.0, lo_open=True)
        _check("saturation_V", self.saturation_V, 0.0, 100.0, lo_open=True)
        _check("deadband_V", self.deadband_V, 0.0, self.saturation_V)
        _check("gain_left", self.gain_left, 0.0, 10.0, lo_open=True)
        _check("gain_right", self.gain_right, 0.0, 10.0, lo_open=True)
        _check("delay_s", self.delay_s, 0.0, 2.0)

    @property
    def dc_gain_deg_s_per_V(self) -> float:
        """Static gain of G(s), ``k_lag / pole_lag`` [(deg/s)/V] (7.833 for the paper)."""
        return self.k_lag / self.pole_lag_rad_s

    def shaped_input_V(self, u_V: float) -> float:
        """Dead zone, saturation and asymmetric gain applied to ``u`` (input of G) [V].

        Parameters
        ----------
        u_V : float
            Equivalent input voltage [V], positive = left.

        Returns
        -------
        float
            Voltage entering G(s) [V].

        Examples
        --------
        >>> round(LinearEhParams().shaped_input_V(5.0), 6)
        5.31
        >>> LinearEhParams().shaped_input_V(-0.4)
        0.0
        """
        db = self.deadband_V
        if u_V > db:
            v = u_V - db
            sat = self.saturation_V
            return (v if v < sat else sat) * self.gain_left
        if u_V < -db:
            v = u_V + db
            sat = self.saturation_V
            return (v if v > -sat else -sat) * self.gain_right
        return 0.0

    def steady_rate_deg_s(self, u_V: float) -> float:
        """Steady Ackermann rate for a constant input [deg/s].

        Parameters
        ----------
        u_V : float
            Equivalent input voltage [V].

        Returns
        -------
        float
            ``shaped_input_V(u) * dc_gain`` [deg/s].
        """
        return self.shaped_input_V(u_V) * self.k_lag / self.pole_lag_rad_s

    @classmethod
    def paper_002(cls) -> LinearEhParams:
        """Fig. 7 of paper 002 with the estimated 0.5 V dead zone (the defaults)."""
        return cls()

    @classmethod
    def paper_002_no_deadband(cls) -> LinearEhParams:
        """Fig. 7 of paper 002 with no dead zone (the 31.3 / 39.2 deg/s figures of
        docs/model-reference.md)."""
        return cls(deadband_V=0.0)


#: Preset: paper 002 Fig. 7, dead zone 0.5 V (estimate), delay 0.1 s, 1.18 on the left.
PAPER_002: LinearEhParams = LinearEhParams.paper_002()
#: Preset: as :data:`PAPER_002` with a zero dead zone.
PAPER_002_NO_DEADBAND: LinearEhParams = LinearEhParams.paper_002_no_deadband()


def _continuous_ss(
    p: LinearEhParams,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Continuous (A, B) of [G(s) states (x1, x2, x3), angle]; rate = x3.

    x1, x2: valve second-order (x1 = position-like, x2 = x1'), x3: lag output = rate.
    """
    wn2 = p.wn_rad_s * p.wn_rad_s
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-wn2, -2.0 * p.zeta * p.wn_rad_s, 0.0, 0.0],
            [p.k_lag * wn2, 0.0, -p.pole_lag_rad_s, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )
    B = np.array([[0.0], [1.0], [0.0], [0.0]])
    return A, B


class LinearEhModel:
    """Discrete-time Fig. 7 model: input voltage -> Ackermann rate and angle.

    Parameters
    ----------
    params : LinearEhParams
        Model parameters (see :data:`PAPER_002`).
    dt_s : float
        Step size [s], default the 1 ms plant tick.  The delay is rounded to a
        whole number of steps.

    Examples
    --------
    >>> m = LinearEhModel(PAPER_002_NO_DEADBAND)
    >>> for _ in range(2000):
    ...     m.step(4.0)
    >>> round(m.rate_deg_s, 2)
    36.97
    """

    __slots__ = (
        "_a",
        "_angle",
        "_b",
        "_buf",
        "_idx",
        "_n_delay",
        "_x1",
        "_x2",
        "_x3",
        "dt_s",
        "params",
    )

    def __init__(self, params: LinearEhParams = PAPER_002, dt_s: float = 1e-3) -> None:
        _check("dt_s", dt_s, 0.0, 0.1, lo_open=True)
        self.params = params
        self.dt_s = dt_s
        A, B = _continuous_ss(params)
        C = np.zeros((1, 4))
        D = np.zeros((1, 1))
        Ad, Bd, _, _, _ = signal.cont2discrete((A, B, C, D), dt_s, method="zoh")
        self._a: tuple[tuple[float, ...], ...] = tuple(
            tuple(float(v) for v in row) for row in np.asarray(Ad)
        )
        self._b: tuple[float, ...] = tuple(float(v) for v in np.asarray(Bd)[:, 0])
        self._n_delay = round(params.delay_s / dt_s)
        self._buf: list[float] = [0.0] * self._n_delay
        self._idx = 0
        self._x1 = 0.0
        self._x2 = 0.0
        self._x3 = 0.0
        self._angle = 0.0

    @property
    def delay_samples(self) -> int:
        """Length of the transport-delay ring buffer [samples]."""
        return self._n_delay

    @property
    def rate_deg_s(self) -> float:
        """Ackermann rate at the current sample [deg/s], positive = towards left."""
        return self._x3

    @property
    def angle_deg(self) -> float:
        """Ackermann angle at the current sample [deg], positive = left."""
        return self._angle

    def reset(self, angle_deg: float = 0.0) -> None:
        """Rest state at ``angle_deg`` [deg]: zero rate, empty (zero) delay line."""
        self._x1 = self._x2 = self._x3 = 0.0
        self._angle = float(angle_deg)
        for i in range(self._n_delay):
            self._buf[i] = 0.0
        self._idx = 0

    def step(self, u_V: float) -> None:
        """Advance one ``dt_s`` with ``u_V`` [V] held over the step (zero-order hold).

        Parameters
        ----------
        u_V : float
            Equivalent input voltage [V], positive = steer left.
        """
        v = self.params.shaped_input_V(u_V)
        if self._n_delay:
            i = self._idx
            v, self._buf[i] = self._buf[i], v
            i += 1
            self._idx = 0 if i == self._n_delay else i
        a = self._a
        b = self._b
        x1, x2, x3, th = self._x1, self._x2, self._x3, self._angle
        r0, r1, r2, r3 = a
        self._x1 = r0[0] * x1 + r0[1] * x2 + r0[2] * x3 + b[0] * v
        self._x2 = r1[0] * x1 + r1[1] * x2 + r1[2] * x3 + b[1] * v
        self._x3 = r2[0] * x1 + r2[1] * x2 + r2[2] * x3 + b[2] * v
        self._angle = r3[0] * x1 + r3[1] * x2 + r3[2] * x3 + th + b[3] * v


def step_response(
    u_V: float,
    t_end_s: float,
    dt_s: float = 1e-3,
    params: LinearEhParams = PAPER_002,
    direction: Literal["left", "right"] | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Ackermann-rate response of :class:`LinearEhModel` to a step applied at t = 0.

    Parameters
    ----------
    u_V : float
        Step height [V].  With ``direction`` given only ``|u_V|`` is used.
    t_end_s : float
        End time [s] (inclusive, rounded to whole steps).
    dt_s : float
        Step size [s].
    params : LinearEhParams
        Model parameters.
    direction : {"left", "right"} or None
        ``"left"`` applies ``+|u_V|``, ``"right"`` ``-|u_V|``; None keeps the sign.

    Returns
    -------
    t : ndarray, shape (n + 1,)
        Sample times [s], ``t[0] = 0``.
    rate : ndarray, shape (n + 1,)
        Ackermann rate [deg/s] (signed, positive = left), ``rate[0] = 0``.

    Examples
    --------
    >>> t, r = step_response(5.0, 1.0, params=PAPER_002_NO_DEADBAND, direction="right")
    >>> round(float(r[-1]), 1)
    -39.2
    """
    if direction is None:
        u = float(u_V)
    elif direction == "left":
        u = abs(u_V)
    elif direction == "right":
        u = -abs(u_V)
    else:
        raise ValueError(f"Expected direction 'left', 'right' or None, but got {direction!r}.")
    _check("t_end_s", t_end_s, 0.0, 1e4)
    n = round(t_end_s / dt_s)
    model = LinearEhModel(params, dt_s)
    rate = np.zeros(n + 1)
    for k in range(1, n + 1):
        model.step(u)
        rate[k] = model.rate_deg_s
    t = np.arange(n + 1, dtype=np.float64) * dt_s
    return t, rate

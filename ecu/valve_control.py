"""Wheel-angle control of the E/H tractor steering: set-point θ* → input voltage u → coil duties.

The plant (paper 002, Qiu et al., ASAE 1999, Fig. 7) is, from the equivalent input
voltage ``u`` (V) of the PWM driver card to the Ackermann angle ``θ`` (deg)::

    u → saturation → dead zone (±u_db) → ×1.18 in one direction → delay D = 0.1 s
      → 94/(s+12) · 2500/(s² + 70 s + 2500)  (deg/s per V, DC gain 7.833)  → 1/s → θ

Sign convention (contract ``tractor.md``): ``u > 0`` steers LEFT (θ increasing),
coil B; ``u < 0`` steers RIGHT, coil A; duty = |u| / U_FULL (10 V). The stronger
direction (×1.18) is LEFT: paper Figs 8–11 show ≈ 39 deg/s for the right turns at
5 V and ≈ 46 deg/s (= 1.18 · 39) for the left turns (calibration ``strong_direction``).

Controller structure (one call of :meth:`ValveController.step` per ECU cycle)
------------------------------------------------------------------------------
1. **Predictor** (``predictor``): an internal discrete model (ZOH, exact for a
   held input) of the undelayed linear plant ``K·G3(s)/s``, driven by the
   *plant-equivalent* input ``w = g·dz(u)`` of the voltage actually applied
   (dead zone, asymmetry and limits included, so the model sees what the valve
   sees), gives θ̂(k) and, from a ring buffer of N = round(D/dt) samples, the
   delayed θ̂(k−N). The fed-back angle is

   * ``"off"``:       θ_p = θ_meas (plain PI);
   * ``"smith"``:     θ_p = θ_meas + θ̂(k) − θ̂(k−N) (classic Smith predictor);
   * ``"filtered"``:  θ_p = θ̂(k) + F(z)·(θ_meas − θ̂(k−N)) (filtered Smith
     predictor for integrating plants, Normey-Rico & Camacho): F = two first-order
     lags (time constant ``predictor_filter_s``) plus a lead, with DC gain 1 and a
     DC group delay of exactly −N samples (a prediction over the dead time). The
     classic Smith predictor leaves a steady offset of K·d·D under a constant input
     disturbance ``d`` (steering load, dead-band mismatch) on an integrating plant;
     the filter's prediction removes it (``1 − F z^-N`` has a double zero at z = 1).
     This is the default.

   With a perfect model both predictors make the loop see the undelayed plant, so
   the PI gains are designed on ``K·G3(s)/s`` without the delay.
2. **PI** on e = θ* − θ_p: v = Kp·e + I, the linear-equivalent command (V). The
   integrator only integrates inside ``integral_band_deg`` (conditional
   integration: on an integrating plant a PI always overshoots a step because
   ∫e dt must vanish; the band keeps that overshoot small) and uses
   **back-calculation anti-windup**: I += dt·(Ki·e + (v_applied − v)/T_aw), where
   v_applied − v is the effect of the saturation, rate limit and soft end stop
   mapped back into the linear domain; |I| ≤ ``integral_limit_V``. Outside the
   band the integrator still integrates while it opposes the error (it only
   unwinds there): charged by the back-calculation during a large step it would
   otherwise stay frozen against the approach (seen with the wheel–ground load:
   the wheels stalled 4.6° short of −10°).
3. **Dead-zone compensation**: u₁ = v + u_db·clip(e/e_band, −1, 1): ±u_db outside
   the small error band ``dead_band_error_deg``, a linear blend inside it (no
   chattering at e = 0).
4. **Asymmetric-gain compensation**: u₂ = u₁/1.18 in the strong direction.
5. **Soft end stop**: u₂ is cut to 0 when θ_meas is beyond ±``angle_limit_deg``
   and u₂ drives further out.
6. **Limits**: |u| ≤ ``u_max_V`` and |u − u_prev| ≤ ``rate_limit_V_s``·dt.

:meth:`ValveController.hold` is used in every other state (standby, safe state,
open-loop test): it applies the given voltage (0 or the test voltage, magnitude
limit only), keeps the model and the predictor running on it, resets the
integrator and seeds the rate limiter, so entering closed loop is bumpless.

Step cost
---------
Measured with ``timeit`` on the development machine (CPython 3.11, pure floats, no
numpy in the hot path): one :meth:`ValveController.step` with the filtered
predictor takes **≈ 1.7 µs** (best of 5 × 20 000); see
``tests/test_valve_control.py::test_step_cost``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import cont2discrete

from steer_sil.ecu.safety import clamp

__all__ = [
    "PREDICTORS",
    "U_FULL_V",
    "ValveControlParams",
    "ValveController",
    "ValveOutput",
    "duties_from_voltage",
]

UNWIND_FRACTION = 0.25
"""Integrator rate outside the band while it opposes the error (fraction of K_i)."""

U_FULL_V = 10.0
"""|u| giving 100 % duty on the selected coil (contract: duty = |u| / 10 V)."""

PREDICTORS = ("off", "smith", "filtered")
"""Accepted values of :attr:`ValveControlParams.predictor`."""

_DIRECTIONS = ("left", "right")


def duties_from_voltage(u_V: float, u_full_V: float = U_FULL_V) -> tuple[float, float]:
    """Coil duties (duty_a, duty_b), 0..1, for the equivalent input voltage ``u_V`` (V).

    u > 0 (left) drives coil B, u < 0 (right) coil A; duty = min(|u| / u_full, 1).

    >>> duties_from_voltage(4.0), duties_from_voltage(-5.0)
    ((0.0, 0.4), (0.5, 0.0))
    """
    d = min(abs(u_V) / u_full_V, 1.0)
    return (0.0, d) if u_V > 0.0 else ((d, 0.0) if u_V < 0.0 else (0.0, 0.0))


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"ValveControlParams.{name} must be finite and > 0, got {value:g}")


def _check_range(name: str, value: float, lo: float, hi: float, unit: str) -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(
            f"ValveControlParams.{name} must be within [{lo:g}, {hi:g}] {unit}, got {value:g}"
        )


@dataclass(frozen=True, slots=True)
class ValveControlParams:
    """Gains, compensations, limits and internal model of the wheel-angle loop.

    ============================  =========  ==============================================
    field                         unit       meaning
    ============================  =========  ==============================================
    kp_V_per_deg                  V/deg      proportional gain on the predicted error
    ki_V_per_deg_s                V/(deg·s)  integral gain
    integral_band_deg             deg        integrate only while |e| < band
    integral_limit_V              V          |I| limit
    antiwindup_time_s             s          back-calculation tracking time T_aw
    dead_band_V                   V          u_db added outside the error band
    dead_band_error_deg           deg        error band of the smooth dead-zone blend
    asymmetry_gain                –          flow-gain ratio strong/weak (1.18)
    strong_direction              –          "left" (u > 0) or "right" (u < 0)
    u_max_V                       V          |u| limit (u_max/U_FULL = duty limit)
    rate_limit_V_s                V/s        |du/dt| limit
    angle_limit_deg               deg        soft end stop: no drive further out
    model_gain_deg_s_per_V        (deg/s)/V  K, DC gain of the rate model (weak side)
    model_pole_rad_s              rad/s      1/T of the linkage lag (12)
    model_natural_freq_rad_s      rad/s      ω_n of the valve (50)
    model_damping                 –          ζ of the valve (0.7)
    model_delay_s                 s          transport delay D of the predictor model
    predictor                     –          "off", "smith" or "filtered"
    predictor_filter_s            s          time constant of the predictor filter F
    u_full_V                      V          |u| for 100 % duty (10 V)
    ============================  =========  ==============================================

    Defaults are the ``tractor`` calibration (``ecu/calibrations/tractor.toml``),
    designed on paper 002's linearised model: crossover of the predicted loop
    ≈ Kp·K = 4.7 rad/s (ζ ≈ 0.8 with the 12 rad/s linkage pole).
    """

    kp_V_per_deg: float = 0.6
    ki_V_per_deg_s: float = 1.5
    integral_band_deg: float = 1.5
    integral_limit_V: float = 3.0
    antiwindup_time_s: float = 0.05
    dead_band_V: float = 0.5
    dead_band_error_deg: float = 0.05
    asymmetry_gain: float = 1.18
    strong_direction: str = "left"
    u_max_V: float = 8.0
    rate_limit_V_s: float = 400.0
    angle_limit_deg: float = 25.0
    model_gain_deg_s_per_V: float = 94.0 / 12.0
    model_pole_rad_s: float = 12.0
    model_natural_freq_rad_s: float = 50.0
    model_damping: float = 0.7
    model_delay_s: float = 0.1
    predictor: str = "filtered"
    predictor_filter_s: float = 0.1
    u_full_V: float = U_FULL_V

    def __post_init__(self) -> None:
        for name in (
            "kp_V_per_deg",
            "antiwindup_time_s",
            "dead_band_error_deg",
            "integral_band_deg",
            "rate_limit_V_s",
            "model_gain_deg_s_per_V",
            "model_pole_rad_s",
            "model_natural_freq_rad_s",
            "predictor_filter_s",
            "u_full_V",
        ):
            _check_positive(name, getattr(self, name))
        _check_range("ki_V_per_deg_s", self.ki_V_per_deg_s, 0.0, 1e3, "V/(deg·s)")
        _check_range("integral_limit_V", self.integral_limit_V, 0.0, self.u_full_V, "V")
        _check_range("dead_band_V", self.dead_band_V, 0.0, 0.5 * self.u_full_V, "V")
        _check_range("asymmetry_gain", self.asymmetry_gain, 0.2, 5.0, "")
        _check_range("u_max_V", self.u_max_V, 0.0, self.u_full_V, "V")
        _check_range("angle_limit_deg", self.angle_limit_deg, 1.0, 60.0, "deg")
        _check_range("model_damping", self.model_damping, 0.05, 5.0, "")
        _check_range("model_delay_s", self.model_delay_s, 0.0, 1.0, "s")
        if self.strong_direction not in _DIRECTIONS:
            raise ValueError(
                f'ValveControlParams.strong_direction must be "left" or "right", '
                f"got {self.strong_direction!r}"
            )
        if self.predictor not in PREDICTORS:
            raise ValueError(
                f"ValveControlParams.predictor must be one of {', '.join(PREDICTORS)}, "
                f"got {self.predictor!r}"
            )


@dataclass(frozen=True, slots=True)
class ValveOutput:
    """Command of one cycle.

    Attributes
    ----------
    input_voltage_V : float
        Equivalent input voltage u commanded, V (> 0 left).
    duty_a, duty_b : float
        Coil duties 0..1 (A: right, B: left).
    predicted_angle_deg : float
        θ_p fed back to the PI, deg.
    integral_V : float
        Integrator state I, V.
    limited : bool
        True when a limit (u_max, rate, end stop) changed the command this cycle.
    duty_limited, rate_limited : bool
        The |u| ≤ u_max limit, the rate limit changed the command this cycle.
    """

    input_voltage_V: float
    duty_a: float
    duty_b: float
    predicted_angle_deg: float
    integral_V: float
    limited: bool
    duty_limited: bool = False
    rate_limited: bool = False


def _model_matrices(
    p: ValveControlParams, dt_s: float
) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]:
    """ZOH discretisation of ``K·G3(s)/s`` with the state x = (x1, x2, x3, θ)."""
    a = p.model_pole_rad_s
    wn = p.model_natural_freq_rad_s
    z = p.model_damping
    k = p.model_gain_deg_s_per_V
    # controllable canonical form of K·a·wn²/((s+a)(s²+2ζωn s+ωn²)), rate = C·x
    c2 = 2.0 * z * wn + a
    c1 = wn * wn + 2.0 * z * wn * a
    c0 = a * wn * wn
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1, 2] = 1.0
    A[2, :3] = (-c0, -c1, -c2)
    A[3, 0] = k * c0  # dθ/dt = rate = K·c0·x1
    B = np.array([[0.0], [0.0], [1.0], [0.0]])
    C = np.eye(4)
    D = np.zeros((4, 1))
    Ad, Bd, *_ = cont2discrete((A, B, C, D), dt_s, method="zoh")
    return (
        tuple(tuple(float(v) for v in row) for row in Ad),
        tuple(float(v) for v in Bd[:, 0]),
    )


class ValveController:
    """The wheel-angle loop with its explicit state (model, delay buffer, filter, PI).

    Parameters
    ----------
    p : ValveControlParams
    dt_s : float
        Control period, s (ECU: 0.01 s).

    Examples
    --------
    >>> c = ValveController(ValveControlParams(rate_limit_V_s=1e4), dt_s=0.01)
    >>> y = c.step(5.0, 0.0)
    >>> round(y.input_voltage_V, 3), y.duty_a, round(y.duty_b, 4)
    (2.966, 0.0, 0.2966)
    >>> c.hold(0.0, -5.0).duty_a
    0.5
    """

    __slots__ = (
        "_Ad",
        "_Bd",
        "_alpha",
        "_aw",
        "_b",
        "_band",
        "_buf",
        "_du",
        "_eband",
        "_gain_neg",
        "_gain_pos",
        "_i",
        "_idx",
        "_ilim",
        "_init",
        "_ki",
        "_kp",
        "_lim",
        "_mode",
        "_n",
        "_u",
        "_udb",
        "_ufull",
        "_umax",
        "_x",
        "_y1",
        "_y2",
        "dt_s",
        "p",
    )

    def __init__(self, p: ValveControlParams, dt_s: float = 0.01) -> None:
        if not (math.isfinite(dt_s) and 1e-4 <= dt_s <= 0.1):
            raise ValueError(f"ValveController.dt_s must be within [0.0001, 0.1] s, got {dt_s:g}")
        self.p = p
        self.dt_s = float(dt_s)
        self._Ad, self._Bd = _model_matrices(p, self.dt_s)
        self._n = round(p.model_delay_s / self.dt_s)
        self._alpha = 1.0 - math.exp(-self.dt_s / p.predictor_filter_s)
        tau1 = (1.0 - self._alpha) / self._alpha  # DC group delay of one lag, samples
        self._b = 2.0 + self._n / tau1  # lead: F has DC group delay -N samples
        self._mode = PREDICTORS.index(p.predictor)
        g = p.asymmetry_gain
        # plant-equivalent gain per direction, relative to the model's (weak side) K
        self._gain_pos = g if p.strong_direction == "left" else 1.0
        self._gain_neg = 1.0 if p.strong_direction == "left" else g
        self._set_loop(p)
        self._lim = p.angle_limit_deg
        self._ufull = p.u_full_V
        self.reset()

    RETUNABLE = ("kp_V_per_deg", "ki_V_per_deg_s", "integral_band_deg", "integral_limit_V",
                 "antiwindup_time_s", "dead_band_V", "dead_band_error_deg", "u_max_V",
                 "rate_limit_V_s")
    """The fields :meth:`retune` takes while running (the PI loop, the dead band, the
    limits); the others set up the model, the predictor and the buffers."""

    def _set_loop(self, p: ValveControlParams) -> None:
        self._kp = p.kp_V_per_deg
        self._ki = p.ki_V_per_deg_s
        self._band = p.integral_band_deg
        self._ilim = p.integral_limit_V
        self._aw = self.dt_s / p.antiwindup_time_s
        self._udb = p.dead_band_V
        self._eband = p.dead_band_error_deg
        self._umax = p.u_max_V
        self._du = p.rate_limit_V_s * self.dt_s

    def retune(self, p: ValveControlParams) -> None:
        """Take new loop gains and limits, keeping the state (a calibration change).

        Raises
        ------
        ValueError
            A field outside :attr:`RETUNABLE` differs from the current one (named).
        """
        fixed = [f for f in _FIELDS if f not in self.RETUNABLE
                 and getattr(p, f) != getattr(self.p, f)]
        if fixed:
            raise ValueError(f"ValveController.retune: {', '.join(fixed)} cannot change "
                             "while the loop runs")
        self.p = p
        self._set_loop(p)

    def reset(self) -> None:
        """Zero the model, the delay buffer, the filter, the integrator and u_prev."""
        self._x = [0.0, 0.0, 0.0, 0.0]
        self._buf = [0.0] * max(self._n, 1)
        self._idx = 0
        self._y1 = 0.0
        self._y2 = 0.0
        self._init = True
        self._i = 0.0
        self._u = 0.0

    @property
    def input_voltage_V(self) -> float:
        """The last commanded u, V."""
        return self._u

    @property
    def integral_V(self) -> float:
        """The integrator state I, V."""
        return self._i

    def _plant_equivalent(self, u: float) -> float:
        """w = gain·dz(u): what the linear part of the plant sees for u, V."""
        db = self._udb
        if u > db:
            return (u - db) * self._gain_pos
        if u < -db:
            return (u + db) * self._gain_neg
        return 0.0

    def _predict(self, angle_deg: float) -> float:
        """θ_p from the model state and the measurement (no model update)."""
        x = self._x
        th = x[3]
        n = self._n
        if n == 0:
            th_d = th
        else:
            th_d = self._buf[self._idx]  # θ̂(k−N)
        mode = self._mode
        if mode == 0:
            return angle_deg
        if mode == 1:
            return angle_deg + th - th_d
        e = angle_deg - th_d
        if self._init:
            self._y1 = self._y2 = e
            self._init = False
        a = self._alpha
        y1 = self._y1 + a * (e - self._y1)
        y2 = self._y2 + a * (y1 - self._y2)
        self._y1 = y1
        self._y2 = y2
        return th + y2 + self._b * (y1 - y2)

    def _advance(self, u: float) -> None:
        """Store θ̂(k) in the delay buffer and advance the model with w(u)."""
        x = self._x
        if self._n:
            self._buf[self._idx] = x[3]
            self._idx = (self._idx + 1) % self._n
        w = self._plant_equivalent(u)
        A = self._Ad
        B = self._Bd
        x0, x1, x2, x3 = x
        self._x = [
            A[0][0] * x0 + A[0][1] * x1 + A[0][2] * x2 + B[0] * w,
            A[1][0] * x0 + A[1][1] * x1 + A[1][2] * x2 + B[1] * w,
            A[2][0] * x0 + A[2][1] * x1 + A[2][2] * x2 + B[2] * w,
            A[3][0] * x0 + A[3][1] * x1 + A[3][2] * x2 + x3 + B[3] * w,
        ]

    def _output(
        self, u: float, th_p: float, limited: bool, duty_limited: bool, rate_limited: bool
    ) -> ValveOutput:
        self._u = u
        d = abs(u) / self._ufull
        if d > 1.0:
            d = 1.0
        if u > 0.0:
            return ValveOutput(u, 0.0, d, th_p, self._i, limited, duty_limited, rate_limited)
        if u < 0.0:
            return ValveOutput(u, d, 0.0, th_p, self._i, limited, duty_limited, rate_limited)
        return ValveOutput(0.0, 0.0, 0.0, th_p, self._i, limited, duty_limited, rate_limited)

    def step(self, set_point_deg: float, angle_deg: float) -> ValveOutput:
        """One closed-loop cycle.

        Parameters
        ----------
        set_point_deg : float
            θ*, Ackermann angle set-point, deg (positive left).
        angle_deg : float
            θ_meas, measured Ackermann angle, deg.

        Returns
        -------
        ValveOutput
        """
        th_p = self._predict(angle_deg)
        e = set_point_deg - th_p
        v = self._kp * e + self._i
        # dead-zone compensation, smooth inside the error band
        r = e / self._eband
        if r > 1.0:
            r = 1.0
        elif r < -1.0:
            r = -1.0
        u1 = v + self._udb * r
        # asymmetric-gain compensation
        gp = self._gain_pos
        gn = self._gain_neg
        u2 = u1 / gp if u1 > 0.0 else u1 / gn
        u = u2
        lim = self._lim
        if (angle_deg >= lim and u > 0.0) or (angle_deg <= -lim and u < 0.0):
            u = 0.0
        umax = self._umax
        u, duty_limited = clamp(u, -umax, umax)
        du = self._du
        up = self._u
        u, rate_limited = clamp(u, up - du, up + du)
        limited = u != u2
        # integrator: conditional integration + back-calculation (in the v domain)
        i = self._i
        if -self._band < e < self._band:
            i += self._ki * e * self.dt_s
        elif i * e < 0.0:
            # outside the band: only unwind, at a quarter of the rate. A charge
            # left opposing the error (back-calculation during a large step) would
            # otherwise stay frozen and, with the wheel load, stall the wheels
            # short of the target (seen: 4.6° short of −10° at 8 km/h).
            i += UNWIND_FRACTION * self._ki * e * self.dt_s
        if limited:
            i += (u - u2) * (gp if u2 > 0.0 else gn) * self._aw
        ilim = self._ilim
        if i > ilim:
            i = ilim
        elif i < -ilim:
            i = -ilim
        self._i = i
        self._advance(u)
        return self._output(u, th_p, limited, duty_limited, rate_limited)

    def hold(self, angle_deg: float, u_V: float = 0.0) -> ValveOutput:
        """A cycle outside closed loop: apply ``u_V`` (|u| ≤ u_max and the soft end stop only).

        The model and the predictor keep running on the applied voltage, the
        integrator is reset and the rate limiter starts from the applied u, so a
        later :meth:`step` starts bumplessly.

        Parameters
        ----------
        angle_deg : float
            θ_meas, deg.
        u_V : float
            Voltage to apply, V (0 in standby/safe state, the test voltage in the
            open-loop test).
        """
        th_p = self._predict(angle_deg)
        umax = self._umax
        u = umax if u_V > umax else (-umax if u_V < -umax else u_V)
        lim = self._lim
        if (angle_deg >= lim and u > 0.0) or (angle_deg <= -lim and u < 0.0):
            u = 0.0
        self._i = 0.0
        self._advance(u)
        return self._output(u, th_p, u != u_V, u_V > umax or u_V < -umax, False)


_FIELDS = tuple(f.name for f in dataclasses.fields(ValveControlParams))
"""The fields of :class:`ValveControlParams`, in order."""

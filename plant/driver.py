"""The driver's hand: a torque-limited PD arm tracking a steering-wheel angle.

For manoeuvres that prescribe the steering-wheel angle (paper 000: "a
sinusoidal steering manoeuvre at standstill"), the driver is an arm that pulls
the rim towards the prescribed angle::

    M_drv = sat(K_p (θ_ref − θ_sw) + K_d (ω_ref − ω_sw), ±M_max)

The driver does not measure the torsion-bar torque; the hand torque the ECU sees
is the twist torque that results.

For manoeuvres on a course (the ISO 3888-1 double lane change), the steering-wheel
angle comes from the paper's **preview trace controller** and the drive torque
from its **speed controller** (paper 000, section 2.4, eqs 3–6, Fig. 5); see
:func:`preview_driver_rhs`, :class:`PreviewDriver` and :func:`speed_control`.

Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple, Protocol

if TYPE_CHECKING:
    from steer_sil.plant.track import TargetTrace

__all__ = [
    "COMPACT_CAR_PREVIEW",
    "DEFAULT_HAND",
    "AngleReference",
    "DriverState",
    "HandParams",
    "PreviewDriver",
    "PreviewDriverParams",
    "SineReference",
    "hand_torque",
    "preview_driver_rhs",
    "preview_driver_sync",
    "speed_control",
]


@dataclass(frozen=True, slots=True)
class HandParams:
    """PD arm of the driver.

    Parameters
    ----------
    kp_Nm_rad : float
        Angle stiffness (N·m/rad).
    kd_Nms_rad : float
        Rate damping (N·m·s/rad).
    max_torque_Nm : float
        Largest torque the driver applies at the rim (N·m).
    """

    kp_Nm_rad: float
    kd_Nms_rad: float
    max_torque_Nm: float

    def __post_init__(self) -> None:
        for name in ("kp_Nm_rad", "kd_Nms_rad", "max_torque_Nm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"HandParams.{name} must be a finite value > 0, got {value!r}")


DEFAULT_HAND = HandParams(
    kp_Nm_rad=100.0,  # estimate: ≈1.7 N·m per degree of tracking error
    kd_Nms_rad=3.0,  # estimate: well damped with the 0.04 kg·m² wheel
    max_torque_Nm=15.0,  # estimate: one-handed parking effort limit
)
"""A calm driver: 100 N·m/rad, 3 N·m·s/rad, at most 15 N·m."""


class AngleReference(Protocol):
    """Prescribed steering-wheel angle ``(θ_ref, ω_ref)`` in rad, rad/s at time t (s)."""

    def __call__(self, t: float) -> tuple[float, float]: ...


@dataclass(frozen=True, slots=True)
class SineReference:
    """θ_ref = A·sin(2πf (t − t_0)) for t ≥ t_0, faded in over ``fade_in_s``.

    The fade-in multiplies the sine by a raised-cosine window so that the
    reference angle and rate both start from zero.

    >>> ref = SineReference(amplitude_deg=180.0, frequency_hz=0.25, start_s=0.5)
    >>> ref(0.0)
    (0.0, 0.0)
    """

    amplitude_deg: float
    frequency_hz: float
    start_s: float = 0.0
    fade_in_s: float = 0.0
    _a: float = field(init=False, repr=False, compare=False)
    _w: float = field(init=False, repr=False, compare=False)
    _aw: float = field(init=False, repr=False, compare=False)
    _dgk: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.amplitude_deg) and abs(self.amplitude_deg) <= 1080.0):
            raise ValueError(
                f"SineReference.amplitude_deg must be within ±1080 deg, got {self.amplitude_deg!r}"
            )
        if not (math.isfinite(self.frequency_hz) and 0.0 < self.frequency_hz <= 10.0):
            raise ValueError(
                f"SineReference.frequency_hz must be in (0, 10] Hz, got {self.frequency_hz!r}"
            )
        if not (self.start_s >= 0.0 and self.fade_in_s >= 0.0):
            raise ValueError(
                "SineReference.start_s and fade_in_s must be >= 0 s, "
                f"got {self.start_s!r} and {self.fade_in_s!r}"
            )
        # called 2n + 1 times per tick by the plant's integrator: the products of the
        # parameters once here (the same values as computed per call)
        a = math.radians(self.amplitude_deg)
        w = 2.0 * math.pi * self.frequency_hz
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_w", w)
        object.__setattr__(self, "_aw", a * w)
        fade = self.fade_in_s
        object.__setattr__(self, "_dgk", 0.5 * math.pi / fade if fade > 0.0 else 0.0)

    def __call__(self, t: float) -> tuple[float, float]:
        tau = t - self.start_s
        if tau <= 0.0:
            return 0.0, 0.0
        wt = self._w * tau
        s = _sin(wt)
        c = _cos(wt)
        fade = self.fade_in_s
        if tau < fade:  # fade > 0
            a = self._a
            pt = _PI * tau / fade
            g = 0.5 - 0.5 * _cos(pt)
            dg = self._dgk * _sin(pt)
            return a * g * s, a * (dg * s + g * self._w * c)
        return self._a * s, self._aw * c


_sin = math.sin
_cos = math.cos
_PI = math.pi


def hand_torque(
    theta_ref: float, omega_ref: float, theta_sw: float, omega_sw: float, p: HandParams
) -> float:
    """Driver torque on the rim (N·m), see module docstring."""
    m = p.kp_Nm_rad * (theta_ref - theta_sw) + p.kd_Nms_rad * (omega_ref - omega_sw)
    lim = p.max_torque_Nm
    return lim if m > lim else (-lim if m < -lim else m)


# --------------------------------------------------------------------------------------
# Preview trace controller and speed controller (paper 000, section 2.4, eqs 3-6)
# --------------------------------------------------------------------------------------


class DriverState(NamedTuple):
    """State of the trace controller.

    Attributes
    ----------
    s_m : float
        Arc length s (m) of the reference point's foot on the target trace.
    d_m : float
        Lateral deviation d (m) of the vehicle reference point from the trace,
        measured along the trace's **left** normal e_n (+: car left of the trace).
        This is the negative of the paper's d (see :func:`preview_driver_rhs`).
    theta_s_rad : float
        Steering-wheel angle Θ_s (rad) the controller demands, + = to the left
        (counter-clockwise seen by the driver, ISO 8855).
    """

    s_m: float
    d_m: float
    theta_s_rad: float


@dataclass(frozen=True, slots=True)
class PreviewDriverParams:
    """Gains of the preview trace controller, paper 000 eq. 5.

    Parameters
    ----------
    t_theta_s : float
        Time constant t_Θ (s) of the first-order steering response, (0, 2].
    k_psi : float
        k_ψ (rad of steering-wheel angle per rad of direction deviation ψ), [0, 100].
    k_d : float
        k_d (rad of steering-wheel angle per m of lateral deviation), [0, 10].
    preview_distance_m : float
        s_V (m): preview distance along the trace, (0, 200]. With
        ``preview_time_s == 0`` (the default, the paper's controller) it is fixed;
        otherwise it is the lower bound s_min of the speed-scaled extension.
    preview_time_s : float
        t_V (s), [0, 5]. Extension, not in the paper: when > 0 the preview
        distance is s_V = max(s_min, v·t_V) with v the reference point's speed.
    max_theta_rad : float
        Largest |Θ_s| (rad), (0, 4π]; the demand saturates there (the
        steering-wheel angle of a hand that runs out of reach).
    """

    t_theta_s: float
    k_psi: float
    k_d: float
    preview_distance_m: float
    preview_time_s: float = 0.0
    max_theta_rad: float = 3.0 * math.pi

    def __post_init__(self) -> None:
        checks = (
            ("t_theta_s", self.t_theta_s, 0.0, 2.0, False, "(0, 2] s"),
            ("k_psi", self.k_psi, 0.0, 100.0, True, "[0, 100] rad/rad"),
            ("k_d", self.k_d, 0.0, 10.0, True, "[0, 10] rad/m"),
            ("preview_distance_m", self.preview_distance_m, 0.0, 200.0, False, "(0, 200] m"),
            ("preview_time_s", self.preview_time_s, 0.0, 5.0, True, "[0, 5] s"),
            ("max_theta_rad", self.max_theta_rad, 0.0, 4.0 * math.pi, False, "(0, 4π] rad"),
        )
        for name, value, lo, hi, closed, text in checks:
            ok = math.isfinite(value) and (lo <= value if closed else lo < value) and value <= hi
            if not ok:
                raise ValueError(f"PreviewDriverParams.{name} must be in {text}, got {value!r}")

    def preview_m(self, speed_mps: float) -> float:
        """Preview distance s_V (m) at reference-point speed ``speed_mps`` (m/s)."""
        if self.preview_time_s > 0.0:
            sv = speed_mps * self.preview_time_s
            return sv if sv > self.preview_distance_m else self.preview_distance_m
        return self.preview_distance_m


COMPACT_CAR_PREVIEW = PreviewDriverParams(
    t_theta_s=0.1,
    k_psi=10.0,
    k_d=0.1,
    preview_distance_m=12.0,
)
"""Preview driver for a compact car (i_s = 15.6, L = 2.68 m) on ISO 3888-1 at 80 km/h.

estimate (tuned here, the paper gives no values): t_Θ = 0.1 s, k_ψ = 10 rad/rad,
k_d = 0.1 rad/m, fixed s_V = 12 m (≈ 0.54 s at 80 km/h). Tuned by a grid search
(t_Θ ∈ {0.05, 0.1, 0.2} s, s_V ∈ 12…27 m, k_ψ ∈ 5…16, k_d ∈ {0, 0.1}) on a
linear single-track model of the Touran (REFERENCE.md: m = 1650 kg,
I_z = 3000 kg·m², CG 0.45·L behind the front axle, C_f/C_r = 200/257 kN/rad),
reference point at the CG, for the largest clearance in the ISO 3888-1 lane
change at 80 km/h with b = 1.794 m and a 4.39 m × 1.794 m footprint: every
corner stays ≥ 0.17 m inside the lane bounds (of the 0.21 m the narrowest lane
leaves), |Θ_s| ≤ 57°. On a kinematic bicycle at 20 m/s a 0.5 m offset decays
to < 2 cm in 1.4 s without overshoot (``tests/test_driver_preview.py``).
"""


def preview_driver_rhs(
    state: DriverState,
    x: float,
    y: float,
    psi: float,
    vx_world: float,
    vy_world: float,
    trace: TargetTrace,
    p: PreviewDriverParams,
) -> tuple[float, float, float]:
    """Time derivatives (ṡ, ḋ, Θ̇_s) of the trace controller, paper 000 eqs 3–5.

    Parameters
    ----------
    state : DriverState
        (s, d, Θ_s) in m, m (left of the trace +), rad (left +).
    x, y : float
        Vehicle reference point in the trace's plane (m).
    psi : float
        Yaw angle of the vehicle's longitudinal axis e_x against E_x (rad).
    vx_world, vy_world : float
        Velocity v of the reference point in the inertial frame (m/s).
    trace : TargetTrace
    p : PreviewDriverParams

    Returns
    -------
    ds, dd, dtheta : float
        m/s, m/s, rad/s.

    Notes
    -----
    With the left normal e_n of :class:`~steer_sil.plant.track.TargetTrace`, the signed
    curvature κ = 1/ρ (+ left turn) and d along e_n (+ left)::

        ṡ   = v·e_t / (1 − κ d)                                    (3')
        ḋ   = v·e_n                                                (4)
        ψ   = ∠(e_x, e_V),  e_V ∥ C_t(s + s_V) − r,  + counter-clockwise
        Θ̇_s = (1/t_Θ) [k_ψ ψ − k_d d − Θ_s]                        (5')

    Against the printed equations: the paper writes ṡ = ρ/(ρ + d)·v·e_t (3) and
    Θ̇_s = (1/t_Θ)[k_ψ ψ + k_d d − Θ_s] (5). Both hold as printed only if the
    paper's d is the deviation of the *trace from the car*, i.e. measured along
    the right-hand normal −e_n: then a car right of a left-hand bend is farther
    from the centre of curvature (ρ + d, eq. 3), and a car left of the trace
    (paper d < 0) gets k_d d < 0, steers right and returns (eq. 5 with k_d > 0).
    Here d is measured along the left normal, d = −d_paper, which turns (3) into
    (3') and flips the sign of the k_d term in (5'); eq. (4) keeps its form with
    our e_n. With d measured to the left and the printed ``+ k_d d`` the loop
    would be unstable (positive feedback on the offset).

    Small-angle loop on a straight trace (kinematic car, yaw-rate gain
    g = v/(i_s L) per rad of Θ_s): the characteristic polynomial is
    t_Θ λ³ + λ² + g k_ψ λ + g v (k_ψ/s_V + k_d) = 0, stable iff
    k_ψ > t_Θ v (k_ψ/s_V + k_d). The preview angle alone (ψ ≈ −d/s_V − φ)
    already feeds back the offset; k_d adds to it.

    ``1 − κ d`` is floored at 0.1 (the reference point would be at or beyond
    the centre of curvature); Θ̇_s is zero where Θ_s sits at ±max_theta_rad and
    the demand pushes further out.

    Pure floats: 1.5 µs per call (measured: CPython 3.11, ISO 3888-1 trace with
    2 101 nodes, best of 5 × 200 000 calls).
    """
    s, d, theta = state
    ct, st, kappa = trace.direction(s)
    vt = vx_world * ct + vy_world * st
    vn = -vx_world * st + vy_world * ct
    den = 1.0 - kappa * d
    ds = vt / (den if den > 0.1 else 0.1)
    speed = math.hypot(vx_world, vy_world)
    px, py = trace.point(s + p.preview_m(speed))
    psi_dev = math.remainder(math.atan2(py - y, px - x) - psi, math.tau)
    dtheta = (p.k_psi * psi_dev - p.k_d * d - theta) / p.t_theta_s
    lim = p.max_theta_rad
    if (theta >= lim and dtheta > 0.0) or (theta <= -lim and dtheta < 0.0):
        dtheta = 0.0
    return ds, vn, dtheta


def preview_driver_sync(state: DriverState, x: float, y: float, trace: TargetTrace) -> DriverState:
    """Re-project s and recompute d geometrically from the reference point (x, y) (m).

    s is the foot of the perpendicular from (x, y) on the trace near the old s
    (:meth:`~steer_sil.plant.track.TargetTrace.project`), d = (r − C_t(s))·e_n(s) (m, + left).
    Integrating eqs 3–4 accumulates the integrator's error and, once the car
    is farther than ρ from the trace, is singular; re-projecting every tick is
    drift-free and costs one local search (4.2 µs per call). Θ_s is unchanged.
    """
    s = trace.project(x, y, state.s_m)
    cx, cy, ct, st, _ = trace.frame(s)
    return DriverState(s, -(x - cx) * st + (y - cy) * ct, state.theta_s_rad)


class PreviewDriver:
    """The trace controller as used in the fixed-tick plant loop.

    Each :meth:`step` re-projects (s, d) onto the trace (:func:`preview_driver_sync`,
    drift-free, in place of integrating eqs 3–4) and advances Θ_s over ``dt``
    by the exact solution of eq. 5' with ψ and d held over the step
    (Θ ← Θ* + (Θ − Θ*)·e^(−dt/t_Θ), Θ* = k_ψ ψ − k_d d, clipped at ±max_theta_rad).

    Parameters
    ----------
    trace : TargetTrace
    p : PreviewDriverParams
    s0_m : float
        Initial guess of s (m), e.g. 0 at the start of the course.
    theta0_rad : float
        Initial steering-wheel angle demand (rad).
    """

    __slots__ = ("_state", "p", "trace")

    def __init__(
        self,
        trace: TargetTrace,
        p: PreviewDriverParams,
        s0_m: float = 0.0,
        theta0_rad: float = 0.0,
    ) -> None:
        self.trace = trace
        self.p = p
        self._state = DriverState(s0_m, 0.0, theta0_rad)

    @property
    def state(self) -> DriverState:
        """The latest (s, d, Θ_s) (m, m, rad)."""
        return self._state

    def step(
        self, dt: float, x: float, y: float, psi: float, vx_world: float, vy_world: float
    ) -> float:
        """Advance by ``dt`` (s) from the vehicle pose; return Θ_s (rad) at the step end.

        5.6 µs per call, of which 4.2 µs re-projection (measured as for
        :func:`preview_driver_rhs`).
        """
        p = self.p
        st = preview_driver_sync(self._state, x, y, self.trace)
        px, py = self.trace.point(st.s_m + p.preview_m(math.hypot(vx_world, vy_world)))
        psi_dev = math.remainder(math.atan2(py - y, px - x) - psi, math.tau)
        target = p.k_psi * psi_dev - p.k_d * st.d_m
        theta = target + (st.theta_s_rad - target) * math.exp(-dt / p.t_theta_s)
        lim = p.max_theta_rad
        theta = lim if theta > lim else (-lim if theta < -lim else theta)
        self._state = DriverState(st.s_m, st.d_m, theta)
        return theta


def speed_control(
    v_x: float,
    v_target: float,
    k_A: float,
    max_drive_Nm: float = math.inf,
    max_brake_Nm: float = math.inf,
) -> float:
    """Drive torque M_A = k_A (v_soll − v_x) (N·m), paper 000 eq. 6.

    Parameters
    ----------
    v_x : float
        Vehicle speed along its longitudinal axis, v·e_x (m/s).
    v_target : float
        Desired speed v_soll (m/s).
    k_A : float
        Gain (N·m per m/s), ≥ 0.
    max_drive_Nm, max_brake_Nm : float
        Optional limits (N·m, ≥ 0): M_A is clipped to [−max_brake, +max_drive].
        Not in the paper (an engine and brakes have limits); unlimited by default.

    Returns
    -------
    float
        M_A (N·m), + drives, − brakes. A proportional law: against a resistance
        F(v) at wheel radius r it settles with the offset v_soll − v = F r / k_A.

    >>> speed_control(20.0, 22.0, 500.0)
    1000.0
    >>> speed_control(25.0, 22.0, 500.0, max_brake_Nm=1000.0)
    -1000.0
    """
    m = k_A * (v_target - v_x)
    if m > max_drive_Nm:
        return max_drive_Nm
    if m < -max_brake_Nm:
        return -max_brake_Nm
    return m

"""Column-assist EPS with a brushed DC motor: parameters, dynamics, RK4. No I/O.

Mechanics (two inertias on the torsion bar) and the motor with its drive's
current loop, six states (:class:`State`)::

    J_sw ω̇_sw = T_d − k_tb (θ_sw − θ_c) − c_tb (ω_sw − ω_c) − b_sw ω_sw
    J_eq ω̇_c  = k_tb (θ_sw − θ_c) + c_tb (ω_sw − ω_c) + N k_t i − b_c ω_c − T_load
    L di/dt   = u − R i − k_e N ω_c,        u = clamp(K_p (i* − i) + z, ±U_bat)
    ż         = K_i (i* − i)   (stopped while u is clamped: anti-windup)

with J_eq = J_c + N² J_m (the motor seen through the worm gear), the parked
car's load at the column T_load = k_load θ_c + T_bore tanh(ω_c / ω_bore) (tyre
twist plus a bore-torque friction, smooth), and the driver's hand, which tracks
a reference angle θ_ref(t) with a PD law limited to ±T_d,max::

    T_d = clamp(k_d (θ_ref − θ_sw) + d_d (ω_ref − ω_sw), ±T_d,max)

The hand torque sensed is the torsion bar's, M_H = k_tb (θ_sw − θ_c).

Functions follow python-control's convention, ``f(t, x, u, p) -> dx/dt``; the
loop uses :func:`rk4_step` (fixed step, pure Python floats). Parameters are
frozen dataclasses in SI units; every value states its source or says it is an
engineering estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

__all__ = [
    "ColumnParams",
    "DriveParams",
    "DriverParams",
    "Inputs",
    "MotorParams",
    "PlantParams",
    "State",
    "derivatives",
    "hand_torque",
    "rk4_step",
]


def _positive(obj: object, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{type(obj).__name__}.{name} must be > 0, got {v!r}")


def _non_negative(obj: object) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if isinstance(v, float) and not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"{type(obj).__name__}.{f.name} must be >= 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class ColumnParams:
    """Steering wheel, torsion bar, column and the parked car's load.

    ======================  ========  ==========================================
    field                   unit      value and source
    ======================  ========  ==========================================
    wheel_inertia_kg_m2     kg·m²     0.04: steering wheel with airbag (estimate,
                                      0.03–0.05 for passenger cars)
    wheel_damping_Nm_s      N·m·s/rad 0.02: column bearings (estimate)
    torsion_bar_Nm_rad      N·m/rad   114.6 = 2 N·m/deg, middle of the usual
                                      1.5–2.5 N·m/deg (as steer-sil's eps plant)
    torsion_bar_damping     N·m·s/rad 0.05: torsion bar material (estimate)
    column_inertia_kg_m2    kg·m²     0.005: lower column, intermediate shaft,
                                      pinion and rack reflected (estimate)
    column_damping_Nm_s     N·m·s/rad 0.5: rack and gear viscous (estimate)
    load_stiffness_Nm_rad   N·m/rad   6: tyre twist at standstill, at the column
                                      (estimate)
    bore_torque_Nm          N·m       25: tyre bore torque at the column of a
                                      parked small car (rack ≈ 3.5 kN × 7.1 mm
                                      pinion; estimate)
    bore_speed_rad_s        rad/s     0.05: smoothing of the bore friction
    ======================  ========  ==========================================
    """

    wheel_inertia_kg_m2: float = 0.04
    wheel_damping_Nm_s: float = 0.02
    torsion_bar_Nm_rad: float = 114.59155902616465
    torsion_bar_damping: float = 0.05
    column_inertia_kg_m2: float = 0.005
    column_damping_Nm_s: float = 0.5
    load_stiffness_Nm_rad: float = 6.0
    bore_torque_Nm: float = 25.0
    bore_speed_rad_s: float = 0.05

    def __post_init__(self) -> None:
        _positive(self, "wheel_inertia_kg_m2", "torsion_bar_Nm_rad", "column_inertia_kg_m2",
                  "bore_speed_rad_s")
        _non_negative(self)


@dataclass(frozen=True, slots=True)
class MotorParams:
    """Brushed 12 V DC assist motor and its worm gear.

    ======================  ======  ============================================
    field                   unit    value and source
    ======================  ======  ============================================
    resistance_ohm          Ω       0.08: armature + brushes (estimate for a
                                    ≈ 400 W column-assist motor)
    inductance_H            H       100e-6 (estimate; L/R = 1.25 ms)
    torque_constant_Nm_A    N·m/A   0.032 = back-EMF constant in V·s/rad (SI)
                                    (estimate: ≈ 2 N·m at 60 A)
    rotor_inertia_kg_m2     kg·m²   2e-4 (estimate)
    gear_ratio              -       16.5: worm gear, motor : column (estimate,
                                    column EPS use ≈ 15–20)
    battery_V               V       12: vehicle supply
    ======================  ======  ============================================
    """

    resistance_ohm: float = 0.08
    inductance_H: float = 100e-6
    torque_constant_Nm_A: float = 0.032
    rotor_inertia_kg_m2: float = 2e-4
    gear_ratio: float = 16.5
    battery_V: float = 12.0

    def __post_init__(self) -> None:
        _positive(self, *(f.name for f in fields(self)))


@dataclass(frozen=True, slots=True)
class DriveParams:
    """The motor drive's PI current loop.

    ======================  ======  ============================================
    field                   unit    value and source
    ======================  ======  ============================================
    kp_V_A                  V/A     0.63 = L·ω_c with ω_c = 2π·1 kHz (pole-zero
                                    cancellation design, engineering choice)
    ki_V_As                 V/(A·s) 503 = R·ω_c, same design
    current_limit_A         A       80: the bridge's current limit
    ======================  ======  ============================================
    """

    kp_V_A: float = 0.628
    ki_V_As: float = 502.7
    current_limit_A: float = 80.0

    def __post_init__(self) -> None:
        _positive(self, "kp_V_A", "ki_V_As", "current_limit_A")


@dataclass(frozen=True, slots=True)
class DriverParams:
    """The driver's hand: PD tracking of the reference steering-wheel angle.

    ======================  ========  ==========================================
    field                   unit      value and source
    ======================  ========  ==========================================
    stiffness_Nm_rad        N·m/rad   60 (estimate: a firm grip, a few degrees
                                      of lag at 0.25 Hz)
    damping_Nm_s            N·m·s/rad 3 (estimate)
    max_torque_Nm           N·m       15: the most a hand puts on the rim
                                      (as steer-sil's eps driver)
    ======================  ========  ==========================================
    """

    stiffness_Nm_rad: float = 60.0
    damping_Nm_s: float = 3.0
    max_torque_Nm: float = 15.0

    def __post_init__(self) -> None:
        _positive(self, "stiffness_Nm_rad", "max_torque_Nm")
        _non_negative(self)


@dataclass(frozen=True, slots=True)
class PlantParams:
    """All of the plant."""

    column: ColumnParams = ColumnParams()
    motor: MotorParams = MotorParams()
    drive: DriveParams = DriveParams()
    driver: DriverParams = DriverParams()


class State(NamedTuple):
    """Plant state (SI units)."""

    wheel_angle_rad: float
    wheel_speed_rad_s: float
    column_angle_rad: float
    column_speed_rad_s: float
    current_A: float
    integrator_V: float


class Inputs(NamedTuple):
    """Inputs held over a step: the driver's reference and the drive's command."""

    ref_angle_rad: float
    ref_speed_rad_s: float
    current_ref_A: float
    enabled: bool


def hand_torque(x: State, p: PlantParams) -> float:
    """Torsion-bar torque M_H, N·m."""
    c = p.column
    return c.torsion_bar_Nm_rad * (x.wheel_angle_rad - x.column_angle_rad)


def _voltage(x: State, u: Inputs, p: PlantParams) -> tuple[float, bool]:
    """Bridge voltage and whether it is clamped."""
    if not u.enabled:
        return 0.0, True
    v = p.drive.kp_V_A * (u.current_ref_A - x.current_A) + x.integrator_V
    vmax = p.motor.battery_V
    if v > vmax:
        return vmax, True
    if v < -vmax:
        return -vmax, True
    return v, False


def derivatives(t: float, x: State, u: Inputs, p: PlantParams) -> State:
    """dx/dt (python-control's ``f(t, x, u, p)``)."""
    c, m, d, dr = p.column, p.motor, p.drive, p.driver
    th_sw, w_sw, th_c, w_c, i, _ = x
    twist = th_sw - th_c
    t_tb = c.torsion_bar_Nm_rad * twist + c.torsion_bar_damping * (w_sw - w_c)
    t_d = dr.stiffness_Nm_rad * (u.ref_angle_rad - th_sw) + dr.damping_Nm_s * (
        u.ref_speed_rad_s - w_sw)
    t_d = min(max(t_d, -dr.max_torque_Nm), dr.max_torque_Nm)
    t_load = c.load_stiffness_Nm_rad * th_c + c.bore_torque_Nm * math.tanh(
        w_c / c.bore_speed_rad_s)
    n = m.gear_ratio
    j_eq = c.column_inertia_kg_m2 + n * n * m.rotor_inertia_kg_m2
    v, clamped = _voltage(x, u, p)
    if u.enabled:
        di = (v - m.resistance_ohm * i - m.torque_constant_Nm_A * n * w_c) / m.inductance_H
    else:  # bridge off: the current decays through the freewheeling path (ideal)
        di = -i * m.resistance_ohm / m.inductance_H
    dz = 0.0 if clamped else d.ki_V_As * (u.current_ref_A - i)
    return State(
        w_sw,
        (t_d - t_tb - c.wheel_damping_Nm_s * w_sw) / c.wheel_inertia_kg_m2,
        w_c,
        (t_tb + n * m.torque_constant_Nm_A * i - c.column_damping_Nm_s * w_c - t_load) / j_eq,
        di,
        dz,
    )


def rk4_step(t: float, x: State, u: Inputs, h: float, p: PlantParams) -> State:
    """One classical Runge-Kutta step of length ``h`` (s) with ``u`` held.

    >>> x = State(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    >>> rk4_step(0.0, x, Inputs(0.0, 0.0, 0.0, False), 1e-4, PlantParams()) == x
    True
    """
    k1 = derivatives(t, x, u, p)
    k2 = derivatives(t + 0.5 * h, State(*(a + 0.5 * h * b for a, b in zip(x, k1))), u, p)
    k3 = derivatives(t + 0.5 * h, State(*(a + 0.5 * h * b for a, b in zip(x, k2))), u, p)
    k4 = derivatives(t + h, State(*(a + h * b for a, b in zip(x, k3))), u, p)
    return State(*(a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                   for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)))

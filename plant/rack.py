"""Steering mechanics of a double-pinion EPS: wheel, torsion bar, rack, servo gear.

Paper 000, Fig. 1 ("electromechanical steering system with double pinions"): the
steering wheel drives the steering pinion through the torsion bar; the servo
motor drives a second (servo) pinion on the same rack through the servo gear.
The torsion-bar twist torque is what the torque sensor measures (hand torque
M_H). The rotor is rigidly geared to the rack, so the rack equation carries the
rotor inertia reflected through the servo gear.

Coordinates: steering-wheel angle θ_sw (rad), rack travel x (m, positive turns
the wheels to the left, as a positive steering-wheel angle does). Equations::

    M_H   = k_tb (θ_sw − x/r_1) + d_tb (ω_sw − v/r_1)
    J_sw ω_sw' = M_drv − M_H − d_sw ω_sw
    m_eq v'    = M_H/r_1 + F_servo − F_fric(v) − F_stop(x) − F_load
    m_eq       = m_rack + J_rotor (i_g/r_2)²
    F_servo    = (i_g/r_2) η^{tanh(P/P_ε)} m_E,  P = m_E ω_rm (motor power)
    F_fric     = F_c tanh(v/v_s) + c_v v        (smoothed Coulomb + viscous)
    F_stop     = k_s (|x| − x_max)⁺ sign x + d_s v [|x| > x_max]

The servo-gear efficiency η applies in the power-flow direction (motor driving:
η; rack back-driving the motor: 1/η), blended smoothly over |P| ≈ P_ε.

Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["PASSENGER_CAR_RACK", "RackParams", "rack_forces"]


@dataclass(frozen=True, slots=True)
class RackParams:
    """Parameters of the steering column, torsion bar, rack and servo gear (SI).

    Parameters
    ----------
    J_sw_kgm2 : float
        Steering wheel (and upper column) inertia (kg·m²).
    d_sw_Nms : float
        Column bearing viscous damping (N·m·s/rad).
    k_tb_Nm_rad, d_tb_Nms : float
        Torsion-bar stiffness (N·m/rad) and damping (N·m·s/rad).
    r_steer_pinion_m, r_servo_pinion_m : float
        Pitch radii of the steering pinion r_1 and servo pinion r_2 (m).
    servo_ratio : float
        Servo gear ratio i_g = ω_rotor / ω_servo_pinion (–).
    servo_efficiency : float
        Servo gear efficiency η in (0, 1] (–).
    m_rack_kg : float
        Rack mass including the reduced mass of tie rods and wheels (kg).
    F_coulomb_N, v_stribeck_m_s, c_viscous_Ns_m : float
        Smoothed Coulomb friction level (N), its smoothing velocity (m/s) and
        viscous rack friction (N·s/m).
    x_stop_m, k_stop_N_m, d_stop_Ns_m : float
        Rack travel to the end stops (m), stop stiffness (N/m) and damping.
    P_eps_W : float
        Power scale of the efficiency direction blend (W).
    """

    J_sw_kgm2: float
    d_sw_Nms: float
    k_tb_Nm_rad: float
    d_tb_Nms: float
    r_steer_pinion_m: float
    r_servo_pinion_m: float
    servo_ratio: float
    servo_efficiency: float
    m_rack_kg: float
    F_coulomb_N: float
    v_stribeck_m_s: float
    c_viscous_Ns_m: float
    x_stop_m: float
    k_stop_N_m: float
    d_stop_Ns_m: float
    P_eps_W: float = 1.0

    def __post_init__(self) -> None:
        positive = (
            "J_sw_kgm2", "k_tb_Nm_rad", "r_steer_pinion_m", "r_servo_pinion_m", "servo_ratio",
            "m_rack_kg", "v_stribeck_m_s", "x_stop_m", "k_stop_N_m", "P_eps_W",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"RackParams.{name} must be a finite value > 0, got {value!r}")
        for name in ("d_sw_Nms", "d_tb_Nms", "F_coulomb_N", "c_viscous_Ns_m", "d_stop_Ns_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"RackParams.{name} must be a finite value >= 0, got {value!r}")
        if not (0.0 < self.servo_efficiency <= 1.0):
            raise ValueError(
                f"RackParams.servo_efficiency must be in (0, 1], got {self.servo_efficiency!r}"
            )

    def equivalent_mass_kg(self, J_rotor_kgm2: float) -> float:
        """Rack mass plus the rotor inertia reflected through the servo gear (kg)."""
        k = self.servo_ratio / self.r_servo_pinion_m
        return self.m_rack_kg + J_rotor_kgm2 * k * k

    @property
    def rotor_to_wheel_ratio(self) -> float:
        """i = θ_sw/θ_rotor at zero twist = r_2/(i_g r_1) (paper 000: m*_E = i M*_E)."""
        return self.r_servo_pinion_m / (self.servo_ratio * self.r_steer_pinion_m)


PASSENGER_CAR_RACK = RackParams(
    J_sw_kgm2=0.04,  # sourced: Parmar & Hung EPS model (docs/model-reference.md)
    d_sw_Nms=0.05,  # estimate: column bearings
    # estimate: 2 N·m/deg, the middle of 1.5–2.5 N·m/deg (docs/model-reference.md)
    k_tb_Nm_rad=2.0 * 180.0 / math.pi,
    d_tb_Nms=0.05,  # estimate: torsion-bar material damping
    r_steer_pinion_m=7.1e-3,  # estimate: docs/model-reference.md ≈7.1 mm (c-factor 44.6 mm/rev)
    r_servo_pinion_m=7.1e-3,  # estimate: same pinion on the servo side
    servo_ratio=20.0,  # estimate: docs/model-reference.md ≈20:1
    servo_efficiency=0.9,  # estimate: worm/belt servo gear efficiency
    m_rack_kg=32.0,  # sourced: Parmar & Hung, rack + reduced wheel mass (docs/model-reference.md)
    F_coulomb_N=400.0,  # estimate: docs/model-reference.md 200–600 N
    v_stribeck_m_s=1e-3,  # estimate: smoothing of the Coulomb law
    c_viscous_Ns_m=800.0,  # estimate: rack seals and ball joints
    x_stop_m=0.075,  # estimate: ±75 mm rack travel of a compact car
    k_stop_N_m=5e6,  # estimate: rubber-buffered end stop
    d_stop_Ns_m=2e4,  # estimate
)
"""Compact-car double-pinion rack (values per docs/model-reference.md, cited per field)."""


def rack_forces(
    x: float, v: float, m_E: float, omega_rm: float, p: RackParams
) -> tuple[float, float, float]:
    """Servo, friction and end-stop forces on the rack (N).

    Returns
    -------
    tuple of float
        ``(F_servo, F_fric, F_stop)``; the rack equation uses
        ``+F_servo − F_fric − F_stop``.
    """
    power = m_E * omega_rm
    eff = p.servo_efficiency ** math.tanh(power / p.P_eps_W)
    f_servo = p.servo_ratio / p.r_servo_pinion_m * eff * m_E
    f_fric = p.F_coulomb_N * math.tanh(v / p.v_stribeck_m_s) + p.c_viscous_Ns_m * v
    over = abs(x) - p.x_stop_m
    if over > 0.0:
        f_stop = math.copysign(p.k_stop_N_m * over, x) + p.d_stop_Ns_m * v
    else:
        f_stop = 0.0
    return f_servo, f_fric, f_stop

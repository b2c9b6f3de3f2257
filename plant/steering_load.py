"""Rack force from the road while rolling, blended with the parking (bore) load.

Kingpin moment of the front axle (single track: the axle side force, shared by
the two wheels, each with the same trails; the sum is the axle value)::

    M_kp = M_z − t_c F_y − F_z r_s sin σ_k sin δ
    F_rack = −M_kp / l_arm

* ``M_z = −t_p F_y``: the tyre's self-aligning torque from the pneumatic trail
  (:func:`steer_sil.plant.tyre.aligning_torque`, via
  :func:`steer_sil.plant.vehicle.front_axle_forces`);
* ``−t_c F_y``: the side force acting the mechanical (caster) trail t_c behind
  the point where the kingpin axis meets the ground;
* ``−F_z r_s sin σ_k sin δ``: the lifting moment of the kingpin inclination σ_k
  with the lateral offset r_s (scrub radius) at the ground (Gillespie,
  *Fundamentals of Vehicle Dynamics*, SAE 1992, ch. 8, "vertical force
  moment"; the caster part of that moment cancels between the two wheels of a
  symmetric axle and is left out, as are the moments of F_x about the scrub
  radius, which cancel likewise, and the tyre's own lateral/longitudinal
  compliance and camber torques). It is small: ≈ 1 N·m at δ = 3°.

Signs: the moments are about the upward axis (positive turns the wheels to the
left); the rack load ``F_rack`` has the sign of :mod:`steer_sil.plant.eps`'s ``F_load``:
positive resists positive rack travel (wheels to the left). In a steady left
turn F_y > 0, M_kp < 0 (it centres the wheels) and F_rack > 0.

Below :attr:`SteeringGeometryParams.blend_speed_m_s` the parking model of
:mod:`steer_sil.plant.tyre` takes over: ``F = w F_bore + (1 − w) F_rolling`` with a C¹
smoothstep weight w(v) that is exactly 1 at standstill and exactly 0 from the
blend speed up, so the load is continuous as the car starts or stops.

Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from steer_sil.plant.checks import Range, check_ranges

__all__ = [
    "PASSENGER_CAR_STEERING",
    "SteeringGeometryParams",
    "blend_weight",
    "kingpin_moment",
    "rack_load",
    "rolling_rack_force",
]


@dataclass(frozen=True, slots=True)
class SteeringGeometryParams:
    """Front-axle steering geometry for the rolling steering load (SI units).

    Parameters
    ----------
    caster_trail_m : float
        Mechanical (caster) trail t_c at the ground (m), in [−0.05, 0.1].
    kingpin_inclination_rad : float
        Kingpin (steering-axis) inclination σ_k (rad), in [0, 0.5].
    scrub_radius_m : float
        Lateral offset r_s of the kingpin axis from the contact centre at the
        ground (m), in [−0.1, 0.1]; positive: axis inboard of the contact centre.
    steering_arm_m : float
        Lever from the rack (tie rod) to the kingpin axis (m), in [0.01, 1];
        as :attr:`steer_sil.plant.eps.EpsPlantParams.steering_arm_m`, δ = x_rack/l_arm.
    blend_speed_m_s : float
        Speed from which the rolling load alone acts (m/s), in (0, 20]; below it
        the parking (bore) load is blended in, alone at standstill.
    """

    caster_trail_m: float = 0.025
    kingpin_inclination_rad: float = math.radians(13.0)
    scrub_radius_m: float = 0.010
    steering_arm_m: float = 15.6 * 7.1e-3
    blend_speed_m_s: float = 1.5
    _lift: float = field(init=False, repr=False, compare=False)
    _inv_arm: float = field(init=False, repr=False, compare=False)
    _inv_vb: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ranges: tuple[Range, ...] = (
            ("caster_trail_m", -0.05, 0.1, True, " m"),
            ("kingpin_inclination_rad", 0.0, 0.5, True, " rad"),
            ("scrub_radius_m", -0.1, 0.1, True, " m"),
            ("steering_arm_m", 0.01, 1.0, True, " m"),
            ("blend_speed_m_s", 0.0, 20.0, False, " m/s"),
        )
        check_ranges(self, ranges)
        object.__setattr__(
            self, "_lift", self.scrub_radius_m * math.sin(self.kingpin_inclination_rad)
        )
        object.__setattr__(self, "_inv_arm", 1.0 / self.steering_arm_m)
        object.__setattr__(self, "_inv_vb", 1.0 / self.blend_speed_m_s)


PASSENGER_CAR_STEERING = SteeringGeometryParams(
    caster_trail_m=0.025,  # estimate: compact-car McPherson axle, 20–30 mm
    kingpin_inclination_rad=math.radians(13.0),  # estimate: McPherson strut, 12–15°
    scrub_radius_m=0.010,  # estimate: small positive scrub radius
    # derived: steering ratio 15.6 × pinion 7.1 mm (docs/model-reference.md)
    steering_arm_m=15.6 * 7.1e-3,
    blend_speed_m_s=1.5,  # estimate: tyre fully rolling after ≈ 3 relaxation lengths
)
"""Compact-car front axle (estimates, cited per field; lever as steer_sil.plant.eps)."""


def kingpin_moment(
    Fy_front_N: float,
    Mz_front_Nm: float,
    Fz_front_N: float,
    delta_rad: float,
    p: SteeringGeometryParams,
) -> float:
    """Total kingpin moment of the front axle about the upward axis (N·m).

    ``M_kp = M_z − t_c F_y − F_z r_s sin σ_k sin δ``; negative in a left turn.
    """
    return (
        Mz_front_Nm
        - p.caster_trail_m * Fy_front_N
        - Fz_front_N * p._lift * math.sin(delta_rad)
    )


def rolling_rack_force(
    Fy_front_N: float,
    Mz_front_Nm: float,
    Fz_front_N: float,
    delta_rad: float,
    p: SteeringGeometryParams,
) -> float:
    """Rack (tie-rod) load from the rolling tyres, F_rack = −M_kp / l_arm (N).

    Parameters
    ----------
    Fy_front_N, Mz_front_Nm, Fz_front_N : float
        Front-axle side force (N), aligning torque (N·m) and load (N), as
        returned by :func:`steer_sil.plant.vehicle.front_axle_forces`.
    delta_rad : float
        Front steer angle δ (rad, positive = left).
    p : SteeringGeometryParams
        Geometry.

    Returns
    -------
    float
        Rack load (N); positive resists positive (leftward) rack travel.

    Notes
    -----
    ≈ 0.2 µs per call (CPython 3.11, timeit on the build host).

    Examples
    --------
    >>> round(rolling_rack_force(3000.0, -90.0, 8900.0, 0.0, PASSENGER_CAR_STEERING))
    1490
    """
    return -kingpin_moment(Fy_front_N, Mz_front_Nm, Fz_front_N, delta_rad, p) * p._inv_arm


def blend_weight(v_x: float, p: SteeringGeometryParams) -> float:
    """Weight of the parking load: 1 at v = 0, 0 for |v| ≥ v_blend, C¹ smoothstep (–).

    ``w = 1 − s²(3 − 2s)``, ``s = |v_x|/v_blend``; max |dw/dv| = 1.5/v_blend.
    ≈ 0.09 µs per call.

    Examples
    --------
    >>> blend_weight(0.0, PASSENGER_CAR_STEERING), blend_weight(2.0, PASSENGER_CAR_STEERING)
    (1.0, 0.0)
    >>> blend_weight(0.75, PASSENGER_CAR_STEERING)
    0.5
    """
    s = abs(v_x) * p._inv_vb
    if s >= 1.0:
        return 0.0
    return 1.0 - s * s * (3.0 - 2.0 * s)


def rack_load(
    v_x: float, F_bore_N: float, F_rolling_N: float, p: SteeringGeometryParams
) -> float:
    """Rack load blended between parking and rolling: w F_bore + (1 − w) F_rolling (N).

    Exactly ``F_bore_N`` at standstill and exactly ``F_rolling_N`` from
    ``blend_speed_m_s`` up; continuous (C¹ in v) in between. ≈ 0.14 µs per call.
    """
    w = blend_weight(v_x, p)
    if w == 0.0:
        return F_rolling_N
    if w == 1.0:
        return F_bore_N
    return w * F_bore_N + (1.0 - w) * F_rolling_N

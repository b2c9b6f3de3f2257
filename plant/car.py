"""The moving car around the EPS: vehicle, driver and the steering load from the road.

Paper 000 puts the steering system into a full vehicle driven by its driver
model. Here the pieces are:

* :mod:`steer_sil.plant.vehicle` — nonlinear single-track model with Magic-Formula
  tyres and relaxation lengths (VW Touran preset);
* :mod:`steer_sil.plant.driver` — the preview trace controller (eqs 3–5) that sets the
  steering-wheel angle Θ_s the driver's hand then tracks (the torque-limited
  PD arm of the EPS plant, which produces the hand torque through the torsion
  bar), and the speed controller M_A = k_A(v_soll − v_x) (eq. 6);
* :mod:`steer_sil.plant.steering_load` — the rack force from the aligning moments
  (pneumatic + caster trail, kingpin geometry), blended continuously with the
  parking (bore) torque of :mod:`steer_sil.plant.tyre` as the speed falls to zero.

Coupling (a co-simulation with the 1 ms tick as macro step): at tick k the
EPS plant takes the road load and the hand's target from the car state at
t_k and integrates the steering and motor over the tick with them held; the
car is then integrated over the same tick (RK4, one step) with the mean front
steer angle of the tick, δ = x_rack/steering_arm. The car's time constants
(relaxation |v|/σ ≈ 44 1/s at 80 km/h, the driver's t_Θ = 0.1 s) are long
against 1 ms.

Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from steer_sil.plant import driver as drv
from steer_sil.plant import steering_load as sl
from steer_sil.plant import vehicle as vh
from steer_sil.plant.track import TargetTrace

__all__ = ["CarParams", "HeldAngle", "MovingCar"]


@dataclass(frozen=True, slots=True)
class CarParams:
    """Vehicle, steering geometry, driver and speed controller.

    Parameters
    ----------
    vehicle : VehicleParams
    geometry : SteeringGeometryParams
    driver : PreviewDriverParams
    speed_gain_Nm_s_m : float
        k_A of eq. 6: drive torque per m/s of speed error (N·m·s/m).
    max_drive_Nm, max_brake_Nm : float
        Limits of the wheel drive and brake torque (N·m).
    """

    vehicle: vh.VehicleParams = vh.TOURAN
    geometry: sl.SteeringGeometryParams = sl.PASSENGER_CAR_STEERING
    driver: drv.PreviewDriverParams = drv.COMPACT_CAR_PREVIEW
    speed_gain_Nm_s_m: float = 600.0  # estimate: ≈ 0.2 g per 5 km/h of error at r = 0.31 m
    max_drive_Nm: float = 2500.0  # estimate: 1.9 TDI/1.4 TSI in a low gear at the wheels
    max_brake_Nm: float = 6000.0  # estimate

    def __post_init__(self) -> None:
        for name in ("speed_gain_Nm_s_m", "max_drive_Nm", "max_brake_Nm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"CarParams.{name} must be a finite value >= 0, got {value!r}")


@dataclass(slots=True)
class HeldAngle:
    """Steering-wheel angle target held over a tick with its rate (first-order hold).

    Called by the plant's integrator as an :class:`steer_sil.plant.driver.AngleReference`:
    ``θ(t) = θ_k + ω_k (t − t_k)``.
    """

    t_k: float = 0.0
    theta_k: float = 0.0
    rate_k: float = 0.0

    def __call__(self, t: float) -> tuple[float, float]:
        return self.theta_k + self.rate_k * (t - self.t_k), self.rate_k


@dataclass
class MovingCar:
    """A car driven by the preview driver along ``trace``.

    Parameters
    ----------
    params : CarParams
    trace : TargetTrace
        The target trace (world frame; the car starts at its beginning,
        heading along it).
    target_speed_m_s : float
        v_soll of the speed controller (m/s).
    initial_speed_m_s : float
        Speed at t = 0 (m/s).
    """

    params: CarParams
    trace: TargetTrace
    target_speed_m_s: float
    initial_speed_m_s: float = 0.0
    state: vh.VehicleState = field(init=False)
    driver: drv.PreviewDriver = field(init=False)
    hand_target: HeldAngle = field(default_factory=HeldAngle)
    drive_torque_Nm: float = 0.0
    lateral_accel_m_s2: float = 0.0
    steer_angle_rad: float = 0.0

    def __post_init__(self) -> None:
        x0, y0 = self.trace.point(0.0)
        psi0 = self.trace.heading(0.0)
        self.state = vh.VehicleState(x0, y0, psi0, self.initial_speed_m_s, 0.0, 0.0, 0.0, 0.0)
        self.driver = drv.PreviewDriver(self.trace, self.params.driver)
        self._kf = vh.kernel_functions(self.params.vehicle)

    @property
    def speed_m_s(self) -> float:
        """Longitudinal speed v_x (m/s)."""
        return self.state.vx_m_s

    @property
    def driver_state(self) -> drv.DriverState:
        """The preview driver's (s, d, Θ_s)."""
        return self.driver.state

    def road_load(self, delta_rad: float) -> tuple[float, float]:
        """``(w_bore, F_road)`` for the coming tick: bore weight (–) and rolling rack force (N)."""
        p = self.params
        fy, mz, fz = vh.front_axle_forces(self.state, delta_rad, p.vehicle, self.fx_N())
        f_roll = sl.rolling_rack_force(fy, mz, fz, delta_rad, p.geometry)
        return sl.blend_weight(self.state.vx_m_s, p.geometry), f_roll

    def fx_N(self) -> float:
        """Longitudinal tyre force from the speed controller (N)."""
        return self.drive_torque_Nm / self.params.vehicle.wheel_radius_m

    def begin_tick(self, t_s: float, dt_s: float) -> None:
        """Set the hand's target for the tick starting at ``t_s`` (first-order hold)."""
        theta = self.driver.state.theta_s_rad
        h = self.hand_target
        h.rate_k = (theta - h.theta_k) / dt_s if t_s > 0.0 else 0.0
        h.theta_k = theta
        h.t_k = t_s

    def step(self, dt_s: float, delta_rad: float) -> None:
        """Advance vehicle and driver over one tick with the steer angle ``delta_rad`` held."""
        p = self.params
        s = self.state
        self.drive_torque_Nm = drv.speed_control(
            s.vx_m_s, self.target_speed_m_s, p.speed_gain_Nm_s_m,
            max_drive_Nm=p.max_drive_Nm, max_brake_Nm=p.max_brake_Nm,
        )
        fx = self.fx_N()
        # vh.step and vh.derivative as generated (the same arithmetic, see kernel_functions)
        kf = self._kf
        u = (delta_rad, fx)
        nxt = vh.VehicleState(*kf.tick(0.0, dt_s, 1, s, u))
        self.lateral_accel_m_s2 = kf.aux(0.0, nxt, u)[0] + nxt.vx_m_s * nxt.r_rad_s  # v̇_y + v_x r
        self.state = nxt
        self.steer_angle_rad = delta_rad
        c, sn = math.cos(nxt.psi_rad), math.sin(nxt.psi_rad)
        vxw = nxt.vx_m_s * c - nxt.vy_m_s * sn
        vyw = nxt.vx_m_s * sn + nxt.vy_m_s * c
        self.driver.step(dt_s, nxt.x_m, nxt.y_m, nxt.psi_rad, vxw, vyw)

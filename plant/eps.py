"""The passenger-car EPS plant: mechanics + induction servo motor + inverter.

Composes the subsystem models (constructor injection, as gym-electric-motor's
``SCMLSystem``): :mod:`steer_sil.plant.rack` (steering wheel, torsion bar, double-pinion
rack, servo gear), :mod:`steer_sil.plant.tyre` (parking torque of the two front wheels),
:mod:`steer_sil.plant.induction_machine` (q–d–0 machine, paper 000 eqs 13–16),
:mod:`steer_sil.plant.inverter` (average-value inverter with PI current regulation) and
:mod:`steer_sil.plant.driver` (the hand that tracks a prescribed steering-wheel angle).

State vector ``x`` (indices in :data:`IDX`)::

    θ_sw ω_sw  x_rack v_rack  z_tyre  Ψ_qs Ψ_ds Ψ_qr Ψ_dr  z_q z_d
    rad  rad/s m      m/s     rad     Wb   Wb   Wb   Wb    V   V

The machine and regulator states live in the inverter's field frame, which
rotates at the commanded ω*_e; the frame angle itself is kept outside the ODE
(:attr:`EpsPlant.field_angle_rad`). When a new command carries a field angle
that differs from the extrapolated one, the electrical state is re-expressed
in the new frame (:func:`steer_sil.plant.induction_machine.rotate_frame`): the physical
(stationary) quantities stay continuous.

Integration: classical fixed-step RK4 over the whole state with
``substeps`` steps per 1 ms tick (commands held constant over the tick: zero
order hold, like a real inverter between command frames). The tests check it
against ``scipy.integrate.solve_ivp`` (Radau) with the same right-hand side
:func:`rhs`.

Two forms of the right-hand side: :func:`_eval` composes the subsystem
functions (readable; the reference that Radau integrates), and the kernel
statements :data:`_BODY` (+ :data:`steer_sil.plant.inverter.DRIVE_BODY`) are the same
equations with the parameters as literals, from which :mod:`steer_sil.plant.kernel`
generates the loop's whole RK4 tick (the state in locals, no call per stage).
The tests hold the generated functions to :func:`_eval`, and the tick to
:func:`steer_sil.plant.integrate.rk4_steps` bit for bit.

Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from steer_sil.plant import driver as drv
from steer_sil.plant import induction_machine as im
from steer_sil.plant import inverter as inv
from steer_sil.plant import rack as rk
from steer_sil.plant import tyre as ty
from steer_sil.plant.car import MovingCar
from steer_sil.plant.drive import EpsSensors, InverterDrivePlant, drive_rhs
from steer_sil.plant.kernel import Kernel, compile_kernel, fast_callable, merge_consts

__all__ = [
    "IDX",
    "EpsCommand",
    "EpsPlant",
    "EpsPlantParams",
    "EpsSensors",
    "EpsTruth",
    "InverterState",
    "rhs",
]

TWO_PI = 2.0 * math.pi


class _Idx(NamedTuple):
    th_sw: int = 0
    w_sw: int = 1
    x: int = 2
    v: int = 3
    z: int = 4
    psi_qs: int = 5
    psi_ds: int = 6
    psi_qr: int = 7
    psi_dr: int = 8
    zq: int = 9
    zd: int = 10


IDX = _Idx()
"""Named indices of the plant state vector."""

Held = tuple[float, float, float, bool, float, float]
"""Inputs held over one tick (zero-order hold): ``(i*_ds A, i*_qs A, ω_frame rad/s,
bridge enabled, w_bore, F_road N)``. ``w_bore`` ∈ [0, 1] weighs the parking
(bore) torque of the tyres against the rolling load ``F_road`` from the
vehicle (steer_sil.plant.steering_load): rack load = w·F_bore + (1 − w)·F_road."""
N_STATES = 11


InverterState = inv.InverterState
"""Re-exported from :mod:`steer_sil.plant.inverter`."""


@dataclass(frozen=True, slots=True)
class EpsPlantParams:
    """All parameters of the EPS plant.

    Parameters
    ----------
    machine, inverter, rack, bore, hand
        Subsystem parameter sets.
    steering_arm_m : float
        Lever from the rack (tie rod) to the kingpin axis (m); the wheel steer
        angle is δ = x/steering_arm_m. The preset gives an overall steering
        ratio θ_sw/δ = steering_arm/r_1 ≈ 15.6 (REFERENCE.md, VW Touran).
    n_steered_wheels : int
        Number of steered wheels carrying the parking torque (2).
    """

    machine: im.MachineParams = im.EPS_12V
    inverter: inv.InverterParams = inv.EPS_12V_INVERTER
    rack: rk.RackParams = rk.PASSENGER_CAR_RACK
    bore: ty.BoreTorqueParams = ty.PASSENGER_CAR_BORE
    hand: drv.HandParams = drv.DEFAULT_HAND
    steering_arm_m: float = 15.6 * 7.1e-3  # derived: steering ratio 15.6 (REFERENCE.md)
    n_steered_wheels: int = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.steering_arm_m) and 0.01 <= self.steering_arm_m <= 1.0):
            raise ValueError(
                f"EpsPlantParams.steering_arm_m must be in [0.01, 1] m, got {self.steering_arm_m!r}"
            )
        if self.n_steered_wheels not in (1, 2):
            raise ValueError(
                f"EpsPlantParams.n_steered_wheels must be 1 or 2, got {self.n_steered_wheels!r}"
            )


@dataclass(frozen=True, slots=True)
class EpsCommand:
    """Motor command as realised by the inverter (from ``ECU_MotorCmd``).

    Units: A (peak, field frame), rad (electrical field angle), rad/s.
    """

    ids_ref_A: float
    iqs_ref_A: float
    field_angle_rad: float
    field_speed_rad_s: float
    enable: bool


class EpsTruth(NamedTuple):
    """Internal plant quantities at a tick, for the plant-truth CSV (SI units)."""

    t_s: float
    steering_wheel_angle_rad: float
    steering_wheel_speed_rad_s: float
    steering_wheel_ref_rad: float
    driver_torque_Nm: float
    hand_torque_Nm: float
    rack_position_m: float
    rack_speed_m_s: float
    tyre_twist_rad: float
    rack_load_N: float
    rotor_speed_rad_s: float
    air_gap_torque_Nm: float
    i_qs_A: float
    i_ds_A: float
    i_qr_A: float
    i_dr_A: float
    psi_qr_Wb: float
    psi_dr_Wb: float
    rotor_flux_Wb: float
    u_qs_V: float
    u_ds_V: float
    voltage_limited: int
    ids_ref_A: float
    iqs_ref_A: float
    field_speed_rad_s: float
    inverter_state: int
    bore_weight: float = 1.0
    road_force_N: float = 0.0
    veh_x_m: float = 0.0
    veh_y_m: float = 0.0
    veh_psi_rad: float = 0.0
    veh_vx_m_s: float = 0.0
    veh_vy_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    lateral_accel_m_s2: float = 0.0
    steer_angle_rad: float = 0.0
    driver_offset_m: float = 0.0
    driver_theta_s_rad: float = 0.0
    drive_torque_Nm: float = 0.0
    inverter_fault_bits: int = 0


class _Const(NamedTuple):
    """Scalars used by :func:`rhs`, precomputed once per parameter set."""

    m: im.MachineParams
    gains: inv.PiGains
    u_max: float
    rack: rk.RackParams
    bore: ty.BoreTorqueParams
    hand: drv.HandParams
    m_eq: float
    k_rotor: float  # ω_rm = k_rotor · v_rack
    inv_arm: float
    n_wheels: int


def _constants(p: EpsPlantParams) -> _Const:
    return _Const(
        m=p.machine,
        gains=inv.pi_gains(p.inverter, p.machine),
        u_max=p.inverter.u_max_V,
        rack=p.rack,
        bore=p.bore,
        hand=p.hand,
        m_eq=p.rack.equivalent_mass_kg(p.machine.J_kgm2),
        k_rotor=p.rack.servo_ratio / p.rack.r_servo_pinion_m,
        inv_arm=1.0 / p.steering_arm_m,
        n_wheels=p.n_steered_wheels,
    )


class _Aux(NamedTuple):
    hand_torque: float
    driver_torque: float
    theta_ref: float
    rack_load: float
    m_E: float
    i_qs: float
    i_ds: float
    i_qr: float
    i_dr: float
    u_q: float
    u_d: float
    limited: bool


def _eval(
    t: float,
    x: Sequence[float],
    cmd: Held,
    ref: drv.AngleReference,
    c: _Const,
) -> tuple[list[float], _Aux]:
    th_sw, w_sw, xr, vr, z, psi_qs, psi_ds, psi_qr, psi_dr, zq, zd = x
    ids_ref, iqs_ref, omega, enabled, w_bore, f_road = cmd
    rp = c.rack
    m = c.m

    # driver and torsion bar
    th_ref, w_ref = ref(t)
    m_drv = drv.hand_torque(th_ref, w_ref, th_sw, w_sw, c.hand)
    inv_r1 = 1.0 / rp.r_steer_pinion_m
    m_h = rp.k_tb_Nm_rad * (th_sw - xr * inv_r1) + rp.d_tb_Nms * (w_sw - vr * inv_r1)

    # tyres: steer angle and rate of the wheels
    d_rate = vr * c.inv_arm
    dz = ty.twist_rate(z, d_rate, c.bore)
    m_tyre = ty.bore_torque(z, dz, c.bore)
    f_load = w_bore * c.n_wheels * m_tyre * c.inv_arm + (1.0 - w_bore) * f_road

    # machine + inverter
    omega_rm = c.k_rotor * vr
    omega_r = m.pole_pairs * omega_rm
    d_psi, dzq, dzd, m_e, (i_qs, i_ds, i_qr, i_dr), u_q, u_d, limited = drive_rhs(
        (psi_qs, psi_ds, psi_qr, psi_dr), zq, zd, ids_ref, iqs_ref, omega, omega_r, enabled,
        m, c.gains, c.u_max,
    )

    f_servo, f_fric, f_stop = rk.rack_forces(xr, vr, m_e, omega_rm, rp)
    dx = [
        w_sw,
        (m_drv - m_h - rp.d_sw_Nms * w_sw) / rp.J_sw_kgm2,
        vr,
        (m_h * inv_r1 + f_servo - f_fric - f_stop - f_load) / c.m_eq,
        dz,
        d_psi[0],
        d_psi[1],
        d_psi[2],
        d_psi[3],
        dzq,
        dzd,
    ]
    aux = _Aux(m_h, m_drv, th_ref, f_load, m_e, i_qs, i_ds, i_qr, i_dr, u_q, u_d, limited)
    return dx, aux


_BODY = """
m_drv = kpd * (th_ref - th_sw) + kdd * (w_ref - w_sw)
if m_drv > mlim:
    m_drv = mlim
elif m_drv < -mlim:
    m_drv = -mlim
m_h = k_tb * (th_sw - xr * inv_r1) + d_tb * (w_sw - vr * inv_r1)
# tyre twist (steer_sil.plant.tyre.twist_rate / bore_torque)
d_rate = vr * inv_arm
{twist}
f_load = w_load * (copysign(mt, z) + dtyre * dz) + f_roll
omega_rm = k_rotor * vr
omega_r = pp * omega_rm
{drive}
# rack forces (steer_sil.plant.rack.rack_forces)
f_servo = k_servo * exp(ln_eff * tanh(m_e * omega_rm * inv_P)) * m_e
f_fric = Fc * tanh(vr * inv_vs) + cv * vr
over = (xr if xr >= 0.0 else -xr) - x_stop
f_stop = copysign(k_stop * over, xr) + d_stop * vr if over > 0.0 else 0.0
"""
"""Kernel statements of :func:`_eval` (:mod:`steer_sil.plant.kernel`); ``{drive}`` is
:data:`steer_sil.plant.inverter.DRIVE_BODY`, ``{twist}``
:func:`steer_sil.plant.tyre.twist_kernel`."""

_PRELUDE = """
w_load = w_bore * load_k
f_roll = (1.0 - w_bore) * f_road
"""

_STATES = ("th_sw", "w_sw", "xr", "vr", "z", "psi_qs", "psi_ds", "psi_qr", "psi_dr", "zq", "zd")
_DERIVATIVES = (
    "w_sw", "(m_drv - m_h - d_sw * w_sw) * inv_J", "vr",
    "(m_h * inv_r1 + f_servo - f_fric - f_stop - f_load) * inv_meq", "dz",
    "d_psi_qs", "d_psi_ds", "d_psi_qr", "d_psi_dr", "d_zq", "d_zd",
)
_AUX = ("m_h", "m_drv", "th_ref", "f_load", "m_e", "i_qs", "i_ds", "i_qr", "i_dr", "uq", "ud",
        "limited")
"""The kernel's names of the :class:`_Aux` fields, in their order."""


def _kernel(c: _Const, ref: drv.AngleReference) -> Kernel:
    """The right-hand side of :func:`_eval` as a :class:`steer_sil.plant.kernel.Kernel`.

    Every subsystem function of :func:`_eval` is expanded with its parameters as
    constants; the tests hold the generated functions to :func:`_eval`.
    """
    rp, bp, hp = c.rack, c.bore, c.hand
    drive = inv.drive_kernel(c.m, c.gains, c.u_max)
    zA, zB = bp.z_linear_rad, bp.z_breakaway_rad
    consts = merge_consts(drive.consts, {
        "kpd": hp.kp_Nm_rad, "kdd": hp.kd_Nms_rad, "mlim": hp.max_torque_Nm,
        "k_tb": rp.k_tb_Nm_rad, "d_tb": rp.d_tb_Nms, "inv_r1": 1.0 / rp.r_steer_pinion_m,
        "inv_J": 1.0 / rp.J_sw_kgm2, "d_sw": rp.d_sw_Nms, "inv_meq": 1.0 / c.m_eq,
        "k_servo": rp.servo_ratio / rp.r_servo_pinion_m, "ln_eff": math.log(rp.servo_efficiency),
        "inv_P": 1.0 / rp.P_eps_W, "Fc": rp.F_coulomb_N, "inv_vs": 1.0 / rp.v_stribeck_m_s,
        "cv": rp.c_viscous_Ns_m, "x_stop": rp.x_stop_m, "k_stop": rp.k_stop_N_m,
        "d_stop": rp.d_stop_Ns_m, "inv_arm": c.inv_arm, "load_k": c.n_wheels * c.inv_arm,
        "zA": zA, "zB": zB, "inv_dzAB": 1.0 / (zB - zA), "inv_band": 1.0 / bp.slide_band_rad,
        "Mmax": bp.max_torque_Nm, "cz": bp.stiffness_Nm_rad, "dtyre": bp.damping_Nms,
        "k_rotor": c.k_rotor, "pp": float(c.m.pole_pairs),  # float: float × float is fast
    })
    return Kernel(
        name="eps",
        states=_STATES,
        derivatives=_DERIVATIVES,
        inputs=("ids_ref", "iqs_ref", "omega", "enabled", "w_bore", "f_road"),
        body=_BODY.replace("{drive}", drive.body.strip("\n")).replace(
            "{twist}", ty.twist_kernel("d_rate")),
        consts=consts,
        prelude=_PRELUDE + drive.prelude,
        sampled="th_ref, w_ref = ref(t)",
        namespace={"ref": fast_callable(ref), "tanh": math.tanh, "exp": math.exp,
                   "copysign": math.copysign, "sqrt": math.sqrt},
        aux=_AUX,
    )


def rhs(
    t: float,
    x: Sequence[float],
    cmd: Held,
    ref: drv.AngleReference,
    params: EpsPlantParams,
) -> list[float]:
    """Right-hand side ``dx/dt = f(t, x, u, p)`` (python-control convention).

    Parameters
    ----------
    t : float
        Time (s); used by the driver's angle reference.
    x : sequence of float
        State vector, see :data:`IDX`.
    cmd : Held
        Inputs held over the tick, see :data:`Held`.
    ref : AngleReference
        Prescribed steering-wheel angle.
    params : EpsPlantParams
        Plant parameters.
    """
    return _eval(t, x, cmd, ref, _constants(params))[0]


def _zero_ref(t: float) -> tuple[float, float]:
    return 0.0, 0.0


@dataclass
class EpsPlant(InverterDrivePlant):
    """Stateful EPS plant advancing in fixed ticks.

    Parameters
    ----------
    params : EpsPlantParams
        Plant parameters.
    reference : AngleReference
        Steering-wheel angle the driver's hand tracks.
    dt_s : float
        Tick (frame) period (s).
    substeps : int
        RK4 steps per tick.
    solver : {"rk4", "radau"}
        ``"rk4"``: the fixed-step integrator of the loop; ``"radau"``:
        ``scipy.integrate.solve_ivp`` (Radau, rtol 1e-9) over each tick, the
        slow reference used to validate the fixed-step one.
    vehicle_speed_kph : float or callable
        Vehicle speed reported by the gateway (standstill: 0). Ignored with a
        ``car``: then the gateway reports the car's speed.
    car : MovingCar, optional
        The vehicle, driver and road load around the steering (steer_sil.plant.car).
        With a car, the hand tracks the preview driver's steering-wheel angle
        (``reference`` is replaced) and the rack load blends the bore torque
        with the rolling load from the tyres; without one the car is parked.
    """

    params: EpsPlantParams = field(default_factory=EpsPlantParams)
    reference: drv.AngleReference = _zero_ref
    dt_s: float = 1e-3
    substeps: int = 4
    solver: str = "rk4"
    vehicle_speed_kph: float | Callable[[float], float] = 0.0
    car: MovingCar | None = None
    t_s: float = 0.0
    x: list[float] = field(default_factory=lambda: [0.0] * N_STATES)
    w_bore: float = 1.0
    f_road_N: float = 0.0
    drive: inv.CommandLatch = field(default_factory=inv.CommandLatch)
    _aux: _Aux | None = None

    _PSI_QS = IDX.psi_qs
    _readable = staticmethod(_eval)
    _aux_type = _Aux

    def __post_init__(self) -> None:
        self._check_loop_settings()
        if self.car is not None:
            self.reference = self.car.hand_target
            self._inv_arm = 1.0 / self.params.steering_arm_m
            self.w_bore, self.f_road_N = self.car.road_load(0.0)
        self._c: _Const = _constants(self.params)
        self._start(compile_kernel(_kernel(self._c, self.reference)))

    # -- integration ------------------------------------------------------------
    def _cmd(self) -> Held:
        h = self.drive
        return (h.ids, h.iqs, h.omega, h.enable, self.w_bore, self.f_road_N)

    def _input(self) -> drv.AngleReference:
        return self.reference

    def step(self) -> None:
        """Advance one tick of ``dt_s`` with RK4 (``substeps`` steps).

        With a car: the road load and the hand's target are taken from the car
        at the start of the tick and held; the car then advances over the tick
        with the tick's mean steer angle (see :mod:`steer_sil.plant.car`).
        """
        car = self.car
        if car is not None:
            delta0 = self.x[IDX.x] * self._inv_arm
            car.begin_tick(self.t_s, self.dt_s)
            self.w_bore, self.f_road_N = car.road_load(delta0)
        cmd = self._cmd()
        self._finish_step(self._advance(cmd), cmd)

    def _finish_step(self, x: list[float], cmd: Held) -> None:
        if self.car is not None:
            delta0 = self.x[IDX.x] * self._inv_arm
            self.car.step(self.dt_s, 0.5 * (delta0 + x[IDX.x] * self._inv_arm))
        self._end_tick(x, cmd)

    # -- outputs ----------------------------------------------------------------
    @property
    def rotor_speed_rad_s(self) -> float:
        """Mechanical rotor speed ω_rm (rad/s)."""
        return self._c.k_rotor * self.x[IDX.v]

    @property
    def rotor_angle_rad(self) -> float:
        """Mechanical rotor angle, wrapped to [0, 2π) (rad)."""
        return (self._c.k_rotor * self.x[IDX.x]) % TWO_PI

    def _speed_kph(self) -> float:
        if self.car is not None:
            return max(0.0, self.car.speed_m_s * 3.6)
        v = self.vehicle_speed_kph
        return float(v(self.t_s)) if callable(v) else float(v)

    def _steering_wheel_angle_rad(self) -> float:
        return self.x[IDX.th_sw]

    def truth(self) -> EpsTruth:
        """Internal quantities at the current tick (plant truth)."""
        aux = self._aux
        assert aux is not None
        x = self.x
        return EpsTruth(
            t_s=self.t_s,
            steering_wheel_angle_rad=x[IDX.th_sw],
            steering_wheel_speed_rad_s=x[IDX.w_sw],
            steering_wheel_ref_rad=aux.theta_ref,
            driver_torque_Nm=aux.driver_torque,
            hand_torque_Nm=aux.hand_torque,
            rack_position_m=x[IDX.x],
            rack_speed_m_s=x[IDX.v],
            tyre_twist_rad=x[IDX.z],
            rack_load_N=aux.rack_load,
            rotor_speed_rad_s=self.rotor_speed_rad_s,
            psi_qr_Wb=x[IDX.psi_qr],
            psi_dr_Wb=x[IDX.psi_dr],
            bore_weight=self.w_bore,
            road_force_N=self.f_road_N,
            **self._drive_truth(),
            **self._car_truth(),
        )

    def _car_truth(self) -> dict[str, Any]:
        car = self.car
        if car is None:
            return {}
        v = car.state
        return {
            "veh_x_m": v.x_m,
            "veh_y_m": v.y_m,
            "veh_psi_rad": v.psi_rad,
            "veh_vx_m_s": v.vx_m_s,
            "veh_vy_m_s": v.vy_m_s,
            "yaw_rate_rad_s": v.r_rad_s,
            "lateral_accel_m_s2": car.lateral_accel_m_s2,
            "steer_angle_rad": self.x[IDX.x] * self._inv_arm,
            "driver_offset_m": car.driver_state.d_m,
            "driver_theta_s_rad": car.driver_state.theta_s_rad,
            "drive_torque_Nm": car.drive_torque_Nm,
        }

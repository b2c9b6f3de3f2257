"""Nonlinear single-track (bicycle) vehicle: longitudinal, lateral and yaw motion.

Body axes (x forward, y left, z up; Rajamani, *Vehicle Dynamics and Control*,
2nd ed. 2012, §2.3), CG a behind the front and b ahead of the rear axle
(L = a + b). Inputs: front-wheel steer angle δ (rad, positive = left) and the
longitudinal tyre force F_x (N, drive positive, brake negative; shared between
the axles by :attr:`VehicleParams.front_drive_share` /
:attr:`~VehicleParams.front_brake_share`; the front part acts along the
steered wheel). Equations (``F_xf = s F_x``, ``F_xr = (1 − s) F_x``)::

    m (v̇_x − v_y r) = F_xf cos δ − F_yf sin δ + F_xr − F_drag − F_roll
    m (v̇_y + v_x r) = F_xf sin δ + F_yf cos δ + F_yr
    I_z ṙ           = a (F_xf sin δ + F_yf cos δ) − b F_yr
    Ẋ = v_x cos ψ − v_y sin ψ,   Ẏ = v_x sin ψ + v_y cos ψ,   ψ̇ = r
    σ_f α̇_f = −(v_wy,f cos α_f + |v_wx,f| sin α_f)       (steer_sil.plant.tyre.slip_angle_rate)
    σ_r α̇_r = −((v_y − b r) cos α_r + |v_x| sin α_r)

with the front wheel-centre velocity in wheel axes
``v_wx,f = v_x cos δ + (v_y + a r) sin δ``, ``v_wy,f = −v_x sin δ + (v_y + a r) cos δ``.
In steady state the relaxed slips equal the kinematic ones,
``α_f = δ − atan((v_y + a r)/v_x)`` and ``α_r = −atan((v_y − b r)/v_x)``; the
axle side forces are the Magic Formula of :mod:`steer_sil.plant.tyre` for the whole axle,
``F_y = lateral_force(α, F_z)`` (positive α → positive, leftward F_y: the sign
convention of :mod:`steer_sil.plant.tyre`). Resistances: ``F_drag = ½ ρ C_d A v_x |v_x|``,
``F_roll = f_r m g tanh(v_x / v_c)`` (a smoothed sign, zero at standstill).

Modelled: nonlinear (saturating) axle side forces with load sensitivity
(D = μ F_z), slip relaxation (which also keeps the model well defined at
v_x = 0: nothing divides by v_x), quasi-static *longitudinal* load transfer
``ΔF_z = h (F_x − F_drag − F_roll)/L`` (rear gains when accelerating; from the
applied forces, not from the lagging state, so there is no algebraic loop; drag
taken to act at CG height; F_yf sin δ is left out of it), aerodynamic drag,
rolling resistance. Not modelled: roll, pitch and heave dynamics, lateral load
transfer (single track), combined slip (F_x does not reduce the side-force
capacity), wheel spin dynamics, aerodynamic lift, camber, Ackermann geometry,
brake hold at standstill (a negative F_x at rest makes the car roll backwards;
the caller's speed controller, paper 000 eq. 6, ``M_A = k_A (v_soll − v_x)``
with ``F_x = M_A / wheel_radius_m``, does not ask for that), and the tyre
damping at standstill (a laterally pushed car at rest oscillates on its tyre
springs C_α/σ).

Pure: no I/O.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

from steer_sil.plant import tyre as ty
from steer_sil.plant.checks import Range, check_ranges
from steer_sil.plant.kernel import Kernel, KernelFunctions, compile_kernel

__all__ = [
    "GRAVITY_M_S2",
    "TOURAN",
    "TOURAN_FRONT_AXLE_MF",
    "TOURAN_REAR_AXLE_MF",
    "VehicleParams",
    "VehicleState",
    "axle_loads",
    "derivative",
    "front_axle_forces",
    "kernel_functions",
    "steady_state_yaw_gain",
    "step",
    "understeer_gradient",
]

GRAVITY_M_S2 = 9.80665
"""Standard gravity (m/s²)."""


class VehicleState(NamedTuple):
    """State of the single-track vehicle (inertial position, body-axis velocities).

    Attributes
    ----------
    x_m, y_m : float
        CG position in the inertial (road) frame (m).
    psi_rad : float
        Heading (yaw angle) ψ, positive counter-clockwise (rad).
    vx_m_s, vy_m_s : float
        CG velocity in body axes, forward and leftward (m/s).
    r_rad_s : float
        Yaw rate, positive = turning left (rad/s).
    alpha_f_rad, alpha_r_rad : float
        Relaxed slip angles of the front and rear axle (rad, convention of
        :mod:`steer_sil.plant.tyre`: positive gives a leftward side force).
    """

    x_m: float = 0.0
    y_m: float = 0.0
    psi_rad: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    r_rad_s: float = 0.0
    alpha_f_rad: float = 0.0
    alpha_r_rad: float = 0.0


class _K(NamedTuple):
    """Constants of :func:`derivative`, computed once per parameter set."""

    inv_m: float
    inv_Iz: float
    a: float
    b: float
    h_over_L: float
    k_drag: float  # ½ ρ C_d A
    F_roll: float  # f_r m g
    inv_vc: float
    s_drive: float
    s_brake: float
    Fzf0: float
    Fzr0: float
    Bf: float
    Cf: float
    muf: float
    Ef: float
    inv_sigf: float
    Br: float
    Cr: float
    mur: float
    Er: float
    inv_sigr: float
    m_g: float


# -- Touran data (module constants so the axle presets can use the static loads) --
_M = 1650.0  # docs/model-reference.md: VW Touran 1T mass ≈ 1650 kg
_L = 2.678  # VW Touran 1T data sheet (docs/model-reference.md: 2.68–2.79 m)
_A = 0.45 * _L  # docs/model-reference.md: CG 0.45·L behind the front axle
_FZF0 = _M * GRAVITY_M_S2 * (_L - _A) / _L  # derived: static front axle load ≈ 8.90 kN
_FZR0 = _M * GRAVITY_M_S2 * _A / _L  # derived: static rear axle load ≈ 7.28 kN

TOURAN_FRONT_AXLE_MF = ty.MagicFormulaParams.for_cornering_stiffness(
    200e3,  # docs/model-reference.md: front axle C_α ≈ 200 kN/rad (at the static load)
    _FZF0,  # derived: m g b/L
    C=1.3,  # Pacejka 2012 §4.3.2: C ≈ 1.3 for the side force
    D_mu=1.0,  # estimate: dry asphalt (as steer_sil.plant.tyre.PASSENGER_CAR_BORE)
    E=-0.5,  # estimate: within Pacejka 2012 ch. 4 passenger-car side-force fits (E ≈ −1…0.5)
    pneumatic_trail_m=0.03,  # estimate: brush model t = a/3 (Pacejka 2012 §3.2), a ≈ 0.09 m
    relaxation_length_m=0.5,  # estimate: σ ≈ C_α/C_y (Pacejka 2012 §7.2), 0.4–0.6 m
    # trail_slip_rad derived: brush model full sliding atan(3 μ F_z/C_α) ≈ 7.6°
)
"""Front axle of the Touran 1T: B ≈ 17.3 /rad, peak at α ≈ 7.1°, C_α = 200 kN/rad."""

TOURAN_REAR_AXLE_MF = ty.MagicFormulaParams.for_cornering_stiffness(
    257e3,  # docs/model-reference.md: rear axle C_α ≈ 257 kN/rad (at the static load)
    _FZR0,  # derived: m g a/L
    C=1.3,  # Pacejka 2012 §4.3.2
    D_mu=1.0,  # estimate: dry asphalt
    E=-0.5,  # estimate: as the front
    pneumatic_trail_m=0.03,  # estimate: as the front (does not enter the steering load)
    relaxation_length_m=0.5,  # estimate: as the front
)
"""Rear axle of the Touran 1T: B ≈ 27.2 /rad, peak at α ≈ 4.5°, C_α = 257 kN/rad."""


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Parameters of the single-track vehicle (SI units).

    Parameters
    ----------
    mass_kg : float
        Vehicle mass m (kg), in (100, 50000].
    wheelbase_m : float
        Wheelbase L (m), in (0.5, 10].
    cg_to_front_axle_m : float
        Distance a from the front axle back to the CG (m), in (0, L).
    yaw_inertia_kgm2 : float
        Yaw moment of inertia I_z (kg·m²), in (0, 1e6].
    cg_height_m : float
        CG height h for the longitudinal load transfer (m), in [0, 3].
    drag_area_m2 : float
        Aerodynamic C_d·A (m²), in [0, 20].
    air_density_kg_m3 : float
        ρ (kg/m³), in [0, 2].
    rolling_resistance : float
        Rolling-resistance coefficient f_r (–), in [0, 0.1].
    creep_speed_m_s : float
        v_c of the smoothed rolling-resistance sign tanh(v_x/v_c) (m/s), in (0, 1].
    wheel_radius_m : float
        Rolling radius for F_x = M_A / r_w (m), in (0.1, 1.5].
    front_drive_share, front_brake_share : float
        Share of a positive (drive) and a negative (brake) F_x on the front
        axle (–), in [0, 1].
    width_m, length_m : float
        Body width and length (m): lane widths of ISO 3888-1, plots.
    front_tyre, rear_tyre : MagicFormulaParams
        Axle Magic Formula (F_z and C_α of the whole axle).
    """

    mass_kg: float = _M
    wheelbase_m: float = _L
    cg_to_front_axle_m: float = _A
    yaw_inertia_kgm2: float = 3000.0
    cg_height_m: float = 0.62
    drag_area_m2: float = 0.315 * 2.6
    air_density_kg_m3: float = 1.2
    rolling_resistance: float = 0.012
    creep_speed_m_s: float = 0.05
    wheel_radius_m: float = 0.31
    front_drive_share: float = 1.0
    front_brake_share: float = 0.7
    width_m: float = 1.794
    length_m: float = 4.391
    front_tyre: ty.MagicFormulaParams = TOURAN_FRONT_AXLE_MF
    rear_tyre: ty.MagicFormulaParams = TOURAN_REAR_AXLE_MF
    _k: _K = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ranges: tuple[Range, ...] = (
            # name, low, high, low inclusive, unit
            ("mass_kg", 100.0, 50000.0, False, " kg"),
            ("wheelbase_m", 0.5, 10.0, False, " m"),
            ("yaw_inertia_kgm2", 0.0, 1e6, False, " kg·m²"),
            ("cg_height_m", 0.0, 3.0, True, " m"),
            ("drag_area_m2", 0.0, 20.0, True, " m²"),
            ("air_density_kg_m3", 0.0, 2.0, True, " kg/m³"),
            ("rolling_resistance", 0.0, 0.1, True, ""),
            ("creep_speed_m_s", 0.0, 1.0, False, " m/s"),
            ("wheel_radius_m", 0.1, 1.5, False, " m"),
            ("front_drive_share", 0.0, 1.0, True, ""),
            ("front_brake_share", 0.0, 1.0, True, ""),
            ("width_m", 0.5, 5.0, False, " m"),
            ("length_m", 1.0, 30.0, False, " m"),
        )
        check_ranges(self, ranges)
        a, L = self.cg_to_front_axle_m, self.wheelbase_m
        if not (math.isfinite(a) and 0.0 < a < L):
            raise ValueError(
                f"VehicleParams.cg_to_front_axle_m must be in (0, wheelbase_m = {L:g}) m, "
                f"got {a!r}"
            )
        m_g = self.mass_kg * GRAVITY_M_S2
        f, r = self.front_tyre, self.rear_tyre
        k = _K(
            inv_m=1.0 / self.mass_kg,
            inv_Iz=1.0 / self.yaw_inertia_kgm2,
            a=a,
            b=L - a,
            h_over_L=self.cg_height_m / L,
            k_drag=0.5 * self.air_density_kg_m3 * self.drag_area_m2,
            F_roll=self.rolling_resistance * m_g,
            inv_vc=1.0 / self.creep_speed_m_s,
            s_drive=self.front_drive_share,
            s_brake=self.front_brake_share,
            Fzf0=m_g * (L - a) / L,
            Fzr0=m_g * a / L,
            Bf=f.B,
            Cf=f.C,
            muf=f.D_mu,
            Ef=f.E,
            inv_sigf=1.0 / f.relaxation_length_m,
            Br=r.B,
            Cr=r.C,
            mur=r.D_mu,
            Er=r.E,
            inv_sigr=1.0 / r.relaxation_length_m,
            m_g=m_g,
        )
        object.__setattr__(self, "_k", k)

    @property
    def cg_to_rear_axle_m(self) -> float:
        """b = L − a (m)."""
        return self.wheelbase_m - self.cg_to_front_axle_m

    @property
    def static_axle_loads_N(self) -> tuple[float, float]:
        """Static (front, rear) axle loads m g b/L, m g a/L (N)."""
        return self._k.Fzf0, self._k.Fzr0


TOURAN = VehicleParams(
    mass_kg=_M,  # docs/model-reference.md: ≈ 1650 kg
    wheelbase_m=_L,  # VW Touran 1T data sheet: 2678 mm (docs/model-reference.md 2.68–2.79 m)
    cg_to_front_axle_m=_A,  # docs/model-reference.md: 0.45·L
    yaw_inertia_kgm2=3000.0,  # docs/model-reference.md: ≈ 3000 kg·m²
    cg_height_m=0.62,  # estimate: compact MPV
    drag_area_m2=0.315 * 2.6,  # estimate: C_d ≈ 0.315, A ≈ 2.6 m²
    air_density_kg_m3=1.2,  # estimate: dry air at 20 °C, sea level
    rolling_resistance=0.012,  # estimate: passenger-car tyre on asphalt
    creep_speed_m_s=0.05,  # estimate: numerical smoothing of sign(v_x)
    wheel_radius_m=0.31,  # derived: 205/55 R16 (VW Touran 1T data sheet): 0.316 m free
    front_drive_share=1.0,  # VW Touran 1T data sheet: front-wheel drive
    front_brake_share=0.7,  # estimate: typical front brake-force share
    width_m=1.794,  # VW Touran 1T data sheet
    length_m=4.391,  # VW Touran 1T data sheet
    front_tyre=TOURAN_FRONT_AXLE_MF,  # docs/model-reference.md C_α 200 kN/rad, see the preset
    rear_tyre=TOURAN_REAR_AXLE_MF,  # docs/model-reference.md C_α 257 kN/rad, see the preset
)
"""VW Touran 1T (values cited per field; K ≈ 6.2e-4 s²/m², v_char ≈ 40 m/s)."""


def axle_loads(vx: float, fx_N: float, p: VehicleParams) -> tuple[float, float]:
    """Front and rear axle loads with the quasi-static longitudinal load transfer (N).

    ``F_zf = m g b/L − h (F_x − F_drag − F_roll)/L``, ``F_zr = m g − F_zf``,
    each clamped to ≥ 0.
    """
    k = p._k
    f_net = fx_N - k.k_drag * vx * abs(vx) - k.F_roll * math.tanh(vx * k.inv_vc)
    fzf = k.Fzf0 - k.h_over_L * f_net
    if fzf < 0.0:
        fzf = 0.0
    elif fzf > k.m_g:
        fzf = k.m_g
    return fzf, k.m_g - fzf


def derivative(
    s: Sequence[float], delta_rad: float, fx_N: float, p: VehicleParams
) -> tuple[float, float, float, float, float, float, float, float]:
    """Time derivative of the vehicle state (python-control style ``f(x, u, p)``).

    Parameters
    ----------
    s : sequence of 8 floats
        :class:`VehicleState` (or any sequence in its order).
    delta_rad : float
        Front-wheel steer angle δ (rad, positive = left).
    fx_N : float
        Longitudinal tyre force F_x (N; drive > 0, brake < 0).
    p : VehicleParams
        Vehicle parameters.

    Returns
    -------
    tuple of 8 floats
        d/dt of ``(x_m, y_m, psi_rad, vx_m_s, vy_m_s, r_rad_s, alpha_f_rad,
        alpha_r_rad)`` in m/s, m/s, rad/s, m/s², m/s², rad/s², rad/s, rad/s.

    Notes
    -----
    The Magic Formula, the load transfer and the relaxation of
    :mod:`steer_sil.plant.tyre` are inlined (the tests hold them to the module
    functions). ≈ 1.3 µs per call (CPython 3.11, timeit on the build host).
    """
    _, _, psi, vx, vy, r, af, ar = s
    k = p._k
    sin, cos, atan = math.sin, math.cos, math.atan
    # resistances and quasi-static longitudinal load transfer
    f_res = k.k_drag * vx * abs(vx) + k.F_roll * math.tanh(vx * k.inv_vc)
    fzf = k.Fzf0 - k.h_over_L * (fx_N - f_res)
    m_g = k.m_g
    if fzf < 0.0:
        fzf = 0.0
    elif fzf > m_g:
        fzf = m_g
    fzr = m_g - fzf
    # axle side forces (steer_sil.plant.tyre.lateral_force)
    x = k.Bf * af
    fyf = k.muf * fzf * sin(k.Cf * atan(x - k.Ef * (x - atan(x))))
    x = k.Br * ar
    fyr = k.mur * fzr * sin(k.Cr * atan(x - k.Er * (x - atan(x))))
    # drive/brake split, front force along the steered wheel
    fxf = (k.s_drive if fx_N >= 0.0 else k.s_brake) * fx_N
    cd = cos(delta_rad)
    sd = sin(delta_rad)
    f_lat_f = fxf * sd + fyf * cd
    a = k.a
    b = k.b
    inv_m = k.inv_m
    dvx = (fxf * cd - fyf * sd + (fx_N - fxf) - f_res) * inv_m + vy * r
    dvy = (f_lat_f + fyr) * inv_m - vx * r
    dr = (a * f_lat_f - b * fyr) * k.inv_Iz
    cp = cos(psi)
    sp = sin(psi)
    # slip relaxation (steer_sil.plant.tyre.slip_angle_rate), wheel-centre velocities
    vfy = vy + a * r
    vwx = vx * cd + vfy * sd
    vwy = vfy * cd - vx * sd
    daf = -(vwy * cos(af) + abs(vwx) * sin(af)) * k.inv_sigf
    dar = -((vy - b * r) * cos(ar) + abs(vx) * sin(ar)) * k.inv_sigr
    return (vx * cp - vy * sp, vx * sp + vy * cp, r, dvx, dvy, dr, daf, dar)


_BODY = """
# resistances and quasi-static longitudinal load transfer
f_res = k_drag * vx * abs(vx) + F_roll * tanh(vx * inv_vc)
fzf = Fzf0 - h_over_L * (fx_N - f_res)
if fzf < 0.0:
    fzf = 0.0
elif fzf > m_g:
    fzf = m_g
fzr = m_g - fzf
# axle side forces (steer_sil.plant.tyre.lateral_force)
xf = Bf * af
fyf = muf * fzf * sin(Cf * atan(xf - Ef * (xf - atan(xf))))
xr_ = Br * ar
fyr = mur * fzr * sin(Cr * atan(xr_ - Er * (xr_ - atan(xr_))))
f_lat_f = fxf_sd + fyf * cd
dvx = (fxf_cd - fyf * sd + fx_rear - f_res) * inv_m + vy * r
dvy = (f_lat_f + fyr) * inv_m - vx * r
dr = (a * f_lat_f - b * fyr) * inv_Iz
cp = cos(psi)
sp = sin(psi)
# slip relaxation (steer_sil.plant.tyre.slip_angle_rate), wheel-centre velocities
vfy = vy + a * r
vwx = vx * cd + vfy * sd
vwy = vfy * cd - vx * sd
daf = -(vwy * cos(af) + abs(vwx) * sin(af)) * inv_sigf
dar = -((vy - b * r) * cos(ar) + abs(vx) * sin(ar)) * inv_sigr
"""
"""Kernel statements of :func:`derivative` (:mod:`steer_sil.plant.kernel`)."""

_PRELUDE = """
fxf = (s_drive if fx_N >= 0.0 else s_brake) * fx_N
cd = cos(delta_rad)
sd = sin(delta_rad)
fxf_sd = fxf * sd
fxf_cd = fxf * cd
fx_rear = fx_N - fxf
"""
"""Once per step: the drive/brake split and the steer angle's sine and cosine."""


@functools.lru_cache(maxsize=16)
def kernel_functions(p: VehicleParams) -> KernelFunctions:
    """:func:`derivative` and one RK4 step generated for ``p`` (:mod:`steer_sil.plant.kernel`).

    ``tick(0.0, dt, 1, s, (δ, F_x))`` is :func:`step` (the same floating-point
    operations; the tests compare them bit for bit) and ``aux(0.0, s, (δ, F_x))``
    gives ``(dv_y/dt,)``. Used by :class:`steer_sil.plant.car.MovingCar` every tick.
    """
    k = p._k
    return compile_kernel(Kernel(
        name="vehicle",
        states=("X", "Y", "psi", "vx", "vy", "r", "af", "ar"),
        derivatives=("vx * cp - vy * sp", "vx * sp + vy * cp", "r", "dvx", "dvy", "dr",
                     "daf", "dar"),
        inputs=("delta_rad", "fx_N"),
        body=_BODY,
        consts={name: getattr(k, name) for name in _K._fields if name != "Fzr0"},
        prelude=_PRELUDE,
        namespace={"sin": math.sin, "cos": math.cos, "atan": math.atan, "tanh": math.tanh},
        aux=("dvy",),
    ))


def front_axle_forces(
    s: Sequence[float], delta_rad: float, p: VehicleParams, fx_N: float = 0.0
) -> tuple[float, float, float]:
    """Front-axle side force, aligning torque and load for the steering load.

    Parameters
    ----------
    s : sequence of 8 floats
        :class:`VehicleState`; the relaxed front slip ``alpha_f_rad`` is used.
    delta_rad : float
        Front steer angle (rad). The single-track axle force does not depend on
        it beyond the state; kept for a two-track model (Ackermann angles).
    p : VehicleParams
        Vehicle parameters.
    fx_N : float, optional
        The F_x applied over the tick (N), for the same load transfer as
        :func:`derivative`.

    Returns
    -------
    tuple of float
        ``(Fy_front_N, Mz_front_Nm, Fz_front_N)``: axle side force in wheel
        axes (N, positive left), axle self-aligning torque −t_p F_y (N·m,
        about the upward axis) and axle load (N).

    Notes
    -----
    ≈ 0.6 µs per call (CPython 3.11).
    """
    del delta_rad
    fzf, _ = axle_loads(s[3], fx_N, p)
    tp = p.front_tyre
    af = s[6]
    fy = ty.lateral_force(af, fzf, tp)
    return fy, -ty.pneumatic_trail(af, tp) * fy, fzf


def understeer_gradient(p: VehicleParams) -> float:
    """Stability factor K in r/δ = v/(L(1 + K v²)) (s²/m²).

    ``K = m (b/C_f − a/C_r) / L²`` with the axle cornering stiffnesses C_f, C_r
    at the static axle loads (Rajamani 2012 §3.5, steady-state cornering; his
    understeer gradient K_V = K·L in rad/(m/s²), per tyre with 2 C_α).
    Positive: understeer.

    Examples
    --------
    >>> round(understeer_gradient(TOURAN) * 1e4, 3)
    6.155
    """
    fzf, fzr = p.static_axle_loads_N
    c_f = ty.cornering_stiffness(fzf, p.front_tyre)
    c_r = ty.cornering_stiffness(fzr, p.rear_tyre)
    L = p.wheelbase_m
    return p.mass_kg * (p.cg_to_rear_axle_m / c_f - p.cg_to_front_axle_m / c_r) / (L * L)


def steady_state_yaw_gain(v: float, p: VehicleParams) -> float:
    """Linear steady-state yaw-rate gain r/δ = v/(L(1 + K v²)) (1/s).

    Parameters
    ----------
    v : float
        Forward speed (m/s).
    p : VehicleParams
        Vehicle parameters (K from :func:`understeer_gradient`).

    Examples
    --------
    >>> round(steady_state_yaw_gain(22.2, TOURAN), 2)
    6.36
    """
    return v / (p.wheelbase_m * (1.0 + understeer_gradient(p) * v * v))


def step(
    s: Sequence[float], delta_rad: float, fx_N: float, dt_s: float, p: VehicleParams
) -> VehicleState:
    """One classical RK4 step of :func:`derivative` with δ and F_x held (zero-order hold).

    Parameters
    ----------
    s : sequence of 8 floats
        State at the start of the step.
    delta_rad, fx_N : float
        Inputs held over the step (rad, N).
    dt_s : float
        Step (s); 1 ms is well inside the stability limit at any speed
        (the fastest eigenvalue is ≈ |v_x|/σ ≈ 44 /s at 80 km/h).
    p : VehicleParams
        Vehicle parameters.

    Notes
    -----
    ≈ 8.6 µs per call (four :func:`derivative` calls).
    """
    h2 = 0.5 * dt_s
    k1 = derivative(s, delta_rad, fx_N, p)
    k2 = derivative([x + h2 * d for x, d in zip(s, k1)], delta_rad, fx_N, p)
    k3 = derivative([x + h2 * d for x, d in zip(s, k2)], delta_rad, fx_N, p)
    k4 = derivative([x + dt_s * d for x, d in zip(s, k3)], delta_rad, fx_N, p)
    h6 = dt_s / 6.0
    return VehicleState(
        *(
            x + h6 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
            for x, d1, d2, d3, d4 in zip(s, k1, k2, k3, k4)
        )
    )

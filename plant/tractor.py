"""The E/H tractor steering plant (paper 002): valve + cylinders + linkage + wheel load.

Composes :mod:`steer_sil.plant.hydraulics` (PWM driver, coils, spool, orifices, the two
cylinders, eqs 11–20), :mod:`steer_sil.plant.linkage` (kinematics, eqs 6–10) and the
steering-linkage dynamics of paper 002 eqs 21–22::

    J_eq θ̈ + C_eq θ̇ = Σ_i (p_B A_head − p_A A_rod − F_fc tanh(ė_i/v_c)) a_i(θ) − M_L − M_stop

with ``θ`` the Ackermann angle (rad, positive left), ``e_i`` the extensions of
the right and left cylinders and ``a_i = de_i/dθ`` their virtual-work arms
(m/rad). The right cylinder's extension is ``e_R = −L(θ)`` (the paper's L of
eq. 6 grows towards a right turn, a left turn extends the cylinder); by the
mirror symmetry of the linkage the left one's is ``e_L(θ) = L(−θ)``. Both
arms are ≈ 0.172 m/rad at θ = 0; their sum varies only to second order in θ
(+3 % at ±15°, +14 % at ±30°), which is why the linear model holds within ±15°.

The potentiometer gives the right actuator's L through eq. 10
(:func:`steer_sil.plant.linkage.mm_to_pot`), clipped to the sensor's 0..5 V.

The PWM driver card (:class:`steer_sil.plant.hydraulics.PwmDriver`) saturates each duty at
its maximum (90 %) and trips on over-duty: a command above the maximum for
0.1 s switches both coils off at once (the dead-time line is emptied) and sets
``valve_fault`` in the sensors and the truth, until a command disables the valve.

Wheel–ground load :class:`WheelLoadSpec` (``kind="field"``)::

    M_L = scale · [ M_bore(v) tanh(θ̇/ω_s) + K_sa(v) θ + M_0 + M_1 sin(2π f t) ]
    M_bore(v) = M_bore0 / (1 + v/v_half)          (scrub of the two front tyres)
    K_sa(v)   = K_sa,max · v/(v + v_sa)            (self-aligning, grows with speed)

``M_bore0 = 2 · (2/3) μ W R`` with ``R = √(W/(π p))`` (the bore torque per
wheel of docs/model-reference.md; W = 20 kN per front wheel, μ = 0.8: the preset's
3.9 kN·m for both is that formula at p ≈ 190 kPa; p = 160 kPa would give
4.26 kN·m). The fall with speed (rolling tyres need a fraction of the bore torque
once they roll; halves at ≈ 1 km/h) and the aligning stiffness are estimates
of the kind described by Pacejka, *Tire and Vehicle Dynamics*, 2012, §9.3
(turn slip) and §4.3 (pneumatic trail).

Integration: classical RK4 with ``substeps`` steps per 1 ms tick over the
8-state ODE :func:`rhs` (commands held over the tick); states in :data:`IDX`.
The duty commands pass the dead time of :class:`steer_sil.plant.hydraulics.TransportDelay`
before the coils. Tested against ``scipy.integrate.solve_ivp`` (Radau) on the
same right-hand side. The right-hand side and the whole RK4 tick are generated
(:mod:`steer_sil.plant.kernel`) from the kernel statements :data:`_BODY`; the tests hold
them to :func:`reference_rhs`, composed of the readable subsystem functions.

Tuning (defaults vs the linear model of :mod:`steer_sil.plant.tractor_linear`)
--------------------------------------------------------------------
Step responses from θ = 0 at u = ±4 V and ±5 V: valve mode ω_n = √(k/m) = 50 rad/s,
ζ = c/(2√(km)) = 0.7 (Fig. 7); the 12 rad/s lag is paper eq. 23's
T = J_eq / (b_h + C_eq), the linkage inertia against the orifices'
pressure–flow damping b_h ≈ 2 M_stall/θ̇₀ (≈ 2·10⁴ N·m·s/rad at 5 V), which
sets J_eq ≈ 1800 kg·m² (an identified equivalent, far above the wheels' own
≈ 150 kg·m²); the oil volume is kept small so the oil-spring mode (≈ 45 rad/s)
does not ring. The dead zone is the 0.2 mm overlap (= 0.5 V, the linear
model's dead zone); the flow gain is set by the metering width; the asymmetry
by the rod diameter (√(A_head/A_rod) = 1.18); the dead time 88 ms = 0.1 s
minus the coil (4 ms) and spool/linkage lags. Because b_h ∝ 1/θ̇₀, T is ≈ 10 %
shorter at 5 V than at 4 V and on the left than on the right.

Achieved (1 ms ticks, steps from θ = 0, 0.6 s after the step, as the paper's
Figs 8–11; RMS of the rate error over those 0.6 s as % of the linear steady
rate; steady = mean of the last 0.1 s vs the linear model's): +4 V 5.1 / +1.5 %,
+5 V 1.9 / +0.7 %, −4 V 1.6 / −0.5 %, −5 V 5.3 / +0.8 %; left/right ratio of the
steady rates 1.19 (4 V) / 1.20 (5 V). Wall time ≈ 0.02 s per simulated second.

Pure: no I/O.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from steer_sil.plant import hydraulics as hy
from steer_sil.plant import linkage as lk
from steer_sil.plant.kernel import Kernel, KernelFunctions, KernelPart, compile_kernel, merge_consts
from steer_sil.plant.tractor_linear import PAPER_002, U_FULL_V, LinearEhModel, LinearEhParams

__all__ = [
    "IDX",
    "MAGNUM_8920",
    "NO_LOAD",
    "TractorPlant",
    "TractorPlantParams",
    "TractorSensors",
    "TractorTruth",
    "WheelLoadSpec",
    "reference_rhs",
    "rhs",
]

_DEG = math.pi / 180.0
_RAD2DEG = 180.0 / math.pi
_QA = lk.QUAD_A_DEG_PER_MM2
_QB = lk.QUAD_B_DEG_PER_MM


class _Idx(NamedTuple):
    i_a: int = 0
    i_b: int = 1
    x: int = 2
    v: int = 3
    p_a: int = 4
    p_b: int = 5
    th: int = 6
    w: int = 7


IDX = _Idx()
"""Named indices of the state: coil currents (A), spool (m, m/s), line
pressures (Pa), Ackermann angle (rad) and rate (rad/s)."""
N_STATES = 8

Held = tuple[float, float, float]
"""Inputs held over a tick: ``(duty_A, duty_B, ground speed km/h)`` (duties after the dead time)."""


@dataclass(frozen=True, slots=True)
class WheelLoadSpec:
    """Wheel–ground steering load (a disturbance the scenario sets).

    Parameters
    ----------
    kind : {"none", "field"}
        ``"none"``: M_L = 0 (the linear model's assumption); ``"field"``: the law
        of the module docstring.
    scale : float
        Factor on the whole load (–).
    bore_Nm : float
        Scrub (bore) moment of both front tyres at standstill (N·m).
    bore_half_kph : float
        Ground speed at which the scrub moment has halved (km/h).
    bore_smooth_rad_s : float
        Rate of the tanh smoothing of the scrub's sign (rad/s).
    aligning_Nm_per_rad : float
        Self-aligning stiffness at high speed (N·m/rad).
    aligning_half_kph : float
        Speed at which the aligning stiffness reaches half its maximum (km/h).
    constant_Nm, amplitude_Nm, frequency_hz : float
        Constant and sinusoidal disturbance moments (N·m, N·m, Hz); positive
        opposes a left turn.
    """

    kind: str = "field"
    scale: float = 1.0
    bore_Nm: float = 3900.0  # estimate: 2·(2/3)μWR, W 20 kN, μ 0.8, p ≈ 190 kPa (module doc)
    bore_half_kph: float = 1.0  # estimate
    bore_smooth_rad_s: float = 0.02  # estimate: ≈ 1 deg/s
    aligning_Nm_per_rad: float = 3000.0  # estimate: pneumatic trail × cornering stiffness
    aligning_half_kph: float = 5.0  # estimate
    constant_Nm: float = 0.0
    amplitude_Nm: float = 0.0
    frequency_hz: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("none", "field"):
            raise ValueError(f"WheelLoadSpec.kind must be 'none' or 'field', got {self.kind!r}")
        for name in ("scale", "bore_Nm", "aligning_Nm_per_rad", "frequency_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1e6):
                raise ValueError(f"WheelLoadSpec.{name} must be in [0, 1e6], got {value!r}")
        for name in ("bore_half_kph", "bore_smooth_rad_s", "aligning_half_kph"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value <= 1e3):
                raise ValueError(f"WheelLoadSpec.{name} must be in (0, 1e3], got {value!r}")
        for name in ("constant_Nm", "amplitude_Nm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and abs(value) <= 1e6):
                raise ValueError(f"WheelLoadSpec.{name} must be in [-1e6, 1e6], got {value!r}")

    def moment_Nm(self, t_s: float, theta_rad: float, omega_rad_s: float, v_kph: float) -> float:
        """Load moment M_L opposing the steering (N·m), positive against a left turn.

        Examples
        --------
        >>> round(WheelLoadSpec().moment_Nm(0.0, 0.0, 1.0, 0.0))
        3900
        >>> WheelLoadSpec(kind="none").moment_Nm(0.0, 0.3, 1.0, 0.0)
        0.0
        """
        if self.kind == "none":
            return 0.0
        v = abs(v_kph)
        m = self.bore_Nm / (1.0 + v / self.bore_half_kph) * math.tanh(
            omega_rad_s / self.bore_smooth_rad_s
        )
        m += self.aligning_Nm_per_rad * v / (v + self.aligning_half_kph) * theta_rad
        m += self.constant_Nm
        if self.amplitude_Nm != 0.0:
            m += self.amplitude_Nm * math.sin(2.0 * math.pi * self.frequency_hz * t_s)
        return self.scale * m


NO_LOAD = WheelLoadSpec(kind="none")
"""No wheel–ground load (the paper's linearisation assumption)."""


@dataclass(frozen=True, slots=True)
class TractorPlantParams:
    """All parameters of the tractor steering plant.

    Parameters
    ----------
    hydraulics : HydraulicParams
        Valve, cylinders, supply, oil (:data:`steer_sil.plant.hydraulics.MAGNUM_8920_HYDRAULICS`).
    J_eq_kgm2 : float
        Equivalent inertia about the Ackermann coordinate (kg·m²), eq. 21.
    C_eq_Nms : float
        Equivalent viscous damping (N·m·s/rad), eq. 21.
    stop_deg : float
        Ackermann angle of the end stops (deg), symmetric.
    k_stop_Nm_rad, d_stop_Nms : float
        End-stop stiffness (N·m/rad) and damping (N·m·s/rad).
    pot_min_V, pot_max_V : float
        Output range of the potentiometer (V).
    linear : LinearEhParams
        The Fig. 7 model used with ``model="linear"``.
    """

    hydraulics: hy.HydraulicParams = hy.MAGNUM_8920_HYDRAULICS
    J_eq_kgm2: float = 1800.0  # tuned: the 12 rad/s lag of Fig. 7, T = J_eq/(b_orifice + C_eq);
    # the two MFD wheels + hubs alone are ≈ 150 kg·m² (estimate); paper 002 notes the
    # chassis moves while steering, the identified T lumps it
    C_eq_Nms: float = 200.0  # estimate: kingpin bearings and joints
    stop_deg: float = 40.0  # estimate: axle steering stops
    k_stop_Nm_rad: float = 2.0e6  # estimate
    d_stop_Nms: float = 2.0e4  # estimate
    pot_min_V: float = 0.0  # contract: 0..5 V potentiometer
    pot_max_V: float = 5.0
    linear: LinearEhParams = PAPER_002

    def __post_init__(self) -> None:
        for name in ("J_eq_kgm2", "k_stop_Nm_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(
                    f"TractorPlantParams.{name} must be a finite value > 0, got {value!r}"
                )
        for name in ("C_eq_Nms", "d_stop_Nms"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(
                    f"TractorPlantParams.{name} must be a finite value >= 0, got {value!r}"
                )
        if not (5.0 <= self.stop_deg <= 50.0):
            raise ValueError(
                f"TractorPlantParams.stop_deg must be in [5, 50] deg, got {self.stop_deg!r}"
            )
        if not (self.pot_min_V < self.pot_max_V):
            raise ValueError(
                f"TractorPlantParams.pot_max_V must be > pot_min_V = {self.pot_min_V!r} V, "
                f"got {self.pot_max_V!r}"
            )


MAGNUM_8920 = TractorPlantParams()
"""Case-IH Magnum 8920 MFD E/H steering (paper 002), tuned to its Fig. 7 model."""


@dataclass(frozen=True, slots=True)
class TractorSensors:
    """What the sensor nodes measure: potentiometer volts (WAS), ground speed (TGW)."""

    pot_voltage_V: float
    ground_speed_kph: float
    valve_fault: bool = False
    """The PWM driver card tripped on over-duty (coils off)."""


class TractorTruth(NamedTuple):
    """Internal plant quantities at a tick (plant-truth CSV). NaN: not modelled (linear)."""

    t_s: float
    ackermann_deg: float
    ackermann_rate_deg_s: float
    actuator_mm: float
    spool_mm: float
    coil_a_A: float
    coil_b_A: float
    p_a_bar: float
    p_b_bar: float
    duty_a: float
    duty_b: float
    input_voltage_V: float
    pot_voltage_V: float
    ground_speed_kph: float
    load_moment_Nm: float
    hydraulic_moment_Nm: float
    enable: int
    valve_fault: int = 0


def _kin(th_deg: float) -> tuple[float, float, float, float]:
    """``(e_R, e_L, a_R, a_L)``: extensions (m) and arms (m/rad) at θ (deg)."""
    L_r = -2.0 * th_deg / (_QB + math.sqrt(_QB * _QB - 4.0 * _QA * th_deg))
    L_l = 2.0 * th_deg / (_QB + math.sqrt(_QB * _QB + 4.0 * _QA * th_deg))
    a_r = 1e-3 * _RAD2DEG / (2.0 * _QA * L_r + _QB)
    a_l = 1e-3 * _RAD2DEG / (2.0 * _QA * L_l + _QB)
    return -1e-3 * L_r, 1e-3 * L_l, a_r, a_l


_BODY = """
# coils (eq. 11) and spool (eqs 12, 13)
di_a = (dV_a - R * i_a) * inv_L
di_b = (dV_b - R * i_b) * inv_L
dv = (Bp * (i_b - i_a) - k_s * xs - c_s * vs - Ff * tanh(vs * inv_vf)) * inv_m
# orifices (eq. 16, regularised), overlap dead zone, saturation
o = (xs if xs > 0.0 else -xs) - x_ov
if o > 0.0:
    if o > o_full:
        o = o_full
    ka = kq * o
    if xs > 0.0:
        dp1 = ps - p_b
        dp2 = p_a - pt
        q_b = ka * dp1 / sqrt(sqrt(dp1 * dp1 + dpt2))
        q_a = -ka * dp2 / sqrt(sqrt(dp2 * dp2 + dpt2))
    else:
        dp1 = ps - p_a
        dp2 = p_b - pt
        q_a = ka * dp1 / sqrt(sqrt(dp1 * dp1 + dpt2))
        q_b = -ka * dp2 / sqrt(sqrt(dp2 * dp2 + dpt2))
else:
    q_a = q_b = 0.0
q_a += kl * (pspt - 2.0 * p_a)
q_b += kl * (pspt - 2.0 * p_b)
# anti-cavitation checks and shock valves
if p_a < pt:
    q_a += kv * (pt - p_a)
elif p_a > p_shock:
    q_a -= kv * (p_a - p_shock)
if p_b < pt:
    q_b += kv * (pt - p_b)
elif p_b > p_shock:
    q_b -= kv * (p_b - p_shock)
# linkage kinematics (eq. 6 and its mirror for the left cylinder)
thd = th * RAD2DEG
if thd > th_kin:
    thd = th_kin
elif thd < -th_kin:
    thd = -th_kin
L_r = -2.0 * thd / (QB + sqrt(qb2 - qa4 * thd))
L_l = 2.0 * thd / (QB + sqrt(qb2 + qa4 * thd))
a_r = arm_k / (qa2 * L_r + QB)
a_l = arm_k / (qa2 * L_l + QB)
a_sum = a_r + a_l
s = 1e-3 * (L_l - L_r)
s_dot = a_sum * om
# chamber pressures (oil + hose compliance)
dp_b = beta / (V0 + Ah * s) * (q_b - Ah * s_dot)
dp_a = beta / (V0 - Ar * s) * (q_a + Ar * s_dot)
# linkage dynamics (eqs 21, 22)
f_p = p_b * Ah - p_a * Ar
m_h = f_p * a_sum - Fc * (tanh(a_r * om * inv_vc) * a_r + tanh(a_l * om * inv_vc) * a_l)
{load}
over = (th if th > 0.0 else -th) - th_stop
m_stop = (k_stop * over * (1.0 if th > 0.0 else -1.0) + d_stop * om) if over > 0.0 else 0.0
"""
"""Kernel statements of the plant ODE (:mod:`steer_sil.plant.kernel`); ``{load}`` sets ``m_l``
(:func:`_load_part`). The readable composition is :func:`reference_rhs`."""

_PRELUDE = """
dV_a = d_a * Vs
dV_b = d_b * Vs
"""


def _load_part(load: WheelLoadSpec) -> KernelPart:
    """:meth:`WheelLoadSpec.moment_Nm` as kernel statements setting ``m_l``."""
    if load.kind == "none":
        return KernelPart("m_l = 0.0", {})
    body = ["m_l = L_bore_v * tanh(om / L_smooth)", "m_l += L_align_v * th", "m_l += L_const"]
    if load.amplitude_Nm != 0.0:
        body.append("m_l += L_amp * sin(L_2pif * t)")
    body.append("m_l = L_scale * m_l")
    prelude = """
L_v = abs(v_kph)
L_bore_v = L_bore / (1.0 + L_v / L_bore_half)
L_align_v = L_align * L_v / (L_v + L_align_half)
"""
    return KernelPart("\n".join(body), {
        "L_bore": load.bore_Nm, "L_bore_half": load.bore_half_kph,
        "L_smooth": load.bore_smooth_rad_s, "L_align": load.aligning_Nm_per_rad,
        "L_align_half": load.aligning_half_kph, "L_const": load.constant_Nm,
        "L_amp": load.amplitude_Nm, "L_2pif": 2.0 * math.pi * load.frequency_hz,
        "L_scale": load.scale,
    }, prelude)


def _kernel(p: TractorPlantParams, load: WheelLoadSpec) -> Kernel:
    """The plant ODE as a :class:`steer_sil.plant.kernel.Kernel` (held to :func:`reference_rhs`)."""
    hp = p.hydraulics
    v = hp.valve
    cyl = hp.cylinder
    lp = _load_part(load)
    consts = merge_consts(lp.consts, {
        "Vs": v.supply_V, "R": v.R_ohm, "inv_L": 1.0 / v.L_H, "Bp": v.B_p_N_per_A,
        "inv_m": 1.0 / v.m_kg, "c_s": v.c_Ns_m, "k_s": v.k_N_m,
        "Ff": v.F_f_N, "inv_vf": 1.0 / v.v_f_m_s,
        "x_ov": v.x_overlap_m, "o_full": v.x_full_m - v.x_overlap_m,
        "kq": v.Cd * v.w_m * math.sqrt(2.0 / hp.rho_kg_m3), "dpt2": v.dp_transition_Pa**2,
        "kl": v.K_leak_m3_s_Pa, "ps": hp.p_supply_Pa, "pt": hp.p_tank_Pa,
        "pspt": hp.p_supply_Pa + hp.p_tank_Pa, "kv": hp.K_valve_m3_s_Pa, "p_shock": hp.p_shock_Pa,
        "Ah": cyl.head_area_m2, "Ar": cyl.rod_area_m2, "beta": hp.beta_Pa, "V0": hp.V_line_m3,
        "Fc": cyl.F_coulomb_N, "inv_vc": 1.0 / cyl.v_coulomb_m_s,
        "inv_J": 1.0 / p.J_eq_kgm2, "C_eq": p.C_eq_Nms,
        "th_stop": p.stop_deg * _DEG, "k_stop": p.k_stop_Nm_rad, "d_stop": p.d_stop_Nms,
        "th_kin": 50.0,  # deg: clamp of the kinematics (eq. 6 has its vertex at 55.6 deg)
        "qa4": 4.0 * _QA, "qb2": _QB * _QB, "qa2": 2.0 * _QA, "QB": _QB,
        "arm_k": 1e-3 * _RAD2DEG, "RAD2DEG": _RAD2DEG,
    })
    return Kernel(
        name="tractor",
        states=("i_a", "i_b", "xs", "vs", "p_a", "p_b", "th", "om"),
        derivatives=("di_a", "di_b", "vs", "dv", "dp_a", "dp_b", "om",
                     "(m_h - C_eq * om - m_l - m_stop) * inv_J"),
        inputs=("d_a", "d_b", "v_kph"),
        body=_BODY.replace("{load}", lp.body),
        consts=consts,
        prelude=_PRELUDE + lp.prelude,
        namespace={"sqrt": math.sqrt, "tanh": math.tanh, "sin": math.sin},
        aux=("m_h", "m_l"),
    )


@functools.lru_cache(maxsize=32)
def _compiled(p: TractorPlantParams, load: WheelLoadSpec) -> KernelFunctions:
    return compile_kernel(_kernel(p, load))


def _make_rhs(
    p: TractorPlantParams, load: WheelLoadSpec
) -> Callable[[float, Sequence[float], Held], list[float]]:
    """The plant ODE, generated with every constant a literal (hot path)."""
    return _compiled(p, load).rhs


def reference_rhs(
    t: float,
    x: Sequence[float],
    u: Held,
    params: TractorPlantParams = MAGNUM_8920,
    load: WheelLoadSpec = NO_LOAD,
) -> list[float]:
    """:func:`rhs` composed from the readable subsystem functions (the tests' reference).

    :func:`steer_sil.plant.hydraulics.hydraulic_rhs` for the valve and the lines, :func:`_kin`
    for the linkage, :meth:`WheelLoadSpec.moment_Nm` for the load, eqs 21–22 for the
    linkage dynamics with the end stops.
    """
    hp = params.hydraulics
    cyl = hp.cylinder
    th, om = x[IDX.th], x[IDX.w]
    e_r, e_l, a_r, a_l = _kin(min(max(th * _RAD2DEG, -50.0), 50.0))
    s_dot = (a_r + a_l) * om
    dh, force = hy.hydraulic_rhs(tuple(x[:6]), u[0], u[1], e_r + e_l, s_dot, hp)
    m_p = 0.5 * force * (a_r + a_l)
    v_c = cyl.v_coulomb_m_s
    fric = cyl.F_coulomb_N * (math.tanh(a_r * om / v_c) * a_r + math.tanh(a_l * om / v_c) * a_l)
    over = abs(th) - params.stop_deg * _DEG
    m_stop = (math.copysign(params.k_stop_Nm_rad * over, th) + params.d_stop_Nms * om
              if over > 0.0 else 0.0)
    m_l = load.moment_Nm(t, th, om, u[2])
    dw = (m_p - fric - params.C_eq_Nms * om - m_l - m_stop) / params.J_eq_kgm2
    return [*dh, om, dw]


def rhs(
    t: float,
    x: Sequence[float],
    u: Held,
    params: TractorPlantParams = MAGNUM_8920,
    load: WheelLoadSpec = NO_LOAD,
) -> list[float]:
    """Right-hand side ``dx/dt = f(t, x, u, p)`` (python-control convention).

    Parameters
    ----------
    t : float
        Time (s); used by a sinusoidal load.
    x : sequence of float
        State, see :data:`IDX`.
    u : Held
        ``(duty_A, duty_B, ground speed km/h)`` at the coils (after the dead time).
    params : TractorPlantParams
        Plant parameters.
    load : WheelLoadSpec
        Wheel–ground load.
    """
    return _make_rhs(params, load)(t, x, u)


def rest_state(params: TractorPlantParams = MAGNUM_8920, theta_deg: float = 0.0) -> list[float]:
    """State at rest at ``theta_deg``: coils off, spool centred, leakage rest pressures."""
    p_a, p_b = hy.rest_pressures_Pa(params.hydraulics)
    return [0.0, 0.0, 0.0, 0.0, p_a, p_b, theta_deg * _DEG, 0.0]


class TractorPlant:
    """Stateful tractor steering plant advancing in fixed ticks (contract API).

    Parameters
    ----------
    params : TractorPlantParams
        Plant parameters.
    model : {"nonlinear", "linear"}
        ``"nonlinear"``: the physical model of this module; ``"linear"``: the
        Fig. 7 model (:class:`steer_sil.plant.tractor_linear.LinearEhModel`) driven by the
        equivalent input voltage ``u = U_FULL (duty_B − duty_A)``.
    dt_s : float
        Tick (s), 1 ms.
    ground_speed_kph : float or callable
        Ground speed (km/h), or a function of time ``t_s -> km/h``.
    load : WheelLoadSpec, optional
        Wheel–ground load (default none).
    substeps : int
        RK4 steps per tick (default 2: 0.5 ms).
    """

    def __init__(
        self,
        params: TractorPlantParams = MAGNUM_8920,
        model: str = "nonlinear",
        dt_s: float = 1e-3,
        ground_speed_kph: float | Callable[[float], float] = 0.0,
        load: WheelLoadSpec | None = None,
        substeps: int = 2,
    ) -> None:
        if model not in ("nonlinear", "linear"):
            raise ValueError(f"TractorPlant.model must be 'nonlinear' or 'linear', got {model!r}")
        if not (math.isfinite(dt_s) and 0.0 < dt_s <= 0.01):
            raise ValueError(f"TractorPlant.dt_s must be in (0, 0.01] s, got {dt_s!r}")
        if not (isinstance(substeps, int) and 1 <= substeps <= 1000):
            raise ValueError(
                f"TractorPlant.substeps must be an integer in 1..1000, got {substeps!r}"
            )
        self.params = params
        self.model = model
        self.dt_s = dt_s
        self.substeps = substeps
        self.ground_speed_kph = ground_speed_kph
        self.load = load if load is not None else NO_LOAD
        self.t_s = 0.0
        self.x: list[float] = rest_state(params)
        self._f = _make_rhs(params, self.load)
        self._tick = _compiled(params, self.load).tick
        self._delay = hy.TransportDelay(round(params.hydraulics.dead_time_s / dt_s))
        self._driver = hy.PwmDriver(params.hydraulics.driver)
        self._linear = LinearEhModel(params.linear, dt_s) if model == "linear" else None
        self._cmd = (0.0, 0.0)
        self._enable = False
        self._held: Held = (0.0, 0.0, self._speed(0.0))
        self._rate_lin = 0.0

    # -- inputs ---------------------------------------------------------------
    def apply_command(self, duty_a: float, duty_b: float, enable: bool) -> None:
        """Latch the coil duties (0..1, clipped) for the following ticks (zero-order hold).

        ``enable = False`` switches both coils off (the valve driver's safe state)
        and resets an over-duty trip; the driver card applies at most its
        ``max_duty`` (:class:`steer_sil.plant.hydraulics.PwmDriver`).
        """
        if not (math.isfinite(duty_a) and math.isfinite(duty_b)):
            raise ValueError(f"TractorPlant duties must be finite, got {duty_a!r}, {duty_b!r}")
        da = min(max(duty_a, 0.0), 1.0) if enable else 0.0
        db = min(max(duty_b, 0.0), 1.0) if enable else 0.0
        drv = self._driver
        drv.command(da, db, enable)
        self._cmd = drv.output
        self._enable = bool(enable)

    def reset(self, angle_deg: float = 0.0) -> None:
        """Rest state at ``angle_deg`` (deg): coils off, empty dead-time line, t kept."""
        self.x = rest_state(self.params, angle_deg)
        self._delay.clear()
        self._driver.reset()
        self._cmd = (0.0, 0.0)
        if self._linear is not None:
            self._linear.reset(angle_deg)

    @property
    def input_voltage_V(self) -> float:
        """Equivalent input voltage ``u = U_FULL (duty_B − duty_A)`` (V), positive left."""
        return U_FULL_V * (self._cmd[1] - self._cmd[0])

    def _speed(self, t: float) -> float:
        v = self.ground_speed_kph
        return float(v(t)) if callable(v) else float(v)

    # -- integration ----------------------------------------------------------
    @property
    def valve_fault(self) -> bool:
        """True while the PWM driver card is tripped on over-duty (coils off)."""
        return self._driver.tripped

    def step(self) -> None:
        """Advance one tick (RK4, ``substeps`` steps; linear model: one exact step)."""
        if self._driver.tick(self.dt_s):
            self._delay.clear()  # the card switches the coils off at once
            self._cmd = self._driver.output
        lin = self._linear
        if lin is not None:
            lin.step(self.input_voltage_V)
            self.t_s += self.dt_s
            return
        d_a, d_b = self._delay.push(self._cmd)
        u: Held = (d_a, d_b, self._speed(self.t_s))
        self._held = u
        self.x = self._tick(self.t_s, self.dt_s / self.substeps, self.substeps, self.x, u)
        self.t_s += self.dt_s

    # -- outputs --------------------------------------------------------------
    @property
    def ackermann_deg(self) -> float:
        """Ackermann angle (deg), positive left."""
        if self._linear is not None:
            return self._linear.angle_deg
        return self.x[IDX.th] * _RAD2DEG

    @property
    def ackermann_rate_deg_s(self) -> float:
        """Ackermann rate (deg/s), positive towards left."""
        if self._linear is not None:
            return self._linear.rate_deg_s
        return self.x[IDX.w] * _RAD2DEG

    @property
    def actuator_mm(self) -> float:
        """Right-actuator displacement L of eq. 6 (mm)."""
        th = min(max(self.ackermann_deg, -50.0), 50.0)
        return lk.actuator_mm(th)

    def pot_voltage_V(self) -> float:
        """Potentiometer output through eq. 10, clipped to the sensor range (V)."""
        v = lk.mm_to_pot(self.actuator_mm)
        p = self.params
        return min(max(v, p.pot_min_V), p.pot_max_V)

    def sensors(self) -> TractorSensors:
        """Sensor values at the current tick."""
        return TractorSensors(
            pot_voltage_V=self.pot_voltage_V(), ground_speed_kph=self._speed(self.t_s),
            valve_fault=self._driver.tripped,
        )

    def truth(self) -> TractorTruth:
        """Internal quantities at the current tick."""
        da, db = self._cmd
        v_kph = self._speed(self.t_s)
        nan = math.nan
        if self._linear is not None:
            return TractorTruth(
                t_s=self.t_s, ackermann_deg=self.ackermann_deg,
                ackermann_rate_deg_s=self.ackermann_rate_deg_s, actuator_mm=self.actuator_mm,
                spool_mm=nan, coil_a_A=nan, coil_b_A=nan, p_a_bar=nan, p_b_bar=nan,
                duty_a=da, duty_b=db, input_voltage_V=self.input_voltage_V,
                pot_voltage_V=self.pot_voltage_V(), ground_speed_kph=v_kph,
                load_moment_Nm=0.0, hydraulic_moment_Nm=nan, enable=int(self._enable),
                valve_fault=int(self._driver.tripped),
            )
        x = self.x
        th, om = x[IDX.th], x[IDX.w]
        cyl = self.params.hydraulics.cylinder
        _, _, a_r, a_l = _kin(min(max(th * _RAD2DEG, -50.0), 50.0))
        m_h = (x[IDX.p_b] * cyl.head_area_m2 - x[IDX.p_a] * cyl.rod_area_m2) * (a_r + a_l)
        return TractorTruth(
            t_s=self.t_s,
            ackermann_deg=th * _RAD2DEG,
            ackermann_rate_deg_s=om * _RAD2DEG,
            actuator_mm=self.actuator_mm,
            spool_mm=x[IDX.x] * 1e3,
            coil_a_A=x[IDX.i_a],
            coil_b_A=x[IDX.i_b],
            p_a_bar=x[IDX.p_a] / hy.BAR,
            p_b_bar=x[IDX.p_b] / hy.BAR,
            duty_a=da,
            duty_b=db,
            input_voltage_V=self.input_voltage_V,
            pot_voltage_V=self.pot_voltage_V(),
            ground_speed_kph=v_kph,
            load_moment_Nm=self.load.moment_Nm(self.t_s, th, om, v_kph),
            hydraulic_moment_Nm=m_h,
            enable=int(self._enable),
            valve_fault=int(self._driver.tripped),
        )

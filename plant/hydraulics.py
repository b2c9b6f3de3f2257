"""E/H steering valve and cylinders of the Case-IH Magnum 8920 (paper 002, eqs 11–20).

Source: Qiu, Zhang, Reid & Wu, "Modeling and simulation of an electrohydraulic
steering system", ASAE paper 993076 (1999): PWM driver and coil (eq. 11),
solenoid force (eq. 12), spool with spring, damping and Coulomb friction
(eq. 13), orifice flow (eq. 16); docs/model-reference.md, section "E/H tractor steering";
the contract docs/model-reference.md (tractor conventions) (u > 0 / coil B steers LEFT).

Signal chain (one call of :func:`hydraulic_rhs` per right-hand-side evaluation)::

    duty_A, duty_B ──► V_coil = duty · 12 V                       (eq. 11 input)
    L di/dt = V_coil − R i            (coil A and coil B)          (eq. 11)
    F_sol = B_p (i_B − i_A)           (coils push the spool in opposite directions, eq. 12)
    m ẍ = F_sol − k x − c ẋ − F_f tanh(ẋ/v_f)                      (eq. 13)
    A(x) = w · clip(|x| − x_ov, 0, x_full − x_ov)    overlap = physical dead zone
    Q    = C_d A(x) √(2 ΔP/ρ)         P→B, A→T for x > 0; P→A, B→T for x < 0  (eq. 16)
    (V_B/β) ṗ_B = Q_B − A_head ṡ,     (V_A/β) ṗ_A = Q_A + A_rod ṡ

Hydraulic layout
----------------
Line **B** (pressurised by coil B, steer LEFT) feeds the head chambers of both
steering cylinders, line **A** (coil A, steer RIGHT) their rod chambers; both
cylinders are mounted on the same side of their steering arms, so a left turn
extends both and a right turn retracts both (``s`` = sum of the two extensions,
``ṡ`` its rate, supplied by the linkage of :mod:`steer_sil.plant.tractor`). With the
paper's mirror mounting and cross-connection (eq. 22: one extends while the
other retracts) each line sees A_head + A_rod in both directions and no area
asymmetry can arise; the asymmetric flow gain 1.18 of the linear model (on the
left, :mod:`steer_sil.plant.tractor_linear`) needs the same-sense mounting used here.

Dynamics (tuning, see :mod:`steer_sil.plant.tractor`): the coil (τ = L/R = 4 ms) and
the spool (ω_n = √(k/m) = 50 rad/s, ζ = 0.7, paper Fig. 7) form the valve; the
12 rad/s lag of Fig. 7 is the linkage inertia against the orifices'
pressure–flow damping (T = J_eq / (b_orifice + C_eq), paper eq. 23's T); the
dead time sits before the coils.

Supply: a pressure-compensated pump holds ``p_s`` at the valve's P port (the
Magnum's closed-centre pressure/flow-compensated system; flow not limited);
tank line at ``p_T``. With meter-in and meter-out orifices of equal width in
series and no load, the steady cylinder velocity is
``v ∝ √(A_in / (A_in³ + A_out³))``, so the left/right rate ratio is
``√(A_head/A_rod)``: the preset's 50/26.9 mm cylinder gives A_head/A_rod = 1.41,
√ = 1.19, and ≈ 1.18 in the plant (the mechanical damping shifts it slightly;
tuned by simulation).

Orifice regularisation: √ΔP has an infinite slope at ΔP = 0, which makes the
pressure equations infinitely stiff there. The flow law used is
``Q = C_d A √(2/ρ) · ΔP / (ΔP² + ΔP_t²)^{1/4}`` (turbulent above, laminar-like
below the transition ΔP_t), the usual treatment (Manring, *Hydraulic Control
Systems*, 2005, §3.4: laminar flow at small openings / pressure drops); it
equals eq. 16 within 0.5 % for ΔP > 10 ΔP_t.

Each line has an anti-cavitation make-up check from tank and a shock relief
valve to tank (usual in steering circuits): they keep the line pressures in
[≈ p_T, ≈ p_shock] when the closing valve traps the moving linkage.

Overlapped lands leak: a laminar conductance ``K_leak`` from P to each line
and from each line to T (Merritt, *Hydraulic Control Systems*, 1967, §5.2:
leakage of a real closed-centre spool at null), which gives the lines a
definite rest pressure and bounds the drift of a held angle under load.

Pure: no I/O. All functions take and return plain floats (1 ms hot path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

__all__ = [
    "MAGNUM_8920_HYDRAULICS",
    "MAGNUM_8920_PWM_DRIVER",
    "CylinderParams",
    "HydraulicParams",
    "HydraulicState",
    "PwmDriver",
    "PwmDriverParams",
    "SpoolValveParams",
    "TransportDelay",
    "hydraulic_rhs",
    "orifice_area_m2",
    "orifice_flow_m3_s",
    "rest_pressures_Pa",
]

BAR = 1e5  #: Pa per bar.


def _check_positive(obj: object, names: tuple[str, ...], *, allow_zero: bool = False) -> None:
    cls = type(obj).__name__
    for name in names:
        value = getattr(obj, name)
        ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
        if not ok:
            rng = ">= 0" if allow_zero else "> 0"
            raise ValueError(f"{cls}.{name} must be a finite value {rng}, got {value!r}")


@dataclass(frozen=True, slots=True)
class SpoolValveParams:
    """PWM driver, coils, solenoids, spool and metering orifices (SI units).

    Parameters
    ----------
    supply_V : float
        PWM driver supply (V); the average coil voltage is ``duty · supply_V``.
    R_ohm, L_H : float
        Coil resistance (Ω) and inductance (H); τ = L/R (eq. 11).
    B_p_N_per_A : float
        Solenoid force coefficient (N/A), eq. 12.
    m_kg, c_Ns_m, k_N_m : float
        Equivalent spool mass (kg), viscous damping (N·s/m) and centring spring
        stiffness (N/m) of eq. 13.
    F_f_N, v_f_m_s : float
        Coulomb friction of the spool (N) and the velocity of its tanh smoothing (m/s).
    x_overlap_m : float
        Land overlap (m): no metering for ``|x| <= x_overlap`` (the dead zone).
    x_full_m : float
        Spool travel at which the metering notches are fully open (m); the area
        saturates beyond.
    w_m : float
        Metering width (area gradient) of each orifice (m).
    Cd : float
        Discharge coefficient (–).
    dp_transition_Pa : float
        Laminar/turbulent transition pressure drop of the regularised law (Pa).
    K_leak_m3_s_Pa : float
        Laminar leakage conductance P→line and line→T across the lands (m³/(s·Pa)).
    """

    supply_V: float
    R_ohm: float
    L_H: float
    B_p_N_per_A: float
    m_kg: float
    c_Ns_m: float
    k_N_m: float
    F_f_N: float
    v_f_m_s: float
    x_overlap_m: float
    x_full_m: float
    w_m: float
    Cd: float
    dp_transition_Pa: float
    K_leak_m3_s_Pa: float

    def __post_init__(self) -> None:
        _check_positive(self, (
            "supply_V", "R_ohm", "L_H", "B_p_N_per_A", "m_kg", "k_N_m", "v_f_m_s",
            "x_full_m", "w_m", "dp_transition_Pa",
        ))
        _check_positive(self, ("c_Ns_m", "F_f_N", "x_overlap_m", "K_leak_m3_s_Pa"), allow_zero=True)
        if not (0.0 < self.Cd <= 1.0):
            raise ValueError(f"SpoolValveParams.Cd must be in (0, 1], got {self.Cd!r}")
        if not (self.x_overlap_m < self.x_full_m):
            raise ValueError(
                f"SpoolValveParams.x_overlap_m must be < x_full_m = {self.x_full_m!r} m, "
                f"got {self.x_overlap_m!r}"
            )

    @property
    def coil_time_constant_s(self) -> float:
        """τ = L/R of eq. 11 (s)."""
        return self.L_H / self.R_ohm

    @property
    def natural_frequency_rad_s(self) -> float:
        """Spool natural frequency √(k/m) (rad/s)."""
        return math.sqrt(self.k_N_m / self.m_kg)

    @property
    def damping_ratio(self) -> float:
        """Spool damping ratio c / (2√(k m)) (–)."""
        return self.c_Ns_m / (2.0 * math.sqrt(self.k_N_m * self.m_kg))

    def steady_spool_m(self, duty: float) -> float:
        """Spool travel at rest under one coil at ``duty`` (m): ``B_p · duty · V/R / k``."""
        return self.B_p_N_per_A * duty * self.supply_V / self.R_ohm / self.k_N_m


@dataclass(frozen=True, slots=True)
class CylinderParams:
    """One of the two identical single-rod, double-acting steering cylinders.

    Parameters
    ----------
    bore_m, rod_m : float
        Piston and rod diameters (m).
    F_coulomb_N, v_coulomb_m_s : float
        Seal (Coulomb) friction per cylinder (N) and its tanh smoothing velocity (m/s).
    """

    bore_m: float
    rod_m: float
    F_coulomb_N: float
    v_coulomb_m_s: float

    def __post_init__(self) -> None:
        _check_positive(self, ("bore_m", "rod_m", "v_coulomb_m_s"))
        _check_positive(self, ("F_coulomb_N",), allow_zero=True)
        if not (self.rod_m < self.bore_m):
            raise ValueError(
                f"CylinderParams.rod_m must be < bore_m = {self.bore_m!r} m, got {self.rod_m!r}"
            )

    @property
    def head_area_m2(self) -> float:
        """Piston (head-side) area (m²)."""
        return 0.25 * math.pi * self.bore_m**2

    @property
    def rod_area_m2(self) -> float:
        """Annulus (rod-side) area (m²)."""
        return 0.25 * math.pi * (self.bore_m**2 - self.rod_m**2)


@dataclass(frozen=True, slots=True)
class PwmDriverParams:
    """Limits of the dual-coil PWM driver card (the VLV node).

    Parameters
    ----------
    max_duty : float
        Largest duty the card applies (–, 0..1]; a higher command is saturated.
    over_duty_trip_s : float
        A command above ``max_duty`` for this long (s) trips the card: both coils
        off, latched until a command with the valve disabled (see :class:`PwmDriver`).
    """

    max_duty: float = 0.9
    over_duty_trip_s: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_duty) and 0.0 < self.max_duty <= 1.0):
            raise ValueError(f"PwmDriverParams.max_duty must be in (0, 1], got {self.max_duty!r}")
        if not (math.isfinite(self.over_duty_trip_s) and 0.0 <= self.over_duty_trip_s <= 60.0):
            raise ValueError(
                f"PwmDriverParams.over_duty_trip_s must be in [0, 60] s, "
                f"got {self.over_duty_trip_s!r}"
            )


class PwmDriver:
    """The PWM driver card: duty saturation and the over-duty trip.

    The card applies ``min(duty, max_duty)`` to each coil. While the commanded
    duty of a coil (with the valve enabled) stays above ``max_duty`` the time is
    accumulated per tick; once it reaches ``over_duty_trip_s`` the card trips:
    both coils off at once (:meth:`tick` returns True), :attr:`tripped` set
    (the fault flag of the plant's sensors and truth). Only a command with the
    valve disabled (ValveEnable 0, or the command stream lost) resets the trip.
    A command at or below ``max_duty`` restarts the accumulation.

    Examples
    --------
    >>> drv = PwmDriver(PwmDriverParams(max_duty=0.9, over_duty_trip_s=0.003))
    >>> drv.command(0.0, 0.95, True); drv.output
    (0.0, 0.9)
    >>> [drv.tick(0.001) for _ in range(4)], drv.output, drv.tripped
    ([False, False, True, False], (0.0, 0.0), True)
    >>> drv.command(0.0, 0.5, True); drv.output  # latched
    (0.0, 0.0)
    >>> drv.command(0.0, 0.0, False); drv.command(0.0, 0.5, True); drv.output
    (0.0, 0.5)
    """

    __slots__ = ("_cmd", "_enable", "_max", "_over_s", "_trip_s", "output", "tripped", "trips")

    def __init__(self, p: PwmDriverParams) -> None:
        self._max = p.max_duty
        self._trip_s = p.over_duty_trip_s
        self._cmd = (0.0, 0.0)
        self._enable = False
        self._over_s = 0.0
        self.tripped = False
        self.trips = 0
        self.output: tuple[float, float] = (0.0, 0.0)
        """Duties (coil A, coil B) the card applies now, 0..max_duty."""

    def _update(self) -> None:
        if self.tripped or not self._enable:
            self.output = (0.0, 0.0)
            return
        m = self._max
        a, b = self._cmd
        self.output = (a if a < m else m, b if b < m else m)

    def command(self, duty_a: float, duty_b: float, enable: bool) -> None:
        """A received command: duties 0..1 of coil A and coil B, valve enable."""
        self._cmd = (duty_a, duty_b)
        self._enable = bool(enable)
        if not enable and self.tripped:
            self.tripped = False
            self._over_s = 0.0
        self._update()

    def tick(self, dt_s: float) -> bool:
        """Advance the over-duty timer by one tick of ``dt_s`` (s); True when it trips now."""
        if self.tripped or not self._enable:
            self._over_s = 0.0
            return False
        a, b = self._cmd
        if a > self._max or b > self._max:
            self._over_s += dt_s
            if self._over_s >= self._trip_s - 1e-12:
                self.tripped = True
                self.trips += 1
                self._update()
                return True
        else:
            self._over_s = 0.0
        return False

    def reset(self) -> None:
        """Coils off, trip and timer cleared."""
        self._cmd = (0.0, 0.0)
        self._enable = False
        self._over_s = 0.0
        self.tripped = False
        self.output = (0.0, 0.0)


MAGNUM_8920_PWM_DRIVER = PwmDriverParams(
    # estimate: a current-sensing PWM stage needs an off-time in every period to sample the
    # coil current; 90 % leaves 10 % of it; the autosteer ECU commands <= 80 %
    max_duty=0.9,
    # estimate: 0.1 s = 10 command periods of AS_ValveCmd: no transient; a command source
    # that keeps asking for more than the card can give is faulty
    over_duty_trip_s=0.1,
)
"""The PWM driver card of the Magnum 8920 valve (estimates, cited per value)."""


@dataclass(frozen=True, slots=True)
class HydraulicParams:
    """Valve, cylinders, supply and oil of the E/H steering circuit (SI units).

    Parameters
    ----------
    valve : SpoolValveParams
        PWM driver, coils, spool and orifices.
    cylinder : CylinderParams
        Each of the two steering cylinders.
    p_supply_Pa, p_tank_Pa : float
        Pressure-compensated supply at the P port and the tank-line pressure (Pa).
    rho_kg_m3 : float
        Oil density (kg/m³).
    beta_Pa : float
        Effective bulk modulus of oil + hoses (Pa).
    V_line_m3 : float
        Volume of each line at mid stroke: hose + valve passages + the two
        chambers it feeds (m³).
    dead_time_s : float
        Transport delay of the duty commands (PWM card + valve dead time) (s).
    p_shock_Pa : float
        Opening pressure of the line shock (cross-port) relief valves (Pa).
    K_valve_m3_s_Pa : float
        Flow conductance of the shock valves above ``p_shock`` and of the
        anti-cavitation make-up checks from tank below ``p_T`` (m³/(s·Pa)).
    driver : PwmDriverParams
        Duty limit and over-duty trip of the PWM driver card.
    """

    valve: SpoolValveParams
    cylinder: CylinderParams
    p_supply_Pa: float
    p_tank_Pa: float
    rho_kg_m3: float
    beta_Pa: float
    V_line_m3: float
    dead_time_s: float
    p_shock_Pa: float = 190.0 * BAR  # estimate: steering-circuit shock valves, > p_s
    K_valve_m3_s_Pa: float = 5e-10  # estimate: ≈ 3 L/min per bar of a check/relief cartridge
    driver: PwmDriverParams = MAGNUM_8920_PWM_DRIVER

    def __post_init__(self) -> None:
        _check_positive(
            self, ("p_supply_Pa", "rho_kg_m3", "beta_Pa", "V_line_m3", "K_valve_m3_s_Pa")
        )
        if not (self.p_supply_Pa < self.p_shock_Pa <= 1e8):
            raise ValueError(
                f"HydraulicParams.p_shock_Pa must be in ({self.p_supply_Pa!r}, 1e8] Pa, "
                f"got {self.p_shock_Pa!r}"
            )
        _check_positive(self, ("p_tank_Pa", "dead_time_s"), allow_zero=True)
        if not (self.p_tank_Pa < self.p_supply_Pa):
            raise ValueError(
                f"HydraulicParams.p_tank_Pa must be < p_supply_Pa = {self.p_supply_Pa!r} Pa, "
                f"got {self.p_tank_Pa!r}"
            )
        if self.dead_time_s > 1.0:
            raise ValueError(
                f"HydraulicParams.dead_time_s must be in [0, 1] s, got {self.dead_time_s!r}"
            )

    @property
    def area_ratio(self) -> float:
        """A_head / A_rod (–)."""
        return self.cylinder.head_area_m2 / self.cylinder.rod_area_m2


MAGNUM_8920_HYDRAULICS = HydraulicParams(
    valve=SpoolValveParams(
        supply_V=12.0,  # sourced: paper 002 ("PWM driver was driven by 12-Volt DC power")
        R_ohm=6.0,  # estimate: typical 12 V proportional coil, 2 A at full duty
        L_H=0.024,  # estimate: τ = L/R = 4 ms, typical of proportional solenoids
        B_p_N_per_A=20.0,  # estimate: typical proportional solenoid, 40 N at 2 A
        m_kg=4.0,  # tuned: k/ω_n² for the paper's ω_n = 50 rad/s (Fig. 7); an
        # equivalent mass lumping pilot stage/driver ramp (a bare spool is ≈ 0.1 kg)
        c_Ns_m=280.0,  # tuned: 2 ζ ω_n m, ζ = 0.7 (paper 002 Fig. 7)
        k_N_m=1.0e4,  # estimate: 10 N/mm centring spring → 4 mm at 2 A
        F_f_N=0.5,  # estimate: spool friction with PWM dither, ≈ 1 % of the solenoid force
        v_f_m_s=5e-3,  # estimate: tanh smoothing velocity (stable at the plant's 0.5 ms RK4)
        x_overlap_m=0.2e-3,  # tuned: = steady spool travel at 0.5 V (the linear
        # model's 0.5 V dead zone, steer_sil.plant.tractor_linear); 0.2 mm is a typical overlap
        x_full_m=4.0e-3,  # tuned: full opening at 10 V = U_FULL (the linear saturation)
        w_m=3.0e-3,  # tuned: flow gain 7.833 (deg/s)/V of Fig. 7 (right turn)
        Cd=0.61,  # sourced: sharp-edged orifice, Merritt 1967 §3.2
        dp_transition_Pa=0.5 * BAR,  # estimate: laminar/turbulent transition
        K_leak_m3_s_Pa=5e-14,  # estimate: ≈ 40 mL/min at 140 bar per land (Merritt §5.2)
    ),
    cylinder=CylinderParams(
        bore_m=0.050,  # estimate: tractor steering cylinder bore (2 in class)
        rod_m=0.0269,  # tuned: left/right steady-rate ratio 1.18 (paper 002 Fig. 7)
        F_coulomb_N=150.0,  # estimate: seal friction of a 50 mm cylinder
        v_coulomb_m_s=2e-3,  # estimate: tanh smoothing velocity
    ),
    p_supply_Pa=140.0 * BAR,  # estimate: compensator setting of a tractor PFC system
    p_tank_Pa=2.0 * BAR,  # estimate: return-line back pressure
    rho_kg_m3=870.0,  # sourced: mineral hydraulic oil, Merritt 1967 §2.2
    beta_Pa=1.2e9,  # estimate: oil with a little air and short hoses (Merritt 1967
    # §2.6: effective bulk modulus below the oil's 1.4–1.7 GPa)
    V_line_m3=0.3e-3,  # estimate: 2 × 0.1 L chamber dead volume at mid stroke +
    # 0.1 L of steel lines and passages; stiff enough that the oil mode (≈ 45 rad/s,
    # lightly damped by the orifices) stays above the 12 rad/s lag
    dead_time_s=0.088,  # tuned: 0.1 s of Fig. 7 minus the coil and spool lags
    driver=MAGNUM_8920_PWM_DRIVER,  # estimate: see MAGNUM_8920_PWM_DRIVER
)
"""Magnum 8920 E/H steering circuit: sources per value; "tuned" values reproduce
the linear model of paper 002 Fig. 7 (see :mod:`steer_sil.plant.tractor`)."""


class HydraulicState(NamedTuple):
    """Hydraulic states (SI): coil currents, spool travel/velocity, line pressures."""

    i_a_A: float
    i_b_A: float
    x_m: float
    v_m_s: float
    p_a_Pa: float
    p_b_Pa: float


def orifice_area_m2(x_m: float, p: SpoolValveParams) -> float:
    """Metering area of the orifices opened by spool travel ``x`` (m²).

    ``A = w · clip(|x| − x_overlap, 0, x_full − x_overlap)``: zero inside the
    overlap (dead zone), saturated at full opening.

    Examples
    --------
    >>> v = MAGNUM_8920_HYDRAULICS.valve
    >>> orifice_area_m2(0.1e-3, v)
    0.0
    >>> round(orifice_area_m2(-1.2e-3, v) / v.w_m * 1e3, 6)
    1.0
    """
    o = abs(x_m) - p.x_overlap_m
    if o <= 0.0:
        return 0.0
    full = p.x_full_m - p.x_overlap_m
    return p.w_m * (o if o < full else full)


def orifice_flow_m3_s(area_m2: float, dp_Pa: float, Cd: float, rho: float, dp_t: float) -> float:
    """Regularised orifice flow, eq. 16 above the laminar transition (m³/s).

    ``Q = C_d A √(2/ρ) ΔP / (ΔP² + ΔP_t²)^{1/4}``; signed like ``ΔP``.

    Examples
    --------
    >>> q = orifice_flow_m3_s(1e-6, 100e5, 0.61, 870.0, 0.5e5)
    >>> round(q / (0.61 * 1e-6 * math.sqrt(2 * 100e5 / 870.0)), 4)
    1.0
    """
    scale = math.sqrt(math.sqrt(dp_Pa * dp_Pa + dp_t * dp_t))
    return Cd * area_m2 * math.sqrt(2.0 / rho) * dp_Pa / scale


def rest_pressures_Pa(p: HydraulicParams, load_force_N: float = 0.0) -> tuple[float, float]:
    """Line pressures ``(p_A, p_B)`` of the closed valve at rest (Pa).

    With the spool inside the overlap the lines are fed only by the land
    leakage; at rest the cylinder force ``p_B A_head − p_A A_rod`` balances
    ``load_force_N`` (along the extension, both cylinders), and both lines
    carry the leakage that the (slow) drift displaces,
    ``(p_s + p_T − 2 p_B)/A_head = (2 p_A − p_s − p_T)/A_rod``.
    """
    ah = 2.0 * p.cylinder.head_area_m2
    ar = 2.0 * p.cylinder.rod_area_m2
    s = p.p_supply_Pa + p.p_tank_Pa
    # p_B ah − p_A ar = F ;  (s − 2 p_B) ar = (2 p_A − s) ah
    # → p_A = (s (ar + ah) − 2 ar p_B) / (2 ah)
    # p_B ah − ar (s (ar + ah) − 2 ar p_B)/(2 ah) = F
    p_b = (load_force_N + ar * s * (ar + ah) / (2.0 * ah)) / (ah + ar * ar / ah)
    p_a = (s * (ar + ah) - 2.0 * ar * p_b) / (2.0 * ah)
    return p_a, p_b


def _valves(p_line: float, p: HydraulicParams) -> float:
    """Inflow of the anti-cavitation check (below p_T) and shock valve (above p_shock)."""
    if p_line < p.p_tank_Pa:
        return p.K_valve_m3_s_Pa * (p.p_tank_Pa - p_line)
    if p_line > p.p_shock_Pa:
        return -p.K_valve_m3_s_Pa * (p_line - p.p_shock_Pa)
    return 0.0


def hydraulic_rhs(
    x: HydraulicState | tuple[float, ...],
    duty_a: float,
    duty_b: float,
    s_m: float,
    s_dot_m_s: float,
    p: HydraulicParams,
) -> tuple[list[float], float]:
    """Derivatives of the hydraulic states and the net extension force.

    Readable form of the equations (the plant's RK4 loop uses an inlined copy
    of it, held to this one by the tests).

    Parameters
    ----------
    x : HydraulicState
        ``(i_A, i_B, x, v, p_A, p_B)`` (A, A, m, m/s, Pa, Pa).
    duty_a, duty_b : float
        Duties of coil A (steer right) and coil B (steer left), 0..1.
    s_m, s_dot_m_s : float
        Sum of the two cylinder extensions from mid stroke (m) and its rate (m/s).
    p : HydraulicParams
        Circuit parameters.

    Returns
    -------
    dx : list of float
        Time derivatives of ``x``.
    force_N : float
        Pressure force along the extension summed over both cylinders,
        ``2 (p_B A_head − p_A A_rod)`` (N); seal friction is applied by the linkage.
    """
    i_a, i_b, xs, vs, p_a, p_b = x
    v = p.valve
    di_a = (duty_a * v.supply_V - v.R_ohm * i_a) / v.L_H
    di_b = (duty_b * v.supply_V - v.R_ohm * i_b) / v.L_H
    f_sol = v.B_p_N_per_A * (i_b - i_a)
    dv = (f_sol - v.k_N_m * xs - v.c_Ns_m * vs - v.F_f_N * math.tanh(vs / v.v_f_m_s)) / v.m_kg
    area = orifice_area_m2(xs, v)
    ps, pt = p.p_supply_Pa, p.p_tank_Pa
    rho, dpt, cd = p.rho_kg_m3, v.dp_transition_Pa, v.Cd
    if xs > 0.0:  # P → B (head, left), A → T
        q_b = orifice_flow_m3_s(area, ps - p_b, cd, rho, dpt)
        q_a = -orifice_flow_m3_s(area, p_a - pt, cd, rho, dpt)
    else:  # P → A (rod, right), B → T
        q_a = orifice_flow_m3_s(area, ps - p_a, cd, rho, dpt)
        q_b = -orifice_flow_m3_s(area, p_b - pt, cd, rho, dpt)
    kl = v.K_leak_m3_s_Pa
    q_a += kl * (ps + pt - 2.0 * p_a) + _valves(p_a, p)
    q_b += kl * (ps + pt - 2.0 * p_b) + _valves(p_b, p)
    ah = 2.0 * p.cylinder.head_area_m2
    ar = 2.0 * p.cylinder.rod_area_m2
    v_b = p.V_line_m3 + 0.5 * ah * s_m
    v_a = p.V_line_m3 - 0.5 * ar * s_m
    dp_b = p.beta_Pa / v_b * (q_b - 0.5 * ah * s_dot_m_s)
    dp_a = p.beta_Pa / v_a * (q_a + 0.5 * ar * s_dot_m_s)
    force = p_b * ah - p_a * ar
    return [di_a, di_b, vs, dv, dp_a, dp_b], force


class TransportDelay:
    """Ring-buffer dead time of ``n`` ticks on a pair of held values (duties).

    Parameters
    ----------
    n_ticks : int
        Delay in ticks (0: pass-through).

    Examples
    --------
    >>> d = TransportDelay(2)
    >>> [d.push((float(k), 0.0))[0] for k in range(1, 5)]
    [0.0, 0.0, 1.0, 2.0]
    """

    __slots__ = ("_buf", "_i", "n_ticks")

    def __init__(self, n_ticks: int) -> None:
        if not (isinstance(n_ticks, int) and 0 <= n_ticks <= 100_000):
            raise ValueError(
                f"TransportDelay.n_ticks must be an integer in 0..100000, got {n_ticks!r}"
            )
        self.n_ticks = n_ticks
        self._buf: list[tuple[float, float]] = [(0.0, 0.0)] * n_ticks
        self._i = 0

    def push(self, value: tuple[float, float]) -> tuple[float, float]:
        """Store ``value`` and return the one pushed ``n_ticks`` calls ago."""
        if self.n_ticks == 0:
            return value
        i = self._i
        out = self._buf[i]
        self._buf[i] = value
        self._i = 0 if i + 1 == self.n_ticks else i + 1
        return out

    def clear(self) -> None:
        """Fill the line with zeros (both coils off)."""
        self._buf = [(0.0, 0.0)] * self.n_ticks
        self._i = 0

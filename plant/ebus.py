"""Electron E19101 electric-bus steering drive with an electromechanical amplifier.

Paper 001 (the four-mass model of Fig. 2, eqs 1–9): steering wheel J1, the
steering shaft down to the gearbox's driven gear J2, the steered wheels J3
(reduced to the steering shaft) and the amplifier motor's rotor J4, coupled by
the elastic, dissipative links c1/β1 (upper steering shaft with the torque
sensor, J1–J2), c2/β2 (driven part of the steering shaft, steering gear and
linkage, J2–J3) and c3/β3 (shaft from the motor to the gearbox, J4–J2 through
the reducer). The amplifier motor is the 100 HP, 575 V induction machine
(:data:`steer_sil.plant.induction_machine.BUS_100HP_575V`) fed by the average-value
inverter of :mod:`steer_sil.plant.inverter` (:data:`steer_sil.plant.inverter.BUS_575V_INVERTER`),
with the same field-frame state and command handling as :class:`steer_sil.plant.eps.EpsPlant`.

Gear ratios
-----------
The paper writes one symbol, i_p, for two different ratios: in eqs 3–5 and 10
it is the motor reducer (rotor → steering shaft), in eq. 6 the ratio that
reduces the wheel's turning resistance to the steering shaft (steering gear /
rack). Here they are ``i_r`` (reducer) and ``i_k`` (steering gear, the paper's
"steering rack i_k"); the total ratio motor → steered wheels is
``i_s = i_r · i_k``::

    variant  i_r  i_k  i_s     paper
    "12x4"   12   4    48      Figs 5–9   (turn 1.4 s, wheels 22°)
    "8x6"     8   6    48      Fig. 10    (turn 1.2 s)
    "8x5"     8   5    40      Fig. 11    (turn 1.05 s, wheels 33°)

The steering wheel turns ``i_k`` times the wheel angle (φ1 ≈ φ2 = φ3 = i_k θ up
to the elastic wind-up). The paper's own numbers confirm this reading:
T2 ≈ 2413 N·m ≈ M_φmax/i_k = 9585/4, and T3 ≈ 203 N·m ≈ (M_φmax/i_k − T_k)/i_r
= (2396 − 20)/12 = 198 N·m.

Equations of motion (re-derived)
--------------------------------
Generalised coordinates: φ1 (steering wheel), φ2 (driven gear of the gearbox),
φ3 = i_k θ (steered wheels reduced to the steering shaft, θ the wheel angle),
φ4 (rotor); all in rad. Energies, eqs 2–4 with the reducer ratio written i_r::

    T = ½ (J1 φ̇1² + J2 φ̇2² + J3 φ̇3² + J4 φ̇4²)
    Π = ½ c1 (φ1 − φ2)² + ½ c2 (φ2 − φ3)² + ½ c3 (φ4 − i_r φ2)²
    Φ = ½ β1 (φ̇1 − φ̇2)² + ½ β2 (φ̇2 − φ̇3)² + ½ β3 (φ̇4 − i_r φ̇2)²

with the generalised forces Q = (T_k, 0, −T_O, T_e). Lagrange's equation (1),
``d/dt ∂T/∂q̇ − ∂T/∂q + ∂Π/∂q + ∂Φ/∂q̇ = Q``, gives::

    J1 φ̈1 = T_k − c1(φ1 − φ2) − β1(φ̇1 − φ̇2)
    J2 φ̈2 = c1(φ1 − φ2) + β1(φ̇1 − φ̇2) − c2(φ2 − φ3) − β2(φ̇2 − φ̇3)
            + i_r [c3(φ4 − i_r φ2) + β3(φ̇4 − i_r φ̇2)]
    J3 φ̈3 = c2(φ2 − φ3) + β2(φ̇2 − φ̇3) − T_O
    J4 φ̈4 = T_e − c3(φ4 − i_r φ2) − β3(φ̇4 − i_r φ̇2)

Typos of the printed eq. 5 (and their fixes):

1. line 2, β3 term: ``β3 i_p² (φ2 − φ̇4/i_p)`` mixes an angle with a rate;
   correct ``β3 i_r² (φ̇2 − φ̇4/i_r) = −i_r β3 (φ̇4 − i_r φ̇2)``. (The c3 term of
   line 2, ``−c3 i_p²(φ2 − φ4/i_p)``, is right.)
2. line 3: ``c3(φ2 − φ3) + β3(φ̇2 − φ̇3)`` — the link J2–J3 is c2/β2 by eqs 3–4;
   correct ``c2(φ2 − φ3) + β2(φ̇2 − φ̇3)``.
3. ``T_κ`` in line 1 is T_k; i_p in eqs 3–5 is the reducer ratio i_r, not the
   steering-gear ratio of eq. 6 (see *Gear ratios*).

Line 4, ``J4 φ̈4 = c3(i_p φ2 − φ4) + β3(i_p φ̇2 − φ̇4) + T_e``, is correct.
Eq. 10 (the "form convenient for integration") repeats typos 1–3 and adds one:

4. the bracket of ``1/J2 [...]`` closes before ``−c2(φ2 − φ3) − β2(φ̇2 − φ̇3)``,
   so as printed those terms are not divided by J2; they belong inside.

The tests check these equations against a direct (numerical) Lagrange
derivation from the energy expressions and by energy conservation of the
undamped, unforced system.

Turning resistance at standstill (eqs 6–9)
-------------------------------------------
Per steered wheel, as a function of the wheel angle θ (paper, for θ ≥ 0)::

    M(θ) = c_ω θ                                               θ ≤ θ_A = 5°
    M(θ) = M_φmax − (M_φmax − c_ω θ) ((θ_B − θ)/(θ_B − θ_A))²   θ_A < θ ≤ θ_B = 13°
    M(θ) = M_φmax                                              θ > θ_B (plateau)

continuous at θ_A (both sides c_ω θ_A) and with zero slope at θ_B; the paper
states the plateau in words ("stabilises at the level of 9585 N·m"). Reduced to
the steering shaft: T_O = n·M/i_k (eq. 6's 1/i_p). ``n`` = 1 wheel, as the
paper's eq. 6 is written for one wheel load G_k and its T2 ≈ M_φmax/i_k shows
only that one resistance; use ``n_resisting_wheels=2`` for the whole axle.

Eq. 7 (from the paper's ref. [10]), the patch of sides a (along the
stabilisation arm y, longitudinal) × b (along the rolling shoulder l0,
lateral) sliding under uniform pressure G/(ab) about the kingpin's trace, which
lies at (y, l0) from the patch centre::

    M_φmax = G φ / (16 a b) · Σ_{±,±} (a ± 2y)(b ± 2l0) √((a ± 2y)² + (b ± 2l0)²)

Each term is 8·S_k·d_k for the (signed) rectangle S_k spanned by the kingpin
trace and one patch corner, d_k its diagonal: the formula lumps the friction
force φ p S_k of each such rectangle at its centroid (lever d_k/2), with signed
areas where the trace lies outside the patch (here l0 > b/2). The printed
eq. 7 has **five** terms: the last, ``(a − 2y)(b − 2l0)√(…)``, duplicates the
fourth and is a typo (with it the plateau would be ≈ 8456 N·m, without it
≈ 9607 N·m for the preset; REFERENCE.md ≈ 9585 N·m). The lumping is a lower
bound of the exact uniform-pressure integral ∫∫ φ p r dA (r is convex), here
by 3.3 % (4.2 % at 0.30 × 0.23 m; within 1 % only for patches ≲ 0.1 m, and
−0.35 % even for a point contact); the tests check these with ``dblquad``. l0 and y::

    l0 = l_c − r_k tan(α_sh + γ_sh0) = 0.2582 m                    (8)
    y  = r_k tan β_sh                = 0.0209 m                    (9)

*Beyond 13° and on reversal.* The law is applied to the tyre's *twist* z, not
to θ itself (an elasto-plastic element as in :mod:`steer_sil.plant.tyre`): z follows θ
while the patch sticks and stops growing once it slides (|z| > θ_B, a band of
0.1°), so beyond 13° the resistance stays at the plateau M_φmax for any θ; on
reversal the patch sticks again and the torque falls along the elastic law
(z decreases from θ_B), i.e. the wheel springs back elastically and must twist
the tyre by 2θ_B the other way before sliding in the opposite direction. For a
monotone turn from rest z = θ up to 13°: exactly the paper's eq. 6.
A stiff end stop at the wheel lock (46°, Table 1, outer wheel) is added.

State vector ``x`` (indices in :data:`IDX`)::

    φ1 φ̇1 φ2 φ̇2 φ3 φ̇3 φ4 φ̇4   z     Ψ_qs Ψ_ds Ψ_qr Ψ_dr  z_q z_d
    rad rad/s …            rad   Wb   Wb   Wb   Wb    V   V

Integration: fixed-step RK4 (``substeps`` per tick, commands held over the
tick) or ``solver="radau"`` (``solve_ivp``, the reference), like EpsPlant; the
RK4 tick is generated (:mod:`steer_sil.plant.kernel`) from the kernel statements
:data:`_BODY`, which the tests hold to the composed :func:`_eval`.

Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from steer_sil.plant import induction_machine as im
from steer_sil.plant import inverter as inv
from steer_sil.plant.drive import InverterDrivePlant, drive_rhs
from steer_sil.plant.kernel import Kernel, compile_kernel, fast_callable, merge_consts
from steer_sil.plant.steering_axle import (
    SteeringAxleParams,
    check_finite_positive,
    lock_torque,
    resistance_moment,
    twist_rate_banded,
)
from steer_sil.plant.tyre import twist_kernel

__all__ = [
    "E19101",
    "GEARS",
    "IDX",
    "EbusDriveParams",
    "EbusPlant",
    "EbusPlantParams",
    "EbusTruth",
    "TorqueStep",
    "mechanical_energy",
    "mechanics_rhs",
]

TWO_PI = 2.0 * math.pi

GEARS: dict[str, tuple[float, float]] = {
    "12x4": (12.0, 4.0),  # paper 001, Figs 5–9: i_r = 12, i_k = 4, i_s = 48
    "8x6": (8.0, 6.0),  # paper 001, Fig. 10: i_r = 8, i_k = 6, i_s = 48
    "8x5": (8.0, 5.0),  # paper 001, Fig. 11: i_r = 8, i_k = 5, i_s = 40
}
"""Gear splits ``(i_r, i_k)`` of the paper's three variants."""


class _Idx(NamedTuple):
    phi1: int = 0
    w1: int = 1
    phi2: int = 2
    w2: int = 3
    phi3: int = 4
    w3: int = 5
    phi4: int = 6
    w4: int = 7
    z: int = 8
    psi_qs: int = 9
    psi_ds: int = 10
    psi_qr: int = 11
    psi_dr: int = 12
    zq: int = 13
    zd: int = 14


IDX = _Idx()
"""Named indices of the plant state vector."""
N_STATES = 15

Held = tuple[float, float, float, bool]
"""Inputs held over one tick: ``(i*_ds A, i*_qs A, ω_frame rad/s, bridge enabled)``."""


# -- parameters ----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class EbusDriveParams:
    """Mechanical parameters of the four-mass steering drive (SI units).

    Parameters
    ----------
    J1_kgm2 : float
        Steering wheel inertia J1 (kg·m²).
    J2_kgm2 : float
        Steering shaft down to and including the gearbox's driven gear, J2 (kg·m²).
    J_wheels_kgm2 : float
        Steered wheels (with hubs, brakes, knuckles, linkage) about their
        kingpins (kg·m²); the paper's reduced J3 is ``J_wheels / i_k²``.
    c1_Nm_rad, c2_Nm_rad : float
        Stiffness of the upper shaft (J1–J2) and of the driven shaft + steering
        gear + linkage (J2–J3), both referred to the steering shaft (N·m/rad).
    c3_Nm_rad : float
        Stiffness of the motor-side link J4–reducer, referred to the rotor (N·m/rad).
    beta1_Nms, beta2_Nms, beta3_Nms : float
        Dissipation of the same links, same references (N·m·s/rad), ≥ 0.
    i_r : float
        Reducer ratio rotor → steering shaft (–).
    i_k : float
        Steering-gear ratio steering shaft → steered wheels (–).
    """

    J1_kgm2: float
    J2_kgm2: float
    J_wheels_kgm2: float
    c1_Nm_rad: float
    c2_Nm_rad: float
    c3_Nm_rad: float
    beta1_Nms: float
    beta2_Nms: float
    beta3_Nms: float
    i_r: float
    i_k: float

    def __post_init__(self) -> None:
        for name in ("J1_kgm2", "J2_kgm2", "J_wheels_kgm2", "c1_Nm_rad", "c2_Nm_rad",
                     "c3_Nm_rad"):
            check_finite_positive("EbusDriveParams", name, getattr(self, name))
        for name in ("beta1_Nms", "beta2_Nms", "beta3_Nms"):
            check_finite_positive("EbusDriveParams", name, getattr(self, name), zero_ok=True)
        for name in ("i_r", "i_k"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 1.0 <= v <= 200.0):
                raise ValueError(f"EbusDriveParams.{name} must be in [1, 200], got {v!r}")

    @property
    def i_s(self) -> float:
        """Total ratio rotor → steered wheels, i_r·i_k (–)."""
        return self.i_r * self.i_k

    @property
    def J3_kgm2(self) -> float:
        """Steered wheels reduced to the steering shaft, J_wheels/i_k² (kg·m²)."""
        return self.J_wheels_kgm2 / (self.i_k * self.i_k)


@dataclass(frozen=True, slots=True)
class EbusPlantParams:
    """All parameters of the bus steering plant: mechanics, axle, machine, inverter."""

    drive: EbusDriveParams
    axle: SteeringAxleParams
    machine: im.MachineParams = im.BUS_100HP_575V
    inverter: inv.InverterParams = inv.BUS_575V_INVERTER

    def with_gear(self, gear: str) -> EbusPlantParams:
        """The same bus with the gear split ``gear`` ("12x4", "8x6" or "8x5")."""
        if gear not in GEARS:
            raise ValueError(f"gear must be one of {sorted(GEARS)}, got {gear!r}")
        i_r, i_k = GEARS[gear]
        return replace(self, drive=replace(self.drive, i_r=i_r, i_k=i_k))


def mechanics_rhs(
    x: Sequence[float], T_k: float, T_O: float, T_e: float, d: EbusDriveParams, J4_kgm2: float
) -> list[float]:
    """Derivative of ``(φ1, φ̇1, φ2, φ̇2, φ3, φ̇3, φ4, φ̇4)``: the re-derived eq. 5.

    Parameters
    ----------
    x : sequence of float
        Angles (rad) and rates (rad/s) of the four masses (φ3 reduced to the shaft).
    T_k : float
        Driver torque on the steering wheel (N·m).
    T_O : float
        Turning resistance reduced to the steering shaft (N·m).
    T_e : float
        Air-gap torque of the motor (N·m).
    d : EbusDriveParams
        Drive parameters.
    J4_kgm2 : float
        Rotor inertia J4 (kg·m²), the machine's.

    Returns
    -------
    list of float
        Rates (rad/s) and accelerations (rad/s²), same order as ``x``.
    """
    p1, w1, p2, w2, p3, w3, p4, w4 = x
    ir = d.i_r
    t1 = d.c1_Nm_rad * (p1 - p2) + d.beta1_Nms * (w1 - w2)
    t2 = d.c2_Nm_rad * (p2 - p3) + d.beta2_Nms * (w2 - w3)
    t3 = d.c3_Nm_rad * (p4 - ir * p2) + d.beta3_Nms * (w4 - ir * w2)
    return [
        w1, (T_k - t1) / d.J1_kgm2,
        w2, (t1 - t2 + ir * t3) / d.J2_kgm2,
        w3, (t2 - T_O) / d.J3_kgm2,
        w4, (T_e - t3) / J4_kgm2,
    ]


def mechanical_energy(x: Sequence[float], d: EbusDriveParams, J4_kgm2: float) -> float:
    """Kinetic + potential energy T + Π of the four masses, eqs 2–3 (J)."""
    p1, w1, p2, w2, p3, w3, p4, w4 = x[:8]
    kin = 0.5 * (d.J1_kgm2 * w1 * w1 + d.J2_kgm2 * w2 * w2 + d.J3_kgm2 * w3 * w3
                 + J4_kgm2 * w4 * w4)
    e3 = p4 - d.i_r * p2
    pot = 0.5 * (d.c1_Nm_rad * (p1 - p2) ** 2 + d.c2_Nm_rad * (p2 - p3) ** 2
                 + d.c3_Nm_rad * e3 * e3)
    return kin + pot


E19101 = EbusPlantParams(
    drive=EbusDriveParams(
        # paper 001 gives none of J1…J4, c1…c3, β1…β3: all estimates (REFERENCE.md)
        J1_kgm2=0.12,  # estimate: Ø 0.5 m bus steering wheel, 3× a car's 0.04 (Parmar & Hung)
        J2_kgm2=0.10,  # estimate: lower steering shaft + driven gear of a 2.4 kN·m reducer
        J_wheels_kgm2=35.0,  # estimate: 2 × (22.5" wheel + tyre ≈ 110 kg, hub/drum ≈ 90 kg)
        # about the kingpins (≈ 7 + 10 kg·m² each) + linkage; J3 = 35/i_k² (2.19 at 12x4)
        c1_Nm_rad=300.0,  # estimate: torsion bar + upper shaft ≈ 5.2 N·m/deg (3.8° at 20 N·m)
        c2_Nm_rad=2.0e4,  # estimate: lower shaft + steering gear + linkage at the shaft
        # (6.9° shaft wind-up at T2 = 2400 N·m); kept at the shaft for every gear split
        c3_Nm_rad=5.0e3,  # estimate: rotor coupling + reducer mesh at the rotor (2.3° at 200 N·m)
        beta1_Nms=0.6,  # estimate: damping ratio ≈ 0.05 of the J1–c1 mode (8 Hz)
        beta2_Nms=20.0,  # estimate: damping ratio ≈ 0.05 of the J3–c2 mode (15 Hz at 12x4)
        beta3_Nms=0.2,  # estimate: damping ratio ≈ 0.05 of the J2–c3·i_r² mode (≈ 430 Hz)
        i_r=12.0,  # paper 001: reducer 12 (Figs 5–9)
        i_k=4.0,  # paper 001: steering rack 4 (Figs 5–9)
    ),
    axle=SteeringAxleParams(
        wheel_load_N=41_000.0,  # derived: RL 82 EC max axle load 82 000 N / 2 (paper, Table 1)
        phi=0.9,  # REFERENCE.md: φ ≈ 0.9 (dry asphalt)
        a_m=0.25,  # estimate: REFERENCE.md 0.25–0.30 m (275/70 R22.5 at 41 kN)
        b_m=0.20,  # estimate: REFERENCE.md 0.20–0.23 m; 0.25 × 0.20 m → 820 kPa mean
        # contact pressure, the inflation pressure class of 22.5" bus tyres
        l_c_m=0.3,  # paper 001: trunnion length
        r_k_m=0.478,  # paper 001: wheel radius
        alpha_sh_deg=4.0,  # paper 001: kingpin inclination
        gamma_sh0_deg=1.0,  # paper 001: camber
        beta_sh_deg=2.5,  # paper 001: caster 2°30′
        theta_A_deg=5.0,  # paper 001, eq. 6 and results: linear range to 5°
        theta_B_deg=13.0,  # paper 001, eq. 6: plateau from 13°
        c_omega_Nm_rad=38_000.0,  # estimate (paper: not given): c_ω θ_A = 0.35 M_φmax and
        # c_ω θ_B = 0.90 M_φmax ≤ M_φmax, so the eq. 6 blend rises monotonically to the plateau
        slide_band_deg=0.1,  # estimate: numerical stick/slide band
        lock_deg=46.0,  # paper 001, Table 1: outer wheel lock 46° (inner 56°)
        k_lock_Nm_rad=1.0e6,  # estimate: stiff end stop
        d_lock_Nms=1.0e4,  # estimate
        n_resisting_wheels=1,  # paper 001: eq. 6 for one wheel load (T2 ≈ M_φmax/i_k)
    ),
    machine=im.BUS_100HP_575V,  # REFERENCE.md: derived 575 V set
    inverter=inv.BUS_575V_INVERTER,  # estimate: see steer_sil.plant.inverter
)
"""Electron E19101, gear split 12x4; other splits via :meth:`EbusPlantParams.with_gear`."""


# -- the plant -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TorqueStep:
    """Driver torque on the steering wheel: 0 before ``start_s``, then a ramp to ``torque_Nm``.

    The paper's turn-in-place manoeuvre is a constant 20 N·m (``rise_s = 0``: a step).
    ``end_s`` (optional) releases the wheel again.

    >>> TorqueStep(20.0, start_s=0.5)(0.6)
    20.0
    """

    torque_Nm: float = 20.0  # paper 001: T_k = 20 N·m
    start_s: float = 0.0
    rise_s: float = 0.0
    end_s: float = math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(self.torque_Nm) and abs(self.torque_Nm) <= 200.0):
            raise ValueError(
                f"TorqueStep.torque_Nm must be in [-200, 200] N·m, got {self.torque_Nm!r}"
            )
        check_finite_positive("TorqueStep", "rise_s", self.rise_s, zero_ok=True)
        if not self.end_s > self.start_s:
            raise ValueError(
                f"TorqueStep.end_s must be > start_s = {self.start_s!r}, got {self.end_s!r}"
            )

    def __call__(self, t: float) -> float:
        if t < self.start_s or t >= self.end_s:
            return 0.0
        if self.rise_s > 0.0 and t < self.start_s + self.rise_s:
            return self.torque_Nm * (t - self.start_s) / self.rise_s
        return self.torque_Nm


class EbusTruth(NamedTuple):
    """Internal plant quantities at a tick (SI units unless the name says otherwise).

    ``T1_Nm = c1(φ1 − φ2)``, ``T2_Nm = c2(φ2 − φ3)`` (driven part of the
    steering shaft, J2–J3, at the shaft: the paper's Figs 6, 10, 11) and
    ``T3_Nm = c3(φ4 − i_r φ2)`` (motor → gearbox link at the rotor: Fig. 7) are
    the *elastic* torques (no β terms). ``hand_torque_Nm`` = the torque sensor,
    T1 + β1(φ̇1 − φ̇2). ``turning_resistance_Nm`` = n·M(z) at the wheels (Fig. 5),
    ``turning_resistance_reduced_Nm`` = T_O at the shaft incl. the end stop.
    ``stator_current_A``/``rotor_current_A`` are phase *peak* amplitudes
    |i_qs + j i_ds|, |i_qr + j i_dr| (amplitude-invariant frame, rotor referred
    to the stator): the envelope of the phase currents that the Simulink
    machine block plots (paper Figs 8–9, "≤ 240 A").
    """

    t_s: float
    phi1_rad: float
    phi2_rad: float
    phi3_rad: float
    phi4_rad: float
    phi1_rate_rad_s: float
    phi2_rate_rad_s: float
    phi3_rate_rad_s: float
    phi4_rate_rad_s: float
    tyre_twist_rad: float
    wheel_angle_deg: float
    steering_wheel_angle_deg: float
    driver_torque_Nm: float
    hand_torque_Nm: float
    T1_Nm: float
    T2_Nm: float
    T3_Nm: float
    turning_resistance_Nm: float
    turning_resistance_reduced_Nm: float
    air_gap_torque_Nm: float
    rotor_speed_rpm: float
    i_qs_A: float
    i_ds_A: float
    i_qr_A: float
    i_dr_A: float
    stator_current_A: float
    rotor_current_A: float
    rotor_flux_Wb: float
    u_qs_V: float
    u_ds_V: float
    voltage_limited: int
    ids_ref_A: float
    iqs_ref_A: float
    field_speed_rad_s: float
    inverter_state: int
    inverter_fault_bits: int = 0


class _Const(NamedTuple):
    d: EbusDriveParams
    ax: SteeringAxleParams
    m: im.MachineParams
    gains: inv.PiGains
    u_max: float
    M_max: float
    zA: float
    zB: float
    inv_band: float


def _constants(p: EbusPlantParams) -> _Const:
    ax = p.axle
    return _Const(
        d=p.drive,
        ax=ax,
        m=p.machine,
        gains=inv.pi_gains(p.inverter, p.machine),
        u_max=p.inverter.u_max_V,
        M_max=ax.M_max_Nm,
        zA=math.radians(ax.theta_A_deg),
        zB=math.radians(ax.theta_B_deg),
        inv_band=1.0 / math.radians(ax.slide_band_deg),
    )


class _Aux(NamedTuple):
    T_k: float
    hand_torque: float
    M_wheels: float
    T_O: float
    m_E: float
    i_qs: float
    i_ds: float
    i_qr: float
    i_dr: float
    u_q: float
    u_d: float
    limited: bool


def _eval(
    t: float, x: Sequence[float], cmd: Held, driver: Callable[[float], float], c: _Const
) -> tuple[list[float], _Aux]:
    """Composed right-hand side (subsystem functions); the reference for the fast copy."""
    d, ax, m = c.d, c.ax, c.m
    psi_qs, psi_ds, psi_qr, psi_dr, zq, zd = x[9:15]
    ids_ref, iqs_ref, omega, enabled = cmd
    T_k = driver(t)
    ik = d.i_k
    theta, theta_rate = x[IDX.phi3] / ik, x[IDX.w3] / ik
    z = x[IDX.z]
    dz = twist_rate_banded(z, theta_rate, c.zB, c.inv_band)
    M_w = ax.n_resisting_wheels * resistance_moment(z, ax.c_omega_Nm_rad, c.M_max, c.zA, c.zB)
    T_O = (M_w + lock_torque(theta, theta_rate, ax)) / ik
    omega_r = m.pole_pairs * x[IDX.w4]
    d_psi, dzq, dzd, m_e, (i_qs, i_ds, i_qr, i_dr), u_q, u_d, limited = drive_rhs(
        (psi_qs, psi_ds, psi_qr, psi_dr), zq, zd, ids_ref, iqs_ref, omega, omega_r, enabled,
        m, c.gains, c.u_max,
    )
    dmech = mechanics_rhs(x[:8], T_k, T_O, m_e, d, m.J_kgm2)
    hand = d.c1_Nm_rad * (x[0] - x[2]) + d.beta1_Nms * (x[1] - x[3])
    dx = [*dmech, dz, *d_psi, dzq, dzd]
    aux = _Aux(T_k, hand, M_w, T_O, m_e, i_qs, i_ds, i_qr, i_dr, u_q, u_d, limited)
    return dx, aux


_BODY = """
# tyre twist and turning resistance (eq. 6 on the twist)
th_rate = w3 * inv_ik
{twist}
M_w = nw * copysign(mt, z)
th = p3 * inv_ik
over = (th if th >= 0.0 else -th) - th_lock
if over > 0.0:
    T_O = (M_w + (copysign(k_lock * over, th) + d_lock * th_rate)) * inv_ik
else:
    T_O = M_w * inv_ik
omega_r = pp * w4
{drive}
# the four masses (eq. 5 re-derived)
t1 = c1 * (p1 - p2) + b1 * (w1 - w2)
t2 = c2 * (p2 - p3) + b2 * (w2 - w3)
t3 = c3 * (p4 - ir * p2) + b3 * (w4 - ir * w2)
"""
"""Kernel statements of :func:`_eval` (:mod:`steer_sil.plant.kernel`); ``{drive}`` is
:data:`steer_sil.plant.inverter.DRIVE_BODY`, ``{twist}``
:func:`steer_sil.plant.tyre.twist_kernel`."""

_STATES = ("p1", "w1", "p2", "w2", "p3", "w3", "p4", "w4", "z",
           "psi_qs", "psi_ds", "psi_qr", "psi_dr", "zq", "zd")
_DERIVATIVES = ("w1", "(T_k - t1) * iJ1", "w2", "(t1 - t2 + ir * t3) * iJ2",
                "w3", "(t2 - T_O) * iJ3", "w4", "(m_e - t3) * iJ4",
                "dz", "d_psi_qs", "d_psi_ds", "d_psi_qr", "d_psi_dr", "d_zq", "d_zd")
_AUX = ("T_k", "t1", "M_w", "T_O", "m_e", "i_qs", "i_ds", "i_qr", "i_dr", "uq", "ud", "limited")
"""The kernel's names of the :class:`_Aux` fields, in their order (the hand torque is
``t1``: the torque-sensor link with its β1 term)."""


def _kernel(c: _Const, driver: Callable[[float], float]) -> Kernel:
    """The right-hand side of :func:`_eval` as a :class:`steer_sil.plant.kernel.Kernel`.

    Held to :func:`_eval` by the tests.
    """
    d, ax, m = c.d, c.ax, c.m
    drive = inv.drive_kernel(m, c.gains, c.u_max)
    consts = merge_consts(drive.consts, {
        "c1": d.c1_Nm_rad, "c2": d.c2_Nm_rad, "c3": d.c3_Nm_rad,
        "b1": d.beta1_Nms, "b2": d.beta2_Nms, "b3": d.beta3_Nms,
        "ir": d.i_r, "inv_ik": 1.0 / d.i_k,
        "iJ1": 1.0 / d.J1_kgm2, "iJ2": 1.0 / d.J2_kgm2, "iJ3": 1.0 / d.J3_kgm2,
        "iJ4": 1.0 / m.J_kgm2, "nw": float(ax.n_resisting_wheels),
        "cz": ax.c_omega_Nm_rad, "Mmax": c.M_max, "zA": c.zA, "zB": c.zB,
        "inv_band": c.inv_band, "inv_dzAB": 1.0 / (c.zB - c.zA),
        "th_lock": math.radians(ax.lock_deg), "k_lock": ax.k_lock_Nm_rad,
        "d_lock": ax.d_lock_Nms, "pp": float(m.pole_pairs),  # float: float × float is fast
    })
    return Kernel(
        name="ebus",
        states=_STATES,
        derivatives=_DERIVATIVES,
        inputs=("ids_ref", "iqs_ref", "omega", "enabled"),
        body=_BODY.replace("{drive}", drive.body.strip("\n")).replace(
            "{twist}", twist_kernel("th_rate")),
        consts=consts,
        prelude=drive.prelude,
        sampled="T_k = driver(t)",
        namespace={"driver": fast_callable(driver), "copysign": math.copysign,
                   "sqrt": math.sqrt},
        aux=_AUX,
    )


def _no_torque(t: float) -> float:
    return 0.0


@dataclass
class EbusPlant(InverterDrivePlant):
    """Stateful bus steering plant in fixed ticks.

    Its API is that of :class:`steer_sil.plant.eps.EpsPlant`.

    Parameters
    ----------
    params : EbusPlantParams
        Plant parameters (:data:`E19101` or ``E19101.with_gear(...)``).
    driver : callable
        Driver torque T_k(t) on the steering wheel (N·m), e.g. :class:`TorqueStep`.
    dt_s : float
        Tick period (s).
    substeps : int
        RK4 steps per tick (4 at 1 ms: h·ω ≈ 0.7 for the ≈ 430 Hz J2–c3 mode).
    solver : {"rk4", "radau"}
        Fixed-step RK4 or the ``solve_ivp`` Radau reference (rtol 1e-9) per tick.
    """

    params: EbusPlantParams = E19101
    driver: Callable[[float], float] = _no_torque
    dt_s: float = 1e-3
    substeps: int = 4
    solver: str = "rk4"
    t_s: float = 0.0
    x: list[float] = field(default_factory=lambda: [0.0] * N_STATES)
    drive: inv.CommandLatch = field(default_factory=inv.CommandLatch)
    _aux: _Aux | None = None

    _PSI_QS = IDX.psi_qs
    _readable = staticmethod(_eval)
    _aux_type = _Aux

    def __post_init__(self) -> None:
        self._check_loop_settings()
        if len(self.x) != N_STATES:
            raise ValueError(f"EbusPlant.x must have {N_STATES} states, got {len(self.x)}")
        self._c: _Const = _constants(self.params)
        self._start(compile_kernel(_kernel(self._c, self.driver)))

    # -- integration ------------------------------------------------------------
    def _cmd(self) -> Held:
        h = self.drive
        return (h.ids, h.iqs, h.omega, h.enable)

    def _input(self) -> Callable[[float], float]:
        return self.driver

    def step(self) -> None:
        """Advance one tick of ``dt_s`` (RK4 with ``substeps`` steps, or Radau)."""
        cmd = self._cmd()
        self._end_tick(self._advance(cmd), cmd)

    # -- outputs ----------------------------------------------------------------
    @property
    def rotor_speed_rad_s(self) -> float:
        """Mechanical rotor speed φ̇4 (rad/s)."""
        return self.x[IDX.w4]

    @property
    def rotor_angle_rad(self) -> float:
        """Mechanical rotor angle φ4 wrapped to [0, 2π) (rad)."""
        return self.x[IDX.phi4] % TWO_PI

    def _speed_kph(self) -> float:
        return 0.0  # the bus stands: turning in place

    def _steering_wheel_angle_rad(self) -> float:
        return self.x[IDX.phi1]

    def truth(self) -> EbusTruth:
        """Internal quantities at the current tick (plant truth)."""
        aux = self._aux
        assert aux is not None
        x = self.x
        d = self.params.drive
        p1, w1, p2, w2, p3, w3, p4, w4 = x[:8]
        return EbusTruth(
            t_s=self.t_s,
            phi1_rad=p1,
            phi2_rad=p2,
            phi3_rad=p3,
            phi4_rad=p4,
            phi1_rate_rad_s=w1,
            phi2_rate_rad_s=w2,
            phi3_rate_rad_s=w3,
            phi4_rate_rad_s=w4,
            tyre_twist_rad=x[IDX.z],
            wheel_angle_deg=math.degrees(p3 / d.i_k),
            steering_wheel_angle_deg=math.degrees(p1),
            driver_torque_Nm=aux.T_k,
            hand_torque_Nm=aux.hand_torque,
            T1_Nm=d.c1_Nm_rad * (p1 - p2),
            T2_Nm=d.c2_Nm_rad * (p2 - p3),
            T3_Nm=d.c3_Nm_rad * (p4 - d.i_r * p2),
            turning_resistance_Nm=aux.M_wheels,
            turning_resistance_reduced_Nm=aux.T_O,
            rotor_speed_rpm=w4 * 30.0 / math.pi,
            stator_current_A=math.hypot(aux.i_qs, aux.i_ds),
            rotor_current_A=math.hypot(aux.i_qr, aux.i_dr),
            **self._drive_truth(),
        )

"""Three-phase squirrel-cage induction machine in an arbitrary q–d–0 frame.

The model is the one of paper 000 (Du, Lion, Maißer 2006), section 3.2: the
voltage equations (13) and (14), the flux–current relations (15) and the
air-gap torque (16), written with flux linkages as states. The frame rotates at
an arbitrary electrical angular velocity ``omega`` (in the plant: the field
angle commanded by the ECU, so that the stator quantities are DC in steady
state). Zero-sequence components are omitted: the stator is star-connected
without neutral, so ``i_0s = 0`` and ``Ψ_0s`` is not excited.

Conventions (paper 000 / Ong 1998, the paper's reference 18):

* transform ``T(Θ)`` with the ``cos`` row giving the q axis; a space vector is
  ``f_q + j f_d = F e^{j(Θ − φ)}`` for a stationary phasor of angle ``φ``;
* amplitude-invariant (2/3) scaling, so currents are *peak* phase values;
* rotor quantities referred to the stator (primed in the paper).

State vector (``MachineState``): ``Ψ_qs, Ψ_ds, Ψ_qr, Ψ_dr`` in Wb. Equations::

    dΨ_qs/dt = u_qs − ω Ψ_ds − r_s i_qs                      (13)
    dΨ_ds/dt = u_ds + ω Ψ_qs − r_s i_ds
    dΨ_qr/dt = −(ω − ω_r) Ψ_dr − r_r i_qr                    (14, u_r = 0)
    dΨ_dr/dt =  (ω − ω_r) Ψ_qr − r_r i_dr
    [Ψ_s; Ψ_r] = [[L_s, L_m], [L_m, L_r]] [i_s; i_r]          (15)
    m_E = 3/2 · p_p · (Ψ_qr i_dr − Ψ_dr i_qr)                 (16)

with ``L_s = L_ls + L_m`` and ``L_r = L_lr + L_m`` (paper: ``L'_s``, ``L'_r``).

This module is pure: no I/O, no CAN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

__all__ = [
    "BUS_100HP_575V",
    "EPS_12V",
    "SMALL_SCIM_1KW",
    "MachineParams",
    "MachineState",
    "currents",
    "derivative",
    "equivalent_circuit_torque",
    "rotate_frame",
    "torque",
]


@dataclass(frozen=True, slots=True)
class MachineParams:
    """Electrical and inertial parameters of an induction machine (SI units).

    Parameters
    ----------
    R_s_ohm : float
        Stator phase resistance r_s (Ω).
    R_r_ohm : float
        Rotor phase resistance referred to the stator r'_r (Ω).
    L_ls_H, L_lr_H : float
        Stator and (referred) rotor leakage inductances (H).
    L_m_H : float
        Magnetising inductance L_m = 3/2·L_sr (H).
    pole_pairs : int
        Number of pole pairs p_p.
    J_kgm2 : float
        Rotor inertia (kg·m²).
    """

    R_s_ohm: float
    R_r_ohm: float
    L_ls_H: float
    L_lr_H: float
    L_m_H: float
    pole_pairs: int
    J_kgm2: float

    def __post_init__(self) -> None:
        for name in ("R_s_ohm", "R_r_ohm", "L_ls_H", "L_lr_H", "L_m_H", "J_kgm2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"MachineParams.{name} must be a finite value > 0, got {value!r}")
        if not (isinstance(self.pole_pairs, int) and 1 <= self.pole_pairs <= 32):
            raise ValueError(
                f"MachineParams.pole_pairs must be an integer in 1..32, got {self.pole_pairs!r}"
            )

    @property
    def L_s_H(self) -> float:
        """Stator self inductance L'_s = L_ls + L_m (H)."""
        return self.L_ls_H + self.L_m_H

    @property
    def L_r_H(self) -> float:
        """Rotor self inductance L'_r = L_lr + L_m (H)."""
        return self.L_lr_H + self.L_m_H

    @property
    def sigma(self) -> float:
        """Total leakage factor σ = 1 − L_m²/(L_s L_r) (–)."""
        return 1.0 - self.L_m_H**2 / (self.L_s_H * self.L_r_H)

    @property
    def rotor_time_constant_s(self) -> float:
        """Rotor time constant L'_r / r'_r (s)."""
        return self.L_r_H / self.R_r_ohm


EPS_12V = MachineParams(
    # Derived for steer-sil (docs/model-reference.md: "EPS servo, 12 V battery class —
    # estimate: derive one whose peak torque is ≈4 N·m at the rotor within the
    # battery voltage limit"). Design procedure, all in peak/2-3 convention:
    #  * rated rotor flux Ψ_r = 0.02 Wb with L_m = 0.5 mH → i_ds = 40 A;
    #  * 4 N·m = 3/2·p_p·L_m/L_r·Ψ_r·i_qs → i_qs = 70 A, |i_s| = 81 A peak
    #    (57 A rms: the current class of 12 V column/rack EPS inverters);
    #  * with r_s = 12 mΩ (winding + MOSFETs + harness) and leakages of 25 µH
    #    (σ = 0.093) the voltage |u_s| reaches V_dc/√3 = 6.93 V at 4 N·m and
    #    ω_rm ≈ 130 rad/s (1240 rpm): base speed; above it the ECU weakens the
    #    field;
    #  * r'_r = 9 mΩ → rotor time constant 58 ms, slip 30 rad/s at 4 N·m.
    R_s_ohm=0.012,  # derived (see above)
    R_r_ohm=0.009,  # derived
    L_ls_H=25e-6,  # derived
    L_lr_H=25e-6,  # derived
    L_m_H=0.5e-3,  # derived
    pole_pairs=2,  # estimate: typical of EPS induction servo motors
    J_kgm2=4.0e-4,  # estimate: docs/model-reference.md "EPS servo, 12 V battery class ≈4e-4"
)
"""12 V EPS-class induction servo motor derived for steer-sil (peak ≈ 4 N·m)."""

SMALL_SCIM_1KW = MachineParams(
    # sourced: DOI 10.1109/EPEPEMC.2018.8522008 (docs/model-reference.md, "small SCIM")
    R_s_ohm=2.9338,
    R_r_ohm=1.355,
    L_ls_H=0.00587,
    L_lr_H=0.00587,
    L_m_H=0.14375,
    pole_pairs=2,
    J_kgm2=1.1e-3,
)
"""Small 1 kW, 3000 rpm squirrel-cage machine (sourced set, used in tests)."""

BUS_100HP_575V = MachineParams(
    # derived (docs/model-reference.md, "100 HP, 575 V, 60 Hz, 1780 rpm (seed 001)"): the
    # sourced MATLAB 100 HP / 460 V / 60 Hz preset (Modelica Buildings record
    # IM_100HP_460V_60Hz: Rs 0.03957, Rr' 0.02215, Lls = Llr' 0.000389,
    # Lm 0.01664) with every impedance × (575/460)² = 1.5625, so that the
    # torque–slip curve is unchanged at 575 V. Paper 001 names the machine
    # ("100 HP, 575 V, 60 Hz, 1780 rpm") but gives no circuit values.
    # Equivalent circuit at 575 V line-line: 100 HP (≈ 399 N·m, 123 A peak)
    # at 1784.5 rpm; at exactly 1780 rpm it gives ≈ 507 N·m.
    R_s_ohm=0.06183,  # derived: 0.03957 × 1.5625
    R_r_ohm=0.03461,  # derived: 0.02215 × 1.5625
    L_ls_H=0.000608,  # derived: 0.000389 × 1.5625
    L_lr_H=0.000608,  # derived: 0.000389 × 1.5625
    L_m_H=0.0260,  # derived: 0.01664 × 1.5625
    pole_pairs=2,  # sourced: MATLAB preset (1780 rpm at 60 Hz → 4 poles)
    J_kgm2=1.3,  # sourced: MATLAB preset rotor inertia
)
"""100 HP, 575 V, 60 Hz induction machine of the electric-bus steering (paper 001)."""


class MachineState(NamedTuple):
    """Flux linkages of the machine in the current reference frame (Wb)."""

    psi_qs: float
    psi_ds: float
    psi_qr: float
    psi_dr: float


def currents(
    psi_qs: float, psi_ds: float, psi_qr: float, psi_dr: float, p: MachineParams
) -> tuple[float, float, float, float]:
    """Stator and rotor currents from the flux linkages, inverse of eq. (15).

    Returns
    -------
    tuple of float
        ``(i_qs, i_ds, i_qr, i_dr)`` in A (peak).
    """
    Ls = p.L_s_H
    Lr = p.L_r_H
    Lm = p.L_m_H
    inv_det = 1.0 / (Ls * Lr - Lm * Lm)
    i_qs = (Lr * psi_qs - Lm * psi_qr) * inv_det
    i_ds = (Lr * psi_ds - Lm * psi_dr) * inv_det
    i_qr = (Ls * psi_qr - Lm * psi_qs) * inv_det
    i_dr = (Ls * psi_dr - Lm * psi_ds) * inv_det
    return i_qs, i_ds, i_qr, i_dr


def torque(psi_qr: float, psi_dr: float, i_qr: float, i_dr: float, pole_pairs: int) -> float:
    """Air-gap torque, eq. (16): m_E = 3/2·p_p·(Ψ_qr i_dr − Ψ_dr i_qr) (N·m)."""
    return 1.5 * pole_pairs * (psi_qr * i_dr - psi_dr * i_qr)


def derivative(
    x: MachineState | tuple[float, float, float, float],
    u_qs: float,
    u_ds: float,
    omega: float,
    omega_r: float,
    p: MachineParams,
) -> tuple[float, float, float, float]:
    """Flux-linkage derivatives, eqs (13)–(15), for applied stator voltages.

    Parameters
    ----------
    x : MachineState
        ``(Ψ_qs, Ψ_ds, Ψ_qr, Ψ_dr)`` in Wb.
    u_qs, u_ds : float
        Stator voltages in the frame (V, peak).
    omega : float
        Electrical angular velocity of the frame (rad/s).
    omega_r : float
        Electrical angular velocity of the rotor, p_p·ω_rm (rad/s).
    p : MachineParams
        Machine parameters.

    Returns
    -------
    tuple of float
        ``dΨ/dt`` in V.
    """
    psi_qs, psi_ds, psi_qr, psi_dr = x
    i_qs, i_ds, i_qr, i_dr = currents(psi_qs, psi_ds, psi_qr, psi_dr, p)
    slip = omega - omega_r
    return (
        u_qs - omega * psi_ds - p.R_s_ohm * i_qs,
        u_ds + omega * psi_qs - p.R_s_ohm * i_ds,
        -slip * psi_dr - p.R_r_ohm * i_qr,
        slip * psi_qr - p.R_r_ohm * i_dr,
    )


def rotate_frame(x: MachineState, delta_rad: float) -> MachineState:
    """Express the state in a frame advanced by ``delta_rad`` (electrical).

    With ``f_q + j f_d = F e^{j(Θ − φ)}``, advancing the frame angle Θ by Δ
    multiplies every space vector by ``e^{jΔ}``. Used when a new field angle
    from the ECU replaces the inverter's extrapolated one.
    """
    c = math.cos(delta_rad)
    s = math.sin(delta_rad)
    return MachineState(
        x.psi_qs * c - x.psi_ds * s,
        x.psi_qs * s + x.psi_ds * c,
        x.psi_qr * c - x.psi_dr * s,
        x.psi_qr * s + x.psi_dr * c,
    )


def equivalent_circuit_torque(
    u_peak_V: float, omega_e: float, omega_rm: float, p: MachineParams
) -> float:
    """Steady-state air-gap torque from the per-phase equivalent circuit (N·m).

    The classical T-circuit (stator ``r_s + jω_e L_ls``, magnetising branch
    ``jω_e L_m``, rotor ``r'_r/s + jω_e L_lr``) fed with a balanced sinusoidal
    voltage of peak amplitude ``u_peak_V`` and electrical frequency
    ``omega_e``. The air-gap power is ``3/2 |I'_r|² r'_r / s`` (peak phasors),
    and ``m_E = P_ag / (ω_e / p_p)``. Independent of eqs (13)–(16); used to
    check them.

    >>> round(equivalent_circuit_torque(0.0, 100.0, 0.0, EPS_12V), 6)
    0.0
    """
    if omega_e == 0.0:
        raise ValueError("equivalent_circuit_torque needs omega_e != 0, got 0.0")
    slip = (omega_e - p.pole_pairs * omega_rm) / omega_e
    if slip == 0.0:
        return 0.0
    z_s = complex(p.R_s_ohm, omega_e * p.L_ls_H)
    z_m = complex(0.0, omega_e * p.L_m_H)
    z_r = complex(p.R_r_ohm / slip, omega_e * p.L_lr_H)
    z_par = z_m * z_r / (z_m + z_r)
    i_s = u_peak_V / (z_s + z_par)
    i_r = i_s * z_m / (z_m + z_r)
    p_airgap = 1.5 * abs(i_r) ** 2 * p.R_r_ohm / slip
    return p_airgap * p.pole_pairs / omega_e


"""Average-value voltage-source inverter with field-frame PI current regulation.

Paper 000 (section 3.3, last paragraph): "a controlled stator current supply is
employed. The stator current components are realised by voltage supply with
additional current regulations." This module is that current supply: it holds
the ECU's last current references ``i*_ds, i*_qs`` and field angle (zero-order
hold, the angle advancing with ``ω*_e`` between frames), runs one PI regulator
per axis in the commanded field frame with cross-coupling decoupling, and
limits the voltage vector to the linear range of space-vector modulation,
``|u_s| ≤ V_dc/√3`` (peak phase voltage). Switching ripple and dead time are
averaged out (average-value model).

Tuning (internal model control): ``K_p = α·σL_s``, ``K_i = α·r_σ`` with the
transient resistance ``r_σ = r_s + r'_r (L_m/L'_r)²``, giving a first-order
closed loop of bandwidth α. Anti-windup by back-calculation.

Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from steer_sil.plant.induction_machine import MachineParams, MachineState, rotate_frame
from steer_sil.plant.kernel import KernelPart, compile_function, substitute

__all__ = [
    "BUS_575V_INVERTER",
    "DRIVE_BODY",
    "DRIVE_PRELUDE",
    "EPS_12V_INVERTER",
    "DriveRhs",
    "InverterParams",
    "PiGains",
    "drive_kernel",
    "make_drive_rhs",
    "pi_gains",
    "voltage",
]


@dataclass(frozen=True, slots=True)
class InverterParams:
    """Inverter and current-regulator parameters (SI units).

    Parameters
    ----------
    dc_voltage_V : float
        DC-link (battery) voltage V_dc (V).
    bandwidth_rad_s : float
        Closed-loop current bandwidth α (rad/s).
    modulation_limit : float
        Usable fraction of the SVPWM linear range V_dc/√3 (–), ≤ 1.
    overcurrent_A : float
        Peak current vector magnitude |i_s| (= the phase current amplitude in
        the amplitude-invariant transform) at which the inverter trips (A).
    trip_reset_s : float
        Shortest time an overcurrent trip stays latched (s); after it, the next
        command that switches the bridge off (``enable`` 0, or the command
        stream lost) clears the trip (see :class:`CommandLatch`).
    """

    dc_voltage_V: float
    bandwidth_rad_s: float
    modulation_limit: float = 0.98
    overcurrent_A: float = 160.0
    trip_reset_s: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dc_voltage_V) and 0.0 < self.dc_voltage_V <= 1000.0):
            raise ValueError(
                f"InverterParams.dc_voltage_V must be in (0, 1000] V, got {self.dc_voltage_V!r}"
            )
        if not (math.isfinite(self.bandwidth_rad_s) and 0.0 < self.bandwidth_rad_s <= 1e5):
            raise ValueError(
                "InverterParams.bandwidth_rad_s must be in (0, 1e5] rad/s, "
                f"got {self.bandwidth_rad_s!r}"
            )
        if not (0.0 < self.modulation_limit <= 1.0):
            raise ValueError(
                f"InverterParams.modulation_limit must be in (0, 1], got {self.modulation_limit!r}"
            )
        if not (math.isfinite(self.overcurrent_A) and self.overcurrent_A > 0.0):
            raise ValueError(
                f"InverterParams.overcurrent_A must be > 0 A, got {self.overcurrent_A!r}"
            )
        if not (math.isfinite(self.trip_reset_s) and 0.0 <= self.trip_reset_s <= 60.0):
            raise ValueError(
                f"InverterParams.trip_reset_s must be in [0, 60] s, got {self.trip_reset_s!r}"
            )

    @property
    def u_max_V(self) -> float:
        """Largest peak phase voltage of the average-value inverter (V)."""
        return self.modulation_limit * self.dc_voltage_V / math.sqrt(3.0)


EPS_12V_INVERTER = InverterParams(
    dc_voltage_V=12.0,  # nominal 12 V vehicle battery (REFERENCE.md "12 V battery class")
    bandwidth_rad_s=2.0 * math.pi * 800.0,  # estimate: ~1 kHz current loops of EPS inverters
    modulation_limit=0.98,  # estimate: dead-time and minimum-pulse margin
    overcurrent_A=160.0,  # estimate: MOSFET stage rating ≈ 1.6 × the 100 A ECU limit
    # estimate: 100 ms = 100 command periods; the ECU sees the trip in INV_Rotor (1 ms) and
    # INV_Status (10 ms) and must have switched the bridge off before a restart, and a shorted
    # output is not retried faster than 10 Hz
    trip_reset_s=0.1,
)
"""Inverter of the 12 V EPS servo (nominal battery, 800 Hz current loops)."""

BUS_575V_INVERTER = InverterParams(
    # estimate: DC link of a 575 V (line-line rms) drive fed by an active front
    # end or a traction battery of that class: 575·√2 ≈ 813 V, so that the
    # linear SVPWM range V_dc/√3 ≈ 469 V (peak phase) equals the machine's
    # rated phase voltage 575·√2/√3.
    dc_voltage_V=575.0 * math.sqrt(2.0),
    # estimate: 250 Hz closed-loop current bandwidth. IGBT drives of this size
    # switch at 2–8 kHz and reach f_sw/20 … f_sw/10 with synchronous sampling;
    # 250 Hz (5 kHz PWM) is 20× the machine's transient pole
    # r_σ/σL_s ≈ 79 rad/s (12.6 Hz), far above the steering mechanics
    # (≤ 50 Hz), and keeps α·h ≈ 0.4 for RK4 at 0.25 ms substeps.
    bandwidth_rad_s=2.0 * math.pi * 250.0,
    modulation_limit=0.98,  # estimate: dead-time and minimum-pulse margin
    # estimate: trip at ≈ 2.3 × the rated 123 A peak (87 A rms) of BUS_100HP_575V,
    # the usual 200–250 % short-time rating of industrial drives
    overcurrent_A=280.0,
    trip_reset_s=0.1,  # estimate: as EPS_12V_INVERTER (100 command periods)
)
"""Inverter of the 100 HP, 575 V bus steering motor (813 V DC link, 250 Hz loops)."""


@dataclass(frozen=True, slots=True)
class PiGains:
    """PI gains of both current regulators and the decoupling inductances."""

    kp_V_per_A: float
    ki_V_per_As: float
    sigma_Ls_H: float
    Ls_H: float


def pi_gains(inv: InverterParams, m: MachineParams) -> PiGains:
    """IMC tuning of the current regulators for machine ``m`` (see module doc)."""
    sigma_ls = m.sigma * m.L_s_H
    r_sigma = m.R_s_ohm + m.R_r_ohm * (m.L_m_H / m.L_r_H) ** 2
    return PiGains(
        kp_V_per_A=inv.bandwidth_rad_s * sigma_ls,
        ki_V_per_As=inv.bandwidth_rad_s * r_sigma,
        sigma_Ls_H=sigma_ls,
        Ls_H=m.L_s_H,
    )


def voltage(
    e_q: float,
    e_d: float,
    z_q: float,
    z_d: float,
    i_qs: float,
    i_ds: float,
    omega: float,
    g: PiGains,
    u_max: float,
) -> tuple[float, float, float, float, bool]:
    """Regulator output voltage and integrator derivatives.

    Parameters
    ----------
    e_q, e_d : float
        Current errors ``i* − i`` (A).
    z_q, z_d : float
        Integrator states (V).
    i_qs, i_ds : float
        Measured stator currents in the field frame (A).
    omega : float
        Electrical angular velocity of the field frame (rad/s).
    g : PiGains
        Gains from :func:`pi_gains`.
    u_max : float
        Voltage vector limit (V, peak).

    Returns
    -------
    tuple
        ``(u_q, u_d, dz_q/dt, dz_d/dt, limited)``: the applied (limited)
        voltages in V, the integrator derivatives in V/s and whether the
        voltage limit is active.
    """
    # decoupling: u_q ≈ ω L_s i_ds (back-EMF of the flux-producing current),
    # u_d ≈ −ω σL_s i_qs (leakage cross-coupling)
    u_q_raw = g.kp_V_per_A * e_q + z_q + omega * g.Ls_H * i_ds
    u_d_raw = g.kp_V_per_A * e_d + z_d - omega * g.sigma_Ls_H * i_qs
    mag = math.sqrt(u_q_raw * u_q_raw + u_d_raw * u_d_raw)
    ki = g.ki_V_per_As
    if mag <= u_max:
        return u_q_raw, u_d_raw, ki * e_q, ki * e_d, False
    k = u_max / mag
    u_q = u_q_raw * k
    u_d = u_d_raw * k
    # back-calculation anti-windup with tracking gain K_i/K_p (= r_σ/σL_s)
    kaw = ki / g.kp_V_per_A
    return (
        u_q,
        u_d,
        ki * e_q + kaw * (u_q - u_q_raw),
        ki * e_d + kaw * (u_d - u_d_raw),
        True,
    )


class InverterState:
    """Inverter states as sent in ``INV_Rotor.InverterState``."""

    OFF = 0
    RUNNING = 1
    FAULT_OFF = 2


FAULT_OVERCURRENT = 0x08
"""``INV_Status.InverterFault`` bit of an overcurrent trip (latched)."""

_TWO_PI = 2.0 * math.pi


class CommandLatch:
    """The inverter's command hold (zero-order hold) and its field frame.

    Holds the current references, the frame speed and the bridge enable between
    command frames; keeps the field angle (advanced with ω*_e each tick); and
    owns the inverter state and fault flags. The machine state lives in the
    plant's state vector: ``x[i0:i0+4]`` the flux linkages (Ψ_qs, Ψ_ds, Ψ_qr,
    Ψ_dr) and ``x[i0+4:i0+6]`` the two PI integrators, all in the field frame.
    Shared by the plants that drive an induction machine through this inverter
    (:mod:`steer_sil.plant.eps`, :mod:`steer_sil.plant.ebus`).

    **Overcurrent trip**: when the current magnitude at the end of a tick
    exceeds ``overcurrent_A`` the bridge opens (no torque), the state becomes
    ``FAULT_OFF`` (2, sent in INV_Rotor and INV_Status) and InverterFault bit 3
    is set. The trip is latched: commands are ignored until at least
    ``trip_reset_s`` has passed **and** a command switches the bridge off
    (``enable`` 0, or the command stream is lost). That command clears bit 3
    and the state becomes ``OFF``; the next enabled command restarts the
    bridge (the command stream "restarts"). An ECU that never drops its enable
    never gets the bridge back.

    Parameters
    ----------
    trip_reset_s : float
        Shortest latch time of a trip (s); the plants set it from
        :attr:`InverterParams.trip_reset_s`.

    Attributes
    ----------
    trips : int
        Overcurrent trips so far.
    trip_age_s : float
        Time since the last trip (s).
    """

    __slots__ = (
        "enable",
        "fault_bits",
        "field_angle_rad",
        "ids",
        "iqs",
        "omega",
        "state",
        "trip_age_s",
        "trip_reset_s",
        "trips",
    )

    def __init__(self, trip_reset_s: float = 0.1) -> None:
        self.ids = 0.0
        self.iqs = 0.0
        self.omega = 0.0
        self.enable = False
        self.field_angle_rad = 0.0
        self.state = InverterState.OFF
        self.fault_bits = 0
        self.trip_reset_s = float(trip_reset_s)
        self.trip_age_s = 0.0
        self.trips = 0

    def apply(
        self,
        x: list[float],
        i0: int,
        m: MachineParams,
        command: tuple[float, float, float, float, bool] | None,
        fault_bits: int,
    ) -> None:
        """Latch ``(i*_ds, i*_qs, θ*_e, ω*_e, enable)`` for the following tick(s).

        ``None`` (command lost) or ``enable`` False switch the bridge off. A new
        field angle that differs from the extrapolated one re-expresses the
        electrical state in the new frame
        (:func:`steer_sil.plant.induction_machine.rotate_frame`), so the stationary
        quantities stay continuous. After an overcurrent trip the bridge stays
        off until the trip is cleared (class docstring). ``fault_bits``: the
        receive-side flags to report (the overcurrent bit is kept).
        """
        self.fault_bits = (self.fault_bits & FAULT_OVERCURRENT) | (fault_bits & ~FAULT_OVERCURRENT)
        if self.state == InverterState.FAULT_OFF:
            off = command is None or not command[4]
            if not (off and self.trip_age_s >= self.trip_reset_s - 1e-12):
                return
            self.fault_bits &= ~FAULT_OVERCURRENT
            self.state = InverterState.OFF
        if command is None or not command[4]:
            if self.enable:
                self.switch_off(x, i0, m)
            self.enable = False
            self.omega = 0.0 if command is None else command[3]
            self.state = InverterState.OFF
            return
        ids, iqs, angle, omega, _ = command
        delta = (angle - self.field_angle_rad + math.pi) % _TWO_PI - math.pi
        if delta != 0.0:
            rot = rotate_frame(MachineState(*x[i0:i0 + 4]), delta)
            zq, zd = x[i0 + 4], x[i0 + 5]
            cs, sn = math.cos(delta), math.sin(delta)
            x[i0:i0 + 6] = [*rot, zq * cs - zd * sn, zq * sn + zd * cs]
        self.field_angle_rad = angle % _TWO_PI
        self.ids = ids
        self.iqs = iqs
        self.omega = omega
        self.enable = True
        self.state = InverterState.RUNNING

    @staticmethod
    def switch_off(x: list[float], i0: int, m: MachineParams) -> None:
        """Open the bridge: i_s = 0, so Ψ_s = (L_m/L_r)Ψ_r; integrators cleared."""
        k = m.L_m_H / m.L_r_H
        x[i0] = k * x[i0 + 2]
        x[i0 + 1] = k * x[i0 + 3]
        x[i0 + 4] = x[i0 + 5] = 0.0

    def end_tick(
        self, x: list[float], i0: int, m: MachineParams, dt_s: float, i_mag_A: float,
        overcurrent_A: float,
    ) -> None:
        """Advance the field angle by ω*_e·dt (exactly) and trip on overcurrent."""
        self.field_angle_rad = (self.field_angle_rad + self.omega * dt_s) % _TWO_PI
        if self.state == InverterState.FAULT_OFF:
            self.trip_age_s += dt_s
        elif self.enable and i_mag_A > overcurrent_A:
            self.fault_bits |= FAULT_OVERCURRENT
            self.switch_off(x, i0, m)
            self.enable = False
            self.state = InverterState.FAULT_OFF
            self.trip_age_s = 0.0
            self.trips += 1


DriveRhs = Callable[
    [float, float, float, float, float, float, float, float, float, float, bool],
    tuple[float, float, float, float, float, float, float],
]
"""``(Ψ_qs, Ψ_ds, Ψ_qr, Ψ_dr, z_q, z_d, i*_ds, i*_qs, ω, ω_r, enabled) ->
(dΨ_qs, dΨ_ds, dΨ_qr, dΨ_dr, dz_q, dz_d, m_E)``."""


DRIVE_BODY = """
slip = omega - omega_r
if enabled:
    i_qs = a_s * psi_qs - b_s * psi_qr
    i_ds = a_s * psi_ds - b_s * psi_dr
    i_qr = a_r * psi_qr - b_s * psi_qs
    i_dr = a_r * psi_dr - b_s * psi_ds
    e_q = iqs_ref - i_qs
    e_d = ids_ref - i_ds
    uq = kp * e_q + zq + w_Ls * i_ds
    ud = kp * e_d + zd - w_sLs * i_qs
    mag = sqrt(uq * uq + ud * ud)
    if mag <= u_max:
        limited = False
        d_zq = ki * e_q
        d_zd = ki * e_d
    else:
        limited = True
        k_lim = u_max / mag
        uqs = uq * k_lim
        uds = ud * k_lim
        d_zq = ki * e_q + kaw * (uqs - uq)
        d_zd = ki * e_d + kaw * (uds - ud)
        uq = uqs
        ud = uds
    d_psi_qs = uq - omega * psi_ds - Rs * i_qs
    d_psi_ds = ud + omega * psi_qs - Rs * i_ds
    d_psi_qr = -slip * psi_dr - Rr * i_qr
    d_psi_dr = slip * psi_qr - Rr * i_dr
    m_e = tq * (psi_qr * i_dr - psi_dr * i_qr)
else:
    i_qs = i_ds = uq = ud = m_e = 0.0
    limited = False
    i_qr = psi_qr * inv_Lr
    i_dr = psi_dr * inv_Lr
    d_psi_qr = -slip * psi_dr - Rr * i_qr
    d_psi_dr = slip * psi_qr - Rr * i_dr
    d_psi_qs = k_off * d_psi_qr
    d_psi_ds = k_off * d_psi_dr
    d_zq = -zq * 1e3
    d_zd = -zd * 1e3
"""
"""Kernel statements (:mod:`steer_sil.plant.kernel`) of the machine, eqs 13–16, fed by the
current regulators of :func:`voltage`, in the field frame.

Reads the flux linkages ``psi_qs psi_ds psi_qr psi_dr`` and integrators ``zq zd``,
the held ``ids_ref iqs_ref omega enabled``, the rotor's electrical speed ``omega_r``
(set by the plant's statements before these) and ``w_Ls``, ``w_sLs`` (the prelude
:data:`DRIVE_PRELUDE`). Sets the derivatives ``d_psi_qs d_psi_ds d_psi_qr d_psi_dr
d_zq d_zd``, the air-gap torque ``m_e`` and, for the sensors and the truth,
``i_qs i_ds i_qr i_dr uq ud limited``. With the bridge off the stator is open:
i_s = 0, Ψ_s = (L_m/L_r)Ψ_r, the integrators bleed off, no torque."""

DRIVE_PRELUDE = """
w_Ls = omega * gLs
w_sLs = omega * gsLs
"""
"""Once per tick: the decoupling gains ω L_s and ω σL_s of the held frame speed."""


def drive_kernel(m: MachineParams, g: PiGains, u_max: float) -> KernelPart:
    """The constants of :data:`DRIVE_BODY` for machine ``m``, gains ``g`` and limit ``u_max``.

    The same arithmetic as :func:`steer_sil.plant.induction_machine.derivative` fed by
    :func:`voltage` with the currents written ``i_s = a_s Ψ_s − b_s Ψ_r``,
    ``i_r = a_r Ψ_r − b_s Ψ_s``; the tests hold the two to each other.
    """
    Ls, Lr, Lm = m.L_s_H, m.L_r_H, m.L_m_H
    inv_det = 1.0 / (Ls * Lr - Lm * Lm)
    kp, ki = g.kp_V_per_A, g.ki_V_per_As
    consts = {
        "a_s": Lr * inv_det, "b_s": Lm * inv_det, "a_r": Ls * inv_det,
        "Rs": m.R_s_ohm, "Rr": m.R_r_ohm, "tq": 1.5 * m.pole_pairs,
        "kp": kp, "ki": ki, "kaw": ki / kp, "gLs": g.Ls_H, "gsLs": g.sigma_Ls_H,
        "k_off": Lm / Lr, "inv_Lr": 1.0 / Lr, "u_max": u_max,
    }
    return KernelPart(DRIVE_BODY, consts, DRIVE_PRELUDE)


def make_drive_rhs(m: MachineParams, g: PiGains, u_max: float) -> DriveRhs:
    """Machine (eqs 13–16) + current regulators (:func:`voltage`) as one generated function.

    :data:`DRIVE_BODY` compiled with the constants of :func:`drive_kernel`; the
    plants inline the same statements into their whole RK4 tick (:mod:`steer_sil.plant.kernel`).
    """
    part = drive_kernel(m, g, u_max)
    args = ("psi_qs, psi_ds, psi_qr, psi_dr, zq, zd, ids_ref, iqs_ref, omega, omega_r, "
            "enabled")
    src = "\n".join([
        f"def drive({args}, sqrt=sqrt):",
        *("    " + ln for ln in (part.prelude + part.body).strip("\n").splitlines()),
        "    return (d_psi_qs, d_psi_ds, d_psi_qr, d_psi_dr, d_zq, d_zd, m_e)",
    ]) + "\n"
    fn: DriveRhs = compile_function(substitute(src, part.consts), "drive", {"sqrt": math.sqrt})
    return fn

"""Indirect rotor-field-oriented control of the induction servo motor (paper 000, sec. 3.3).

Given the motor torque reference m*_E and the measured mechanical rotor speed
ω_rm, one control step computes the stator current references in the
rotor-field frame and the field angle, exactly as paper 000, eqs. (24)–(26):

* (24)  i*_ds = (L'_r / (r'_r L_m)) · dΨ*/dt + Ψ*/L_m
* (25)  i*_qs = (2/3) (1/p_p) (L'_r/L_m) · m*_E / Ψ*
* (26)  ω*_e  = ω_r + (r'_r L_m / L'_r) · i*_qs / Ψ* = ω_r + ω*_2,   ω_r = p_p·ω_rm

and θ*_e by integrating ω*_e (forward Euler, exact for the constant ω*_e the
plant holds over one period): θ*_e(t_{k+1}) = θ*_e(t_k) + ω*_e(t_k)·dt. The angle
sent to the inverter is advanced by ``field_angle_advance_s`` because the plant
applies a command from the start of the next period:
θ_sent = θ*_e(t_k) + ω*_e(t_k)·advance, wrapped to [0, 2π).

Flux reference Ψ* = r(t)·Ψ_w(ω_f):

* r(t) = ½(1 − cos(π t/T_ramp)) for 0 ≤ t < T_ramp, 1 after — a raised-cosine
  build-up from 0 to 1, so dΨ*/dt is finite and continuous (0 at both ends) and
  i*_ds of eq. (24) is continuous;
* Ψ_w = Ψ_rated · clamp(ω_base/ω_f, flux_floor_ratio, 1): flux weakening above the
  base speed, where ω_f is |ω_rm| through a first-order low-pass with time
  constant ``speed_filter_time_s``.

dΨ*/dt (the derivative term of eq. 24) = r'(t)·Ψ_w + r(t)·dΨ_w/dt:

* r'(t) analytically (derivative of the raised cosine);
* dΨ_w/dt as the exact mean rate of Ψ_w over the coming period,
  (Ψ_w(ω_f(t_{k+1})) − Ψ_w(ω_f(t_k)))/dt. The filter state at t_{k+1} is already
  known at t_k (exact ZOH update with the speed measured at t_k), so this is a
  *forward* difference without delay; it is exact across the base-speed corner
  and the floor, and the low-pass bounds it (a speed step of Δω gives at most
  |∂Ψ_w/∂ω|·Δω·(1 − e^(−dt/τ_f))/dt).

Ψ* itself never jumps (ω_f is continuous).

Limits: |m*_E| ≤ ``torque_limit_Nm``; |i*_ds| ≤ I_max first (priority to the
flux), then |i*_qs| ≤ √(I_max² − i*_ds²); the sign of i*_qs follows m*_E. While
Ψ* is (near) zero — at the start of the flux build — no torque is produced:
i*_qs = 0 and ω*_2 = 0.

Conventions: amplitude-invariant q–d–0 transform of eq. (13) (factor 2/3), so
currents are phase peak values and the torque is eq. (16) with the factor 3/2.

The step follows python-control's discrete convention,
``step(state, inputs, dt, constants) -> (state_next, output)``, with the model
constants precomputed once by :func:`foc_constants`. Pure Python floats (runs at
1 kHz).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from steer_sil.ecu.calibration import FocParams, MotorParams

__all__ = [
    "FocConstants",
    "FocInput",
    "FocOutput",
    "FocState",
    "foc_constants",
    "initial_state",
    "steady_state_torque",
    "step",
    "wrap_angle",
]

TWO_PI = 2.0 * math.pi


class FocConstants(NamedTuple):
    """Precomputed constants of one motor + FOC parameter set (SI units)."""

    pole_pairs: float
    """p_p."""
    lm: float
    """L_m, H."""
    k_ids_dot: float
    """L'_r / (r'_r L_m), A·s/Wb (eq. 24, derivative term)."""
    k_ids: float
    """1 / L_m, A/Wb (eq. 24)."""
    k_iqs: float
    """(2/3)(1/p_p)(L'_r/L_m), A·Wb/(N·m) (eq. 25)."""
    k_slip: float
    """r'_r L_m / L'_r, Ω (eq. 26): ω*_2 = k_slip · i*_qs / Ψ*."""
    rated_flux: float
    """Ψ_rated, Wb."""
    base_speed: float
    """ω_base, rad/s mechanical."""
    floor_ratio: float
    """Ψ floor as a fraction of Ψ_rated."""
    ramp_time: float
    """Raised-cosine flux ramp time, s."""
    filter_time: float
    """Speed low-pass time constant, s."""
    current_limit: float
    """I_max (peak), A."""
    torque_limit: float
    """|m*_E| limit, N·m."""
    advance: float
    """Field-angle advance, s."""
    flux_eps: float
    """Ψ* below which no torque is produced, Wb (1e-6·Ψ_rated)."""


def foc_constants(motor: MotorParams, foc: FocParams) -> FocConstants:
    """Precompute the constants of eqs. (24)–(26) once.

    Parameters
    ----------
    motor : MotorParams
    foc : FocParams

    Returns
    -------
    FocConstants

    Examples
    --------
    >>> from steer_sil.ecu.calibration import EPS_MOTOR, FocParams
    >>> c = foc_constants(EPS_MOTOR, FocParams())
    >>> round(c.k_ids * c.rated_flux, 6)  # rated i_ds, A
    40.0
    """
    lr = motor.rotor_inductance_H
    lm = motor.magnetizing_H
    rr = motor.rotor_resistance_ohm
    pp = float(motor.pole_pairs)
    return FocConstants(
        pole_pairs=pp,
        lm=lm,
        k_ids_dot=lr / (rr * lm),
        k_ids=1.0 / lm,
        k_iqs=(2.0 / 3.0) * (1.0 / pp) * (lr / lm),
        k_slip=rr * lm / lr,
        rated_flux=foc.rated_flux_Wb,
        base_speed=foc.base_speed_rad_s,
        floor_ratio=foc.flux_floor_ratio,
        ramp_time=foc.flux_ramp_time_s,
        filter_time=foc.speed_filter_time_s,
        current_limit=foc.current_limit_A,
        torque_limit=foc.torque_limit_Nm,
        advance=foc.field_angle_advance_s,
        flux_eps=1e-6 * foc.rated_flux_Wb,
    )


class FocState(NamedTuple):
    """State of the FOC at t_k."""

    ramp_time_s: float
    """Time since the flux build started (clamped to the ramp time), s."""
    speed_filt_rad_s: float
    """Low-passed |ω_rm|, rad/s."""
    field_angle_rad: float
    """θ*_e(t_k), electrical, stationary frame, [0, 2π)."""


class FocInput(NamedTuple):
    """Inputs of one step."""

    enable: bool
    """Inverter enabled: build/hold the flux (False: currents 0, flux ramp reset)."""
    motor_torque_ref_Nm: float
    """m*_E at the rotor, N·m (before the torque limit)."""
    rotor_speed_rad_s: float
    """ω_rm, mechanical, rad/s."""


class FocOutput(NamedTuple):
    """Outputs of one step (the command for the period t_k … t_{k+1})."""

    ids_ref_A: float
    """i*_ds, A (peak)."""
    iqs_ref_A: float
    """i*_qs, A (peak)."""
    field_angle_rad: float
    """θ*_e(t_k) + ω*_e·advance, wrapped to [0, 2π), rad electrical."""
    field_speed_rad_s: float
    """ω*_e, rad/s electrical."""
    slip_speed_rad_s: float
    """ω*_2, rad/s electrical."""
    flux_ref_Wb: float
    """Ψ*, Wb."""
    flux_ref_dot_Wb_s: float
    """dΨ*/dt, Wb/s."""
    torque_Nm: float
    """Torque commanded after the limits, (3/2) p_p (L_m/L'_r) Ψ* i*_qs, N·m."""
    flux_ready: bool
    """True once the flux build-up ramp has finished."""


def initial_state(rotor_speed_rad_s: float = 0.0) -> FocState:
    """State before the flux build: no ramp progress, filter at |ω_rm|, θ*_e = 0.

    >>> initial_state(-50.0)
    FocState(ramp_time_s=0.0, speed_filt_rad_s=50.0, field_angle_rad=0.0)
    """
    return FocState(0.0, abs(rotor_speed_rad_s), 0.0)


def wrap_angle(x: float) -> float:
    """Wrap an angle to [0, 2π), rad.

    >>> wrap_angle(-0.5 * math.pi) == 1.5 * math.pi, wrap_angle(2.0 * math.pi)
    (True, 0.0)
    """
    x = math.fmod(x, TWO_PI)
    if x < 0.0:
        x += TWO_PI
    if x >= TWO_PI:
        x -= TWO_PI
    return x


def _weakened_flux(speed: float, c: FocConstants) -> float:
    """Ψ_w = Ψ_rated · clamp(ω_base/|ω|, floor, 1), Wb."""
    if speed <= c.base_speed:
        return c.rated_flux
    ratio = c.base_speed / speed
    if ratio < c.floor_ratio:
        ratio = c.floor_ratio
    return c.rated_flux * ratio


def step(state: FocState, u: FocInput, dt: float, c: FocConstants) -> tuple[FocState, FocOutput]:
    """One control step of the indirect rotor-field-oriented control.

    Parameters
    ----------
    state : FocState
        State at t_k.
    u : FocInput
        Inputs at t_k.
    dt : float
        Control period, s.
    c : FocConstants
        From :func:`foc_constants`.

    Returns
    -------
    (FocState, FocOutput)
        State at t_{k+1} and the command for the period starting at t_k.

    Examples
    --------
    >>> from steer_sil.ecu.calibration import EPS_MOTOR, FocParams
    >>> c = foc_constants(EPS_MOTOR, FocParams())
    >>> s = FocState(c.ramp_time, 0.0, 0.0)           # flux built, standstill
    >>> s, y = step(s, FocInput(True, 1.0, 0.0), 1e-3, c)
    >>> round(y.ids_ref_A, 6), round(y.iqs_ref_A, 4), round(y.slip_speed_rad_s, 4)
    (40.0, 17.5, 7.5)
    """
    omega_rm = u.rotor_speed_rad_s
    omega_r = c.pole_pairs * omega_rm
    w_abs = -omega_rm if omega_rm < 0.0 else omega_rm
    wf = state.speed_filt_rad_s
    # first-order low-pass on |ω_rm|, exact (ZOH) update over one period
    wf_next = wf + (w_abs - wf) * (1.0 - math.exp(-dt / c.filter_time))

    if not u.enable:
        theta = state.field_angle_rad
        out = FocOutput(
            0.0, 0.0, wrap_angle(theta + omega_r * c.advance), omega_r, 0.0, 0.0, 0.0, 0.0, False
        )
        return FocState(0.0, wf_next, wrap_angle(theta + omega_r * dt)), out

    # raised-cosine flux build-up
    tr = state.ramp_time_s
    if tr >= c.ramp_time:
        ramp = 1.0
        ramp_dot = 0.0
        ready = True
        tr_next = c.ramp_time
    else:
        a = math.pi * tr / c.ramp_time
        ramp = 0.5 * (1.0 - math.cos(a))
        ramp_dot = 0.5 * math.pi / c.ramp_time * math.sin(a)
        ready = False
        tr_next = tr + dt
        if tr_next > c.ramp_time:
            tr_next = c.ramp_time

    # flux weakening above the base speed, with a floor; its rate over the coming
    # period from the (already known) filter state at t_(k+1)
    psi_w = _weakened_flux(wf, c)
    psi_w_dot = (_weakened_flux(wf_next, c) - psi_w) / dt
    psi = ramp * psi_w
    psi_dot = ramp_dot * psi_w + ramp * psi_w_dot

    # eq. (24), priority to the flux current
    imax = c.current_limit
    ids = c.k_ids_dot * psi_dot + c.k_ids * psi
    if ids > imax:
        ids = imax
    elif ids < -imax:
        ids = -imax

    m = u.motor_torque_ref_Nm
    tl = c.torque_limit
    if m > tl:
        m = tl
    elif m < -tl:
        m = -tl
    if psi > c.flux_eps and m != 0.0:
        iqs = c.k_iqs * m / psi  # eq. (25)
        iq_max = math.sqrt(imax * imax - ids * ids)
        if iqs > iq_max:
            iqs = iq_max
        elif iqs < -iq_max:
            iqs = -iq_max
        omega2 = c.k_slip * iqs / psi  # eq. (26)
        torque = iqs * psi / c.k_iqs
    else:
        iqs = 0.0
        omega2 = 0.0
        torque = 0.0
    omega_e = omega_r + omega2
    theta = state.field_angle_rad
    out = FocOutput(
        ids,
        iqs,
        wrap_angle(theta + omega_e * c.advance),
        omega_e,
        omega2,
        psi,
        psi_dot,
        torque,
        ready,
    )
    return FocState(tr_next, wf_next, wrap_angle(theta + omega_e * dt)), out


def steady_state_torque(
    ids_A: float, iqs_A: float, omega_slip_rad_s: float, motor: MotorParams
) -> float:
    """Steady-state air-gap torque from the equivalent circuit, N·m.

    Sinusoidal steady state in the synchronous frame with the stator currents
    imposed (current-fed machine): the rotor mesh of the T equivalent circuit,
    seen at slip frequency ω_2, is

        0 = r'_r·I_r + jω_2·(L_m·I_s + L'_r·I_r)   ⇒   I_r = −jω_2 L_m I_s / (r'_r + jω_2 L'_r)

    and the torque is the air-gap power over the synchronous mechanical speed,
    m = (3/2)·p_p·r'_r·|I_r|²/ω_2 (peak-value phasors, hence 3/2; the limit
    ω_2 → 0 gives 0). This uses neither the field orientation nor eq. (19), so
    it is an independent check of eqs. (24)–(26).

    Parameters
    ----------
    ids_A, iqs_A : float
        Stator current components (peak, any synchronous frame), A.
    omega_slip_rad_s : float
        Slip frequency ω_2 = ω_e − ω_r, rad/s electrical.
    motor : MotorParams

    Returns
    -------
    float
        Air-gap torque, N·m (sign of ω_2).

    Examples
    --------
    >>> from steer_sil.ecu.calibration import EPS_MOTOR
    >>> round(steady_state_torque(40.0, 17.5, 7.5, EPS_MOTOR), 6)
    1.0
    """
    w2 = omega_slip_rad_s
    if w2 == 0.0:
        return 0.0
    i_s = complex(ids_A, iqs_A)
    rr = motor.rotor_resistance_ohm
    i_r = -1j * w2 * motor.magnetizing_H * i_s / complex(rr, w2 * motor.rotor_inductance_H)
    return 1.5 * motor.pole_pairs * rr * abs(i_r) ** 2 / w2

"""A user ECU for the ``eps`` system: P + lead assist on the hand torque, simple FOC.

This is the kind of ECU a user brings to steer-sil: a Python class that
subclasses :class:`steer_sil.extend.EcuBase` (or implements the
``EcuAdapter`` protocol), named on the command line or in a scenario::

    steer-sil run eps-standstill-sine --ecu examples/user_ecu/p_lead_ecu.py:PLeadAssistEcu

steer-sil runs it as the ECU process, on the same bus, with the same plant,
recorder and pass criteria as the bundled ECU.

Control law (one 1 ms cycle)
----------------------------
Assist, at the steering pinion (a constant boost instead of the bundled
speed-dependent support map)::

    M_H,c  = M_H + T_lead · s/(τ s + 1) · M_H        (lead on the torque sensor)
    M*_E   = K_a · M_H,c                             (P assist)
    m*_E   = clamp(M*_E / i_gear, ±m_max)            (at the rotor)

The lead term is what keeps the loop stable: with K_a ≈ 14 the steering wheel
would otherwise ring against the torsion bar at some 30 Hz (the same reason the
bundled ECU shapes its sensor signal before the map).

Indirect rotor-flux-oriented control, with the flux weakened above the base
speed (the 12 V supply cannot drive the rated flux faster)::

    Ψ*     = Ψ_rated · min(1, ω_base / |ω_rm|_filtered)
    i*_ds  = Ψ*/L_m + (τ_r/L_m) · dΨ*/dt                (field current, from enable)
    Ψ̂_r    ← Ψ̂_r + (L_m i*_ds − Ψ̂_r)(1 − e^(−dt/τ_r))  (rotor-flux current model)
    i*_qs  = (2/3)(1/p)(L'_r/L_m) · m*_E / Ψ̂_r          (torque current)
    ω*_e   = p ω_rm + (r'_r L_m / L'_r) · i*_qs / Ψ̂_r   (rotor speed + slip)
    θ*_e   ← θ*_e + ω*_e dt

The angle sent is the one at the start of the next period, because the
inverter applies a command from there (zero-order hold).

Supervision: every input frame's CRC and alive counter are checked (CRC error
and counter jump: frame not used, counted); an input silent for three of its
cycles is timed out. Any of these puts the ECU in FAULT (no torque, bridge
off) until every input has delivered ``recovery_frames`` good frames in a row;
then the flux is built again. The counts appear in ``ecu.json`` under
``controller.inputs``, where the run's ``e2e_errors`` criterion finds them.

Limits (stated honestly)
------------------------
* No speed-dependent assist, no driver-override or rate limits, no rotor
  plausibility check, no flux floor, a step in i*_ds at enable (no soft flux
  build-up): fine for steering a parked car, not a product.
* The motor parameters are those of the ``eps`` plant (below); a different
  motor needs its own numbers, and a wrong rotor time constant shows up as a
  torque-tracking error.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from steer_sil.extend import (
    Codec,
    Decoded,
    EcuBase,
    EcuStatus,
    InvRotor,
    MotorCmd,
    Scenario,
    TasTorque,
)

__all__ = ["AssistParams", "InputSupervisor", "MotorModel", "PLeadAssistEcu"]

TWO_PI = 2.0 * math.pi

# ECU_Status.EcuState values (eps.dbc)
INIT, FLUX_BUILD, ASSIST, FAULT = 0, 1, 2, 4


@dataclass(frozen=True, slots=True)
class MotorModel:
    """The induction servo motor as the field orientation needs it.

    ======================  ====  =========================================
    field                   unit  meaning
    ======================  ====  =========================================
    pole_pairs              -     p
    rotor_resistance_ohm    Ω     r'_r (referred to the stator)
    rotor_leakage_H         H     L'_lr
    magnetizing_H           H     L_m
    ======================  ====  =========================================

    Source: the ``[motor]`` table of steer-sil's bundled ``eps`` calibration,
    a derived 12 V EPS-class set with the same numbers as the plant's motor.
    """

    pole_pairs: int = 2
    rotor_resistance_ohm: float = 0.009
    rotor_leakage_H: float = 25e-6
    magnetizing_H: float = 0.5e-3

    def __post_init__(self) -> None:
        for name in ("rotor_resistance_ohm", "rotor_leakage_H", "magnetizing_H"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"MotorModel.{name} must be > 0, got {v!r}")
        if self.pole_pairs < 1:
            raise ValueError(f"MotorModel.pole_pairs must be >= 1, got {self.pole_pairs!r}")

    @property
    def rotor_inductance_H(self) -> float:
        """L'_r = L'_lr + L_m, H."""
        return self.rotor_leakage_H + self.magnetizing_H

    @property
    def rotor_time_constant_s(self) -> float:
        """τ_r = L'_r / r'_r, s (58.3 ms for the defaults)."""
        return self.rotor_inductance_H / self.rotor_resistance_ohm


@dataclass(frozen=True, slots=True)
class AssistParams:
    """Assist law, flux and limits.

    ============================  =====  ==============================================
    field                         unit   meaning (source)
    ============================  =====  ==============================================
    assist_gain                   -      K_a, support torque per hand torque
                                         (engineering estimate: a parked car's rack
                                         load of ≈ 35 N·m at the pinion is then held
                                         with ≈ 2.3 N·m at the wheel)
    lead_time_s                   s      T_lead of the lead filter (as the bundled
                                         ECU's compensation)
    derivative_filter_s           s      τ of the lead filter's derivative
    gear_ratio                    -      motor : pinion (eps calibration: 20)
    max_motor_torque_Nm           N·m    |m*_E| limit (the motor's ≈ 4 N·m peak)
    rated_flux_Wb                 Wb     Ψ_rated (eps calibration: 0.02 Wb, i_ds = 40 A)
    base_speed_rad_s              rad/s  mechanical speed above which the flux is
                                         weakened (eps calibration: 110 rad/s, the
                                         12 V battery's limit)
    speed_filter_s                s      low-pass on |ω_rm| for the flux weakening
    current_limit_A               A      |i_s| peak, priority to i_ds (eps: 100 A)
    flux_ready_ratio              -      assist starts when Ψ̂_r ≥ this · Ψ*
    timeout_cycles                -      an input silent this many of its cycles
                                         is timed out (AUTOSAR-style, as the plant)
    recovery_frames               -      good frames in a row to leave FAULT
    ============================  =====  ==============================================
    """

    assist_gain: float = 14.0
    lead_time_s: float = 0.01
    derivative_filter_s: float = 0.002
    gear_ratio: float = 20.0
    max_motor_torque_Nm: float = 4.0
    rated_flux_Wb: float = 0.02
    base_speed_rad_s: float = 110.0
    speed_filter_s: float = 0.005
    current_limit_A: float = 100.0
    flux_ready_ratio: float = 0.95
    timeout_cycles: int = 3
    recovery_frames: int = 50

    def __post_init__(self) -> None:
        positive = ("assist_gain", "derivative_filter_s", "gear_ratio", "max_motor_torque_Nm",
                    "rated_flux_Wb", "base_speed_rad_s", "speed_filter_s", "current_limit_A")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"AssistParams.{name} must be > 0, got {v!r}")
        if not (math.isfinite(self.lead_time_s) and 0.0 <= self.lead_time_s <= 0.1):
            raise ValueError(f"AssistParams.lead_time_s must be in [0, 0.1] s, "
                             f"got {self.lead_time_s!r}")
        if not 0.0 < self.flux_ready_ratio < 1.0:
            raise ValueError(f"AssistParams.flux_ready_ratio must be in (0, 1), "
                             f"got {self.flux_ready_ratio!r}")
        if self.timeout_cycles < 1 or self.recovery_frames < 1:
            raise ValueError("AssistParams.timeout_cycles and recovery_frames must be >= 1, "
                             f"got {self.timeout_cycles!r}, {self.recovery_frames!r}")


class InputSupervisor:
    """E2E supervision of one input: CRC, alive counter (mod 16), timeout.

    Parameters
    ----------
    name : str
        DBC message name.
    cycle_s : float
        The message's cycle time, s.
    timeout_cycles, recovery_frames : int
        See :class:`AssistParams`.
    """

    def __init__(self, name: str, cycle_s: float, timeout_cycles: int,
                 recovery_frames: int) -> None:
        self.name = name
        self.timeout_s = timeout_cycles * cycle_s * (1.0 + 1e-6)
        self.recovery_frames = recovery_frames
        self.last_counter: int | None = None
        self.last_ok_t: float | None = None
        self.good_in_row = 0
        self.ok_frames = 0
        self.repeats = 0
        self.crc_errors = 0
        self.sequence_errors = 0
        self.timeouts = 0
        self.length_errors = 0
        self._timed_out = False

    def frame(self, counter: int | None, crc_ok: bool | None, t: float) -> bool:
        """Judge one received frame at ``t`` (s); True when its values may be used."""
        if crc_ok is False:
            self.crc_errors += 1
            self.good_in_row = 0
            return False
        if counter is not None and self.last_counter is not None:
            step = (counter - self.last_counter) % 16
            if step == 0:
                self.repeats += 1
                return False
            if step != 1:
                self.sequence_errors += 1
                self.good_in_row = 0
                self.last_counter = counter
                return False
        self.last_counter = counter
        self.last_ok_t = t
        self.ok_frames += 1
        self.good_in_row += 1
        self._timed_out = False
        return True

    def bad_length(self) -> None:
        """A frame of this input with the wrong length."""
        self.length_errors += 1
        self.good_in_row = 0

    def valid(self, t: float) -> bool:
        """Whether the input is usable at ``t`` (s): fresh and recovered."""
        if self.last_ok_t is None:
            return False
        if t - self.last_ok_t > self.timeout_s:
            if not self._timed_out:
                self.timeouts += 1
                self._timed_out = True
            self.good_in_row = 0
            return False
        return self.good_in_row >= self.recovery_frames or self.errors == 0

    @property
    def errors(self) -> int:
        """CRC + counter + timeout + length errors so far."""
        return self.crc_errors + self.sequence_errors + self.timeouts + self.length_errors

    def counts(self) -> dict[str, int]:
        """The counts, named as the run analysis reads them."""
        return {"ok_frames": self.ok_frames, "repeats": self.repeats,
                "crc_errors": self.crc_errors, "sequence_errors": self.sequence_errors,
                "timeouts": self.timeouts, "length_errors": self.length_errors}


class PLeadAssistEcu(EcuBase):
    """P + lead assist on the hand torque with indirect rotor-flux-oriented control.

    Parameters
    ----------
    scenario : Scenario
        The scenario being run (unused: the ECU has no scenario keys).
    codec : Codec
        The ``eps`` codec (cycle times of the inputs, the control period).
    motor : MotorModel, optional
    params : AssistParams, optional
    """

    inputs = ("TAS_Torque", "INV_Rotor")
    outputs = ("ECU_MotorCmd", "ECU_Status")

    def __init__(self, scenario: Scenario, codec: Codec, motor: MotorModel | None = None,
                 params: AssistParams | None = None) -> None:
        super().__init__(scenario, codec)
        self.motor = motor or MotorModel()
        self.p = p = params or AssistParams()
        m = self.motor
        dt = self.period_s
        self.sup = {n: InputSupervisor(n, codec.cycle_time_s(n), p.timeout_cycles,
                                       p.recovery_frames) for n in self.inputs}
        # constants of the current model, eqs. of the module docstring
        self._flux_gain = 1.0 - math.exp(-dt / m.rotor_time_constant_s)
        self._k_iqs = (2.0 / 3.0) / m.pole_pairs * m.rotor_inductance_H / m.magnetizing_H
        self._k_slip = m.rotor_resistance_ohm * m.magnetizing_H / m.rotor_inductance_H
        self._lead_a = dt / (p.derivative_filter_s + dt)
        self._speed_a = 1.0 - math.exp(-dt / p.speed_filter_s)
        # inputs (last good values) and states
        self.hand_torque_Nm = 0.0
        self.rotor_speed_rad_s = 0.0
        self.state = INIT
        self.flux_Wb = 0.0
        self.speed_filt_rad_s = 0.0
        self.theta_e_rad = 0.0
        self._prev_mh: float | None = None
        self._deriv = 0.0
        self.fault_entries = 0

    # -- inputs ----------------------------------------------------------------
    def on_frame(self, decoded: Decoded, t: float) -> None:
        """Supervise one decoded input frame and take its values when it is good."""
        sup = self.sup[decoded.name]
        if not sup.frame(decoded.counter, decoded.crc_ok, t):
            return
        f = decoded.frame
        if isinstance(f, TasTorque):
            self.hand_torque_Nm = f.hand_torque_Nm if f.status == 0 else 0.0
        elif isinstance(f, InvRotor):
            self.rotor_speed_rad_s = f.rotor_speed_rad_s

    def invalid(self, name: str, t: float, reason: str) -> None:
        """A frame of input ``name`` that could not be decoded (wrong length)."""
        super().invalid(name, t, reason)
        self.sup[name].bad_length()

    # -- one cycle ---------------------------------------------------------------
    def _lead(self, m_h: float) -> float:
        """Hand torque with the lead term, N·m."""
        prev = m_h if self._prev_mh is None else self._prev_mh
        self._prev_mh = m_h
        self._deriv += self._lead_a * ((m_h - prev) / self.period_s - self._deriv)
        return m_h + self.p.lead_time_s * self._deriv

    def _flux_ref(self, speed_rad_s: float) -> float:
        """Ψ* at the (filtered, absolute) mechanical rotor speed, Wb."""
        p = self.p
        return p.rated_flux_Wb * min(1.0, p.base_speed_rad_s / max(speed_rad_s, 1e-9))

    def step(self, t: float, due: Collection[str]) -> Sequence[object]:
        """One control cycle at ``t`` (s); the frames of the ``due`` outputs."""
        p = self.p
        ok = all(s.valid(t) for s in self.sup.values())
        if not ok:
            if self.state in (FLUX_BUILD, ASSIST):
                self.fault_entries += 1
            self.state = FAULT if self.state != INIT else INIT
        elif self.state in (INIT, FAULT):
            self.state = FLUX_BUILD
        enable = self.state in (FLUX_BUILD, ASSIST)
        # flux weakening: Ψ* = Ψ_rated·min(1, ω_base/|ω_f|); i*_ds of the current model
        # with the rate of Ψ* over the coming period, so that Ψ̂_r follows Ψ* closely
        wf = self.speed_filt_rad_s
        wf_next = wf + (abs(self.rotor_speed_rad_s) - wf) * self._speed_a
        self.speed_filt_rad_s = wf_next
        psi_ref, psi_next = self._flux_ref(wf), self._flux_ref(wf_next)
        ids = 0.0
        if enable:
            tau_r, lm = self.motor.rotor_time_constant_s, self.motor.magnetizing_H
            ids = psi_ref / lm + tau_r / lm * (psi_next - psi_ref) / self.period_s
            ids = min(max(ids, -p.current_limit_A), p.current_limit_A)
        if self.state == FLUX_BUILD and self.flux_Wb >= p.flux_ready_ratio * psi_ref:
            self.state = ASSIST
        support = self.p.assist_gain * self._lead(self.hand_torque_Nm)
        if self.state != ASSIST:
            support = 0.0
        m_ref = min(max(support / p.gear_ratio, -p.max_motor_torque_Nm), p.max_motor_torque_Nm)
        psi = self.flux_Wb
        iqs = omega2 = torque = 0.0
        if self.state == ASSIST and psi > 0.0:
            iqs = self._k_iqs * m_ref / psi
            iq_max = math.sqrt(max(p.current_limit_A**2 - ids * ids, 0.0))
            iqs = min(max(iqs, -iq_max), iq_max)
            omega2 = self._k_slip * iqs / psi
            torque = iqs * psi / self._k_iqs
        omega_e = self.motor.pole_pairs * self.rotor_speed_rad_s + omega2
        # the inverter applies this command from the start of the next period
        self.theta_e_rad = (self.theta_e_rad + omega_e * self.period_s) % TWO_PI
        self.flux_Wb += (self.motor.magnetizing_H * ids - psi) * self._flux_gain
        out: list[object] = []
        if "ECU_MotorCmd" in due:
            out.append(MotorCmd(ids_ref_A=ids, iqs_ref_A=iqs, field_angle_rad=self.theta_e_rad,
                                field_speed_rad_s=omega_e, enable=enable))
        if "ECU_Status" in due:
            out.append(EcuStatus(state=self.state, dtc=0, support_torque_ref_Nm=support,
                                 motor_torque_ref_Nm=torque))
        return out

    def stats(self) -> Mapping[str, Any]:
        """Counts for ``ecu.json`` (E2E counts per input under ``inputs``)."""
        return {**super().stats(), "fault_entries": self.fault_entries,
                "inputs": {n: s.counts() for n, s in self.sup.items()}}

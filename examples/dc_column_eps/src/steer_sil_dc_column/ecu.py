"""The column EPS ECU: a boost-curve assist law with lead, a current reference. No I/O.

Per 1 ms cycle::

    M_H,c = M_H + T_lead · s/(τs + 1) · M_H          (lead on the torque sensor)
    T_a   = sign(M_H,c) · K_a · max(|M_H,c| − M_0, 0)  (assist at the column, dead zone M_0)
    i*    = clamp(T_a / (N k_t), ±i_max)             (armature current reference)

Inputs are E2E-checked (CRC, alive counter +1, a timeout of three cycles and a
half); a failed check puts the ECU in FAULT (no assist, bridge enabled at zero
current) until the input has delivered ``recovery_frames`` good frames in a row.
The calibration is a frozen dataclass (:class:`AssistCalibration`); the system
bundles ``default`` and ``soft`` and loads others from a TOML file.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from steer_sil.extend import Codec, Decoded
from steer_sil_dc_column.frames import CurrentCmd, EcuStatus, HandTorque, MotorFeedback

__all__ = ["CALIBRATIONS", "AssistCalibration", "ColumnEcu"]

INIT, ASSIST, FAULT, ASSIST_OFF = 0, 1, 2, 3


@dataclass(frozen=True, slots=True)
class AssistCalibration:
    """The column ECU's calibration.

    ========================  =====  ==============================================
    field                     unit   meaning (default and source)
    ========================  =====  ==============================================
    name                      -      calibration name
    assist_gain               -      K_a, assist torque per hand torque above the
                                     dead zone (9: the 25 N·m parking load is held
                                     with ≈ 3 N·m; engineering estimate)
    dead_zone_Nm              N·m    M_0, no assist below (0.3, estimate)
    lead_time_s               s      T_lead (0.01, as steer-sil's eps ECU)
    derivative_filter_s       s      τ of the lead's derivative (0.002)
    max_current_A             A      |i*| limit (60: below the drive's 80 A)
    torque_constant_Nm_A      N·m/A  k_t of the motor (0.032, the plant's)
    gear_ratio                -      N, motor : column (16.5, the plant's)
    intended_hand_torque_Nm   N·m    (lo, hi): the peak hand torque range the
                                     assist is designed for when parking
    timeout_cycles            -      input timeout, cycles (3)
    recovery_frames           -      good frames in a row to leave FAULT (50)
    ========================  =====  ==============================================
    """

    name: str = "default"
    assist_gain: float = 9.0
    dead_zone_Nm: float = 0.3
    lead_time_s: float = 0.01
    derivative_filter_s: float = 0.002
    max_current_A: float = 60.0
    torque_constant_Nm_A: float = 0.032
    gear_ratio: float = 16.5
    intended_hand_torque_Nm: tuple[float, float] = (1.0, 5.0)
    timeout_cycles: int = 3
    recovery_frames: int = 50

    def __post_init__(self) -> None:
        for key in ("assist_gain", "derivative_filter_s", "max_current_A",
                    "torque_constant_Nm_A", "gear_ratio"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"AssistCalibration.{key} must be > 0, got {v!r}")
        if not 0.0 <= self.dead_zone_Nm < 5.0:
            raise ValueError(f"AssistCalibration.dead_zone_Nm must be in [0, 5) N·m, "
                             f"got {self.dead_zone_Nm!r}")
        if not 0.0 <= self.lead_time_s <= 0.1:
            raise ValueError(f"AssistCalibration.lead_time_s must be in [0, 0.1] s, "
                             f"got {self.lead_time_s!r}")
        lo, hi = self.intended_hand_torque_Nm
        if not 0.0 < lo < hi <= 20.0:
            raise ValueError("AssistCalibration.intended_hand_torque_Nm must satisfy "
                             f"0 < lo < hi <= 20 N·m, got {self.intended_hand_torque_Nm!r}")
        if self.timeout_cycles < 1 or self.recovery_frames < 1:
            raise ValueError("AssistCalibration.timeout_cycles and recovery_frames must be "
                             f">= 1, got {self.timeout_cycles!r}, {self.recovery_frames!r}")


CALIBRATIONS: dict[str, AssistCalibration] = {
    "default": AssistCalibration(),
    "soft": AssistCalibration(name="soft", assist_gain=5.0, intended_hand_torque_Nm=(2.0, 8.0)),
}
"""Bundled calibrations by name."""


class _Input:
    """E2E supervision of one input message."""

    def __init__(self, cycle_s: float, timeout_cycles: int, recovery: int) -> None:
        self.timeout_s = (timeout_cycles + 0.5) * cycle_s
        self.recovery = recovery
        self.counter: int | None = None
        self.last_ok: float | None = None
        self.good = 0
        self.counts = {"ok_frames": 0, "crc_errors": 0, "sequence_errors": 0,
                       "timeouts": 0, "length_errors": 0, "repeats": 0}
        self._timed_out = False
        self._errors = 0

    def frame(self, counter: int | None, crc_ok: bool | None, t: float) -> bool:
        c = self.counts
        if crc_ok is False:
            c["crc_errors"] += 1
            self._bad()
            return False
        if counter is not None and self.counter is not None:
            step = (counter - self.counter) % 16
            if step == 0:
                c["repeats"] += 1
                return False
            if step != 1:
                c["sequence_errors"] += 1
                self.counter = counter
                self._bad()
                return False
        self.counter = counter
        self.last_ok = t
        self.good += 1
        self._timed_out = False
        c["ok_frames"] += 1
        return True

    def _bad(self) -> None:
        self.good = 0
        self._errors += 1

    def bad_length(self) -> None:
        self.counts["length_errors"] += 1
        self._bad()

    def valid(self, t: float) -> bool:
        if self.last_ok is None:
            return False
        if t - self.last_ok > self.timeout_s:
            if not self._timed_out:
                self.counts["timeouts"] += 1
                self._timed_out = True
                self._bad()
            return False
        return self._errors == 0 or self.good >= self.recovery

    @property
    def errors(self) -> int:
        return self._errors


class ColumnEcu:
    """The column EPS ECU as a steer-sil ``EcuAdapter``.

    Parameters
    ----------
    cal : AssistCalibration
    codec : Codec
        The system's codec (cycle times).
    assist : bool
        False: no assist (ASSIST_OFF), the bridge enabled at zero current.
    """

    inputs: tuple[str, ...] = ("TSU_Torque", "MDU_Motor")
    outputs: tuple[str, ...] = ("ECU_CurrentCmd", "ECU_Status")

    def __init__(self, cal: AssistCalibration, codec: Codec, assist: bool = True) -> None:
        self.cal = cal
        self.period_s = codec.cycle_time_s("ECU_CurrentCmd")
        self.assist = assist
        self.sup = {n: _Input(codec.cycle_time_s(n), cal.timeout_cycles, cal.recovery_frames)
                    for n in self.inputs}
        self._a = self.period_s / (cal.derivative_filter_s + self.period_s)
        self._k_current = 1.0 / (cal.gear_ratio * cal.torque_constant_Nm_A)
        self.hand_torque_Nm = 0.0
        self.state = INIT
        self._prev: float | None = None
        self._deriv = 0.0
        self.cycles = 0
        self.fault_entries = 0

    def feed(self, decoded: Decoded, t: float) -> None:
        """One decoded input frame at ``t`` (s)."""
        if not self.sup[decoded.name].frame(decoded.counter, decoded.crc_ok, t):
            return
        f = decoded.frame
        if isinstance(f, HandTorque):
            self.hand_torque_Nm = f.hand_torque_Nm if f.status == 0 else 0.0
        elif isinstance(f, MotorFeedback):
            pass  # the drive closes the current loop; its feedback is only supervised

    def invalid(self, name: str, t: float, reason: str) -> None:
        """A frame of input ``name`` with the wrong length."""
        self.sup[name].bad_length()

    def assist_torque(self, m_h: float) -> float:
        """T_a at the column for hand torque ``m_h`` (N·m), lead included; N·m."""
        cal = self.cal
        prev = m_h if self._prev is None else self._prev
        self._prev = m_h
        self._deriv += self._a * ((m_h - prev) / self.period_s - self._deriv)
        mc = m_h + cal.lead_time_s * self._deriv
        return math.copysign(cal.assist_gain * max(abs(mc) - cal.dead_zone_Nm, 0.0), mc)

    def cycle(self, t: float, due: Collection[str]) -> Sequence[object]:
        """One control cycle at ``t`` (s): the command and, every 10 ms, the status."""
        self.cycles += 1
        ok = all(s.valid(t) for s in self.sup.values())
        if not ok:
            if self.state in (ASSIST, ASSIST_OFF):
                self.state = FAULT
                self.fault_entries += 1
        elif self.state in (INIT, FAULT):
            self.state = ASSIST if self.assist else ASSIST_OFF
        torque = self.assist_torque(self.hand_torque_Nm)
        if self.state != ASSIST:
            torque = 0.0
        lim = self.cal.max_current_A
        current = min(max(torque * self._k_current, -lim), lim)
        torque = current / self._k_current
        out: list[object] = []
        if "ECU_CurrentCmd" in due:
            out.append(CurrentCmd(current, enable=self.state != INIT))
        if "ECU_Status" in due:
            errors = sum(s.errors for s in self.sup.values())
            out.append(EcuStatus(self.state, torque, min(errors, 65535)))
        return out

    def stats(self) -> Mapping[str, Any]:
        """For ``ecu.json``: cycles, fault entries, E2E counts per input."""
        return {"cycles": self.cycles, "fault_entries": self.fault_entries,
                "inputs": {n: dict(s.counts) for n, s in self.sup.items()}}

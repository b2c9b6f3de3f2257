"""Input monitoring of the EPS ECU: E2E checks, range checks and the DTC bitfield.

Four received frames are supervised, each with an :class:`ecu.e2e.E2EMonitor`
(CRC result, alive counter, timeout) and a plausibility check of its values:

=============  =======  =============================================  ==========
input          cycle    plausibility                                   DTC bits
=============  =======  =============================================  ==========
TAS_Torque     1 ms     hand torque in range, sensor status == 0       0..3
INV_Rotor      1 ms     rotor speed in range, angle finite             4..7
VGW_Vehicle    10 ms    vehicle speed in range, wheel angle finite     8..11
INV_Status     10 ms    inverter state != 2 and fault bits == 0        12 (fault),
                                                                       13 (E2E)
=============  =======  =============================================  ==========

DTC bits per sensor input: +0 CRC, +1 alive counter (wrong sequence), +2 timeout,
+3 range/plausibility. Bit 12: the inverter reports a fault (INV_Status
InverterState 2 or fault bits ≠ 0, or INV_Rotor InverterState 2). Bit 13: any
E2E error (CRC, counter or timeout) of INV_Status.

A bit is set when its fault occurs and stays set until that input has delivered
``recovery_frames`` consecutive good frames (usable by E2E and plausible).
A ``REPEATED`` frame (same counter) is neither good nor bad: its value is
ignored and the good-frame run is not interrupted. Values of frames that are not
good are never used.

Timeouts are supervised from an input's first usable frame on: before that, the
controller stays in INIT (no assist) and nothing is timed out, so the start-up
order of plant and ECU does not matter.

No CAN here: callers pass decoded plain values.
"""

from __future__ import annotations

import enum
import math

from steer_sil.ecu.calibration import DiagnosticParams
from steer_sil.ecu.e2e import E2EMonitor, E2EStatus

__all__ = ["DTC_NAMES", "Diagnostics", "Dtc", "InputMonitor", "dtc_names"]


class Dtc(enum.IntFlag):
    """DTC bitfield (16 bit)."""

    TAS_CRC = 1 << 0
    TAS_COUNTER = 1 << 1
    TAS_TIMEOUT = 1 << 2
    TAS_RANGE = 1 << 3
    ROTOR_CRC = 1 << 4
    ROTOR_COUNTER = 1 << 5
    ROTOR_TIMEOUT = 1 << 6
    ROTOR_RANGE = 1 << 7
    VEHICLE_CRC = 1 << 8
    VEHICLE_COUNTER = 1 << 9
    VEHICLE_TIMEOUT = 1 << 10
    VEHICLE_RANGE = 1 << 11
    INVERTER_FAULT = 1 << 12
    INV_STATUS_E2E = 1 << 13


DTC_NAMES: dict[int, str] = {int(m): str(m.name) for m in Dtc}
"""Bit value → name, e.g. ``{1: "TAS_CRC", ...}``."""

ROTOR_BITS = int(Dtc.ROTOR_CRC | Dtc.ROTOR_COUNTER | Dtc.ROTOR_TIMEOUT | Dtc.ROTOR_RANGE)
"""All INV_Rotor bits (the field orientation cannot be kept without ω_rm)."""

_INVERTER_FAULT_BIT = int(Dtc.INVERTER_FAULT)

INVERTER_FAULT_STATE = 2
"""InverterState value meaning "fault"."""


def dtc_names(dtc: int) -> tuple[str, ...]:
    """Names of the bits set in ``dtc``, lowest bit first.

    >>> dtc_names(0b1_0000_0000_0101)
    ('TAS_CRC', 'TAS_TIMEOUT', 'INVERTER_FAULT')
    """
    return tuple(name for bit, name in DTC_NAMES.items() if dtc & bit)


class InputMonitor:
    """E2E + plausibility supervision of one input, with latched DTC bits.

    Parameters
    ----------
    e2e : E2EMonitor
        The E2E state of the message.
    crc_bit, counter_bit, timeout_bit, range_bit : int
        DTC bits to set for each fault kind (may coincide).
    recovery_frames : int
        Consecutive good frames that clear the latched bits.
    """

    __slots__ = (
        "counter_bit",
        "crc_bit",
        "dtc",
        "e2e",
        "ever",
        "good_run",
        "has_value",
        "range_bit",
        "range_errors",
        "recovery_frames",
        "timeout_bit",
    )

    def __init__(
        self,
        e2e: E2EMonitor,
        crc_bit: int,
        counter_bit: int,
        timeout_bit: int,
        range_bit: int,
        recovery_frames: int,
    ) -> None:
        self.e2e = e2e
        self.crc_bit = int(crc_bit)  # plain ints: IntFlag arithmetic is slow
        self.counter_bit = int(counter_bit)
        self.timeout_bit = int(timeout_bit)
        self.range_bit = int(range_bit)
        self.recovery_frames = recovery_frames
        self.dtc = 0
        """Latched DTC bits of this input."""
        self.ever = 0
        """OR of every bit this input ever latched."""
        self.good_run = 0
        """Consecutive good frames since the last fault."""
        self.has_value = False
        """True once a good frame has been received."""
        self.range_errors = 0
        """Frames rejected by the plausibility check."""

    def fault(self, bit: int) -> None:
        """Latch ``bit`` and restart the good-frame run."""
        self.dtc |= bit
        self.ever |= bit
        self.good_run = 0

    def on_frame(self, t: float, counter: int, crc_ok: bool, plausible: bool) -> bool:
        """Check one frame; return True when its value may be used.

        Parameters
        ----------
        t : float
            Reception time, s.
        counter : int
            Alive counter, 0..15.
        crc_ok : bool
            CRC check result from the codec.
        plausible : bool
            Result of the range/plausibility check of the frame's values.
        """
        status = self.e2e.on_frame(t, counter, crc_ok)
        if status is E2EStatus.OK or status is E2EStatus.INITIAL:
            if not plausible:
                self.range_errors += 1
                self.fault(self.range_bit)
                return False
            self.has_value = True
            run = self.good_run + 1
            self.good_run = run
            if self.dtc and run >= self.recovery_frames:
                self.dtc = 0
            return True
        if status is E2EStatus.REPEATED:
            return False
        if status is E2EStatus.CRC_ERROR:
            self.fault(self.crc_bit)
        else:  # WRONG_SEQUENCE
            self.fault(self.counter_bit)
        return False

    def check_timeout(self, t: float) -> None:
        """Latch the timeout bit while the input is timed out (after its first value)."""
        if self.has_value and self.e2e.check_timeout(t):
            self.fault(self.timeout_bit)


class Diagnostics:
    """Supervision of all ECU inputs and the DTC bitfield.

    Parameters
    ----------
    p : DiagnosticParams

    Attributes
    ----------
    tas, rotor, vehicle, inverter_status : InputMonitor

    Examples
    --------
    >>> d = Diagnostics(DiagnosticParams(recovery_frames=2))
    >>> d.on_hand_torque(0.001, 0, True, 2.0, 0), d.on_hand_torque(0.002, 1, False, 2.0, 0)
    (True, False)
    >>> dtc_names(d.dtc)
    ('TAS_CRC',)
    >>> # counter 1 was lost to the CRC error: 2 is a wrong sequence, then 2 good frames
    >>> [d.on_hand_torque(t, c, True, 2.0, 0) for t, c in ((0.003, 2), (0.004, 3), (0.005, 4))]
    [False, True, True]
    >>> d.dtc, dtc_names(d.dtc_ever)
    (0, ('TAS_CRC', 'TAS_COUNTER'))
    """

    __slots__ = (
        "_hand_range",
        "_rotor_range",
        "_vehicle_range",
        "inverter_status",
        "rotor",
        "tas",
        "vehicle",
    )

    def __init__(self, p: DiagnosticParams) -> None:
        n = p.recovery_frames

        def mon(name: str, cycle_s: float) -> E2EMonitor:
            return E2EMonitor(name, cycle_s, p.timeout_cycles, p.max_delta_counter)

        self.tas = InputMonitor(
            mon("TAS_Torque", p.tas_cycle_s),
            Dtc.TAS_CRC, Dtc.TAS_COUNTER, Dtc.TAS_TIMEOUT, Dtc.TAS_RANGE, n,
        )  # fmt: skip
        self.rotor = InputMonitor(
            mon("INV_Rotor", p.rotor_cycle_s),
            Dtc.ROTOR_CRC, Dtc.ROTOR_COUNTER, Dtc.ROTOR_TIMEOUT, Dtc.ROTOR_RANGE, n,
        )  # fmt: skip
        self.vehicle = InputMonitor(
            mon("VGW_Vehicle", p.vehicle_cycle_s),
            Dtc.VEHICLE_CRC, Dtc.VEHICLE_COUNTER, Dtc.VEHICLE_TIMEOUT, Dtc.VEHICLE_RANGE, n,
        )  # fmt: skip
        e2e = int(Dtc.INV_STATUS_E2E)
        self.inverter_status = InputMonitor(
            mon("INV_Status", p.inverter_status_cycle_s), e2e, e2e, e2e, Dtc.INVERTER_FAULT, n
        )
        self._hand_range = p.hand_torque_range_Nm
        self._rotor_range = p.rotor_speed_range_rad_s
        self._vehicle_range = p.vehicle_speed_range_kph

    @property
    def monitors(self) -> tuple[InputMonitor, InputMonitor, InputMonitor, InputMonitor]:
        """(TAS_Torque, INV_Rotor, VGW_Vehicle, INV_Status) monitors."""
        return (self.tas, self.rotor, self.vehicle, self.inverter_status)

    @property
    def dtc(self) -> int:
        """Current (latched) DTC bitfield."""
        return self.tas.dtc | self.rotor.dtc | self.vehicle.dtc | self.inverter_status.dtc

    @property
    def dtc_ever(self) -> int:
        """OR of every DTC bit that was ever set."""
        return self.tas.ever | self.rotor.ever | self.vehicle.ever | self.inverter_status.ever

    @property
    def all_have_values(self) -> bool:
        """True once every input has delivered a good frame."""
        return (
            self.tas.has_value
            and self.rotor.has_value
            and self.vehicle.has_value
            and self.inverter_status.has_value
        )

    def on_hand_torque(
        self, t: float, counter: int, crc_ok: bool, hand_torque_Nm: float, status: int
    ) -> bool:
        """TAS_Torque frame; True when ``hand_torque_Nm`` may be used.

        Plausible: hand torque within ``hand_torque_range_Nm`` and sensor
        ``status == 0`` (a sensor-reported fault counts as a range fault, bit 3).
        """
        lo, hi = self._hand_range
        ok = status == 0 and lo <= hand_torque_Nm <= hi  # False for NaN
        return self.tas.on_frame(t, counter, crc_ok, ok)

    def on_rotor(
        self,
        t: float,
        counter: int,
        crc_ok: bool,
        rotor_speed_rad_s: float,
        rotor_angle_rad: float,
        inverter_state: int,
    ) -> bool:
        """INV_Rotor frame; True when its values may be used.

        Plausible: speed within ``rotor_speed_range_rad_s``, angle finite. An
        ``inverter_state`` of 2 in a good frame latches bit 12 (inverter fault).
        """
        lo, hi = self._rotor_range
        ok = lo <= rotor_speed_rad_s <= hi and math.isfinite(rotor_angle_rad)
        usable = self.rotor.on_frame(t, counter, crc_ok, ok)
        if usable and inverter_state == INVERTER_FAULT_STATE:
            self.inverter_status.fault(_INVERTER_FAULT_BIT)
        return usable

    def on_vehicle(
        self,
        t: float,
        counter: int,
        crc_ok: bool,
        vehicle_speed_kph: float,
        steering_wheel_angle_deg: float,
    ) -> bool:
        """VGW_Vehicle frame; True when its values may be used.

        Plausible: speed within ``vehicle_speed_range_kph``, steering-wheel angle
        finite (the angle is not used by the control).
        """
        lo, hi = self._vehicle_range
        ok = lo <= vehicle_speed_kph <= hi and math.isfinite(steering_wheel_angle_deg)
        return self.vehicle.on_frame(t, counter, crc_ok, ok)

    def on_inverter_status(
        self, t: float, counter: int, crc_ok: bool, inverter_state: int, fault_bits: int
    ) -> bool:
        """INV_Status frame; True when it is good (E2E ok, no inverter fault)."""
        ok = inverter_state != INVERTER_FAULT_STATE and fault_bits == 0
        return self.inverter_status.on_frame(t, counter, crc_ok, ok)

    def check_timeouts(self, t: float) -> None:
        """Timeout supervision of all inputs at time ``t`` (s); call once per cycle."""
        self.tas.check_timeout(t)
        self.rotor.check_timeout(t)
        self.vehicle.check_timeout(t)
        self.inverter_status.check_timeout(t)

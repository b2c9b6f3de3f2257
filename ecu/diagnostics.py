"""Input monitoring of the EPS ECU: E2E checks, state machines, range checks, the DTC word.

Four received frames are supervised, each by an :class:`InputMonitor`: the
Profile 2 receiver check (:class:`steer_sil.ecu.e2e.E2EMonitor`: CRC result, length,
alive counter, no new data, timeout), the E2E state machine
(:class:`steer_sil.ecu.e2e.E2EStateMachine`) and a plausibility check of its values:

=============  =======  =============================================  =================
input          cycle    plausibility ("range")                         DTC bits
=============  =======  =============================================  =================
TAS_Torque     1 ms     hand torque in range, sensor status == 0       0-3, 14, 15
INV_Rotor      1 ms     rotor speed in range, angle finite, inverter   4-7, 16, 17
                        state one of 0, 1, 2
VGW_Vehicle    10 ms    vehicle speed in range, wheel angle finite     8-11, 18, 19
INV_Status     10 ms    inverter state 0 or 1, fault bits 0..3, 5 == 0, 12, 13, 20-23
                        no fault bit above 5 (undefined)
=============  =======  =============================================  =================

The DTC word (:class:`Dtc`, 32 bits; bits 0..13 keep the meaning they had in
the 16-bit word, new bits are appended):

=====  =====================  ===================================================
bit    name                   set when
=====  =====================  ===================================================
0      TAS_CRC                a TAS_Torque frame fails its CRC
1      TAS_COUNTER            its alive counter jumps (> max_delta_counter)
2      TAS_TIMEOUT            no usable frame for 3 cycles, or 3 cycles in a row
                              without any frame
3      TAS_RANGE              hand torque out of range or sensor status != 0
4-7    ROTOR_*                the same for INV_Rotor (speed range, finite angle)
8-11   VEHICLE_*              the same for VGW_Vehicle (speed range, finite angle)
12     INVERTER_FAULT         INV_Status state 2 (or a state the matrix does not
                              define), fault bits 0..3 or 5 set or an undefined
                              fault bit (6, 7), or INV_Rotor state 2
                              (INV_Status's "range")
13     INV_STATUS_CRC         an INV_Status frame fails its CRC
14     TAS_REPEATED           3 TAS_Torque frames in a row repeat the last counter
15     TAS_LENGTH             a TAS_Torque frame of the wrong length
16-17  ROTOR_REPEATED/LENGTH  the same for INV_Rotor
18-19  VEHICLE_REPEATED/...   the same for VGW_Vehicle
20     INV_STATUS_COUNTER     INV_Status counter jump
21     INV_STATUS_TIMEOUT     INV_Status timeout
22     INV_STATUS_REPEATED    INV_Status repeated counter (3 in a row)
23     INV_STATUS_LENGTH      INV_Status of the wrong length
24     ROTOR_PLAUSIBILITY     rotor speed does not match the steering-wheel rate
                              (:class:`steer_sil.ecu.safety.RotorPlausibility`); latched
                              until the controller restarts
25-31  –                      reserved (0)
=====  =====================  ===================================================

(INV_Status's bit 13 meant "CRC, counter or timeout" in the 16-bit word; its
counter and timeout have their own bits now.) InverterFault bit 4 "voltage
limit active" is a status flag of normal operation in flux weakening, not a
fault, and is not checked.

When a bit is raised
--------------------
Every check status goes into the input's state machine. A non-OK status
raises the DTC bits of the non-OK statuses in the VALID window whenever the
VALID condition fails after it (:attr:`steer_sil.ecu.e2e.E2EStateMachine.valid_holds`),
in any state. With the default thresholds (window 3, one OK, no error): a CRC,
length or counter-jump error raises its bit with the frame itself; repeated
frames and cycles without a frame are tolerated twice in a row, the third in a
row raises REPEATED or TIMEOUT (two cycles after the fault's start). The
timeout of :class:`steer_sil.ecu.e2e.E2EMonitor` (no *usable* frame for 3.5 cycles) sets
TIMEOUT as well, so a stream of corrupted frames also times out, as before.
A frame whose values fail the plausibility check raises the range bit.

Bits stay set (latched) until that input's state machine is VALID again
(``recovery_frames`` consecutive OK frames) **and** ``recovery_frames``
consecutive good frames (usable by E2E and plausible) have arrived since the
last raised bit. A tolerated repetition or missing cycle does not restart the
good-frame run, but keeps the state machine INVALID for ``recovery_frames``
more statuses. Values of frames that are not good are never used.

A frame of a supervised input that the codec could not decode because of its
length is reported by the node loop with :meth:`Diagnostics.on_invalid_frame`.

Timeouts and missing cycles are supervised from an input's first usable frame
on: before that, the controller stays in INIT (no assist) and nothing is timed
out, so the start-up order of plant and ECU does not matter.

No CAN here: callers pass decoded plain values.
"""

from __future__ import annotations

import enum
import math

from steer_sil.ecu.calibration import DiagnosticParams
from steer_sil.ecu.e2e import PROFILE_OF, E2EMonitor, E2EStateMachine, E2EStatus, SmConfig, SmState
from steer_sil.ecu.safety import RotorPlausibility

__all__ = [
    "DTC_NAMES",
    "DTC_WIDTH",
    "INPUT_NAMES",
    "INVALID_FRAME_REASONS",
    "INVERTER_FAULT_DEFINED",
    "INVERTER_FAULT_MASK",
    "INVERTER_STATES",
    "Diagnostics",
    "Dtc",
    "InputMonitor",
    "dtc_names",
]

DTC_WIDTH = 32
"""Width of the DTC word in bits."""


class Dtc(enum.IntFlag):
    """DTC word of the EPS / e-bus ECU (32 bit; table in the module docstring)."""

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
    INV_STATUS_CRC = 1 << 13
    TAS_REPEATED = 1 << 14
    TAS_LENGTH = 1 << 15
    ROTOR_REPEATED = 1 << 16
    ROTOR_LENGTH = 1 << 17
    VEHICLE_REPEATED = 1 << 18
    VEHICLE_LENGTH = 1 << 19
    INV_STATUS_COUNTER = 1 << 20
    INV_STATUS_TIMEOUT = 1 << 21
    INV_STATUS_REPEATED = 1 << 22
    INV_STATUS_LENGTH = 1 << 23
    ROTOR_PLAUSIBILITY = 1 << 24


DTC_NAMES: dict[int, str] = {int(m): str(m.name) for m in Dtc}
"""Bit value → name, e.g. ``{1: "TAS_CRC", ...}``, lowest bit first."""

ROTOR_BITS = int(
    Dtc.ROTOR_CRC | Dtc.ROTOR_COUNTER | Dtc.ROTOR_TIMEOUT | Dtc.ROTOR_RANGE
    | Dtc.ROTOR_REPEATED | Dtc.ROTOR_LENGTH | Dtc.ROTOR_PLAUSIBILITY
)
"""All bits that leave ω_rm untrusted (the field orientation cannot be kept without it)."""

INPUT_NAMES = ("TAS_Torque", "INV_Rotor", "VGW_Vehicle", "INV_Status")
"""The supervised inputs (DBC message names), in :attr:`Diagnostics.monitors` order."""

INVALID_FRAME_REASONS = ("length", "range")
"""Reasons accepted by :meth:`Diagnostics.on_invalid_frame`: ``"length"`` (the
payload length differs from the DBC: E2E ``ERROR``, the LENGTH bit) and
``"range"`` (a raw value outside the DBC's range: the input's range bit)."""

INVERTER_FAULT_MASK = 0x2F
"""INV_Status InverterFault bits that are faults: 0 command timeout, 1 command CRC,
2 command counter, 3 overcurrent, 5 command length (the matrix's bit 5; bit 4, voltage
limit active, is not a fault)."""

_INVERTER_FAULT_BIT = int(Dtc.INVERTER_FAULT)
_PLAUSIBILITY_BIT = int(Dtc.ROTOR_PLAUSIBILITY)

INVERTER_FAULT_STATE = 2
"""InverterState value meaning "fault"."""

INVERTER_STATES = (0, 1, 2)
"""The InverterState values the matrix defines (0 off, 1 on, 2 fault): any other value
in a frame with a good CRC is implausible (a corrupted sender, never a state to act on)."""

INVERTER_FAULT_DEFINED = 0x3F
"""InverterFault bits the matrix defines (0..5; its range is 0..63): a higher bit set is
implausible."""

_OK = E2EStatus.OK
_INITIAL = E2EStatus.INITIAL
_NND = E2EStatus.NO_NEW_DATA
_VALID = SmState.VALID


def dtc_names(dtc: int) -> tuple[str, ...]:
    """Names of the bits set in ``dtc``, lowest bit first.

    >>> dtc_names(0b1_0000_0000_0101)
    ('TAS_CRC', 'TAS_TIMEOUT', 'INVERTER_FAULT')
    >>> dtc_names(1 << 24 | 1 << 15)
    ('TAS_LENGTH', 'ROTOR_PLAUSIBILITY')
    """
    return tuple(name for bit, name in DTC_NAMES.items() if dtc & bit)


class InputMonitor:
    """E2E check, state machine and plausibility of one input, with latched DTC bits.

    Parameters
    ----------
    e2e : E2EMonitor
        The E2E check of the message.
    crc_bit, counter_bit, timeout_bit, range_bit : int
        DTC bits to set for each fault kind (may coincide).
    recovery_frames : int
        Consecutive good frames that clear the latched bits.
    repeated_bit, length_bit : int, optional
        DTC bits of a repeated counter and of a wrong length (default: the
        counter bit and the CRC bit).
    sm : SmConfig, optional
        State machine thresholds (default: :class:`steer_sil.ecu.e2e.SmConfig` with
        ``recovery_frames`` as WindowSizeInvalid and MinOkStateInvalid).

    Attributes
    ----------
    sm : E2EStateMachine
    last_status : E2EStatus or None
        Check result of the last received frame.
    """

    __slots__ = (
        "_bits",
        "_cap",
        "_ri",
        "_ring",
        "counter_bit",
        "crc_bit",
        "dtc",
        "e2e",
        "ever",
        "good_run",
        "has_value",
        "last_status",
        "length_bit",
        "range_bit",
        "range_errors",
        "recovery_frames",
        "repeated_bit",
        "sm",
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
        *,
        repeated_bit: int | None = None,
        length_bit: int | None = None,
        sm: SmConfig | None = None,
    ) -> None:
        self.e2e = e2e
        self.crc_bit = int(crc_bit)  # plain ints: IntFlag arithmetic is slow
        self.counter_bit = int(counter_bit)
        self.timeout_bit = int(timeout_bit)
        self.range_bit = int(range_bit)
        self.repeated_bit = self.counter_bit if repeated_bit is None else int(repeated_bit)
        self.length_bit = self.crc_bit if length_bit is None else int(length_bit)
        self.recovery_frames = recovery_frames
        cfg = sm or SmConfig(window_size_invalid=recovery_frames,
                             min_ok_state_invalid=recovery_frames)  # fmt: skip
        self.sm = E2EStateMachine(cfg)
        self._bits = {
            E2EStatus.OK: 0,
            E2EStatus.INITIAL: 0,
            E2EStatus.REPEATED: self.repeated_bit,
            E2EStatus.WRONG_SEQUENCE: self.counter_bit,
            E2EStatus.CRC_ERROR: self.crc_bit,
            E2EStatus.LENGTH_ERROR: self.length_bit,
            E2EStatus.NO_NEW_DATA: self.timeout_bit,
        }
        self._ring = [0] * cfg.window_size_valid
        self._ri = 0
        self._cap = max(cfg.window_size_init, cfg.window_size_valid, cfg.window_size_invalid) + 1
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
        self.last_status: E2EStatus | None = None

    def fault(self, bit: int) -> None:
        """Latch ``bit`` and restart the good-frame run."""
        self.dtc |= bit
        self.ever |= bit
        self.good_run = 0

    def _check(self, status: E2EStatus) -> None:
        """Feed one non-OK check status to the state machine; raise bits when VALID fails."""
        sm = self.sm
        sm.check(PROFILE_OF[status])
        bit = self._bits[status]
        ring = self._ring
        i = self._ri
        ring[i] = bit
        i += 1
        self._ri = 0 if i == len(ring) else i
        if bit and not sm.valid_holds:
            b = 0
            for x in ring:
                b |= x
            self.fault(b)

    def _check_ok(self) -> None:
        """Feed an OK status (fast path: nothing can be raised)."""
        self.sm.check_ok()
        ring = self._ring
        i = self._ri
        ring[i] = 0
        i += 1
        self._ri = 0 if i == len(ring) else i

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
        self.last_status = status
        if status is _OK or status is _INITIAL:
            self._check_ok()
            if not plausible:
                self.range_errors += 1
                self.fault(self.range_bit)
                return False
            self.has_value = True
            run = self.good_run + 1
            self.good_run = run
            if self.dtc and run >= self.recovery_frames and self.sm.state is _VALID:
                self.dtc = 0
            return True
        self._check(status)
        return False

    def on_invalid_length(self, t: float) -> None:
        """A frame of this input arrived at ``t`` (s) with the wrong length (not decodable)."""
        status = self.e2e.on_invalid_length(t)
        self.last_status = status
        self._check(status)

    def on_invalid_frame(self, t: float, reason: str) -> None:
        """A frame of this input at ``t`` (s) that no decoder read, for ``reason``.

        ``"length"``: :meth:`on_invalid_length`; ``"range"``: :meth:`on_out_of_range`.

        Raises
        ------
        ValueError
            ``reason`` not one of :data:`INVALID_FRAME_REASONS`.
        """
        if reason not in INVALID_FRAME_REASONS:
            raise ValueError(
                f'expected an invalid-frame reason ({", ".join(INVALID_FRAME_REASONS)}), '
                f'got "{reason}"'
            )
        if reason == "length":
            self.on_invalid_length(t)
        else:
            self.on_out_of_range(t)

    def on_out_of_range(self, t: float) -> None:
        """A frame arrived at ``t`` (s) but a raw value lay outside the DBC's range.

        Its values are not decodable: the range bit is raised (a plausibility
        fault), the frame counts as received (no ``NONEWDATA``) but not as usable
        (the timeout keeps running).
        """
        self.e2e.on_received(t)
        self.last_status = None
        self.range_errors += 1
        self.fault(self.range_bit)

    def check_timeout(self, t: float) -> None:
        """Once per control cycle: missing cycles (NONEWDATA) and the timeout.

        Both are supervised from the input's first usable frame on.
        """
        if not self.has_value:
            return
        e2e = self.e2e
        n = e2e.no_new_data(t)
        if n:
            for _ in range(min(n, self._cap)):
                self._check(_NND)
        if e2e.check_timeout(t):
            self.fault(self.timeout_bit)


class Diagnostics:
    """Supervision of all EPS ECU inputs and the DTC word.

    Parameters
    ----------
    p : DiagnosticParams
    plausibility : RotorPlausibility, optional
        The rotor-speed plausibility check (:mod:`steer_sil.ecu.safety`); None: not checked.

    Attributes
    ----------
    tas, rotor, vehicle, inverter_status : InputMonitor
    plausibility : RotorPlausibility or None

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
    >>> d.on_invalid_frame("TAS_Torque", 0.006, "length"); dtc_names(d.dtc)
    ('TAS_LENGTH',)
    """

    __slots__ = (
        "_by_name",
        "_hand",
        "_hand_range",
        "_latched",
        "_rotor_range",
        "_twist",
        "_vehicle_range",
        "inverter_status",
        "plausibility",
        "rotor",
        "tas",
        "vehicle",
    )

    def __init__(self, p: DiagnosticParams, plausibility: RotorPlausibility | None = None) -> None:
        n = p.recovery_frames
        sm = p.sm_config()

        def mon(name: str, cycle_s: float, crc: int, counter: int, timeout: int, rng: int,
                repeated: int, length: int) -> InputMonitor:
            e2e = E2EMonitor(name, cycle_s, p.timeout_cycles, p.max_delta_counter)
            return InputMonitor(e2e, crc, counter, timeout, rng, n, repeated_bit=repeated,
                                length_bit=length, sm=sm)  # fmt: skip

        D = Dtc
        self.tas = mon("TAS_Torque", p.tas_cycle_s, D.TAS_CRC, D.TAS_COUNTER, D.TAS_TIMEOUT,
                       D.TAS_RANGE, D.TAS_REPEATED, D.TAS_LENGTH)  # fmt: skip
        self.rotor = mon("INV_Rotor", p.rotor_cycle_s, D.ROTOR_CRC, D.ROTOR_COUNTER,
                         D.ROTOR_TIMEOUT, D.ROTOR_RANGE, D.ROTOR_REPEATED,
                         D.ROTOR_LENGTH)  # fmt: skip
        self.vehicle = mon("VGW_Vehicle", p.vehicle_cycle_s, D.VEHICLE_CRC, D.VEHICLE_COUNTER,
                           D.VEHICLE_TIMEOUT, D.VEHICLE_RANGE, D.VEHICLE_REPEATED,
                           D.VEHICLE_LENGTH)  # fmt: skip
        self.inverter_status = mon(
            "INV_Status", p.inverter_status_cycle_s, D.INV_STATUS_CRC, D.INV_STATUS_COUNTER,
            D.INV_STATUS_TIMEOUT, D.INVERTER_FAULT, D.INV_STATUS_REPEATED, D.INV_STATUS_LENGTH,
        )  # fmt: skip
        self._by_name = dict(zip(INPUT_NAMES, self.monitors, strict=True))
        self._hand_range = p.hand_torque_range_Nm
        self._rotor_range = p.rotor_speed_range_rad_s
        self._vehicle_range = p.vehicle_speed_range_kph
        self.plausibility = plausibility
        self._hand = 0.0
        self._twist: float | None = None
        self._latched = 0

    @property
    def monitors(self) -> tuple[InputMonitor, InputMonitor, InputMonitor, InputMonitor]:
        """(TAS_Torque, INV_Rotor, VGW_Vehicle, INV_Status) monitors."""
        return (self.tas, self.rotor, self.vehicle, self.inverter_status)

    def monitor(self, input_name: str) -> InputMonitor:
        """The monitor of a supervised input by its DBC message name.

        Raises
        ------
        ValueError
            ``input_name`` is not one of :data:`INPUT_NAMES`.
        """
        try:
            return self._by_name[input_name]
        except KeyError:
            raise ValueError(
                f'expected a supervised input ({", ".join(INPUT_NAMES)}), got "{input_name}"'
            ) from None

    @property
    def dtc(self) -> int:
        """Current (latched) DTC word."""
        return (self.tas.dtc | self.rotor.dtc | self.vehicle.dtc | self.inverter_status.dtc
                | self._latched)  # fmt: skip

    @property
    def dtc_ever(self) -> int:
        """OR of every DTC bit that was ever set."""
        return (self.tas.ever | self.rotor.ever | self.vehicle.ever | self.inverter_status.ever
                | self._latched)  # fmt: skip

    @property
    def all_have_values(self) -> bool:
        """True once every input has delivered a good frame."""
        return (
            self.tas.has_value
            and self.rotor.has_value
            and self.vehicle.has_value
            and self.inverter_status.has_value
        )

    def latch(self, bit: int) -> None:
        """Latch ``bit`` for the rest of the drive (until a new :class:`Diagnostics`)."""
        self._latched |= int(bit)

    def on_invalid_frame(self, input_name: str, t: float, reason: str) -> None:
        """A frame of ``input_name`` arrived at ``t`` (s) but could not be decoded.

        Parameters
        ----------
        input_name : str
            DBC message name, one of :data:`INPUT_NAMES`.
        t : float
            Reception time, s.
        reason : str
            ``"length"``: the frame's length differs from the DBC's (its bytes
            never reach a decoder). Sets the input's LENGTH bit (an E2E
            ``ERROR``). ``"range"``: a raw value outside the DBC's range; sets
            the input's range bit (:meth:`InputMonitor.on_out_of_range`).

        Raises
        ------
        ValueError
            Unknown input name or reason.
        """
        mon = self.monitor(input_name)
        mon.on_invalid_frame(t, reason)
        pl = self.plausibility
        if pl is not None:
            if mon is self.rotor:
                pl.gap()
            elif mon is self.vehicle:
                pl.drop_reference()

    def on_hand_torque(
        self, t: float, counter: int, crc_ok: bool, hand_torque_Nm: float, status: int
    ) -> bool:
        """TAS_Torque frame; True when ``hand_torque_Nm`` may be used.

        Plausible: hand torque within ``hand_torque_range_Nm`` and sensor
        ``status == 0`` (a sensor-reported fault counts as a range fault, bit 3).
        """
        lo, hi = self._hand_range
        ok = status == 0 and lo <= hand_torque_Nm <= hi  # False for NaN
        tas = self.tas
        usable = tas.on_frame(t, counter, crc_ok, ok)
        if usable:
            self._hand = hand_torque_Nm
        # the torsion-bar twist of the rotor plausibility: the measured hand torque of a
        # frame the E2E check passed and the sensor reports good, also beyond the support
        # map's range (a torsion bar twisted that far is still measured); else unknown
        st = tas.last_status
        self._twist = (hand_torque_Nm if (st is _OK or st is _INITIAL) and status == 0
                       and math.isfinite(hand_torque_Nm) else None)
        return usable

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

        Plausible: speed within ``rotor_speed_range_rad_s``, angle finite, the
        inverter state one of :data:`INVERTER_STATES`. An ``inverter_state`` of 2
        in a good frame latches bit 12 (inverter fault).
        """
        lo, hi = self._rotor_range
        ok = (lo <= rotor_speed_rad_s <= hi and math.isfinite(rotor_angle_rad)
              and inverter_state in INVERTER_STATES)
        usable = self.rotor.on_frame(t, counter, crc_ok, ok)
        if usable and inverter_state == INVERTER_FAULT_STATE:
            self.inverter_status.fault(_INVERTER_FAULT_BIT)
        pl = self.plausibility
        if pl is not None:
            if usable:
                pl.on_rotor(rotor_speed_rad_s)
            else:
                pl.gap()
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
        finite. A usable frame also runs the rotor plausibility check, which
        latches ``ROTOR_PLAUSIBILITY`` on a confirmed violation; the check is
        skipped (and restarts with a new reference) while the torsion-bar twist
        M_H/k_tb is unknown: the last TAS_Torque frame failed its E2E check or
        reported a sensor fault, or a TAS_Torque DTC other than the range one is
        set. A hand torque beyond the calibration range alone does not stop the
        check: its value is still a measurement (a wrong rotor speed that kicks
        the wheel would otherwise blind the very check that finds it).
        """
        lo, hi = self._vehicle_range
        ok = lo <= vehicle_speed_kph <= hi and math.isfinite(steering_wheel_angle_deg)
        veh = self.vehicle
        usable = veh.on_frame(t, counter, crc_ok, ok)
        pl = self.plausibility
        if pl is not None:
            tas = self.tas
            st = tas.last_status
            # the twist term needs a measured, current hand torque at both ends of the interval
            twist = self._twist
            if usable and twist is not None and not tas.dtc & ~tas.range_bit \
                    and (st is _OK or st is _INITIAL):
                if pl.on_vehicle(t, steering_wheel_angle_deg, twist, veh.e2e.last_delta):
                    self._latched |= _PLAUSIBILITY_BIT
            else:
                pl.drop_reference()
        return usable

    def on_inverter_status(
        self, t: float, counter: int, crc_ok: bool, inverter_state: int, fault_bits: int
    ) -> bool:
        """INV_Status frame; True when it is good (E2E ok, no inverter fault).

        A fault: InverterState 2 or any of the InverterFault bits of
        :data:`INVERTER_FAULT_MASK`; implausible (the same bit): a state outside
        :data:`INVERTER_STATES` or a fault bit outside :data:`INVERTER_FAULT_DEFINED`.
        """
        ok = (inverter_state != INVERTER_FAULT_STATE and inverter_state in INVERTER_STATES
              and not fault_bits & INVERTER_FAULT_MASK
              and not fault_bits & ~INVERTER_FAULT_DEFINED)
        return self.inverter_status.on_frame(t, counter, crc_ok, ok)

    def check_timeouts(self, t: float) -> None:
        """Missing cycles and timeouts of all inputs at time ``t`` (s); call once per cycle."""
        self.tas.check_timeout(t)
        self.rotor.check_timeout(t)
        self.vehicle.check_timeout(t)
        self.inverter_status.check_timeout(t)

"""The UDS server of the ECUs (ISO 14229-1): requests in, responses out, time passed in.

:class:`UdsServer` is the diagnostic service logic without a transport: the ISO-TP
binding (``steer_sil.harness.diag``) hands it each reassembled request with the
time it came (:meth:`UdsServer.request`) and sends what it returns;
:meth:`UdsServer.poll` gives the responses that come later (a routine that took
longer than P2) and runs the S3 session timer; :meth:`UdsServer.cycle` feeds the
ECU's DTC word and live values every ECU cycle. Nothing here reads a clock, so a
lockstep run is deterministic.

Services
--------
======  ===========================  ==========================================================
SID     service                      sub-functions, parameters; conditions
======  ===========================  ==========================================================
0x10    DiagnosticSessionControl     0x01 default, 0x03 extended; 0x02 programming is refused
                                     (0x7E from default, 0x22 from extended: no boot loader)
0x11    ECUReset                     0x01 hard reset (:attr:`UdsServer.reset_requested`; the
                                     node restarts the ECU software); refused (0x22) above
                                     :data:`RESET_MAX_SPEED_KPH`
0x14    ClearDiagnosticInformation   group 0xFFFFFF (all) or one DTC
0x19    ReadDTCInformation           0x01, 0x02, 0x04 (snapshot 0x01 first, 0x02 latest,
                                     0xFF all), 0x06 (extended data, 0xFF all), 0x0A
0x22    ReadDataByIdentifier         one or more DIDs (:meth:`UdsServer.did_table`)
0x2E    WriteDataByIdentifier        the calibration DIDs; extended session (0x7F) and
                                     security unlocked (0x33)
0x27    SecurityAccess               0x01 request seed, 0x02 send key; extended session;
                                     :func:`security_key`; :data:`MAX_ATTEMPTS` wrong keys
                                     → 0x36 and :data:`LOCKOUT_S` of 0x37
0x31    RoutineControl               0x01 start, 0x02 stop, 0x03 results of the routines
                                     (:data:`ROUTINES`); extended session, security
0x3E    TesterPresent                0x00; keeps a non-default session (S3)
0x28    CommunicationControl         0x00..0x03 on communication type 0x01..0x03;
                                     extended session
0x85    ControlDTCSetting            0x01 on, 0x02 off; extended session
======  ===========================  ==========================================================

Negative responses (``7F SID NRC``): 0x11 serviceNotSupported, 0x12
subFunctionNotSupported, 0x13 incorrectMessageLengthOrInvalidFormat, 0x21
busyRepeatRequest (a request while one is pending), 0x22 conditionsNotCorrect, 0x24
requestSequenceError, 0x31 requestOutOfRange, 0x33 securityAccessDenied, 0x35
invalidKey, 0x36 exceedNumberOfAttempts, 0x37 requiredTimeDelayNotExpired, 0x78
requestCorrectlyReceived-ResponsePending, 0x7E subFunctionNotSupportedInActiveSession,
0x7F serviceNotSupportedInActiveSession. A sub-function with bit 7 set
(suppressPosRspMsgIndicationBit) suppresses the positive response (0x10, 0x11,
0x27, 0x28, 0x31, 0x3E, 0x85); a functionally addressed request gets no 0x11,
0x12, 0x31, 0x7E or 0x7F (ISO 14229-1 clause 7.5).

Timing: P2server :data:`P2_S`, P2*server :data:`P2_STAR_S` (both reported in the
0x10 response), S3server :data:`S3_S`.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

from steer_sil.ecu.dtc import (
    EPS_SNAPSHOT,
    EXTENDED_RECORDS,
    STATUS_AVAILABILITY_MASK,
    TRACTOR_SNAPSHOT,
    DataField,
    DtcStore,
)

__all__ = [
    "EPS_CALIBRATION",
    "EPS_LIVE",
    "IDENTITY_DIDS",
    "LOCKOUT_S",
    "MAX_ATTEMPTS",
    "P2_S",
    "P2_STAR_S",
    "RESET_TIME_S",
    "ROUTINES",
    "S3_S",
    "TRACTOR_CALIBRATION",
    "TRACTOR_LIVE",
    "CalibrationField",
    "EcuIdentity",
    "Nrc",
    "Routine",
    "Session",
    "UdsServer",
    "security_key",
]

P2_S = 0.050
"""P2server: the longest time from a request to its (first) response, s."""
P2_STAR_S = 5.0
"""P2*server: the longest time from a 0x78 to the next response, s."""
S3_S = 5.0
"""S3server: a non-default session without a request for this long ends, s."""
MAX_ATTEMPTS = 3
"""Wrong keys in a row before SecurityAccess locks out (0x36)."""
LOCKOUT_S = 10.0
"""After :data:`MAX_ATTEMPTS` wrong keys, requests for a seed get 0x37 for this long, s."""
RESET_TIME_S = 0.25
"""A hard reset (ECUReset 0x01) keeps the ECU software off this long, s: it sends
nothing and serves no request until it starts again."""
RESET_MAX_SPEED_KPH = 3.0
"""ECUReset is refused (0x22) above this vehicle speed, km/h."""
SECURITY_XOR = 0x5A3C96E1
"""Constant of :func:`security_key`."""
SECURITY_ADD = 0x13572468
"""Constant of :func:`security_key`."""


class Nrc(enum.IntEnum):
    """The negative response codes this server sends (ISO 14229-1 Annex A.1)."""

    SERVICE_NOT_SUPPORTED = 0x11
    SUB_FUNCTION_NOT_SUPPORTED = 0x12
    INCORRECT_LENGTH = 0x13
    BUSY_REPEAT_REQUEST = 0x21
    CONDITIONS_NOT_CORRECT = 0x22
    REQUEST_SEQUENCE_ERROR = 0x24
    REQUEST_OUT_OF_RANGE = 0x31
    SECURITY_ACCESS_DENIED = 0x33
    INVALID_KEY = 0x35
    EXCEEDED_NUMBER_OF_ATTEMPTS = 0x36
    REQUIRED_TIME_DELAY_NOT_EXPIRED = 0x37
    RESPONSE_PENDING = 0x78
    SUB_FUNCTION_NOT_SUPPORTED_IN_ACTIVE_SESSION = 0x7E
    SERVICE_NOT_SUPPORTED_IN_ACTIVE_SESSION = 0x7F


_FUNCTIONAL_SILENT = frozenset({0x11, 0x12, 0x31, 0x7E, 0x7F})


class Session(enum.IntEnum):
    """Diagnostic sessions."""

    DEFAULT = 0x01
    PROGRAMMING = 0x02
    EXTENDED = 0x03


def security_key(seed: int) -> int:
    """The key of a 4-byte seed: ``rotl32(seed XOR 0x5A3C96E1, 7) + 0x13572468 mod 2**32``.

    Examples
    --------
    >>> hex(security_key(0x12345678))
    '0x17b7710c'
    """
    x = (seed ^ SECURITY_XOR) & 0xFFFFFFFF
    x = ((x << 7) | (x >> 25)) & 0xFFFFFFFF
    return (x + SECURITY_ADD) & 0xFFFFFFFF


@dataclass(frozen=True, slots=True)
class EcuIdentity:
    """The identification DIDs of an ECU.

    Parameters
    ----------
    spare_part : str
        0xF187 vehicleManufacturerSparePartNumber (ASCII).
    software_version : str
        0xF189 vehicleManufacturerECUSoftwareVersionNumber (ASCII).
    serial : str
        0xF18C ECUSerialNumber (ASCII).
    calibration_id : str
        0xF1A0 the calibration's name (ASCII, 16 bytes, space padded).
    calibration_crc : int
        0xF1A1 CRC-32 of the calibration (4 bytes).
    """

    spare_part: str
    software_version: str
    serial: str
    calibration_id: str
    calibration_crc: int


@dataclass(frozen=True, slots=True)
class CalibrationField:
    """A calibration value WriteDataByIdentifier may change.

    Parameters
    ----------
    field : DataField
        Its DID and encoding; ``field.name`` is the key the ECU applies it by.
    lo, hi : float
        The allowed physical range (a value outside: 0x31).
    """

    field: DataField
    lo: float
    hi: float


@dataclass(frozen=True, slots=True)
class Routine:
    """A routine of RoutineControl.

    Parameters
    ----------
    rid : int
        Routine identifier.
    name : str
        What it does.
    start_s : float
        How long its start takes, s; longer than :data:`P2_S`: the start is
        answered with 0x78 first and positively when it is done.
    run_s : float
        How long it then runs in the background, s (stop 0x02 allowed meanwhile;
        results 0x03 say 0x01 running, 0x00 done, 0x02 stopped).
    """

    rid: int
    name: str
    start_s: float = 0.0
    run_s: float = 0.0


ROUTINES: tuple[Routine, ...] = (
    Routine(0x0200, "centre learning (rotor offset / straight-ahead position)", start_s=0.3),
    Routine(0x0201, "self-test: result = the number of confirmed DTCs"),
    Routine(0x0202, "end-stop learning (runs 2 s in the background)", run_s=2.0),
)
"""The routines of both ECUs."""

EPS_LIVE: tuple[DataField, ...] = (
    *EPS_SNAPSHOT,
    DataField(0xDD05, "motor_torque_ref_Nm", "motor torque reference, N·m (0.001)", "h", 1e-3),
    DataField(0xDD06, "dtc_word", "the ECU's DTC word (32 bits)", "I"),
)
"""Live values of the EPS and e-bus ECU (ReadDataByIdentifier)."""

TRACTOR_LIVE: tuple[DataField, ...] = (
    *TRACTOR_SNAPSHOT,
    DataField(0xDD07, "set_point_deg", "wheel-angle set-point in use, deg (0.01)", "h", 0.01),
    DataField(0xDD06, "dtc_word", "the ECU's DTC word (32 bits)", "I"),
)
"""Live values of the autosteer ECU (ReadDataByIdentifier)."""

EPS_CALIBRATION: tuple[CalibrationField, ...] = (
    CalibrationField(DataField(0xFD00, "assist_enabled",
                               "assist enabled (1) or off (0, ASSIST_OFF)", "B"), 0, 1),
)
"""Calibration values of the EPS and e-bus ECU (WriteDataByIdentifier)."""

TRACTOR_CALIBRATION: tuple[CalibrationField, ...] = (
    CalibrationField(DataField(0xFD10, "stuck_time_s",
                               "WAS_STUCK detection time, s (0.01)", "H", 0.01), 0.05, 10.0),
)
"""Calibration values of the autosteer ECU (WriteDataByIdentifier)."""

IDENTITY_DIDS: Mapping[int, str] = {
    0xF187: "vehicleManufacturerSparePartNumber (ASCII)",
    0xF189: "vehicleManufacturerECUSoftwareVersionNumber (ASCII)",
    0xF18C: "ECUSerialNumber (ASCII)",
    0xF186: "ActiveDiagnosticSession (1 byte)",
    0xF1A0: "calibration id: the calibration's name (ASCII, 16 bytes)",
    0xF1A1: "calibration CRC-32 (4 bytes, big-endian)",
}
"""The identification DIDs every ECU serves (besides its live and calibration DIDs)."""


@dataclass
class _Pending:
    due_s: float
    response: bytes


@dataclass
class _RoutineRun:
    end_s: float
    result: bytes
    stopped: bool = False


@dataclass
class UdsServer:
    """The UDS service logic of one ECU (see the module docstring).

    Parameters
    ----------
    identity : EcuIdentity
    dtcs : DtcStore
        The ECU's DTC memory (fed by :meth:`cycle`).
    live : sequence of DataField
        Live values for ReadDataByIdentifier (keys of the ``env`` of :meth:`cycle`).
    calibration : sequence of CalibrationField
        Values WriteDataByIdentifier may change.
    calibration_values : mapping
        Their values at start, by name.
    apply : callable, optional
        ``apply(name, value)`` puts a written value into the ECU software.

    Attributes
    ----------
    reset_requested : bool
        An ECUReset was answered; the node restarts the ECU software and calls
        :meth:`power_up`.
    tx_enabled, rx_enabled : bool
        CommunicationControl's state of the normal communication messages.
    """

    identity: EcuIdentity
    dtcs: DtcStore
    live: Sequence[DataField] = ()
    calibration: Sequence[CalibrationField] = ()
    calibration_values: Mapping[str, float] = field(default_factory=dict)
    apply: Callable[[str, float], None] | None = None
    session: Session = field(init=False, default=Session.DEFAULT)
    unlocked: bool = field(init=False, default=False)
    reset_requested: bool = field(init=False, default=False)
    tx_enabled: bool = field(init=False, default=True)
    rx_enabled: bool = field(init=False, default=True)
    env: dict[str, float] = field(init=False, default_factory=dict)
    _values: dict[str, float] = field(init=False)
    _seed: int | None = field(init=False, default=None)
    _seed_state: int = field(init=False, default=0x2545F491)
    _failed_keys: int = field(init=False, default=0)
    _locked_until: float = field(init=False, default=float("-inf"))
    _last_request: float = field(init=False, default=0.0)
    _pending: _Pending | None = field(init=False, default=None)
    _routines: dict[int, _RoutineRun] = field(init=False, default_factory=dict)
    _dids: dict[int, DataField] = field(init=False)
    _sample: Callable[[], Mapping[str, float]] | None = field(init=False, default=None)
    _time_s: float = field(init=False, default=0.0)

    _cal: dict[int, CalibrationField] = field(init=False)

    def __post_init__(self) -> None:
        self._values = {c.field.name: float(self.calibration_values.get(c.field.name, 0.0))
                        for c in self.calibration}
        self._dids = {f.did: f for f in self.live}
        self._cal = {c.field.did: c for c in self.calibration}
        clash = set(self._dids) & (set(self._cal) | set(IDENTITY_DIDS))
        if clash:
            raise ValueError(f"DIDs {sorted(hex(d) for d in clash)} are defined twice")

    # -- the ECU's side ------------------------------------------------------------
    def cycle(self, t: float, word: int,
              env: Mapping[str, float] | Callable[[], Mapping[str, float]]) -> None:
        """One ECU cycle at ``t`` (s): the DTC word and the live values.

        Parameters
        ----------
        t : float
            Cycle time, s.
        word : int
            The ECU's DTC word.
        env : mapping or callable
            The live values (names of the DID and snapshot tables), or what gives
            them: called only when the DTC word changed (a snapshot may be taken)
            and when a request reads them, so that an unchanged word costs nothing.
        """
        self._time_s = t
        if callable(env):
            self._sample = env
            if word == self.dtcs.last_word:
                return  # the store would change nothing
            env = env()
        else:
            self._sample = None
        e = self.env
        e.update(env)
        e["time_s"] = t
        self.dtcs.update(word, e)

    def _refresh(self) -> None:
        """The live values of the latest cycle (before a request reads them)."""
        if self._sample is not None:
            self.env.update(self._sample())
        self.env["time_s"] = self._time_s

    def power_up(self, t: float) -> None:
        """The ECU software (re)starts at ``t`` (s): a new operation cycle, default session."""
        self.reset_requested = False
        self._to_default()
        self._pending = None
        self._routines.clear()
        self._last_request = t
        self.dtcs.new_operation_cycle()

    def values(self) -> Mapping[str, float]:
        """The calibration values as written (by name)."""
        return dict(self._values)

    def did_table(self) -> list[tuple[int, str, str]]:
        """(DID, access, description) of every DID served, sorted by DID."""
        rows = [(d, "read", text) for d, text in IDENTITY_DIDS.items()]
        rows += [(f.did, "read", f.description) for f in self.live]
        rows += [(c.field.did, "read/write", f"{c.field.description}, {c.lo:g}..{c.hi:g}")
                 for c in self.calibration]
        return sorted(rows)

    # -- the tester's side ---------------------------------------------------------
    def request(self, data: bytes, t: float, *, functional: bool = False) -> list[bytes]:
        """Serve one request that arrived at ``t`` (s); the responses to send now.

        Parameters
        ----------
        data : bytes
            The request (SID first).
        t : float
            Arrival time, s.
        functional : bool
            It came on the functional request id.

        Returns
        -------
        list of bytes
            Nothing (suppressed), one response, or a 0x78 whose final response
            :meth:`poll` gives later.
        """
        self.poll(t)
        if not data:
            return []
        self._refresh()
        sid = data[0]
        self._last_request = t
        if self._pending is not None:
            return [bytes((0x7F, sid, Nrc.BUSY_REPEAT_REQUEST))]
        handler = self._HANDLERS.get(sid)
        if handler is None:
            out: bytes | None = bytes((0x7F, sid, Nrc.SERVICE_NOT_SUPPORTED))
        else:
            try:
                out = handler(self, data, t)
            except _NrcError as e:
                out = bytes((0x7F, sid, e.nrc))
        if out is None:
            return []
        if functional and out[0] == 0x7F and out[2] in _FUNCTIONAL_SILENT:
            return []
        return [out]

    def poll(self, t: float) -> list[bytes]:
        """At ``t`` (s): responses that are due now; the S3 timer."""
        out: list[bytes] = []
        p = self._pending
        if p is not None and t >= p.due_s - 1e-9:
            self._pending = None
            self._last_request = t
            out.append(p.response)
        if (self.session is not Session.DEFAULT and self._pending is None
                and t - self._last_request > S3_S):
            self._to_default()
        return out

    @property
    def busy(self) -> bool:
        """A response is pending (0x78 sent, the final one not yet)."""
        return self._pending is not None

    # -- services ------------------------------------------------------------------
    def _to_default(self) -> None:
        self.session = Session.DEFAULT
        self.unlocked = False
        self._seed = None
        self.tx_enabled = self.rx_enabled = True
        self.dtcs.setting_enabled = True

    def _need_extended(self) -> None:
        if self.session is not Session.EXTENDED:
            raise _NrcError(Nrc.SERVICE_NOT_SUPPORTED_IN_ACTIVE_SESSION)

    def _need_unlocked(self) -> None:
        if not self.unlocked:
            raise _NrcError(Nrc.SECURITY_ACCESS_DENIED)

    def _session_control(self, data: bytes, t: float) -> bytes | None:
        sf, suppress = _sub_function(data, 2)
        if sf not in (Session.DEFAULT, Session.EXTENDED, Session.PROGRAMMING):
            raise _NrcError(Nrc.SUB_FUNCTION_NOT_SUPPORTED)
        if sf == Session.PROGRAMMING:
            raise _NrcError(Nrc.CONDITIONS_NOT_CORRECT if self.session is Session.EXTENDED
                            else Nrc.SUB_FUNCTION_NOT_SUPPORTED_IN_ACTIVE_SESSION)
        if sf == Session.DEFAULT:
            self._to_default()
        else:
            self.session = Session.EXTENDED
            self.unlocked = False  # a session change locks again
            self._seed = None
        timing = struct.pack(">HH", round(P2_S * 1000), round(P2_STAR_S * 100))
        return None if suppress else bytes((0x50, sf)) + timing

    def _ecu_reset(self, data: bytes, t: float) -> bytes | None:
        sf, suppress = _sub_function(data, 2)
        if sf != 0x01:
            raise _NrcError(Nrc.SUB_FUNCTION_NOT_SUPPORTED)
        if self.env.get("vehicle_speed_kph", 0.0) > RESET_MAX_SPEED_KPH:
            raise _NrcError(Nrc.CONDITIONS_NOT_CORRECT)
        self.reset_requested = True
        return None if suppress else bytes((0x51, sf))

    def _clear(self, data: bytes, t: float) -> bytes | None:
        if len(data) != 4:
            raise _NrcError(Nrc.INCORRECT_LENGTH)
        group = int.from_bytes(data[1:4], "big")
        if group == 0xFFFFFF:
            self.dtcs.clear()
        elif group in self.dtcs.records:
            self.dtcs.clear([group])
        else:
            raise _NrcError(Nrc.REQUEST_OUT_OF_RANGE)
        return b"\x54"

    def _read_dtc(self, data: bytes, t: float) -> bytes | None:
        if len(data) < 2:
            raise _NrcError(Nrc.INCORRECT_LENGTH)
        sf = data[1]
        store = self.dtcs
        avail = STATUS_AVAILABILITY_MASK
        if sf in (0x01, 0x02):
            if len(data) != 3:
                raise _NrcError(Nrc.INCORRECT_LENGTH)
            found = store.matching(data[2])
            if sf == 0x01:  # format 0x01: ISO 14229-1 DTC format
                return bytes((0x59, 0x01, avail, 0x01)) + struct.pack(">H", len(found))
            return bytes((0x59, 0x02, avail)) + _dtc_list(found)
        if sf == 0x0A:
            if len(data) != 2:
                raise _NrcError(Nrc.INCORRECT_LENGTH)
            return bytes((0x59, 0x0A, avail)) + _dtc_list(store.all_statuses())
        if sf in (0x04, 0x06):
            if len(data) != 6:
                raise _NrcError(Nrc.INCORRECT_LENGTH)
            number = int.from_bytes(data[2:5], "big")
            rec_no = data[5]
            rec = store.records.get(number)
            if rec is None:
                raise _NrcError(Nrc.REQUEST_OUT_OF_RANGE)
            out = bytearray((0x59, sf)) + number.to_bytes(3, "big") + bytes((rec.status,))
            if sf == 0x04:
                if rec_no not in (0x01, 0x02, 0xFF):
                    raise _NrcError(Nrc.REQUEST_OUT_OF_RANGE)
                snaps = ((0x01, rec.first_snapshot), (0x02, rec.last_snapshot))
                spec = store.table.snapshot
                for n, snap in snaps:
                    if snap is not None and rec_no in (n, 0xFF):
                        out += bytes((n, len(spec)))
                        for f in spec:
                            out += struct.pack(">H", f.did) + f.encode(snap[f.name])
            else:
                if rec_no not in EXTENDED_RECORDS and rec_no != 0xFF:
                    raise _NrcError(Nrc.REQUEST_OUT_OF_RANGE)
                for n in EXTENDED_RECORDS:
                    if rec_no in (n, 0xFF):
                        out += bytes((n, rec.extended(n)))
            return bytes(out)
        raise _NrcError(Nrc.SUB_FUNCTION_NOT_SUPPORTED)

    def _did_bytes(self, did: int) -> bytes | None:
        ident = self.identity
        text = {0xF187: ident.spare_part, 0xF189: ident.software_version, 0xF18C: ident.serial,
                0xF1A0: ident.calibration_id.ljust(16)[:16]}.get(did)
        if text is not None:
            return text.encode("ascii", "replace")
        if did == 0xF1A1:
            return struct.pack(">I", ident.calibration_crc & 0xFFFFFFFF)
        if did == 0xF186:
            return bytes((int(self.session),))
        f = self._dids.get(did)
        if f is not None:
            return f.encode(self.env.get(f.name, float("nan")))
        c = self._cal.get(did)
        if c is not None:
            return c.field.encode(self._values[c.field.name])
        return None

    def _read_did(self, data: bytes, t: float) -> bytes | None:
        if len(data) < 3 or len(data) % 2 != 1:
            raise _NrcError(Nrc.INCORRECT_LENGTH)
        out = bytearray(b"\x62")
        for i in range(1, len(data), 2):
            did = int.from_bytes(data[i:i + 2], "big")
            value = self._did_bytes(did)
            if value is not None:
                out += data[i:i + 2] + value
        if len(out) == 1:
            raise _NrcError(Nrc.REQUEST_OUT_OF_RANGE)
        return bytes(out)

    def _write_did(self, data: bytes, t: float) -> bytes | None:
        if len(data) < 4:
            raise _NrcError(Nrc.INCORRECT_LENGTH)
        did = int.from_bytes(data[1:3], "big")
        c = self._cal.get(did)
        if c is None:
            raise _NrcError(Nrc.REQUEST_OUT_OF_RANGE)
        if len(data) != 3 + c.field.size:
            raise _NrcError(Nrc.INCORRECT_LENGTH)
        self._need_extended()
        self._need_unlocked()
        value = c.field.decode(data[3:])
        if not c.lo <= value <= c.hi:
            raise _NrcError(Nrc.REQUEST_OUT_OF_RANGE)
        self._values[c.field.name] = value
        if self.apply is not None:
            self.apply(c.field.name, value)
        return b"\x6E" + data[1:3]

    def _next_seed(self) -> int:
        x = self._seed_state  # xorshift32: a deterministic seed sequence, never 0
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        self._seed_state = x
        return x

    def _security(self, data: bytes, t: float) -> bytes | None:
        sf, suppress = _sub_function(data, None)
        if sf not in (0x01, 0x02):
            raise _NrcError(Nrc.SUB_FUNCTION_NOT_SUPPORTED)
        self._need_extended()
        if sf == 0x01:
            if len(data) != 2:
                raise _NrcError(Nrc.INCORRECT_LENGTH)
            if t < self._locked_until:
                raise _NrcError(Nrc.REQUIRED_TIME_DELAY_NOT_EXPIRED)
            if self.unlocked:
                seed = 0  # already unlocked: a zero seed
            else:
                seed = self._seed = self._next_seed()
            return None if suppress else b"\x67\x01" + struct.pack(">I", seed)
        if len(data) != 6:
            raise _NrcError(Nrc.INCORRECT_LENGTH)
        if self._seed is None:
            raise _NrcError(Nrc.REQUEST_SEQUENCE_ERROR)
        key = int.from_bytes(data[2:6], "big")
        seed, self._seed = self._seed, None
        if key != security_key(seed):
            self._failed_keys += 1
            if self._failed_keys >= MAX_ATTEMPTS:
                self._failed_keys = 0
                self._locked_until = t + LOCKOUT_S
                raise _NrcError(Nrc.EXCEEDED_NUMBER_OF_ATTEMPTS)
            raise _NrcError(Nrc.INVALID_KEY)
        self._failed_keys = 0
        self.unlocked = True
        return None if suppress else b"\x67\x02"

    def _routine(self, data: bytes, t: float) -> bytes | None:
        if len(data) < 4:
            raise _NrcError(Nrc.INCORRECT_LENGTH)
        sf, suppress = _sub_function(data, None)
        if sf not in (0x01, 0x02, 0x03):
            raise _NrcError(Nrc.SUB_FUNCTION_NOT_SUPPORTED)
        rid = int.from_bytes(data[2:4], "big")
        routine = next((r for r in ROUTINES if r.rid == rid), None)
        if routine is None:
            raise _NrcError(Nrc.REQUEST_OUT_OF_RANGE)
        self._need_extended()
        self._need_unlocked()
        head = bytes((0x71, sf)) + data[2:4]
        run = self._routines.get(rid)
        running = run is not None and not run.stopped and t < run.end_s
        if sf == 0x01:
            if running:
                raise _NrcError(Nrc.REQUEST_SEQUENCE_ERROR)
            self._routines[rid] = _RoutineRun(t + routine.start_s + routine.run_s,
                                              self._routine_result(rid))
            if routine.start_s > P2_S:
                self._pending = _Pending(t + routine.start_s, head)
                return bytes((0x7F, 0x31, Nrc.RESPONSE_PENDING))
            return None if suppress else head
        if sf == 0x02:
            if not running:
                raise _NrcError(Nrc.REQUEST_SEQUENCE_ERROR)
            assert run is not None
            run.stopped = True
            return None if suppress else head
        if run is None:
            raise _NrcError(Nrc.REQUEST_SEQUENCE_ERROR)
        status = 0x02 if run.stopped else 0x01 if running else 0x00
        return head + bytes((status,)) + (run.result if status == 0x00 else b"")

    def _routine_result(self, rid: int) -> bytes:
        if rid == 0x0201:
            return bytes((min(255, len(self.dtcs.matching(0x08))),))
        return b"\x00"  # centre learning: 0 = learnt

    def _tester_present(self, data: bytes, t: float) -> bytes | None:
        sf, suppress = _sub_function(data, 2)
        if sf != 0x00:
            raise _NrcError(Nrc.SUB_FUNCTION_NOT_SUPPORTED)
        return None if suppress else b"\x7E\x00"

    def _communication_control(self, data: bytes, t: float) -> bytes | None:
        sf, suppress = _sub_function(data, 3)
        if sf > 0x03:
            raise _NrcError(Nrc.SUB_FUNCTION_NOT_SUPPORTED)
        self._need_extended()
        if data[2] & 0x0F not in (0x01, 0x02, 0x03):
            raise _NrcError(Nrc.REQUEST_OUT_OF_RANGE)
        self.rx_enabled = sf in (0x00, 0x01)
        self.tx_enabled = sf in (0x00, 0x02)
        return None if suppress else bytes((0x68, sf))

    def _dtc_setting(self, data: bytes, t: float) -> bytes | None:
        sf, suppress = _sub_function(data, 2)
        if sf not in (0x01, 0x02):
            raise _NrcError(Nrc.SUB_FUNCTION_NOT_SUPPORTED)
        self._need_extended()
        self.dtcs.setting_enabled = sf == 0x01
        return None if suppress else bytes((0xC5, sf))

    _HANDLERS: ClassVar[Mapping[int, Callable[[UdsServer, bytes, float], bytes | None]]]


UdsServer._HANDLERS = {
    0x10: UdsServer._session_control, 0x11: UdsServer._ecu_reset, 0x14: UdsServer._clear,
    0x19: UdsServer._read_dtc, 0x22: UdsServer._read_did, 0x2E: UdsServer._write_did,
    0x27: UdsServer._security, 0x31: UdsServer._routine, 0x3E: UdsServer._tester_present,
    0x28: UdsServer._communication_control, 0x85: UdsServer._dtc_setting,
}


class _NrcError(Exception):
    """A negative response: raised by a service, answered ``7F SID NRC``."""

    def __init__(self, nrc: Nrc) -> None:
        super().__init__(f"NRC {int(nrc):#04x}")
        self.nrc = nrc


def _sub_function(data: bytes, length: int | None) -> tuple[int, bool]:
    """(sub-function without bit 7, suppressPosRspMsgIndicationBit); checks the length."""
    if len(data) < 2 or (length is not None and len(data) != length):
        raise _NrcError(Nrc.INCORRECT_LENGTH)
    return data[1] & 0x7F, bool(data[1] & 0x80)


def _dtc_list(found: Sequence[tuple[int, int]]) -> bytes:
    return b"".join(n.to_bytes(3, "big") + bytes((s,)) for n, s in found)

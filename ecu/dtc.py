"""DTCs as ISO 14229-1 knows them: the DTC tables of the ECUs and the DTC status model.

The ECU software keeps one 32-bit word of diagnostic conditions per ECU
(:class:`steer_sil.ecu.diagnostics.Dtc` for the EPS and e-bus ECU,
:class:`steer_sil.ecu.autosteer_calibration.AsDtc` for the tractor). This module
gives each condition a 3-byte DTC number and keeps, per DTC, what a UDS server
reports about it (ISO 14229-1:2020, clause 11.3 and Annex D):

* the **status byte** (:class:`Status`), its eight bits;
* **operation cycles** (:meth:`DtcStore.new_operation_cycle`: the ECU's power-up or
  reset): pending, confirmation, aging and warning-indicator healing count in them;
* the **confirmation threshold** (operation cycles with a failure before the DTC is
  confirmed), the **aging threshold** (failure-free operation cycles after which a
  confirmed DTC is forgotten) and the **healing threshold** (failure-free cycles
  after which the warning indicator goes off);
* the **occurrence counter** (how often the test went from passed to failed), the
  **aging counter**, a **snapshot record** of the first and of the latest failure
  (the environment: time, vehicle speed, hand torque or wheel angle, ECU state) and
  the **extended data** records.

The DTC numbers
---------------
A DTC is ISO 15031-6 / SAE J2012 style: two bytes name the component ("C0545": the
first letter's two bits, 01 = chassis, then four hex digits), the third byte is the
failure type (SAE J2012-DA's failure type byte, FTB). The component codes are chosen
for this emulator (generic chassis range C0xxx, none taken from a maker's list);
the failure types follow J2012-DA:

=====  ===============================================  ==========================
FTB    J2012-DA meaning                                 used for
=====  ===============================================  ==========================
0x16   circuit voltage below threshold                  wheel-angle pot volts low
0x17   circuit voltage above threshold                  wheel-angle pot volts high
0x29   signal invalid                                   a value out of range
0x64   signal plausibility failure                      rotor speed, angle rate
0x71   actuator stuck                                   wheel angle does not move
0x81   invalid serial data received                     wrong frame length
0x82   alive / sequence counter incorrect / not updated  counter jump
0x83   value of signal protection calculation incorrect  CRC error
0x87   missing message                                  timeout
0x8F   erratic                                          repeated alive counter
0x96   component internal failure                       inverter or sensor fault
=====  ===============================================  ==========================

The status model
----------------
Each ECU cycle :meth:`DtcStore.update` gets the DTC word: a bit set is a test
that *failed* this cycle, a bit clear one that *passed* (every condition is
supervised every cycle). For one DTC, with bits TF, TFTOC, PDTC, CDTC, TNCSLC,
TFSLC, TNCTOC, WIR (:class:`Status`):

* **cleared** (:meth:`DtcStore.clear`, UDS 0x14): status 0x50 (TNCSLC, TNCTOC),
  counters, snapshots and extended data erased;
* **test failed**: TF, TFTOC, TFSLC, PDTC set, TNCTOC, TNCSLC reset; the first
  failure in an operation cycle counts that cycle toward confirmation; CDTC set
  when ``confirmation_threshold`` cycles have failed (and WIR, if the DTC has a
  warning indicator); the aging and healing counters restart; on a TF 0 → 1 the
  occurrence counter counts and the snapshot of the latest failure is taken (and of
  the first one, once after a clear);
* **test passed**: TF reset, TNCTOC and TNCSLC reset;
* **new operation cycle**: if the cycle that ends was tested and never failed, PDTC
  is reset (and the cycles toward confirmation start again), a confirmed DTC ages
  by one cycle (CDTC reset at ``aging_threshold``: "aged", counted) and the warning
  indicator heals by one (WIR reset at ``healing_threshold``); then TFTOC is reset
  and TNCTOC set. TF stays as it was.

ControlDTCSetting (UDS 0x85 off) freezes every status: :meth:`DtcStore.update`
then changes nothing (:attr:`DtcStore.setting_enabled`).

Pure Python, deterministic: time comes in as an argument. No CAN here.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from steer_sil.ecu.autosteer_calibration import DtcBits
from steer_sil.ecu.diagnostics import Dtc

__all__ = [
    "EPS_DTCS",
    "EPS_SNAPSHOT",
    "EXTENDED_RECORDS",
    "STATUS_AVAILABILITY_MASK",
    "TRACTOR_SNAPSHOT",
    "DataField",
    "DtcEntry",
    "DtcRecord",
    "DtcStore",
    "DtcTable",
    "Status",
    "dtc_code",
    "dtc_number",
    "tractor_dtcs",
]


class Status(enum.IntFlag):
    """The DTC status byte of ISO 14229-1 (clause D.2), bit 0 first."""

    TF = 0x01
    """testFailed: the latest test result is a failure."""
    TFTOC = 0x02
    """testFailedThisOperationCycle."""
    PDTC = 0x04
    """pendingDTC: failed in the current or the last completed operation cycle."""
    CDTC = 0x08
    """confirmedDTC: failed in ``confirmation_threshold`` operation cycles, not aged yet."""
    TNCSLC = 0x10
    """testNotCompletedSinceLastClear."""
    TFSLC = 0x20
    """testFailedSinceLastClear."""
    TNCTOC = 0x40
    """testNotCompletedThisOperationCycle."""
    WIR = 0x80
    """warningIndicatorRequested."""


STATUS_AVAILABILITY_MASK = 0xFF
"""The status bits this server supports: all eight."""

CLEARED_STATUS = int(Status.TNCSLC | Status.TNCTOC)
"""The status of a DTC after a clear and before any test (0x50)."""

EXTENDED_RECORDS: Mapping[int, str] = {
    0x01: "occurrence counter (test failed after passed, since the last clear; 1 byte)",
    0x02: "aging counter (failure-free operation cycles since the latest failure; 1 byte)",
    0x03: "aged counter (times the DTC aged out of confirmed; 1 byte)",
    0x04: "operation cycles failed toward confirmation (1 byte)",
}
"""Extended data records (UDS 0x19 0x06): record number → content. Every record is
one byte, saturated at 255."""


def dtc_number(code: str) -> int:
    """The 3-byte DTC of ``code``: ``"C0545-83"`` → 0x454583.

    Parameters
    ----------
    code : str
        ``L`` (P, C, B or U), four hex digits (the first 0..3), ``-`` and the
        failure type byte as two hex digits.

    Raises
    ------
    ValueError
        ``code`` is not of that form.

    Examples
    --------
    >>> hex(dtc_number("C0545-83"))
    '0x454583'
    >>> dtc_code(0x454583)
    'C0545-83'
    """
    letters = "PCBU"
    ok = (len(code) == 8 and code[0] in letters and code[5] == "-" and code[1] in "0123"
          and all(c in "0123456789ABCDEF" for c in code[2:5] + code[6:]))
    if not ok:
        raise ValueError(f'expected a DTC like "C0545-83" (letter PCBU, 4 hex digits, the '
                         f'first 0..3, "-", 2 hex digits), got "{code}"')
    return letters.index(code[0]) << 22 | int(code[1:5], 16) << 8 | int(code[6:], 16)


def dtc_code(number: int) -> str:
    """The text form of a 3-byte DTC (inverse of :func:`dtc_number`)."""
    if not 0 <= number <= 0xFFFFFF:
        raise ValueError(f"expected a 3-byte DTC (0..0xFFFFFF), got {number:#x}")
    return f"{'PCBU'[number >> 22]}{number >> 8 & 0x3FFF:04X}-{number & 0xFF:02X}"


@dataclass(frozen=True, slots=True)
class DataField:
    """A value in a data record (a DID's data, a snapshot entry): scaled integer, big-endian.

    Parameters
    ----------
    did : int
        Data identifier, 0..0xFFFF.
    name : str
        Key of the value in the environment mapping (e.g. ``"hand_torque_Nm"``).
    description : str
        What it is, with its unit.
    fmt : str
        :mod:`struct` format of the raw value without byte order (``"H"``, ``"h"``,
        ``"B"``, ``"I"``).
    scale : float
        Physical value per raw unit (physical = raw · scale).
    """

    did: int
    name: str
    description: str
    fmt: str
    scale: float = 1.0

    @property
    def size(self) -> int:
        """Bytes of the raw value."""
        return struct.calcsize(">" + self.fmt)

    def encode(self, value: float) -> bytes:
        """The raw bytes of ``value`` (rounded, saturated at the raw range; NaN is 0)."""
        bits = 8 * self.size
        lo, hi = (-(1 << bits - 1), (1 << bits - 1) - 1) if self.fmt.islower() else (
            0, (1 << bits) - 1)
        raw = 0 if not math.isfinite(value) else round(value / self.scale)
        return struct.pack(">" + self.fmt, min(hi, max(lo, raw)))

    def decode(self, data: bytes) -> float:
        """The physical value of the raw bytes ``data``."""
        return float(struct.unpack(">" + self.fmt, data)[0]) * self.scale


EPS_SNAPSHOT: tuple[DataField, ...] = (
    DataField(0xDD00, "time_s", "ECU time since start, s (1 ms)", "I", 1e-3),
    DataField(0xDD01, "vehicle_speed_kph", "vehicle speed, km/h (0.01)", "H", 0.01),
    DataField(0xDD02, "hand_torque_Nm", "hand torque, N·m (0.01)", "h", 0.01),
    DataField(0xDD03, "ecu_state", "ECU state (EcuState)", "B"),
)
"""The snapshot record of the EPS and e-bus ECU (UDS 0x19 0x04), in record order."""

TRACTOR_SNAPSHOT: tuple[DataField, ...] = (
    DataField(0xDD00, "time_s", "ECU time since start, s (1 ms)", "I", 1e-3),
    DataField(0xDD01, "vehicle_speed_kph", "ground speed, km/h (0.01)", "H", 0.01),
    DataField(0xDD04, "wheel_angle_deg", "Ackermann wheel angle, deg (0.01)", "h", 0.01),
    DataField(0xDD03, "ecu_state", "ECU state (AutosteerState)", "B"),
)
"""The snapshot record of the autosteer ECU (UDS 0x19 0x04), in record order."""


@dataclass(frozen=True, slots=True)
class DtcEntry:
    """One row of a DTC table.

    Parameters
    ----------
    name : str
        The condition's name in the ECU's DTC word (e.g. ``"TAS_CRC"``).
    code : str
        The DTC (``"C0545-83"``, :func:`dtc_number`).
    mask : int
        The condition's bit in the DTC word (``1 << bit``).
    description : str
        What fails, one line.
    warning : bool
        The DTC requests the warning indicator when confirmed.
    """

    name: str
    code: str
    mask: int
    description: str
    warning: bool = True

    @property
    def number(self) -> int:
        """The 3-byte DTC."""
        return dtc_number(self.code)


@dataclass(frozen=True, slots=True)
class DtcTable:
    """The DTCs of one ECU: its rows, its snapshot record and its thresholds.

    Parameters
    ----------
    system : str
        Which ECU (``"eps"``, ``"tractor"``).
    entries : tuple of DtcEntry
        One per condition of the ECU's DTC word; DTC numbers and masks distinct.
    snapshot : tuple of DataField
        The snapshot record's data identifiers, in order.
    confirmation_threshold : int
        Operation cycles with a failure before the DTC is confirmed, ≥ 1.
    aging_threshold : int
        Failure-free operation cycles after which a confirmed DTC ages out, ≥ 1.
    healing_threshold : int
        Failure-free operation cycles after which the warning indicator goes off, ≥ 1.
    """

    system: str
    entries: tuple[DtcEntry, ...]
    snapshot: tuple[DataField, ...]
    confirmation_threshold: int = 1
    aging_threshold: int = 40
    healing_threshold: int = 3

    def __post_init__(self) -> None:
        for name in ("confirmation_threshold", "aging_threshold", "healing_threshold"):
            v = getattr(self, name)
            if not 1 <= v <= 255:
                raise ValueError(f"DtcTable.{name} must be within [1, 255], got {v}")
        seen: dict[int, str] = {}
        masks: dict[int, str] = {}
        for e in self.entries:
            n = e.number
            if n in seen:
                raise ValueError(f"DTC {e.code} of {e.name} is already {seen[n]}'s")
            if e.mask in masks or e.mask <= 0 or e.mask & (e.mask - 1):
                raise ValueError(f"DTC {e.name}: mask {e.mask:#x} must be one bit, not "
                                 f"used by another row ({masks.get(e.mask, '-')})")
            seen[n] = e.name
            masks[e.mask] = e.name

    def entry(self, number: int) -> DtcEntry | None:
        """The row of DTC ``number``, or None."""
        for e in self.entries:
            if e.number == number:
                return e
        return None


_FTB = {"CRC": "83", "COUNTER": "82", "TIMEOUT": "87", "RANGE": "29", "REPEATED": "8F",
        "LENGTH": "81"}
_KIND_TEXT = {"CRC": "CRC error", "COUNTER": "alive counter jump", "TIMEOUT": "timeout",
              "RANGE": "value out of range", "REPEATED": "alive counter repeated",
              "LENGTH": "wrong frame length"}


def _input_rows(prefix: str, component: str, message: str,
                mask_of: Callable[[str], int], kinds: Iterable[str]) -> list[DtcEntry]:
    return [DtcEntry(f"{prefix}_{k}", f"{component}-{_FTB[k]}", mask_of(f"{prefix}_{k}"),
                     f"{message}: {_KIND_TEXT[k]}") for k in kinds]


def _eps_entries() -> tuple[DtcEntry, ...]:
    def m(name: str) -> int:
        return int(Dtc[name])

    all_kinds = ("CRC", "COUNTER", "TIMEOUT", "RANGE", "REPEATED", "LENGTH")
    rows = [
        *_input_rows("TAS", "C0545", "TAS_Torque (hand-torque sensor)", m, all_kinds),
        *_input_rows("ROTOR", "C0476", "INV_Rotor (motor position sensor)", m, all_kinds),
        *_input_rows("VEHICLE", "C0064", "VGW_Vehicle (vehicle gateway)", m, all_kinds),
        *_input_rows("INV_STATUS", "C0544", "INV_Status (inverter)", m,
                     ("CRC", "COUNTER", "TIMEOUT", "REPEATED", "LENGTH")),
        DtcEntry("INVERTER_FAULT", "C0544-96", m("INVERTER_FAULT"),
                 "inverter reports a fault (state 2, fault bits 0..3, 5)"),
        DtcEntry("ROTOR_PLAUSIBILITY", "C0476-64", m("ROTOR_PLAUSIBILITY"),
                 "rotor speed does not match the steering-wheel rate"),
    ]
    return tuple(sorted(rows, key=lambda e: e.mask))


EPS_DTCS = DtcTable("eps", _eps_entries(), EPS_SNAPSHOT)
"""The DTC table of the EPS ECU (also the e-bus's: the same software)."""


def tractor_dtcs(bits: DtcBits | None = None) -> DtcTable:
    """The DTC table of the autosteer ECU for a calibration's bit layout.

    Parameters
    ----------
    bits : DtcBits, optional
        The calibration's ``[dtc_bits]`` (default: the bundled layout, ``AsDtc``).
    """
    b = bits or DtcBits()

    def m(name: str) -> int:
        return b.mask(name.lower())

    rows = [
        *_input_rows("WAS", "C0710", "WAS_Angle (wheel-angle sensor)", m,
                     ("CRC", "COUNTER", "TIMEOUT", "REPEATED", "LENGTH")),
        DtcEntry("WAS_VOLTS_LOW", "C0710-16", m("WAS_VOLTS_LOW"),
                 "WAS_Angle: potentiometer voltage below the valid band"),
        DtcEntry("WAS_VOLTS_HIGH", "C0710-17", m("WAS_VOLTS_HIGH"),
                 "WAS_Angle: potentiometer voltage above the valid band"),
        DtcEntry("WAS_STUCK", "C0710-71", m("WAS_STUCK"),
                 "wheel angle does not move under a hard valve command"),
        DtcEntry("WAS_STATUS", "C0710-96", m("WAS_STATUS"), "WAS_Angle: sensor reports a fault"),
        DtcEntry("WAS_RATE", "C0710-64", m("WAS_RATE"),
                 "wheel angle changes faster than the cylinders can move it"),
        *_input_rows("SET_POINT", "C0720", "GUI_SetPoint (guidance)", m,
                     ("CRC", "COUNTER", "TIMEOUT", "RANGE", "REPEATED", "LENGTH")),
        *_input_rows("VEHICLE", "C0730", "TGW_Vehicle (tractor gateway)", m,
                     ("CRC", "COUNTER", "TIMEOUT", "RANGE", "REPEATED", "LENGTH")),
    ]
    return DtcTable("tractor", tuple(sorted(rows, key=lambda e: e.mask)), TRACTOR_SNAPSHOT)


@dataclass(slots=True)
class DtcRecord:
    """What the server keeps about one DTC (see the module docstring).

    Attributes
    ----------
    status : int
        The status byte (:class:`Status`).
    occurrences : int
        Test failed after passed (or after a clear), since the last clear.
    failed_cycles : int
        Operation cycles with a failure toward confirmation (since PDTC was last reset).
    aging : int
        Failure-free operation cycles since the latest failure (while confirmed).
    aged : int
        Times the DTC aged out of confirmed.
    healing : int
        Failure-free operation cycles since the latest failure (while WIR).
    first_snapshot, last_snapshot : dict or None
        The environment at the first failure since the last clear / the latest one.
    """

    status: int = CLEARED_STATUS
    occurrences: int = 0
    failed_cycles: int = 0
    aging: int = 0
    aged: int = 0
    healing: int = 0
    first_snapshot: dict[str, float] | None = None
    last_snapshot: dict[str, float] | None = None

    def extended(self, record: int) -> int:
        """Extended data record ``record`` (:data:`EXTENDED_RECORDS`), saturated at 255."""
        value = {0x01: self.occurrences, 0x02: self.aging, 0x03: self.aged,
                 0x04: self.failed_cycles}[record]
        return min(255, value)


_TF, _TFTOC, _PDTC, _CDTC = 0x01, 0x02, 0x04, 0x08
_TNCSLC, _TFSLC, _TNCTOC, _WIR = 0x10, 0x20, 0x40, 0x80
_FAIL_SET = _TF | _TFTOC | _TFSLC | _PDTC
_NOT_COMPLETED = _TNCSLC | _TNCTOC


@dataclass
class DtcStore:
    """The DTC memory of one ECU: a :class:`DtcRecord` per row of its table.

    Parameters
    ----------
    table : DtcTable

    Examples
    --------
    >>> store = DtcStore(EPS_DTCS)
    >>> tas_crc = dtc_number("C0545-83")
    >>> hex(store.records[tas_crc].status)
    '0x50'
    >>> store.update(int(Dtc.TAS_CRC), {"time_s": 0.5})
    >>> hex(store.records[tas_crc].status)  # TF TFTOC PDTC CDTC TFSLC WIR
    '0xaf'
    >>> store.update(0, {"time_s": 0.6}); store.new_operation_cycle()
    >>> hex(store.records[tas_crc].status)  # TF, TFTOC reset, TNCTOC set; still pending
    '0xec'
    """

    table: DtcTable
    records: dict[int, DtcRecord] = field(init=False)
    setting_enabled: bool = field(init=False, default=True)
    """False while ControlDTCSetting is off: statuses are frozen."""
    _last_word: int | None = field(init=False, default=None)
    _rows: tuple[tuple[int, int, bool], ...] = field(init=False)

    def __post_init__(self) -> None:
        self._rows = tuple((e.number, e.mask, e.warning) for e in self.table.entries)
        self.records = {}
        self.clear()

    def clear(self, numbers: Iterable[int] | None = None) -> None:
        """Clear the DTCs ``numbers`` (default: all): status 0x50, data erased."""
        for n in [r[0] for r in self._rows] if numbers is None else numbers:
            self.records[n] = DtcRecord()
        self._last_word = None

    @property
    def last_word(self) -> int | None:
        """The DTC word the statuses were last updated from (None: none since a clear,
        a new operation cycle, or while the DTC setting is off)."""
        return self._last_word if self.setting_enabled else None

    def update(self, word: int, env: Mapping[str, float]) -> None:
        """One ECU cycle's test results: bit set in ``word`` → failed, clear → passed.

        Parameters
        ----------
        word : int
            The ECU's DTC word this cycle.
        env : mapping
            The environment for a snapshot (names of the table's snapshot fields;
            a missing one is recorded as NaN).
        """
        if not self.setting_enabled or word == self._last_word:
            return  # the same results again change nothing (each transition is taken once)
        self._last_word = word
        cth = self.table.confirmation_threshold
        for number, mask, warning in self._rows:
            r = self.records[number]
            s = r.status
            if word & mask:
                if not s & _TF:
                    r.occurrences += 1
                    snap = {f.name: float(env.get(f.name, math.nan)) for f in self.table.snapshot}
                    r.last_snapshot = snap
                    if r.first_snapshot is None:
                        r.first_snapshot = dict(snap)
                if not s & _TFTOC:
                    r.failed_cycles += 1
                s = (s | _FAIL_SET) & ~_NOT_COMPLETED
                if r.failed_cycles >= cth:
                    s |= _CDTC | (_WIR if warning else 0)
                r.aging = 0
                r.healing = 0
            else:
                s = s & ~(_TF | _NOT_COMPLETED)
            r.status = s

    def new_operation_cycle(self) -> None:
        """End the operation cycle and start the next (the ECU's power-up, a reset)."""
        ath, hth = self.table.aging_threshold, self.table.healing_threshold
        for r in self.records.values():
            s = r.status
            passed_cycle = not s & (_TFTOC | _TNCTOC)  # tested, never failed
            if passed_cycle:
                if s & _PDTC:
                    s &= ~_PDTC
                    r.failed_cycles = 0
                if s & _CDTC:
                    r.aging += 1
                    if r.aging >= ath:
                        s &= ~_CDTC
                        r.aged += 1
                        r.aging = 0
                if s & _WIR:
                    r.healing += 1
                    if r.healing >= hth:
                        s &= ~_WIR
                        r.healing = 0
            r.status = (s & ~_TFTOC) | _TNCTOC
        self._last_word = None

    def matching(self, mask: int) -> list[tuple[int, int]]:
        """(DTC, status) of every DTC whose status has a bit of ``mask``, in table order."""
        m = mask & STATUS_AVAILABILITY_MASK
        return [(n, self.records[n].status) for n, _, _ in self._rows
                if self.records[n].status & m]

    def all_statuses(self) -> list[tuple[int, int]]:
        """(DTC, status) of every supported DTC, in table order (UDS 0x19 0x0A)."""
        return [(n, self.records[n].status) for n, _, _ in self._rows]

    def numbers(self) -> Sequence[int]:
        """The supported DTCs, in table order."""
        return [n for n, _, _ in self._rows]

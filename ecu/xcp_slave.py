"""The protocol layer of an XCP slave (ASAM MCD-1 XCP 1.x): command bytes in, packet bytes out.

:class:`XcpSlave` is the ECU's XCP driver without a transport: the CAN binding
(:mod:`steer_sil.harness.xcp.can`) hands it each command transfer object (CTO)
the master sent, with the ECU time, and sends back what :meth:`XcpSlave.command`
returns; the ECU software calls :meth:`XcpSlave.event` at each of its event
channels (e.g. the end of a control cycle) and sends the data transfer objects
(DTOs) it returns. Nothing here reads a clock: the time stamps of the DAQ lists
and of ``GET_DAQ_CLOCK`` are the ECU times passed in, so a run in lockstep gives
the same packets every time.

What the slave serves
---------------------
* Standard commands: ``CONNECT``, ``DISCONNECT``, ``GET_STATUS``, ``SYNCH``,
  ``GET_COMM_MODE_INFO``, ``GET_ID`` (the text is read by ``UPLOAD`` from the
  address ``GET_ID`` leaves in the MTA), ``SET_MTA``, ``UPLOAD``,
  ``SHORT_UPLOAD``, ``DOWNLOAD``; no resource is protected (no seed and key), no
  block mode, Intel byte order, byte address granularity, ``MAX_CTO`` =
  ``MAX_DTO`` = 8 (classic CAN).
* Calibration pages: ``SET_CAL_PAGE``, ``GET_CAL_PAGE``,
  ``GET_PAG_PROCESSOR_INFO`` on the memory's segments (a working page 0 and a
  write-protected reference page 1, see :mod:`steer_sil.ecu.xcp_memory`).
* Dynamic DAQ: ``FREE_DAQ``, ``ALLOC_DAQ``, ``ALLOC_ODT``, ``ALLOC_ODT_ENTRY``
  (in that order, else ``ERR_SEQUENCE``), ``SET_DAQ_PTR``, ``WRITE_DAQ``,
  ``SET_DAQ_LIST_MODE``, ``GET_DAQ_LIST_MODE``, ``CLEAR_DAQ_LIST``,
  ``START_STOP_DAQ_LIST``, ``START_STOP_SYNCH``, ``GET_DAQ_CLOCK``,
  ``GET_DAQ_PROCESSOR_INFO``, ``GET_DAQ_RESOLUTION_INFO``,
  ``GET_DAQ_EVENT_INFO`` (its name by ``UPLOAD``). Identification field: the
  absolute ODT number (PID); a DAQ list may carry a 4-byte time stamp of the
  ECU time (unit 1 µs) in its first ODT; prescaler supported; no STIM.
* Error packets (``0xFE``, code): :data:`ERR_CMD_UNKNOWN` for a command it
  does not serve, :data:`ERR_CMD_SYNTAX` for a short command,
  :data:`ERR_OUT_OF_RANGE`, :data:`ERR_ACCESS_DENIED`,
  :data:`ERR_WRITE_PROTECTED`, :data:`ERR_PAGE_NOT_VALID`,
  :data:`ERR_SEGMENT_NOT_VALID`, :data:`ERR_MODE_NOT_VALID`,
  :data:`ERR_SEQUENCE`, :data:`ERR_DAQ_ACTIVE`, :data:`ERR_DAQ_CONFIG`,
  :data:`ERR_MEMORY_OVERFLOW`; ``SYNCH`` answers :data:`ERR_CMD_SYNCH` as the
  standard says.

While not connected the slave ignores every command but ``CONNECT`` (no
answer), as the standard says.

Pure: no I/O, no clock, standard library only.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

__all__ = [
    "ERR_ACCESS_DENIED",
    "ERR_CMD_SYNCH",
    "ERR_CMD_SYNTAX",
    "ERR_CMD_UNKNOWN",
    "ERR_DAQ_ACTIVE",
    "ERR_DAQ_CONFIG",
    "ERR_MEMORY_OVERFLOW",
    "ERR_MODE_NOT_VALID",
    "ERR_OUT_OF_RANGE",
    "ERR_PAGE_NOT_VALID",
    "ERR_SEGMENT_NOT_VALID",
    "ERR_SEQUENCE",
    "ERR_WRITE_PROTECTED",
    "MAX_CTO",
    "MAX_DTO",
    "EventChannel",
    "SlaveMemory",
    "XcpError",
    "XcpSlave",
]

MAX_CTO = 8
"""Largest command/response packet, bytes (classic CAN)."""
MAX_DTO = 8
"""Largest data transfer object, bytes (classic CAN)."""
MAX_ODT_ENTRY_SIZE = MAX_DTO - 1
"""Largest ODT entry, bytes (a DTO less its PID)."""
MAX_DAQ_LISTS = 16
"""Dynamic DAQ lists the slave can hold."""
MAX_ODTS = 0xFC
"""ODTs over all DAQ lists (the PIDs 0x00..0xFB)."""
MAX_ODT_ENTRIES = 1024
"""ODT entries over all ODTs."""
TIMESTAMP_SIZE = 4
"""Bytes of a DAQ time stamp."""
TIMESTAMP_UNIT_US = 1
"""One time-stamp tick, µs."""
DRIVER_VERSION = 0x10
"""``XCP_DRIVER_VERSION_NUMBER`` of ``GET_COMM_MODE_INFO`` (1.0)."""
ID_ADDRESS = 0xFF00_0000
"""Where ``GET_ID`` leaves the MTA: the identification text, read by ``UPLOAD``."""
EVENT_NAME_ADDRESS = 0xFF10_0000
"""Where ``GET_DAQ_EVENT_INFO`` of channel ``n`` leaves the MTA: + 0x100·n."""

# packet identifiers
_RES = 0xFF
_ERR = 0xFE

# error codes (XCP 1.x, part 2, "error codes")
ERR_CMD_SYNCH = 0x00
ERR_CMD_BUSY = 0x10
ERR_DAQ_ACTIVE = 0x11
ERR_CMD_UNKNOWN = 0x20
ERR_CMD_SYNTAX = 0x21
ERR_OUT_OF_RANGE = 0x22
ERR_WRITE_PROTECTED = 0x23
ERR_ACCESS_DENIED = 0x24
ERR_PAGE_NOT_VALID = 0x26
ERR_MODE_NOT_VALID = 0x27
ERR_SEGMENT_NOT_VALID = 0x28
ERR_SEQUENCE = 0x29
ERR_DAQ_CONFIG = 0x2A
ERR_MEMORY_OVERFLOW = 0x30

# command codes
CONNECT = 0xFF
DISCONNECT = 0xFE
GET_STATUS = 0xFD
SYNCH = 0xFC
GET_COMM_MODE_INFO = 0xFB
GET_ID = 0xFA
SET_MTA = 0xF6
UPLOAD = 0xF5
SHORT_UPLOAD = 0xF4
DOWNLOAD = 0xF0
SET_CAL_PAGE = 0xEB
GET_CAL_PAGE = 0xEA
GET_PAG_PROCESSOR_INFO = 0xE9
CLEAR_DAQ_LIST = 0xE3
SET_DAQ_PTR = 0xE2
WRITE_DAQ = 0xE1
SET_DAQ_LIST_MODE = 0xE0
GET_DAQ_LIST_MODE = 0xDF
START_STOP_DAQ_LIST = 0xDE
START_STOP_SYNCH = 0xDD
GET_DAQ_CLOCK = 0xDC
GET_DAQ_PROCESSOR_INFO = 0xDA
GET_DAQ_RESOLUTION_INFO = 0xD9
GET_DAQ_EVENT_INFO = 0xD7
FREE_DAQ = 0xD6
ALLOC_DAQ = 0xD5
ALLOC_ODT = 0xD4
ALLOC_ODT_ENTRY = 0xD3

# DAQ list mode bits (SET_DAQ_LIST_MODE, GET_DAQ_LIST_MODE)
_MODE_ALTERNATING = 0x01
_MODE_DIRECTION_STIM = 0x02
_MODE_DTO_CTR = 0x08
_MODE_TIMESTAMP = 0x10
_MODE_PID_OFF = 0x20
_MODE_SELECTED = 0x01  # in GET_DAQ_LIST_MODE's answer
_MODE_RUNNING = 0x40  # in GET_DAQ_LIST_MODE's answer

# allocation phases of the dynamic DAQ configuration
_FREED, _DAQ_ALLOCATED, _ODT_ALLOCATED, _ENTRIES_ALLOCATED = range(4)


class XcpError(Exception):
    """A command the slave refuses: its error code goes back in an error packet.

    Parameters
    ----------
    code : int
        The XCP error code (e.g. :data:`ERR_ACCESS_DENIED`).
    message : str
        What was wrong (for logs and tests; not sent).
    """

    def __init__(self, code: int, message: str) -> None:
        super().__init__(f"XCP error 0x{code:02X}: {message}")
        self.code = code


class SlaveMemory(Protocol):
    """The ECU memory the slave serves (see :class:`steer_sil.ecu.xcp_memory.MemoryImage`).

    ``read`` and ``write`` raise :class:`XcpError` with the code the master gets
    (:data:`ERR_ACCESS_DENIED` for memory that is not there or not writable,
    :data:`ERR_WRITE_PROTECTED` for the reference page, ...).
    """

    segments: int
    """Calibration segments (numbered from 0)."""

    def read(self, address: int, ext: int, n: int) -> bytes:
        """``n`` bytes from ``address`` (address extension ``ext``)."""
        ...

    def write(self, address: int, ext: int, data: bytes) -> None:
        """Write ``data`` at ``address`` (into the page the master accesses)."""
        ...

    def set_cal_page(self, ecu: bool, xcp: bool, segment: int, page: int) -> None:
        """Select ``page`` of ``segment`` for the ECU's and/or the master's access."""
        ...

    def get_cal_page(self, ecu: bool, segment: int) -> int:
        """The page of ``segment`` the ECU (``ecu``) or the master uses."""
        ...


@dataclass(frozen=True, slots=True)
class EventChannel:
    """A DAQ event channel of the ECU.

    Parameters
    ----------
    name : str
        Its name (ASCII, at most 255 characters), e.g. ``"cycle_1ms"``.
    cycle_ms : int
        Its cycle, ms (1..255; 0: sporadic).
    priority : int
        0 (lowest) .. 255.
    """

    name: str
    cycle_ms: int
    priority: int = 0

    def __post_init__(self) -> None:
        if not (self.name and self.name.isascii() and len(self.name) <= 255):
            raise ValueError(f"EventChannel.name must be 1..255 ASCII characters, got "
                             f"{self.name!r}")
        if not 0 <= self.cycle_ms <= 255:
            raise ValueError(f"EventChannel.cycle_ms must be within [0, 255] ms, got "
                             f"{self.cycle_ms}")
        if not 0 <= self.priority <= 255:
            raise ValueError(f"EventChannel.priority must be within [0, 255], got "
                             f"{self.priority}")


@dataclass(slots=True)
class _Odt:
    entries: list[tuple[int, int, int]]
    """(address, extension, size in bytes; 0: not written yet) per entry."""

    def size(self) -> int:
        return sum(e[2] for e in self.entries)


@dataclass(slots=True)
class _DaqList:
    odts: list[_Odt] = field(default_factory=list)
    mode: int = 0
    event: int = 0
    prescaler: int = 1
    priority: int = 0
    selected: bool = False
    running: bool = False
    counter: int = 0
    first_pid: int = 0


def _u16(b: bytes, i: int) -> int:
    return int(b[i]) | int(b[i + 1]) << 8


def _u32(b: bytes, i: int) -> int:
    value: int = struct.unpack_from("<I", b, i)[0]
    return value


class XcpSlave:
    """The XCP protocol layer of one ECU (see the module docstring).

    Parameters
    ----------
    memory : SlaveMemory
        What ``UPLOAD``, ``DOWNLOAD``, ``WRITE_DAQ`` and the calibration pages act on.
    events : sequence of EventChannel
        The ECU's DAQ event channels, numbered from 0 in this order.
    identification : dict of int to str, optional
        ``GET_ID`` texts by identification type (0: ASCII text, 1: the ASAM MC2 file
        name without path and extension, ...); a type not in it has length 0.

    Examples
    --------
    >>> class Ram:
    ...     segments = 0
    ...     def read(self, address, ext, n): return bytes(range(n))
    ...     def write(self, address, ext, data): pass
    ...     def set_cal_page(self, ecu, xcp, segment, page): pass
    ...     def get_cal_page(self, ecu, segment): return 0
    >>> s = XcpSlave(Ram(), [EventChannel("cycle_10ms", 10)], {1: "demo"})
    >>> s.command(bytes([0xFA, 1]), 0.0)  # not connected: ignored
    []
    >>> s.command(bytes([0xFF, 0]), 0.0)[0].hex(" ")
    'ff 05 80 08 08 00 01 01'
    >>> s.command(bytes([0xAA]), 0.0)[0].hex(" ")  # unknown command
    'fe 20'
    """

    def __init__(
        self,
        memory: SlaveMemory,
        events: Sequence[EventChannel],
        identification: dict[int, str] | None = None,
    ) -> None:
        if len(events) > 0xFFFF:
            raise ValueError(f"XcpSlave: at most 65535 event channels, got {len(events)}")
        self.memory = memory
        self.events = tuple(events)
        self.identification = {k: v.encode("ascii") for k, v in (identification or {}).items()}
        self.connected = False
        self.mta = (0, 0)
        """Memory transfer address: (address, extension)."""
        self._lists: list[_DaqList] = []
        self._phase = _FREED
        self._ptr: tuple[int, int, int] | None = None
        self._t = 0.0
        self.commands = 0
        """Commands answered (positively or with an error packet)."""
        self.errors = 0
        """Error packets sent (``SYNCH``'s included)."""
        self.dtos = 0
        """DTOs produced by :meth:`event`."""

    # -- time -----------------------------------------------------------------
    @staticmethod
    def timestamp(t: float) -> int:
        """The DAQ time stamp of ECU time ``t`` (s): µs, modulo 2**32.

        >>> XcpSlave.timestamp(1.5), XcpSlave.timestamp(4294.967296)
        (1500000, 0)
        """
        return round(t * 1e6 / TIMESTAMP_UNIT_US) & 0xFFFF_FFFF

    # -- packets ----------------------------------------------------------------
    def command(self, cto: bytes, t: float) -> list[bytes]:
        """Serve one command packet received at ECU time ``t`` (s).

        Parameters
        ----------
        cto : bytes
            The command packet (its first byte the command code); trailing
            padding bytes are allowed.
        t : float
            ECU time, s (``GET_DAQ_CLOCK``).

        Returns
        -------
        list of bytes
            The packets to send back: one response or error packet; none for a
            command while not connected, or an empty ``cto``.
        """
        self._t = t
        if not cto:
            return []
        code = cto[0]
        if not self.connected and code != CONNECT:
            return []
        self.commands += 1
        try:
            if code == SYNCH:
                raise XcpError(ERR_CMD_SYNCH, "SYNCH")
            handler = _HANDLERS.get(code)
            if handler is None:
                raise XcpError(ERR_CMD_UNKNOWN, f"command 0x{code:02X} is not served")
            need = _LENGTHS.get(code, 1)
            if len(cto) < need:
                raise XcpError(ERR_CMD_SYNTAX, f"command 0x{code:02X} needs {need} bytes, "
                                               f"got {len(cto)}")
            return [handler(self, cto)]
        except XcpError as e:
            self.errors += 1
            return [bytes([_ERR, e.code])]

    def event(self, channel: int, t: float) -> list[bytes]:
        """The DTOs of the running DAQ lists of event ``channel`` at ECU time ``t`` (s).

        Each list's ODTs are sampled now (from :attr:`memory`), in PID order; the
        first ODT of a list with time stamps carries :meth:`timestamp` of ``t``.
        A list with prescaler ``p`` is sampled at every ``p``-th event.
        """
        if not self.connected:
            return []
        out: list[bytes] = []
        ts: bytes | None = None
        for d in sorted((d for d in self._lists if d.running and d.event == channel),
                        key=lambda d: -d.priority):
            d.counter += 1
            if d.counter < d.prescaler:
                continue
            d.counter = 0
            for k, odt in enumerate(d.odts):
                pkt = bytearray([d.first_pid + k])
                if k == 0 and d.mode & _MODE_TIMESTAMP:
                    if ts is None:
                        ts = struct.pack("<I", self.timestamp(t))
                    pkt += ts
                for addr, ext, size in odt.entries:
                    if size:
                        pkt += self.memory.read(addr, ext, size)
                out.append(bytes(pkt))
        self.dtos += len(out)
        return out

    @property
    def daq_running(self) -> bool:
        """Whether any DAQ list is running."""
        return any(d.running for d in self._lists)

    # -- memory with the slave's own texts ------------------------------------------
    def _read(self, address: int, ext: int, n: int) -> bytes:
        for base, text in self._texts():
            if base <= address < base + 0x100 and ext == 0:
                off = address - base
                if off + n > len(text):
                    raise XcpError(ERR_ACCESS_DENIED, f"read beyond the text at 0x{base:08X}")
                return text[off:off + n]
        return self.memory.read(address, ext, n)

    def _texts(self) -> list[tuple[int, bytes]]:
        out = [(ID_ADDRESS + 0x100 * k, v) for k, v in self.identification.items()]
        out += [(EVENT_NAME_ADDRESS + 0x100 * i, e.name.encode("ascii"))
                for i, e in enumerate(self.events)]
        return out

    # -- standard commands ---------------------------------------------------------
    def _connect(self, cto: bytes) -> bytes:
        if len(cto) >= 2 and cto[1] not in (0, 1):
            raise XcpError(ERR_OUT_OF_RANGE, f"CONNECT mode {cto[1]}")
        self.connected = True
        resource = 0x01 | 0x04  # CAL/PAG, DAQ
        comm_mode_basic = 0x80  # Intel, byte granularity, no slave block mode, optional info
        return bytes([_RES, resource, comm_mode_basic, MAX_CTO, MAX_DTO & 0xFF, MAX_DTO >> 8,
                      0x01, 0x01])

    def _disconnect(self, cto: bytes) -> bytes:
        for d in self._lists:
            d.running = d.selected = False
        self.connected = False
        return bytes([_RES])

    def _get_status(self, cto: bytes) -> bytes:
        session = 0x40 if self.daq_running else 0x00
        return bytes([_RES, session, 0x00, 0x00, 0x00, 0x00])

    def _get_comm_mode_info(self, cto: bytes) -> bytes:
        return bytes([_RES, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, DRIVER_VERSION])

    def _get_id(self, cto: bytes) -> bytes:
        kind = cto[1]
        text = self.identification.get(kind, b"")
        self.mta = (ID_ADDRESS + 0x100 * kind, 0) if text else self.mta
        return bytes([_RES, 0x00, 0x00, 0x00]) + struct.pack("<I", len(text))

    def _set_mta(self, cto: bytes) -> bytes:
        self.mta = (_u32(cto, 4), cto[3])
        return bytes([_RES])

    def _upload(self, cto: bytes) -> bytes:
        n = cto[1]
        if not 1 <= n <= MAX_CTO - 1:
            raise XcpError(ERR_OUT_OF_RANGE, f"UPLOAD of {n} bytes (1..{MAX_CTO - 1}; no "
                                             "block mode)")
        addr, ext = self.mta
        data = self._read(addr, ext, n)
        self.mta = (addr + n, ext)
        return bytes([_RES]) + data

    def _short_upload(self, cto: bytes) -> bytes:
        n = cto[1]
        if not 1 <= n <= MAX_CTO - 1:
            raise XcpError(ERR_OUT_OF_RANGE, f"SHORT_UPLOAD of {n} bytes (1..{MAX_CTO - 1})")
        addr, ext = _u32(cto, 4), cto[3]
        data = self._read(addr, ext, n)
        self.mta = (addr + n, ext)
        return bytes([_RES]) + data

    def _download(self, cto: bytes) -> bytes:
        n = cto[1]
        if not 1 <= n <= MAX_CTO - 2:
            raise XcpError(ERR_OUT_OF_RANGE, f"DOWNLOAD of {n} bytes (1..{MAX_CTO - 2}; no "
                                             "block mode)")
        if len(cto) < 2 + n:
            raise XcpError(ERR_CMD_SYNTAX, f"DOWNLOAD of {n} bytes carries {len(cto) - 2}")
        addr, ext = self.mta
        self.memory.write(addr, ext, bytes(cto[2:2 + n]))
        self.mta = (addr + n, ext)
        return bytes([_RES])

    # -- calibration pages -------------------------------------------------------------
    def _segment(self, s: int) -> int:
        if not 0 <= s < self.memory.segments:
            raise XcpError(ERR_SEGMENT_NOT_VALID, f"segment {s} (the ECU has "
                                                  f"{self.memory.segments})")
        return s

    def _set_cal_page(self, cto: bytes) -> bytes:
        mode, segment, page = cto[1], cto[2], cto[3]
        ecu, xcp, every = bool(mode & 0x01), bool(mode & 0x02), bool(mode & 0x80)
        if not (ecu or xcp) or mode & 0x7C:
            raise XcpError(ERR_MODE_NOT_VALID, f"SET_CAL_PAGE mode 0x{mode:02X}")
        segments = range(self.memory.segments) if every else [self._segment(segment)]
        for s in segments:
            self.memory.set_cal_page(ecu, xcp, s, page)
        return bytes([_RES])

    def _get_cal_page(self, cto: bytes) -> bytes:
        mode, segment = cto[1], cto[2]
        if mode not in (0x01, 0x02):
            raise XcpError(ERR_MODE_NOT_VALID, f"GET_CAL_PAGE mode 0x{mode:02X} (1: ECU, "
                                               "2: XCP)")
        page = self.memory.get_cal_page(mode == 0x01, self._segment(segment))
        return bytes([_RES, 0x00, 0x00, page])

    def _get_pag_processor_info(self, cto: bytes) -> bytes:
        return bytes([_RES, self.memory.segments, 0x00])

    # -- DAQ ----------------------------------------------------------------------
    def _list(self, number: int) -> _DaqList:
        if not 0 <= number < len(self._lists):
            raise XcpError(ERR_OUT_OF_RANGE, f"DAQ list {number} (allocated: "
                                             f"{len(self._lists)})")
        return self._lists[number]

    def _free_daq(self, cto: bytes) -> bytes:
        self._lists = []
        self._phase = _FREED
        self._ptr = None
        return bytes([_RES])

    def _alloc_daq(self, cto: bytes) -> bytes:
        n = _u16(cto, 2)
        if self._phase != _FREED or self._lists:
            raise XcpError(ERR_SEQUENCE, "ALLOC_DAQ must follow FREE_DAQ")
        if n > MAX_DAQ_LISTS:
            raise XcpError(ERR_MEMORY_OVERFLOW, f"{n} DAQ lists (at most {MAX_DAQ_LISTS})")
        self._lists = [_DaqList() for _ in range(n)]
        self._phase = _DAQ_ALLOCATED
        return bytes([_RES])

    def _alloc_odt(self, cto: bytes) -> bytes:
        if self._phase not in (_DAQ_ALLOCATED, _ODT_ALLOCATED):
            raise XcpError(ERR_SEQUENCE, "ALLOC_ODT must follow ALLOC_DAQ or ALLOC_ODT")
        d = self._list(_u16(cto, 2))
        n = cto[4]
        if sum(len(x.odts) for x in self._lists) + n > MAX_ODTS:
            raise XcpError(ERR_MEMORY_OVERFLOW, f"more than {MAX_ODTS} ODTs")
        d.odts += [_Odt([]) for _ in range(n)]
        self._phase = _ODT_ALLOCATED
        self._number_pids()
        return bytes([_RES])

    def _alloc_odt_entry(self, cto: bytes) -> bytes:
        if self._phase not in (_ODT_ALLOCATED, _ENTRIES_ALLOCATED):
            raise XcpError(ERR_SEQUENCE, "ALLOC_ODT_ENTRY must follow ALLOC_ODT or "
                                         "ALLOC_ODT_ENTRY")
        d = self._list(_u16(cto, 2))
        k, n = cto[4], cto[5]
        if not 0 <= k < len(d.odts):
            raise XcpError(ERR_OUT_OF_RANGE, f"ODT {k} (the list has {len(d.odts)})")
        total = sum(len(o.entries) for x in self._lists for o in x.odts)
        if total + n > MAX_ODT_ENTRIES:
            raise XcpError(ERR_MEMORY_OVERFLOW, f"more than {MAX_ODT_ENTRIES} ODT entries")
        d.odts[k].entries += [(0, 0, 0)] * n
        self._phase = _ENTRIES_ALLOCATED
        return bytes([_RES])

    def _number_pids(self) -> None:
        pid = 0
        for d in self._lists:
            d.first_pid = pid
            pid += len(d.odts)

    def _set_daq_ptr(self, cto: bytes) -> bytes:
        number, k, e = _u16(cto, 2), cto[4], cto[5]
        d = self._list(number)
        if d.running:
            raise XcpError(ERR_DAQ_ACTIVE, f"DAQ list {number} is running")
        if not 0 <= k < len(d.odts) or not 0 <= e < len(d.odts[k].entries):
            raise XcpError(ERR_OUT_OF_RANGE, f"ODT {k} entry {e} of DAQ list {number}")
        self._ptr = (number, k, e)
        return bytes([_RES])

    def _write_daq(self, cto: bytes) -> bytes:
        if self._ptr is None:
            raise XcpError(ERR_SEQUENCE, "WRITE_DAQ without SET_DAQ_PTR")
        bit, size, ext, addr = cto[1], cto[2], cto[3], _u32(cto, 4)
        number, k, e = self._ptr
        odt = self._lists[number].odts[k]
        if e >= len(odt.entries):
            raise XcpError(ERR_OUT_OF_RANGE, f"ODT {k} of DAQ list {number} has "
                                             f"{len(odt.entries)} entries")
        if bit != 0xFF:
            raise XcpError(ERR_OUT_OF_RANGE, "bit-wise ODT entries are not served")
        if not 1 <= size <= MAX_ODT_ENTRY_SIZE:
            raise XcpError(ERR_OUT_OF_RANGE, f"ODT entry of {size} bytes "
                                             f"(1..{MAX_ODT_ENTRY_SIZE})")
        self.memory.read(addr, ext, size)  # the memory must be there
        old = odt.entries[e]
        if odt.size() - old[2] + size > MAX_DTO - 1:
            raise XcpError(ERR_DAQ_CONFIG, f"ODT {k} of DAQ list {number} would hold more "
                                           f"than {MAX_DTO - 1} bytes")
        odt.entries[e] = (addr, ext, size)
        self._ptr = (number, k, e + 1)
        return bytes([_RES])

    def _set_daq_list_mode(self, cto: bytes) -> bytes:
        mode, number, event, prescaler, priority = (cto[1], _u16(cto, 2), _u16(cto, 4),
                                                    cto[6], cto[7])
        d = self._list(number)
        if d.running:
            raise XcpError(ERR_DAQ_ACTIVE, f"DAQ list {number} is running")
        if mode & (_MODE_DIRECTION_STIM | _MODE_PID_OFF | _MODE_ALTERNATING | _MODE_DTO_CTR):
            raise XcpError(ERR_MODE_NOT_VALID, f"DAQ list mode 0x{mode:02X} (only the "
                                               "time stamp bit 0x10 is served)")
        if not 0 <= event < len(self.events):
            raise XcpError(ERR_OUT_OF_RANGE, f"event channel {event} (the ECU has "
                                             f"{len(self.events)})")
        if prescaler < 1:
            raise XcpError(ERR_OUT_OF_RANGE, "prescaler 0")
        d.mode, d.event, d.prescaler, d.priority = mode, event, prescaler, priority
        return bytes([_RES])

    def _get_daq_list_mode(self, cto: bytes) -> bytes:
        d = self._list(_u16(cto, 2))
        mode = (d.mode & _MODE_TIMESTAMP) | (_MODE_SELECTED if d.selected else 0) | (
            _MODE_RUNNING if d.running else 0)
        return bytes([_RES, mode, 0, 0, d.event & 0xFF, d.event >> 8, d.prescaler, d.priority])

    def _clear_daq_list(self, cto: bytes) -> bytes:
        d = self._list(_u16(cto, 2))
        d.running = d.selected = False
        for odt in d.odts:
            odt.entries = [(0, 0, 0)] * len(odt.entries)
        return bytes([_RES])

    def _check_list(self, number: int, d: _DaqList) -> None:
        if not d.odts:
            raise XcpError(ERR_DAQ_CONFIG, f"DAQ list {number} has no ODT")
        if d.mode & _MODE_TIMESTAMP and d.odts[0].size() + TIMESTAMP_SIZE > MAX_DTO - 1:
            raise XcpError(ERR_DAQ_CONFIG, f"the first ODT of DAQ list {number} leaves no "
                                           f"room for the {TIMESTAMP_SIZE}-byte time stamp")

    def _start_stop_daq_list(self, cto: bytes) -> bytes:
        mode, number = cto[1], _u16(cto, 2)
        d = self._list(number)
        if mode == 0:
            d.running = False
        elif mode in (1, 2):
            self._check_list(number, d)
            if mode == 1:
                d.running, d.counter = True, d.prescaler - 1
            else:
                d.selected = True
        else:
            raise XcpError(ERR_MODE_NOT_VALID, f"START_STOP_DAQ_LIST mode {mode}")
        return bytes([_RES, d.first_pid])

    def _start_stop_synch(self, cto: bytes) -> bytes:
        mode = cto[1]
        if mode == 0:
            for d in self._lists:
                d.running = d.selected = False
        elif mode in (1, 2):
            for d in self._lists:
                if d.selected:
                    d.running, d.selected = mode == 1, False
                    d.counter = d.prescaler - 1
        else:
            raise XcpError(ERR_MODE_NOT_VALID, f"START_STOP_SYNCH mode {mode}")
        return bytes([_RES])

    def _get_daq_clock(self, cto: bytes) -> bytes:
        return bytes([_RES, 0, 0, 0]) + struct.pack("<I", self.timestamp(self._t))

    def _get_daq_processor_info(self, cto: bytes) -> bytes:
        properties = 0x01 | 0x02 | 0x10  # dynamic, prescaler, time stamps
        key = 0x00  # OM_DEFAULT, AE_SAME_FOR_ALL, IDF_ABS_ODT_NUMBER
        return (bytes([_RES, properties]) + struct.pack("<HH", MAX_DAQ_LISTS, len(self.events))
                + bytes([0x00, key]))

    def _get_daq_resolution_info(self, cto: bytes) -> bytes:
        unit_1us = 3
        ts_mode = TIMESTAMP_SIZE | (unit_1us << 4)  # not fixed: per DAQ list
        return bytes([_RES, 1, MAX_ODT_ENTRY_SIZE, 1, 0, ts_mode]) + struct.pack(
            "<H", TIMESTAMP_UNIT_US)

    def _get_daq_event_info(self, cto: bytes) -> bytes:
        n = _u16(cto, 2)
        if not 0 <= n < len(self.events):
            raise XcpError(ERR_OUT_OF_RANGE, f"event channel {n} (the ECU has "
                                             f"{len(self.events)})")
        e = self.events[n]
        self.mta = (EVENT_NAME_ADDRESS + 0x100 * n, 0)
        unit_1ms = 6
        return bytes([_RES, 0x04, 0xFF, len(e.name), e.cycle_ms, unit_1ms, e.priority])


_HANDLERS = {
    CONNECT: XcpSlave._connect,
    DISCONNECT: XcpSlave._disconnect,
    GET_STATUS: XcpSlave._get_status,
    GET_COMM_MODE_INFO: XcpSlave._get_comm_mode_info,
    GET_ID: XcpSlave._get_id,
    SET_MTA: XcpSlave._set_mta,
    UPLOAD: XcpSlave._upload,
    SHORT_UPLOAD: XcpSlave._short_upload,
    DOWNLOAD: XcpSlave._download,
    SET_CAL_PAGE: XcpSlave._set_cal_page,
    GET_CAL_PAGE: XcpSlave._get_cal_page,
    GET_PAG_PROCESSOR_INFO: XcpSlave._get_pag_processor_info,
    CLEAR_DAQ_LIST: XcpSlave._clear_daq_list,
    SET_DAQ_PTR: XcpSlave._set_daq_ptr,
    WRITE_DAQ: XcpSlave._write_daq,
    SET_DAQ_LIST_MODE: XcpSlave._set_daq_list_mode,
    GET_DAQ_LIST_MODE: XcpSlave._get_daq_list_mode,
    START_STOP_DAQ_LIST: XcpSlave._start_stop_daq_list,
    START_STOP_SYNCH: XcpSlave._start_stop_synch,
    GET_DAQ_CLOCK: XcpSlave._get_daq_clock,
    GET_DAQ_PROCESSOR_INFO: XcpSlave._get_daq_processor_info,
    GET_DAQ_RESOLUTION_INFO: XcpSlave._get_daq_resolution_info,
    GET_DAQ_EVENT_INFO: XcpSlave._get_daq_event_info,
    FREE_DAQ: XcpSlave._free_daq,
    ALLOC_DAQ: XcpSlave._alloc_daq,
    ALLOC_ODT: XcpSlave._alloc_odt,
    ALLOC_ODT_ENTRY: XcpSlave._alloc_odt_entry,
}
"""Command code → handler (a command packet → its positive response)."""

_LENGTHS = {
    GET_ID: 2, SET_MTA: 8, UPLOAD: 2, SHORT_UPLOAD: 8, DOWNLOAD: 2, SET_CAL_PAGE: 4,
    GET_CAL_PAGE: 3, CLEAR_DAQ_LIST: 4, SET_DAQ_PTR: 6, WRITE_DAQ: 8, SET_DAQ_LIST_MODE: 8,
    GET_DAQ_LIST_MODE: 4, START_STOP_DAQ_LIST: 4, START_STOP_SYNCH: 2, GET_DAQ_EVENT_INFO: 4,
    ALLOC_DAQ: 4, ALLOC_ODT: 5, ALLOC_ODT_ENTRY: 6,
}  # fmt: skip
"""Shortest packet of each command with parameters, bytes."""

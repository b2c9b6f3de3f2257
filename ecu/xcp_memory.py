"""The ECU memory an XCP master sees: variables at fixed addresses, two calibration pages.

A :class:`MemoryImage` is built from one table of :class:`Variable` rows: the
calibration variables (``VALUE``, ``AXIS_PTS``, ``CURVE``, ``MAP``) lie in one
calibration segment (segment 0) from :data:`CAL_BASE`, the measurement variables
(``MEASUREMENT``) in a read-only area from :data:`MEAS_BASE`, each at the next
address aligned to its element size. The same table generates the A2L file
(:mod:`steer_sil.harness.xcp.a2l`), so the addresses the A2L names are the
addresses the slave serves.

The calibration segment has two pages, as in an ECU with calibration RAM:

* page 0, the **working page** (RAM): the master may write it (``DOWNLOAD``);
* page 1, the **reference page** (flash): the calibration the ECU was started
  with; writing it is refused with ``ERR_WRITE_PROTECTED``.

Which page the ECU software runs on and which the master reads and writes are
chosen apart (``SET_CAL_PAGE``); both start on the working page, which starts as
a copy of the reference page. A write only changes bytes: the ECU software takes
its page's values at its next cycle boundary (:attr:`MemoryImage.ecu_dirty` says
that it should; the system's image, e.g. :class:`steer_sil.ecu.xcp_eps.EpsXcpImage`,
does it).

The measurement area holds the values the ECU software last published
(:meth:`MemoryImage.publish`); reads between variables return zero bytes; reads
outside both areas, and writes to the measurement area, are refused with
``ERR_ACCESS_DENIED``. Byte order: Intel (little endian). Pure: no I/O.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from steer_sil.ecu.xcp_slave import (
    ERR_ACCESS_DENIED,
    ERR_MODE_NOT_VALID,
    ERR_OUT_OF_RANGE,
    ERR_PAGE_NOT_VALID,
    ERR_SEGMENT_NOT_VALID,
    ERR_WRITE_PROTECTED,
    EventChannel,
    XcpError,
    XcpSlave,
)

__all__ = [
    "CAL_BASE",
    "DATATYPES",
    "KINDS",
    "MEAS_BASE",
    "REFERENCE_PAGE",
    "WORKING_PAGE",
    "ControllerImage",
    "MemoryImage",
    "Recalibratable",
    "Variable",
]

CAL_BASE = 0x0001_0000
"""First address of the calibration segment (segment 0)."""
MEAS_BASE = 0x0002_0000
"""First address of the measurement area."""
WORKING_PAGE = 0
"""The calibration page the master may write."""
REFERENCE_PAGE = 1
"""The write-protected calibration page (the calibration the ECU started with)."""

DATATYPES: dict[str, tuple[str, int]] = {
    "UBYTE": ("B", 1),
    "UWORD": ("H", 2),
    "ULONG": ("I", 4),
    "SLONG": ("i", 4),
    "FLOAT32_IEEE": ("f", 4),
    "FLOAT64_IEEE": ("d", 8),
}
"""A2L data type → (``struct`` code, size in bytes)."""

KINDS = ("MEASUREMENT", "VALUE", "AXIS_PTS", "CURVE", "MAP")
"""The kinds of :class:`Variable`: a measurement, or a calibration object of the A2L."""


@dataclass(frozen=True, slots=True)
class Variable:
    """One row of an ECU's memory table.

    Parameters
    ----------
    name : str
        A2L identifier (letters, digits, ``_`` and ``.``), unique in the table.
    kind : str
        One of :data:`KINDS`.
    datatype : str
        A key of :data:`DATATYPES`.
    unit : str
        Physical unit (``""`` for none), e.g. ``"Nm"``.
    description : str
        A2L long identifier, one line.
    lower, upper : float
        The A2L limits, physical units; a write outside them is stored but the
        ECU software does not take it (its calibration check decides).
    shape : tuple of int
        ``()`` for a scalar, ``(n,)`` for an axis or a curve, ``(ny, nx)`` for a map
        (rows of ``nx`` values, ``x`` fastest in memory: the A2L's ``ROW_DIR``).
    axes : tuple of str
        For ``CURVE`` and ``MAP``: the ``AXIS_PTS`` names of ``x`` (and ``y``).
    address : int
        Given by :class:`MemoryImage` (0 in a table row before).
    """

    name: str
    kind: str
    datatype: str
    unit: str
    description: str
    lower: float
    upper: float
    shape: tuple[int, ...] = ()
    axes: tuple[str, ...] = ()
    address: int = 0

    def __post_init__(self) -> None:
        if not self.name or not all(c.isalnum() or c in "_." for c in self.name):
            raise ValueError(f"Variable.name must be an A2L identifier, got {self.name!r}")
        if self.kind not in KINDS:
            raise ValueError(f"Variable {self.name}: kind must be one of {KINDS}, got "
                             f"{self.kind!r}")
        if self.datatype not in DATATYPES:
            raise ValueError(f"Variable {self.name}: datatype must be one of "
                             f"{sorted(DATATYPES)}, got {self.datatype!r}")
        dims = {"MEASUREMENT": 0, "VALUE": 0, "AXIS_PTS": 1, "CURVE": 1, "MAP": 2}[self.kind]
        if len(self.shape) != dims or any(n < 1 for n in self.shape):
            raise ValueError(f"Variable {self.name}: a {self.kind} has {dims} dimension(s) "
                             f"of at least 1, got shape {self.shape}")
        if len(self.axes) != (dims if self.kind in ("CURVE", "MAP") else 0):
            raise ValueError(f"Variable {self.name}: a {self.kind} names {dims} axis/axes, "
                             f"got {self.axes}")
        if not (math.isfinite(self.lower) and math.isfinite(self.upper)
                and self.lower <= self.upper):
            raise ValueError(f"Variable {self.name}: limits must be finite with lower <= "
                             f"upper, got [{self.lower:g}, {self.upper:g}]")

    @property
    def count(self) -> int:
        """Number of elements."""
        return math.prod(self.shape)

    @property
    def element_size(self) -> int:
        """Bytes of one element."""
        return DATATYPES[self.datatype][1]

    @property
    def size(self) -> int:
        """Bytes of the whole variable."""
        return self.count * self.element_size

    @property
    def calibration(self) -> bool:
        """Whether it lies in the calibration segment (not a measurement)."""
        return self.kind != "MEASUREMENT"

    def pack(self, values: float | Sequence[float] | Sequence[Sequence[float]]) -> bytes:
        """The memory bytes of ``values`` (a scalar, a sequence, or rows of a map).

        >>> v = Variable("k", "VALUE", "FLOAT64_IEEE", "", "gain", 0.0, 1.0)
        >>> v.pack(0.5).hex()
        '000000000000e03f'
        """
        flat = list(_flatten(values))
        if len(flat) != self.count:
            raise ValueError(f"Variable {self.name}: {self.count} values expected, got "
                             f"{len(flat)}")
        code = DATATYPES[self.datatype][0]
        if code in "fd":
            return struct.pack(f"<{self.count}{code}", *flat)
        return struct.pack(f"<{self.count}{code}", *(int(x) for x in flat))

    def unpack(self, data: bytes) -> tuple[float, ...]:
        """The elements of its memory bytes, flat (``x`` fastest)."""
        code = DATATYPES[self.datatype][0]
        return tuple(float(x) for x in struct.unpack(f"<{self.count}{code}", data))


def _flatten(values: float | Sequence[float] | Sequence[Sequence[float]]) -> Iterable[float]:
    if isinstance(values, (int, float)):
        yield float(values)
        return
    for v in values:
        if isinstance(v, (int, float)):
            yield float(v)
        else:
            yield from (float(x) for x in v)


def _place(rows: Iterable[Variable], base: int) -> tuple[list[Variable], int]:
    out, addr = [], base
    for v in rows:
        align = v.element_size
        addr = (addr + align - 1) // align * align
        out.append(Variable(v.name, v.kind, v.datatype, v.unit, v.description, v.lower,
                            v.upper, v.shape, v.axes, addr))
        addr += v.size
    return out, addr - base


class MemoryImage:
    """Variables at fixed addresses, a calibration segment with two pages, live values.

    Parameters
    ----------
    table : iterable of Variable
        The ECU's memory table (addresses are assigned here, in table order).
    values : mapping of str to value
        The initial (reference) value of every calibration variable.

    Raises
    ------
    ValueError
        A duplicate name, an axis name that is no ``AXIS_PTS``, a calibration value
        missing or of the wrong size.

    Examples
    --------
    >>> img = MemoryImage([Variable("k", "VALUE", "FLOAT64_IEEE", "", "gain", 0, 9),
    ...                    Variable("x", "MEASUREMENT", "FLOAT32_IEEE", "", "x", -9, 9)],
    ...                   {"k": 2.0})
    >>> hex(img["k"].address), hex(img["x"].address)
    ('0x10000', '0x20000')
    >>> img.write(img["k"].address, 0, img["k"].pack(3.0))
    >>> img.value("k"), img.ecu_dirty
    (3.0, True)
    >>> img.set_cal_page(False, True, 0, 1)
    >>> img.value("k", img.xcp_page)  # the reference page
    2.0
    """

    segments = 1
    """Calibration segments (one)."""

    def __init__(self, table: Iterable[Variable], values: Mapping[str, object]) -> None:
        rows = list(table)
        names = [v.name for v in rows]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"memory table: duplicate names {sorted(dup)}")
        cal, self.cal_size = _place((v for v in rows if v.calibration), CAL_BASE)
        meas, self.meas_size = _place((v for v in rows if not v.calibration), MEAS_BASE)
        self.variables: tuple[Variable, ...] = (*cal, *meas)
        self._by_name = {v.name: v for v in self.variables}
        for v in cal:
            for a in v.axes:
                if a not in self._by_name or self._by_name[a].kind != "AXIS_PTS":
                    raise ValueError(f"memory table: {v.name} names axis {a!r}, which is no "
                                     "AXIS_PTS of the table")
        ref = bytearray(self.cal_size)
        for v in cal:
            if v.name not in values:
                raise ValueError(f"memory table: no value for calibration variable {v.name}")
            off = v.address - CAL_BASE
            ref[off:off + v.size] = v.pack(values[v.name])  # type: ignore[arg-type]
        self._pages = (bytearray(ref), bytes(ref))
        self.ecu_page = WORKING_PAGE
        """The page the ECU software runs on."""
        self.xcp_page = WORKING_PAGE
        """The page the master reads and writes."""
        self.ecu_dirty = False
        """The ECU's page changed since :meth:`taken` (a write, or a page switch)."""
        self.writes = 0
        """Writes to the working page."""
        self._meas = bytearray(self.meas_size)
        self._meas_rows = tuple(meas)

    def __getitem__(self, name: str) -> Variable:
        """The placed variable ``name`` (KeyError names the known ones)."""
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"no variable {name!r} in the memory table; known: "
                           f"{', '.join(self._by_name)}") from None

    # -- the ECU side -------------------------------------------------------------
    def page_bytes(self, page: int) -> bytes:
        """The whole calibration segment of ``page``."""
        return bytes(self._pages[page])

    def value(self, name: str, page: int | None = None) -> float | tuple[float, ...]:
        """A calibration variable's value on ``page`` (default: the ECU's page).

        A scalar for a ``VALUE``, else its elements flat (``x`` fastest).
        """
        v = self[name]
        if not v.calibration:
            raise ValueError(f"{name} is a measurement; read it with measurement()")
        p = self._pages[self.ecu_page if page is None else page]
        off = v.address - CAL_BASE
        vals = v.unpack(bytes(p[off:off + v.size]))
        return vals[0] if v.kind == "VALUE" else vals

    def taken(self) -> None:
        """The ECU software has taken its page's values (clears :attr:`ecu_dirty`)."""
        self.ecu_dirty = False

    def publish(self, values: Mapping[str, float]) -> None:
        """Store the live values of measurement variables (ECU software, each cycle)."""
        meas = self._meas
        for name, x in values.items():
            v = self._by_name[name]
            off = v.address - MEAS_BASE
            meas[off:off + v.size] = v.pack(x)

    def measurement(self, name: str) -> float:
        """The last published value of measurement ``name``, as stored (rounded to its type)."""
        v = self[name]
        off = v.address - MEAS_BASE
        return v.unpack(bytes(self._meas[off:off + v.size]))[0]

    # -- the master side (XcpSlave's SlaveMemory) -----------------------------------
    def read(self, address: int, ext: int, n: int) -> bytes:
        """``n`` bytes at ``address``: the master's calibration page, or the live values."""
        if ext != 0:
            raise XcpError(ERR_OUT_OF_RANGE, f"address extension {ext} (only 0)")
        if CAL_BASE <= address and address + n <= CAL_BASE + self.cal_size:
            off = address - CAL_BASE
            return bytes(self._pages[self.xcp_page][off:off + n])
        if MEAS_BASE <= address and address + n <= MEAS_BASE + self.meas_size:
            off = address - MEAS_BASE
            return bytes(self._meas[off:off + n])
        raise XcpError(ERR_ACCESS_DENIED, f"no memory at 0x{address:08X}..+{n}")

    def write(self, address: int, ext: int, data: bytes) -> None:
        """Write the master's calibration page (the working page only)."""
        if ext != 0:
            raise XcpError(ERR_OUT_OF_RANGE, f"address extension {ext} (only 0)")
        n = len(data)
        if not (CAL_BASE <= address and address + n <= CAL_BASE + self.cal_size):
            raise XcpError(ERR_ACCESS_DENIED, f"0x{address:08X}..+{n} is not calibration "
                                              "memory")
        if self.xcp_page != WORKING_PAGE:
            raise XcpError(ERR_WRITE_PROTECTED, "the reference page is write-protected")
        off = address - CAL_BASE
        page = self._pages[WORKING_PAGE]
        assert isinstance(page, bytearray)
        if page[off:off + n] != data:
            page[off:off + n] = data
            if self.ecu_page == WORKING_PAGE:
                self.ecu_dirty = True
        self.writes += 1

    def set_cal_page(self, ecu: bool, xcp: bool, segment: int, page: int) -> None:
        """Select ``page`` (0 working, 1 reference) for the ECU and/or the master."""
        if segment != 0:
            raise XcpError(ERR_SEGMENT_NOT_VALID, f"segment {segment} (only 0)")
        if page not in (WORKING_PAGE, REFERENCE_PAGE):
            raise XcpError(ERR_PAGE_NOT_VALID, f"page {page} (0 working, 1 reference)")
        if not (ecu or xcp):
            raise XcpError(ERR_MODE_NOT_VALID, "neither the ECU's nor the master's page")
        if ecu and page != self.ecu_page:
            self.ecu_page = page
            self.ecu_dirty = True
        if xcp:
            self.xcp_page = page

    def get_cal_page(self, ecu: bool, segment: int) -> int:
        """The page of ``segment`` the ECU (``ecu``) or the master uses."""
        if segment != 0:
            raise XcpError(ERR_SEGMENT_NOT_VALID, f"segment {segment} (only 0)")
        return self.ecu_page if ecu else self.xcp_page


class Recalibratable(Protocol):
    """A controller an XCP image can drive: its period, its calibration, a new one taken."""

    dt_s: float

    @property
    def cal(self) -> Any:
        """The calibration it runs on."""
        ...

    def recalibrate(self, cal: Any) -> None:
        """Run on ``cal`` from the next cycle on (raises ValueError if it cannot)."""
        ...


class ControllerImage:
    """A controller's XCP memory: what the EPS and the autosteer images share.

    A subclass gives the table (through the constructor), how a page's values make a
    calibration (:meth:`calibration`) and which live values a cycle publishes
    (:meth:`live`).

    Parameters
    ----------
    controller : Recalibratable
        The ECU software; its calibration is the reference page.
    memory : MemoryImage
        The table placed, with the controller's calibration values.
    events : sequence of EventChannel
        The event channels; each cycle must be a multiple of the control period.
    identification : dict of int to str
        ``GET_ID`` texts (:class:`~steer_sil.ecu.xcp_slave.XcpSlave`).

    Attributes
    ----------
    applied, refused : int
        Page changes the controller took / that were no valid calibration.
    last_refusal : str
        Why the last refused page was refused ("" if none).
    """

    def __init__(self, controller: Recalibratable, memory: MemoryImage,
                 events: Sequence[EventChannel], identification: dict[int, str]) -> None:
        self.ctrl = controller
        self.reference = controller.cal
        self.memory = memory
        self.events = tuple(events)
        self.identification = dict(identification)
        every = []
        for e in self.events:
            n = round(e.cycle_ms * 1e-3 / controller.dt_s)
            if n < 1 or not math.isclose(n * controller.dt_s, e.cycle_ms * 1e-3):
                raise ValueError(f"event channel {e.name}: its cycle {e.cycle_ms} ms is no "
                                 f"multiple of the control period {controller.dt_s * 1e3:g} ms")
            every.append(n)
        self._every = every
        self.applied = 0
        self.refused = 0
        self.last_refusal = ""
        self.status = 0
        """0: the ECU runs on its page's values; 1: they were refused (``XcpCalStatus``)."""
        self.cycles = 0
        """Cycles published."""

    def slave(self, identification: dict[int, str] | None = None) -> XcpSlave:
        """A new :class:`XcpSlave` on this memory (default ``GET_ID`` texts: the image's)."""
        ids = self.identification if identification is None else identification
        return XcpSlave(self.memory, self.events, ids)

    def calibration(self, page: int | None = None) -> Any:
        """The calibration a page's values make (default: the ECU's page); ValueError if
        they make none (override)."""
        raise NotImplementedError

    def live(self, y: Any) -> dict[str, float]:
        """The measurement values after a cycle with output ``y`` (override)."""
        raise NotImplementedError

    def values(self, name: str, page: int | None = None) -> tuple[float, ...]:
        """A calibration variable's elements on a page (flat, ``x`` fastest)."""
        x = self.memory.value(name, page)
        return x if isinstance(x, tuple) else (x,)

    def apply(self) -> bool:
        """At a cycle boundary: give the controller its page's values if they changed.

        Returns
        -------
        bool
            Whether the controller took a new calibration now. A page that makes no
            valid calibration is refused (counted, :attr:`last_refusal`,
            ``XcpCalStatus`` 1) and the controller keeps the last valid one.
        """
        mem = self.memory
        if not mem.ecu_dirty:
            return False
        mem.taken()
        try:
            self.ctrl.recalibrate(self.calibration())
        except ValueError as e:
            self.refused += 1
            self.last_refusal = str(e)
            self.status = 1
            return False
        self.applied += 1
        self.status = 0
        return True

    def publish(self, y: Any) -> list[int]:
        """After a control cycle: store its live values; the event channels due now.

        Parameters
        ----------
        y
            The cycle's output.

        Returns
        -------
        list of int
            The event channels whose cycle ends with this control cycle (counted
            from the first cycle, which every channel samples).
        """
        self.memory.publish(self.live(y))
        k = self.cycles
        self.cycles += 1
        return [i for i, n in enumerate(self._every) if k % n == 0]

    def stats(self) -> dict[str, object]:
        """Counts for the ECU's report."""
        return {"applied": self.applied, "refused": self.refused,
                "last_refusal": self.last_refusal, "writes": self.memory.writes,
                "ecu_page": self.memory.ecu_page}

"""The A2L file (ASAM MCD-2 MC, ASAP2 1.7) of an ECU's XCP memory, generated from its table.

:func:`a2l_text` writes, from the same :class:`~steer_sil.ecu.xcp_memory.MemoryImage`
the slave serves (so every address in the file is one the slave serves):

* ``MEASUREMENT`` for each live signal, with its ``ECU_ADDRESS``;
* ``CHARACTERISTIC`` ``VALUE`` for each scalar, ``CURVE``/``MAP`` for each table
  (``COM_AXIS`` on its ``AXIS_PTS``), and the ``AXIS_PTS``;
* a ``COMPU_METHOD`` per unit (identical conversion: the memory holds physical
  values), a ``COMPU_VTAB`` for the ECU state;
* the ``RECORD_LAYOUT`` of each kind and data type (``FNC_VALUES`` in ``ROW_DIR``,
  ``AXIS_PTS_X``);
* ``MOD_PAR`` with the two ``MEMORY_SEGMENT``\\ s (calibration with its two pages,
  measurements) and ``MOD_COMMON`` (Intel byte order, natural alignment);
* the ``IF_DATA XCP``: the protocol layer (``MAX_CTO``/``MAX_DTO``, optional
  commands), the dynamic DAQ with its time stamps and one ``EVENT`` per event
  channel, the calibration pages (``PAG``, ``SEGMENT``/``PAGE``) and
  ``XCP_ON_CAN`` with the CAN ids and the baud rate.

:func:`eps_a2l` is the EPS (and e-bus) ECU's file, :func:`tractor_a2l` the
autosteer ECU's (``steer-sil a2l`` writes them).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path

from steer_sil.ecu.autosteer import AutosteerController, AutosteerState, GuidanceMode
from steer_sil.ecu.autosteer_calibration import AutosteerCalibration
from steer_sil.ecu.calibration import EpsCalibration
from steer_sil.ecu.controller import EcuState, EpsController
from steer_sil.ecu.xcp_eps import EpsXcpImage
from steer_sil.ecu.xcp_memory import CAL_BASE, MEAS_BASE, MemoryImage, Variable
from steer_sil.ecu.xcp_slave import (
    MAX_CTO,
    MAX_DAQ_LISTS,
    MAX_DTO,
    MAX_ODT_ENTRY_SIZE,
    TIMESTAMP_UNIT_US,
    EventChannel,
)
from steer_sil.ecu.xcp_tractor import TractorXcpImage
from steer_sil.harness.logs.strict_json import atomic_output
from steer_sil.harness.xcp.can import XcpCanSettings

__all__ = ["a2l_text", "eps_a2l", "tractor_a2l", "write_a2l"]

_OPTIONAL_CMDS = (
    "GET_COMM_MODE_INFO", "GET_ID", "SET_MTA", "UPLOAD", "SHORT_UPLOAD", "DOWNLOAD",
    "SET_CAL_PAGE", "GET_CAL_PAGE", "GET_PAG_PROCESSOR_INFO", "CLEAR_DAQ_LIST",
    "SET_DAQ_PTR", "WRITE_DAQ", "SET_DAQ_LIST_MODE", "GET_DAQ_LIST_MODE",
    "START_STOP_DAQ_LIST", "START_STOP_SYNCH", "GET_DAQ_CLOCK", "GET_DAQ_PROCESSOR_INFO",
    "GET_DAQ_RESOLUTION_INFO", "GET_DAQ_EVENT_INFO", "FREE_DAQ", "ALLOC_DAQ", "ALLOC_ODT",
    "ALLOC_ODT_ENTRY",
)  # fmt: skip
"""The optional commands the slave serves (besides CONNECT, DISCONNECT, GET_STATUS, SYNCH)."""

_STATES = tuple(s.name for s in EcuState)
"""``EcuState`` values 0..5 (steer_sil.ecu.controller.EcuState)."""
_AS_STATES = tuple(s.name for s in AutosteerState)
"""``AsState`` values 0..4 (steer_sil.ecu.autosteer.AutosteerState)."""
_MODES = tuple(m.name for m in GuidanceMode)
"""``GuidanceMode`` values (steer_sil.ecu.autosteer.GuidanceMode)."""


def _q(text: str) -> str:
    """An A2L string in double quotes (a quote or backslash inside escaped)."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _num(x: float) -> str:
    return repr(float(x)) if x != int(x) or abs(x) >= 1e15 else str(int(x))


def _cm(unit: str) -> str:
    """The COMPU_METHOD of a unit (``%`` spelt ``pct``, other signs ``_``).

    >>> _cm("km/h"), _cm("%"), _cm("")
    ('CM_km_h', 'CM_pct', 'CM_IDENTICAL')
    """
    if not unit:
        return "CM_IDENTICAL"
    return "CM_" + "".join(c if c.isalnum() else "_" for c in unit.replace("%", "pct"))


def _layout(v: Variable) -> str:
    kind = "AXIS" if v.kind == "AXIS_PTS" else "FNC"
    return f"RL_{kind}_{v.datatype}"


def _can_id(i: int, extended: bool) -> str:
    return f"0x{(i | 0x8000_0000) if extended else i:X}"


def a2l_text(
    memory: MemoryImage,
    events: Sequence[EventChannel],
    settings: XcpCanSettings,
    *,
    project: str,
    module: str,
    description: str,
    version: str,
    enums: dict[str, Sequence[str]] | None = None,
) -> str:
    """The A2L file of ``memory`` served over XCP on CAN with ``settings``.

    Parameters
    ----------
    memory : MemoryImage
        The slave's memory (addresses, types, units, limits, the reference page's
        calibration as the file's contents are not part of an A2L).
    events : sequence of EventChannel
        The slave's event channels, numbered from 0.
    settings : XcpCanSettings
        CAN ids and baud rate.
    project, module : str
        A2L identifiers of the PROJECT and the MODULE.
    description : str
        One line for the PROJECT's long identifier.
    version : str
        The HEADER's VERSION (the software version).
    enums : dict of str to sequence of str, optional
        Measurements whose raw values name states (value i → ``enums[name][i]``).

    Returns
    -------
    str
        The file's text (ASCII, LF line ends).
    """
    enums = enums or {}
    L: list[str] = []
    w = L.append
    w("ASAP2_VERSION 1 71")
    w(f"/begin PROJECT {project} {_q(description)}")
    w(f'  /begin HEADER {_q("generated by steer-sil from the ECU memory table")}')
    w(f"    VERSION {_q(version)}")
    w("  /end HEADER")
    w(f"  /begin MODULE {module} {_q(description)}")
    w(f'    /begin MOD_COMMON {_q("")}')
    w("      BYTE_ORDER MSB_LAST")
    w("      ALIGNMENT_BYTE 1")
    w("      ALIGNMENT_WORD 2")
    w("      ALIGNMENT_LONG 4")
    w("      ALIGNMENT_FLOAT32_IEEE 4")
    w("      ALIGNMENT_FLOAT64_IEEE 8")
    w("    /end MOD_COMMON")
    w(f'    /begin MOD_PAR {_q("")}')
    cal_desc = _q("calibration: working page 0, reference page 1")
    w(f"      /begin MEMORY_SEGMENT Calibration {cal_desc}"
      f" DATA RAM INTERN 0x{CAL_BASE:X} 0x{memory.cal_size:X} -1 -1 -1 -1 -1")
    w("        /begin IF_DATA XCP")
    w("          /begin SEGMENT 0 2 0 0 0")
    w("            /begin PAGE 0 ECU_ACCESS_WITH_XCP_ONLY XCP_READ_ACCESS_WITH_ECU_ONLY"
      " XCP_WRITE_ACCESS_WITH_ECU_ONLY")
    w("            /end PAGE")
    w("            /begin PAGE 1 ECU_ACCESS_WITH_XCP_ONLY XCP_READ_ACCESS_WITH_ECU_ONLY"
      " XCP_WRITE_ACCESS_NOT_ALLOWED")
    w("            /end PAGE")
    w("          /end SEGMENT")
    w("        /end IF_DATA")
    w("      /end MEMORY_SEGMENT")
    w(f'      /begin MEMORY_SEGMENT Measurements {_q("live values (read-only)")}'
      f" VARIABLES RAM INTERN 0x{MEAS_BASE:X} 0x{memory.meas_size:X} -1 -1 -1 -1 -1")
    w("      /end MEMORY_SEGMENT")
    w("    /end MOD_PAR")
    _if_data(w, events, settings)
    units = sorted({v.unit for v in memory.variables} | {""})
    names = [_cm(u) for u in units]
    clash = sorted({n for n in names if names.count(n) > 1})
    if clash:
        raise ValueError(f"A2L: units {[u for u in units if _cm(u) in clash]} give the same "
                         f"COMPU_METHOD name(s) {clash}; rename one")
    for unit in units:
        w(f"    /begin COMPU_METHOD {_cm(unit)} {_q('physical value ' + (unit or '(no unit)'))}"
          f" IDENTICAL {_q('%10.6')} {_q(unit)}")
        w("    /end COMPU_METHOD")
    for name, labels in enums.items():
        w(f"    /begin COMPU_METHOD CM_{name} {_q(name + ' names')} TAB_VERB {_q('%3.0')}"
          f" {_q('')}")
        w(f"      COMPU_TAB_REF VT_{name}")
        w("    /end COMPU_METHOD")
        pairs = " ".join(f"{i} {_q(s)}" for i, s in enumerate(labels))
        w(f"    /begin COMPU_VTAB VT_{name} {_q(name)} TAB_VERB {len(labels)} {pairs}")
        w("    /end COMPU_VTAB")
    layouts = sorted({(_layout(v), v.datatype, v.kind == "AXIS_PTS")
                      for v in memory.variables if v.calibration})
    for lname, dt, is_axis in layouts:
        w(f"    /begin RECORD_LAYOUT {lname}")
        w(f"      AXIS_PTS_X 1 {dt} INDEX_INCR DIRECT" if is_axis
          else f"      FNC_VALUES 1 {dt} ROW_DIR DIRECT")
        w("    /end RECORD_LAYOUT")
    by_name = {v.name: v for v in memory.variables}
    for v in memory.variables:
        if v.kind == "MEASUREMENT":
            cm = f"CM_{v.name}" if v.name in enums else _cm(v.unit)
            w(f"    /begin MEASUREMENT {v.name} {_q(v.description)} {v.datatype} {cm}"
              f" 0 0 {_num(v.lower)} {_num(v.upper)}")
            w(f"      ECU_ADDRESS 0x{v.address:X}")
            if v.unit:
                w(f"      PHYS_UNIT {_q(v.unit)}")
            w("    /end MEASUREMENT")
        elif v.kind == "AXIS_PTS":
            w(f"    /begin AXIS_PTS {v.name} {_q(v.description)} 0x{v.address:X}"
              f" NO_INPUT_QUANTITY {_layout(v)} 0 {_cm(v.unit)} {v.count}"
              f" {_num(v.lower)} {_num(v.upper)}")
            w("    /end AXIS_PTS")
        else:
            w(f"    /begin CHARACTERISTIC {v.name} {_q(v.description)} {v.kind}"
              f" 0x{v.address:X} {_layout(v)} 0 {_cm(v.unit)} {_num(v.lower)} {_num(v.upper)}")
            for axis in v.axes:
                a = by_name[axis]
                w(f"      /begin AXIS_DESCR COM_AXIS NO_INPUT_QUANTITY {_cm(a.unit)} {a.count}"
                  f" {_num(a.lower)} {_num(a.upper)}")
                w(f"        AXIS_PTS_REF {a.name}")
                w("      /end AXIS_DESCR")
            w("    /end CHARACTERISTIC")
    w(f"    /begin GROUP CalibrationObjects {_q('calibration variables')}")
    w("      /begin REF_CHARACTERISTIC")
    w("        " + " ".join(v.name for v in memory.variables if v.calibration))
    w("      /end REF_CHARACTERISTIC")
    w("    /end GROUP")
    w(f"    /begin GROUP LiveSignals {_q('live signals')}")
    w("      /begin REF_MEASUREMENT")
    w("        " + " ".join(v.name for v in memory.variables if not v.calibration))
    w("      /end REF_MEASUREMENT")
    w("    /end GROUP")
    w("  /end MODULE")
    w("/end PROJECT")
    return "\n".join(L) + "\n"


def _if_data(w: Callable[[str], None], events: Sequence[EventChannel],
             s: XcpCanSettings) -> None:
    w("    /begin IF_DATA XCP")
    w("      /begin PROTOCOL_LAYER 0x0100 1000 1000 1000 1000 1000 1000 1000"
      f" {MAX_CTO} {MAX_DTO} BYTE_ORDER_MSB_LAST ADDRESS_GRANULARITY_BYTE")
    for cmd in _OPTIONAL_CMDS:
        w(f"        OPTIONAL_CMD {cmd}")
    w("      /end PROTOCOL_LAYER")
    w(f"      /begin DAQ DYNAMIC {MAX_DAQ_LISTS} {len(events)} 0 OPTIMISATION_TYPE_DEFAULT"
      " ADDRESS_EXTENSION_FREE IDENTIFICATION_FIELD_TYPE_ABSOLUTE"
      f" GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE {MAX_ODT_ENTRY_SIZE} NO_OVERLOAD_INDICATION"
      " PRESCALER_SUPPORTED")
    w(f"        /begin TIMESTAMP_SUPPORTED {TIMESTAMP_UNIT_US} SIZE_DWORD UNIT_1US")
    w("        /end TIMESTAMP_SUPPORTED")
    for i, e in enumerate(events):
        w(f"        /begin EVENT {_q(e.name)} {_q(e.name[:8])} {i} DAQ 0xFF {e.cycle_ms} 6"
          f" {e.priority}")
        w("        /end EVENT")
    w("      /end DAQ")
    w("      /begin PAG 1")
    w("      /end PAG")
    w(f"      /begin XCP_ON_CAN 0x0100 CAN_ID_MASTER {_can_id(s.request_id, s.extended)}"
      f" CAN_ID_SLAVE {_can_id(s.response_id, s.extended)} BAUDRATE {s.bitrate}"
      " SAMPLE_POINT 0x50 SAMPLE_RATE SINGLE BTL_CYCLES 0x10 SJW 0x02 SYNC_EDGE SINGLE"
      + (" MAX_DLC_REQUIRED" if s.pad else ""))
    w("      /end XCP_ON_CAN")
    w("    /end IF_DATA")


def eps_a2l(cal: EpsCalibration, settings: XcpCanSettings | None = None,
            period_s: float = 1e-3) -> str:
    """The A2L file of the EPS (or e-bus) ECU with calibration ``cal``.

    Parameters
    ----------
    cal : EpsCalibration
        Its support map's size sets the axes and the map; its values are the
        reference page (not written into the A2L).
    settings : XcpCanSettings, optional
        CAN ids and baud rate (default: 0x7B0 / 0x7B1, 500 kbit/s).
    period_s : float
        The ECU's control period, s (its first event channel).
    """
    img = EpsXcpImage(EpsController(cal, dt_s=period_s))
    return a2l_text(img.memory, img.events, settings or XcpCanSettings(),
                    project="steer_sil_eps", module="EPS_ECU",
                    description=f"steer-sil EPS ECU, calibration {cal.name}",
                    version=_version(), enums={"EcuState": _STATES})


def tractor_a2l(cal: AutosteerCalibration, settings: XcpCanSettings | None = None,
                period_s: float = 0.01) -> str:
    """The A2L file of the tractor's autosteer ECU with calibration ``cal``.

    Parameters
    ----------
    cal : AutosteerCalibration
    settings : XcpCanSettings, optional
        CAN ids and baud rate (default: 0x7B0 / 0x7B1, 500 kbit/s).
    period_s : float
        The ECU's control period, s (its first event channel).
    """
    img = TractorXcpImage(AutosteerController(cal, dt_s=period_s))
    return a2l_text(img.memory, img.events, settings or XcpCanSettings(),
                    project="steer_sil_tractor", module="AS_ECU",
                    description=f"steer-sil autosteer ECU, calibration {cal.name}",
                    version=_version(),
                    enums={"AsState": _AS_STATES, "GuidanceMode": _MODES})


def _version() -> str:
    try:
        return metadata.version("steer-sil")
    except metadata.PackageNotFoundError:  # a checkout on sys.path, not installed
        return "unknown"


def write_a2l(path: Path, text: str) -> None:
    """Write an A2L file whole or not at all (ASCII)."""
    with atomic_output(path) as tmp:
        Path(tmp).write_text(text, encoding="ascii")

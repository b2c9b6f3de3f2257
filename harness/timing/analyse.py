"""Bus timing analyser: cycle times, jitter, E2E counters, bus load and latency of a CAN log.

Pure: frames in (any iterable of ``can.Message``, e.g. from ``can.LogReader`` of
a candump ``.log``, ``.asc``, ``.blf``, ``.csv`` or ``.trc``), a
:class:`TimingSpec` (built from a DBC and :class:`~steer_sil.harness.timing.limits.TimingLimits`
by :func:`build_spec`), a :class:`TimingResult` out. No plotting, no files, no CLI
(:mod:`steer_sil.harness.timing.report` and ``steer-sil timing`` do that).

Definitions
-----------
Frames are grouped by *frame id* = (arbitration id, extended flag). Only data
frames are timed; error frames and remote frames are counted separately. For an
id with data frames at ``t_0 <= t_1 <= ... <= t_{n-1}`` the *gaps* are
``g_i = t_{i+1} - t_i`` and ``C`` is the expected cycle time (``GenMsgCycleTime``
or the limits' ``cycle_ms``).

period
    mean, min and max of the gaps.
jitter
    ``jitter_std`` = standard deviation of the gaps (population, = std of
    ``g - C``); ``jitter_p99`` = 99th percentile (linear interpolation) of
    ``|g - C|``.
violation
    The relative rule of CANoe's cycle-time check: a gap above the upper limit
    ``U = upper_factor * C`` is *late*, a gap below the lower limit
    ``L = lower_factor * C`` is *early* (defaults 1.5 and 0.5). The limits'
    ``max_gap_ms``/``min_gap_ms`` replace ``U``/``L`` (each on its own, also
    for a message without a cycle time). A gap exactly at a limit is no
    violation; gaps are compared with a tolerance of :data:`TOLERANCE_S`
    (0.5 µs: candump and ASC logs store 1 µs, and float64 epoch stamps of
    ~1.7e9 s resolve 0.24 µs), i.e. late iff ``g > U + tol``, early iff
    ``g < L - tol``. A mid-log timeout is also a late violation whenever
    ``U <= T`` (always with the defaults; a ``max_gap_ms`` above ``T`` breaks that).
burst
    A maximal run of consecutive early gaps; its size is the number of frames
    in it (early gaps + 1). A single frame sent twice in half a cycle is a
    burst of 2; a frame that is late by more than ``(1 - lower_factor) * C`` is
    followed by an early gap and shows as a burst of 2 as well.
timeout
    A silence longer than ``T = timeout_cycles * C`` (default 3) + tol: a gap,
    the time from the log start to the first frame (``leading``) or from the
    last frame to the log end (``trailing``). Each timeout has its start (the
    last frame before the silence, or the log start) and its length. The log
    start and end are the first and last timestamps of the log (any frame,
    including error frames) unless given in the spec. A message that never
    appears is *missing*, not timed out.
alive counter / CRC (E2E, profile 2 style)
    For the ids whose E2E is declared (DBC ``E2EDataID`` with ``E2EProfile``,
    ``E2ECRCSignal``, ``E2ECounterSignal``, or the limits' ``e2e``), each frame
    is checked by one injected callable ``check(data) -> (counter, crc_ok)``
    (:class:`E2ECheck`; built from the compiled
    :class:`~steer_sil.harness.can.message.MessageCodec` of the message: profile P02,
    CRC-8/AUTOSAR over the payload bytes except the CRC byte, then the data id).
    A frame with a bad CRC (or of a length the check cannot read) is a *CRC
    failure* and its counter is not used, as an AUTOSAR receiver discards it.
    For the frames with a good CRC, ``d = (counter - previous good) mod M``
    (``M`` the counter modulus): ``d == 0`` is a *repeat*, ``d > 1`` a *gap*
    that lost ``d - 1`` frames, so the frame after a CRC failure shows a gap
    of one lost frame.
bus load
    Bits of every data and remote frame (classic CAN, worst-case stuffing,
    interframe space included: :func:`steer_sil.harness.can.busload.frame_bits`)
    summed per window ``[origin + k w, origin + (k+1) w)`` of ``w`` = 1 s from
    the log start, divided by ``bitrate * w``; a last partial window is divided
    by its own length and is left out of the maximum unless it is the only one.
    CAN FD frames are counted and left out. The schedule load is
    :func:`steer_sil.harness.can.busload.bus_load` of the DBC's classic messages
    with their expected cycle times (``GenMsgCycleTime``, or the limits'
    ``cycle_ms``); at pace ``R`` the expected load is ``R`` times that.
latency
    For a pair request -> response: each request frame is answered by the
    first response frame after it in the log (log order, so equal timestamps of
    a lockstep log count when the response is logged after the request), if
    that response comes before the next request; the latency is the time
    between them. Requests followed by another request first are
    *unanswered*; a last request without a response before the log end is
    *pending* (not counted as unanswered). p50, p99 (linear interpolation) and
    max of the latencies.
time scale (pace)
    A run at pace ``R`` has wall gaps ``C / R``: every expected period, gap
    limit, jitter and latency limit (given in simulated time) is multiplied by
    ``1/R``; measured values are in log time. The bus of such a run carries its
    bitrate in simulated time, ``R`` times the bits per wall second: the load
    limit (a fraction of the bitrate) is multiplied by ``R``, as the expected
    load is.

All times in a result are seconds of log time; times of events are relative to
the log start (``origin``).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
from array import array
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from steer_sil.harness.can.busload import BAUDRATE_ATTRIBUTE, BusLoadError, bus_load, frame_bits
from steer_sil.harness.can.database import (
    COUNTER_SIGNAL_ATTRIBUTE,
    CRC_SIGNAL_ATTRIBUTE,
    DATA_ID_ATTRIBUTE,
    CodecError,
)
from steer_sil.harness.can.message import MessageCodec
from steer_sil.harness.logs.ids import SelectionError, format_frame_id, parse_frame_id
from steer_sil.harness.timing.limits import (
    DEFAULT_LOAD_MAX,
    E2EOverride,
    MessageLimits,
    TimingLimits,
)

__all__ = [
    "TOLERANCE_S",
    "Burst",
    "BusLoadStats",
    "E2ECheck",
    "E2EStats",
    "FrameSpec",
    "FrameStats",
    "LatencyPair",
    "LatencyStats",
    "LimitCheck",
    "Timeout",
    "TimingConfigError",
    "TimingResult",
    "TimingSpec",
    "analyse",
    "build_spec",
    "parse_frame_key",
]

#: Tolerance of the gap comparisons, s (half the 1 µs resolution of candump/ASC logs).
TOLERANCE_S = 0.5e-6

FrameKey = tuple[int, bool]
FloatArray = NDArray[np.float64]


class TimingConfigError(ValueError):
    """The spec cannot be built: a limit names an unknown message, a bad E2E layout, ..."""


def parse_frame_key(text: str) -> FrameKey | None:
    """An id literal (``0x1A0``, ``416``) as (id, extended), None when ``text`` is no number.

    Ids above 0x7FF are extended.

    >>> parse_frame_key("0x0A0"), parse_frame_key("0x18EBFF00"), parse_frame_key("TAS_Torque")
    ((160, False), (418119424, True), None)
    """
    t = text.strip().lower()
    if not t or not (t[0].isdigit()):
        return None
    try:
        value = parse_frame_id(t)
    except SelectionError as e:
        if t.startswith("0x") or t.isdigit():
            raise TimingConfigError(str(e)) from e
        return None  # a name that starts with a digit
    return value, value > 0x7FF


# ------------------------------------------------------------------------- spec


@dataclass(frozen=True, slots=True)
class E2ECheck:
    """The E2E check of one message: one callable plus the counter modulus.

    Attributes
    ----------
    check : callable
        ``check(data) -> (counter, crc_ok)``; may raise ``ValueError`` for a
        frame it cannot read (counted as a CRC failure).
    counter_modulus : int
        The alive counter counts modulo this (16 for a 4-bit counter).
    data_id : int
    profile : str
    crc_signal, counter_signal : str
    """

    check: Callable[[bytes], tuple[int, bool]]
    counter_modulus: int
    data_id: int
    profile: str = "P02"
    crc_signal: str = "CRC"
    counter_signal: str = "Counter"


@dataclass(frozen=True, slots=True)
class FrameSpec:
    """What is expected of one frame id. Times in *simulated* time, s.

    Attributes
    ----------
    frame_id, extended : int, bool
    name : str or None
        DBC message name; None for an id the DBC does not know.
    dlc : int or None
        DBC length, bytes.
    cycle_s : float or None
        Expected cycle time; None = not cyclic (counted, not timed).
    cycle_source : str
        ``"dbc"``, ``"limits"`` or ``""``.
    min_gap_s, max_gap_s : float or None
        Absolute gap limits (replace ``lower_factor``/``upper_factor`` x cycle).
    e2e : E2ECheck or None
    e2e_note : str or None
        Why a declared E2E protection is not checked.
    max_violations, max_timeouts, max_counter_gaps, max_counter_repeats, \
max_crc_failures : int
    jitter_p99_max_s : float or None
    required : bool
        The id must appear in the log.
    explicit : frozenset of str
        Names of the limits given for this message in the limits (the others
        are defaults; a default limit that cannot be evaluated is "n/a", an
        explicit one fails).
    """

    frame_id: int
    extended: bool
    name: str | None = None
    dlc: int | None = None
    cycle_s: float | None = None
    cycle_source: str = ""
    min_gap_s: float | None = None
    max_gap_s: float | None = None
    e2e: E2ECheck | None = None
    e2e_note: str | None = None
    max_violations: int = 0
    max_timeouts: int = 0
    max_counter_gaps: int = 0
    max_counter_repeats: int = 0
    max_crc_failures: int = 0
    jitter_p99_max_s: float | None = None
    required: bool = False
    explicit: frozenset[str] = frozenset()

    @property
    def key(self) -> FrameKey:
        """(arbitration id, extended flag)."""
        return self.frame_id, self.extended

    @property
    def label(self) -> str:
        """``name (0x0A0)`` or the id alone."""
        ident = format_frame_id(self.frame_id, self.extended)
        return f"{self.name} ({ident})" if self.name else ident


@dataclass(frozen=True, slots=True)
class LatencyPair:
    """A request -> response pair and its limits (simulated time, s)."""

    request: FrameKey
    response: FrameKey
    request_name: str
    response_name: str
    p99_max_s: float | None = None
    max_s: float | None = None
    max_unanswered: int | None = None


@dataclass(frozen=True, slots=True)
class TimingSpec:
    """Everything the analysis needs besides the frames.

    Attributes
    ----------
    frames : tuple of FrameSpec
        The DBC's messages and the ids named in the limits.
    upper_factor, lower_factor, timeout_cycles : float
        The relative rule (see the module docstring).
    time_scale : float
        Pace ``R`` of the run; expected times are multiplied by ``1/R``.
    latency : tuple of LatencyPair
    bitrate : int or None
        bit/s; None = no bus load (reason in ``bus_note``).
    schedule_load : float or None
        Schedule load of the expected cycle times at pace 1, fraction.
    bus_note : str or None
        Why the bitrate or schedule load is missing or partial.
    load_max : float or None
        Limit of the measured load per window; None = not checked.
    load_max_explicit : bool
    window_s : float
        Bus load window, s of log time.
    tolerance_s : float
        Gap comparison tolerance, s.
    start_s, end_s : float or None
        Log start/end timestamps; None = first/last timestamp of the log.
    dbc : str
        Name of the DBC, for the report.
    notes : tuple of str
        Remarks from building the spec (non-strict DBC load, ...).
    """

    frames: tuple[FrameSpec, ...] = ()
    upper_factor: float = 1.5
    lower_factor: float = 0.5
    timeout_cycles: float = 3.0
    time_scale: float = 1.0
    latency: tuple[LatencyPair, ...] = ()
    bitrate: int | None = None
    schedule_load: float | None = None
    bus_note: str | None = None
    load_max: float | None = DEFAULT_LOAD_MAX
    load_max_explicit: bool = False
    window_s: float = 1.0
    tolerance_s: float = TOLERANCE_S
    start_s: float | None = None
    end_s: float | None = None
    dbc: str = ""
    notes: tuple[str, ...] = ()
    _index: dict[FrameKey, FrameSpec] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )

    def __post_init__(self) -> None:
        for name in ("upper_factor", "timeout_cycles"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 1.0):
                raise ValueError(f"{name} must be a number > 1, got {value!r}")
        if not 0.0 <= self.lower_factor < 1.0:
            raise ValueError(f"lower_factor must be in [0, 1), got {self.lower_factor!r}")
        if not (math.isfinite(self.time_scale) and self.time_scale > 0.0):
            raise ValueError(f"time_scale must be a number > 0, got {self.time_scale!r}")
        if not (math.isfinite(self.window_s) and self.window_s > 0.0):
            raise ValueError(f"window_s must be > 0 s, got {self.window_s!r}")
        if not self.tolerance_s >= 0.0:
            raise ValueError(f"tolerance_s must be >= 0 s, got {self.tolerance_s!r}")
        if self.bitrate is not None and self.bitrate <= 0:
            raise ValueError(f"bitrate must be > 0 bit/s, got {self.bitrate!r}")
        index = {f.key: f for f in self.frames}
        if len(index) != len(self.frames):
            raise ValueError("frames must name each frame id once")
        self._index.update(index)

    def frame(self, key: FrameKey) -> FrameSpec | None:
        """The spec of a frame id, None when neither the DBC nor the limits know it."""
        return self._index.get(key)


# ------------------------------------------------------------------------- E2E


class _WithE2E:
    """A cantools message seen with the limits' E2E attributes added to its own.

    :class:`~steer_sil.harness.can.message.MessageCodec` reads the E2E parameters from
    ``message.dbc.attributes[...].value``; this view adds the limits' ``e2e``
    there without changing the loaded database.
    """

    def __init__(self, message: Any, attributes: Mapping[str, Any]) -> None:
        own = dict(message.dbc.attributes) if message.dbc is not None else {}
        own.update({k: types.SimpleNamespace(value=v) for k, v in attributes.items()})
        self._message = message
        self.dbc = types.SimpleNamespace(attributes=own)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._message, name)


def _e2e_for(
    message: Any, override: E2EOverride | None, defaults: Mapping[str, Any], source: str
) -> tuple[E2ECheck | None, str | None]:
    """The E2E check of a DBC message: the compiled :class:`MessageCodec`'s ``check``.

    Declared by the DBC (``E2EDataID``, with ``E2EProfile``/``E2ECRCSignal``/
    ``E2ECounterSignal`` or their DBC-wide defaults) or by the limits' ``e2e``.
    A DBC declaration the codec cannot check (another profile, a CRC that is no
    whole byte, ...) is reported as a note, not an error: the rest of a
    third-party matrix is still timed; a limits declaration that does not fit
    is a :class:`TimingConfigError`.
    """
    declared = message.dbc is not None and DATA_ID_ATTRIBUTE in message.dbc.attributes
    if override is None and not declared:
        return None, None
    target = message
    if override is not None:
        if override.data_id is None and not declared:
            raise TimingConfigError(
                f"limits: message.{message.name}.e2e needs data_id: the DBC has no "
                f"{DATA_ID_ATTRIBUTE} for it"
            )
        extra = {
            key: value
            for key, value in (
                (DATA_ID_ATTRIBUTE, override.data_id),
                (CRC_SIGNAL_ATTRIBUTE, override.crc_signal),
                (COUNTER_SIGNAL_ATTRIBUTE, override.counter_signal),
            )
            if value is not None
        }
        target = _WithE2E(message, extra)
    try:
        codec = MessageCodec(target, source, defaults)
    except CodecError as e:
        if override is None:
            return None, f"E2E not checked: {e}"
        raise TimingConfigError(f"limits: message.{message.name}.e2e: {e}") from e
    e2e = codec.e2e
    if e2e is None:  # pragma: no cover - a DATA_ID_ATTRIBUTE makes the codec protect it
        return None, None

    def check(data: bytes) -> tuple[int, bool]:
        counter, ok = codec.check(data)  # CodecError (a ValueError) for a wrong length
        return int(counter or 0), bool(ok)

    return (
        E2ECheck(
            check=check,
            counter_modulus=e2e.counter_modulus,
            data_id=e2e.data_id,
            profile=e2e.profile,
            crc_signal=e2e.crc_signal,
            counter_signal=e2e.counter_signal,
        ),
        None,
    )


# ------------------------------------------------------------------ spec builder


def _ms(value: float | None) -> float | None:
    return None if value is None else value / 1000.0


def _resolve(db: Any, text: str, by_name: Mapping[str, Any], where: str) -> tuple[FrameKey, str]:
    """A message name or id literal -> (key, display name)."""
    if text in by_name:
        m = by_name[text]
        return (int(m.frame_id), bool(m.is_extended_frame)), str(m.name)
    key = parse_frame_key(text)
    if key is None:
        names = sorted(by_name)
        if len(names) <= 20:
            hint = f"expected one of {', '.join(names) or '(no messages)'} or an id 0x<hex>"
        else:
            close = difflib.get_close_matches(text, names, n=3)
            hint = f"closest {', '.join(close)}" if close else f"{len(names)} messages"
        raise TimingConfigError(
            f"limits: {where} names {text!r}, which is not a message of the DBC nor an id; {hint}"
        )
    return key, format_frame_id(*key)


def build_spec(
    db: Any,
    limits: TimingLimits | None = None,
    *,
    time_scale: float = 1.0,
    dbc_name: str = "",
    start_s: float | None = None,
    end_s: float | None = None,
    notes: Sequence[str] = (),
) -> TimingSpec:
    """The :class:`TimingSpec` of a CAN database and limits.

    Parameters
    ----------
    db : cantools.database.can.Database
        The matrix; cycle times from ``GenMsgCycleTime``, E2E from ``E2EDataID``
        (+ ``E2ECRCSignal``, ``E2ECounterSignal``, ``E2EProfile``), bitrate from
        ``Baudrate``.
    limits : TimingLimits or None
        None = all defaults.
    time_scale : float
        Pace ``R`` of the run (expected times x ``1/R``).
    dbc_name : str
        For the report.
    start_s, end_s : float or None
        Log start/end timestamps (None = first/last frame of the log).
    notes : sequence of str
        Remarks carried into the result.

    Raises
    ------
    TimingConfigError
        A limit names an unknown message, two limits name the same id, or an
        E2E declaration of the limits does not fit the message.
    """
    lim = limits if limits is not None else TimingLimits()
    d = lim.defaults
    by_name = {str(m.name): m for m in db.messages}
    # DBC-wide attribute defaults (BA_DEF_DEF_): the E2E parameters a message does not set
    defaults: dict[str, Any] = {}
    if db.dbc is not None:
        for key, definition in db.dbc.attribute_definitions.items():
            defaults[key] = definition.default_value
    source_name = dbc_name or "the database"
    by_key = {(int(m.frame_id), bool(m.is_extended_frame)): m for m in db.messages}
    per_key: dict[FrameKey, MessageLimits] = {}
    for entry in lim.messages:
        key, _ = _resolve(db, entry.message, by_name, f"message.{entry.message}")
        if key in per_key:
            raise TimingConfigError(
                f"limits: message.{entry.message} and message.{per_key[key].message} name the "
                f"same frame {format_frame_id(*key)}; expected one table per message"
            )
        if entry.e2e is not None and key not in by_key:
            raise TimingConfigError(
                f"limits: message.{entry.message}.e2e needs a DBC message (the signals); "
                f"{format_frame_id(*key)} is not in the DBC"
            )
        per_key[key] = entry

    frames: list[FrameSpec] = []
    for key in list(by_key) + [k for k in per_key if k not in by_key]:
        message = by_key.get(key)
        ml = per_key.get(key)
        explicit = frozenset(
            name
            for name in (
                "max_violations", "max_timeouts", "max_counter_gaps", "max_counter_repeats",
                "max_crc_failures", "jitter_p99_max_ms",
            )
            if ml is not None and getattr(ml, name) is not None
        )
        cycle_s: float | None = None
        source = ""
        if message is not None and message.cycle_time:
            cycle_s, source = float(message.cycle_time) / 1000.0, "dbc"
        if ml is not None and ml.cycle_ms is not None:
            cycle_s, source = (ml.cycle_ms / 1000.0 if ml.cycle_ms > 0 else None), "limits"
        e2e, note = (None, None)
        if message is not None:
            e2e, note = _e2e_for(message, ml.e2e if ml is not None else None, defaults, source_name)

        def pick(name: str, default: int, ml: MessageLimits | None = ml) -> int:
            value = getattr(ml, name) if ml is not None else None
            return int(value) if value is not None else default

        frames.append(
            FrameSpec(
                frame_id=key[0],
                extended=key[1],
                name=str(message.name) if message is not None else None,
                dlc=int(message.length) if message is not None else None,
                cycle_s=cycle_s,
                cycle_source=source,
                min_gap_s=_ms(ml.min_gap_ms) if ml is not None else None,
                max_gap_s=_ms(ml.max_gap_ms) if ml is not None else None,
                e2e=e2e,
                e2e_note=note,
                max_violations=pick("max_violations", d.max_violations_per_id),
                max_timeouts=pick("max_timeouts", d.max_timeouts_per_id),
                max_counter_gaps=pick("max_counter_gaps", d.max_counter_gaps_per_id),
                max_counter_repeats=pick("max_counter_repeats", d.max_counter_repeats_per_id),
                max_crc_failures=pick("max_crc_failures", d.max_crc_failures_per_id),
                jitter_p99_max_s=_ms(ml.jitter_p99_max_ms) if ml is not None else None,
                required=(
                    ml.required if ml is not None and ml.required is not None
                    else d.require_all and cycle_s is not None
                ),
                explicit=explicit,
            )
        )

    pairs: list[LatencyPair] = []
    seen_pairs: set[tuple[FrameKey, FrameKey]] = set()
    for i, ll in enumerate(lim.latency):
        where = f"latency[{i}]"
        rkey, rname = _resolve(db, ll.request, by_name, f"{where}.request")
        skey, sname = _resolve(db, ll.response, by_name, f"{where}.response")
        if rkey == skey:
            raise TimingConfigError(
                f"limits: {where} has the same frame {format_frame_id(*rkey)} as request and "
                f"response; expected two different frames"
            )
        if (rkey, skey) in seen_pairs:
            continue
        seen_pairs.add((rkey, skey))
        pairs.append(
            LatencyPair(
                request=rkey,
                response=skey,
                request_name=rname,
                response_name=sname,
                p99_max_s=_ms(ll.p99_max_ms),
                max_s=_ms(ll.max_ms),
                max_unanswered=ll.max_unanswered,
            )
        )

    bitrate, schedule, bus_note = _bus(db, lim.bus.bitrate, frames)
    return TimingSpec(
        frames=tuple(frames),
        upper_factor=d.upper_factor,
        lower_factor=d.lower_factor,
        timeout_cycles=d.timeout_cycles,
        time_scale=time_scale,
        latency=tuple(pairs),
        bitrate=bitrate,
        schedule_load=schedule,
        bus_note=bus_note,
        load_max=lim.bus.load_max if lim.bus.load_max is not None else DEFAULT_LOAD_MAX,
        load_max_explicit=lim.bus.load_max is not None,
        start_s=start_s,
        end_s=end_s,
        dbc=dbc_name,
        notes=tuple(notes),
    )


def _bus(
    db: Any, bitrate: int | None, frames: Sequence[FrameSpec]
) -> tuple[int | None, float | None, str | None]:
    """Bitrate (override or DBC ``Baudrate``) and the schedule load of the expected cycles.

    The schedule is :func:`~steer_sil.harness.can.busload.bus_load` over the DBC's
    classic messages with an expected cycle time (``GenMsgCycleTime``, or the
    limits' ``cycle_ms`` instead), at pace 1.
    """
    if bitrate is None:
        attrs = db.dbc.attributes if db.dbc is not None else {}
        if BAUDRATE_ATTRIBUTE in attrs:
            bitrate = int(float(attrs[BAUDRATE_ATTRIBUTE].value))
    if bitrate is None or bitrate <= 0:
        return None, None, (
            f"no bitrate: the DBC has no {BAUDRATE_ATTRIBUTE!r} attribute and the limits no "
            f"bus.bitrate"
        )
    expected = {f.key: f.cycle_s for f in frames}
    cyclic = []
    for m in db.messages:
        cycle_s = expected.get((int(m.frame_id), bool(m.is_extended_frame)))
        if cycle_s is not None and not m.is_fd and m.length <= 8:
            # bus_load reads these attributes of a cantools message; a view with the
            # expected cycle time instead of GenMsgCycleTime
            cyclic.append(types.SimpleNamespace(
                name=m.name, frame_id=m.frame_id, is_extended_frame=m.is_extended_frame,
                length=m.length, is_fd=False, cycle_time=cycle_s * 1000.0,
            ))
    if not cyclic:
        return bitrate, None, "no schedule load: no DBC message has a cycle time"
    left_out = len(db.messages) - len(cyclic)
    note = (
        f"schedule load over {len(cyclic)} of {len(db.messages)} messages "
        f"({left_out} without a cycle time or not classic CAN)"
        if left_out
        else None
    )
    try:
        report = bus_load(types.SimpleNamespace(messages=cyclic, dbc=db.dbc), bitrate=bitrate)
    except BusLoadError as e:  # pragma: no cover - the view holds valid frames only
        return bitrate, None, str(e)
    return bitrate, report.total, note


# ------------------------------------------------------------------------ results


@dataclass(frozen=True, slots=True)
class Timeout:
    """A silence longer than the timeout. ``start_s`` relative to the log start."""

    start_s: float
    length_s: float
    kind: str  # "gap", "leading" or "trailing"


@dataclass(frozen=True, slots=True)
class Burst:
    """A maximal run of early gaps: first frame's time (from the log start) and frames."""

    start_s: float
    frames: int


@dataclass(frozen=True, slots=True)
class E2EStats:
    """Alive-counter and CRC findings of one id.

    Attributes
    ----------
    checked : int
        Frames checked.
    crc_failures : int
        Bad CRC or unreadable frame.
    counter_repeats : int
        Same counter as the previous frame with a good CRC.
    counter_gaps : int
        Counter advanced by more than 1.
    lost_frames : int
        Sum over the gaps of (advance - 1).
    crc_failure_times_s, repeat_times_s, gap_times_s : tuple of float
        Times of the events, from the log start.
    """

    data_id: int
    profile: str
    counter_modulus: int
    checked: int = 0
    crc_failures: int = 0
    counter_repeats: int = 0
    counter_gaps: int = 0
    lost_frames: int = 0
    crc_failure_times_s: tuple[float, ...] = ()
    repeat_times_s: tuple[float, ...] = ()
    gap_times_s: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True, eq=False)
class FrameStats:
    """Measured timing of one frame id (log time, s).

    ``None`` means not measurable; ``reasons`` says why, per field name.
    Limits (``cycle_s``, ``lower_s``, ``upper_s``, ``timeout_s``) are the
    spec's, scaled to log time.
    """

    spec: FrameSpec
    count: int
    timestamps: FloatArray = field(repr=False)
    dlc_mismatches: int = 0
    remote_frames: int = 0
    cycle_s: float | None = None
    lower_s: float | None = None
    upper_s: float | None = None
    timeout_s: float | None = None
    mean_s: float | None = None
    min_s: float | None = None
    max_s: float | None = None
    jitter_std_s: float | None = None
    jitter_p99_s: float | None = None
    early: int | None = None
    late: int | None = None
    early_times_s: tuple[float, ...] = ()
    late_times_s: tuple[float, ...] = ()
    bursts: tuple[Burst, ...] = ()
    timeouts: tuple[Timeout, ...] | None = None
    e2e: E2EStats | None = None
    reasons: Mapping[str, str] = field(default_factory=dict)

    @property
    def violations(self) -> int | None:
        """Early + late gaps; None when no gap limit applies."""
        if self.early is None or self.late is None:
            return None
        return self.early + self.late

    @property
    def largest_burst(self) -> int:
        """Frames of the largest burst, 0 without bursts."""
        return max((b.frames for b in self.bursts), default=0)

    @property
    def gaps_s(self) -> FloatArray:
        """The gaps, s."""
        return np.diff(self.timestamps)


@dataclass(frozen=True, slots=True, eq=False)
class LatencyStats:
    """Latency of one request -> response pair (log time, s)."""

    pair: LatencyPair
    requests: int
    latencies_s: FloatArray = field(repr=False)
    unanswered: int = 0
    pending: int = 0
    p50_s: float | None = None
    p99_s: float | None = None
    max_s: float | None = None
    reason: str | None = None

    @property
    def answered(self) -> int:
        """Requests with a response."""
        return int(self.latencies_s.size)


@dataclass(frozen=True, slots=True, eq=False)
class BusLoadStats:
    """Measured bus load per window.

    Attributes
    ----------
    bitrate : int or None
    window_s : float
        Window length, s of log time.
    window_starts_s, window_lengths_s, window_bits, window_loads : arrays
        Per window (from the log start); the last one may be partial.
    full_windows : int
        Windows of the full length.
    max_load, mean_load : float or None
        Maximum over the full windows (the partial one when there is none), and
        total bits over ``bitrate * duration``.
    schedule_load, expected_load : float or None
        DBC schedule load at pace 1 and ``time_scale`` x that.
    fd_frames : int
        CAN FD frames (left out).
    reason : str or None
    """

    bitrate: int | None
    window_s: float
    window_starts_s: FloatArray = field(repr=False)
    window_lengths_s: FloatArray = field(repr=False)
    window_bits: FloatArray = field(repr=False)
    window_loads: FloatArray = field(repr=False)
    full_windows: int = 0
    max_load: float | None = None
    mean_load: float | None = None
    schedule_load: float | None = None
    expected_load: float | None = None
    total_bits: int = 0
    fd_frames: int = 0
    reason: str | None = None


@dataclass(frozen=True, slots=True)
class LimitCheck:
    """One limit: the measured value, the limit and the verdict.

    ``passed`` is None when the quantity cannot be measured and the limit is a
    default ("n/a"); an explicit limit that cannot be measured fails. Times are
    ms of log time, loads fractions.
    """

    subject: str
    quantity: str
    value: float | None
    limit: float
    unit: str
    passed: bool | None
    reason: str | None = None

    @property
    def status(self) -> str:
        """``"pass"``, ``"FAIL"`` or ``"n/a"``."""
        return "n/a" if self.passed is None else ("pass" if self.passed else "FAIL")


@dataclass(frozen=True, slots=True, eq=False)
class TimingResult:
    """Everything measured in one log, and the limit checks.

    Attributes
    ----------
    spec : TimingSpec
    frames : tuple of FrameStats
        Every id seen in the log, known and unknown, sorted by (extended, id).
    missing : tuple of FrameSpec
        DBC messages (and limit-named ids) absent from the log.
    origin : float or None
        Log start timestamp (None: empty log); event times are relative to it.
    end : float or None
    total_frames, data_frames, error_frames, remote_frames, fd_frames : int
    out_of_order : int
        Frames with a timestamp before the previous frame's (sorted for timing).
    bus : BusLoadStats
    latency : tuple of LatencyStats
    checks : tuple of LimitCheck
    """

    spec: TimingSpec
    frames: tuple[FrameStats, ...]
    missing: tuple[FrameSpec, ...]
    origin: float | None
    end: float | None
    total_frames: int
    data_frames: int
    error_frames: int
    remote_frames: int
    fd_frames: int
    out_of_order: int
    bus: BusLoadStats
    latency: tuple[LatencyStats, ...]
    checks: tuple[LimitCheck, ...]

    @property
    def duration_s(self) -> float:
        """Log end - log start, s (0 for an empty log)."""
        return 0.0 if self.origin is None or self.end is None else self.end - self.origin

    @property
    def unknown(self) -> tuple[FrameStats, ...]:
        """Frames of ids the DBC does not know."""
        return tuple(f for f in self.frames if f.spec.name is None)

    @property
    def failed(self) -> tuple[LimitCheck, ...]:
        """The broken limits."""
        return tuple(c for c in self.checks if c.passed is False)

    @property
    def passed(self) -> bool:
        """True when no limit is broken."""
        return not self.failed

    def frame(self, key: FrameKey | str) -> FrameStats | None:
        """The stats of a frame id or DBC name, None when not in the log."""
        for f in self.frames:
            if f.spec.key == key or (isinstance(key, str) and f.spec.name == key):
                return f
        return None


# ------------------------------------------------------------------------- engine


class _Acc:
    """Per-id accumulator while reading the frames."""

    __slots__ = (
        "count", "crc_times", "dlc_mismatches", "e2e_checked", "gap_times", "last_counter",
        "lost", "pos", "remote", "repeat_times", "spec", "t",
    )

    def __init__(self, spec: FrameSpec) -> None:
        self.spec = spec
        self.t = array("d")
        self.pos = array("q")  # index into the bus arrays (log order)
        self.count = 0
        self.remote = 0
        self.dlc_mismatches = 0
        self.e2e_checked = 0
        self.last_counter: int | None = None
        self.lost = 0
        self.crc_times: list[float] = []
        self.repeat_times: list[float] = []
        self.gap_times: list[float] = []

    def e2e(self, e2e: E2ECheck, data: bytes, t: float) -> None:
        self.e2e_checked += 1
        try:
            counter, ok = e2e.check(data)
        except ValueError:
            ok, counter = False, 0
        if not ok:
            self.crc_times.append(t)
            return
        if self.last_counter is not None:
            step = (counter - self.last_counter) % e2e.counter_modulus
            if step == 0:
                self.repeat_times.append(t)
            elif step > 1:
                self.gap_times.append(t)
                self.lost += step - 1
        self.last_counter = counter


def _runs(mask: NDArray[np.bool_]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Starts and lengths of the runs of True in a boolean array."""
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.diff(padded)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return starts, ends - starts


def _pct(values: FloatArray, q: float) -> float:
    return float(np.percentile(values, q))


def analyse(messages: Iterable[can.Message], spec: TimingSpec) -> TimingResult:
    """Analyse the frames of one log against a spec.

    Parameters
    ----------
    messages : iterable of can.Message
        In log order (e.g. ``can.LogReader(path)``); consumed once.
    spec : TimingSpec

    Returns
    -------
    TimingResult
        Statistics per id, E2E findings, bus load, latencies and limit checks.
    """
    accs: dict[FrameKey, _Acc] = {}
    bus_t = array("d")
    bus_bits = array("q")
    total = errors = remotes = fd = out_of_order = 0
    first: float | None = None
    last: float | None = None
    prev: float | None = None
    for msg in messages:
        total += 1
        t = float(msg.timestamp)
        if first is None:
            first = t
        if prev is not None and t < prev:
            out_of_order += 1
        prev = t
        last = t if last is None else max(last, t)
        first = min(first, t)
        if msg.is_error_frame:
            errors += 1
            continue
        key = (int(msg.arbitration_id), bool(msg.is_extended_id))
        acc = accs.get(key)
        if acc is None:
            known = spec.frame(key)
            acc = accs[key] = _Acc(known or FrameSpec(frame_id=key[0], extended=key[1]))
        bus_t.append(t)
        if msg.is_fd:  # no classic frame length: counted, left out of the load
            fd += 1
            bus_bits.append(0)
        else:
            dlc = 0 if msg.is_remote_frame else min(int(msg.dlc), 8)
            bus_bits.append(frame_bits(dlc, extended=key[1]))
        if msg.is_remote_frame:
            remotes += 1
            acc.remote += 1
            continue
        acc.count += 1
        acc.t.append(t)
        acc.pos.append(len(bus_t) - 1)
        s = acc.spec
        if s.dlc is not None and int(msg.dlc) != s.dlc:
            acc.dlc_mismatches += 1
        if s.e2e is not None:
            acc.e2e(s.e2e, bytes(msg.data), t)

    origin = spec.start_s if spec.start_s is not None else first
    end = spec.end_s if spec.end_s is not None else last
    frames = tuple(
        _frame_stats(acc, spec, origin if origin is not None else 0.0, end)
        for key, acc in sorted(accs.items(), key=lambda kv: (kv[0][1], kv[0][0]))
        if acc.count > 0
    )
    seen = {f.spec.key for f in frames}
    missing = tuple(f for f in spec.frames if f.key not in seen)
    times = np.frombuffer(bus_t, dtype=np.float64) if len(bus_t) else np.zeros(0)
    bits = np.frombuffer(bus_bits, dtype=np.int64) if len(bus_bits) else np.zeros(0, np.int64)
    bus = _bus_stats(times, bits, spec, origin, end, fd)
    latency = tuple(_latency(pair, accs, times, spec) for pair in spec.latency)
    data_frames = sum(a.count for a in accs.values())
    result = TimingResult(
        spec=spec,
        frames=frames,
        missing=missing,
        origin=origin,
        end=end,
        total_frames=total,
        data_frames=data_frames,
        error_frames=errors,
        remote_frames=remotes,
        fd_frames=fd,
        out_of_order=out_of_order,
        bus=bus,
        latency=latency,
        checks=(),
    )
    return _with_checks(result)


def _frame_stats(acc: _Acc, spec: TimingSpec, origin: float, end: float | None) -> FrameStats:
    s = acc.spec
    scale = 1.0 / spec.time_scale
    tol = spec.tolerance_s
    t = np.frombuffer(acc.t, dtype=np.float64).copy()
    if np.any(np.diff(t) < 0):
        t = np.sort(t, kind="stable")
    gaps = np.diff(t)
    reasons: dict[str, str] = {}
    cycle = s.cycle_s * scale if s.cycle_s is not None else None
    lower = s.min_gap_s if s.min_gap_s is not None else (
        spec.lower_factor * s.cycle_s if s.cycle_s is not None else None
    )
    upper = s.max_gap_s if s.max_gap_s is not None else (
        spec.upper_factor * s.cycle_s if s.cycle_s is not None else None
    )
    lower = lower * scale if lower is not None else None
    upper = upper * scale if upper is not None else None
    timeout = spec.timeout_cycles * cycle if cycle is not None else None
    no_cycle = (
        "not in the DBC and no cycle_ms in the limits" if s.name is None
        else "no cycle time (GenMsgCycleTime 0 or cycle_ms = 0)"
    )
    mean = mn = mx = std = p99 = None
    if gaps.size:
        mean, mn, mx = float(gaps.mean()), float(gaps.min()), float(gaps.max())
        std = float(gaps.std())
        if cycle is not None:
            p99 = _pct(np.abs(gaps - cycle), 99.0)
        else:
            reasons["jitter_p99"] = no_cycle
    else:
        for name in ("mean", "min", "max", "jitter_std", "jitter_p99"):
            reasons[name] = "fewer than 2 frames"
    early = late = None
    early_times: tuple[float, ...] = ()
    late_times: tuple[float, ...] = ()
    bursts: tuple[Burst, ...] = ()
    if lower is None and upper is None:
        reasons["violations"] = no_cycle
    else:
        late_mask = gaps > upper + tol if upper is not None else np.zeros(gaps.size, bool)
        early_mask = gaps < lower - tol if lower is not None else np.zeros(gaps.size, bool)
        early, late = int(early_mask.sum()), int(late_mask.sum())
        # a gap's time is the time of the frame that ends it
        early_times = tuple(float(x) for x in t[1:][early_mask] - origin)
        late_times = tuple(float(x) for x in t[1:][late_mask] - origin)
        starts, lengths = _runs(early_mask)
        bursts = tuple(
            Burst(start_s=float(t[i] - origin), frames=int(n) + 1)
            for i, n in zip(starts, lengths)
        )
    timeouts: tuple[Timeout, ...] | None = None
    if timeout is None:
        reasons["timeouts"] = no_cycle
    else:
        found: list[Timeout] = []
        if t[0] - origin > timeout + tol:
            found.append(Timeout(0.0, float(t[0] - origin), "leading"))
        for i in np.flatnonzero(gaps > timeout + tol):
            found.append(Timeout(float(t[i] - origin), float(gaps[i]), "gap"))
        if end is not None and end - t[-1] > timeout + tol:
            found.append(Timeout(float(t[-1] - origin), float(end - t[-1]), "trailing"))
        timeouts = tuple(found)
    e2e = None
    if s.e2e is not None:
        rel = [x - origin for x in acc.crc_times], [x - origin for x in acc.repeat_times]
        e2e = E2EStats(
            data_id=s.e2e.data_id,
            profile=s.e2e.profile,
            counter_modulus=s.e2e.counter_modulus,
            checked=acc.e2e_checked,
            crc_failures=len(acc.crc_times),
            counter_repeats=len(acc.repeat_times),
            counter_gaps=len(acc.gap_times),
            lost_frames=acc.lost,
            crc_failure_times_s=tuple(rel[0]),
            repeat_times_s=tuple(rel[1]),
            gap_times_s=tuple(x - origin for x in acc.gap_times),
        )
    elif s.e2e_note:
        reasons["e2e"] = s.e2e_note
    return FrameStats(
        spec=s,
        count=acc.count,
        timestamps=t,
        dlc_mismatches=acc.dlc_mismatches,
        remote_frames=acc.remote,
        cycle_s=cycle,
        lower_s=lower,
        upper_s=upper,
        timeout_s=timeout,
        mean_s=mean,
        min_s=mn,
        max_s=mx,
        jitter_std_s=std,
        jitter_p99_s=p99,
        early=early,
        late=late,
        early_times_s=early_times,
        late_times_s=late_times,
        bursts=bursts,
        timeouts=timeouts,
        e2e=e2e,
        reasons=reasons,
    )


def _bus_stats(
    times: FloatArray,
    bits: NDArray[np.int64],
    spec: TimingSpec,
    origin: float | None,
    end: float | None,
    fd: int,
) -> BusLoadStats:
    w = spec.window_s
    empty = np.zeros(0)
    expected = spec.schedule_load * spec.time_scale if spec.schedule_load is not None else None
    base: dict[str, Any] = {
        "bitrate": spec.bitrate, "window_s": w, "schedule_load": spec.schedule_load,
        "expected_load": expected, "total_bits": int(bits.sum()), "fd_frames": fd,
    }
    if spec.bitrate is None:
        return BusLoadStats(
            window_starts_s=empty, window_lengths_s=empty, window_bits=empty,
            window_loads=empty, reason=spec.bus_note, **base,
        )
    if origin is None or end is None or end <= origin:
        return BusLoadStats(
            window_starts_s=empty, window_lengths_s=empty, window_bits=empty,
            window_loads=empty, reason="the log spans no time", **base,
        )
    duration = end - origin
    full = math.floor(duration / w)
    rest = duration - full * w
    n = full + (1 if rest > 0 else 0)
    lengths = np.full(n, w)
    if rest > 0:
        lengths[-1] = rest
    inside = (times >= origin) & (times <= end)
    k = np.clip(np.floor((times[inside] - origin) / w).astype(np.int64), 0, n - 1)
    per = np.bincount(k, weights=bits[inside].astype(np.float64), minlength=n).astype(
        np.float64
    )
    loads = per / (spec.bitrate * lengths)
    considered = loads[:full] if full else loads
    base["total_bits"] = int(bits[inside].sum())
    return BusLoadStats(
        window_starts_s=np.arange(n, dtype=np.float64) * w,
        window_lengths_s=lengths,
        window_bits=per,
        window_loads=loads,
        full_windows=full,
        max_load=float(considered.max()),
        mean_load=float(bits[inside].sum() / (spec.bitrate * duration)),
        reason=None if full else f"the log is shorter than one {w:g} s window",
        **base,
    )


def _latency(
    pair: LatencyPair, accs: Mapping[FrameKey, _Acc], bus_times: FloatArray, spec: TimingSpec
) -> LatencyStats:
    req, resp = accs.get(pair.request), accs.get(pair.response)
    empty = np.zeros(0)
    if req is None or req.count == 0:
        return LatencyStats(pair, 0, empty, reason="no request frame in the log")
    # order: position in the time-sorted log (stable, so log order for equal stamps)
    order = np.argsort(bus_times, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    r_rank = np.sort(rank[np.frombuffer(req.pos, dtype=np.int64)])
    if resp is None or resp.count == 0:
        s_rank = np.zeros(0, np.int64)
    else:
        s_rank = np.sort(rank[np.frombuffer(resp.pos, dtype=np.int64)])
    t_sorted = bus_times[order]
    # the first response after each request, if any; answered if before the next request
    j = np.searchsorted(s_rank, r_rank, side="right")
    has = j < s_rank.size
    first_resp = s_rank[np.minimum(j, s_rank.size - 1)] if s_rank.size else r_rank
    next_req = np.append(r_rank[1:], np.iinfo(np.int64).max)
    answered = has & (first_resp < next_req)
    pending = 0 if has[-1] else 1  # the last request, no response before the log end
    unanswered = int((~answered).sum()) - pending
    lat = t_sorted[first_resp[answered]] - t_sorted[r_rank[answered]]
    if lat.size == 0:
        return LatencyStats(
            pair, int(r_rank.size), lat, unanswered=unanswered, pending=pending,
            reason="no request was answered",
        )
    return LatencyStats(
        pair,
        requests=int(r_rank.size),
        latencies_s=lat,
        unanswered=unanswered,
        pending=pending,
        p50_s=_pct(lat, 50.0),
        p99_s=_pct(lat, 99.0),
        max_s=float(lat.max()),
    )


# ------------------------------------------------------------------------- checks


def _check_count(
    out: list[LimitCheck], subject: str, quantity: str, value: int | None, limit: int,
    explicit: bool, reason: str | None,
) -> None:
    if value is None:
        verdict = False if explicit else None
        out.append(LimitCheck(subject, quantity, None, float(limit), "", verdict, reason))
    else:
        out.append(LimitCheck(subject, quantity, float(value), float(limit), "", value <= limit))


def _check_ms(
    out: list[LimitCheck], subject: str, quantity: str, value_s: float | None, limit_s: float,
    reason: str | None,
) -> None:
    if value_s is None:
        out.append(LimitCheck(subject, quantity, None, limit_s * 1e3, "ms", False, reason))
    else:
        out.append(
            LimitCheck(subject, quantity, value_s * 1e3, limit_s * 1e3, "ms", value_s <= limit_s)
        )


def _with_checks(result: TimingResult) -> TimingResult:
    spec = result.spec
    scale = 1.0 / spec.time_scale
    out: list[LimitCheck] = []
    for f in spec.frames:
        if f.required and f in result.missing:
            out.append(LimitCheck(f.label, "present", 0.0, 1.0, "frames", False,
                                  "no frame in the log"))
    for fs in result.frames:
        s = fs.spec
        if s.name is None and s.cycle_s is None and s.min_gap_s is None and s.max_gap_s is None:
            continue  # unknown id without limits: listed, not judged
        ex = s.explicit
        if fs.violations is not None or "max_violations" in ex:
            _check_count(out, s.label, "violations", fs.violations, s.max_violations,
                         "max_violations" in ex, fs.reasons.get("violations"))
        if fs.timeouts is not None or "max_timeouts" in ex:
            _check_count(out, s.label, "timeouts",
                         None if fs.timeouts is None else len(fs.timeouts), s.max_timeouts,
                         "max_timeouts" in ex, fs.reasons.get("timeouts"))
        if s.jitter_p99_max_s is not None:
            _check_ms(out, s.label, "jitter_p99", fs.jitter_p99_s, s.jitter_p99_max_s * scale,
                      fs.reasons.get("jitter_p99"))
        e = fs.e2e
        if e is not None:
            for quantity, value, limit, name in (
                ("crc_failures", e.crc_failures, s.max_crc_failures, "max_crc_failures"),
                ("counter_gaps", e.counter_gaps, s.max_counter_gaps, "max_counter_gaps"),
                ("counter_repeats", e.counter_repeats, s.max_counter_repeats,
                 "max_counter_repeats"),
            ):
                _check_count(out, s.label, quantity, value, limit, name in ex, None)
    for ls in result.latency:
        p = ls.pair
        subject = f"latency {p.request_name} -> {p.response_name}"
        if p.p99_max_s is not None:
            _check_ms(out, subject, "p99", ls.p99_s, p.p99_max_s * scale, ls.reason)
        if p.max_s is not None:
            _check_ms(out, subject, "max", ls.max_s, p.max_s * scale, ls.reason)
        if p.max_unanswered is not None:
            _check_count(out, subject, "unanswered", ls.unanswered if ls.requests else None,
                         p.max_unanswered, True, ls.reason)
    if spec.load_max is not None:
        b = result.bus
        load_limit = spec.load_max * spec.time_scale  # the bitrate in simulated time
        if b.max_load is None:
            out.append(LimitCheck("bus", "load_max", None, load_limit, "",
                                  False if spec.load_max_explicit else None, b.reason))
        else:
            out.append(LimitCheck("bus", "load_max", b.max_load, load_limit, "",
                                  b.max_load <= load_limit))
    return dataclasses.replace(result, checks=tuple(out))

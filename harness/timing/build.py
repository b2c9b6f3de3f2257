"""The timing spec of a log: built from the DBC (cycle times, E2E) and the limits."""

from __future__ import annotations

import difflib
import types
from collections.abc import Mapping, Sequence
from typing import Any

from steer_sil.harness.can.busload import BAUDRATE_ATTRIBUTE, BusLoadError, bus_load
from steer_sil.harness.logs.ids import format_frame_id
from steer_sil.harness.timing.limits import (
    DEFAULT_LOAD_MAX,
    MessageLimits,
    TimingLimits,
)
from steer_sil.harness.timing.spec import (
    FrameKey,
    FrameSpec,
    LatencyPair,
    TimingConfigError,
    TimingSpec,
    _e2e_for,
    parse_frame_key,
)

__all__ = ["build_spec"]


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

    bitrate, schedule, bus_note = _bus(db, lim.bus.bitrate, frames, lim.bus.data_bitrate)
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
    db: Any, bitrate: int | None, frames: Sequence[FrameSpec], data_bitrate: int | None = None
) -> tuple[int | None, float | None, str | None]:
    """Bitrate (override or DBC ``Baudrate``) and the schedule load of the expected cycles.

    The schedule is :func:`~steer_sil.harness.can.busload.bus_load` over the DBC's
    messages with an expected cycle time (``GenMsgCycleTime``, or the limits'
    ``cycle_ms`` instead), classic and CAN FD alike (the data bitrate: the limits'
    ``data_bitrate`` or the DBC's ``BaudrateCANFD``), at pace 1.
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
        if cycle_s is not None:
            # bus_load reads these attributes of a cantools message; a view with the
            # expected cycle time instead of GenMsgCycleTime
            cyclic.append(types.SimpleNamespace(
                name=m.name, frame_id=m.frame_id, is_extended_frame=m.is_extended_frame,
                length=m.length, is_fd=m.is_fd, dbc=m.dbc, cycle_time=cycle_s * 1000.0,
            ))
    if not cyclic:
        return bitrate, None, "no schedule load: no DBC message has a cycle time"
    try:
        report = bus_load(types.SimpleNamespace(messages=cyclic, dbc=db.dbc), bitrate=bitrate,
                          data_bitrate=data_bitrate)
    except BusLoadError as e:  # a message longer than 64 bytes, a bad BaudrateCANFD
        return bitrate, None, f"no schedule load: {e}"
    left_out = len(db.messages) - len(cyclic)
    remarks = [
        f"schedule load over {len(cyclic)} of {len(db.messages)} messages "
        f"({left_out} without a cycle time)"
    ] if left_out else []
    remarks += report.notes
    return bitrate, report.total, "; ".join(remarks) or None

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
    CAN FD frames of the log are counted and left out. The schedule load is
    :func:`steer_sil.harness.can.busload.bus_load` of the DBC's messages, classic
    and CAN FD, with their expected cycle times (``GenMsgCycleTime``, or the limits'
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
import math
from array import array
from collections.abc import Iterable, Mapping
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from steer_sil.harness.can.busload import frame_bits
from steer_sil.harness.timing.results import (
    Burst,
    BusLoadStats,
    E2EStats,
    FrameStats,
    LatencyStats,
    LimitCheck,
    Timeout,
    TimingResult,
)
from steer_sil.harness.timing.spec import (
    E2ECheck,
    FloatArray,
    FrameKey,
    FrameSpec,
    LatencyPair,
    TimingSpec,
)

__all__ = ["analyse"]

#: Tolerance of the gap comparisons, s (half the 1 µs resolution of candump/ASC logs).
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

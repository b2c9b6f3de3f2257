"""Replay a CAN log onto a bus with the recorded timing, and measure how well it kept it.

What this adds to ``python -m can.player``
------------------------------------------
python-can's player iterates :class:`can.LogReader` through :class:`can.MessageSync`
(deadline ``t_start + (ts_i - ts_0)``, then ``time.sleep``) and sends every frame to
one bus. steer-sil reads logs the same way (any :func:`can.LogReader` format, through
:func:`~steer_sil.harness.logs.read.read_log`, which also survives malformed lines)
and adds:

* **An absolute schedule with measured lateness.** Frame *i* of pass *p* is due at
  ``t0 + (p·period + ts_i - origin) / rate`` on the monotonic clock, computed, never
  accumulated: a late frame does not delay the next one. The player sleeps until
  ``spin_s`` before each deadline and busy-waits the rest (as
  :class:`~steer_sil.harness.nodes.clock.RealtimeScheduler`), because ``time.sleep`` alone
  wakes up tens to hundreds of µs late; :class:`can.MessageSync` only sleeps and
  cannot be given another clock, so it is not used. The lateness of every sent
  frame (send time minus deadline) is reported as p50/p99/max in µs.
* ``--rate`` (time scale), ``--fast`` (no waits), ``--loop N`` (0 = until
  interrupted), ``--max-gap`` (shorten pauses, as can.player's ``--skip``).
* **Filters**: a time window from the log start, ids to keep or drop, and the DBC
  sender nodes (``--dbc eps --from-node TAS INV VGW`` plays only the plant side of a
  recording against a live ECU).
* **Channel mapping** as can-utils ``canplayer -I`` (written ``RECORDED=TARGET``
  here): frames of a recorded channel go to another bus; unmapped channels go to
  ``--bus`` or, with ``--only-mapped``, are skipped.
* **Skip accounting by kind.** Frames the target bus cannot carry are never sent
  and are counted: ``error`` frames, ``remote`` frames, ``fd`` frames on a classic
  bus, ``invalid`` frames (an 11-bit id above 0x7FF, a DLC or payload that no CAN
  frame has), ``extended`` ids where they are not allowed (``--no-extended``), and
  ``malformed`` log lines. A send that the bus refuses is counted as well.
* **A JSON summary**: counts, lateness, wall time (strict JSON, ``null`` plus a
  reason where a figure does not exist).

Frames keep their id, flags and data; ``is_rx`` and ``channel`` are reset before
sending (the target bus stamps its own).
"""

from __future__ import annotations

import math
import os
import time
from array import array
from collections.abc import Callable, Generator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import can
import numpy as np
import numpy.typing as npt

from steer_sil.harness.logs.read import LogFormatError, ReadStats, read_log, with_progress
from steer_sil.harness.logs.select import FrameSelection
from steer_sil.harness.nodes.clock import SPIN_NORMAL_S

__all__ = [
    "FILTER_KINDS",
    "SKIP_KINDS",
    "ReplayOptions",
    "ReplaySummary",
    "Replayer",
    "unplayable",
]

#: Kinds of frames that are never sent, in the order they are tested.
SKIP_KINDS = ("error", "remote", "fd", "invalid", "extended", "malformed")
#: Reasons a playable frame was left out by the options.
FILTER_KINDS = ("window", "id", "node", "unmapped_channel")

_FD_LENGTHS = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64})


def unplayable(msg: can.Message, *, fd_ok: bool, extended_ok: bool = True) -> str | None:
    """Why a frame cannot be sent to a bus, or ``None`` when it can.

    Parameters
    ----------
    msg
        A frame read from a log.
    fd_ok
        The target bus carries CAN FD frames.
    extended_ok
        29-bit ids are allowed.

    Returns
    -------
    str or None
        The first of ``"error"``, ``"remote"``, ``"fd"``, ``"invalid"``,
        ``"extended"`` that applies.

    Examples
    --------
    >>> unplayable(can.Message(arbitration_id=0x123, is_extended_id=False), fd_ok=False)
    >>> unplayable(can.Message(is_fd=True, data=bytes(12)), fd_ok=False)
    'fd'
    >>> unplayable(can.Message(arbitration_id=0x800, is_extended_id=False), fd_ok=True)
    'invalid'
    """
    if msg.is_error_frame:
        return "error"
    if msg.is_remote_frame:
        return "remote"
    if msg.is_fd and not fd_ok:
        return "fd"
    aid = msg.arbitration_id
    n = len(msg.data) if msg.data is not None else 0
    if msg.is_extended_id:
        if not 0 <= aid <= 0x1FFFFFFF:
            return "invalid"
    elif not 0 <= aid <= 0x7FF:
        return "invalid"
    if msg.is_fd:
        if n not in _FD_LENGTHS:
            return "invalid"
    elif n > 8 or msg.dlc > 15 or (msg.dlc <= 8 and msg.dlc != n) or (msg.dlc > 8 and n != 8):
        return "invalid"
    if msg.is_extended_id and not extended_ok:
        return "extended"
    return None


@dataclass(frozen=True, slots=True)
class ReplayOptions:
    """How to replay a log.

    Parameters
    ----------
    rate
        Time scale (> 0): 2.0 plays twice as fast as recorded.
    fast
        Send back to back, no waiting (no lateness is measured).
    loops
        Passes over the log (>= 1), 0 = until interrupted.
    loop_gap_s
        Log time between the last frame of a pass and the first of the next, s
        (>= 0). ``None``: the mean frame interval of the first pass, so a periodic
        log continues with its own period.
    max_gap_s
        Pauses between played frames longer than this are shortened to it, s (> 0;
        ``None`` keeps them).
    selection
        Time window, id and node filters.
    extended_ok
        Send 29-bit ids (``False``: skipped as ``"extended"``).
    fd
        ``None``: CAN FD frames are sent to buses whose protocol is CAN FD and
        skipped on classic ones; ``False``: always skipped.
    spin_s
        Busy-wait span before each deadline, s (>= 0).

    Raises
    ------
    ValueError
        A value outside its range (the message names the field).
    """

    rate: float = 1.0
    fast: bool = False
    loops: int = 1
    loop_gap_s: float | None = None
    max_gap_s: float | None = None
    selection: FrameSelection = field(default_factory=FrameSelection)
    extended_ok: bool = True
    fd: bool | None = None
    spin_s: float = SPIN_NORMAL_S

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0.0):
            raise ValueError(f"rate must be a finite value > 0, got {self.rate}")
        if self.loops < 0:
            raise ValueError(f"loops must be >= 0 (0 = until interrupted), got {self.loops}")
        if self.loop_gap_s is not None and not (
            math.isfinite(self.loop_gap_s) and self.loop_gap_s >= 0.0
        ):
            raise ValueError(f"loop_gap_s must be a finite value >= 0 s, got {self.loop_gap_s}")
        if self.max_gap_s is not None and not (
            math.isfinite(self.max_gap_s) and self.max_gap_s > 0.0
        ):
            raise ValueError(f"max_gap_s must be a finite value > 0 s, got {self.max_gap_s}")
        if not (math.isfinite(self.spin_s) and self.spin_s >= 0.0):
            raise ValueError(f"spin_s must be a finite value >= 0 s, got {self.spin_s}")


@dataclass
class ReplaySummary:
    """What a replay did (:meth:`Replayer.run`); :meth:`to_dict` is its JSON form."""

    log: str
    buses: dict[str, str]
    options: ReplayOptions
    passes: int = 0
    frames_read: int = 0
    sent: int = 0
    sent_by_bus: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SKIP_KINDS, 0))
    filtered: dict[str, int] = field(default_factory=lambda: dict.fromkeys(FILTER_KINDS, 0))
    send_errors: int = 0
    first_send_error: str | None = None
    first_malformed: str | None = None
    non_monotonic: int = 0
    log_span_s: float | None = None
    schedule_span_s: float | None = None
    wall_s: float = 0.0
    #: Lateness of every sent frame (send time minus deadline), s; empty with ``fast``.
    lateness_s: npt.NDArray[np.float64] = field(
        default_factory=lambda: np.zeros(0, dtype=np.float64)
    )
    end_reason: str = ""
    error: str | None = None

    def lateness(self) -> dict[str, Any]:
        """p50/p99/max lateness in µs, or ``null`` figures with the reason."""
        samples = int(self.lateness_s.size)
        if self.options.fast or samples == 0:
            reason = "--fast: no schedule" if self.options.fast else "no frame was sent"
            return {"p50_us": None, "p99_us": None, "max_us": None, "samples": 0,
                    "reason": reason}
        p50, p99 = np.percentile(self.lateness_s, [50.0, 99.0])
        return {
            "p50_us": round(float(p50) * 1e6, 3),
            "p99_us": round(float(p99) * 1e6, 3),
            "max_us": round(float(np.max(self.lateness_s)) * 1e6, 3),
            "samples": samples,
            "reason": None,
        }

    def to_dict(self) -> dict[str, Any]:
        """Strict-JSON-ready dict (no NaN)."""
        o = self.options
        sel = o.selection
        return {
            "log": self.log,
            "buses": dict(self.buses),
            "options": {
                "rate": o.rate,
                "fast": o.fast,
                "loops": o.loops,
                "loop_gap_s": o.loop_gap_s,
                "max_gap_s": o.max_gap_s,
                "start_s": sel.start_s,
                "end_s": sel.end_s,
                "ids": None if sel.ids is None else sorted(sel.ids),
                "exclude_ids": sorted(sel.exclude_ids),
                "node_filter": sel.sender_keys is not None,
                "extended_ok": o.extended_ok,
                "fd": o.fd,
                "spin_us": o.spin_s * 1e6,
            },
            "passes": self.passes,
            "frames_read": self.frames_read,
            "sent": self.sent,
            "sent_by_bus": dict(self.sent_by_bus),
            "skipped": dict(self.skipped),
            "filtered": dict(self.filtered),
            "send_errors": self.send_errors,
            "first_send_error": self.first_send_error,
            "first_malformed": self.first_malformed,
            "non_monotonic_timestamps": self.non_monotonic,
            "log_span_s": self.log_span_s,
            "schedule_span_s": self.schedule_span_s,
            "wall_s": self.wall_s,
            "lateness": self.lateness(),
            "end_reason": self.end_reason,
            "error": self.error,
        }

    def format(self) -> str:
        """A few lines for stdout."""
        late = self.lateness()
        skipped = ", ".join(f"{k} {v}" for k, v in self.skipped.items() if v) or "none"
        filtered = ", ".join(f"{k} {v}" for k, v in self.filtered.items() if v) or "none"
        mode = "fast" if self.options.fast else f"rate {self.options.rate:g}"
        lines = [
            f"replayed {self.sent} of {self.frames_read} frames of {self.log} in "
            f"{self.passes} pass(es), {self.wall_s:.3f} s wall ({mode}) to "
            + ", ".join(f"{k}={v}" for k, v in self.buses.items()),
            f"skipped: {skipped}; filtered: {filtered}",
        ]
        if late["reason"] is None:
            lines.append(
                f"lateness p50 {late['p50_us']:.1f} us, p99 {late['p99_us']:.1f} us, "
                f"max {late['max_us']:.1f} us over {late['samples']} frames"
            )
        else:
            lines.append(f"lateness: n/a ({late['reason']})")
        if self.send_errors:
            lines.append(f"send errors: {self.send_errors} (first: {self.first_send_error})")
        if self.first_malformed:
            lines.append(f"malformed lines: {self.skipped['malformed']} "
                         f"(first: {self.first_malformed})")
        lines.append(f"end: {self.end_reason}")
        return "\n".join(lines)


def _fd_capable(bus: can.BusABC) -> bool:
    return bus.protocol in (can.CanProtocol.CAN_FD, can.CanProtocol.CAN_FD_NON_ISO)


class Replayer:
    """Play a log onto one or more buses on an absolute schedule.

    Parameters
    ----------
    log
        Any log python-can reads.
    bus
        Bus for frames of channels without a route; ``None``: those frames are
        skipped (``filtered["unmapped_channel"]``).
    routes
        Recorded channel (as ``str(msg.channel)``: ``"vcan0"`` in candump logs,
        python-can's 0-based ``"0"`` for ASC/BLF channel 1) to bus.
    options
        Rate, loops, filters, ...
    names
        Display name of a bus in the summary (default: its ``channel_info``); the
        command line passes the ``--bus`` spec.
    clock
        Monotonic clock, s. Inject a fake in tests.
    sleep
        Sleep function, s. Inject a fake in tests.
    progress
        Where a line goes every few seconds while the log is read (the command line
        passes stderr); None: nowhere.

    Examples
    --------
    >>> import tempfile
    >>> from steer_sil.harness.transport import open_bus
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "a.log"
    ...     with can.Logger(path) as w:
    ...         for k in range(3):
    ...             w.on_message_received(can.Message(timestamp=k * 1e-3, arbitration_id=1))
    ...     with open_bus("virtual:doc") as bus:
    ...         summary = Replayer(path, bus, options=ReplayOptions(fast=True)).run()
    >>> summary.sent
    3
    """

    def __init__(
        self,
        log: str | os.PathLike[str],
        bus: can.BusABC | None,
        *,
        routes: Mapping[str, can.BusABC] | None = None,
        options: ReplayOptions | None = None,
        names: Mapping[can.BusABC, str] | None = None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        progress: TextIO | None = None,
    ) -> None:
        self.log = Path(log)
        self._progress = progress
        self.bus = bus
        self.routes = dict(routes or {})
        self.options = options or ReplayOptions()
        self._clock = clock
        self._sleep = sleep
        buses = ([bus] if bus is not None else []) + list(self.routes.values())
        given = dict(names or {})
        self._names: dict[int, str] = {id(b): given.get(b, str(b.channel_info)) for b in buses}
        allow_fd = self.options.fd is not False
        self._fd_ok: dict[int, bool] = {id(b): allow_fd and _fd_capable(b) for b in buses}
        if bus is None and not self.routes:
            raise ValueError("expected a bus or at least one route, got neither")

    def _wait_until(self, deadline: float) -> float:
        now = self._clock()
        wake = deadline - self.options.spin_s
        if now < wake:
            self._sleep(wake - now)
            now = self._clock()
        while now < deadline:
            now = self._clock()
        return now

    def _read(self, frames: Generator[can.Message, None, None]
              ) -> Generator[can.Message, None, None]:
        if self._progress is None:
            return frames
        return with_progress(frames, f"replay {self.log.name}", self._progress)

    def run(self) -> ReplaySummary:
        """Play the log; never raises for the log's content.

        Returns
        -------
        ReplaySummary
            Counts and lateness. ``error`` is set (and the replay ended there) when
            the log cannot be read further; ``end_reason`` is ``"interrupted"``
            after a KeyboardInterrupt.

        Raises
        ------
        FileNotFoundError
            The log does not exist.
        LogFormatError
            The log's format is unknown (nothing was sent).
        """
        o = self.options
        sel = o.selection
        buses = {"default": self._names[id(self.bus)]} if self.bus is not None else {}
        buses.update({f"channel {ch}": self._names[id(b)] for ch, b in self.routes.items()})
        s = ReplaySummary(log=str(self.log), buses=buses, options=o)
        lateness = array("d")
        bad_lines: set[int] = set()
        stats0 = ReadStats()
        # raises here, before anything is sent, for a missing file or an unknown format
        frames = self._read(read_log(self.log, stats0, bad_lines=bad_lines))
        t_wall = time.perf_counter()
        t0: float | None = None
        period = 0.0
        first_pos: float | None = None
        last_pos = 0.0
        last_sched: float | None = None
        p = 0
        try:
            while o.loops == 0 or p < o.loops:
                if p > 0:
                    frames = self._read(read_log(self.log, ReadStats(), bad_lines=bad_lines))
                s.passes = p + 1
                log_start: float | None = None
                log_end = -math.inf
                prev_rel = 0.0
                prev_pos = 0.0
                compressed = 0.0
                played = 0
                last_ts: float | None = None
                for msg in frames:
                    s.frames_read += 1
                    ts = float(msg.timestamp)
                    if log_start is None:
                        log_start = ts
                    if p == 0 and last_ts is not None and ts < last_ts:
                        s.non_monotonic += 1  # a step back in the log, as `log info` counts
                    last_ts = ts
                    log_end = max(log_end, ts)
                    why = sel.reject(msg, log_start)
                    if why is not None:
                        s.filtered[why] += 1
                        continue
                    target = self.routes.get(str(msg.channel), self.bus)
                    if target is None:
                        s.filtered["unmapped_channel"] += 1
                        continue
                    kind = unplayable(
                        msg, fd_ok=self._fd_ok[id(target)], extended_ok=o.extended_ok
                    )
                    if kind is not None:
                        s.skipped[kind] += 1
                        continue
                    # position on the log's time axis: s from the window start, pauses
                    # beyond max_gap_s taken out, never before the previous frame
                    rel = ts - log_start - sel.origin_s
                    if rel < prev_rel:
                        pos = prev_pos
                    else:
                        gap = rel - prev_rel
                        if o.max_gap_s is not None and gap > o.max_gap_s:
                            compressed += gap - o.max_gap_s
                        pos = rel - compressed
                        prev_rel = rel
                    prev_pos = pos
                    msg.is_rx = False
                    msg.channel = None
                    if not o.fast:
                        if t0 is None:
                            t0 = self._clock()
                        deadline = t0 + (p * period + pos) / o.rate
                        lateness.append(self._wait_until(deadline) - deadline)
                    try:
                        target.send(msg)
                    except (can.CanError, OSError, ValueError, TypeError) as e:
                        s.send_errors += 1
                        if s.first_send_error is None:
                            s.first_send_error = (
                                f"frame {s.frames_read} (id 0x{msg.arbitration_id:X}): "
                                f"{type(e).__name__}: {e}"
                            )
                        continue
                    s.sent += 1
                    name = self._names[id(target)]
                    s.sent_by_bus[name] = s.sent_by_bus.get(name, 0) + 1
                    played += 1
                    last_sched = p * period + pos
                    if p == 0:
                        first_pos = pos if first_pos is None else first_pos
                        last_pos = pos
                p += 1
                if p == 1:
                    if log_start is not None:
                        s.log_span_s = log_end - log_start
                    if played == 0:
                        break  # nothing playable: another pass would play nothing either
                    loop_gap = o.loop_gap_s
                    if loop_gap is None:
                        loop_gap = 0.0 if first_pos is None or played < 2 else (
                            (last_pos - first_pos) / (played - 1)
                        )
                    period = last_pos + loop_gap
            s.end_reason = "end of log"
        except LogFormatError as e:
            s.error = str(e)
            s.end_reason = "log read error"
        except KeyboardInterrupt:
            s.end_reason = "interrupted"
        finally:
            frames.close()
        s.skipped["malformed"] = stats0.malformed
        s.first_malformed = stats0.first_malformed
        s.wall_s = time.perf_counter() - t_wall
        s.schedule_span_s = last_sched
        s.lateness_s = np.frombuffer(lateness, dtype=np.float64).copy()
        return s

"""Which pace can this machine keep? A baseline sender and the pace ladder.

A realtime run at pace ``R`` sends every frame of cycle ``C`` every ``C / R`` of
wall time (:mod:`steer_sil.harness.timing.engine` scales every expected time by
``1/R``). On a slow machine (a software-emulated VM, a loaded host) a Python
loop cannot keep a 1 ms cycle; the timing criteria of such a run say nothing
about the product. The *baseline* asks the machine first: a trivial sender on
the same bus, scheduled the way the nodes schedule their loops
(:class:`~steer_sil.harness.nodes.clock.RealtimeScheduler`: absolute deadlines, sleep
then spin, ``SCHED_FIFO`` when permitted), sends one frame per period at the
scaled rate ``rate_hz · R``; a second bus receives them, and their receive time
stamps (the kernel's, where the bus gives them) are checked with the cycle-time
rule of the timing analyser (a gap above ``upper_factor · period`` is late,
below ``lower_factor · period`` early). The pace chosen is the largest one of a
ladder at which the baseline keeps every gap (:func:`choose_pace`).

The trivial sender measures the scheduling and the bus, not the work of a
node per tick. On a software-emulated VM that work dominates: the plant node's
tick (receive, latch, encode and send the due frames, write the truth row,
integrate) costs ~0.2 ms natively and 5-20 ms under QEMU's TCG, so a pace at
which the trivial sender keeps its gaps can still be one at which the plant
overruns every tick. :func:`measure_plant` is the second baseline: the
system's own plant node alone on the bus (no ECU), at the pace, for a short
while; its sensor frames' gaps checked with the same rule, its overruns
counted. :func:`choose_pace` takes any ``measure(pace)``; the VM check asks for
both baselines at each pace.

``steer-sil pace`` (:mod:`steer_sil.harness.cli.commands.pace`) is the command line.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from steer_sil.harness import systems
from steer_sil.harness.nodes.clock import RealtimeScheduler, spin_for, try_realtime_priority
from steer_sil.harness.nodes.node import Mode, StopFlag
from steer_sil.harness.nodes.plant import PlantNode
from steer_sil.harness.scenario.model import load_scenario
from steer_sil.harness.timing.spec import TOLERANCE_S
from steer_sil.harness.transport.io import recv_ready

__all__ = [
    "BASELINE_ID",
    "PACE_LADDER",
    "GapCheck",
    "PaceChoice",
    "check_gaps",
    "choose_pace",
    "fastest_rate_hz",
    "measure_baseline",
    "measure_plant",
]

#: Paces tried, largest first.
PACE_LADDER = (1.0, 0.5, 0.2, 0.1, 0.05, 0.02)
#: Arbitration id of the baseline's frames (the lowest priority of an 11-bit id).
BASELINE_ID = 0x7FF


@dataclass(frozen=True, slots=True)
class GapCheck:
    """The gaps of one periodic stream against the cycle-time rule.

    Attributes
    ----------
    period_s : float
        Expected gap, s of wall time.
    frames : int
        Frames received.
    expected_frames : int
        Frames sent (0 when not known).
    late, early : int
        Gaps above ``upper_factor · period`` / below ``lower_factor · period``.
    max_gap_s, p99_dev_s : float or None
        Largest gap; 99th percentile of ``|gap - period|`` (None with < 2 frames).
    """

    period_s: float
    frames: int
    expected_frames: int = 0
    late: int = 0
    early: int = 0
    max_gap_s: float | None = None
    p99_dev_s: float | None = None
    overruns: int = 0
    work_p99_s: float | None = None

    @property
    def gaps(self) -> int:
        """Gaps between the frames received."""
        return max(0, self.frames - 1)

    @property
    def violations(self) -> int:
        """Late + early gaps."""
        return self.late + self.early

    @property
    def violation_pct(self) -> float:
        """Violations in % of the gaps (100 without gaps)."""
        return 100.0 * self.violations / self.gaps if self.gaps else 100.0

    @property
    def lost(self) -> int:
        """Frames sent but not received."""
        return max(0, self.expected_frames - self.frames)

    @property
    def kept(self) -> bool:
        """Every frame arrived, no gap broke the rule, no tick overran."""
        return self.gaps > 0 and self.violations == 0 and self.lost == 0 and self.overruns == 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready figures (ms)."""
        return {
            "period_ms": self.period_s * 1e3,
            "frames": self.frames,
            "expected_frames": self.expected_frames,
            "late": self.late,
            "early": self.early,
            "violation_pct": round(self.violation_pct, 3),
            "max_gap_ms": None if self.max_gap_s is None else self.max_gap_s * 1e3,
            "p99_dev_ms": None if self.p99_dev_s is None else self.p99_dev_s * 1e3,
            "overruns": self.overruns,
            "work_p99_ms": None if self.work_p99_s is None else self.work_p99_s * 1e3,
            "kept": self.kept,
        }


def check_gaps(
    timestamps: Sequence[float] | np.ndarray,
    period_s: float,
    *,
    upper_factor: float = 1.5,
    lower_factor: float = 0.5,
    expected_frames: int = 0,
    tolerance_s: float = TOLERANCE_S,
) -> GapCheck:
    """Check the gaps of a periodic stream (the rule of :mod:`steer_sil.harness.timing.engine`).

    Parameters
    ----------
    timestamps : sequence of float
        Receive times, s, in order.
    period_s : float
        Expected gap, s (> 0).
    upper_factor, lower_factor : float
        Late above ``upper_factor · period_s``, early below ``lower_factor · period_s``
        (each with ``tolerance_s``).
    expected_frames : int
        Frames sent, to count losses (0: not known).

    Examples
    --------
    >>> c = check_gaps([0.0, 0.001, 0.002, 0.0036, 0.0038], 1e-3)
    >>> c.late, c.early, c.kept
    (1, 1, False)
    >>> check_gaps([0.0, 0.001, 0.0021], 1e-3).kept
    True
    """
    if not (math.isfinite(period_s) and period_s > 0.0):
        raise ValueError(f"period_s must be a finite value > 0 s, got {period_s!r}")
    t = np.asarray(timestamps, dtype=np.float64)
    if t.size < 2:
        return GapCheck(period_s, int(t.size), expected_frames)
    g = np.diff(t)
    return GapCheck(
        period_s=period_s,
        frames=int(t.size),
        expected_frames=expected_frames,
        late=int((g > upper_factor * period_s + tolerance_s).sum()),
        early=int((g < lower_factor * period_s - tolerance_s).sum()),
        max_gap_s=float(g.max()),
        p99_dev_s=float(np.percentile(np.abs(g - period_s), 99.0)),
    )


def measure_baseline(
    tx: can.BusABC,
    rx: can.BusABC,
    rate_hz: float,
    duration_s: float,
    *,
    min_frames: int = 100,
    rt_priority: int = 0,
    clock: Callable[[], float] | None = None,
    sleep: Callable[[float], None] | None = None,
    frame_id: int = BASELINE_ID,
    drain_s: float = 1.0,
    upper_factor: float = 1.5,
    lower_factor: float = 0.5,
) -> GapCheck:
    """Send one frame per period on ``tx`` for ``duration_s``; check their gaps on ``rx``.

    Parameters
    ----------
    tx, rx : can.BusABC
        Two open buses on the same medium (``rx`` must not filter ``frame_id``).
    rate_hz : float
        Frames per second of wall time (the scaled rate, > 0).
    duration_s : float
        Wall time to send for, s; at least ``min_frames`` frames are sent.
    rt_priority : int
        Ask for ``SCHED_FIFO`` at this priority first, as the nodes do (0: do not
        ask). It stays in force for the calling process.
    clock, sleep : callable, optional
        Injected clock and sleep (tests); default: the scheduler's
        (``time.perf_counter``, ``time.sleep``).
    drain_s : float
        How long to wait for the last frames on ``rx``, s.
    upper_factor, lower_factor : float
        The rule the gaps are checked with (default the timing analyser's); a
        tighter one asks the baseline for a margin.

    Returns
    -------
    GapCheck
        Against the period ``1 / rate_hz``.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f"rate_hz must be a finite value > 0, got {rate_hz!r}")
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s must be a finite value > 0 s, got {duration_s!r}")
    period = 1.0 / rate_hz
    n = max(min_frames, math.ceil(duration_s * rate_hz))
    with _Priority(rt_priority) as fifo:
        kwargs: dict[str, Any] = {"spin_s": spin_for(fifo)}
        if clock is not None:  # an injected clock is read, not waited on: no spin
            kwargs.update(clock=clock, spin_s=0.0)
        if sleep is not None:
            kwargs["sleep"] = sleep
        sched = RealtimeScheduler(period, **kwargs)
        recv_ready(rx)  # whatever was there before
        stamps: list[float] = []
        for k in range(n):
            sched.wait_next()
            tx.send(can.Message(arbitration_id=frame_id, is_extended_id=frame_id > 0x7FF,
                                data=k.to_bytes(4, "little")))
            if k % 64 == 63:  # keep the receive queue short
                stamps.extend(_stamps(recv_ready(rx), frame_id))
    stamps.extend(_drain(rx, frame_id, n - len(stamps), drain_s))
    return check_gaps(sorted(stamps), period, expected_frames=n, upper_factor=upper_factor,
                      lower_factor=lower_factor)


def _drain(rx: can.BusABC, frame_id: int, missing: int, wait_s: float) -> list[float]:
    out: list[float] = []
    while len(out) < missing:
        msg = rx.recv(wait_s)
        if msg is None:
            break
        out.extend(_stamps([msg], frame_id))
    return out


def _policy() -> tuple[int, int] | None:
    """The calling process' scheduling policy and priority (None where unknown)."""
    if not hasattr(os, "sched_getscheduler"):
        return None
    return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority


def _restore(policy: tuple[int, int] | None) -> None:
    if policy is not None:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy[0], os.sched_param(policy[1]))


class _Priority:
    """``SCHED_FIFO`` at a priority while inside (when permitted); the old policy after."""

    def __init__(self, priority: int) -> None:
        self.priority = priority
        self._old: tuple[int, int] | None = None

    def __enter__(self) -> bool:
        if not self.priority:
            return False
        self._old = _policy()
        return try_realtime_priority(self.priority)

    def __exit__(self, *exc: object) -> None:
        _restore(self._old)


def measure_plant(
    tx: can.BusABC,
    rx: can.BusABC,
    scenario: Any,
    pace: float,
    duration_s: float,
    *,
    rt_priority: int = 0,
    dt_s: float = 1e-3,
    drain_s: float = 1.0,
    upper_factor: float = 1.5,
    lower_factor: float = 0.5,
) -> GapCheck:
    """The system's plant node alone on ``tx`` at ``pace`` for ``duration_s`` of wall time.

    Its sensor frames (the system's ``row_message``) are received on ``rx`` and
    their gaps checked against ``cycle / pace``; the node's overruns and work
    p99 come from its scheduler. No ECU answers: the plant's command monitor
    never arms (it counts from the ECU's first answer), the plant runs open loop.

    Parameters
    ----------
    tx, rx : can.BusABC
        Two open buses on the same medium.
    scenario : Scenario or str
        The scenario (its system and plant).
    pace : float
        Pace of the run, > 0.
    duration_s : float
        Wall time, s (the node is stopped then).
    rt_priority : int
        ``SCHED_FIFO`` priority as the plant process asks for (0: do not ask); the
        calling process gets its old policy back afterwards.
    upper_factor, lower_factor : float
        The rule of the gap check (as :func:`measure_baseline`).
    """

    if not (math.isfinite(pace) and pace > 0.0):
        raise ValueError(f"pace must be a finite value > 0, got {pace!r}")
    scen = load_scenario(scenario)
    system = systems.get(scen.system)
    codec = systems.codec_for(system)
    sensor = codec.frame_id(system.row_message)
    period = codec.cycle_time_s(system.row_message) / pace
    stop = StopFlag()
    node = PlantNode(tx, scen, Mode.REALTIME, None, stop, dt_s=dt_s, system=system,
                     codec=codec, rt_priority=rt_priority, pace=pace)
    recv_ready(rx)
    timer = threading.Timer(duration_s, stop.set, args=("baseline done",))
    old = _policy()  # the node's RealtimeLoop raises the priority; restored below
    timer.start()
    try:
        result = node.run()
    finally:
        timer.cancel()
        timer.join()
        _restore(old)
    sent = result.frames_sent_by_message.get(system.row_message, 0)
    stamps = _stamps(recv_ready(rx), sensor)
    stamps.extend(_drain(rx, sensor, sent - len(stamps), drain_s))
    check = check_gaps(sorted(stamps), period, expected_frames=sent, upper_factor=upper_factor,
                       lower_factor=lower_factor)
    work = result.timing.get("work_p99_us")
    return dataclasses.replace(
        check, overruns=int(result.timing.get("overruns", 0)),
        work_p99_s=None if work is None or not math.isfinite(work) else work * 1e-6)


def _stamps(msgs: Sequence[can.Message], frame_id: int) -> list[float]:
    return [float(m.timestamp) for m in msgs if m.arbitration_id == frame_id]


@dataclass(frozen=True, slots=True)
class PaceChoice:
    """The result of :func:`choose_pace`.

    Attributes
    ----------
    pace : float or None
        The largest pace of the ladder at which the baseline kept its gaps; None
        when it kept them at none.
    base_rate_hz : float
        The rate at pace 1.
    trials : tuple of (float, GapCheck)
        Every pace tried, in order, with its baseline.
    """

    pace: float | None
    base_rate_hz: float
    trials: tuple[tuple[float, GapCheck], ...]

    def baseline(self) -> GapCheck | None:
        """The baseline at the chosen pace (None when none was kept)."""
        for pace, check in self.trials:
            if pace == self.pace:
                return check
        return None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "pace": self.pace,
            "base_rate_hz": self.base_rate_hz,
            "trials": [{"pace": p, "rate_hz": self.base_rate_hz * p, **c.to_dict()}
                       for p, c in self.trials],
        }

    def format(self) -> str:
        """A table of the trials and the choice."""
        lines = [f"{'pace':>6} {'rate/Hz':>8} {'frames':>6} {'late':>5} {'early':>5} "
                 f"{'viol/%':>7} {'max gap/ms':>10} {'p99 |dev|/ms':>12} {'overruns':>8} "
                 f"{'work p99/ms':>11}  kept"]
        for p, c in self.trials:
            mx = "n/a" if c.max_gap_s is None else f"{c.max_gap_s * 1e3:.3f}"
            dev = "n/a" if c.p99_dev_s is None else f"{c.p99_dev_s * 1e3:.3f}"
            work = "n/a" if c.work_p99_s is None else f"{c.work_p99_s * 1e3:.3f}"
            lines.append(f"{p:>6g} {self.base_rate_hz * p:>8g} {c.frames:>6} {c.late:>5} "
                         f"{c.early:>5} {c.violation_pct:>7.2f} {mx:>10} {dev:>12} "
                         f"{c.overruns:>8} {work:>11}  {'yes' if c.kept else 'no'}")
        lines.append(f"pace {self.pace:g}" if self.pace is not None
                     else "no pace of the ladder keeps the baseline's gaps")
        return "\n".join(lines)


def choose_pace(
    measure: Callable[[float], GapCheck],
    base_rate_hz: float,
    ladder: Sequence[float] = PACE_LADDER,
) -> PaceChoice:
    """The largest pace of ``ladder`` at which ``measure(pace)`` keeps its gaps.

    Parameters
    ----------
    measure : callable
        ``measure(pace) -> GapCheck``, e.g. a closure of :func:`measure_baseline`
        at ``base_rate_hz · pace`` or of :func:`measure_plant`.
    base_rate_hz : float
        Rate of the measured loop at pace 1, Hz (for the report).
    ladder : sequence of float
        Paces to try, tried largest first; the first one kept is chosen.

    Examples
    --------
    >>> def fake(pace):  # keeps its gaps up to pace 0.2
    ...     return check_gaps([0, 1, 2, 3] if pace <= 0.2 else [0, 1, 3, 4], 1.0)
    >>> choose_pace(fake, 1000.0).pace
    0.2
    """
    if not ladder:
        raise ValueError("ladder must name at least one pace")
    trials: list[tuple[float, GapCheck]] = []
    for pace in sorted(ladder, reverse=True):
        if not (math.isfinite(pace) and pace > 0.0):
            raise ValueError(f"a pace must be a finite value > 0, got {pace!r}")
        check = measure(pace)
        trials.append((pace, check))
        if check.kept:
            return PaceChoice(pace, base_rate_hz, tuple(trials))
    return PaceChoice(None, base_rate_hz, tuple(trials))


def fastest_rate_hz(codec_or_db: Any) -> float:
    """Rate of the fastest cyclic message of a CAN database (``GenMsgCycleTime``), Hz.

    Accepts a cantools database or anything with a ``db`` attribute holding one
    (a :class:`~steer_sil.harness.can.codec.Codec`). ``SIL_*`` frames are left out:
    realtime runs do not send them cyclically.
    """
    db = getattr(codec_or_db, "db", codec_or_db)
    cycles = [float(m.cycle_time) for m in db.messages
              if m.cycle_time and not str(m.name).startswith("SIL_")]
    if not cycles:
        raise ValueError("the database has no cyclic message; expected GenMsgCycleTime > 0")
    return 1000.0 / min(cycles)

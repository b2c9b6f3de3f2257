"""Fixed-rate scheduling on the monotonic clock (the realtime mode's tick source).

:class:`RealtimeScheduler` hands out ticks at absolute deadlines
``t0 + k * period_s`` (no accumulated drift): it sleeps until shortly before a
deadline, then busy-spins to it, because ``time.sleep`` alone wakes up tens to
hundreds of microseconds late. Missed deadlines are counted and skipped, never
bursted through.

Clock choice: :func:`time.perf_counter` is the default. It is monotonic and has the
best available resolution on every OS; on Linux it reads ``CLOCK_MONOTONIC`` just like
:func:`time.monotonic` (so values compare across processes there), while on Windows
before Python 3.13 ``time.monotonic`` ticks only every ~15.6 ms, far too coarse for a
1 kHz schedule.
"""

from __future__ import annotations

import gc
import math
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "WORK_FACTOR_ENV", "OwnStalls", "RealtimeLoop", "RealtimeScheduler", "TickInfo",
    "TimingStats", "WorkStretch", "try_realtime_priority", "work_factor"]


@dataclass(frozen=True, slots=True)
class TickInfo:
    """One tick handed out by :meth:`RealtimeScheduler.wait_next`.

    Attributes
    ----------
    k
        Tick index; the deadline is ``t0 + k * period_s``. Skipped ticks leave gaps.
    deadline
        Absolute deadline of this tick on the scheduler's clock, s.
    wake
        Clock reading when :meth:`~RealtimeScheduler.wait_next` returned, s.
    lateness_s
        ``wake - deadline``, s (≥ 0 with a real clock; spinning keeps it small).
    overran
        Whether the previous tick's work finished after the deadline that should have
        followed it (see :class:`RealtimeScheduler`).
    skipped
        Number of deadlines skipped right before this tick (0 unless ``overran``, or
        on tick 0 when an explicit ``start`` had already passed).
    idle_s
        How long the scheduler meant to sleep before this tick (from the call of
        :meth:`~RealtimeScheduler.wait_next` to the deadline less the spin), s.
    """

    k: int
    deadline: float
    wake: float
    lateness_s: float
    overran: bool
    skipped: int
    idle_s: float = 0.0


@dataclass(frozen=True, slots=True)
class TimingStats:
    """Timing summary of a :class:`RealtimeScheduler`.

    Attributes
    ----------
    count
        Ticks handed out.
    overruns
        Ticks whose predecessor's work ran past their deadline.
    skipped
        Deadlines skipped in total.
    p50_us, p99_us
        Median and 99th percentile of the lateness over the retained samples, µs
        (``nan`` before the first tick).
    max_us
        Largest lateness over all ticks, µs (``nan`` before the first tick).
    samples
        Number of lateness samples the percentiles are computed from (the most
        recent ``min(count, max_samples)`` ticks).
    """

    count: int
    overruns: int
    skipped: int
    p50_us: float
    p99_us: float
    max_us: float
    samples: int


class RealtimeScheduler:
    """Fixed-rate ticks at absolute deadlines ``t0 + k * period_s``.

    Usage: ``info = sched.wait_next()`` then do the tick's work, in a loop.

    **Overrun.** A tick is an *overrun* when the work of the previous tick finished
    (i.e. :meth:`wait_next` was called) later than ``overrun_threshold_s`` after this
    tick's deadline. Then the scheduler does not burst through the missed deadlines to
    catch up: it counts the overrun, skips every deadline that has already passed and
    hands out the next future one; the skipped deadlines are counted too. A finish
    that is late by at most the threshold runs the tick immediately (late, not
    skipped). Sleeping or spinning past a deadline is not an overrun by itself; it
    shows up as lateness. The first call has no previous work and is never an
    overrun: if an explicit ``start`` has already passed, it hands out the latest
    passed deadline at once and skips (and counts) the older ones.

    Parameters
    ----------
    period_s
        Tick period, s (> 0).
    spin_s
        Busy-wait span before each deadline, s (≥ 0). The scheduler sleeps until
        ``deadline - spin_s`` and spins on ``clock`` for the rest.
    clock
        Monotonic clock, s. Inject a fake in tests.
    sleep
        Sleep function, s. Inject a fake in tests.
    start
        ``t0`` on ``clock``, s; the deadline of tick 0. Default ``None``: the clock
        reading at the first :meth:`wait_next` call, so tick 0 is handed out at once.
    overrun_threshold_s
        Tolerated late finish, s (≥ 0, < ``period_s``). Default ``None`` means 0:
        any finish after the next deadline is an overrun.
    max_samples
        Size of the preallocated lateness ring buffer (most recent ticks).

    Examples
    --------
    >>> t = [0.0]
    >>> def clock() -> float:
    ...     return t[0]
    >>> def sleep(dt: float) -> None:
    ...     t[0] += dt
    >>> sched = RealtimeScheduler(1e-3, spin_s=0.0, clock=clock, sleep=sleep, start=0.0)
    >>> [sched.wait_next().deadline for _ in range(3)]
    [0.0, 0.001, 0.002]
    """

    def __init__(
        self,
        period_s: float,
        *,
        spin_s: float = 200e-6,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        start: float | None = None,
        overrun_threshold_s: float | None = None,
        max_samples: int = 1 << 16,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be a finite value > 0 s, got {period_s}")
        if not (math.isfinite(spin_s) and spin_s >= 0.0):
            raise ValueError(f"spin_s must be a finite value >= 0 s, got {spin_s}")
        threshold = 0.0 if overrun_threshold_s is None else overrun_threshold_s
        if not (math.isfinite(threshold) and 0.0 <= threshold < period_s):
            raise ValueError(
                f"overrun_threshold_s must be in [0, period_s={period_s}) s, "
                f"got {overrun_threshold_s}"
            )
        if max_samples < 1:
            raise ValueError(f"max_samples must be >= 1, got {max_samples}")
        self.period_s = period_s
        self.spin_s = spin_s
        self.overrun_threshold_s = threshold
        self._clock = clock
        self._sleep = sleep
        self._t0 = start
        self._next_k = 0
        self.count = 0
        self.overruns = 0
        self.overruns_work = 0
        self.overruns_scheduling = 0
        self._prev_wake: float | None = None
        self.skipped = 0
        #: Calls to ``clock`` made while spinning (diagnostics).
        self.spin_reads = 0
        self._lateness: npt.NDArray[np.float64] = np.zeros(max_samples, dtype=np.float64)
        self._max_lateness = -math.inf

    @property
    def clock(self) -> Callable[[], float]:
        """The monotonic clock the schedule runs on (s)."""
        return self._clock

    @property
    def t0(self) -> float:
        """Deadline of tick 0 on the scheduler's clock, s."""
        if self._t0 is None:
            raise RuntimeError("t0 is not known before the first wait_next() (start=None)")
        return self._t0

    def deadline(self, k: int) -> float:
        """Absolute deadline of tick ``k``, s (computed, never accumulated)."""
        return self.t0 + k * self.period_s

    def wait_next(self) -> TickInfo:
        """Wait for the next deadline and return its tick.

        Returns
        -------
        TickInfo
            The tick; ``overran``/``skipped`` tell whether deadlines were skipped.
        """
        now = self._clock()
        if self._t0 is None:
            self._t0 = now
        k = self._next_k
        deadline = self.deadline(k)
        skipped = 0
        overran = False
        if self.count == 0:
            # No previous work, so no overrun: hand out the latest deadline that has
            # passed (at once, late by < 1 period) and skip the older ones.
            if now > deadline + self.period_s:
                skipped = math.floor((now - self.t0) / self.period_s) - k
                k += skipped
                deadline = self.deadline(k)
                self.skipped += skipped
        elif now > deadline + self.overrun_threshold_s:
            # Next deadline strictly in the future; guard against float rounding.
            k_new = max(k + 1, math.floor((now - self.t0) / self.period_s) + 1)
            while self.deadline(k_new) <= now:
                k_new += 1
            overran = True
            skipped = k_new - k
            k = k_new
            deadline = self.deadline(k)
            self.overruns += 1
            # the cause: the work itself took longer than a period, or it started late
            if self._prev_wake is not None and now - self._prev_wake > self.period_s:
                self.overruns_work += 1
            else:
                self.overruns_scheduling += 1
            self.skipped += skipped
        wake_sleep = deadline - self.spin_s
        idle = max(0.0, wake_sleep - now)
        if now < wake_sleep:
            self._sleep(wake_sleep - now)
        now = self._clock()
        while now < deadline:
            now = self._clock()
            self.spin_reads += 1
        lateness = now - deadline
        self._lateness[self.count % self._lateness.size] = lateness
        self._max_lateness = max(self._max_lateness, lateness)
        self.count += 1
        self._next_k = k + 1
        self._prev_wake = now
        return TickInfo(k, deadline, now, lateness, overran, skipped, idle)

    def stats(self) -> TimingStats:
        """Timing statistics so far (lateness in µs)."""
        n = min(self.count, self._lateness.size)
        if n == 0:
            nan = math.nan
            return TimingStats(0, self.overruns, self.skipped, nan, nan, nan, 0)
        p50, p99 = np.percentile(self._lateness[:n], [50.0, 99.0])
        return TimingStats(
            count=self.count,
            overruns=self.overruns,
            skipped=self.skipped,
            p50_us=float(p50) * 1e6,
            p99_us=float(p99) * 1e6,
            max_us=self._max_lateness * 1e6,
            samples=n,
        )


class WorkTimer:
    """Work time per tick (from the wake-up to the end of the tick's work).

    Preallocated (``capacity`` samples, the oldest are overwritten), so that
    recording allocates nothing in the loop.

    >>> w = WorkTimer(4)
    >>> for x in (1e-4, 2e-4, 3e-4):
    ...     w.record(x)
    >>> w.stats()["work_max_us"]
    300.0
    """

    __slots__ = ("_buf", "_n", "_worst_at")

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"WorkTimer capacity must be >= 1, got {capacity}")
        self._buf = np.empty(capacity, dtype=np.float64)
        self._n = 0
        self._worst_at = -1

    def record(self, seconds: float) -> None:
        """Add the work time of one tick (s)."""
        i = self._n % self._buf.size
        if self._worst_at < 0 or seconds > self._buf[self._worst_at % self._buf.size]:
            self._worst_at = self._n
        self._buf[i] = seconds
        self._n += 1

    def stats(self) -> dict[str, float]:
        """``work_p50_us``, ``work_p99_us``, ``work_max_us`` and the tick of the maximum."""
        n = min(self._n, self._buf.size)
        if n == 0:
            return {"work_p50_us": math.nan, "work_p99_us": math.nan, "work_max_us": math.nan,
                    "work_max_tick": -1}
        v = self._buf[:n] * 1e6
        return {
            "work_p50_us": float(np.percentile(v, 50)),
            "work_p99_us": float(np.percentile(v, 99)),
            "work_max_us": round(float(np.max(v)), 3),
            "work_max_tick": self._worst_at,
        }


WORK_FACTOR_ENV = "STEER_SIL_WORK_FACTOR"
"""Environment variable: stretch every plant and ECU tick's work to this factor (tests).

A test switch that makes this machine behave like one ``F`` times slower: each
node busy-waits after its tick's work until ``F`` times the measured work has
passed (:class:`WorkStretch`). Unset or ``1``: no stretch. The nodes report the
factor in their timing figures (``work_factor``).
"""
WORK_FACTOR_MAX = 100.0
"""The largest work factor accepted."""


def work_factor(environ: Mapping[str, str] | None = None) -> float:
    """The work factor of :data:`WORK_FACTOR_ENV` (1 when unset).

    Parameters
    ----------
    environ
        The environment to read (default :data:`os.environ`).

    Raises
    ------
    ValueError
        If the value is not a number in [1, :data:`WORK_FACTOR_MAX`].

    Examples
    --------
    >>> work_factor({})
    1.0
    >>> work_factor({"STEER_SIL_WORK_FACTOR": "3"})
    3.0
    """
    raw = (os.environ if environ is None else environ).get(WORK_FACTOR_ENV, "").strip()
    if not raw:
        return 1.0
    try:
        factor = float(raw)
    except ValueError:
        factor = math.nan
    if not (math.isfinite(factor) and 1.0 <= factor <= WORK_FACTOR_MAX):
        raise ValueError(f"{WORK_FACTOR_ENV} must be a number from 1 to {WORK_FACTOR_MAX:g} "
                         f"(the factor every node tick's work is stretched to), got {raw!r}")
    return factor


class WorkStretch:
    """Stretch a tick's work to ``factor`` times its measured duration (a busy-wait).

    ``stretch(start)`` is called when the tick's work is done, with the clock
    reading at its start; it spins until ``start + factor · (now - start)`` and
    returns the clock reading at the end. With ``factor`` 1 it only reads the
    clock. The time added is summed in :attr:`added_s`.

    Parameters
    ----------
    factor
        Work factor, ≥ 1 (default: :func:`work_factor` of the environment).
    clock
        Monotonic clock, s.

    Examples
    --------
    >>> t = [0.0]
    >>> def clock() -> float:
    ...     t[0] += 1e-4
    ...     return t[0]
    >>> stretch = WorkStretch(3.0, clock=clock)
    >>> end = stretch(0.0)  # 0.1 ms of work, stretched to 0.3 ms
    >>> round(end, 6), round(stretch.added_s, 6)
    (0.0003, 0.0002)
    """

    __slots__ = ("_clock", "added_s", "factor")

    def __init__(self, factor: float | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.factor = work_factor() if factor is None else float(factor)
        if not (math.isfinite(self.factor) and 1.0 <= self.factor <= WORK_FACTOR_MAX):
            raise ValueError(f"work factor must be in [1, {WORK_FACTOR_MAX:g}], got {factor!r}")
        self._clock = clock
        self.added_s = 0.0

    def __call__(self, start: float, clock: Callable[[], float] | None = None) -> float:
        """Spin until ``start + factor · (now - start)``; ``clock`` (default: the one
        given at construction) is the clock ``start`` was read on."""
        read = self._clock if clock is None else clock
        now = read()
        if self.factor > 1.0:
            end = start + self.factor * (now - start)
            begin = now
            while now < end:
                now = read()
            self.added_s += now - begin
        return now


SPIN_FIFO_S = 200e-6
"""Spin before each deadline under ``SCHED_FIFO``: wake-ups are then within tens of µs."""
SPIN_NORMAL_S = 500e-6
"""Spin under the normal scheduler, whose sleeps overshoot by up to ≈ 1 ms on a VM."""


def spin_for(fifo: bool) -> float:
    """Busy-wait span (s) for a loop with (``True``) or without ``SCHED_FIFO``."""
    return SPIN_FIFO_S if fifo else SPIN_NORMAL_S


def try_realtime_priority(priority: int = 50) -> bool:
    """Switch the calling process to ``SCHED_FIFO`` if the OS permits it.

    CPU affinity is left alone.

    Parameters
    ----------
    priority
        Static ``SCHED_FIFO`` priority (1..99 on Linux).

    Returns
    -------
    bool
        ``True`` if the policy was set; ``False`` when not on Linux or not permitted
        (no ``CAP_SYS_NICE`` / ``RLIMIT_RTPRIO``, or the container forbids it).

    Raises
    ------
    ValueError
        If ``priority`` is outside the range the OS allows for ``SCHED_FIFO``.
    """
    if sys.platform != "linux":
        return False
    lo = os.sched_get_priority_min(os.SCHED_FIFO)
    hi = os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= priority <= hi:
        raise ValueError(f"SCHED_FIFO priority must be in {lo}..{hi}, got {priority}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:  # PermissionError (EPERM) and friends
        return False
    return True


class RealtimeLoop:
    """The set-up every realtime node loop shares (a context manager).

    On entry: ``SCHED_FIFO`` at ``rt_priority`` when permitted (0: do not ask),
    the garbage collector collected, frozen and paused (the loops make no
    cyclic garbage, so its pauses of up to milliseconds are not needed), a
    :class:`RealtimeScheduler` with the spin that suits the scheduling class,
    and a :class:`WorkTimer`. On exit the collector is restored.
    :meth:`end_tick` ends a tick's work (stretched by the work factor of
    :data:`WORK_FACTOR_ENV`, then timed); :meth:`timing` gives the figures for
    the node's report.
    """

    def __init__(self, period_s: float, rt_priority: int, capacity: int) -> None:
        self.period_s = period_s
        self.rt_priority = rt_priority
        self.capacity = capacity
        self.fifo = False
        self._gc_was_enabled = True
        self.sched: RealtimeScheduler
        self.work: WorkTimer
        self.stretch = WorkStretch()

    def end_tick(self, wake: float) -> None:
        """The tick woken at ``wake`` (scheduler clock, s) has done its work: time it."""
        self.work.record(self.stretch(wake, self.sched.clock) - wake)

    def __enter__(self) -> RealtimeLoop:
        self.fifo = try_realtime_priority(self.rt_priority) if self.rt_priority else False
        gc.collect()
        gc.freeze()
        self._gc_was_enabled = gc.isenabled()
        gc.disable()
        self.sched = RealtimeScheduler(
            self.period_s, spin_s=spin_for(self.fifo), clock=time.perf_counter
        )
        self.work = WorkTimer(self.capacity)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._gc_was_enabled:
            gc.enable()

    def timing(self) -> dict[str, Any]:
        """Scheduling class, spin, tick/overrun counts, lateness and work-time figures."""
        st = self.sched.stats()
        return {
            "sched_fifo": self.fifo,
            "spin_us": spin_for(self.fifo) * 1e6,
            "period_us": self.period_s * 1e6,
            "ticks": st.count,
            "overruns": st.overruns,
            "overruns_work": self.sched.overruns_work,
            "overruns_scheduling": self.sched.overruns_scheduling,
            "work_factor": self.stretch.factor,
            "skipped": st.skipped,
            "lateness_p50_us": st.p50_us,
            "lateness_p99_us": st.p99_us,
            "lateness_max_us": st.max_us,
            **self.work.stats(),
        }


class OwnStalls:
    """The times a realtime node itself was not running, and the time its software saw.

    A node that did not run for a while (the host did not schedule it: a
    virtual machine's vCPU taken away, another process on its core) cannot tell
    whether its peers were silent over that time or stopped with it: on a
    shared or virtualised host the whole machine stalls at once. It must not
    take that silence for a lost peer (a slow peer is waited for). This class
    measures the node's own absences and maps wall time to *node time*, which
    stands still while the node was away, like an ECU halted and resumed: a
    timeout counted in node time only counts the time the node was there to
    see frames.

    Between two wake-ups the loop thread either ran (its CPU time), slept as
    its schedule meant to, or was away: ``away = wall − CPU − planned sleep``.
    Slow work of its own is not an absence (the thread ran); an absence is
    counted when it exceeds ``threshold`` periods. Frames stamped inside an
    absence map to its start.

    Parameters
    ----------
    period_s : float
        The node's period, s of wall time.
    pace : float
        Simulated seconds per wall second.
    threshold : float
        Smallest absence counted, in periods.

    Examples
    --------
    >>> st = OwnStalls(0.001, 1.0)
    >>> st.wake(10.000, 5.0, 0.0), st.wake(10.001, 5.0002, 0.0008), st.warp_s
    (0.0, 0.0, 0.0)
    >>> # 11 ms between wake-ups: 0.2 ms running, 0.8 ms of planned sleep, 10 ms away
    >>> round(st.wake(10.012, 5.0004, 0.0008), 6)
    0.01
    >>> st.count, round(st.warp_s, 6)
    (1, 0.01)
    >>> round(st.warp_at(10.0005), 6), round(st.warp_at(10.005), 6), round(st.warp_at(10.013), 6)
    (0.0, 0.003, 0.01)
    >>> st.wake(10.025, 5.0134, 0.0)  # 13 ms of work of its own: not an absence
    0.0
    """

    __slots__ = ("_keep", "_pace", "_prev", "_spans", "_threshold", "count", "max_s",
                 "total_s", "warp_s")

    def __init__(self, period_s: float, pace: float = 1.0, threshold: float = 0.5) -> None:
        self._pace = float(pace)
        self._threshold = float(threshold) * float(period_s)
        self._prev: tuple[float, float] | None = None
        self._spans: list[tuple[float, float, float]] = []  # (start, end, warp before)
        self._keep = 64
        self.count = 0
        self.total_s = 0.0
        self.max_s = 0.0
        self.warp_s = 0.0

    def wake(self, wall_s: float, cpu_s: float, idle_s: float) -> float:
        """The loop woke up at ``wall_s`` (s) with its thread's CPU time ``cpu_s`` (s).

        ``idle_s`` is the sleep the schedule meant before this wake-up
        (:attr:`TickInfo.idle_s`). Returns the absence this wake-up ends (s of
        wall time; 0.0 when none).
        """
        prev = self._prev
        self._prev = (wall_s, cpu_s)
        if prev is None:
            return 0.0
        away = (wall_s - prev[0]) - (cpu_s - prev[1]) - idle_s
        if away <= self._threshold:
            return 0.0
        self._spans.append((wall_s - away, wall_s, self.warp_s))
        if len(self._spans) > self._keep:
            del self._spans[0]
        self.warp_s += away * self._pace
        self.count += 1
        self.total_s += away
        self.max_s = max(self.max_s, away)
        return away

    def warp_at(self, wall_s: float) -> float:
        """Node time lost to absences up to the wall time ``wall_s``, simulated s."""
        for start, end, before in reversed(self._spans):
            if wall_s >= end:
                return before + (end - start) * self._pace
            if wall_s > start:
                return before + (wall_s - start) * self._pace
        return self._spans[0][2] if self._spans else self.warp_s

    def to_dict(self) -> dict[str, Any]:
        """Count, total and longest absence (s) for the node's report, and the last 64
        absences as [start, end] on the clock the node was woken on (s)."""
        return {"count": self.count, "total_s": self.total_s, "max_s": self.max_s,
                "spans": [[start, end] for start, end, _ in self._spans]}

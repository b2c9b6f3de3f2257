"""RealtimeScheduler on a fake clock: no wall time passes in these tests."""

from __future__ import annotations

import doctest
import math
from pathlib import Path
from typing import Any

import pytest

import steer_sil.harness.nodes.clock
from steer_sil.ecu.e2e import E2EMonitor
from steer_sil.harness.nodes.clock import (
    WORK_FACTOR_ENV,
    OwnStalls,
    RealtimeLoop,
    RealtimeScheduler,
    WorkStretch,
    try_realtime_priority,
    work_factor,
)

PERIOD = 1e-3


class FakeTime:
    """A clock and a sleep sharing one simulated time, s.

    Every clock read advances time by ``read_cost`` (> 0, so a spin loop terminates
    even when a sleep lands a rounding error short of the deadline) and
    every sleep oversleeps by ``oversleep``, like a real kernel timer.
    """

    def __init__(self, t: float = 0.0, read_cost: float = 1e-6, oversleep: float = 0.0) -> None:
        assert read_cost > 0.0
        self.t = t
        self.read_cost = read_cost
        self.oversleep = oversleep
        self.reads = 0
        self.sleeps: list[float] = []

    def clock(self) -> float:
        self.reads += 1
        self.t += self.read_cost
        return self.t

    def sleep(self, dt: float) -> None:
        assert dt > 0.0
        self.sleeps.append(dt)
        self.t += dt + self.oversleep

    def scheduler(self, **kwargs: Any) -> RealtimeScheduler:
        return RealtimeScheduler(PERIOD, clock=self.clock, sleep=self.sleep, **kwargs)


def test_absolute_deadlines_from_explicit_start() -> None:
    fake = FakeTime(t=10.0)
    sched = fake.scheduler(start=10.0)
    ticks = [sched.wait_next() for _ in range(5)]
    assert [tick.k for tick in ticks] == [0, 1, 2, 3, 4]
    assert [tick.deadline for tick in ticks] == [10.0 + k * PERIOD for k in range(5)]
    assert all(0.0 <= tick.lateness_s < 5e-6 for tick in ticks)
    assert all(tick.wake >= tick.deadline for tick in ticks)


def test_start_none_uses_first_call() -> None:
    fake = FakeTime(t=3.0)
    sched = fake.scheduler()
    with pytest.raises(RuntimeError, match="before the first wait_next"):
        _ = sched.t0
    first = sched.wait_next()
    assert (first.k, first.overran, first.skipped) == (0, False, 0)
    assert sched.t0 == pytest.approx(3.0, abs=1e-5)
    assert sched.wait_next().deadline == sched.t0 + PERIOD


def test_no_drift_over_10000_ticks_with_work_and_oversleep() -> None:
    fake = FakeTime(oversleep=30e-6)
    sched = fake.scheduler(start=0.0)
    for k in range(10_000):
        tick = sched.wait_next()
        assert tick.k == k
        assert tick.deadline == k * PERIOD
        fake.t += 0.6 * PERIOD  # the tick's work
    assert tick.wake == pytest.approx(9_999 * PERIOD, abs=5e-6)
    stats = sched.stats()
    assert (stats.count, stats.overruns, stats.skipped) == (10_000, 0, 0)


def test_spin_phase_sleeps_until_deadline_minus_spin() -> None:
    fake = FakeTime(read_cost=1e-6)
    sched = fake.scheduler(start=0.0, spin_s=200e-6)
    sched.wait_next()
    fake.t = 0.1e-3  # work done at 0.1 ms
    reads_before = fake.reads
    tick = sched.wait_next()
    # one read to see the time, sleep to 0.8 ms, then spin reads to the 1 ms deadline
    assert fake.sleeps[-1] == pytest.approx(0.8e-3 - 0.1e-3 - 1e-6, abs=1e-12)
    assert fake.reads - reads_before == pytest.approx(200, abs=2)
    assert sched.spin_reads >= 199
    assert 0.0 <= tick.lateness_s <= 1e-6 + 1e-12


def test_no_spin_when_spin_s_is_zero() -> None:
    fake = FakeTime(read_cost=1e-9)
    sched = fake.scheduler(start=0.0, spin_s=0.0)
    sched.wait_next()
    sched.wait_next()
    assert sched.spin_reads == 0
    assert fake.sleeps == [pytest.approx(PERIOD, abs=1e-8)]


def test_overrun_of_3_5_periods_skips_missed_deadlines() -> None:
    fake = FakeTime()
    sched = fake.scheduler(start=0.0)
    assert sched.wait_next().k == 0
    fake.t += 3.5 * PERIOD  # work takes 3.5 periods
    tick = sched.wait_next()
    assert (tick.k, tick.overran, tick.skipped) == (4, True, 3)
    assert tick.deadline == 4 * PERIOD
    nxt = sched.wait_next()
    assert (nxt.k, nxt.overran, nxt.skipped) == (5, False, 0)
    stats = sched.stats()
    assert (stats.count, stats.overruns, stats.skipped) == (3, 1, 3)


def test_finish_exactly_on_deadline_is_not_an_overrun() -> None:
    fake = FakeTime(read_cost=1e-9)
    sched = fake.scheduler(start=0.0, spin_s=0.0)
    sched.wait_next()
    fake.t = PERIOD - fake.read_cost  # the next clock read returns the deadline exactly
    tick = sched.wait_next()
    assert (tick.k, tick.overran) == (1, False)
    assert tick.lateness_s == pytest.approx(0.0, abs=1e-8)


def test_threshold_runs_a_slightly_late_tick_instead_of_skipping() -> None:
    fake = FakeTime(read_cost=1e-9)
    sched = fake.scheduler(start=0.0, overrun_threshold_s=0.3 * PERIOD)
    sched.wait_next()
    fake.t = 1.2 * PERIOD
    tick = sched.wait_next()
    assert (tick.k, tick.overran, tick.skipped) == (1, False, 0)
    assert tick.lateness_s == pytest.approx(0.2 * PERIOD, abs=1e-8)
    fake.t = 2.5 * PERIOD
    tick = sched.wait_next()
    assert (tick.k, tick.overran, tick.skipped) == (3, True, 1)


def test_explicit_start_in_the_past_skips_without_overrun() -> None:
    fake = FakeTime(t=5.5 * PERIOD)
    sched = fake.scheduler(start=0.0)
    tick = sched.wait_next()
    assert (tick.k, tick.overran, tick.skipped) == (5, False, 5)
    assert tick.lateness_s == pytest.approx(0.5 * PERIOD, abs=1e-5)
    assert sched.wait_next().k == 6
    assert (sched.overruns, sched.skipped) == (0, 5)


def test_first_tick_slightly_after_start_is_not_skipped() -> None:
    fake = FakeTime(t=0.0)
    sched = fake.scheduler(start=0.0)
    tick = sched.wait_next()
    assert (tick.k, tick.overran, tick.skipped) == (0, False, 0)
    assert tick.lateness_s == pytest.approx(2e-6)  # two clock reads of 1 µs each


def test_stats_percentiles_in_microseconds() -> None:
    fake = FakeTime(read_cost=1e-9)
    sched = fake.scheduler(start=0.0, spin_s=0.0)
    # oversleep by k µs on tick k: latenesses 0..99 µs
    for k in range(100):
        fake.oversleep = k * 1e-6
        sched.wait_next()
    stats = sched.stats()
    assert stats.count == stats.samples == 100
    assert stats.p50_us == pytest.approx(49.5, abs=0.01)
    assert stats.p99_us == pytest.approx(98.01, abs=0.01)
    assert stats.max_us == pytest.approx(99.0, abs=0.01)


def test_stats_ring_buffer_is_bounded_but_max_covers_all() -> None:
    fake = FakeTime(read_cost=1e-9)
    sched = RealtimeScheduler(
        PERIOD, spin_s=0.0, clock=fake.clock, sleep=fake.sleep, start=0.0, max_samples=10
    )
    sched.wait_next()
    fake.oversleep = 500e-6
    sched.wait_next()
    fake.oversleep = 0.0
    for _ in range(20):
        sched.wait_next()
    stats = sched.stats()
    assert (stats.count, stats.samples) == (22, 10)
    assert stats.p99_us == pytest.approx(0.0, abs=0.01)
    assert stats.max_us == pytest.approx(500.0, abs=0.01)


def test_stats_before_first_tick() -> None:
    stats = FakeTime().scheduler().stats()
    assert stats.count == 0 and math.isnan(stats.p50_us) and math.isnan(stats.max_us)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"period_s": 0.0}, "period_s must be a finite value > 0 s, got 0.0"),
        ({"period_s": math.inf}, "period_s must be a finite value > 0 s, got inf"),
        ({"spin_s": -1e-6}, "spin_s must be a finite value >= 0 s, got -1e-06"),
        (
            {"overrun_threshold_s": 2e-3},
            "overrun_threshold_s must be in [0, period_s=0.001) s, got 0.002",
        ),
        ({"max_samples": 0}, "max_samples must be >= 1, got 0"),
    ],
    ids=["zero-period", "inf-period", "negative-spin", "threshold", "samples"],
)
def test_invalid_parameters(kwargs: dict[str, float], message: str) -> None:
    args: dict[str, float] = {"period_s": PERIOD, **kwargs}
    with pytest.raises(ValueError) as excinfo:
        RealtimeScheduler(**args)  # type: ignore[arg-type]
    assert str(excinfo.value) == message


def test_try_realtime_priority_rejects_bad_priority() -> None:
    with pytest.raises(ValueError, match=r"SCHED_FIFO priority must be in 1\.\.99, got 0"):
        try_realtime_priority(0)


def test_clock_doctests() -> None:
    assert doctest.testmod(steer_sil.harness.nodes.clock).failed == 0


def test_own_stalls_count_absence_not_slow_work_nor_planned_sleep() -> None:
    st = OwnStalls(0.001, pace=0.5)  # a 1 ms wall period at half speed
    wall, cpu = 100.0, 1.0
    assert st.wake(wall, cpu, 0.0) == 0.0
    for _ in range(50):  # on time: 0.2 ms of work, 0.8 ms of sleep
        wall += 0.001
        cpu += 0.0002
        assert st.wake(wall, cpu, 0.0008) == 0.0
    wall += 0.004  # 4 ms of its own work: the thread ran
    cpu += 0.004
    assert st.wake(wall, cpu, 0.0) == 0.0
    wall += 0.0012  # late by 0.4 periods: ordinary lateness, below the threshold
    cpu += 0.0002
    assert st.wake(wall, cpu, 0.0006) == 0.0
    start = wall
    wall += 0.030  # away 29 ms (0.2 ms ran, 0.8 ms meant sleep)
    cpu += 0.0002
    away = st.wake(wall, cpu, 0.0008)
    assert away == pytest.approx(0.029)
    assert st.count == 1 and st.warp_s == pytest.approx(0.0145)  # simulated s at pace 0.5
    assert st.warp_at(start) == 0.0 and st.warp_at(wall) == pytest.approx(0.0145)
    assert st.warp_at(wall - 0.029 + 0.010) == pytest.approx(0.005)  # inside: node time stood still
    assert st.to_dict() == {"count": 1, "total_s": pytest.approx(0.029),
                            "max_s": pytest.approx(0.029),
                            "spans": [[pytest.approx(wall - 0.029), wall]]}


def test_a_suspended_monitor_times_out_only_after_the_receivers_absence() -> None:
    mon = E2EMonitor("MotorCmd", cycle_s=0.001, timeout_cycles=3)
    assert mon.on_frame(0.100, 0, True).usable
    # the receiver was away 20 ms until 0.121 s: no timeout for its own absence
    mon.suspend(0.020, 0.121)
    assert not mon.check_timeout(0.1225)
    # a frame read now that had arrived before the absence does not undo it
    assert mon.on_frame(0.1005, 1, True).usable
    assert not mon.check_timeout(0.1235)
    # and the sender silent while the receiver runs: timed out 3 cycles (+ tolerance) on
    assert mon.check_timeout(0.1245)
    # an absence never moves the reference past the receiver's present
    mon2 = E2EMonitor("MotorCmd", cycle_s=0.001, timeout_cycles=3)
    mon2.on_frame(0.0, 0, True)
    mon2.suspend(1.0, 0.005)
    assert not mon2.check_timeout(0.008) and mon2.check_timeout(0.0091)


# ------------------------------------------------------------------ the work factor


def test_work_factor_reads_the_environment_and_names_a_bad_value() -> None:
    assert work_factor({}) == 1.0
    assert work_factor({WORK_FACTOR_ENV: " 2.5 "}) == 2.5
    for bad in ("abc", "0.5", "inf", "nan", "101"):
        with pytest.raises(ValueError, match=f"{WORK_FACTOR_ENV} must be a number from 1 to "
                           f"100 .*got '{bad}'"):
            work_factor({WORK_FACTOR_ENV: bad})


def test_work_stretch_spins_to_the_factor_of_the_measured_work() -> None:
    t = [10.0]

    def clock() -> float:  # each reading advances 50 us
        t[0] += 5e-5
        return t[0]

    stretch = WorkStretch(3.0, clock=clock)
    start = 10.0
    t[0] = 10.0 + 2e-4  # 0.2 ms of work (plus the reading's 50 us)
    end = stretch(start)
    assert end - start >= 3 * 2.5e-4 - 1e-12
    assert end - start < 3 * 2.5e-4 + 5e-5 + 1e-12  # stops at the first reading past it
    assert stretch.added_s == pytest.approx(end - start - 2.5e-4)
    plain = WorkStretch(1.0, clock=clock)
    before = t[0]
    assert plain(before) == pytest.approx(before + 5e-5) and plain.added_s == 0.0


def test_the_stretch_reads_the_clock_its_start_was_read_on() -> None:
    # a scheduler on a simulated clock: stretching against perf_counter would spin
    # until perf_counter reached three times the simulated start
    t = [5.0]

    def sim() -> float:
        t[0] += 1e-4
        return t[0]

    stretch = WorkStretch(3.0)  # constructed on perf_counter
    end = stretch(5.0, sim)
    assert 5.0 + 3e-4 - 1e-12 <= end < 5.0 + 4e-4 + 1e-12
    assert stretch.added_s == pytest.approx(end - 5.0 - 1e-4)


def test_a_realtime_loop_stretches_and_reports_the_factor(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(WORK_FACTOR_ENV, "3")
    loop = RealtimeLoop(1e-3, 0, 16)
    assert loop.stretch.factor == 3.0
    with loop as rt:
        fake = [0.0]

        def clock() -> float:
            fake[0] += 1e-4
            return fake[0]

        rt.sched = RealtimeScheduler(1e-3, spin_s=0.0, clock=clock)
        rt.stretch = WorkStretch(3.0, clock=clock)
        rt.end_tick(0.0)  # one reading: 0.1 ms of work, stretched to 0.3 ms
        assert rt.timing()["work_factor"] == 3.0
        assert rt.timing()["work_max_us"] == pytest.approx(300.0)
    monkeypatch.setenv(WORK_FACTOR_ENV, "x")
    with pytest.raises(ValueError, match=WORK_FACTOR_ENV):
        RealtimeLoop(1e-3, 0, 16)


def test_a_bad_work_factor_is_a_usage_error_before_the_run(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from steer_sil.harness.cli.main import main

    monkeypatch.setenv(WORK_FACTOR_ENV, "0")
    assert main(["run", "eps-standstill-sine", "--bus", "virtual", "--out",
                 str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {WORK_FACTOR_ENV} must be"), err
    assert not (tmp_path / "run").exists()

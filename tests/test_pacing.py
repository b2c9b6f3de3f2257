"""The pace ladder: gap checks, the trivial-sender baseline, the plant-alone baseline, the choice."""

from __future__ import annotations

import collections

import can
import pytest

from steer_sil.harness.timing.pacing import (
    PACE_LADDER,
    GapCheck,
    check_gaps,
    choose_pace,
    fastest_rate_hz,
    measure_baseline,
    measure_plant,
)
from steer_sil.harness.transport import open_bus


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.stalls: dict[int, float] = {}  # sleep call index -> extra time
        self.sleeps = 0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += max(0.0, dt) + self.stalls.get(self.sleeps, 0.0)
        self.sleeps += 1


class StampBus(can.BusABC):
    """Loops frames back, stamped with the fake clock (as a kernel stamps on receive)."""

    def __init__(self, clock: FakeClock) -> None:
        self.clock = clock
        self.queue: collections.deque[can.Message] = collections.deque()
        super().__init__(channel="stamp")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.queue.append(can.Message(timestamp=self.clock.t, arbitration_id=msg.arbitration_id,
                                      data=msg.data, is_extended_id=msg.is_extended_id))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.popleft() if self.queue else None), False


def test_check_gaps_follows_the_cycle_time_rule() -> None:
    c = check_gaps([0.0, 1e-3, 2e-3, 3.6e-3, 3.8e-3, 4.8e-3], 1e-3)
    assert (c.late, c.early, c.frames, c.gaps) == (1, 1, 6, 5)
    assert c.max_gap_s == pytest.approx(1.6e-3) and c.violation_pct == pytest.approx(40.0)
    assert not c.kept
    # a gap exactly at a limit is none (tolerance 0.5 us)
    ok = check_gaps([0.0, 1.5e-3, 2.0e-3], 1e-3)
    assert ok.violations == 0 and ok.kept
    assert not check_gaps([0.0, 1e-3], 1e-3, expected_frames=3).kept  # a frame lost
    assert not check_gaps([0.0], 1e-3).kept  # no gap: nothing shown
    with pytest.raises(ValueError, match="period_s must be a finite value > 0 s, got 0"):
        check_gaps([0.0, 1.0], 0)


def test_choose_pace_takes_the_largest_pace_kept() -> None:
    tried: list[float] = []

    def measure(pace: float) -> GapCheck:
        tried.append(pace)
        return check_gaps([0, 1, 2, 3] if pace <= 0.1 else [0, 1, 3], 1.0)

    c = choose_pace(measure, 1000.0)
    assert c.pace == 0.1 and tried == [1.0, 0.5, 0.2, 0.1]
    assert c.baseline() is c.trials[-1][1]
    assert "pace 0.1" in c.format() and c.to_dict()["trials"][0]["rate_hz"] == 1000.0
    none = choose_pace(lambda p: check_gaps([0, 1, 3], 1.0), 100.0, ladder=[0.5, 1.0])
    assert none.pace is None and [p for p, _ in none.trials] == [1.0, 0.5]
    assert none.baseline() is None and "no pace of the ladder" in none.format()
    assert PACE_LADDER == (1.0, 0.5, 0.2, 0.1, 0.05, 0.02)
    with pytest.raises(ValueError, match="at least one pace"):
        choose_pace(measure, 1.0, ladder=[])


def test_trivial_sender_baseline_sees_a_stall() -> None:
    clock = FakeClock()
    bus = StampBus(clock)
    kept = measure_baseline(bus, bus, 1000.0, 0.2, clock=clock, sleep=clock.sleep)
    assert kept.kept and kept.frames == kept.expected_frames == 200
    assert kept.max_gap_s == pytest.approx(1e-3)
    clock2 = FakeClock()
    clock2.stalls = {50: 2.2e-3}  # one sleep wakes 2.2 ms late
    bus2 = StampBus(clock2)
    stalled = measure_baseline(bus2, bus2, 1000.0, 0.2, clock=clock2, sleep=clock2.sleep)
    bus.shutdown()
    bus2.shutdown()
    # late once; as the nodes' scheduler, the missed deadlines are skipped, not bursted
    assert (stalled.late, stalled.early) == (1, 0) and not stalled.kept
    assert stalled.max_gap_s == pytest.approx(3.2e-3)


def test_fastest_rate_of_the_bundled_matrices() -> None:
    from steer_sil.harness import systems

    assert fastest_rate_hz(systems.codec_for(systems.get("eps"))) == 1000.0
    assert fastest_rate_hz(systems.codec_for(systems.get("tractor"))) == 100.0


@pytest.mark.realtime
@pytest.mark.parametrize("pace", [1.0, 0.5])
def test_plant_alone_sends_its_sensor_frames_at_the_paced_cycle(pace: float) -> None:
    with open_bus("virtual:pacing-plant") as tx, open_bus("virtual:pacing-plant") as rx:
        c = measure_plant(tx, rx, "eps-standstill-sine", pace, 0.3)
    assert c.period_s == pytest.approx(1e-3 / pace)
    assert c.expected_frames == c.frames > 100 * pace  # every TAS_Torque frame arrived
    assert c.work_p99_s is not None and c.work_p99_s > 0.0
    assert isinstance(c.overruns, int)


def test_doctests() -> None:
    import doctest

    import steer_sil.harness.timing.pacing

    assert doctest.testmod(steer_sil.harness.timing.pacing).failed == 0

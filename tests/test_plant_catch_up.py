"""A realtime plant that misses deadlines steps through them: its time stays on the clock.

The plant's realtime loop runs here on a simulated clock (the scheduler's clock and
sleep, and the node's time functions, all read one counter), so that an overrun of
5.5 periods at a chosen tick is exact and no wall time passes.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import can
import pytest

import steer_sil.harness.nodes.plant as plant_process
from steer_sil.harness import systems
from steer_sil.harness.nodes.clock import WORK_FACTOR_ENV, RealtimeLoop, RealtimeScheduler
from steer_sil.harness.nodes.node import Mode, StopFlag
from steer_sil.harness.nodes.plant import PlantNode
from steer_sil.harness.scenario.model import load_scenario


class _SimClock:
    """One counter for perf_counter, time, thread_time and sleep (s)."""

    def __init__(self) -> None:
        self.t = 1000.0
        self.slept = 0.0

    def perf_counter(self) -> float:
        self.t += 1e-6  # each reading costs a microsecond
        return self.t

    def sleep(self, d: float) -> None:
        d = max(0.0, d)
        self.t += d
        self.slept += d

    def time(self) -> float:
        return 1.7e9 + self.t

    def thread_time(self) -> float:
        return self.t - self.slept  # the thread ran whenever it did not sleep


def _run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, stall_at: int | None,
         stall_periods: float) -> tuple[PlantNode, list[can.Message]]:
    # the overrun here is exact on a simulated clock: no work factor stretches it
    monkeypatch.delenv(WORK_FACTOR_ENV, raising=False)
    clock = _SimClock()

    class Loop(RealtimeLoop):
        def __enter__(self) -> RealtimeLoop:
            super().__enter__()
            self.sched = RealtimeScheduler(self.period_s, spin_s=200e-6,
                                           clock=clock.perf_counter, sleep=clock.sleep)
            return self

    monkeypatch.setattr(plant_process, "RealtimeLoop", Loop)
    monkeypatch.setattr(plant_process, "time", clock)
    scen = load_scenario("eps-standstill-sine").with_values({"duration_s": 0.3})
    system = systems.get(scen.system)
    codec = systems.codec_for(system)
    with can.Bus(interface="virtual", channel="catch-up", receive_own_messages=False) as bus, \
            can.Bus(interface="virtual", channel="catch-up") as tap:
        node = PlantNode(bus, scen, Mode.REALTIME, tmp_path, StopFlag(), system=system,
                         codec=codec, clock=clock.perf_counter)
        steps = {"n": 0}
        step = node.core.step

        def slow_step(*a: Any, **kw: Any) -> Any:
            steps["n"] += 1
            if steps["n"] - 1 == stall_at:  # this tick's work takes stall_periods periods
                clock.t += stall_periods * node.dt_s
            return step(*a, **kw)

        monkeypatch.setattr(node.core, "step", slow_step)
        node.run()
        frames = []
        while (m := tap.recv(0)) is not None:
            frames.append(m)
    return node, frames


def test_a_plant_that_overran_steps_through_the_skipped_ticks(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    node, frames = _run(tmp_path, monkeypatch, stall_at=100, stall_periods=5.5)
    r = node.result
    n = 300
    # tick 100's work ended 5.5 periods late: deadlines 101..105 were skipped, their
    # ticks stepped at tick 106 (no frames), and the run still has all its ticks
    assert r.timing["skipped"] == 5 and r.catch_up_ticks == 5
    assert r.catch_up_s == pytest.approx([0.101, 0.102, 0.103, 0.104, 0.105])
    assert r.ticks == n and r.sim_time_s == pytest.approx(0.3)
    rows = list(csv.reader((tmp_path / "plant_truth.csv").open()))[1:]
    assert len(rows) == n
    walls = [float(row[0]) for row in rows]
    # every row on its tick's deadline (catch-up rows) or just after it (wake-ups)
    assert all(-2e-6 <= w - (walls[0] + k * 1e-3) < 0.5e-3 for k, w in enumerate(walls)), \
        [round((w - walls[0] - k * 1e-3) * 1e6) for k, w in enumerate(walls)]
    # the 1 ms torque frame is missing for the 5 skipped ticks only; the frames after the
    # overrun go out on the clock (each at its tick's deadline)
    codec = node.codec
    tas = [m for m in frames if m.arbitration_id == codec.frame_id("TAS_Torque")]
    assert len(tas) == n - 5 == r.frames_sent_by_message["TAS_Torque"]


def test_a_plant_on_time_steps_no_tick_late(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    node, frames = _run(tmp_path, monkeypatch, stall_at=None, stall_periods=0.0)
    assert node.result.catch_up_ticks == 0 and node.result.timing["skipped"] == 0
    assert node.result.catch_up_s == []
    assert node.result.ticks == 300
    tas = [m for m in frames if m.arbitration_id == node.codec.frame_id("TAS_Torque")]
    assert len(tas) == 300

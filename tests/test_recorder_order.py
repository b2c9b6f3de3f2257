"""The lockstep recorder logs each tick in its canonical order whatever order it hears.

Two senders' datagrams can reach the recorder's socket out of order: the plant's
frames of tick k delivered to the ECU, the ECU's answer sent and delivered to the
recorder, and only then the plant's frames delivered to the recorder (a host
stall in the middle of the kernel's multicast delivery). The log must not depend
on that: the plant's segment k, then the ECU's answer to k. Here a recorded
lockstep log is played into a fresh recorder with answers moved ahead of the
plant's segments, and the log it writes must be the original, byte for byte.
"""

from __future__ import annotations

import threading
from pathlib import Path

import can
import pytest

from steer_sil.harness import systems
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.nodes.node import Mode, StopFlag
from steer_sil.harness.nodes.plant_core import plant_outputs
from steer_sil.harness.nodes.recorder import Recorder
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import load_scenario
from steer_sil.harness.transport import open_bus


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("order")
    scen = load_scenario("eps-standstill-sine").with_values({"duration_s": 0.06})
    run_scenario(scen, bus="virtual", out_dir=out / "run", report=False)
    return out / "run" / "bus.log"


def _ticks(frames: list[can.Message], plant_ids: set[int], tick_id: int, ack_id: int
           ) -> list[tuple[list[can.Message], list[can.Message]]]:
    """The log cut into (plant segment, ECU answer) per tick, each ending with its marker."""
    out: list[tuple[list[can.Message], list[can.Message]]] = []
    plant: list[can.Message] = []
    ecu: list[can.Message] = []
    for m in frames:
        (plant if m.arbitration_id in plant_ids else ecu).append(m)
        if m.arbitration_id == ack_id:
            out.append((plant, ecu))
            plant, ecu = [], []
    assert not plant and not ecu, "the log does not end with an answer"
    assert all(p[-1].arbitration_id == tick_id for p, _ in out)
    return out


def _rerecord(tmp_path: Path, arrivals: list[can.Message], plant_ids: set[int],
              repeats: int = 0) -> bytes:
    codec = systems.codec_for(systems.get("eps"))
    stop = StopFlag()
    path = tmp_path / "bus.log"
    with open_bus("virtual:order") as rx, open_bus("virtual:order") as tx:
        rec = Recorder(rx, path, Mode.LOCKSTEP, stop, codec=codec, plant_ids=plant_ids,
                       quiet_s=0.05)
        th = threading.Thread(target=rec.run, name="recorder")
        th.start()
        for m in arrivals:
            tx.send(can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data),
                                is_extended_id=m.is_extended_id, is_fd=m.is_fd))
        stop.set("stop requested by the launcher")
        th.join(60.0)
    assert not th.is_alive()
    assert rec.result.missing_in_segments == 0 and rec.result.repeats == repeats
    return path.read_bytes()


def _split(recorded: Path) -> tuple[Codec, set[int], list[can.Message], list[can.Message]]:
    """The eps codec, the plant's ids, and the log without and with only ``SIL_Control``."""
    codec = systems.codec_for(systems.get("eps"))
    plant_ids = {codec.frame_id(n) for n in plant_outputs(systems.get("eps"), codec)} | {
        codec.frame_id("SIL_Tick"), codec.frame_id("SIL_Control")}
    frames = list(can.LogReader(str(recorded)))
    ctrl = codec.frame_id("SIL_Control")
    return (codec, plant_ids, [m for m in frames if m.arbitration_id != ctrl],
            [m for m in frames if m.arbitration_id == ctrl])


@pytest.mark.parametrize("how", ["answer-first", "marker-last", "in-order"])
def test_answers_heard_before_the_plant_segment_are_logged_after_it(
        tmp_path: Path, recorded: Path, how: str) -> None:
    codec, plant_ids, body, control = _split(recorded)
    ticks = _ticks(body, plant_ids, codec.frame_id("SIL_Tick"), codec.frame_id("SIL_Ack"))
    assert len(ticks) > 50
    arrivals: list[can.Message] = []
    for k, (plant, ecu) in enumerate(ticks):
        if how == "in-order" or k % 3:
            arrivals += plant + ecu
        elif how == "answer-first":  # the whole answer before the plant's segment
            arrivals += ecu + plant
        else:  # the plant's data frames, the answer, then the plant's marker
            arrivals += plant[:-1] + ecu + plant[-1:]
    logged = _rerecord(tmp_path, arrivals + control, plant_ids)
    assert logged == recorded.read_bytes()


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_frames_shuffled_and_repeated_on_the_way_are_logged_once_at_their_tick(
        tmp_path: Path, recorded: Path, seed: int) -> None:
    # every frame moved up to 5 places (across segments, markers included) and 5 %
    # sent again later: the recorder identifies each segment by its digest and
    # writes the original log, byte for byte
    import random

    codec, plant_ids, body, control = _split(recorded)
    rng = random.Random(seed)
    keyed = sorted(((i + rng.uniform(0, 5), m) for i, m in enumerate(body)),
                   key=lambda p: p[0])
    arrivals = [m for _, m in keyed]
    copies = [m for m in body if m.arbitration_id != codec.frame_id("SIL_Ack")
              and rng.random() < 0.05]
    for m in copies:
        arrivals.insert(rng.randrange(len(arrivals) // 2, len(arrivals)), m)
    assert arrivals != body and copies
    logged = _rerecord(tmp_path, arrivals + control, plant_ids, repeats=len(copies))
    assert logged == recorded.read_bytes()

"""The recorder's drain at the end of a run on a bus that other traffic keeps busy."""

from __future__ import annotations

import threading
from pathlib import Path

import can

from steer_sil.harness import systems
from steer_sil.harness.nodes.node import Mode, StopFlag
from steer_sil.harness.nodes.recorder import Recorder
from steer_sil.harness.transport import open_bus

FOREIGN = 0x6A5  # no id of the eps DBC


def _record(tmp_path: Path, channel: str, foreign_id: int, **kw: float) -> tuple[Recorder, int]:
    """Record while a sender keeps sending ``foreign_id`` until the recorder has ended."""
    codec = systems.codec_for(systems.get("eps"))
    stop = StopFlag()
    with open_bus(f"virtual:{channel}") as rx, open_bus(f"virtual:{channel}") as tx:
        rec = Recorder(rx, tmp_path / "bus.log", Mode.REALTIME, stop, codec=codec, **kw)
        th = threading.Thread(target=rec.run, name="recorder")
        th.start()
        tx.send(can.Message(arbitration_id=codec.frame_id("TAS_Torque"), data=bytes(4),
                            is_extended_id=False))
        stop.set("stop requested by the launcher")
        sent = 0
        while th.is_alive() and sent < 20_000:  # the other node does not stop
            tx.send(can.Message(arbitration_id=foreign_id, data=bytes(2), is_extended_id=False))
            sent += 1
            th.join(0.0005)
        th.join(5.0)
    assert not th.is_alive(), "the recorder kept draining a bus that never went quiet"
    return rec, sent


def test_background_traffic_does_not_keep_the_drain_going(tmp_path: Path) -> None:
    rec, sent = _record(tmp_path, "drain-foreign", FOREIGN, quiet_s=0.05, max_drain_s=60.0)
    assert rec.result.end_reason == "stop requested by the launcher"
    lines = (tmp_path / "bus.log").read_text().splitlines()
    assert any("0A0#" in line for line in lines)  # the run's frame
    assert sum(f"{FOREIGN:03X}#" in line for line in lines) > 0  # the others are logged too
    assert sent < 20_000


def test_the_drain_is_capped_when_the_system_ids_never_stop(tmp_path: Path) -> None:
    codec = systems.codec_for(systems.get("eps"))
    own = codec.frame_id("VGW_Vehicle")  # a DBC id: counts as the run's traffic
    rec, _ = _record(tmp_path, "drain-own", own, quiet_s=0.05, max_drain_s=0.3)
    # it ended (_record checks) although the run's own id never went quiet: the cap
    assert 0 < rec.result.drained_after_stop <= rec.result.frames_by_message["VGW_Vehicle"]

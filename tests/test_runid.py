"""A run hears only its own run (issue 19 item 5): the RunId of the SIL frames, foreign frames.

Two lockstep runs of one scenario on the same explicit udp_multicast group and
port, the second started 0.3 s after the first: neither is stopped by the
other's STOP, each ``bus.log`` is the one of a run alone (byte for byte, with the
same RunId), and each reports the other's ``SIL_*`` frames as foreign
(``foreign.log``, ``foreign_frames`` failed). Frames put on a virtual-bus run by
hand (ids no node sends, a sensor frame no segment takes, ``SIL_*`` frames of
another RunId, among them a STOP) are counted per kind, logged apart, fail the
criterion and change nothing else.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can
import pytest
from helpers import free_udp_port

from steer_sil.harness import systems
from steer_sil.harness.can.sil import SilControl, SilRequest, SilTick
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.transport import open_bus
from steer_sil.harness.transport.udp_multicast import DEFAULT_UDP_GROUP

SCENARIO = """
[scenario]
name = "runid"
system = "eps"
description = "run id test"
duration_s = {duration}

[driver]
kind = "sine"
amplitude_deg = 180.0
frequency_hz = 0.5
start_s = 0.1
fade_in_s = 0.1

[criteria]
hand_torque_in_calibration_range = false
torque_tracking_rms_max = 1.0
{extra}
"""

RESULTS = ("bus.log", "decoded_signals.csv", "plant_truth.csv")
RUN_A, RUN_B = 0x1A1A, 0x2B2B


def _scenario(tmp_path: Path, duration: float = 0.4, extra: str = "") -> Path:
    path = tmp_path / "runid.toml"
    path.write_text(SCENARIO.format(duration=duration, extra=extra), encoding="utf-8")
    return path


def _summary(run: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((run / "summary.json").read_text(encoding="utf-8"))
    return data


def _criteria(run: Path) -> dict[str, dict[str, Any]]:
    return {c["name"]: c for c in _summary(run)["criteria"]}


def _frames(path: Path) -> list[can.Message]:
    with can.LogReader(str(path)) as reader:
        return list(reader)


# ------------------------------------------------------------------ two runs, one bus


def _steer_sil() -> list[str]:
    exe = Path(sys.executable).with_name("steer-sil")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "steer_sil.harness.cli"]


def _cli_run(scen: Path, bus: str, out: Path, run_id: int) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*_steer_sil(), "run", str(scen), "--bus", bus, "--out", str(out),
         "--no-report", "--quiet", "--run-id", str(run_id), "--peer-timeout", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=scen.parent)


@pytest.mark.multiprocess
def test_two_runs_on_one_explicit_bus_hear_only_their_own(tmp_path: Path) -> None:
    scen = _scenario(tmp_path, 2.0)
    shared = f"udp_multicast:{DEFAULT_UDP_GROUP}:{free_udp_port()}"
    first = _cli_run(scen, shared, tmp_path / "a", RUN_A)
    time.sleep(0.3)
    second = _cli_run(scen, shared, tmp_path / "b", RUN_B)
    out_a, _ = first.communicate(timeout=600)
    out_b, _ = second.communicate(timeout=600)
    # the same scenario alone, each with its RunId, on buses of its own
    alone = {}
    for name, rid in (("a", RUN_A), ("b", RUN_B)):
        p = _cli_run(scen, f"udp_multicast:{DEFAULT_UDP_GROUP}:{free_udp_port()}",
                     tmp_path / f"alone-{name}", rid)
        alone[name] = p.communicate(timeout=600)[0]
        assert p.returncode == 0, alone[name]
    for name, rid, out, proc in (("a", RUN_A, out_a, first), ("b", RUN_B, out_b, second)):
        run = tmp_path / name
        crit = _criteria(run)
        failed = sorted(n for n, c in crit.items() if not c["passed"])
        assert failed == ["foreign_frames"], (name, failed, out)
        assert proc.returncode == 1, out
        plant = json.loads((run / "plant.json").read_text())
        assert plant["end_reason"] == "end of scenario" and plant["run_id"] == rid
        assert plant["foreign_sil_frames"] > 0  # it heard the other run and let it be
        for f in RESULTS:  # only its own frames, as alone
            assert (run / f).read_bytes() == (tmp_path / f"alone-{name}" / f).read_bytes(), \
                (name, f)
        rec = json.loads((run / "recorder.json").read_text())
        assert rec["run_id"] == rid
        assert rec["foreign_by_kind"].get("other_run", 0) > 0, rec["foreign_by_kind"]
        assert rec["foreign_frames"] == sum(rec["foreign_by_kind"].values()) \
            == crit["foreign_frames"]["value"] == len(_frames(run / "foreign.log"))
        other = RUN_B if rid == RUN_A else RUN_A
        codec = systems.codec_for(systems.get("eps"))
        sil = [codec.decode(m).frame for m in _frames(run / "foreign.log")
               if m.arbitration_id in (0x7F0, 0x7F1, 0x7F2, 0x7F3)]
        assert sil and {getattr(f, "run", None) for f in sil} == {other}
        # the first run's STOP came while the second still ran: it stopped nobody
        assert any(isinstance(f, SilControl) and f.command == 2 for f in sil) or name == "a"
        assert not (tmp_path / f"alone-{name}" / "foreign.log").exists()


# ------------------------------------------------------------------ frames put on by hand


class _Intruder(threading.Thread):
    """Puts foreign frames on a virtual bus once the run is at tick 50."""

    def __init__(self, channel: str, frames: list[can.Message]) -> None:
        super().__init__(name="intruder", daemon=True)
        self.bus = open_bus(f"virtual:{channel}")
        self.frames = frames
        self.sent = 0
        self.done = threading.Event()

    def run(self) -> None:
        codec = systems.codec_for(systems.get("eps"))
        try:
            while not self.done.is_set():
                m = self.bus.recv(0.05)
                if m is None or m.arbitration_id != 0x7F0:
                    continue
                tick = codec.decode(m).frame
                if isinstance(tick, SilTick) and tick.tick >= 50 and not self.sent:
                    for f in self.frames:
                        self.bus.send(f)
                        self.sent += 1
        finally:
            self.bus.shutdown()


def _foreign_frames() -> list[can.Message]:
    codec = systems.codec_for(systems.get("eps"))
    stray = codec.frame_id("TAS_Torque")
    return [
        can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF, data=b"\x03", is_extended_id=True),
        # a sensor frame of this run's id that no segment of this run takes
        can.Message(arbitration_id=stray, data=bytes([0xEE] * 8), is_extended_id=False),
        codec.encode(SilTick(tick=7, flags=1, count=0, gap=0, digest=0, run=RUN_B)),
        codec.encode(SilControl(command=2, reason=1, run=RUN_B)),
        codec.encode(SilRequest(after_tick=3, kind=1, run=RUN_B)),
    ]


def _intruded(tmp_path: Path, name: str, extra: str = "") -> Path:
    channel = f"runid-{name}"
    intruder = _Intruder(channel, _foreign_frames())
    intruder.start()
    try:
        out = run_scenario(_scenario(tmp_path, extra=extra), bus=f"virtual:{channel}",
                           out_dir=tmp_path / name, report=False, run_id=RUN_A)
    finally:
        intruder.done.set()
        intruder.join(5.0)
    assert intruder.sent == 6
    return out.run_dir


def test_foreign_frames_in_a_virtual_run_are_counted_logged_apart_and_fail(
        tmp_path: Path) -> None:
    alone = run_scenario(_scenario(tmp_path), bus="virtual:runid-alone",
                         out_dir=tmp_path / "alone", report=False, run_id=RUN_A)
    assert alone.status == 0, alone.summary["reason"]
    assert _criteria(alone.run_dir)["foreign_frames"]["value"] == 0
    assert not (alone.run_dir / "foreign.log").exists()
    run = _intruded(tmp_path, "intruded")
    crit = _criteria(run)
    assert sorted(n for n, c in crit.items() if not c["passed"]) == ["foreign_frames"]
    assert crit["foreign_frames"]["value"] == 6
    assert "other_run 3" in crit["foreign_frames"]["description"]
    rec = json.loads((run / "recorder.json").read_text())
    assert rec["foreign_by_kind"] == {"other_run": 3, "not_sent_here": 2, "unclaimed": 1}
    assert rec["foreign_by_message"] == {"<unknown>": 2, "SIL_Control": 1, "SIL_Request": 1,
                                         "SIL_Tick": 1, "TAS_Torque": 1}
    logged = sorted((m.arbitration_id, bytes(m.data)) for m in _frames(run / "foreign.log"))
    assert logged == sorted((m.arbitration_id, bytes(m.data)) for m in _foreign_frames())
    # the other run's STOP stopped nobody, and nothing else changed
    plant = json.loads((run / "plant.json").read_text())
    assert plant["end_reason"] == "end of scenario" and plant["foreign_sil_frames"] == 3
    ecu = json.loads((run / "ecu.json").read_text())
    assert ecu["foreign_sil_frames"] == 2  # the tick and the stop (it ignores requests)
    for f in RESULTS:
        assert (run / f).read_bytes() == (alone.run_dir / f).read_bytes(), f
    # a scenario that allows them passes
    allowed = _intruded(tmp_path, "allowed", "foreign_frames_max = 6")
    assert _summary(allowed)["passed"], _summary(allowed)["reason"]


def test_an_ecu_without_a_run_takes_the_first_ticks_and_ignores_other_runs() -> None:
    from steer_sil.harness.nodes.ecu import EcuNode
    from steer_sil.harness.nodes.node import Mode, StopFlag
    from steer_sil.harness.scenario.model import load_scenario

    codec = systems.codec_for(systems.get("eps"))
    bus, peer = open_bus("virtual:runid-ecu"), open_bus("virtual:runid-ecu")
    stop = StopFlag()
    node = EcuNode(bus, load_scenario("eps-standstill-sine"), Mode.LOCKSTEP, stop)
    th = threading.Thread(target=node.run, daemon=True)
    th.start()
    try:
        send = [codec.encode(SilTick(tick=0, flags=1, run=RUN_A)),  # adopted
                codec.encode(SilControl(command=2, run=RUN_B)),  # not ours: no stop
                codec.encode(SilTick(tick=1, flags=1, gap=1, run=RUN_B))]  # not ours
        for m in send:
            peer.send(m)
        acks = []
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and len(acks) < 1:
            m = peer.recv(0.1)
            if m is not None and m.arbitration_id == codec.frame_id("SIL_Ack"):
                acks.append(codec.decode(m).frame)
        time.sleep(0.3)
        assert th.is_alive()  # the other run's stop did not end it
        peer.send(codec.encode(SilControl(command=2, run=RUN_A)))
        th.join(10.0)
        assert not th.is_alive()
    finally:
        stop.set("test")
        th.join(5.0)
        bus.shutdown()
        peer.shutdown()
    assert [(a.tick, a.run) for a in acks] == [(0, RUN_A)]
    assert node.result.run_id == RUN_A and node.result.foreign_sil_frames == 2
    assert node.result.end_reason == "SIL_Control stop received"


def test_a_protocol_2_tick_is_read_by_replay_and_refused_by_the_nodes() -> None:
    from steer_sil.harness.nodes.lockstep import ProtocolVersionError, check_version
    from steer_sil.harness.replay.recording import _older_marker

    # protocol 2: TickIndex 5, flags ANSWER, version 2, count 3, gap 1, digest 0xCAFEF00D
    v2 = can.Message(arbitration_id=0x7F0, is_extended_id=False, is_fd=True,
                     data=(5).to_bytes(4, "little") + bytes([0x21, 3]) + (1).to_bytes(2, "little")
                     + (0xCAFEF00D).to_bytes(4, "little"))
    assert _older_marker(v2, True) == SilTick(tick=5, flags=1, count=3, gap=1,
                                              digest=0xCAFEF00D, version=2)
    with pytest.raises(ProtocolVersionError, match=r"^the plant speaks lockstep protocol 2 "
                       r"\(SIL_Tick of 12 bytes\); this steer-sil speaks protocol 3 "
                       r"\(SIL_Tick of 16 bytes, CAN FD\)"):
        check_version("SIL_Tick", v2, None, "the plant")

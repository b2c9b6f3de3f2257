"""An ECU in its own process, written from docs/protocol.md (issue 8 item 5).

``examples/external_ecu/ecu.py`` uses python-can and cantools only; these tests
start it beside ``steer-sil run SCENARIO --ecu external`` on a private
host-local multicast port, in lockstep (both start orders) and in realtime, and
check the doc's figures against the code.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from pace import realtime_pace

from steer_sil.harness import systems
from steer_sil.harness.can.sil import SIL_FRAMES
from steer_sil.harness.nodes import lockstep
from steer_sil.harness.nodes.plant_core import COMMAND_TIMEOUT_CYCLES
from steer_sil.harness.scenario.model import load_scenario, to_toml
from steer_sil.harness.transport import BusSpec

ROOT = Path(__file__).resolve().parents[1]
ECU_SCRIPT = ROOT / "examples" / "external_ecu" / "ecu.py"
PROTOCOL = ROOT / "docs" / "protocol.md"
RUN_ID = 0x2E17
"""The RunId of these runs (the ECU adopts it): two runs log byte-identical frames."""


def _steer_sil() -> list[str]:
    exe = Path(sys.executable).with_name("steer-sil")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "steer_sil.harness.cli"]


def _scenario(tmp_path: Path, duration_s: float) -> Path:
    scen = load_scenario("eps-standstill-sine").with_values({"duration_s": duration_s})
    path = tmp_path / "short.toml"
    path.write_text(to_toml(scen.data), encoding="utf-8")
    return path


def _start_ecu(bus: str, mode: str, tmp_path: Path,
               pace: float = 1.0, extra: tuple[str, ...] = ()) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, str(ECU_SCRIPT), "--bus", bus, "--mode", mode, "--dbc",
         str(ROOT / "dbc" / "eps.dbc"), "--start-timeout", "120", "--peer-timeout", "20",
         "--pace", repr(pace), *extra],
        stdout=subprocess.PIPE, stderr=(tmp_path / "ecu.stderr").open("w"), text=True,
        cwd=tmp_path)


def _wait_ready(proc: subprocess.Popen[str]) -> None:
    assert proc.stdout is not None
    line = proc.stdout.readline()  # '' at once if the script died
    assert line.strip() == "READY", f"external ECU did not start: {line!r}"


def _finish(*procs: subprocess.Popen[str], timeout: float = 180.0) -> list[int]:
    codes = []
    for p in procs:
        try:
            codes.append(p.wait(timeout))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            codes.append(-9)
        if p.stdout is not None:
            p.stdout.close()
    return codes


def _run(scen: Path, bus: str, out: Path, mode: str,
         pace: float = 1.0) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*_steer_sil(), "run", str(scen), "--ecu", "external", "--bus", bus, "--mode", mode,
         "--pace", repr(pace), "--out", str(out), "--no-report", "--quiet",
         "--peer-timeout", "20", "--run-id", str(RUN_ID)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=scen.parent)


def _criteria(summary: dict) -> dict:  # type: ignore[type-arg]
    return {c["name"]: c for c in summary["criteria"]}


@pytest.mark.multiprocess
@pytest.mark.parametrize("order", ["ecu-first", "plant-first"])
def test_external_ecu_in_lockstep(tmp_path: Path, udp_bus_spec: BusSpec, order: str) -> None:
    bus = str(udp_bus_spec)
    scen = _scenario(tmp_path, 1.5)
    out = tmp_path / "run"
    if order == "ecu-first":
        ecu = _start_ecu(bus, "lockstep", tmp_path)
        _wait_ready(ecu)
        run = _run(scen, bus, out, "lockstep")
    else:  # the plant is up and waits; the ECU comes later (WAITING / the plant's probe)
        run = _run(scen, bus, out, "lockstep")
        deadline = time.monotonic() + 60.0
        while not (out / "plant.stderr.log").exists() and time.monotonic() < deadline:
            run.poll()
            time.sleep(0.05)  # polling for a file, not letting simulated time pass
        ecu = _start_ecu(bus, "lockstep", tmp_path)
    rc_run, rc_ecu = _finish(run, ecu)
    summary = json.loads((out / "summary.json").read_text())
    assert rc_run == 0, summary["reason"]
    assert rc_ecu == 0, (tmp_path / "ecu.stderr").read_text()
    assert summary["ecu"] == "external"
    assert not (out / "ecu.json").exists()
    crit = _criteria(summary)
    for name in ("completed", "ecu_alive", "e2e_errors", "lost_frames", "recorder_complete",
                 "torque_tracking", "hand_torque_peak"):
        assert crit[name]["passed"], crit[name]
    # the ECU's frames judged from the answers the plant took: exact, none missing or extra
    assert crit["recorder_complete"]["value"] == 0
    assert crit["ecu_alive"]["value"] == 0  # every ANSWER tick answered, never n/a
    assert crit["e2e_errors"]["value"] == 0
    # the ECU answered every tick with its command and, every 10 ms, its status
    assert summary["frames"]["per_frame"]["ECU_MotorCmd"] == 1500
    assert summary["frames"]["per_frame"]["ECU_Status"] == 150
    assert summary["frames"]["per_frame"]["SIL_Ack"] == 1500


@pytest.mark.multiprocess
@pytest.mark.realtime
def test_external_ecu_in_realtime(tmp_path: Path, udp_bus_spec: BusSpec) -> None:
    """Realtime on a shared machine: the plant's criteria that do not hinge on load.

    Stated limit: at most 5 % of the 2000 command periods with an E2E error at
    the plant (command timeouts when the ECU process is not scheduled in time).
    Plant and ECU run at the pace this machine keeps (tests/pace.py).
    """
    bus = str(udp_bus_spec)
    pace = realtime_pace("eps", "udp_multicast").require()
    scen = _scenario(tmp_path, 2.0)
    out = tmp_path / "run"
    ecu = _start_ecu(bus, "realtime", tmp_path, pace)
    _wait_ready(ecu)
    run = _run(scen, bus, out, "realtime", pace)
    rc_run, rc_ecu = _finish(run, ecu)
    summary = json.loads((out / "summary.json").read_text())
    assert rc_run in (0, 1), summary.get("reason")
    assert rc_ecu == 0, (tmp_path / "ecu.stderr").read_text()
    assert summary["mode"] == "realtime" and summary["pace"] == pace
    crit = _criteria(summary)
    assert crit["completed"]["passed"], crit["completed"]
    assert crit["ecu_alive"]["passed"], crit["ecu_alive"]
    assert crit["recorder_complete"]["passed"], crit["recorder_complete"]
    assert crit["e2e_errors"]["value"] <= 100, crit["e2e_errors"]
    commands = summary["frames"]["per_frame"].get("ECU_MotorCmd", 0)
    assert commands >= 1800, f"{commands} commands in 2 s"
    states = [m.data[1] >> 4 for m in can.LogReader(str(out / "bus.log"))
              if m.arbitration_id == 0x98]
    assert 2 in states, "the ECU never reported ASSIST"
    assert "SIL_Ack" not in summary["frames"]["per_frame"]


def _external_lockstep(tmp_path: Path, bus: str, name: str, scen: Path,
                       extra: tuple[str, ...] = ()) -> Path:
    out = tmp_path / name
    ecu = _start_ecu(bus, "lockstep", tmp_path, extra=extra)
    _wait_ready(ecu)
    rc_run, rc_ecu = _finish(_run(scen, bus, out, "lockstep"), ecu)
    summary = json.loads((out / "summary.json").read_text())
    assert rc_run == 0, summary["reason"]
    assert rc_ecu == 0, (tmp_path / "ecu.stderr").read_text()
    return out


@pytest.mark.multiprocess
@pytest.mark.parametrize("what", ["answers", "acks"])
def test_an_external_ecu_that_loses_its_own_frames_gives_the_same_run(
        tmp_path: Path, udp_bus_spec: BusSpec, what: str) -> None:
    # the ECU loses 5 % of its answers' frames (acks kept), or of its acks (answers
    # kept): the plant must never take a late copy for a later answer, and the run
    # must be the loss-free one, byte for byte
    scen = _scenario(tmp_path, 1.0)
    bus = str(udp_bus_spec)
    clean = _external_lockstep(tmp_path, bus, "clean", scen)
    lossy = _external_lockstep(tmp_path, bus, "lossy", scen,
                               ("--drop", "0.05", "--seed", "11", "--drop-what", what))
    for name in ("bus.log", "decoded_signals.csv", "plant_truth.csv"):
        assert (lossy / name).read_bytes() == (clean / name).read_bytes(), name
    a, b = (json.loads((d / "summary.json").read_text()) for d in (clean, lossy))
    assert [(c["name"], c["value"]) for c in a["criteria"]] == \
        [(c["name"], c["value"]) for c in b["criteria"]]
    assert _criteria(b)["recorder_complete"]["passed"]
    assert b["frames"]["retransmissions"] > 0  # losses happened and were repaired


# ------------------------------------------------------------------ the document


def test_protocol_document_matches_the_code() -> None:
    text = PROTOCOL.read_text(encoding="utf-8")
    codec = systems.codec_for(systems.get("eps"))
    for spec in SIL_FRAMES:
        fid = codec.frame_id(spec.message)
        length = codec.matrix.message(spec.message).length
        row = f"| 0x{fid:03X} ({fid}) | `{spec.message}` | {length} |"
        assert row in text, row
    assert f"first\nafter {lockstep.WAITING_FIRST_S * 1000:g} ms of silence" in text
    assert f"up to every {lockstep.WAITING_MAX_S:g} s" in text
    assert f"more than {lockstep.CROSSING_S * 1000:g} ms before" in text
    assert f"default {lockstep.PEER_TIMEOUT_S:g} s" in text
    assert f"for {COMMAND_TIMEOUT_CYCLES + 0.5:g} command periods" in text
    assert re.search(r"TickFlags`: bit 0 `ANSWER`", text)
    assert lockstep.TICK_ANSWER == 1 and lockstep.TICK_END == 2
    assert (lockstep.REQUEST_FRAMES_MISSING, lockstep.REQUEST_WAITING) == (1, 2)
    assert lockstep.NO_TICK == 0xFFFFFFFF and "0xFFFFFFFF" in text

"""Input checks that name the fault: every supervised input × every input fault, each
with its own faulty log, replayed into a live realtime ``steer-sil ecu``.

For each system a drive is recorded once (a lockstep run: its bus log carries simulated
time). For every supervised input (EPS: TAS_Torque, INV_Rotor, VGW_Vehicle, INV_Status;
tractor: WAS_Angle, TGW_Vehicle, GUI_SetPoint) and every input fault (bad CRC, frozen
counter, counter jump, wrong length, timeout, out of range) ``steer-sil log mutate``
makes a faulty copy, ``steer-sil replay`` plays its sensor frames on a private
``udp_multicast`` port into a ``steer-sil ecu`` process running in realtime, and this
test records the ECU's frames (kernel receive time stamps). Asserted on those time
stamps, never on wall time: no DTC before the fault; the input's own DTC bit (the name
the system's diagnosis gives for that input and check, from ECU_Diag / AS_Diag) is set
within 3 cycles of the first faulty frame — the DTC frame that carries it may follow one
ECU cycle and one DTC-frame period later (the word is sent every 10 ms) — and the ECU is
in its safe state by then. TGW_Vehicle is reported only, by the autosteer's design (the
ground speed is not used by the loop): its DTC is set, the ECU stays operational.

This is also issue 10's check "a replay of a mutated log against a live steer-sil ecu in
realtime shows the DTCs and the safe state". Wall-clock limits are generous (a loaded
host); the realtime figures themselves come from the frames' stamps.
"""

from __future__ import annotations

import json
import math
import os
import threading
from pathlib import Path
from typing import Any

import can
import pytest
from helpers import free_udp_port
from hoststall import Witnesses
from pace import realtime_pace

from steer_sil.harness import systems
from steer_sil.harness.can.sil import SilControl
from steer_sil.harness.cli.main import main
from steer_sil.harness.faults.inject import diagnosis_of
from steer_sil.harness.faults.kinds import CHECK_OF_KIND
from steer_sil.harness.nodes import spawn
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import load_scenario
from steer_sil.harness.transport import open_bus
from steer_sil.harness.transport.io import recv_ready, send_frames
from steer_sil.harness.transport.udp_multicast import DEFAULT_UDP_GROUP

pytestmark = [pytest.mark.multiprocess, pytest.mark.realtime]

START_S, END_S = 0.45, 0.55
"""The fault window in the log, s from its first frame (TGW_Vehicle: see WINDOW)."""

SYSTEMS: dict[str, dict[str, Any]] = {
    "eps": {
        "scenario": "eps-standstill-sine",
        "values": {"duration_s": 0.9, "driver.start_s": 0.3, "driver.fade_in_s": 0.2,
                   "driver.amplitude_deg": 90.0, "driver.frequency_hz": 0.5,
                   "driver.max_hand_torque_Nm": 12.0},
        "nodes": ["TAS", "INV", "VGW"],
        "exclude": [],
        "signals": {"TAS_Torque": "HandTorque", "INV_Rotor": "RotorSpeed",
                    "VGW_Vehicle": "VehicleSpeed", "INV_Status": "InverterState"},
    },
    "tractor": {
        "scenario": "tractor-track",
        "values": {"duration_s": 1.3, "guidance.set_points": [],
                   "guidance.sine_start_s": 0.1, "guidance.sine_amplitude_deg": 8.0,
                   "guidance.sine_frequency_hz": 0.5},
        "nodes": ["WAS", "TGW", "SIL"],  # GUI_SetPoint is sent by the SIL (guidance) node
        "exclude": ["SIL_Tick", "SIL_Control"],
        "signals": {"WAS_Angle": "PotVoltage", "TGW_Vehicle": "GroundSpeed",
                    "GUI_SetPoint": "TargetAngle"},
    },
}
WINDOW = {"TGW_Vehicle": (0.45, 0.85)}
"""TGW_Vehicle is sent every 100 ms: its window holds four frames (a timeout needs 3.5)."""
FAULTS = ("crc", "freeze-counter", "counter-jump", "length", "drop", "out-of-range")
"""The input faults: bad CRC, frozen counter, counter jump, wrong length, timeout, range."""
PACE = 0.25
"""Simulated seconds per wall second of the ECU and the replay at most: a 1 ms input
timeout (3.5 ms) stays clear of the scheduling jitter of a loaded host (the checks are in
simulated time: the frames' stamps scaled by the pace); lower where this machine keeps
only a lower pace for the system (tests/pace.py)."""
AFTER_S = 0.15
"""How much of the log after the first faulty frame is played (TGW_Vehicle: 0.45 s)."""
CASES = [(system, name, fault) for system, spec in SYSTEMS.items()
         for name in spec["signals"] for fault in FAULTS]


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One recorded drive per system (lockstep, simulated time stamps from 0)."""
    out = {}
    for system, spec in SYSTEMS.items():
        run_dir = tmp_path_factory.mktemp(f"drive-{system}")
        scen = load_scenario(spec["scenario"]).with_values(spec["values"])
        r = run_scenario(scen, bus="virtual", out_dir=run_dir, report=False, overwrite=True)
        assert r.summary["e2e_errors"]["total"] == 0, r.summary["reason"]
        assert r.summary["metrics"]["dtc_ever"] == [], r.summary["metrics"]["dtc_ever"]
        out[system] = run_dir / "bus.log"
    return out


def _spec_text(system: str, message: str, fault: str) -> str:
    lo, hi = WINDOW.get(message, (START_S, END_S))
    if fault == "out-of-range":
        return f"out-of-range:{message}.{SYSTEMS[system]['signals'][message]}@{lo}-{hi}"
    arg = {"counter-jump": ":3", "length": ":3"}.get(fault, "")
    return f"{fault}:{message}@{lo}-{hi}{arg}"


class _Listener:
    """Every frame on the bus, with its receive time stamp, until stopped."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.frames: list[can.Message] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="listener", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is not None:
                self.frames.append(msg)
                self.frames.extend(recv_ready(self.bus))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)


@pytest.mark.parametrize(("system", "message", "fault"), CASES,
                         ids=[f"{s}-{m}-{f}" for s, m, f in CASES])
def test_each_input_fault_sets_its_own_dtc_and_the_safe_state_in_realtime(
        tmp_path: Path, drives: dict[str, Path], system: str, message: str,
        fault: str) -> None:
    spec = SYSTEMS[system]
    pace = min(PACE, realtime_pace(system, "udp_multicast").require())
    sy = systems.get(system)
    codec = systems.codec_for(sy)
    scen = load_scenario(spec["scenario"]).with_values(spec["values"])
    diag = diagnosis_of(sy, scen)
    assert diag is not None
    dtc = diag.inputs[message][CHECK_OF_KIND[fault]]
    bit = diag.bit(dtc)
    # the faulty copy of the drive
    faulty = tmp_path / "faulty.log"
    assert main(["log", "mutate", str(drives[system]), str(faulty), "--dbc", system,
                 "--fault", _spec_text(system, message, fault)]) == 0
    lo = WINDOW.get(message, (START_S, END_S))[0]
    original = list(can.LogReader(str(drives[system])))
    t_log0 = original[0].timestamp
    mid = codec.frame_id(message)
    first_bad = min(m.timestamp - t_log0 for m in original
                    if m.arbitration_id == mid and m.timestamp - t_log0 >= lo - 1e-9)
    # the ECU, live, realtime, on a private port; the ECU's frames recorded here
    bus_spec = f"udp_multicast:{DEFAULT_UDP_GROUP}:{free_udp_port()}"
    err = tmp_path / "ecu.stderr.log"
    # steer-sil ecu and steer-sil replay as node processes (forked from this one, which
    # has imported steer-sil already: harness/nodes/spawn.py)
    ecu_err = err.open("wb")
    ecu = spawn.start(
        ["ecu", "--scenario", spec["scenario"], "--bus", bus_spec, "--mode", "realtime",
         "--out", str(tmp_path / "ecu"), "--ready", "--lifeline", "--rt-priority", "50",
         "--pace", repr(pace)], ecu_err, dict(os.environ))
    bus = open_bus(bus_spec)
    listener = _Listener(bus)
    witnesses = Witnesses().__enter__()
    try:
        assert ecu.stdout is not None
        ready = ecu.stdout.readline().decode()
        assert ready.startswith("READY"), (ready, err.read_text())
        end = first_bad + (0.45 if message == "TGW_Vehicle" else AFTER_S)
        replay_err = tmp_path / "replay.stderr.log"
        with replay_err.open("wb") as fh:
            player = spawn.start(
                ["replay", str(faulty), "--bus", bus_spec, "--rate", repr(pace),
                 "--rt-priority", "50", "--end", f"{end:.3f}", "--dbc", system,
                 "--from-node", *spec["nodes"],
                 *(["--exclude-id", *spec["exclude"]] if spec["exclude"] else [])],
                fh, dict(os.environ))
        assert player.stdin is not None and player.stdout is not None
        player.stdin.close()
        replay_out = player.stdout.read().decode()
        player.stdout.close()
        assert player.wait(120) == 0, replay_err.read_text()
        send_frames(bus, [codec.encode(SilControl(command=2, reason=1))])
        assert ecu.wait(60) == 0, err.read_text()
    finally:
        witnesses.stop()
        listener.close()
        bus.shutdown()
        if ecu.poll() is None:
            ecu.kill()
            ecu.wait()
        for f in (ecu.stdin, ecu.stdout, ecu_err):
            if f is not None:
                f.close()
    # simulated time from the recorded stamps: the replay's first frame is the log's first
    # played frame (t = its log time), later stamps count at the pace
    frames = listener.frames
    played = {codec.frame_id(n) for n in codec.message_names
              if set(codec.matrix.message(n).senders) & set(spec["nodes"])
              and n not in spec["exclude"]}
    first = next(m for m in original if m.arbitration_id in played)
    t0 = next(m.timestamp for m in frames if m.arbitration_id == first.arbitration_id
              and bytes(m.data) == bytes(first.data))

    def sim(stamp: float) -> float:
        return (first.timestamp - t_log0) + (stamp - t0) * pace

    t_fault = first_bad
    words, states = [], []
    for m in frames:
        mc = codec.matrix.lookup(m)
        if mc is None or len(m.data) != mc.length:
            continue
        if mc.name == diag.dtc_message:
            words.append((sim(m.timestamp), int(mc.decode(bytes(m.data))[diag.dtc_signal])))
        elif mc.name == diag.state_message:
            states.append((sim(m.timestamp), int(mc.decode(bytes(m.data))[diag.state_signal])))
    assert words and states
    before = [(round(t, 4), hex(w)) for t, w in words if 0.05 < t < t_fault - 0.002]
    ecu_report = tmp_path / "ecu" / "ecu.json"
    stalls = json.loads(ecu_report.read_text()).get("own_stalls") if ecu_report.is_file() else None
    early = [x for x in before if int(x[1], 16)]
    # a host stall of 2.5 cycles of the fastest played input (wall) pauses it past its
    # timeout (3.5 cycles): the early DTC is right then, and the run says nothing
    fastest = min(codec.cycle_time_s(n) for n in codec.message_names
                  if codec.frame_id(n) in played)
    if not before or early:
        witnesses.explain(2.5 * fastest / pace, f"a DTC before the fault {early[:3]}")
    assert before and not early, (
        f"a DTC before the fault: {early[:5]}; the ECU's own stalls {stalls}; the replay: "
        f"{replay_out.strip()[-600:]}")
    t_dtc = next((t for t, w in words if t >= t_fault - 0.002 and w & bit), None)
    assert t_dtc is not None, f"{dtc} never set ({[hex(w) for _, w in words if w][:5]})"
    cycle = codec.cycle_time_s(message)
    ecu_cycle = codec.cycle_time_s(sy.command_message)
    dtc_period = codec.cycle_time_s(diag.dtc_message)
    latency = t_dtc - t_fault
    bound = 3 * cycle + ecu_cycle + dtc_period + 0.004  # + 4 ms: the replay's lateness
    if latency > bound:
        witnesses.explain(0.004 / pace, f"{dtc} {latency * 1e3:.1f} ms after the fault")
    assert latency <= bound, (f"{dtc} {latency * 1e3:.1f} ms after the first faulty frame, "
                              f"bound {bound * 1e3:.1f} ms ({latency / cycle:.2f} cycles)")
    # the states while the log was still played: after its end every input goes silent
    # and times out (the stop follows the replay's exit, late on a loaded host)
    safe = [t for t, st in states
            if t_fault - 0.002 <= t <= end and st in diag.safe_states]
    if message in diag.report_only:
        assert not safe, "a report-only input put the ECU into its safe state"
    else:
        assert safe and safe[0] <= t_dtc + dtc_period + 0.002, (safe[:1], t_dtc)
    assert not math.isnan(latency)

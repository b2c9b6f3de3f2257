"""Harness: scenarios, lockstep determinism, loss recovery, multi-process runs, signals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from hoststall import Witnesses
from pace import realtime_pace

from steer_sil.harness.cli.main import main
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import ScenarioError, load_scenario

BASE = """
[scenario]
name = "{name}"
system = "eps"
description = "test"
duration_s = {duration}

[driver]
kind = "sine"
amplitude_deg = 180.0
frequency_hz = 0.25
start_s = 0.3
fade_in_s = 0.3

[criteria]
hand_torque_in_calibration_range = false
"""


KILL_ECU = '\n[[faults]]\nkind = "kill"\ntarget = "ECU"\nstart_s = {t}\n'
"""The ECU process killed at ``t`` (the old ``[faults] ecu_kill_at_s``)."""


def _scenario(tmp_path: Path, name: str = "t", duration: float = 1.0, extra: str = "") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(BASE.format(name=name, duration=duration) + extra, encoding="utf-8")
    return path


# -- scenario files ------------------------------------------------------------------


def test_bundled_scenario_loads() -> None:
    from steer_sil.harness.systems.eps.system import DriverSpec, PlantSpec

    s = load_scenario("eps-standstill-sine")
    assert s.duration_s == 10.0
    driver = s.section("driver", DriverSpec)
    assert abs(driver.amplitude_deg) >= 180.0
    assert 0.2 <= driver.frequency_hz <= 0.5
    assert s.section("plant", PlantSpec).vehicle_speed_kph == 0.0


def test_unknown_key_is_one_line_error(tmp_path: Path) -> None:
    p = _scenario(tmp_path, extra="\n[plant]\nsubstep = 4\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert str(e.value) == (
        f"{p}: unknown key plant.substep; expected one of substeps, vehicle_speed_kph"
    )


def test_bad_value_is_one_line_error(tmp_path: Path) -> None:
    p = _scenario(tmp_path, extra="\n[plant]\nvehicle_speed_kph = \"fast\"\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert str(e.value) == f"{p}: plant.vehicle_speed_kph must be float, got 'fast'"


def test_cli_config_error_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "no-such-scenario", "--bus", "virtual"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    from steer_sil.harness.scenario.model import bundled_scenarios

    names = ", ".join(sorted(bundled_scenarios()))
    assert err == [
        f"error: unknown scenario 'no-such-scenario'; expected a bundled name ({names}) "
        "or a path to a .toml file"
    ]
    p = _scenario(tmp_path, extra=KILL_ECU.format(t=99.0))
    assert main(["run", str(p), "--bus", "virtual"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"error: {p}: faults.0.start_s must be inside the run [0, 1) s, got 99.0"
    )


def test_cli_bad_bus_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["run", "eps-standstill-sine", "--bus", "carrier-pigeon"])
    assert e.value.code == 2
    assert "carrier-pigeon" in capsys.readouterr().err


def test_scenarios_lists_bundled(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    assert "eps-standstill-sine" in capsys.readouterr().out


# -- lockstep, in process (virtual bus) -----------------------------------------------


def _files(run_dir: Path) -> dict[str, bytes]:
    return {n: (run_dir / n).read_bytes() for n in ("decoded_signals.csv", "plant_truth.csv")}


def test_lockstep_virtual_is_deterministic_and_writes_the_run_folder(tmp_path: Path) -> None:
    scen = _scenario(tmp_path, duration=1.2)
    a = run_scenario(scen, bus="virtual", mode=Mode.LOCKSTEP, out_dir=tmp_path / "a",
                     run_id=0x0A0B)
    b = run_scenario(scen, bus="virtual", mode=Mode.LOCKSTEP, out_dir=tmp_path / "b",
                     report=False, run_id=0x0A0B)
    for name in ("bus.log", "decoded_signals.csv", "plant_truth.csv", "summary.json",
                 "report.png", "scenario.toml"):
        assert (a.run_dir / name).is_file(), name
    assert _files(a.run_dir) == _files(b.run_dir)
    assert (a.run_dir / "bus.log").read_bytes() == (b.run_dir / "bus.log").read_bytes()
    # another RunId: the same simulation; the log differs in the RunId of SIL_* frames only
    c = run_scenario(scen, bus="virtual", mode=Mode.LOCKSTEP, out_dir=tmp_path / "c",
                     report=False, run_id=0x0C0D)
    assert _files(c.run_dir) == _files(a.run_dir)
    la, lc = ((r / "bus.log").read_text().splitlines() for r in (a.run_dir, c.run_dir))
    differ = {x.split()[2].split("#")[0] for x, y in zip(la, lc, strict=True) if x != y}
    assert differ == {"7F0", "7F1", "7F2"}, differ
    s = json.loads((a.run_dir / "summary.json").read_text())
    assert s["mode"] == "lockstep" and s["sim_time_s"] == pytest.approx(1.2)
    assert s["realtime_factor"] > 0
    assert s["e2e_errors"]["total"] == 0
    assert s["frames"]["per_frame"]["ECU_MotorCmd"] == 1200
    assert s["frames"]["per_frame"]["TAS_Torque"] == 1200
    assert s["frames"]["per_frame"]["ECU_Status"] == 120
    assert s["metrics"]["torque_tracking"]["samples"] > 50
    assert a.status == 0, s["reason"]
    # the log is a python-can log with simulated time stamps
    stamps = [m.timestamp for m in can.LogReader(str(a.run_dir / "bus.log"))]
    assert stamps[0] == 0.0 and stamps[-1] == pytest.approx(1.199)


def test_lost_frame_is_recovered_without_changing_the_result(tmp_path: Path) -> None:
    """A dropped sensor frame is detected, retransmitted, counted — same results."""
    clean = run_scenario(_scenario(tmp_path, "clean", 0.8), bus="virtual",
                         out_dir=tmp_path / "clean", report=False)
    lossy_scen = _scenario(  # one transmission lost on the way (the old drop_frame)
        tmp_path, "lossy", 0.8, '\n[[faults]]\nkind = "loss"\ntarget = "TAS_Torque"\n'
        'start_s = 0.5\nframes = 1\ndtc = ""\n'
    )
    lossy = run_scenario(lossy_scen, bus="virtual", out_dir=tmp_path / "lossy", report=False)
    f = lossy.summary["frames"]
    assert f["retransmissions"] == 1
    assert f["losses_recovered"] == 1
    assert lossy.summary["e2e_errors"]["total"] == 0
    assert lossy.status == clean.status
    assert (clean.run_dir / "plant_truth.csv").read_bytes() == (
        lossy.run_dir / "plant_truth.csv"
    ).read_bytes()


# -- multi-process over udp_multicast -------------------------------------------------


@pytest.mark.multiprocess
def test_lockstep_two_processes_udp_multicast_deterministic(tmp_path: Path) -> None:
    scen = _scenario(tmp_path, duration=1.5)
    a = run_scenario(scen, bus="udp_multicast", out_dir=tmp_path / "a", report=False)
    b = run_scenario(scen, bus="udp_multicast", out_dir=tmp_path / "b", report=False)
    assert a.summary["processes"]["kind"] == "processes"
    assert a.summary["processes"]["exit_status"] == {"plant": 0, "ecu": 0, "recorder": 0}
    assert a.status == 0, a.summary["reason"]
    assert _files(a.run_dir) == _files(b.run_dir)
    assert a.summary["bus"].startswith("udp_multicast:239.")


@pytest.mark.multiprocess
@pytest.mark.parametrize("mode", [Mode.LOCKSTEP, pytest.param(Mode.REALTIME,
                                                                marks=pytest.mark.realtime)],
                         ids=["lockstep", "realtime"])
def test_killed_ecu_turns_the_inverter_off_and_fails_the_run(tmp_path: Path, mode: Mode) -> None:
    scen = _scenario(tmp_path, duration=1.5, extra=KILL_ECU.format(t=0.8))
    # realtime: at the pace this machine keeps (tests/pace.py); judged in simulated time
    pace = realtime_pace("eps", "udp_multicast").require() if mode is Mode.REALTIME else 1.0
    with Witnesses() as witnesses:
        out = run_scenario(scen, bus="udp_multicast", mode=mode, out_dir=tmp_path / "k",
                           report=False, pace=pace)
    s = out.summary
    assert out.status == 1
    assert s["processes"]["exit_status"]["ecu"] == -signal.SIGKILL
    assert "ECU lost" in s["reason"] and "SIGKILL" in s["reason"]
    # the first switch-off after the kill (a slow ECU may have timed out before)
    off = next((t for t in s["nodes"]["plant"]["inverter_off_s"] if t > 0.8), None)
    if mode is Mode.REALTIME and not (off is not None and 0.8 < off < 0.8 + 0.02):
        witnesses.explain(3e-3 / pace, f"inverter off at {off} s")  # 3 cycles of silence
    assert off is not None and 0.8 < off < 0.8 + 0.02  # 3 missed 1 ms cycles + tolerance
    assert s["nodes"]["plant"]["ticks"] == 1500  # the plant carried on to the end
    truth = (out.run_dir / "plant_truth.csv").read_text().splitlines()
    head = truth[0].split(",")
    last = truth[-1].split(",")
    assert float(last[head.index("air_gap_torque_Nm")]) == 0.0  # inverter off
    assert float(last[head.index("inverter_state")]) == 0.0
    # manual steering through the mechanical path: the rack still follows the wheel
    rack = [float(r.split(",")[head.index("rack_position_m")]) for r in truth[1:]]
    span = max(rack[1000:]) - min(rack[1000:])
    if mode is Mode.REALTIME and span <= 1e-3:
        # the physics is judged in lockstep; in realtime a plant that was late by an
        # input timeout before the kill took the assist away (a DTC, then TAS_RANGE
        # from the driver's unassisted torque at standstill): the rack stands in
        # the tyre's friction. Only a host stall may explain that.
        lost = _ecu_faults_before(out.run_dir / "bus.log", 0.8)
        if lost:
            witnesses.explain(3.5e-3 / pace,
                              f"the ECU left assist before the kill ({lost[:3]})")
    assert span > 1e-3, span


def _ecu_faults_before(log: Path, t_end: float) -> list[tuple[float, int]]:
    """(plant time, DTC word) of every ECU_Status frame in RAMP_DOWN/FAULT before t_end."""
    from steer_sil.harness import systems

    codec = systems.codec_for(systems.get("eps"))
    status = codec.matrix.message("ECU_Status")
    tas, sid = codec.frame_id("TAS_Torque"), codec.frame_id("ECU_Status")
    frames = list(can.LogReader(str(log)))
    t0 = next(m.timestamp for m in frames if m.arbitration_id == tas)
    out = []
    for m in frames:
        if m.arbitration_id == sid and 0.0 <= m.timestamp - t0 < t_end:
            d = status.decode(bytes(m.data))
            if int(d["EcuState"]) in (3, 4):  # RAMP_DOWN, FAULT
                out.append((round(m.timestamp - t0, 4), int(d["DTC"])))
    return out


@pytest.mark.multiprocess
def test_sigterm_stops_the_run_reaps_children_and_keeps_logs(tmp_path: Path) -> None:
    scen = _scenario(tmp_path, duration=60.0)
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "steer_sil.harness.cli", "run", str(scen), "--bus", "udp_multicast",
         "--out", str(out), "--no-report"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    try:
        truth = out / "plant_truth.csv"
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:  # wait for the event: the plant is stepping
            if truth.is_file() and truth.stat().st_size > 50_000:
                break
            if proc.poll() is not None:
                pytest.fail(f"run ended early: {proc.communicate()}")
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr.decode()
    s = json.loads((out / "summary.json").read_text())
    assert s["reason"].startswith("interrupted (SIGTERM)")
    assert all(rc is not None for rc in s["processes"]["exit_status"].values())
    frames = list(can.LogReader(str(out / "bus.log")))
    assert len(frames) > 1000
    for name in ("plant.json", "ecu.json", "recorder.json"):
        assert json.loads((out / name).read_text())
    # no process of this run is left
    leftovers = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes()
            except OSError:
                continue
            if str(out).encode() in cmd and int(d.name) != os.getpid():
                leftovers.append(d.name)
    assert leftovers == []


@pytest.mark.parametrize(
    ("key", "value", "text"),
    [("driver.t_theta_s", -1.0, "PreviewDriverParams.t_theta_s must be in (0, 2] s, got -1.0"),
     ("driver.preview_distance_m", 0.0,
      "PreviewDriverParams.preview_distance_m must be in (0, 200] m, got 0.0"),
     ("driver.speed_gain_Nm_s_m", -5.0,
      "CarParams.speed_gain_Nm_s_m must be a finite value >= 0, got -5.0")],
)
def test_preview_driver_gains_are_checked_at_load(key: str, value: float, text: str) -> None:
    with pytest.raises(ScenarioError) as e:
        load_scenario("eps-iso-lane-change").with_values({key: value})
    assert str(e.value) == f"<bundled>/eps-iso-lane-change.toml: [driver] {text}"

"""Faults on the bus (``[[faults]]``): every kind in a scenario that passes, the reaction
checks, lockstep determinism, the loader's errors, and the kills of ECU and recorder."""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import Any

import can
import pytest
from hoststall import Witnesses, node_absences
from pace import realtime_pace

from steer_sil.harness import systems
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.nodes.plant_core import MAX_LISTED_TIMES
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import Scenario, ScenarioError, load_scenario

#: EPS standstill sine, short: ASSIST from 0.2 s, the wheel moving from 0.3 s; a driver who
#: gives up at 12 N·m (so that a lost assist does not drive the hand torque out of the
#: calibration range); criteria that a run with faults can meet.
EPS_BASE = {
    "duration_s": 1.2, "driver.start_s": 0.3, "driver.fade_in_s": 0.2,
    "driver.amplitude_deg": 90.0, "driver.frequency_hz": 0.5, "driver.max_hand_torque_Nm": 12.0,
    "criteria.e2e_errors_max": 100_000, "criteria.torque_tracking_rms_max": 1.0,
    "criteria.hand_torque_in_calibration_range": False,
}
#: Tractor in closed loop following a ±8° sine at 0.5 Hz from 0.1 s (its tracking
#: criterion can be met by a run with faults; a set-point step's settling could not).
TRACTOR_BASE = {
    "duration_s": 1.2, "guidance.set_points": [], "guidance.sine_start_s": 0.1,
    "guidance.sine_amplitude_deg": 8.0, "guidance.sine_frequency_hz": 0.5,
    "criteria.e2e_errors_max": 100_000, "criteria.tracking_rms_max_deg": 100.0,
}


#: The base scenario of each system the tests inject faults into.
BASES: dict[str, tuple[dict[str, Any], str]] = {
    "eps": (EPS_BASE, "eps-standstill-sine"), "tractor": (TRACTOR_BASE, "tractor-track")}


def scenario(system: str, *faults: dict[str, Any], **values: Any) -> Scenario:
    """The base scenario of ``system`` with these ``[[faults]]`` and overrides."""
    base, name = BASES[system]
    over: dict[str, Any] = {**base, **values}
    over.update({f"faults.{i}": dict(f) for i, f in enumerate(faults)})
    return load_scenario(name).with_values(over)


def run(tmp: Path, scen: Scenario, *, bus: str = "virtual", mode: Mode = Mode.LOCKSTEP,
        name: str = "run", pace: float = 1.0, run_id: int | None = None,
        ) -> tuple[int, dict[str, Any]]:
    out = run_scenario(scen, bus=bus, mode=mode, out_dir=tmp / name, report=False, pace=pace,
                       run_id=run_id)
    return out.status, out.summary


def fault_entry(summary: dict[str, Any], i: int = 0) -> dict[str, Any]:
    entry: dict[str, Any] = summary["faults"][i]
    return entry


def crit(summary: dict[str, Any], name: str) -> dict[str, Any]:
    found: dict[str, Any] = next(c for c in summary["criteria"] if c["name"] == name)
    return found


W = {"start_s": 0.4, "end_s": 0.45}
#: id, system, fault, expected DTC, max latency (cycles), recovered
CASES: list[tuple[str, str, dict[str, Any], str, int, bool | None]] = [
    ("drop", "eps", {"kind": "drop", "target": "TAS_Torque", **W}, "TAS_TIMEOUT", 3, True),
    ("drop-one", "eps", {"kind": "drop", "target": "TAS_Torque", "start_s": 0.4, "frames": 1},
     "TAS_COUNTER", 1, True),
    ("delay", "eps", {"kind": "delay", "target": "TAS_Torque", "delay_ms": 5.0, **W},
     "TAS_TIMEOUT", 3, True),
    ("crc", "eps", {"kind": "crc", "target": "INV_Rotor", **W}, "ROTOR_CRC", 1, True),
    ("freeze-counter", "eps", {"kind": "freeze-counter", "target": "VGW_Vehicle",
                               "start_s": 0.4, "end_s": 0.5}, "VEHICLE_REPEATED", 3, True),
    ("counter-jump", "eps", {"kind": "counter-jump", "target": "INV_Status", "jump": 3,
                             "start_s": 0.4, "end_s": 0.5}, "INV_STATUS_COUNTER", 1, True),
    ("repeat", "eps", {"kind": "repeat", "target": "TAS_Torque", **W}, "TAS_REPEATED", 3,
     True),
    # a plausible speed that the steering-wheel rate contradicts (a sensor stuck at 0 while
    # the driver, unassisted, stalls the wheel is consistent with it: caught later)
    ("stuck", "eps", {"kind": "stuck", "target": "INV_Rotor.RotorSpeed", "value": 300.0,
                      "start_s": 0.5, "end_s": 0.9}, "ROTOR_PLAUSIBILITY", 3, None),
    ("offset", "eps", {"kind": "offset", "target": "TAS_Torque.HandTorque", "value": 30.0,
                       "dtc": "TAS_RANGE", **W}, "TAS_RANGE", 1, True),
    ("scale", "eps", {"kind": "scale", "target": "INV_Rotor.RotorSpeed", "factor": 1000.0,
                      "dtc": "ROTOR_RANGE", **W}, "ROTOR_RANGE", 1, True),
    ("out-of-range", "eps", {"kind": "out-of-range", "target": "VGW_Vehicle.VehicleSpeed",
                             "start_s": 0.4, "end_s": 0.5}, "VEHICLE_RANGE", 1, True),
    ("out-of-range-state", "eps", {"kind": "out-of-range", "target": "INV_Status.InverterState",
                                   "start_s": 0.4, "end_s": 0.5}, "INVERTER_FAULT", 1, True),
    ("length", "eps", {"kind": "length", "target": "TAS_Torque", "length": 3, **W},
     "TAS_LENGTH", 1, True),
    ("babble", "eps", {"kind": "babble", "target": "TAS_Torque", **W}, "TAS_CRC", 1, True),
    ("kill-sensor-node", "eps", {"kind": "kill", "target": "TAS", **W}, "TAS_TIMEOUT", 3, True),
    ("command-crc", "eps", {"kind": "crc", "target": "ECU_MotorCmd", **W}, "INVERTER_FAULT", 3,
     True),
    ("tractor-crc", "tractor", {"kind": "crc", "target": "WAS_Angle", "start_s": 0.4,
                                "end_s": 0.5}, "WAS_CRC", 1, True),
    ("tractor-drop", "tractor", {"kind": "drop", "target": "GUI_SetPoint", "start_s": 0.4,
                                 "end_s": 0.5}, "SET_POINT_TIMEOUT", 3, True),
    ("tractor-out-of-range", "tractor", {"kind": "out-of-range", "target": "WAS_Angle.PotVoltage",
                                         "start_s": 0.4, "end_s": 0.5}, "WAS_VOLTS_HIGH", 1,
     True),
]


@pytest.mark.parametrize(("system", "fault", "dtc", "cycles", "recovered"),
                         [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_every_fault_kind_is_detected_and_the_scenario_passes(
    tmp_path: Path, system: str, fault: dict[str, Any], dtc: str, cycles: int,
    recovered: bool | None,
) -> None:
    f = {"within_cycles": cycles, "safe_state_within_cycles": cycles, **fault}
    status, s = run(tmp_path, scenario(system, f))
    e = fault_entry(s)
    assert status == 0, (s["reason"], crit(s, "fault_0"))
    assert e["dtc"] == dtc and e["detected"] and e["safe_state"] and e["applied"] > 0
    assert e["detection_latency_cycles"] <= cycles
    assert e["recovered"] is recovered, e
    assert crit(s, "fault_0")["passed"] and crit(s, "recorder_complete")["passed"]


def test_recovery_after_the_calibrated_good_frames(tmp_path: Path) -> None:
    """TAS_Torque: 50 good frames (recovery_frames) clear the DTC, then ASSIST resumes."""
    f = {"kind": "crc", "target": "TAS_Torque", "recover_after_frames": 50, **W}
    status, s = run(tmp_path, scenario("eps", f))
    e = fault_entry(s)
    assert status == 0 and e["recovered"] and 0.49 <= e["recovered_at_s"] <= 0.52
    # anti test: a recovery expected after 10 frames is broken
    status, s = run(tmp_path, scenario("eps", {**f, "recover_after_frames": 10}), name="b")
    assert status == 1 and "cleared" in crit(s, "fault_0")["note"]


def test_a_fault_that_raises_no_dtc_fails_its_criterion(tmp_path: Path) -> None:
    """Anti test: an offset that stays inside the ranges is invisible to the ECU."""
    f = {"kind": "offset", "target": "TAS_Torque.HandTorque", "value": 0.5, "dtc": "TAS_RANGE",
         "within_cycles": 3, **W}
    status, s = run(tmp_path, scenario("eps", f))
    assert status == 1 and not fault_entry(s)["detected"]
    assert crit(s, "fault_0")["note"] == "TAS_RANGE never set"


def test_a_latency_beyond_the_limit_fails(tmp_path: Path) -> None:
    f = {"kind": "drop", "target": "VGW_Vehicle", "start_s": 0.4, "end_s": 0.5,
         "within_cycles": 1}
    status, s = run(tmp_path, scenario("eps", f))
    e = fault_entry(s)
    assert status == 1 and e["detected"] and e["detection_latency_cycles"] > 1
    assert crit(s, "fault_0")["note"].startswith("VEHICLE_TIMEOUT after ")


def test_a_fault_outside_any_frame_never_acts_and_fails(tmp_path: Path) -> None:
    # VGW_Vehicle is sent every 10 ms: the window [0.401, 0.405) holds none of its frames
    f = {"kind": "crc", "target": "VGW_Vehicle", "start_s": 0.401, "end_s": 0.405}
    status, s = run(tmp_path, scenario("eps", f))
    assert status == 1 and fault_entry(s)["applied"] == 0
    assert "never acted" in crit(s, "fault_0")["note"]


def test_a_lost_transmission_is_sent_again_in_lockstep(tmp_path: Path) -> None:
    """``loss`` (the former drop_frame): the protocol recovers it, the ECU sees nothing."""
    f = {"kind": "loss", "target": "TAS_Torque", "start_s": 0.5, "frames": 1, "dtc": ""}
    status, s = run(tmp_path, scenario("eps", f))
    assert status == 0 and s["frames"]["retransmissions"] == 1
    assert s["e2e_errors"]["total"] == 0 and not fault_entry(s)["detected"]


def test_the_report_only_input_raises_its_dtc_without_a_safe_state(tmp_path: Path) -> None:
    f = {"kind": "out-of-range", "target": "TGW_Vehicle.GroundSpeed", "start_s": 0.4,
         "end_s": 0.7, "within_cycles": 1}
    status, s = run(tmp_path, scenario("tractor", f))
    e = fault_entry(s)
    assert status == 0 and e["dtc"] == "VEHICLE_RANGE" and e["detected"]
    assert not e["safe_state"]  # TGW_Vehicle faults are reported only (design)


def test_a_stuck_wheel_angle_is_caught_while_the_loop_commands_hard(tmp_path: Path) -> None:
    """WAS_Angle held at its value before a 15° set-point step: the loop drives the valve
    hard, the angle does not move: WAS_STUCK after T_stuck (0.5 s of a hard command). (A
    value stuck somewhere else is a jump of the angle: WAS_RATE at once.) The step never
    settles, so the run fails its settling criterion; the fault's own criterion passes."""
    f = {"kind": "stuck", "target": "WAS_Angle.PotVoltage", "start_s": 0.3, "end_s": 1.5}
    _, s = run(tmp_path, scenario("tractor", f, duration_s=1.6,
                                  **{"guidance.set_points": [[0.35, 15.0]],
                                     "guidance.sine_start_s": None}))
    e = fault_entry(s)
    assert crit(s, "fault_0")["passed"] and e["dtc"] == "WAS_STUCK" and e["safe_state"]
    assert 50 <= e["detection_latency_cycles"] <= 70  # the step at 0.35 s, then T_stuck 0.5 s


def test_lockstep_runs_with_faults_are_deterministic(tmp_path: Path) -> None:
    scen = scenario("eps",
                    {"kind": "babble", "target": "INV_Rotor", "start_s": 0.4, "end_s": 0.42,
                     "rate_hz": 3000.0},
                    {"kind": "delay", "target": "VGW_Vehicle", "delay_ms": 25.0,
                     "start_s": 0.5, "end_s": 0.56},
                    {"kind": "crc", "target": "ECU_MotorCmd", "start_s": 0.7, "frames": 2},
                    duration_s=0.9)
    run(tmp_path, scen, name="a", run_id=0x0F0F)
    run(tmp_path, scen, name="b", run_id=0x0F0F)
    a, b = ((tmp_path / n / "bus.log").read_bytes() for n in ("a", "b"))
    assert a == b
    frames = list(can.LogReader(str(tmp_path / "a" / "bus.log")))
    # 1 ms frames (0.400 .. 0.420) plus the babbling sender's 60 (3 per ms from 0.4)
    rotor = [m for m in frames if m.arbitration_id == 0xA8 and 0.4 <= m.timestamp <= 0.42]
    assert len(rotor) == 21 + 60
    vgw = [round(m.timestamp, 3) for m in frames if m.arbitration_id == 0xB0
           and 0.5 <= m.timestamp < 0.6]
    # VGW_Vehicle of 0.50 .. 0.55 go out 25 ms later, in the segments of 0.525 .. 0.575
    assert vgw == [0.525, 0.535, 0.545, 0.555, 0.56, 0.565, 0.57, 0.575, 0.58, 0.59]


def test_a_delayed_frame_goes_out_in_the_first_segment_at_or_after_its_time(
        tmp_path: Path) -> None:
    # the tractor's plant sends a segment every 10 ms: a 4 ms delay is a 10 ms one
    f = {"kind": "delay", "target": "WAS_Angle", "delay_ms": 4.0, "start_s": 0.5, "end_s": 0.52,
         "dtc": ""}
    status, s = run(tmp_path, scenario("tractor", f, duration_s=0.7))
    was = [round(m.timestamp, 3) for m in can.LogReader(str(tmp_path / "run" / "bus.log"))
           if m.arbitration_id == 0x110 and 0.49 <= m.timestamp < 0.54]
    assert was == [0.49, 0.51, 0.52, 0.52, 0.53]  # 0.50 -> 0.51, 0.51 -> 0.52
    assert status == 0, s["reason"]


def test_a_killed_sensor_node_comes_back_with_its_counters_from_zero(tmp_path: Path) -> None:
    _, s = run(tmp_path, scenario("eps", {"kind": "kill", "target": "VGW",
                                          "restart_after_s": 0.1, "start_s": 0.4},
                                  duration_s=0.7))
    codec = systems.codec_for(systems.get("eps"))
    mc = codec.matrix.message("VGW_Vehicle")
    after = [mc.check(bytes(m.data))[0] for m in can.LogReader(str(tmp_path / "run" / "bus.log"))
             if m.arbitration_id == mc.frame_id and m.timestamp >= 0.4]
    assert after[:3] == [0, 1, 2] and len(after) == 20  # silent 0.40 .. 0.49, then from 0
    assert fault_entry(s)["dtc"] == "VEHICLE_TIMEOUT" and fault_entry(s)["detected"]


def test_clean_runs_report_no_false_positive_and_a_fault_run_reports_none(
        tmp_path: Path) -> None:
    _, clean = run(tmp_path, scenario("eps"), name="clean")
    assert clean["false_positive"] is False and "faults" not in clean
    _, tractor = run(tmp_path, scenario("tractor"), name="tractor")
    assert tractor["false_positive"] is False
    _, faulty = run(tmp_path, scenario("eps", {"kind": "crc", "target": "TAS_Torque", **W}),
                    name="faulty")
    assert "false_positive" not in faulty and len(faulty["faults"]) == 1


# -- kills in threads (virtual bus) ------------------------------------------------------


def test_a_killed_ecu_thread_switches_the_actuator_off_and_ends_the_run(tmp_path: Path) -> None:
    status, s = run(tmp_path, scenario("eps", {"kind": "kill", "target": "ECU", "start_s": 0.5,
                                               "safe_state_within_cycles": 5}))
    e = fault_entry(s)
    assert status == 1 and crit(s, "fault_0")["passed"], crit(s, "fault_0")
    assert "ECU lost" in s["reason"] and "ECU thread ended" in s["reason"]
    assert e["safe_state"] and 0.5 < e["safe_state_at_s"] <= 0.505
    assert not crit(s, "ecu_alive")["passed"]


def test_a_killed_ecu_thread_is_started_again_and_the_assist_resumes(tmp_path: Path) -> None:
    f = {"kind": "kill", "target": "ECU", "start_s": 0.4, "restart_after_s": 0.2}
    status, s = run(tmp_path, scenario("eps", f, duration_s=1.4))
    e = fault_entry(s)
    assert status == 0, s["reason"]
    assert s["nodes"]["plant"]["ecu_restarts"] == [{"lost_at_s": 0.4, "rejoined_at_s": 0.6}]
    assert e["safe_state"] and e["recovered"] and e["recovered_at_s"] > 0.6
    assert s["nodes"]["ecu"]["incarnation"] == 1


def test_a_killed_recorder_thread_leaves_frames_out_of_the_log(tmp_path: Path) -> None:
    status, s = run(tmp_path, scenario("eps", {"kind": "kill", "target": "recorder",
                                               "start_s": 0.5}, duration_s=0.8))
    assert status == 1 and crit(s, "fault_0")["passed"]
    assert not crit(s, "recorder_complete")["passed"]
    stamps = [m.timestamp for m in can.LogReader(str(tmp_path / "run" / "bus.log"))]
    assert max(stamps) < 0.5


# -- processes on udp_multicast ------------------------------------------------------------


@pytest.mark.multiprocess
@pytest.mark.parametrize("mode", [Mode.LOCKSTEP, pytest.param(Mode.REALTIME,
                                                                marks=pytest.mark.realtime)],
                         ids=["lockstep", "realtime"])
def test_a_killed_ecu_process_is_started_again_by_the_launcher(tmp_path: Path,
                                                               mode: Mode) -> None:
    # realtime: at the pace this machine keeps (tests/pace.py); judged in simulated time.
    # The kill lands at a moment of the wall clock, between the plant's ticks, and the
    # host may hold a node back around it: the criterion allows what the test allows.
    hi = 0.505 + (0.01 if mode is Mode.REALTIME else 0)
    f = {"kind": "kill", "target": "ECU", "start_s": 0.5, "restart_after_s": 0.2,
         "safe_state_within_cycles": round((hi - 0.5) / 1e-3)}
    pace = realtime_pace("eps", "udp_multicast").require() if mode is Mode.REALTIME else 1.0
    with Witnesses() as witnesses:
        status, s = run(tmp_path, scenario("eps", f, duration_s=3.0), bus="udp_multicast",
                        mode=mode, pace=pace)
    e = fault_entry(s)
    codes = s["processes"]["exit_status"]
    assert codes["ecu.0"] == -signal.SIGKILL and codes["ecu"] == 0
    if mode is Mode.REALTIME and not (e["safe_state"] and 0.5 < e["safe_state_at_s"] <= hi):
        # 3 cycles of the plant's own absence around the kill delay its timeout
        tas = systems.codec_for(systems.get("eps")).frame_id("TAS_Torque")
        t0 = next(m.timestamp for m in can.LogReader(str(tmp_path / "run" / "bus.log"))
                  if m.arbitration_id == tas)
        at = e["safe_state_at_s"] if e["safe_state_at_s"] is not None else 3.0
        witnesses.explain(3e-3 / pace, f"safe state at {e['safe_state_at_s']} s",
                          start=t0 + 0.45 / pace, end=t0 + (max(at, hi) + 0.01) / pace,
                          absences=node_absences(s))
    assert e["safe_state"] and 0.5 < e["safe_state_at_s"] <= hi, s["nodes"]["plant"]
    assert e["recovered"], (s["reason"], e)
    assert crit(s, "fault_0")["passed"] and crit(s, "ecu_alive")["passed"], (
        crit(s, "fault_0"), crit(s, "ecu_alive"), e, s["nodes"]["plant"]["end_reason"],
        s["nodes"]["plant"].get("ecu_restarts"), s["nodes"]["plant"].get("inverter_off_s"))
    assert (tmp_path / "run" / "ecu.1.stderr.log").is_file()
    if mode is Mode.LOCKSTEP:
        assert s["nodes"]["plant"]["ecu_restarts"][0]["rejoined_at_s"] == 0.7
        assert status == 0, s["reason"]


@pytest.mark.multiprocess
def test_a_killed_recorder_process_fails_the_run_by_its_completeness(tmp_path: Path) -> None:
    status, s = run(tmp_path, scenario("eps", {"kind": "kill", "target": "recorder",
                                               "start_s": 0.5}, duration_s=0.8),
                    bus="udp_multicast")
    assert s["processes"]["exit_status"]["recorder"] == -signal.SIGKILL
    assert status == 1 and crit(s, "fault_0")["passed"]
    assert not crit(s, "recorder_complete")["passed"]


@pytest.mark.multiprocess
@pytest.mark.realtime
def test_faults_act_on_the_clock_in_realtime(tmp_path: Path) -> None:
    """Realtime, processes: a CRC fault and a babbling sender on the plant's clock."""
    faults = ({"kind": "crc", "target": "TAS_Torque", "start_s": 0.5, "end_s": 0.55,
               "within_cycles": 3, "safe_state_within_cycles": 3},
              {"kind": "babble", "target": "VGW_Vehicle", "start_s": 0.8, "end_s": 0.85,
               "rate_hz": 2000.0, "within_cycles": 3})
    pace = realtime_pace("eps", "udp_multicast").require()
    _, s = run(tmp_path, scenario("eps", *faults, duration_s=1.5,
                                  **{"criteria.overruns_max": 1000}),
               bus="udp_multicast", mode=Mode.REALTIME, pace=pace)
    assert [crit(s, f"fault_{i}")["passed"] for i in (0, 1)] == [True, True], s["faults"]
    crc, babble = s["faults"]
    assert crc["dtc"] == "TAS_CRC" and babble["dtc"] == "VEHICLE_CRC"
    # the first torque frame the plant sent at or after 0.5 s is corrupted (a tick the
    # plant stepped late, after a host stall, sends no frames: catch_up_s)
    plant = s["nodes"]["plant"]
    assert len(plant["catch_up_s"]) == plant["catch_up_ticks"] < MAX_LISTED_TIMES
    late = {round(t, 6) for t in plant["catch_up_s"]}
    first_sent = next(k / 1000 for k in range(500, 1500) if round(k / 1000, 6) not in late)
    assert first_sent <= crc["first_affected_s"] < first_sent + 0.002, (crc, sorted(late))
    assert babble["applied"] >= 90


# -- the loader ----------------------------------------------------------------------------


def test_the_old_faults_table_names_its_replacement(tmp_path: Path) -> None:
    p = tmp_path / "old.toml"
    p.write_text('[scenario]\nname = "x"\nsystem = "eps"\nduration_s = 1\n\n[faults]\n'
                 'ecu_kill_at_s = 0.5\n', encoding="utf-8")
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert str(e.value).startswith(f"{p}: [faults] is an array of tables now: one [[faults]] "
                                   "entry per fault with kind, target, start_s, ...")
    assert 'ecu_kill_at_s = T is kind = "kill", target = "ECU", start_s = T' in str(e.value)


@pytest.mark.parametrize(("fault", "message"), [
    ({"kind": "drip", "target": "TAS_Torque"},
     "[faults.0] kind must be one of drop, loss, delay, crc, freeze-counter, counter-jump, "
     "repeat, stuck, offset, scale, out-of-range, length, babble, kill, got 'drip'"),
    ({"kind": "crc"}, "missing key faults.0.target"),
    ({"kind": "crc", "target": "TAS_Torque", "start_s": "soon"},
     "faults.0.start_s must be float, got 'soon'"),
    ({"kind": "crc", "target": "TAS_Torque", "colour": 1},
     "unknown key faults.0.colour; expected one of "),
    ({"kind": "crc", "target": "TAS_Torqe"},
     "faults.0.target: no message 'TAS_Torqe' in the eps matrix; expected one of TAS_Torque, "),
    ({"kind": "crc", "target": "SIL_Tick"},
     "faults.0.target: no message 'SIL_Tick' in the eps matrix"),
    ({"kind": "stuck", "target": "TAS_Torque"},
     "[faults.0] stuck edits a signal: target must be MESSAGE.SIGNAL, got 'TAS_Torque'"),
    ({"kind": "stuck", "target": "TAS_Torque.Counter"},
     'faults.0: stuck:TAS_Torque.Counter@0-: no data signal "Counter" in message "TAS_Torque" '
     "(Counter is an E2E signal)"),
    ({"kind": "length", "target": "TAS_Torque", "length": 4},
     "faults.0: length:TAS_Torque@0-:4: expected a length other than the DBC's 4 bytes"),
    ({"kind": "crc", "target": "TAS_Torque", "delay_ms": 3.0}, "[faults.0] crc takes no delay_ms"),
    ({"kind": "delay", "target": "TAS_Torque"}, "[faults.0] delay needs delay_ms > 0, got None"),
    ({"kind": "crc", "target": "TAS_Torque", "start_s": 0.5, "end_s": 0.4},
     "[faults.0] end_s must be greater than start_s = 0.5 s, got 0.4"),
    ({"kind": "crc", "target": "TAS_Torque", "start_s": 5.0},
     "faults.0.start_s must be inside the run [0, 1.2) s, got 5.0"),
    ({"kind": "crc", "target": "TAS_Torque", "dtc": "TAS_CRCC"},
     "faults.0.dtc: unknown DTC 'TAS_CRCC'; expected one of TAS_CRC, TAS_COUNTER, "),
    ({"kind": "kill", "target": "BRAKE"},
     "faults.0.target: kill takes ECU, recorder or a node the plant plays (TAS, INV, VGW), "
     "got 'BRAKE'"),
    ({"kind": "kill", "target": "recorder", "restart_after_s": 1.0},
     "faults.0: the recorder is not started again (its log would have a hole); expected no "
     "restart_after_s"),
    ({"kind": "kill", "target": "ECU", "restart_after_s": 0.2, "end_s": 0.9},
     "[faults.0] kill with restart_after_s takes no end_s"),
], ids=["kind", "no-target", "type", "unknown-key", "message", "harness-frame", "no-signal",
        "e2e-signal", "length", "extra-arg", "no-arg", "window", "outside", "dtc", "node",
        "recorder-restart", "restart-and-end"])
def test_bad_faults_are_one_line_errors(fault: dict[str, Any], message: str) -> None:
    with pytest.raises(ScenarioError) as e:
        scenario("eps", fault)
    text = str(e.value)
    assert "\n" not in text and message in text, text


def test_a_second_ecu_kill_is_refused() -> None:
    with pytest.raises(ScenarioError, match="a second kill of the ECU; expected at most one"):
        scenario("eps", {"kind": "kill", "target": "ECU", "start_s": 0.3},
                 {"kind": "kill", "target": "ECU", "start_s": 0.6})


def test_with_values_addresses_the_entries_of_the_faults_array() -> None:
    s = scenario("eps", {"kind": "crc", "target": "TAS_Torque"})
    t = s.with_values({"faults.0.start_s": 0.5, "faults.1.kind": "drop",
                       "faults.1.target": "VGW_Vehicle"})
    assert [(f.kind, f.target, f.start_s) for f in t.faults] == [
        ("crc", "TAS_Torque", 0.5), ("drop", "VGW_Vehicle", 0.0)]
    assert t.data["faults"][1] == {"kind": "drop", "target": "VGW_Vehicle"}
    assert s.faults[0].start_s == 0.0  # the original is not changed
    with pytest.raises(ScenarioError, match=r"\[\[faults\]\] has 1 entries; expected an index up "
                                            r"to 1 \(the next one appends\)"):
        s.with_values({"faults.3.kind": "crc"})
    with pytest.raises(ScenarioError, match=r"bad override key 'faults\.0\.a\.b'"):
        s.with_values({"faults.0.a.b": 1})


def test_the_scenario_file_of_a_run_keeps_its_faults(tmp_path: Path) -> None:
    scen = scenario("eps", {"kind": "repeat", "target": "TAS_Torque", **W}, duration_s=0.6)
    run(tmp_path, scen)
    again = load_scenario(tmp_path / "run" / "scenario.toml")
    assert again.faults == scen.faults
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["scenario_definition"]["faults"][0]["kind"] == "repeat"


def test_with_values_none_removes_a_key() -> None:
    s = load_scenario("tractor-track")
    assert s.data["guidance"]["sine_start_s"] == 13.0
    t = s.with_values({"guidance.sine_start_s": None, "faults.0": {"kind": "crc",
                                                                   "target": "WAS_Angle"},
                       "faults.0.end_s": None})
    assert "sine_start_s" not in t.data["guidance"] and t.faults[0].end_s is None

"""A scenario's ``[[diag]]`` steps: the table, the tester, the judgement, runs in both modes.

The judgement is tested on logs made here (an ISO-TP reassembly of frames written
by hand); the runs are ``steer_sil.run`` on python-can's ``virtual`` bus (the
nodes as threads), short variants of the bundled diagnostic scenarios.
"""

from __future__ import annotations

import copy
import csv
import subprocess
import sys
from pathlib import Path
from typing import Any

import can
import pytest
from helpers import strict_json

import steer_sil
from steer_sil.harness.can.diag import DiagIds
from steer_sil.harness.diag.steps import judge_steps, reassemble
from steer_sil.harness.diag.tester import WAIT_S, StepTester
from steer_sil.harness.replay.ecu import replay_ecu
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.diag import DiagStep, request_bytes
from steer_sil.harness.scenario.model import ScenarioError, load_scenario, scenario_from_dict

IDS = DiagIds(physical=0x7A0, functional=0x7DF, response=0x7A8)
HEAD = {"scenario": {"name": "x", "system": "eps", "duration_s": 1.0}}


def _scenario(*steps: dict[str, Any]) -> dict[str, Any]:
    return {**HEAD, "diag": list(steps)}


# ------------------------------------------------------------------ the table


@pytest.mark.parametrize(("text", "want"), [
    ("19 02 08", "19 02 08"), ("190208", "19 02 08"), ("0x3E00", "3e 00"),
    ("read_dtc", "19 02 ff"), ("read_dtc 0x08", "19 02 08"), ("read_dtc_supported", "19 0a"),
    ("clear", "14 ff ff ff"), ("clear 0x454583", "14 45 45 83"),
    ("read_did 0xF187 0xDD02", "22 f1 87 dd 02"), ("write_did 0xFD00 00", "2e fd 00 00"),
    ("session 3", "10 03"), ("tester_present", "3e 00"), ("reset", "11 01"),
    ("routine 0x0200", "31 01 02 00"), ("routine 0x0202 result", "31 03 02 02"),
])
def test_request_forms(text: str, want: str) -> None:
    assert request_bytes(text).hex(" ") == want


@pytest.mark.parametrize(("step", "message"), [
    ({"request": "19 02 08"}, "missing key diag.0.at_s"),
    ({"at_s": 0.1}, "give request (UDS) or xcp"),
    ({"at_s": 0.1, "request": "3E 00", "xcp": "download Comp_LeadTime 0"},
     "give one of request, xcp"),
    ({"at_s": 0.1, "xcp": "upload Comp_LeadTime"}, "xcp must be 'download NAME VALUE'"),
    ({"at_s": 0.1, "xcp": "download Comp_LeadTime 0", "nrc": 0x31},
     "an xcp step takes xcp_error only, got nrc"),
    ({"at_s": 0.1, "request": "3E 00", "xcp_error": 0x23}, "xcp_error needs xcp"),
    ({"at_s": 0.1, "request": "19 02", "expect": "59"}, "unknown key diag.0.expect; expected one "
     "of at_s, description, dtcs, functional, nrc, request, response, status_mask"),
    ({"at_s": 0.1, "request": "zz"}, "request must be hex bytes, got 'zz'"),
    ({"at_s": 0.1, "request": "session"}, "expected session N"),
    ({"at_s": 0.1, "request": "read_dtc 0x100"}, "read_dtc MASK must be 0..0xFF"),
    ({"at_s": 0.1, "request": "3E 00", "nrc": 0x31, "response": "7E"},
     "give one of response, nrc, dtcs, got response, nrc"),
    ({"at_s": 0.1, "request": "3E 00", "dtcs": []}, "dtcs needs a ReadDTCInformation"),
    ({"at_s": 0.1, "request": "read_dtc", "dtcs": ["TAS_CRC"]}, "'TAS_CRC' is no DTC code"),
    ({"at_s": 0.1, "request": "read_dtc", "dtcs": ["C0545-83"], "status_mask": 0x100},
     "status_mask must be 0..0xFF"),
    ({"at_s": 0.1, "request": "3E 00", "status_mask": 8}, "status_mask needs dtcs"),
    ({"at_s": 0.1, "request": "3E 00", "nrc": 3}, "nrc must be a negative response code"),
    ({"at_s": 1.0, "request": "3E 00"}, "diag.0.at_s must be inside the run [0, 1) s"),
    ({"at_s": -0.1, "request": "3E 00"}, "at_s must be >= 0 s"),
    ({"at_s": 0.1, "request": "22 F1 87 F1 89 F1 8C F1 A0", "functional": True},
     "a functional request is one single frame (at most 7 bytes)"),
    ({"at_s": "0.1", "request": "3E 00"}, "diag.0.at_s must be float"),
])
def test_a_bad_step_is_one_line_naming_the_key(step: dict[str, Any], message: str) -> None:
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(_scenario(step))
    assert message in str(e.value)
    assert "\n" not in str(e.value)


def test_steps_out_of_order_and_a_table_that_is_no_array_are_refused() -> None:
    with pytest.raises(ScenarioError, match="before the step before it"):
        scenario_from_dict(_scenario({"at_s": 0.5, "request": "3E00"},
                                     {"at_s": 0.2, "request": "3E00"}))
    with pytest.raises(ScenarioError, match=r"\[\[diag\]\] must be an array of tables"):
        scenario_from_dict({**HEAD, "diag": {"at_s": 0.5, "request": "3E00"}})


def test_a_bad_step_stops_steer_sil_run_before_anything_starts(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('[scenario]\nname = "bad"\nsystem = "eps"\nduration_s = 1.0\n\n'
                    '[[diag]]\nat_s = 0.2\nrequest = "read_dtc"\nnrc = 0x31\ndtcs = []\n',
                    encoding="utf-8")
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "steer_sil.harness.cli", "run", str(path),
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().count("\n") == 0
    assert "give one of response, nrc, dtcs" in p.stderr
    assert not out.exists()


# ------------------------------------------------------------ tester and judgement


def _frame(aid: int, data: str, t: float = 0.0) -> can.Message:
    return can.Message(arbitration_id=aid, data=bytes.fromhex(data), is_extended_id=False,
                       timestamp=t)


def _exchange(tester: StepTester, ecu: list[list[str]], ticks: int) -> list[can.Message]:
    """The tester driven tick by tick; ``ecu[k]``: the response frames it gets after tick k."""
    log: list[can.Message] = []
    for k in range(ticks):
        t = k * 1e-3
        log += [_frame(m.arbitration_id, m.data.hex(), t) for m in tester.frames(t)]
        for data in ecu[k] if k < len(ecu) else []:
            msg = _frame(IDS.response, data, t)
            log.append(msg)
            tester.receive(msg)
    return log


def test_the_tester_sends_at_its_tick_and_answers_a_first_frame_with_flow_control() -> None:
    steps = [DiagStep(at_s=0.002, request="22 F1 87"), DiagStep(at_s=0.002, request="3E 00")]
    tester = StepTester(steps, IDS)
    ecu = [[], [], ["100B62F187535349"], ["214C2D455053CCCC"], ["027E00CCCCCCCCCC"]]
    log = _exchange(tester, ecu, 6)
    sent = [(round(m.timestamp * 1e3), m.data.hex().upper()) for m in log
            if m.arbitration_id == IDS.physical]
    # the request at tick 2, the flow control at tick 3, the second step after the response
    assert sent == [(2, "0322F187CCCCCCCC"), (3, "300000CCCCCCCCCC"), (4, "023E00CCCCCCCCCC")]
    assert tester.done
    report = tester.report()
    assert report[0]["responses"][0]["data"] == "62 f1 87 53 53 49 4c 2d 45 50 53"
    assert [t.data.hex(" ") for t in reassemble(log, IDS)] == [
        "22 f1 87", "62 f1 87 53 53 49 4c 2d 45 50 53", "3e 00", "7e 00"]


def test_a_step_waits_for_the_response_before_it_but_not_for_ever() -> None:
    steps = [DiagStep(at_s=0.0, request="3E 80"), DiagStep(at_s=0.0, request="3E 00")]
    tester = StepTester(steps, IDS)
    sent = [tester.frames(k * 0.01) for k in range(40)]  # 3E 80: no response comes
    assert [k for k, f in enumerate(sent) if f] == [0, 25]  # the second after WAIT_S
    assert WAIT_S == pytest.approx(0.25)
    steps = [DiagStep(at_s=0.0, request="31 01 02 00"), DiagStep(at_s=0.0, request="3E 00")]
    tester = StepTester(steps, IDS)
    tester.frames(0.0)
    tester.receive(_frame(IDS.response, "037F3178CCCCCCCC"))  # a response pending
    later = [tester.frames(0.01 * k) for k in range(1, 600)]
    assert [k + 1 for k, f in enumerate(later) if f] == [501]  # P2*server = 5 s after it


def _log(*frames: tuple[int, str]) -> list[can.Message]:
    return [_frame(aid, data, i * 1e-3) for i, (aid, data) in enumerate(frames)]


DTC_LOG = _log(
    (0x7A0, "03190208CCCCCCCC"),
    (0x7A8, "100B5902FF454583"), (0x7A0, "300000CCCCCCCCCC"), (0x7A8, "21AE454587AECCCC"),
    (0x7A0, "0414FFFFFFCCCCCC"), (0x7A8, "037F1478CCCCCCCC"), (0x7A8, "0154CCCCCCCCCCCC"),
    (0x7A0, "0322F187CCCCCCCC"), (0x7A8, "037F2231CCCCCCCC"),
)


@pytest.mark.parametrize(("steps", "passed"), [
    ([{"request": "read_dtc 0x08", "dtcs": ["C0545-83", "C0545-87"], "status_mask": 0x08},
      {"request": "clear", "response": "54"}, {"request": "read_did 0xF187", "nrc": 0x31}],
     [True, True, True]),
    # wrong expectations fail their own step only
    ([{"request": "read_dtc 0x08", "dtcs": ["C0545-83"]},
      {"request": "clear", "nrc": 0x22}, {"request": "read_did 0xF187", "response": "62"}],
     [False, False, False]),
    ([{"request": "read_dtc 0x08", "dtcs": ["C0545-83", "C0545-87"], "status_mask": 0x01},
      {"request": "clear"}, {"request": "read_did 0xF187", "nrc": 0x13}],
     [False, True, False]),
    ([{"request": "read_dtc 0x08", "dtcs": []}, {"request": "clear"},
      {"request": "read_did 0xF187"}], [False, True, False]),
    # a step whose request is not the log's, a step the log has no request for
    ([{"request": "read_dtc 0xFF"}, {"request": "clear"}, {"request": "read_did 0xF187",
                                                          "nrc": 0x31},
      {"request": "3E 00"}], [False, True, True, False]),
])
def test_the_judgement_of_the_log(steps: list[dict[str, Any]], passed: list[bool]) -> None:
    built = [DiagStep(at_s=0.0, **s) for s in steps]
    criteria = judge_steps(built, DTC_LOG, IDS)
    assert [c.name for c in criteria] == [f"diag_{i}" for i in range(len(steps))]
    assert [c.passed for c in criteria] == passed, [c.to_dict() for c in criteria]


def test_a_matrix_without_diagnostic_frames_fails_every_step() -> None:
    (c,) = judge_steps([DiagStep(at_s=0.0, request="3E 00")], DTC_LOG, None)
    assert not c.passed and "no diagnostic frames" in c.note


# ------------------------------------------------------------------- runs

def _eps(duration_s: float = 1.0, steps: list[dict[str, Any]] | None = None,
         faults: bool = True, **change: Any) -> dict[str, Any]:
    """The bundled EPS scenario's tables, cut to ``duration_s`` (the steps after it
    dropped), with other ``steps``, without its fault, or with ``change`` of a step's key
    (``"2.dtcs"``)."""
    data = copy.deepcopy(dict(load_scenario("eps-diag-tas-crc").data))
    data["scenario"]["duration_s"] = duration_s
    data["diag"] = [s for s in data["diag"] if s["at_s"] < duration_s] \
        if steps is None else steps
    if faults:
        del data["faults"][0]["recover_after_frames"]  # the recovery is after the cut
    else:
        del data["faults"]
    for key, value in change.items():
        index, name = key.split(".")
        data["diag"][int(index)][name] = value
    return data


def _criteria(out: Path) -> dict[str, dict[str, Any]]:
    return {c["name"]: c for c in strict_json(out / "summary.json")["criteria"]}


def test_the_bundled_steps_pass_in_lockstep_and_the_log_is_the_same_every_run(
        tmp_path: Path) -> None:
    runs = [run_scenario(load_scenario(_eps()), bus="virtual", out_dir=tmp_path / f"r{i}",
                         report=False, run_id=4242) for i in range(2)]
    crit = _criteria(tmp_path / "r0")
    assert [n for n in crit if n.startswith("diag_")] == ["diag_0", "diag_1", "diag_2",
                                                          "diag_3"]
    assert all(crit[f"diag_{i}"]["passed"] for i in range(4)), crit
    assert runs[0].status == 0, runs[0].summary["reason"]
    assert crit["recorder_complete"]["passed"] and crit["foreign_frames"]["passed"]
    logs = [(tmp_path / f"r{i}" / "bus.log").read_bytes() for i in range(2)]
    assert logs[0] == logs[1]
    # the request at the step's tick, in its segment (before the SIL_Tick), the answer after
    lines = logs[0].decode().splitlines()
    at = [i for i, line in enumerate(lines) if line.startswith("(0.600000)")]
    seg = [lines[i].split()[2] for i in at]
    assert seg.index("7A0#03190208CCCCCCCC") < next(
        i for i, f in enumerate(seg) if f.startswith("7F0#"))
    assert any(f.startswith("7A8#10") for f in seg)  # the first frame of the DTC list
    plant = strict_json(tmp_path / "r0" / "plant.json")
    assert [s["sent_at_s"] for s in plant["diag_steps"]] == [0.2, 0.3, 0.6, 0.7]
    assert plant["frames_sent_by_message"]["UDS_PhysReq"] == 6  # 4 requests, 2 flow controls


@pytest.mark.parametrize(("key", "value"), [
    ("2.dtcs", ["C0545-83"]),  # TAS_TIMEOUT and TAS_RANGE are confirmed too
    ("2.status_mask", 0x01),  # testFailed: the fault has ended by 0.6 s
    ("0.dtcs", ["C0545-83"]),  # nothing confirmed before the fault
    ("1.response", "62 F1 89"),
])
def test_a_wrong_expectation_fails_its_criterion_in_lockstep(
        tmp_path: Path, key: str, value: Any) -> None:
    result = steer_sil.run(_eps(**{key: value}), out_dir=tmp_path)
    step = key.split(".")[0]
    crit = _criteria(tmp_path)
    assert not crit[f"diag_{step}"]["passed"]
    assert [n for n, c in crit.items() if not c["passed"]] == [f"diag_{step}"]
    assert not result.passed and f"diag_{step}" in result.summary["reason"]


@pytest.mark.parametrize(("name", "steps"), [("tractor-diag-was-crc", 6),
                                            ("ebus-diag-tas-crc", 5)])
def test_the_tractor_and_ebus_steps_pass_in_lockstep(tmp_path: Path, name: str,
                                                     steps: int) -> None:
    result = steer_sil.run(name, out_dir=tmp_path)
    crit = _criteria(tmp_path)
    assert sum(n.startswith("diag_") for n in crit) == steps
    assert result.passed, result.summary["reason"]


def test_a_hard_reset_step_restarts_the_ecu_and_the_run_says_so(tmp_path: Path) -> None:
    steps = [{"at_s": 0.2, "request": "reset", "nrc": 0x22},
             {"at_s": 0.3, "request": "read_did 0xF186", "response": "62 F1 86 01"},
             {"at_s": 0.5, "request": "read_did 0xF186", "response": "62 F1 86 01"}]
    steer_sil.run(_eps(steps=steps, faults=False), out_dir=tmp_path)
    crit = _criteria(tmp_path)
    # at standstill a hard reset is allowed: the positive response, not 0x22
    assert not crit["diag_0"]["passed"] and crit["diag_0"]["value"] == "51 01"
    # the ECU software restarts for RESET_TIME_S: no answer, then the default session
    assert not crit["diag_1"]["passed"] and crit["diag_1"]["value"] == "no response"
    assert crit["diag_2"]["passed"]
    assert strict_json(tmp_path / "ecu.json")["diag"]["resets"] == 1


def test_the_steps_are_served_in_realtime(tmp_path: Path) -> None:
    steps = [{"at_s": 0.2, "request": "read_did 0xF187", "response": "62 F1 87"},
             {"at_s": 0.3, "request": "session 2", "nrc": 0x7E},
             {"at_s": 0.4, "request": "read_did 0xF187", "nrc": 0x31},
             {"at_s": 0.5, "xcp": "download Safety_MaxMotorTorque 3.0"}]
    steer_sil.run(_eps(0.7, steps, faults=False), mode="realtime", out_dir=tmp_path)
    crit = _criteria(tmp_path)
    assert crit["diag_0"]["passed"] and crit["diag_1"]["passed"], crit
    assert not crit["diag_2"]["passed"]  # a wrong expectation fails in realtime too
    assert crit["diag_3"]["passed"], crit["diag_3"]  # the XCP write, on the clock
    plant = strict_json(tmp_path / "plant.json")
    assert all(s["responses"] for s in plant["diag_steps"])


# --------------------------------------------------------------------- XCP steps


def _motor_torque_peak(run_dir: Path, after_s: float) -> float:
    with open(run_dir / "decoded_signals.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    return max(abs(float(r["ECU_Status.MotorTorqueRef"])) for r in rows
               if float(r["t_s"]) > after_s)


def test_an_xcp_step_changes_the_assist_at_its_tick_and_replays(tmp_path: Path) -> None:
    runs = [run_scenario(load_scenario("eps-xcp-torque-limit"), bus="virtual",
                         out_dir=tmp_path / f"r{i}", report=False, run_id=4242)
            for i in range(2)]
    crit = _criteria(tmp_path / "r0")
    assert runs[0].status == 0, runs[0].summary["reason"]
    assert crit["diag_1"]["value"] == "FF→FF 05, F6→FF 00, F0→FF 00, F0→FF 00"
    logs = [(tmp_path / f"r{i}" / "bus.log").read_bytes() for i in range(2)]
    assert logs[0] == logs[1]
    lines = logs[0].decode().splitlines()
    # one command per tick from 1.000 s, its response in the ECU's answer of that tick
    assert [line.split()[0] for line in lines if " 7B0#" in line] == [
        "(1.000000)", "(1.001000)", "(1.002000)", "(1.003000)"]
    assert sum(" 7B1#" in line for line in lines) == 4
    assert _motor_torque_peak(tmp_path / "r0", 1.01) == pytest.approx(1.0)
    base = load_scenario(_without_xcp())
    run_scenario(base, bus="virtual", out_dir=tmp_path / "base", report=False)
    assert _motor_torque_peak(tmp_path / "base", 1.01) > 1.5  # 4.2 N·m limit
    replayed = replay_ecu(tmp_path / "r0")
    assert replayed.comparison.same, replayed.comparison.first_divergence


def _without_xcp() -> dict[str, Any]:
    data = copy.deepcopy(dict(load_scenario("eps-xcp-torque-limit").data))
    data["diag"] = [s for s in data["diag"] if "xcp" not in s]
    return data


def test_a_wrong_xcp_expectation_fails_its_criterion(
        tmp_path: Path) -> None:
    data = copy.deepcopy(dict(load_scenario("eps-xcp-torque-limit").data))
    data["scenario"]["duration_s"] = 1.2
    data["diag"] = [{"at_s": 1.0, "xcp": "download Safety_MaxMotorTorque 1.0",
                     "xcp_error": 0x23},
                    {"at_s": 1.1, "request": "read_dtc 0x08", "dtcs": []}]
    steer_sil.run(data, out_dir=tmp_path)
    crit = _criteria(tmp_path)
    assert not crit["diag_0"]["passed"] and crit["diag_1"]["passed"]


@pytest.mark.parametrize(("step", "message"), [
    ({"at_s": 0.5, "xcp": "download NoSuchValue 1.0"}, "diag.0.xcp: 'NoSuchValue' is no "
     "variable of the ECU's A2L"),
    ({"at_s": 0.5, "xcp": "download SupportMap 1.0"}, "diag.0.xcp: 'SupportMap' is no "
     "calibration VALUE"),
])
def test_a_bad_xcp_step_is_one_line_before_the_run(tmp_path: Path, step: dict[str, Any],
                                                   message: str) -> None:
    data = copy.deepcopy(dict(load_scenario("eps-xcp-torque-limit").data))
    data["diag"] = [step]
    with pytest.raises(ScenarioError) as e:
        run_scenario(load_scenario(data), bus="virtual", out_dir=tmp_path / "run",
                     report=False)
    assert message in str(e.value) and "\n" not in str(e.value)
    assert not (tmp_path / "run").exists()

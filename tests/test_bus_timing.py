"""Bus timing of a run at the bus: latency and stamp source in the summary, the paced load
limit, ``steer-sil timing --scenario/--window`` on a run's log."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import can
import cantools
import pytest
from pace import realtime_pace

from steer_sil.harness.cli.main import main as cli
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import load_scenario, scenario_from_dict
from steer_sil.harness.timing.build import build_spec
from steer_sil.harness.timing.engine import analyse
from steer_sil.harness.timing.limits import limits_from_dict

DBC = """VERSION ""
BS_:
BU_: A
BO_ 256 Fast: 8 A
 SG_ X : 0|8@1+ (1,0) [0|255] "" A
BA_DEF_ BO_ "GenMsgCycleTime" INT 0 10000;
BA_DEF_  "Baudrate" INT 0 1000000;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_DEF_DEF_ "Baudrate" 1000000;
BA_ "Baudrate" 1000000;
BA_ "GenMsgCycleTime" BO_ 256 1;
"""


def _frames(period_s: float, seconds: float) -> list[can.Message]:
    n = round(seconds / period_s)
    return [can.Message(timestamp=k * period_s, arbitration_id=256, is_extended_id=False,
                        data=bytes(8)) for k in range(n + 1)]


@pytest.mark.parametrize(
    ("pace", "load_max", "passed"),
    [(1.0, 0.10, False), (0.5, 0.10, False), (2.0, 0.10, False), (0.5, 0.20, True),
     (1.0, 0.20, True)],
    ids=["p1-over", "p0.5-over", "p2-over", "p0.5-within", "p1-within"],
)
def test_load_limit_scales_with_the_pace(pace: float, load_max: float, passed: bool) -> None:
    """A 1 ms 8-byte frame is 13.5 % of 1 Mbit/s in simulated time, at any pace.

    At pace 0.5 the wall-clock load halves and so does the limit: a limit of 10 %
    is broken at every pace (unscaled, pace 0.5 would pass it: 6.75 % < 10 %).
    """
    db = cantools.database.load_string(DBC, database_format="dbc")
    spec = build_spec(db, limits_from_dict({"bus": {"load_max": load_max}}), time_scale=pace)
    result = analyse(_frames(1e-3 / pace, 3.0 / pace), spec)
    check = next(c for c in result.checks if c.quantity == "load_max")
    assert result.bus.max_load == pytest.approx(0.135 * pace, rel=1e-2)
    assert check.limit == pytest.approx(load_max * pace)
    assert check.passed is passed


@pytest.fixture(scope="module")
def rt_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short realtime run of eps-standstill-sine on the virtual bus, without figures."""
    pace = realtime_pace("eps", "virtual").require()
    scen = load_scenario("eps-standstill-sine").with_values({"duration_s": 0.4})
    out = tmp_path_factory.mktemp("bt") / "run"
    run_scenario(scen, bus="virtual:bus-timing", mode=Mode.REALTIME, pace=pace, out_dir=out,
                 report=False)
    return out


@pytest.mark.realtime
def test_summary_carries_latency_stamp_source_and_figures(rt_run: Path) -> None:
    s = json.loads((rt_run / "summary.json").read_text())
    bt = s["bus_timing"]
    pace = realtime_pace("eps", "virtual").require()
    assert bt["evaluated"] is True and bt["pace"] == pace
    assert bt["timestamps"]["source"] == "sender"  # python-can's virtual bus
    (lat,) = bt["latency"]
    assert (lat["request"], lat["response"]) == ("TAS_Torque", "ECU_MotorCmd")
    # every TAS_Torque the plant sent in the run is a request: one per tick it kept
    # (a tick it stepped late, after a host stall, sends no frames: catch_up_ticks)
    plant = json.loads((rt_run / "plant.json").read_text())
    assert plant["ticks"] == 400 and plant["catch_up_ticks"] < plant["ticks"]
    sent = plant["ticks"] - plant["catch_up_ticks"]
    assert lat["requests"] == sent == bt["frames"]["TAS_Torque"]["count"]
    assert lat["answered"] > 0
    assert lat["answered"] + lat["unanswered"] + lat["pending_at_end"] == lat["requests"]
    assert 0.0 <= lat["p50_ms"] <= lat["p99_ms"] <= lat["max_ms"]
    assert lat["p99_limit_ms"] == pytest.approx(1.5 / pace)  # [[timing.latency]] p99_max_ms
    assert set(bt["frames"]) >= {"TAS_Torque", "INV_Rotor", "ECU_MotorCmd"}
    assert bt["frames"]["TAS_Torque"]["cycle_ms"] == pytest.approx(1.0 / pace)  # wall time
    assert bt["bus_load"]["limit"] == pytest.approx(0.70 * pace)  # the bits of sim time
    # report=False: timing.json, but no figure
    assert (rt_run / "timing.json").is_file() and not (rt_run / "timing.png").exists()


@pytest.mark.realtime
def test_timing_cli_with_the_scenario_and_the_run_window_judges_as_the_run(
    rt_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pace = realtime_pace("eps", "virtual").require()
    status = cli(["timing", str(rt_run / "bus.log"), "--scenario", "eps-standstill-sine",
                  "--pace", repr(pace), "--window", str(rt_run), "--out", str(tmp_path)])
    capsys.readouterr()
    mine = json.loads((tmp_path / "timing.json").read_text())
    runs = json.loads((rt_run / "timing.json").read_text())
    assert mine["limits"] == runs["limits"] and mine["latency"] == runs["latency"]
    assert status == (0 if runs["passed"] else 1)
    assert mine["dbc"].endswith("eps.dbc")
    # anti test: without the window the log's own span is judged (the ECU's frames
    # before the plant's first tick open it), so the frames are counted from elsewhere
    cli(["timing", str(rt_run / "bus.log"), "--scenario", "eps-standstill-sine", "--pace",
         repr(pace), "--out", str(tmp_path / "nowin")])
    capsys.readouterr()
    nowin = json.loads((tmp_path / "nowin" / "timing.json").read_text())
    assert nowin["log"]["start_timestamp"] != mine["log"]["start_timestamp"]


@pytest.mark.realtime
def test_realtime_run_without_timing_table_measures_the_latency(tmp_path: Path) -> None:
    data = copy.deepcopy(dict(load_scenario("eps-standstill-sine").data))
    del data["timing"]
    data["scenario"]["duration_s"] = 0.3
    pace = realtime_pace("eps", "virtual").require()
    out = run_scenario(scenario_from_dict(data), bus="virtual:bus-timing-2",
                       mode=Mode.REALTIME, pace=pace, out_dir=tmp_path / "run", report=False)
    bt = out.summary["bus_timing"]
    assert bt["evaluated"] is False and "no [timing] table" in bt["reason"]
    assert "bus_timing" not in {c["name"] for c in out.summary["criteria"]}
    (lat,) = bt["latency"]
    assert lat["request"] == "TAS_Torque" and lat["answered"] > 0
    assert lat["p99_limit_ms"] is None
    assert not (out.run_dir / "timing.json").exists()


def test_lockstep_summary_says_timing_is_not_judged(tmp_path: Path) -> None:
    scen = load_scenario("eps-standstill-sine").with_values({"duration_s": 0.05})
    out = run_scenario(scen, bus="virtual:bus-timing-3", out_dir=tmp_path / "run", report=False)
    assert out.summary["bus_timing"]["evaluated"] is False
    assert "latency" not in out.summary["bus_timing"]


def test_timing_cli_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "a.log"
    log.write_text("(0.000000) can0 100#00\n")
    assert cli(["timing", str(log), "--scenario", "eps-iso-lane-change"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: scenario 'eps-iso-lane-change' (")
    assert "has no [timing] table; expected one for --scenario, or give --limits" in err
    assert cli(["timing", str(log)]) == 2
    assert capsys.readouterr().err == (
        "error: expected --dbc NAME|PATH (or --scenario S, whose system's DBC is taken)\n")
    assert cli(["timing", str(log), "--dbc", "eps", "--window", str(tmp_path)]) == 2
    assert "no plant_truth.csv with wall times" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        cli(["timing", str(log), "--scenario", "eps-standstill-sine", "--limits", str(log)])
    assert e.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err

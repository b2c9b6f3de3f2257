"""The tractor scenarios end to end (issue 4): plant + autosteer ECU over CAN."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest

from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.launcher import run_scenario

STEPS = ["tractor-step-right-4v", "tractor-step-right-5v", "tractor-step-left-4v",
         "tractor-step-left-5v"]


def _crit(summary: dict) -> dict[str, dict]:
    return {c["name"]: c for c in summary["criteria"]}


@pytest.mark.parametrize("name", STEPS)
def test_open_loop_step_matches_the_linearised_model(tmp_path: Path, name: str) -> None:
    out = run_scenario(name, bus="virtual", mode=Mode.LOCKSTEP, out_dir=tmp_path / name,
                       report=False)
    s = out.summary
    assert out.status == 0, s["reason"]
    st = s["metrics"]["step"]
    volts = float(name.split("-")[-1].rstrip("v"))
    assert abs(st["input_voltage_V"]) == pytest.approx(volts)
    assert (st["input_voltage_V"] < 0) == ("right" in name)
    assert _crit(s)["step_rate_rms"]["value"] < 0.10
    assert _crit(s)["step_steady_rate"]["value"] < 0.05


def test_linear_plant_option_reproduces_the_reference_exactly(tmp_path: Path) -> None:
    text = (resources.files("steer_sil.harness.scenario.bundled") / "tractor-step-left-5v.toml").read_text()
    scen = tmp_path / "linear.toml"
    scen.write_text(text.replace('model = "nonlinear"', 'model = "linear"'))
    out = run_scenario(scen, bus="virtual", out_dir=tmp_path / "lin", report=False)
    st = out.summary["metrics"]["step"]
    assert st["rate_rms_error_of_steady"] < 1e-6
    assert st["steady_rate_error"] < 1e-6


def test_closed_loop_tracking_passes(tmp_path: Path) -> None:
    out = run_scenario("tractor-track", bus="virtual", out_dir=tmp_path / "trk")
    s = out.summary
    assert out.status == 0, s["reason"]
    steps = s["metrics"]["tracking"]["steps"]
    assert [round(x["to_deg"]) for x in steps] == [5, -5, 10, -10, 0]
    assert s["metrics"]["tracking"]["sine"]["rms_error_deg"] < 1.0
    assert (tmp_path / "trk" / "report.png").stat().st_size > 10_000


@pytest.mark.multiprocess
def test_tractor_step_two_processes_udp_multicast(tmp_path: Path) -> None:
    out = run_scenario("tractor-step-left-4v", bus="udp_multicast", out_dir=tmp_path / "mp",
                       report=False)
    assert out.status == 0, out.summary["reason"]
    assert out.summary["processes"]["exit_status"] == {"plant": 0, "ecu": 0, "recorder": 0}
    assert out.summary["frames"]["per_frame"]["AS_ValveCmd"] == 380  # 100 Hz over 3.8 s

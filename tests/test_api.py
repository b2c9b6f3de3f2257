"""The Python API (issue 8 item 7): steer_sil.run, steer_sil.scenario, RunResult."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import steer_sil
from steer_sil.harness.api import RUN_OPTIONS, RunResult
from steer_sil.harness.nodes.ecu import EcuConfigError
from steer_sil.harness.scenario.model import Scenario, ScenarioError
from steer_sil.harness.systems.base import Criterion

EXAMPLE_ECU = (Path(__file__).resolve().parents[1] / "examples" / "user_ecu"
               / "p_lead_ecu.py")


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> RunResult:
    """One short standstill run (1.5 s), with a dotted and a '__' override."""
    out = tmp_path_factory.mktemp("api") / "run"
    return steer_sil.run("eps-standstill-sine", {"driver.amplitude_deg": 150.0},
                         duration_s=1.5, driver__fade_in_s=0.4, out_dir=out)


def test_overrides_reach_the_scenario(result: RunResult) -> None:
    s = result.scenario
    assert s.duration_s == 1.5
    assert s.data["driver"]["amplitude_deg"] == 150.0
    assert s.data["driver"]["fade_in_s"] == 0.4
    written = (result.run_dir / "scenario.toml").read_text()
    assert "amplitude_deg = 150.0" in written and "fade_in_s = 0.4" in written


def test_result_carries_summary_status_and_criteria(result: RunResult) -> None:
    assert result.passed is True and bool(result)
    assert result.status == 0
    assert result.summary == json.loads((result.run_dir / "summary.json").read_text())
    assert result.summary["bus"].startswith("virtual")
    assert result.summary["mode"] == "lockstep"
    crit = result.criteria
    assert list(crit) == [c["name"] for c in result.summary["criteria"]]
    assert all(isinstance(c, Criterion) for c in crit.values())
    assert crit["completed"].value == 1500
    assert result.failed == []
    assert "passed" in repr(result)
    assert not (result.run_dir / "report.png").exists()  # report=False by default


def test_signals_are_the_decoded_csv_as_arrays(result: RunResult) -> None:
    sig = result.signals
    t = sig["t_s"]
    assert t.dtype == np.float64
    assert t.size == result.summary["frames"]["decoded_rows"] == 1500
    assert np.all(np.diff(t) > 0)
    t2, torque = result.signal("TAS_Torque", "HandTorque")
    assert t2 is t and torque.shape == t.shape
    assert float(np.nanmax(np.abs(torque))) == pytest.approx(
        result.metrics["hand_torque_peak_Nm"], abs=2e-3)  # sensor vs truth, 1 mN·m steps
    # ECU_Status comes every 10 ms and first at tick 0: no NaN left after the first row
    assert not np.isnan(sig["ECU_Status.EcuState"]).any()
    with pytest.raises(KeyError, match=re.escape("no signal 'TAS_Torque.Nope'")):
        result.signal("TAS_Torque", "Nope")


def test_truth_is_the_plant_truth(result: RunResult) -> None:
    tr = result.truth
    assert tr["t_s"].size == 1500
    assert tr["t_s"][-1] == pytest.approx(1.499)
    assert float(np.max(np.abs(tr["hand_torque_Nm"]))) == pytest.approx(
        result.metrics["hand_torque_peak_Nm"])


def test_default_run_folder_is_a_kept_temporary_folder(tmp_path: Path) -> None:
    r = steer_sil.run("eps-standstill-sine", duration_s=0.2,
                      **{"criteria.hand_torque_in_calibration_range": False})
    try:
        assert r.run_dir.is_dir()
        assert r.run_dir.name.startswith("steer-sil-eps-standstill-sine-")
        assert (r.run_dir / "bus.log").is_file()
    finally:
        import shutil

        shutil.rmtree(r.run_dir)


def test_ecu_class_by_file_spec_and_a_failing_run(tmp_path: Path) -> None:
    r = steer_sil.run("eps-standstill-sine", out_dir=tmp_path / "r",
                      ecu_class=f"{EXAMPLE_ECU}:PLeadAssistEcu", duration_s=1.5,
                      **{"criteria.torque_tracking_rms_max": 0.001})
    assert r.summary["ecu"] == f"{EXAMPLE_ECU}:PLeadAssistEcu"
    assert not r.passed and r.status == 1
    assert r.failed == ["torque_tracking"]
    assert r.reason == "failed: torque_tracking"


def test_bad_arguments_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=re.escape("unknown key driver.amplitude")):
        steer_sil.run("eps-standstill-sine", driver__amplitude=1.0, out_dir=tmp_path / "a")
    with pytest.raises(ScenarioError, match="mode must be one of lockstep, realtime, got 'fast'"):
        steer_sil.run("eps-standstill-sine", mode="fast", out_dir=tmp_path / "b")
    with pytest.raises(EcuConfigError, match="has no 'Nope'"):
        steer_sil.run("eps-standstill-sine", ecu_class=f"{EXAMPLE_ECU}:Nope",
                      out_dir=tmp_path / "c")
    assert "bus" in RUN_OPTIONS and "duration_s" not in RUN_OPTIONS


def test_scenario_built_in_code() -> None:
    s = steer_sil.scenario({
        "scenario": {"name": "mine", "system": "eps", "duration_s": 2.0},
        "driver": {"amplitude_deg": 90.0},
    }, {"plant.substeps": 2}, driver__frequency_hz=0.5)
    assert isinstance(s, Scenario)
    assert (s.name, s.duration_s, s.source) == ("mine", 2.0, "<mapping>")
    assert s.data["driver"] == {"amplitude_deg": 90.0, "frequency_hz": 0.5}
    assert s.data["plant"] == {"substeps": 2}
    assert steer_sil.scenario(s) is s
    with pytest.raises(ScenarioError, match=re.escape("missing key scenario.duration_s")):
        steer_sil.scenario({"scenario": {"name": "x", "system": "eps"}})

"""The EPS in a moving car: ISO 3888-1 lane change, assisted and unassisted (issue 3)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest

from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.launcher import run_scenario


def _criteria(summary: dict) -> dict[str, dict]:
    return {c["name"]: c for c in summary["criteria"]}


def test_iso_lane_change_passes_in_lockstep(tmp_path: Path) -> None:
    out = run_scenario("eps-iso-lane-change", bus="virtual", mode=Mode.LOCKSTEP,
                       out_dir=tmp_path / "lc")
    s = out.summary
    assert out.status == 0, s["reason"]
    crit = _criteria(s)
    assert crit["cone_hits"]["value"] == 0
    assert crit["torque_tracking"]["value"] < 0.03
    lo, hi = s["metrics"]["hand_torque_intended_Nm"]
    assert lo <= s["metrics"]["hand_torque_peak_Nm"] <= hi
    m = s["metrics"]
    assert m["lane_clearance_m"] > 0.05
    assert 4.0 < m["lateral_accel_peak_m_s2"] < 9.81  # a severe but drivable lane change
    assert 75.0 < m["speed_min_kph"] <= m["speed_max_kph"] <= 80.5  # eq. 6 holds 80 km/h
    assert (tmp_path / "lc" / "report.png").stat().st_size > 10_000


def test_no_assist_lane_change_follows_the_lanes_and_reports_both_peaks(tmp_path: Path) -> None:
    out = run_scenario("eps-iso-lane-change-no-assist", bus="virtual", out_dir=tmp_path / "na",
                       report=False)
    s = out.summary
    assert out.status == 0, s["reason"]
    crit = _criteria(s)
    assert crit["assist_off"]["passed"] and crit["cone_hits"]["value"] == 0
    both = s["metrics"]["hand_torque_peak_both_Nm"]
    assert set(both) == {"eps-iso-lane-change-no-assist", "eps-iso-lane-change"}
    assert both["eps-iso-lane-change-no-assist"] > 3.0 * both["eps-iso-lane-change"]
    assert s["comparison"]["passed"] is True


def test_a_sluggish_driver_hits_cones_and_fails(tmp_path: Path) -> None:
    """Anti test: the cone criterion can fail."""
    text = (resources.files("steer_sil.harness.scenario.bundled") / "eps-iso-lane-change.toml").read_text()
    text = text.replace("t_theta_s = 0.1", "t_theta_s = 0.45")
    scen = tmp_path / "sluggish.toml"
    scen.write_text(text)
    out = run_scenario(scen, bus="virtual", out_dir=tmp_path / "sl", report=False)
    assert out.status == 1
    assert _criteria(out.summary)["cone_hits"]["value"] > 0


@pytest.mark.multiprocess
def test_iso_lane_change_two_processes_udp_multicast(tmp_path: Path) -> None:
    out = run_scenario("eps-iso-lane-change", bus="udp_multicast", out_dir=tmp_path / "mp",
                       report=False)
    assert out.status == 0, out.summary["reason"]
    assert out.summary["processes"]["kind"] == "processes"

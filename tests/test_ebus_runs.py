"""The e-bus turn-in-place scenarios end to end (issue 5): the EPS ECU software, bus calibration."""

from __future__ import annotations

from pathlib import Path

import pytest

from steer_sil.harness.run.launcher import run_scenario


@pytest.mark.parametrize("gear", ["12x4", "8x6", "8x5"])
def test_turn_in_place_reports_the_paper_table_and_passes(tmp_path: Path, gear: str) -> None:
    out = run_scenario(f"ebus-turn-in-place-{gear}", bus="virtual", out_dir=tmp_path / gear,
                       report=(gear == "12x4"))
    s = out.summary
    assert out.status == 0, s["reason"]
    table = {r["quantity"]: r for r in s["metrics"]["headline_table"]}
    plateau = table["turning-resistance plateau"]
    assert plateau["paper"] == 9585.0 and abs(plateau["relative_difference"]) < 0.2
    judged = [c for c in s["criteria"] if c["name"].startswith("paper: ")]
    assert judged and all(c["passed"] for c in judged)
    # what cannot be reproduced is named with the reason, not hidden
    assert s["metrics"]["not_reproducible"]
    assert all(r["note"] for r in s["metrics"]["not_reproducible"])
    if gear == "12x4":
        assert {"T2 peak (c2 link, driven part of the steering shaft)",
                "T3 peak (c3 link, motor → gearbox, at the rotor)"} <= set(table)
        assert (tmp_path / gear / "report.png").stat().st_size > 10_000


@pytest.mark.multiprocess
def test_turn_in_place_two_processes_udp_multicast(tmp_path: Path) -> None:
    out = run_scenario("ebus-turn-in-place-8x5", bus="udp_multicast", out_dir=tmp_path / "mp",
                       report=False)
    assert out.status == 0, out.summary["reason"]
    assert out.summary["bus"].startswith("udp_multicast:")

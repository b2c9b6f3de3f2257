"""Campaigns (harness/campaign/run.py, ``steer-sil campaign``): spec, variants, executors,
table, resume, fault aggregation and verdict.

The runs are tiny (0.3 s of the EPS standstill sine on the in-process virtual bus);
the fault figures are synthetic summaries, as a run's summary will carry them.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest

from steer_sil.harness.campaign import execute as cp_execute
from steer_sil.harness.campaign import faults as cp_faults
from steer_sil.harness.campaign import run as cp
from steer_sil.harness.campaign import spec as cp_spec
from steer_sil.harness.campaign import table as cp_table
from steer_sil.harness.campaign.execute import LocalExecutor, VariantResult, VariantTask
from steer_sil.harness.campaign.faults import aggregate_faults, judge, latency_stats
from steer_sil.harness.campaign.run import run_campaign
from steer_sil.harness.campaign.spec import (
    CampaignError,
    Verdict,
    campaign_from_dict,
    expand,
    load_campaign,
    variant_id,
)
from steer_sil.harness.cli.main import main

# A 0.3 s EPS run that passes (the hand-torque range is not judged on so short a sine);
# the campaign grid makes one of four variants fail through the tracking limit.
TINY = """\
[scenario]
name = "tiny-sine"
system = "eps"
duration_s = 0.3

[driver]
kind = "sine"
amplitude_deg = 30.0
frequency_hz = 2.0
start_s = 0.1

[ecu]
calibration = "eps"

[criteria]
torque_tracking_rms_max = 1.0
hand_torque_in_calibration_range = false
"""

SPEC = """\
[campaign]
name = "tiny"
description = "tiny grid"
bus = "virtual"

[verdict]
pass_rate_min = 0.75

[[sweep]]
scenario = "tiny.toml"
[sweep.grid]
driver.amplitude_deg = [30.0, 60.0]
criteria.torque_tracking_rms_max = [0.3, 1.0]
"""


def _write_spec(tmp: Path, spec: str = SPEC) -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "tiny.toml").write_text(TINY, encoding="utf-8")
    path = tmp / "tiny-campaign.toml"
    path.write_text(spec, encoding="utf-8")
    return path


def _spec_dict(**sweep: Any) -> dict[str, Any]:
    return {"campaign": {"name": "t"},
            "sweep": [{"scenario": "eps-standstill-sine", **sweep}]}


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


class Clock:
    """A wall clock that advances by ``step`` s per reading."""

    def __init__(self, start: float = 100.0, step: float = 2.0) -> None:
        self.t = start - step
        self.step = step

    def __call__(self) -> float:
        self.t += self.step
        return self.t


class Recording:
    """An executor that records the tasks and runs them (or answers with ``fake``)."""

    kind = "local"

    def __init__(self, fake: Callable[[VariantTask], VariantResult] | None = None,
                 interrupt_after: int | None = None) -> None:
        self.tasks: list[VariantTask] = []
        self.fake = fake
        self.interrupt_after = interrupt_after
        self.jobs = 1

    @property
    def workers(self) -> int:
        return 1

    def run(self, tasks: Sequence[VariantTask], on_result: Callable[[VariantResult], None]) -> None:
        for task in tasks:
            if self.interrupt_after is not None and len(self.tasks) >= self.interrupt_after:
                raise KeyboardInterrupt
            self.tasks.append(task)
            on_result(self.fake(task) if self.fake else cp_execute.execute_task(task))


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> cp.CampaignOutcome:
    """The tiny campaign run once, one variant after another in this process."""
    tmp = tmp_path_factory.mktemp("serial")
    spec = load_campaign(_write_spec(tmp))
    return run_campaign(spec, out_dir=tmp / "out", jobs=1, progress=False, clock=Clock())


# ------------------------------------------------------------------ spec and variants


def test_grid_is_every_combination_with_the_fixed_values() -> None:
    spec = campaign_from_dict({
        "campaign": {"name": "g"},
        "set": {"duration_s": 1.0},
        "sweep": [{"scenario": "eps-standstill-sine", "set": {"driver": {"start_s": 0.2}},
                   "grid": {"driver": {"amplitude_deg": [60.0, 90.0],
                                       "frequency_hz": [0.25, 0.5, 1.0]}}}],
    })
    variants = expand(spec)
    assert len(variants) == 6
    assert len({v.id for v in variants}) == 6
    combos = {(v.values["driver.amplitude_deg"], v.values["driver.frequency_hz"]) for v in variants}
    assert combos == {(a, f) for a in (60.0, 90.0) for f in (0.25, 0.5, 1.0)}
    for v in variants:
        assert v.values["duration_s"] == 1.0 and v.values["driver.start_s"] == 0.2
        assert list(v.values) == sorted(v.values)
        assert v.scenario_data["scenario"]["duration_s"] == 1.0
        assert v.scenario_data["driver"]["amplitude_deg"] == v.values["driver.amplitude_deg"]
        assert v.sweeps == (1,)


def test_variant_ids_are_stable_hashes_of_the_parameters() -> None:
    # golden: an id must not change between releases (it names the run folder)
    assert variant_id("eps-standstill-sine", {"driver.amplitude_deg": 90.0}) == "5b0141c66e8b"
    assert variant_id("x", {"a": 1, "b": 2}) == variant_id("x", {"b": 2, "a": 1})
    assert variant_id("x", {"a": 1}) != variant_id("x", {"a": 1.0})
    assert variant_id("x", {"a": 1}) != variant_id("y", {"a": 1})


def test_dotted_and_nested_keys_give_the_same_variants() -> None:
    nested = expand(campaign_from_dict(_spec_dict(grid={"driver": {"amplitude_deg": [1.0, 2.0]}})))
    dotted = expand(campaign_from_dict(_spec_dict(grid={"driver.amplitude_deg": [1.0, 2.0]})))
    assert [v.id for v in nested] == [v.id for v in dotted]


def test_random_draws_are_seeded_and_in_range() -> None:
    def draw(seed: int) -> list[dict[str, Any]]:
        spec = campaign_from_dict(_spec_dict(samples=30, seed=seed, random={
            "driver": {"amplitude_deg": {"uniform": [45.0, 90.0], "round": 1},
                       "frequency_hz": {"choice": [0.25, 0.5]}},
            "plant": {"vehicle_speed_kph": {"int": [0, 3]}},
            "duration_s": {"loguniform": [0.5, 2.0]}}))
        return [dict(v.values) for v in expand(spec)]

    a, b, c = draw(7), draw(7), draw(8)
    assert a == b
    assert a != c
    assert len(a) == 30  # no duplicates at this resolution
    for v in a:
        assert 45.0 <= v["driver.amplitude_deg"] <= 90.0
        assert round(v["driver.amplitude_deg"], 1) == v["driver.amplitude_deg"]
        assert v["driver.frequency_hz"] in (0.25, 0.5)
        assert isinstance(v["plant.vehicle_speed_kph"], int)
        assert 0.5 <= v["duration_s"] <= 2.0
    assert {v["plant.vehicle_speed_kph"] for v in a} == {0, 1, 2, 3}  # both ends included


def test_grid_and_random_together_are_paired() -> None:
    spec = campaign_from_dict(_spec_dict(
        grid={"ecu.assist": [True, False]}, samples=3,
        random={"driver.amplitude_deg": {"uniform": [10.0, 20.0]}}))
    variants = expand(spec)
    assert len(variants) == 6
    on = sorted(v.values["driver.amplitude_deg"] for v in variants if v.values["ecu.assist"])
    off = sorted(v.values["driver.amplitude_deg"] for v in variants if not v.values["ecu.assist"])
    assert on == off  # every grid point sees the same draws


def test_several_sweeps_and_scenarios_join_and_duplicates_run_once() -> None:
    spec = campaign_from_dict({
        "campaign": {"name": "s", "scenario": "eps-standstill-sine"},
        "sweep": [
            {"grid": {"driver.amplitude_deg": [60.0, 90.0]}},
            {"grid": {"driver.amplitude_deg": [90.0, 120.0]}},
            {"scenario": ["eps-standstill-sine", "eps-iso-lane-change"],
             "set": {"duration_s": 1.0}},
        ]})
    variants = expand(spec)
    by_amp = {v.values.get("driver.amplitude_deg"): v for v in variants
              if "driver.amplitude_deg" in v.values}
    assert sorted(by_amp) == [60.0, 90.0, 120.0]
    assert by_amp[90.0].sweeps == (1, 2)
    third = [v for v in variants if v.sweeps == (3,)]
    assert sorted(v.scenario for v in third) == ["eps-iso-lane-change", "eps-standstill-sine"]


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"sweep": [{}]}, "<mapping>: missing table [campaign]"),
        ({"campaign": {"name": "x"}}, "<mapping>: no [[sweep]] block; expected at least one"),
        ({"campaign": {"name": "a b"}, "sweep": [{}]},
         "campaign.name must be a name of letters, digits"),
        ({"campaign": {"name": "x", "speed": 1}, "sweep": [{}]},
         "unknown key campaign.speed; expected one of name, description, bus, seed, scenario"),
        ({"campaign": {"name": "x"}, "sweeps": []}, "unknown table [sweeps]"),
        ({"campaign": {"name": "x"}, "sweep": [{}]},
         "[[sweep]] 1 names no scenario; expected scenario = NAME"),
        (_spec_dict(grid={"driver.amplitude_deg": 90.0}),
         "[[sweep]] 1 grid.driver.amplitude_deg must be a non-empty list of values, got 90.0"),
        (_spec_dict(grid={"driver.amplitude_deg": []}),
         "grid.driver.amplitude_deg must be a non-empty list"),
        (_spec_dict(grid={"driver.amplitude_deg": [1.0, 1.0]}), "lists a value twice"),
        (_spec_dict(grid={"a..b": [1]}), "bad key 'a..b'"),
        (_spec_dict(grid={"a": {"b": [1]}, "a.b": [2]}), "key 'a.b' given twice"),
        (_spec_dict(random={"driver.amplitude_deg": {"uniform": [1.0, 2.0]}}),
         "[[sweep]] 1 has [sweep.random] but no samples = N"),
        (_spec_dict(samples=2), "samples and seed need a [sweep.random] table"),
        (_spec_dict(samples=0, random={"duration_s": {"uniform": [1.0, 2.0]}}),
         "[[sweep]] 1 samples must be an integer >= 1, got 0"),
        (_spec_dict(samples=2, random={"duration_s": {"uniform": [2.0, 1.0]}}),
         "random.duration_s.uniform must be [lo, hi] with finite numbers lo < hi"),
        (_spec_dict(samples=2, random={"duration_s": {"gauss": [2.0, 1.0]}}),
         "random.duration_s: expected {uniform = [lo, hi]}"),
        (_spec_dict(samples=2, random={"duration_s": 1.0}), "random.duration_s: expected"),
        (_spec_dict(samples=2, random={"x.y": {"int": [1.5, 3]}}),
         "random.x.y.int must be [lo, hi] with integers lo <= hi"),
        (_spec_dict(samples=2, random={"x.y": {"choice": []}}),
         "random.x.y.choice must be a non-empty list"),
        (_spec_dict(samples=2, random={"x.y": {"int": [1, 3], "round": 2}}),
         "random.x.y.round must be an integer in 0..12 with uniform or loguniform"),
        (_spec_dict(set={"a.b": 1}, grid={"a.b": [1, 2]}), "key 'a.b' is in both set and grid"),
        (_spec_dict(bogus=1), "unknown key 'bogus' in [[sweep]] 1"),
        ({"campaign": {"name": "x", "bus": "can0"}, "sweep": [{}]}, "campaign.bus:"),
        ({**_spec_dict(), "verdict": {"pass_rate_min": 2.0}},
         "verdict.pass_rate_min must be in [0, 1], got 2.0"),
        ({**_spec_dict(), "verdict": {"detection_min": 1.0}}, "unknown key verdict.detection_min"),
    ],
    ids=lambda x: x if isinstance(x, str) else "",
)
def test_spec_errors_are_one_line(data: Mapping[str, Any], message: str) -> None:
    with pytest.raises(CampaignError) as exc:
        campaign_from_dict(data)
    text = str(exc.value)
    assert message in text
    assert "\n" not in text


def test_a_variant_that_is_no_valid_scenario_names_the_sweep_and_values() -> None:
    spec = campaign_from_dict(_spec_dict(name="amp", grid={"driver.amplitude_deg": [90.0, 5000.0]}))
    with pytest.raises(CampaignError) as exc:
        expand(spec)
    text = str(exc.value)
    assert text.startswith("<mapping>: [[sweep]] 1 (amp) eps-standstill-sine with "
                           "driver.amplitude_deg=5000.0: ")
    assert "driver.amplitude_deg must be within ±1080 deg, got 5000.0" in text
    with pytest.raises(CampaignError, match=r"unknown key driver\.nope"):
        expand(campaign_from_dict(_spec_dict(grid={"driver.nope": [1]})))
    with pytest.raises(CampaignError, match=r"with driver\.a\.b=1: bad override key "
                                            r"'driver\.a\.b'; expected 'table\.key'"):
        expand(campaign_from_dict(_spec_dict(grid={"driver": {"a": {"b": [1]}}})))
    with pytest.raises(CampaignError, match=r"scenario 'no-such': unknown scenario"):
        expand(campaign_from_dict({"campaign": {"name": "x"}, "sweep": [{"scenario": "no-such"}]}))


def test_a_calibration_that_does_not_load_is_a_spec_error() -> None:
    spec = campaign_from_dict(_spec_dict(grid={"ecu.calibration": ["eps", "no-such-cal"]}))
    # the system's own check or the campaign's loading of the calibration finds it
    with pytest.raises(CampaignError, match=r"^<mapping>: \[\[sweep\]\] 1 \(sweep 1\) "
                                            r"eps-standstill-sine with ecu\.calibration="
                                            r"no-such-cal: .*no-such-cal"):
        expand(spec)


def test_load_campaign_by_path_and_by_name(tmp_path: Path) -> None:
    spec = load_campaign(_write_spec(tmp_path))
    assert spec.name == "tiny" and spec.base_dir == tmp_path.resolve()
    assert len(spec.sha256) == 64
    assert [v.scenario for v in expand(spec)] == ["tiny.toml"] * 4
    with pytest.raises(CampaignError, match=r"campaign spec '.*nope\.toml' not found"):
        load_campaign(tmp_path / "nope.toml")
    with pytest.raises(CampaignError, match=r"unknown campaign 'nope'; expected a bundled name "
                                            r"\(eps-speed-calibration"):
        load_campaign("nope")
    bad = tmp_path / "bad.toml"
    bad.write_text("[campaign\n", encoding="utf-8")
    with pytest.raises(CampaignError, match=r"bad\.toml: not valid TOML"):
        load_campaign(bad)


def test_bundled_campaign_expands_into_short_valid_variants() -> None:
    assert "eps-speed-calibration" in cp_spec.bundled_campaigns()
    spec = load_campaign("eps-speed-calibration")
    variants = expand(spec)
    assert len(variants) == 15
    assert {v.scenario for v in variants} == {"eps-standstill-sine", "ebus-turn-in-place-8x5"}
    assert {v.values.get("ecu.calibration") for v in variants
            if v.scenario.startswith("ebus")} == {"ebus", "ebus-8x6", "ebus-8x5"}
    assert all(v.scenario_data["scenario"]["duration_s"] <= 2.1 for v in variants)


# ------------------------------------------------------------------ running, table, resume


def test_campaign_table_manifest_summary_and_plot(serial: cp.CampaignOutcome) -> None:
    out = serial.out_dir
    rows = _read_csv(out / "results.csv")
    assert [r["variant"] for r in rows] == sorted(v.id for v in serial.variants)
    head = list(rows[0])
    assert head[:5] == ["variant", "scenario", "sweep", "param.criteria.torque_tracking_rms_max",
                        "param.driver.amplitude_deg"]
    assert head[5:9] == ["status", "passed", "reason", "error"] and head[-1] == "run_dir"
    assert "crit.torque_tracking" in head and "crit.torque_tracking.passed" in head
    assert "metric.torque_tracking.rms_error_Nm" in head
    assert not any("wall" in h for h in head)  # wall times live in timings.csv
    by = {(r["param.driver.amplitude_deg"], r["param.criteria.torque_tracking_rms_max"]): r
          for r in rows}
    assert by[("60.0", "0.3")]["status"] == "failed"
    assert by[("60.0", "0.3")]["crit.torque_tracking.passed"] == "false"
    assert by[("60.0", "0.3")]["reason"] == "failed: torque_tracking"
    for key in (("30.0", "0.3"), ("30.0", "1.0"), ("60.0", "1.0")):
        assert by[key]["status"] == "passed" and by[key]["passed"] == "true"
    assert float(by[("60.0", "1.0")]["crit.torque_tracking"]) > 0.3
    for r in rows:
        assert r["run_dir"] == f"runs/{r['variant']}"
        assert (out / r["run_dir"] / "summary.json").is_file()
        assert not (out / r["run_dir"] / "report.png").exists()  # no --report
        params = json.loads((out / r["run_dir"] / "variant.json").read_text())["params"]
        assert params["scenario"] == "tiny.toml"

    manifest = json.loads((out / "campaign.json").read_text())
    assert manifest["format"] == cp_spec.FORMAT and manifest["name"] == "tiny"
    assert manifest["spec_sha256"] == load_campaign(out.parent / "tiny-campaign.toml").sha256
    assert sorted(v["status"] for v in manifest["variants"]) == ["failed"] + ["passed"] * 3
    assert manifest["sessions"][-1]["ran"] == 4

    s = json.loads((out / "campaign-summary.json").read_text())
    assert (s["variants"], s["passed"], s["failed"], s["errors"]) == (4, 3, 1, 0)
    assert s["pass_rate"] == 0.75
    assert s["swept"] == ["criteria.torque_tracking_rms_max", "driver.amplitude_deg"]
    amp = {g["value"]: (g["passed"], g["n"]) for g in s["pass_rate_by_parameter"]["driver.amplitude_deg"]}
    assert amp == {"30.0": (2, 2), "60.0": (1, 2)}
    assert s["verdict"]["passed"] is True and serial.status == 0
    assert [f["name"] for f in s["verdict"]["floors"]] == ["pass_rate", "errors"]
    # injected clock: one reading before and one after the runs, 2 s apart
    assert s["timing"]["wall_time_s"] == 2.0
    assert s["timing"]["variants_per_s"] == 2.0
    assert s["timing"]["variant_time_s"] > 0
    timings = _read_csv(out / "timings.csv")
    assert all(float(t["wall_s"]) > 0 and t["outcome"] in ("passed", "failed") for t in timings)
    png = (out / "campaign.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_resume_skips_valid_run_folders_and_reruns_the_rest(
    serial: cp.CampaignOutcome, tmp_path: Path
) -> None:
    import shutil

    out = tmp_path / "out"
    shutil.copytree(serial.out_dir, out)
    spec = load_campaign(serial.out_dir.parent / "tiny-campaign.toml")
    first = (serial.out_dir / "results.csv").read_bytes()

    again = Recording()
    res = run_campaign(spec, out_dir=out, executor=again, progress=False)
    assert again.tasks == []
    assert res.summary["resumed"] == 4 and res.summary["ran"] == 0
    assert (out / "results.csv").read_bytes() == first

    victim = sorted(v.id for v in serial.variants)[1]
    (out / "runs" / victim / "summary.json").write_text("{", encoding="utf-8")
    other = sorted(v.id for v in serial.variants)[2]
    s = json.loads((out / "runs" / other / "summary.json").read_text())
    s["scenario_definition"]["driver"]["amplitude_deg"] = 45.0  # another variant's folder
    (out / "runs" / other / "summary.json").write_text(json.dumps(s), encoding="utf-8")
    partial = Recording()
    res = run_campaign(spec, out_dir=out, executor=partial, progress=False)
    assert sorted(t.variant_id for t in partial.tasks) == sorted([victim, other])
    assert (out / "results.csv").read_bytes() == first
    manifest = json.loads((out / "campaign.json").read_text())
    assert [s["ran"] for s in manifest["sessions"]] == [4, 0, 2]

    everything = Recording(fake=lambda t: VariantResult(t.variant_id, "error", error="X: y"))
    res = run_campaign(spec, out_dir=out, executor=everything, rerun=True, progress=False)
    assert len(everything.tasks) == 4 and res.status == 1


def test_a_crashed_variant_is_a_row_with_its_error_and_runs_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import steer_sil.harness.campaign.execute as run_mod  # a variant calls run_scenario there

    real = run_mod.run_scenario

    def flaky(scen: Any, **kw: Any) -> Any:
        if scen.data["driver"]["amplitude_deg"] == 60.0:
            raise RuntimeError("boom\nsecond line")
        return real(scen, **kw)

    spec = load_campaign(_write_spec(tmp_path))
    monkeypatch.setattr(run_mod, "run_scenario", flaky)
    res = run_campaign(spec, out_dir=tmp_path / "out", jobs=1, progress=False)
    rows = _read_csv(tmp_path / "out" / "results.csv")
    crashed = [r for r in rows if r["param.driver.amplitude_deg"] == "60.0"]
    assert len(crashed) == 2
    for r in crashed:
        assert r["status"] == "error" and r["error"] == "RuntimeError: boom second line"
        assert r["passed"] == "" and r["crit.torque_tracking"] == ""
        log = (tmp_path / "out" / r["run_dir"] / "variant-error.log").read_text()
        assert "RuntimeError: boom" in log
    assert res.summary["errors"] == 2 and res.status == 1
    floors = {f["name"]: f for f in res.summary["verdict"]["floors"]}
    assert floors["errors"]["passed"] is False and floors["errors"]["value"] == 2
    manifest = json.loads((tmp_path / "out" / "campaign.json").read_text())
    assert sorted(v["status"] for v in manifest["variants"]).count("error") == 2

    monkeypatch.setattr(run_mod, "run_scenario", real)
    again = Recording()
    res = run_campaign(spec, out_dir=tmp_path / "out", executor=again, progress=False)
    assert sorted(t.variant_id for t in again.tasks) == sorted(r["variant"] for r in crashed)
    assert res.summary["errors"] == 0 and res.status == 0


def test_an_interrupted_campaign_keeps_what_ran_and_resumes(tmp_path: Path) -> None:
    spec = load_campaign(_write_spec(tmp_path))
    stop = Recording(interrupt_after=1)
    res = run_campaign(spec, out_dir=tmp_path / "out", executor=stop, progress=False)
    assert res.status == 130 and res.summary["interrupted"] is True
    assert res.summary["pending"] == 3
    statuses = sorted(r["status"] for r in _read_csv(tmp_path / "out" / "results.csv"))
    assert statuses.count("pending") == 3
    manifest = json.loads((tmp_path / "out" / "campaign.json").read_text())
    assert manifest["sessions"][-1]["interrupted"] is True
    rest = Recording(fake=lambda t: VariantResult(t.variant_id, "error", error="E: x"))
    run_campaign(spec, out_dir=tmp_path / "out", executor=rest, progress=False)
    assert len(rest.tasks) == 3  # the one that ran is not run again


def test_campaign_folder_checks(tmp_path: Path) -> None:
    spec = load_campaign(_write_spec(tmp_path))
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "x.txt").write_text("x")
    with pytest.raises(CampaignError, match=r"is not empty and holds no campaign\.json"):
        run_campaign(spec, out_dir=busy, executor=Recording(), progress=False)
    other = tmp_path / "other"
    other.mkdir()
    (other / "campaign.json").write_text(json.dumps({"format": cp_spec.FORMAT, "name": "else"}))
    with pytest.raises(CampaignError, match=r"holds campaign 'else'; expected 'tiny'"):
        run_campaign(spec, out_dir=other, executor=Recording(), progress=False)
    with pytest.raises(CampaignError, match=r"parallel variants would hear each other"):
        run_campaign(spec, out_dir=tmp_path / "sc", bus="socketcan:vcan0", jobs=2,
                     progress=False)
    with pytest.raises(CampaignError, match=r"--jobs must be >= 1, got 0"):
        LocalExecutor(0)


def test_a_changed_spec_reuses_unchanged_run_folders(tmp_path: Path) -> None:
    path = _write_spec(tmp_path)
    fake = Recording(fake=lambda t: VariantResult(t.variant_id, "error", error="E: x"))
    run_campaign(load_campaign(path), out_dir=tmp_path / "out", executor=fake, progress=False)
    path.write_text(SPEC.replace("tiny grid", "tiny grid, new words"), encoding="utf-8")
    res = run_campaign(load_campaign(path), out_dir=tmp_path / "out", executor=Recording(
        fake=lambda t: VariantResult(t.variant_id, "error", error="E: x")), progress=False)
    assert len(res.notes) == 1 and "the spec changed since the last session" in res.notes[0]


@pytest.mark.multiprocess
def test_process_pool_gives_the_same_table(serial: cp.CampaignOutcome, tmp_path: Path) -> None:
    spec = load_campaign(serial.out_dir.parent / "tiny-campaign.toml")
    res = run_campaign(spec, out_dir=tmp_path / "pool", jobs=2, progress=False)
    assert res.summary["timing"]["workers"] == 2
    assert (tmp_path / "pool" / "results.csv").read_bytes() == \
        (serial.out_dir / "results.csv").read_bytes()
    workers = {t["worker"] for t in _read_csv(tmp_path / "pool" / "timings.csv")}
    assert len(workers) >= 1 and all(":" in w for w in workers)


DASK_SCRIPT = """\
import sys
from distributed import LocalCluster
from steer_sil.harness.cli.main import main

if __name__ == "__main__":
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, local_directory=sys.argv[3]) as cluster:
        rc = main(["campaign", sys.argv[1], "--out", sys.argv[2], "--scheduler",
                   cluster.scheduler_address, "--quiet"])
    sys.exit(rc)
"""


@pytest.mark.multiprocess
def test_dask_local_cluster_gives_the_same_table(serial: cp.CampaignOutcome, tmp_path: Path) -> None:
    pytest.importorskip("distributed", reason="the dask extra (in the test extra) is missing")
    script = tmp_path / "dask_campaign.py"
    script.write_text(DASK_SCRIPT, encoding="utf-8")
    out = tmp_path / "dask"
    spec = serial.out_dir.parent / "tiny-campaign.toml"
    scratch = tmp_path / "dask-scratch"  # the workers' files, not in the system's temp folder
    proc = subprocess.run([sys.executable, str(script), str(spec), str(out), str(scratch)],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path,
                          env={**os.environ, "DASK_TEMPORARY_DIRECTORY": str(scratch)})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "worker thread(s) of tcp://127.0.0.1:" in proc.stdout
    assert (out / "results.csv").read_bytes() == (serial.out_dir / "results.csv").read_bytes()
    s = json.loads((out / "campaign-summary.json").read_text())
    assert s["timing"]["executor"] == "dask" and s["timing"]["workers"] == 2


def test_dask_executor_errors_are_one_line() -> None:
    with pytest.raises(CampaignError, match=r"--scheduler 'localhost:8786': expected "
                                            r"tcp://HOST:PORT"):
        cp_execute.DaskExecutor("localhost:8786")


# ------------------------------------------------------------------ parquet


def test_parquet_table_when_pyarrow_is_importable(serial: cp.CampaignOutcome) -> None:
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow is optional")
    t = pq.read_table(serial.out_dir / "results.parquet")
    rows = _read_csv(serial.out_dir / "results.csv")
    assert t.column_names == list(rows[0]) and t.num_rows == len(rows)
    assert str(t.schema.field("passed").type) == "bool"
    assert str(t.schema.field("param.driver.amplitude_deg").type) == "double"
    assert t.column("variant").to_pylist() == [r["variant"] for r in rows]


def test_no_parquet_without_pyarrow(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    assert cp_table.write_parquet(tmp_path / "x.parquet", ["a"], [{"a": 1}]) is False
    assert not (tmp_path / "x.parquet").exists()


# ------------------------------------------------------------------ faults and verdict


def _fault(kind: str, detected: bool = True, latency: float | None = 1, recovered: bool | None = True,
           safe_state: bool = True, target: str = "TAS_Torque") -> dict[str, Any]:
    return {"kind": kind, "target": target, "detected": detected,
            "detection_latency_cycles": latency, "recovered": recovered, "safe_state": safe_state}


SYNTHETIC: list[dict[str, Any]] = [
    {"faults": [_fault("crc", latency=1), _fault("timeout", latency=3, recovered=None)]},
    {"faults": [_fault("crc", latency=2)]},
    {"faults": [_fault("crc", detected=False, latency=None, recovered=False, safe_state=False)]},
    {"faults": [_fault("timeout", latency=3, recovered=False)]},
    {"faults": [], "false_positive": False},
    {"false_positive": True},
    {"false_positive": False},
    {},  # a clean run that does not report false positives
]


def test_fault_aggregation_over_synthetic_summaries() -> None:
    a = aggregate_faults(SYNTHETIC)
    assert (a["runs"], a["fault_runs"], a["clean_runs"]) == (8, 4, 4)
    assert (a["injected"], a["detected"]) == (5, 4)
    assert a["detection_rate"] == 0.8
    crc, timeout = a["by_kind"]["crc"], a["by_kind"]["timeout"]
    assert list(a["by_kind"]) == ["crc", "timeout"]
    assert (crc["injected"], crc["detected"], crc["detection_rate"]) == (3, 2, 2 / 3)
    assert (timeout["injected"], timeout["detected"], timeout["detection_rate"]) == (2, 2, 1.0)
    assert crc["latency_cycles"]["max"] == 2.0 and timeout["latency_cycles"]["p50"] == 3.0
    lat = a["latency_cycles"]
    assert (lat["n"], lat["p50"], lat["p99"], lat["max"]) == (4, 2.0, 3.0, 3.0)
    assert lat["histogram"] == [{"lo": 1.0, "hi": 2.0, "count": 1},
                                {"lo": 2.0, "hi": 3.0, "count": 1},
                                {"lo": 3.0, "hi": 4.0, "count": 2}]
    assert (a["recovered"], a["recovery_known"], a["recovery_rate"]) == (2, 4, 0.5)
    assert (a["safe_state"], a["safe_state_rate"]) == (4, 0.8)
    assert (a["clean_runs_reporting"], a["false_positives"]) == (3, 1)
    assert a["false_positive_rate"] == 1 / 3
    assert a["invalid"] == 0


def test_latency_percentiles_are_nearest_rank_and_bins_adapt() -> None:
    s = latency_stats(list(range(1, 101)))
    assert (s["p50"], s["p99"], s["max"], s["mean"]) == (50.0, 99.0, 100.0, 50.5)
    assert len(s["histogram"]) == 10  # a range over 60 cycles: ten bins
    assert sum(b["count"] for b in s["histogram"]) == 100
    frac = latency_stats([0.5, 1.25, 2.0])
    assert len(frac["histogram"]) == 10 and frac["p50"] == 1.25
    assert latency_stats([])["p99"] is None


def test_malformed_fault_figures_are_counted_not_fatal() -> None:
    a = aggregate_faults([
        {"faults": [{"kind": "crc"}]},
        {"faults": [_fault("crc", latency=-1)]},
        {"faults": "crc"},
        {"faults": [_fault("crc", detected="yes")]},  # type: ignore[arg-type]
        {"false_positive": "no"},
        {"faults": [_fault("crc")]},
    ])
    assert a["invalid"] == 5 and a["injected"] == 1
    assert a["invalid_examples"][0] == "run 0: faults[0]: missing key 'target'"
    assert "detection_latency_cycles must be a number >= 0 or null, got -1" in a["invalid_examples"][1]
    assert "faults must be a list, got str" in a["invalid_examples"][2]
    floors = {f["name"]: f for f in judge(Verdict(detection_rate_min=1.0), variants=1, passed=1,
                                          errors=0, faults=a)}
    assert floors["fault_records"]["passed"] is False


def _floors(verdict: Verdict, summaries: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    fl = judge(verdict, variants=len(summaries), passed=len(summaries), errors=0,
               faults=aggregate_faults(summaries))
    return {f["name"]: f for f in fl}


def test_verdict_floors_hold_and_break() -> None:
    good = [{"faults": [_fault("crc", latency=1)]}, {"faults": [_fault("timeout", latency=3)]},
            {"faults": [], "false_positive": False}]
    v = Verdict(detection_rate_min=1.0, latency_cycles_max=3, latency_p99_cycles_max=3,
                recovery_rate_min=1.0, safe_state_rate_min=1.0, false_positives_max=0)
    floors = _floors(v, good)
    assert all(f["passed"] for f in floors.values()), floors
    assert list(floors) == ["pass_rate", "errors", "detection_rate", "latency_cycles",
                            "latency_p99_cycles", "recovery_rate", "safe_state_rate",
                            "false_positives"]
    bad = _floors(v, SYNTHETIC)
    assert bad["detection_rate"]["passed"] is False
    assert bad["detection_rate"]["value"] == 2 / 3
    assert "crc 0.6666666666666666, timeout 1.0" in bad["detection_rate"]["detail"]
    assert bad["latency_cycles"]["passed"] is True  # max 3 <= 3
    assert bad["false_positives"]["passed"] is False and bad["false_positives"]["value"] == 1
    assert bad["recovery_rate"]["passed"] is False
    slow = _floors(Verdict(latency_cycles_max=2), good)
    assert slow["latency_cycles"]["passed"] is False and slow["latency_cycles"]["value"] == 3.0


def test_a_fault_floor_with_nothing_to_judge_is_broken() -> None:
    floors = _floors(Verdict(detection_rate_min=1.0, latency_cycles_max=3,
                             false_positives_max=0), [{}, {}])
    assert floors["detection_rate"] == {"name": "detection_rate", "value": None, "limit": 1.0,
                                        "passed": False, "detail": "no fault injected"}
    assert floors["latency_cycles"]["detail"] == "no detection latency measured"
    assert floors["false_positives"]["detail"] == "no clean run reports false_positive"
    assert not any(f["passed"] for n, f in floors.items() if n not in ("pass_rate", "errors"))


def test_fault_campaign_end_to_end_exits_1_on_a_broken_floor(tmp_path: Path) -> None:
    spec_text = SPEC.replace("pass_rate_min = 0.75", "pass_rate_min = 0.0\n"
                             "detection_rate_min = 1.0\nlatency_cycles_max = 3\n"
                             "false_positives_max = 0")
    spec = load_campaign(_write_spec(tmp_path, spec_text))

    def synthetic(task: VariantTask) -> VariantResult:
        amp = task.params["driver.amplitude_deg"]
        lim = task.params["criteria.torque_tracking_rms_max"]
        faults = [] if lim == 1.0 else [_fault("crc", latency=2 if amp == 30.0 else 4)]
        summary = {"passed": True, "reason": "all criteria passed", "faults": faults,
                   "criteria": [{"name": "x", "value": amp, "limit": None, "passed": True}],
                   "metrics": {}}
        if not faults:
            summary["false_positive"] = False
        return VariantResult(task.variant_id, "passed", summary, wall_s=0.5)

    res = run_campaign(spec, out_dir=tmp_path / "out", executor=Recording(fake=synthetic),
                       progress=False)
    floors = {f["name"]: f for f in res.summary["verdict"]["floors"]}
    assert floors["detection_rate"]["passed"] is True
    assert floors["latency_cycles"]["passed"] is False and floors["latency_cycles"]["value"] == 4.0
    assert floors["false_positives"]["passed"] is True
    assert res.status == 1
    rows = _read_csv(tmp_path / "out" / "results.csv")
    assert {r["faults.injected"] for r in rows} == {"0", "1"}
    assert {r["faults.latency_max_cycles"] for r in rows} == {"", "2.0", "4.0"}
    assert {r["false_positive"] for r in rows} == {"", "false"}
    assert res.summary["faults"]["by_kind"]["crc"]["latency_cycles"]["max"] == 4.0
    assert (tmp_path / "out" / "campaign.png").stat().st_size > 10_000


# ------------------------------------------------------------------ command line


def test_cli_runs_a_campaign_and_prints_wall_time(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    spec = _write_spec(tmp_path, SPEC.replace("[0.3, 1.0]", "[1.0]").replace(
        "[30.0, 60.0]", "[30.0]"))
    rc = main(["campaign", str(spec), "--out", str(tmp_path / "out"), "--jobs", "1", "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "campaign tiny: 1 variants (1 run on this process, 0 from earlier sessions)" in text
    assert "[PASS] pass_rate: 1 (limit 0.75)" in text
    assert "wall time " in text and " variants/s" in text
    assert text.rstrip().endswith("PASSED")
    rc = main(["campaign", str(spec), "--out", str(tmp_path / "out"), "--list"])
    listed = capsys.readouterr().out.strip().splitlines()
    assert rc == 0 and len(listed) == 1 and listed[0].startswith(expand(load_campaign(spec))[0].id)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["nope"], "error: unknown campaign 'nope'; expected a bundled name"),
        (["eps-speed-calibration", "--jobs", "0"], "error: --jobs must be >= 1, got 0"),
        (["eps-speed-calibration", "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1"],
         "error: --jobs and --scheduler exclude each other"),
    ],
    ids=["unknown", "jobs0", "jobs+scheduler"],
)
def test_cli_usage_errors_exit_2(args: list[str], message: str,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["campaign", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1


@pytest.mark.slow
def test_bundled_campaign_passes(tmp_path: Path) -> None:
    res = run_campaign(load_campaign("eps-speed-calibration"), out_dir=tmp_path / "b",
                       progress=False)
    assert res.status == 0, res.summary["verdict"]
    assert res.summary["passed"] == 15


@pytest.mark.slow
@pytest.mark.multiprocess
def test_bundled_fault_campaign_sample_same_table_on_pool_and_dask(tmp_path: Path) -> None:
    """The bundled fault campaign, 2 variants of each sweep: its floors, the same table."""
    pytest.importorskip("distributed", reason="the dask extra (in the test extra) is missing")
    import re

    from steer_sil.harness.campaign import bundled as bundled_specs

    bundled = Path(bundled_specs.__file__).resolve().parent / "fault-injection.toml"
    text, n = re.subn(r"(?m)^samples = \d+", "samples = 2", bundled.read_text("utf-8"))
    assert n >= 10  # every sweep cut to two variants
    text = text.replace('name = "fault-injection"', 'name = "fault-injection-sample"', 1)
    spec_path = tmp_path / "fault-injection-sample.toml"
    spec_path.write_text(text, encoding="utf-8")
    pool = run_campaign(load_campaign(spec_path), out_dir=tmp_path / "pool", jobs=2,
                        progress=False)
    assert pool.status == 0, pool.summary["verdict"]
    f = pool.summary["faults"]
    assert f["fault_runs"] > 0 and f["clean_runs"] > 0, f
    script = tmp_path / "dask_campaign.py"
    script.write_text(DASK_SCRIPT, encoding="utf-8")
    scratch = tmp_path / "dask-scratch"
    proc = subprocess.run([sys.executable, str(script), str(spec_path), str(tmp_path / "dask"),
                           str(scratch)], capture_output=True, text=True, timeout=1800,
                          cwd=tmp_path, env={**os.environ, "DASK_TEMPORARY_DIRECTORY": str(scratch)})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "dask" / "results.csv").read_bytes() == \
        (tmp_path / "pool" / "results.csv").read_bytes()


def test_docs_spec_example_is_valid(tmp_path: Path) -> None:
    """The spec in docs/campaigns.md's reference section loads and expands."""
    docs = Path(__file__).resolve().parents[1] / "docs" / "campaigns.md"
    if not docs.is_file():  # pragma: no cover - docs are not installed with the wheel
        pytest.skip("docs/campaigns.md is not beside the tests")
    text = docs.read_text(encoding="utf-8")
    block = text.split("<!-- spec-example -->", 1)[1].split("```toml", 1)[1].split("```", 1)[0]
    spec = tmp_path / "example.toml"
    spec.write_text(textwrap.dedent(block), encoding="utf-8")
    variants = expand(load_campaign(spec))
    assert len(variants) > 1


def test_progress_bar_on_request_leaves_no_thread(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    spec = load_campaign(_write_spec(tmp_path))
    fake = Recording(fake=lambda t: VariantResult(t.variant_id, "passed", {
        "passed": True, "reason": "ok", "criteria": [], "metrics": {}}))
    run_campaign(spec, out_dir=tmp_path / "out", executor=fake, progress=True)
    err = capsys.readouterr().err
    assert "tiny: 100%" in err and "4/4" in err and "passed=4" in err


def test_without_a_terminal_progress_is_a_line_every_few_seconds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # in CI or under nohup a campaign printed nothing until its end
    spec = load_campaign(_write_spec(tmp_path))
    fake = Recording(fake=lambda t: VariantResult(t.variant_id, "passed", {
        "passed": True, "reason": "ok", "criteria": [], "metrics": {}}))
    run_campaign(spec, out_dir=tmp_path / "out", executor=fake)  # stderr is no terminal here
    err = capsys.readouterr().err
    assert "tiny: 4/4 variants (passed 4, failed 0, errors 0)" in err and "ended" in err
    assert "\r" not in err


def test_doctests() -> None:
    import doctest

    from steer_sil.harness.campaign import run as cp_run

    for module in (cp_spec, cp_faults, cp_run):
        result = doctest.testmod(module)
        assert result.attempted > 0 and result.failed == 0, module.__name__


# ------------------------------------------------------------------ Ctrl-C stops the cluster

LONG_SPEC = SPEC.replace('scenario = "tiny.toml"', 'scenario = "long.toml"')

DASK_SIGINT_SCRIPT = """\
import sys
from distributed import Client, LocalCluster
from steer_sil.harness.cli.main import main

if __name__ == "__main__":
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, local_directory=sys.argv[3]) as cluster:
        rc = main(["campaign", sys.argv[1], "--out", sys.argv[2], "--scheduler",
                   cluster.scheduler_address, "--quiet"])
        with Client(cluster.scheduler_address) as client:
            busy = sum(len(keys) for keys in client.processing().values())
        print(f"still processing: {busy}", flush=True)
    sys.exit(rc)
"""


def _interrupt_when_running(cmd: list[str], out: Path, tmp_path: Path,
                            env: dict[str, str] | None = None) -> tuple[int, str, str, float]:
    """Start a campaign, SIGINT it once two variants run; (status, out, err, s to exit)."""
    # SIGINT as a terminal's Ctrl-C delivers it (a test worker may start children with it
    # ignored, and a program keeps an ignored SIGINT ignored)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 300.0
        while len(list(out.glob("runs/*/plant_truth.csv"))) < 2:  # two variants are running
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        stdout, stderr = proc.communicate(timeout=120)
        return proc.returncode, stdout, stderr, time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _long_spec(tmp_path: Path) -> Path:
    spec = _write_spec(tmp_path, LONG_SPEC)
    (tmp_path / "long.toml").write_text(TINY.replace("duration_s = 0.3", "duration_s = 120.0"),
                                        encoding="utf-8")
    return spec


@pytest.mark.multiprocess
def test_ctrl_c_stops_the_running_variants_of_a_local_pool(tmp_path: Path) -> None:
    # the pool waited for its running variants: 25-68 s of silence before exit
    spec = _long_spec(tmp_path)
    out = tmp_path / "out"
    status, _, err, took = _interrupt_when_running(
        [sys.executable, "-m", "steer_sil.harness.cli", "campaign", str(spec), "--out", str(out),
         "--jobs", "2", "--quiet"], out, tmp_path)
    assert status == 130, err
    assert "campaign interrupted: 4 unfinished variant(s) cancelled" in err, err
    assert took < 30.0, took  # not the 120 s of a variant
    assert "Traceback" not in err


@pytest.mark.multiprocess
def test_ctrl_c_of_a_dask_campaign_leaves_no_task_running_on_the_cluster(tmp_path: Path) -> None:
    pytest.importorskip("distributed", reason="the dask extra (in the test extra) is missing")
    spec = _long_spec(tmp_path)
    script = tmp_path / "dask_sigint.py"
    script.write_text(DASK_SIGINT_SCRIPT, encoding="utf-8")
    out = tmp_path / "dask"
    scratch = tmp_path / "dask-scratch"
    status, stdout, err, took = _interrupt_when_running(
        [sys.executable, str(script), str(spec), str(out), str(scratch)], out, tmp_path,
        env={**os.environ, "DASK_TEMPORARY_DIRECTORY": str(scratch)})
    assert status == 130, stdout + err
    assert "campaign interrupted: 4 unfinished variant(s) cancelled" in err, err
    assert "still processing: 0" in stdout, stdout + err
    assert took < 60.0, took


# ------------------------------------------------------------------ no shared file system


def _wait_for(path: Path, proc: subprocess.Popen[str], what: str, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.is_file():
        assert proc.poll() is None, f"{what} ended: {proc.communicate()}"
        assert time.monotonic() < deadline, f"no {what} after {timeout_s} s"
        time.sleep(0.05)


@pytest.mark.multiprocess
def test_a_worker_without_the_campaign_folder_ships_its_run_folders_back(
    serial: cp.CampaignOutcome, tmp_path: Path
) -> None:
    # with a worker in its own mount namespace the campaign exited 0 PASSED with runs/
    # empty on the client, run_dir pointing nowhere, and the next run redid everything
    pytest.importorskip("distributed", reason="the dask extra (in the test extra) is missing")
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("a worker in a mount namespace of its own needs root and unshare")
    hidden = tmp_path / "client-only"  # the worker sees an empty tmpfs here
    hidden.mkdir()
    sched_file = tmp_path / "scheduler.json"
    scratch = tmp_path / "scratch"
    env = {**os.environ, "DASK_TEMPORARY_DIRECTORY": str(scratch)}
    dask_cli = [sys.executable, "-m", "dask"]
    sched = subprocess.Popen([*dask_cli, "scheduler", "--host", "127.0.0.1", "--port", "0",
                              "--no-dashboard", "--scheduler-file", str(sched_file)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    worker = None
    try:
        _wait_for(sched_file, sched, "scheduler")
        probe = subprocess.run(["unshare", "-m", "true"], capture_output=True, check=False)
        if probe.returncode != 0:
            pytest.skip(f"no mount namespace here: {probe.stderr.decode().strip()}")
        worker = subprocess.Popen(
            ["unshare", "-m", "--propagation", "private", "sh", "-c",
             f"mount -t tmpfs tmpfs '{hidden}' && exec \"$@\"", "sh", *dask_cli, "worker",
             "--scheduler-file", str(sched_file), "--nthreads", "1", "--nworkers", "1",
             "--no-dashboard", "--host", "127.0.0.1"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
        addr = json.loads(sched_file.read_text())["address"]
        spec = serial.out_dir.parent / "tiny-campaign.toml"
        out = hidden / "campaign"
        deadline = time.monotonic() + 120.0
        while True:  # until the worker has joined
            from distributed import Client

            with Client(addr, timeout="30s") as c:
                if c.scheduler_info()["workers"]:
                    break
            assert worker.poll() is None, worker.communicate()
            assert time.monotonic() < deadline, "the worker did not join"
            time.sleep(0.2)
        proc = subprocess.run(
            [sys.executable, "-m", "steer_sil.harness.cli", "campaign", str(spec), "--out",
             str(out), "--scheduler", addr, "--quiet"],
            capture_output=True, text=True, timeout=600, env=env)
        assert proc.returncode == serial.status, proc.stdout + proc.stderr
        assert (out / "results.csv").read_bytes() == (serial.out_dir / "results.csv").read_bytes()
        for row in _read_csv(out / "results.csv"):  # every run folder is on the client
            assert (out / row["run_dir"] / "summary.json").is_file(), row["run_dir"]
            assert (out / row["run_dir"] / "bus.log").is_file()
        again = subprocess.run(
            [sys.executable, "-m", "steer_sil.harness.cli", "campaign", str(spec), "--out",
             str(out), "--scheduler", addr, "--quiet"],
            capture_output=True, text=True, timeout=600, env=env)
        assert again.returncode == serial.status, again.stdout + again.stderr
        session = json.loads((out / "campaign.json").read_text())["sessions"][-1]
        assert session["resumed"] == 4 and session["ran"] == 0, session  # nothing redone
    finally:
        for p in (worker, sched):
            if p is not None and p.poll() is None:
                p.terminate()
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


def test_workers_of_another_version_or_without_steer_sil_are_one_line_at_start() -> None:
    mine = cp_execute.worker_versions()

    class Fake:
        def __init__(self, answer: Any) -> None:
            self.answer = answer

        def run(self, fn: Any) -> Any:
            if isinstance(self.answer, Exception):
                raise self.answer
            return self.answer

    cp_execute._check_workers(Fake({"tcp://w1:1": mine, "tcp://w2:2": mine}), "tcp://s:1")
    with pytest.raises(CampaignError, match=r"worker tcp://w2:2 has steer-sil 0\.0\.1, Python "
                                            r"3\.9; expected steer-sil .* as the client"):
        cp_execute._check_workers(Fake({"tcp://w1:1": mine,
                                        "tcp://w2:2": "steer-sil 0.0.1, Python 3.9"}), "tcp://s:1")
    with pytest.raises(CampaignError, match="cannot run steer-sil: ModuleNotFoundError"):
        cp_execute._check_workers(Fake(ModuleNotFoundError("No module named 'steer_sil'")),
                                  "tcp://s:1")
    with pytest.raises(CampaignError, match="has no worker"):
        cp_execute._check_workers(Fake({}), "tcp://s:1")

"""docs/scenario-keys.md is generated from the loader's schema and kept in step with it."""

from __future__ import annotations

import dataclasses
import difflib
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from steer_sil.harness.cli.main import main
from steer_sil.harness.scenario import model as sc
from steer_sil.harness.scenario.doc import (
    COMMAND,
    ScenarioDocError,
    field_docs,
    scenario_keys_markdown,
    table_docs,
)

DOC = Path(__file__).resolve().parents[1] / "docs" / "scenario-keys.md"


def test_docs_scenario_keys_is_up_to_date() -> None:
    """The committed reference equals what the code generates now."""
    want = scenario_keys_markdown()
    assert DOC.is_file(), f"{DOC} is missing; generate it with: {COMMAND}"
    have = DOC.read_text(encoding="utf-8")
    if have != want:
        diff = "".join(list(difflib.unified_diff(
            have.splitlines(keepends=True), want.splitlines(keepends=True),
            "docs/scenario-keys.md (committed)", "generated from the code", n=1))[:40])
        pytest.fail(f"docs/scenario-keys.md differs from the scenario loader's schema; "
                    f"regenerate it with: {COMMAND}\n{diff}", pytrace=False)


def test_a_stale_reference_fails_and_names_the_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Anti test: the drift test fails on a file that differs, and says how to regenerate it."""
    stale = tmp_path / "scenario-keys.md"
    stale.write_text(scenario_keys_markdown().replace("| `restart_after_s` |", "| `restart_after` |"),
                     encoding="utf-8")
    monkeypatch.setattr(sys.modules[__name__], "DOC", stale)
    with pytest.raises(pytest.fail.Exception, match=re.escape(f"regenerate it with: {COMMAND}")):
        test_docs_scenario_keys_is_up_to_date()


def _documented_keys(text: str) -> dict[str, set[str]]:
    """Table header -> keys, from the Markdown tables of the reference."""
    out: dict[str, set[str]] = {}
    header = ""
    for line in text.splitlines():
        m = re.match(r"^### `(\[\[?[^`]+\]\]?)`$", line)
        if m:
            header = m.group(1).strip("[]")
            out.setdefault(header, set())
        m = re.match(r"^\| `([^`]+)` \|", line)
        if m and header:
            out[header].add(m.group(1))
    return out


def test_every_key_of_every_bundled_scenario_is_documented() -> None:
    keys = _documented_keys(scenario_keys_markdown())
    seen = 0
    for name in sc.bundled_scenarios():
        data = sc.load_scenario(name).data
        for table, values in data.items():
            if table == "timing":  # nested tables, checked by the next test
                continue
            assert table in keys, f"{name}: table [{table}] is not in the reference"
            entries = values if isinstance(values, list) else [values]  # [[faults]], [[diag]]
            for entry in entries:
                for key in entry:
                    assert key in keys[table], f"{name}: {table}.{key} is not in the reference"
                    seen += 1
    assert seen > 50


def test_the_harness_dataclasses_are_documented_key_by_key() -> None:
    keys = _documented_keys(scenario_keys_markdown())
    assert keys["scenario"] == set(sc._HEAD_KEYS)
    assert keys["ecu"] >= {"calibration", "class"} and "class_path" not in keys["ecu"]
    assert keys["faults"] == {f.name for f in dataclasses.fields(sc.FaultSpec)}
    assert keys["criteria"] >= {f.name for f in dataclasses.fields(sc.Criteria)}
    assert keys["compare"] == {"scenario"}
    from steer_sil.harness.timing import limits as tl

    assert keys["timing.defaults"] == {f.name for f in dataclasses.fields(tl.DefaultLimits)}
    assert keys["timing.latency"] == {f.name for f in dataclasses.fields(tl.LatencyLimits)}
    assert keys["timing.bus"] == {f.name for f in dataclasses.fields(tl.BusLimits)}
    message = {f.name for f in dataclasses.fields(tl.MessageLimits)} - {"message", "e2e"}
    assert keys["timing.message.<name or id>"] == message
    assert keys["timing.message.<name or id>.e2e"] == {
        f.name for f in dataclasses.fields(tl.E2EOverride)}


def test_the_documented_timing_tables_load() -> None:
    """The headers the reference gives for [timing] are the ones the loader reads."""
    scen = sc.load_scenario("eps-standstill-sine").with_values({
        "timing.defaults": {"upper_factor": 2.0},
        "timing.message": {"TAS_Torque": {"max_violations": 1, "e2e": {"data_id": 33}}},
        "timing.latency": [{"request": "TAS_Torque", "response": "ECU_MotorCmd"}],
        "timing.bus": {"load_max": 0.7},
    })
    assert scen.timing is not None and set(scen.timing) == {"defaults", "message", "latency",
                                                            "bus"}


@dataclass(frozen=True, slots=True)
class _Fault:
    """``[[faults]]``: one fault.

    Attributes
    ----------
    kind : str
        What the fault does.
    start_s, end_s : float
        When it acts, s.
    """

    kind: str
    start_s: float = 0.0
    end_s: float = 1.0


@dataclass(frozen=True)
class _ArrayFaultScenario(sc.Scenario):
    """A loaded scenario whose faults are an array of tables (the loader's next form)."""

    faults: tuple[_Fault, ...] = field(default=())  # type: ignore[assignment]


def test_a_table_follows_the_dataclass_the_loader_uses() -> None:
    """Anti test: when Scenario.faults becomes a tuple of a dataclass, the reference follows."""
    docs = table_docs("faults", _ArrayFaultScenario)
    assert [t.header for t in docs] == ["[[faults]]"]
    assert [(k.key, k.type, k.default) for k in docs[0].keys] == [
        ("kind", "string", "required"), ("start_s", "float", "`0.0`"), ("end_s", "float", "`1.0`")]
    assert docs[0].keys[2].description == "When it acts, s."
    text = scenario_keys_markdown(scenario_type=_ArrayFaultScenario)
    assert "### `[[faults]]`" in text and "| `kind` | string | required | What the fault does. |" \
        in text
    assert text != scenario_keys_markdown()  # so the drift test would ask for a new file


def test_a_harness_table_without_a_dataclass_is_an_error() -> None:
    with pytest.raises(ScenarioDocError, match=r"^harness table \[extra\] has no field 'extra' "
                       r"in Scenario; expected a dataclass"):
        scenario_keys_markdown(harness_tables=(*sc.HARNESS_TABLES, "extra"))


def test_numpydoc_entries_with_several_names_share_their_description() -> None:
    from steer_sil.harness.systems.tractor.system import TractorCriteria
    from steer_sil.harness.timing.limits import DefaultLimits

    d = field_docs(DefaultLimits)
    assert d["max_crc_failures_per_id"] == d["max_violations_per_id"] != ""
    t = field_docs(TractorCriteria)
    assert t["settling_time_max_s"] == t["overshoot_max_deg"] != ""
    assert all(t.values())


def test_cli_prints_and_writes_the_reference(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenario-keys"]) == 0
    printed = capsys.readouterr().out
    assert printed == scenario_keys_markdown()
    out = tmp_path / "keys.md"
    assert main(["scenario-keys", "--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == printed
    assert capsys.readouterr().err.strip() == f"wrote {out}"


def test_cli_refuses_an_unwritable_file(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "no-such-folder" / "keys.md"
    assert main(["scenario-keys", "--out", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: cannot write {str(bad)!r}: ") and err.count("\n") == 1


def test_optional_and_array_types_are_written_as_toml_types() -> None:
    from steer_sil.harness.systems.tractor.system import GuidanceSpec

    rows = {k.key: k for k in table_docs("faults")[0].keys}
    assert rows["restart_after_s"].type == "float" and rows["restart_after_s"].default == "not set"
    from steer_sil.harness.scenario.doc import _key_rows

    g = {k.key: k for k in _key_rows(GuidanceSpec)[0]}
    assert g["set_points"].type == "array of arrays of floats"
    assert g["set_points"].default == "`[]`"

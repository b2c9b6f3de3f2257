"""User ECU classes (issue 8 item 4): loading, the spec the ECU process imports, runs.

The example ECU ``examples/user_ecu/p_lead_ecu.py`` is loaded by file path (it is
not installed); a class defined in this module runs as a separate ECU process.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Collection, Sequence
from pathlib import Path

import pytest

from steer_sil.harness import systems
from steer_sil.harness.nodes.ecu import (
    EcuConfigError,
    EcuCore,
    ecu_class_spec,
    load_ecu_class,
    make_ecu,
)
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import load_scenario
from steer_sil.harness.systems.base import EcuBase
from steer_sil.harness.systems.eps.frames import MotorCmd

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "user_ecu"
EXAMPLE_SPEC = f"{EXAMPLE / 'p_lead_ecu.py'}:PLeadAssistEcu"

PLeadAssistEcu = load_ecu_class(EXAMPLE_SPEC)
_example = __import__("sys").modules[PLeadAssistEcu.__module__]


class ModuleEcu(PLeadAssistEcu):  # type: ignore[misc, valid-type]
    """The example ECU as a class of this test module (what a user's test does)."""


class MistunedEcu(PLeadAssistEcu):  # type: ignore[misc, valid-type]
    """The example with a rotor resistance 60 % too high: the field is misoriented."""

    def __init__(self, scenario, codec):  # type: ignore[no-untyped-def]
        wrong = dataclasses.replace(_example.MotorModel(), rotor_resistance_ohm=0.0144)
        super().__init__(scenario, codec, motor=wrong)


class StatusOnly(EcuBase):
    inputs = ("TAS_Torque",)
    outputs = ("ECU_Status",)

    def step(self, t: float, due: Collection[str]) -> Sequence[object]:
        return [MotorCmd(0.0, 0.0, 0.0, 0.0, False)]  # not among its outputs


class NotAnEcu:
    def __init__(self, scenario: object, codec: object) -> None:
        pass


class UnknownMessage(EcuBase):
    inputs = ("TAS_Torque", "NoSuchMessage")
    outputs = ("ECU_Status",)


def _short(duration_s: float = 1.5):  # type: ignore[no-untyped-def]
    return load_scenario("eps-standstill-sine").with_values({"duration_s": duration_s})


def _criteria(summary: dict) -> dict:  # type: ignore[type-arg]
    return {c["name"]: c for c in summary["criteria"]}


# ------------------------------------------------------------------ loading


def test_file_form_loads_the_class_once() -> None:
    again = load_ecu_class(EXAMPLE_SPEC)
    assert again is PLeadAssistEcu
    assert PLeadAssistEcu.__name__ == "PLeadAssistEcu"
    assert issubclass(PLeadAssistEcu, EcuBase)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("no_colon", "expected 'package.module:ClassName' or 'path/to/file.py:ClassName'"),
        ("/nowhere/ecu.py:Ecu", "file '/nowhere/ecu.py' not found"),
        (f"{EXAMPLE / 'p_lead_ecu.py'}:Nope", "has no 'Nope'"),
        ("no_such_module_xyz:Ecu", "cannot import 'no_such_module_xyz'"),
        ("os:sep", "is a str, expected a class"),
    ],
    ids=["no-colon", "missing-file", "missing-class", "missing-module", "not-a-class"],
)
def test_load_errors_are_one_line(spec: str, message: str) -> None:
    with pytest.raises(EcuConfigError) as e:
        load_ecu_class(spec)
    assert message in str(e.value)
    assert "\n" not in str(e.value)


def test_a_broken_file_is_reported(tmp_path: Path) -> None:
    bad = tmp_path / "broken_ecu.py"
    bad.write_text("raise RuntimeError('boom')\n")
    with pytest.raises(EcuConfigError, match=r"importing .*broken_ecu.py' failed: RuntimeError: boom"):
        load_ecu_class(f"{bad}:Ecu")


def test_spec_reloads_the_same_class() -> None:
    for cls in (PLeadAssistEcu, ModuleEcu):
        assert load_ecu_class(ecu_class_spec(cls)) is cls
    # a file-loaded module has no importable name: the spec is the absolute file
    assert ecu_class_spec(PLeadAssistEcu) == EXAMPLE_SPEC


def test_spec_refuses_a_class_inside_a_function() -> None:
    class Local(PLeadAssistEcu):  # type: ignore[misc, valid-type]
        pass

    with pytest.raises(EcuConfigError, match="defined inside a function"):
        ecu_class_spec(Local)


def test_relative_class_file_is_taken_from_the_scenario_folder(tmp_path: Path) -> None:
    text = (EXAMPLE / "standstill-p-lead.toml").read_text()
    (tmp_path / "sub").mkdir()
    f = tmp_path / "sub" / "s.toml"
    f.write_text(text.replace('"p_lead_ecu.py:', '"ecus/my_ecu.py:'))
    scen = load_scenario(f)
    assert scen.ecu.class_path == f"{tmp_path / 'sub' / 'ecus' / 'my_ecu.py'}:PLeadAssistEcu"
    # a module form stays as it is
    f.write_text(text.replace('"p_lead_ecu.py:', '"my_pkg.ecu:'))
    assert load_scenario(f).ecu.class_path == "my_pkg.ecu:PLeadAssistEcu"


def test_make_ecu_refuses_what_is_no_ecu() -> None:
    system = systems.get("eps")
    codec = systems.codec_for(system)
    scen = _short()
    with pytest.raises(EcuConfigError, match="is not an ECU adapter: it lacks inputs, outputs"):
        make_ecu(system, scen, codec, NotAnEcu)
    with pytest.raises(EcuConfigError, match="names message 'NoSuchMessage'"):
        make_ecu(system, scen, codec, UnknownMessage)


def test_core_refuses_a_frame_outside_the_outputs() -> None:
    system = systems.get("eps")
    codec = systems.codec_for(system)
    core = EcuCore(make_ecu(system, _short(), codec, StatusOnly), codec)
    with pytest.raises(EcuConfigError, match=r"returned a MotorCmd frame \(ECU_MotorCmd\), "
                       r"which is not among its outputs \['ECU_Status'\]"):
        core.cycle(0.0, ["ECU_Status"])


# ------------------------------------------------------------------ runs


def test_example_ecu_passes_the_standstill_criteria_in_process(tmp_path: Path) -> None:
    out = run_scenario(_short(2.0), bus="virtual", out_dir=tmp_path / "run", report=False,
                       ecu_class=PLeadAssistEcu)
    s = out.summary
    crit = _criteria(s)
    assert out.status == 0, s["reason"]
    assert crit["torque_tracking"]["value"] < 0.03
    assert 1.0 <= crit["hand_torque_peak"]["value"] <= 4.5
    assert s["ecu"] == EXAMPLE_SPEC
    ecu = json.loads((out.run_dir / "ecu.json").read_text())
    assert set(ecu["controller"]["inputs"]) == {"TAS_Torque", "INV_Rotor"}


def test_a_mistuned_user_ecu_fails_the_same_criteria(tmp_path: Path) -> None:
    out = run_scenario(_short(2.0), bus="virtual", out_dir=tmp_path / "run", report=False,
                       ecu_class=MistunedEcu)
    crit = _criteria(out.summary)
    assert out.status == 1
    assert not crit["torque_tracking"]["passed"], crit["torque_tracking"]


@pytest.mark.multiprocess
def test_class_of_a_test_module_runs_as_the_ecu_process(tmp_path: Path) -> None:
    out = run_scenario(_short(1.5), bus="udp_multicast", out_dir=tmp_path / "run",
                       report=False, ecu_class=ModuleEcu, start_timeout_s=60.0)
    s = out.summary
    assert s["processes"]["kind"] == "processes"
    assert s["processes"]["exit_status"] == {"plant": 0, "ecu": 0, "recorder": 0}
    assert out.status == 0, s["reason"]
    assert s["ecu"].endswith(":ModuleEcu")
    ecu = json.loads((out.run_dir / "ecu.json").read_text())
    assert ecu["controller"]["inputs"]["TAS_Torque"]["ok_frames"] == 1500


@pytest.mark.multiprocess
def test_scenario_naming_the_example_ecu_runs_on_processes(tmp_path: Path) -> None:
    scen = load_scenario(EXAMPLE / "standstill-p-lead.toml").with_values({"duration_s": 1.5})
    out = run_scenario(scen, bus="udp_multicast", out_dir=tmp_path / "run", report=False,
                       start_timeout_s=60.0)
    assert out.status == 0, out.summary["reason"]
    assert out.summary["ecu"] == EXAMPLE_SPEC

"""``summary.json``: its schema, the summary of a run and the run folder's outputs."""

from __future__ import annotations

import contextlib
import json
import math
import signal
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from steer_sil.harness import systems
from steer_sil.harness.faults.judge import judge_faults
from steer_sil.harness.nodes.ecu import (
    EcuConfigError,
    ecu_class_spec,
)
from steer_sil.harness.nodes.node import (
    Mode,
    write_json,
)
from steer_sil.harness.run.analysis import RunContext, RunData, analyse, read_json
from steer_sil.harness.run.report import write_report
from steer_sil.harness.scenario.model import Scenario
from steer_sil.harness.transport import (
    TransportError,
    capabilities,
)

__all__ = ["SCHEMA_VERSION", "build_summary", "summary_schema", "write_outputs"]


DT_S = 1e-3
SCHEMA_VERSION = "2.1"
"""Version of ``summary.json`` (``steer_sil/harness/summary.schema.json``)."""
def summary_schema() -> dict[str, Any]:
    """The JSON Schema of ``summary.json`` shipped in the package."""

    text = (resources.files("steer_sil.harness.run") / "summary.schema.json").read_text("utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


def _strict(obj: Any) -> Any:
    """A JSON-ready copy without NaN/Infinity (None instead)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):
        return _strict(obj.item())
    return obj


def _in_process(bus: str) -> bool:
    """Whether the run's nodes were threads of one process (its bus's transport says so)."""
    try:
        return capabilities(bus).in_process
    except TransportError:
        return False


def build_summary(
    run_dir: Path,
    scen: Scenario,
    *,
    mode: Mode | None = None,
    bus: str | None = None,
    codes: Mapping[str, int] | None = None,
    interrupted: str | None = None,
    launcher_wall_s: float | None = None,
    external_ecu: bool = False,
    pace: float | None = None,
    ecu_class: str | None = None,
    plots: bool = True,
) -> tuple[dict[str, Any], RunData]:
    """Analyse a run folder: the summary (strict JSON-ready) and the decoded data.

    Works on any run folder, also one made by starting ``plant``, ``ecu`` and
    ``record`` by hand: what the launcher knows (mode, bus, pace) comes from
    ``plant.json`` when not given. :func:`write_outputs` writes the files;
    ``plots=False`` leaves out the analysis' own figures (``timing.png``).
    """

    system = systems.get(scen.system)
    codec = systems.codec_for(system)
    plant = read_json(run_dir / "plant.json")
    mode = mode or Mode(plant.get("mode", Mode.LOCKSTEP.value))
    bus = bus or str(plant.get("bus", ""))
    pace = pace if pace is not None else float(plant.get("pace", 1.0))
    ctx = RunContext(mode=mode, dt_s=float(plant.get("dt_s", DT_S)), pace=pace, bus=bus)
    part, data = analyse(run_dir, scen, system, ctx, codec,
                         has_ecu_report=not external_ecu, plots=plots)

    faults = judge_faults(scen, system, codec, ctx, data, part["nodes"], dict(codes or {}),
                          part["criteria"])
    part["criteria"] = [*part["criteria"], *(c.to_dict() for c in faults.criteria)]
    criteria = part["criteria"]
    passed = all(c["passed"] for c in criteria) and interrupted is None and bool(plant)
    failed = [c["name"] for c in criteria if not c["passed"]]
    if interrupted is not None:
        reason = f"interrupted ({interrupted})"
    elif not plant:
        reason = "no plant report (plant.json): the plant did not finish"
    elif passed:
        reason = "all criteria passed"
    else:
        reason = "failed: " + ", ".join(failed)
        end = plant.get("end_reason")
        if end and end != "end of scenario":
            reason += f"; {end}"
    codes = dict(codes or {})
    ecu_rc = codes.get("ecu")
    threads = _in_process(bus)
    if ecu_rc is not None and ecu_rc < 0 and not threads:
        with contextlib.suppress(ValueError):
            reason += f"; ECU process ended by signal {-ecu_rc} ({signal.Signals(-ecu_rc).name})"
    summary: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "scenario": {"name": scen.name, "system": scen.system, "description": scen.description,
                     "source": scen.source},
        "mode": mode.value,
        "bus": bus,
        "pace": pace,
        "ecu": "external" if external_ecu else (ecu_class or scen.ecu.class_path or "system"),
        "passed": passed,
        "reason": reason,
        "launcher_wall_time_s": launcher_wall_s,
        **{k: v for k, v in part.items() if k != "nodes"},
        "processes": {"kind": "threads" if threads else "processes",
                      "exit_status": codes},
        "nodes": part["nodes"],
        "scenario_definition": scen.to_dict(),
    }
    if scen.faults:
        summary["faults"] = faults.entries
    elif faults.false_positive is not None:
        summary["false_positive"] = faults.false_positive
    return _strict(summary), data


def write_outputs(
    run_dir: Path, scen: Scenario, summary: Mapping[str, Any], data: RunData, *,
    report: bool = True,
) -> None:
    """Write ``summary.json`` and, with ``report``, ``report.png``."""

    write_json(run_dir / "summary.json", _strict(dict(summary)))
    if report:
        write_report(run_dir / "report.png", data, summary, systems.get(scen.system).panels(scen))


def _ecu_label(cls: type) -> str:
    """``module:Class`` or ``/path/file.py:Class`` of a user ECU class (for the summary)."""

    try:
        return ecu_class_spec(cls)
    except EcuConfigError:
        return f"{cls.__module__}:{cls.__qualname__}"



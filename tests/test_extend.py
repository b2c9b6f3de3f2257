"""The public surface for out-of-tree code (steer_sil.extend); the examples use only it and
steer_sil; the paths earlier documents called public still import, with a warning."""

from __future__ import annotations

import ast
import importlib
import warnings
from pathlib import Path

import pytest

import steer_sil.extend as extend

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_every_name_of_the_surface_resolves() -> None:
    for name in extend.__all__:
        assert getattr(extend, name) is not None, name
    for name in ("System", "PlantAdapter", "EcuAdapter", "EcuBase", "Codec", "FrameSpec",
                 "Scenario", "Section", "Criterion", "Evaluation", "Panel"):
        assert name in extend.__all__


def test_the_examples_import_only_the_public_surface() -> None:
    files = sorted(EXAMPLES.rglob("*.py"))
    assert len(files) > 5
    bad = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                if name.split(".")[0] == "steer_sil" and name not in ("steer_sil",
                                                                       "steer_sil.extend"):
                    bad.append(f"{path.relative_to(EXAMPLES)}:{node.lineno}: {name}")
    assert bad == []


@pytest.mark.parametrize(("old", "name", "new"), [
    ("steer_sil.harness.system", "EcuBase", "steer_sil.extend"),
    ("steer_sil.harness.system", "PlantAdapter", "steer_sil.extend"),
    ("steer_sil.harness.codec", "Codec", "steer_sil.extend"),
    ("steer_sil.harness.codec", "FrameSpec", "steer_sil.extend"),
    ("steer_sil.harness.frames", "saturating", "steer_sil.extend"),
    ("steer_sil.harness.frames", "TasTorque", "steer_sil.extend"),
    ("steer_sil.harness.node", "Mode", "steer_sil.extend"),
    ("steer_sil.harness.analysis", "RunData", "steer_sil.extend"),
    ("steer_sil.harness.scenario", "Scenario", "steer_sil.extend"),
    ("steer_sil.harness.scenario", "build_table", "steer_sil.extend"),
    ("steer_sil.harness.campaign", "run_campaign", "steer_sil.harness.campaign.run"),
    ("steer_sil.harness.timing", "analyse", "steer_sil.harness.timing.engine"),
    ("steer_sil.harness.timing_limits", "load_limits", "steer_sil.harness.timing.limits"),
    ("steer_sil.harness.replay_ecu", "replay_ecu", "steer_sil.harness.replay.ecu"),
    ("steer_sil.harness.logtools", "read_log", "steer_sil.harness.logs.read"),
], ids=lambda v: v if isinstance(v, str) else None)
def test_an_old_public_path_still_imports_and_warns(old: str, name: str, new: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        obj = getattr(importlib.import_module(old), name)
    assert obj is getattr(importlib.import_module(new), name)
    assert any(issubclass(w.category, DeprecationWarning) and old in str(w.message)
               for w in caught), [str(w.message) for w in caught]


def test_the_package_itself_warns_nothing() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        for name in ("steer_sil.harness.scenario.model", "steer_sil.harness.campaign.run",
                     "steer_sil.harness.timing.engine", "steer_sil.extend"):
            importlib.import_module(name)

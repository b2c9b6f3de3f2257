"""Imports run downward only: plant < ecu < harness < the package root; no cycle.

The checker (tests/layers.py) reads the source with ``ast``; the tests below run it
on the package as installed and on small planted trees, to show that it fails.
"""

from __future__ import annotations

from pathlib import Path

import layers

import steer_sil

ROOT = Path(steer_sil.__file__).resolve().parents[1]
"""The folder that holds ``steer_sil/`` (``src/`` of a checkout, or site-packages)."""


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        p = tmp_path / "steer_sil" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text, encoding="utf-8")
    for pkg in ("", "plant", "ecu", "harness"):
        init = tmp_path / "steer_sil" / pkg / "__init__.py"
        if not init.exists():
            init.parent.mkdir(parents=True, exist_ok=True)
            init.write_text("", encoding="utf-8")
    return tmp_path


def test_the_package_has_its_layers() -> None:
    found = layers.modules(ROOT)
    for pkg in ("steer_sil.plant", "steer_sil.ecu", "steer_sil.harness", "steer_sil.dbc"):
        assert pkg in found
    assert len(found) > 100


def test_every_import_runs_downward() -> None:
    assert layers.layer_violations(layers.all_imports(ROOT)) == []


def test_no_module_level_import_cycle() -> None:
    assert layers.cycles(layers.all_imports(ROOT)) == []


def test_imports_inside_functions_only_for_optional_heavy_dependencies() -> None:
    assert layers.lazy_violations(layers.all_imports(ROOT)) == []


def test_the_checker_fails_on_a_planted_upward_import(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "plant/model.py": "from steer_sil.harness.nodes import x\n",
        "ecu/law.py": "import can\nfrom steer_sil.plant import model\n",
        "harness/nodes.py": "from steer_sil.ecu import law\nx = 1\n",
        "plant/ok.py": "import math\n\nimport numpy as np\nfrom scipy import integrate\n",
    })
    bad = layers.layer_violations(layers.all_imports(root))
    assert len(bad) == 2, bad
    assert "steer_sil.plant.model -> steer_sil.harness.nodes (imports upward or sideways)" \
        in bad[1]
    assert bad[0].endswith("steer_sil.ecu.law -> can (ecu may import only the standard "
                           "library and numpy, scipy, tomli)")


def test_the_checker_fails_on_an_upward_import_under_type_checking(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "ecu/law.py": ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                       "    from steer_sil.harness import api\n"),
        "harness/api.py": "",
    })
    bad = layers.layer_violations(layers.all_imports(root))
    assert [b.split(": ", 1)[1] for b in bad] == [
        "steer_sil.ecu.law -> steer_sil.harness.api (imports upward or sideways)"]


def test_the_checker_finds_a_planted_cycle(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "harness/a.py": "from steer_sil.harness import b\n",
        "harness/b.py": "from steer_sil.harness.c import x\n",
        "harness/c.py": "from . import a\nx = 1\n",
        # imports inside functions and for type checking run later: no cycle
        "harness/d.py": "def f():\n    from steer_sil.harness import e\n",
        "harness/e.py": "from steer_sil.harness import d\n",
    })
    found = layers.all_imports(root)
    assert layers.cycles(found) == [
        ["steer_sil.harness.a", "steer_sil.harness.b", "steer_sil.harness.c"]]
    assert layers.lazy_violations(found) == [
        f"{root / 'steer_sil/harness/d.py'}:2: steer_sil.harness.d imports steer_sil.harness.e "
        "inside a function (not an optional heavy dependency) without a comment"]


def test_an_optional_heavy_import_inside_a_function_needs_its_comment(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "harness/plot.py": ("def draw():\n    # heavy: only when a figure is drawn\n"
                            "    import matplotlib\n\n\ndef bare():\n    import matplotlib\n"),
    })
    assert layers.lazy_violations(layers.all_imports(root)) == [
        f"{root / 'steer_sil/harness/plot.py'}:7: steer_sil.harness.plot imports matplotlib "
        "inside a function without a comment"]

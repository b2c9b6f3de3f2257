"""docs/architecture.md stays true: its "where to add" table names files and registries that
exist, and each worked example runs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from steer_sil.harness import systems, transport
from steer_sil.harness.faults import kinds

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"
TEXT = DOC.read_text(encoding="utf-8")
EXAMPLES = dict(re.findall(r"```python\n# example: ([a-z ]+)\n(.*?)```", TEXT, re.S))


def test_every_extension_point_has_a_row_and_a_worked_example() -> None:
    table = TEXT[TEXT.index("## Where to add"):]
    for what in ("transport", "fault kind", "command", "system", "log format"):
        assert f"| a {what} |" in table or f"| a CLI {what} |" in table, what
        assert what in EXAMPLES, what


def test_the_paths_and_registries_the_table_names_exist() -> None:
    table = TEXT[TEXT.index("## Where to add"):TEXT.index("Worked examples")]
    paths = set(re.findall(r"`(harness/[\w/]+(?:\.py)?)`", table))
    assert paths
    for p in paths:
        assert (ROOT / p).exists(), p
    assert "socketcan" in transport.BUILTIN and "eps" in systems.BUILTIN
    assert transport.ENTRY_POINT_GROUP == "steer_sil.transports"
    assert systems.ENTRY_POINT_GROUP == "steer_sil.systems"
    assert "crc" in kinds.KINDS


def test_the_layer_diagram_names_the_packages() -> None:
    diagram = TEXT[TEXT.index("## Layers"):TEXT.index("## Where to add")]
    for pkg in ("can", "transport", "logs", "faults", "scenario", "systems", "nodes", "run",
                "replay", "timing", "campaign", "cli"):
        assert (ROOT / "harness" / pkg / "__init__.py").is_file(), pkg
        assert pkg in diagram, pkg


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_a_worked_example_runs(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transport, "_registered", dict(transport._registered))
    monkeypatch.setattr(systems, "_registered", dict(systems._registered))
    monkeypatch.setattr(kinds, "KINDS", dict(kinds.KINDS))
    exec(compile(EXAMPLES[name], f"{DOC}: {name}", "exec"), {"__name__": "example"})

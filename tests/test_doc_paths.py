"""Every repository path and every ``steer-sil`` command the README and docs/ name exists."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from steer_sil.harness.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
        *sorted((ROOT / "examples").glob("*/README.md"))]
PATH_RE = re.compile(r"`((?:harness|plant|ecu|dbc|tests|examples|src|docs)/[A-Za-z0-9_./-]+)")
COMMAND_RE = re.compile(r"`steer-sil ([a-z][a-z0-9-]*)")


def _commands() -> set[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return set(sub.choices)


def test_every_named_path_exists() -> None:
    missing = []
    for doc in DOCS:
        for m in PATH_RE.finditer(doc.read_text(encoding="utf-8")):
            path = m.group(1).rstrip(".").split(":")[0]
            if not ((ROOT / path).exists() or (doc.parent / path).exists()):
                missing.append(f"{doc.relative_to(ROOT)}: {path}")
    assert missing == []


def test_every_named_command_exists() -> None:
    commands = _commands()
    unknown = sorted({f"{doc.relative_to(ROOT)}: {m.group(1)}" for doc in DOCS
                      for m in COMMAND_RE.finditer(doc.read_text(encoding="utf-8"))
                      if m.group(1) not in commands})
    assert unknown == []

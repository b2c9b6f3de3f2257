"""``steer-sil scenario-keys``: the scenario-key reference, built from the loader's schema."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.scenario.doc import ScenarioDocError, scenario_keys_markdown

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``scenario-keys``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "scenario-keys",
        help="print (or write) the scenario-key reference, docs/scenario-keys.md",
        description="Every table and key a scenario file may have, with its type, default and "
        "description, built from the scenario loader's own dataclasses and the built-in "
        "systems (harness/scenario/doc.py). `steer-sil scenario-keys --out "
        "docs/scenario-keys.md` regenerates the file of the repository.",
    )
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="write the Markdown into FILE instead of printing it")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Handler of ``scenario-keys``: 0, or a ConfigError (exit 2) when FILE cannot be written."""

    try:
        text = scenario_keys_markdown()
    except ScenarioDocError as e:
        raise ConfigError(str(e)) from e
    if args.out is None:
        sys.stdout.write(text)
        return 0
    try:
        args.out.write_text(text, encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"cannot write {str(args.out)!r}: {e.strerror or e}") from e
    print(f"wrote {args.out}", file=sys.stderr)
    return 0

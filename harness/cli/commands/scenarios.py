"""``steer-sil scenarios``: list the bundled scenarios."""

from __future__ import annotations

import argparse
from typing import Any

from steer_sil.harness.scenario.model import (
    ScenarioError,
    bundled_scenarios,
    load_scenario,
    system_scenarios,
)

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``scenarios``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "scenarios", help="list the bundled scenarios",
        description="List the bundled scenarios (names usable with `steer-sil run`).",
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Handler of ``scenarios``."""

    items = bundled_scenarios()
    for name, path in system_scenarios().items():  # brought by installed systems
        if name not in items:
            try:
                items[name] = load_scenario(path).description
            except ScenarioError as exc:
                items[name] = f"(broken: {exc})"
    width = max((len(n) for n in items), default=0)
    for name, desc in items.items():
        print(f"{name:<{width}}  {desc}")
    return 0

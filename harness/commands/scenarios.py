"""``steer-sil scenarios``: list the bundled scenarios."""

from __future__ import annotations

import argparse
from typing import Any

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
    from steer_sil.harness.scenario import bundled_scenarios

    items = bundled_scenarios()
    width = max((len(n) for n in items), default=0)
    for name, desc in items.items():
        print(f"{name:<{width}}  {desc}")
    return 0

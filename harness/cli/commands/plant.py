"""``steer-sil plant``: start the plant node alone on a bus."""

from __future__ import annotations

import argparse
from typing import Any

from steer_sil.harness.cli.commands._node import add_node_subparser

__all__ = ["add_subparser"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``plant``."""
    return add_node_subparser(
        subparsers,
        "plant",
        "start the plant node alone on a bus",
        (
            "Run the plant of SCENARIO on a bus (its sensor and actuator nodes, and the "
            "SIL/guidance node of the tractor), waiting for an ECU in lockstep. Writes "
            "plant_truth.csv and plant.json into --out."
        ),
    )

"""``steer-sil ecu``: start the ECU node alone on a bus."""

from __future__ import annotations

import argparse
from typing import Any

from steer_sil.harness.cli.commands._node import add_node_subparser

__all__ = ["add_subparser"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``ecu``."""
    return add_node_subparser(
        subparsers,
        "ecu",
        "start the ECU node alone on a bus",
        (
            "Run the ECU of SCENARIO (its calibration and options) on a bus. Writes "
            "ecu.json into --out."
        ),
    )

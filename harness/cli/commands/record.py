"""``steer-sil record``: record every frame of a bus into a log file."""

from __future__ import annotations

import argparse
from typing import Any

from steer_sil.harness.cli.commands._node import add_node_subparser

__all__ = ["add_subparser"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``record``."""
    return add_node_subparser(
        subparsers,
        "record",
        "record every frame of a bus into a log file",
        (
            "Record every frame of the bus into a python-can log (format from the suffix, "
            "default <out>/bus.log: can-utils candump format). In lockstep mode, frames "
            "are stamped with simulated time from SIL_Tick."
        ),
    )

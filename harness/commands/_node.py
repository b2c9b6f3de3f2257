"""What ``steer-sil plant``, ``ecu`` and ``record`` share: one node alone on a bus."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from steer_sil.harness.commands.run import _rt_priority, add_mode_argument, add_rt_priority_argument
from steer_sil.harness.node import Mode
from steer_sil.harness.transport import add_bus_argument

__all__ = ["add_node_subparser"]


def add_node_subparser(
    subparsers: Any, role: str, help_text: str, description: str
) -> argparse.ArgumentParser:
    """Register the subcommand of node ``role`` (``plant``, ``ecu`` or ``record``)."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        role, help=help_text, description=description
    )
    if role != "record":
        p.add_argument("--scenario", required=True, metavar="SCENARIO",
                       help="bundled scenario name or .toml path")
    add_bus_argument(p)
    add_mode_argument(p)
    if role != "record":
        add_rt_priority_argument(p)
    p.add_argument("--out", type=Path, default=Path("."), help="output folder (default .)")
    if role == "record":
        p.add_argument("--log", type=Path, default=None,
                       help="log file (default <out>/bus.log); suffix selects the format")
    p.add_argument("--ready", action="store_true",
                   help="print READY on stdout once the bus is open (used by `run`)")

    def run(args: argparse.Namespace) -> int:
        from steer_sil.harness.run import node_main

        return node_main(
            role,
            scenario=getattr(args, "scenario", None),
            bus=str(args.bus),
            mode=Mode(args.mode),
            out_dir=args.out,
            ready=args.ready,
            log_path=getattr(args, "log", None),
            rt_priority=_rt_priority(getattr(args, "rt_priority", 0)),
        )

    p.set_defaults(func=run)
    return p

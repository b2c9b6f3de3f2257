"""What ``steer-sil plant``, ``ecu`` and ``record`` share: one node alone on a bus."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from steer_sil.harness.cli.commands.run import (
    _rt_priority,
    add_mode_argument,
    add_pace_argument,
    add_rt_priority_argument,
)
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.launcher import node_main
from steer_sil.harness.transport import add_bus_argument
from steer_sil.harness.xcp.can import DEFAULT_REQUEST_ID, DEFAULT_RESPONSE_ID, XcpCanSettings

__all__ = ["add_node_subparser"]


def _run_id(text: str) -> int:
    """``--run-id``: an integer 1..65535."""
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer 1..65535, got {text!r}") from None
    if not 1 <= value <= 0xFFFF:
        raise argparse.ArgumentTypeError(f"expected an integer 1..65535, got {value}")
    return value


def _xcp(text: str) -> XcpCanSettings:
    """``--xcp REQ:RESP``: the XCP on CAN ids (integers, e.g. ``0x7B0:0x7B1``)."""
    req, sep, resp = text.partition(":")
    try:
        return XcpCanSettings(int(req, 0), int(resp, 0)) if sep else XcpCanSettings()
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected REQUEST_ID:RESPONSE_ID (e.g. 0x7B0:0x7B1), "
                                         f"got {text!r}: {e}") from None


def add_node_subparser(
    subparsers: Any, role: str, help_text: str, description: str
) -> argparse.ArgumentParser:
    """Register the subcommand of node ``role`` (``plant``, ``ecu`` or ``record``)."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        role, help=help_text, description=description
    )
    p.add_argument("--scenario", required=role != "record", metavar="SCENARIO",
                   help="bundled scenario name or .toml path"
                   + (" (record: tells the system's frames apart in lockstep)"
                      if role == "record" else ""))
    add_bus_argument(p)
    add_mode_argument(p)
    add_rt_priority_argument(p)
    add_pace_argument(p)
    p.add_argument("--out", type=Path, default=Path("."), help="output folder (default .)")
    if role == "record":
        p.add_argument("--log", type=Path, default=None,
                       help="log file (default <out>/bus.log); the suffix selects the format "
                       "(.log candump, .asc, .blf, ...)")
        p.add_argument("--also", type=Path, action="append", default=[], metavar="PATH",
                       help="a further log of the same frames (repeatable; the suffix selects "
                       "the format)")
        p.add_argument("--system", default=None,
                       help="the system, when no --scenario is given (lockstep)")
        p.add_argument("--no-stop-on-control", action="store_true",
                       help="do not stop on the plant's SIL_Control stop frame (the launcher "
                       "stops the recorder itself)")
    if role == "plant":
        p.add_argument("--peer-pid", type=int, default=None,
                       help="lockstep: the ECU's process id (its end is noticed at once)")
        p.add_argument("--progress", action="store_true",
                       help="print PROGRESS lines (JSON) on stdout")
    if role == "ecu":
        p.add_argument("--ecu-class", default=None, metavar="MODULE:CLASS",
                       help="a Python ECU class instead of the scenario's ECU")
        p.add_argument("--incarnation", type=int, default=0, help=argparse.SUPPRESS)
        p.add_argument("--xcp", type=_xcp, nargs="?", default=None, metavar="REQ:RESP",
                       const=XcpCanSettings(),
                       help="serve XCP on CAN (a bundled ECU) with these ids (default "
                       f"0x{DEFAULT_REQUEST_ID:X}:0x{DEFAULT_RESPONSE_ID:X}; "
                       "`steer-sil a2l` writes its A2L)")
    p.add_argument("--run-id", type=_run_id, default=None, metavar="N",
                   help="the run's RunId, 1..65535, carried in every SIL_* frame (used by "
                   "`run`); "
                   + ("default: a new one" if role == "plant" else
                      "default: the RunId of the first SIL_Tick heard"))
    p.add_argument("--peer-timeout", type=float, default=None, metavar="S",
                   help="lockstep liveness timeout (default 60 s)")
    p.add_argument("--ready", action="store_true",
                   help="print READY on stdout once the bus is open (used by `run`)")
    p.add_argument("--lifeline", action="store_true",
                   help="stop when stdin ends (the launcher's pipe; used by `run`)")
    p.add_argument("--batch", action="store_true",
                   help="udp_multicast: pack several frames per datagram (only between "
                   "steer-sil nodes; used by `run` on its private port)")
    p.add_argument("--inject", default="", help=argparse.SUPPRESS)
    p.add_argument("--wait-go", action="store_true",
                   help="with --lifeline: after READY, wait for a GO line on stdin before "
                   "the run (used by `run`, which starts every node at once)")

    def run(args: argparse.Namespace) -> int:
        return node_main(
            role,
            scenario=args.scenario,
            bus=str(args.bus),
            mode=Mode(args.mode),
            out_dir=args.out,
            ready=args.ready,
            log_path=getattr(args, "log", None),
            also_logs=tuple(getattr(args, "also", ())),
            rt_priority=_rt_priority(args.rt_priority),
            pace=args.pace,
            peer_pid=getattr(args, "peer_pid", None),
            peer_timeout_s=args.peer_timeout,
            lifeline=args.lifeline,
            batch=args.batch,
            progress=getattr(args, "progress", False),
            inject=args.inject,
            stop_on_control=not getattr(args, "no_stop_on_control", False),
            system_name=getattr(args, "system", None),
            ecu_class_path=getattr(args, "ecu_class", None),
            incarnation=getattr(args, "incarnation", 0),
            wait_go=args.wait_go,
            run_id=args.run_id,
            xcp=getattr(args, "xcp", None),
        )

    p.set_defaults(func=run)
    return p

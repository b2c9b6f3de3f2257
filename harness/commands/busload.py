"""``steer-sil busload``: worst-case bus load of a CAN matrix's schedule."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from steer_sil.harness.busload import BusLoadError, BusLoadReport, bus_load
from steer_sil.harness.codec import CodecError, load_database

__all__ = ["add_subparser", "format_report", "run"]

DEFAULT_LIMIT = 0.70


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``busload`` subcommand on an ``add_subparsers()`` object."""
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "busload",
        help="worst-case CAN bus load of a DBC schedule",
        description=(
            "Worst-case bus load of all periodic frames of a DBC (bit stuffing per "
            "Davis et al. 2007, interframe space included). Exit status 1 when the "
            "total exceeds --limit."
        ),
    )
    parser.add_argument(
        "dbc",
        metavar="DBC",
        nargs="?",
        default="eps",
        help="bundled matrix name or DBC file path (default: eps)",
    )
    parser.add_argument(
        "--bitrate",
        type=int,
        default=None,
        help="bitrate in bit/s (default: the DBC attribute Baudrate)",
    )
    parser.add_argument(
        "--limit",
        type=float,
        default=DEFAULT_LIMIT,
        help=f"maximum total load as a fraction (default: {DEFAULT_LIMIT:.2f})",
    )
    parser.set_defaults(func=run)
    return parser


def format_report(report: BusLoadReport) -> str:
    """The per-frame table and the total as text."""
    lines = [
        f"{'message':<16} {'id':>10} {'dlc':>3} {'cycle/ms':>8} {'bits':>5} {'load/%':>7}",
    ]
    for f in report.frames:
        ident = f"0x{f.frame_id:08X}" if f.extended else f"0x{f.frame_id:03X}"
        lines.append(
            f"{f.name:<16} {ident:>10} {f.dlc:>3} {f.cycle_ms:>8g} {f.bits:>5} "
            f"{100.0 * f.load:>7.2f}"
        )
    if report.sporadic:
        lines.append(f"sporadic, not in the total: {', '.join(report.sporadic)}")
    lines.append(
        f"total {100.0 * report.total:.2f} % of {report.bitrate} bit/s "
        f"({report.bits_per_second:.0f} bit/s, worst-case stuffing)"
    )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the bus load table; 0 within the limit, 1 above it, 2 on a usage error."""
    if not 0.0 < args.limit <= 1.0:
        print(f"error: expected --limit in (0, 1], got {args.limit}", file=sys.stderr)
        return 2
    try:
        db = load_database(args.dbc)
        report = bus_load(db, bitrate=args.bitrate)
    except (FileNotFoundError, CodecError, BusLoadError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_report(report))
    if report.total > args.limit:
        print(
            f"FAIL: total bus load {100.0 * report.total:.2f} % exceeds the limit "
            f"{100.0 * args.limit:.2f} %"
        )
        return 1
    print(f"ok: within the limit {100.0 * args.limit:.2f} %")
    return 0

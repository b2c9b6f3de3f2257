"""``steer-sil log info|cut|convert|mutate``: inspect and edit CAN logs."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from steer_sil.harness.cli.commands.replay import add_selection_arguments, selection_from_args
from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.faults.mutate import load_faults, mutate_log, parse_fault
from steer_sil.harness.logs.copy import convert_log, cut_log
from steer_sil.harness.logs.info import log_info
from steer_sil.harness.logs.read import LogError
from steer_sil.harness.logs.strict_json import write_strict_json

__all__ = ["add_subparser"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``log`` and its subcommands."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "log",
        help="inspect and edit CAN logs (info, cut, convert, mutate)",
        description="Inspect and edit CAN logs in any format python-can reads and writes "
        "(the suffix decides: .log candump, .asc, .blf, .csv, .trc, ...).",
    )
    sub = p.add_subparsers(dest="log_command", metavar="SUBCOMMAND", required=True)

    info = sub.add_parser(
        "info", help="frames per id, duration, frame kinds, DBC coverage",
        description="Frames per id (count, first/last time from the log start, mean rate), "
        "duration, error/remote/CAN FD/extended counts, channels; with --dbc the decode "
        "coverage (ids and frames known/unknown, frames whose length differs from the DBC).",
    )
    info.add_argument("log", metavar="LOG", type=Path)
    info.add_argument("--dbc", default=None, metavar="DBC",
                      help="bundled matrix name or DBC file for the coverage")
    info.add_argument("--json", type=Path, default=None, metavar="FILE",
                      help="also write the figures as JSON")
    info.set_defaults(func=_info)

    cut = _add_copy_command(
        sub, "cut", help="write the selected frames of a log to another file",
        description="Keep a time window [--start, --end) counted from the first frame, "
        "given ids, or the frames of given DBC sender nodes. Timestamps stay as recorded.",
    )
    add_selection_arguments(cut)
    cut.set_defaults(func=_cut)

    conv = _add_copy_command(
        sub, "convert", help="copy a log into another format (the suffix of OUT decides)",
        description="Copy every frame of LOG to OUT, whose suffix selects the python-can "
        "writer (as can.Logger).",
    )
    conv.set_defaults(func=_convert)

    mut = _add_copy_command(
        sub, "mutate", help="inject faults into a log, E2E-aware",
        description="Write a copy of LOG with faults injected. A fault is "
        "KIND:MESSAGE[.SIGNAL]@START-[END][:ARG], the window in seconds from the first frame "
        "([START, END), END empty: to the end). Kinds: drop, delay (:5ms), crc (CRC "
        "corrupted), freeze-counter (counter held, CRC valid), counter-jump (:2, counter "
        "advanced, CRC valid), repeat (the last frame before START sent again), stuck (signal "
        "held at its "
        "value at START), offset (:+2.5, DBC unit), scale (:1.5), out-of-range (:high or "
        ":low, a raw value beyond the DBC bound), length (:3, wrong length). After a value "
        "edit the frame is re-signed (CRC recomputed, counter kept). Exit status 0 when every "
        "fault changed frames, 1 when one matched none or failed on some, 2 on a usage error.",
    )
    mut.add_argument("--dbc", required=True, metavar="DBC",
                     help="bundled matrix name or DBC file (encode, decode, E2E)")
    mut.add_argument("--fault", dest="faults", nargs="+", action="extend", default=[],
                     metavar="SPEC", help="a fault spec (repeatable)")
    mut.add_argument("--faults", dest="fault_file", type=Path, default=None, metavar="TOML",
                     help="faults as a TOML list of [[fault]] tables (kind, message, signal, "
                     "start_s, end_s, delay_s, value, factor, length, side; or spec = \"...\")")
    mut.add_argument("--report", type=Path, default=None, metavar="FILE",
                     help="write the per-fault counts as JSON")
    mut.set_defaults(func=_mutate)
    return p


def _add_copy_command(sub: Any, name: str, *, help: str,
                      description: str) -> argparse.ArgumentParser:
    """A ``log`` subcommand that reads LOG and writes OUT (cut, convert, mutate)."""
    p: argparse.ArgumentParser = sub.add_parser(name, help=help, description=description)
    p.add_argument("log", metavar="LOG", type=Path)
    p.add_argument("out", metavar="OUT", type=Path)
    return p


def _config(e: Exception) -> Exception:
    return ConfigError(str(e))


def _info(args: argparse.Namespace) -> int:
    try:
        info = log_info(args.log, args.dbc)
    except LogError as e:
        raise _config(e) from e
    print(info.format())
    if args.json is not None:
        write_strict_json(args.json, info.to_dict())
    return 0


def _report_copy(what: str, args: argparse.Namespace, result: Any) -> int:
    # one account of every frame read and not written: the selection's and the format's
    rejected = ", ".join(f"{k} {v}" for k, v in sorted(result.rejected.items()))
    kinds = ", ".join(f"{k} {v}" for k, v in sorted(result.unrepresentable.items()))
    left = "; ".join(part for part in (
        f"by the selection: {rejected}" if rejected else "",
        f"frames a {args.out.suffix} file cannot store: {kinds}" if kinds else "") if part)
    print(f"{what} {result.frames_written} of {result.frames_read} frames from {args.log} "
          f"to {args.out} (left out: {left or 'none'})")
    if result.malformed_lines:
        print(f"malformed lines skipped: {result.malformed_lines}")
    if result.time_shift_s:
        print(f"note: read back, the stamps of {args.out} are {result.time_shift_s:+.6f} s "
              f"from the log's (its time origin does not survive a {args.out.suffix} file as "
              "python-can writes and reads it)")
    status = 1 if result.unrepresentable else 0
    if result.write_errors:
        print(f"frames the {args.out.suffix} writer refused: {result.write_errors} "
              f"(first: {result.first_write_error})")
        status = 1
    return status


def _cut(args: argparse.Namespace) -> int:
    selection = selection_from_args(args)
    try:
        result = cut_log(args.log, args.out, selection)
    except LogError as e:
        raise _config(e) from e
    return _report_copy("cut", args, result)


def _convert(args: argparse.Namespace) -> int:
    try:
        result = convert_log(args.log, args.out)
    except LogError as e:
        raise _config(e) from e
    return _report_copy("converted", args, result)


def _mutate(args: argparse.Namespace) -> int:
    try:
        faults = [parse_fault(t) for t in args.faults]
        if args.fault_file is not None:
            faults += load_faults(args.fault_file)
        if not faults:
            raise ConfigError("expected at least one --fault SPEC or --faults FILE")
        report = mutate_log(args.log, args.out, args.dbc, faults)
    except LogError as e:
        raise _config(e) from e
    print(report.format())
    if args.report is not None:
        write_strict_json(args.report, report.to_dict())
    return 1 if any(r.matched == 0 or r.failed for r in report.faults) else 0

"""``steer-sil replay LOG --bus SPEC``: play a CAN log onto a bus with its recorded timing."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.logs.ids import SelectionError
from steer_sil.harness.logs.read import LogFormatError
from steer_sil.harness.logs.select import build_selection
from steer_sil.harness.logs.strict_json import write_strict_json
from steer_sil.harness.nodes.clock import SPIN_NORMAL_S, try_realtime_priority
from steer_sil.harness.replay.player import Replayer, ReplayOptions
from steer_sil.harness.transport import (
    BusSpecError,
    TransportError,
    add_bus_argument,
    is_bus_spec,
    open_bus,
    parse_bus_spec,
)

__all__ = ["add_subparser", "parse_channel_map", "run"]


def add_selection_arguments(parser: argparse.ArgumentParser) -> None:
    """``--start/--end/--id/--exclude-id/--dbc/--from-node`` (shared with ``log cut``)."""
    g = parser.add_argument_group("frame selection")
    g.add_argument("--start", type=float, default=None, metavar="S",
                   help="first second to keep, counted from the first frame of the log")
    g.add_argument("--end", type=float, default=None, metavar="S",
                   help="end of the window (exclusive), s from the first frame of the log")
    g.add_argument("--id", dest="ids", nargs="+", action="extend", default=[], metavar="ID",
                   help="keep only these frame ids (0x<hex> or decimal; message names "
                   "with --dbc)")
    g.add_argument("--exclude-id", dest="exclude_ids", nargs="+", action="extend", default=[],
                   metavar="ID", help="drop these frame ids")
    g.add_argument("--dbc", default=None, metavar="DBC",
                   help="bundled matrix name (eps, ebus, tractor) or DBC file, for "
                   "--from-node and message names")
    g.add_argument("--from-node", dest="from_nodes", nargs="+", action="extend", default=[],
                   metavar="NODE", help="keep only frames whose DBC sender is one of these "
                   "nodes (needs --dbc)")


def selection_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~steer_sil.harness.logs.select.FrameSelection` of the parsed options.

    The notes of the DBC load (a non-strict load) go to stderr, one ``note:`` line each.
    """

    try:
        selection = build_selection(start_s=args.start, end_s=args.end, ids=args.ids,
                                    exclude_ids=args.exclude_ids, dbc=args.dbc,
                                    from_nodes=args.from_nodes)
    except SelectionError as e:
        raise ConfigError(str(e)) from e
    for note in selection.notes:  # stderr: stdout holds the summary of the copy or replay
        print(f"note: {note}", file=sys.stderr, flush=True)
    return selection


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``replay``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "replay",
        help="play a CAN log onto a bus with its recorded timing",
        description=(
            "Play any log python-can reads (.log candump, .asc, .blf, .csv, .trc, ...) onto "
            "a bus on an absolute schedule on the monotonic clock, and report the lateness "
            "of each frame (p50/p99/max) and what was sent, skipped (error, remote, fd, "
            "invalid, extended, malformed) or filtered. Exit status 0 when every playable "
            "frame was sent, 1 when the bus refused some, 2 on a usage error or an "
            "unreadable log, 130 when interrupted."
        ),
    )
    p.add_argument("log", metavar="LOG", type=Path, help="the log to play")
    add_bus_argument(p)
    t = p.add_argument_group("timing")
    speed = t.add_mutually_exclusive_group()
    speed.add_argument("--rate", type=float, default=1.0, metavar="X",
                       help="time scale: 2 plays twice as fast as recorded (default 1)")
    speed.add_argument("--fast", action="store_true", help="no waits: frames back to back")
    t.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="SCHED_FIFO priority of the player when permitted (1..99; default 0: "
                   "the normal scheduler)")
    t.add_argument("--loop", type=int, default=1, metavar="N",
                   help="passes over the log (default 1; 0 = until interrupted)")
    t.add_argument("--loop-gap", type=float, default=None, metavar="S",
                   help="log time between two passes (default: the mean frame interval)")
    t.add_argument("--max-gap", type=float, default=None, metavar="S",
                   help="shorten pauses between frames longer than S seconds to S")
    t.add_argument("--spin-us", type=float, default=SPIN_NORMAL_S * 1e6, metavar="US",
                   help="busy-wait before each deadline, µs (default %(default)g: the "
                   "normal scheduler's sleeps overshoot by up to about 1 ms on a VM)")
    add_selection_arguments(p)
    r = p.add_argument_group("routing and frame kinds")
    r.add_argument("--channel-map", nargs="+", action="extend", default=[],
                   metavar="REC=TARGET",
                   help="send frames of recorded channel REC to bus TARGET (a --bus spec, or "
                   "an interface name for socketcan: can0=vcan0); REC as `log info` lists "
                   "the channels (ASC/BLF channel 1 is 0). canplayer -I writes the pair "
                   "the other way round")
    r.add_argument("--only-mapped", action="store_true",
                   help="skip frames of channels not in --channel-map (default: to --bus)")
    r.add_argument("--no-extended", action="store_true", help="skip 29-bit ids")
    r.add_argument("--no-fd", action="store_true",
                   help="skip CAN FD frames even on a CAN FD bus")
    p.add_argument("--summary", type=Path, default=None, metavar="FILE",
                   help="write the summary as JSON")
    p.set_defaults(func=run)
    return p


def parse_channel_map(items: list[str]) -> dict[str, Any]:
    """``REC=TARGET`` pairs to {recorded channel: BusSpec}.

    TARGET is a bus spec (``virtual:x``, ``udp_multicast``, ``socketcan:vcan0``) or a
    bare network interface name, which means ``socketcan:<name>`` as in canplayer.

    Raises
    ------
    ConfigError
        A pair without ``=``, an empty side, a channel mapped twice, a bad target.
    """

    out: dict[str, Any] = {}
    for item in items:
        rec, sep, target = item.partition("=")
        rec, target = rec.strip(), target.strip()
        if not sep or not rec or not target:
            raise ConfigError(f"expected --channel-map REC=TARGET (e.g. can0=vcan0), got {item!r}")
        if rec in out:
            raise ConfigError(f"recorded channel {rec!r} is mapped twice in --channel-map")
        spec_text = target if is_bus_spec(target) else f"socketcan:{target}"
        try:
            out[rec] = parse_bus_spec(spec_text)
        except BusSpecError as e:
            raise ConfigError(f"--channel-map {item}: {e}") from e
    return out


def run(args: argparse.Namespace) -> int:
    """Handler of ``replay``."""

    selection = selection_from_args(args)
    _check_range("--rate", args.rate, 0.0, strict=True)
    _check_range("--loop-gap", args.loop_gap, 0.0, strict=False)
    _check_range("--max-gap", args.max_gap, 0.0, strict=True)
    _check_range("--spin-us", args.spin_us, 0.0, strict=False)
    if args.loop < 0:
        raise ConfigError(f"--loop must be >= 0 (0 = until interrupted), got {args.loop}")
    if not 0 <= args.rt_priority <= 99:
        raise ConfigError(f"--rt-priority must be in 0..99, got {args.rt_priority}")
    if args.rt_priority and not args.fast:
        try_realtime_priority(args.rt_priority)  # without the permission: the normal scheduler
    options = ReplayOptions(
        rate=args.rate, fast=args.fast, loops=args.loop, loop_gap_s=args.loop_gap,
        max_gap_s=args.max_gap, selection=selection, extended_ok=not args.no_extended,
        fd=False if args.no_fd else None, spin_s=args.spin_us * 1e-6,
    )
    specs = parse_channel_map(args.channel_map)
    if args.only_mapped and not specs:
        raise ConfigError("--only-mapped needs --channel-map")
    if not args.log.is_file():
        raise ConfigError(f"no such log file: {str(args.log)!r}")
    if args.summary is not None:
        _check_summary_path(args.summary)  # before the log is played, not after
    with contextlib.ExitStack() as stack:
        stack.enter_context(_sigterm_interrupts())
        opened: dict[str, Any] = {}

        def bus_for(spec: Any) -> Any:
            key = str(spec)
            if key not in opened:
                try:
                    opened[key] = stack.enter_context(open_bus(spec))
                except (TransportError, OSError) as e:
                    raise ConfigError(f"cannot open bus {key}: {e}") from e
            return opened[key]

        default = None if args.only_mapped else bus_for(args.bus)
        routes = {rec: bus_for(spec) for rec, spec in specs.items()}
        try:
            summary = Replayer(
                args.log, default, routes=routes, options=options,
                names={bus: spec for spec, bus in opened.items()}, progress=sys.stderr,
            ).run()
        except LogFormatError as e:
            raise ConfigError(str(e)) from e
    if args.summary is not None:
        write_strict_json(args.summary, summary.to_dict())
    print(summary.format())
    if summary.error is not None:
        raise ConfigError(summary.error)
    if summary.end_reason == "interrupted":
        return 130
    return 1 if summary.send_errors else 0


def _check_summary_path(path: Path) -> None:
    """``--summary FILE`` must be writable: its folder exists, it is not a folder."""
    if path.is_dir():
        raise ConfigError(f"--summary {str(path)!r} is a folder; expected a file path")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"--summary {str(path)!r}: folder {str(parent)!r} does not exist; "
                          "expected a path in an existing folder")
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"--summary {str(path)!r}: folder {str(parent)!r} is not writable")


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """SIGTERM ends the replay as Ctrl-C does: the summary is still printed and written."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _check_range(flag: str, value: float | None, low: float, *, strict: bool) -> None:

    if value is None:
        return
    if not math.isfinite(value) or value < low or (strict and value == low):
        relation = ">" if strict else ">="
        raise ConfigError(f"{flag} must be a finite value {relation} {low:g}, got {value}")

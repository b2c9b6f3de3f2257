"""``steer-sil busload``: worst-case bus load of a CAN matrix's schedule, or background traffic.

Without ``--generate`` it prints the schedule's load table. With ``--generate PCT``
it loads a bus with random frames at ``PCT`` % of the DBC's bitrate
(:mod:`steer_sil.harness.can.busgen`, like can-utils ``cangen``) and prints the load
it achieved, measured from what it sent; SIGINT/SIGTERM end it (exit status 0).
"""

from __future__ import annotations

import argparse
import math
import secrets
import signal
import sys
from collections.abc import Sequence
from typing import Any

from steer_sil.harness.can.busgen import LoadGenerator, LoadPlan, id_bands
from steer_sil.harness.can.busload import BAUDRATE_ATTRIBUTE, BusLoadError, BusLoadReport, bus_load
from steer_sil.harness.can.database import CodecError, load_dbc
from steer_sil.harness.can.diag import is_diag
from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.transport import add_bus_argument, open_bus

__all__ = ["add_subparser", "format_report", "run"]

DEFAULT_LIMIT = 0.70


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``busload`` subcommand on an ``add_subparsers()`` object."""
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "busload",
        help="worst-case CAN bus load of a DBC schedule",
        description=(
            "Worst-case bus load of all periodic frames of a DBC (bit stuffing per "
            "Davis et al. 2007, interframe space included; CAN FD frames by VFrameFormat, "
            "CANFD_BRS and the nominal and data bitrates). Messages without a cycle time "
            "(event, spontaneous) are counted and left out of the total. The DBC is loaded "
            "strictly, else non-strictly with a note. Exit status 1 when the "
            "total exceeds --limit. With --generate PCT: background traffic on --bus at PCT % "
            "of the DBC's bitrate (ids above and below the DBC's, random lengths and payloads, "
            "an absolute schedule); prints the achieved load and exits 0."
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
        help="(nominal) bitrate in bit/s (default: the DBC attribute Baudrate)",
    )
    parser.add_argument(
        "--data-bitrate",
        type=int,
        default=None,
        metavar="BIT/S",
        help="data bitrate of CAN FD frames with bit-rate switch (default: the DBC attribute "
        "BaudrateCANFD; without either every frame is counted at the nominal bitrate)",
    )
    parser.add_argument(
        "--limit",
        type=float,
        default=DEFAULT_LIMIT,
        help=f"maximum total load as a fraction (default: {DEFAULT_LIMIT:.2f})",
    )
    gen = parser.add_argument_group("background traffic (--generate)")
    gen.add_argument("--generate", type=float, default=None, metavar="PCT",
                     help="send random frames at PCT %% of the bitrate (0 < PCT <= 100)")
    gen.add_argument("--dbc", dest="dbc_option", default=None, metavar="D",
                     help="the matrix whose bitrate and ids count (same as DBC)")
    gen.add_argument("--duration", type=float, default=None, metavar="S",
                     help="stop after S seconds of wall time (default: until interrupted)")
    gen.add_argument("--seed", type=int, default=None, metavar="N",
                     help="seed of the random frames (default: a fresh one, printed)")
    gen.add_argument("--pace", type=float, default=1.0, metavar="R",
                     help="pace of the run on the bus: R times the wall-clock rate (default 1)")
    gen.add_argument("--allow-dbc-ids", action="store_true",
                     help="draw ids from the whole 11-bit range, the DBC's own included")
    gen.add_argument("--dlc", default="0-8", metavar="MIN-MAX",
                     help="range of the data lengths, bytes (default 0-8)")
    add_bus_argument(parser)  # --bus, for --generate
    parser.set_defaults(func=run)
    return parser


def format_report(report: BusLoadReport, notes: Sequence[str] = ()) -> str:
    """The per-frame table, the frames left out, the total and the notes as text."""
    width = max([16, *(len(f.name) for f in report.frames)])
    lines = [
        f"{'message':<{width}} {'id':>10} {'frame':>6} {'dlc':>3} {'cycle/ms':>8} {'bits':>5} "
        f"{'load/%':>7}",
    ]
    for f in report.frames:
        ident = f"0x{f.frame_id:08X}" if f.extended else f"0x{f.frame_id:03X}"
        lines.append(
            f"{f.name:<{width}} {ident:>10} {f.kind:>6} {f.dlc:>3} {f.cycle_ms:>8g} {f.bits:>5} "
            f"{100.0 * f.load:>7.2f}"
        )
    if report.sporadic:
        shown = ", ".join(report.sporadic[:10])
        more = f" and {len(report.sporadic) - 10} more" if len(report.sporadic) > 10 else ""
        lines.append(f"no cycle time, not in the total: {len(report.sporadic)} of "
                     f"{report.messages} messages ({shown}{more})")
    if report.lockstep:
        lines.append("lockstep only, not in the total: " + ", ".join(
            f"{f.name} ({f.bits} bits{' CAN FD' if f.fd else ''})" for f in report.lockstep))
    data = (f", CAN FD data phase at {report.data_bitrate} bit/s"
            if any(f.data_bits for f in report.frames) else "")
    lines.append(
        f"total {100.0 * report.total:.2f} % of {report.bitrate} bit/s{data} "
        f"({report.bits_per_second:.0f} bit/s, worst-case stuffing)"
    )
    lines.extend(f"note: {note}" for note in (*notes, *report.notes))
    return "\n".join(lines)


def _dbc_name(args: argparse.Namespace) -> str:
    option = getattr(args, "dbc_option", None)
    if option is not None and args.dbc not in (option, "eps"):
        raise ConfigError(f"DBC {args.dbc!r} and --dbc {option!r} disagree; expected one of them")
    return str(option if option is not None else args.dbc)


def _dlc_range(text: str) -> tuple[int, int]:
    lo, sep, hi = text.partition("-")
    try:
        a, b = int(lo), int(hi if sep else lo)
    except ValueError:
        raise ConfigError(f"--dlc expects MIN-MAX bytes, e.g. 0-8, got {text!r}") from None
    if not 0 <= a <= b <= 8:
        raise ConfigError(f"--dlc expects 0 <= MIN <= MAX <= 8, got {text!r}")
    return a, b


def generate(args: argparse.Namespace) -> int:
    """``--generate``: background traffic until --duration or a signal; 0, 2 on usage errors."""

    pct = args.generate
    if not (math.isfinite(pct) and 0.0 < pct <= 100.0):
        raise ConfigError(f"expected --generate PCT in (0, 100], got {pct}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"expected --duration S > 0, got {args.duration}")
    if not (math.isfinite(args.pace) and args.pace > 0):
        raise ConfigError(f"expected --pace R > 0, got {args.pace}")
    db, notes = load_dbc(_dbc_name(args))
    for note in notes:
        print(f"note: {note}", file=sys.stderr, flush=True)
    bitrate = args.bitrate
    if bitrate is None:
        attrs = db.dbc.attributes if db.dbc is not None else {}
        if BAUDRATE_ATTRIBUTE not in attrs:
            raise ConfigError(
                f"the DBC has no {BAUDRATE_ATTRIBUTE!r} attribute; expected --bitrate BIT/S")
        bitrate = int(float(attrs[BAUDRATE_ATTRIBUTE].value))
    dbc_ids = [int(m.frame_id) for m in db.messages if not m.is_extended_frame]
    system_ids = [int(m.frame_id) for m in db.messages  # the control frames' priorities
                  if not m.is_extended_frame and not str(m.name).startswith("SIL_")
                  and not is_diag(str(m.name))]
    below, above = id_bands(dbc_ids, system_ids=system_ids, allow_dbc_ids=args.allow_dbc_ids)
    seed = args.seed if args.seed is not None else secrets.randbelow(1 << 31)
    lo, hi = _dlc_range(args.dlc)
    try:
        plan = LoadPlan(load=pct / 100.0, bitrate=bitrate, below=below, above=above,
                        pace=args.pace, min_dlc=lo, max_dlc=hi, seed=seed)
    except ValueError as e:
        raise ConfigError(str(e)) from e
    stop: list[str] = []

    def on_signal(signum: int, frame: Any) -> None:
        stop.append(signal.Signals(signum).name)

    old = signal.signal(signal.SIGTERM, on_signal)
    try:
        with open_bus(args.bus) as bus:
            print(f"generating {pct:g} % of {bitrate} bit/s on {args.bus}"
                  + (f" at pace {args.pace:g}" if args.pace != 1.0 else "")
                  + f", seed {seed}", file=sys.stderr, flush=True)
            result = LoadGenerator(bus, plan, should_stop=lambda: bool(stop)).run(args.duration)
    finally:
        signal.signal(signal.SIGTERM, old)
    if stop:
        result.end_reason = f"stopped ({stop[0]})"
    print(result.format(), flush=True)
    return 0


def run(args: argparse.Namespace) -> int:
    """Print the bus load table; 0 within the limit, 1 above it, 2 on a usage error."""
    if getattr(args, "generate", None) is not None:
        return generate(args)
    if not 0.0 < args.limit <= 1.0:
        print(f"error: expected --limit in (0, 1], got {args.limit}", file=sys.stderr)
        return 2
    try:
        db, notes = load_dbc(_dbc_name(args))
        report = bus_load(db, bitrate=args.bitrate, data_bitrate=args.data_bitrate)
    except (FileNotFoundError, CodecError, BusLoadError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_report(report, notes))
    if report.total > args.limit:
        print(
            f"FAIL: total bus load {100.0 * report.total:.2f} % exceeds the limit "
            f"{100.0 * args.limit:.2f} %"
        )
        return 1
    print(f"ok: within the limit {100.0 * args.limit:.2f} %")
    return 0

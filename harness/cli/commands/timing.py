"""``steer-sil timing``: cycle times, jitter, E2E counters, bus load and latency of a CAN log."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

from steer_sil.harness import systems
from steer_sil.harness.can.database import load_dbc
from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.logs.read import LogFormatError, ReadStats, read_log, with_progress
from steer_sil.harness.run.analysis import load_truth, read_json
from steer_sil.harness.scenario.model import load_scenario
from steer_sil.harness.timing.build import build_spec
from steer_sil.harness.timing.engine import analyse
from steer_sil.harness.timing.limits import (
    LatencyLimits,
    TimingLimits,
    TimingLimitsError,
    limits_from_dict,
    load_limits,
)
from steer_sil.harness.timing.report import format_report, write_outputs
from steer_sil.harness.timing.spec import TimingConfigError

__all__ = ["add_subparser", "run", "run_window", "scenario_limits"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``timing`` subcommand on an ``add_subparsers()`` object."""
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "timing",
        help="bus timing analysis of a CAN log against a DBC",
        description=(
            "Per frame id: count, period, jitter, cycle-time violations (relative rule: a gap "
            "above --upper-factor x cycle or below --lower-factor x cycle), bursts, timeouts, "
            "E2E alive-counter gaps/repeats and CRC failures; bus load per second; "
            "request -> response latencies. Writes timing.json and timing.png into --out. "
            "Exit status 0 within the limits, 1 when a limit is broken, 2 on a usage error."
        ),
    )
    parser.add_argument("log", metavar="LOG", help="CAN log in any python-can format")
    parser.add_argument(
        "--dbc", default=None,
        help="bundled matrix name (eps, ebus, tractor) or a DBC path (default with --scenario: "
        "its system's DBC)",
    )
    limits = parser.add_mutually_exclusive_group()
    limits.add_argument("--limits", type=Path, default=None, help="limits TOML file")
    limits.add_argument(
        "--scenario", default=None, metavar="S",
        help="take the limits from the [timing] table of scenario S (bundled name or file)",
    )
    parser.add_argument(
        "--out", type=Path, default=None,
        help="output folder for timing.json and timing.png (default: the log's folder)",
    )
    parser.add_argument(
        "--pace", type=float, default=1.0, metavar="R",
        help="pace of the run (wall gaps = cycle / R); expected times x 1/R (default 1)",
    )
    parser.add_argument(
        "--window", type=Path, default=None, metavar="RUN_DIR",
        help="judge the log over the plant's run window of a realtime run folder (its first "
        "tick to one period after its last, from plant_truth.csv), as the run judges its own "
        "bus.log; for a capture of the run made by another tool (candump -l)",
    )
    parser.add_argument("--upper-factor", type=float, default=None, metavar="F",
                        help="late if gap > F x cycle (default 1.5, or the limits')")
    parser.add_argument("--lower-factor", type=float, default=None, metavar="F",
                        help="early if gap < F x cycle (default 0.5, or the limits')")
    parser.add_argument("--timeout-cycles", type=float, default=None, metavar="N",
                        help="timeout if silent > N x cycle (default 3, or the limits')")
    parser.add_argument(
        "--latency", action="append", default=[], metavar="REQ:RESP",
        help="request:response pair (message names or ids); repeatable",
    )
    parser.set_defaults(func=run)
    return parser


def scenario_limits(scenario: str) -> tuple[TimingLimits, str]:
    """The ``[timing]`` limits of a scenario and the path of its system's DBC.

    Raises
    ------
    ConfigError
        The scenario has no ``[timing]`` table.
    TimingLimitsError
        The table does not load.
    """

    scen = load_scenario(scenario)
    if scen.timing is None:
        raise ConfigError(
            f"scenario {scen.name!r} ({scen.source}) has no [timing] table; expected one for "
            "--scenario, or give --limits"
        )
    codec = systems.codec_for(systems.get(scen.system))
    dbc = str(codec.path) if codec.path is not None else scen.system
    return limits_from_dict(scen.timing, f"{scen.source}: [timing]"), dbc


def _limits(args: argparse.Namespace) -> TimingLimits:
    if getattr(args, "scenario", None) is not None:
        limits, dbc = scenario_limits(args.scenario)
        if args.dbc is None:
            args.dbc = dbc
    else:
        limits = load_limits(args.limits) if args.limits is not None else TimingLimits()
    if args.dbc is None:
        raise ConfigError("expected --dbc NAME|PATH (or --scenario S, whose system's DBC is taken)")
    overrides = {
        name: value
        for name, value in (
            ("upper_factor", args.upper_factor),
            ("lower_factor", args.lower_factor),
            ("timeout_cycles", args.timeout_cycles),
        )
        if value is not None
    }
    try:
        defaults = dataclasses.replace(limits.defaults, **overrides)
    except ValueError as e:  # "<field> must be ..., got ...": name the option instead
        field, _, rest = str(e).partition(" ")
        raise ConfigError(f"--{field.replace('_', '-')} {rest}") from e
    pairs = []
    for text in args.latency:
        req, sep, resp = text.partition(":")
        if not sep or not req or not resp:
            raise ConfigError(f"--latency expects REQ:RESP, got {text!r}")
        try:
            pairs.append(LatencyLimits(request=req, response=resp))
        except ValueError as e:
            raise ConfigError(f"--latency {text}: {e}") from e
    return dataclasses.replace(limits, defaults=defaults, latency=limits.latency + tuple(pairs))


def run_window(run_dir: Path) -> tuple[float, float]:
    """The plant's run window of a realtime run folder, log timestamps (s).

    From the plant's first tick to one period after its last (``plant_truth.csv``
    wall times, ``plant.json`` base tick and pace), as
    :func:`~steer_sil.harness.run.analysis.judge_bus_timing` judges the run's bus.log.

    Raises
    ------
    ConfigError
        No plant truth with wall times in the folder.
    """

    wall = load_truth(run_dir / "plant_truth.csv").get("wall_time_s")
    if wall is None or not wall.size:
        raise ConfigError(
            f"--window {str(run_dir)!r}: no plant_truth.csv with wall times; expected a run folder"
        )
    plant = read_json(run_dir / "plant.json")
    period = float(plant.get("dt_s", 1e-3)) / float(plant.get("pace", 1.0) or 1.0)
    return float(wall[0]), float(wall[-1]) + period


def run(args: argparse.Namespace) -> int:
    """Analyse the log; print the report; 0 within the limits, 1 broken, 2 usage error."""
    if not (math.isfinite(args.pace) and args.pace > 0):
        raise ConfigError(f"expected --pace R > 0, got {args.pace}")
    log = Path(args.log)
    try:
        limits = _limits(args)
        db, notes = load_dbc(args.dbc)
        start, end = run_window(args.window) if args.window is not None else (None, None)
        spec = build_spec(db, limits, time_scale=args.pace, dbc_name=args.dbc, notes=list(notes),
                          start_s=start, end_s=end)
        stats = ReadStats()
        frames = with_progress(read_log(log, stats), f"timing {log.name}")  # checks the file
        try:
            result = analyse(frames, spec)
        finally:
            frames.close()
    except (TimingLimitsError, TimingConfigError, LogFormatError) as e:
        raise ConfigError(str(e)) from e
    if stats.malformed:
        note = f"{stats.malformed} malformed log lines skipped (first: {stats.first_malformed})"
        spec = dataclasses.replace(spec, notes=(*spec.notes, note))
        result = dataclasses.replace(result, spec=spec)
    out = args.out if args.out is not None else log.parent
    try:
        json_path, png_path = write_outputs(result, out)
    except OSError as e:
        raise ConfigError(f"cannot write into {str(out)!r}: {e}") from e
    print(format_report(result))
    print(f"wrote {json_path} and {png_path}", file=sys.stderr)
    return 0 if result.passed else 1

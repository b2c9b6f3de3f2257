"""``steer-sil replay-plant RUN_DIR``: drive the plant open loop with the recorded commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from steer_sil.harness.cli.commands.replay_ecu import add_verdict_arguments, load_tolerance_arg
from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.logs.read import LogError
from steer_sil.harness.replay.compare import ToleranceError
from steer_sil.harness.replay.ecu import default_out_dir
from steer_sil.harness.replay.plant import replay_plant, write_plant_verdict
from steer_sil.harness.replay.recording import RecordingError

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``replay-plant``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "replay-plant",
        help="drive a fresh plant open loop with a recording's commands and compare",
        description=(
            "The ECU's recorded frames drive a fresh plant in process, open loop, received "
            "where the plant received them (lockstep: the answer to tick k is realised "
            "from tick k+1, the zero-order hold of the bus); its sensor frames (bus.log) "
            "and its truth (plant_truth.csv) are compared with the recorded ones "
            "(tolerance: one LSB of the DBC scale, one unit of the CSV's 9th significant "
            "digit, or --tolerances). Writes verdict.json and, when something diverges, "
            "divergence.png. Exit status 0 same within tolerance, 1 different, 2 usage or "
            "configuration error."
        ),
    )
    p.add_argument("source", metavar="RUN_DIR", type=Path,
                   help="a run folder (or a lockstep log with --scenario: frames only)")
    p.add_argument("--scenario", default=None, metavar="S",
                   help="the scenario that ran (needed for a log without a run folder)")
    add_verdict_arguments(p, "[signals], [truth]", "RUN_DIR/replay-plant")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Replay, write the verdict, print one line (or the JSON); 0 same, 1 different."""

    tolerances = load_tolerance_arg(args.tolerances)
    try:
        result = replay_plant(args.source, scenario=args.scenario, tolerances=tolerances)
    except (RecordingError, ToleranceError, LogError) as e:
        raise ConfigError(str(e)) from e
    out = args.out if args.out is not None else default_out_dir(result.recording,
                                                                "replay-plant")
    paths = write_plant_verdict(result, out)
    if args.json:
        print(json.dumps(json.loads(paths["verdict"].read_text(encoding="utf-8")), indent=2))
    else:
        print(result.summary_line())
        for note in result.recording.notes:
            print(f"note: {note}")
        print(f"verdict: {paths['verdict']}" + (f", plot: {paths['plot']}"
                                                if "plot" in paths else ""))
    return result.status

"""``steer-sil replay-ecu RUN_DIR|LOG``: replay the ECU's inputs into a fresh ECU and compare."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.logs.read import LogError
from steer_sil.harness.replay.compare import ToleranceError, load_tolerances
from steer_sil.harness.replay.ecu import default_out_dir, replay_ecu, write_verdict
from steer_sil.harness.replay.recording import RecordingError

__all__ = ["add_subparser", "load_tolerance_arg", "run"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``replay-ecu``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "replay-ecu",
        help="feed a recording's ECU inputs to a fresh ECU in process and compare its outputs",
        description=(
            "The frames the ECU received drive a fresh ECU in process (no bus, as fast as "
            "the CPU allows), in the recorded order at the recorded cycle times; its "
            "outputs are compared signal by signal with the recorded ones (tolerance: one "
            "LSB of the DBC scale, or --tolerances). Lockstep recordings replay bit-exact; "
            "realtime ones where the inputs decide the outputs, and the verdict names the "
            "signals that depend on wall timing. With --calibration or --ecu-class: what "
            "the other ECU would have answered to the same drive. Writes verdict.json and, "
            "when signals diverge, divergence.png. Exit status 0 same within tolerance, 1 "
            "different, 2 usage or configuration error."
        ),
    )
    p.add_argument("source", metavar="RUN_DIR|LOG", type=Path,
                   help="a run folder (scenario.toml, bus.log, plant.json) or a CAN log "
                   "(any format python-can reads, e.g. candump -l)")
    p.add_argument("--scenario", default=None, metavar="S",
                   help="the scenario that ran (bundled name or file): needed for a LOG "
                   "without a run folder; replaces a run folder's scenario.toml")
    what = p.add_mutually_exclusive_group()
    what.add_argument("--calibration", default=None, metavar="C",
                      help="what-if: replay with this calibration (bundled name or file)")
    what.add_argument("--ecu-class", default=None, metavar="X",
                      help="what-if: replay with this ECU class (package.module:ClassName)")
    add_verdict_arguments(p, "[signals] \"MSG.SIGNAL\" = abs",
                          "RUN_DIR/replay-ecu[-WHAT_IF] or beside the LOG")
    p.set_defaults(func=run)
    return p


def add_verdict_arguments(p: argparse.ArgumentParser, tables: str, out_default: str) -> None:
    """A replay's ``--tolerances``, ``--out`` and ``--json``.

    ``tables`` names the tolerance file's tables after ``lsb = N``; ``out_default``
    where the verdict goes without ``--out``.
    """
    p.add_argument("--tolerances", type=Path, default=None, metavar="FILE",
                   help=f"tolerance file (TOML: lsb = N, {tables})")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help=f"where verdict.json and divergence.png go (default: {out_default})")
    p.add_argument("--json", action="store_true", help="print the verdict as JSON")


def load_tolerance_arg(path: Path | None) -> Any:
    """The :class:`~steer_sil.harness.replay.compare.Tolerances` of ``--tolerances`` (or None)."""

    if path is None:
        return None
    try:
        return load_tolerances(path)
    except ToleranceError as e:
        raise ConfigError(str(e)) from e


def run(args: argparse.Namespace) -> int:
    """Replay, write the verdict, print one line (or the JSON); 0 same, 1 different."""

    tolerances = load_tolerance_arg(args.tolerances)
    try:
        result = replay_ecu(args.source, scenario=args.scenario, calibration=args.calibration,
                            ecu_class=args.ecu_class, tolerances=tolerances)
    except (RecordingError, ToleranceError, LogError) as e:
        raise ConfigError(str(e)) from e
    out = args.out if args.out is not None else default_out_dir(
        result.recording, "replay-ecu", result.ecu.get("what_if_tag"))
    paths = write_verdict(result, out)
    if args.json:
        print(json.dumps(json.loads(paths["verdict"].read_text(encoding="utf-8")), indent=2))
    else:
        print(result.summary_line())
        dep = result.timing.dependent
        if dep:
            print(f"depend on wall timing: {', '.join(sorted(dep))}")
        for note in result.recording.notes:
            print(f"note: {note}")
        print(f"verdict: {paths['verdict']}" + (f", plot: {paths['plot']}"
                                                if "plot" in paths else ""))
    sys.stdout.flush()
    return result.status

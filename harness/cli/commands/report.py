"""``steer-sil report RUN_DIR``: rebuild ``summary.json`` and ``report.png`` of a run folder."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.run.summary import build_summary, write_outputs
from steer_sil.harness.scenario.model import load_scenario

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``report``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "report", help="rebuild summary.json and report.png of a run folder",
        description="Analyse a run folder again and rewrite summary.json and report.png: "
        "after a launcher that died, or for a folder made by starting plant, ecu and record "
        "by hand with the same --out. The scenario is the folder's scenario.toml unless "
        "--scenario names another. Exit status 0 when the criteria hold, 1 when not.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", type=Path, help="the run folder")
    p.add_argument("--scenario", default=None, help="scenario (default RUN_DIR/scenario.toml)")
    p.add_argument("--no-report", action="store_true", help="skip report.png")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Handler of ``report``."""

    run_dir: Path = args.run_dir
    if not run_dir.is_dir():
        raise ConfigError(f"run folder {str(run_dir)!r} does not exist")
    source = args.scenario or run_dir / "scenario.toml"
    if args.scenario is None and not (run_dir / "scenario.toml").is_file():
        raise ConfigError(f"{str(run_dir)!r} has no scenario.toml; name it with --scenario")
    scen = load_scenario(source)
    ecu_missing = not (run_dir / "ecu.json").is_file()
    summary, data = build_summary(run_dir, scen, external_ecu=ecu_missing)
    write_outputs(run_dir, scen, summary, data, report=not args.no_report)
    print(f"run folder: {run_dir}")
    for c in summary["criteria"]:
        print(f"  [{'PASS' if c['passed'] else 'FAIL'}] {c['name']}: {c['value']!s} "
              f"(limit {c['limit']!s})")
    print(("PASSED" if summary["passed"] else "FAILED") + f": {summary['reason']}")
    return 0 if summary["passed"] else 1

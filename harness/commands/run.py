"""``steer-sil run SCENARIO``: plant and ECU as two processes, a recorder, a run folder."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from steer_sil.harness.node import Mode
from steer_sil.harness.transport import add_bus_argument

__all__ = ["add_subparser", "run"]


def add_mode_argument(parser: argparse.ArgumentParser) -> None:
    """``--mode lockstep|realtime``."""
    parser.add_argument(
        "--mode",
        choices=[m.value for m in Mode],
        default=Mode.LOCKSTEP.value,
        help="lockstep: simulated time, deterministic, as fast as possible (default); "
        "realtime: fixed 1 kHz schedules on the monotonic clock",
    )


def add_rt_priority_argument(parser: argparse.ArgumentParser) -> None:
    """``--rt-priority N`` (realtime mode; 0 keeps the normal scheduler)."""
    parser.add_argument(
        "--rt-priority", type=int, default=50, metavar="N",
        help="realtime mode: SCHED_FIFO priority for plant and ECU when permitted "
        "(1..99, default 50; 0 = stay on the normal scheduler)",
    )


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``run``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "run",
        help="run a scenario: plant + ECU + recorder, writes a run folder",
        description="Run a scenario (bundled name or .toml path) with the plant and the ECU "
        "as separate processes (threads on the virtual bus) and write the run folder: "
        "bus.log, decoded_signals.csv, plant_truth.csv, summary.json, report.png. "
        "Exit status 0 when the pass criteria hold, 1 when not, 2 on a usage error.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="bundled scenario name or .toml path")
    add_bus_argument(p)
    add_mode_argument(p)
    add_rt_priority_argument(p)
    p.add_argument("--out", type=Path, default=None,
                   help="run folder (default runs/<scenario>-<timestamp>/)")
    p.add_argument("--no-report", action="store_true", help="skip report.png")
    p.add_argument(
        "--shared-port", action="store_true",
        help="udp_multicast: keep python-can's default port instead of a private one per "
        "run (to watch the run from another process on the default --bus)",
    )
    p.set_defaults(func=run)
    return p


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return json.dumps(v) if not isinstance(v, str) else v


def _rt_priority(value: int) -> int:
    if not 0 <= value <= 99:
        from steer_sil.harness.cli import ConfigError

        raise ConfigError(f"--rt-priority must be in 0..99, got {value}")
    return value


def run(args: argparse.Namespace) -> int:
    """Handler of ``run``."""
    from steer_sil.harness.run import run_scenario

    outcome = run_scenario(
        args.scenario, bus=str(args.bus), mode=Mode(args.mode), out_dir=args.out,
        report=not args.no_report, rt_priority=_rt_priority(args.rt_priority),
        shared_port=args.shared_port,
    )
    s = outcome.summary
    print(f"run folder: {outcome.run_dir}")
    print(
        f"{s['scenario']['name']}: {s['mode']} on {s['bus']}, "
        f"{s['sim_time_s']:.3f} s simulated in {s['wall_time_s']:.3f} s "
        f"(realtime factor {s['realtime_factor']:.2f})"
    )
    for c in s["criteria"]:
        mark = "PASS" if c["passed"] else "FAIL"
        print(f"  [{mark}] {c['name']}: {_fmt(c['value'])} (limit {_fmt(c['limit'])})")
    both = s.get("metrics", {}).get("hand_torque_peak_both_Nm")
    if both:
        print("  peak hand torque: " + ", ".join(f"{k} {v:.2f} N·m" for k, v in both.items()))
    print(("PASSED" if s["passed"] else "FAILED") + f": {s['reason']}")
    return outcome.status

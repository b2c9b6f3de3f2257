"""``steer-sil run SCENARIO``: plant and ECU as two processes, a recorder, a run folder."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from steer_sil.harness.cli.commands._format import fmt_json
from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.nodes.ecu import load_ecu_class
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.transport import add_bus_argument

__all__ = ["ProgressLine", "add_subparser", "run"]


def add_mode_argument(parser: argparse.ArgumentParser) -> None:
    """``--mode lockstep|realtime``."""
    parser.add_argument(
        "--mode",
        choices=[m.value for m in Mode],
        default=Mode.LOCKSTEP.value,
        help="lockstep: simulated time, deterministic, as fast as possible (default); "
        "realtime: fixed-rate schedules on the monotonic clock",
    )


def add_rt_priority_argument(parser: argparse.ArgumentParser) -> None:
    """``--rt-priority N`` (realtime mode; 0 keeps the normal scheduler)."""
    parser.add_argument(
        "--rt-priority", type=int, default=50, metavar="N",
        help="realtime mode: SCHED_FIFO priority for plant and ECU when permitted "
        "(1..99, default 50; 0 = stay on the normal scheduler)",
    )


def add_pace_argument(parser: argparse.ArgumentParser) -> None:
    """``--pace R`` (realtime: simulated seconds per wall second)."""
    parser.add_argument(
        "--pace", type=float, default=1.0, metavar="R",
        help="realtime mode: simulated seconds per wall second (default 1; 0.1 runs every "
        "schedule ten times slower on the wall clock, for slow machines)",
    )


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``run``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "run",
        help="run a scenario: plant + ECU + recorder, writes a run folder",
        description="Run a scenario (bundled name or .toml path) with the plant and the ECU "
        "as separate processes (threads on the virtual bus) and write the run folder: "
        "bus.log, decoded_signals.csv, plant_truth.csv, summary.json, report.png. "
        "Exit status 0 when the pass criteria hold, 1 when not, 2 on a usage, configuration "
        "or environment error, 130 when interrupted.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="bundled scenario name or .toml path")
    add_bus_argument(p)
    add_mode_argument(p)
    add_rt_priority_argument(p)
    add_pace_argument(p)
    p.add_argument("--out", type=_folder_path, default=None,
                   help="run folder (default runs/<scenario>-<timestamp>/); must be new or empty")
    p.add_argument("--overwrite", action="store_true",
                   help="empty a non-empty --out folder first")
    p.add_argument("--no-report", action="store_true", help="skip report.png")
    p.add_argument("--ecu", default="own", metavar="own|external|MODULE:CLASS",
                   help="own: the scenario's ECU (default); external: start none and wait for "
                   "any ECU on the bus (docs/protocol.md); MODULE:CLASS: a Python ECU class")
    p.add_argument("--start-timeout", type=float, default=120.0, metavar="S",
                   help="how long each node may take to open its bus (default 120 s)")
    p.add_argument("--peer-timeout", type=float, default=None, metavar="S",
                   help="lockstep liveness timeout: a peer silent this long is lost "
                   "(default 60 s)")
    p.add_argument("--run-id", type=int, default=None, metavar="N",
                   help="the run's RunId, 1..65535, carried in every SIL_* frame (default: a "
                   "new random one; give the same one to get byte-identical logs of two runs)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--log-format", action="append", default=[], metavar="FMT",
                   choices=("log", "asc", "blf", "trc", "csv"),
                   help="also write the bus log as bus.FMT (asc, blf, trc, csv; repeatable; "
                   "bus.log, candump format, is always written)")
    p.add_argument(
        "--shared-port", action="store_true",
        help="udp_multicast: keep python-can's default port instead of a private one per "
        "run (to watch the run from another process on the default --bus)",
    )
    p.set_defaults(func=run)
    return p


def _folder_path(text: str) -> Path:
    """``--out``: a folder path; an empty one would be the current folder."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is empty; expected a folder path")
    return Path(text)


def _rt_priority(value: int) -> int:
    if not 0 <= value <= 99:
        raise ConfigError(f"--rt-priority must be in 0..99, got {value}")
    return value


def _positive(name: str, value: float | None) -> float | None:
    if value is not None and not value > 0:
        raise ConfigError(f"{name} must be > 0, got {value}")
    return value


class ProgressLine:
    """One progress line: refreshed in place on a terminal, printed every few s otherwise."""

    def __init__(self, stream: Any = None, every_s: float = 5.0) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s
        self._last = -float("inf")
        self._shown = False

    def __call__(self, p: Mapping[str, Any]) -> None:
        """Show one progress report of the plant."""
        now = time.monotonic()
        if not self.tty and now - self._last < self.every_s:
            return
        self._last = now
        rtf = p.get("realtime_factor")
        line = (f"t = {p.get('sim_time_s', 0.0):7.2f} / {p.get('duration_s', 0.0):g} s "
                f"simulated, realtime factor {rtf:.2f}, " if rtf else "")
        line += (f"retransmissions {p.get('retransmissions', 0)}, "
                 f"E2E errors {p.get('e2e_errors', 0)}")
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
            self._shown = True
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the refreshing line."""
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    """Handler of ``run``."""

    external = args.ecu == "external"
    ecu_class = None
    if args.ecu not in ("own", "external"):
        ecu_class = load_ecu_class(args.ecu)
    line = None if args.quiet else ProgressLine()

    def started(run_dir: Path) -> None:
        print(f"run folder: {run_dir}", flush=True)

    try:
        outcome = run_scenario(
            args.scenario, bus=str(args.bus), mode=Mode(args.mode), out_dir=args.out,
            report=not args.no_report, rt_priority=_rt_priority(args.rt_priority),
            shared_port=args.shared_port, overwrite=args.overwrite, external_ecu=external,
            ecu_class=ecu_class, pace=_positive("--pace", args.pace) or 1.0,
            start_timeout_s=_positive("--start-timeout", args.start_timeout) or 120.0,
            peer_timeout_s=_positive("--peer-timeout", args.peer_timeout),
            progress=line, on_start=started, log_formats=tuple(args.log_format),
            run_id=args.run_id,
        )
    finally:
        if line is not None:
            line.close()
    s = outcome.summary
    rtf = s.get("realtime_factor")
    print(
        f"{s['scenario']['name']}: {s['mode']} on {s['bus']}, "
        f"{s['sim_time_s']:.3f} s simulated in {s['wall_time_s']:.3f} s "
        f"(realtime factor {fmt_json(rtf)})"
    )
    for c in s["criteria"]:
        mark = "PASS" if c["passed"] else "FAIL"
        print(f"  [{mark}] {c['name']}: {fmt_json(c['value'])} (limit {fmt_json(c['limit'])})")
    both = s.get("metrics", {}).get("hand_torque_peak_both_Nm")
    if both:
        print("  peak hand torque: " + ", ".join(
            f"{k} {fmt_json(v)} N·m" for k, v in both.items()))
    print(("PASSED" if s["passed"] else "FAILED") + f": {s['reason']}")
    return outcome.status

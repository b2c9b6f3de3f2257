"""``steer-sil campaign SPEC``: many deterministic lockstep runs of scenario variants."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from steer_sil.harness.campaign.run import run_campaign
from steer_sil.harness.campaign.spec import expand, load_campaign
from steer_sil.harness.cli.commands._format import fmt
from steer_sil.harness.cli.main import ConfigError

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``campaign``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "campaign",
        help="run a campaign: a grid or a random sample of scenario variants, one table",
        description="Expand a campaign spec (bundled name or .toml path; docs/campaigns.md) "
        "into scenario variants, run each one in lockstep (on a process pool over every core, "
        "or on a Dask cluster) and write the campaign folder: campaign.json (manifest), "
        "results.csv (+ results.parquet with pyarrow), timings.csv, campaign-summary.json, "
        "campaign.png. Variants whose run folder already holds a valid summary are not run "
        "again. Exit status 0 when every floor of the spec's [verdict] holds, 1 when not, "
        "2 on a usage or configuration error, 130 when interrupted.",
    )
    p.add_argument("spec", metavar="SPEC", help="bundled campaign name or .toml path")
    p.add_argument("--out", type=Path, default=None,
                   help="campaign folder (default campaigns/<name>/); new, empty, or this "
                   "campaign's (resumed)")
    p.add_argument("--jobs", "-j", type=int, default=None, metavar="N",
                   help="local worker processes (default: every core; 1 runs the variants "
                   "one after another in this process)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the variants on a Dask distributed scheduler instead "
                   "(pip install 'steer-sil[dask]'; the campaign folder must be on a file "
                   "system every worker sees at the same path)")
    p.add_argument("--bus", default=None, metavar="SPEC",
                   help="bus of every variant instead of the spec's (virtual or udp_multicast)")
    p.add_argument("--report", action="store_true",
                   help="write each run's report.png (slower; off by default)")
    p.add_argument("--rerun", action="store_true",
                   help="run every variant again, even those with a valid run folder")
    p.add_argument("--list", action="store_true",
                   help="print the variants (id, sweep, scenario, values) and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Handler of ``campaign``."""

    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {args.jobs}")
    if args.jobs is not None and args.scheduler is not None:
        raise ConfigError("--jobs and --scheduler exclude each other; expected one of them")
    spec = load_campaign(args.spec)
    if args.list:
        for v in expand(spec):
            values = ", ".join(f"{k}={fmt(x)}" for k, x in v.values.items())
            print(f"{v.id}  sweep {','.join(map(str, v.sweeps))}  {v.scenario}  {values}")
        return 0
    out = run_campaign(spec, out_dir=args.out, jobs=args.jobs, scheduler=args.scheduler,
                       bus=args.bus, report=args.report, rerun=args.rerun,
                       progress=False if args.quiet else None)
    s = out.summary
    for note in out.notes:
        print(f"note: {note}")
    t = s["timing"]
    where = (f"{t['workers']} worker thread(s) of {args.scheduler}" if t["executor"] == "dask"
             else f"{t['workers']} local process(es)" if t["workers"] > 1 else "this process")
    print(f"campaign {s['name']}: {s['variants']} variants ({s['ran']} run on {where}, "
          f"{s['resumed']} from earlier sessions) on {s['bus']}")
    print(f"  passed {s['passed']}, failed {s['failed']}, errors {s['errors']}"
          + (f", not run {s['pending']}" if s["pending"] else ""))
    for key, groups in s["pass_rate_by_parameter"].items():
        print(f"  pass rate by {key}: " + ", ".join(
            f"{g['value']} {g['passed']}/{g['n']}" for g in groups))
    f = s["faults"]
    if f["injected"] or f["clean_runs_reporting"]:
        lat = f["latency_cycles"]
        print(f"  faults: {f['detected']}/{f['injected']} detected ("
              + ", ".join(f"{k} {b['detected']}/{b['injected']}" for k, b in f["by_kind"].items())
              + f"); latency cycles p50 {fmt(lat['p50'])}, p99 {fmt(lat['p99'])}, max "
              f"{fmt(lat['max'])}; recovered {f['recovered']}/{f['recovery_known']}; "
              f"safe state {f['safe_state']}/{f['injected']}; false positives "
              f"{f['false_positives']}/{f['clean_runs_reporting']} clean runs")
    if f["invalid"]:
        print(f"  malformed fault figures: {f['invalid']} ({f['invalid_examples'][0]})")
    for fl in s["verdict"]["floors"]:
        mark = "PASS" if fl["passed"] else "FAIL"
        print(f"  [{mark}] {fl['name']}: {fmt(fl['value'])} (limit {fmt(fl['limit'])})"
              + (f" — {fl['detail']}" if fl["detail"] else ""))
    vps = t["variants_per_s"]
    line = (f"wall time {t['wall_time_s']:.2f} s, {t['variants_run']} variants run, "
            f"{fmt(vps)} variants/s")
    if t["speedup_vs_serial"] is not None:
        line += (f"; the runs took {t['variant_time_s']:.2f} s together: "
                 f"×{t['speedup_vs_serial']:.2f} over one after another on one core")
    print(line)
    print(f"folder: {out.out_dir} ({s['files']['table']}"
          + (f", {s['files']['parquet']}" if s["files"]["parquet"] else "")
          + f", {s['files']['plot']}, {s['files']['timings']})")
    if out.status == 130:
        print("INTERRUPTED: run the same command again to resume")
    else:
        print("PASSED" if out.status == 0 else "FAILED: " + ", ".join(
            fl["name"] for fl in s["verdict"]["floors"] if not fl["passed"]))
    return out.status

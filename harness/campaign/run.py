"""Campaigns: many deterministic lockstep runs of scenario variants, one table.

A campaign spec (TOML, docs/campaigns.md) names base scenarios and the values to
vary: any dotted scenario key, with :meth:`Scenario.with_values` semantics
(``"driver.amplitude_deg"``, ``"ecu.calibration"``, ``"duration_s"``). Each
``[[sweep]]`` block is a grid (lists of values, every combination), a random
sample (distributions drawn with a seeded :class:`numpy.random.Generator`), or
both (every grid point crossed with the same draws: paired comparisons).
Several sweeps, over one or several scenarios, are joined into one set of
variants.

Every variant has a stable id: a hash of its parameters (:func:`variant_id`).
It runs once, in lockstep, in ``<out>/runs/<id>/`` (a normal run folder). The
campaign folder holds::

    campaign.json          manifest: the spec's hash, every variant and its status
    results.csv            one row per variant (sorted by id): parameters, pass/fail,
                           every criterion's value and verdict, headline metrics,
                           fault figures, the run folder (no wall times: the table of
                           one campaign is the same bytes whatever ran it)
    results.parquet        the same table, when pyarrow is importable (optional)
    timings.csv            wall times per variant (which worker, how long)
    campaign-summary.json  counts, pass rate per parameter value, fault aggregation,
                           the verdict's floors, wall time and variants per second
    campaign.png           pass rate per parameter value, criteria against parameters

Resumable: a variant whose run folder holds a valid ``summary.json`` for the
same scenario definition is not run again (:func:`stored_summary`); a crashed
variant (its run raised) is a row with the error and runs again next time.

Executors (:class:`Executor`): :class:`LocalExecutor` (a process pool over the
cores; one core: in this process) and :class:`DaskExecutor` (a
``dask.distributed`` scheduler, many machines; extra ``steer-sil[dask]``). On
the ``virtual`` bus every variant gets its own channel, on ``udp_multicast``
:func:`~steer_sil.harness.run.launcher.run_scenario` picks a private port per run: parallel
runs never hear each other.

Faults (:func:`aggregate_faults`): a run's summary may carry ``faults``, a list
of injected faults (``kind``, ``target``, ``detected``,
``detection_latency_cycles``, ``recovered``, ``safe_state``) and, for a clean
run, ``false_positive``; the campaign aggregates them (detection rate per kind,
latency distribution, recoveries, false positives) and judges them against the
floors of ``[verdict]`` (:class:`Verdict`).
"""

from __future__ import annotations

import json
import math
import sys
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from steer_sil.harness.campaign.execute import (
    DaskExecutor,
    Executor,
    LocalExecutor,
    VariantResult,
    VariantTask,
    compact_summary,
    stored_summary,
    unpack_run_dir,
)
from steer_sil.harness.campaign.faults import _rate, aggregate_faults, judge
from steer_sil.harness.campaign.plot import _groups, _numeric, _swept, write_plot
from steer_sil.harness.campaign.spec import (
    FORMAT,
    MANIFEST,
    PLOT_PNG,
    PROBE,
    RESULTS_CSV,
    RESULTS_PARQUET,
    RUNS,
    SUMMARY_JSON,
    TIMINGS_CSV,
    CampaignError,
    CampaignSpec,
    Variant,
    _plain,
    expand,
)
from steer_sil.harness.campaign.table import (
    _atomic_write,
    _now,
    _write_timings,
    table,
    write_csv,
    write_parquet,
)
from steer_sil.harness.transport import TransportError, parse_bus_spec, shared_medium

__all__ = ["CampaignOutcome", "run_campaign"]

# ------------------------------------------------------------------------ campaign


@dataclass
class CampaignOutcome:
    """Result of :func:`run_campaign`.

    Attributes
    ----------
    status : int
        0 every floor holds, 1 a floor is broken, 130 interrupted.
    out_dir : Path
    summary : dict
        What ``campaign-summary.json`` holds.
    results : dict
        Variant id → :class:`VariantResult`.
    notes : list of str
        Remarks for the user (the spec changed since the last session, ...).
    """

    status: int
    out_dir: Path
    summary: dict[str, Any]
    results: dict[str, VariantResult]
    variants: list[Variant]
    notes: list[str] = field(default_factory=list)


class _NoBar:
    """The progress bar when none is shown."""

    def update(self, n: int = 1) -> None:
        """Nothing."""

    def set_postfix(self, **kw: Any) -> None:
        """Nothing."""

    def close(self) -> None:
        """Nothing."""


class _LineBar:
    """The progress where stderr is no terminal (CI, ``nohup``): a line every few seconds.

    >>> import io
    >>> t = [0.0]
    >>> out = io.StringIO()
    >>> bar = _LineBar("sweep", 3, out, clock=lambda: t[0])
    >>> bar.update(); t[0] = 6.0; bar.set_postfix(passed=1, failed=0); bar.update()
    >>> bar.close()
    >>> print(out.getvalue(), end="")
    sweep: 2/3 variants (passed 1, failed 0), 6 s
    sweep: 2/3 variants (passed 1, failed 0), 6 s, ended
    """

    def __init__(self, name: str, total: int, stream: Any, *, every_s: float = 5.0,
                 clock: Any = time.monotonic) -> None:
        self.name, self.total, self.stream = name, total, stream
        self.every_s, self.clock = every_s, clock
        self.done = 0
        self.post: dict[str, Any] = {}
        self.t0 = clock()
        self.last = self.t0

    def _line(self) -> str:
        post = ", ".join(f"{k} {v}" for k, v in self.post.items())
        return (f"{self.name}: {self.done}/{self.total} variants"
                f"{f' ({post})' if post else ''}, {self.clock() - self.t0:.0f} s")

    def update(self, n: int = 1) -> None:
        """``n`` more variants done; a line when the last one is old enough."""
        self.done += n
        if self.clock() - self.last >= self.every_s:
            self.last = self.clock()
            self.stream.write(self._line() + "\n")
            self.stream.flush()

    def set_postfix(self, refresh: bool = False, **kw: Any) -> None:
        """The counts shown after the figures."""
        self.post = dict(kw)

    def close(self) -> None:
        """The last line."""
        self.stream.write(self._line() + ", ended\n")
        self.stream.flush()


def _read_manifest(out_dir: Path, spec: CampaignSpec) -> dict[str, Any] | None:
    """The folder's manifest (None for a new or empty folder); refuse other content."""
    if out_dir.exists() and not out_dir.is_dir():
        raise CampaignError(f"--out {str(out_dir)!r} is a file; expected a folder")
    path = out_dir / MANIFEST
    if not path.is_file():
        if out_dir.is_dir() and any(out_dir.iterdir()):
            raise CampaignError(f"--out {str(out_dir)!r} is not empty and holds no {MANIFEST}; "
                                "expected a new or empty folder, or a campaign folder")
        return None
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise CampaignError(f"{path}: unreadable manifest ({e}); expected a campaign folder"
                            ) from None
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise CampaignError(f"{path}: not a {FORMAT} manifest")
    if m.get("name") != spec.name:
        raise CampaignError(f"--out {str(out_dir)!r} holds campaign {m.get('name')!r}; expected "
                            f"{spec.name!r} (choose another --out)")
    return m


def _check_parallel_bus(bus: str, parallel: bool) -> None:
    try:
        spec = parse_bus_spec(bus)
    except TransportError as e:
        raise CampaignError(f"--bus: {e}") from None
    if shared_medium(spec) and parallel:
        raise CampaignError(f"bus {spec} is shared by every run: parallel variants would hear "
                            "each other; expected virtual or udp_multicast (a private port per "
                            "run), or --jobs 1")


def _manifest(spec: CampaignSpec, variants: Sequence[Variant],
              results: Mapping[str, VariantResult], old: Mapping[str, Any] | None,
              session: Mapping[str, Any], bus: str) -> dict[str, Any]:
    sessions = list(old.get("sessions", [])) if old else []
    return {
        "format": FORMAT, "name": spec.name, "description": spec.description,
        "spec": spec.source, "spec_sha256": spec.sha256, "bus": bus,
        "created_utc": old.get("created_utc", session["started_utc"]) if old
        else session["started_utc"],
        "updated_utc": _now(),
        "sessions": [*sessions, dict(session)],
        "variants": [
            {"id": v.id, "scenario": v.scenario, "values": dict(v.values),
             "sweeps": list(v.sweeps), "run_dir": f"{RUNS}/{v.id}",
             "status": results[v.id].status if v.id in results else "pending",
             "resumed": results[v.id].resumed if v.id in results else False,
             "error": results[v.id].error if v.id in results else None}
            for v in sorted(variants, key=lambda v: v.id)],
    }


def run_campaign(
    spec: CampaignSpec,
    *,
    out_dir: Path | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    executor: Executor | None = None,
    bus: str | None = None,
    report: bool = False,
    rerun: bool = False,
    progress: bool | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> CampaignOutcome:
    """Run (or resume) a campaign and write its folder (see the module docstring).

    Parameters
    ----------
    out_dir
        Campaign folder (default ``campaigns/<name>``): new, empty, or one of this
        campaign (resumed).
    jobs
        Local processes (default: every core this process may use; 1: in this process).
    scheduler
        ``tcp://HOST:PORT`` of a Dask scheduler instead of the local pool.
    executor
        Any :class:`Executor` (overrides ``jobs`` and ``scheduler``).
    bus
        Overrides the spec's bus.
    report
        Write each run's ``report.png`` (off by default: slower).
    rerun
        Run every variant again, even those with a valid run folder.
    progress
        tqdm progress bar on stderr (None: when stderr is a terminal).
    clock
        Wall clock of the campaign (s), injectable for tests.

    Raises
    ------
    CampaignError
        Bad spec values, an unusable folder, an executor that cannot start.
    """
    variants = expand(spec)
    out = out_dir if out_dir is not None else Path("campaigns") / spec.name
    old = _read_manifest(out, spec)
    out.mkdir(parents=True, exist_ok=True)
    (out / RUNS).mkdir(exist_ok=True)
    probe_file = out / PROBE  # a worker that cannot read it ships its run folders back
    token = uuid.uuid4().hex
    probe_file.write_text(token, encoding="utf-8")
    probe = f"{probe_file.resolve()}={token}"
    notes: list[str] = []
    if old is not None and old.get("spec_sha256") != spec.sha256:
        notes.append(f"the spec changed since the last session of {out} (hash "
                     f"{str(old.get('spec_sha256'))[:12]} → {spec.sha256[:12]}); run folders "
                     "whose scenario is unchanged are reused")
    run_bus = bus if bus is not None else spec.bus
    if executor is None:
        executor = DaskExecutor(scheduler) if scheduler else LocalExecutor(jobs)
    results: dict[str, VariantResult] = {}
    tasks: list[VariantTask] = []
    for v in variants:
        rd = out / RUNS / v.id
        stored = None if rerun else stored_summary(rd, v.scenario_data)
        if stored is not None:
            results[v.id] = VariantResult(
                v.id, "passed" if stored["passed"] else "failed", compact_summary(stored),
                resumed=True)
        else:
            tasks.append(VariantTask(v.id, _plain(v.params), _plain(v.scenario_data), v.source,
                                     run_bus, str(rd.resolve()), report, probe))
    parallel = executor.kind != "local" or (isinstance(executor, LocalExecutor)
                                            and min(executor.jobs, len(tasks)) > 1)
    _check_parallel_bus(run_bus, parallel)
    session: dict[str, Any] = {"started_utc": _now(), "executor": executor.kind,
                               "workers": None, "ran": 0, "resumed": len(results),
                               "wall_time_s": None, "interrupted": False}
    manifest_path = out / MANIFEST
    _atomic_write(manifest_path, json.dumps(
        _manifest(spec, variants, results, old, session, run_bus), indent=1) + "\n")

    tty = bool(getattr(sys.stderr, "isatty", lambda: False)())
    show = progress if progress is not None else tty
    bar: Any = _NoBar()
    if progress is None and not tty:  # CI, nohup: a line every few seconds instead
        bar = _LineBar(spec.name, len(tasks), sys.stderr)
    elif show:
        class Bar(tqdm):  # type: ignore[misc]
            # no monitor thread (tqdm starts one per process, even for a disabled bar, and
            # never ends it): variants finish seconds apart, nothing for it to adjust
            monitor_interval = 0

        bar = Bar(total=len(tasks), desc=spec.name, unit="variant", file=sys.stderr,
                  dynamic_ncols=True)
    counts = {"passed": 0, "failed": 0, "error": 0}
    last_write = [time.monotonic()]

    def on_result(res: VariantResult) -> None:
        if res.archive is not None:  # from a worker without the campaign folder
            unpack_run_dir(res.archive, out / RUNS / res.variant_id)
            res.archive = None
        results[res.variant_id] = res
        session["ran"] += 1
        if res.status in counts:
            counts[res.status] += 1
        bar.update(1)
        bar.set_postfix(passed=counts["passed"], failed=counts["failed"],
                        errors=counts["error"], refresh=False)
        if time.monotonic() - last_write[0] >= 1.0:
            last_write[0] = time.monotonic()
            _atomic_write(manifest_path, json.dumps(
                _manifest(spec, variants, results, old, session, run_bus), indent=1) + "\n")

    interrupted = False
    t0 = clock()
    try:
        executor.run(tasks, on_result)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    wall = clock() - t0
    session.update(workers=executor.workers, wall_time_s=wall, interrupted=interrupted)
    _atomic_write(manifest_path, json.dumps(
        _manifest(spec, variants, results, old, session, run_bus), indent=1) + "\n")

    columns, rows = table(variants, results)
    write_csv(out / RESULTS_CSV, columns, rows)
    parquet = write_parquet(out / RESULTS_PARQUET, columns, rows)
    _write_timings(out / TIMINGS_CSV, variants, results)

    done = [results[v.id] for v in variants if v.id in results]
    n_pass = sum(r.status == "passed" for r in done)
    n_fail = sum(r.status == "failed" for r in done)
    n_err = sum(r.status == "error" for r in done)
    faults = aggregate_faults(
        [{**r.summary, "variant": r.variant_id} for r in sorted(done, key=lambda r: r.variant_id)
         if r.summary is not None])
    floors = judge(spec.verdict, variants=len(variants), passed=n_pass, errors=n_err,
                   faults=faults)
    ran = [r for r in done if not r.resumed]
    variant_time = sum(r.wall_s or 0.0 for r in ran)
    swept = _swept(variants)
    crit_stats: dict[str, dict[str, Any]] = {}
    for r in sorted(done, key=lambda r: r.variant_id):
        for c in (r.summary or {}).get("criteria", []):
            st = crit_stats.setdefault(str(c.get("name")), {"n": 0, "passed": 0, "values": []})
            st["n"] += 1
            st["passed"] += int(bool(c.get("passed")))
            if _numeric(c.get("value")):
                st["values"].append(float(c["value"]))
    for st in crit_stats.values():
        vals = st.pop("values")
        st.update(min=min(vals) if vals else None, max=max(vals) if vals else None)
    summary: dict[str, Any] = {
        "format": FORMAT, "name": spec.name, "description": spec.description,
        "spec": spec.source, "spec_sha256": spec.sha256, "bus": run_bus,
        "variants": len(variants), "ran": len(ran), "resumed": len(done) - len(ran),
        "pending": len(variants) - len(done), "passed": n_pass, "failed": n_fail,
        "errors": n_err, "pass_rate": _rate(n_pass, len(variants)),
        "interrupted": interrupted, "swept": swept,
        "pass_rate_by_parameter": {
            k: [{kk: g[kk] for kk in ("value", "n", "passed", "rate")}
                for g in _groups(variants, results, k)] for k in swept},
        "criteria": crit_stats,
        "faults": faults,
        "verdict": {"passed": all(f["passed"] for f in floors) and not interrupted,
                    "floors": floors},
        "timing": {
            "executor": executor.kind, "workers": executor.workers, "wall_time_s": wall,
            "variants_run": len(ran),
            "variants_per_s": len(ran) / wall if wall > 0 and ran else None,
            "variant_time_s": variant_time,
            "speedup_vs_serial": variant_time / wall if wall > 0 and ran else None,
        },
        "files": {"manifest": MANIFEST, "table": RESULTS_CSV,
                  "parquet": RESULTS_PARQUET if parquet else None, "timings": TIMINGS_CSV,
                  "plot": PLOT_PNG, "runs": RUNS},
    }
    write_plot(out / PLOT_PNG, f"{spec.name}: {n_pass}/{len(variants)} passed, {n_fail} failed, "
               f"{n_err} errors", variants, results, faults)
    _atomic_write(out / SUMMARY_JSON, json.dumps(_strict_json(summary), indent=1) + "\n")
    status = 130 if interrupted else (0 if summary["verdict"]["passed"] else 1)
    return CampaignOutcome(status, out, summary, results, variants, notes)


def _strict_json(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): _strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict_json(v) for v in obj]
    return obj

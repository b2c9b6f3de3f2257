"""A campaign's results table (CSV, Parquet when pyarrow is there) and its timings."""

from __future__ import annotations

import csv
import datetime as _dt
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from steer_sil.harness.campaign.execute import VariantResult
from steer_sil.harness.campaign.faults import run_fault_figures
from steer_sil.harness.campaign.plot import _numeric
from steer_sil.harness.campaign.spec import RUNS, Variant, _canonical

__all__ = ["table"]


# ------------------------------------------------------------------------ table


def _metric_cells(metrics: Any) -> dict[str, Any]:
    """Scalar metrics (and short lists) flattened to ``metric.<a>[.<b>]``."""
    out: dict[str, Any] = {}
    if not isinstance(metrics, Mapping):
        return out

    def scalar(v: Any) -> bool:
        return v is None or isinstance(v, (bool, int, float, str))

    def short_list(v: Any) -> bool:
        return isinstance(v, list) and len(v) <= 16 and all(scalar(x) for x in v)

    for k, v in metrics.items():
        if scalar(v) or short_list(v):
            out[f"metric.{k}"] = v
        elif isinstance(v, Mapping):
            for k2, v2 in v.items():
                if scalar(v2) or short_list(v2):
                    out[f"metric.{k}.{k2}"] = v2
    return out


def _fault_cells(summary: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if "faults" in summary:
        recs, _, bad = run_fault_figures(summary)
        lat = [r.detection_latency_cycles for r in recs if r.detection_latency_cycles is not None]
        out.update({
            "faults.injected": len(recs), "faults.detected": sum(r.detected for r in recs),
            "faults.recovered": sum(bool(r.recovered) for r in recs),
            "faults.safe_state": sum(r.safe_state for r in recs),
            "faults.latency_max_cycles": max(lat) if lat else None,
            "faults.invalid": len(bad),
        })
    if "false_positive" in summary:
        out["false_positive"] = summary["false_positive"]
    return out


def _row(v: Variant, res: VariantResult | None) -> dict[str, Any]:
    row: dict[str, Any] = {"variant": v.id, "scenario": v.scenario,
                           "sweep": ",".join(str(i) for i in v.sweeps)}
    row.update({f"param.{k}": val for k, val in v.values.items()})
    status = res.status if res is not None else "pending"
    s = res.summary if res is not None and res.summary is not None else None
    row["status"] = status
    row["passed"] = s.get("passed") if s is not None else None
    row["reason"] = s.get("reason") if s is not None else None
    row["error"] = res.error if res is not None else None
    if s is not None:
        for c in s.get("criteria", []):
            row[f"crit.{c.get('name')}"] = c.get("value")
            row[f"crit.{c.get('name')}.passed"] = c.get("passed")
        row.update(_metric_cells(s.get("metrics")))
        row.update(_fault_cells(s))
    row["run_dir"] = f"{RUNS}/{v.id}"
    return row


def table(
    variants: Sequence[Variant], results: Mapping[str, VariantResult]
) -> tuple[list[str], list[dict[str, Any]]]:
    """Columns and rows (sorted by variant id) of ``results.csv``.

    Columns: ``variant``, ``scenario``, ``sweep``, ``param.<key>`` (sorted),
    ``status``, ``passed``, ``reason``, ``error``, then ``crit.<name>`` and
    ``crit.<name>.passed``, ``metric.<...>``, fault columns (first appearance
    over the sorted rows), and ``run_dir`` (relative to the campaign folder).
    Wall times are not in it (:data:`TIMINGS_CSV`).
    """
    ordered = sorted(variants, key=lambda v: v.id)
    rows = [_row(v, results.get(v.id)) for v in ordered]
    params = sorted({k for v in ordered for k in v.values})
    head = ["variant", "scenario", "sweep", *(f"param.{k}" for k in params),
            "status", "passed", "reason", "error"]
    seen = set(head) | {"run_dir"}
    rest: list[str] = []
    for row in rows:
        for k in row:
            if k not in seen:
                seen.add(k)
                rest.append(k)
    crit = [k for k in rest if k.startswith("crit.")]
    metric = [k for k in rest if k.startswith("metric.")]
    other = [k for k in rest if k not in crit and k not in metric]
    return [*head, *crit, *metric, *other, "run_dir"], rows


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(v, (int, str)):
        return str(v)
    return _canonical(v)


def write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """The table as CSV (UTF-8, ``\\n`` line ends, empty cell for none)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(row.get(c)) for c in columns])
    _atomic_write(path, buf.getvalue())


def write_parquet(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> bool:
    """The table as Parquet when pyarrow is importable (returns whether it was written).

    A column of booleans is boolean, of integers int64, of numbers float64,
    anything else text (as in the CSV).
    """
    try:
        # optional dependency: Parquet output only where pyarrow is installed
        import pyarrow as pa
        import pyarrow.parquet as pq  # optional (see above)
    except ImportError:
        return False
    arrays = []
    for c in columns:
        vals = [row.get(c) for row in rows]
        present = [x for x in vals if x is not None]
        if present and all(isinstance(x, bool) for x in present):
            arrays.append(pa.array(vals, type=pa.bool_()))
        elif present and all(isinstance(x, int) and not isinstance(x, bool) for x in present):
            arrays.append(pa.array(vals, type=pa.int64()))
        elif present and all(_numeric(x) for x in present):
            arrays.append(pa.array([None if x is None else float(x) for x in vals],
                                   type=pa.float64()))
        else:
            arrays.append(pa.array([None if x is None else _cell(x) for x in vals],
                                   type=pa.string()))
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(pa.Table.from_arrays(arrays, names=list(columns)), tmp)
    os.replace(tmp, path)
    return True


def _write_timings(path: Path, variants: Sequence[Variant],
                   results: Mapping[str, VariantResult]) -> None:
    cols = ["variant", "outcome", "wall_s", "launcher_wall_time_s", "sim_time_s",
            "realtime_factor", "worker"]
    rows = []
    for v in sorted(variants, key=lambda v: v.id):
        r = results.get(v.id)
        s = (r.summary or {}) if r is not None else {}
        outcome = ("pending" if r is None else "resumed" if r.resumed
                   else "error" if r.status == "error" else r.status)
        rows.append({"variant": v.id, "outcome": outcome,
                     "wall_s": r.wall_s if r is not None else None,
                     "launcher_wall_time_s": s.get("launcher_wall_time_s"),
                     "sim_time_s": s.get("sim_time_s"),
                     "realtime_factor": s.get("realtime_factor"),
                     "worker": r.worker if r is not None else None})
    write_csv(path, cols, rows)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


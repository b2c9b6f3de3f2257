"""A campaign's fault figures (detection, latency per kind) and its verdict over all variants."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from steer_sil.harness.campaign.spec import Verdict, _finite, _label

__all__ = ["FaultRecord", "aggregate_faults", "judge", "latency_stats"]


# ------------------------------------------------------------------------ faults


@dataclass(frozen=True)
class FaultRecord:
    """One injected fault as a run's summary reports it (``summary["faults"][i]``)."""

    kind: str
    target: str
    detected: bool
    detection_latency_cycles: float | None
    recovered: bool | None
    safe_state: bool

    @classmethod
    def from_mapping(cls, d: Any, where: str) -> FaultRecord:
        """Check one entry strictly; ValueError (one line) when malformed."""
        if not isinstance(d, Mapping):
            raise ValueError(f"{where}: expected a table, got {d!r}")
        for key in ("kind", "target", "detected", "detection_latency_cycles", "recovered",
                    "safe_state"):
            if key not in d:
                raise ValueError(f"{where}: missing key {key!r}")
        kind, target = d["kind"], d["target"]
        if not isinstance(kind, str) or not kind:
            raise ValueError(f"{where}: kind must be a non-empty string, got {kind!r}")
        if not isinstance(target, str):
            raise ValueError(f"{where}: target must be a string, got {target!r}")
        for key in ("detected", "safe_state"):
            if not isinstance(d[key], bool):
                raise ValueError(f"{where}: {key} must be true or false, got {d[key]!r}")
        lat = d["detection_latency_cycles"]
        if lat is not None and not (_finite(lat) and float(lat) >= 0.0):
            raise ValueError(f"{where}: detection_latency_cycles must be a number >= 0 or "
                             f"null, got {lat!r}")
        rec = d["recovered"]
        if rec is not None and not isinstance(rec, bool):
            raise ValueError(f"{where}: recovered must be true, false or null, got {rec!r}")
        return cls(kind, target, d["detected"], None if lat is None else float(lat), rec,
                   d["safe_state"])


def run_fault_figures(
    summary: Mapping[str, Any], where: str = "summary"
) -> tuple[list[FaultRecord], bool | None, list[str]]:
    """A run's faults, its ``false_positive`` flag (clean runs) and any malformed entries.

    The one place that knows where a run's summary keeps its fault figures.
    """
    problems: list[str] = []
    records: list[FaultRecord] = []
    raw = summary.get("faults")
    if raw is not None and not isinstance(raw, list):
        problems.append(f"{where}: faults must be a list, got {type(raw).__name__}")
        raw = None
    for i, entry in enumerate(raw or []):
        try:
            records.append(FaultRecord.from_mapping(entry, f"{where}: faults[{i}]"))
        except ValueError as e:
            problems.append(str(e))
    fp = summary.get("false_positive")
    if fp is not None and not isinstance(fp, bool):
        problems.append(f"{where}: false_positive must be true, false or null, got {fp!r}")
        fp = None
    return records, fp, problems


def latency_stats(values: Sequence[float]) -> dict[str, Any]:
    """Detection latency distribution (cycles): count, p50/p99 (nearest rank), max, histogram.

    Whole cycles over a range of at most 60 get one bin per cycle (``lo`` ≤ x < ``hi``
    with ``hi = lo + 1``); otherwise ten equal bins.

    >>> s = latency_stats([1, 1, 2, 3])
    >>> s["p50"], s["p99"], s["max"], [b["count"] for b in s["histogram"]]
    (1.0, 3.0, 3.0, [2, 1, 1])
    """
    xs = sorted(float(v) for v in values)
    n = len(xs)
    if n == 0:
        return {"n": 0, "p50": None, "p99": None, "max": None, "mean": None, "histogram": []}

    def rank(p: float) -> float:
        return xs[max(0, math.ceil(p / 100.0 * n) - 1)]

    hist: list[dict[str, Any]] = []
    if all(x.is_integer() for x in xs) and xs[-1] - xs[0] <= 60:
        counts: dict[int, int] = {}
        for x in xs:
            counts[int(x)] = counts.get(int(x), 0) + 1
        for c in range(int(xs[0]), int(xs[-1]) + 1):
            hist.append({"lo": float(c), "hi": float(c + 1), "count": counts.get(c, 0)})
    else:
        cnt, edges = np.histogram(np.asarray(xs), bins=10)
        hist = [{"lo": float(edges[i]), "hi": float(edges[i + 1]), "count": int(cnt[i])}
                for i in range(len(cnt))]
    return {"n": n, "p50": rank(50), "p99": rank(99), "max": xs[-1],
            "mean": float(sum(xs) / n), "histogram": hist}


def _rate(num: int, den: int) -> float | None:
    return num / den if den else None


def aggregate_faults(summaries: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Aggregate the fault figures of many runs' summaries.

    A run with a non-empty ``faults`` list is a fault run, any other a clean
    run; ``false_positive`` counts on clean runs only.

    Returns
    -------
    dict
        ``runs``, ``fault_runs``, ``clean_runs``, ``injected``, ``detected``,
        ``detection_rate``, ``by_kind`` (per kind: ``injected``, ``detected``,
        ``detection_rate``, ``latency_cycles``, ``recovered``, ``recovery_known``,
        ``recovery_rate``, ``safe_state``, ``safe_state_rate``),
        ``latency_cycles`` (:func:`latency_stats` over every detected fault),
        ``recovered``, ``recovery_known``, ``recovery_rate``, ``safe_state``,
        ``safe_state_rate``, ``clean_runs_reporting`` (clean runs with a
        ``false_positive`` flag), ``false_positives``, ``false_positive_rate``,
        ``invalid`` (count) and ``invalid_examples`` (the first ten messages).
    """
    runs = fault_runs = clean = reporting = fps = 0
    records: list[FaultRecord] = []
    problems: list[str] = []
    for i, s in enumerate(summaries):
        where = str(s.get("variant", f"run {i}")) if isinstance(s, Mapping) else f"run {i}"
        recs, fp, bad = run_fault_figures(s, where)
        problems += bad
        runs += 1
        if recs:
            fault_runs += 1
            records += recs
        elif s.get("faults") in (None, []):
            clean += 1
            if fp is not None:
                reporting += 1
                fps += int(fp)

    def block(rs: Sequence[FaultRecord]) -> dict[str, Any]:
        known = [r for r in rs if r.recovered is not None]
        det = sum(r.detected for r in rs)
        safe = sum(r.safe_state for r in rs)
        rec = sum(bool(r.recovered) for r in known)
        lat = [r.detection_latency_cycles for r in rs
               if r.detected and r.detection_latency_cycles is not None]
        return {"injected": len(rs), "detected": det, "detection_rate": _rate(det, len(rs)),
                "latency_cycles": latency_stats([x for x in lat if x is not None]),
                "recovered": rec, "recovery_known": len(known),
                "recovery_rate": _rate(rec, len(known)), "safe_state": safe,
                "safe_state_rate": _rate(safe, len(rs))}

    kinds = sorted({r.kind for r in records})
    overall = block(records)
    return {
        "runs": runs, "fault_runs": fault_runs, "clean_runs": clean,
        **overall,
        "by_kind": {k: block([r for r in records if r.kind == k]) for k in kinds},
        "clean_runs_reporting": reporting, "false_positives": fps,
        "false_positive_rate": _rate(fps, reporting),
        "invalid": len(problems), "invalid_examples": problems[:10],
    }


def _floor(name: str, value: Any, limit: Any, ok: bool, detail: str = "") -> dict[str, Any]:
    return {"name": name, "value": value, "limit": limit, "passed": bool(ok), "detail": detail}


def judge(
    verdict: Verdict, *, variants: int, passed: int, errors: int, faults: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """The verdict's floors, each ``{name, value, limit, passed, detail}``.

    ``pass_rate`` and ``errors`` always; the fault floors when set (a floor with
    nothing to judge is broken, see :class:`Verdict`).
    """
    v = verdict
    out: list[dict[str, Any]] = []
    rate = _rate(passed, variants)
    out.append(_floor("pass_rate", rate, v.pass_rate_min,
                      rate is not None and rate >= v.pass_rate_min,
                      f"{passed} of {variants} variants passed" if variants else "no variants"))
    out.append(_floor("errors", errors, v.errors_max, errors <= v.errors_max,
                      "variants whose run raised"))
    by_kind: Mapping[str, Any] = faults.get("by_kind", {})
    lat: Mapping[str, Any] = faults.get("latency_cycles", {})
    if v.detection_rate_min is not None:
        rates = {k: b["detection_rate"] for k, b in by_kind.items()}
        worst = min(rates.values()) if rates else None
        detail = ("per kind: " + ", ".join(f"{k} {_label(r)}" for k, r in rates.items())
                  if rates else "no fault injected")
        out.append(_floor("detection_rate", worst, v.detection_rate_min,
                          worst is not None and worst >= v.detection_rate_min, detail))
    for name, key, limit in (("latency_cycles", "max", v.latency_cycles_max),
                             ("latency_p99_cycles", "p99", v.latency_p99_cycles_max)):
        if limit is not None:
            val = lat.get(key)
            out.append(_floor(name, val, limit, val is not None and val <= limit,
                              f"{lat.get('n', 0)} detected faults with a latency"
                              if val is not None else "no detection latency measured"))
    for name, key, limit, what in (
            ("recovery_rate", "recovery_rate", v.recovery_rate_min, "faults with a known "
             "recovery"), ("safe_state_rate", "safe_state_rate", v.safe_state_rate_min,
                           "injected faults")):
        if limit is not None:
            val = faults.get(key)
            out.append(_floor(name, val, limit, val is not None and val >= limit,
                              what if val is not None else f"no {what}"))
    if v.false_positives_max is not None:
        n = int(faults.get("clean_runs_reporting", 0))
        val = faults.get("false_positives") if n else None
        out.append(_floor("false_positives", val, v.false_positives_max,
                          val is not None and val <= v.false_positives_max,
                          f"over {n} clean runs" if n else
                          "no clean run reports false_positive"))
    if v.judges_faults and faults.get("invalid", 0):
        examples = faults.get("invalid_examples", [])
        out.append(_floor("fault_records", faults["invalid"], 0, False,
                          "malformed fault figures: " + (examples[0] if examples else "")))
    return out



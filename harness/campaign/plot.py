"""``campaign.png``: pass rates per value, criteria against the swept parameters, faults."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from steer_sil.harness.campaign.execute import VariantResult
from steer_sil.harness.campaign.faults import _rate
from steer_sil.harness.campaign.spec import _MAX_BINS_DISTINCT, Variant, _canonical, _label

__all__: list[str] = []


# ------------------------------------------------------------------------ summary, plot


def _numeric(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _group_key(x: Any) -> str:
    """Numbers by value (``10`` and ``10.0`` are one group), anything else as JSON."""
    return _canonical(float(x)) if _numeric(x) else _canonical(x)


def _swept(variants: Sequence[Variant]) -> list[str]:
    """Parameters (and ``scenario``) that take two or more values (among the variants
    that have them)."""
    keys = ["scenario", *sorted({k for v in variants for k in v.values})]
    out = []
    for k in keys:
        vals = {_group_key(v.params[k]) for v in variants if k in v.params}
        if len(vals) >= 2:
            out.append(k)
    return out


def _groups(
    variants: Sequence[Variant], results: Mapping[str, VariantResult], key: str
) -> list[dict[str, Any]]:
    """Pass rate per value of one parameter (numeric with many values: 6 bins); variants
    without the parameter are left out."""
    having = [v for v in variants if key in v.params]
    vals = [v.params[key] for v in having]
    ok = [results.get(v.id) is not None and results[v.id].status == "passed" for v in having]
    distinct = {_group_key(x) for x in vals}
    if all(_numeric(x) for x in vals) and len(distinct) > _MAX_BINS_DISTINCT:
        xs = np.asarray(vals, dtype=float)
        edges = np.linspace(float(xs.min()), float(xs.max()), 7)
        out: list[dict[str, Any]] = []
        for i in range(6):
            lo, hi = float(edges[i]), float(edges[i + 1])
            inside = (xs >= lo) & ((xs < hi) if i < 5 else (xs <= hi))
            n = int(inside.sum())
            p = int(sum(o for o, m in zip(ok, inside) if m))
            out.append({"value": f"[{lo:.4g}, {hi:.4g}{')' if i < 5 else ']'}", "x": (lo + hi) / 2,
                        "n": n, "passed": p, "rate": _rate(p, n)})
        return out
    by: dict[str, dict[str, Any]] = {}
    for x, o in zip(vals, ok):
        x = float(x) if _numeric(x) else x
        g = by.setdefault(_group_key(x), {"value": _label(x), "x": x, "n": 0, "passed": 0})
        g["n"] += 1
        g["passed"] += int(o)

    def order(g: dict[str, Any]) -> tuple[int, float, str]:
        x = g["x"]
        return (0, float(x), "") if _numeric(x) else (1, 0.0, str(g["value"]))

    groups = sorted(by.values(), key=order)
    for g in groups:
        g["rate"] = _rate(g["passed"], g["n"])
    return groups


def write_plot(
    path: Path, title: str, variants: Sequence[Variant], results: Mapping[str, VariantResult],
    faults: Mapping[str, Any],
) -> None:
    """``campaign.png``: pass rate per parameter value (top row), each numeric criterion
    against each swept parameter (one row per criterion, pass ● / fail ×), and, with
    faults, the detection rate per kind and the latency histogram."""
    # heavy (≈ 0.5 s): matplotlib is loaded only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy, see above

    params = _swept(variants)[:6] or ["scenario"]
    crit_values: dict[str, set[float]] = {}
    for v in sorted(variants, key=lambda v: v.id):
        r = results.get(v.id)
        for c in (r.summary or {}).get("criteria", []) if r is not None else []:
            if _numeric(c.get("value")):
                crit_values.setdefault(str(c.get("name")), set()).add(float(c["value"]))
    # criteria whose value is the same in every run (0 E2E errors, ...) say nothing here
    crit_names = [n for n, vals in crit_values.items() if len(vals) >= 2]
    shown = crit_names[:6]
    fault_row = int(faults.get("injected", 0)) > 0
    nrows = 1 + len(shown) + int(fault_row)
    ncols = max(len(params), 2 if fault_row else 1)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols, 2.4 * nrows + 0.9),
                             squeeze=False, constrained_layout=True)
    for ax in axes.flat:
        ax.set_visible(False)

    def categorical(key: str) -> tuple[bool, list[str]]:
        vals = [v.params[key] for v in variants if key in v.params]
        if all(_numeric(x) for x in vals):
            return False, []
        return True, sorted({_label(x) for x in vals})

    for j, key in enumerate(params):
        ax = axes[0][j]
        ax.set_visible(True)
        groups = _groups(variants, results, key)
        xs = range(len(groups))
        rates = [g["rate"] or 0.0 for g in groups]
        ax.bar(xs, rates, color=["tab:green" if r == 1.0 else "tab:orange" if r > 0 else
                                 "tab:red" for r in rates])
        for xi, g in zip(xs, groups):
            ax.text(xi, min(rates[xi], 0.92) + 0.03, f"{g['passed']}/{g['n']}", ha="center",
                    fontsize=7)
        ax.set_xticks(list(xs), [str(g["value"]) for g in groups], fontsize=7,
                      rotation=30 if len(groups) > 4 else 0)
        ax.set_ylim(0, 1.08)
        ax.set_title(f"pass rate by {key}", fontsize=8)
        ax.grid(True, axis="y", lw=0.3)
    for i, cname in enumerate(shown, 1):
        for j, key in enumerate(params):
            ax = axes[i][j]
            ax.set_visible(True)
            cat, labels = categorical(key)
            pts: dict[bool, tuple[list[float], list[float]]] = {True: ([], []), False: ([], [])}
            limits = set()
            for v in variants:
                r = results.get(v.id)
                crit = next((c for c in (r.summary or {}).get("criteria", [])
                             if c.get("name") == cname), None) if r is not None else None
                if crit is None or not _numeric(crit.get("value")) or key not in v.params:
                    continue
                p = v.params[key]
                x = float(labels.index(_label(p))) if cat else float(p)
                pts[bool(crit.get("passed"))][0].append(x)
                pts[bool(crit.get("passed"))][1].append(float(crit["value"]))
                limits.add(_canonical(crit.get("limit")))
            if not pts[True][0] and not pts[False][0]:
                ax.set_visible(False)  # the criterion and the parameter share no variant
                continue
            ax.scatter(*pts[True], s=14, c="tab:green", marker="o", label="pass")
            ax.scatter(*pts[False], s=22, c="tab:red", marker="x", label="fail")
            if len(limits) == 1:
                lim = json.loads(next(iter(limits)))
                for y in (lim if isinstance(lim, list) else [lim]):
                    if _numeric(y):
                        ax.axhline(float(y), color="0.4", lw=0.8, ls="--")
            if cat:
                ax.set_xticks(range(len(labels)), labels, fontsize=7)
            ax.set_title(f"{cname} vs {key}", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(True, lw=0.3)
    if fault_row:
        ax = axes[nrows - 1][0]
        ax.set_visible(True)
        by_kind = faults.get("by_kind", {})
        kinds = list(by_kind)
        ax.bar(range(len(kinds)), [by_kind[k]["detection_rate"] or 0.0 for k in kinds],
               color="tab:blue")
        ax.set_xticks(range(len(kinds)), kinds, fontsize=7)
        ax.set_ylim(0, 1.05)
        ax.set_title("detection rate per fault kind", fontsize=8)
        ax = axes[nrows - 1][1]
        ax.set_visible(True)
        hist = faults.get("latency_cycles", {}).get("histogram", [])
        if hist:
            ax.bar([h["lo"] for h in hist], [h["count"] for h in hist],
                   width=[h["hi"] - h["lo"] for h in hist], align="edge", color="tab:purple")
        lat = faults.get("latency_cycles", {})
        ax.set_title(f"detection latency (cycles): p50 {_label(lat.get('p50'))}, "
                     f"p99 {_label(lat.get('p99'))}, max {_label(lat.get('max'))}", fontsize=8)
    more = len(crit_names) - len(shown)
    fig.suptitle(title + (f" ({more} more varying criteria in the table)" if more > 0 else ""),
                 fontsize=10)
    fig.savefig(path, dpi=80)
    plt.close(fig)



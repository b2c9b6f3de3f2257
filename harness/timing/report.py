"""Outputs of the bus timing analyser: ``timing.json``, ``timing.png`` and the printed table.

``timing.json`` is strict JSON (``allow_nan=False``): a value that cannot be
measured is ``null`` and its reason is under ``null_reasons`` of the same
object. Times are ms of log time, event times s from the log start, loads
fractions. Event lists (violations, bursts, timeouts, E2E events) keep the
first :data:`MAX_EVENTS` entries; their counts are always complete.

``timing.png`` (matplotlib's Agg canvas, no display and no pyplot state):
gaps over time normalised by the cycle time with the violations marked, the
bus load per window, the latency CDFs, and a period histogram per timed id
with its limits drawn.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from steer_sil.harness.logs.ids import format_frame_id
from steer_sil.harness.logs.strict_json import write_strict_json
from steer_sil.harness.timing.results import FrameStats, LatencyStats, LimitCheck, TimingResult

__all__ = [
    "MAX_EVENTS",
    "format_report",
    "format_table",
    "plot_timing",
    "timing_to_dict",
    "write_json",
    "write_outputs",
]

#: Entries kept per event list in ``timing.json``.
MAX_EVENTS = 200

#: Period histograms drawn in ``timing.png`` at most (failing ids first).
MAX_HISTOGRAMS = 12


# ---------------------------------------------------------------------------- JSON


def _finite(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _ms(x: float | None) -> float | None:
    return _finite(None if x is None else x * 1e3)


def _put(out: dict[str, Any], key: str, value: Any, reason: str | None) -> None:
    """``out[key] = value``; a None value records its reason under ``null_reasons``."""
    out[key] = value
    if value is None:
        out.setdefault("null_reasons", {})[key] = reason or "not measured"


def _events(times: Sequence[float]) -> list[float]:
    return [round(float(t), 9) for t in times[:MAX_EVENTS]]


def _frame_dict(f: FrameStats) -> dict[str, Any]:
    s = f.spec
    r = f.reasons
    d: dict[str, Any] = {
        "name": s.name,
        "id": format_frame_id(s.frame_id, s.extended),
        "frame_id": s.frame_id,
        "extended": s.extended,
        "known": s.name is not None,
        "count": f.count,
        "remote_frames": f.remote_frames,
        "dlc": s.dlc,
        "dlc_mismatches": f.dlc_mismatches,
        "cycle_source": s.cycle_source or None,
    }
    no_cycle = r.get("violations") or r.get("timeouts") or "no cycle time"
    _put(d, "cycle_ms", _ms(f.cycle_s), no_cycle)
    _put(d, "lower_limit_ms", _ms(f.lower_s), "no lower gap limit")
    _put(d, "upper_limit_ms", _ms(f.upper_s), "no upper gap limit")
    _put(d, "timeout_ms", _ms(f.timeout_s), r.get("timeouts"))
    _put(d, "mean_period_ms", _ms(f.mean_s), r.get("mean"))
    _put(d, "min_period_ms", _ms(f.min_s), r.get("min"))
    _put(d, "max_period_ms", _ms(f.max_s), r.get("max"))
    _put(d, "jitter_std_ms", _ms(f.jitter_std_s), r.get("jitter_std"))
    _put(d, "jitter_p99_ms", _ms(f.jitter_p99_s), r.get("jitter_p99"))
    if f.violations is None:
        _put(d, "violations", None, r.get("violations"))
    else:
        d["violations"] = {
            "total": f.violations,
            "early": f.early,
            "late": f.late,
            "early_times_s": _events(f.early_times_s),
            "late_times_s": _events(f.late_times_s),
        }
        d["bursts"] = {
            "count": len(f.bursts),
            "largest_frames": f.largest_burst,
            "list": [{"start_s": b.start_s, "frames": b.frames} for b in f.bursts[:MAX_EVENTS]],
        }
    if f.timeouts is None:
        _put(d, "timeouts", None, r.get("timeouts"))
    else:
        d["timeouts"] = {
            "count": len(f.timeouts),
            "list": [
                {"start_s": x.start_s, "length_ms": x.length_s * 1e3, "kind": x.kind}
                for x in f.timeouts[:MAX_EVENTS]
            ],
        }
    e = f.e2e
    if e is None:
        d["e2e"] = None
        if "e2e" in r:
            d.setdefault("null_reasons", {})["e2e"] = r["e2e"]
    else:
        d["e2e"] = {
            "profile": e.profile,
            "data_id": e.data_id,
            "counter_modulus": e.counter_modulus,
            "checked": e.checked,
            "crc_failures": e.crc_failures,
            "counter_repeats": e.counter_repeats,
            "counter_gaps": e.counter_gaps,
            "lost_frames": e.lost_frames,
            "crc_failure_times_s": _events(e.crc_failure_times_s),
            "repeat_times_s": _events(e.repeat_times_s),
            "gap_times_s": _events(e.gap_times_s),
        }
    return d


def _latency_dict(ls: LatencyStats) -> dict[str, Any]:
    p = ls.pair
    d: dict[str, Any] = {
        "request": p.request_name,
        "response": p.response_name,
        "request_id": format_frame_id(*p.request),
        "response_id": format_frame_id(*p.response),
        "requests": ls.requests,
        "answered": ls.answered,
        "unanswered": ls.unanswered,
        "pending_at_end": ls.pending,
    }
    for key, value in (("p50_ms", ls.p50_s), ("p99_ms", ls.p99_s), ("max_ms", ls.max_s)):
        _put(d, key, _ms(value), ls.reason)
    return d


def _check_dict(c: LimitCheck) -> dict[str, Any]:
    d: dict[str, Any] = {
        "subject": c.subject,
        "quantity": c.quantity,
        "limit": _finite(c.limit),
        "unit": c.unit,
        "status": c.status,
    }
    _put(d, "value", _finite(c.value), c.reason)
    return d


def timing_to_dict(result: TimingResult) -> dict[str, Any]:
    """The JSON-ready dict of ``timing.json`` (finite numbers only)."""
    spec = result.spec
    b = result.bus
    bus: dict[str, Any] = {
        "bitrate": b.bitrate,
        "window_s": b.window_s,
        "full_windows": b.full_windows,
        "fd_frames_left_out": b.fd_frames,
        "total_bits": b.total_bits,
        "windows": [
            {"start_s": float(s0), "length_s": float(n), "bits": int(bits), "load": _finite(ld)}
            for s0, n, bits, ld in zip(
                b.window_starts_s, b.window_lengths_s, b.window_bits, b.window_loads
            )
        ],
    }
    _put(bus, "max_load", _finite(b.max_load), b.reason)
    _put(bus, "mean_load", _finite(b.mean_load), b.reason)
    _put(bus, "schedule_load", _finite(b.schedule_load), spec.bus_note)
    _put(bus, "expected_load", _finite(b.expected_load), spec.bus_note)
    if spec.bus_note and b.schedule_load is not None:
        bus["note"] = spec.bus_note
    log: dict[str, Any] = {
        "frames": result.total_frames,
        "data_frames": result.data_frames,
        "error_frames": result.error_frames,
        "remote_frames": result.remote_frames,
        "fd_frames": result.fd_frames,
        "out_of_order": result.out_of_order,
        "duration_s": result.duration_s,
    }
    _put(log, "start_timestamp", _finite(result.origin), "empty log")
    _put(log, "end_timestamp", _finite(result.end), "empty log")
    return {
        "dbc": spec.dbc,
        "passed": result.passed,
        "time_scale": spec.time_scale,
        "rule": {
            "upper_factor": spec.upper_factor,
            "lower_factor": spec.lower_factor,
            "timeout_cycles": spec.timeout_cycles,
            "tolerance_us": spec.tolerance_s * 1e6,
        },
        "log": log,
        "frames": [_frame_dict(f) for f in result.frames],
        "unknown_ids": [format_frame_id(f.spec.frame_id, f.spec.extended) for f in result.unknown],
        "missing": [
            {"name": m.name, "id": format_frame_id(m.frame_id, m.extended), "required": m.required}
            for m in result.missing
        ],
        "bus": bus,
        "latency": [_latency_dict(ls) for ls in result.latency],
        "limits": [_check_dict(c) for c in result.checks],
        "failed": len(result.failed),
        "notes": list(spec.notes),
    }


def write_json(result: TimingResult, path: str | os.PathLike[str]) -> Path:
    """Write ``timing.json`` (strict JSON: NaN and infinities refused)."""
    p = Path(path)
    write_strict_json(p, timing_to_dict(result))
    return p


# ---------------------------------------------------------------------------- text


def _f(x: float | None, scale: float = 1e3, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x * scale:.{digits}f}"


def _n(x: int | None) -> str:
    return "-" if x is None else str(x)


def format_table(result: TimingResult) -> str:
    """One line per frame id: name, id, count, cycle, period mean/min/max, jitter p99,
    violations, timeouts, counter gaps/repeats and CRC failures (times in ms)."""
    head = (
        f"{'message':<20} {'id':>10} {'count':>7} {'cycle':>8} {'mean':>8} {'min':>8} "
        f"{'max':>8} {'jit99':>7} {'viol':>5} {'tmo':>4} {'gap/rep':>8} {'crc':>4}"
    )
    lines = [head, "-" * len(head)]
    for f in result.frames:
        s = f.spec
        e = f.e2e
        counters = f"{e.counter_gaps}/{e.counter_repeats}" if e is not None else "-"
        lines.append(
            f"{(s.name or '(unknown)')[:20]:<20} {format_frame_id(s.frame_id, s.extended):>10} "
            f"{f.count:>7} {_f(f.cycle_s):>8} {_f(f.mean_s):>8} {_f(f.min_s):>8} "
            f"{_f(f.max_s):>8} {_f(f.jitter_p99_s):>7} {_n(f.violations):>5} "
            f"{_n(None if f.timeouts is None else len(f.timeouts)):>4} {counters:>8} "
            f"{_n(e.crc_failures if e else None):>4}"
        )
    return "\n".join(lines)


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100.0 * x:.2f} %"


def format_report(result: TimingResult) -> str:
    """The table, the bus load and latency summary, the limits and the verdict."""
    spec = result.spec
    b = result.bus
    lines = [
        f"timing of {result.total_frames} frames over {result.duration_s:.3f} s"
        f" (DBC {spec.dbc or '?'}, pace {spec.time_scale:g}: expected times x "
        f"{1.0 / spec.time_scale:g}; times in ms)",
        format_table(result),
        "",
    ]
    if result.unknown:
        ids = ", ".join(format_frame_id(f.spec.frame_id, f.spec.extended) for f in result.unknown)
        n = sum(f.count for f in result.unknown)
        lines.append(f"unknown ids ({len(result.unknown)}, {n} frames): {ids}")
    if result.missing:
        names = ", ".join(m.label for m in result.missing)
        lines.append(f"not in the log ({len(result.missing)}): {names}")
    lines.append(
        f"error frames {result.error_frames}, remote frames {result.remote_frames}, "
        f"CAN FD frames {result.fd_frames}, out-of-order timestamps {result.out_of_order}"
    )
    if b.bitrate is None:
        lines.append(f"bus load: - ({b.reason})")
    else:
        lines.append(
            f"bus load at {b.bitrate} bit/s: max {_pct(b.max_load)} per {b.window_s:g} s "
            f"window ({b.full_windows} full), mean {_pct(b.mean_load)}; DBC schedule "
            f"{_pct(b.schedule_load)}, expected at pace {spec.time_scale:g} {_pct(b.expected_load)}"
            + (f" ({b.reason})" if b.reason else "")
        )
        if spec.bus_note and b.schedule_load is not None:
            lines.append(f"  {spec.bus_note}")
    for ls in result.latency:
        p = ls.pair
        lines.append(
            f"latency {p.request_name} -> {p.response_name}: {ls.requests} requests, "
            f"{ls.answered} answered, {ls.unanswered} unanswered, {ls.pending} pending; "
            f"p50 {_f(ls.p50_s)} ms, p99 {_f(ls.p99_s)} ms, max {_f(ls.max_s)} ms"
            + (f" ({ls.reason})" if ls.reason else "")
        )
    for note in spec.notes:
        lines.append(f"note: {note}")
    lines.append("")
    lines.append(f"limits ({len(result.checks)}):")
    for c in result.checks:
        value = "-" if c.value is None else f"{c.value:g}"
        unit = f" {c.unit}" if c.unit else ""
        reason = f" ({c.reason})" if c.reason else ""
        lines.append(
            f"  {c.status:<4} {c.subject}: {c.quantity} {value}{unit} "
            f"{'>=' if c.quantity == 'present' else '<='} {c.limit:g}{unit}{reason}"
        )
    failed = len(result.failed)
    lines.append(
        f"FAIL: {failed} of {len(result.checks)} limits broken" if failed
        else f"ok: all {len(result.checks)} limits kept"
    )
    return "\n".join(lines)


# ---------------------------------------------------------------------------- plot


def _histogram_order(frames: Iterable[FrameStats]) -> list[FrameStats]:
    timed = [f for f in frames if f.count > 1 and f.cycle_s is not None]
    return sorted(timed, key=lambda f: (-(f.violations or 0), -f.count))[:MAX_HISTOGRAMS]


def plot_timing(result: TimingResult, path: str | os.PathLike[str]) -> Path:
    """Write ``timing.png``."""
    # heavy (≈ 0.5 s): matplotlib is loaded only when a figure is drawn
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure  # heavy, see above

    hist = _histogram_order(result.frames)
    cols = 3
    hist_rows = max(1, math.ceil(len(hist) / cols))
    fig = Figure(figsize=(13.0, 6.0 + 2.4 * hist_rows))
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2 + hist_rows, cols, height_ratios=[1.3, 1.1] + [1.0] * hist_rows)
    spec = result.spec

    ax = fig.add_subplot(grid[0, :])
    top = 1.15 * spec.timeout_cycles  # gaps above are drawn at the top edge
    for f in result.frames:
        if f.count < 2 or f.cycle_s is None:
            continue
        t = f.timestamps[1:] - (result.origin or 0.0)
        ratio = np.minimum(f.gaps_s / f.cycle_s, top)
        ax.plot(t, ratio, ".", ms=2, label=f.spec.name or f.spec.label)
        late = np.asarray(f.late_times_s)
        early = np.asarray(f.early_times_s)
        for times, marker in ((late, "x"), (early, "+")):
            if times.size:
                idx = np.searchsorted(t, times)
                idx = idx[idx < t.size]
                ax.plot(t[idx], ratio[idx], marker, color="red", ms=6)
    for level, style in ((spec.upper_factor, "--"), (spec.lower_factor, "--"),
                         (spec.timeout_cycles, ":")):
        ax.axhline(level, color="grey", ls=style, lw=0.8)
    ax.set_ylim(0.0, top * 1.02)
    ax.set_xlabel("time from log start / s")
    ax.set_ylabel(f"gap / cycle time (cut at {top:g})")
    ax.set_title(
        f"gaps over time (violations red: x late, + early; lines {spec.lower_factor:g}, "
        f"{spec.upper_factor:g}, timeout {spec.timeout_cycles:g} cycles)"
    )
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=6, ncol=6, loc="upper right", markerscale=3)

    ax = fig.add_subplot(grid[1, :2])
    b = result.bus
    if b.window_loads.size:
        ax.bar(b.window_starts_s, 100.0 * b.window_loads, width=b.window_lengths_s * 0.9,
               align="edge", color="tab:blue", label="measured")
        if b.expected_load is not None:
            ax.axhline(100.0 * b.expected_load, color="tab:green", label="DBC schedule x pace")
        if spec.load_max is not None:
            ax.axhline(100.0 * spec.load_max * spec.time_scale, color="red", ls="--",
                       label="load_max x pace")
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, f"no bus load: {b.reason}", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_xlabel("window start / s")
    ax.set_ylabel("bus load / %")
    ax.set_title(f"bus load per {b.window_s:g} s window")

    ax = fig.add_subplot(grid[1, 2])
    drawn = False
    for ls in result.latency:
        lat = np.sort(ls.latencies_s) * 1e3
        if lat.size:
            ax.step(lat, np.arange(1, lat.size + 1) / lat.size, where="post",
                    label=f"{ls.pair.request_name} -> {ls.pair.response_name}")
            drawn = True
    if drawn:
        ax.legend(fontsize=6)
    else:
        ax.text(0.5, 0.5, "no latency pairs" if not result.latency else "no answered requests",
                ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("latency / ms")
    ax.set_ylabel("CDF")
    ax.set_title("request -> response latency")

    for i, f in enumerate(hist):
        ax = fig.add_subplot(grid[2 + i // cols, i % cols])
        right = max(f.gaps_s.max(), f.timeout_s or 0.0, f.upper_s or 0.0) * 1.05e3
        bins = np.linspace(0.0, right, 150).tolist()
        ax.hist(f.gaps_s * 1e3, bins=bins, color="tab:blue", log=True)
        for x, color, style in ((f.cycle_s, "green", "-"), (f.lower_s, "red", "--"),
                                (f.upper_s, "red", "--"), (f.timeout_s, "black", ":")):
            if x is not None:
                ax.axvline(x * 1e3, color=color, ls=style, lw=0.9)
        ax.set_title(f"{f.spec.label}: {_n(f.violations)} violations", fontsize=8)
        ax.set_xlabel("period / ms", fontsize=7)
        ax.tick_params(labelsize=6)
    if not hist:
        ax = fig.add_subplot(grid[2, :])
        ax.text(0.5, 0.5, "no timed frame id (no cycle times)", ha="center", va="center",
                transform=ax.transAxes)
        ax.set_axis_off()
    # fixed margins: tight_layout costs more than the drawing itself
    fig.subplots_adjust(left=0.06, right=0.98, top=0.96, bottom=0.05, hspace=0.55, wspace=0.22)
    p = Path(path)
    fig.savefig(p, dpi=80)
    return p


def write_outputs(result: TimingResult, out_dir: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Write ``timing.json`` and ``timing.png`` into ``out_dir`` (created)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return write_json(result, out / "timing.json"), plot_timing(result, out / "timing.png")

"""Metrics and pass criteria of the tractor scenarios (paper 002).

Open-loop steps (``guidance.kind = "open-loop-step"``, the field tests of Figs
8–11): the reference is the paper's linearised model (Fig. 7,
:class:`plant.tractor_linear.LinearEhModel`) driven by **the input voltage the
plant actually received** (``input_voltage_V`` of the plant truth, i.e. after
the ECU's test mode, the bus and the command hold), so that the comparison is
about the plant, not about transport delays. Figures: RMS(rate − reference) as
a fraction of the reference's steady rate over the step (from the step to the
end of the run), and the relative error of the steady rate (mean over the last
20 % of the step).

Closed loop (``guidance.kind = "set-points"``): per set-point step, the 2 %
settling time (band max(2 % of the step, 0.2°)) and the overshoot (deg); for the
sine, the RMS of angle − set-point after one period of settling.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from steer_sil.harness.analysis import RunData
from steer_sil.harness.node import Mode
from steer_sil.harness.scenario import Scenario

__all__ = ["linear_reference_rate", "tractor_criteria"]


def linear_reference_rate(u_V: np.ndarray, dt_s: float) -> np.ndarray:
    """Ackermann rate (deg/s) of the Fig. 7 model for the input sequence ``u_V``."""
    from steer_sil.plant.tractor_linear import LinearEhModel

    model = LinearEhModel(dt_s=dt_s)
    out = np.empty_like(u_V)
    for i, u in enumerate(u_V):
        out[i] = model.rate_deg_s
        model.step(float(u))
    return out


def _step_metrics(tr: dict[str, np.ndarray], scen: Scenario, dt_s: float) -> dict[str, Any]:
    g = scen.guidance
    assert g is not None
    t = tr["t_s"]
    i0 = int(np.searchsorted(t, g.start_s))
    if i0 >= t.size - 10:
        return {"samples": 0}
    u = tr["input_voltage_V"][i0:]
    rate = tr["ackermann_rate_deg_s"][i0:]
    ref = linear_reference_rate(u, dt_s)  # the Fig. 7 model from rest at the switch
    n = u.size
    seg = slice(0, n)
    tail = slice(n - max(1, n // 5), n)
    steady_ref = float(np.mean(ref[tail]))
    steady = float(np.mean(rate[tail]))
    err = rate[seg] - ref[seg]
    rms = float(np.sqrt(np.mean(err**2)))
    return {
        "samples": n,
        "step_applied_at_s": float(t[i0]),
        "start_angle_deg": float(tr["ackermann_deg"][i0]),
        "input_voltage_V": float(u[-1]),
        "steady_rate_deg_s": steady,
        "steady_rate_linear_deg_s": steady_ref,
        "rate_rms_error_deg_s": rms,
        "rate_rms_error_of_steady": rms / abs(steady_ref) if steady_ref else math.nan,
        "steady_rate_error": abs(steady - steady_ref) / abs(steady_ref) if steady_ref else math.nan,
        "angle_end_deg": float(tr["ackermann_deg"][-1]),
        "reference_rate": ref,
    }


def _tracking_metrics(tr: dict[str, np.ndarray], scen: Scenario) -> dict[str, Any]:
    g = scen.guidance
    assert g is not None
    t = tr["t_s"]
    ang = tr["ackermann_deg"]
    sp = np.array([g.at(float(v))[1] for v in t])
    steps: list[dict[str, Any]] = []
    bounds = [float(p[0]) for p in g.set_points]
    ends = [*bounds[1:], g.sine_start_s if g.sine_start_s is not None else float(t[-1])]
    prev = 0.0
    for (t0, a), t1 in zip(g.set_points, ends, strict=True):
        a = float(a)
        m = (t >= t0) & (t < t1)
        if not m.any():
            continue
        size = a - prev
        band = max(0.02 * abs(size), 0.2)
        tt, yy = t[m], ang[m]
        outside = np.flatnonzero(np.abs(yy - a) > band)
        settle = float(tt[outside[-1]] - t0 + (tt[1] - tt[0])) if outside.size else 0.0
        if outside.size and outside[-1] == yy.size - 1:
            settle = math.inf  # never settled inside the window
        over = float(np.max((yy - a) * math.copysign(1.0, size))) if size else 0.0
        steps.append({
            "t_s": float(t0), "from_deg": prev, "to_deg": a, "settling_time_s": settle,
            "overshoot_deg": max(0.0, over), "band_deg": band,
        })
        prev = a
    sine: dict[str, Any] = {}
    if g.sine_start_s is not None:
        period = 1.0 / g.sine_frequency_hz
        m = t >= g.sine_start_s + 0.5 * period
        if m.any():
            e = ang[m] - sp[m]
            sine = {"rms_error_deg": float(np.sqrt(np.mean(e**2))),
                    "max_error_deg": float(np.max(np.abs(e))),
                    "evaluated_from_s": float(g.sine_start_s + 0.5 * period)}
    return {"steps": steps, "sine": sine, "set_point": sp}


def tractor_criteria(
    data: RunData, scen: Scenario, mode: Mode, dt_s: float
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Criteria and metrics of a tractor scenario (see the module docstring)."""
    c = scen.criteria
    tr = data.truth
    g = scen.guidance
    assert g is not None
    criteria: list[dict[str, Any]] = []
    metrics: dict[str, Any] = {}
    if not tr or "ackermann_deg" not in tr:
        criteria.append({"name": "plant_truth", "description": "plant truth present",
                         "value": None, "limit": None, "passed": False})
        return criteria, metrics
    metrics["ackermann_peak_deg"] = float(np.max(np.abs(tr["ackermann_deg"])))
    if g.kind == "open-loop-step":
        sm = _step_metrics(tr, scen, dt_s)
        metrics["step"] = {k: v for k, v in sm.items() if k != "reference_rate"}
        ok = sm.get("samples", 0) > 0
        criteria.append({
            "name": "step_rate_rms",
            "description": "RMS(Ackermann rate − linear model) / linear steady rate",
            "value": sm.get("rate_rms_error_of_steady", math.nan),
            "limit": c.step_rate_rms_max,
            "passed": bool(ok and sm["rate_rms_error_of_steady"] <= c.step_rate_rms_max),
        })
        criteria.append({
            "name": "step_steady_rate",
            "description": "relative error of the steady Ackermann rate vs the linear model",
            "value": sm.get("steady_rate_error", math.nan),
            "limit": c.step_steady_rate_max,
            "passed": bool(ok and sm["steady_rate_error"] <= c.step_steady_rate_max),
        })
    else:
        tm = _tracking_metrics(tr, scen)
        metrics["tracking"] = {"steps": tm["steps"], "sine": tm["sine"]}
        if tm["steps"]:
            worst_settle = max(s["settling_time_s"] for s in tm["steps"])
            worst_over = max(s["overshoot_deg"] for s in tm["steps"])
            criteria.append({
                "name": "settling_time",
                "description": "worst 2 % (≥ 0.2°) settling time over the set-point steps (s)",
                "value": worst_settle, "limit": c.settling_time_max_s,
                "passed": bool(worst_settle <= c.settling_time_max_s),
            })
            criteria.append({
                "name": "overshoot",
                "description": "worst overshoot over the set-point steps (deg)",
                "value": worst_over, "limit": c.overshoot_max_deg,
                "passed": bool(worst_over <= c.overshoot_max_deg),
            })
        if tm["sine"]:
            rms = tm["sine"]["rms_error_deg"]
            criteria.append({
                "name": "sine_tracking_rms",
                "description": "RMS(angle − set-point) over the sine after half a period (deg)",
                "value": rms, "limit": c.tracking_rms_max_deg,
                "passed": bool(rms <= c.tracking_rms_max_deg),
            })
    return criteria, metrics

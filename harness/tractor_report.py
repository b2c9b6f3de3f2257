"""``report.png`` of a tractor run (matplotlib, Agg backend).

Open-loop step tests: the Ackermann rate with the linearised model's response
to the same applied input over it (as in paper 002 Figs 10–11), the angle, the
applied input voltage and the coil duties. Closed loop: set-point vs angle,
the duty of each coil, the spool position and the cylinder pressures.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from steer_sil.harness.analysis import RunData
from steer_sil.harness.node import Mode
from steer_sil.harness.scenario import Scenario

__all__ = ["write_tractor_report"]


def _pressure_columns(tr: dict[str, np.ndarray]) -> list[str]:
    return [k for k in tr if k.startswith("p_") and k.endswith("_bar")]


def write_tractor_report(
    path: Path, data: RunData, summary: dict[str, Any], mode: Mode, dt_s: float, scen: Scenario
) -> None:
    """Write the tractor report figure to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from steer_sil.harness.tractor_analysis import linear_reference_rate

    tr = data.truth
    if not tr or tr["t_s"].size == 0:
        return
    t = tr["t_s"]
    g = scen.guidance
    assert g is not None
    ok = all(c["passed"] for c in summary.get("criteria", []))
    title = (f"{scen.name} — {mode.value} on {summary.get('bus', '')} — "
             f"{'PASS' if ok else 'FAIL'}")
    duty_a = tr.get("duty_a", np.zeros_like(t))
    duty_b = tr.get("duty_b", np.zeros_like(t))
    if g.kind == "open-loop-step":
        fig, axes = plt.subplots(3, 1, figsize=(10, 10), sharex=True, constrained_layout=True)
        fig.suptitle(title)
        i0 = int(np.searchsorted(t, g.start_s))
        ts = t[i0:] - t[i0]
        ref = linear_reference_rate(tr["input_voltage_V"][i0:], dt_s)
        st = summary.get("metrics", {}).get("step", {})
        ax = axes[0]
        ax.plot(ts, tr["ackermann_rate_deg_s"][i0:], lw=1.4, label="nonlinear plant")
        ax.plot(ts, ref, "--", lw=1.2, label="linearised model (Fig. 7), same input")
        if st:
            ax.set_title(
                f"RMS error {100 * st.get('rate_rms_error_of_steady', float('nan')):.1f} % of "
                f"steady, steady rate {st.get('steady_rate_deg_s', float('nan')):.2f} vs "
                f"{st.get('steady_rate_linear_deg_s', float('nan')):.2f} deg/s",
                fontsize=9,
            )
        ax.set_ylabel("Ackermann rate (deg/s)")
        ax.legend(fontsize=8)
        ax = axes[1]
        ax.plot(ts, tr["ackermann_deg"][i0:], lw=1.2)
        ax.set_ylabel("Ackermann angle (deg)")
        ax = axes[2]
        ax.plot(ts, tr["input_voltage_V"][i0:], lw=1.2, label="applied input u (V)")
        ax.plot(ts, 10 * duty_a[i0:], lw=0.8, label="coil A duty (×10 %)")
        ax.plot(ts, 10 * duty_b[i0:], lw=0.8, label="coil B duty (×10 %)")
        ax.set_xlabel("time after the step (s)")
        ax.legend(fontsize=8)
    else:
        fig, axes = plt.subplots(4, 1, figsize=(11, 12), sharex=True, constrained_layout=True)
        fig.suptitle(title)
        sp = np.array([g.at(float(v))[1] for v in t])
        ax = axes[0]
        ax.plot(t, sp, "k--", lw=1.0, label="set-point")
        ax.plot(t, tr["ackermann_deg"], lw=1.2, label="Ackermann angle")
        tm = summary.get("metrics", {}).get("tracking", {})
        if tm.get("sine"):
            ax.set_title(f"sine RMS error {tm['sine']['rms_error_deg']:.2f} deg", fontsize=9)
        ax.set_ylabel("deg")
        ax.legend(fontsize=8)
        ax = axes[1]
        ax.plot(t, 100 * duty_a, lw=0.8, label="coil A (right) duty %")
        ax.plot(t, 100 * duty_b, lw=0.8, label="coil B (left) duty %")
        ax.set_ylabel("duty (%)")
        ax.legend(fontsize=8)
        ax = axes[2]
        if "spool_mm" in tr:
            ax.plot(t, tr["spool_mm"], lw=1.0, label="spool position")
        ax.set_ylabel("spool (mm)")
        ax.legend(fontsize=8)
        ax = axes[3]
        for col in _pressure_columns(tr):
            ax.plot(t, tr[col], lw=0.8, label=col)
        ax.set_ylabel("pressure (bar)")
        ax.set_xlabel("time (s)")
        ax.legend(fontsize=8, ncol=2)
    for a in axes:
        a.grid(True, lw=0.3)
    fig.savefig(path, dpi=85)
    plt.close(fig)

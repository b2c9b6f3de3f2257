"""``report.png`` of an EPS run (matplotlib, Agg backend: no display needed).

Panels, against time: steering-wheel angle (reference and actual) with the
rack position; hand torque M_H; support torque M*_E at the pinion; motor
torque reference m*_E against the actual air-gap torque m_E; stator currents
i_ds/i_qs with their references; rotor speed and rotor flux.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from steer_sil.harness.analysis import RunData
from steer_sil.harness.node import Mode
from steer_sil.harness.scenario import Scenario

__all__ = ["write_report"]


def write_report(
    path: Path,
    data: RunData,
    summary: dict[str, Any],
    mode: Mode,
    dt_s: float,
    scenario: Scenario | None = None,
) -> None:
    """Write the EPS report figure to ``path`` (lane-change layout with a track)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = data.truth
    if not tr or tr["t_s"].size == 0:
        return
    if scenario is not None and scenario.system == "ebus":
        _ebus_report(path, data, summary, mode, scenario)
        return
    if scenario is not None and scenario.system == "tractor":
        from steer_sil.harness.tractor_report import write_tractor_report

        write_tractor_report(path, data, summary, mode, dt_s, scenario)
        return
    if scenario is not None and scenario.track is not None and "veh_x_m" in tr:
        _lane_change_report(path, data, summary, mode, scenario)
        return
    t = tr["t_s"]
    if mode is Mode.LOCKSTEP:
        ts = data.status_t
    else:  # realtime: status frames carry receive wall time; map onto the plant's time axis
        ts = np.interp(data.status_t, tr["wall_time_s"], t) if data.status_t.size else data.status_t

    fig, axes = plt.subplots(6, 1, figsize=(11, 15), sharex=True, constrained_layout=True)
    ok = all(c["passed"] for c in summary.get("criteria", []))
    fig.suptitle(
        f"{summary.get('scenario', {}).get('name', '')} — {mode.value} on {summary.get('bus', '')}"
        f" — {'PASS' if ok else 'FAIL'}",
        fontsize=12,
    )

    ax = axes[0]
    ax.plot(t, np.degrees(tr["steering_wheel_ref_rad"]), "k--", lw=0.8, label="θ_sw reference")
    ax.plot(t, np.degrees(tr["steering_wheel_angle_rad"]), lw=1.0, label="θ_sw")
    ax.set_ylabel("steering wheel (deg)")
    ax2 = ax.twinx()
    ax2.plot(t, tr["rack_position_m"] * 1e3, color="tab:green", lw=1.0, label="rack x")
    ax2.set_ylabel("rack position (mm)", color="tab:green")
    ax.legend(loc="upper left", fontsize=8)
    ax2.legend(loc="upper right", fontsize=8)

    ax = axes[1]
    ax.plot(t, tr["hand_torque_Nm"], lw=1.0, label="hand torque M_H (torsion bar)")
    lo, hi = summary.get("metrics", {}).get("hand_torque_intended_Nm", [np.nan, np.nan])
    for y in (lo, hi, -lo, -hi):
        ax.axhline(y, color="grey", lw=0.6, ls=":")
    ax.set_ylabel("M_H (N·m)")
    ax.legend(loc="upper left", fontsize=8)

    ax = axes[2]
    ax.plot(ts, data.status_support, lw=1.0, label="M*_E (support map, pinion)")
    ax.set_ylabel("M*_E (N·m)")
    ax.legend(loc="upper left", fontsize=8)

    ax = axes[3]
    ax.plot(ts, data.status_motor, lw=1.6, color="tab:orange", label="m*_E (ECU reference)")
    ax.plot(t, tr["air_gap_torque_Nm"], lw=0.8, color="tab:blue", label="m_E (air-gap, plant)")
    tt = summary.get("metrics", {}).get("torque_tracking", {})
    if tt.get("samples"):
        ax.set_title(
            f"tracking: RMS error {tt['rms_error_Nm'] * 1e3:.1f} mN·m = "
            f"{tt['rms_error_of_peak'] * 100:.2f} % of peak {tt['peak_ref_Nm']:.2f} N·m",
            fontsize=9,
        )
    ax.set_ylabel("rotor torque (N·m)")
    ax.legend(loc="upper left", fontsize=8)

    ax = axes[4]
    ax.plot(t, tr["i_ds_A"], lw=1.0, label="i_ds")
    ax.plot(t, tr["ids_ref_A"], "--", lw=0.8, label="i*_ds")
    ax.plot(t, tr["i_qs_A"], lw=1.0, label="i_qs")
    ax.plot(t, tr["iqs_ref_A"], "--", lw=0.8, label="i*_qs")
    ax.set_ylabel("stator current (A)")
    ax.legend(loc="upper left", fontsize=8, ncol=4)

    ax = axes[5]
    ax.plot(t, tr["rotor_speed_rad_s"], lw=1.0, label="ω_rm")
    ax.set_ylabel("rotor speed (rad/s)")
    ax2 = ax.twinx()
    ax2.plot(t, tr["rotor_flux_Wb"] * 1e3, color="tab:red", lw=1.0, label="|Ψ_r|")
    ax2.set_ylabel("rotor flux (mWb)", color="tab:red")
    ax.legend(loc="upper left", fontsize=8)
    ax2.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("time (s)")
    for a in axes:
        a.grid(True, lw=0.3)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _status_time(data: RunData, mode: Mode) -> np.ndarray:
    tr = data.truth
    if mode is Mode.LOCKSTEP or not data.status_t.size:
        return data.status_t
    out: np.ndarray = np.interp(data.status_t, tr["wall_time_s"], tr["t_s"])
    return out


def _lane_change_report(
    path: Path, data: RunData, summary: dict[str, Any], mode: Mode, scen: Scenario
) -> None:
    """Trajectory with cones and lane bounds; torques; speed; currents; a_y and yaw rate."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from steer_sil.plant.process import FOOTPRINT_CENTRE_AHEAD_OF_CG_M, VEHICLES, build_course

    tr = data.truth
    t = tr["t_s"]
    ts = _status_time(data, mode)
    course = build_course(scen)
    assert course is not None
    preset = scen.vehicle.preset if scen.vehicle is not None else "touran"
    veh = VEHICLES[preset]
    ahead = FOOTPRINT_CENTRE_AHEAD_OF_CG_M[preset]
    ok = all(c["passed"] for c in summary.get("criteria", []))
    m = summary.get("metrics", {})

    fig = plt.figure(figsize=(12, 16), constrained_layout=True)
    gs = fig.add_gridspec(7, 1, height_ratios=[1.6, 1, 1, 1, 1, 1, 1])
    fig.suptitle(
        f"{scen.name} — {mode.value} on {summary.get('bus', '')} — {'PASS' if ok else 'FAIL'}"
        f" — cone hits {m.get('cone_hits', '?')}, clearance {m.get('lane_clearance_m', 0):.2f} m",
        fontsize=12,
    )
    ax = fig.add_subplot(gs[0])
    for sec in course.sections:
        for yb in (sec.y_right_m, sec.y_left_m):
            ax.plot([sec.x_start_m, sec.x_end_m], [yb, yb], color="tab:red", lw=1.2)
    cones = course.cone_array()
    ax.plot(cones[:, 0], cones[:, 1], "^", color="tab:orange", ms=4, label="cones")
    x, y, psi = tr["veh_x_m"], tr["veh_y_m"], tr["veh_psi_rad"]
    ax.plot(x, y, color="tab:blue", lw=1.0, label="CG path")
    # footprints every ~5 m through the course
    sel = np.searchsorted(x, np.arange(course.sections[0].x_start_m - 5.0,
                                       course.sections[-1].x_end_m + 5.0, 5.0))
    sel = sel[(sel > 0) & (sel < x.size)]
    L, W = veh.length_m, veh.width_m
    for i in sel:
        c, sn = float(np.cos(psi[i])), float(np.sin(psi[i]))
        cx, cy = float(x[i]) + ahead * c, float(y[i]) + ahead * sn
        corners = [(cx + dx * c - dy * sn, cy + dx * sn + dy * c)
                   for dx, dy in ((L / 2, W / 2), (L / 2, -W / 2), (-L / 2, -W / 2),
                                  (-L / 2, W / 2))]
        ax.add_patch(Polygon(corners, closed=True, fill=False, lw=0.5, color="tab:blue"))
    xt = np.linspace(0.0, course.trace.length_m, 800)
    trace_xy = np.array([course.trace.point(float(v)) for v in xt])
    ax.plot(trace_xy[:, 0], trace_xy[:, 1], "k:", lw=0.8, label="target trace")
    ax.set_xlim(course.sections[0].x_start_m - 15.0, course.sections[-1].x_end_m + 15.0)
    ax.set_ylim(min(-3.0, float(np.min(y)) - 1.0), max(7.0, float(np.max(y)) + 1.5))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", fontsize=8)

    ax = fig.add_subplot(gs[1])
    ax.plot(t, tr["hand_torque_Nm"], lw=1.0, label="hand torque M_H")
    both = m.get("hand_torque_peak_both_Nm")
    if both:
        ax.set_title("peak |M_H|: " + ", ".join(f"{k} {v:.2f} N·m" for k, v in both.items()),
                     fontsize=9)
    ax.set_ylabel("M_H (N·m)")
    ax.legend(loc="upper left", fontsize=8)
    axes = [ax]

    ax = fig.add_subplot(gs[2], sharex=axes[0])
    ax.plot(ts, data.status_support, lw=1.0, label="M*_E (pinion)")
    ax.plot(t, tr["road_force_N"] * 7.1e-3, lw=0.8, ls="--", label="road load at the pinion")
    ax.set_ylabel("N·m")
    ax.legend(loc="upper left", fontsize=8)
    axes.append(ax)

    ax = fig.add_subplot(gs[3], sharex=axes[0])
    ax.plot(ts, data.status_motor, lw=1.6, color="tab:orange", label="m*_E (ECU)")
    ax.plot(t, tr["air_gap_torque_Nm"], lw=0.8, color="tab:blue", label="m_E air gap")
    ax.set_ylabel("rotor torque (N·m)")
    ax.legend(loc="upper left", fontsize=8)
    axes.append(ax)

    ax = fig.add_subplot(gs[4], sharex=axes[0])
    ax.plot(t, tr["rotor_speed_rad_s"], lw=1.0, label="rotor speed ω_rm")
    ax.set_ylabel("rad/s")
    ax.legend(loc="upper left", fontsize=8)
    axes.append(ax)

    ax = fig.add_subplot(gs[5], sharex=axes[0])
    ax.plot(t, tr["i_ds_A"], lw=1.0, label="i_ds")
    ax.plot(t, tr["i_qs_A"], lw=1.0, label="i_qs")
    ax.plot(t, tr["iqs_ref_A"], "--", lw=0.8, label="i*_qs")
    ax.set_ylabel("stator current (A)")
    ax.legend(loc="upper left", fontsize=8, ncol=3)
    axes.append(ax)

    ax = fig.add_subplot(gs[6], sharex=axes[0])
    ax.plot(t, tr["lateral_accel_m_s2"], lw=1.0, label="lateral acceleration a_y (m/s²)")
    ax.plot(t, np.degrees(tr["yaw_rate_rad_s"]) / 10.0, lw=1.0, label="yaw rate (10 deg/s)")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper left", fontsize=8)
    axes.append(ax)
    for a in axes:
        a.grid(True, lw=0.3)
    fig.savefig(path, dpi=85)
    plt.close(fig)


def _ebus_report(
    path: Path, data: RunData, summary: dict[str, Any], mode: Mode, scen: Scenario
) -> None:
    """Paper 001 Figs 5–11: resistance, T2, T3, motor torque, rotor speed, currents, angle."""
    import matplotlib.pyplot as plt

    tr = data.truth
    t = tr["t_s"]
    ok = all(c["passed"] for c in summary.get("criteria", []))
    fig = plt.figure(figsize=(13, 17), constrained_layout=True)
    gs = fig.add_gridspec(5, 2, height_ratios=[1, 1, 1, 1, 1.25])
    axes = np.array([[fig.add_subplot(gs[r, c]) for c in range(2)] for r in range(4)])
    for ax in axes[:-1].flat:
        ax.sharex(axes[-1, 0])
    eb = scen.ebus
    fig.suptitle(
        f"{scen.name} (gear {eb.gear if eb else '?'}) — {mode.value} on "
        f"{summary.get('bus', '')} — {'PASS' if ok else 'FAIL'}"
    )
    panels = [
        ("turning resistance at the wheel (N·m)", [("turning_resistance_Nm", "T_O")]),
        ("elastic torque T2 (N·m)", [("T2_Nm", "T2")]),
        ("elastic torque T3 (N·m)", [("T3_Nm", "T3")]),
        ("motor torque (N·m)", [("air_gap_torque_Nm", "T_e air gap")]),
        ("rotor speed (rpm)", [("rotor_speed_rpm", "n")]),
        ("currents, phase peak (A)", [("stator_current_A", "stator"),
                                      ("rotor_current_A", "rotor")]),
        ("steered-wheel angle (deg)", [("wheel_angle_deg", "θ")]),
        ("steering wheel: driver and shaft torque (N·m)",
         [("driver_torque_Nm", "T_k"), ("hand_torque_Nm", "torque sensor")]),
    ]
    for ax, (title, cols) in zip(axes.flat, panels, strict=True):
        for col, label in cols:
            if col in tr:
                ax.plot(t, tr[col], lw=1.0, label=label)
        ax.set_title(title, fontsize=9)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=8, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    # the paper's headline numbers beside the simulated ones; what cannot be reproduced
    tab = fig.add_subplot(gs[4, :])
    tab.axis("off")
    rows = summary.get("metrics", {}).get("headline_table", [])
    lines = ["paper 001 headline numbers          paper      simulated   rel.diff  judged"]
    for r in rows:
        rel = r.get("relative_difference")
        judged = r["determined_by_paper"] and not r["quantity"].startswith("consistency:")
        lines.append(
            f"{r['quantity'][:34]:<34} {r['paper']!s:>8} {r['simulated']:>11.4g} "
            f"{'' if rel is None else f'{100 * rel:+.1f} %':>9}  {'yes' if judged else 'no'}"
        )
    notes = [f"- {r['quantity']}: {r['note']}" for r in rows if not (
        r["determined_by_paper"] and not r["quantity"].startswith("consistency:"))]
    text = "\n".join(lines) + "\n\nnot reproducible (why):\n" + "\n".join(
        n if len(n) <= 190 else n[:187] + "..." for n in notes
    )
    tab.text(0.0, 1.0, text, family="monospace", fontsize=6.5, va="top")
    fig.savefig(path, dpi=80)
    plt.close(fig)

"""Post-processing of a run folder: decoded signals, metrics, pass/fail, summary.

Inputs (written by the nodes): ``bus.log`` (recorder), ``plant_truth.csv``
(plant), ``plant.json``, ``ecu.json``, ``recorder.json``. Outputs:
``decoded_signals.csv`` and the dict that becomes ``summary.json``.

Decoded signals: one row per cycle, every signal of every frame as
``<Message>.<Signal>`` in physical units, holding the last value received. A
cycle starts at ``SIL_Tick`` in lockstep (so row k holds the sensor frames of
tick k and the ECU's answer to them) and at each ``TAS_Torque`` frame in
realtime.

Torque tracking: for every ``ECU_Status`` sample taken while the ECU is in
ASSIST, the plant's true air-gap torque is compared with the m*_E of that
sample, taken where that command is being realised: two ticks later in
lockstep (the command computed at tick k is applied over tick k+1, so its
torque stands at the end of that tick) and 1.5 ticks after the status frame
was received in realtime. The figure is RMS(m_E − m*_E)/max|m*_E|.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from steer_sil.ecu.calibration import load_calibration
from steer_sil.harness.codec import Codec
from steer_sil.harness.node import Mode
from steer_sil.harness.scenario import Scenario

__all__ = ["RunData", "analyse", "decode_log", "load_truth"]

STATE_ASSIST = 2
STATE_ASSIST_OFF = 5


@dataclass
class RunData:
    """Series extracted from a run folder (SI units, numpy arrays)."""

    truth: dict[str, np.ndarray]
    status_t: np.ndarray
    status_state: np.ndarray
    status_support: np.ndarray
    status_motor: np.ndarray
    status_dtc: np.ndarray
    status: dict[str, np.ndarray]
    frame_counts: dict[str, int]
    crc_failures_seen: int
    decoded_rows: int


def load_truth(path: Path) -> dict[str, np.ndarray]:
    """Columns of ``plant_truth.csv`` as float arrays (empty dict if absent)."""
    if not path.is_file():
        return {}
    with path.open(encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
        rows = [line for line in fh if line.strip()]
    if not rows:
        return {h: np.empty(0) for h in header}
    data = np.loadtxt(rows, delimiter=",", ndmin=2)
    return {h: data[:, i] for i, h in enumerate(header)}


def decode_log(
    log: Path,
    out_csv: Path,
    mode: Mode,
    codec: Codec,
    *,
    status_frame: str = "ECU_Status",
    row_frame: str = "TAS_Torque",
) -> RunData:
    """Decode ``bus.log`` into ``decoded_signals.csv`` and the ECU status series.

    ``status_frame``: the ECU's status message, every signal of which becomes a
    series in :attr:`RunData.status` (plus ``"t"``); ``row_frame``: the frame that
    opens a row in realtime mode (lockstep rows open at ``SIL_Tick``).
    """
    columns: list[str] = ["t_s"]
    for name in codec.message_names:
        columns.extend(f"{name}.{s}" for s in codec.signal_names(name))
    index = {c: i for i, c in enumerate(columns)}
    current: list[float | str] = [""] * len(columns)
    tick_id = codec.frame_id("SIL_Tick")
    row_id = tick_id if mode is Mode.LOCKSTEP else codec.frame_id(row_frame)
    series: dict[str, list[float]] = {"t": []}
    counts: Counter[str] = Counter()
    crc_fail = 0
    st_t: list[float] = []
    st_state: list[float] = []
    st_sup: list[float] = []
    st_mot: list[float] = []
    st_dtc: list[float] = []
    rows = 0
    started = False
    with out_csv.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        if log.is_file():
            for msg in can.LogReader(str(log)):
                aid = msg.arbitration_id
                if aid == row_id:
                    if started:
                        w.writerow(current)
                        rows += 1
                    started = True
                    current[0] = f"{msg.timestamp:.6f}"
                found = codec.name_of_id(aid)
                if found is None:
                    counts["<unknown>"] += 1
                    continue
                name = found
                try:
                    values = codec.decode_signals(msg)
                    d = codec.decode(msg)
                except ValueError:
                    counts["<unknown>"] += 1
                    continue
                counts[name] += 1
                if d.crc_ok is False:
                    crc_fail += 1
                for sig, val in values.items():
                    current[index[f"{name}.{sig}"]] = _fmt(val)
                if name == status_frame:
                    series["t"].append(msg.timestamp)
                    for sig, val in values.items():
                        series.setdefault(sig, []).append(val)
                if name == "ECU_Status":
                    st_t.append(msg.timestamp)
                    st_state.append(values["EcuState"])
                    st_sup.append(values["SupportTorqueRef"])
                    st_mot.append(values["MotorTorqueRef"])
                    st_dtc.append(values["DTC"])
            if started:
                w.writerow(current)
                rows += 1
    return RunData(
        truth={},
        status_t=np.asarray(st_t, float),
        status_state=np.asarray(st_state, float),
        status_support=np.asarray(st_sup, float),
        status_motor=np.asarray(st_mot, float),
        status_dtc=np.asarray(st_dtc, float),
        status={k: np.asarray(v, float) for k, v in series.items()},
        frame_counts=dict(sorted(counts.items())),
        crc_failures_seen=crc_fail,
        decoded_rows=rows,
    )


def _fmt(v: float) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _eps_criteria(
    data: RunData, scen: Scenario, mode: Mode, dt_s: float
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Criteria and metrics of the EPS: torque tracking (or assist off), hand torque, cones."""
    c = scen.criteria
    tr = data.truth
    cal = load_calibration(scen.ecu.calibration)
    tracking = torque_tracking(data, mode, dt_s)
    hand_peak = _peak(tr, "hand_torque_Nm")
    lo, hi = cal.intended_hand_torque_Nm
    criteria: list[dict[str, Any]] = []
    if scen.ecu.assist:
        criteria.append({
            "name": "torque_tracking",
            "description": "RMS(air-gap torque − m*_E) / peak |m*_E| while assisting",
            "value": tracking["rms_error_of_peak"],
            "limit": c.torque_tracking_rms_max,
            "passed": bool(
                tracking["samples"] > 0
                and tracking["rms_error_of_peak"] <= c.torque_tracking_rms_max
            ),
        })
    else:
        off = data.status_state == STATE_ASSIST_OFF
        peak_ref = float(np.max(np.abs(data.status_motor))) if data.status_motor.size else 0.0
        criteria.append({
            "name": "assist_off",
            "description": "the ECU reports ASSIST_OFF once the flux is built and commands "
            "no torque (max |m*_E|, N·m)",
            "value": peak_ref,
            "limit": 0.0,
            "passed": bool(off.any() and peak_ref == 0.0 and not (data.status_state == 2).any()),
        })
    if c.hand_torque_in_calibration_range:
        criteria.append({
            "name": "hand_torque_peak",
            "description": "peak |hand torque| within the calibration's intended range (N·m)",
            "value": hand_peak,
            "limit": [lo, hi],
            "passed": bool(lo <= hand_peak <= hi),
        })
    course_part: dict[str, Any] = {}
    if scen.track is not None and tr.get("veh_x_m") is not None and tr["veh_x_m"].size:
        course_part = course_metrics(scen, tr)
        criteria.append({
            "name": "cone_hits",
            "description": "vehicle footprint outside a lane bound or over a cone (count)",
            "value": course_part["cone_hits"],
            "limit": c.cone_hits_max,
            "passed": course_part["cone_hits"] <= c.cone_hits_max,
        })
    metrics = {
        "torque_tracking": tracking,
        "hand_torque_peak_Nm": hand_peak,
        "hand_torque_intended_Nm": [lo, hi],
        "air_gap_torque_peak_Nm": _peak(tr, "air_gap_torque_Nm"),
        "rack_position_peak_m": _peak(tr, "rack_position_m"),
        **_vehicle_metrics(tr),
        **course_part,
    }
    return criteria, metrics


def _ebus_criteria(
    data: RunData, scen: Scenario, mode: Mode, dt_s: float
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The paper's headline numbers beside the simulated ones (paper 001).

    One criterion per number that the paper's own parameters determine: within
    ``headline_rel_max``. The others are reported with the reason they cannot be
    compared (:func:`harness.ebus_analysis.headline_table`), not judged.
    """
    from steer_sil.harness.ebus_analysis import headline_table

    tr = data.truth
    eb = scen.ebus
    assert eb is not None
    if not tr or "turning_resistance_Nm" not in tr:
        return ([{"name": "plant_truth", "description": "plant truth present", "value": None,
                  "limit": None, "passed": False}], {})
    table = headline_table(tr, eb.gear)
    lim = scen.criteria.headline_rel_max
    criteria: list[dict[str, Any]] = []
    for row in table:
        if row["quantity"].startswith("consistency:"):
            continue  # the paper checked against itself: reported, not a simulation result
        if not row["determined_by_paper"] or row["relative_difference"] is None:
            continue
        rel = float(row["relative_difference"])
        criteria.append({
            "name": f"paper: {row['quantity']}",
            "description": f"paper {row['paper']} {row['unit']}, simulated "
            f"{row['simulated']:.4g} {row['unit']}",
            "value": rel,
            "limit": lim,
            "passed": abs(rel) <= lim,
        })
    not_reproduced = [
        {"quantity": r["quantity"], "note": r["note"]} for r in table
        if not r["determined_by_paper"] or r["quantity"].startswith("consistency:")
    ]
    metrics = {
        "gear": eb.gear,
        "headline_table": table,
        "not_reproducible": not_reproduced,
        "hand_torque_peak_Nm": _peak(tr, "hand_torque_Nm"),
        "air_gap_torque_peak_Nm": _peak(tr, "air_gap_torque_Nm"),
        "wheel_angle_end_deg": float(tr["wheel_angle_deg"][-1]),
    }
    return criteria, metrics


def course_metrics(scen: Scenario, tr: dict[str, np.ndarray]) -> dict[str, Any]:
    """Cone hits and the lane clearance of the driven path (scenarios with a track).

    ``lane_clearance_m``: how much wider (each side, to 1 cm) the footprint could
    have been without touching a bound or a cone; negative figures are not
    searched (then 0 with hits > 0).
    """
    from steer_sil.plant.process import FOOTPRINT_CENTRE_AHEAD_OF_CG_M, VEHICLES, build_course
    from steer_sil.plant.track import cone_hits

    preset = scen.vehicle.preset if scen.vehicle is not None else "touran"
    veh = VEHICLES[preset]
    ahead = FOOTPRINT_CENTRE_AHEAD_OF_CG_M[preset]
    course = build_course(scen)
    assert course is not None
    xs, ys, ps = tr["veh_x_m"], tr["veh_y_m"], tr["veh_psi_rad"]
    hits = cone_hits(xs, ys, ps, veh.length_m, veh.width_m, course, centre_ahead_m=ahead)
    clearance = 0.0
    if not hits:
        lo, hi = 0.0, 1.0
        while hi - lo > 0.01:
            mid = 0.5 * (lo + hi)
            if cone_hits(xs, ys, ps, veh.length_m, veh.width_m + 2 * mid, course,
                         centre_ahead_m=ahead):
                hi = mid
            else:
                lo = mid
        clearance = lo
    return {
        "cone_hits": len(hits),
        "cone_hit_list": [
            {"kind": h.kind, "lane": h.lane, "side": h.side, "x_m": h.x_m,
             "excess_m": h.excess_m}
            for h in hits[:20]
        ],
        "lane_clearance_m": clearance,
        "vehicle_length_m": veh.length_m,
        "vehicle_width_m": veh.width_m,
    }


def _vehicle_metrics(tr: dict[str, np.ndarray]) -> dict[str, Any]:
    if tr.get("veh_vx_m_s") is None or not np.any(tr["veh_vx_m_s"]):
        return {}
    return {
        "lateral_accel_peak_m_s2": _peak(tr, "lateral_accel_m_s2"),
        "yaw_rate_peak_rad_s": _peak(tr, "yaw_rate_rad_s"),
        "steering_wheel_angle_peak_deg": math.degrees(_peak(tr, "steering_wheel_angle_rad")),
        "speed_min_kph": float(np.min(tr["veh_vx_m_s"])) * 3.6,
        "speed_max_kph": float(np.max(tr["veh_vx_m_s"])) * 3.6,
        "rack_force_road_peak_N": _peak(tr, "road_force_N"),
    }


def _peak(truth: dict[str, np.ndarray], column: str) -> float:
    """max |column| of the plant truth, nan when absent or empty."""
    values = truth.get(column)
    if values is None or values.size == 0:
        return math.nan
    return float(np.max(np.abs(values)))


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError:
        return {}
    return data if isinstance(data, dict) else {}


def torque_tracking(data: RunData, mode: Mode, dt_s: float) -> dict[str, Any]:
    """RMS torque-tracking error over the assisted phase (see module doc)."""
    tr = data.truth
    mask = data.status_state == STATE_ASSIST
    if not tr or "air_gap_torque_Nm" not in tr or not mask.any():
        return {"samples": 0, "rms_error_Nm": math.nan, "peak_ref_Nm": math.nan,
                "rms_error_of_peak": math.nan}
    ref = data.status_motor[mask]
    if mode is Mode.LOCKSTEP:
        t_eval = data.status_t[mask] + 2.0 * dt_s
        t_truth = tr["t_s"]
    else:
        t_eval = data.status_t[mask] + 1.5 * dt_s
        t_truth = tr["wall_time_s"]
    inside = (t_eval >= t_truth[0]) & (t_eval <= t_truth[-1])
    ref = ref[inside]
    act = np.interp(t_eval[inside], t_truth, tr["air_gap_torque_Nm"])
    if ref.size == 0:
        return {"samples": 0, "rms_error_Nm": math.nan, "peak_ref_Nm": math.nan,
                "rms_error_of_peak": math.nan}
    err = act - ref
    peak = float(np.max(np.abs(ref)))
    rms = float(np.sqrt(np.mean(err**2)))
    return {
        "samples": int(ref.size),
        "rms_error_Nm": rms,
        "max_abs_error_Nm": float(np.max(np.abs(err))),
        "peak_ref_Nm": peak,
        "rms_error_of_peak": rms / peak if peak > 0 else math.nan,
    }


def analyse(
    run_dir: Path, scen: Scenario, mode: Mode, dt_s: float, codec: Codec
) -> tuple[dict[str, Any], RunData]:
    """Decode the log, compute metrics and criteria; returns (summary part, data)."""
    tractor = scen.system == "tractor"
    data = decode_log(
        run_dir / "bus.log", run_dir / "decoded_signals.csv", mode, codec,
        status_frame="AS_Status" if tractor else "ECU_Status",
        row_frame="WAS_Angle" if tractor else "TAS_Torque",
    )
    data.truth = load_truth(run_dir / "plant_truth.csv")
    plant = _read_json(run_dir / "plant.json")
    ecu = _read_json(run_dir / "ecu.json")
    rec = _read_json(run_dir / "recorder.json")

    ecu_inputs = ecu.get("controller", {}).get("inputs", {})
    ecu_e2e = {
        name: int(v.get("crc_errors", 0)) + int(v.get("sequence_errors", 0))
        + int(v.get("timeouts", 0))
        for name, v in ecu_inputs.items()
    }
    plant_e2e = int(plant.get("command_crc_errors", 0)) + int(
        plant.get("command_sequence_errors", 0)
    ) + int(plant.get("command_timeouts", 0))
    e2e_total = sum(ecu_e2e.values()) + plant_e2e
    overruns = int(plant.get("timing", {}).get("overruns", 0)) + int(
        ecu.get("timing", {}).get("overruns", 0)
    )
    lost = int(plant.get("unrecovered_losses", 0))
    c = scen.criteria
    if tractor:
        from steer_sil.harness.tractor_analysis import tractor_criteria

        criteria, system_metrics = tractor_criteria(data, scen, mode, dt_s)
    elif scen.system == "ebus":
        criteria, system_metrics = _ebus_criteria(data, scen, mode, dt_s)
    else:
        criteria, system_metrics = _eps_criteria(data, scen, mode, dt_s)
    criteria += [
        {
            "name": "e2e_errors",
            "description": "CRC + counter + timeout errors over all receivers",
            "value": e2e_total,
            "limit": c.e2e_errors_max,
            "passed": e2e_total <= c.e2e_errors_max,
        },
        {
            "name": "lost_frames",
            "description": "transport losses not recovered by retransmission",
            "value": lost,
            "limit": c.lost_frames_max,
            "passed": lost <= c.lost_frames_max,
        },
        {
            "name": "ecu_alive",
            "description": "the ECU answered until the end of the run",
            "value": plant.get("peer_lost_at_s"),
            "limit": None,
            "passed": plant.get("peer_lost_at_s") is None and bool(plant),
        },
    ]
    if mode is Mode.REALTIME:
        criteria.append({
            "name": "overruns",
            "description": "scheduler overruns, plant + ECU",
            "value": overruns,
            "limit": c.overruns_max,
            "passed": overruns <= c.overruns_max,
        })
    ticks = int(plant.get("ticks", 0))
    expected_ticks = round(scen.duration_s / dt_s)
    criteria.append({
        "name": "completed",
        "description": "the plant ran every tick of the scenario",
        "value": ticks,
        "limit": expected_ticks,
        "passed": ticks == expected_ticks,
    })

    sim_t = float(plant.get("sim_time_s", 0.0))
    wall_t = float(plant.get("wall_time_s", 0.0))
    part: dict[str, Any] = {
        "sim_time_s": sim_t,
        "wall_time_s": wall_t,
        "realtime_factor": sim_t / wall_t if wall_t > 0 else math.nan,
        "frames": {
            "in_log": sum(data.frame_counts.values()),
            "per_frame": data.frame_counts,
            "crc_failures_in_log": data.crc_failures_seen,
            "decoded_rows": data.decoded_rows,
            "plant_sent": plant.get("frames_sent"),
            "ecu_sent": ecu.get("frames_sent"),
            "retransmissions": plant.get("retransmissions", 0),
            "losses_recovered": plant.get("lost_frames_recovered", 0),
            "recorder_tick_gaps": rec.get("tick_gaps"),
        },
        "e2e_errors": {"total": e2e_total, "ecu_inputs": ecu_e2e, "plant_command": plant_e2e},
        "timing": {"plant": plant.get("timing", {}), "ecu": ecu.get("timing", {})},
        "metrics": {
            **system_metrics,
            "dtc_ever": ecu.get("controller", {}).get("dtc_ever_names", []),
            "actuator_off_at_s": plant.get("inverter_off_at_s"),
            "inverter_off_at_s": plant.get("inverter_off_at_s"),
        },
        "criteria": criteria,
        "nodes": {"plant": plant, "ecu": ecu, "recorder": rec},
    }
    return part, data

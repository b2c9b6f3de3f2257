"""Headline numbers of paper 001 (Electron E19101 steering drive) against a run.

:func:`headline_table` compares a plant-truth record (columns of
:class:`steer_sil.plant.ebus.EbusTruth` as numpy arrays) with the numbers the paper's
results section states for its turn-in-place manoeuvre (T_k = 20 N·m from
rest). Time zero of the manoeuvre is the first sample with a driver torque; peaks are
taken over the paper's window, from time zero to the paper's turn time.

``determined_by_paper`` is True only where the paper's own data fix the number:
the plateau (eq. 7 with the given geometry and load), the quasi-static shaft
torques on the plateau (T2 = M_φmax/i_k, T3 = (T2 − T_k)/i_r) and the
kinematic cross-checks between the paper's figures. Everything that depends on
the drive's inertias, stiffnesses, damping or on the amplifier's control law
(which the paper gives none of) is False; the note says why.

:func:`turn_in_place` produces such a record with a compact indirect FOC and a
linear boost assist law (:class:`AssistLaw`), independent of the ECU package:
it is a reference run for the plant, not the product's controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from steer_sil.plant.ebus import E19101, GEARS, EbusPlant, EbusPlantParams, TorqueStep
from steer_sil.plant.eps import EpsCommand

__all__ = ["PAPER", "AssistLaw", "headline_table", "reference_foc", "turn_in_place"]

PAPER: dict[str, dict[str, float | None]] = {
    # paper 001, results section (text; the figures carry no other numbers)
    "12x4": {"angle_deg": 22.0, "turn_s": 1.4, "T2_Nm": 2413.0, "T3_Nm": 203.0},
    "8x6": {"angle_deg": 22.0, "turn_s": 1.2, "T2_Nm": None, "T3_Nm": None},
    "8x5": {"angle_deg": 33.0, "turn_s": 1.05, "T2_Nm": None, "T3_Nm": None},
}
"""Gear-dependent headline numbers; ``None`` where the paper shows a figure only."""

PLATEAU_NM = 9585.0  # paper 001: resistance "stabilises at the level of 9585 N·m"
T_LINEAR_S = 0.88  # paper 001: smooth rise within 5° up to 0.88 s
T_SETTLED_S = 1.24  # paper 001: fluctuations up to 15°, 0.88 s … 1.24 s
TE_MAX_NM, TE_MIN_NM, TE_LATE_NM = 80.0, -50.0, 25.0  # paper 001, Fig. 8
ROTOR_RPM = 80.0  # paper 001: "the rotation frequency of the rotor … reaches 80 rpm"
CURRENT_MAX_A = 240.0  # paper 001, Figs 8–9: stator and rotor currents "do not exceed 240 A"
T_K_NM = 20.0  # paper 001: torque on the steering wheel


@dataclass(frozen=True, slots=True)
class AssistLaw:
    """Boost assist of the reference run: T_e* = K(|T_h| − dz)·sgn T_h − d·φ̇4, limited.

    Parameters
    ----------
    gain : float
        Motor torque per N·m hand torque beyond the dead zone (N·m/N·m).
    deadband_Nm : float
        Hand-torque dead zone (N·m).
    damping_Nms : float
        Rotor-speed damping (N·m·s/rad).
    max_torque_Nm : float
        Motor torque limit (N·m).
    rated_flux_Wb : float
        Rotor flux set-point (Wb).
    magnetise_s : float
        Raised-cosine flux build-up from t = 0 (s); the assist starts after it.
    """

    gain: float = 12.0  # estimate: 20 N·m hand torque → 234 N·m, enough for the plateau
    deadband_Nm: float = 0.5  # docs/model-reference.md support-map dead zone ≈ 0.5 N·m
    damping_Nms: float = 2.0  # estimate
    max_torque_Nm: float = 400.0  # docs/model-reference.md: rated torque ≈ 400 N·m
    rated_flux_Wb: float = 1.2  # docs/model-reference.md: rated rotor flux ≈ 1.2 Wb
    magnetise_s: float = 0.6  # estimate: ≈ 0.8 τ_r; keeps |i_s| ≈ 120 A during build-up

    def __post_init__(self) -> None:
        for name in ("gain", "max_torque_Nm", "rated_flux_Wb", "magnetise_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"AssistLaw.{name} must be a finite value > 0, got {v!r}")
        for name in ("deadband_Nm", "damping_Nms"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"AssistLaw.{name} must be a finite value >= 0, got {v!r}")


def reference_foc(
    plant: EbusPlant, theta_rad: float, law: AssistLaw
) -> tuple[EpsCommand, float]:
    """One indirect-FOC command for the plant's present sensors; returns it and the new angle."""
    m = plant.params.machine
    t = plant.t_s
    tm = law.magnetise_s
    if t < tm:
        g = 0.5 - 0.5 * math.cos(math.pi * t / tm)
        dg = 0.5 * math.pi / tm * math.sin(math.pi * t / tm)
    else:
        g, dg = 1.0, 0.0
    psi, dpsi = law.rated_flux_Wb * g, law.rated_flux_Wb * dg
    ids = m.L_r_H / (m.R_r_ohm * m.L_m_H) * dpsi + psi / m.L_m_H
    s = plant.sensors()
    mh = s.hand_torque_Nm
    m_star = 0.0
    if t >= tm:
        m_star = math.copysign(max(0.0, abs(mh) - law.deadband_Nm) * law.gain, mh)
        m_star -= law.damping_Nms * s.rotor_speed_rad_s
        m_star = max(-law.max_torque_Nm, min(law.max_torque_Nm, m_star))
    if psi > 1e-3:
        iqs = (2.0 / 3.0) / m.pole_pairs * m.L_r_H / m.L_m_H * m_star / psi
        w2 = m.R_r_ohm * m.L_m_H / m.L_r_H * iqs / psi
    else:
        iqs = w2 = 0.0
    we = m.pole_pairs * s.rotor_speed_rad_s + w2
    nxt = (theta_rad + we * plant.dt_s) % (2.0 * math.pi)
    return EpsCommand(ids, iqs, nxt, we, True), nxt


def turn_in_place(
    gear: str = "12x4",
    *,
    duration_s: float = 2.6,
    start_s: float = 0.7,
    law: AssistLaw | None = None,
    params: EbusPlantParams | None = None,
    dt_s: float = 1e-3,
) -> dict[str, np.ndarray]:
    """The paper's manoeuvre: flux build-up, then T_k = 20 N·m from ``start_s``.

    Returns
    -------
    dict of str to ndarray
        Every :class:`steer_sil.plant.ebus.EbusTruth` field per tick, shape ``(n,)``.
    """
    law = law or AssistLaw()
    p = (params or E19101).with_gear(gear)
    plant = EbusPlant(params=p, driver=TorqueStep(T_K_NM, start_s=start_s), dt_s=dt_s)
    n = round(duration_s / dt_s)
    rows = []
    theta = 0.0
    for _ in range(n):
        cmd, theta = reference_foc(plant, theta, law)
        plant.apply_command(cmd)
        plant.step()
        rows.append(plant.truth())
    names = rows[0]._fields
    arr = np.array(rows, dtype=float)
    return {name: arr[:, i] for i, name in enumerate(names)}


def _first_time(t: np.ndarray, mask: np.ndarray) -> float:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else math.nan


def _row(quantity: str, paper: float | None, sim: float, unit: str, determined: bool,
         note: str) -> dict[str, Any]:
    """One row; a simulated value that does not exist (never reached) is None, with why."""
    rel = None
    if paper is not None and math.isfinite(sim) and paper != 0.0:
        rel = (sim - paper) / abs(paper)
    if not math.isfinite(sim):
        note += " Not reached within the run: no simulated value."
    return {
        "quantity": quantity,
        "paper": paper,
        "simulated": sim if math.isfinite(sim) else None,
        "unit": unit,
        "relative_difference": rel,
        "determined_by_paper": determined,
        "note": note,
    }


def headline_table(truth: dict[str, np.ndarray], gear: str) -> list[dict[str, Any]]:
    """Compare a turn-in-place run with the paper's headline numbers.

    Parameters
    ----------
    truth : dict of str to ndarray
        Plant-truth columns (:class:`steer_sil.plant.ebus.EbusTruth` names).
    gear : {"12x4", "8x6", "8x5"}
        Gear split the run used.

    Returns
    -------
    list of dict
        Rows ``{"quantity", "paper", "simulated", "unit", "relative_difference",
        "determined_by_paper", "note"}``; ``relative_difference`` is
        (simulated − paper)/|paper| or None.
    """
    if gear not in GEARS:
        raise ValueError(f"gear must be one of {sorted(GEARS)}, got {gear!r}")
    i_r, i_k = GEARS[gear]
    i_s = i_r * i_k
    pg = PAPER[gear]
    t_all = truth["t_s"]
    t0 = _first_time(t_all, np.abs(truth["driver_torque_Nm"]) > 0.0)
    if not math.isfinite(t0):
        raise ValueError("headline_table needs a run with a driver torque, got none")
    t = t_all - t0
    on = t >= 0.0
    ang = np.abs(truth["wheel_angle_deg"])
    te = truth["air_gap_torque_Nm"]
    turn_s = pg["turn_s"]
    angle = pg["angle_deg"]
    assert turn_s is not None and angle is not None
    M_plateau = float(E19101.axle.M_max_Nm)
    T2_static = M_plateau / i_k
    T3_static = (T2_static - T_K_NM) / i_r
    t_end = float(t[-1])
    rows: list[dict[str, Any]] = []

    rows.append(_row(
        "turning-resistance plateau", PLATEAU_NM,
        float(np.max(np.abs(truth["turning_resistance_Nm"][on]))), "N·m", True,
        f"eq. 7 (four terms; the printed fifth duplicates the fourth) with G = 41 kN, "
        f"φ = 0.9, l0 = 0.2582 m, y = 0.0209 m gives {M_plateau:.0f} N·m for a × b = "
        "0.25 × 0.20 m; insensitive to a, b (+0.2 … +0.9 % over docs/model-reference.md's range). "
        "Reached once the twist exceeds 13°.",
    ))
    rows.append(_row(
        "time to 5° (end of the linear range)", T_LINEAR_S if gear == "12x4" else None,
        _first_time(t, on & (ang >= 5.0)), "s", False,
        "hinges on J1…J4, c_ω and the assist law, which the paper does not give "
        "(the 1.3 kg·m² rotor alone reflects 1.3·i_s² ≈ "
        f"{1.3 * i_s * i_s:.0f} kg·m² to the wheels).",
    ))
    rows.append(_row(
        "time to 15° (resistance settled)", T_SETTLED_S if gear == "12x4" else None,
        _first_time(t, on & (ang >= 15.0)), "s", False,
        "as above: dynamics with estimated parameters. Paper: 5° → 15° in 0.36 s needs "
        f"{10.0 * i_s / 360.0 / 0.36 * 60.0:.0f} rpm mean at the rotor, more than its 80 rpm.",
    ))
    # peaks over the paper's time window [0, turn time] (the paper's runs end there and
    # never reach the wheel lock)
    win = on & (t <= turn_s)
    T2_sim = float(np.max(np.abs(truth["T2_Nm"][win])))
    rows.append(_row(
        "T2 peak (c2 link, driven part of the steering shaft)", pg["T2_Nm"], T2_sim, "N·m",
        True,
        f"quasi-static on the plateau T2 = M_φmax/i_k = {T2_static:.0f} N·m, fixed by eq. 7 "
        "and i_k (the paper's 2413 N·m is 0.5 % above 9585/4); the simulated peak adds the "
        "dynamic overshoot (estimated c2, β2, J3)."
        + ("" if pg["T2_Nm"] is not None else " The paper shows this case (Fig. 10/11) "
           "without a number."),
    ))
    T3_sim = float(np.max(np.abs(truth["T3_Nm"][win])))
    rows.append(_row(
        "T3 peak (c3 link, motor → gearbox, at the rotor)", pg["T3_Nm"], T3_sim, "N·m", True,
        f"quasi-static on the plateau T3 = (M_φmax/i_k − T_k)/i_r = {T3_static:.0f} N·m "
        "(paper 203 N·m: consistent); the peak adds dynamics."
        + ("" if pg["T3_Nm"] is not None else " No number in the paper for this split."),
    ))
    # the run may end within a tick of the turn time: then its last sample is that time
    tick = float(t_all[1] - t_all[0]) if t_all.size > 1 else 0.0
    ang_at = float(np.interp(min(turn_s, t_end), t, ang)) \
        if t_end >= turn_s - 1.5 * tick else math.nan
    note6 = (
        f"wheel angle at t = {turn_s} s after T_k is applied; depends on the inertias, "
        "stiffnesses and the assist law (not given); only rotor angle / wheel angle = i_s "
        "is fixed."
    )
    if gear == "8x5":
        note6 += (
            " The paper's 22° → 33° (× 1.5) for i_s 48 → 40 (× 1.2) in a shorter time "
            "(1.4 → 1.05 s) needs 1.5·40/48·1.4/1.05 = 1.67× the mean rotor speed of 12x4."
        )
    rows.append(_row("steered-wheel angle at the paper's turn time", angle, ang_at, "deg",
                     False, note6))
    rows.append(_row(
        "time to reach the paper's wheel angle", turn_s,
        _first_time(t, on & (ang >= angle)), "s", False,
        "dynamics with estimated parameters and the reference assist law; the paper's "
        "controller is not described.",
    ))
    if gear == "12x4":
        w1 = on & (t <= 1.0)
        late = on & (t > 1.0) & (t <= turn_s)
        rows.append(_row("motor torque, maximum in the first second", TE_MAX_NM,
                         float(np.max(te[w1])), "N·m", False,
                         "set by the (unknown) amplifier control law and the drive's modes."))
        rows.append(_row("motor torque, minimum in the first second", TE_MIN_NM,
                         float(np.min(te[w1])), "N·m", False,
                         "as above; a boost law on the hand torque never reverses the torque "
                         "unless the hand torque does."))
        rows.append(_row("motor torque |T_e| after 1 s (max up to the turn time)", TE_LATE_NM,
                         float(np.max(np.abs(te[late]))) if late.any() else math.nan, "N·m",
                         False,
                         f"on the plateau the statics of J2 and J4 need T_e ≈ T3 ≈ "
                         f"{T3_static:.0f} N·m while the wheels turn: the paper's ≤ 25 N·m "
                         "contradicts its own T3 ≈ 203 N·m (see the consistency row)."))
        rows.append(_row("rotor speed, maximum", ROTOR_RPM,
                         float(np.max(np.abs(truth["rotor_speed_rpm"][win]))), "rpm", False,
                         "depends on inertias and the assist law; see the consistency row."))
        rows.append(_row(
            "consistency: mean rotor speed that 22° × i_s in 1.4 s requires", ROTOR_RPM,
            angle * i_s / 360.0 / turn_s * 60.0, "rpm", True,
            "simulated column = the paper's own angle × i_s / turn time (kinematics, not a "
            "simulation): the required *mean* exceeds the stated *maximum* 80 rpm, so "
            "Figs 5–9 are mutually inconsistent (80 rpm for 1.4 s turns the wheels at most "
            f"{ROTOR_RPM / 60.0 * 360.0 * turn_s / i_s:.1f}°). No parameter set reproduces "
            "both.",
        ))
        rows.append(_row(
            "consistency: motor torque on the plateau (statics)", TE_LATE_NM, T3_static, "N·m",
            True,
            "simulated column = (M_φmax/i_k − T_k)/i_r from the paper's own data: a turning "
            "wheel on the plateau needs ≈ 198 N·m at the rotor (the paper's T3 ≈ 203 N·m "
            "agrees), not ≤ 25 N·m.",
        ))
        rows.append(_row("stator current, maximum (phase peak)", CURRENT_MAX_A,
                         float(np.max(truth["stator_current_A"])), "A", False,
                         "upper bound in the paper; over the whole run incl. the flux "
                         "build-up; hinges on the control law (flux set-point, torque)."))
        rows.append(_row("rotor current, maximum (phase peak, referred)", CURRENT_MAX_A,
                         float(np.max(truth["rotor_current_A"])), "A", False,
                         "upper bound in the paper; rotor referred to the stator."))
    return rows

"""System ``ebus``: the steering drive of an electric bus (Electron E19101, paper 001).

A 4-mass steering drive with the turning resistance at standstill and a 100 HP
induction motor with its inverter, assisted by the same ECU software as the
EPS with a bus calibration; its CAN matrix (``ebus.dbc``) has the EPS frames
with the bus's ranges. Scenario table ``[ebus]`` (gear split, driver torque T_k,
its start). Criteria: each headline number of the paper that the paper's own
parameters determine, within ``headline_rel_max``; the others are reported with
the reason they cannot be reproduced.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from steer_sil.ecu.calibration import bundled_calibrations
from steer_sil.harness.run.report import FnPanel
from steer_sil.harness.scenario.model import Scenario, check
from steer_sil.harness.systems.base import Criterion, Evaluation, Panel, Section
from steer_sil.harness.systems.ebus.analysis import headline_table
from steer_sil.harness.systems.eps.plant import EbusPlantAdapter
from steer_sil.harness.systems.eps.system import EpsEcuOptions, EpsSystem, peak
from steer_sil.plant.ebus import GEARS

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from steer_sil.harness.can.codec import Codec
    from steer_sil.harness.run.analysis import RunContext, RunData

__all__ = ["EBUS", "EbusCriteria", "EbusSpec", "EbusSystem"]


@dataclass(frozen=True, slots=True)
class EbusSpec:
    """``[ebus]``: the electric-bus steering drive (paper 001); required.

    Attributes
    ----------
    gear : str
        The split of i_s into reducer × steering gear: ``"12x4"``, ``"8x6"`` or
        ``"8x5"``.
    driver_torque_Nm : float
        T_k applied to the steering wheel, N·m, 0 < |T_k| ≤ 100 (the paper's
        turn in place: 20 N·m).
    torque_start_s : float
        Time from which T_k is applied, s, inside the run [0, duration_s).
    """

    gear: str = "12x4"
    driver_torque_Nm: float = 20.0
    torque_start_s: float = 0.7


@dataclass(frozen=True, slots=True)
class EbusCriteria:
    """The e-bus's own ``[criteria]`` keys.

    Attributes
    ----------
    headline_rel_max : float
        Largest relative difference to the paper's headline numbers, for the
        numbers the paper's own parameters determine.
    hand_torque_in_calibration_range : bool
        The peak |hand torque| lies in the calibration's intended range.
    """

    headline_rel_max: float = 0.20
    hand_torque_in_calibration_range: bool = False


class EbusSystem(EpsSystem):
    """The ``ebus`` system (see the module docstring)."""

    name = "ebus"
    description = "electric-bus steering drive, 100 HP induction motor (paper 001)"
    dbc = "ebus"
    sections: Sequence[Section] = (
        Section("ebus", EbusSpec, optional=True,
                description="the drive: gear split, driver torque, its start"),
    )
    ecu_options: type | None = EpsEcuOptions
    criteria: type = EbusCriteria
    bench_scenario = "ebus-turn-in-place-12x4"
    default_calibration = "ebus"

    def calibrations(self) -> Mapping[str, str]:
        """Bundled bus calibrations."""

        return {n: "e-bus ECU calibration" for n in bundled_calibrations()
                if n.startswith("ebus")}

    def check(self, scen: Scenario) -> None:
        """Cross-key checks of an e-bus scenario."""
        src = scen.source
        eb = scen.optional_section("ebus", EbusSpec)
        check(eb is not None, f'{src}: system "ebus" needs an [ebus] table')
        assert eb is not None

        check(eb.gear in GEARS,
              f"{src}: ebus.gear must be one of {', '.join(GEARS)}, got {eb.gear!r}")
        check(0.0 < abs(eb.driver_torque_Nm) <= 100.0,
              f"{src}: ebus.driver_torque_Nm must be in (0, 100] N·m, got {eb.driver_torque_Nm!r}")
        check(0.0 <= eb.torque_start_s < scen.duration_s,
              f"{src}: ebus.torque_start_s must be inside the run, got {eb.torque_start_s!r}")
        c = scen.criteria_as(EbusCriteria)
        check(0.0 < c.headline_rel_max <= 1.0,
              f"{src}: criteria.headline_rel_max must be in (0, 1], got {c.headline_rel_max!r}")
        self._check_calibration(scen)

    def plant(self, scen: Scenario, dt_s: float, codec: Codec) -> EbusPlantAdapter:
        """The bus plant adapter."""

        eb = scen.section("ebus", EbusSpec)
        return EbusPlantAdapter(eb.gear, eb.driver_torque_Nm, eb.torque_start_s, dt_s)

    def evaluate(self, data: RunData, scen: Scenario, ctx: RunContext) -> Evaluation:
        """The paper's headline numbers beside the simulated ones (paper 001)."""

        tr = data.truth
        eb = scen.section("ebus", EbusSpec)
        c = scen.criteria_as(EbusCriteria)
        if not tr or "turning_resistance_Nm" not in tr:
            return Evaluation([Criterion("plant_truth", "plant truth present", None, None,
                                         False, note="plant_truth.csv is missing or empty")])
        table = headline_table(tr, eb.gear)
        out: list[Criterion] = []
        for row in table:
            if row["quantity"].startswith("consistency:"):
                continue  # the paper checked against itself: reported, not a result
            if not row["determined_by_paper"] or row["relative_difference"] is None:
                continue
            rel = float(row["relative_difference"])
            out.append(Criterion(
                f"paper: {row['quantity']}",
                f"paper {row['paper']} {row['unit']}, simulated {row['simulated']:.4g} "
                f"{row['unit']}", rel, c.headline_rel_max, abs(rel) <= c.headline_rel_max))
        if c.hand_torque_in_calibration_range:
            cal = self.calibration(scen)
            lo, hi = cal.intended_hand_torque_Nm
            hp = peak(tr, "hand_torque_Nm")
            out.append(Criterion("hand_torque_peak", "peak |hand torque| within the "
                                 "calibration's intended range (N·m)", hp, [lo, hi],
                                 hp is not None and lo <= hp <= hi))
        not_reproduced = [
            {"quantity": r["quantity"], "note": r["note"]} for r in table
            if not r["determined_by_paper"] or r["quantity"].startswith("consistency:")
        ]
        metrics = {
            "gear": eb.gear,
            "headline_table": table,
            "not_reproducible": not_reproduced,
            "hand_torque_peak_Nm": peak(tr, "hand_torque_Nm"),
            "air_gap_torque_peak_Nm": peak(tr, "air_gap_torque_Nm"),
            "wheel_angle_end_deg": float(tr["wheel_angle_deg"][-1]),
        }
        return Evaluation(out, metrics)

    def panels(self, scen: Scenario) -> Sequence[Panel]:
        """Paper 001 Figs 5–11, and the headline table with what cannot be reproduced."""
        panels: list[Panel] = [
            FnPanel(title, _columns(cols)) for title, cols in (
                ("turning resistance at the wheel (N·m)", [("turning_resistance_Nm", "T_O")]),
                ("elastic torques T2 and T3 (N·m)", [("T2_Nm", "T2"), ("T3_Nm", "T3")]),
                ("motor torque (N·m)", [("air_gap_torque_Nm", "T_e air gap")]),
                ("rotor speed (rpm)", [("rotor_speed_rpm", "n")]),
                ("currents, phase peak (A)", [("stator_current_A", "stator"),
                                              ("rotor_current_A", "rotor")]),
                ("steered-wheel angle (deg)", [("wheel_angle_deg", "θ")]),
                ("steering wheel: driver and shaft torque (N·m)",
                 [("driver_torque_Nm", "T_k"), ("hand_torque_Nm", "torque sensor")]),
            )
        ]
        panels.append(FnPanel("", _table, height=1.6, time_axis=False))
        return panels


def _columns(cols: list[tuple[str, str]]) -> Any:
    def draw(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
        tr = data.truth
        for col, label in cols:
            if col in tr:
                ax.plot(tr["t_s"], tr[col], lw=1.0, label=label)
        ax.legend(fontsize=8, loc="best")

    return draw


def _table(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    ax.axis("off")
    rows = summary.get("metrics", {}).get("headline_table", [])
    lines = ["paper 001 headline numbers          paper      simulated   rel.diff  judged"]
    for r in rows:
        rel = r.get("relative_difference")
        judged = r["determined_by_paper"] and not r["quantity"].startswith("consistency:")
        sim = r.get("simulated")
        lines.append(
            f"{r['quantity'][:34]:<34} {r['paper']!s:>8} "
            f"{'—' if sim is None else f'{sim:.4g}':>11} "
            f"{'' if rel is None else f'{100 * rel:+.1f} %':>9}  {'yes' if judged else 'no'}")
    notes = [f"- {r['quantity']}: {r['note']}" for r in rows if not (
        r["determined_by_paper"] and not r["quantity"].startswith("consistency:"))]
    text = "\n".join(lines) + "\n\nnot reproducible (why):\n" + "\n".join(
        n if len(n) <= 190 else n[:187] + "..." for n in notes)
    ax.text(0.0, 1.0, text, family="monospace", fontsize=6.5, va="top")


EBUS = EbusSystem()
"""The ``ebus`` system object (registered as ``"ebus"``)."""

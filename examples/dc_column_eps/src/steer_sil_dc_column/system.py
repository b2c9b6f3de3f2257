"""System ``dc-column``: a column-assist EPS with a brushed DC motor, out of steer-sil's tree.

The object :data:`SYSTEM` implements steer-sil's ``System`` protocol and is
registered through the entry point (``pyproject.toml``)::

    [project.entry-points."steer_sil.systems"]
    dc-column = "steer_sil_dc_column.system:SYSTEM"

Scenario tables: ``[driver]`` (:class:`DriverSpec`), ``[plant]``
(:class:`PlantSpec`); ``[ecu] assist`` (bool); criteria
(:class:`DcColumnCriteria`): assist tracking and the peak hand torque in the
calibration's range. The bundled scenario ``dc-column-sine`` comes with the
package (:meth:`DcColumnSystem.scenarios`).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from steer_sil.extend import (
    Criterion,
    EcuAdapter,
    Evaluation,
    Panel,
    Scenario,
    Section,
    build_table,
    check,
    no_tracking,
    torque_tracking_error,
)
from steer_sil_dc_column.ecu import CALIBRATIONS, AssistCalibration, ColumnEcu
from steer_sil_dc_column.frames import FRAMES
from steer_sil_dc_column.model import ColumnParams, PlantParams
from steer_sil_dc_column.plant import DcColumnPlant, SineReference

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from steer_sil.extend import Codec, PlantAdapter, RunContext, RunData

__all__ = ["SYSTEM", "DcColumnCriteria", "DcColumnSystem", "DcEcuOptions", "DriverSpec",
           "PlantSpec"]

HERE = Path(__file__).resolve().parent
ASSIST = 1


@dataclass(frozen=True, slots=True)
class DriverSpec:
    """``[driver]``: the hand tracks θ_ref = A·sin(2πf(t − start)) with a fade-in (deg, Hz, s)."""

    amplitude_deg: float = 90.0
    frequency_hz: float = 0.5
    start_s: float = 0.2
    fade_in_s: float = 0.5
    max_hand_torque_Nm: float = 15.0


@dataclass(frozen=True, slots=True)
class PlantSpec:
    """``[plant]``: RK4 substeps per 1 ms tick, and the parked car's bore torque (N·m)."""

    substeps: int = 10
    bore_torque_Nm: float = 25.0


@dataclass(frozen=True, slots=True)
class DcEcuOptions:
    """The ECU's own ``[ecu]`` key: ``assist`` (False: no assist, bridge at 0 A)."""

    assist: bool = True


@dataclass(frozen=True, slots=True)
class DcColumnCriteria:
    """The system's ``[criteria]`` keys.

    Attributes
    ----------
    assist_tracking_rms_max : float
        RMS(motor torque at the column − the ECU's assist reference) while
        assisting, as a fraction of the peak reference.
    hand_torque_in_calibration_range : bool
        The peak |hand torque| lies in the calibration's intended range.
    """

    assist_tracking_rms_max: float = 0.05
    hand_torque_in_calibration_range: bool = True


@dataclass(frozen=True, slots=True)
class _Panel:
    """A report panel (steer-sil's ``Panel`` protocol)."""

    title: str
    column: str
    others: tuple[tuple[str, str], ...] = ()
    height: float = 1.0

    def draw(self, ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
        tr = data.truth
        t = tr["t_s"]
        ax.plot(t, tr[self.column], lw=1.0, label=self.column)
        for col, style in self.others:
            if col.startswith("bus:"):
                msg, sig = col[4:].split(".")
                ts, v = data.signal(msg, sig)
                ax.plot(data.sim_time(ts), v, style, lw=0.8, label=col[4:])
            else:
                ax.plot(t, tr[col], style, lw=0.8, label=col)
        ax.legend(loc="upper left", fontsize=8)


class DcColumnSystem:
    """The ``dc-column`` system (see the module docstring)."""

    name = "dc-column"
    description = "column-assist EPS with a brushed DC motor (out-of-tree example)"
    dbc: str | Path = HERE / "dc_column.dbc"
    frames = FRAMES
    plant_nodes = ("TSU", "MDU", "SIL")
    ecu_nodes = ("COL_ECU",)
    command_message = "ECU_CurrentCmd"
    status_message = "ECU_Status"
    row_message = "TSU_Torque"
    sections: Sequence[Section] = (
        Section("driver", DriverSpec, description="the driver's sine at the wheel"),
        Section("plant", PlantSpec, description="plant options"),
    )
    ecu_options: type | None = DcEcuOptions
    criteria: type = DcColumnCriteria
    default_calibration = "default"
    bench_scenario = "dc-column-sine"

    # -- bundled files -----------------------------------------------------------
    def scenarios(self) -> Mapping[str, Path]:
        """Scenarios this package brings: name → file (found by ``load_scenario``)."""
        return {p.stem: p for p in sorted((HERE / "scenarios").glob("*.toml"))}

    def calibrations(self) -> Mapping[str, str]:
        """Bundled calibrations and one line each."""
        return {n: f"assist gain {c.assist_gain:g}, dead zone {c.dead_zone_Nm:g} N·m"
                for n, c in CALIBRATIONS.items()}

    def load_calibration(self, name_or_path: str) -> AssistCalibration:
        """A bundled calibration by name, or a TOML file with the keys of AssistCalibration.

        Raises
        ------
        CalibrationError
            Unknown name, missing file, bad TOML, unknown key or bad value (one line).
        """
        from steer_sil.extend import CalibrationError, ScenarioError

        if name_or_path in CALIBRATIONS:
            return CALIBRATIONS[name_or_path]
        path = Path(name_or_path)
        if not path.is_file():
            raise CalibrationError(f"unknown calibration {name_or_path!r}; expected one of "
                                   f"{', '.join(CALIBRATIONS)} or a .toml file")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
            if isinstance(data.get("intended_hand_torque_Nm"), list):
                data["intended_hand_torque_Nm"] = tuple(data["intended_hand_torque_Nm"])
            cal: AssistCalibration = build_table(AssistCalibration, data, "calibration",
                                                 str(path))
        except (tomllib.TOMLDecodeError, ScenarioError) as e:
            raise CalibrationError(f"{path}: {e}") from None
        return cal

    def calibration(self, scen: Scenario) -> AssistCalibration:
        """The calibration a scenario names (or the default)."""
        return self.load_calibration(scen.ecu.calibration or self.default_calibration)

    # -- scenario ----------------------------------------------------------------
    def check(self, scen: Scenario) -> None:
        """Cross-key checks."""
        src = scen.source
        d = scen.section("driver", DriverSpec)
        p = scen.section("plant", PlantSpec)
        check(abs(d.amplitude_deg) <= 720.0,
              f"{src}: driver.amplitude_deg must be within ±720 deg, got {d.amplitude_deg!r}")
        check(0.0 < d.frequency_hz <= 5.0,
              f"{src}: driver.frequency_hz must be in (0, 5] Hz, got {d.frequency_hz!r}")
        check(d.start_s >= 0.0 and d.fade_in_s >= 0.0,
              f"{src}: driver.start_s and driver.fade_in_s must be >= 0 s")
        check(0.0 < d.max_hand_torque_Nm <= 50.0,
              f"{src}: driver.max_hand_torque_Nm must be in (0, 50] N·m, "
              f"got {d.max_hand_torque_Nm!r}")
        check(5 <= p.substeps <= 100,
              f"{src}: plant.substeps must be in 5..100 (the current loop needs steps "
              f"<= 0.2 ms), got {p.substeps!r}")
        check(0.0 <= p.bore_torque_Nm <= 100.0,
              f"{src}: plant.bore_torque_Nm must be in [0, 100] N·m, got {p.bore_torque_Nm!r}")
        c = scen.criteria_as(DcColumnCriteria)
        check(0.0 < c.assist_tracking_rms_max <= 1.0,
              f"{src}: criteria.assist_tracking_rms_max must be in (0, 1], "
              f"got {c.assist_tracking_rms_max!r}")

    # -- adapters ----------------------------------------------------------------
    def plant(self, scen: Scenario, dt_s: float, codec: Codec) -> PlantAdapter:
        """The plant with the scenario's driver and load."""
        d = scen.section("driver", DriverSpec)
        p = scen.section("plant", PlantSpec)
        base = PlantParams()
        params = dataclasses.replace(
            base,
            column=dataclasses.replace(ColumnParams(), bore_torque_Nm=p.bore_torque_Nm),
            driver=dataclasses.replace(base.driver, max_torque_Nm=d.max_hand_torque_Nm))
        ref = SineReference(math.radians(d.amplitude_deg), d.frequency_hz, d.start_s,
                            d.fade_in_s)
        return DcColumnPlant(params, ref, dt_s, substeps=p.substeps)

    def ecu(self, scen: Scenario, codec: Codec) -> EcuAdapter:
        """The column ECU with the scenario's calibration."""
        opts = scen.ecu_options_as(DcEcuOptions)
        return ColumnEcu(self.calibration(scen), codec, assist=opts.assist)

    # -- evaluation --------------------------------------------------------------
    def evaluate(self, data: RunData, scen: Scenario, ctx: RunContext) -> Evaluation:
        """Assist tracking and the peak hand torque."""
        c = scen.criteria_as(DcColumnCriteria)
        tr = data.truth
        track = assist_tracking(data, ctx)
        hand = tr.get("hand_torque_Nm")
        hand_peak = float(np.max(np.abs(hand))) if hand is not None and hand.size else None
        lo, hi = self.calibration(scen).intended_hand_torque_Nm
        out: list[Criterion] = []
        if scen.ecu_options_as(DcEcuOptions).assist:
            v = track["rms_error_of_peak"]
            out.append(Criterion(
                "assist_tracking", "RMS(motor torque at the column − T_a) / peak |T_a| while "
                "assisting", v, c.assist_tracking_rms_max,
                v is not None and v <= c.assist_tracking_rms_max, note=track.get("note", "")))
        if c.hand_torque_in_calibration_range:
            out.append(Criterion(
                "hand_torque_peak", "peak |hand torque| within the calibration's intended "
                "range (N·m)", hand_peak, [lo, hi],
                hand_peak is not None and lo <= hand_peak <= hi))
        current = tr.get("current_A")
        metrics = {
            "assist_tracking": track,
            "hand_torque_peak_Nm": hand_peak,
            "hand_torque_intended_Nm": [lo, hi],
            "current_peak_A": float(np.max(np.abs(current)))
            if current is not None and current.size else None,
        }
        return Evaluation(out, metrics)

    def panels(self, scen: Scenario) -> Sequence[Panel]:
        """Wheel angle, hand torque, assist torque, motor current."""
        return [
            _Panel("steering wheel angle (rad)", "wheel_angle_rad", (("wheel_ref_rad", "k--"),)),
            _Panel("hand torque M_H (N·m)", "hand_torque_Nm"),
            _Panel("assist torque at the column: motor (plant) and T_a (ECU) (N·m)",
                   "motor_torque_column_Nm", (("bus:ECU_Status.AssistTorqueRef", "--"),)),
            _Panel("armature current and its reference (A)", "current_A",
                   (("current_ref_A", "--"),)),
        ]


def assist_tracking(data: RunData, ctx: RunContext) -> dict[str, Any]:
    """RMS error between the plant's motor torque at the column and the ECU's T_a.

    A status sample of tick k is compared with the truth two ticks later in
    lockstep (the command of tick k acts over tick k+1) and 2 ticks after its
    receive time in realtime.
    """
    tr = data.truth
    st_t, state = data.signal("ECU_Status", "EcuState")
    _, ref = data.signal("ECU_Status", "AssistTorqueRef")
    mask = state == ASSIST
    if not tr or "motor_torque_column_Nm" not in tr or not mask.any():
        return no_tracking("no ECU_Status sample in ASSIST")
    from steer_sil.extend import Mode

    t_truth = tr["t_s"] if ctx.mode is Mode.LOCKSTEP else tr["wall_time_s"]
    t_eval = st_t[mask] + 2.0 * ctx.dt_s / (1.0 if ctx.mode is Mode.LOCKSTEP else ctx.pace)
    return torque_tracking_error(t_eval, ref[mask], t_truth, tr["motor_torque_column_Nm"])


SYSTEM = DcColumnSystem()
"""The system object the entry point names."""

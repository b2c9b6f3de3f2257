"""System ``eps``: passenger-car electric power steering with an induction servo motor.

Paper 000 (Du, Lion & Maißer 2006): a double-pinion rack driven by an induction
servo motor under indirect rotor-field-oriented control, in a parked car
(standstill steering with a sine at the wheel) or a moving VW Touran driven
through an ISO 3888-1 lane change by the paper's driver model. The ECU runs the
support map M*_E(M_H, v) and the FOC (:class:`steer_sil.ecu.controller.EpsController`).

Scenario tables: ``[driver]``, ``[plant]``, ``[vehicle]`` (optional: absent =
parked), ``[track]`` (optional; with a vehicle). ``[ecu] assist`` (bool).
Criteria: torque tracking, peak hand torque in the calibration's range, cone hits.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from steer_sil.ecu.calibration import CalibrationError, bundled_calibrations, load_calibration
from steer_sil.ecu.controller import EcuState
from steer_sil.ecu.diagnostics import Dtc
from steer_sil.harness.can.frames import saturating
from steer_sil.harness.faults.inject import Diagnosis
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.report import FnPanel
from steer_sil.harness.scenario.model import Scenario, ScenarioError, check
from steer_sil.harness.systems.base import Criterion, EcuAdapter, Evaluation, Panel, Section
from steer_sil.harness.systems.eps.ecu import EpsEcu
from steer_sil.harness.systems.eps.frames import EPS_FRAMES
from steer_sil.harness.systems.eps.plant import (
    FOOTPRINT_CENTRE_AHEAD_OF_CG_M,
    VEHICLES,
    EpsPlantAdapter,
    build_car,
    build_course,
    build_eps_plant,
)
from steer_sil.harness.systems.tracking import no_tracking, torque_tracking_error
from steer_sil.plant.car import CarParams
from steer_sil.plant.driver import SineReference
from steer_sil.plant.track import cone_hits

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from steer_sil.harness.can.codec import Codec
    from steer_sil.harness.run.analysis import RunContext, RunData

__all__ = [
    "EPS",
    "DriverSpec",
    "EpsCriteria",
    "EpsEcuOptions",
    "EpsSystem",
    "PlantSpec",
    "TrackSpec",
    "VehicleSpec",
]

STATE_ASSIST = 2
STATE_ASSIST_OFF = 5


@dataclass(frozen=True, slots=True)
class DriverSpec:
    """``[driver]``: the driver.

    ``kind = "sine"``: the hand tracks θ_ref = amplitude·sin(2π·f·(t − start))
    after ``start_s`` with an optional raised-cosine fade-in (standstill
    steering, paper 000 §4).

    ``kind = "preview"``: paper 000's driver model, eqs 3–6: a preview trace
    controller follows the track's target trace and sets the steering-wheel
    angle the hand tracks; a P speed controller (k_A, N·m per m/s) holds
    ``target_speed_kph``. Gains left out take the values of
    :data:`steer_sil.plant.driver.COMPACT_CAR_PREVIEW` (and k_A that of
    :class:`steer_sil.plant.car.CarParams`). Needs a ``[vehicle]`` and a
    ``[track]`` table.

    Attributes
    ----------
    kind : str
        ``"sine"`` or ``"preview"``.
    amplitude_deg : float
        Sine: amplitude of the steering-wheel angle reference, deg, within ±1080.
    frequency_hz : float
        Sine: frequency, Hz, in (0, 10].
    start_s : float
        Sine: time the sine starts, s, ≥ 0.
    fade_in_s : float
        Sine: length of the raised-cosine fade-in, s, ≥ 0 (0: none).
    target_speed_kph : float or None
        Preview: desired speed v_soll of the speed controller (eq. 6), km/h,
        in [0, 250]; required with ``kind = "preview"``.
    speed_gain_Nm_s_m : float or None
        Preview: k_A of eq. 6, drive torque per m/s of speed error, N·m·s/m
        (not set: 600).
    t_theta_s : float or None
        Preview: time constant t_Θ of eq. 5, s (not set: 0.1).
    k_psi : float or None
        Preview: k_ψ of eq. 5, rad per rad of direction deviation (not set: 10).
    k_d_rad_m : float or None
        Preview: k_d of eq. 5, rad per m of lateral deviation (not set: 0.1).
    preview_distance_m : float or None
        Preview: preview distance s_V along the trace, m (not set: 12).
    max_hand_torque_Nm : float or None
        Both kinds: the most torque the driver's hand puts on the rim, N·m, in
        (0, 100] (not set: 15).
    """

    kind: str = "sine"
    amplitude_deg: float = 180.0
    frequency_hz: float = 0.25
    start_s: float = 0.5
    fade_in_s: float = 0.0
    target_speed_kph: float | None = None
    speed_gain_Nm_s_m: float | None = None
    t_theta_s: float | None = None
    k_psi: float | None = None
    k_d_rad_m: float | None = None
    preview_distance_m: float | None = None
    max_hand_torque_Nm: float | None = None


@dataclass(frozen=True, slots=True)
class VehicleSpec:
    """``[vehicle]`` (absent: the car is parked and only steers).

    Attributes
    ----------
    preset : str
        A vehicle of :mod:`steer_sil.plant.vehicle` by name: ``"touran"``.
    initial_speed_kph : float
        Speed at t = 0, km/h, in [0, 250] (the run starts on the move).
    """

    preset: str = "touran"
    initial_speed_kph: float = 0.0


@dataclass(frozen=True, slots=True)
class TrackSpec:
    """``[track]``: the course, ``kind = "iso3888-1"`` (double lane change).

    Attributes
    ----------
    kind : str
        ``"iso3888-1"``: the ISO 3888-1 double lane change, lanes from the
        vehicle's width.
    entry_m : float
        Straight before lane A, m, ≥ 10.
    exit_m : float
        Run-out after lane C, m, ≥ 15.
    """

    kind: str = "iso3888-1"
    entry_m: float = 60.0
    exit_m: float = 40.0


@dataclass(frozen=True, slots=True)
class PlantSpec:
    """``[plant]``: vehicle speed (km/h, constant, parked car) and integrator substeps.

    Attributes
    ----------
    vehicle_speed_kph : float
        Speed the gateway reports for a parked car (no ``[vehicle]``), km/h, in
        [0, 250]; the load stays the parking torque. Ignored with a ``[vehicle]``.
    substeps : int
        RK4 steps per 1 ms tick, 1..100.
    """

    vehicle_speed_kph: float = 0.0
    substeps: int = 4


@dataclass(frozen=True, slots=True)
class EpsEcuOptions:
    """The EPS ECU's own ``[ecu]`` keys.

    Attributes
    ----------
    assist : bool
        False: the ECU holds the flux and commands no torque (ASSIST_OFF).
    """

    assist: bool = True


@dataclass(frozen=True, slots=True)
class EpsCriteria:
    """The EPS's own ``[criteria]`` keys.

    Attributes
    ----------
    torque_tracking_rms_max : float
        RMS of (air-gap torque − m*_E) over the assisted phase, as a fraction of
        the peak |m*_E| (paper 000: "the electrical machine generates the desired
        support torque with excellent accuracy").
    hand_torque_in_calibration_range : bool
        The peak |hand torque| lies in the calibration's intended range.
    cone_hits_max : int
        Largest allowed number of cone hits (scenarios with a track).
    """

    torque_tracking_rms_max: float = 0.03
    hand_torque_in_calibration_range: bool = True
    cone_hits_max: int = 0


_DRIVER_KINDS = ("sine", "preview")
_TRACK_KINDS = ("iso3888-1",)


class EpsSystem:
    """The ``eps`` system (see the module docstring)."""

    name = "eps"
    description = "passenger-car EPS, induction servo motor under FOC (paper 000)"
    dbc = "eps"
    # the sensors, the inverter and the ECU clip what they send at the DBC ranges
    frames = saturating(EPS_FRAMES, ("TAS_Torque", "INV_Rotor", "VGW_Vehicle", "INV_Status",
                                     "ECU_MotorCmd", "ECU_Status", "ECU_Diag"))
    plant_nodes = ("TAS", "INV", "VGW", "SIL")
    ecu_nodes = ("EPS_ECU",)
    command_message = "ECU_MotorCmd"
    status_message = "ECU_Status"
    row_message = "TAS_Torque"
    sections: Sequence[Section] = (
        Section("driver", DriverSpec, description="the driver: a sine at the wheel, or "
                "paper 000's preview driver model"),
        Section("plant", PlantSpec, description="plant options"),
        Section("vehicle", VehicleSpec, optional=True,
                description="a moving vehicle (absent: parked)"),
        Section("track", TrackSpec, optional=True, description="the course (with a vehicle)"),
    )
    ecu_options: type | None = EpsEcuOptions
    criteria: type = EpsCriteria
    bench_scenario = "eps-standstill-sine"
    default_calibration = "eps"

    # -- calibrations ----------------------------------------------------------
    def calibrations(self) -> Mapping[str, str]:
        """Bundled EPS calibrations."""

        return {n: "EPS ECU calibration" for n in bundled_calibrations()
                if not n.startswith("tractor")}

    def load_calibration(self, name_or_path: str) -> object:
        """Load an EPS calibration strictly."""

        return load_calibration(name_or_path)

    def calibration(self, scenario: Scenario) -> Any:
        """The calibration a scenario names (or the default)."""

        return load_calibration(scenario.ecu.calibration or self.default_calibration)

    # -- scenario --------------------------------------------------------------
    def check(self, scen: Scenario) -> None:
        """Cross-key checks of an EPS scenario."""
        src = scen.source
        d = scen.section("driver", DriverSpec)
        v = scen.optional_section("vehicle", VehicleSpec)
        tk = scen.optional_section("track", TrackSpec)
        check(d.kind in _DRIVER_KINDS,
              f"{src}: driver.kind must be one of {', '.join(_DRIVER_KINDS)}, got {d.kind!r}")
        if d.kind == "preview":
            check(v is not None and tk is not None,
                  f'{src}: driver.kind = "preview" needs a [vehicle] and a [track] table')
            check(d.target_speed_kph is not None and 0.0 <= d.target_speed_kph <= 250.0,
                  f"{src}: driver.target_speed_kph must be in [0, 250] km/h for the preview "
                  f"driver, got {d.target_speed_kph!r}")
        if v is not None and d.kind == "preview":
            self._check_driver_params(scen, d)
        if v is not None:
            check(v.preset in VEHICLES,
                  f"{src}: vehicle.preset must be one of {', '.join(VEHICLES)}, got {v.preset!r}")
            check(0.0 <= v.initial_speed_kph <= 250.0,
                  f"{src}: vehicle.initial_speed_kph must be in [0, 250] km/h, "
                  f"got {v.initial_speed_kph!r}")
        if tk is not None:
            check(tk.kind in _TRACK_KINDS,
                  f"{src}: track.kind must be one of {', '.join(_TRACK_KINDS)}, got {tk.kind!r}")
            check(tk.entry_m >= 10.0, f"{src}: track.entry_m must be >= 10 m, got {tk.entry_m!r}")
            check(tk.exit_m >= 15.0, f"{src}: track.exit_m must be >= 15 m, got {tk.exit_m!r}")
        check(0.0 < d.frequency_hz <= 10.0,
              f"{src}: driver.frequency_hz must be in (0, 10] Hz, got {d.frequency_hz!r}")
        check(abs(d.amplitude_deg) <= 1080.0,
              f"{src}: driver.amplitude_deg must be within ±1080 deg, got {d.amplitude_deg!r}")
        check(d.start_s >= 0.0, f"{src}: driver.start_s must be >= 0 s, got {d.start_s!r}")
        check(d.fade_in_s >= 0.0, f"{src}: driver.fade_in_s must be >= 0 s, got {d.fade_in_s!r}")
        if d.max_hand_torque_Nm is not None:
            check(0.0 < d.max_hand_torque_Nm <= 100.0,
                  f"{src}: driver.max_hand_torque_Nm must be in (0, 100] N·m, "
                  f"got {d.max_hand_torque_Nm!r}")
        p = scen.section("plant", PlantSpec)
        check(0.0 <= p.vehicle_speed_kph <= 250.0,
              f"{src}: plant.vehicle_speed_kph must be in [0, 250] km/h, "
              f"got {p.vehicle_speed_kph!r}")
        check(1 <= p.substeps <= 100,
              f"{src}: plant.substeps must be an integer in 1..100, got {p.substeps!r}")
        c = scen.criteria_as(EpsCriteria)
        check(0.0 < c.torque_tracking_rms_max <= 1.0,
              f"{src}: criteria.torque_tracking_rms_max must be in (0, 1], "
              f"got {c.torque_tracking_rms_max!r}")
        check(c.cone_hits_max >= 0, f"{src}: criteria.cone_hits_max must be >= 0")
        self._check_calibration(scen)

    @staticmethod
    def _check_driver_params(scen: Scenario, d: DriverSpec) -> None:
        """The preview driver's gains must make valid parameter sets (checked at load)."""

        base = CarParams()
        overrides = {k: val for k, val in (
            ("t_theta_s", d.t_theta_s), ("k_psi", d.k_psi), ("k_d", d.k_d_rad_m),
            ("preview_distance_m", d.preview_distance_m)) if val is not None}
        try:
            drv = dataclasses.replace(base.driver, **overrides)
            if d.speed_gain_Nm_s_m is not None:
                dataclasses.replace(base, driver=drv, speed_gain_Nm_s_m=d.speed_gain_Nm_s_m)
        except ValueError as e:
            raise ScenarioError(f"{scen.source}: [driver] {e}") from None

    def _check_calibration(self, scen: Scenario) -> None:
        """The calibration must load (a bad one is a configuration error)."""

        try:
            self.calibration(scen)
        except (CalibrationError, FileNotFoundError) as e:
            raise ScenarioError(f"{scen.source}: ecu.calibration: {e}") from None

    # -- adapters --------------------------------------------------------------
    def course(self, scen: Scenario) -> Any:
        """The ISO 3888-1 course of a scenario with a track (None without one)."""

        tk = scen.optional_section("track", TrackSpec)
        if tk is None:
            return None
        v = scen.optional_section("vehicle", VehicleSpec)
        return build_course(v.preset if v else "touran", tk.entry_m, tk.exit_m)

    def plant(self, scen: Scenario, dt_s: float, codec: Codec) -> EpsPlantAdapter:
        """The EPS plant adapter of a scenario."""

        d = scen.section("driver", DriverSpec)
        p = scen.section("plant", PlantSpec)
        v = scen.optional_section("vehicle", VehicleSpec)
        car = None
        if v is not None:
            course = self.course(scen)
            overrides = {k: val for k, val in (
                ("t_theta_s", d.t_theta_s), ("k_psi", d.k_psi), ("k_d", d.k_d_rad_m),
                ("preview_distance_m", d.preview_distance_m)) if val is not None}
            car = build_car(v.preset, v.initial_speed_kph, course,
                            target_speed_kph=d.target_speed_kph or 0.0,
                            driver_overrides=overrides, speed_gain_Nm_s_m=d.speed_gain_Nm_s_m)
        sine = SineReference(amplitude_deg=d.amplitude_deg, frequency_hz=d.frequency_hz,
                             start_s=d.start_s, fade_in_s=d.fade_in_s)
        plant = build_eps_plant(dt_s=dt_s, substeps=p.substeps,
                                max_hand_torque_Nm=d.max_hand_torque_Nm, car=car,
                                sine=None if car is not None else sine,
                                vehicle_speed_kph=p.vehicle_speed_kph)
        return EpsPlantAdapter(plant)

    def ecu(self, scen: Scenario, codec: Codec) -> EcuAdapter:
        """The EPS ECU (support map + FOC) with the scenario's calibration."""

        opts = scen.ecu_options_as(EpsEcuOptions)
        return EpsEcu(self.calibration(scen), codec, assist=opts.assist)

    def diagnosis(self, scen: Scenario) -> Diagnosis:
        """What the EPS ECU reports about faults (``ECU_Diag.DTC``, ``ECU_Status.EcuState``).

        Safe states: RAMP_DOWN (assist from the frozen last valid value falling to
        zero) and FAULT; run states: ASSIST and ASSIST_OFF. ROTOR_PLAUSIBILITY is
        latched for the drive; a stuck rotor speed is caught by it. A fault on the
        ECU's own command shows as INVERTER_FAULT (the inverter reports it).
        """

        def checks(prefix: str, range_name: str | None = None) -> dict[str, str]:
            return {"crc": f"{prefix}_CRC", "counter": f"{prefix}_COUNTER",
                    "timeout": f"{prefix}_TIMEOUT", "range": range_name or f"{prefix}_RANGE",
                    "repeated": f"{prefix}_REPEATED", "length": f"{prefix}_LENGTH"}

        return Diagnosis(
            dtc_message="ECU_Diag", dtc_signal="DTC",
            state_message="ECU_Status", state_signal="EcuState",
            dtc_bits={str(m.name): int(m) for m in Dtc},
            states={int(s): s.name for s in EcuState},
            safe_states=frozenset({int(EcuState.RAMP_DOWN), int(EcuState.FAULT)}),
            run_states=frozenset({int(EcuState.ASSIST), int(EcuState.ASSIST_OFF)}),
            latched=frozenset({"ROTOR_PLAUSIBILITY"}),
            inputs={"TAS_Torque": checks("TAS"), "INV_Rotor": checks("ROTOR"),
                    "VGW_Vehicle": checks("VEHICLE"),
                    "INV_Status": checks("INV_STATUS", "INVERTER_FAULT"),
                    # faults on the ECU's own command: the inverter reports its receiver's
                    # fault bits in INV_Status (timeout, CRC, counter), the ECU latches them
                    "ECU_MotorCmd": dict.fromkeys(("crc", "counter", "timeout", "repeated"),
                                                  "INVERTER_FAULT")},
            stuck={"INV_Rotor.RotorSpeed": "ROTOR_PLAUSIBILITY"},
            timeout_cycles=self.calibration(scen).diagnostics.timeout_cycles,
        )

    # -- evaluation ------------------------------------------------------------
    def evaluate(self, data: RunData, scen: Scenario, ctx: RunContext) -> Evaluation:
        """Torque tracking (or assist off), peak hand torque, cone hits."""
        c = scen.criteria_as(EpsCriteria)
        tr = data.truth
        cal = self.calibration(scen)
        windows = [(f.start_s, scen.duration_s if f.until_s is None else f.until_s)
                   for f in scen.faults]
        tracking = torque_tracking(data, ctx, fault_windows=windows)
        hand_peak = peak(tr, "hand_torque_Nm")
        lo, hi = cal.intended_hand_torque_Nm
        out: list[Criterion] = []
        if scen.ecu_options_as(EpsEcuOptions).assist:
            value = tracking["rms_error_of_peak"]
            out.append(Criterion(
                "torque_tracking", "RMS(air-gap torque − m*_E) / peak |m*_E| while assisting"
                + (" (outside the fault windows)" if windows else ""),
                value, c.torque_tracking_rms_max,
                value is not None and value <= c.torque_tracking_rms_max,
                note=tracking.get("note", "")))
        else:
            _, state = data.signal("ECU_Status", "EcuState")
            _, motor = data.signal("ECU_Status", "MotorTorqueRef")
            peak_ref = float(np.max(np.abs(motor))) if motor.size else 0.0
            out.append(Criterion(
                "assist_off", "the ECU reports ASSIST_OFF once the flux is built and commands "
                "no torque (max |m*_E|, N·m)", peak_ref, 0.0,
                bool((state == STATE_ASSIST_OFF).any() and peak_ref == 0.0
                     and not (state == STATE_ASSIST).any())))
        if c.hand_torque_in_calibration_range:
            out.append(Criterion(
                "hand_torque_peak",
                "peak |hand torque| within the calibration's intended range (N·m)",
                hand_peak, [lo, hi], hand_peak is not None and lo <= hand_peak <= hi))
        course_part: dict[str, Any] = {}
        if scen.optional_section("track", TrackSpec) is not None and tr.get("veh_x_m") is not None \
                and tr["veh_x_m"].size:
            course_part = self.course_metrics(scen, tr)
            out.append(Criterion(
                "cone_hits", "vehicle footprint outside a lane bound or over a cone (count)",
                course_part["cone_hits"], c.cone_hits_max,
                course_part["cone_hits"] <= c.cone_hits_max))
        metrics = {
            "torque_tracking": tracking,
            "hand_torque_peak_Nm": hand_peak,
            "hand_torque_intended_Nm": [lo, hi],
            "air_gap_torque_peak_Nm": peak(tr, "air_gap_torque_Nm"),
            "rack_position_peak_m": peak(tr, "rack_position_m"),
            **_vehicle_metrics(tr),
            **course_part,
        }
        return Evaluation(out, metrics)

    def course_metrics(self, scen: Scenario, tr: dict[str, np.ndarray]) -> dict[str, Any]:
        """Cone hits and the lane clearance of the driven path (scenarios with a track).

        ``lane_clearance_m``: how much wider (each side, to 1 cm) the footprint could
        have been without touching a bound or a cone; negative figures are not
        searched (then 0 with hits > 0).
        """

        v = scen.optional_section("vehicle", VehicleSpec)
        preset = v.preset if v is not None else "touran"
        veh = VEHICLES[preset]
        ahead = FOOTPRINT_CENTRE_AHEAD_OF_CG_M[preset]
        course = self.course(scen)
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

    # -- report ----------------------------------------------------------------
    def panels(self, scen: Scenario) -> Sequence[Panel]:
        """Standstill: angles, hand torque, M*_E, m*_E vs m_E, currents, speed and flux.

        With a track: the driven path over the course first, and a_y / yaw rate.
        """
        common: list[Panel] = [
            FnPanel("hand torque M_H (N·m)", _hand_torque),
            FnPanel("support torque M*_E at the pinion (N·m)", _support),
            FnPanel("rotor torque: m*_E (ECU) and m_E (air gap, plant) (N·m)", _torques),
            FnPanel("stator currents (A)", _currents),
            FnPanel("rotor speed (rad/s) and rotor flux (mWb)", _speed_flux),
        ]
        if scen.optional_section("track", TrackSpec) is not None:
            course = self.course(scen)
            v = scen.optional_section("vehicle", VehicleSpec)
            preset = v.preset if v is not None else "touran"
            return [
                FnPanel("path over the ISO 3888-1 course (m)",
                        lambda ax, d, s: _course(ax, d, s, course, preset),
                        height=1.6, time_axis=False),
                *common,
                FnPanel("lateral acceleration (m/s²) and yaw rate (10 deg/s)", _vehicle),
            ]
        return [FnPanel("steering wheel (deg) and rack position (mm)", _angles), *common]


EPS = EpsSystem()
"""The ``eps`` system object (registered as ``"eps"``)."""


# ------------------------------------------------------------------ analysis


def peak(truth: Mapping[str, np.ndarray], column: str) -> float | None:
    """max |column| of the plant truth (None when absent or empty)."""
    values = truth.get(column)
    if values is None or values.size == 0:
        return None
    return float(np.max(np.abs(values)))


def torque_tracking(
    data: RunData, ctx: RunContext, fault_windows: Sequence[tuple[float, float]] = ()
) -> dict[str, Any]:
    """RMS torque-tracking error over the assisted phase.

    For every ``ECU_Status`` sample taken while the ECU is in ASSIST, the plant's
    true air-gap torque is compared with the m*_E of that sample where that
    command is realised: two ticks later in lockstep (the command computed at
    tick k is applied over tick k+1, so its torque stands at the end of that
    tick) and 1.5 ticks after the status frame was received in realtime.

    Samples inside a fault window (``fault_windows``: simulated start and end, s,
    of each ``[[faults]]`` entry) are not counted: what a fault does to the torque
    until the ECU detects it is judged by that fault's own criterion (its DTC and
    safe state within N cycles), not by the tracking of the fault-free assist.
    """

    tr = data.truth
    st_t, state = data.signal("ECU_Status", "EcuState")
    _, motor = data.signal("ECU_Status", "MotorTorqueRef")
    mask = state == STATE_ASSIST
    if fault_windows and tr and "t_s" in tr and st_t.size:
        sim = st_t if ctx.mode is Mode.LOCKSTEP else np.interp(
            st_t, tr["wall_time_s"], tr["t_s"])
        for lo, hi in fault_windows:
            mask = mask & ~((sim >= lo) & (sim <= hi))
    if not tr or "air_gap_torque_Nm" not in tr or not mask.any():
        return no_tracking("no ECU_Status sample in ASSIST"
                           + (" outside the fault windows" if fault_windows else ""))
    dt = ctx.dt_s
    if ctx.mode is Mode.LOCKSTEP:
        t_eval = st_t[mask] + 2.0 * dt
        t_truth = tr["t_s"]
    else:
        t_eval = st_t[mask] + 1.5 * dt / ctx.pace
        t_truth = tr["wall_time_s"]
    return torque_tracking_error(t_eval, motor[mask], t_truth, tr["air_gap_torque_Nm"])


def _vehicle_metrics(tr: Mapping[str, np.ndarray]) -> dict[str, Any]:
    vx = tr.get("veh_vx_m_s")
    if vx is None or not np.any(vx):
        return {}
    swa = peak(tr, "steering_wheel_angle_rad")
    return {
        "lateral_accel_peak_m_s2": peak(tr, "lateral_accel_m_s2"),
        "yaw_rate_peak_rad_s": peak(tr, "yaw_rate_rad_s"),
        "steering_wheel_angle_peak_deg": None if swa is None else math.degrees(swa),
        "speed_min_kph": float(np.min(vx)) * 3.6,
        "speed_max_kph": float(np.max(vx)) * 3.6,
        "rack_force_road_peak_N": peak(tr, "road_force_N"),
    }


# ------------------------------------------------------------------ panels


def _status(data: RunData, signal: str) -> tuple[np.ndarray, np.ndarray]:
    t, v = data.signal("ECU_Status", signal)
    return data.sim_time(t), v


def _angles(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    tr = data.truth
    t = tr["t_s"]
    ax.plot(t, np.degrees(tr["steering_wheel_ref_rad"]), "k--", lw=0.8, label="θ_sw reference")
    ax.plot(t, np.degrees(tr["steering_wheel_angle_rad"]), lw=1.0, label="θ_sw")
    ax.set_ylabel("deg")
    ax2 = ax.twinx()
    ax2.plot(t, tr["rack_position_m"] * 1e3, color="tab:green", lw=1.0, label="rack x")
    ax2.set_ylabel("mm", color="tab:green")
    ax.legend(loc="upper left", fontsize=8)
    ax2.legend(loc="upper right", fontsize=8)


def _hand_torque(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    tr = data.truth
    ax.plot(tr["t_s"], tr["hand_torque_Nm"], lw=1.0, label="M_H (torsion bar)")
    m = summary.get("metrics", {})
    lo, hi = m.get("hand_torque_intended_Nm", [None, None])
    if lo is not None and hi is not None:
        for y in (lo, hi, -lo, -hi):
            ax.axhline(y, color="grey", lw=0.6, ls=":")
    both = m.get("hand_torque_peak_both_Nm")
    if both:
        ax.set_title("peak |M_H|: " + ", ".join(f"{k} {v:.2f} N·m" for k, v in both.items()),
                     fontsize=9)
    ax.legend(loc="upper left", fontsize=8)


def _support(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    t, v = _status(data, "SupportTorqueRef")
    ax.plot(t, v, lw=1.0, label="M*_E")
    tr = data.truth
    if "road_force_N" in tr and np.any(tr["road_force_N"]):
        ax.plot(tr["t_s"], tr["road_force_N"] * 7.1e-3, lw=0.8, ls="--",
                label="road load at the pinion")
    ax.legend(loc="upper left", fontsize=8)


def _torques(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    t, v = _status(data, "MotorTorqueRef")
    tr = data.truth
    ax.plot(t, v, lw=1.6, color="tab:orange", label="m*_E (ECU reference)")
    ax.plot(tr["t_s"], tr["air_gap_torque_Nm"], lw=0.8, color="tab:blue",
            label="m_E (air gap, plant)")
    tt = summary.get("metrics", {}).get("torque_tracking", {})
    if tt.get("samples") and tt.get("rms_error_of_peak") is not None:
        ax.set_title(
            f"tracking: RMS error {tt['rms_error_Nm'] * 1e3:.1f} mN·m = "
            f"{tt['rms_error_of_peak'] * 100:.2f} % of peak {tt['peak_ref_Nm']:.2f} N·m",
            fontsize=9)
    ax.legend(loc="upper left", fontsize=8)


def _currents(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    tr = data.truth
    t = tr["t_s"]
    ax.plot(t, tr["i_ds_A"], lw=1.0, label="i_ds")
    ax.plot(t, tr["ids_ref_A"], "--", lw=0.8, label="i*_ds")
    ax.plot(t, tr["i_qs_A"], lw=1.0, label="i_qs")
    ax.plot(t, tr["iqs_ref_A"], "--", lw=0.8, label="i*_qs")
    ax.legend(loc="upper left", fontsize=8, ncol=4)


def _speed_flux(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    tr = data.truth
    t = tr["t_s"]
    ax.plot(t, tr["rotor_speed_rad_s"], lw=1.0, label="ω_rm")
    ax2 = ax.twinx()
    ax2.plot(t, tr["rotor_flux_Wb"] * 1e3, color="tab:red", lw=1.0, label="|Ψ_r|")
    ax.legend(loc="upper left", fontsize=8)
    ax2.legend(loc="upper right", fontsize=8)


def _vehicle(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    tr = data.truth
    t = tr["t_s"]
    ax.plot(t, tr["lateral_accel_m_s2"], lw=1.0, label="a_y (m/s²)")
    ax.plot(t, np.degrees(tr["yaw_rate_rad_s"]) / 10.0, lw=1.0, label="yaw rate (10 deg/s)")
    ax.legend(loc="upper left", fontsize=8)


def _course(ax: Axes, data: RunData, summary: Mapping[str, Any], course: Any,
            preset: str) -> None:
    from matplotlib.patches import Polygon  # heavy: only when a report is drawn

    tr = data.truth
    veh = VEHICLES[preset]
    ahead = FOOTPRINT_CENTRE_AHEAD_OF_CG_M[preset]
    for sec in course.sections:
        for yb in (sec.y_right_m, sec.y_left_m):
            ax.plot([sec.x_start_m, sec.x_end_m], [yb, yb], color="tab:red", lw=1.2)
    cones = course.cone_array()
    ax.plot(cones[:, 0], cones[:, 1], "^", color="tab:orange", ms=4, label="cones")
    x, y, psi = tr["veh_x_m"], tr["veh_y_m"], tr["veh_psi_rad"]
    ax.plot(x, y, color="tab:blue", lw=1.0, label="CG path")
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
    m = summary.get("metrics", {})
    ax.set_title(f"path over the course — cone hits {m.get('cone_hits', '?')}, clearance "
                 f"{m.get('lane_clearance_m', 0) or 0:.2f} m", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.legend(loc="upper left", fontsize=8)

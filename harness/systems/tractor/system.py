"""System ``tractor``: electro-hydraulic autosteering of a tractor (paper 002).

Qiu, Zhang, Reid & Wu (ASAE paper 993076, 1999): a dual-coil PWM proportional valve,
its spool and orifices, two single-rod cylinders and the spatial steering
linkage, read back by a wheel-angle potentiometer; the autosteer ECU closes the
Ackermann-angle loop with PWM duties (PI on a filtered Smith predictor with
dead-zone and asymmetry compensation). The plant process also plays the
guidance (SIL) node that sends the set-points.

Scenario tables: ``[tractor]`` (model, ground speed, wheel load) and
``[guidance]`` (open-loop steps of the field tests, or closed-loop set-points
and a sine). Criteria: for open-loop steps the Ackermann rate against the
paper's linearised model (Fig. 7) driven by the same applied input; for
closed loop the settling time, overshoot and sine tracking error.

Open-loop steps: the reference is the linearised model driven by **the input
voltage the plant actually received** (``input_voltage_V`` of the plant truth,
after the ECU's test mode, the bus and the command hold), so the comparison is
about the plant, not about transport delays: RMS(rate − reference) as a
fraction of the reference's steady rate (from the step to the end of the run),
and the relative error of the steady rate (mean over the last 20 % of the step).
Closed loop: per set-point step the 2 % settling time (band max(2 % of the
step, 0.2°)) and the overshoot; for the sine the RMS of angle − set-point after
half a period.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from steer_sil.ecu.autosteer import AutosteerState
from steer_sil.ecu.autosteer_calibration import load_tractor_calibration
from steer_sil.ecu.calibration import CalibrationError
from steer_sil.harness.can.frames import saturating
from steer_sil.harness.faults.inject import Diagnosis
from steer_sil.harness.run.report import FnPanel
from steer_sil.harness.scenario.model import Scenario, ScenarioError, check
from steer_sil.harness.systems.base import Criterion, EcuAdapter, Evaluation, Panel, Section
from steer_sil.harness.systems.tractor.ecu import AutosteerEcu
from steer_sil.harness.systems.tractor.frames import TRACTOR_FRAMES
from steer_sil.harness.systems.tractor.plant import TractorPlantAdapter
from steer_sil.plant.tractor_linear import LinearEhModel

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from steer_sil.harness.can.codec import Codec
    from steer_sil.harness.run.analysis import RunContext, RunData

__all__ = [
    "TRACTOR",
    "GuidanceSpec",
    "TractorCriteria",
    "TractorSpec",
    "TractorSystem",
    "linear_reference_rate",
]


@dataclass(frozen=True, slots=True)
class TractorSpec:
    """``[tractor]``: the tractor plant; required.

    Attributes
    ----------
    model : str
        ``"nonlinear"`` (PWM, coil, spool, orifices, cylinders, linkage) or
        ``"linear"`` (the paper's Fig. 7 model).
    ground_speed_kph : float
        Field speed, km/h, in [0, 60].
    load : str
        The wheel–ground load law of :mod:`steer_sil.plant.tractor`: ``"none"``
        or ``"field"``.
    load_scale : float
        A factor on that load, in [0, 10].
    """

    model: str = "nonlinear"
    ground_speed_kph: float = 0.0
    load: str = "none"
    load_scale: float = 1.0


@dataclass(frozen=True, slots=True)
class GuidanceSpec:
    """``[guidance]``: what the SIL/guidance node sends to the ECU (``GUI_SetPoint``); required.

    ``kind = "open-loop-step"``: until ``start_s`` closed loop to
    ``preposition_deg`` (the wheels are brought to the start angle), then
    open-loop test mode with the input voltage ``voltage_V`` (u > 0 steers
    left), as in the paper's field tests (Figs 8–11).

    ``kind = "set-points"``: closed loop; ``set_points`` is a list of
    ``[t_s, angle_deg]`` steps (held until the next), and an optional
    sine ``sine_amplitude_deg``·sin(2π·``sine_frequency_hz``·(t − ``sine_start_s``))
    from ``sine_start_s`` on (added to the last step's value).

    Attributes
    ----------
    kind : str
        ``"open-loop-step"`` or ``"set-points"``.
    voltage_V : float
        Open-loop step: the test input voltage u, V, in [−10, 10] (u > 0 steers left).
    start_s : float
        Open-loop step: time of the step, s, inside the run [0, duration_s).
    preposition_deg : float
        Open-loop step: angle the wheels are brought to before the step, deg,
        within ±19.
    set_points : list of [float, float]
        Set-points: ``[t_s, angle_deg]`` pairs, times increasing inside the run,
        angles within ±19 deg (the field tests' range); with ``kind =
        "set-points"`` this or a sine is needed.
    sine_start_s : float or None
        Set-points: start of the added sine, s (not set: no sine).
    sine_amplitude_deg : float
        Set-points: amplitude of the sine, deg, within ±19.
    sine_frequency_hz : float
        Set-points: frequency of the sine, Hz, in (0, 2].
    """

    kind: str = "open-loop-step"
    voltage_V: float = 0.0
    start_s: float = 0.5
    preposition_deg: float = 0.0
    set_points: list[list[float]] = field(default_factory=list)
    sine_start_s: float | None = None
    sine_amplitude_deg: float = 0.0
    sine_frequency_hz: float = 0.1

    def at(self, t: float) -> tuple[int, float, float]:
        """``(mode, target_angle_deg, test_voltage_V)`` the guidance node sends at ``t`` (s).

        Modes as in ``GUI_SetPoint.GuidanceMode``: 0 OFF, 1 CLOSED_LOOP,
        2 OPEN_LOOP_TEST.

        >>> GuidanceSpec(kind="open-loop-step", voltage_V=4.0, start_s=1.0).at(1.5)
        (2, 0.0, 4.0)
        """
        if self.kind == "open-loop-step":
            if t < self.start_s:
                return (1, self.preposition_deg, 0.0)
            return (2, 0.0, self.voltage_V)
        angle = 0.0
        for t_sp, a in self.set_points:
            if t >= t_sp:
                angle = float(a)
        if self.sine_start_s is not None and t >= self.sine_start_s:
            angle += self.sine_amplitude_deg * math.sin(
                2.0 * math.pi * self.sine_frequency_hz * (t - self.sine_start_s))
        return (1, angle, 0.0)


@dataclass(frozen=True, slots=True)
class TractorCriteria:
    """The tractor's own ``[criteria]`` keys.

    Attributes
    ----------
    step_rate_rms_max : float
        Open-loop steps: RMS(rate − linear-model rate) as a fraction of the
        linear model's steady rate.
    step_steady_rate_max : float
        Open-loop steps: relative error of the steady rate.
    settling_time_max_s, overshoot_max_deg : float
        Set-point steps: 2 % (or 0.2°) settling time (s) and overshoot (deg).
    tracking_rms_max_deg : float
        Sine tracking: RMS(angle − set-point), deg.
    """

    step_rate_rms_max: float = 0.10
    step_steady_rate_max: float = 0.05
    settling_time_max_s: float = 1.5
    overshoot_max_deg: float = 1.0
    tracking_rms_max_deg: float = 1.0


class TractorSystem:
    """The ``tractor`` system (see the module docstring)."""

    name = "tractor"
    description = "electro-hydraulic tractor autosteering, PWM valve control (paper 002)"
    dbc = "tractor"
    # the sensors, the gateway and the ECU clip what they send at the DBC ranges
    frames = saturating(TRACTOR_FRAMES, ("WAS_Angle", "TGW_Vehicle", "AS_ValveCmd",
                                         "AS_Status", "AS_Diag"))
    plant_nodes = ("WAS", "VLV", "TGW", "SIL")
    ecu_nodes = ("AS_ECU",)
    command_message = "AS_ValveCmd"
    status_message = "AS_Status"
    row_message = "WAS_Angle"
    sections: Sequence[Section] = (
        Section("tractor", TractorSpec, optional=True,
                description="the plant: model, ground speed, wheel load"),
        Section("guidance", GuidanceSpec, optional=True,
                description="what the guidance node sends: open-loop steps or set-points"),
    )
    ecu_options: type | None = None
    criteria: type = TractorCriteria
    bench_scenario = "tractor-track"
    default_calibration = "tractor"

    def calibrations(self) -> Mapping[str, str]:
        """Bundled tractor calibrations."""
        return {"tractor": "autosteer ECU calibration (paper 002)"}

    def load_calibration(self, name_or_path: str) -> object:
        """Load an autosteer calibration strictly."""

        return load_tractor_calibration(name_or_path)

    def check(self, scen: Scenario) -> None:
        """Cross-key checks of a tractor scenario."""
        src = scen.source
        tr = scen.optional_section("tractor", TractorSpec)
        g = scen.optional_section("guidance", GuidanceSpec)
        check(tr is not None, f'{src}: system "tractor" needs a [tractor] table')
        check(g is not None, f'{src}: system "tractor" needs a [guidance] table')
        assert tr is not None and g is not None
        check(tr.model in ("nonlinear", "linear"),
              f'{src}: tractor.model must be "nonlinear" or "linear", got {tr.model!r}')
        check(0.0 <= tr.ground_speed_kph <= 60.0,
              f"{src}: tractor.ground_speed_kph must be in [0, 60] km/h, "
              f"got {tr.ground_speed_kph!r}")
        check(tr.load in ("none", "field"),
              f'{src}: tractor.load must be "none" or "field", got {tr.load!r}')
        check(0.0 <= tr.load_scale <= 10.0,
              f"{src}: tractor.load_scale must be in [0, 10], got {tr.load_scale!r}")
        check(g.kind in ("open-loop-step", "set-points"),
              f'{src}: guidance.kind must be "open-loop-step" or "set-points", got {g.kind!r}')
        check(-10.0 <= g.voltage_V <= 10.0,
              f"{src}: guidance.voltage_V must be in [-10, 10] V, got {g.voltage_V!r}")
        check(0.0 <= g.start_s < scen.duration_s,
              f"{src}: guidance.start_s must be inside the run [0, {scen.duration_s:g}) s, "
              f"got {g.start_s!r}")
        check(abs(g.preposition_deg) <= 19.0,
              f"{src}: guidance.preposition_deg must be within ±19 deg, "
              f"got {g.preposition_deg!r}")
        prev = -1.0
        for i, sp in enumerate(g.set_points):
            ok = (isinstance(sp, list) and len(sp) == 2
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in sp))
            check(ok, f"{src}: guidance.set_points[{i}] must be [t_s, angle_deg], got {sp!r}")
            t, a = float(sp[0]), float(sp[1])
            check(t > prev and 0.0 <= t < scen.duration_s,
                  f"{src}: guidance.set_points[{i}] time must increase inside the run, "
                  f"got {t!r}")
            check(abs(a) <= 19.0,
                  f"{src}: guidance.set_points[{i}] angle must be within ±19 deg "
                  f"(field tests), got {a!r}")
            prev = t
        check(g.kind != "set-points" or bool(g.set_points) or g.sine_start_s is not None,
              f'{src}: guidance.kind = "set-points" needs set_points or a sine')
        check(abs(g.sine_amplitude_deg) <= 19.0 and 0.0 < g.sine_frequency_hz <= 2.0,
              f"{src}: guidance sine must have |amplitude| <= 19 deg and frequency in "
              "(0, 2] Hz")

        try:
            self.load_calibration(scen.ecu.calibration or self.default_calibration)
        except (CalibrationError, FileNotFoundError) as e:
            raise ScenarioError(f"{src}: ecu.calibration: {e}") from None

    def plant(self, scen: Scenario, dt_s: float, codec: Codec) -> TractorPlantAdapter:
        """The tractor plant adapter (also the guidance node)."""

        spec = scen.section("tractor", TractorSpec)
        g = scen.section("guidance", GuidanceSpec)
        return TractorPlantAdapter(spec.model, spec.ground_speed_kph, spec.load,
                                   spec.load_scale, g.at, dt_s)

    def ecu(self, scen: Scenario, codec: Codec) -> EcuAdapter:
        """The autosteer ECU with the scenario's calibration."""

        cal = load_tractor_calibration(scen.ecu.calibration or self.default_calibration)
        return AutosteerEcu(cal, codec)

    def diagnosis(self, scen: Scenario) -> Diagnosis:
        """What the autosteer ECU reports about faults (``AS_Diag.AsDtc``, ``AS_Status.AsState``).

        The DTC names are those of :class:`~steer_sil.ecu.autosteer_calibration.AsDtc`
        with the bit numbers of the calibration's ``[dtc_bits]``. Safe state:
        SAFE_STATE. No run states: after a fault the ECU stays in SAFE_STATE until
        the operator switches guidance off (GUI_SetPoint mode 0), so the recovery
        is the DTC word clearing. TGW_Vehicle faults are reported only (the
        ground speed is not used by the loop): no safe state.
        """

        bits = load_tractor_calibration(scen.ecu.calibration or self.default_calibration).dtc_bits

        def checks(prefix: str, range_name: str) -> dict[str, str]:
            return {"crc": f"{prefix}_CRC", "counter": f"{prefix}_COUNTER",
                    "timeout": f"{prefix}_TIMEOUT", "range": range_name,
                    "repeated": f"{prefix}_REPEATED", "length": f"{prefix}_LENGTH"}

        return Diagnosis(
            dtc_message="AS_Diag", dtc_signal="AsDtc",
            state_message="AS_Status", state_signal="AsState",
            dtc_bits={f.name.upper(): bits.mask(f.name) for f in fields(bits)},
            states={int(s): s.name for s in AutosteerState},
            safe_states=frozenset({int(AutosteerState.SAFE_STATE)}),
            inputs={"WAS_Angle": checks("WAS", "WAS_VOLTS_HIGH"),
                    "GUI_SetPoint": checks("SET_POINT", "SET_POINT_RANGE"),
                    "TGW_Vehicle": checks("VEHICLE", "VEHICLE_RANGE")},
            stuck={"WAS_Angle.PotVoltage": "WAS_STUCK"},
            report_only=frozenset({"TGW_Vehicle"}),
            timeout_cycles=load_tractor_calibration(
                scen.ecu.calibration or self.default_calibration).diagnostics.timeout_cycles,
        )

    def evaluate(self, data: RunData, scen: Scenario, ctx: RunContext) -> Evaluation:
        """Open-loop step rates, or set-point settling, overshoot and sine tracking."""
        c = scen.criteria_as(TractorCriteria)
        g = scen.section("guidance", GuidanceSpec)
        tr = data.truth
        out: list[Criterion] = []
        metrics: dict[str, Any] = {}
        if not tr or "ackermann_deg" not in tr:
            out.append(Criterion("plant_truth", "plant truth present", None, None, False,
                                 note="plant_truth.csv is missing or empty"))
            return Evaluation(out, metrics)
        metrics["ackermann_peak_deg"] = float(np.max(np.abs(tr["ackermann_deg"])))
        if g.kind == "open-loop-step":
            sm = step_metrics(tr, g, ctx.dt_s)
            metrics["step"] = {k: v for k, v in sm.items() if k != "reference_rate"}
            ok = sm.get("samples", 0) > 0
            rms, steady = sm.get("rate_rms_error_of_steady"), sm.get("steady_rate_error")
            out.append(Criterion(
                "step_rate_rms", "RMS(Ackermann rate − linear model) / linear steady rate",
                rms, c.step_rate_rms_max, bool(ok and rms is not None
                                               and rms <= c.step_rate_rms_max)))
            out.append(Criterion(
                "step_steady_rate",
                "relative error of the steady Ackermann rate vs the linear model",
                steady, c.step_steady_rate_max,
                bool(ok and steady is not None and steady <= c.step_steady_rate_max)))
        else:
            tm = tracking_metrics(tr, g)
            metrics["tracking"] = {"steps": tm["steps"], "sine": tm["sine"]}
            if tm["steps"]:
                settles = [s["settling_time_s"] for s in tm["steps"]]
                worst_settle = None if any(s is None for s in settles) else max(settles)
                worst_over = max(s["overshoot_deg"] for s in tm["steps"])
                out.append(Criterion(
                    "settling_time",
                    "worst 2 % (≥ 0.2°) settling time over the set-point steps (s)",
                    worst_settle, c.settling_time_max_s,
                    worst_settle is not None and worst_settle <= c.settling_time_max_s,
                    note="" if worst_settle is not None else "a step never settled"))
                out.append(Criterion(
                    "overshoot", "worst overshoot over the set-point steps (deg)",
                    worst_over, c.overshoot_max_deg, worst_over <= c.overshoot_max_deg))
            if tm["sine"]:
                rms = tm["sine"]["rms_error_deg"]
                out.append(Criterion(
                    "sine_tracking_rms",
                    "RMS(angle − set-point) over the sine after half a period (deg)",
                    rms, c.tracking_rms_max_deg, rms <= c.tracking_rms_max_deg))
        return Evaluation(out, metrics)

    def panels(self, scen: Scenario) -> Sequence[Panel]:
        """Steps: rate vs the linear model, angle, input; tracking: angle, duties, spool, p."""
        g = scen.section("guidance", GuidanceSpec)
        if g.kind == "open-loop-step":
            return [
                FnPanel("Ackermann rate (deg/s): nonlinear plant and the linearised model "
                        "(Fig. 7), same input", lambda ax, d, s: _step_rate(ax, d, s, g)),
                FnPanel("Ackermann angle (deg)", _angle),
                FnPanel("applied input u (V) and coil duties (×10 %)", _inputs),
            ]
        return [
            FnPanel("set-point and Ackermann angle (deg)", lambda ax, d, s: _tracking(ax, d, s, g)),
            FnPanel("coil duties (%)", _duties),
            FnPanel("spool position (mm)", _spool),
            FnPanel("pressures (bar)", _pressures),
        ]


TRACTOR = TractorSystem()
"""The ``tractor`` system object (registered as ``"tractor"``)."""


# ------------------------------------------------------------------ analysis


def linear_reference_rate(u_V: np.ndarray, dt_s: float) -> np.ndarray:
    """Ackermann rate (deg/s) of the Fig. 7 model for the input sequence ``u_V``."""

    model = LinearEhModel(dt_s=dt_s)
    out = np.empty_like(u_V)
    for i, u in enumerate(u_V):
        out[i] = model.rate_deg_s
        model.step(float(u))
    return out


def step_metrics(tr: Mapping[str, np.ndarray], g: GuidanceSpec, dt_s: float) -> dict[str, Any]:
    """Open-loop step figures against the linearised model (see the module docstring)."""
    t = tr["t_s"]
    i0 = int(np.searchsorted(t, g.start_s))
    if i0 >= t.size - 10:
        return {"samples": 0}
    u = tr["input_voltage_V"][i0:]
    rate = tr["ackermann_rate_deg_s"][i0:]
    ref = linear_reference_rate(u, dt_s)  # the Fig. 7 model from rest at the switch
    n = u.size
    tail = slice(n - max(1, n // 5), n)
    steady_ref = float(np.mean(ref[tail]))
    steady = float(np.mean(rate[tail]))
    rms = float(np.sqrt(np.mean((rate - ref) ** 2)))
    return {
        "samples": n,
        "step_applied_at_s": float(t[i0]),
        "start_angle_deg": float(tr["ackermann_deg"][i0]),
        "input_voltage_V": float(u[-1]),
        "steady_rate_deg_s": steady,
        "steady_rate_linear_deg_s": steady_ref,
        "rate_rms_error_deg_s": rms,
        "rate_rms_error_of_steady": rms / abs(steady_ref) if steady_ref else None,
        "steady_rate_error": abs(steady - steady_ref) / abs(steady_ref) if steady_ref else None,
        "angle_end_deg": float(tr["ackermann_deg"][-1]),
        "reference_rate": ref,
    }


def tracking_metrics(tr: Mapping[str, np.ndarray], g: GuidanceSpec) -> dict[str, Any]:
    """Set-point step settling/overshoot and sine tracking (see the module docstring).

    A step that never settles inside its window has ``settling_time_s = None``.
    """
    t = tr["t_s"]
    ang = tr["ackermann_deg"]
    sp = np.array([g.at(float(v))[1] for v in t])
    steps: list[dict[str, Any]] = []
    bounds = [float(p[0]) for p in g.set_points]
    ends = [*bounds[1:], g.sine_start_s if g.sine_start_s is not None else float(t[-1])]
    ends = ends[:len(bounds)]  # a sine without set-points has no step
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
        settle: float | None = (float(tt[outside[-1]] - t0 + (tt[1] - tt[0]))
                                if outside.size else 0.0)
        if outside.size and outside[-1] == yy.size - 1:
            settle = None  # never settled inside the window
        over = float(np.max((yy - a) * math.copysign(1.0, size))) if size else 0.0
        steps.append({"t_s": float(t0), "from_deg": prev, "to_deg": a,
                      "settling_time_s": settle, "overshoot_deg": max(0.0, over),
                      "band_deg": band})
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


# ------------------------------------------------------------------ panels


def _step_rate(ax: Axes, data: RunData, summary: Mapping[str, Any], g: GuidanceSpec) -> None:
    tr = data.truth
    t = tr["t_s"]
    dt = float(t[1] - t[0]) if t.size > 1 else 1e-3
    i0 = int(np.searchsorted(t, g.start_s))
    ax.plot(t[i0:], tr["ackermann_rate_deg_s"][i0:], lw=1.4, label="nonlinear plant")
    ax.plot(t[i0:], linear_reference_rate(tr["input_voltage_V"][i0:], dt), "--", lw=1.2,
            label="linearised model (Fig. 7), same input")
    st = summary.get("metrics", {}).get("step", {})
    if st.get("rate_rms_error_of_steady") is not None:
        ax.set_title(
            f"RMS error {100 * st['rate_rms_error_of_steady']:.1f} % of steady, steady rate "
            f"{st['steady_rate_deg_s']:.2f} vs {st['steady_rate_linear_deg_s']:.2f} deg/s",
            fontsize=9)
    ax.legend(fontsize=8)


def _angle(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    tr = data.truth
    ax.plot(tr["t_s"], tr["ackermann_deg"], lw=1.2)


def _inputs(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    tr = data.truth
    t = tr["t_s"]
    ax.plot(t, tr["input_voltage_V"], lw=1.2, label="applied input u (V)")
    ax.plot(t, 10 * tr.get("duty_a", np.zeros_like(t)), lw=0.8, label="coil A duty (×10 %)")
    ax.plot(t, 10 * tr.get("duty_b", np.zeros_like(t)), lw=0.8, label="coil B duty (×10 %)")
    ax.legend(fontsize=8)


def _tracking(ax: Axes, data: RunData, summary: Mapping[str, Any], g: GuidanceSpec) -> None:
    tr = data.truth
    t = tr["t_s"]
    ax.plot(t, [g.at(float(v))[1] for v in t], "k--", lw=1.0, label="set-point")
    ax.plot(t, tr["ackermann_deg"], lw=1.2, label="Ackermann angle")
    tm = summary.get("metrics", {}).get("tracking", {})
    if tm.get("sine"):
        ax.set_title(f"sine RMS error {tm['sine']['rms_error_deg']:.2f} deg", fontsize=9)
    ax.legend(fontsize=8)


def _duties(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    tr = data.truth
    t = tr["t_s"]
    ax.plot(t, 100 * tr.get("duty_a", np.zeros_like(t)), lw=0.8, label="coil A (right)")
    ax.plot(t, 100 * tr.get("duty_b", np.zeros_like(t)), lw=0.8, label="coil B (left)")
    ax.legend(fontsize=8)


def _spool(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    tr = data.truth
    if "spool_mm" in tr:
        ax.plot(tr["t_s"], tr["spool_mm"], lw=1.0, label="spool position")
        ax.legend(fontsize=8)


def _pressures(ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
    tr = data.truth
    for col in (k for k in tr if k.startswith("p_") and k.endswith("_bar")):
        ax.plot(tr["t_s"], tr[col], lw=0.8, label=col)
    ax.legend(fontsize=8, ncol=2)

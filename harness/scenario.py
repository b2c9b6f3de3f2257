"""Scenario files: TOML, bundled by name or given as a path; strict loading.

A scenario names the system, the manoeuvre, the plant and ECU options, fault
injections and the pass criteria. Every table maps onto a frozen dataclass and
keys are passed as keyword arguments, so a misspelt key is an error, never
silently ignored. All errors are :class:`ScenarioError` with one line naming
the file, the key and what was expected.

Example (``eps-standstill-sine``)::

    [scenario]
    name = "eps-standstill-sine"
    system = "eps"
    duration_s = 10.0

    [driver]
    kind = "sine"
    amplitude_deg = 180.0
    frequency_hz = 0.25
    start_s = 0.5

    [criteria]
    torque_tracking_rms_max = 0.03
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[import-not-found, unused-ignore]

__all__ = [
    "CompareSpec",
    "Criteria",
    "DriverSpec",
    "EbusSpec",
    "EcuSpec",
    "FaultSpec",
    "GuidanceSpec",
    "PlantSpec",
    "Scenario",
    "ScenarioError",
    "TrackSpec",
    "TractorSpec",
    "VehicleSpec",
    "bundled_scenarios",
    "load_scenario",
]


class ScenarioError(ValueError):
    """A scenario file is missing, malformed, or has a bad key or value."""


@dataclass(frozen=True, slots=True)
class DriverSpec:
    """The driver.

    ``kind = "sine"``: the hand tracks θ_ref = amplitude·sin(2π·f·(t − start))
    after ``start_s`` with an optional raised-cosine fade-in (standstill
    steering, paper 000 §4).

    ``kind = "preview"``: paper 000's driver model, eqs 3–6: a preview trace
    controller follows the track's target trace and sets the steering-wheel
    angle the hand tracks; a P speed controller (k_A, N·m per m/s) holds
    ``target_speed_kph``. Gains left out take the defaults of
    :class:`plant.driver.PreviewDriverParams`.

    ``max_hand_torque_Nm`` (both kinds): the most torque the driver's hand puts
    on the rim (default :data:`plant.driver.DEFAULT_HAND`, 15 N·m).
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
    """The vehicle (absent: the car is parked and only steers).

    ``preset``: a vehicle of :mod:`plant.vehicle` (``"touran"``);
    ``initial_speed_kph``: speed at t = 0 (the run starts on the move).
    """

    preset: str = "touran"
    initial_speed_kph: float = 0.0


@dataclass(frozen=True, slots=True)
class TrackSpec:
    """The course: ``kind = "iso3888-1"`` (double lane change, REFERENCE.md).

    ``entry_m``: straight before lane A; ``exit_m``: run-out after lane C.
    """

    kind: str = "iso3888-1"
    entry_m: float = 60.0
    exit_m: float = 40.0


@dataclass(frozen=True, slots=True)
class TractorSpec:
    """The tractor plant (system ``tractor``, paper 002).

    ``model``: ``"nonlinear"`` (PWM, coil, spool, orifices, cylinders, linkage)
    or ``"linear"`` (the paper's Fig. 7 model). ``ground_speed_kph``: field speed.
    ``load``: the wheel–ground load law of :mod:`plant.tractor` (``"none"`` or
    ``"field"``); ``load_scale``: a factor on it.
    """

    model: str = "nonlinear"
    ground_speed_kph: float = 0.0
    load: str = "none"
    load_scale: float = 1.0


@dataclass(frozen=True, slots=True)
class GuidanceSpec:
    """What the SIL/guidance node sends to the autosteer ECU (``GUI_SetPoint``).

    ``kind = "open-loop-step"``: until ``start_s`` closed loop to
    ``preposition_deg`` (the wheels are brought to the start angle), then
    open-loop test mode with the input voltage ``voltage_V`` (u > 0 steers
    left), as in the paper's field tests (Figs 8–11).

    ``kind = "set-points"``: closed loop; ``set_points`` is a list of
    ``[t_s, angle_deg]`` steps (held until the next), and an optional
    sine ``sine_amplitude_deg``·sin(2π·``sine_frequency_hz``·(t − ``sine_start_s``))
    from ``sine_start_s`` on (added to the last step's value).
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
                2.0 * math.pi * self.sine_frequency_hz * (t - self.sine_start_s)
            )
        return (1, angle, 0.0)


@dataclass(frozen=True, slots=True)
class EbusSpec:
    """The electric-bus steering drive (system ``ebus``, paper 001).

    ``gear``: the split of i_s into reducer × steering gear, ``"12x4"``, ``"8x6"``
    or ``"8x5"``; ``driver_torque_Nm`` (T_k) is applied to the steering wheel from
    ``torque_start_s`` on (the paper's turn in place: 20 N·m).
    """

    gear: str = "12x4"
    driver_torque_Nm: float = 20.0
    torque_start_s: float = 0.7


@dataclass(frozen=True, slots=True)
class CompareSpec:
    """A second scenario run after this one, for side-by-side figures.

    E.g. the no-assist lane change names the assisted one; the summary then
    reports the peak hand torque of both runs.
    """

    scenario: str = ""


@dataclass(frozen=True, slots=True)
class PlantSpec:
    """Plant options: vehicle speed (km/h, constant) and integrator substeps."""

    vehicle_speed_kph: float = 0.0
    substeps: int = 4


@dataclass(frozen=True, slots=True)
class EcuSpec:
    """ECU options: calibration (bundled name or path) and assist on/off."""

    calibration: str = "eps"
    assist: bool = True


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """Fault injection.

    ``ecu_kill_at_s``: the ECU process kills itself with SIGKILL when the run
    time reaches this value, like a crashed ECU (lockstep: simulated time;
    realtime: time since the plant's first frame reached the ECU).
    ``drop_frame``/``drop_at_s``: the plant omits one transmission of that
    frame at that time (lockstep: recovered by retransmission; realtime: seen by
    the ECU as a counter jump).
    """

    ecu_kill_at_s: float | None = None
    drop_frame: str | None = None
    drop_at_s: float | None = None


@dataclass(frozen=True, slots=True)
class Criteria:
    """Pass criteria of a scenario (all must hold).

    Parameters
    ----------
    torque_tracking_rms_max : float
        RMS of (air-gap torque − m*_E) over the assisted phase, as a fraction
        of the peak |m*_E| (paper 000: "the electrical machine generates the
        desired support torque with excellent accuracy").
    hand_torque_in_calibration_range : bool
        The peak |hand torque| lies in the calibration's intended range.
    e2e_errors_max : int
        Largest allowed number of E2E errors (CRC, sequence, timeout) over all
        receivers.
    overruns_max : int
        Largest allowed number of scheduler overruns (realtime mode only).
    lost_frames_max : int
        Largest allowed number of transport losses that could not be
        recovered.
    cone_hits_max : int
        Largest allowed number of cone hits (scenarios with a track).
    step_rate_rms_max : float
        Tractor open-loop steps: RMS(rate − linear-model rate) as a fraction of
        the linear model's steady rate.
    step_steady_rate_max : float
        Tractor open-loop steps: relative error of the steady rate.
    settling_time_max_s, overshoot_max_deg : float
        Tractor set-point steps: 2 % (or 0.2°) settling time and overshoot.
    tracking_rms_max_deg : float
        Tractor sine tracking: RMS(angle − set-point).
    headline_rel_max : float
        E-bus: largest relative difference to the paper's headline numbers, for
        the numbers the paper's own parameters determine.
    """

    torque_tracking_rms_max: float = 0.03
    hand_torque_in_calibration_range: bool = True
    e2e_errors_max: int = 0
    overruns_max: int = 0
    lost_frames_max: int = 0
    cone_hits_max: int = 0
    step_rate_rms_max: float = 0.10
    step_steady_rate_max: float = 0.05
    settling_time_max_s: float = 1.5
    overshoot_max_deg: float = 1.0
    tracking_rms_max_deg: float = 1.0
    headline_rel_max: float = 0.20


@dataclass(frozen=True, slots=True)
class Scenario:
    """A loaded scenario."""

    name: str
    system: str
    duration_s: float
    description: str = ""
    source: str = ""
    driver: DriverSpec = field(default_factory=DriverSpec)
    plant: PlantSpec = field(default_factory=PlantSpec)
    ecu: EcuSpec = field(default_factory=EcuSpec)
    faults: FaultSpec = field(default_factory=FaultSpec)
    criteria: Criteria = field(default_factory=Criteria)
    vehicle: VehicleSpec | None = None
    track: TrackSpec | None = None
    compare: CompareSpec | None = None
    tractor: TractorSpec | None = None
    guidance: GuidanceSpec | None = None
    ebus: EbusSpec | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (for summary.json)."""
        return dataclasses.asdict(self)


_SYSTEMS = ("eps", "tractor", "ebus")
_DRIVER_KINDS = ("sine", "preview")
_VEHICLE_PRESETS = ("touran",)
_TRACK_KINDS = ("iso3888-1",)


def bundled_scenarios() -> dict[str, str]:
    """Names of the bundled scenarios mapped to their one-line descriptions."""
    out: dict[str, str] = {}
    root = resources.files("steer_sil.harness.scenarios")
    for entry in sorted(root.iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            name = entry.name[:-5]
            try:
                out[name] = load_scenario(name).description
            except ScenarioError as exc:  # pragma: no cover - a broken bundled file
                out[name] = f"(broken: {exc})"
    return out


def _resolve(name_or_path: str | Path) -> tuple[str, str]:
    text_name = str(name_or_path)
    path = Path(text_name)
    if path.suffix == ".toml" or path.exists() or "/" in text_name:
        if not path.is_file():
            raise ScenarioError(f"scenario file {text_name!r} not found")
        return str(path), path.read_text(encoding="utf-8")
    entry = resources.files("steer_sil.harness.scenarios") / f"{text_name}.toml"
    if not entry.is_file():
        names = sorted(
            p.name[:-5] for p in resources.files("steer_sil.harness.scenarios").iterdir()
            if p.name.endswith(".toml")
        )
        raise ScenarioError(
            f"unknown scenario {text_name!r}; expected a bundled name ({', '.join(names)}) "
            "or a path to a .toml file"
        )
    return f"<bundled>/{text_name}.toml", entry.read_text(encoding="utf-8")


_TYPES: dict[str, tuple[type, ...]] = {
    "float": (int, float),
    "int": (int,),
    "bool": (bool,),
    "str": (str,),
}


def _build(cls: type[Any], table: Any, where: str, src: str) -> Any:
    if not isinstance(table, dict):
        raise ScenarioError(f"{src}: [{where}] must be a table, got {type(table).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        if key not in fields:
            raise ScenarioError(
                f"{src}: unknown key {where}.{key}; expected one of {', '.join(sorted(fields))}"
            )
        ftype = str(fields[key].type).replace(" | None", "")
        allowed = _TYPES.get(ftype)
        if allowed is not None:
            ok = isinstance(value, allowed) and not (
                ftype in ("float", "int") and isinstance(value, bool)
            )
            if not ok:
                raise ScenarioError(
                    f"{src}: {where}.{key} must be {ftype}, got {value!r}"
                )
            if ftype == "float":
                value = float(value)
                if not math.isfinite(value):
                    raise ScenarioError(f"{src}: {where}.{key} must be finite, got {value!r}")
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{src}: [{where}] {exc}") from exc


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ScenarioError(msg)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario by bundled name or path.

    Raises
    ------
    ScenarioError
        One line naming the file, the key and the expected value.
    """
    src, text = _resolve(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{src}: not valid TOML: {exc}") from exc
    tables = {
        "scenario": None, "driver": DriverSpec, "plant": PlantSpec, "ecu": EcuSpec,
        "faults": FaultSpec, "criteria": Criteria, "vehicle": VehicleSpec,
        "track": TrackSpec, "compare": CompareSpec, "tractor": TractorSpec,
        "guidance": GuidanceSpec, "ebus": EbusSpec,
    }
    for key in data:
        if key not in tables:
            raise ScenarioError(
                f"{src}: unknown table [{key}]; expected one of {', '.join(tables)}"
            )
    head = data.get("scenario")
    _check(isinstance(head, dict), f"{src}: missing table [scenario]")
    assert isinstance(head, dict)
    allowed_head = {"name", "system", "duration_s", "description"}
    for key in head:
        _check(
            key in allowed_head,
            f"{src}: unknown key scenario.{key}; expected one of {', '.join(sorted(allowed_head))}",
        )
    for key in ("name", "system", "duration_s"):
        _check(key in head, f"{src}: missing key scenario.{key}")
    name, system, duration = head["name"], head["system"], head["duration_s"]
    _check(isinstance(name, str) and name != "", f"{src}: scenario.name must be a non-empty string")
    _check(
        system in _SYSTEMS,
        f"{src}: scenario.system must be one of {', '.join(_SYSTEMS)}, got {system!r}",
    )
    _check(
        isinstance(duration, (int, float)) and not isinstance(duration, bool)
        and 0.0 < float(duration) <= 3600.0,
        f"{src}: scenario.duration_s must be a number in (0, 3600] s, got {duration!r}",
    )
    description = head.get("description", "")
    _check(isinstance(description, str), f"{src}: scenario.description must be a string")
    parts: dict[str, Any] = {}
    for key, cls in tables.items():
        if cls is not None and key in data:
            parts[key] = _build(cls, data[key], key, src)
    scen = Scenario(
        name=name, system=system, duration_s=float(duration), description=description,
        source=src, **parts,
    )
    d = scen.driver
    _check(
        d.kind in _DRIVER_KINDS,
        f"{src}: driver.kind must be one of {', '.join(_DRIVER_KINDS)}, got {d.kind!r}",
    )
    if d.kind == "preview":
        _check(
            scen.vehicle is not None and scen.track is not None,
            f"{src}: driver.kind = \"preview\" needs a [vehicle] and a [track] table",
        )
        _check(
            d.target_speed_kph is not None and 0.0 <= d.target_speed_kph <= 250.0,
            f"{src}: driver.target_speed_kph must be in [0, 250] km/h for the preview driver, "
            f"got {d.target_speed_kph!r}",
        )
    v = scen.vehicle
    if v is not None:
        _check(
            v.preset in _VEHICLE_PRESETS,
            f"{src}: vehicle.preset must be one of {', '.join(_VEHICLE_PRESETS)}, "
            f"got {v.preset!r}",
        )
        _check(
            0.0 <= v.initial_speed_kph <= 250.0,
            f"{src}: vehicle.initial_speed_kph must be in [0, 250] km/h, "
            f"got {v.initial_speed_kph!r}",
        )
    tk = scen.track
    if tk is not None:
        _check(
            tk.kind in _TRACK_KINDS,
            f"{src}: track.kind must be one of {', '.join(_TRACK_KINDS)}, got {tk.kind!r}",
        )
        _check(tk.entry_m >= 10.0, f"{src}: track.entry_m must be >= 10 m, got {tk.entry_m!r}")
        _check(tk.exit_m >= 15.0, f"{src}: track.exit_m must be >= 15 m, got {tk.exit_m!r}")
    if scen.system == "tractor":
        _check_tractor(scen, src)
    if scen.system == "ebus":
        eb = scen.ebus
        _check(eb is not None, f"{src}: system \"ebus\" needs an [ebus] table")
        assert eb is not None
        _check(
            eb.gear in ("12x4", "8x6", "8x5"),
            f"{src}: ebus.gear must be one of 12x4, 8x6, 8x5, got {eb.gear!r}",
        )
        _check(
            0.0 < abs(eb.driver_torque_Nm) <= 100.0,
            f"{src}: ebus.driver_torque_Nm must be in (0, 100] N·m, got {eb.driver_torque_Nm!r}",
        )
        _check(
            0.0 <= eb.torque_start_s < scen.duration_s,
            f"{src}: ebus.torque_start_s must be inside the run, got {eb.torque_start_s!r}",
        )
    cmp_ = scen.compare
    if cmp_ is not None:
        _check(cmp_.scenario != "", f"{src}: compare.scenario must name a scenario")
    _check(
        0.0 < d.frequency_hz <= 10.0,
        f"{src}: driver.frequency_hz must be in (0, 10] Hz, got {d.frequency_hz!r}",
    )
    _check(
        abs(d.amplitude_deg) <= 1080.0,
        f"{src}: driver.amplitude_deg must be within ±1080 deg, got {d.amplitude_deg!r}",
    )
    _check(d.start_s >= 0.0, f"{src}: driver.start_s must be >= 0 s, got {d.start_s!r}")
    if d.max_hand_torque_Nm is not None:
        _check(
            0.0 < d.max_hand_torque_Nm <= 100.0,
            f"{src}: driver.max_hand_torque_Nm must be in (0, 100] N·m, "
            f"got {d.max_hand_torque_Nm!r}",
        )
    _check(d.fade_in_s >= 0.0, f"{src}: driver.fade_in_s must be >= 0 s, got {d.fade_in_s!r}")
    p = scen.plant
    _check(
        0.0 <= p.vehicle_speed_kph <= 250.0,
        f"{src}: plant.vehicle_speed_kph must be in [0, 250] km/h, got {p.vehicle_speed_kph!r}",
    )
    _check(
        1 <= p.substeps <= 100,
        f"{src}: plant.substeps must be an integer in 1..100, got {p.substeps!r}",
    )
    c = scen.criteria
    _check(
        0.0 < c.torque_tracking_rms_max <= 1.0,
        f"{src}: criteria.torque_tracking_rms_max must be in (0, 1], "
        f"got {c.torque_tracking_rms_max!r}",
    )
    for key in ("e2e_errors_max", "overruns_max", "lost_frames_max"):
        value = getattr(c, key)
        _check(value >= 0, f"{src}: criteria.{key} must be >= 0, got {value!r}")
    f = scen.faults
    if f.ecu_kill_at_s is not None:
        _check(
            0.0 < f.ecu_kill_at_s < scen.duration_s,
            f"{src}: faults.ecu_kill_at_s must be inside the run (0, {scen.duration_s:g}) s, "
            f"got {f.ecu_kill_at_s!r}",
        )
    _check(
        (f.drop_frame is None) == (f.drop_at_s is None),
        f"{src}: faults.drop_frame and faults.drop_at_s must be given together",
    )
    return scen


def _check_tractor(scen: Scenario, src: str) -> None:
    tr, g = scen.tractor, scen.guidance
    _check(tr is not None, f"{src}: system \"tractor\" needs a [tractor] table")
    _check(g is not None, f"{src}: system \"tractor\" needs a [guidance] table")
    assert tr is not None and g is not None
    _check(
        tr.model in ("nonlinear", "linear"),
        f"{src}: tractor.model must be \"nonlinear\" or \"linear\", got {tr.model!r}",
    )
    _check(
        0.0 <= tr.ground_speed_kph <= 60.0,
        f"{src}: tractor.ground_speed_kph must be in [0, 60] km/h, got {tr.ground_speed_kph!r}",
    )
    _check(
        tr.load in ("none", "field"),
        f"{src}: tractor.load must be \"none\" or \"field\", got {tr.load!r}",
    )
    _check(
        0.0 <= tr.load_scale <= 10.0,
        f"{src}: tractor.load_scale must be in [0, 10], got {tr.load_scale!r}",
    )
    _check(
        g.kind in ("open-loop-step", "set-points"),
        f"{src}: guidance.kind must be \"open-loop-step\" or \"set-points\", got {g.kind!r}",
    )
    _check(
        -10.0 <= g.voltage_V <= 10.0,
        f"{src}: guidance.voltage_V must be in [-10, 10] V, got {g.voltage_V!r}",
    )
    _check(
        0.0 <= g.start_s < scen.duration_s,
        f"{src}: guidance.start_s must be inside the run [0, {scen.duration_s:g}) s, "
        f"got {g.start_s!r}",
    )
    _check(
        abs(g.preposition_deg) <= 19.0,
        f"{src}: guidance.preposition_deg must be within ±19 deg, got {g.preposition_deg!r}",
    )
    prev = -1.0
    for i, sp in enumerate(g.set_points):
        ok = (
            isinstance(sp, list) and len(sp) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in sp)
        )
        _check(ok, f"{src}: guidance.set_points[{i}] must be [t_s, angle_deg], got {sp!r}")
        t, a = float(sp[0]), float(sp[1])
        _check(
            t > prev and 0.0 <= t < scen.duration_s,
            f"{src}: guidance.set_points[{i}] time must increase inside the run, got {t!r}",
        )
        _check(
            abs(a) <= 19.0,
            f"{src}: guidance.set_points[{i}] angle must be within ±19 deg (field tests), "
            f"got {a!r}",
        )
        prev = t
    _check(
        g.kind != "set-points" or bool(g.set_points) or g.sine_start_s is not None,
        f"{src}: guidance.kind = \"set-points\" needs set_points or a sine",
    )
    _check(
        abs(g.sine_amplitude_deg) <= 19.0 and 0.0 < g.sine_frequency_hz <= 2.0,
        f"{src}: guidance sine must have |amplitude| <= 19 deg and frequency in (0, 2] Hz",
    )


def with_overrides(scen: Scenario, **changes: Any) -> Scenario:
    """A copy of ``scen`` with top-level fields replaced (``dataclasses.replace``)."""
    return dataclasses.replace(scen, **changes)

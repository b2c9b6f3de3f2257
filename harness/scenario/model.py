"""Scenario files: TOML (or a mapping built in code), bundled by name or a path; strict.

A scenario names its system (``[scenario] system``, a name of the System
registry, :mod:`steer_sil.harness.systems`), its duration, the ECU to run and
its calibration, fault injections, timing limits and the pass criteria, plus
the tables the system itself declares (``[driver]``, ``[vehicle]``,
``[tractor]``, ...; :class:`steer_sil.harness.systems.base.Section`).

Tables owned by the harness (the same for every system):

``[scenario]``
    ``name``, ``system``, ``duration_s`` (0 < d ≤ 3600 s), ``description``.
``[ecu]``
    ``calibration`` (bundled name or path; default: the system's),
    ``class`` (``"package.module:ClassName"``: a user ECU implementing
    :class:`steer_sil.harness.systems.base.EcuAdapter`), plus the system's own
    ECU keys (:attr:`System.ecu_options`).
``[[faults]]``
    :class:`FaultSpec` (an array of tables: one per fault).
``[[diag]]``
    :class:`~steer_sil.harness.scenario.diag.DiagStep` (an array of tables: one
    tester request per step, judged as criterion ``diag_<i>``).
``[criteria]``
    :class:`Criteria` (common to every system) plus the system's own keys
    (:attr:`System.criteria`).
``[timing]``
    Bus timing limits judged on the run's bus log (realtime runs).
``[compare]``
    A second scenario run after this one (side-by-side figures).

Every table maps onto a frozen dataclass and keys are passed as keyword
arguments, so a misspelt key is an error, never silently ignored. All errors
are :class:`ScenarioError` with one line naming the source, the key and what
was expected.

Example (``eps-standstill-sine``)::

    [scenario]
    name = "eps-standstill-sine"
    system = "eps"
    duration_s = 10.0

    [driver]
    kind = "sine"
    amplitude_deg = 180.0

    [criteria]
    torque_tracking_rms_max = 0.03
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from steer_sil.harness import systems
from steer_sil.harness.faults.inject import check_faults
from steer_sil.harness.faults.kinds import FAULT_KINDS, SIGNAL_KINDS, FaultSpec
from steer_sil.harness.scenario.diag import DiagStep, parse_steps
from steer_sil.harness.scenario.errors import ScenarioError
from steer_sil.harness.scenario.tomlfile import tomllib
from steer_sil.harness.systems.base import System
from steer_sil.harness.timing.limits import TimingLimitsError, limits_from_dict

__all__ = [
    "FAULT_KINDS",
    "HARNESS_TABLES",
    "SIGNAL_KINDS",
    "CompareSpec",
    "Criteria",
    "DiagStep",
    "EcuSpec",
    "FaultSpec",
    "Scenario",
    "ScenarioError",
    "build_table",
    "bundled_descriptions",
    "bundled_scenarios",
    "check",
    "load_scenario",
    "scenario_from_dict",
    "system_scenarios",
    "to_toml",
]

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class EcuSpec:
    """``[ecu]``: which ECU runs, with which calibration.

    Attributes
    ----------
    calibration : str or None
        Bundled calibration name or path; None: the system's default.
    class_path : str or None
        ``"package.module:ClassName"`` of a user ECU (TOML key ``class``);
        None: the system's own ECU.
    options : object or None
        The system's own ``[ecu]`` keys as its ``ecu_options`` dataclass.
    """

    calibration: str | None = None
    class_path: str | None = None
    options: object | None = None


@dataclass(frozen=True, slots=True)
class Criteria:
    """``[criteria]`` keys common to every system (all must hold).

    Attributes
    ----------
    e2e_errors_max : int
        Largest allowed number of E2E errors (CRC, sequence, timeout) over all
        receivers.
    overruns_max : int
        Largest allowed number of scheduler overruns (realtime mode only).
    lost_frames_max : int
        Largest allowed number of transport losses that could not be recovered.
    foreign_frames_max : int
        Largest allowed number of frames of another run heard on the run's bus
        (another run's ``RunId`` in a ``SIL_*`` frame, an id no node of this run
        sends, a frame no segment of this run took), logged in ``foreign.log``.
    """

    e2e_errors_max: int = 0
    overruns_max: int = 0
    lost_frames_max: int = 0
    foreign_frames_max: int = 0


@dataclass(frozen=True, slots=True)
class CompareSpec:
    """``[compare]``: a second scenario run after this one, for side-by-side figures.

    Attributes
    ----------
    scenario : str
        Bundled name or path of the scenario run after this one (into
        ``compare/`` of the run folder); required when the table is given.
    """

    scenario: str = ""


HARNESS_TABLES = ("scenario", "ecu", "faults", "diag", "criteria", "timing", "compare")
"""Tables every scenario may have, whatever its system."""

_HEAD_KEYS = ("name", "system", "duration_s", "description")
_NAME_RE = re.compile(r"[^./\\\x00-\x1f][^/\\\x00-\x1f]{0,127}")
"""A scenario name: one folder name (no path separator, no control character, not starting
with a dot, at most 128 characters), as it names the run folder under ``runs/``."""


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario (see the module docstring).

    Attributes
    ----------
    name : str
        ``[scenario] name``: names the run (run folder, summary); required.
    system : str
        ``[scenario] system``: a name of the System registry
        (:func:`steer_sil.harness.systems.available`); required.
    duration_s : float
        ``[scenario] duration_s``: simulated time of the run, s, in (0, 3600];
        required.
    description : str
        ``[scenario] description``: one line (``steer-sil scenarios`` shows it).
    source : str
        Where the scenario came from (a path, ``<bundled>/NAME.toml``,
        ``<mapping>``); not a key.
    ecu, criteria, compare
        The harness tables.
    faults : tuple of FaultSpec
        The ``[[faults]]`` entries, in the order given.
    diag : tuple of DiagStep
        The ``[[diag]]`` steps, in time order.
    system_criteria : object
        The system's ``[criteria]`` keys (its ``criteria`` dataclass).
    timing : mapping or None
        The ``[timing]`` table as given: bus timing limits with the keys of a
        ``steer-sil timing --limits`` file (:mod:`steer_sil.harness.timing.limits`)
        under ``timing.``, validated at load and judged on the run's bus log in
        realtime runs (a lockstep log carries simulated time: nothing to judge).
    sections : mapping
        The system's tables by name (optional ones absent: None).
    data : mapping
        The scenario as tables of plain values (what ``scenario.toml`` holds).
    """

    name: str
    system: str
    duration_s: float
    description: str = ""
    source: str = ""
    ecu: EcuSpec = field(default_factory=EcuSpec)
    faults: tuple[FaultSpec, ...] = ()
    diag: tuple[DiagStep, ...] = ()
    criteria: Criteria = field(default_factory=Criteria)
    system_criteria: object = None
    timing: Mapping[str, Any] | None = None
    compare: CompareSpec | None = None
    sections: Mapping[str, object] = field(default_factory=dict)
    data: Mapping[str, Any] = field(default_factory=dict)

    def section(self, name: str, cls: type[T]) -> T:
        """The system table ``name`` as ``cls`` (raise if absent or of another type)."""
        value = self.sections.get(name)
        if not isinstance(value, cls):
            raise ScenarioError(
                f"{self.source}: scenario has no [{name}] table of type {cls.__name__}"
            )
        return value

    def optional_section(self, name: str, cls: type[T]) -> T | None:
        """The system table ``name`` as ``cls``, or None when the scenario has none."""
        value = self.sections.get(name)
        if value is None:
            return None
        if not isinstance(value, cls):
            raise ScenarioError(f"{self.source}: [{name}] is not a {cls.__name__}")
        return value

    def criteria_as(self, cls: type[T]) -> T:
        """The system's criteria keys as ``cls``."""
        if not isinstance(self.system_criteria, cls):
            raise ScenarioError(f"{self.source}: criteria are not {cls.__name__}")
        return self.system_criteria

    def ecu_options_as(self, cls: type[T]) -> T:
        """The system's ``[ecu]`` keys as ``cls``."""
        if not isinstance(self.ecu.options, cls):
            raise ScenarioError(f"{self.source}: [ecu] options are not {cls.__name__}")
        return self.ecu.options

    def with_values(self, values: Mapping[str, Any]) -> Scenario:
        """A copy with keys replaced, validated like a file.

        ``values`` maps dotted keys to values: ``"driver.amplitude_deg"``,
        ``"ecu.calibration"``; a key without a dot is a ``[scenario]`` key
        (``"duration_s"``). An entry of an array of tables is addressed by its
        index: ``"faults.0.kind"`` (``"faults.0"``: the whole entry); the index
        just past the end appends an entry (``"faults.0.kind"`` on a scenario
        without faults creates its first one). A value of None removes the key
        (its default applies again; TOML has no null).

        >>> s = load_scenario("eps-standstill-sine").with_values({"duration_s": 1.0})
        >>> s.duration_s
        1.0
        >>> f = s.with_values({"faults.0.kind": "crc", "faults.0.target": "TAS_Torque",
        ...                    "faults.0.start_s": 0.5}).faults[0]
        >>> f.kind, f.target, f.start_s
        ('crc', 'TAS_Torque', 0.5)
        """
        data = copy.deepcopy(dict(self.data))
        for key, value in sorted(values.items(), key=lambda kv: _index_order(kv[0])):
            table, sep, name = key.partition(".")
            if not sep:
                table, name = "scenario", key
            head, dot, rest = name.partition(".")
            if head.isdigit() and (table not in data or isinstance(data[table], list)):
                _set_entry(data, table, int(head), rest if dot else None, value, key)
                continue
            if not name or "." in name:
                raise ScenarioError(
                    f"bad override key {key!r}; expected 'table.key', 'table.N.key' (an "
                    "entry of an array of tables) or a [scenario] key"
                )
            tab = data.setdefault(table, {})
            if not isinstance(tab, dict):
                raise ScenarioError(f"override {key!r}: [{table}] is not a table")
            _set_or_remove(tab, name, value)
        return scenario_from_dict(data, source=self.source)

    def to_dict(self) -> dict[str, Any]:
        """The scenario as tables of plain values (for ``summary.json``)."""
        return copy.deepcopy(dict(self.data))


def _index_order(key: str) -> tuple[int, str]:
    """Sort key of overrides: entries of arrays of tables by index (appends in order)."""
    parts = key.split(".")
    return (int(parts[1]) if len(parts) > 1 and parts[1].isdigit() else -1, key)


def _set_entry(data: dict[str, Any], table: str, index: int, name: str | None, value: Any,
               key: str) -> None:
    """``data[table][index][name] = value`` (the entry itself when ``name`` is None)."""
    arr = data.setdefault(table, [])
    if index > len(arr):
        raise ScenarioError(f"override {key!r}: [[{table}]] has {len(arr)} entries; expected "
                            f"an index up to {len(arr)} (the next one appends)")
    if index == len(arr):
        arr.append({})
    if name is None:
        if not isinstance(value, Mapping):
            raise ScenarioError(f"override {key!r}: expected a table, got {value!r}")
        arr[index] = dict(value)
        return
    if not name or "." in name:
        raise ScenarioError(f"bad override key {key!r}; expected '{table}.N.key'")
    entry = arr[index]
    if not isinstance(entry, dict):
        raise ScenarioError(f"override {key!r}: [[{table}]] entry {index} is not a table")
    _set_or_remove(entry, name, value)


def _set_or_remove(table: dict[str, Any], name: str, value: Any) -> None:
    """``table[name] = value``; a value of None removes the key (its default applies)."""
    if value is None:
        table.pop(name, None)
    else:
        table[name] = value


# ------------------------------------------------------------------------ loading


def bundled_descriptions(package: str, describe: Callable[[str], str],
                         error: type[Exception]) -> dict[str, str]:
    """The ``.toml`` files of a package of bundled files, by name, mapped to ``describe(name)``.

    A file whose loading raises ``error`` is described as ``(broken: …)``.
    """
    out: dict[str, str] = {}
    root = resources.files(package)
    for entry in sorted(root.iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            name = entry.name[:-5]
            try:
                out[name] = describe(name)
            except error as exc:  # pragma: no cover - a broken bundled file
                out[name] = f"(broken: {exc})"
    return out


def bundled_scenarios() -> dict[str, str]:
    """Names of the bundled scenarios mapped to their one-line descriptions."""
    return bundled_descriptions("steer_sil.harness.scenario.bundled",
                                lambda name: load_scenario(name).description, ScenarioError)


def _bundled_names() -> list[str]:
    root = resources.files("steer_sil.harness.scenario.bundled")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def _read_scenario_file(path: Path) -> str:
    """The text of a scenario file; not UTF-8 or unreadable is a :class:`ScenarioError`."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(
            f"scenario file {str(path)!r} is not UTF-8 text (byte 0x{e.object[e.start]:02x} "
            f"at offset {e.start}); expected a UTF-8 .toml file") from None
    except OSError as e:
        raise ScenarioError(
            f"scenario file {str(path)!r} cannot be read: {e.strerror or e}; expected a "
            "readable .toml file") from None


def _resolve(name_or_path: str | Path) -> tuple[str, str]:
    text_name = str(name_or_path)
    path = Path(text_name)
    if path.suffix == ".toml" or path.exists() or "/" in text_name:
        if path.is_dir():
            raise ScenarioError(f"scenario {text_name!r} is a folder; expected a .toml file")
        if not path.is_file():
            raise ScenarioError(f"scenario file {text_name!r} not found")
        return str(path), _read_scenario_file(path)
    entry = resources.files("steer_sil.harness.scenario.bundled") / f"{text_name}.toml"
    if not entry.is_file():
        extra = system_scenarios()
        if text_name in extra:
            found = Path(extra[text_name])
            return str(found), _read_scenario_file(found)
        raise ScenarioError(
            f"unknown scenario {text_name!r}; expected a bundled name "
            f"({', '.join([*_bundled_names(), *sorted(extra)])}) or a path to a .toml file"
        )
    return f"<bundled>/{text_name}.toml", entry.read_text(encoding="utf-8")


def system_scenarios() -> dict[str, str]:
    """Scenarios the registered systems bring: name → file.

    A system may have a method ``scenarios()`` returning scenario names mapped to
    ``.toml`` paths (a third-party system ships its scenarios that way);
    :func:`load_scenario` looks a name up there when steer-sil bundles no
    scenario of that name. Systems that fail to load are skipped here (asking
    for them by name reports why).
    """

    out: dict[str, str] = {}
    for name in systems.available():
        try:
            system = systems.get(name)
        except systems.SystemNotFoundError:
            continue
        method = getattr(system, "scenarios", None)
        if callable(method):
            for scen_name, path in dict(method()).items():
                out.setdefault(str(scen_name), str(path))
    return out


def load_scenario(scenario: str | Path | Mapping[str, Any] | Scenario) -> Scenario:
    """Load and validate a scenario: a bundled name, a path, a mapping, or a Scenario.

    Raises
    ------
    ScenarioError
        One line naming the source, the key and the expected value.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, Mapping):
        return scenario_from_dict(scenario)
    src, text = _resolve(scenario)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{src}: not valid TOML: {exc}") from exc
    if not src.startswith("<"):
        _anchor_ecu_file(data, Path(src).parent)
    return scenario_from_dict(data, source=src)


def _anchor_ecu_file(data: dict[str, Any], folder: Path) -> None:
    """``[ecu] class = "file.py:Class"`` with a relative path: relative to the scenario file.

    Made absolute here, so that the copy in the run folder (which the node
    processes load) names the same file.
    """
    ecu = data.get("ecu")
    value = ecu.get("class") if isinstance(ecu, dict) else None
    if not isinstance(value, str):
        return
    file, sep, cls = value.rpartition(":")
    if sep and (file.endswith(".py") or "/" in file) and not Path(file).is_absolute():
        assert isinstance(ecu, dict)
        ecu["class"] = f"{(folder / file).resolve()}:{cls}"


def _field_types(cls: type) -> dict[str, Any]:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # pragma: no cover - an unresolvable annotation
        return {f.name: f.type for f in dataclasses.fields(cls)}


_PLAIN_TYPES: dict[type, tuple[tuple[type, ...], str]] = {
    bool: ((bool,), "bool"),
    int: ((int,), "int"),
    float: ((int, float), "float"),
    str: ((str,), "str"),
}
"""Field type → the TOML value types it takes, and its name in the error message.
A TOML boolean is no number: ``int`` and ``float`` fields refuse it."""


def _check_value(value: Any, hint: Any, where: str, key: str, src: str) -> Any:
    """Check one value against a field type hint; returns the converted value."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if value is None and len(non_none) < len(args):
            return None
        if len(non_none) == 1:
            return _check_value(value, non_none[0], where, key, src)
        return value
    accepted: tuple[type, ...]
    if origin is list:
        accepted, name = (list,), "a list"
    elif isinstance(hint, type) and hint in _PLAIN_TYPES:
        accepted, name = _PLAIN_TYPES[hint]
    else:
        return value
    taken = isinstance(value, accepted) and (hint is bool or not isinstance(value, bool))
    if not taken:
        raise ScenarioError(f"{src}: {where}.{key} must be {name}, got {value!r}")
    if hint is float:
        value = float(value)
        if not math.isfinite(value):
            raise ScenarioError(f"{src}: {where}.{key} must be finite, got {value!r}")
    return value


def build_table(cls: type[T], table: Any, where: str, src: str) -> T:
    """Build dataclass ``cls`` from TOML table ``table`` strictly (see module doc)."""
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{src}: [{where}] must be a table, got {type(table).__name__}")
    hints = _field_types(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        if key not in names:
            raise ScenarioError(
                f"{src}: unknown key {where}.{key}; expected one of {', '.join(sorted(names))}"
            )
        kwargs[key] = _check_value(value, hints.get(key), where, key, src)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{src}: [{where}] {exc}") from exc


def check(cond: bool, msg: str) -> None:
    """Raise :class:`ScenarioError` with ``msg`` unless ``cond`` (for system checks)."""
    if not cond:
        raise ScenarioError(msg)


def _split_keys(
    table: Mapping[str, Any], classes: list[type], where: str, src: str
) -> list[dict[str, Any]]:
    """Distribute a table's keys over dataclasses by field name (unknown: error)."""
    parts: list[dict[str, Any]] = [{} for _ in classes]
    names = [{f.name for f in dataclasses.fields(cls)} for cls in classes]
    allowed: set[str] = set().union(*names)
    for key, value in table.items():
        for i, fields_ in enumerate(names):
            if key in fields_:
                parts[i][key] = value
                break
        else:
            raise ScenarioError(
                f"{src}: unknown key {where}.{key}; expected one of {', '.join(sorted(allowed))}"
            )
    return parts


def _system(name: Any, src: str) -> System:
    check(isinstance(name, str) and name != "", f"{src}: scenario.system must be a system name")
    try:
        found: System = systems.get(name)
    except systems.SystemNotFoundError as e:
        raise ScenarioError(f"{src}: scenario.system: {e}") from None
    return found


_OLD_FAULTS = (
    "[faults] is an array of tables now: one [[faults]] entry per fault with kind, target, "
    "start_s, ... (ecu_kill_at_s = T is kind = \"kill\", target = \"ECU\", start_s = T; "
    "drop_frame = M, drop_at_s = T is kind = \"loss\", target = M, start_s = T, frames = 1); "
    "see docs/faults.md"
)


def _faults(raw: Any, src: str) -> tuple[FaultSpec, ...]:
    """The ``[[faults]]`` entries, each built strictly (``faults.N.key`` in errors)."""
    if isinstance(raw, Mapping):
        raise ScenarioError(f"{src}: {_OLD_FAULTS}")
    if not isinstance(raw, list):
        raise ScenarioError(f"{src}: [[faults]] must be an array of tables, got {raw!r}")
    out: list[FaultSpec] = []
    for i, table in enumerate(raw):
        where = f"faults.{i}"
        if not isinstance(table, Mapping):
            raise ScenarioError(f"{src}: {where} must be a table, got {table!r}")
        for key in ("kind", "target"):
            check(key in table, f"{src}: missing key {where}.{key}")
        out.append(build_table(FaultSpec, table, where, src))
    return tuple(out)


def scenario_from_dict(data: Mapping[str, Any], *, source: str = "<mapping>") -> Scenario:
    """Build and validate a scenario from TOML-shaped tables (a mapping built in code).

    >>> s = scenario_from_dict({"scenario": {"name": "x", "system": "eps", "duration_s": 1}})
    >>> s.system, s.duration_s
    ('eps', 1.0)
    """
    src = source
    head = data.get("scenario")
    check(isinstance(head, Mapping), f"{src}: missing table [scenario]")
    assert isinstance(head, Mapping)
    for key in head:
        check(key in _HEAD_KEYS,
              f"{src}: unknown key scenario.{key}; expected one of {', '.join(sorted(_HEAD_KEYS))}")
    for key in ("name", "system", "duration_s"):
        check(key in head, f"{src}: missing key scenario.{key}")
    name, duration = head["name"], head["duration_s"]
    check(isinstance(name, str) and name != "", f"{src}: scenario.name must be a non-empty string")
    check(_NAME_RE.fullmatch(name) is not None,  # it names the run folder under runs/
          f"{src}: scenario.name {name!r} must be one folder name (no '/' or '\\', no "
          "control character, not starting with '.'; it names the run folder)")
    system = _system(head["system"], src)
    check(
        isinstance(duration, (int, float)) and not isinstance(duration, bool)
        and 0.0 < float(duration) <= 3600.0,
        f"{src}: scenario.duration_s must be a number in (0, 3600] s, got {duration!r}",
    )
    description = head.get("description", "")
    check(isinstance(description, str), f"{src}: scenario.description must be a string")

    own = {s.name: s for s in system.sections}
    allowed = (*HARNESS_TABLES, *own)
    for key in data:
        check(key in allowed,
              f"{src}: unknown table [{key}] for system {system.name!r}; "
              f"expected one of {', '.join(allowed)}")

    ecu_table = dict(data.get("ecu", {}))
    if not isinstance(data.get("ecu", {}), Mapping):
        raise ScenarioError(f"{src}: [ecu] must be a table")
    calibration = ecu_table.pop("calibration", None)
    class_path = ecu_table.pop("class", None)
    check(calibration is None or isinstance(calibration, str),
          f"{src}: ecu.calibration must be a string, got {calibration!r}")
    check(class_path is None or (isinstance(class_path, str) and ":" in class_path),
          f"{src}: ecu.class must be 'package.module:ClassName', got {class_path!r}")
    options: object | None = None
    if system.ecu_options is not None:
        options = build_table(system.ecu_options, ecu_table, "ecu", src)
    elif ecu_table:
        extra = next(iter(ecu_table))
        raise ScenarioError(
            f"{src}: unknown key ecu.{extra}; expected one of calibration, class"
        )
    ecu = EcuSpec(calibration=calibration, class_path=class_path, options=options)

    crit_table = data.get("criteria", {})
    if not isinstance(crit_table, Mapping):
        raise ScenarioError(f"{src}: [criteria] must be a table")
    common_keys, own_keys = _split_keys(crit_table, [Criteria, system.criteria], "criteria", src)
    criteria = build_table(Criteria, common_keys, "criteria", src)
    system_criteria: object = build_table(system.criteria, own_keys, "criteria", src)
    for key in ("e2e_errors_max", "overruns_max", "lost_frames_max", "foreign_frames_max"):
        value = getattr(criteria, key)
        check(value >= 0, f"{src}: criteria.{key} must be >= 0, got {value!r}")

    faults = _faults(data.get("faults", []), src)
    diag = parse_steps(data.get("diag", []), src, float(duration), build_table)
    compare = build_table(CompareSpec, data["compare"], "compare", src) if "compare" in data \
        else None
    timing = data.get("timing")
    if timing is not None:
        if not isinstance(timing, Mapping):
            raise ScenarioError(f"{src}: [timing] must be a table")

        try:
            limits_from_dict(timing, f"{src}: [timing]")
        except TimingLimitsError as e:
            raise ScenarioError(str(e)) from None

    sections: dict[str, object] = {}
    for sec in system.sections:
        if sec.name in data:
            sections[sec.name] = build_table(sec.type, data[sec.name], sec.name, src)
        elif not sec.optional:
            sections[sec.name] = build_table(sec.type, {}, sec.name, src)
        else:
            sections[sec.name] = None

    scen = Scenario(
        name=name, system=system.name, duration_s=float(duration), description=description,
        source=src, ecu=ecu, faults=faults, diag=diag, criteria=criteria,
        system_criteria=system_criteria,
        timing=dict(timing) if timing is not None else None, compare=compare,
        sections=sections, data=copy.deepcopy(dict(data)),
    )
    for i, f in enumerate(scen.faults):
        check(f.start_s < scen.duration_s,
              f"{src}: faults.{i}.start_s must be inside the run [0, {scen.duration_s:g}) s, "
              f"got {f.start_s!r}")
    if scen.faults:
        check_faults(scen, system)
    if compare is not None:
        check(compare.scenario != "", f"{src}: compare.scenario must name a scenario")
    system.check(scen)
    return scen


# ------------------------------------------------------------------------ writing


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ScenarioError(f"cannot write the non-finite value {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ScenarioError(f"cannot write a {type(v).__name__} to TOML")


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, Mapping) for x in v)


def _emit(path: list[str], table: Mapping[str, Any], out: list[str], *, array: bool) -> None:
    scalars = [(k, v) for k, v in table.items()
               if not isinstance(v, Mapping) and not _is_table_array(v)]
    subtables = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
    arrays = [(k, v) for k, v in table.items() if _is_table_array(v)]
    header = ".".join(_toml_key(p) for p in path)
    if array or scalars or not (subtables or arrays):
        if out:
            out.append("")
        out.append(f"[[{header}]]" if array else f"[{header}]")
    for key, value in scalars:
        out.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for key, value in subtables:
        _emit([*path, key], value, out, array=False)
    for key, items in arrays:
        for item in items:
            _emit([*path, key], item, out, array=True)


def to_toml(data: Mapping[str, Any]) -> str:
    """Scenario tables (nested tables and arrays of tables of plain values) as TOML text.

    >>> print(to_toml({"scenario": {"name": "x", "duration_s": 1.5}}), end="")
    [scenario]
    name = "x"
    duration_s = 1.5
    >>> print(to_toml({"timing": {"bus": {"load_max": 0.7}, "latency": [{"request": "A"}]}}))
    [timing.bus]
    load_max = 0.7
    <BLANKLINE>
    [[timing.latency]]
    request = "A"
    <BLANKLINE>
    """
    out: list[str] = []
    for table, values in data.items():
        if _is_table_array(values):
            for item in values:
                _emit([table], item, out, array=True)
        elif isinstance(values, Mapping):
            _emit([table], values, out, array=False)
        else:
            raise ScenarioError(f"cannot write [{table}]: not a table")
    return "\n".join(out) + "\n"

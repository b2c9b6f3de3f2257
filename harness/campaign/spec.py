"""A campaign's spec: the TOML format, its sweeps and distributions, the variants it gives."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from steer_sil.harness import systems
from steer_sil.harness.scenario.model import (
    Scenario,
    ScenarioError,
    build_table,
    bundled_descriptions,
    load_scenario,
)
from steer_sil.harness.scenario.tomlfile import tomllib
from steer_sil.harness.transport import TransportError, parse_bus_spec

__all__ = [
    "DIST_KINDS",
    "FORMAT",
    "CampaignError",
    "CampaignSpec",
    "Distribution",
    "Sweep",
    "Variant",
    "Verdict",
    "bundled_campaigns",
    "campaign_from_dict",
    "expand",
    "load_campaign",
    "variant_id",
]


FORMAT = "steer-sil-campaign/1"
"""Format tag of ``campaign.json`` and ``campaign-summary.json``."""

MANIFEST = "campaign.json"
RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"
TIMINGS_CSV = "timings.csv"
SUMMARY_JSON = "campaign-summary.json"
PLOT_PNG = "campaign.png"
RUNS = "runs"
PROBE = ".steer-sil-probe"
"""A file of the campaign folder with a token of the session: a worker that cannot read it
shares no file system with the client and ships its run folders back."""

DIST_KINDS = ("uniform", "loguniform", "int", "choice")
"""Distributions of ``[sweep.random]``: ``{uniform = [lo, hi]}``, ``{loguniform = [lo, hi]}``,
``{int = [lo, hi]}`` (both ends included), ``{choice = [a, b, ...]}``."""

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_TOP_TABLES = ("campaign", "set", "verdict", "sweep")
_CAMPAIGN_KEYS = ("name", "description", "bus", "seed", "scenario")
_SWEEP_KEYS = ("name", "scenario", "set", "grid", "random", "samples", "seed")
_MAX_BINS_DISTINCT = 8
"""A numeric parameter with more distinct values is binned (6 bins) for pass rates."""


class CampaignError(ScenarioError):
    """A campaign spec, its folder or its executor is unusable (one line; exit status 2)."""


# ------------------------------------------------------------------------ spec


@dataclass(frozen=True)
class Distribution:
    """One random parameter of ``[sweep.random]`` (see :data:`DIST_KINDS`).

    ``round_digits`` rounds uniform draws to that many decimals (tidier tables).

    >>> d = Distribution("int", (0, 3))
    >>> rng = np.random.default_rng(1)
    >>> all(0 <= d.sample(rng) <= 3 for _ in range(20))
    True
    """

    kind: str
    args: tuple[Any, ...]
    round_digits: int | None = None

    def sample(self, rng: np.random.Generator) -> Any:
        """One draw (a plain Python value)."""
        if self.kind == "int":
            return int(rng.integers(int(self.args[0]), int(self.args[1]), endpoint=True))
        if self.kind == "choice":
            return copy.deepcopy(self.args[int(rng.integers(len(self.args)))])
        lo, hi = float(self.args[0]), float(self.args[1])
        if self.kind == "loguniform":
            x = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        else:
            x = float(rng.uniform(lo, hi))
        return round(x, self.round_digits) if self.round_digits is not None else x

    def describe(self) -> str:
        """``uniform(45, 90)`` etc."""
        args = ", ".join(_label(a) for a in self.args)
        return f"{self.kind}({args})" + (f" rounded to {self.round_digits}"
                                         if self.round_digits is not None else "")


@dataclass(frozen=True)
class Sweep:
    """One ``[[sweep]]`` block.

    Attributes
    ----------
    index : int
        Position in the spec (1-based, named in errors).
    name : str
        Label (default ``sweep <index>``).
    scenarios : tuple of str
        Base scenarios as written (bundled names or paths relative to the spec).
    fixed : mapping
        ``set``: values every variant of the sweep gets.
    grid : mapping
        Dotted key → the values to cross (every combination).
    random : mapping
        Dotted key → :class:`Distribution`.
    samples : int
        Random draws (1 without ``random``).
    seed : int
        Seed of the draws.
    """

    index: int
    name: str
    scenarios: tuple[str, ...]
    fixed: Mapping[str, Any] = field(default_factory=dict)
    grid: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)
    random: Mapping[str, Distribution] = field(default_factory=dict)
    samples: int = 1
    seed: int = 0

    def draws(self) -> list[dict[str, Any]]:
        """The random draws, in order (``[{}]`` without ``random``): keys drawn sorted."""
        if not self.random:
            return [{}]
        rng = np.random.default_rng(self.seed)
        keys = sorted(self.random)
        return [{k: self.random[k].sample(rng) for k in keys} for _ in range(self.samples)]

    def grid_points(self) -> list[dict[str, Any]]:
        """Every combination of the grid (declaration order; ``[{}]`` without a grid)."""
        keys = list(self.grid)
        return [dict(zip(keys, combo))
                for combo in itertools.product(*(self.grid[k] for k in keys))]


@dataclass(frozen=True)
class Verdict:
    """``[verdict]``: the floors the campaign is judged against (exit status 1 if broken).

    Attributes
    ----------
    pass_rate_min : float
        Fraction of variants that must pass their scenario's criteria (a crashed
        variant does not pass). Default 1.0: every variant.
    errors_max : int
        Largest number of variants whose run raised (default 0).
    detection_rate_min : float or None
        Each fault kind's detection rate (detected / injected) must be at least this.
    latency_cycles_max : float or None
        Largest allowed detection latency (cycles) over every detected fault.
    latency_p99_cycles_max : float or None
        Largest allowed 99th percentile (nearest rank) of the detection latency.
    recovery_rate_min : float or None
        Recovered / faults whose recovery is known (``recovered`` not null).
    safe_state_rate_min : float or None
        Faults after which the system reached its safe state / injected faults.
    false_positives_max : int or None
        Largest number of clean runs (no fault injected) flagged ``false_positive``.

    A floor that is set but has nothing to judge (no fault injected, no
    latency measured, no clean run that reports ``false_positive``) is broken:
    a fault campaign whose faults never fired must not pass.
    """

    pass_rate_min: float = 1.0
    errors_max: int = 0
    detection_rate_min: float | None = None
    latency_cycles_max: float | None = None
    latency_p99_cycles_max: float | None = None
    recovery_rate_min: float | None = None
    safe_state_rate_min: float | None = None
    false_positives_max: int | None = None

    def __post_init__(self) -> None:
        for name in ("pass_rate_min", "detection_rate_min", "recovery_rate_min",
                     "safe_state_rate_min"):
            v = getattr(self, name)
            if v is not None and not 0.0 <= v <= 1.0:
                raise ValueError(f"verdict.{name} must be in [0, 1], got {v!r}")
        for name in ("errors_max", "latency_cycles_max", "latency_p99_cycles_max",
                     "false_positives_max"):
            v = getattr(self, name)
            if v is not None and v < 0:
                raise ValueError(f"verdict.{name} must be >= 0, got {v!r}")

    @property
    def judges_faults(self) -> bool:
        """True when any fault floor is set."""
        return any(getattr(self, n) is not None for n in (
            "detection_rate_min", "latency_cycles_max", "latency_p99_cycles_max",
            "recovery_rate_min", "safe_state_rate_min", "false_positives_max"))


@dataclass(frozen=True)
class CampaignSpec:
    """A loaded campaign spec (see the module docstring and docs/campaigns.md).

    Attributes
    ----------
    name, description
        ``[campaign]``; ``name`` is also the default folder ``campaigns/<name>``.
    source : str
        Where it came from (a path, ``<bundled>/NAME.toml`` or ``<mapping>``).
    sha256 : str
        Hash of the spec's text (of its canonical JSON for a mapping).
    base_dir : Path
        Folder that relative scenario paths are resolved against.
    bus : str
        Bus of every variant (``virtual`` by default, or ``udp_multicast``).
    seed : int
        Default seed of the random sweeps.
    fixed : mapping
        ``[set]``: values of every variant (a sweep's own values win).
    sweeps : tuple of Sweep
    verdict : Verdict
    """

    name: str
    description: str
    source: str
    sha256: str
    base_dir: Path
    bus: str
    seed: int
    fixed: Mapping[str, Any]
    sweeps: tuple[Sweep, ...]
    verdict: Verdict


@dataclass(frozen=True)
class Variant:
    """One run of a campaign.

    Attributes
    ----------
    id : str
        :func:`variant_id` of (scenario, values).
    scenario : str
        Base scenario as written in the spec.
    values : mapping
        Dotted key → value (sorted by key), applied with :meth:`Scenario.with_values`.
    sweeps : tuple of int
        Every sweep that produced it (a duplicate variant is run once).
    scenario_data : mapping
        The variant's scenario as TOML-shaped tables (what the run gets).
    source : str
        The base scenario's source (named in the run's errors).
    """

    id: str
    scenario: str
    values: Mapping[str, Any]
    sweeps: tuple[int, ...]
    scenario_data: Mapping[str, Any]
    source: str

    @property
    def params(self) -> dict[str, Any]:
        """``{"scenario": ..., **values}``."""
        return {"scenario": self.scenario, **self.values}


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False)


def variant_id(scenario: str, values: Mapping[str, Any]) -> str:
    """Stable id of a variant: 12 hex digits of the SHA-256 of its parameters.

    Independent of the order of ``values``; ``90`` and ``90.0`` are different
    parameters (they are written differently to the run's ``scenario.toml``).

    >>> variant_id("eps-standstill-sine", {"driver.amplitude_deg": 90.0})
    '5b0141c66e8b'
    >>> variant_id("x", {"a": 1, "b": 2}) == variant_id("x", {"b": 2, "a": 1})
    True
    """
    text = _canonical({"scenario": scenario, "values": dict(values)})
    return hashlib.sha256(text.encode("ascii")).hexdigest()[:12]


def _label(v: Any) -> str:
    """A value as text for tables and labels (JSON-like; strings bare)."""
    if isinstance(v, str):
        return v
    if v is None:
        return ""
    return _canonical(v)


def _is_dist(v: Any) -> bool:
    return isinstance(v, Mapping) and any(k in DIST_KINDS for k in v)


def _flatten(table: Any, where: str, src: str, *, leaf: Callable[[Any], bool]) -> dict[str, Any]:
    """``{driver = {amplitude_deg = ...}}`` and ``{"driver.amplitude_deg" = ...}`` → dotted keys.

    Whether a key names a scenario value is :meth:`Scenario.with_values`' to judge
    (at :func:`expand`), so a deeper key works as soon as the scenario takes it.
    """
    if not isinstance(table, Mapping):
        raise CampaignError(f"{src}: {where} must be a table, got {table!r}")
    out: dict[str, Any] = {}

    def walk(sub: Mapping[str, Any], prefix: str) -> None:
        for key, value in sub.items():
            full = f"{prefix}{key}"
            if not key or any(not part for part in full.split(".")):
                raise CampaignError(f"{src}: {where}: bad key {full!r}; expected a scenario "
                                    "key 'table.key' or a [scenario] key")
            if isinstance(value, Mapping) and not leaf(value):
                walk(value, f"{full}.")
            elif full in out:
                raise CampaignError(f"{src}: {where}: key {full!r} given twice")
            else:
                out[full] = value

    walk(table, "")
    return out


def _scenarios_value(v: Any, where: str, src: str) -> tuple[str, ...]:
    if isinstance(v, str) and v:
        return (v,)
    if (isinstance(v, list) and v and all(isinstance(x, str) and x for x in v)
            and len(set(v)) == len(v)):
        return tuple(v)
    raise CampaignError(f"{src}: {where} must be a scenario name or path, or a list of distinct "
                        f"ones, got {v!r}")


def _int_value(v: Any, where: str, src: str, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise CampaignError(f"{src}: {where} must be an integer >= {lo}, got {v!r}")
    return v


def _finite(v: Any) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)
            and math.isfinite(float(v)))


def _distribution(v: Any, where: str, src: str) -> Distribution:
    expected = ("expected {uniform = [lo, hi]}, {loguniform = [lo, hi]}, {int = [lo, hi]} or "
                "{choice = [a, b, ...]} (uniform/loguniform may add round = N)")
    if not _is_dist(v):
        raise CampaignError(f"{src}: {where}: {expected}, got {v!r}")
    kinds = [k for k in v if k in DIST_KINDS]
    extra = [k for k in v if k not in DIST_KINDS and k != "round"]
    if len(kinds) != 1 or extra:
        raise CampaignError(f"{src}: {where}: {expected}, got {v!r}")
    kind = kinds[0]
    args = v[kind]
    rnd = v.get("round")
    if rnd is not None and (kind not in ("uniform", "loguniform") or isinstance(rnd, bool)
                            or not isinstance(rnd, int) or not 0 <= rnd <= 12):
        raise CampaignError(f"{src}: {where}.round must be an integer in 0..12 with uniform or "
                            f"loguniform, got {rnd!r}")
    if kind == "choice":
        if not isinstance(args, list) or not args or any(isinstance(a, Mapping) for a in args):
            raise CampaignError(f"{src}: {where}.choice must be a non-empty list of values, "
                                f"got {args!r}")
        return Distribution(kind, tuple(args))
    if not (isinstance(args, list) and len(args) == 2):
        raise CampaignError(f"{src}: {where}.{kind} must be [lo, hi], got {args!r}")
    lo, hi = args
    if kind == "int":
        if any(isinstance(a, bool) or not isinstance(a, int) for a in args) or lo > hi:
            raise CampaignError(f"{src}: {where}.int must be [lo, hi] with integers lo <= hi, "
                                f"got {args!r}")
        return Distribution(kind, (lo, hi))
    if not (_finite(lo) and _finite(hi) and float(lo) < float(hi)):
        raise CampaignError(f"{src}: {where}.{kind} must be [lo, hi] with finite numbers "
                            f"lo < hi, got {args!r}")
    if kind == "loguniform" and float(lo) <= 0.0:
        raise CampaignError(f"{src}: {where}.loguniform needs lo > 0, got {args!r}")
    return Distribution(kind, (float(lo), float(hi)), rnd)


def _only_known(src: str, table: Mapping[str, Any], allowed: tuple[str, ...],
                what: Callable[[str], str]) -> None:
    """Raise for the first key of ``table`` not in ``allowed`` (``what`` names it)."""
    for key in table:
        if key not in allowed:
            raise CampaignError(f"{src}: unknown {what(key)}; expected one of "
                                f"{', '.join(allowed)}")


def _sweep(i: int, table: Any, src: str, default_scenarios: tuple[str, ...] | None,
           default_seed: int) -> Sweep:
    where = f"[[sweep]] {i}"
    if not isinstance(table, Mapping):
        raise CampaignError(f"{src}: {where} must be a table")
    _only_known(src, table, _SWEEP_KEYS, lambda key: f"key {key!r} in {where}")
    name = table.get("name", f"sweep {i}")
    if not isinstance(name, str) or not name:
        raise CampaignError(f"{src}: {where}: name must be a non-empty string, got {name!r}")
    if "scenario" in table:
        scenarios = _scenarios_value(table["scenario"], f"{where} scenario", src)
    elif default_scenarios is not None:
        scenarios = default_scenarios
    else:
        raise CampaignError(f"{src}: {where} names no scenario; expected scenario = NAME (or "
                            "[campaign] scenario)")
    fixed = _flatten(table.get("set", {}), f"{where} set", src, leaf=lambda v: False)
    grid_raw = _flatten(table.get("grid", {}), f"{where} grid", src, leaf=lambda v: False)
    grid: dict[str, tuple[Any, ...]] = {}
    for key, values in grid_raw.items():
        if not isinstance(values, list) or not values:
            raise CampaignError(f"{src}: {where} grid.{key} must be a non-empty list of values, "
                                f"got {values!r}")
        if any(isinstance(x, Mapping) for x in values):
            raise CampaignError(f"{src}: {where} grid.{key}: values must not be tables")
        if len({_canonical(x) for x in values}) != len(values):
            raise CampaignError(f"{src}: {where} grid.{key} lists a value twice: {values!r}")
        grid[key] = tuple(values)
    # a table of distributions is a scenario table; anything else a (maybe bad) distribution
    random_raw = _flatten(table.get("random", {}), f"{where} random", src, leaf=lambda v: (
        _is_dist(v) or not all(isinstance(x, Mapping) for x in v.values())))
    rand = {k: _distribution(v, f"{where} random.{k}", src) for k, v in random_raw.items()}
    for a, b, an, bn in ((fixed, grid, "set", "grid"), (fixed, rand, "set", "random"),
                         (grid, rand, "grid", "random")):
        both = sorted(set(a) & set(b))
        if both:
            raise CampaignError(f"{src}: {where}: key {both[0]!r} is in both {an} and {bn}")
    if rand:
        if "samples" not in table:
            raise CampaignError(f"{src}: {where} has [sweep.random] but no samples = N")
        samples = _int_value(table["samples"], f"{where} samples", src, 1)
    else:
        if "samples" in table or "seed" in table:
            raise CampaignError(f"{src}: {where}: samples and seed need a [sweep.random] table")
        samples = 1
    seed = _int_value(table.get("seed", default_seed), f"{where} seed", src, 0)
    return Sweep(index=i, name=name, scenarios=scenarios, fixed=fixed, grid=grid, random=rand,
                 samples=samples, seed=seed)


def campaign_from_dict(
    data: Mapping[str, Any], *, source: str = "<mapping>", base_dir: Path | None = None,
    sha256: str | None = None,
) -> CampaignSpec:
    """Build and validate a campaign spec from TOML-shaped tables.

    Raises
    ------
    CampaignError
        One line naming the source, the key and what was expected.
    """
    src = source
    _only_known(src, data, _TOP_TABLES, lambda key: f"table [{key}]")
    head = data.get("campaign")
    if not isinstance(head, Mapping):
        raise CampaignError(f"{src}: missing table [campaign]")
    _only_known(src, head, _CAMPAIGN_KEYS, lambda key: f"key campaign.{key}")
    name = head.get("name")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise CampaignError(f"{src}: campaign.name must be a name of letters, digits, '.', '_' "
                            f"and '-' (it names the folder), got {name!r}")
    description = head.get("description", "")
    if not isinstance(description, str):
        raise CampaignError(f"{src}: campaign.description must be a string")
    bus = head.get("bus", "virtual")
    if not isinstance(bus, str):
        raise CampaignError(f"{src}: campaign.bus must be a bus spec string, got {bus!r}")
    try:
        parse_bus_spec(bus)
    except TransportError as e:
        raise CampaignError(f"{src}: campaign.bus: {e}") from None
    seed = _int_value(head.get("seed", 0), "campaign.seed", src, 0)
    default_scen = (_scenarios_value(head["scenario"], "campaign.scenario", src)
                    if "scenario" in head else None)
    fixed = _flatten(data.get("set", {}), "[set]", src, leaf=lambda v: False)
    sweeps_raw = data.get("sweep")
    if not isinstance(sweeps_raw, list) or not sweeps_raw:
        raise CampaignError(f"{src}: no [[sweep]] block; expected at least one")
    sweeps = tuple(_sweep(i, t, src, default_scen, seed) for i, t in enumerate(sweeps_raw, 1))
    try:
        verdict = build_table(Verdict, data.get("verdict", {}), "verdict", src)
    except ScenarioError as e:
        raise CampaignError(str(e)) from None
    if sha256 is None:
        sha256 = hashlib.sha256(_canonical(_plain(data)).encode()).hexdigest()
    return CampaignSpec(name=name, description=description, source=src, sha256=sha256,
                        base_dir=base_dir if base_dir is not None else Path.cwd(), bus=bus,
                        seed=seed, fixed=fixed, sweeps=sweeps, verdict=verdict)


def _plain(obj: Any) -> Any:
    """TOML data as JSON-able values (dates as text)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)


def bundled_campaigns() -> dict[str, str]:
    """Names of the bundled campaign specs mapped to their descriptions."""
    return bundled_descriptions("steer_sil.harness.campaign.bundled",
                                lambda name: load_campaign(name).description, CampaignError)


def load_campaign(spec: str | Path) -> CampaignSpec:
    """Load a campaign spec: a bundled name (``eps-speed-calibration``) or a ``.toml`` path.

    Raises
    ------
    CampaignError
        Missing file, bad TOML, or a bad key or value (one line).
    """
    text_name = str(spec)
    path = Path(text_name)
    if path.suffix == ".toml" or path.exists() or "/" in text_name:
        if not path.is_file():
            raise CampaignError(f"campaign spec {text_name!r} not found")
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as e:
            raise CampaignError(f"campaign spec {text_name!r} is not UTF-8 text ({e.reason} at "
                                f"byte {e.start}); expected a UTF-8 .toml file") from None
        src, base = str(path), path.resolve().parent
    else:
        root = resources.files("steer_sil.harness.campaign.bundled")
        entry = root / f"{text_name}.toml"
        if not entry.is_file():
            names = sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))
            raise CampaignError(f"unknown campaign {text_name!r}; expected a bundled name "
                                f"({', '.join(names)}) or a path to a .toml file")
        src, text, base = f"<bundled>/{text_name}.toml", entry.read_text(encoding="utf-8"), None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{src}: not valid TOML: {e}") from None
    return campaign_from_dict(data, source=src, base_dir=base,
                              sha256=hashlib.sha256(text.encode("utf-8")).hexdigest())


def _scenario_target(ref: str, base_dir: Path) -> str:
    """A bundled name as is; a path relative to the spec's folder."""
    p = Path(ref)
    if p.suffix == ".toml" or "/" in ref:
        return str(p if p.is_absolute() else base_dir / p)
    return ref


def _short(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={_label(v)}" for k, v in values.items()) or "no values"


def expand(spec: CampaignSpec) -> list[Variant]:
    """Every variant of the campaign, each validated as a scenario (in spec order).

    A variant produced by several sweeps (same scenario, same values) appears
    once, with every sweep in :attr:`Variant.sweeps`.

    Raises
    ------
    CampaignError
        A variant is not a valid scenario (unknown key, bad value, a calibration
        that does not load): one line naming the sweep, the values and the reason.
    """

    bases: dict[str, Scenario] = {}
    calibrations: set[tuple[str, str]] = set()
    found: dict[str, Variant] = {}
    for sw in spec.sweeps:
        draws = sw.draws()
        points = sw.grid_points()
        for ref in sw.scenarios:
            where = f"{spec.source}: [[sweep]] {sw.index} ({sw.name})"
            if ref not in bases:
                try:
                    bases[ref] = load_scenario(_scenario_target(ref, spec.base_dir))
                except ScenarioError as e:
                    raise CampaignError(f"{where}: scenario {ref!r}: {e}") from None
            base = bases[ref]
            for point in points:
                for draw in draws:
                    merged = {**spec.fixed, **sw.fixed, **point, **draw}
                    values = {k: merged[k] for k in sorted(merged)}
                    vid = variant_id(ref, values)
                    old = found.get(vid)
                    if old is not None:
                        if old.scenario != ref or _canonical(old.values) != _canonical(values):
                            raise CampaignError(  # pragma: no cover - a 48-bit collision
                                f"{where}: variant id {vid} collides with another variant")
                        if sw.index not in old.sweeps:
                            found[vid] = dataclasses.replace(old, sweeps=(*old.sweeps, sw.index))
                        continue
                    try:
                        scen = base.with_values(values)
                    except ScenarioError as e:
                        raise CampaignError(f"{where} {ref} with {_short(values)}: {e}") from None
                    system = systems.get(scen.system)
                    cal = scen.ecu.calibration or system.default_calibration
                    if cal and (system.name, cal) not in calibrations:
                        try:
                            system.load_calibration(cal)
                        except Exception as e:
                            raise CampaignError(f"{where} {ref} with {_short(values)}: "
                                                f"calibration {cal!r}: {e}") from None
                        calibrations.add((system.name, cal))
                    found[vid] = Variant(id=vid, scenario=ref, values=values, sweeps=(sw.index,),
                                         scenario_data=copy.deepcopy(dict(scen.data)),
                                         source=scen.source)
    return list(found.values())



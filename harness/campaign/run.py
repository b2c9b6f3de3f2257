"""Campaigns: many deterministic lockstep runs of scenario variants, one table.

A campaign spec (TOML, docs/campaigns.md) names base scenarios and the values to
vary: any dotted scenario key, with :meth:`Scenario.with_values` semantics
(``"driver.amplitude_deg"``, ``"ecu.calibration"``, ``"duration_s"``). Each
``[[sweep]]`` block is a grid (lists of values, every combination), a random
sample (distributions drawn with a seeded :class:`numpy.random.Generator`), or
both (every grid point crossed with the same draws: paired comparisons).
Several sweeps, over one or several scenarios, are joined into one set of
variants.

Every variant has a stable id: a hash of its parameters (:func:`variant_id`).
It runs once, in lockstep, in ``<out>/runs/<id>/`` (a normal run folder). The
campaign folder holds::

    campaign.json          manifest: the spec's hash, every variant and its status
    results.csv            one row per variant (sorted by id): parameters, pass/fail,
                           every criterion's value and verdict, headline metrics,
                           fault figures, the run folder (no wall times: the table of
                           one campaign is the same bytes whatever ran it)
    results.parquet        the same table, when pyarrow is importable (optional)
    timings.csv            wall times per variant (which worker, how long)
    campaign-summary.json  counts, pass rate per parameter value, fault aggregation,
                           the verdict's floors, wall time and variants per second
    campaign.png           pass rate per parameter value, criteria against parameters

Resumable: a variant whose run folder holds a valid ``summary.json`` for the
same scenario definition is not run again (:func:`stored_summary`); a crashed
variant (its run raised) is a row with the error and runs again next time.

Executors (:class:`Executor`): :class:`LocalExecutor` (a process pool over the
cores; one core: in this process) and :class:`DaskExecutor` (a
``dask.distributed`` scheduler, many machines; extra ``steer-sil[dask]``). On
the ``virtual`` bus every variant gets its own channel, on ``udp_multicast``
:func:`~steer_sil.harness.run.launcher.run_scenario` picks a private port per run: parallel
runs never hear each other.

Faults (:func:`aggregate_faults`): a run's summary may carry ``faults``, a list
of injected faults (``kind``, ``target``, ``detected``,
``detection_latency_cycles``, ``recovered``, ``safe_state``) and, for a clean
run, ``false_positive``; the campaign aggregates them (detection rate per kind,
latency distribution, recoveries, false positives) and judges them against the
floors of ``[verdict]`` (:class:`Verdict`).
"""

from __future__ import annotations

import contextlib
import copy
import csv
import dataclasses
import datetime as _dt
import hashlib
import io
import itertools
import json
import math
import os
import re
import signal
import socket
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[import-not-found, unused-ignore]

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed

from tqdm import tqdm

from steer_sil.harness import systems
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.launcher import SCHEMA_VERSION, run_scenario
from steer_sil.harness.scenario.model import (
    Scenario,
    ScenarioError,
    build_table,
    load_scenario,
    scenario_from_dict,
)
from steer_sil.harness.transport import TransportError, parse_bus_spec, shared_medium, variant_spec

__all__ = [
    "DIST_KINDS",
    "FORMAT",
    "CampaignError",
    "CampaignOutcome",
    "CampaignSpec",
    "DaskExecutor",
    "Distribution",
    "Executor",
    "FaultRecord",
    "LocalExecutor",
    "Sweep",
    "Variant",
    "VariantResult",
    "VariantTask",
    "Verdict",
    "aggregate_faults",
    "bundled_campaigns",
    "campaign_from_dict",
    "compact_summary",
    "default_jobs",
    "execute_task",
    "expand",
    "judge",
    "latency_stats",
    "load_campaign",
    "run_campaign",
    "stored_summary",
    "table",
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


def _sweep(i: int, table: Any, src: str, default_scenarios: tuple[str, ...] | None,
           default_seed: int) -> Sweep:
    where = f"[[sweep]] {i}"
    if not isinstance(table, Mapping):
        raise CampaignError(f"{src}: {where} must be a table")
    for key in table:
        if key not in _SWEEP_KEYS:
            raise CampaignError(f"{src}: unknown key {key!r} in {where}; expected one of "
                                f"{', '.join(_SWEEP_KEYS)}")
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
    for key in data:
        if key not in _TOP_TABLES:
            raise CampaignError(f"{src}: unknown table [{key}]; expected one of "
                                f"{', '.join(_TOP_TABLES)}")
    head = data.get("campaign")
    if not isinstance(head, Mapping):
        raise CampaignError(f"{src}: missing table [campaign]")
    for key in head:
        if key not in _CAMPAIGN_KEYS:
            raise CampaignError(f"{src}: unknown key campaign.{key}; expected one of "
                                f"{', '.join(_CAMPAIGN_KEYS)}")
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
    out: dict[str, str] = {}
    root = resources.files("steer_sil.harness.campaign.bundled")
    for entry in sorted(root.iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            name = entry.name[:-5]
            try:
                out[name] = load_campaign(name).description
            except CampaignError as e:  # pragma: no cover - a broken bundled file
                out[name] = f"(broken: {e})"
    return out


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
        src, text, base = str(path), path.read_text(encoding="utf-8"), path.resolve().parent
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


# ------------------------------------------------------------------------ running


@dataclass(frozen=True)
class VariantTask:
    """What a worker needs to run one variant (picklable; no path resolution on the worker)."""

    variant_id: str
    params: dict[str, Any]
    scenario_data: dict[str, Any]
    source: str
    bus: str
    run_dir: str
    report: bool = False


@dataclass
class VariantResult:
    """The outcome of one variant.

    Attributes
    ----------
    variant_id : str
    status : str
        ``passed``, ``failed`` (criteria not met), ``error`` (the run raised or
        the worker died) or ``interrupted``.
    summary : dict or None
        :func:`compact_summary` of the run's ``summary.json`` (None on error).
    error : str or None
        One line: the exception's type and message.
    wall_s : float or None
        Wall time of the run on its worker (s).
    resumed : bool
        Taken from a run folder of an earlier session (not run now).
    worker : str
        ``host:pid`` that ran it.
    """

    variant_id: str
    status: str
    summary: dict[str, Any] | None = None
    error: str | None = None
    wall_s: float | None = None
    resumed: bool = False
    worker: str = ""


_COMPACT_KEYS = ("passed", "reason", "criteria", "metrics", "faults", "false_positive",
                 "sim_time_s", "wall_time_s", "launcher_wall_time_s", "realtime_factor")


def compact_summary(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The part of a run's summary a campaign keeps (criteria, metrics, faults, times)."""
    out = {k: copy.deepcopy(summary[k]) for k in _COMPACT_KEYS if k in summary}
    out["criteria"] = [
        {k: c.get(k) for k in ("name", "value", "limit", "passed")}
        for c in summary.get("criteria", []) if isinstance(c, Mapping)
    ]
    return out


def stored_summary(run_dir: Path, scenario_data: Mapping[str, Any]) -> dict[str, Any] | None:
    """The run folder's ``summary.json`` if it is a complete run of this scenario, else None.

    Valid: strict JSON of the current schema version, a verdict, criteria, not
    interrupted, and ``scenario_definition`` equal to ``scenario_data``.
    """

    path = run_dir / "summary.json"
    try:
        s = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(s, dict) or s.get("schema_version") != SCHEMA_VERSION:
        return None
    if not isinstance(s.get("passed"), bool) or not isinstance(s.get("criteria"), list):
        return None
    reason = s.get("reason")
    if not isinstance(reason, str) or reason.startswith("interrupted"):
        return None
    try:
        expected = json.loads(json.dumps(_plain(scenario_data)))
    except ValueError:  # pragma: no cover - non-finite values cannot be in a scenario
        return None
    if s.get("scenario_definition") != expected:
        return None
    return s


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _run_bus(bus: str, vid: str) -> str:
    """The variant's bus: a channel of its own where runs share this process (``virtual``)."""
    return variant_spec(bus, vid)


def execute_task(task: VariantTask, handle_signals: bool = False) -> VariantResult:
    """Run one variant (on any worker); never raises for a failing run.

    The run folder gets ``variant.json`` (id and parameters) and, when the run
    raised, ``variant-error.log`` with the traceback.
    """

    run_dir = Path(task.run_dir)
    worker = _worker_name()
    t0 = time.perf_counter()
    status: str
    summary: dict[str, Any] | None = None
    error: str | None = None
    try:
        scen = scenario_from_dict(task.scenario_data, source=task.source)
        outcome = run_scenario(
            scen, bus=_run_bus(task.bus, task.variant_id), mode=Mode.LOCKSTEP, out_dir=run_dir,
            report=task.report, overwrite=True, handle_signals=handle_signals, progress=None,
        )
        # the table is made from the file (as for a resumed variant): the same values
        summary = compact_summary(json.loads((run_dir / "summary.json").read_text("utf-8")))
        if outcome.status == 130:
            status = "interrupted"
        else:
            status = "passed" if summary.get("passed") is True else "failed"
    except Exception as e:
        status, error = "error", _one_line(e)
        with contextlib.suppress(OSError):
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / "variant-error.log").write_text(traceback.format_exc(), encoding="utf-8")
    wall = time.perf_counter() - t0
    with contextlib.suppress(OSError):
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "variant.json").write_text(
            json.dumps({"id": task.variant_id, "params": task.params, "status": status,
                        "error": error}, indent=1) + "\n", encoding="utf-8")
    return VariantResult(task.variant_id, status, summary, error, wall, False, worker)


def _failed(task: VariantTask, message: str) -> VariantResult:
    return VariantResult(task.variant_id, "error", None, message, None, False, "")


OnResult = Callable[[VariantResult], None]


class Executor(Protocol):
    """Runs variant tasks somewhere and reports each result as it comes in."""

    @property
    def kind(self) -> str:
        """``local`` or ``dask`` (for the summary)."""
        ...

    @property
    def workers(self) -> int:
        """How many variants run at once (known after :meth:`run` started)."""
        ...

    def run(self, tasks: Sequence[VariantTask], on_result: OnResult) -> None:
        """Run every task; call ``on_result`` once per task (in the caller's thread).

        Raises KeyboardInterrupt when interrupted (the results so far were reported).
        """
        ...


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _worker_init() -> None:
    """Pool workers leave Ctrl-C to the campaign (it stops handing out variants)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalExecutor:
    """This host: one variant after another in this process (``jobs=1``) or a process pool.

    The pool's workers are started with ``spawn`` (no forked threads) and run
    their variants on the campaign's bus (``virtual``: threads of the worker).
    """

    kind = "local"

    def __init__(self, jobs: int | None = None) -> None:
        if jobs is not None and jobs < 1:
            raise CampaignError(f"--jobs must be >= 1, got {jobs}")
        self.jobs = jobs if jobs is not None else default_jobs()
        self._workers = self.jobs

    @property
    def workers(self) -> int:
        """Processes that run variants (1: this process)."""
        return self._workers

    def run(self, tasks: Sequence[VariantTask], on_result: OnResult) -> None:
        """Run the tasks (see :class:`Executor`)."""
        self._workers = max(1, min(self.jobs, len(tasks)))
        if not tasks:
            return
        if self._workers == 1:
            main = threading.current_thread() is threading.main_thread()
            for task in tasks:
                res = execute_task(task, handle_signals=main)
                on_result(res)
                if res.status == "interrupted":
                    raise KeyboardInterrupt
            return

        pool = ProcessPoolExecutor(max_workers=self._workers, initializer=_worker_init,
                                   mp_context=multiprocessing.get_context("spawn"))
        try:
            futures = {pool.submit(execute_task, t): t for t in tasks}
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    res = fut.result()
                except Exception as e:  # the worker died (BrokenProcessPool), pickling, ...
                    res = _failed(task, f"worker failed: {_one_line(e)}")
                on_result(res)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """A ``dask.distributed`` scheduler (``tcp://HOST:PORT``): variants on many machines.

    Every worker needs steer-sil installed and the campaign folder at the same
    path (a shared file system): the runs write their folders there. Start
    workers with one thread each (``dask worker ADDRESS --nthreads 1 --nworkers
    N``): a run is CPU-bound Python, threads of one worker share one core.
    """

    kind = "dask"

    def __init__(self, address: str, *, connect_timeout_s: float = 30.0) -> None:
        if "://" not in address:
            raise CampaignError(f"--scheduler {address!r}: expected tcp://HOST:PORT")
        self.address = address
        self.connect_timeout_s = connect_timeout_s
        self._workers = 0

    @property
    def workers(self) -> int:
        """Worker threads of the cluster (when the run started)."""
        return self._workers

    def run(self, tasks: Sequence[VariantTask], on_result: OnResult) -> None:
        """Run the tasks on the cluster (see :class:`Executor`)."""
        try:
            # optional heavy dependency (the dask extra), only for --scheduler
            from distributed import Client, as_completed
        except ImportError:
            raise CampaignError("--scheduler needs dask.distributed; expected it installed "
                                "(pip install 'steer-sil[dask]')") from None
        if not tasks:
            return
        try:
            client = Client(self.address, timeout=f"{self.connect_timeout_s}s",
                            set_as_default=False)
        except Exception as e:
            raise CampaignError(f"cannot reach the Dask scheduler {self.address}: "
                                f"{_one_line(e)}; expected a running scheduler") from None
        try:
            info = client.scheduler_info()
            self._workers = sum(int(w.get("nthreads", 1)) for w in info["workers"].values())
            token = uuid.uuid4().hex[:8]
            keys = [f"steer-sil-variant-{t.variant_id}-{token}" for t in tasks]
            futures = client.map(execute_task, list(tasks), key=keys, pure=False)
            by_key = {f.key: t for f, t in zip(futures, tasks)}
            try:
                for fut in as_completed(futures, loop=client.loop):
                    task = by_key[fut.key]
                    try:
                        res = fut.result()
                    except Exception as e:  # the worker died, the task was lost, ...
                        res = _failed(task, f"worker failed: {_one_line(e)}")
                    on_result(res)
                    fut.release()
            except KeyboardInterrupt:
                client.cancel(futures)
                raise
        finally:
            client.close()


# ------------------------------------------------------------------------ faults


@dataclass(frozen=True)
class FaultRecord:
    """One injected fault as a run's summary reports it (``summary["faults"][i]``)."""

    kind: str
    target: str
    detected: bool
    detection_latency_cycles: float | None
    recovered: bool | None
    safe_state: bool

    @classmethod
    def from_mapping(cls, d: Any, where: str) -> FaultRecord:
        """Check one entry strictly; ValueError (one line) when malformed."""
        if not isinstance(d, Mapping):
            raise ValueError(f"{where}: expected a table, got {d!r}")
        for key in ("kind", "target", "detected", "detection_latency_cycles", "recovered",
                    "safe_state"):
            if key not in d:
                raise ValueError(f"{where}: missing key {key!r}")
        kind, target = d["kind"], d["target"]
        if not isinstance(kind, str) or not kind:
            raise ValueError(f"{where}: kind must be a non-empty string, got {kind!r}")
        if not isinstance(target, str):
            raise ValueError(f"{where}: target must be a string, got {target!r}")
        for key in ("detected", "safe_state"):
            if not isinstance(d[key], bool):
                raise ValueError(f"{where}: {key} must be true or false, got {d[key]!r}")
        lat = d["detection_latency_cycles"]
        if lat is not None and not (_finite(lat) and float(lat) >= 0.0):
            raise ValueError(f"{where}: detection_latency_cycles must be a number >= 0 or "
                             f"null, got {lat!r}")
        rec = d["recovered"]
        if rec is not None and not isinstance(rec, bool):
            raise ValueError(f"{where}: recovered must be true, false or null, got {rec!r}")
        return cls(kind, target, d["detected"], None if lat is None else float(lat), rec,
                   d["safe_state"])


def run_fault_figures(
    summary: Mapping[str, Any], where: str = "summary"
) -> tuple[list[FaultRecord], bool | None, list[str]]:
    """A run's faults, its ``false_positive`` flag (clean runs) and any malformed entries.

    The one place that knows where a run's summary keeps its fault figures.
    """
    problems: list[str] = []
    records: list[FaultRecord] = []
    raw = summary.get("faults")
    if raw is not None and not isinstance(raw, list):
        problems.append(f"{where}: faults must be a list, got {type(raw).__name__}")
        raw = None
    for i, entry in enumerate(raw or []):
        try:
            records.append(FaultRecord.from_mapping(entry, f"{where}: faults[{i}]"))
        except ValueError as e:
            problems.append(str(e))
    fp = summary.get("false_positive")
    if fp is not None and not isinstance(fp, bool):
        problems.append(f"{where}: false_positive must be true, false or null, got {fp!r}")
        fp = None
    return records, fp, problems


def latency_stats(values: Sequence[float]) -> dict[str, Any]:
    """Detection latency distribution (cycles): count, p50/p99 (nearest rank), max, histogram.

    Whole cycles over a range of at most 60 get one bin per cycle (``lo`` ≤ x < ``hi``
    with ``hi = lo + 1``); otherwise ten equal bins.

    >>> s = latency_stats([1, 1, 2, 3])
    >>> s["p50"], s["p99"], s["max"], [b["count"] for b in s["histogram"]]
    (1.0, 3.0, 3.0, [2, 1, 1])
    """
    xs = sorted(float(v) for v in values)
    n = len(xs)
    if n == 0:
        return {"n": 0, "p50": None, "p99": None, "max": None, "mean": None, "histogram": []}

    def rank(p: float) -> float:
        return xs[max(0, math.ceil(p / 100.0 * n) - 1)]

    hist: list[dict[str, Any]] = []
    if all(x.is_integer() for x in xs) and xs[-1] - xs[0] <= 60:
        counts: dict[int, int] = {}
        for x in xs:
            counts[int(x)] = counts.get(int(x), 0) + 1
        for c in range(int(xs[0]), int(xs[-1]) + 1):
            hist.append({"lo": float(c), "hi": float(c + 1), "count": counts.get(c, 0)})
    else:
        cnt, edges = np.histogram(np.asarray(xs), bins=10)
        hist = [{"lo": float(edges[i]), "hi": float(edges[i + 1]), "count": int(cnt[i])}
                for i in range(len(cnt))]
    return {"n": n, "p50": rank(50), "p99": rank(99), "max": xs[-1],
            "mean": float(sum(xs) / n), "histogram": hist}


def _rate(num: int, den: int) -> float | None:
    return num / den if den else None


def aggregate_faults(summaries: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Aggregate the fault figures of many runs' summaries.

    A run with a non-empty ``faults`` list is a fault run, any other a clean
    run; ``false_positive`` counts on clean runs only.

    Returns
    -------
    dict
        ``runs``, ``fault_runs``, ``clean_runs``, ``injected``, ``detected``,
        ``detection_rate``, ``by_kind`` (per kind: ``injected``, ``detected``,
        ``detection_rate``, ``latency_cycles``, ``recovered``, ``recovery_known``,
        ``recovery_rate``, ``safe_state``, ``safe_state_rate``),
        ``latency_cycles`` (:func:`latency_stats` over every detected fault),
        ``recovered``, ``recovery_known``, ``recovery_rate``, ``safe_state``,
        ``safe_state_rate``, ``clean_runs_reporting`` (clean runs with a
        ``false_positive`` flag), ``false_positives``, ``false_positive_rate``,
        ``invalid`` (count) and ``invalid_examples`` (the first ten messages).
    """
    runs = fault_runs = clean = reporting = fps = 0
    records: list[FaultRecord] = []
    problems: list[str] = []
    for i, s in enumerate(summaries):
        where = str(s.get("variant", f"run {i}")) if isinstance(s, Mapping) else f"run {i}"
        recs, fp, bad = run_fault_figures(s, where)
        problems += bad
        runs += 1
        if recs:
            fault_runs += 1
            records += recs
        elif s.get("faults") in (None, []):
            clean += 1
            if fp is not None:
                reporting += 1
                fps += int(fp)

    def block(rs: Sequence[FaultRecord]) -> dict[str, Any]:
        known = [r for r in rs if r.recovered is not None]
        det = sum(r.detected for r in rs)
        safe = sum(r.safe_state for r in rs)
        rec = sum(bool(r.recovered) for r in known)
        lat = [r.detection_latency_cycles for r in rs
               if r.detected and r.detection_latency_cycles is not None]
        return {"injected": len(rs), "detected": det, "detection_rate": _rate(det, len(rs)),
                "latency_cycles": latency_stats([x for x in lat if x is not None]),
                "recovered": rec, "recovery_known": len(known),
                "recovery_rate": _rate(rec, len(known)), "safe_state": safe,
                "safe_state_rate": _rate(safe, len(rs))}

    kinds = sorted({r.kind for r in records})
    overall = block(records)
    return {
        "runs": runs, "fault_runs": fault_runs, "clean_runs": clean,
        **overall,
        "by_kind": {k: block([r for r in records if r.kind == k]) for k in kinds},
        "clean_runs_reporting": reporting, "false_positives": fps,
        "false_positive_rate": _rate(fps, reporting),
        "invalid": len(problems), "invalid_examples": problems[:10],
    }


def _floor(name: str, value: Any, limit: Any, ok: bool, detail: str = "") -> dict[str, Any]:
    return {"name": name, "value": value, "limit": limit, "passed": bool(ok), "detail": detail}


def judge(
    verdict: Verdict, *, variants: int, passed: int, errors: int, faults: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """The verdict's floors, each ``{name, value, limit, passed, detail}``.

    ``pass_rate`` and ``errors`` always; the fault floors when set (a floor with
    nothing to judge is broken, see :class:`Verdict`).
    """
    v = verdict
    out: list[dict[str, Any]] = []
    rate = _rate(passed, variants)
    out.append(_floor("pass_rate", rate, v.pass_rate_min,
                      rate is not None and rate >= v.pass_rate_min,
                      f"{passed} of {variants} variants passed" if variants else "no variants"))
    out.append(_floor("errors", errors, v.errors_max, errors <= v.errors_max,
                      "variants whose run raised"))
    by_kind: Mapping[str, Any] = faults.get("by_kind", {})
    lat: Mapping[str, Any] = faults.get("latency_cycles", {})
    if v.detection_rate_min is not None:
        rates = {k: b["detection_rate"] for k, b in by_kind.items()}
        worst = min(rates.values()) if rates else None
        detail = ("per kind: " + ", ".join(f"{k} {_label(r)}" for k, r in rates.items())
                  if rates else "no fault injected")
        out.append(_floor("detection_rate", worst, v.detection_rate_min,
                          worst is not None and worst >= v.detection_rate_min, detail))
    for name, key, limit in (("latency_cycles", "max", v.latency_cycles_max),
                             ("latency_p99_cycles", "p99", v.latency_p99_cycles_max)):
        if limit is not None:
            val = lat.get(key)
            out.append(_floor(name, val, limit, val is not None and val <= limit,
                              f"{lat.get('n', 0)} detected faults with a latency"
                              if val is not None else "no detection latency measured"))
    for name, key, limit, what in (
            ("recovery_rate", "recovery_rate", v.recovery_rate_min, "faults with a known "
             "recovery"), ("safe_state_rate", "safe_state_rate", v.safe_state_rate_min,
                           "injected faults")):
        if limit is not None:
            val = faults.get(key)
            out.append(_floor(name, val, limit, val is not None and val >= limit,
                              what if val is not None else f"no {what}"))
    if v.false_positives_max is not None:
        n = int(faults.get("clean_runs_reporting", 0))
        val = faults.get("false_positives") if n else None
        out.append(_floor("false_positives", val, v.false_positives_max,
                          val is not None and val <= v.false_positives_max,
                          f"over {n} clean runs" if n else
                          "no clean run reports false_positive"))
    if v.judges_faults and faults.get("invalid", 0):
        examples = faults.get("invalid_examples", [])
        out.append(_floor("fault_records", faults["invalid"], 0, False,
                          "malformed fault figures: " + (examples[0] if examples else "")))
    return out


# ------------------------------------------------------------------------ table


def _metric_cells(metrics: Any) -> dict[str, Any]:
    """Scalar metrics (and short lists) flattened to ``metric.<a>[.<b>]``."""
    out: dict[str, Any] = {}
    if not isinstance(metrics, Mapping):
        return out

    def scalar(v: Any) -> bool:
        return v is None or isinstance(v, (bool, int, float, str))

    def short_list(v: Any) -> bool:
        return isinstance(v, list) and len(v) <= 16 and all(scalar(x) for x in v)

    for k, v in metrics.items():
        if scalar(v) or short_list(v):
            out[f"metric.{k}"] = v
        elif isinstance(v, Mapping):
            for k2, v2 in v.items():
                if scalar(v2) or short_list(v2):
                    out[f"metric.{k}.{k2}"] = v2
    return out


def _fault_cells(summary: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if "faults" in summary:
        recs, _, bad = run_fault_figures(summary)
        lat = [r.detection_latency_cycles for r in recs if r.detection_latency_cycles is not None]
        out.update({
            "faults.injected": len(recs), "faults.detected": sum(r.detected for r in recs),
            "faults.recovered": sum(bool(r.recovered) for r in recs),
            "faults.safe_state": sum(r.safe_state for r in recs),
            "faults.latency_max_cycles": max(lat) if lat else None,
            "faults.invalid": len(bad),
        })
    if "false_positive" in summary:
        out["false_positive"] = summary["false_positive"]
    return out


def _row(v: Variant, res: VariantResult | None) -> dict[str, Any]:
    row: dict[str, Any] = {"variant": v.id, "scenario": v.scenario,
                           "sweep": ",".join(str(i) for i in v.sweeps)}
    row.update({f"param.{k}": val for k, val in v.values.items()})
    status = res.status if res is not None else "pending"
    s = res.summary if res is not None and res.summary is not None else None
    row["status"] = status
    row["passed"] = s.get("passed") if s is not None else None
    row["reason"] = s.get("reason") if s is not None else None
    row["error"] = res.error if res is not None else None
    if s is not None:
        for c in s.get("criteria", []):
            row[f"crit.{c.get('name')}"] = c.get("value")
            row[f"crit.{c.get('name')}.passed"] = c.get("passed")
        row.update(_metric_cells(s.get("metrics")))
        row.update(_fault_cells(s))
    row["run_dir"] = f"{RUNS}/{v.id}"
    return row


def table(
    variants: Sequence[Variant], results: Mapping[str, VariantResult]
) -> tuple[list[str], list[dict[str, Any]]]:
    """Columns and rows (sorted by variant id) of ``results.csv``.

    Columns: ``variant``, ``scenario``, ``sweep``, ``param.<key>`` (sorted),
    ``status``, ``passed``, ``reason``, ``error``, then ``crit.<name>`` and
    ``crit.<name>.passed``, ``metric.<...>``, fault columns (first appearance
    over the sorted rows), and ``run_dir`` (relative to the campaign folder).
    Wall times are not in it (:data:`TIMINGS_CSV`).
    """
    ordered = sorted(variants, key=lambda v: v.id)
    rows = [_row(v, results.get(v.id)) for v in ordered]
    params = sorted({k for v in ordered for k in v.values})
    head = ["variant", "scenario", "sweep", *(f"param.{k}" for k in params),
            "status", "passed", "reason", "error"]
    seen = set(head) | {"run_dir"}
    rest: list[str] = []
    for row in rows:
        for k in row:
            if k not in seen:
                seen.add(k)
                rest.append(k)
    crit = [k for k in rest if k.startswith("crit.")]
    metric = [k for k in rest if k.startswith("metric.")]
    other = [k for k in rest if k not in crit and k not in metric]
    return [*head, *crit, *metric, *other, "run_dir"], rows


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(v, (int, str)):
        return str(v)
    return _canonical(v)


def write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """The table as CSV (UTF-8, ``\\n`` line ends, empty cell for none)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(row.get(c)) for c in columns])
    _atomic_write(path, buf.getvalue())


def write_parquet(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> bool:
    """The table as Parquet when pyarrow is importable (returns whether it was written).

    A column of booleans is boolean, of integers int64, of numbers float64,
    anything else text (as in the CSV).
    """
    try:
        # optional dependency: Parquet output only where pyarrow is installed
        import pyarrow as pa
        import pyarrow.parquet as pq  # optional (see above)
    except ImportError:
        return False
    arrays = []
    for c in columns:
        vals = [row.get(c) for row in rows]
        present = [x for x in vals if x is not None]
        if present and all(isinstance(x, bool) for x in present):
            arrays.append(pa.array(vals, type=pa.bool_()))
        elif present and all(isinstance(x, int) and not isinstance(x, bool) for x in present):
            arrays.append(pa.array(vals, type=pa.int64()))
        elif present and all(_numeric(x) for x in present):
            arrays.append(pa.array([None if x is None else float(x) for x in vals],
                                   type=pa.float64()))
        else:
            arrays.append(pa.array([None if x is None else _cell(x) for x in vals],
                                   type=pa.string()))
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(pa.Table.from_arrays(arrays, names=list(columns)), tmp)
    os.replace(tmp, path)
    return True


def _write_timings(path: Path, variants: Sequence[Variant],
                   results: Mapping[str, VariantResult]) -> None:
    cols = ["variant", "outcome", "wall_s", "launcher_wall_time_s", "sim_time_s",
            "realtime_factor", "worker"]
    rows = []
    for v in sorted(variants, key=lambda v: v.id):
        r = results.get(v.id)
        s = (r.summary or {}) if r is not None else {}
        outcome = ("pending" if r is None else "resumed" if r.resumed
                   else "error" if r.status == "error" else r.status)
        rows.append({"variant": v.id, "outcome": outcome,
                     "wall_s": r.wall_s if r is not None else None,
                     "launcher_wall_time_s": s.get("launcher_wall_time_s"),
                     "sim_time_s": s.get("sim_time_s"),
                     "realtime_factor": s.get("realtime_factor"),
                     "worker": r.worker if r is not None else None})
    write_csv(path, cols, rows)


# ------------------------------------------------------------------------ summary, plot


def _numeric(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _group_key(x: Any) -> str:
    """Numbers by value (``10`` and ``10.0`` are one group), anything else as JSON."""
    return _canonical(float(x)) if _numeric(x) else _canonical(x)


def _swept(variants: Sequence[Variant]) -> list[str]:
    """Parameters (and ``scenario``) that take two or more values (among the variants
    that have them)."""
    keys = ["scenario", *sorted({k for v in variants for k in v.values})]
    out = []
    for k in keys:
        vals = {_group_key(v.params[k]) for v in variants if k in v.params}
        if len(vals) >= 2:
            out.append(k)
    return out


def _groups(
    variants: Sequence[Variant], results: Mapping[str, VariantResult], key: str
) -> list[dict[str, Any]]:
    """Pass rate per value of one parameter (numeric with many values: 6 bins); variants
    without the parameter are left out."""
    having = [v for v in variants if key in v.params]
    vals = [v.params[key] for v in having]
    ok = [results.get(v.id) is not None and results[v.id].status == "passed" for v in having]
    distinct = {_group_key(x) for x in vals}
    if all(_numeric(x) for x in vals) and len(distinct) > _MAX_BINS_DISTINCT:
        xs = np.asarray(vals, dtype=float)
        edges = np.linspace(float(xs.min()), float(xs.max()), 7)
        out: list[dict[str, Any]] = []
        for i in range(6):
            lo, hi = float(edges[i]), float(edges[i + 1])
            inside = (xs >= lo) & ((xs < hi) if i < 5 else (xs <= hi))
            n = int(inside.sum())
            p = int(sum(o for o, m in zip(ok, inside) if m))
            out.append({"value": f"[{lo:.4g}, {hi:.4g}{')' if i < 5 else ']'}", "x": (lo + hi) / 2,
                        "n": n, "passed": p, "rate": _rate(p, n)})
        return out
    by: dict[str, dict[str, Any]] = {}
    for x, o in zip(vals, ok):
        x = float(x) if _numeric(x) else x
        g = by.setdefault(_group_key(x), {"value": _label(x), "x": x, "n": 0, "passed": 0})
        g["n"] += 1
        g["passed"] += int(o)

    def order(g: dict[str, Any]) -> tuple[int, float, str]:
        x = g["x"]
        return (0, float(x), "") if _numeric(x) else (1, 0.0, str(g["value"]))

    groups = sorted(by.values(), key=order)
    for g in groups:
        g["rate"] = _rate(g["passed"], g["n"])
    return groups


def write_plot(
    path: Path, title: str, variants: Sequence[Variant], results: Mapping[str, VariantResult],
    faults: Mapping[str, Any],
) -> None:
    """``campaign.png``: pass rate per parameter value (top row), each numeric criterion
    against each swept parameter (one row per criterion, pass ● / fail ×), and, with
    faults, the detection rate per kind and the latency histogram."""
    # heavy (≈ 0.5 s): matplotlib is loaded only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy, see above

    params = _swept(variants)[:6] or ["scenario"]
    crit_values: dict[str, set[float]] = {}
    for v in sorted(variants, key=lambda v: v.id):
        r = results.get(v.id)
        for c in (r.summary or {}).get("criteria", []) if r is not None else []:
            if _numeric(c.get("value")):
                crit_values.setdefault(str(c.get("name")), set()).add(float(c["value"]))
    # criteria whose value is the same in every run (0 E2E errors, ...) say nothing here
    crit_names = [n for n, vals in crit_values.items() if len(vals) >= 2]
    shown = crit_names[:6]
    fault_row = int(faults.get("injected", 0)) > 0
    nrows = 1 + len(shown) + int(fault_row)
    ncols = max(len(params), 2 if fault_row else 1)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols, 2.4 * nrows + 0.9),
                             squeeze=False, constrained_layout=True)
    for ax in axes.flat:
        ax.set_visible(False)

    def categorical(key: str) -> tuple[bool, list[str]]:
        vals = [v.params[key] for v in variants if key in v.params]
        if all(_numeric(x) for x in vals):
            return False, []
        return True, sorted({_label(x) for x in vals})

    for j, key in enumerate(params):
        ax = axes[0][j]
        ax.set_visible(True)
        groups = _groups(variants, results, key)
        xs = range(len(groups))
        rates = [g["rate"] or 0.0 for g in groups]
        ax.bar(xs, rates, color=["tab:green" if r == 1.0 else "tab:orange" if r > 0 else
                                 "tab:red" for r in rates])
        for xi, g in zip(xs, groups):
            ax.text(xi, min(rates[xi], 0.92) + 0.03, f"{g['passed']}/{g['n']}", ha="center",
                    fontsize=7)
        ax.set_xticks(list(xs), [str(g["value"]) for g in groups], fontsize=7,
                      rotation=30 if len(groups) > 4 else 0)
        ax.set_ylim(0, 1.08)
        ax.set_title(f"pass rate by {key}", fontsize=8)
        ax.grid(True, axis="y", lw=0.3)
    for i, cname in enumerate(shown, 1):
        for j, key in enumerate(params):
            ax = axes[i][j]
            ax.set_visible(True)
            cat, labels = categorical(key)
            pts: dict[bool, tuple[list[float], list[float]]] = {True: ([], []), False: ([], [])}
            limits = set()
            for v in variants:
                r = results.get(v.id)
                crit = next((c for c in (r.summary or {}).get("criteria", [])
                             if c.get("name") == cname), None) if r is not None else None
                if crit is None or not _numeric(crit.get("value")) or key not in v.params:
                    continue
                p = v.params[key]
                x = float(labels.index(_label(p))) if cat else float(p)
                pts[bool(crit.get("passed"))][0].append(x)
                pts[bool(crit.get("passed"))][1].append(float(crit["value"]))
                limits.add(_canonical(crit.get("limit")))
            if not pts[True][0] and not pts[False][0]:
                ax.set_visible(False)  # the criterion and the parameter share no variant
                continue
            ax.scatter(*pts[True], s=14, c="tab:green", marker="o", label="pass")
            ax.scatter(*pts[False], s=22, c="tab:red", marker="x", label="fail")
            if len(limits) == 1:
                lim = json.loads(next(iter(limits)))
                for y in (lim if isinstance(lim, list) else [lim]):
                    if _numeric(y):
                        ax.axhline(float(y), color="0.4", lw=0.8, ls="--")
            if cat:
                ax.set_xticks(range(len(labels)), labels, fontsize=7)
            ax.set_title(f"{cname} vs {key}", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(True, lw=0.3)
    if fault_row:
        ax = axes[nrows - 1][0]
        ax.set_visible(True)
        by_kind = faults.get("by_kind", {})
        kinds = list(by_kind)
        ax.bar(range(len(kinds)), [by_kind[k]["detection_rate"] or 0.0 for k in kinds],
               color="tab:blue")
        ax.set_xticks(range(len(kinds)), kinds, fontsize=7)
        ax.set_ylim(0, 1.05)
        ax.set_title("detection rate per fault kind", fontsize=8)
        ax = axes[nrows - 1][1]
        ax.set_visible(True)
        hist = faults.get("latency_cycles", {}).get("histogram", [])
        if hist:
            ax.bar([h["lo"] for h in hist], [h["count"] for h in hist],
                   width=[h["hi"] - h["lo"] for h in hist], align="edge", color="tab:purple")
        lat = faults.get("latency_cycles", {})
        ax.set_title(f"detection latency (cycles): p50 {_label(lat.get('p50'))}, "
                     f"p99 {_label(lat.get('p99'))}, max {_label(lat.get('max'))}", fontsize=8)
    more = len(crit_names) - len(shown)
    fig.suptitle(title + (f" ({more} more varying criteria in the table)" if more > 0 else ""),
                 fontsize=10)
    fig.savefig(path, dpi=80)
    plt.close(fig)


# ------------------------------------------------------------------------ campaign


@dataclass
class CampaignOutcome:
    """Result of :func:`run_campaign`.

    Attributes
    ----------
    status : int
        0 every floor holds, 1 a floor is broken, 130 interrupted.
    out_dir : Path
    summary : dict
        What ``campaign-summary.json`` holds.
    results : dict
        Variant id → :class:`VariantResult`.
    notes : list of str
        Remarks for the user (the spec changed since the last session, ...).
    """

    status: int
    out_dir: Path
    summary: dict[str, Any]
    results: dict[str, VariantResult]
    variants: list[Variant]
    notes: list[str] = field(default_factory=list)


class _NoBar:
    """The progress bar when none is shown."""

    def update(self, n: int = 1) -> None:
        """Nothing."""

    def set_postfix(self, **kw: Any) -> None:
        """Nothing."""

    def close(self) -> None:
        """Nothing."""


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _read_manifest(out_dir: Path, spec: CampaignSpec) -> dict[str, Any] | None:
    """The folder's manifest (None for a new or empty folder); refuse other content."""
    if out_dir.exists() and not out_dir.is_dir():
        raise CampaignError(f"--out {str(out_dir)!r} is a file; expected a folder")
    path = out_dir / MANIFEST
    if not path.is_file():
        if out_dir.is_dir() and any(out_dir.iterdir()):
            raise CampaignError(f"--out {str(out_dir)!r} is not empty and holds no {MANIFEST}; "
                                "expected a new or empty folder, or a campaign folder")
        return None
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise CampaignError(f"{path}: unreadable manifest ({e}); expected a campaign folder"
                            ) from None
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise CampaignError(f"{path}: not a {FORMAT} manifest")
    if m.get("name") != spec.name:
        raise CampaignError(f"--out {str(out_dir)!r} holds campaign {m.get('name')!r}; expected "
                            f"{spec.name!r} (choose another --out)")
    return m


def _check_parallel_bus(bus: str, parallel: bool) -> None:
    try:
        spec = parse_bus_spec(bus)
    except TransportError as e:
        raise CampaignError(f"--bus: {e}") from None
    if shared_medium(spec) and parallel:
        raise CampaignError(f"bus {spec} is shared by every run: parallel variants would hear "
                            "each other; expected virtual or udp_multicast (a private port per "
                            "run), or --jobs 1")


def _manifest(spec: CampaignSpec, variants: Sequence[Variant],
              results: Mapping[str, VariantResult], old: Mapping[str, Any] | None,
              session: Mapping[str, Any], bus: str) -> dict[str, Any]:
    sessions = list(old.get("sessions", [])) if old else []
    return {
        "format": FORMAT, "name": spec.name, "description": spec.description,
        "spec": spec.source, "spec_sha256": spec.sha256, "bus": bus,
        "created_utc": old.get("created_utc", session["started_utc"]) if old
        else session["started_utc"],
        "updated_utc": _now(),
        "sessions": [*sessions, dict(session)],
        "variants": [
            {"id": v.id, "scenario": v.scenario, "values": dict(v.values),
             "sweeps": list(v.sweeps), "run_dir": f"{RUNS}/{v.id}",
             "status": results[v.id].status if v.id in results else "pending",
             "resumed": results[v.id].resumed if v.id in results else False,
             "error": results[v.id].error if v.id in results else None}
            for v in sorted(variants, key=lambda v: v.id)],
    }


def run_campaign(
    spec: CampaignSpec,
    *,
    out_dir: Path | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    executor: Executor | None = None,
    bus: str | None = None,
    report: bool = False,
    rerun: bool = False,
    progress: bool | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> CampaignOutcome:
    """Run (or resume) a campaign and write its folder (see the module docstring).

    Parameters
    ----------
    out_dir
        Campaign folder (default ``campaigns/<name>``): new, empty, or one of this
        campaign (resumed).
    jobs
        Local processes (default: every core this process may use; 1: in this process).
    scheduler
        ``tcp://HOST:PORT`` of a Dask scheduler instead of the local pool.
    executor
        Any :class:`Executor` (overrides ``jobs`` and ``scheduler``).
    bus
        Overrides the spec's bus.
    report
        Write each run's ``report.png`` (off by default: slower).
    rerun
        Run every variant again, even those with a valid run folder.
    progress
        tqdm progress bar on stderr (None: when stderr is a terminal).
    clock
        Wall clock of the campaign (s), injectable for tests.

    Raises
    ------
    CampaignError
        Bad spec values, an unusable folder, an executor that cannot start.
    """
    variants = expand(spec)
    out = out_dir if out_dir is not None else Path("campaigns") / spec.name
    old = _read_manifest(out, spec)
    out.mkdir(parents=True, exist_ok=True)
    (out / RUNS).mkdir(exist_ok=True)
    notes: list[str] = []
    if old is not None and old.get("spec_sha256") != spec.sha256:
        notes.append(f"the spec changed since the last session of {out} (hash "
                     f"{str(old.get('spec_sha256'))[:12]} → {spec.sha256[:12]}); run folders "
                     "whose scenario is unchanged are reused")
    run_bus = bus if bus is not None else spec.bus
    if executor is None:
        executor = DaskExecutor(scheduler) if scheduler else LocalExecutor(jobs)
    results: dict[str, VariantResult] = {}
    tasks: list[VariantTask] = []
    for v in variants:
        rd = out / RUNS / v.id
        stored = None if rerun else stored_summary(rd, v.scenario_data)
        if stored is not None:
            results[v.id] = VariantResult(
                v.id, "passed" if stored["passed"] else "failed", compact_summary(stored),
                resumed=True)
        else:
            tasks.append(VariantTask(v.id, _plain(v.params), _plain(v.scenario_data), v.source,
                                     run_bus, str(rd.resolve()), report))
    parallel = executor.kind != "local" or (isinstance(executor, LocalExecutor)
                                            and min(executor.jobs, len(tasks)) > 1)
    _check_parallel_bus(run_bus, parallel)
    session: dict[str, Any] = {"started_utc": _now(), "executor": executor.kind,
                               "workers": None, "ran": 0, "resumed": len(results),
                               "wall_time_s": None, "interrupted": False}
    manifest_path = out / MANIFEST
    _atomic_write(manifest_path, json.dumps(
        _manifest(spec, variants, results, old, session, run_bus), indent=1) + "\n")

    show = progress if progress is not None else bool(getattr(sys.stderr, "isatty",
                                                              lambda: False)())
    bar: Any = _NoBar()
    if show:
        class Bar(tqdm):  # type: ignore[misc]
            # no monitor thread (tqdm starts one per process, even for a disabled bar, and
            # never ends it): variants finish seconds apart, nothing for it to adjust
            monitor_interval = 0

        bar = Bar(total=len(tasks), desc=spec.name, unit="variant", file=sys.stderr,
                  dynamic_ncols=True)
    counts = {"passed": 0, "failed": 0, "error": 0}
    last_write = [time.monotonic()]

    def on_result(res: VariantResult) -> None:
        results[res.variant_id] = res
        session["ran"] += 1
        if res.status in counts:
            counts[res.status] += 1
        bar.update(1)
        bar.set_postfix(passed=counts["passed"], failed=counts["failed"],
                        errors=counts["error"], refresh=False)
        if time.monotonic() - last_write[0] >= 1.0:
            last_write[0] = time.monotonic()
            _atomic_write(manifest_path, json.dumps(
                _manifest(spec, variants, results, old, session, run_bus), indent=1) + "\n")

    interrupted = False
    t0 = clock()
    try:
        executor.run(tasks, on_result)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    wall = clock() - t0
    session.update(workers=executor.workers, wall_time_s=wall, interrupted=interrupted)
    _atomic_write(manifest_path, json.dumps(
        _manifest(spec, variants, results, old, session, run_bus), indent=1) + "\n")

    columns, rows = table(variants, results)
    write_csv(out / RESULTS_CSV, columns, rows)
    parquet = write_parquet(out / RESULTS_PARQUET, columns, rows)
    _write_timings(out / TIMINGS_CSV, variants, results)

    done = [results[v.id] for v in variants if v.id in results]
    n_pass = sum(r.status == "passed" for r in done)
    n_fail = sum(r.status == "failed" for r in done)
    n_err = sum(r.status == "error" for r in done)
    faults = aggregate_faults(
        [{**r.summary, "variant": r.variant_id} for r in sorted(done, key=lambda r: r.variant_id)
         if r.summary is not None])
    floors = judge(spec.verdict, variants=len(variants), passed=n_pass, errors=n_err,
                   faults=faults)
    ran = [r for r in done if not r.resumed]
    variant_time = sum(r.wall_s or 0.0 for r in ran)
    swept = _swept(variants)
    crit_stats: dict[str, dict[str, Any]] = {}
    for r in sorted(done, key=lambda r: r.variant_id):
        for c in (r.summary or {}).get("criteria", []):
            st = crit_stats.setdefault(str(c.get("name")), {"n": 0, "passed": 0, "values": []})
            st["n"] += 1
            st["passed"] += int(bool(c.get("passed")))
            if _numeric(c.get("value")):
                st["values"].append(float(c["value"]))
    for st in crit_stats.values():
        vals = st.pop("values")
        st.update(min=min(vals) if vals else None, max=max(vals) if vals else None)
    summary: dict[str, Any] = {
        "format": FORMAT, "name": spec.name, "description": spec.description,
        "spec": spec.source, "spec_sha256": spec.sha256, "bus": run_bus,
        "variants": len(variants), "ran": len(ran), "resumed": len(done) - len(ran),
        "pending": len(variants) - len(done), "passed": n_pass, "failed": n_fail,
        "errors": n_err, "pass_rate": _rate(n_pass, len(variants)),
        "interrupted": interrupted, "swept": swept,
        "pass_rate_by_parameter": {
            k: [{kk: g[kk] for kk in ("value", "n", "passed", "rate")}
                for g in _groups(variants, results, k)] for k in swept},
        "criteria": crit_stats,
        "faults": faults,
        "verdict": {"passed": all(f["passed"] for f in floors) and not interrupted,
                    "floors": floors},
        "timing": {
            "executor": executor.kind, "workers": executor.workers, "wall_time_s": wall,
            "variants_run": len(ran),
            "variants_per_s": len(ran) / wall if wall > 0 and ran else None,
            "variant_time_s": variant_time,
            "speedup_vs_serial": variant_time / wall if wall > 0 and ran else None,
        },
        "files": {"manifest": MANIFEST, "table": RESULTS_CSV,
                  "parquet": RESULTS_PARQUET if parquet else None, "timings": TIMINGS_CSV,
                  "plot": PLOT_PNG, "runs": RUNS},
    }
    write_plot(out / PLOT_PNG, f"{spec.name}: {n_pass}/{len(variants)} passed, {n_fail} failed, "
               f"{n_err} errors", variants, results, faults)
    _atomic_write(out / SUMMARY_JSON, json.dumps(_strict_json(summary), indent=1) + "\n")
    status = 130 if interrupted else (0 if summary["verdict"]["passed"] else 1)
    return CampaignOutcome(status, out, summary, results, variants, notes)


def _strict_json(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): _strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict_json(v) for v in obj]
    return obj

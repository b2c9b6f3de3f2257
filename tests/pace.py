"""The pace a realtime test runs at, measured on this machine before the test judges.

A realtime test judges the product only when the machine can carry the run: the
plant and the ECU must each do a tick's work well within their period. A machine
three times slower than the one a test was written on cannot do the eps plant's
1 kHz tick in 1 ms (work p99 1.27 ms there); at pace ``R`` (``--pace``, simulated
seconds per wall second) every period is ``1/R`` times longer, and the functional
result of the run — safe state, recovery, replay exactness, DTCs, all judged in
the run's own simulated time — is the same.

:func:`realtime_pace` finds the pace: a short calibration run of the test's
system (its bundled scenario, shortened: :data:`CAL_SCENARIO`) in
realtime on the test's kind of bus, plant and ECU as the test runs them, at the
largest pace of :data:`LADDER` first. It reads the work per tick of both nodes
from the run's summary (``nodes.*.timing.work_p99_us``, the time from a tick's
wake-up to the end of its work) and keeps the pace when both p99 are at most
:data:`WORK_BUDGET` of their period at that pace; otherwise it goes down the
ladder to the rung the measured work predicts and measures again there. The
result is cached per system, kind of bus and background for the session.

Where no pace down to :data:`FLOOR` is kept, :meth:`PaceFit.require` skips the
test with the measured figures: it never passes, and never fails, because the
machine is slow. Every other failure of the test stands.

``STEER_SIL_WORK_FACTOR=3`` (:data:`steer_sil.harness.nodes.clock.WORK_FACTOR_ENV`)
stretches every plant and ECU tick's work to three times its measured duration:
the suite run that way shows what a machine three times slower does to these
tests (docs/testing.md).
"""

from __future__ import annotations

import contextlib
import math
import tempfile
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import load_scenario
from steer_sil.harness.transport import capabilities

#: Paces tried, largest first.
LADDER = (1.0, 0.5, 0.2, 0.1, 0.05)
#: The lowest pace a realtime test runs at; below it the test is skipped.
FLOOR = LADDER[-1]
#: Work p99 of each node at most this fraction of its period (at the pace).
WORK_BUDGET = 0.4
#: The bundled scenario a system is calibrated with, and its values for a short run
#: (0.5 s of simulated time; the e-bus 1 s, its torque starts at 0.7 s; the tractor 1 s,
#: its 100 Hz ECU and its first set point only).
CAL_SCENARIO: dict[str, tuple[str, dict[str, Any]]] = {
    "eps": ("eps-standstill-sine", {"duration_s": 0.5}),
    "ebus": ("ebus-turn-in-place-8x5", {"duration_s": 1.0}),
    "tractor": ("tractor-track", {"duration_s": 1.0, "guidance.set_points": [[0.5, 5.0]],
                                  "guidance.sine_start_s": 0.9}),
}

Background = Callable[[str, float], AbstractContextManager[Any]]
"""``background(bus, pace)``: a context manager that loads the bus while the run goes."""


@dataclass(frozen=True, slots=True)
class NodeWork:
    """One node's work per tick in a calibration run (µs of wall time)."""

    period_us: float
    work_p99_us: float
    overruns_work: int

    @property
    def share(self) -> float:
        """Work p99 / period."""
        return self.work_p99_us / self.period_us if self.period_us > 0 else math.inf

    def kept(self) -> bool:
        return math.isfinite(self.work_p99_us) and self.share <= WORK_BUDGET


@dataclass(frozen=True, slots=True)
class Trial:
    """A calibration run at one pace."""

    pace: float
    plant: NodeWork
    ecu: NodeWork | None

    def kept(self) -> bool:
        return self.plant.kept() and (self.ecu is None or self.ecu.kept())

    def describe(self) -> str:
        def one(name: str, w: NodeWork | None) -> str:
            if w is None:
                return f"{name} not measured"
            return (f"{name} work p99 {w.work_p99_us:.0f} us of {w.period_us:.0f} us "
                    f"({w.share:.0%}), {w.overruns_work} work overruns")
        return f"{self.pace:g}: {one('plant', self.plant)}, {one('ECU', self.ecu)}"


@dataclass(frozen=True, slots=True)
class PaceFit:
    """The pace found for a system on a kind of bus, with the calibration trials."""

    system: str
    bus: str
    pace: float | None
    trials: tuple[Trial, ...]
    work_factor: float

    def describe(self) -> str:
        head = "no pace" if self.pace is None else f"pace {self.pace:g}"
        factor = f", work factor {self.work_factor:g}" if self.work_factor != 1 else ""
        return (f"{head} for {self.system} on {self.bus} (work p99 within "
                f"{WORK_BUDGET:.0%} of the period{factor}; "
                + "; ".join(t.describe() for t in self.trials) + ")")

    def require(self) -> float:
        """The pace; skip the test with the figures when none down to the floor is kept."""
        if self.pace is None:
            pytest.skip(f"this machine keeps no pace down to {FLOOR:g}: {self.describe()}")
        return self.pace


_CACHE: dict[tuple[str, str, str], PaceFit] = {}
"""The paces found in this session: (system, bus, background@start)."""


def _node_work(summary: dict[str, Any], node: str) -> NodeWork | None:
    t = (summary.get("timing") or {}).get(node) or {}
    if not t:
        return None
    p99 = t.get("work_p99_us")
    return NodeWork(float(t.get("period_us", math.nan)),
                    math.inf if p99 is None else float(p99), int(t.get("overruns_work", 0)))


def _calibrate(system: str, bus: str, pace: float,
               background: Background | None) -> tuple[Trial, float]:
    name, values = CAL_SCENARIO[system]
    scen = load_scenario(name).with_values(values)
    with tempfile.TemporaryDirectory(prefix="steer-sil-pace-") as tmp, contextlib.ExitStack() \
            as stack:
        if background is not None:
            stack.enter_context(background(bus, pace))
        out = run_scenario(scen, bus=bus, mode=Mode.REALTIME, pace=pace,
                           out_dir=Path(tmp) / "run", report=False)
    s = out.summary
    plant = _node_work(s, "plant")
    if plant is None:
        raise AssertionError(f"the calibration run at pace {pace:g} has no plant timing: "
                             f"{s['reason']}")
    factor = float((s.get("timing") or {}).get("plant", {}).get("work_factor", 1.0))
    return Trial(pace, plant, _node_work(s, "ecu")), factor


def _next_rung(trial: Trial) -> float | None:
    """The largest rung below ``trial.pace`` at which the measured work would fit."""
    shares = [trial.plant.share] + ([trial.ecu.share] if trial.ecu is not None else [])
    worst = max(shares)
    lower = [p for p in LADDER if p < trial.pace]
    if not lower:
        return None
    if not math.isfinite(worst):
        return lower[0]
    fits = [p for p in lower if worst * p / trial.pace <= WORK_BUDGET]
    return fits[0] if fits else lower[-1]


def realtime_pace(system: str, bus: str, *, background: Background | None = None,
                  background_key: str = "", start: float = LADDER[0]) -> PaceFit:
    """The largest pace of :data:`LADDER` at which this machine carries ``system`` on ``bus``.

    Parameters
    ----------
    system
        The system's registry name (``eps``, ``ebus``, ``tractor``).
    bus
        The bus spec the test runs on (``virtual``, ``udp_multicast[:group:port]``); the
        calibration uses the same kind of bus (and this spec, when it names a port).
    background
        Started around every calibration run (a load generator at the pace), for a
        test that runs with one.
    background_key
        Names the background in the cache (a test with a background calibrates on
        its own bus spec).
    start
        The largest pace to try (a rung of :data:`LADDER`; a test that knows a lower
        bound of its own starts there).
    """
    if start not in LADDER:
        raise ValueError(f"start must be a pace of {LADDER}, got {start!r}")
    kind = bus.split(":", 1)[0]
    key = (system, kind if not background_key else bus, f"{background_key}@{start:g}")
    if key in _CACHE:
        return _CACHE[key]
    in_process = capabilities(bus).in_process
    spec = bus if (":" in bus and not in_process) else (
        "virtual:pace-calibration" if in_process else bus)
    trials: list[Trial] = []
    factor = 1.0
    pace: float | None = start
    found: float | None = None
    while pace is not None:
        trial, factor = _calibrate(system, spec, pace, background)
        trials.append(trial)
        if trial.kept():
            found = pace
            break
        pace = _next_rung(trial)
    fit = PaceFit(system, kind, found, tuple(trials), factor)
    _CACHE[key] = fit
    return fit


"""The Python API: run a scenario from code and get its result as arrays.

:func:`run` is ``steer-sil run`` as a function, with the defaults a script or a
test wants: the in-process ``virtual`` bus (plant, ECU and recorder as threads;
fast, no ports), lockstep, no report picture, a temporary run folder that is
kept on the result::

    >>> import steer_sil
    >>> r = steer_sil.run("eps-standstill-sine", duration_s=1.5)   # doctest: +SKIP
    >>> r.passed, r.criteria["torque_tracking"].value              # doctest: +SKIP
    (True, 0.0066)
    >>> r.signals["TAS_Torque.HandTorque"].max()                   # doctest: +SKIP
    2.27

Scenario keys are overridden by a mapping of dotted keys
(``{"driver.amplitude_deg": 90}``), by keyword arguments for ``[scenario]`` keys
(``duration_s=2.0``), or by keyword arguments with ``__`` for the dot
(``driver__amplitude_deg=90``); every override is validated like a scenario
file (a misspelt key is a :class:`~steer_sil.harness.scenario.model.ScenarioError`).
:func:`scenario` builds a :class:`~steer_sil.harness.scenario.model.Scenario` the same
way, from TOML-shaped tables built in code or from a bundled one.

The result (:class:`RunResult`) carries the summary (the dict of
``summary.json``), ``passed``, ``status`` (the CLI's exit status), the run
folder, the criteria as :class:`~steer_sil.harness.systems.base.Criterion` objects by
name, and, read from the run folder when first asked for, the decoded signals
(``decoded_signals.csv``: one float array per ``Message.Signal`` column plus
``t_s``, NaN before a message's first frame) and the plant truth
(``plant_truth.csv``, one array per column).
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from steer_sil.harness.cli.commands.run import ProgressLine
from steer_sil.harness.nodes.ecu import load_ecu_class
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.analysis import load_truth
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import Scenario, ScenarioError, load_scenario
from steer_sil.harness.systems.base import Criterion

if TYPE_CHECKING:
    import numpy.typing as npt

    from steer_sil.harness.run.launcher import Progress

    Array = npt.NDArray[np.float64]

__all__ = ["RUN_OPTIONS", "RunResult", "run", "scenario"]

RUN_OPTIONS = ("bus", "mode", "out_dir", "ecu_class", "quiet", "report", "pace", "overwrite",
               "progress")
"""Keyword arguments of :func:`run` that are run options, not scenario keys."""


def _override_keys(overrides: Mapping[str, Any] | None, keys: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted scenario keys from a mapping and keyword arguments (``__`` for the dot)."""
    out: dict[str, Any] = dict(overrides or {})
    for key, value in keys.items():
        out[key.replace("__", ".")] = value
    return out


def scenario(
    base: str | Path | Mapping[str, Any] | Scenario,
    overrides: Mapping[str, Any] | None = None,
    /,
    **keys: Any,
) -> Scenario:
    """A validated scenario, built in code.

    Parameters
    ----------
    base
        TOML-shaped tables (``{"scenario": {"name": ..., "system": "eps",
        "duration_s": 2.0}, "driver": {...}}``), a bundled scenario name, a
        ``.toml`` path, or a Scenario.
    overrides
        Dotted keys replacing values of ``base``: ``{"driver.amplitude_deg": 90}``.
    **keys
        More overrides: ``duration_s=2.0`` (a ``[scenario]`` key),
        ``driver__amplitude_deg=90`` (``__`` stands for the dot).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        A missing table or key, an unknown key or a bad value (one line).

    Examples
    --------
    >>> s = scenario({"scenario": {"name": "mine", "system": "eps", "duration_s": 2.0},
    ...               "driver": {"amplitude_deg": 90.0}})
    >>> s.name, s.duration_s, s.data["driver"]["amplitude_deg"]
    ('mine', 2.0, 90.0)
    >>> scenario("eps-standstill-sine", {"driver.amplitude_deg": 45.0}, duration_s=1.0).duration_s
    1.0
    """
    return _make_scenario(base, _override_keys(overrides, keys))


def _make_scenario(base: str | Path | Mapping[str, Any] | Scenario,
                   values: Mapping[str, Any]) -> Scenario:
    scen = load_scenario(base)
    return scen.with_values(values) if values else scen


class RunResult:
    """The result of :func:`run` (see the module docstring).

    Attributes
    ----------
    scenario : Scenario
        The scenario as run (overrides applied).
    summary : dict
        ``summary.json`` as a dict.
    status : int
        Exit status of ``steer-sil run``: 0 passed, 1 failed, 130 interrupted.
    run_dir : Path
        The run folder (kept: a temporary folder by default).
    tester : object
        What the ``sil`` fixture's ``uds`` tester returned (None otherwise).
    """

    def __init__(self, scenario: Scenario, summary: dict[str, Any], status: int,
                 run_dir: Path) -> None:
        self.scenario = scenario
        self.summary = summary
        self.status = status
        self.run_dir = run_dir
        self.tester: Any = None

    @property
    def passed(self) -> bool:
        """Whether every pass criterion held (and the run was not interrupted)."""
        return bool(self.summary.get("passed"))

    @property
    def reason(self) -> str:
        """One line: why the run passed or failed."""
        return str(self.summary.get("reason", ""))

    @property
    def criteria(self) -> dict[str, Criterion]:
        """The criteria of the run by name, in the summary's order."""

        return {c["name"]: Criterion(c["name"], c["description"], c["value"], c["limit"],
                                     bool(c["passed"]), c.get("note", ""))
                for c in self.summary.get("criteria", [])}

    @property
    def failed(self) -> list[str]:
        """Names of the criteria that did not hold."""
        return [name for name, c in self.criteria.items() if not c.passed]

    @property
    def metrics(self) -> dict[str, Any]:
        """The system's metrics (``summary["metrics"]``)."""
        metrics: dict[str, Any] = self.summary.get("metrics", {})
        return metrics

    @cached_property
    def signals(self) -> dict[str, Array]:
        """``decoded_signals.csv``: ``"t_s"`` and one array per ``"Message.Signal"``.

        Physical units of the DBC; one row per tick in lockstep (per
        ``row_message`` frame in realtime); NaN before a message's first frame.
        """
        return _read_csv_columns(self.run_dir / "decoded_signals.csv")

    @cached_property
    def truth(self) -> dict[str, Array]:
        """``plant_truth.csv``: the plant's internal states, one array per column (SI)."""

        return load_truth(self.run_dir / "plant_truth.csv")

    def signal(self, message: str, signal: str) -> tuple[Array, Array]:
        """``(t_s, values)`` of one decoded signal.

        Raises
        ------
        KeyError
            No such column (the message names are those of the system's DBC).
        """
        key = f"{message}.{signal}"
        if key not in self.signals:
            raise KeyError(f"no signal {key!r} in {self.run_dir / 'decoded_signals.csv'}")
        return self.signals["t_s"], self.signals[key]

    def __bool__(self) -> bool:
        return self.passed

    def __repr__(self) -> str:
        verdict = "passed" if self.passed else "failed"
        return f"<RunResult {self.scenario.name!r} {verdict}: {self.reason}; {self.run_dir}>"


def _read_csv_columns(path: Path) -> dict[str, Array]:
    if not path.is_file():
        return {}
    with path.open(encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    if header == [""]:
        return {}
    data = np.genfromtxt(path, delimiter=",", skip_header=1, dtype=np.float64, ndmin=2,
                         filling_values=np.nan)
    if data.size == 0:
        return {h: np.empty(0) for h in header}
    return {h: data[:, i].copy() for i, h in enumerate(header)}


def run(
    scenario: str | Path | Mapping[str, Any] | Scenario,
    overrides: Mapping[str, Any] | None = None,
    /,
    *,
    bus: str = "virtual",
    mode: str = "lockstep",
    out_dir: str | Path | None = None,
    ecu_class: type | str | None = None,
    quiet: bool = True,
    report: bool = False,
    pace: float = 1.0,
    overwrite: bool = False,
    progress: Progress | None = None,
    **keys: Any,
) -> RunResult:
    """Run a scenario and return its result.

    Parameters
    ----------
    scenario
        Bundled name, ``.toml`` path, TOML-shaped tables, or a Scenario.
    overrides
        Dotted scenario keys: ``{"driver.amplitude_deg": 90}``.
    bus
        ``"virtual"`` (default: plant, ECU and recorder as threads of this
        process), ``"udp_multicast"`` (three processes on a private host-local
        port), ``"socketcan:vcan0"``, ``"auto"``.
    mode
        ``"lockstep"`` (simulated time, deterministic; default) or ``"realtime"``.
    out_dir
        The run folder; default a new temporary folder (kept, see
        :attr:`RunResult.run_dir`).
    ecu_class
        A user ECU class, or ``"module:Class"`` / ``"path/file.py:Class"``.
    quiet
        False: the progress line on stderr, as the CLI shows it.
    report
        Also draw ``report.png`` (about a second).
    pace
        Realtime: simulated seconds per wall second.
    overwrite
        Empty a non-empty ``out_dir`` first.
    progress
        Called with the plant's progress figures (overrides ``quiet``).
    **keys
        Scenario overrides: ``duration_s=2.0``, ``driver__amplitude_deg=90``.

    Returns
    -------
    RunResult

    Raises
    ------
    ScenarioError
        A bad scenario or override (one line).
    EcuConfigError
        ``ecu_class`` cannot be loaded or is no ECU adapter.
    BusSpecError, TransportError, RunError
        The bus or a node could not be started.
    """

    try:
        time_mode = Mode(mode)
    except ValueError:
        raise ScenarioError(f"mode must be one of {', '.join(m.value for m in Mode)}, "
                            f"got {mode!r}") from None
    scen = _make_scenario(scenario, _override_keys(overrides, keys))
    cls = load_ecu_class(ecu_class) if isinstance(ecu_class, str) else ecu_class
    folder = Path(out_dir) if out_dir is not None else Path(
        tempfile.mkdtemp(prefix=f"steer-sil-{scen.name}-"))
    line: Any = None
    if progress is None and not quiet:
        line = ProgressLine()
        progress = line
    try:
        outcome = run_scenario(scen, bus=bus, mode=time_mode, out_dir=folder, report=report,
                               overwrite=overwrite or out_dir is None, ecu_class=cls, pace=pace,
                               progress=progress)
    finally:
        if line is not None:
            line.close()
    return RunResult(scen, outcome.summary, outcome.status, outcome.run_dir)

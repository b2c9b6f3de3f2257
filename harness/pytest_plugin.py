"""The pytest plugin of steer-sil: the ``sil`` fixture.

Installed with steer-sil (entry-point group ``pytest11``), so a user's test
needs no import and no conftest::

    def test_my_ecu_assists_at_standstill(sil):
        result = sil("eps-standstill-sine", ecu_class=MyEcu, duration_s=2.0)
        assert result.passed, result.reason

``sil(scenario, overrides=None, **kwargs)`` is :func:`steer_sil.run` in lockstep
with the run folder under the test's ``tmp_path`` (``sil-1-<scenario>``,
``sil-2-...`` for further runs); it returns the
:class:`~steer_sil.harness.api.RunResult`. Every keyword of
:func:`steer_sil.run` works (``bus``, ``ecu_class``, scenario keys, ...).

Options: ``--sil-bus SPEC`` sets the default bus of ``sil`` runs (default
``virtual``: threads in the test process; ``udp_multicast`` runs plant, ECU and
recorder as processes on a private port). When a test fails, its report gets
a section "steer-sil runs" with each run's folder, verdict and failed criteria.

pytest loads the module in every session of an environment where steer-sil is
installed; it imports the harness (python-can, cantools, numpy), not matplotlib.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

from steer_sil.harness.api import run

if TYPE_CHECKING:
    from steer_sil.harness.api import RunResult
    from steer_sil.harness.scenario.model import Scenario

__all__ = ["SilRunner", "pytest_addoption", "pytest_runtest_makereport", "sil"]

_RUNS = pytest.StashKey[list["RunResult"]]()


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--sil-bus``."""
    group = parser.getgroup("steer-sil")
    group.addoption("--sil-bus", default="virtual", metavar="SPEC",
                    help="bus of the runs of the 'sil' fixture (default: virtual, threads in "
                    "the test process; udp_multicast: processes on a private port)")


class SilRunner:
    """The callable the ``sil`` fixture returns (see the module docstring).

    Parameters
    ----------
    root : Path
        Where the run folders go (the test's ``tmp_path``).
    bus : str
        Default bus spec.
    record : callable
        Called with each result (for the failure report).
    """

    def __init__(self, root: Path, bus: str, record: Callable[[RunResult], None]) -> None:
        self.root = root
        self.bus = bus
        self._record = record
        self.runs: list[RunResult] = []

    def __call__(
        self,
        scenario: str | Path | Mapping[str, Any] | Scenario,
        overrides: Mapping[str, Any] | None = None,
        /,
        **kwargs: Any,
    ) -> RunResult:
        """Run ``scenario`` in lockstep under ``tmp_path``; the result."""

        if "out_dir" not in kwargs:
            name = _scenario_name(scenario)
            kwargs["out_dir"] = self.root / f"sil-{len(self.runs) + 1}-{name}"
        kwargs.setdefault("bus", self.bus)
        kwargs.setdefault("mode", "lockstep")
        result = run(scenario, overrides, **kwargs)
        self.runs.append(result)
        self._record(result)
        return result


def _scenario_name(scenario: object) -> str:
    if isinstance(scenario, (str, Path)):
        name = Path(str(scenario)).stem
    elif isinstance(scenario, Mapping):
        head = scenario.get("scenario")
        name = str(head.get("name", "scenario")) if isinstance(head, Mapping) else "scenario"
    else:
        name = str(getattr(scenario, "name", "scenario"))
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "scenario"


@pytest.fixture
def sil(request: pytest.FixtureRequest, tmp_path: Path) -> SilRunner:
    """Run steer-sil scenarios in lockstep under ``tmp_path``: ``sil(scenario, **kw)``."""
    runs = request.node.stash.setdefault(_RUNS, [])
    return SilRunner(tmp_path, str(request.config.getoption("--sil-bus")), runs.append)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, Any, None]:
    """A failed test that ran scenarios reports their folders and verdicts."""
    outcome = yield
    report: pytest.TestReport = outcome.get_result()
    runs = item.stash.get(_RUNS, [])
    if runs and report.failed and report.when == "call":
        lines = []
        for r in runs:
            verdict = "PASSED" if r.passed else "FAILED"
            failed = f" (failed: {', '.join(r.failed)})" if r.failed else ""
            lines.append(f"{r.scenario.name}: {verdict}{failed}: {r.reason}\n  {r.run_dir}")
        report.sections.append(("steer-sil runs", "\n".join(lines)))

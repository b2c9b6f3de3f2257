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

A tester during the run: ``sil(scenario, uds=fn)`` calls ``fn(client)`` in a
thread while the scenario runs, with ``client`` a udsoncan ``Client`` (can-isotp's
transport, :func:`~steer_sil.harness.diag.client.uds_client`) on the run's bus,
opened once the ECU answers TesterPresent; an exception in ``fn`` fails the
call after the run (so does a run that ended before its ECU answered), and
``fn``'s return value is the result's ``tester``. The requests go on the wall
clock: in lockstep they reach whatever tick the run is at (a lockstep run
usually goes faster than the clock); the scenario's ``[[diag]]`` steps are the
way to a request at a given tick::

    def test_a_clear_empties_the_dtc_memory(sil):
        def tester(uds):
            uds.clear_dtc(0xFFFFFF)
            return uds.get_dtc_by_status_mask(0x08).service_data.dtcs

        result = sil("eps-standstill-sine", duration_s=1.0, uds=tester)
        assert result.tester == []

``sil.uds(system)`` is the same client as a context manager on the bus of the
test's runs, for a test that drives its own threads. The runs of a test share one
bus of their own (a ``virtual`` channel, or a free ``udp_multicast`` port) so
that its tester hears them.

Options: ``--sil-bus SPEC`` sets the default bus of ``sil`` runs (default
``virtual``: threads in the test process; ``udp_multicast`` runs plant, ECU and
recorder as processes on a private port). When a test fails, its report gets
a section "steer-sil runs" with each run's folder, verdict and failed criteria.

pytest loads the module in every session of an environment where steer-sil is
installed; it imports the harness (python-can, cantools, numpy), not matplotlib.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import uuid
from collections.abc import Callable, Generator, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
from udsoncan.client import Client
from udsoncan.exceptions import TimeoutException

from steer_sil.harness import systems
from steer_sil.harness.api import run
from steer_sil.harness.can.diag import diag_ids
from steer_sil.harness.diag.client import uds_client
from steer_sil.harness.scenario.model import load_scenario
from steer_sil.harness.transport import open_bus, parse_bus_spec

if TYPE_CHECKING:
    from steer_sil.harness.api import RunResult
    from steer_sil.harness.scenario.model import Scenario

__all__ = ["SilRunner", "pytest_addoption", "pytest_runtest_makereport", "sil"]

_RUNS = pytest.StashKey[list["RunResult"]]()
PROBE_S = 0.1
"""P2 of the TesterPresent requests that wait for the ECU of a run to answer, s."""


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
        self._shared: str | None = None

    @property
    def shared_bus(self) -> str:
        """The bus of this test's runs with a tester: its own ``virtual`` channel, or a
        free ``udp_multicast`` port on the default group; other specs as given."""
        if self._shared is None:
            spec = parse_bus_spec(self.bus)
            if spec.interface == "virtual" and spec.channel in ("", "steer-sil"):
                self._shared = f"virtual:sil-{uuid.uuid4().hex[:12]}"
            elif spec.interface == "udp_multicast" and ":" not in self.bus.partition(":")[2]:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.bind(("", 0))
                    port = s.getsockname()[1]
                self._shared = f"udp_multicast:{spec.channel or '239.74.163.2'}:{port}"
            else:
                self._shared = self.bus
        return self._shared

    @contextlib.contextmanager
    def uds(self, system: str = "eps", *, functional: bool = False,
            p2_s: float = 1.0) -> Iterator[Client]:
        """A udsoncan ``Client`` on :attr:`shared_bus` for the bundled ECU of ``system``."""
        codec = systems.codec_for(systems.get(system))
        ids = diag_ids(codec.frame_ids)
        if ids is None:
            raise ValueError(f"the matrix of {system!r} has no diagnostic frames")
        bus = open_bus(self.shared_bus)
        try:
            with uds_client(bus, ids, system, functional=functional, p2_s=p2_s) as client:
                yield client
        finally:
            bus.shutdown()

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
        tester: Callable[[Client], Any] | None = kwargs.pop("uds", None)
        kwargs.setdefault("bus", self.bus if tester is None else self.shared_bus)
        kwargs.setdefault("mode", "lockstep")
        if tester is None:
            result = run(scenario, overrides, **kwargs)
        else:
            system = load_scenario(scenario).system
            result = self._with_tester(tester, system, scenario, overrides, kwargs)
        self.runs.append(result)
        self._record(result)
        return result

    def _with_tester(self, tester: Callable[[Client], Any], system: str,
                     scenario: Any, overrides: Mapping[str, Any] | None,
                     kwargs: dict[str, Any]) -> RunResult:
        done = threading.Event()
        out: dict[str, Any] = {}

        def work() -> None:
            try:
                with self.uds(system) as client:
                    client.set_config("p2_timeout", PROBE_S)
                    while not done.is_set():  # a request before the ECU is up is lost
                        try:
                            client.tester_present()
                            out["connected"] = True
                            break
                        except TimeoutException:
                            continue
                    client.set_config("p2_timeout", 1.0)
                    if out.get("connected"):
                        out["value"] = tester(client)
            except BaseException as e:  # raised in the test after the run
                out["error"] = e

        thread = threading.Thread(target=work, name="sil-uds-tester", daemon=True)
        thread.start()
        try:
            result = run(scenario, overrides, **kwargs)
        finally:
            done.set()
            thread.join(60.0)
        if "error" in out:
            raise out["error"]
        if thread.is_alive():
            raise RuntimeError("the uds tester did not end within 60 s of the run's end")
        if not out.get("connected"):
            raise RuntimeError("the run ended before its ECU answered the uds tester "
                               "(TesterPresent); give the scenario more time")
        result.tester = out.get("value")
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

"""Shared pytest fixtures and guards.

Autouse guard ``_no_leaks``: a test fails (at teardown) if it leaves behind

* a bus opened with :func:`steer_sil.harness.transport.open_bus` and not shut down, or a
  python-can ``virtual`` channel it opened and left open,
* a thread it started that is still alive (after a bounded join),
* a child process (``multiprocessing.active_children()`` or, on Linux, any direct
  child listed in ``/proc/self/task/*/children``, which covers ``subprocess``;
  multiprocessing's resource tracker and forkserver are exempt).

Leaked resources are cleaned up before failing so one leak does not cascade into
the next tests.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
from collections.abc import Iterator
from multiprocessing import forkserver, resource_tracker
from pathlib import Path
from typing import Any

import can.interfaces.virtual
import pytest
from helpers import free_udp_port, strict_json

from steer_sil.harness import transport
from steer_sil.harness.transport.udp_multicast import DEFAULT_UDP_GROUP

#: Bounded wait for threads that are shutting down (e.g. a stopped Notifier), s.
_THREAD_JOIN_S = 2.0


def _child_pids() -> set[int]:
    pids: set[int] = set()
    for children in Path(f"/proc/{os.getpid()}/task").glob("*/children"):
        try:
            pids.update(int(pid) for pid in children.read_text().split())
        except OSError:
            continue
    return pids


def _infrastructure_pids() -> set[int]:
    """multiprocessing's long-lived helpers (resource tracker, forkserver): not leaks."""
    pids: set[int] = set()
    for module, attr, pid_attr in (
        (resource_tracker, "_resource_tracker", "_pid"),
        (forkserver, "_forkserver", "_forkserver_pid"),
    ):
        pid = getattr(getattr(module, attr, None), pid_attr, None)
        if isinstance(pid, int):
            pids.add(pid)
    return pids


def _leaks(
    threads_before: set[threading.Thread],
    children_before: set[int],
    virtual_before: set[str],
) -> list[str]:
    problems: list[str] = []

    buses = transport.open_buses()
    if buses:
        names = ", ".join(f"{type(bus).__name__}({bus.channel_info})" for bus in buses)
        problems.append(f"{len(buses)} open bus(es) not shut down: {names}")
        for bus in buses:
            bus.shutdown()
    virtual_channels = sorted(_virtual_channels() - virtual_before)
    if virtual_channels:
        problems.append(f"python-can virtual channel(s) still open: {virtual_channels}")

    new_threads = [t for t in threading.enumerate() if t not in threads_before and t.is_alive()]
    for thread in new_threads:
        thread.join(_THREAD_JOIN_S / max(1, len(new_threads)))
    alive = [t.name for t in new_threads if t.is_alive()]
    if alive:
        problems.append(f"thread(s) still running: {alive}")

    mp_children = multiprocessing.active_children()
    if mp_children:
        problems.append(f"multiprocessing children still alive: {mp_children}")
        for child in mp_children:
            child.kill()
            child.join(_THREAD_JOIN_S)
    known = children_before | _infrastructure_pids() | {c.pid for c in mp_children}
    other = sorted(_child_pids() - known)
    if other:
        problems.append(f"child process(es) not waited for: pids {other}")
        for pid in other:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
    return problems


def _virtual_channels() -> set[str]:
    return {str(name) for name in can.interfaces.virtual.channels}


@pytest.fixture(autouse=True)
def _no_leaks() -> Iterator[None]:
    """Fail the test if it leaks buses, threads or child processes."""
    threads_before = set(threading.enumerate())
    children_before = _child_pids()
    virtual_before = _virtual_channels()
    yield
    problems = _leaks(threads_before, children_before, virtual_before)
    if problems:
        pytest.fail("resource leak: " + "; ".join(problems), pytrace=False)


@pytest.fixture
def udp_bus_spec() -> transport.BusSpec:
    """A host-local udp_multicast spec on a port no other test (or process) uses now.

    Tests and concurrent runs on the same host would hear each other on the default
    group and port; a port the kernel just handed out as free keeps them apart.
    """
    return transport.BusSpec("udp_multicast", DEFAULT_UDP_GROUP, free_udp_port())


def _check_summaries(root: Path) -> list[str]:
    """summary.json files under ``root`` that are not strict JSON, or, in a run folder, do
    not validate against the run summary's schema (messages)."""
    import jsonschema

    from steer_sil.harness.run.summary import summary_schema

    schema = summary_schema()
    problems = []
    for path in sorted(root.rglob("summary.json")):
        try:
            data = strict_json(path)
            if path.with_name("scenario.toml").is_file():  # a run folder: the run summary
                jsonschema.validate(data, schema)
        except (ValueError, jsonschema.ValidationError) as e:
            msg = e.message if isinstance(e, jsonschema.ValidationError) else str(e)
            problems.append(f"{path}: {msg}")
    return problems


@pytest.fixture(autouse=True)
def _summaries_are_strict_and_valid(request: pytest.FixtureRequest) -> Iterator[None]:
    """Every summary.json a test writes under its tmp_path is strict JSON and valid."""
    yield
    tmp = request.node.funcargs.get("tmp_path")
    if isinstance(tmp, Path):
        problems = _check_summaries(tmp)
        if problems:
            pytest.fail("invalid summary.json: " + "; ".join(problems), pytrace=False)


@pytest.fixture(autouse=True, scope="session")
def _all_summaries_are_strict_and_valid(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """At the end of the session: every summary.json under the session's temporary folder."""
    yield
    problems = _check_summaries(tmp_path_factory.getbasetemp())
    if problems:
        pytest.fail("invalid summary.json: " + "; ".join(problems[:5]), pytrace=False)


# ------------------------------------------------------------------ realtime tests run alone
#
# The suite runs on several workers (pytest-xdist, ``-n`` in pyproject's addopts). A test
# marked ``realtime`` judges a run on the wall clock: it runs alone, while every other
# worker waits between its tests. Across the workers this is a readers-writer lock on two
# files (fcntl.flock): every other test holds the "run" lock shared; a realtime test first
# takes the "turnstile" (so that no new test starts) and then the run lock exclusively
# (once the tests running on the other workers have ended). The lock is held from the
# test's setup (module fixtures included) to its teardown.

_SHARED_ENV = "STEER_SIL_TEST_SHARED"
"""The folder the workers of one test session share (lock files, printed figures)."""


def _shared_dir(config: pytest.Config) -> Path | None:
    workerinput = getattr(config, "workerinput", None)
    if workerinput is not None:
        shared = workerinput.get("steer_sil_shared")
        return Path(shared) if shared else None
    shared = getattr(config, "_steer_sil_shared", None)
    return Path(shared) if shared else None


def pytest_configure(config: pytest.Config) -> None:
    if getattr(config, "workerinput", None) is None:  # the controller, or a plain run
        import tempfile

        config._steer_sil_shared = tempfile.mkdtemp(prefix="steer-sil-tests-")  # type: ignore[attr-defined]


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node: Any) -> None:
    """xdist: hand each worker the shared folder."""
    node.workerinput["steer_sil_shared"] = node.config._steer_sil_shared


def pytest_unconfigure(config: pytest.Config) -> None:
    shared = getattr(config, "_steer_sil_shared", None)
    if shared and getattr(config, "workerinput", None) is None:
        import shutil

        shutil.rmtree(shared, ignore_errors=True)


class _RunLock:
    """The readers-writer lock of the paragraph above (one per worker process)."""

    def __init__(self, folder: Path) -> None:
        self.turnstile = os.open(folder / "turnstile.lock", os.O_RDWR | os.O_CREAT, 0o600)
        self.run = os.open(folder / "run.lock", os.O_RDWR | os.O_CREAT, 0o600)

    @contextlib.contextmanager
    def hold(self, alone: bool) -> Iterator[None]:
        import fcntl

        fcntl.flock(self.turnstile, fcntl.LOCK_EX)
        if not alone:
            fcntl.flock(self.turnstile, fcntl.LOCK_UN)
        fcntl.flock(self.run, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        try:
            yield
        finally:
            fcntl.flock(self.run, fcntl.LOCK_UN)
            if alone:
                fcntl.flock(self.turnstile, fcntl.LOCK_UN)


_run_lock: _RunLock | None = None


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    global _run_lock
    folder = _shared_dir(item.config)
    if folder is None or getattr(item.config, "workerinput", None) is None:
        yield  # one process: nothing else runs meanwhile
        return
    if _run_lock is None:
        _run_lock = _RunLock(folder)
    with _run_lock.hold(item.get_closest_marker("realtime") is not None):
        yield


# ------------------------------------------------------------------ figures for the CI log


@pytest.fixture
def figures(request: pytest.FixtureRequest) -> Any:
    """``figures(prefix, *lines)``: lines of measured figures for the CI log.

    They are printed in the session's terminal summary ("figures"), also from the
    workers of a parallel run (whose own output pytest does not show).
    """
    folder = _shared_dir(request.config)

    def show(prefix: str, *lines: str) -> None:
        text = "".join(f"{prefix} {line}\n" for line in lines)
        if folder is None:
            print(text, end="")
            return
        with (folder / "figures.txt").open("a", encoding="utf-8") as fh:
            fh.write(text)

    return show


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    folder = _shared_dir(config)
    path = folder / "figures.txt" if folder is not None else None
    if path is not None and path.is_file() and getattr(config, "workerinput", None) is None:
        terminalreporter.section("figures")
        for line in path.read_text(encoding="utf-8").splitlines():
            terminalreporter.write_line(line)

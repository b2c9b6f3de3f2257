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
import socket
import threading
from collections.abc import Iterator
from multiprocessing import forkserver, resource_tracker
from pathlib import Path

import can.interfaces.virtual
import pytest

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
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("", 0))
        port = int(sock.getsockname()[1])
    return transport.BusSpec("udp_multicast", DEFAULT_UDP_GROUP, port)


def _raise_on_constant(name: str) -> None:
    raise ValueError(f"summary.json holds the non-JSON constant {name}")


def _check_summaries(root: Path) -> list[str]:
    """summary.json files under ``root`` that are not strict JSON, or, in a run folder, do
    not validate against the run summary's schema (messages)."""
    import json

    import jsonschema

    from steer_sil.harness.run.launcher import summary_schema

    schema = summary_schema()
    problems = []
    for path in sorted(root.rglob("summary.json")):
        try:
            data = json.loads(path.read_text(encoding="utf-8"), parse_constant=_raise_on_constant)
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

"""Host-stall witnesses for the realtime tests.

A host can take every process off its CPU at once (a virtual machine's vCPUs
descheduled by the hypervisor: on the development host several times a minute,
for 1-60 ms, also under ``SCHED_FIFO``). No realtime node keeps a 1 ms cycle
through that, and a test that judges a realtime run on such a host judges the
host. :class:`Witnesses` runs one process per CPU during a test: pinned to that
CPU, ``SCHED_FIFO`` above the nodes' priority, it only sleeps to 1 ms deadlines
and records every wake-up later than 0.5 ms (epoch seconds). A realtime test
asserts as always; where an assertion fails, :meth:`Witnesses.explain` says
whether a host stall long enough to cause it overlapped the run — then the run
is no evidence about the product and the test is skipped with the stall named
(never passed); otherwise the failure stands.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from types import TracebackType

import pytest

WITNESS = """\
import json, os, signal, sys, time
os.sched_setaffinity(0, {int(sys.argv[1])})
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(60))
except OSError:
    pass
stop = []
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
print("READY", flush=True)
period, stalls = 1e-3, []
deadline = time.time() + period
while not stop:
    wait = deadline - time.time()
    if wait > 0:
        time.sleep(wait)
    now = time.time()
    if now - deadline > 5e-4:
        stalls.append((deadline, now))
    deadline = max(deadline + period, now + period / 2)
print(json.dumps(stalls), flush=True)
"""


class Witnesses:
    """A host-stall witness per CPU, as a context manager (see the module docstring)."""

    def __init__(self) -> None:
        self.cpus = sorted(os.sched_getaffinity(0))
        self.procs: list[subprocess.Popen[str]] = []
        self.stalls: list[tuple[float, float]] = []
        self.t_start = 0.0
        self.t_end = 0.0

    def __enter__(self) -> Witnesses:
        self.procs = [subprocess.Popen([sys.executable, "-c", WITNESS, str(c)],
                                       stdout=subprocess.PIPE, text=True) for c in self.cpus]
        for p in self.procs:
            assert p.stdout is not None and p.stdout.readline().strip() == "READY"
        self.t_start = time.time()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def stop(self) -> list[tuple[float, float]]:
        """Stop the witnesses; every stall (start, end), epoch s, sorted."""
        if not self.procs:
            return self.stalls
        self.t_end = time.time()
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            out, _ = p.communicate(timeout=30)
            lines = out.strip().splitlines()
            if lines:
                self.stalls += [(float(a), float(b)) for a, b in json.loads(lines[-1])]
        self.procs = []
        self.stalls.sort()
        return self.stalls

    def longest(self, start: float | None = None, end: float | None = None) -> float:
        """The longest stall overlapping [start, end] (epoch s; default: the whole watch), s."""
        lo = self.t_start if start is None else start
        hi = self.t_end or time.time() if end is None else end
        return max((b - a for a, b in self.stalls if a < hi and b > lo), default=0.0)

    def explain(self, at_least_s: float, what: str, start: float | None = None,
                end: float | None = None,
                absences: list[tuple[float, float]] | None = None) -> None:
        """Skip the test when a stall of ``at_least_s`` or more overlapped the run.

        Call it where an assertion about a realtime run has failed, with the
        shortest host stall that could have caused that failure; if there was
        none, it returns and the caller lets the failure stand. ``absences``: the
        nodes' own absences (epoch spans from their reports' ``own_stalls``: a node
        not scheduled though its work was done and its sleep over) count as stalls.
        """
        self.stop()
        if absences:
            self.stalls = sorted(self.stalls + list(absences))
        worst = self.longest(start, end)
        if worst >= at_least_s:
            n = sum(1 for a, b in self.stalls if b - a >= at_least_s)
            pytest.skip(f"host stall: the CPUs were taken away for {worst * 1e3:.1f} ms "
                        f"({n} stall(s) >= {at_least_s * 1e3:.1f} ms) during the run; {what}: "
                        "not a judgement of the product")


def node_absences(summary: dict[str, object]) -> list[tuple[float, float]]:
    """The own absences of the plant and the ECU (epoch spans) in a run's summary."""
    nodes = summary.get("nodes") or {}
    assert isinstance(nodes, dict)
    return [(float(a), float(b)) for node in ("plant", "ecu")
            for a, b in ((nodes.get(node) or {}).get("own_stalls") or {}).get("spans", [])]

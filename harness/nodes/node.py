"""What every node process (plant, ECU, recorder) shares: stop handling, readiness, stats.

A node runs either as an OS process started by ``steer-sil run`` (or by hand
with ``steer-sil plant|ecu|record``) or as a thread beside the others on the
in-process ``virtual`` bus. In both cases it polls a :class:`StopFlag`; in a
process, SIGINT and SIGTERM set that flag, so the node leaves its loop,
flushes and closes its files and its bus, writes its stats, and exits: nothing
is lost on Ctrl-C or ``kill``.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import sys
import threading
import time
import weakref
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from types import FrameType
from typing import Any

from steer_sil.harness.logs.strict_json import atomic_output

__all__ = [
    "LOCKSTEP",
    "REALTIME",
    "Lifeline",
    "Mode",
    "Periodic",
    "StopFlag",
    "announce_ready",
    "install_stop_handlers",
    "progress_writer",
    "write_json",
]


class Mode(str, Enum):
    """Time mode of a run (see docs/architecture.md, "Time")."""

    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


LOCKSTEP = Mode.LOCKSTEP
REALTIME = Mode.REALTIME


@dataclass
class StopFlag:
    """A thread-safe stop request with the reason that raised it, safe in signal handlers.

    :meth:`set` takes no lock it could wait for: a signal handler runs in the
    main thread between two bytecodes, possibly inside another :meth:`set` of
    the same flag (a second SIGTERM, or the launcher's death seen by the lifeline
    thread at the same moment), and a :class:`threading.Event` there would wait
    for its own lock forever. Waiters are woken through a pipe (``os.write`` is
    safe there), made on the first :meth:`wait`.

    >>> flag = StopFlag()
    >>> flag.is_set(), flag.wait(0.0)
    (False, False)
    >>> flag.set("SIGTERM"); flag.set("launcher gone")
    >>> flag.is_set(), flag.reason, flag.wait(10.0)
    (True, 'SIGTERM', True)
    """

    reason: str = ""

    def __init__(self) -> None:
        self.reason = ""
        self._set = False
        self._lock = threading.Lock()  # set() only tries it, never waits for it
        self._pipe_lock = threading.Lock()
        self._pipe: tuple[int, int] | None = None

    def set(self, reason: str) -> None:
        """Request a stop (the first reason given is kept)."""
        if self._lock.acquire(blocking=False):
            try:
                if not self._set:
                    self.reason = reason
                    self._set = True
            finally:
                self._lock.release()
        # else: another set() holds it (another thread's, or the one this signal
        # handler interrupted) and sets the flag with the first reason
        pipe = self._pipe
        if pipe is not None:
            with contextlib.suppress(OSError):
                os.write(pipe[1], b"x")

    def is_set(self) -> bool:
        """Whether a stop was requested."""
        return self._set

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a stop request; whether there was one."""
        if self._set:
            return True
        if self._pipe is None:
            with self._pipe_lock:
                if self._pipe is None:
                    r, w = os.pipe()
                    os.set_blocking(r, False)
                    os.set_blocking(w, False)
                    self._pipe = (r, w)
                    weakref.finalize(self, _close_fds, r, w)
        r = self._pipe[0]
        deadline = time.monotonic() + max(0.0, timeout)
        while not self._set:
            left = deadline - time.monotonic()
            if left <= 0.0:
                break
            ready, _, _ = select.select([r], [], [], left)
            if ready:
                with contextlib.suppress(OSError):
                    os.read(r, 4096)
        return self._set


def _close_fds(*fds: int) -> None:
    for fd in fds:
        with contextlib.suppress(OSError):
            os.close(fd)


def install_stop_handlers(flag: StopFlag) -> None:
    """Make SIGINT and SIGTERM set ``flag`` (main thread of a node process only)."""

    def handler(signum: int, frame: FrameType | None) -> None:
        flag.set("SIGINT" if signum == signal.SIGINT else "SIGTERM")

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def announce_ready(name: str) -> None:
    """Tell the launcher (which reads our stdout) that the bus is open."""
    sys.stdout.write(f"READY {name} {os.getpid()}\n")
    sys.stdout.flush()


def progress_writer(stop: StopFlag) -> Callable[[Mapping[str, Any]], None]:
    """A writer of ``PROGRESS`` lines (JSON) to the launcher, which reads our stdout.

    When the launcher has died (SIGKILL) its end of the pipe is closed and a
    write fails with EPIPE. The node then stops as it does when its lifeline
    breaks (``"launcher gone"``), and its stdout goes to ``/dev/null`` so that
    nothing later (nor the flush at exit) fails again: a failed progress line
    must never end the run by an exception, which would lose the node's report.
    """

    def write(p: Mapping[str, Any]) -> None:
        try:
            sys.stdout.write("PROGRESS " + json.dumps(p) + "\n")
            sys.stdout.flush()
        except (OSError, ValueError):  # EPIPE; ValueError: stdout already closed
            stop.set("launcher gone")
            with contextlib.suppress(OSError, ValueError):
                null = os.open(os.devnull, os.O_WRONLY)
                os.dup2(null, sys.stdout.fileno())
                os.close(null)

    return write


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented JSON atomically (temp file + rename; none left on failure)."""
    with atomic_output(path) as tmp, tmp.open("w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, sort_keys=False, default=_json_default)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())


def _json_default(obj: object) -> object:
    if isinstance(obj, Enum):
        return obj.value
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "item"):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# ------------------------------------------------------------------ scheduling


class Periodic:
    """Which periodic messages are due, from their cycle times (``GenMsgCycleTime``).

    Two rules, one per time mode:

    * :meth:`due_at_tick` (lockstep, simulated time): a message is due at every
      multiple of its cycle time, computed on integer nanoseconds so that it is
      exact for any tick;
    * :meth:`due_on_clock` (realtime): a message is due on the first call at or
      after each point of its grid ``t0 + n·cycle``; a late call sends it once and
      the grid is kept, so skipped ticks never stretch its period.

    Messages without a cycle time (``None``) are due at every call.

    Parameters
    ----------
    cycles_s : mapping
        Message name → cycle time, s (or None).
    tolerance_s : float
        Realtime: a call this much before a grid point counts as on it (half a
        base tick absorbs the scheduler's jitter).

    Examples
    --------
    >>> p = Periodic({"fast": 0.001, "slow": 0.010})
    >>> [sorted(p.due_at_tick(k, 0.001)) for k in (0, 1, 10)]
    [['fast', 'slow'], ['fast'], ['fast', 'slow']]
    """

    def __init__(self, cycles_s: Mapping[str, float | None], tolerance_s: float = 0.0) -> None:
        self.cycles_s = dict(cycles_s)
        self._ns = {n: (round(c * 1e9) if c else 0) for n, c in self.cycles_s.items()}
        self.tolerance_s = tolerance_s
        self._next: dict[str, float] = {}

    def due_at_tick(self, k: int, dt_s: float) -> list[str]:
        """Messages due at tick ``k`` of period ``dt_s`` (simulated time ``k·dt``)."""
        t_ns = k * round(dt_s * 1e9)
        return [n for n, c in self._ns.items() if c == 0 or t_ns % c == 0]

    def due_on_clock(self, t: float) -> list[str]:
        """Messages due at clock time ``t`` (s, from the schedule's start)."""
        out: list[str] = []
        tol = self.tolerance_s
        for name, cycle in self.cycles_s.items():
            if not cycle:
                out.append(name)
                continue
            nxt = self._next.get(name, 0.0)
            if t + tol >= nxt:
                out.append(name)
                nxt += cycle
                if nxt <= t + tol:  # late by more than a period: keep the grid
                    nxt += cycle * (int((t + tol - nxt) / cycle) + 1)
                self._next[name] = nxt
        return out


# ------------------------------------------------------------------ lifeline


class Lifeline:
    """Stop a node when the process that started it goes away, even by SIGKILL.

    ``steer-sil run`` starts every node with a pipe on its stdin and keeps the
    write end. A thread here reads that pipe: a line ``STOP`` asks for an
    orderly stop (the recorder drains the bus first); a line ``GO`` sets
    :attr:`go` (a node started before its peers had opened their buses waits
    for it before its first frame: :meth:`wait_go`); end of file means the
    launcher is gone (exited, crashed, killed): the node's :class:`StopFlag`
    is set at once, so its loop ends and closes its files, and if the process
    is still alive ``grace_s`` later it exits with status 3 anyway.

    Parameters
    ----------
    stop : StopFlag
        Set on ``STOP`` (reason ``"stop requested by the launcher"``) and on end
        of file (reason ``"launcher gone"``).
    fd : int, optional
        File descriptor of the pipe (default: this process's stdin, 0). It is
        read with ``os.read`` (no buffered file object: a daemon thread blocked
        in one would hold its lock at interpreter shutdown).
    grace_s : float
        Time the node gets to close its files after the launcher died, s.
    """

    def __init__(self, stop: StopFlag, fd: int = 0, grace_s: float = 0.8) -> None:
        self.stop = stop
        self.fd = fd
        self.grace_s = grace_s
        self.go = threading.Event()
        self.thread = threading.Thread(target=self._watch, name="lifeline", daemon=True)

    def start(self) -> Lifeline:
        """Start watching."""
        self.thread.start()
        return self

    def wait_go(self, poll_s: float = 0.05) -> bool:
        """Until the launcher says ``GO`` (True) or the node is stopped first (False)."""
        while not self.go.wait(poll_s):
            if self.stop.is_set():
                return False
        return True

    def _watch(self) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(self.fd, 256)
            except InterruptedError:
                continue
            except OSError:
                chunk = b""
            if not chunk:
                # the exit is armed first: whatever the stop does, the node ends
                timer = threading.Timer(self.grace_s, os._exit, args=(3,))
                timer.daemon = True
                timer.start()
                self.stop.set("launcher gone")
                return
            buf += chunk
            while b"\n" in buf:
                line, _, buf = buf.partition(b"\n")
                if line.strip() == b"STOP":
                    self.stop.set("stop requested by the launcher")
                elif line.strip() == b"GO":
                    self.go.set()

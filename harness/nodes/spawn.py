"""Node processes started by forking the launcher, not by starting a new interpreter.

``steer-sil run`` starts its nodes as OS processes (``steer-sil record``, ``ecu``,
``plant``). A new interpreter spends most of its start-up importing python-can,
cantools, numpy and steer-sil (≈ 0.35 s a node on a 2-core machine, 15-20 s under
a software-emulated VM); the launcher has imported all of them already. On Linux
:class:`ForkedNode` forks the launcher instead: the child is a separate process
with its own pid, its stdin a pipe from the launcher (the lifeline), its stdout a
pipe to it (``READY``, ``PROGRESS`` lines), its stderr the node's log file, every
other file descriptor closed, the default signal handlers, and it runs the same
command line as the new interpreter would (:func:`steer_sil.harness.cli.main.main`, looked up by
name like the ``steer-sil`` console script, since the nodes layer sits below the CLI);
its exit status is that command's. Elsewhere (no ``os.fork``), or with
``STEER_SIL_SPAWN=exec``, :func:`start` starts ``python -m steer_sil.harness.cli``
as before.

The object :func:`start` returns offers the part of :class:`subprocess.Popen` the
launcher uses: ``pid``, ``stdin``, ``stdout``, ``poll``, ``wait``, ``returncode``
(negative signal number for a child ended by a signal), ``send_signal`` and ``kill``.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from typing import IO, Protocol

__all__ = ["SPAWN_ENV", "ForkedNode", "NodeProcess", "start", "use_fork"]

SPAWN_ENV = "STEER_SIL_SPAWN"
"""``fork`` (the default where the OS has it) or ``exec`` (a new interpreter per node)."""

ENTRY = ("steer_sil.harness.cli.main", "main")
"""Module and function a forked node runs with its command line: the ``steer-sil``
console script's (``pyproject.toml``), named here, not imported, because the CLI sits
above the nodes layer and imports the launcher that imports this module."""


def _entry() -> Callable[[list[str]], int]:
    """The CLI's ``main``, imported in the forked child (already loaded in the launcher)."""
    module, name = ENTRY
    main: Callable[[list[str]], int] = getattr(importlib.import_module(module), name)
    return main


class NodeProcess(Protocol):
    """What the launcher needs of a node process (a subset of :class:`subprocess.Popen`)."""

    pid: int
    stdin: IO[bytes] | None
    stdout: IO[bytes] | None

    @property
    def returncode(self) -> int | None: ...

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...

    def send_signal(self, sig: int) -> None: ...

    def kill(self) -> None: ...


def use_fork(environ: Mapping[str, str]) -> bool:
    """Whether nodes are forked (``STEER_SIL_SPAWN``; ValueError for another value)."""
    how = environ.get(SPAWN_ENV, "").strip().lower()
    if how not in ("", "fork", "exec"):
        raise ValueError(f"{SPAWN_ENV} must be 'fork' or 'exec', got {how!r}")
    return how != "exec" and hasattr(os, "fork") and sys.platform == "linux"


def start(args: Sequence[str], stderr: IO[bytes], env: Mapping[str, str]) -> NodeProcess:
    """Start ``steer-sil ARGS...`` as a node process (forked where possible).

    Parameters
    ----------
    args
        The command line after ``steer-sil`` (e.g. ``["plant", "--scenario", ...]``).
    stderr
        The node's log file (binary, open for writing).
    env
        The environment of the child (``PYTHONPATH`` so that a new interpreter
        imports what this process imports).
    """
    if use_fork(env):
        return ForkedNode(args, stderr, env)
    proc: subprocess.Popen[bytes] = subprocess.Popen(
        [sys.executable, "-m", "steer_sil.harness.cli", *args], stdin=subprocess.PIPE,
        stdout=subprocess.PIPE, stderr=stderr, env=dict(env))
    return proc


class ForkedNode:
    """A node process forked from this one (see the module docstring)."""

    def __init__(self, args: Sequence[str], stderr: IO[bytes], env: Mapping[str, str]) -> None:
        in_r, in_w = os.pipe()
        out_r, out_w = os.pipe()
        err_fd = stderr.fileno()
        for f in (sys.stdout, sys.stderr):  # nothing buffered is written twice
            with contextlib.suppress(Exception):
                f.flush()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child; its result is the node's exit status
            _child(list(args), in_r, out_w, err_fd, env)
        os.close(in_r)
        os.close(out_w)
        self.pid = pid
        self.args = list(args)
        self.stdin: IO[bytes] | None = os.fdopen(in_w, "wb")
        self.stdout: IO[bytes] | None = os.fdopen(out_r, "rb")
        self._returncode: int | None = None
        self._lock = threading.Lock()  # one waitpid at a time (threads poll too)

    @property
    def returncode(self) -> int | None:
        return self._returncode

    def _reaped(self, status: int) -> int:
        self._returncode = (-os.WTERMSIG(status) if os.WIFSIGNALED(status)
                            else os.WEXITSTATUS(status))
        return self._returncode

    def poll(self) -> int | None:
        """The exit status if the child has ended (it is reaped then), else None."""
        with self._lock:
            if self._returncode is not None:
                return self._returncode
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped by someone else: its status is unknown
                self._returncode = 255
                return self._returncode
            return self._reaped(status) if pid else None

    def wait(self, timeout: float | None = None) -> int:
        """Until the child ends (``subprocess.TimeoutExpired`` after ``timeout`` s)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        delay = 0.0005
        while (rc := self.poll()) is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            time.sleep(delay)
            delay = min(2 * delay, 0.02)
        return rc

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def _child(args: list[str], in_r: int, out_w: int, err_fd: int,
           env: Mapping[str, str]) -> None:  # pragma: no cover - runs in the child
    status = 1
    try:
        os.dup2(in_r, 0)
        os.dup2(out_w, 1)
        os.dup2(err_fd, 2)
        os.closerange(3, _max_fd())
        with contextlib.suppress(ValueError):
            signal.set_wakeup_fd(-1)
        for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)  # as a new interpreter has it
        signal.signal(signal.SIGINT, signal.default_int_handler)
        os.environ.clear()
        os.environ.update(env)
        sys.stdin = io.TextIOWrapper(io.FileIO(0, "r", closefd=False))
        sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), line_buffering=True)
        sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), line_buffering=True)
        status = int(_entry()(args))
    except SystemExit as e:
        status = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except KeyboardInterrupt:
        status = 130
    except BaseException:
        with contextlib.suppress(Exception):
            traceback.print_exc()
        status = 1
    finally:
        for f in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                f.flush()
        os._exit(status)


def _max_fd() -> int:
    try:
        return int(os.sysconf("SC_OPEN_MAX"))
    except (ValueError, OSError):
        return 4096


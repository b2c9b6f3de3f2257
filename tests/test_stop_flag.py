"""The stop flag in signal handlers: a node killed by its launcher's death must stop.

A SIGTERM handler runs in the main thread between two bytecodes, also inside a
``StopFlag.set`` that the main thread was running (a first SIGTERM's handler) or
while the lifeline thread sets the flag for the launcher's death. With a lock that
``set`` waits for, the main thread waited for itself: the ECU process hung with
its lifeline thread blocked before its grace-time exit was armed. These tests
deliver the signal exactly there.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from steer_sil.harness.nodes.node import StopFlag, install_stop_handlers


class _SignalInside:
    """A lock that sends this process SIGTERM right after it is first taken."""

    def __init__(self, lock: threading.Lock) -> None:
        self.lock = lock
        self.fired = False

    def acquire(self, blocking: bool = True) -> bool:
        ok = self.lock.acquire(blocking)
        if ok and not self.fired:
            self.fired = True
            os.kill(os.getpid(), signal.SIGTERM)  # the handler runs before this returns
        return ok

    def release(self) -> None:
        self.lock.release()


@pytest.fixture
def handlers() -> Iterator[None]:
    old = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    yield
    signal.signal(signal.SIGINT, old[0])
    signal.signal(signal.SIGTERM, old[1])


CHILD = """
import os, signal, sys, threading
sys.path.insert(0, sys.argv[1])
from test_stop_flag import _SignalInside
from steer_sil.harness.nodes.node import StopFlag, install_stop_handlers
flag = StopFlag()
install_stop_handlers(flag)
flag._lock = _SignalInside(flag._lock)
flag.set("launcher gone")  # SIGTERM arrives while this set() holds the lock
assert flag._lock.fired and flag.is_set(), "no signal"
print(flag.reason)
"""


def test_a_signal_inside_set_on_the_main_thread_does_not_hang_it() -> None:
    # in a child process: the failure is a hang, ended here by the timeout
    out = subprocess.run([sys.executable, "-c", CHILD, str(Path(__file__).parent)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "launcher gone"  # the first reason is kept


def test_a_signal_while_another_thread_sets_the_flag(handlers: None) -> None:
    flag = StopFlag()
    install_stop_handlers(flag)
    inner = _SignalInside(flag._lock)
    flag._lock = inner  # type: ignore[assignment]
    t = threading.Thread(target=flag.set, args=("launcher gone",))
    t.start()
    assert flag.wait(60.0)  # woken through the pipe, also while the main thread waits
    t.join(60.0)
    assert not t.is_alive() and inner.fired
    assert flag.reason in ("launcher gone", "SIGTERM")


def test_wait_returns_at_once_when_set_and_after_its_timeout_when_not() -> None:
    flag = StopFlag()
    assert flag.wait(0.0) is False
    threading.Timer(0.01, flag.set, args=("stop requested by the launcher",)).start()
    assert flag.wait(60.0) is True
    assert flag.reason == "stop requested by the launcher"
    flag.set("SIGINT")
    assert flag.reason == "stop requested by the launcher" and flag.wait(0.0)

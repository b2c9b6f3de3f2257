"""The ``steer-sil`` console script: the command line, with Ctrl-C covered from its first import.

Loading the command line imports numpy, python-can, cantools and steer-sil's
packages, a few hundred milliseconds on a slow machine. A Ctrl-C (SIGINT) or a
SIGTERM in that time ends the program with one line and exit status 130, as one
during a command does, instead of a ``KeyboardInterrupt`` traceback: nothing has
been done yet, so nothing is left to save. A signal the parent process ignores
(a background job, a test worker) stays ignored. Once the command line is
loaded, :func:`steer_sil.harness.cli.main.main` handles both signals.

The package root (:mod:`steer_sil`) imports nothing heavy until one of its
names is used, so the guard is in place before numpy is imported.
"""

from __future__ import annotations

import os
import signal
import threading
from types import FrameType

__all__ = ["main"]


def _while_loading(signum: int, frame: FrameType | None) -> None:
    """End the program at once: a signal arrived while the command line was loading."""
    os.write(2, f"error: {signal.Signals(signum).name} while steer-sil was starting; "
                "nothing was done\n".encode())
    os._exit(130)


def _guard() -> dict[int, signal._HANDLER]:
    """Point SIGINT and SIGTERM at :func:`_while_loading` (unless ignored); the old handlers."""
    old: dict[int, signal._HANDLER] = {}
    if threading.current_thread() is not threading.main_thread():
        return old
    for sig in (signal.SIGINT, signal.SIGTERM):
        now = signal.getsignal(sig)
        if now in (signal.default_int_handler, signal.SIG_DFL):
            old[sig] = signal.signal(sig, _while_loading)
    return old


_OLD = _guard()
try:
    # the command line is imported only now that the guard is in place (the reason of
    # this module); an import at the top would run before it
    from steer_sil.harness.cli.main import main as _command_line
finally:
    for _sig, _handler in _OLD.items():
        signal.signal(_sig, _handler)


def main() -> int:
    """Run the ``steer-sil`` command line with ``sys.argv``; returns the exit status."""
    return _command_line()

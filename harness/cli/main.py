"""``steer-sil`` command line: one module per subcommand under ``steer_sil.harness.cli.commands``.

Errors in usage or configuration print ``error: <one line>`` and exit with
status 2; ``--debug`` shows the traceback instead (as cantools' ``_main``).
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import pkgutil
import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType
from typing import NoReturn

from steer_sil.ecu.calibration import CalibrationError
from steer_sil.harness.can.database import CodecError
from steer_sil.harness.cli import commands
from steer_sil.harness.nodes.ecu import EcuConfigError
from steer_sil.harness.run.analysis import RunFolderError
from steer_sil.harness.run.launcher import RunError
from steer_sil.harness.scenario.model import ScenarioError
from steer_sil.harness.systems import SystemNotFoundError
from steer_sil.harness.transport import TransportError

__all__ = ["main", "os_error_line", "subcommand_modules"]


def subcommand_modules() -> list[str]:
    """Names of the subcommand modules in ``steer_sil.harness.cli.commands`` (sorted).

    Every public module there (no leading underscore) is one subcommand and
    exposes ``add_subparser(subparsers)``.
    """

    return sorted(
        m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_")
    )


class ConfigError(Exception):
    """Raised by subcommands for a usage/configuration error (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one ``error:`` line (exit status 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


_CURES = {
    errno.ENOSPC: "free space and try again",
    errno.EACCES: "expected a path you may read or write",
    errno.EPERM: "expected a path you may read or write",
    errno.EISDIR: "expected a file, not a folder",
    errno.ENOTDIR: "a part of the path is a file, expected a folder",
    errno.EROFS: "the file system is read-only, expected a writable path",
    errno.ENOENT: "expected an existing path",
    errno.EEXIST: "a file or folder of that name is in the way",
}


def os_error_line(e: OSError) -> str:
    """One line for an OS error: the path(s), what went wrong and the cure."""
    where = " -> ".join(repr(str(f)) for f in (e.filename, e.filename2) if f is not None)
    what = e.strerror or str(e)
    cure = _CURES.get(e.errno or 0)
    return f"{where + ': ' if where else ''}{what}{'; ' + cure if cure else ''}"


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so the flush at exit does not fail on the closed pipe."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)
    except (OSError, ValueError):
        pass


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = _Parser(
        prog="steer-sil",
        description="Software-in-the-loop ECU emulator for vehicle steering over CAN.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in subcommand_modules():
        importlib.import_module(f"steer_sil.harness.cli.commands.{name}").add_subparser(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived during a command that does not handle it itself: stop as Ctrl-C does."""

    def __str__(self) -> str:
        return "SIGTERM: interrupted"


def _terminate_as_interrupt() -> signal._HANDLER | None:
    """Make SIGTERM raise :class:`Terminated` in this process; the old handler (None: unchanged).

    Only where SIGTERM has its default action (not ignored, no handler of the caller's)
    and in the main thread. A process forked from this one (a campaign's pool worker)
    inherits the handler; there SIGTERM keeps its default action, ending the process.
    """
    if threading.current_thread() is not threading.main_thread():
        return None
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        return None
    pid = os.getpid()

    def handler(signum: int, frame: FrameType | None) -> None:
        if os.getpid() != pid:  # a forked child: the default action, as it expects
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            return
        raise Terminated()

    return signal.signal(signal.SIGTERM, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""

    usage_errors = (ScenarioError, TransportError, CalibrationError, ConfigError,
                    FileNotFoundError, RunError, SystemNotFoundError, EcuConfigError, CodecError,
                    RunFolderError)
    debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    old_term = _terminate_as_interrupt()
    try:
        return _dispatch(argv, usage_errors, debug)
    except KeyboardInterrupt as e:  # Ctrl-C, SIGTERM, a signal during a run's analysis
        if debug:
            raise
        print(f"error: {e or 'interrupted'}", file=sys.stderr)
        return 130
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


def _dispatch(argv: Sequence[str] | None, usage_errors: tuple[type[BaseException], ...],
              debug: bool) -> int:
    """Parse ``argv`` and run its subcommand inside the error boundary of :func:`main`."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        status = int(args.func(args))
        sys.stdout.flush()  # a closed pipe is found here, not at exit
    except usage_errors as e:
        if args.debug:
            raise
        print(f"error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `steer-sil log info | head`: the reader has gone
        _quiet_stdout()
        print("error: the output pipe was closed before all was written", file=sys.stderr)
        return 2
    except OSError as e:  # EACCES, EISDIR, ENOSPC, ... of a path the user gave
        if args.debug:
            raise
        print(f"error: {os_error_line(e)}", file=sys.stderr)
        return 2
    except UnicodeDecodeError as e:
        if args.debug:
            raise
        print(f"error: a file given is not UTF-8 text (byte 0x{e.object[e.start]:02x} at "
              f"offset {e.start}); expected UTF-8", file=sys.stderr)
        return 2
    return status


if __name__ == "__main__":
    sys.exit(main())

"""``steer-sil`` command line: one module per subcommand under ``steer_sil.harness.cli.commands``.

Errors in usage or configuration print ``error: <one line>`` and exit with
status 2; ``--debug`` shows the traceback instead (as cantools' ``_main``).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from typing import NoReturn

from steer_sil.ecu.calibration import CalibrationError
from steer_sil.harness.can.database import CodecError
from steer_sil.harness.cli import commands
from steer_sil.harness.nodes.ecu import EcuConfigError
from steer_sil.harness.run.launcher import RunError
from steer_sil.harness.scenario.model import ScenarioError
from steer_sil.harness.systems import SystemNotFoundError
from steer_sil.harness.transport import TransportError

__all__ = ["main", "subcommand_modules"]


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


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""

    usage_errors = (ScenarioError, TransportError, CalibrationError, ConfigError,
                    FileNotFoundError, RunError, SystemNotFoundError, EcuConfigError, CodecError)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        status = int(args.func(args))
    except usage_errors as e:
        if args.debug:
            raise
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # Ctrl-C, or a signal during a run's analysis (its line)
        if args.debug:
            raise
        print(f"error: {e or 'interrupted'}", file=sys.stderr)
        return 130
    return status


if __name__ == "__main__":
    sys.exit(main())

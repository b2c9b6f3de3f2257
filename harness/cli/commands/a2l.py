"""``steer-sil a2l``: write the A2L file of a bundled ECU's XCP slave.

The file is generated from the ECU's memory table and the calibration named
(:func:`steer_sil.harness.xcp.a2l.eps_a2l` for ``eps`` and ``ebus``,
:func:`~steer_sil.harness.xcp.a2l.tractor_a2l` for ``tractor``); the CAN ids and the
baud rate are the slave's settings (default 0x7B0 / 0x7B1, 500 kbit/s).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from steer_sil.ecu.autosteer_calibration import load_tractor_calibration
from steer_sil.ecu.calibration import load_calibration
from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.xcp.a2l import eps_a2l, tractor_a2l, write_a2l
from steer_sil.harness.xcp.can import (
    DEFAULT_BITRATE,
    DEFAULT_REQUEST_ID,
    DEFAULT_RESPONSE_ID,
    XcpCanSettings,
)

__all__ = ["add_subparser", "run"]


def _int(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer (e.g. 0x7B0), got {text!r}") \
            from None


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``a2l``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "a2l", help="write the A2L file of a bundled ECU's XCP slave",
        description=("Write the A2L file (ASAM MCD-2 MC) of a bundled ECU's XCP on CAN "
                     "slave (`steer-sil ecu --xcp`): its measurements, calibration objects, "
                     "record layouts and the XCP IF_DATA, from the ECU's memory table and a "
                     "calibration."),
    )
    p.add_argument("--system", choices=("eps", "ebus", "tractor"), default="eps",
                   help="whose ECU (default: eps)")
    p.add_argument("--calibration", default=None, metavar="NAME|PATH",
                   help="bundled calibration or a TOML file (default: the system's)")
    p.add_argument("--request-id", type=_int, default=DEFAULT_REQUEST_ID, metavar="ID",
                   help=f"CAN id master -> slave (default 0x{DEFAULT_REQUEST_ID:X})")
    p.add_argument("--response-id", type=_int, default=DEFAULT_RESPONSE_ID, metavar="ID",
                   help=f"CAN id slave -> master (default 0x{DEFAULT_RESPONSE_ID:X})")
    p.add_argument("--extended", action="store_true", help="29-bit CAN ids")
    p.add_argument("--bitrate", type=int, default=DEFAULT_BITRATE,
                   help=f"baud rate stated in the file, bit/s (default {DEFAULT_BITRATE})")
    p.add_argument("--pad", action="store_true",
                   help="the slave sends 8-byte frames (MAX_DLC_REQUIRED)")
    p.add_argument("-o", "--output", type=Path, default=None, metavar="FILE",
                   help="where to write it (default: standard output)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Handler of ``a2l``."""
    try:
        settings = XcpCanSettings(args.request_id, args.response_id, args.extended,
                                  args.bitrate, args.pad)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    cal = args.calibration or args.system
    if args.system == "tractor":
        text = tractor_a2l(load_tractor_calibration(cal), settings)
    else:
        text = eps_a2l(load_calibration(cal), settings)
    if args.output is None:
        sys.stdout.write(text)
    else:
        write_a2l(args.output, text)
    return 0

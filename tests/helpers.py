"""Helpers shared by the tests: codecs of the bundled matrices, a strict JSON reader, a free
UDP port, a short lockstep run into a folder."""

from __future__ import annotations

import json
import socket
from pathlib import Path
from typing import Any

from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.frames import FrameSpec
from steer_sil.harness.can.sil import SIL_FRAMES
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import load_scenario
from steer_sil.harness.systems.eps.frames import EPS_FRAMES
from steer_sil.harness.systems.tractor.frames import TRACTOR_FRAMES

FRAMES: dict[str, tuple[FrameSpec, ...]] = {
    "eps": EPS_FRAMES + SIL_FRAMES,
    "ebus": EPS_FRAMES + SIL_FRAMES,
    "tractor": TRACTOR_FRAMES + SIL_FRAMES,
}
"""Every frame of each bundled matrix, unsaturated (a system's own codec may saturate some)."""


def bundled_codec(dbc: str) -> Codec:
    """A fresh codec of a bundled matrix (``"eps"`` or ``"eps.dbc"``) with all its frames.

    >>> bundled_codec("tractor.dbc").system
    'tractor'
    """
    return Codec(dbc, FRAMES[dbc[:-4] if dbc.endswith(".dbc") else dbc])


def _no_constant(name: str) -> Any:
    raise ValueError(f"non-strict JSON constant {name}")


def loads_strict_json(text: str) -> Any:
    """JSON text parsed strictly: ``NaN``, ``Infinity`` and ``-Infinity`` raise ``ValueError``
    (and so fail the test)."""
    return json.loads(text, parse_constant=_no_constant)


def strict_json(path: Path) -> Any:
    """A JSON file read strictly (:func:`loads_strict_json`)."""
    return loads_strict_json(path.read_text(encoding="utf-8"))


def free_udp_port() -> int:
    """A UDP port free on this host now (for a private udp_multicast bus)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("", 0))
        return int(sock.getsockname()[1])


def run_into(root: Path, name: str, scenario: str, values: dict[str, Any], **kw: Any) -> Path:
    """A bundled scenario with ``values`` run (virtual bus unless ``bus``) into ``root/name``;
    the plant must have reached the end of the scenario."""
    out = root / name
    o = run_scenario(load_scenario(scenario).with_values(values), bus=kw.pop("bus", "virtual"),
                     out_dir=out, report=False, **kw)
    plant = strict_json(out / "plant.json")
    assert plant["end_reason"] == "end of scenario", o.summary["reason"]
    return out

"""Helpers shared by the tests: codecs of the bundled matrices (more join as the suite shares them)."""

from __future__ import annotations

from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.frames import FrameSpec
from steer_sil.harness.can.sil import SIL_FRAMES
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

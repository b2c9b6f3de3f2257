"""The diagnostic frames (``UDS_*``): ISO-TP frames of UDS between a tester and an ECU.

A matrix that carries them (every bundled one) has a ``TESTER`` node sending
``UDS_PhysReq`` (physically addressed requests to the ECU) and ``UDS_FuncReq``
(functionally addressed requests, 0x7DF), and the ECU node sending ``UDS_Resp``;
each is one ISO-TP frame of 8 bytes (``Byte0`` the protocol control information),
marked with Vector's ``DiagRequest`` / ``DiagResponse`` message attributes. They
are not part of a run: the plant and the ECU do not count them among their
frames, the lockstep protocol does not carry them (a tester talks to the ECU
whenever it likes), and the recorder logs them as they come
(:mod:`steer_sil.harness.nodes.recorder`). :data:`DIAG_FRAMES` maps them onto the
DBC like any frames; every codec (:class:`steer_sil.harness.can.codec.Codec`) maps them
by itself when its DBC has them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from steer_sil.harness.can.frames import FrameSpec

__all__ = [
    "DIAG_FRAMES",
    "DIAG_MESSAGES",
    "FUNCTIONAL_MESSAGE",
    "PHYSICAL_MESSAGE",
    "RESPONSE_MESSAGE",
    "DiagIds",
    "UdsFuncReq",
    "UdsPhysReq",
    "UdsResp",
    "diag_ids",
    "is_diag",
]

PHYSICAL_MESSAGE = "UDS_PhysReq"
FUNCTIONAL_MESSAGE = "UDS_FuncReq"
RESPONSE_MESSAGE = "UDS_Resp"
DIAG_MESSAGES = (PHYSICAL_MESSAGE, FUNCTIONAL_MESSAGE, RESPONSE_MESSAGE)
"""The diagnostic messages of a matrix, by name."""


@dataclass(frozen=True, slots=True)
class _IsoTpFrame:
    """One ISO-TP frame of 8 bytes, ``b0`` (the PCI) first."""

    b0: int = 0
    b1: int = 0
    b2: int = 0
    b3: int = 0
    b4: int = 0
    b5: int = 0
    b6: int = 0
    b7: int = 0


@dataclass(frozen=True, slots=True)
class UdsPhysReq(_IsoTpFrame):
    """``UDS_PhysReq``: a frame of a physically addressed request."""


@dataclass(frozen=True, slots=True)
class UdsFuncReq(_IsoTpFrame):
    """``UDS_FuncReq``: a frame of a functionally addressed request."""


@dataclass(frozen=True, slots=True)
class UdsResp(_IsoTpFrame):
    """``UDS_Resp``: a frame of the ECU's response."""


_BYTES = {f"b{i}": f"Byte{i}" for i in range(8)}

DIAG_FRAMES: tuple[FrameSpec, ...] = (
    FrameSpec(PHYSICAL_MESSAGE, UdsPhysReq, _BYTES),
    FrameSpec(FUNCTIONAL_MESSAGE, UdsFuncReq, _BYTES),
    FrameSpec(RESPONSE_MESSAGE, UdsResp, _BYTES),
)
"""The diagnostic frames of a matrix that has them."""


def is_diag(name: str) -> bool:
    """True for the name of a diagnostic message (:data:`DIAG_MESSAGES`)."""
    return name in DIAG_MESSAGES


@dataclass(frozen=True, slots=True)
class DiagIds:
    """The 11-bit ids of a matrix's diagnostic frames.

    Attributes
    ----------
    physical, functional, response : int
    """

    physical: int
    functional: int
    response: int

    @property
    def all(self) -> frozenset[int]:
        """The three ids."""
        return frozenset((self.physical, self.functional, self.response))


def diag_ids(frame_ids: dict[str, int] | Iterable[tuple[str, int]]) -> DiagIds | None:
    """The diagnostic ids among ``name → id`` of a matrix, None when it has none.

    Examples
    --------
    >>> diag_ids({"UDS_PhysReq": 0x7A0, "UDS_FuncReq": 0x7DF, "UDS_Resp": 0x7A8})
    DiagIds(physical=1952, functional=2015, response=1960)
    >>> diag_ids({"SIL_Tick": 0x7F0}) is None
    True
    """
    ids = dict(frame_ids)
    if not all(n in ids for n in DIAG_MESSAGES):
        return None
    return DiagIds(ids[PHYSICAL_MESSAGE], ids[FUNCTIONAL_MESSAGE], ids[RESPONSE_MESSAGE])

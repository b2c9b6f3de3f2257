"""The diagnostic frames (``UDS_*``, ``XCP_*``): UDS on ISO-TP and XCP on CAN to an ECU.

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

The bundled matrices also carry XCP on CAN (docs/xcp.md): a ``CALTOOL`` node
sending ``XCP_Req`` (command packets, 0x7B0) and the ECU sending ``XCP_Resp``
(responses, errors, DAQ packets, 0x7B1), one packet per frame padded to 8 bytes.
They count as diagnostic frames (:func:`is_diag`): the recorder logs them as it
logs the ``UDS_*`` frames, the decoded signals leave them out.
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
    "XCP_MESSAGES",
    "XCP_REQUEST_MESSAGE",
    "XCP_RESPONSE_MESSAGE",
    "DiagIds",
    "UdsFuncReq",
    "UdsPhysReq",
    "UdsResp",
    "XcpReq",
    "XcpResp",
    "diag_ids",
    "is_diag",
    "xcp_ids",
]

PHYSICAL_MESSAGE = "UDS_PhysReq"
FUNCTIONAL_MESSAGE = "UDS_FuncReq"
RESPONSE_MESSAGE = "UDS_Resp"
XCP_REQUEST_MESSAGE = "XCP_Req"
XCP_RESPONSE_MESSAGE = "XCP_Resp"
XCP_MESSAGES = (XCP_REQUEST_MESSAGE, XCP_RESPONSE_MESSAGE)
"""The XCP messages of a matrix, by name."""
DIAG_MESSAGES = (PHYSICAL_MESSAGE, FUNCTIONAL_MESSAGE, RESPONSE_MESSAGE, *XCP_MESSAGES)
"""The diagnostic messages of a matrix (UDS and XCP), by name."""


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


@dataclass(frozen=True, slots=True)
class XcpReq(_IsoTpFrame):
    """``XCP_Req``: an XCP command packet (``b0`` the command code)."""


@dataclass(frozen=True, slots=True)
class XcpResp(_IsoTpFrame):
    """``XCP_Resp``: an XCP response, error or DAQ packet (``b0`` the packet id)."""


_BYTES = {f"b{i}": f"Byte{i}" for i in range(8)}

DIAG_FRAMES: tuple[FrameSpec, ...] = (
    FrameSpec(PHYSICAL_MESSAGE, UdsPhysReq, _BYTES),
    FrameSpec(FUNCTIONAL_MESSAGE, UdsFuncReq, _BYTES),
    FrameSpec(RESPONSE_MESSAGE, UdsResp, _BYTES),
    FrameSpec(XCP_REQUEST_MESSAGE, XcpReq, _BYTES),
    FrameSpec(XCP_RESPONSE_MESSAGE, XcpResp, _BYTES),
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


def xcp_ids(frame_ids: dict[str, int] | Iterable[tuple[str, int]]) -> tuple[int, int] | None:
    """(request, response) ids of a matrix's XCP frames, None when it has none.

    >>> xcp_ids({"XCP_Req": 0x7B0, "XCP_Resp": 0x7B1})
    (1968, 1969)
    """
    ids = dict(frame_ids)
    if not all(n in ids for n in XCP_MESSAGES):
        return None
    return ids[XCP_REQUEST_MESSAGE], ids[XCP_RESPONSE_MESSAGE]

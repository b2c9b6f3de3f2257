"""The harness's own frames (``SIL_*``, identical in every bundled matrix) and their flags.

The ``SIL`` node of a matrix owns these frames: the lockstep tick and its
answer, the ECU's requests, the run's stop (docs/protocol.md). They map onto the
DBC like any system's frames (:data:`SIL_FRAMES`); every system's codec carries
them besides its own (:func:`steer_sil.harness.systems.codec_for`).
"""

from __future__ import annotations

import secrets
import zlib
from collections.abc import Iterable
from dataclasses import dataclass

import can

from steer_sil.harness.can.frames import FrameSpec

__all__ = [
    "NO_RUN",
    "NO_TICK",
    "PROTOCOL_VERSION",
    "REQUEST_FRAMES_MISSING",
    "REQUEST_WAITING",
    "RUN_ID_BITS",
    "SIL_FRAMES",
    "TICK_ANSWER",
    "TICK_END",
    "SilAck",
    "SilControl",
    "SilRequest",
    "SilTick",
    "canonical",
    "digest",
    "draw_run_id",
    "frame_record",
    "id_key",
]


# ------------------------------------------------------------- lockstep constants

TICK_ANSWER = 0x01
"""``SIL_Tick.TickFlags`` bit 0: the ECU must answer this tick (frames, then ``SIL_Ack``)."""
TICK_END = 0x02
"""``SIL_Tick.TickFlags`` bit 1: the last tick of the run."""
REQUEST_FRAMES_MISSING = 1
"""``SIL_Request.RequestKind``: plant frames after ``RequestAfterTick`` are missing."""
REQUEST_WAITING = 2
"""``SIL_Request.RequestKind``: the ECU waits for the next tick."""
NO_TICK = 0xFFFF_FFFF
"""``SIL_Request.RequestAfterTick`` when the ECU holds no complete tick yet."""
PROTOCOL_VERSION = 3
"""Version of the lockstep protocol (``SIL_Tick.ProtocolVersion``, ``SIL_Ack.AckProtocolVersion``).

Version 1 closed a segment by its frame count alone (an 8-byte ``SIL_Tick``,
a 6-byte ``SIL_Ack``); version 2 added the CRC-32 digest of the frames, which
identifies them (CAN FD markers of 12 bytes); version 3 adds the run's id to
every ``SIL_*`` frame (a 16-byte ``SIL_Tick``; ``SIL_Ack`` keeps 12 bytes), so
that a node acts only on its own run's frames on a shared bus.
"""
NO_RUN = 0
"""``RunId`` of a node that has no run (yet): an ECU started by hand adopts the
first one it hears (docs/protocol.md)."""
RUN_ID_BITS = 16
"""Width of the ``RunId`` signals."""


def draw_run_id() -> int:
    """A random ``RunId``, 1..65535 (never :data:`NO_RUN`), from the OS's entropy."""
    return 1 + secrets.randbelow((1 << RUN_ID_BITS) - 1)


def frame_record(msg: can.Message) -> bytes:
    """The bytes a frame adds to a digest: id (4, big-endian), flags, length, payload.

    ``flags`` bit 0: 29-bit id; bit 1: CAN FD.

    >>> frame_record(can.Message(arbitration_id=0x123, data=b"\\x01\\x02",
    ...                          is_extended_id=False)).hex()
    '0000012300020102'
    """
    data = bytes(msg.data)
    flags = (1 if msg.is_extended_id else 0) | (2 if msg.is_fd else 0)
    return msg.arbitration_id.to_bytes(4, "big") + bytes((flags, len(data))) + data


def id_key(msg: can.Message) -> tuple[int, int]:
    """Sort key of the canonical order: the id, then the flags of :func:`frame_record`."""
    return msg.arbitration_id, (1 if msg.is_extended_id else 0) | (2 if msg.is_fd else 0)


def canonical(frames: Iterable[can.Message]) -> list[can.Message]:
    """A segment's frames in *canonical order*: ascending id, frames of one id in the
    order they were made (a stable sort). Segments and answers are sent so."""
    return sorted(frames, key=id_key)


def digest(records: Iterable[bytes]) -> int:
    """CRC-32 (ISO-HDLC, as ``zlib.crc32``) of frame records concatenated in their order.

    The records of a segment are taken in canonical order (:func:`canonical`);
    an empty segment gives 0.

    >>> a = frame_record(can.Message(arbitration_id=0x10, data=b"\\x01", is_extended_id=False))
    >>> b = frame_record(can.Message(arbitration_id=0x10, data=b"\\x02", is_extended_id=False))
    >>> digest([a, b]) != digest([b, a]) != digest([a]), digest([])
    (True, 0)
    """
    return zlib.crc32(b"".join(records))


@dataclass(frozen=True, slots=True)
class SilTick:
    """``SIL_Tick``: lockstep tick of the harness; closes the plant frames sent before it.

    Attributes
    ----------
    tick : int
        Tick index, 0..2**32-1.
    flags : int
        Bit0 :data:`TICK_ANSWER` (the ECU must answer this tick), bit1
        :data:`TICK_END` (last tick of the run); bits 2-3 reserved (0).
    count : int
        Plant frames the tick closes: those sent since the previous ``SIL_Tick``, 0..255.
    gap : int
        Ticks since the previous ``SIL_Tick``, 0 for the first, 0..65535.
    digest : int
        :func:`digest` of the frames the tick closes, 0..2**32-1.
    version : int
        :data:`PROTOCOL_VERSION` of the sender, 0..15.
    run : int
        ``RunId`` of the run, 0..65535 (:data:`NO_RUN`: none).
    """

    tick: int
    flags: int = 0
    count: int = 0
    gap: int = 0
    digest: int = 0
    version: int = PROTOCOL_VERSION
    run: int = NO_RUN


@dataclass(frozen=True, slots=True)
class SilAck:
    """``SIL_Ack``: the ECU has answered tick ``tick``.

    Attributes
    ----------
    tick : int
        Index of the answered tick, 0..2**32-1.
    count : int
        ECU frames in the answer (sent before the ack), 0..255.
    flags : int
        Reserved, 0.
    digest : int
        :func:`digest` of the answer's frames, 0..2**32-1.
    version : int
        :data:`PROTOCOL_VERSION` of the sender, 0..15.
    run : int
        ``RunId`` of the tick answered, 0..65535.
    """

    tick: int
    count: int = 0
    flags: int = 0
    digest: int = 0
    version: int = PROTOCOL_VERSION
    run: int = NO_RUN


@dataclass(frozen=True, slots=True)
class SilRequest:
    """``SIL_Request``: the ECU asks the harness for frames (spontaneous).

    Attributes
    ----------
    after_tick : int
        The last tick whose frames the ECU holds complete, 0..2**32-1;
        :data:`NO_TICK` (2**32-1) when none yet.
    kind : int
        :data:`REQUEST_FRAMES_MISSING` (1) or :data:`REQUEST_WAITING` (2).
    run : int
        ``RunId`` of the ECU's run, 0..65535 (:data:`NO_RUN`: none yet; every
        plant answers it).
    """

    after_tick: int
    kind: int
    run: int = NO_RUN


@dataclass(frozen=True, slots=True)
class SilControl:
    """``SIL_Control``: scenario control.

    Attributes
    ----------
    command : int
        0 NONE, 1 START, 2 STOP, 3 ABORT.
    reason : int
        0 NONE, 1 END_OF_SCENARIO, 2 USER_INTERRUPT, 3 PEER_LOST, 4 ERROR.
    run : int
        ``RunId`` of the run the command is for, 0..65535.
    """

    command: int
    reason: int = 0
    run: int = NO_RUN


SIL_FRAMES: tuple[FrameSpec, ...] = (
    FrameSpec(
        "SIL_Tick",
        SilTick,
        {"tick": "TickIndex", "flags": "TickFlags", "count": "FrameCount", "gap": "TickGap",
         "digest": "SegmentDigest", "version": "ProtocolVersion", "run": "RunId"},
    ),
    FrameSpec(
        "SIL_Ack",
        SilAck,
        {"tick": "AckTickIndex", "count": "AckFrameCount", "flags": "AckFlags",
         "digest": "AckDigest", "version": "AckProtocolVersion", "run": "AckRunId"},
    ),
    FrameSpec("SIL_Request", SilRequest,
              {"after_tick": "RequestAfterTick", "kind": "RequestKind", "run": "RequestRunId"}),
    FrameSpec("SIL_Control", SilControl,
              {"command": "SilCommand", "reason": "SilReason", "run": "ControlRunId"}),
)
"""The harness frames, identical in every bundled matrix."""

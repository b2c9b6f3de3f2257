"""The harness's own frames (``SIL_*``, identical in every bundled matrix) and their flags.

The ``SIL`` node of a matrix owns these frames: the lockstep tick and its
answer, the ECU's requests, the run's stop (docs/protocol.md). They map onto the
DBC like any system's frames (:data:`SIL_FRAMES`); every system's codec carries
them besides its own (:func:`steer_sil.harness.systems.codec_for`).
"""

from __future__ import annotations

from dataclasses import dataclass

from steer_sil.harness.can.frames import FrameSpec

__all__ = [
    "NO_TICK",
    "REQUEST_FRAMES_MISSING",
    "REQUEST_WAITING",
    "SIL_FRAMES",
    "TICK_ANSWER",
    "TICK_END",
    "SilAck",
    "SilControl",
    "SilRequest",
    "SilTick",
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


@dataclass(frozen=True, slots=True)
class SilTick:
    """``SIL_Tick``: lockstep tick of the harness; closes the plant frames sent before it.

    Attributes
    ----------
    tick : int
        Tick index, 0..2**32-1.
    flags : int
        Bit0 :data:`TICK_ANSWER` (the ECU must answer this tick), bit1
        :data:`TICK_END` (last tick of the run); bits 2-7 reserved (0).
    count : int
        Plant frames the tick closes: those sent since the previous ``SIL_Tick``, 0..255.
    gap : int
        Ticks since the previous ``SIL_Tick``, 0 for the first, 0..65535.
    """

    tick: int
    flags: int = 0
    count: int = 0
    gap: int = 0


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
    """

    tick: int
    count: int = 0
    flags: int = 0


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
    """

    after_tick: int
    kind: int


@dataclass(frozen=True, slots=True)
class SilControl:
    """``SIL_Control``: scenario control.

    Attributes
    ----------
    command : int
        0 NONE, 1 START, 2 STOP, 3 ABORT.
    reason : int
        0 NONE, 1 END_OF_SCENARIO, 2 USER_INTERRUPT, 3 PEER_LOST, 4 ERROR.
    """

    command: int
    reason: int = 0


SIL_FRAMES: tuple[FrameSpec, ...] = (
    FrameSpec(
        "SIL_Tick",
        SilTick,
        {"tick": "TickIndex", "flags": "TickFlags", "count": "FrameCount", "gap": "TickGap"},
    ),
    FrameSpec(
        "SIL_Ack",
        SilAck,
        {"tick": "AckTickIndex", "count": "AckFrameCount", "flags": "AckFlags"},
    ),
    FrameSpec("SIL_Request", SilRequest, {"after_tick": "RequestAfterTick", "kind": "RequestKind"}),
    FrameSpec("SIL_Control", SilControl, {"command": "SilCommand", "reason": "SilReason"}),
)
"""The harness frames, identical in every bundled matrix."""

"""The lockstep protocol between the plant, the ECU and the recorder (docs/protocol.md).

Simulated time advances in base ticks of the plant. At tick ``k`` the plant
sends the frames due at ``k`` (its *segment*), then ``SIL_Tick(k)``, which
closes the segment: ``FrameCount`` says how many frames it had, ``TickGap`` how
many ticks lie since the previous ``SIL_Tick`` (so that a lost segment is
noticed), and the flag ``ANSWER`` says whether the ECU runs a control cycle at
``k``. The ECU feeds the segment's frames (time ``k·dt``), runs the cycle,
sends its frames and ``SIL_Ack(k)`` with their count. The plant steps itself
while the ECU computes and waits for that answer before it starts tick ``k+1``.

Nobody retransmits on a timer. A frame is sent again only when it is known to
be lost:

* the ECU finds a segment incomplete (fewer frames than ``FrameCount``, or a
  ``TickGap`` pointing at a tick it has not seen): it sends
  ``SIL_Request(after, FRAMES_MISSING)``, ``after`` being the last tick whose
  segment it holds complete; the plant sends every segment after it again;
* the ECU has been idle for a while (20 ms, doubling to 1 s): it sends
  ``SIL_Request(after, WAITING)``. Since it only does so with an empty receive
  queue, the plant, on reading it, knows that what it sent after ``after``
  more than :data:`CROSSING_S` before the request was stamped never arrived,
  and sends it again; if the ECU already holds the tick the plant waits for,
  the plant's copy of the answer was lost, and the plant sends that tick's
  ``SIL_Tick`` again, which makes the ECU send its cached answer again;
* the plant finds the answer incomplete (``AckFrameCount`` frames not all
  received): it sends that tick's ``SIL_Tick`` again, for the same reason.

Every copy is byte-identical to the original (same counters, same CRCs), so
receivers recognise repeats by content. The recorder logs every frame once,
in the order of the original transmission, and the copies separately
(``retransmissions.log``): results and logs are identical whatever the load,
losses, duplicates or late answers. A slow peer is simply waited for; it is
declared lost only when its process has ended or it has been silent for the
liveness timeout (default :data:`PEER_TIMEOUT_S`).
"""

from __future__ import annotations

from collections.abc import Iterable

import can

from steer_sil.harness.can.sil import (
    NO_TICK,
    REQUEST_FRAMES_MISSING,
    REQUEST_WAITING,
    TICK_ANSWER,
    TICK_END,
)

__all__ = [
    "CROSSING_S",
    "NO_TICK",
    "PEER_TIMEOUT_S",
    "REQUEST_FRAMES_MISSING",
    "REQUEST_WAITING",
    "TICK_ANSWER",
    "TICK_END",
    "WAITING_FIRST_S",
    "WAITING_MAX_S",
    "Segment",
    "frame_key",
]

WAITING_FIRST_S = 0.020
"""Idle time of the ECU before its first WAITING request, s (it doubles up to the max)."""
WAITING_MAX_S = 1.0
"""Longest interval between WAITING requests, s."""
CROSSING_S = 0.005
"""A segment sent less than this before a WAITING request was stamped may have crossed it."""
PEER_TIMEOUT_S = 60.0
"""Default liveness timeout: a peer silent this long (wall time) is declared lost, s."""


def frame_key(msg: can.Message) -> tuple[int, bool, bytes]:
    """What makes a frame a repeat of another: id, id kind and payload."""
    return (msg.arbitration_id, msg.is_extended_id, bytes(msg.data))


class Segment:
    """Frames received since the last closing marker, without repeats.

    >>> s = Segment()
    >>> m = can.Message(arbitration_id=0xA0, data=b"\\x01\\x02", is_extended_id=False)
    >>> s.add(m), s.add(m), len(s)
    (True, False, 1)
    """

    __slots__ = ("_seen", "frames")

    def __init__(self) -> None:
        self.frames: list[can.Message] = []
        self._seen: set[tuple[int, bool, bytes]] = set()

    def add(self, msg: can.Message) -> bool:
        """Add a frame; False (not added) when an identical one is already here."""
        key = frame_key(msg)
        if key in self._seen:
            return False
        self._seen.add(key)
        self.frames.append(msg)
        return True

    def extend(self, msgs: Iterable[can.Message]) -> None:
        """Add several frames (repeats dropped)."""
        for m in msgs:
            self.add(m)

    def take(self) -> list[can.Message]:
        """The frames, in arrival order; the segment is empty afterwards."""
        out = self.frames
        self.frames = []
        self._seen = set()
        return out

    def clear(self) -> None:
        """Drop the frames."""
        self.frames = []
        self._seen = set()

    def __len__(self) -> int:
        return len(self.frames)

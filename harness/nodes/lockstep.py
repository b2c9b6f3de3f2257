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

from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from itertools import chain, combinations, permutations
from typing import TYPE_CHECKING, TypeVar

import can

from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.sil import (
    NO_TICK,
    PROTOCOL_VERSION,
    REQUEST_FRAMES_MISSING,
    REQUEST_WAITING,
    TICK_ANSWER,
    TICK_END,
    SilAck,
    SilTick,
    digest,
    frame_record,
)

if TYPE_CHECKING:
    from steer_sil.harness.can.codec import Codec

__all__ = [
    "CROSSING_S",
    "MAX_AGE",
    "MAX_POOL",
    "MAX_TRIES",
    "NO_TICK",
    "PEER_TIMEOUT_S",
    "RECENT",
    "REQUEST_FRAMES_MISSING",
    "REQUEST_WAITING",
    "TICK_ANSWER",
    "TICK_END",
    "WAITING_FIRST_S",
    "WAITING_MAX_S",
    "Pool",
    "ProtocolVersionError",
    "check_version",
    "decode_marker",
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


RECENT = 8
"""Closed segments whose frames a :class:`Pool` remembers, to drop late copies of them."""
MAX_AGE = 8
"""Closings a frame may wait in a :class:`Pool` without being taken before it is dropped."""
MAX_TRIES = 4096
"""Most candidate sets a :class:`Pool` tries against one digest (else: not complete yet)."""
RETRY_TRIES = 64
"""Candidate sets tried when a frame arrives for a marker already held (the newest
sets, which hold it, first): a flood of other frames (another run's) must not cost
:data:`MAX_TRIES` each; a set not found so is found when the marker comes again."""
MAX_POOL = 512
"""Most frames a :class:`Pool` holds: beyond, the oldest is dropped (another run's
frames flooding a shared bus cannot pile up; a frame dropped too early only costs a
repair)."""


MARKER_LENGTHS = {"SIL_Tick": 16, "SIL_Ack": 12}
"""Lengths of this version's lockstep markers (CAN FD frames), bytes."""


class ProtocolVersionError(RuntimeError):
    """A peer speaks another version of the lockstep protocol (one line for the user)."""


def check_version(name: str, msg: can.Message, version: int | None, peer: str) -> None:
    """Raise :class:`ProtocolVersionError` unless ``msg`` is a marker of this version.

    ``version`` is the decoded version field, None when the frame did not decode
    (a version 1 marker is 8 bytes (``SIL_Tick``) or 6 (``SIL_Ack``), a version 2
    ``SIL_Tick`` 12 bytes; this version's are 16 and 12).
    """
    if version == PROTOCOL_VERSION:
        return
    if version is None:
        n = len(msg.data)
        spoken = {("SIL_Tick", 8): "1", ("SIL_Ack", 6): "1",
                  ("SIL_Tick", 12): "2"}.get((name, n), "an unknown one")
        mine = MARKER_LENGTHS[name]
        raise ProtocolVersionError(
            f"{peer} speaks lockstep protocol {spoken} ({name} of {n} bytes); this steer-sil "
            f"speaks protocol {PROTOCOL_VERSION} ({name} of {mine} bytes, CAN FD): see "
            "docs/protocol.md")
    raise ProtocolVersionError(
        f"{peer} speaks lockstep protocol {version} ({name}); this steer-sil speaks "
        f"protocol {PROTOCOL_VERSION}: see docs/protocol.md")


Marker = TypeVar("Marker", SilTick, SilAck)

_MARKER_NAMES: dict[type, str] = {SilTick: "SIL_Tick", SilAck: "SIL_Ack"}


def decode_marker(codec: Codec, msg: can.Message, kind: type[Marker], peer: str) -> Marker:
    """Decode a ``SIL_Tick`` or ``SIL_Ack`` sent by ``peer`` (e.g. ``"the plant"``).

    Parameters
    ----------
    codec : Codec
        The system's codec.
    msg : can.Message
        A frame of the marker's id.
    kind : type
        :class:`~steer_sil.harness.can.sil.SilTick` or :class:`~steer_sil.harness.can.sil.SilAck`.
    peer : str
        The sender, as the error message names it.

    Returns
    -------
    SilTick or SilAck
        The marker, of this protocol version.

    Raises
    ------
    ProtocolVersionError
        The peer speaks another version of the protocol (:func:`check_version`).
    CodecError
        The frame does not decode and is no marker of an older version either.
    """
    name = _MARKER_NAMES[kind]
    try:
        frame = codec.decode(msg).frame
    except CodecError:
        check_version(name, msg, None, peer)
        raise
    assert isinstance(frame, kind)
    check_version(name, msg, frame.version, peer)
    return frame


class Pool:
    """Frames of one sender that no closed segment has taken yet, without repeats.

    A marker closes a segment by its frame count and :func:`digest`:
    :meth:`take` finds the frames of the pool that make it, whatever else the
    pool holds (late copies of earlier segments, frames of a later segment that
    came first, foreign frames), so that a copy can never complete a later
    segment. Frames age by one at every marker (a closing, or :meth:`age` for a
    marker whose frames were not taken); late copies of the last :data:`RECENT`
    segments and frames older than :data:`MAX_AGE` markers are dropped
    (:meth:`drain_dropped` gives them, e.g. for the recorder's log of copies).

    >>> from steer_sil.harness.can.sil import digest, frame_record
    >>> a = can.Message(arbitration_id=0x10, data=b"\\x01", is_extended_id=False)
    >>> b = can.Message(arbitration_id=0x10, data=b"\\x02", is_extended_id=False)
    >>> p = Pool()
    >>> p.add(a), p.add(a), p.add(b), len(p)
    (True, False, True, 2)
    >>> [m.data[0] for m in p.take(1, digest([frame_record(b)]))], len(p)
    ([2], 1)
    >>> p.take(1, 12345) is None
    True
    """

    __slots__ = ("_age", "_dropped", "_frames", "_recent", "_recent_set")

    def __init__(self) -> None:
        self._frames: dict[bytes, can.Message] = {}
        self._age: dict[bytes, int] = {}
        self._recent: deque[list[bytes]] = deque()
        self._recent_set: dict[bytes, int] = {}
        self._dropped: list[can.Message] = []

    def add(self, msg: can.Message) -> bool:
        """Add a frame; False (not added) when an identical one is already here.

        A copy makes the frame here the newest again (a segment sent again is then
        the newest set, whatever traffic came since the first copy).
        """
        rec = frame_record(msg)
        if rec in self._frames:
            self._frames[rec] = self._frames.pop(rec)
            self._age[rec] = 0
            return False
        self._frames[rec] = msg
        self._age[rec] = 0
        if len(self._frames) > MAX_POOL:  # the oldest first (insertion order)
            old = next(iter(self._frames))
            self._dropped.append(self._frames.pop(old))
            del self._age[old]
        return True

    def take(self, count: int, want: int, tries: int = MAX_TRIES) -> list[can.Message] | None:
        """The ``count`` frames whose digest is ``want``, in canonical order, or None.

        The frames are removed; the rest age by one closing. None: no such set
        (yet) among the frames here, within ``tries`` candidate orders; nothing changes.
        """
        recs = list(self._frames)
        n = len(recs)
        if n < count:
            return None
        if n == count:
            sets: Iterable[Sequence[bytes]] = (recs,)
        else:
            # the likeliest sets first: what came since the last marker, then the
            # pool without late copies of recent segments, then any set, those of the
            # newest frames first (a segment is sent just before its marker; other
            # traffic, e.g. another run's, lies between and before)
            newest = [r for r in recs if self._age[r] == 0]
            fresh = [r for r in recs if r not in self._recent_set]
            sets = chain((s for s in (newest, fresh) if len(s) == count),
                         _newest_first(recs, count))
        chosen: list[bytes] | None = None
        max_tries, tries = tries, 0
        for candidate in sets:
            for order in _orders(candidate):
                tries += 1
                if digest(order) == want:
                    chosen = order
                    break
                if tries >= max_tries:
                    return None
            if chosen is not None:
                break
        if chosen is None:
            return None
        out = [self._frames.pop(r) for r in chosen]
        for r in chosen:
            del self._age[r]
        self._close(chosen)
        return out

    def _close(self, chosen: list[bytes]) -> None:
        self._recent.append(chosen)
        for r in chosen:
            self._recent_set[r] = self._recent_set.get(r, 0) + 1
        if len(self._recent) > RECENT:
            for r in self._recent.popleft():
                left = self._recent_set[r] - 1
                if left:
                    self._recent_set[r] = left
                else:
                    del self._recent_set[r]
        for r in list(self._frames):
            age = self._age[r] + 1
            if age > MAX_AGE or r in self._recent_set:
                self._dropped.append(self._frames.pop(r))
                del self._age[r]
            else:
                self._age[r] = age

    def age(self) -> None:
        """A marker came whose frames were not taken: every frame here ages by one.

        Frames older than :data:`MAX_AGE` markers are dropped, so that frames of
        segments nobody takes (the receiver lost its place and waits for them to be
        sent again) cannot pile up.
        """
        for r in list(self._frames):
            a = self._age[r] + 1
            if a > MAX_AGE:
                self._dropped.append(self._frames.pop(r))
                del self._age[r]
            else:
                self._age[r] = a

    def drain_dropped(self) -> list[can.Message]:
        """The frames dropped since the last call (late copies, strays)."""
        out, self._dropped = self._dropped, []
        return out

    def rest(self) -> tuple[list[can.Message], list[can.Message]]:
        """Empty the pool: (frames that came after the last marker and are no copy of a
        recent segment, the others)."""
        fresh = [m for r, m in self._frames.items()
                 if r not in self._recent_set and self._age[r] == 0]
        copies = [m for r, m in self._frames.items()
                  if r in self._recent_set or self._age[r] != 0]
        copies.extend(self.drain_dropped())
        self._frames.clear()
        self._age.clear()
        return fresh, copies

    def clear(self) -> None:
        """Drop every frame held (they go to :meth:`drain_dropped`)."""
        self._dropped.extend(self._frames.values())
        self._frames.clear()
        self._age.clear()

    def __len__(self) -> int:
        return len(self._frames)


def _newest_first(recs: Sequence[bytes], count: int) -> Iterator[tuple[bytes, ...]]:
    """Every ``count``-subset of ``recs`` (oldest first) once, those within the newest
    ``w`` frames before any reaching further back (``w`` = count, count + 1, ...)."""
    if count == 0:
        yield ()
        return
    n = len(recs)
    for w in range(count, n + 1):
        oldest = recs[n - w]  # the subsets whose oldest frame is the w-th newest
        for rest in combinations(recs[n - w + 1:], count - 1):
            yield (oldest, *rest)


def _orders(records: Sequence[bytes]) -> Iterator[list[bytes]]:
    """The canonical orders a set of frame records can have: ascending id, and every
    order of the frames of one id (the order they came in first)."""
    groups: dict[bytes, list[bytes]] = {}
    for r in sorted(records, key=lambda r: r[:5]):  # id and flags; stable: arrival order
        groups.setdefault(r[:5], []).append(r)
    parts = list(groups.values())
    if all(len(g) == 1 for g in parts):
        yield [g[0] for g in parts]
        return
    yield from _lazy_orders(parts)


def _lazy_orders(parts: list[list[bytes]]) -> Iterator[list[bytes]]:
    """Every order of each part, parts in sequence, lazily (a babbling sender's dozens
    of frames of one id have more orders than memory: the caller stops early)."""
    if not parts:
        yield []
        return
    for head in permutations(parts[0]):  # the order they came in first
        for tail in _lazy_orders(parts[1:]):
            yield [*head, *tail]


def frame_key(msg: can.Message) -> tuple[int, bool, bytes]:
    """What makes a frame a repeat of another: id, id kind and payload."""
    return (msg.arbitration_id, msg.is_extended_id, bytes(msg.data))

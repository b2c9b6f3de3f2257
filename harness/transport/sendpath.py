"""A node's transmit path (:class:`SendPath`) and deliberate transport faults for tests."""

from __future__ import annotations

import random
import time
from collections.abc import Sequence
from typing import Protocol

import can

from steer_sil.harness.transport.io import send_frames

__all__ = ["RANDOM_KINDS", "SIL_IDS", "SendPath", "TransportFaults"]

SIL_IDS = {"SIL_Tick": 0x7F0, "SIL_Ack": 0x7F1, "SIL_Control": 0x7F2, "SIL_Request": 0x7F3}
"""Ids of the harness frames in every bundled matrix (docs/protocol.md)."""
RANDOM_KINDS = frozenset({"data", "tick", "ack", "request"})
"""The kinds of frames ``random@`` may touch."""


class SendPath(Protocol):
    """What a node sends its frames through (its transmit path).

    :class:`TransportFaults` is one (deliberate transport faults for tests); a
    fault injector that edits frames in the sender's path (drop, corrupt,
    freeze, offset, ...) is another. ``t`` is the node's time of the send
    (simulated seconds), ``counted`` False for protocol traffic whose number
    depends on wall time (requests, copies sent again).
    """

    def send(self, bus: can.BusABC, msgs: Sequence[can.Message], counted: bool = True,
             t: float = 0.0) -> None:
        """Send ``msgs`` on ``bus`` (or what the path makes of them)."""
        ...


class TransportFaults:
    """Deliberate transport faults of one node, for tests of the lockstep protocol.

    The spec is a comma-separated list of items, each naming the ``n``-th call
    of :meth:`send` of this node (counted from 0; in lockstep the plant makes one
    call per segment and the ECU one per answer):

    ``drop@N``
        the frames of call N are not sent (a lost datagram);
    ``dropone@N:I``
        frame I of call N is not sent;
    ``dup@N``
        the frames of call N are sent twice (a duplicated datagram);
    ``delay@N:S``
        call N waits S seconds first (a slow peer);
    ``random@SEED:P[:KINDS]``
        every frame of every call (requests and copies sent again too), drawn
        from a generator seeded with SEED: with probability P each it is lost,
        sent twice, or held back and sent with the node's next call at a random
        place among its frames (delayed and reordered). KINDS (``+``-separated,
        default all four) limits it to ``data`` (the system's frames),
        ``tick`` (``SIL_Tick``), ``ack`` (``SIL_Ack``) and ``request``
        (``SIL_Request``); ``SIL_Control`` is never touched.

    >>> TransportFaults("drop@3,delay@10:0.25").items
    {3: [('drop', 0.0)], 10: [('delay', 0.25)]}
    >>> f = TransportFaults("random@7:0.05:data+ack")
    >>> f.random_p, sorted(f.random_kinds)
    (0.05, ['ack', 'data'])
    """

    def __init__(self, spec: str = "", sil_ids: dict[str, int] | None = None) -> None:
        self.items: dict[int, list[tuple[str, float]]] = {}
        self.calls = 0
        self.applied = 0
        self.random_p = 0.0
        self.random_kinds: frozenset[str] = frozenset()
        self._rng: random.Random | None = None
        self._held: list[can.Message] = []
        ids = SIL_IDS if sil_ids is None else sil_ids
        self._kind_of = {ids["SIL_Tick"]: "tick", ids["SIL_Ack"]: "ack",
                         ids["SIL_Request"]: "request", ids["SIL_Control"]: "control"}
        for part in filter(None, (p.strip() for p in spec.split(","))):
            if part.startswith("random@"):
                self._parse_random(part)
                continue
            kind, sep, rest = part.partition("@")
            n_text, _, arg = rest.partition(":")
            if not sep or kind not in ("drop", "dropone", "dup", "delay") or not n_text.isdigit():
                raise ValueError(
                    f"bad transport fault {part!r}; expected drop@N, dropone@N:I, dup@N or "
                    "delay@N:S"
                )
            value = 0.0
            if kind in ("dropone", "delay"):
                try:
                    value = float(arg)
                except ValueError:
                    raise ValueError(f"bad transport fault {part!r}: {arg!r} is not a number") \
                        from None
            self.items.setdefault(int(n_text), []).append((kind, value))

    def _parse_random(self, part: str) -> None:
        fields = part[len("random@"):].split(":")
        try:
            seed, p = int(fields[0]), float(fields[1])
        except (IndexError, ValueError):
            raise ValueError(f"bad transport fault {part!r}; expected random@SEED:P[:KINDS]") \
                from None
        if not 0.0 <= p <= 1.0 / 3.0:
            raise ValueError(f"bad transport fault {part!r}: P must be in 0..1/3, got {p}")
        kinds = frozenset(fields[2].split("+")) if len(fields) > 2 else RANDOM_KINDS
        if not kinds <= RANDOM_KINDS:
            raise ValueError(f"bad transport fault {part!r}: kinds {sorted(kinds - RANDOM_KINDS)} "
                             f"unknown; expected some of {'+'.join(sorted(RANDOM_KINDS))}")
        self._rng = random.Random(seed)
        self.random_p = p
        self.random_kinds = kinds

    def _random(self, msgs: Sequence[can.Message]) -> list[can.Message]:
        """The frames of one call after the random faults (see the class)."""
        rng, p = self._rng, self.random_p
        assert rng is not None
        out: list[can.Message] = []
        for m in msgs:
            kind = "data" if m.is_extended_id else self._kind_of.get(m.arbitration_id, "data")
            if kind not in self.random_kinds:
                out.append(m)
                continue
            r = rng.random()
            if r < p:
                self.applied += 1  # lost
            elif r < 2 * p:
                self.applied += 1
                out += [m, m]
            elif r < 3 * p:
                self.applied += 1
                self._held.append(m)
                continue
            else:
                out.append(m)
        held, self._held = [m for m in self._held if m not in out], []
        for m in held:
            out.insert(rng.randrange(len(out) + 1), m)
        return out

    def send(self, bus: can.BusABC, msgs: Sequence[can.Message], counted: bool = True,
             t: float = 0.0) -> None:
        """Send ``msgs`` (:func:`send_frames`), applying the faults of this call.

        Calls with ``counted=False`` (protocol requests, whose number depends on
        wall time) are sent as they are and do not advance the call count.
        """
        if self._rng is not None:
            msgs = self._random(msgs)
            if not msgs:
                return
        if not counted:
            send_frames(bus, msgs)
            return
        n = self.calls
        self.calls += 1
        todo = self.items.get(n)
        if not todo:
            send_frames(bus, msgs)
            return
        out = list(msgs)
        copies = 1
        for kind, value in todo:
            self.applied += 1
            if kind == "drop":
                out = []
            elif kind == "dropone":
                i = int(value)
                out = [m for j, m in enumerate(out) if j != i]
            elif kind == "dup":
                copies = 2
            elif kind == "delay":
                time.sleep(value)
        for _ in range(copies):
            if out:
                send_frames(bus, out)

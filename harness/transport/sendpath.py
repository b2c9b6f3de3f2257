"""A node's transmit path (:class:`SendPath`) and deliberate transport faults for tests."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Protocol

import can

from steer_sil.harness.transport.io import send_frames

__all__ = ["SendPath", "TransportFaults"]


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
        call N waits S seconds first (a slow peer).

    >>> TransportFaults("drop@3,delay@10:0.25").items
    {3: [('drop', 0.0)], 10: [('delay', 0.25)]}
    """

    def __init__(self, spec: str = "") -> None:
        self.items: dict[int, list[tuple[str, float]]] = {}
        self.calls = 0
        self.applied = 0
        for part in filter(None, (p.strip() for p in spec.split(","))):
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

    def send(self, bus: can.BusABC, msgs: Sequence[can.Message], counted: bool = True,
             t: float = 0.0) -> None:
        """Send ``msgs`` (:func:`send_frames`), applying the faults of this call.

        Calls with ``counted=False`` (protocol requests, whose number depends on
        wall time) are sent as they are and do not advance the call count.
        """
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

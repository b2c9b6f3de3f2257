"""The frames a node sends: encoded with their E2E alive counters, counted per message.

One place for the sender side of the alive counter (was repeated in the plant's and
the ECU's core): each message's counter starts at 0 and advances by one per frame,
modulo the message's counter modulus; a message without E2E protection is encoded
as it is.
"""

from __future__ import annotations

from collections.abc import Iterable

import can

from steer_sil.harness.can.codec import Codec

__all__ = ["OutputEncoder"]


class OutputEncoder:
    """The encoder of a node's outputs (see the module docstring).

    Parameters
    ----------
    codec : Codec
        The system's codec.
    names : iterable of str
        The messages the node sends.

    Attributes
    ----------
    modulus : dict of str to int
        Alive-counter modulus of each output (0: not E2E protected).
    sent_by_message : dict of str to int
        Frames encoded per output.
    """

    def __init__(self, codec: Codec, names: Iterable[str]) -> None:
        self.codec = codec
        self.modulus: dict[str, int] = {n: codec.counter_modulus(n) for n in names}
        self.sent_by_message: dict[str, int] = dict.fromkeys(self.modulus, 0)
        self._counters: dict[str, int] = {}

    def encode(self, name: str, frame: object) -> can.Message:
        """``frame`` of output ``name`` encoded, its alive counter advanced (counted as sent)."""
        mod = self.modulus[name]
        if mod:
            c = (self._counters.get(name, -1) + 1) % mod
            self._counters[name] = c
            msg = self.codec.encode(frame, counter=c)
        else:
            msg = self.codec.encode(frame)
        self.sent_by_message[name] += 1
        return msg

"""How frame dataclasses map onto DBC messages: :class:`FrameSpec`, one row per message.

A system's frames are frozen dataclasses; a table of :class:`FrameSpec` rows (one
per DBC message: dataclass field -> DBC signal; the E2E CRC and counter are filled
by the codec and not mapped) is the only place where DBC message and signal names
meet the field names. The codec (:class:`steer_sil.harness.can.codec.Codec`)
compiles one encoder and one decoder per row from the loaded DBC.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

__all__ = ["FrameSpec", "message_of_type", "saturating"]


@dataclass(frozen=True, slots=True)
class FrameSpec:
    """How one frame dataclass maps onto one DBC message (a row of a mapping table).

    Attributes
    ----------
    message : str
        DBC message name.
    type : type
        Frozen dataclass; field types ``float``, ``int`` or ``bool``.
    fields : Mapping[str, str]
        Dataclass field -> DBC signal; every signal of the message except the
        E2E CRC and counter must be mapped, every field must have a signal.
    wrap : tuple of str
        Angle fields wrapped into [0, 2π) and quantised on encode: the signal
        must be unsigned, offset 0, scale 2π/2**n; a value that rounds to 2**n
        counts (just below 2π) is sent as 0 counts. Never rejected for range,
        only for being non-finite.
    saturate : bool
        The sender saturates at the DBC minimum/maximum (a real sensor or
        actuator does) instead of raising; NaN still raises.
    """

    message: str
    type: type
    fields: Mapping[str, str]
    wrap: tuple[str, ...] = ()
    saturate: bool = False

    def __post_init__(self) -> None:
        # a read-only copy: the tables are module constants
        object.__setattr__(self, "fields", MappingProxyType(dict(self.fields)))
        object.__setattr__(self, "wrap", tuple(self.wrap))
        _MESSAGE_OF_TYPE.setdefault(self.type, self.message)


_MESSAGE_OF_TYPE: dict[type, str] = {}
"""The message each frame type's first :class:`FrameSpec` maps it to, for error texts that
name the message of a frame type another matrix carries."""


def message_of_type(frame_type: type) -> str | None:
    """The DBC message a :class:`FrameSpec` maps ``frame_type`` to (None: no spec does).

    >>> from steer_sil.harness.can.sil import SilAck
    >>> message_of_type(SilAck), message_of_type(float)
    ('SIL_Ack', None)
    """
    return _MESSAGE_OF_TYPE.get(frame_type)


def saturating(frames: Iterable[FrameSpec], messages: Iterable[str]) -> tuple[FrameSpec, ...]:
    """``frames`` with the specs of ``messages`` made saturating (the sender clips at the
    DBC range, like a real sensor or actuator), the others unchanged.

    >>> from steer_sil.harness.can.sil import SIL_FRAMES
    >>> [s.saturate for s in saturating(SIL_FRAMES[:2], ["SIL_Ack"])]
    [False, True]
    """
    names = set(messages)
    out = tuple(dataclasses.replace(s, saturate=True) if s.message in names else s
                for s in frames)
    missing = names - {s.message for s in out}
    if missing:
        raise ValueError(f"saturating: no frame spec for {sorted(missing)}")
    return out

"""Every message of any DBC, compiled: dict-based ``decode(can.Message)`` and ``encode``."""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools

from steer_sil.harness.can.database import CodecError, _resolve, load_database
from steer_sil.harness.can.message import MessageCodec

__all__ = ["DecodedMessage", "Matrix"]


@dataclass(frozen=True, slots=True)
class DecodedMessage:
    """A CAN frame decoded by a :class:`Matrix` (signal names, no dataclass).

    Attributes
    ----------
    name : str
        DBC message name.
    signals : dict
        Physical value of every signal (E2E signals included) in DBC order;
        ``int`` for integer-valued signals (integer scale and offset).
    counter : int or None
        E2E alive counter, None for unprotected messages.
    crc_ok : bool or None
        E2E CRC check result, None for unprotected messages.
    timestamp : float
        Timestamp of the CAN message, s.
    """

    name: str
    signals: dict[str, float | int]
    counter: int | None
    crc_ok: bool | None
    timestamp: float


# ------------------------------------------------------------------------ Matrix

_EXTENDED = 1 << 31  # lookup key bit of an extended id


def _ident(frame_id: int, extended: bool) -> str:
    return f"0x{frame_id:08X} (extended)" if extended else f"0x{frame_id:03X} (standard)"


class Matrix:
    """Every message of a DBC, compiled: dict-based encode/decode for any matrix.

    Parameters
    ----------
    dbc : str, Path or cantools.database.can.Database
        A bundled matrix name (``"eps"``), a DBC path (loaded strictly) or an
        already loaded database.

    Attributes
    ----------
    db : cantools.database.can.Database
    path : Path or None
        The DBC file, None for a database passed in.
    source : str
        File name for messages (``"eps.dbc"``).
    messages : dict[str, MessageCodec]
        By name, DBC order.
    nodes : tuple of str

    Raises
    ------
    FileNotFoundError
        Neither a bundled name nor a file.
    CodecError
        Not a valid DBC, or a message that cannot be compiled (one line).

    Examples
    --------
    >>> m = Matrix("tractor")
    >>> msg = m.encode("SIL_Request", {"RequestAfterTick": 41, "RequestKind": 1,
    ...                                "RequestRunId": 0x1234})
    >>> hex(msg.arbitration_id), msg.data.hex()
    ('0x7f3', '29000000013412')
    >>> m.decode(msg).signals
    {'RequestAfterTick': 41, 'RequestKind': 1, 'RequestRunId': 4660}
    """

    __slots__ = ("_by_key", "db", "messages", "nodes", "path", "source")

    def __init__(self, dbc: str | Path | Any = "eps") -> None:
        if isinstance(dbc, cantools.database.can.Database):
            self.path: Path | None = None
            self.db: Any = dbc
            name = dbc.dbc.attributes.get("DBName") if dbc.dbc is not None else None
            self.source = f'database "{name.value}"' if name is not None else "the database"
        else:
            self.path = _resolve(dbc)
            self.db = load_database(self.path)
            self.source = self.path.name
        defaults: dict[str, Any] = {}
        if self.db.dbc is not None:
            for key, definition in self.db.dbc.attribute_definitions.items():
                defaults[key] = definition.default_value
        self.messages: dict[str, MessageCodec] = {}
        self._by_key: dict[int, MessageCodec] = {}
        for message in self.db.messages:
            codec = MessageCodec(message, self.source, defaults)
            self.messages[codec.name] = codec
            self._by_key[codec.frame_id | (_EXTENDED if codec.is_extended else 0)] = codec
        self.nodes: tuple[str, ...] = tuple(n.name for n in self.db.nodes)

    def lookup(self, msg: can.Message) -> MessageCodec | None:
        """The message codec of a CAN frame's id (and extended flag), None when unknown."""
        key = msg.arbitration_id | _EXTENDED if msg.is_extended_id else msg.arbitration_id
        return self._by_key.get(key)

    def _unknown(self, msg: can.Message) -> CodecError:
        return CodecError(
            f"unknown frame id {_ident(msg.arbitration_id, bool(msg.is_extended_id))}: "
            f"not a message of {self.source}"
        )

    def decode(self, msg: can.Message) -> DecodedMessage:
        """Decode a CAN frame by its id.

        Raises
        ------
        CodecError
            Unknown id, or a payload length other than the DBC's.
        """
        codec = self.lookup(msg)
        if codec is None:
            raise self._unknown(msg)
        data = msg.data
        signals = codec._decode(data)
        counter, crc_ok = codec._check(data)
        return DecodedMessage(codec.name, signals, counter, crc_ok, msg.timestamp)

    def encode(
        self,
        name: str,
        values: Mapping[str, float],
        counter: int | None = None,
        timestamp: float = 0.0,
    ) -> can.Message:
        """Encode message ``name`` (see :meth:`MessageCodec.encode`) into a ``can.Message``."""
        codec = self.message(name)
        return can.Message(
            timestamp=timestamp,
            arbitration_id=codec.frame_id,
            is_extended_id=codec.is_extended,
            is_fd=codec.is_fd,
            dlc=codec.length,
            data=codec.encode(values, counter),
        )

    def message(self, name: str) -> MessageCodec:
        """The compiled message ``name``.

        Raises
        ------
        CodecError
            No such message (the names are listed for a small matrix, the
            closest ones for a large one).
        """
        codec = self.messages.get(name)
        if codec is None:
            names = list(self.messages)
            if len(names) <= 20:
                hint = f"expected one of {sorted(names)}"
            else:
                close = difflib.get_close_matches(name, names, n=3)
                hint = f"closest {close}" if close else f"{len(names)} messages"
            raise CodecError(f"unknown message {name!r} in {self.source}; {hint}")
        return codec

    def cycle_time_s(self, name: str) -> float:
        """Nominal cycle time of message ``name`` (``GenMsgCycleTime``), s.

        Raises
        ------
        CodecError
            Unknown message, or no positive cycle time in the DBC.
        """
        cycle = self.message(name).cycle_time_s
        if cycle is None:
            raise CodecError(f"message {name!r} has no GenMsgCycleTime; expected a value > 0 ms")
        return cycle

    def protected(self, name: str) -> bool:
        """True when message ``name`` is E2E protected (sets ``E2EDataID``)."""
        return self.message(name).e2e is not None

    def data_id(self, name: str) -> int | None:
        """``E2EDataID`` of message ``name``, None when unprotected."""
        e2e = self.message(name).e2e
        return None if e2e is None else e2e.data_id

    def senders(self, name: str) -> tuple[str, ...]:
        """Sending nodes of message ``name``."""
        return self.message(name).senders

    def __repr__(self) -> str:
        return f"Matrix({self.source!r}, {len(self.messages)} messages)"

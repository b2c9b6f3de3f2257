"""Frame ids in text and the DBC index that resolves names, ids and sender nodes."""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from steer_sil.harness.can.database import CodecError, load_dbc
from steer_sil.harness.logs.read import LogError

__all__ = ["DbcIndex", "SelectionError", "format_frame_id", "parse_frame_id", "resolve_ids"]


class SelectionError(LogError, ValueError):
    """A frame selection or DBC filter that cannot be applied (unknown node, bad id, ...)."""


# --------------------------------------------------------------------------- ids, DBC


def parse_frame_id(text: str) -> int:
    """Parse an arbitration id: ``0x`` hex or decimal, 0..0x1FFFFFFF.

    >>> parse_frame_id("0x0A0"), parse_frame_id("160")
    (160, 160)
    """
    t = text.strip()
    try:
        value = int(t, 16) if t.lower().startswith("0x") else int(t, 10)
    except ValueError:
        raise SelectionError(
            f"expected a frame id as 0x<hex> or a decimal integer, got {text!r}"
        ) from None
    if not 0 <= value <= 0x1FFFFFFF:
        raise SelectionError(f"expected a frame id in 0x0..0x1FFFFFFF, got {text!r}")
    return value


def format_frame_id(frame_id: int, extended: bool) -> str:
    """``0x0A0`` for a standard id, ``0x18EBFF00`` (8 digits) for an extended one.

    >>> format_frame_id(0xA0, False), format_frame_id(0x18EBFF00, True)
    ('0x0A0', '0x18EBFF00')
    """
    return f"0x{frame_id:08X}" if extended else f"0x{frame_id:03X}"


class DbcIndex:
    """A DBC's messages by (id, extended flag), and its nodes.

    Plain cantools on the loaded database rather than the compiled
    :class:`~steer_sil.harness.can.matrix.Matrix`: selecting frames by id, name or
    sender and checking lengths works for any DBC, also one the Matrix does not
    compile (multiplexed or container messages).

    Parameters
    ----------
    dbc
        Bundled matrix name (``"eps"``) or DBC path, loaded strictly, else
        non-strictly with a note (:func:`steer_sil.harness.can.database.load_dbc`,
        as every command that reads a DBC).

    Attributes
    ----------
    notes : tuple of str
        The loading notes (``"<file> loaded non-strictly: ..."``), or none.
    """

    def __init__(self, dbc: str | os.PathLike[str]) -> None:
        try:
            self.db: Any
            self.db, self.notes = load_dbc(dbc if isinstance(dbc, str) else Path(dbc))
        except CodecError as e:
            raise SelectionError(str(e)) from e
        self.name = str(dbc)
        self._by_key: dict[tuple[int, bool], Any] = {
            (int(m.frame_id), bool(m.is_extended_frame)): m for m in self.db.messages
        }
        self._by_name: dict[str, Any] = {m.name: m for m in self.db.messages}

    @property
    def nodes(self) -> tuple[str, ...]:
        """Node names of the DBC, in DBC order."""
        return tuple(n.name for n in self.db.nodes)

    def message(self, frame_id: int, extended: bool) -> Any | None:
        """The cantools message of a frame, ``None`` when not in the DBC."""
        return self._by_key.get((frame_id, extended))

    def by_name(self, name: str) -> Any:
        """The cantools message called ``name``.

        Raises
        ------
        SelectionError
            No such message; the message lists the DBC's messages.
        """
        m = self._by_name.get(name)
        if m is None:
            raise SelectionError(
                f"unknown message {name!r} in {self.name}; expected one of "
                f"{', '.join(sorted(self._by_name))}"
            )
        return m

    def sender_keys(self, nodes: Iterable[str]) -> frozenset[tuple[int, bool]]:
        """(id, extended) of every message whose DBC senders include one of ``nodes``.

        Raises
        ------
        SelectionError
            A node that is not in the DBC.
        """
        wanted = list(nodes)
        known = set(self.nodes)
        for node in wanted:
            if node not in known:
                raise SelectionError(
                    f"unknown node {node!r} in {self.name}; expected one of "
                    f"{', '.join(self.nodes)}"
                )
        return frozenset(
            key for key, m in self._by_key.items() if set(m.senders) & set(wanted)
        )

    def resolve_id(self, text: str) -> int:
        """A frame id given as a number or as a DBC message name."""
        if text in self._by_name:
            return int(self._by_name[text].frame_id)
        return parse_frame_id(text)


def resolve_ids(texts: Sequence[str], dbc: DbcIndex | None) -> frozenset[int]:
    """Frame ids from ``--id`` arguments (numbers; message names when a DBC is given)."""
    out: set[int] = set()
    for t in texts:
        if dbc is not None:
            out.add(dbc.resolve_id(t))
        else:
            try:
                out.add(parse_frame_id(t))
            except SelectionError:
                raise SelectionError(
                    f"expected a frame id as 0x<hex> or a decimal integer, got {t!r} "
                    "(message names need --dbc)"
                ) from None
    return frozenset(out)

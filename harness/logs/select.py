"""Frame selection, shared by ``cut`` and ``replay``.

:class:`FrameSelection`: a time window in seconds from the log start (the
timestamp of the first frame of the log), half-open ``[start_s, end_s)`` so that
consecutive cuts do not overlap, arbitration ids to keep or drop, and the sender
nodes of a DBC (only frames whose DBC message is sent by one of those nodes are
kept; frames unknown to the DBC are dropped). Ids are matched by number, standard
and extended alike.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import can

from steer_sil.harness.logs.ids import DbcIndex, SelectionError, resolve_ids

__all__ = ["FrameSelection", "SelectionError", "build_selection"]


# --------------------------------------------------------------------------- selection


@dataclass(frozen=True, slots=True)
class FrameSelection:
    """Which frames of a log to keep.

    Parameters
    ----------
    start_s, end_s
        Time window in seconds from the log start (timestamp of its first frame),
        half-open ``[start_s, end_s)``; ``None`` leaves that side open.
    ids
        Keep only these arbitration ids (``None``: all).
    exclude_ids
        Drop these arbitration ids.
    sender_keys
        Keep only frames whose (id, extended) is a message of these DBC senders
        (``None``: no node filter); see :meth:`DbcIndex.sender_keys`.
    notes
        Remarks on the DBC the selection was built from (a non-strict load).

    Raises
    ------
    ValueError
        A negative or non-finite bound, or ``end_s <= start_s``.
    """

    start_s: float | None = None
    end_s: float | None = None
    ids: frozenset[int] | None = None
    exclude_ids: frozenset[int] = frozenset()
    sender_keys: frozenset[tuple[int, bool]] | None = None
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("start_s", "end_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite value >= 0 s, got {v}")
        if self.start_s is not None and self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(
                f"end_s must be greater than start_s={self.start_s} s, got {self.end_s}"
            )

    @property
    def origin_s(self) -> float:
        """Window start relative to the log start, s (0 when open)."""
        return 0.0 if self.start_s is None else self.start_s

    def reject(self, msg: can.Message, log_start: float) -> str | None:
        """Why ``msg`` is not selected (``"window"``, ``"id"``, ``"node"``), or ``None``.

        The time from the log start is rounded to the nanosecond, so that a log's
        decimal timestamps meet decimal bounds exactly (100.05 - 100.0 is 0.05).
        """
        rel = round(msg.timestamp - log_start, 9)
        if (self.start_s is not None and rel < self.start_s) or (
            self.end_s is not None and rel >= self.end_s
        ):
            return "window"
        if not msg.is_error_frame:
            aid = msg.arbitration_id
            if (self.ids is not None and aid not in self.ids) or aid in self.exclude_ids:
                return "id"
            if self.sender_keys is not None and (
                (aid, bool(msg.is_extended_id)) not in self.sender_keys
            ):
                return "node"
        elif self.ids is not None or self.sender_keys is not None:
            # error frames have no id: an id or node filter does not select them
            return "id" if self.ids is not None else "node"
        return None


def build_selection(
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    ids: Sequence[str] = (),
    exclude_ids: Sequence[str] = (),
    dbc: str | os.PathLike[str] | None = None,
    from_nodes: Sequence[str] = (),
) -> FrameSelection:
    """A :class:`FrameSelection` from command-line values (ids as text).

    Raises
    ------
    SelectionError
        Bad ids, an unknown node or message, ``--from-node`` without ``--dbc``, or a
        bad window.
    """
    index = DbcIndex(dbc) if dbc is not None else None
    if from_nodes and index is None:
        raise SelectionError("--from-node needs --dbc (the DBC names each message's sender)")
    try:
        return FrameSelection(
            start_s=start_s,
            end_s=end_s,
            ids=resolve_ids(ids, index) if ids else None,
            exclude_ids=resolve_ids(exclude_ids, index),
            sender_keys=index.sender_keys(from_nodes) if index is not None and from_nodes
            else None,
            notes=index.notes if index is not None else (),
        )
    except ValueError as e:
        if isinstance(e, SelectionError):
            raise
        raise SelectionError(str(e).replace("start_s", "--start").replace("end_s", "--end")) \
            from e

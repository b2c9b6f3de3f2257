"""CAN log tools: robust reading, frame selection, ``info``, ``cut``, ``convert``, ``mutate``.

Every format python-can reads (:func:`can.LogReader`: ``.log`` candump, ``.asc``,
``.blf``, ``.csv``, ``.trc``, ``.db``, ``.mf4``, and gzip of the text ones) can be
read; every format :class:`can.Logger` writes can be written (the suffix decides).

Reading third-party logs
------------------------
python-can's text readers raise on a line they cannot parse, which ends the
iteration. :func:`read_log` survives that: it remembers the number of the offending
line, opens the file again without it, and (for the stateful ASC/TRC/CSV readers,
whose header state must be re-read) drops the frames it already delivered. Each
such line is counted in :attr:`ReadStats.malformed`; the first one is kept as a
one-line description. A binary log (BLF, ...) that cannot be read further ends with
one :class:`LogFormatError` naming the file and the frame count so far.

Frame selection
---------------
:class:`FrameSelection` is shared by ``cut`` and ``replay``: a time window in
seconds from the log start (the timestamp of the first frame of the log),
half-open ``[start_s, end_s)`` so that consecutive cuts do not overlap, arbitration
ids to keep or drop, and the sender nodes of a DBC (only frames whose DBC message
is sent by one of those nodes are kept; frames unknown to the DBC are dropped).
Ids are matched by number, standard and extended alike.
"""

from __future__ import annotations

import dataclasses
import gzip
import heapq
import json
import math
import os
import re
import sys
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, ClassVar, TextIO, cast

import can
from can.io.canutils import CanutilsLogReader
from can.io.generic import TextIOMessageReader
from can.io.player import MESSAGE_READERS

from steer_sil.harness.can.database import CodecError, load_database
from steer_sil.harness.can.matrix import Matrix

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib  # type: ignore[import-not-found, unused-ignore]

__all__ = [
    "E2E_KINDS",
    "FAULT_KINDS",
    "SPEC_FORM",
    "UNREPRESENTABLE",
    "VALUE_KINDS",
    "CopyResult",
    "DbcIndex",
    "FaultResult",
    "FaultSpec",
    "FaultSpecError",
    "FrameSelection",
    "IdStats",
    "LogError",
    "LogFormatError",
    "LogInfo",
    "MutationReport",
    "ReadStats",
    "SelectionError",
    "build_selection",
    "convert_log",
    "cut_log",
    "format_frame_id",
    "load_faults",
    "log_info",
    "mutate_log",
    "parse_fault",
    "parse_frame_id",
    "read_log",
    "resolve_ids",
    "write_strict_json",
]

#: Malformed lines tolerated in one text log before reading gives up.
MAX_MALFORMED_LINES = 1000


class LogError(Exception):
    """Base class of the log tool errors."""


class LogFormatError(LogError, ValueError):
    """A log that cannot be read (unknown suffix, broken file, too many bad lines)."""


class SelectionError(LogError, ValueError):
    """A frame selection or DBC filter that cannot be applied (unknown node, bad id, ...)."""


# --------------------------------------------------------------------------- reading


@dataclass
class ReadStats:
    """What :func:`read_log` met while reading one log.

    Attributes
    ----------
    frames
        Frames delivered.
    malformed
        Lines a text reader could not parse (each skipped once).
    first_malformed
        ``"line N: <error>"`` of the first such line, ``None`` if there was none.
    """

    frames: int = 0
    malformed: int = 0
    first_malformed: str | None = None


class _Lines:
    """The lines of a text log minus the known malformed ones; tracks the line number."""

    def __init__(self, path: Path, skip: set[int], after: int = 0) -> None:
        self._file = _open_text(path)
        self._skip = skip
        self._after = after
        self.lineno = 0

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        while True:
            line = next(self._file)
            self.lineno += 1
            if self.lineno > self._after and self.lineno not in self._skip:
                return line

    def close(self) -> None:
        self._file.close()

    @property
    def closed(self) -> bool:
        return self._file.closed


def _open_text(path: Path) -> IO[str]:
    # Undecodable bytes become U+FFFD, so such a line is a malformed line, not a crash.
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return path.open("r", encoding="utf-8", errors="replace")


def _reader_class(path: Path) -> type[can.io.generic.MessageReader]:
    suffixes = [s.lower() for s in path.suffixes]
    suffix = suffixes[-2] if suffixes and suffixes[-1] == ".gz" and len(suffixes) >= 2 else (
        suffixes[-1] if suffixes else ""
    )
    cls = MESSAGE_READERS.get(suffix)
    if cls is None:
        known = ", ".join(sorted(MESSAGE_READERS))
        raise LogFormatError(
            f"cannot read {str(path)!r}: unknown log format {''.join(path.suffixes)!r}; "
            f"expected one of {known} (gzip of a text format as e.g. .asc.gz)"
        )
    return cls


def _describe(e: BaseException) -> str:
    """``Type: first line of the message`` (``struct.error`` rather than ``error``)."""
    cls = type(e)
    name = cls.__name__ if cls.__module__ == "builtins" else f"{cls.__module__}.{cls.__name__}"
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return f"{name}: {text}" if text else name


def read_log(
    path: str | os.PathLike[str],
    stats: ReadStats | None = None,
    *,
    max_malformed: int = MAX_MALFORMED_LINES,
    bad_lines: set[int] | None = None,
) -> Generator[can.Message, None, None]:
    """Iterate over the frames of any log python-can reads, surviving malformed lines.

    The file and its format are checked at the call (not at the first frame).

    Parameters
    ----------
    path
        The log; the suffix selects the reader (as :func:`can.LogReader`).
    stats
        Filled in while reading (frames, malformed lines).
    max_malformed
        Malformed lines tolerated in a text log; one more raises :class:`LogFormatError`.
    bad_lines
        Line numbers of malformed lines: filled in while reading, and skipped without
        being counted again when the same set is passed to a second read of the same
        file (as :mod:`~steer_sil.harness.replay.player` does for each ``--loop`` pass).

    Returns
    -------
    Generator of can.Message
        The frames in file order, as the reader made them. Close it (or exhaust it)
        to close the file.

    Raises
    ------
    FileNotFoundError
        No such file.
    LogFormatError
        Unknown suffix (at the call); while iterating: a binary log that breaks off,
        or too many malformed lines. The message is one line and names the file.
    """
    p = Path(path)
    st = stats if stats is not None else ReadStats()
    if not p.is_file():
        raise FileNotFoundError(f"no such log file: {str(p)!r}")
    cls = _reader_class(p)
    if issubclass(cls, TextIOMessageReader):
        return _read_text(p, cls, st, max_malformed, bad_lines)
    return _read_binary(p, st)


def _read_binary(p: Path, st: ReadStats) -> Generator[can.Message, None, None]:
    try:
        reader = can.LogReader(p)
    except Exception as e:  # ImportError (mf4 without asammdf), struct.error, OSError, ...
        raise LogFormatError(f"cannot read {str(p)!r}: {_describe(e)}") from e
    try:
        it = iter(reader)
        while True:
            try:
                msg = next(it)
            except StopIteration:
                return
            except Exception as e:
                raise LogFormatError(
                    f"cannot read {str(p)!r} after {st.frames} frames: {_describe(e)}"
                ) from e
            st.frames += 1
            yield msg
    finally:
        reader.stop()


def _read_text(
    path: Path,
    cls: type[TextIOMessageReader],
    st: ReadStats,
    max_malformed: int,
    known_bad: set[int] | None,
) -> Generator[can.Message, None, None]:
    # candump lines are independent: after a bad line the new reader need not
    # re-deliver anything. ASC/TRC/CSV keep header state, so they re-read from the
    # top and the frames already delivered are dropped (same lines, same frames).
    stateless = issubclass(cls, CanutilsLogReader)
    skip: set[int] = known_bad if known_bad is not None else set()
    delivered = 0
    after = 0
    while True:
        lines = _Lines(path, skip, after)
        seen = 0
        try:
            reader = cls(cast(TextIO, lines))
            for msg in reader:
                seen += 1
                if seen <= delivered:
                    continue
                delivered += 1
                st.frames += 1
                yield msg
            return
        except Exception as e:  # a reader's parse error on line lines.lineno
            bad = lines.lineno
            if bad == 0 or bad in skip:
                raise LogFormatError(f"cannot read {str(path)!r}: {_describe(e)}") from e
            if st.malformed >= max_malformed:
                raise LogFormatError(
                    f"cannot read {str(path)!r}: more than {max_malformed} malformed lines "
                    f"(first: {st.first_malformed})"
                ) from e
            skip.add(bad)
            st.malformed += 1
            if st.first_malformed is None:
                st.first_malformed = f"line {bad}: {_describe(e)}"
            if stateless:
                # the new reader starts right after the bad line; nothing to re-deliver
                after = bad
                delivered = 0
        finally:
            lines.close()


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

    Plain cantools on the strictly loaded database rather than the compiled
    :class:`~steer_sil.harness.can.matrix.Matrix`: selecting frames by id, name or
    sender and checking lengths works for any DBC, also one the Matrix does not
    compile (multiplexed or container messages).

    Parameters
    ----------
    dbc
        Bundled matrix name (``"eps"``) or DBC path, loaded strictly
        (:func:`steer_sil.harness.can.database.load_database`).
    """

    def __init__(self, dbc: str | os.PathLike[str]) -> None:
        try:
            self.db: Any = load_database(dbc if isinstance(dbc, str) else Path(dbc))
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
        )
    except ValueError as e:
        if isinstance(e, SelectionError):
            raise
        raise SelectionError(str(e).replace("start_s", "--start").replace("end_s", "--end")) \
            from e


# --------------------------------------------------------------------------- info


@dataclass
class IdStats:
    """Frames of one arbitration id in a log (times from the log start, s)."""

    frame_id: int
    extended: bool
    count: int = 0
    first_s: float = 0.0
    last_s: float = 0.0
    lengths: set[int] = field(default_factory=set)
    message: str | None = None
    dbc_length: int | None = None
    length_mismatch: int = 0
    crc_bad: int | None = None
    _e2e: Any = field(default=None, repr=False, compare=False)

    @property
    def mean_rate_hz(self) -> float | None:
        """``(count - 1) / (last - first)``, Hz; ``None`` for fewer than 2 frames or no span."""
        span = self.last_s - self.first_s
        if self.count < 2 or span <= 0.0:
            return None
        return (self.count - 1) / span

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "id": format_frame_id(self.frame_id, self.extended),
            "extended": self.extended,
            "message": self.message,
            "count": self.count,
            "first_s": self.first_s,
            "last_s": self.last_s,
            "mean_rate_hz": self.mean_rate_hz,
            "lengths": sorted(self.lengths),
            "length_mismatch": self.length_mismatch,
            "crc_bad": self.crc_bad,
        }


@dataclass
class LogInfo:
    """Summary of a log (:func:`log_info`)."""

    path: str
    frames: int = 0
    start: float | None = None
    end: float | None = None
    error_frames: int = 0
    remote_frames: int = 0
    fd_frames: int = 0
    extended_frames: int = 0
    malformed_lines: int = 0
    first_malformed: str | None = None
    non_monotonic: int = 0
    channels: dict[str, int] = field(default_factory=dict)
    ids: dict[tuple[int, bool], IdStats] = field(default_factory=dict)
    dbc: str | None = None

    @property
    def duration_s(self) -> float:
        """Last minus first timestamp, s (0 for an empty log)."""
        if self.start is None or self.end is None:
            return 0.0
        return self.end - self.start

    def coverage(self) -> dict[str, Any] | None:
        """DBC decode coverage of the data frames (``None`` without a DBC).

        Data frames are all frames but error and remote frames.
        """
        if self.dbc is None:
            return None
        known = [s for s in self.ids.values() if s.message is not None]
        unknown = [s for s in self.ids.values() if s.message is None]
        return {
            "dbc": self.dbc,
            "known_ids": len(known),
            "unknown_ids": len(unknown),
            "known_frames": sum(s.count for s in known),
            "unknown_frames": sum(s.count for s in unknown),
            "length_mismatch_frames": sum(s.length_mismatch for s in known),
            "crc_bad_frames": sum(s.crc_bad or 0 for s in known),
            "unknown": [format_frame_id(s.frame_id, s.extended) for s in unknown],
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (strict JSON: no NaN)."""
        return {
            "path": self.path,
            "frames": self.frames,
            "start_timestamp": self.start,
            "end_timestamp": self.end,
            "duration_s": self.duration_s,
            "error_frames": self.error_frames,
            "remote_frames": self.remote_frames,
            "fd_frames": self.fd_frames,
            "extended_frames": self.extended_frames,
            "malformed_lines": self.malformed_lines,
            "first_malformed": self.first_malformed,
            "non_monotonic_timestamps": self.non_monotonic,
            "channels": dict(self.channels),
            "ids": [s.to_dict() for _, s in sorted(self.ids.items())],
            "dbc_coverage": self.coverage(),
        }

    def format(self) -> str:
        """Human-readable report."""
        lines = [
            f"log: {self.path}",
            f"frames: {self.frames}, duration {self.duration_s:.6f} s",
            f"error frames: {self.error_frames}, remote frames: {self.remote_frames}, "
            f"CAN FD frames: {self.fd_frames}, extended ids: {self.extended_frames}",
        ]
        if self.malformed_lines:
            lines.append(
                f"malformed lines skipped: {self.malformed_lines} (first: {self.first_malformed})"
            )
        if self.non_monotonic:
            lines.append(f"timestamps going backwards: {self.non_monotonic}")
        if self.channels:
            lines.append(
                "channels: " + ", ".join(f"{k}: {v}" for k, v in sorted(self.channels.items()))
            )
        dbc = self.dbc is not None
        head = f"{'id':>10} {'count':>8} {'first/s':>12} {'last/s':>12} {'rate/Hz':>9} {'len':>7}"
        if dbc:
            head += f"  {'message':<20} {'bad len':>7} {'bad CRC':>7}"
        lines.append(head)
        for _, s in sorted(self.ids.items()):
            rate = s.mean_rate_hz
            lens = ",".join(str(n) for n in sorted(s.lengths))
            row = (
                f"{format_frame_id(s.frame_id, s.extended):>10} {s.count:>8} "
                f"{s.first_s:>12.6f} {s.last_s:>12.6f} "
                f"{'-' if rate is None else f'{rate:.2f}':>9} {lens:>7}"
            )
            if dbc:
                crc = "-" if s.crc_bad is None else str(s.crc_bad)
                row += f"  {s.message or '(unknown)':<20} {s.length_mismatch:>7} {crc:>7}"
            lines.append(row)
        cov = self.coverage()
        if cov is not None:
            lines.append(
                f"DBC {cov['dbc']}: known {cov['known_ids']} ids / {cov['known_frames']} frames, "
                f"unknown {cov['unknown_ids']} ids / {cov['unknown_frames']} frames, "
                f"length mismatch {cov['length_mismatch_frames']} frames, "
                f"bad E2E CRC {cov['crc_bad_frames']} frames"
            )
        return "\n".join(lines)


def _try_matrix(index: DbcIndex | None) -> Any:
    """The compiled Matrix of a DBC for the E2E checks, None when it does not compile."""
    if index is None:
        return None
    try:
        return Matrix(index.db)
    except (CodecError, AttributeError):  # e.g. multiplexed messages: no E2E figures
        return None


def log_info(path: str | os.PathLike[str], dbc: str | os.PathLike[str] | None = None) -> LogInfo:
    """Count the frames of a log per id and kind; with a DBC, its decode coverage.

    Parameters
    ----------
    path
        Any log python-can reads.
    dbc
        Bundled matrix name or DBC path (optional).

    Returns
    -------
    LogInfo
        Counts, times relative to the first frame, per-id statistics.
    """
    index = DbcIndex(dbc) if dbc is not None else None
    matrix = _try_matrix(index)
    info = LogInfo(path=str(path), dbc=None if index is None else index.name)
    stats = ReadStats()
    last_ts: float | None = None
    for msg in read_log(path, stats):
        ts = float(msg.timestamp)
        if info.start is None:
            info.start = ts
        if last_ts is not None and ts < last_ts:
            info.non_monotonic += 1
        last_ts = ts
        info.end = ts if info.end is None else max(info.end, ts)
        info.frames += 1
        channel = str(msg.channel)
        info.channels[channel] = info.channels.get(channel, 0) + 1
        if msg.is_fd:
            info.fd_frames += 1
        if msg.is_error_frame:
            info.error_frames += 1
            continue
        if msg.is_extended_id:
            info.extended_frames += 1
        if msg.is_remote_frame:
            info.remote_frames += 1
            continue
        key = (int(msg.arbitration_id), bool(msg.is_extended_id))
        s = info.ids.get(key)
        rel = ts - info.start
        if s is None:
            s = info.ids[key] = IdStats(key[0], key[1], first_s=rel)
            m = None if index is None else index.message(*key)
            if m is not None:
                s.message = str(m.name)
                s.dbc_length = int(m.length)
            codec = None if matrix is None else matrix.lookup(msg)
            s._e2e = codec if codec is not None and codec.e2e is not None else None
            if s._e2e is not None:
                s.crc_bad = 0
        s.count += 1
        s.last_s = rel
        s.lengths.add(len(msg.data))
        if s.dbc_length is not None and len(msg.data) != s.dbc_length:
            s.length_mismatch += 1
        elif s._e2e is not None and s.crc_bad is not None and not s._e2e.check(
            bytes(msg.data)
        )[1]:
            s.crc_bad += 1
    info.malformed_lines = stats.malformed
    info.first_malformed = stats.first_malformed
    return info


# --------------------------------------------------------------------------- cut, convert


def _check_out(src: Path, out: Path) -> None:
    if src.resolve() == out.resolve():
        raise LogError(f"output {str(out)!r} is the input log; expected another file")


def _writer(out: Path) -> can.io.generic.MessageWriter:
    try:
        return can.Logger(out)
    except ValueError as e:  # unknown suffix
        raise LogFormatError(f"cannot write {str(out)!r}: {e}") from e


#: Frame kinds a python-can writer cannot store, by output suffix: the TRC writer drops
#: error, remote and CAN FD frames with a warning; the CSV format has no FD flag (an
#: FD frame would read back as an invalid classic frame of up to 64 bytes).
UNREPRESENTABLE: dict[str, tuple[str, ...]] = {
    ".trc": ("error", "remote", "fd"),
    ".csv": ("fd",),
}


def _kind(msg: can.Message) -> str:
    if msg.is_error_frame:
        return "error"
    if msg.is_remote_frame:
        return "remote"
    return "fd" if msg.is_fd else "data"


@dataclass
class CopyResult:
    """What :func:`cut_log` and :func:`convert_log` wrote.

    Attributes
    ----------
    rejected
        Frames left out by the selection, by reason (``window``, ``id``, ``node``).
    unrepresentable
        Frames the output format cannot store, by kind (see :data:`UNREPRESENTABLE`).
    write_errors
        Frames the writer raised on.
    """

    frames_read: int = 0
    frames_written: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    unrepresentable: dict[str, int] = field(default_factory=dict)
    malformed_lines: int = 0
    write_errors: int = 0
    first_write_error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dict(self.__dict__)


def _copy(
    src: Path,
    out: Path,
    keep: Callable[[can.Message, float], str | None],
) -> CopyResult:
    _check_out(src, out)
    result = CopyResult()
    stats = ReadStats()
    frames = read_log(src, stats)
    first = next(frames, None)  # read before creating OUT: a bad log leaves no file
    writer = _writer(out)
    suffixes = [x.lower() for x in out.suffixes]
    real = suffixes[-2] if len(suffixes) >= 2 and suffixes[-1] == ".gz" else out.suffix.lower()
    cannot = UNREPRESENTABLE.get(real, ())
    log_start: float | None = None
    try:
        for msg in _chain_first(first, frames):
            if log_start is None:
                log_start = float(msg.timestamp)
            result.frames_read += 1
            why = keep(msg, log_start)
            if why is not None:
                result.rejected[why] = result.rejected.get(why, 0) + 1
                continue
            kind = _kind(msg)
            if kind in cannot:
                result.unrepresentable[kind] = result.unrepresentable.get(kind, 0) + 1
                continue
            try:
                writer.on_message_received(msg)
            except Exception as e:  # a writer that cannot represent this frame
                result.write_errors += 1
                if result.first_write_error is None:
                    result.first_write_error = f"frame {result.frames_read}: {_describe(e)}"
                continue
            result.frames_written += 1
    finally:
        writer.stop()
    result.malformed_lines = stats.malformed
    return result


def _chain_first(first: can.Message | None, rest: Iterator[can.Message]) -> Iterator[can.Message]:
    if first is None:
        return
    yield first
    yield from rest


def cut_log(
    path: str | os.PathLike[str], out: str | os.PathLike[str], selection: FrameSelection
) -> CopyResult:
    """Write the selected frames of a log to ``out`` (format from its suffix).

    Frames keep their timestamps, data and flags; error, remote and FD frames are
    kept unless an id or node filter excludes them.
    """
    return _copy(Path(path), Path(out), selection.reject)


def convert_log(path: str | os.PathLike[str], out: str | os.PathLike[str]) -> CopyResult:
    """Copy every frame of a log into another format (the suffix of ``out`` decides)."""
    return _copy(Path(path), Path(out), lambda msg, t0: None)


# --------------------------------------------------------------------------- JSON


def write_strict_json(path: str | os.PathLike[str], data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented strict JSON (NaN/inf refused), atomically."""
    p = Path(path)
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, p)


# --------------------------------------------------------------------------- mutate

#: Fault kinds of :func:`mutate_log`, in the order they are applied to one frame.
FAULT_KINDS = (
    "drop", "repeat", "stuck", "offset", "scale", "out-of-range", "freeze-counter",
    "counter-jump", "crc", "length", "delay",
)
#: Kinds that edit one signal's value (``MESSAGE.SIGNAL`` targets); the frame is re-signed.
VALUE_KINDS = frozenset({"stuck", "offset", "scale", "out-of-range"})
#: Kinds that break the E2E protection on purpose (protected messages only).
E2E_KINDS = frozenset({"crc", "freeze-counter", "counter-jump"})

_NUM = r"(?:\d+(?:\.\d*)?|\.\d+)"
_SPEC_RE = re.compile(
    rf"^(?P<kind>[a-z-]+):(?P<message>[A-Za-z_][A-Za-z0-9_]*)"
    rf"(?:\.(?P<signal>[A-Za-z_][A-Za-z0-9_]*))?"
    rf"@(?P<start>{_NUM})-(?P<end>{_NUM})?(?::(?P<arg>.*))?$"
)
_DURATION_RE = re.compile(rf"^(?P<value>{_NUM})(?P<unit>s|ms|us|µs)$")
_UNIT_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
SPEC_FORM = "KIND:MESSAGE[.SIGNAL]@START-[END][:ARG]"


class FaultSpecError(LogError, ValueError):
    """A fault spec that cannot be parsed or does not fit the DBC."""


@dataclass(frozen=True, slots=True)
class FaultSpec:
    """One fault of :func:`mutate_log`.

    Text form (see :func:`parse_fault`): ``KIND:MESSAGE[.SIGNAL]@START-[END][:ARG]``;
    TOML form (see :func:`load_faults`): one ``[[fault]]`` table with these fields.

    Parameters
    ----------
    kind
        One of :data:`FAULT_KINDS`.
    message
        DBC message name.
    start_s, end_s
        Window in seconds from the first frame of the log, half-open
        ``[start_s, end_s)``; ``end_s=None``: to the end of the log.
    signal
        Signal name; required for the value kinds, forbidden for the others.
    delay_s
        ``delay``: how much later the frames are sent, s (> 0).
    value
        ``offset``: added to the physical value, in the signal's DBC unit;
        ``stuck``: the value held (default: the value at the window start).
    factor
        ``scale``: the physical value is multiplied by it.
    length
        ``length``: the wrong payload length, bytes (0..8, or a CAN FD length of an
        FD message; not the DBC length).
    side
        ``out-of-range``: ``"high"`` (the first raw value above the DBC maximum,
        default) or ``"low"`` (the first below the minimum).
    jump
        ``counter-jump``: added to the alive counter (modulo its range), 1..15.

    Raises
    ------
    FaultSpecError
        An unknown kind, a missing or a superfluous field, a value out of range.
    """

    kind: str
    message: str
    start_s: float
    end_s: float | None = None
    signal: str | None = None
    delay_s: float | None = None
    value: float | None = None
    factor: float | None = None
    length: int | None = None
    side: str | None = None
    jump: int | None = None

    _ARG_FIELD: ClassVar[dict[str, str]] = {
        "delay": "delay_s", "offset": "value", "stuck": "value", "scale": "factor",
        "length": "length", "out-of-range": "side", "counter-jump": "jump",
    }

    def __post_init__(self) -> None:
        k = self.kind
        if k not in FAULT_KINDS:
            raise FaultSpecError(
                f"unknown fault kind {k!r}; expected one of {', '.join(FAULT_KINDS)}"
            )
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise FaultSpecError(f"{self}: start must be a finite value >= 0 s, got "
                                 f"{self.start_s}")
        if self.end_s is not None and not (math.isfinite(self.end_s)
                                           and self.end_s > self.start_s):
            raise FaultSpecError(f"{self}: end must be greater than the start {self.start_s} s, "
                                 f"got {self.end_s}")
        if k in VALUE_KINDS and self.signal is None:
            raise FaultSpecError(f"{k} edits a signal: expected {k}:MESSAGE.SIGNAL@START-END, "
                                 f"got {self}")
        if k not in VALUE_KINDS and self.signal is not None:
            raise FaultSpecError(f"{k} acts on whole frames: expected {k}:MESSAGE@START-END "
                                 f"without a signal, got {self}")
        wanted = self._ARG_FIELD.get(k)
        for name in ("delay_s", "value", "factor", "length", "side", "jump"):
            given = getattr(self, name) is not None
            if given and name != wanted:
                raise FaultSpecError(f"{self}: {k} takes no {name}")
        if k == "delay" and not (self.delay_s is not None and math.isfinite(self.delay_s)
                                 and self.delay_s > 0.0):
            raise FaultSpecError(f"{self}: delay needs a duration > 0 (e.g. :5ms), got "
                                 f"{self.delay_s}")
        if k == "offset" and not (self.value is not None and math.isfinite(self.value)):
            raise FaultSpecError(f"{self}: offset needs a finite value (e.g. :+2.5)")
        if k == "stuck" and self.value is not None and not math.isfinite(self.value):
            raise FaultSpecError(f"{self}: stuck takes a finite value (e.g. :1.5)")
        if k == "scale" and not (self.factor is not None and math.isfinite(self.factor)):
            raise FaultSpecError(f"{self}: scale needs a finite factor (e.g. :1.5)")
        if k == "length" and not (isinstance(self.length, int) and 0 <= self.length <= 64):
            raise FaultSpecError(f"{self}: length needs a byte count 0..64 (e.g. :3), got "
                                 f"{self.length}")
        if k == "out-of-range" and self.side not in (None, "high", "low"):
            raise FaultSpecError(f"{self}: out-of-range takes high or low, got {self.side!r}")
        if k == "counter-jump" and not (isinstance(self.jump, int)
                                        and not isinstance(self.jump, bool)
                                        and 1 <= self.jump <= 15):
            raise FaultSpecError(f"{self}: counter-jump needs a counter step 1..15 (e.g. :2), "
                                 f"got {self.jump}")

    def __str__(self) -> str:
        target = self.message if self.signal is None else f"{self.message}.{self.signal}"
        end = "" if self.end_s is None else f"{self.end_s:g}"
        text = f"{self.kind}:{target}@{self.start_s:g}-{end}"
        if self.delay_s is not None:
            text += f":{self.delay_s * 1e3:g}ms"
        elif self.value is not None:
            text += f":{self.value:g}" if self.kind == "stuck" else f":{self.value:+g}"
        elif self.factor is not None:
            text += f":{self.factor:g}"
        elif self.length is not None:
            text += f":{self.length}"
        elif self.jump is not None:
            text += f":{self.jump}"
        elif self.side is not None:
            text += f":{self.side}"
        return text

    def contains(self, rel_s: float) -> bool:
        """Whether a time from the log start (s) is inside the window."""
        return self.start_s <= rel_s and (self.end_s is None or rel_s < self.end_s)


def parse_fault(text: str) -> FaultSpec:
    """Parse a fault spec ``KIND:MESSAGE[.SIGNAL]@START-[END][:ARG]``.

    ``START``/``END`` are decimal seconds from the first frame of the log (``END``
    exclusive, empty: to the end). ``ARG`` by kind: ``delay`` a duration with a unit
    (``5ms``, ``250us``, ``0.01s``); ``offset`` a signed number in the signal's unit;
    ``scale`` a factor; ``length`` a byte count; ``out-of-range`` ``high`` (default)
    or ``low``; ``counter-jump`` the counter step; the other kinds take none.

    Examples
    --------
    >>> parse_fault("delay:TAS_Torque@2.0-2.5:5ms")
    FaultSpec(kind='delay', message='TAS_Torque', start_s=2.0, end_s=2.5, signal=None, \
delay_s=0.005, value=None, factor=None, length=None, side=None, jump=None)
    >>> str(parse_fault("offset:TAS_Torque.HandTorque@5-6:+2.5"))
    'offset:TAS_Torque.HandTorque@5-6:+2.5'
    """
    m = _SPEC_RE.match(text.strip())
    if m is None:
        raise FaultSpecError(
            f"expected a fault spec {SPEC_FORM} (e.g. drop:TAS_Torque@2.0-2.1), got {text!r}"
        )
    kind, arg = m["kind"], m["arg"]
    fields: dict[str, Any] = {}
    if arg is not None and arg != "":
        if kind == "delay":
            d = _DURATION_RE.match(arg)
            if d is None:
                raise FaultSpecError(
                    f"{text!r}: expected a duration with a unit (5ms, 250us, 0.01s), got {arg!r}"
                )
            fields["delay_s"] = float(d["value"]) * _UNIT_S[d["unit"]]
        elif kind in ("offset", "scale", "stuck"):
            try:
                fields["factor" if kind == "scale" else "value"] = float(arg)
            except ValueError:
                raise FaultSpecError(f"{text!r}: expected a number after ':', got {arg!r}") \
                    from None
        elif kind in ("length", "counter-jump"):
            if not arg.isdigit():
                what = "a byte count" if kind == "length" else "a counter step"
                raise FaultSpecError(f"{text!r}: expected {what} after ':', got {arg!r}")
            fields["length" if kind == "length" else "jump"] = int(arg)
        elif kind == "out-of-range":
            fields["side"] = arg
        else:
            raise FaultSpecError(f"{text!r}: {kind} takes no argument, got {arg!r}")
    return FaultSpec(
        kind=kind, message=m["message"], signal=m["signal"], start_s=float(m["start"]),
        end_s=None if m["end"] is None else float(m["end"]), **fields,
    )


def load_faults(path: str | os.PathLike[str]) -> list[FaultSpec]:
    """Faults from a TOML file: a list of ``[[fault]]`` tables with :class:`FaultSpec` fields.

    A table may also be a one-key ``{spec = "drop:TAS_Torque@2.0-2.1"}``.

    Raises
    ------
    FaultSpecError
        Not TOML, no ``fault`` list, an unknown key (misspelt keys never pass
        silently), or a bad fault.
    """
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise FaultSpecError(f"{str(p)!r} is not valid TOML: {e}") from e
    extra = set(doc) - {"fault"}
    if extra:
        raise FaultSpecError(f"{str(p)!r}: unknown top-level key(s) {sorted(extra)}; "
                             "expected only [[fault]] tables")
    tables = doc.get("fault")
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise FaultSpecError(f"{str(p)!r}: expected a list of [[fault]] tables")
    allowed = [f.name for f in dataclasses.fields(FaultSpec)]
    out: list[FaultSpec] = []
    for i, t in enumerate(tables, 1):
        if set(t) == {"spec"}:
            out.append(parse_fault(str(t["spec"])))
            continue
        unknown = set(t) - set(allowed)
        if unknown:
            raise FaultSpecError(f"{str(p)!r}: fault {i}: unknown key(s) {sorted(unknown)}; "
                                 f"expected some of {', '.join(allowed)} (or only spec)")
        try:
            out.append(FaultSpec(**t))
        except TypeError as e:
            raise FaultSpecError(f"{str(p)!r}: fault {i}: {e}") from e
    return out


@dataclass
class FaultResult:
    """What one fault did (counts of frames)."""

    spec: str
    matched: int = 0
    applied: int = 0
    clipped: int = 0
    failed: int = 0
    first_failure: str | None = None
    detail: dict[str, Any] = field(default_factory=dict)

    def fail(self, why: str) -> None:
        self.failed += 1
        if self.first_failure is None:
            self.first_failure = why


@dataclass
class MutationReport:
    """What :func:`mutate_log` wrote."""

    log: str
    out: str
    dbc: str
    frames_read: int = 0
    frames_written: int = 0
    malformed_lines: int = 0
    faults: list[FaultResult] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "log": self.log, "out": self.out, "dbc": self.dbc,
            "frames_read": self.frames_read, "frames_written": self.frames_written,
            "malformed_lines": self.malformed_lines,
            "faults": [dict(r.__dict__) for r in self.faults],
        }

    def format(self) -> str:
        """One line per fault."""
        lines = [f"mutated {self.log} -> {self.out} ({self.frames_read} frames read, "
                 f"{self.frames_written} written, DBC {self.dbc})"]
        for r in self.faults:
            line = f"  {r.spec}: {r.applied} of {r.matched} frames"
            if r.clipped:
                line += f", {r.clipped} clipped to the DBC range"
            if r.failed:
                line += f", {r.failed} failed (first: {r.first_failure})"
            if r.detail:
                line += " (" + ", ".join(f"{k} {v}" for k, v in r.detail.items()) + ")"
            lines.append(line)
        return "\n".join(lines)


def _raw_bits(message: Any, data: bytes, signal: str, raw: int) -> bytes:
    """``data`` with the raw field of one signal set to ``raw``; every other bit kept.

    The bits are cantools' own encoding of the DBC layout (unscaled, non-strict): the
    signal encoded alone with ``raw`` gives its bits, encoded alone with all ones its
    mask. No offset or length is written here by hand. (Stopgap until the Matrix
    offers a raw-value helper: its strict encoder cannot write a value outside the
    DBC range on purpose.)
    """
    sig = message.get_signal_by_name(signal)
    zeros = {s.name: 0 for s in message.signals}
    ones = -1 if sig.is_signed else (1 << sig.length) - 1
    bits = message.encode({**zeros, signal: raw}, scaling=False, strict=False, padding=False)
    mask = message.encode({**zeros, signal: ones}, scaling=False, strict=False, padding=False)
    n = len(data)
    cur = int.from_bytes(data, "little")
    b = int.from_bytes(bytes(bits)[:n].ljust(n, b"\0"), "little")
    m = int.from_bytes(bytes(mask)[:n].ljust(n, b"\0"), "little")
    return ((cur & ~m) | b).to_bytes(n, "little")


def _out_of_range_raw(message: Any, signal: str, side: str) -> tuple[int, float]:
    """The raw value nearest to the DBC bound on ``side`` whose value lies outside it."""
    sig = message.get_signal_by_name(signal)
    where = f'signal "{signal}" of message "{message.name}"'
    if sig.is_float:
        raise FaultSpecError(f"out-of-range of the float {where} is not supported; "
                             "expected an integer signal")
    bound = sig.maximum if side == "high" else sig.minimum
    if bound is None:
        raise FaultSpecError(f"{where} has no DBC {'maximum' if side == 'high' else 'minimum'}")
    scale, offset = float(sig.scale), float(sig.offset)
    raw_min = -(1 << (sig.length - 1)) if sig.is_signed else 0
    raw_max = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    tol = abs(scale) * 1e-6
    step = 1 if (side == "high") == (scale > 0) else -1
    raw = round((bound - offset) / scale)
    for _ in range(4):
        phys = raw * scale + offset
        if (phys > bound + tol) if side == "high" else (phys < bound - tol):
            break
        raw += step
    if not raw_min <= raw <= raw_max:
        beyond = "above its maximum" if side == "high" else "below its minimum"
        raise FaultSpecError(
            f"{where} has no raw value {beyond} "
            f"{bound} (raw range {raw_min}..{raw_max}, scale {sig.scale}, offset {sig.offset})"
        )
    return raw, raw * scale + offset


@dataclass
class _Compiled:
    spec: FaultSpec
    codec: Any  # MessageCodec
    message: Any  # cantools message
    result: FaultResult
    bounds: tuple[float | None, float | None] = (None, None)
    ref: Any = None  # value (stuck) or counter (freeze-counter) at the window start
    raw: tuple[int, float] | None = None


def _compile_faults(matrix: Any, faults: Sequence[FaultSpec]) -> list[_Compiled]:

    out: list[_Compiled] = []
    for spec in faults:
        try:
            codec = matrix.message(spec.message)
        except CodecError as e:
            raise FaultSpecError(f"{spec}: {e}") from e
        message = matrix.db.get_message_by_name(spec.message)
        c = _Compiled(spec, codec, message, FaultResult(str(spec)))
        if spec.signal is not None:
            data_signals = codec.data_signals()
            if spec.signal not in data_signals:
                e2e = f" ({spec.signal} is an E2E signal)" if spec.signal in codec.signal_names \
                    else ""
                raise FaultSpecError(
                    f'{spec}: no data signal "{spec.signal}" in message "{spec.message}"{e2e}; '
                    f"expected one of {', '.join(data_signals)}"
                )
            sig = message.get_signal_by_name(spec.signal)
            c.bounds = (sig.minimum, sig.maximum)
        if spec.kind in E2E_KINDS and codec.e2e is None:
            raise FaultSpecError(f'{spec}: message "{spec.message}" is not E2E protected')
        if spec.kind == "out-of-range":
            assert spec.signal is not None
            c.raw = _out_of_range_raw(message, spec.signal, spec.side or "high")
            c.result.detail = {"raw": c.raw[0], "value": c.raw[1]}
        if spec.kind == "length":
            assert spec.length is not None
            ok = _FD_LENGTHS if codec.is_fd else range(9)
            if spec.length not in ok or spec.length == codec.length:
                raise FaultSpecError(
                    f"{spec}: expected a length other than the DBC's {codec.length} bytes, in "
                    f"{'a CAN FD length' if codec.is_fd else '0..8'}, got {spec.length}"
                )
        out.append(c)
    return out


_FD_LENGTHS = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64})


def _clip(c: _Compiled, v: float) -> float:
    lo, hi = c.bounds
    if lo is not None and v < lo:
        c.result.clipped += 1
        return float(lo)
    if hi is not None and v > hi:
        c.result.clipped += 1
        return float(hi)
    return v


def _apply_value(c: _Compiled, data: bytes, values: dict[str, Any]) -> bytes:
    """One value fault on a decodable payload; returns the new, re-signed payload."""
    spec, codec = c.spec, c.codec
    sig = spec.signal
    assert sig is not None
    counter = codec.check(data)[0]
    if spec.kind == "out-of-range":
        assert c.raw is not None
        new = _raw_bits(c.message, data, sig, c.raw[0])
        return bytes(codec.sign(new)) if codec.e2e is not None else new
    old = values[sig]
    if spec.kind == "stuck":
        if spec.value is not None:
            v = _clip(c, spec.value)
        else:
            if c.ref is None:  # no frame at or before the start: the first one in the window
                c.ref = old
            v = c.ref
    elif spec.kind == "offset":
        assert spec.value is not None
        v = _clip(c, old + spec.value)
    else:
        assert spec.factor is not None
        v = _clip(c, old * spec.factor)
    edited = dict(values)
    edited[sig] = v
    return bytes(codec.encode(edited, counter=counter))


def mutate_log(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    dbc: Any,
    faults: Sequence[FaultSpec],
) -> MutationReport:
    """Write a copy of a log with faults injected, E2E-aware.

    Parameters
    ----------
    path
        Any log python-can reads.
    out
        Output log; its suffix selects the writer.
    dbc
        A :class:`steer_sil.harness.can.matrix.Matrix`, a bundled matrix name or a DBC path.
    faults
        The faults; several may hit one frame.

    Returns
    -------
    MutationReport
        Per fault: frames in its window (``matched``), changed (``applied``), values
        clipped to the DBC range, frames that could not be edited (``failed``: a
        payload of the wrong length, or another signal already outside its range).

    Notes
    -----
    Frames are those of the fault's message (id and extended flag), at a time from
    the log start inside the window. On one frame the kinds apply in the order of
    :data:`FAULT_KINDS` (faults of one kind in the given order):

    ``drop``
        The frame is not written.
    ``repeat``
        The payload is the last frame's at or before the window start (else the
        first frame in the window), bytes, counter and CRC alike: a stale frame
        sent again and again (the receiver sees a repeated counter).
    ``stuck``
        The signal keeps the value it had at the window start (the last frame at or
        before ``start_s``; else the first frame in the window), or ``value`` when
        given (clipped to the DBC range).
    ``offset``, ``scale``
        ``v + value``, ``v * factor``, clipped to the DBC minimum/maximum (counted).
    ``out-of-range``
        The signal's raw field is set to the first raw value beyond the DBC maximum
        (``high``) or minimum (``low``).

        After each of these value edits the frame is re-signed: the Matrix's
        ``encode`` with the frame's own counter, which recomputes the CRC.
    ``freeze-counter``
        The counter keeps its value at the window start; the CRC is recomputed, so
        it stays valid (a frozen sender, not a corrupted frame).
    ``counter-jump``
        The counter is advanced by ``jump`` (modulo its range) and the CRC
        recomputed: the receiver sees one jump at the window start and one back
        at its end.
    ``crc``
        The CRC is replaced by its bitwise complement: always invalid.
    ``length``
        The payload is cut or zero-padded to ``length`` bytes (DLC to match).
    ``delay``
        The timestamp is ``delay_s`` later; the output stays in time order.
    """
    src, dst = Path(path), Path(out)
    _check_out(src, dst)
    if isinstance(dbc, Matrix):
        matrix = dbc
    else:
        try:
            matrix = Matrix(dbc)
        except CodecError as e:
            raise FaultSpecError(str(e)) from e
    compiled = _compile_faults(matrix, faults)
    by_message: dict[str, list[_Compiled]] = {}
    for kind in FAULT_KINDS:
        for c in compiled:
            if c.spec.kind == kind:
                by_message.setdefault(c.spec.message, []).append(c)
    report = MutationReport(log=str(src), out=str(dst), dbc=str(matrix.source),
                            faults=[c.result for c in compiled])
    stats = ReadStats()
    frames = read_log(src, stats)
    first = next(frames, None)
    writer = _writer(dst)
    pending: list[tuple[float, int, can.Message]] = []
    seq = 0
    log_start: float | None = None
    try:
        for msg in _chain_first(first, frames):
            report.frames_read += 1
            t_in = float(msg.timestamp)
            if log_start is None:
                log_start = t_in
            codec = None if msg.is_error_frame or msg.is_remote_frame else matrix.lookup(msg)
            targets = by_message.get(codec.name, ()) if codec is not None else ()
            t_out: float | None = t_in
            if targets:
                t_out = _mutate_frame(msg, codec, targets, round(t_in - log_start, 9), t_in)
            if t_out is None:
                continue  # dropped
            # delayed frames wait in the heap until the input has reached their time
            heapq.heappush(pending, (t_out, seq, msg))
            seq += 1
            while pending and pending[0][0] <= t_in:
                _, _, m = heapq.heappop(pending)
                writer.on_message_received(m)
                report.frames_written += 1
        while pending:
            _, _, m = heapq.heappop(pending)
            writer.on_message_received(m)
            report.frames_written += 1
    finally:
        writer.stop()
    report.malformed_lines = stats.malformed
    return report


def _mutate_frame(msg: can.Message, codec: Any, targets: Sequence[_Compiled], rel: float,
                  ts: float) -> float | None:
    """Apply the faults of ``targets`` to ``msg`` in place; the new timestamp, None: dropped."""

    data = bytes(msg.data)
    decodable = len(data) == codec.length
    values: dict[str, Any] | None = None
    if decodable and any(c.spec.kind in ("stuck", "freeze-counter") for c in targets):
        values = codec.decode(data)
    # the reference of stuck / freeze-counter / repeat: the last one at or before the start
    for c in targets:
        if decodable and rel <= c.spec.start_s and c.spec.kind == "repeat":
            c.ref = data
        if values is not None and rel <= c.spec.start_s:
            if c.spec.kind == "stuck" and c.spec.value is None:
                assert c.spec.signal is not None
                c.ref = values[c.spec.signal]
            elif c.spec.kind == "freeze-counter":
                c.ref = codec.check(data)[0]
    new_ts = ts
    for c in targets:
        spec, r = c.spec, c.result
        if not spec.contains(rel):
            continue
        r.matched += 1
        if spec.kind == "drop":
            r.applied += 1
            return None
        if spec.kind == "delay":
            assert spec.delay_s is not None
            new_ts = ts + spec.delay_s
            msg.timestamp = new_ts
            r.applied += 1
            continue
        if spec.kind == "length":
            assert spec.length is not None
            data = data[: spec.length].ljust(spec.length, b"\0")
            r.applied += 1
            continue
        if len(data) != codec.length:
            r.fail(f"t={rel:.6f} s: payload of {len(data)} bytes, expected {codec.length}")
            continue
        try:
            if spec.kind == "repeat":
                if c.ref is None:
                    c.ref = data
                data = bytes(c.ref)
            elif spec.kind in VALUE_KINDS:
                data = _apply_value(c, data, codec.decode(data))
            elif spec.kind == "freeze-counter":
                if c.ref is None:
                    c.ref = codec.check(data)[0]
                data = bytes(codec.sign(data, counter=c.ref))
            elif spec.kind == "counter-jump":
                assert spec.jump is not None and codec.e2e is not None
                counter = int(codec.check(data)[0])
                data = bytes(codec.sign(
                    data, counter=(counter + spec.jump) % codec.e2e.counter_modulus))
            else:  # crc
                crc_signal = codec.e2e.crc_signal
                good = bytes(codec.sign(data))
                crc = int(codec.decode(good)[crc_signal])
                data = _raw_bits(c.message, good, crc_signal, crc ^ 0xFF)
        except CodecError as e:
            r.fail(f"t={rel:.6f} s: {e}")
            continue
        r.applied += 1
    if data != bytes(msg.data):
        msg.data = bytearray(data)
        msg.dlc = len(data)
    return new_ts

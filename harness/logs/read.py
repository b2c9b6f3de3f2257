"""Reading any CAN log python-can reads, robustly.

Every format python-can reads (:func:`can.LogReader`: ``.log`` candump, ``.asc``,
``.blf``, ``.csv``, ``.trc``, ``.db``, ``.mf4``, and gzip of the text ones) can be
read. python-can's text readers raise on a line they cannot parse, which ends the
iteration. :func:`read_log` survives that: it remembers the number of the offending
line and starts a new reader right after it (at its byte offset), giving the
stateful ASC/TRC/CSV readers first the lines before the log's first frame (their
header state) and for ASC the last trigger block line (its time origin): each bad
line costs the header, not the file, so reading stays linear in the file's size.
Each such line is counted in :attr:`ReadStats.malformed`; the first one is kept as a
one-line description. A binary log (BLF, ...) that cannot be read further ends with
one :class:`LogFormatError` naming the file and the frame count so far.

The suffix selects the reader, and the content must agree: :func:`sniff_format`
recognises each format by its first bytes or lines, and a log whose content is
another format than its suffix says (candump text in a ``.asc``, which python-can's
ASC reader would read as 0 frames) is refused in one line that names both.
"""

from __future__ import annotations

import gzip
import logging
import os
import re
import sys
import time
from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TextIO, cast

import can
from can.io.blf import FILE_HEADER_STRUCT
from can.io.canutils import CanutilsLogReader
from can.io.generic import TextIOMessageReader
from can.io.player import MESSAGE_READERS
from can.io.trc import TRCReader

__all__ = [
    "MAX_MALFORMED_LINES",
    "LogError",
    "LogFormatError",
    "ReadStats",
    "read_log",
    "sniff_format",
    "with_progress",
]


#: Malformed lines tolerated in one text log before reading gives up.
MAX_MALFORMED_LINES = 1000


class LogError(Exception):
    """Base class of the log tool errors."""


class LogFormatError(LogError, ValueError):
    """A log that cannot be read (unknown suffix, broken file, too many bad lines)."""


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
    """The lines of a text log minus the known malformed ones; tracks line and offset.

    ``replay`` lines are given first (with line number 0: they were read before, the
    header state of a stateful reader), then the file's lines from byte ``offset``,
    which starts line ``after + 1``. With ``record``, every line given out is kept in
    :attr:`recorded` until :meth:`stop_recording`; after that, the last trigger line
    in :attr:`trigger`. The file is read as bytes (undecodable bytes become U+FFFD,
    so such a line is a malformed line, not a crash), so that :attr:`offset` is exact.
    """

    def __init__(self, path: Path, skip: set[int], after: int = 0, offset: int = 0,
                 replay: Sequence[str] = (), *, record: bool = False) -> None:
        self._file = _open_bytes(path)
        if offset:
            self._file.seek(offset)
        self._skip = skip
        self._replay = list(replay)
        self.lineno = after
        self.offset = offset
        self.recorded: list[str] | None = [] if record else None
        self.trigger: str | None = None  # the last ASC "Begin Triggerblock" line given out

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        if self._replay:
            return self._replay.pop(0)
        while True:
            raw = self._file.readline()
            if not raw:
                raise StopIteration
            self.offset += len(raw)
            self.lineno += 1
            if self.lineno in self._skip:
                continue
            line = raw.decode("utf-8", errors="replace")
            if line.endswith("\r\n"):
                line = line[:-2] + "\n"
            if self.recorded is not None:
                self.recorded.append(line)
            elif _TRIGGER.match(line):
                self.trigger = line
            return line

    def stop_recording(self) -> list[str]:
        """The lines given out so far; from now on only trigger lines are kept."""
        got, self.recorded = self.recorded or [], None
        return got

    def close(self) -> None:
        self._file.close()

    @property
    def closed(self) -> bool:
        return self._file.closed


_TRIGGER = re.compile(r"\s*begin\s+triggerblock", re.IGNORECASE)
"""An ASC trigger block's first line: it sets the reader's time origin."""


def _open_bytes(path: Path) -> IO[bytes]:
    if path.suffix.lower() == ".gz":
        return cast(IO[bytes], gzip.open(path, "rb"))
    return path.open("rb")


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


_MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"LOGG", ".blf"),
    (b"MDF     ", ".mf4"),
    (b"SQLite format 3\x00", ".db"),
)
"""First bytes of the binary formats."""

_TEXT_SIGNS: tuple[tuple[str, re.Pattern[str]], ...] = (
    (".log", re.compile(r"^\(\s*\d+(?:\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]{1,8}#")),
    (".asc", re.compile(r"^(?:date\s|base\s+(?:hex|dec)|begin\s+triggerblock|"
                        r"\d+(?:\.\d+)?\s+(?:\d+|CANFD)\s+\S+\s+(?:Rx|Tx))", re.IGNORECASE)),
    (".trc", re.compile(r"^;\s*(?:\$FILEVERSION|\$STARTTIME|\$COLUMNS|#{3,}|\s*Start time:)")),
    (".csv", re.compile(r"^timestamp,arbitration_id,")),
)
"""A line that only a log of that format holds (candump frame, ASC header or frame,
PCAN-View header, python-can's CSV header)."""

_FORMAT_NAMES = {".log": "candump text", ".asc": "ASC (Vector)", ".trc": "PCAN TRC",
                 ".csv": "python-can CSV", ".blf": "BLF (Vector, binary)", ".mf4": "MDF4 (binary)",
                 ".db": "SQLite"}


def sniff_format(path: str | os.PathLike[str], lines: int = 64) -> str | None:
    """The log format ``path`` holds by its content, as a suffix (``".asc"``), or None.

    Binary formats are known by their first bytes; text ones by the first of their
    first ``lines`` non-blank lines that only one format writes. None: nothing
    tells (an empty file, or only comments and frames of no known shape).
    """
    p = Path(path)
    try:
        if p.suffix.lower() == ".gz":
            with gzip.open(p, "rb") as fz:
                head = fz.read(65536)
        else:
            with p.open("rb") as fb:
                head = fb.read(65536)
    except (OSError, EOFError, gzip.BadGzipFile):
        return None
    for magic, fmt in _MAGIC:
        if head.startswith(magic):
            return fmt
    seen = 0
    for raw in head.decode("utf-8", errors="replace").splitlines():
        line = raw.strip()
        if not line:
            continue
        for fmt, sign in _TEXT_SIGNS:
            if sign.match(line):
                return fmt
        seen += 1
        if seen >= lines:
            break
    return None


def _check_content(path: Path, cls: type[can.io.generic.MessageReader]) -> None:
    found = sniff_format(path)
    if found is None or MESSAGE_READERS[found] is cls:
        return
    said = next((s for s, c in MESSAGE_READERS.items() if c is cls), "?")
    stem = path.name[: -len("".join(path.suffixes))] if path.suffixes else path.name
    raise LogFormatError(
        f"cannot read {str(path)!r}: its suffix says {_FORMAT_NAMES.get(said, said)} but it "
        f"holds {_FORMAT_NAMES[found]}; expected a matching suffix (rename it to "
        f"{stem}{found})")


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
        Unknown suffix, or content of another format (at the call); while
        iterating: a binary log that breaks off, or too many malformed lines.
        The message is one line and names the file.
    """
    p = Path(path)
    st = stats if stats is not None else ReadStats()
    if not p.is_file():
        raise FileNotFoundError(f"no such log file: {str(p)!r}")
    cls = _reader_class(p)
    _check_content(p, cls)
    if issubclass(cls, TextIOMessageReader):
        return _quiet(_read_text(p, cls, st, max_malformed, bad_lines), st)
    return _quiet(_read_binary(p, st), st)


def _quiet(frames: Generator[can.Message, None, None],
           st: ReadStats) -> Generator[can.Message, None, None]:
    with _ReaderWarnings(st):
        yield from frames


_READER_LOGGERS = ("can.io.asc", "can.io.trc", "can.io.csv", "can.io.canutils", "can.io.blf",
                   "can.io.sqlite", "can.io.mf4")
"""python-can's reader loggers (a warning a line: a long log could print thousands)."""

_DROPPED = "TRCReader: Failed to parse message"
"""The TRC reader's warning for a line it drops: a malformed line, counted as one."""


class _ReaderWarnings(logging.Filter):
    """While a log is read: the first warning of each kind goes through, the rest are
    counted (and said in one line at the end); a line the reader dropped is a
    malformed line of :class:`ReadStats`."""

    def __init__(self, stats: ReadStats) -> None:
        super().__init__()
        self.stats = stats
        self.kinds: dict[str, int] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        kind = str(record.msg)
        if kind.startswith(_DROPPED):
            self.stats.malformed += 1
            if self.stats.first_malformed is None:
                self.stats.first_malformed = f"dropped by the reader: {record.getMessage()}"
            return False
        n = self.kinds.get(kind, 0)
        self.kinds[kind] = n + 1
        return n == 0

    def __enter__(self) -> _ReaderWarnings:
        for name in _READER_LOGGERS:
            logging.getLogger(name).addFilter(self)
        return self

    def __exit__(self, *exc: object) -> None:
        for name in _READER_LOGGERS:
            logging.getLogger(name).removeFilter(self)
        for kind, n in self.kinds.items():
            if n > 1:
                logging.getLogger("can.io").warning("(%d more like: %s)", n - 1, kind)


def _blf_truncation(p: Path) -> str | None:
    """Why a BLF file is shorter than its header says (None: it is not)."""
    try:
        with p.open("rb") as fh:
            head = fh.read(FILE_HEADER_STRUCT.size)
        size = p.stat().st_size
    except OSError:
        return None
    if len(head) < FILE_HEADER_STRUCT.size:
        return None  # the reader says what is wrong with it
    declared = int(FILE_HEADER_STRUCT.unpack(head)[10])
    if 0 < size < declared:
        return f"truncated: its header says {declared} bytes, the file has {size}"
    return None


def _read_binary(p: Path, st: ReadStats) -> Generator[can.Message, None, None]:
    if p.suffix.lower() == ".blf":
        cut = _blf_truncation(p)
        if cut is not None:  # what is there is read; the lost tail is a malformed part
            st.malformed += 1
            st.first_malformed = st.first_malformed or cut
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
    # After a bad line a new reader goes on right after it, so a malformed line costs
    # the header, not the file (linear time). candump lines are independent; the
    # ASC/TRC/CSV readers keep header state, so the new one is first given the lines
    # before the log's first frame (its header), and for ASC the last trigger block
    # line seen (its time origin), exactly as they were read.
    stateless = issubclass(cls, CanutilsLogReader)
    # python-can's TRC reader keeps PCAN's bus numbers (from 1) and its writer adds 1:
    # every copy moved a frame to the next bus. 0-based as ASC and BLF, a copy is exact.
    one_based = issubclass(cls, TRCReader)
    skip: set[int] = known_bad if known_bad is not None else set()
    header: list[str] | None = None  # the lines before the first frame, once known
    trigger: str | None = None
    after = offset = 0
    replay: list[str] = []
    while True:
        lines = _Lines(path, skip, after, offset, replay,
                       record=header is None and not stateless)
        try:
            reader = cls(cast(TextIO, lines))
            for msg in reader:
                if header is None:
                    header = lines.stop_recording()[:-1]
                if one_based and isinstance(msg.channel, int) and msg.channel >= 1:
                    msg.channel -= 1  # as the ASC and BLF readers number them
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
            if header is None and not stateless:
                after, offset, replay = 0, 0, []  # a bad header line: the header is read again
            else:
                trigger = lines.trigger or trigger
                after, offset = bad, lines.offset  # the bad line was the last one given out
                replay = [*(header or []), *([trigger] if trigger else [])]
        finally:
            lines.close()


def with_progress(
    frames: Iterator[can.Message],
    label: str,
    stream: TextIO | None = None,
    *,
    every_s: float = 5.0,
    clock: Callable[[], float] = time.monotonic,
) -> Generator[can.Message, None, None]:
    """``frames`` as they come, with a line on ``stream`` (stderr) every ``every_s`` s.

    For commands that read a big log: ``"<label>: 1200000 frames, 10 s"``. A read
    shorter than ``every_s`` prints nothing. Closing this generator closes ``frames``.

    >>> import io
    >>> t = iter([0.0, 1.0, 6.0, 7.0])
    >>> out = io.StringIO()
    >>> frames = [can.Message(), can.Message(), can.Message()]
    >>> len(list(with_progress(iter(frames), "timing x.log", out, clock=lambda: next(t))))
    3
    >>> out.getvalue()
    'timing x.log: 2 frames, 6 s\\n'
    """
    out = stream if stream is not None else sys.stderr
    t0 = last = clock()
    n = 0
    try:
        for msg in frames:
            n += 1
            if n & 1023 == 0 or n < 1024:
                now = clock()
                if now - last >= every_s:
                    last = now
                    out.write(f"{label}: {n} frames, {now - t0:.0f} s\n")
                    out.flush()
            yield msg
    finally:
        close = getattr(frames, "close", None)
        if close is not None:
            close()

"""``steer-sil log cut`` and ``convert``: a log copied, selected, into any format python-can writes.

Every format :class:`can.Logger` writes can be written (the suffix decides). Where a
python-can writer loses something the format can hold it is corrected here: the ASC
writer dates its header at the conversion and starts the time at the first frame, so
:class:`_AscWriter` dates the header and the trigger block by the log's own time and
keeps every stamp (a log with small, relative stamps keeps them as offsets); the
candump writer drops a remote frame's DLC, :class:`_CandumpWriter` keeps it. What
is still lost is said: the result's ``time_shift_s`` is how far the first frame's stamp
moved in the written file, read back.
"""

from __future__ import annotations

import datetime
import io
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
from can.io.canutils import CanutilsLogWriter

from steer_sil.harness.logs.read import LogError, LogFormatError, ReadStats, _describe, read_log
from steer_sil.harness.logs.select import FrameSelection

__all__ = ["UNREPRESENTABLE", "CopyResult", "convert_log", "cut_log"]


# --------------------------------------------------------------------------- cut, convert


def _check_out(src: Path, out: Path) -> None:
    if src.resolve() == out.resolve():
        raise LogError(f"output {str(out)!r} is the input log; expected another file")


class _AscWriter(can.ASCWriter):
    """python-can's ASC writer, dated by the log: the header's ``date`` and the trigger
    block are the first frame's time (to the millisecond the format has), and the
    stamps are written from there, so a reader gives back the stamps it was given.
    Stamps below 10⁸ s (relative ones, not dates) are written as they are, from 0."""

    def __init__(self, file: Any, **kwargs: Any) -> None:
        self._real = file
        super().__init__(io.StringIO(), **kwargs)  # its header, dated now, is dropped

    def log_event(self, message: str, timestamp: float | None = None) -> None:
        if not self.header_written:
            t0 = timestamp or 0.0
            self.file = open(self._real, "w", encoding="utf-8")
            origin = math.floor(t0 * 1000.0) / 1000.0 if t0 >= 1e8 else 0.0
            date = self._format_header_datetime(datetime.datetime.fromtimestamp(origin))
            self.file.write(f"date {date}\n")
            self.file.write("base hex  timestamps absolute\n")
            self.file.write("internal events logged\n")
            self.file.write(f"Begin Triggerblock {date}\n")
            self.header_written = True
            self.started = self.last_timestamp = origin
            super().log_event("Start of measurement", origin)
        super().log_event(message, timestamp)

    def stop(self) -> None:
        if not self.header_written:  # no frame: an empty log, dated now
            self.log_event("Start of measurement", datetime.datetime.now().timestamp())
        super().stop()


class _CandumpWriter(CanutilsLogWriter):
    """python-can's candump writer, keeping a remote frame's DLC (``123#R5``, as candump
    writes it; python-can's writer wrote ``123#R`` and the DLC was lost)."""

    def on_message_received(self, msg: can.Message) -> None:
        if not (msg.is_remote_frame and msg.dlc and not msg.is_error_frame):
            super().on_message_received(msg)
            return
        real, self.file = self.file, io.StringIO()
        try:
            super().on_message_received(msg)
            line = self.file.getvalue()
        finally:
            self.file = real
        real.write(line.replace("#R", f"#R{msg.dlc}", 1))


def _writer(out: Path) -> can.io.generic.MessageWriter:
    suffixes = [x.lower() for x in out.suffixes]
    if suffixes[-1:] == [".asc"]:
        return _AscWriter(out)
    if suffixes[-1:] == [".log"]:
        return _CandumpWriter(out)
    try:
        return can.Logger(out)
    except ValueError as e:  # unknown suffix
        raise LogFormatError(f"cannot write {str(out)!r}: {e}") from e


def _first_stamp(path: Path) -> float | None:
    frames = read_log(path)
    try:
        first = next(frames, None)
    finally:
        frames.close()
    return None if first is None else float(first.timestamp)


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
    time_shift_s
        How far the first written frame's stamp moved in the written file, read back
        (s; 0 when the writer keeps the time).
    """

    frames_read: int = 0
    frames_written: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    unrepresentable: dict[str, int] = field(default_factory=dict)
    malformed_lines: int = 0
    write_errors: int = 0
    first_write_error: str | None = None
    time_shift_s: float = 0.0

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
    first_written: float | None = None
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
            if first_written is None:
                first_written = float(msg.timestamp)
    finally:
        writer.stop()
    result.malformed_lines = stats.malformed
    if first_written is not None:
        back = _first_stamp(out)
        if back is not None and abs(back - first_written) > 1e-6:
            result.time_shift_s = back - first_written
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

"""``steer-sil log cut`` and ``convert``: a log copied, selected, into any format python-can writes.

Every format :class:`can.Logger` writes can be written (the suffix decides).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from steer_sil.harness.logs.read import LogError, LogFormatError, ReadStats, _describe, read_log
from steer_sil.harness.logs.select import FrameSelection

__all__ = ["UNREPRESENTABLE", "CopyResult", "convert_log", "cut_log"]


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

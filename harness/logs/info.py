"""``steer-sil log info``: what a log holds, per id, with the DBC's names and E2E checks."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.matrix import Matrix
from steer_sil.harness.logs.ids import DbcIndex, format_frame_id
from steer_sil.harness.logs.read import ReadStats, read_log

__all__ = ["IdStats", "LogInfo", "log_info"]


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
    dbc_notes: tuple[str, ...] = ()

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
            "dbc_notes": list(self.dbc_notes),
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
        lines.extend(f"note: {note}" for note in self.dbc_notes)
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
        Bundled matrix name or DBC path (optional), loaded strictly, else non-strictly
        with a note in :attr:`LogInfo.dbc_notes`.

    Returns
    -------
    LogInfo
        Counts, times relative to the first frame, per-id statistics.
    """
    index = DbcIndex(dbc) if dbc is not None else None
    matrix = _try_matrix(index)
    info = LogInfo(path=str(path), dbc=None if index is None else index.name,
                   dbc_notes=() if index is None else index.notes)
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

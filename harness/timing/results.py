"""The figures of a timing analysis: per frame, per latency pair, the bus load, the checks."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from steer_sil.harness.timing.spec import FloatArray, FrameKey, FrameSpec, LatencyPair, TimingSpec

__all__ = [
    "Burst",
    "BusLoadStats",
    "E2EStats",
    "FrameStats",
    "LatencyStats",
    "LimitCheck",
    "Timeout",
    "TimingResult",
]


# ------------------------------------------------------------------------ results


@dataclass(frozen=True, slots=True)
class Timeout:
    """A silence longer than the timeout. ``start_s`` relative to the log start."""

    start_s: float
    length_s: float
    kind: str  # "gap", "leading" or "trailing"


@dataclass(frozen=True, slots=True)
class Burst:
    """A maximal run of early gaps: first frame's time (from the log start) and frames."""

    start_s: float
    frames: int


@dataclass(frozen=True, slots=True)
class E2EStats:
    """Alive-counter and CRC findings of one id.

    Attributes
    ----------
    checked : int
        Frames checked.
    crc_failures : int
        Bad CRC or unreadable frame.
    counter_repeats : int
        Same counter as the previous frame with a good CRC.
    counter_gaps : int
        Counter advanced by more than 1.
    lost_frames : int
        Sum over the gaps of (advance - 1).
    crc_failure_times_s, repeat_times_s, gap_times_s : tuple of float
        Times of the events, from the log start.
    """

    data_id: int
    profile: str
    counter_modulus: int
    checked: int = 0
    crc_failures: int = 0
    counter_repeats: int = 0
    counter_gaps: int = 0
    lost_frames: int = 0
    crc_failure_times_s: tuple[float, ...] = ()
    repeat_times_s: tuple[float, ...] = ()
    gap_times_s: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True, eq=False)
class FrameStats:
    """Measured timing of one frame id (log time, s).

    ``None`` means not measurable; ``reasons`` says why, per field name.
    Limits (``cycle_s``, ``lower_s``, ``upper_s``, ``timeout_s``) are the
    spec's, scaled to log time.
    """

    spec: FrameSpec
    count: int
    timestamps: FloatArray = field(repr=False)
    dlc_mismatches: int = 0
    remote_frames: int = 0
    cycle_s: float | None = None
    lower_s: float | None = None
    upper_s: float | None = None
    timeout_s: float | None = None
    mean_s: float | None = None
    min_s: float | None = None
    max_s: float | None = None
    jitter_std_s: float | None = None
    jitter_p99_s: float | None = None
    early: int | None = None
    late: int | None = None
    early_times_s: tuple[float, ...] = ()
    late_times_s: tuple[float, ...] = ()
    bursts: tuple[Burst, ...] = ()
    timeouts: tuple[Timeout, ...] | None = None
    e2e: E2EStats | None = None
    reasons: Mapping[str, str] = field(default_factory=dict)

    @property
    def violations(self) -> int | None:
        """Early + late gaps; None when no gap limit applies."""
        if self.early is None or self.late is None:
            return None
        return self.early + self.late

    @property
    def largest_burst(self) -> int:
        """Frames of the largest burst, 0 without bursts."""
        return max((b.frames for b in self.bursts), default=0)

    @property
    def gaps_s(self) -> FloatArray:
        """The gaps, s."""
        return np.diff(self.timestamps)


@dataclass(frozen=True, slots=True, eq=False)
class LatencyStats:
    """Latency of one request -> response pair (log time, s)."""

    pair: LatencyPair
    requests: int
    latencies_s: FloatArray = field(repr=False)
    unanswered: int = 0
    pending: int = 0
    p50_s: float | None = None
    p99_s: float | None = None
    max_s: float | None = None
    reason: str | None = None

    @property
    def answered(self) -> int:
        """Requests with a response."""
        return int(self.latencies_s.size)


@dataclass(frozen=True, slots=True, eq=False)
class BusLoadStats:
    """Measured bus load per window.

    Attributes
    ----------
    bitrate : int or None
    window_s : float
        Window length, s of log time.
    window_starts_s, window_lengths_s, window_bits, window_loads : arrays
        Per window (from the log start); the last one may be partial.
    full_windows : int
        Windows of the full length.
    max_load, mean_load : float or None
        Maximum over the full windows (the partial one when there is none), and
        total bits over ``bitrate * duration``.
    schedule_load, expected_load : float or None
        DBC schedule load at pace 1 and ``time_scale`` x that.
    fd_frames : int
        CAN FD frames (left out).
    reason : str or None
    """

    bitrate: int | None
    window_s: float
    window_starts_s: FloatArray = field(repr=False)
    window_lengths_s: FloatArray = field(repr=False)
    window_bits: FloatArray = field(repr=False)
    window_loads: FloatArray = field(repr=False)
    full_windows: int = 0
    max_load: float | None = None
    mean_load: float | None = None
    schedule_load: float | None = None
    expected_load: float | None = None
    total_bits: int = 0
    fd_frames: int = 0
    reason: str | None = None


@dataclass(frozen=True, slots=True)
class LimitCheck:
    """One limit: the measured value, the limit and the verdict.

    ``passed`` is None when the quantity cannot be measured and the limit is a
    default ("n/a"); an explicit limit that cannot be measured fails. Times are
    ms of log time, loads fractions.
    """

    subject: str
    quantity: str
    value: float | None
    limit: float
    unit: str
    passed: bool | None
    reason: str | None = None

    @property
    def status(self) -> str:
        """``"pass"``, ``"FAIL"`` or ``"n/a"``."""
        return "n/a" if self.passed is None else ("pass" if self.passed else "FAIL")


@dataclass(frozen=True, slots=True, eq=False)
class TimingResult:
    """Everything measured in one log, and the limit checks.

    Attributes
    ----------
    spec : TimingSpec
    frames : tuple of FrameStats
        Every id seen in the log, known and unknown, sorted by (extended, id).
    missing : tuple of FrameSpec
        DBC messages (and limit-named ids) absent from the log.
    origin : float or None
        Log start timestamp (None: empty log); event times are relative to it.
    end : float or None
    total_frames, data_frames, error_frames, remote_frames, fd_frames : int
    out_of_order : int
        Frames with a timestamp before the previous frame's (sorted for timing).
    bus : BusLoadStats
    latency : tuple of LatencyStats
    checks : tuple of LimitCheck
    """

    spec: TimingSpec
    frames: tuple[FrameStats, ...]
    missing: tuple[FrameSpec, ...]
    origin: float | None
    end: float | None
    total_frames: int
    data_frames: int
    error_frames: int
    remote_frames: int
    fd_frames: int
    out_of_order: int
    bus: BusLoadStats
    latency: tuple[LatencyStats, ...]
    checks: tuple[LimitCheck, ...]

    @property
    def duration_s(self) -> float:
        """Log end - log start, s (0 for an empty log)."""
        return 0.0 if self.origin is None or self.end is None else self.end - self.origin

    @property
    def unknown(self) -> tuple[FrameStats, ...]:
        """Frames of ids the DBC does not know."""
        return tuple(f for f in self.frames if f.spec.name is None)

    @property
    def failed(self) -> tuple[LimitCheck, ...]:
        """The broken limits."""
        return tuple(c for c in self.checks if c.passed is False)

    @property
    def passed(self) -> bool:
        """True when no limit is broken."""
        return not self.failed

    def frame(self, key: FrameKey | str) -> FrameStats | None:
        """The stats of a frame id or DBC name, None when not in the log."""
        for f in self.frames:
            if f.spec.key == key or (isinstance(key, str) and f.spec.name == key):
                return f
        return None



"""Background traffic at a given bus load, like can-utils ``cangen``, on an absolute schedule.

``steer-sil busload --generate PCT --bus SPEC`` (:mod:`steer_sil.harness.cli.commands.busload`)
loads a bus with random frames so that a run can be judged under stress: ids
above and below the system's priorities, random lengths and payloads, at
``PCT`` % of the DBC's bitrate.

Frames
    Classic CAN, 11-bit ids. By default the ids are drawn from two bands
    outside the system's: *below* the lowest id of the DBC's own control
    messages (higher priority on a real bus) and *above* the highest one (lower
    priority; ``busload --generate`` leaves the ``SIL_*`` and diagnostic frames
    out of that span), each band with probability 1/2 (uniform within it), never an id
    the DBC has (its ``SIL_*`` frames included). ``allow_dbc_ids`` draws from
    the whole 11-bit range instead, the DBC's ids included. DLC uniform in
    ``min_dlc..max_dlc``, payload bytes uniform (a seeded
    :class:`numpy.random.Generator`).
Schedule
    Frame ``i`` is due at ``t0 + B_i / (load · bitrate · pace)``, where ``B_i`` is
    the sum of the worst-case lengths (:func:`~steer_sil.harness.can.busload.frame_bits`,
    stuffing and interframe space included) of the frames before it: the
    frames take ``load`` of the bus time. Deadlines are computed, never
    accumulated; a late sender sends what is due at once (it catches up, the
    average load holds). At pace ``R`` (a paced run's bus runs ``R`` times
    slower on the wall clock) the wall-clock rate is ``R`` times lower.
Achieved load
    Measured from what was sent: the bits of the frames sent divided by
    ``bitrate · pace`` times the time from the first deadline to the end, and
    the largest load of the full 1 s windows of the send times.
"""

from __future__ import annotations

import math
import time
from array import array
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np
import numpy.typing as npt

from steer_sil.harness.can.busload import frame_bits

__all__ = ["GeneratorResult", "LoadGenerator", "LoadPlan", "id_bands"]

MAX_STANDARD_ID = 0x7FF
_CHUNK = 4096  # frames drawn from the generator at once


def id_bands(
    dbc_ids: Collection[int], *, system_ids: Collection[int] | None = None,
    allow_dbc_ids: bool = False,
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The ids below and above the system's priorities (11-bit).

    Parameters
    ----------
    dbc_ids : collection of int
        Every 11-bit id of the DBC (never drawn unless ``allow_dbc_ids``).
    system_ids : collection of int, optional
        The ids whose span is "the system's priorities" (default ``dbc_ids``).
    allow_dbc_ids : bool
        One band, the whole 11-bit range (the DBC's ids included).

    Returns
    -------
    (below, above) : tuple of tuple of int
        ``below`` holds the ids under the lowest system id, ``above`` those over
        the highest, neither the DBC's ids; with ``allow_dbc_ids`` ``below`` is
        empty and ``above`` is ``0..0x7FF``.

    Examples
    --------
    >>> below, above = id_bands({0x90, 0xA0, 0x7F0}, system_ids={0x90, 0xA0})
    >>> len(below), below[-1], above[0], 0x7F0 in above, len(above)
    (144, 143, 161, False, 1886)
    """
    if allow_dbc_ids:
        return (), tuple(range(MAX_STANDARD_ID + 1))
    own = {int(i) for i in dbc_ids if 0 <= int(i) <= MAX_STANDARD_ID}
    span = {int(i) for i in (system_ids if system_ids is not None else own)} or own
    if not span:
        return (), tuple(range(MAX_STANDARD_ID + 1))
    lo, hi = min(span), max(span)
    below = tuple(i for i in range(lo) if i not in own)
    above = tuple(i for i in range(hi + 1, MAX_STANDARD_ID + 1) if i not in own)
    return below, above


@dataclass(frozen=True, slots=True)
class LoadPlan:
    """What to generate.

    Attributes
    ----------
    load : float
        Fraction of the bitrate, in (0, 1].
    bitrate : int
        Bit/s of the bus (simulated time).
    below, above : tuple of int
        The id bands (:func:`id_bands`); at least one non-empty.
    pace : float
        Pace of the run the traffic accompanies (> 0).
    min_dlc, max_dlc : int
        Data length range, bytes (0..8).
    seed : int
        Seed of the random frames.
    """

    load: float
    bitrate: int
    below: tuple[int, ...]
    above: tuple[int, ...]
    pace: float = 1.0
    min_dlc: int = 0
    max_dlc: int = 8
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.load) and 0.0 < self.load <= 1.0):
            raise ValueError(f"load must be a fraction in (0, 1], got {self.load!r}")
        if self.bitrate <= 0:
            raise ValueError(f"bitrate must be > 0 bit/s, got {self.bitrate!r}")
        if not (math.isfinite(self.pace) and self.pace > 0.0):
            raise ValueError(f"pace must be a finite value > 0, got {self.pace!r}")
        if not 0 <= self.min_dlc <= self.max_dlc <= 8:
            raise ValueError(
                f"expected 0 <= min_dlc <= max_dlc <= 8, got {self.min_dlc}..{self.max_dlc}")
        if not self.below and not self.above:
            raise ValueError("no id to send: both id bands are empty")
        if any(not 0 <= i <= MAX_STANDARD_ID for i in (*self.below, *self.above)):
            raise ValueError("band ids must be 11-bit ids 0..0x7FF")

    @property
    def bits_per_second(self) -> float:
        """Bits per second of wall time."""
        return self.load * self.bitrate * self.pace

    def frames(self) -> Iterator[tuple[float, can.Message]]:
        """``(due_s, frame)`` pairs, due times from the start (wall s), without end."""
        rng = np.random.default_rng(self.seed)
        bands = [np.asarray(b, dtype=np.int64) for b in (self.below, self.above) if b]
        bits_of = np.asarray([frame_bits(d) for d in range(9)], dtype=np.float64)
        rate = self.bits_per_second
        sent_bits = 0.0
        while True:
            pick = rng.integers(0, len(bands), _CHUNK)
            idx = rng.random(_CHUNK)
            dlc = rng.integers(self.min_dlc, self.max_dlc + 1, _CHUNK)
            payload = rng.integers(0, 256, (_CHUNK, 8), dtype=np.uint8)
            ids = np.empty(_CHUNK, dtype=np.int64)
            for b, band in enumerate(bands):
                mask = pick == b
                ids[mask] = band[(idx[mask] * band.size).astype(np.int64)]
            starts = sent_bits + np.concatenate(([0.0], np.cumsum(bits_of[dlc])[:-1]))
            sent_bits += float(bits_of[dlc].sum())
            for i in range(_CHUNK):
                n = int(dlc[i])
                yield float(starts[i] / rate), can.Message(
                    arbitration_id=int(ids[i]), is_extended_id=False, dlc=n,
                    data=payload[i, :n].tobytes(),
                )


@dataclass
class GeneratorResult:
    """What a generator sent (:meth:`LoadGenerator.run`)."""

    plan: LoadPlan
    frames: int = 0
    bits: int = 0
    below: int = 0
    above: int = 0
    elapsed_s: float = 0.0
    send_errors: int = 0
    first_send_error: str | None = None
    end_reason: str = ""
    send_times_s: npt.NDArray[np.float64] = field(
        default_factory=lambda: np.zeros(0, dtype=np.float64), repr=False)
    frame_bits: npt.NDArray[np.int64] = field(
        default_factory=lambda: np.zeros(0, dtype=np.int64), repr=False)
    lateness_s: npt.NDArray[np.float64] = field(
        default_factory=lambda: np.zeros(0, dtype=np.float64), repr=False)

    @property
    def wall_bitrate(self) -> float:
        """The bitrate on the wall clock (bitrate · pace), bit/s."""
        return self.plan.bitrate * self.plan.pace

    @property
    def achieved_load(self) -> float | None:
        """Bits sent / (bitrate · pace · time from the first deadline to the end)."""
        if self.elapsed_s <= 0.0:
            return None
        return self.bits / (self.wall_bitrate * self.elapsed_s)

    @property
    def max_window_load(self) -> float | None:
        """Largest load over the full 1 s windows of the send times (None: < 1 s)."""
        full = math.floor(self.elapsed_s)
        if full < 1 or not self.send_times_s.size:
            return None
        k = np.floor(self.send_times_s).astype(np.int64)
        keep = k < full
        per = np.bincount(k[keep], weights=self.frame_bits[keep].astype(np.float64),
                          minlength=full)
        return float(per.max() / self.wall_bitrate)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready figures."""
        late = self.lateness_s
        p = self.plan
        return {
            "target_load": p.load,
            "achieved_load": self.achieved_load,
            "max_window_load": self.max_window_load,
            "bitrate": p.bitrate,
            "pace": p.pace,
            "frames": self.frames,
            "bits": self.bits,
            "frames_below": self.below,
            "frames_above": self.above,
            "elapsed_s": self.elapsed_s,
            "seed": p.seed,
            "lateness_p99_us": float(np.percentile(late, 99.0)) * 1e6 if late.size else None,
            "lateness_max_us": float(late.max()) * 1e6 if late.size else None,
            "send_errors": self.send_errors,
            "first_send_error": self.first_send_error,
            "end_reason": self.end_reason,
        }

    def format(self) -> str:
        """One line for stdout."""
        p = self.plan
        ach = self.achieved_load
        mx = self.max_window_load
        late = self.to_dict()["lateness_p99_us"]
        pace = f" at pace {p.pace:g}" if p.pace != 1.0 else ""
        text = (
            f"generated {'n/a' if ach is None else f'{100.0 * ach:.2f}'} % of {p.bitrate} bit/s"
            f"{pace} (target {100.0 * p.load:.2f} %; max 1 s window "
            f"{'n/a' if mx is None else f'{100.0 * mx:.2f} %'}): {self.frames} frames "
            f"({self.below} below, {self.above} above the system's ids) in "
            f"{self.elapsed_s:.3f} s, seed {p.seed}"
        )
        if late is not None:
            text += f", lateness p99 {late:.0f} us"
        if self.send_errors:
            text += f"; {self.send_errors} send errors (first: {self.first_send_error})"
        return text + f"; end: {self.end_reason}"


class LoadGenerator:
    """Send a :class:`LoadPlan`'s frames on a bus at their deadlines.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (not closed here).
    plan : LoadPlan
    clock : callable
        Monotonic clock, s (inject a fake in tests).
    sleep : callable
        Sleep, s (inject a fake in tests).
    should_stop : callable, optional
        Polled between frames; True ends the run (a signal handler's flag).
    """

    def __init__(
        self,
        bus: can.BusABC,
        plan: LoadPlan,
        *,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        self.bus = bus
        self.plan = plan
        self._clock = clock
        self._sleep = sleep
        self._should_stop = should_stop or (lambda: False)

    def run(self, duration_s: float | None = None) -> GeneratorResult:
        """Send until ``duration_s`` of wall time has passed (None: until stopped).

        A KeyboardInterrupt ends the run like ``should_stop`` (``end_reason``
        ``"interrupted"``); the result is returned either way.
        """
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ValueError(f"duration_s must be a finite value > 0 s, got {duration_s!r}")
        r = GeneratorResult(self.plan)
        below = set(self.plan.below)
        sent_at = array("d")
        bits_of = array("q")
        late = array("d")
        bits_table = [frame_bits(d) for d in range(9)]
        t0 = self._clock()
        end = math.inf if duration_s is None else duration_s
        r.end_reason = "duration reached"
        try:
            for due, msg in self.plan.frames():
                if due >= end:
                    break
                if self._should_stop():
                    r.end_reason = "stopped"
                    break
                now = self._clock() - t0
                if now < due:
                    self._sleep(due - now)
                    now = self._clock() - t0
                try:
                    self.bus.send(msg)
                except (can.CanError, OSError, ValueError) as e:
                    r.send_errors += 1
                    if r.first_send_error is None:
                        r.first_send_error = f"{type(e).__name__}: {e}"
                    continue
                n = bits_table[msg.dlc]
                sent_at.append(now)
                bits_of.append(n)
                late.append(max(0.0, now - due))
                r.bits += n
                if msg.arbitration_id in below:
                    r.below += 1
                else:
                    r.above += 1
        except KeyboardInterrupt:
            r.end_reason = "interrupted"
        if r.end_reason == "duration reached":
            # the schedule's span ends at the duration, not at the last frame sent
            now = self._clock() - t0
            if now < end:
                self._sleep(end - now)
        r.elapsed_s = self._clock() - t0
        r.frames = len(sent_at)
        r.send_times_s = np.frombuffer(sent_at, dtype=np.float64).copy()
        r.frame_bits = np.frombuffer(bits_of, dtype=np.int64).copy()
        r.lateness_s = np.frombuffer(late, dtype=np.float64).copy()
        return r

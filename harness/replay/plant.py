"""Plant replay: the recorded commands drive the plant open loop; its frames and truth are compared.

``steer-sil replay-plant RUN_DIR`` (:mod:`~steer_sil.harness.cli.commands.replay_plant`).
A fresh :class:`~steer_sil.harness.nodes.plant_core.PlantCore` of the recorded scenario runs
tick by tick without a bus; instead of a live ECU, the ECU's recorded frames are
given to its command receiver exactly where the plant received them, and the
plant's sensor frames (``bus.log``) and its truth (``plant_truth.csv``) are
compared with the recorded ones (:mod:`~steer_sil.harness.replay.compare`; the plant's
frames are paired with the recorded frames of the same tick and message).

Lockstep recordings
-------------------
As :class:`~steer_sil.harness.nodes.plant.PlantNode` in lockstep: at tick k the due
frames (:meth:`PlantCore.due_at_tick`) and the truth row, one step, then the ECU's
answer to tick k (the frames before ``SIL_Ack(k)``) received at ``t = k·dt`` and
latched for tick k+1 (:meth:`PlantCore.latch`): a command of the segment of tick k
is realised from tick k+1, the zero-order hold of the bus. Deterministic: an
unchanged plant replays **bit-exact**.

Realtime recordings
-------------------
As the realtime node: each recorded ECU frame is received at the first tick whose
wake-up time (``plant_truth.csv``'s ``wall_time_s``) is at or after its receive
stamp, stamped ``min(t, (stamp - wake₀)·pace)``, then latched, then the due
frames (:meth:`Periodic.due_on_clock`), the truth row and one step. The plant's
frames are paired with the recorded ones of the same message in order.

Which tick read a frame is wall timing. A realtime plant records it: its truth's
column ``rx_frames`` counts the frames of other nodes it took in at each tick and
``plant.json``'s ``rx_before_first_tick`` those taken in before (at time 0). With
them, the log's frames of other nodes (in log order) are read exactly where the
plant read them. Without them (a recording of an older plant), each is read at the
first wake-up at or after its stamp; one that arrived within microseconds of a
tick's wake-up may have been read one tick later than its stamp says: both reads
are tried against the recorded truth, and the verdict notes it.
"""

from __future__ import annotations

import time
from collections import defaultdict, deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from steer_sil.harness.can.diag import is_diag
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.nodes.plant_core import RX_COAST, RX_FRAMES_COLUMN, PlantCore
from steer_sil.harness.replay.compare import (
    Comparator,
    Comparison,
    Tolerances,
    pair_by_message,
)
from steer_sil.harness.replay.recording import (
    Recording,
    RecordingError,
    load_recording,
    lockstep_ticks,
)
from steer_sil.harness.replay.snapshot import snapshot
from steer_sil.harness.replay.verdict import (
    exit_status,
    summary_line,
    tolerances_dict,
    verdict_head,
    write_replay_verdict,
)
from steer_sil.harness.scenario.model import Scenario

__all__ = ["PlantReplayResult", "replay_plant", "write_plant_verdict"]

SKIP_COLUMNS = ("wall_time_s", RX_FRAMES_COLUMN)
"""Truth columns never compared (the wall clock of the run, the frames read per tick)."""
READ_DELAY_S = 10e-6
"""Realtime: the plant reads its queue this soon after waking up (a command stamped later
is taken for the next tick unless the recorded truth says otherwise)."""
_QUEUE_LIMIT = 64
"""Realtime: frames the plant node takes in per tick at most (``PlantNode``'s loop)."""
_LOOKAHEAD = 3
"""Realtime: ticks an assignment is followed to tell apart those with the same truth row."""
_AMBIGUOUS_S = 50e-6
"""Realtime: a command stamped after a wake-up but before the plant's frames of that tick
(or this soon after a wake-up without frames) may have been read at it."""


@dataclass
class PlantReplayResult:
    """The outcome of :func:`replay_plant`.

    Attributes
    ----------
    comparison : Comparison
    recording : Recording
    ticks : int
        Ticks replayed.
    commands : int
        ECU frames given to the plant's command receiver.
    truth_compared : bool
        Whether ``plant_truth.csv`` was there to compare.
    wall_time_s : float
    tolerances : Tolerances
    note : str
    unresolved_ticks : int
        Realtime: ticks where no read of the ambiguous commands reproduced the truth.
    """

    comparison: Comparison
    recording: Recording
    ticks: int
    commands: int
    truth_compared: bool
    wall_time_s: float
    tolerances: Tolerances
    note: str = ""
    unresolved_ticks: int = 0

    @property
    def status(self) -> int:
        """Exit status: 0 same within tolerance, 1 different."""
        return exit_status(self.comparison)

    def verdict(self, plot: str | None = None) -> dict[str, Any]:
        """The strict-JSON verdict."""
        return {
            **verdict_head("replay-plant", self.comparison, self.recording),
            "replay": {"ticks": self.ticks, "commands": self.commands,
                       "truth_compared": self.truth_compared,
                       "wall_time_s": self.wall_time_s,
                       "tolerances": tolerances_dict(self.tolerances)},
            "note": self.note,
            "plot": plot,
        }

    def summary_line(self) -> str:
        """One line for the terminal."""
        c = self.comparison
        truth = "frames and truth" if self.truth_compared else "frames (no plant_truth.csv)"
        line = summary_line(c, f"{truth} over {self.ticks} ticks ({self.recording.mode.value})",
                            "signal(s)/column(s)")
        if self.unresolved_ticks and not c.same:
            line += (f" — at {self.unresolved_ticks} tick(s) no read of the commands the log "
                     "allows reproduced the truth: wall timing the log cannot settle, or a "
                     "changed plant")
        return line


def _tick_count(rec: Recording, last_tick: int) -> int:
    n_scen = round(rec.scenario.duration_s / rec.dt_s)
    truth_rows = len(rec.truth.get("t_s", ())) if rec.truth else 0
    n = max(last_tick + 1, truth_rows)
    return min(n, n_scen) if n else n_scen


def _replay_lockstep(rec: Recording, core: PlantCore, comp: Comparator
                     ) -> tuple[int, int, list[Sequence[float]]]:
    dt = rec.dt_s
    ticks = {t.k: t for t in lockstep_ticks(rec)}
    n = _tick_count(rec, max(ticks) if ticks else -1)
    t0 = rec.t0
    rows: list[Sequence[float]] = []
    commands = 0
    for k in range(n):
        t = k * dt
        out = core.frames(k, core.due_at_tick(k))
        tick = ticks.get(k)
        # the run's tester ([[diag]] steps) sends in the plant's segments: not the model's
        recorded = [m for _, m in tick.plant if not is_diag(rec.name_of(m) or "")] \
            if tick is not None else []
        index = {id(m): i for i, m in tick.plant} if tick is not None else {}
        base = tick.tick_index if tick is not None else -1
        for name, r, p in pair_by_message(recorded, out, rec.name_of):
            i = index.get(id(r), base) if r is not None else base
            comp.frame(t, name, r, p, {"tick": k, "log_index": i,
                                       "log_time_s": _log_time(rec, i, t0)})
        rows.append(tuple(core.truth()))
        core.step()
        if tick is not None and tick.ecu:
            for _, m in tick.ecu:
                core.receive(m, t)
                commands += 1
        core.latch(t + dt)
    return n, commands, rows


def _snapshot(core: PlantCore) -> PlantCore:
    """A deep copy of the plant's state (system and codec shared, not copied)."""
    return snapshot(core, core.codec, core.system)


def _same(m: can.Message, ref: Mapping[str, Any] | None) -> bool:
    """Whether ``m`` is the frame ``ref`` names (id, extended, data)."""
    return ref is not None and m.arbitration_id == ref.get("id") \
        and bool(m.is_extended_id) == bool(ref.get("extended")) \
        and bytes(m.data).hex() == ref.get("data")


def _find(frames: list[can.Message], ref: Mapping[str, Any] | None) -> int | None:
    """Index of the frame ``ref`` names, the one nearest its stamp (None if absent)."""
    if ref is None:
        return None
    stamp = float(ref.get("stamp", 0.0))
    hits = [i for i, m in enumerate(frames) if _same(m, ref)]
    return min(hits, key=lambda i: abs(float(frames[i].timestamp) - stamp)) if hits else None


def _by_stamp(msgs: list[can.Message]) -> list[can.Message]:
    return sorted(msgs, key=lambda m: float(m.timestamp))


class _Realtime:
    """The realtime plant replay (see the module docstring): the commands by tick, the
    plant's bounded receive queue, the truth to match ambiguous reads against."""

    def __init__(self, rec: Recording, fields: Sequence[str]) -> None:
        wall = rec.truth.get("wall_time_s")
        if wall is None or not len(wall):
            raise RecordingError(
                f"{str(rec.log)!r} is a realtime recording: the plant replay needs the "
                "plant's wake-up times (plant_truth.csv's wall_time_s) to know when each "
                "command was read; expected a run folder with plant_truth.csv")
        self.rec = rec
        self.wall = np.asarray(wall, float)
        self.n = n = len(self.wall)
        self.epoch0 = float(self.wall[0])
        self.truth = np.column_stack([np.asarray(rec.truth[f], float) if f in rec.truth
                                      else np.full(n, np.nan) for f in fields])
        self.compared = [j for j, f in enumerate(fields)
                         if f in rec.truth and f not in SKIP_COLUMNS]
        sil = {rec.codec.frame_id(x) for x in rec.codec.message_names if x.startswith("SIL_")}
        self.sure: dict[int, list[can.Message]] = defaultdict(list)  # read at this tick
        self.maybe: dict[int, list[can.Message]] = defaultdict(list)  # here or the next
        self.before: list[can.Message] = []  # came before the first wake-up
        self.lost_reads = 0  # frames the plant read that the log does not hold
        self.recorded: dict[str, deque[tuple[int, can.Message]]] = defaultdict(deque)
        commands: list[can.Message] = []
        plant_stamps: list[float] = []
        for i, m in enumerate(rec.frames):
            aid = -1 if m.is_extended_id else m.arbitration_id
            if aid in sil:
                continue
            if aid in rec.plant_ids:
                self.recorded[rec.name_of(m)].append((i, m))
                plant_stamps.append(float(m.timestamp))
            else:
                commands.append(m)
        self.backlog = int(rec.plant_report.get("backlog_cycles", 0) or 0)
        self.coast = self._coast_ticks()
        self.exact = self._assign_recorded_reads(commands)
        if self.exact:
            return
        # the plant reads its queue between its wake-up and its first frame of the tick
        stamps = np.sort(np.asarray(plant_stamps, float))
        j = np.searchsorted(stamps, self.wall, side="left")
        nxt = np.append(self.wall[1:], np.inf)
        sent = np.where(j < len(stamps), stamps[np.minimum(j, len(stamps) - 1)], np.inf)
        read_by = np.where(sent < nxt, sent, self.wall + _AMBIGUOUS_S)
        for m in commands:
            ts = float(m.timestamp)
            k = int(np.searchsorted(self.wall, ts, side="left"))  # first wake-up at/after it
            if k == 0:
                self.before.append(m)
            elif ts < read_by[k - 1]:
                self.maybe[k - 1].append(m)  # after a wake-up, before that tick's frames
            elif k < n:
                self.sure[k].append(m)

    def _coast_ticks(self) -> frozenset[int]:
        """The ticks the plant stepped late (no frames read or sent): ``rx_frames`` of
        :data:`RX_COAST`, else ``plant.json``'s ``catch_up_s`` (its first 1000)."""
        counts = self.rec.truth.get(RX_FRAMES_COLUMN)
        if counts is not None:
            return frozenset(int(k) for k in np.flatnonzero(np.asarray(counts, float)
                                                            == RX_COAST))
        dt = self.rec.dt_s
        return frozenset(round(float(t) / dt)
                         for t in self.rec.plant_report.get("catch_up_s") or [])

    def _assign_recorded_reads(self, commands: list[can.Message]) -> bool:
        """The reads the plant recorded, when it did and the log holds them in order.

        The plant read a contiguous run of the other nodes' frames: from the first
        one its socket received (``rx_first``, found in the log by id, data and
        nearest stamp) on, ``rx_before_first_tick`` before its first tick and
        ``rx_frames`` at each tick. The run must end on the frame the plant read
        last (``rx_last``); otherwise (a frame lost on the way to the plant or to
        the log) the reads are not used.
        """
        report = self.rec.plant_report
        counts = self.rec.truth.get(RX_FRAMES_COLUMN)
        before = report.get("rx_before_first_tick")
        first, last = report.get("rx_first"), report.get("rx_last")
        if counts is None or before is None:
            return False
        per_tick = np.asarray(counts, float)
        if not (np.all(np.isfinite(per_tick)) and np.all(per_tick >= RX_COAST)):
            return False
        reads = [int(before), *(max(0, int(x)) for x in per_tick)]
        total = sum(reads)
        if total == 0:
            return True
        start = _find(commands, first)
        if start is None or start + total > len(commands) \
                or not _same(commands[start + total - 1], last):
            self.lost_reads = 1
            return False
        self.before = commands[start:start + reads[0]]
        i = start + reads[0]
        for k, r in enumerate(reads[1:]):
            if r:
                self.sure[k] = commands[i:i + r]
                i += r
        return True

    def startup_options(self) -> list[int]:
        """How many of the frames that came before the first tick may still have been
        queued then (the others taken in by the node's warm-up), the likeliest first."""
        q = [0]
        if self.backlog and not self.exact:
            q += [x for x in range(_QUEUE_LIMIT * self.backlog,
                                   _QUEUE_LIMIT * (self.backlog + 1))
                  if x <= len(self.before)]
        return q

    def row_matches(self, k: int, row: Sequence[float]) -> bool:
        if k >= len(self.truth):
            return True
        got = np.array([float(f"{row[j]:.9g}") for j in self.compared])
        return bool(np.array_equal(got, self.truth[k, self.compared], equal_nan=True))

    def frames_match(self, out: list[can.Message]) -> bool:
        seen: dict[str, int] = defaultdict(int)
        for p in out:
            name = self.rec.name_of(p)
            q = self.recorded.get(name)
            j = seen[name]
            seen[name] += 1
            if q is None or j >= len(q) or bytes(q[j][1].data) != bytes(p.data):
                return False
        return True

    def split(self, k: int, carried: list[can.Message]
              ) -> tuple[list[list[can.Message]], list[can.Message]]:
        """The reads to try at tick k (the likeliest first), and its sure commands."""
        fixed = carried + self.sure.get(k, [])
        amb = self.maybe.get(k, [])
        now = [m for m in amb if float(m.timestamp) - self.wall[k] <= READ_DELAY_S]
        options = [now]
        if len(now) < len(amb):
            options.append(amb)
        elif amb:
            options.append([])
        return options, fixed

    def tick(self, c: PlantCore, k: int, queue: list[can.Message], msgs: list[can.Message]
             ) -> tuple[list[can.Message], tuple[float, ...], list[can.Message], int]:
        """One realtime tick: at most the node's limit of queued frames taken in, latch,
        frames, truth. Returns the frames, the truth row, what stays queued, frames read.
        A tick the plant stepped late holds the actuator and reads and sends nothing."""
        if k in self.coast:
            c.coast()
            return [], tuple(c.truth()), _by_stamp(queue + msgs), 0
        t = k * self.rec.dt_s
        pending = _by_stamp(queue + msgs)
        take, rest = pending[:_QUEUE_LIMIT], pending[_QUEUE_LIMIT:]
        for m in take:
            c.receive(m, min(t, (float(m.timestamp) - self.epoch0) * self.rec.pace))
        c.latch(t)
        out = c.frames(k, c.schedule.due_on_clock(t))
        return out, tuple(c.truth()), rest, len(take)

    def score(self, c: PlantCore, k: int, queue: list[can.Message], fixed: list[can.Message],
              opt: list[can.Message], *, frames: bool = True) -> int:
        """Ticks from k on whose truth the read reproduces (likeliest reads after it)."""
        out, row, queue, _ = self.tick(c, k, queue, fixed + opt)
        if not self.row_matches(k, row) or (frames and not self.frames_match(out)):
            return 0
        good = 1
        carried = [m for m in self.maybe.get(k, []) if m not in opt]
        for j in range(k + 1, min(self.n, k + 1 + _LOOKAHEAD)):
            c.step()
            options, fx = self.split(j, carried)
            _, r2, queue, _ = self.tick(c, j, queue, fx + options[0])
            if not self.row_matches(j, r2):
                break
            carried = [m for m in self.maybe.get(j, []) if m not in options[0]]
            good += 1
        return good

    def start(self, core: PlantCore, q: int) -> list[can.Message]:
        """The node's warm-up: one call of the per-tick code (as ``PlantNode`` makes,
        which the plant's state may depend on), the frames that came before the first
        tick but the last ``q`` taken in at time 0; returns those still queued."""
        core.frames(0, [])
        cut = len(self.before) - q
        for m in self.before[:cut]:
            core.receive(m, 0.0)
        return list(self.before[cut:])

    def run(self, core: PlantCore, comp: Comparator
            ) -> tuple[int, int, list[Sequence[float]], dict[str, int]]:
        rec, n = self.rec, self.n
        stats = {"ambiguous_ticks": 0, "resolved_ticks": 0, "unresolved_ticks": 0,
                 "startup_queued": 0, "recorded_reads": int(self.exact),
                 "lost_reads": self.lost_reads}
        qs = self.startup_options()
        if len(qs) > 1:
            best = max(qs, key=lambda q: (self._start_score(core, q), -qs.index(q)))
            stats["startup_queued"] = best
        else:
            best = qs[0]
        queue = self.start(core, best)
        t0 = rec.t0
        rows: list[Sequence[float]] = []
        commands = len(self.before) - len(queue)
        late: list[can.Message] = []
        for k in range(n):
            options, fixed = self.split(k, late)
            amb = self.maybe.get(k, [])
            opt = options[0]
            if amb:
                stats["ambiguous_ticks"] += 1
                before = _snapshot(core)
                scores = []
                for o in options:
                    good = self.score(_snapshot(before), k, queue, fixed, o)
                    scores.append(good)
                    if good >= min(_LOOKAHEAD + 1, n - k):
                        break
                top = max(scores)
                if top == 0:
                    stats["unresolved_ticks"] += 1
                else:
                    opt = options[scores.index(top)]
                    if opt is not options[0]:
                        stats["resolved_ticks"] += 1
                core = before
            out, row, queue, took = self.tick(core, k, queue, fixed + opt)
            late = [m for m in amb if m not in opt]
            commands += took
            t = k * rec.dt_s
            for p in out:
                name = rec.name_of(p)
                dq = self.recorded.get(name)
                r = dq.popleft() if dq else None
                i = r[0] if r is not None else -1
                comp.frame(t, name, r[1] if r is not None else None, p,
                           {"tick": k, "log_index": i, "log_time_s": _log_time(rec, i, t0)})
            rows.append(row)
            core.step()
        t_end = (n - 1) * rec.dt_s
        for name, dq in self.recorded.items():
            for i, m in dq:
                comp.frame(t_end, name, m, None, {"log_index": i,
                                                  "log_time_s": _log_time(rec, i, t0)})
        return n, commands, rows, stats

    def _start_score(self, core: PlantCore, q: int) -> int:
        c = _snapshot(core)
        queue = self.start(c, q)
        good = 0
        late: list[can.Message] = []
        for k in range(min(self.n, self.backlog + 2 + _LOOKAHEAD)):
            options, fixed = self.split(k, late)
            _, row, queue, _ = self.tick(c, k, queue, fixed + options[0])
            if not self.row_matches(k, row):
                break
            late = [m for m in self.maybe.get(k, []) if m not in options[0]]
            c.step()
            good += 1
        return good


def _replay_realtime(rec: Recording, core: PlantCore, comp: Comparator
                     ) -> tuple[int, int, list[Sequence[float]], dict[str, int]]:
    return _Realtime(rec, list(core.adapter.truth_fields)).run(core, comp)


def _log_time(rec: Recording, i: int, t0: float) -> float | None:
    if 0 <= i < len(rec.frames):
        return float(rec.frames[i].timestamp) - t0
    return None


def replay_plant(
    source: str | Path | Recording,
    *,
    scenario: str | Path | Scenario | None = None,
    tolerances: Tolerances | None = None,
    dt_s: float | None = None,
) -> PlantReplayResult:
    """Replay the recorded commands into a fresh plant and compare its frames and truth.

    Parameters
    ----------
    source
        A run folder, a log (lockstep; the truth is compared when the log lies in a
        run folder), or a loaded :class:`Recording`.
    scenario
        The scenario that ran (needed for a bare log; replaces a run folder's).
    tolerances
        Per-signal and per-column tolerances (default: one LSB of the DBC scale,
        one unit of the 9th significant digit of the truth).
    dt_s
        Base tick, s (default: the recording's).

    Raises
    ------
    RecordingError, ToleranceError, ScenarioError, FileNotFoundError
        One line each (the CLI exits with status 2).
    """
    started = time.perf_counter()
    rec = source if isinstance(source, Recording) else load_recording(
        source, scenario=scenario, dt_s=dt_s)
    tol = tolerances or Tolerances()
    comp = Comparator(rec.codec.matrix, tol, rec.wrapped())
    core = PlantCore(rec.system, rec.scenario, rec.codec, rec.dt_s)
    fields = list(core.adapter.truth_fields)
    tol.check_names(signals=comp.signal_names(), columns=fields,
                    what=rec.codec.matrix.source)
    if rec.mode is Mode.LOCKSTEP:
        n, commands, rows = _replay_lockstep(rec, core, comp)
        note = "lockstep: commands of tick k's answer latched for tick k+1"
        unresolved = 0
    else:
        n, commands, rows, st = _replay_realtime(rec, core, comp)
        unresolved = st["unresolved_ticks"]
        if st["recorded_reads"]:
            note = ("realtime: each frame of another node read at the tick the plant "
                    f"recorded reading it ({RX_FRAMES_COLUMN} of plant_truth.csv)")
        else:
            note = ("realtime: each command read at the first tick woken up after its "
                    f"receive stamp, at most {_QUEUE_LIMIT} frames a tick; at "
                    f"{st['ambiguous_ticks']} tick(s) a command came between the wake-up "
                    "and the plant's frames (read then or a tick later: wall timing), "
                    f"{st['resolved_ticks']} needed the other tick to reproduce the "
                    f"recorded truth, {st['unresolved_ticks']} matched neither")
            if st["lost_reads"]:
                note += ("; the frames the plant recorded reading are not all in the log "
                         "in order: its reads could not be used")
        if st["startup_queued"]:
            note += (f"; {st['startup_queued']} command(s) of before the first tick were "
                     "still queued then (the plant took them in over its first ticks)")
    truth_compared = bool(rec.truth)
    if truth_compared:
        replayed = np.asarray(rows, float).reshape(len(rows), len(fields))
        rep = {f: replayed[:, j] for j, f in enumerate(fields)}
        recorded: Mapping[str, Any] = {f: v for f, v in rec.truth.items() if f in rep}
        missing = [f for f in fields if f not in rec.truth]
        if missing:
            note += f"; truth columns not in plant_truth.csv: {', '.join(missing[:5])}"
        m = min(len(rows), len(next(iter(rec.truth.values()))))
        if m != len(rows):
            note += f"; plant_truth.csv has {len(next(iter(rec.truth.values())))} rows, the " \
                f"replay {len(rows)}"
        t = np.arange(m, dtype=float) * rec.dt_s
        comp.columns(t, {f: np.asarray(v, float)[:m] for f, v in recorded.items()},
                     {f: v[:m] for f, v in rep.items()}, skip=SKIP_COLUMNS)
    return PlantReplayResult(
        comparison=comp.result(), recording=rec, ticks=n, commands=commands,
        truth_compared=truth_compared, wall_time_s=time.perf_counter() - started,
        tolerances=tol, note=note, unresolved_ticks=unresolved)


def write_plant_verdict(result: PlantReplayResult, out_dir: Path) -> dict[str, Path]:
    """Write ``verdict.json`` and, when something diverges, ``divergence.png``; their paths."""
    rec = result.recording
    return write_replay_verdict(
        out_dir, result.comparison,
        f"replay-plant {rec.scenario.name} ({rec.mode.value}): "
        f"{'same' if result.comparison.same else 'different'}", result.verdict)

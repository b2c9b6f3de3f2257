"""A recorded run, read back for a replay: the log, the scenario, the time mode, the ticks.

:func:`load_recording` takes a run folder (``scenario.toml``, ``bus.log``,
``retransmissions.log``, ``plant.json``, ``plant_truth.csv``) or a bare log (any
format :func:`~steer_sil.harness.logs.read.read_log` reads; the scenario must then
be given, for the system and the calibration). The time mode comes from the log
itself: ``SIL_Tick`` frames make it a lockstep recording, a log without them a
realtime one (``plant.json``'s mode is only cross-checked).

Lockstep recordings
-------------------
:func:`lockstep_ticks` cuts the log into ticks as the nodes saw them
(:mod:`~steer_sil.harness.nodes.lockstep`): the plant's frames that ``SIL_Tick(k)``
closes (its segment, fed to the ECU at ``t = k·dt``), the tick's flags, and the
ECU's answer closed by ``SIL_Ack(k)``. Frames are told apart by their DBC sender
(the system's plant and ECU nodes), not by their position, so that both the
recorder's canonical ``bus.log`` (each frame once, simulated time stamps) and a
``candump -l`` of the bus (arrival order, epoch time stamps, repeats) can be read:
a segment or an answer seen again (a retransmission) is a copy; a copy replaces
the first one only when that was incomplete (fewer frames than the marker's
count, e.g. a frame lost on the way); repeats are dropped by content and the
segment's frames are identified by the marker's digest, as the nodes do
(:class:`~steer_sil.harness.nodes.lockstep.Pool`). A recorder's
``retransmissions.log`` is read the same way for such copies. A log of lockstep
protocol 1 (markers without a digest) is read by the counts, as that version was;
one of protocol 2 (a 12-byte ``SIL_Tick`` without the run's id) by its digests.

Realtime recordings
-------------------
The frames in log order (receive order) with their time stamps; the replays
build their own schedules from them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
import numpy.typing as npt

from steer_sil.harness import systems
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.diag import is_diag
from steer_sil.harness.can.sil import SilAck, SilTick, digest, frame_record
from steer_sil.harness.logs.read import ReadStats, read_log
from steer_sil.harness.nodes.lockstep import Pool, frame_key
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.analysis import load_truth, read_json
from steer_sil.harness.scenario.model import Scenario, load_scenario
from steer_sil.harness.systems.base import System

__all__ = [
    "DEFAULT_DT_S",
    "Recording",
    "RecordingError",
    "TickRecord",
    "load_recording",
    "lockstep_ticks",
]

Array = npt.NDArray[np.float64]

DEFAULT_DT_S = 1e-3
"""Base tick assumed when neither ``plant.json`` nor the log's time stamps give one, s."""


class RecordingError(ValueError):
    """A recording that cannot be replayed (no scenario, no frames of the nodes, ...)."""


@dataclass
class Recording:
    """A recorded run (see the module docstring).

    Attributes
    ----------
    log : Path
        The log read.
    run_dir : Path or None
        The run folder, None for a bare log.
    scenario : Scenario
    system : System
    codec : Codec
    mode : Mode
        From the log's content.
    dt_s : float
        Base tick of the plant, s.
    pace : float
        Realtime: simulated seconds per wall second.
    frames : list of can.Message
        Every frame of the log, in log order.
    copies : list of can.Message
        Frames of ``retransmissions.log`` (canonical lockstep run folders).
    truth : dict
        ``plant_truth.csv`` columns ({} when absent).
    plant_ids, ecu_ids : frozenset of int
        Ids the plant process and the ECU send (DBC senders; ``SIL_*`` excluded).
    read : ReadStats
        What reading the log met (malformed lines).
    notes : list of str
        What the reader assumed or noticed (shown in the verdict).
    plant_report : dict
        ``plant.json`` ({} when absent).
    """

    log: Path
    run_dir: Path | None
    scenario: Scenario
    system: System
    codec: Codec
    mode: Mode
    dt_s: float
    pace: float
    frames: list[can.Message]
    copies: list[can.Message] = field(default_factory=list)
    truth: dict[str, Array] = field(default_factory=dict)
    plant_ids: frozenset[int] = frozenset()
    ecu_ids: frozenset[int] = frozenset()
    read: ReadStats = field(default_factory=ReadStats)
    notes: list[str] = field(default_factory=list)
    plant_report: dict[str, Any] = field(default_factory=dict)

    @property
    def t0(self) -> float:
        """Time stamp of the log's first frame, s (0 for an empty log)."""
        return float(self.frames[0].timestamp) if self.frames else 0.0

    def name_of(self, msg: can.Message) -> str:
        """DBC message name of a frame (``"0x1AB"`` for an id the DBC lacks)."""
        if not msg.is_extended_id:
            n = self.codec.name_of_id(msg.arbitration_id)
            if n is not None:
                return n
        return f"0x{msg.arbitration_id:X}"

    def wrapped(self) -> dict[str, float]:
        """``MESSAGE.SIGNAL`` → 2π for the angle signals the frames wrap into [0, 2π)."""
        out: dict[str, float] = {}
        for spec in self.system.frames:
            for f in spec.wrap:
                out[f"{spec.message}.{spec.fields[f]}"] = 2.0 * math.pi
        return out

    def describe(self) -> dict[str, Any]:
        """JSON-ready description for a verdict."""
        return {
            "log": str(self.log),
            "run_dir": str(self.run_dir) if self.run_dir is not None else None,
            "scenario": self.scenario.name,
            "system": self.system.name,
            "mode": self.mode.value,
            "dt_s": self.dt_s,
            "pace": self.pace,
            "frames": len(self.frames),
            "copies": len(self.copies),
            "malformed_lines": self.read.malformed,
            "notes": list(self.notes),
        }


def _node_ids(system: System, codec: Codec, nodes: Iterable[str]) -> frozenset[int]:
    wanted = set(nodes)
    return frozenset(
        codec.frame_id(n) for n in codec.message_names
        if not n.startswith("SIL_") and not is_diag(n) and wanted.intersection(codec.senders(n)))


def load_recording(
    source: str | Path,
    *,
    scenario: str | Path | Scenario | None = None,
    dt_s: float | None = None,
) -> Recording:
    """Read a run folder or a log for a replay (see the module docstring).

    Parameters
    ----------
    source
        A run folder (its ``bus.log``) or a log file. A log inside a run folder
        (beside ``scenario.toml``) uses that folder's scenario and ``plant.json``.
    scenario
        The scenario (bundled name, path, Scenario); needed for a bare log;
        for a run folder it replaces ``scenario.toml``.
    dt_s
        Base tick, s; default: ``plant.json``'s, else from the log's time stamps
        (a canonical lockstep log stamps tick k at ``k·dt``), else 1 ms.

    Raises
    ------
    FileNotFoundError
        No such folder or file, or a run folder without ``bus.log``.
    RecordingError
        A bare log without ``scenario``; a log without any frame.
    ScenarioError, LogFormatError
        From the scenario or the log.
    """

    src = Path(source)
    if src.is_dir():
        run_dir: Path | None = src
        log = src / "bus.log"
        if not log.is_file():
            raise FileNotFoundError(f"run folder {str(src)!r} has no bus.log")
    elif src.is_file():
        log = src
        run_dir = src.parent if (src.parent / "scenario.toml").is_file() else None
    else:
        raise FileNotFoundError(f"no such run folder or log: {str(src)!r}")
    notes: list[str] = []
    if scenario is not None:
        scen = load_scenario(scenario)
    elif run_dir is not None:
        scen = load_scenario(run_dir / "scenario.toml")
    else:
        raise RecordingError(
            f"{str(log)!r} is a log without a run folder (no scenario.toml beside it); "
            "expected --scenario NAME|FILE to say which system and calibration ran")
    system = systems.get(scen.system)
    codec = systems.codec_for(system)
    stats = ReadStats()
    frames = list(read_log(log, stats))
    if not frames:
        raise RecordingError(f"{str(log)!r} has no frames")
    if stats.malformed:
        notes.append(f"{stats.malformed} malformed line(s) skipped (first: "
                     f"{stats.first_malformed})")
    plant = read_json(run_dir / "plant.json") if run_dir is not None else {}
    tick_id = codec.frame_id("SIL_Tick")
    has_ticks = any(m.arbitration_id == tick_id and not m.is_extended_id for m in frames)
    mode = Mode.LOCKSTEP if has_ticks else Mode.REALTIME
    recorded_mode = plant.get("mode")
    if recorded_mode and recorded_mode != mode.value:
        notes.append(f"plant.json says {recorded_mode}, the log is {mode.value} "
                     f"({'has' if has_ticks else 'has no'} SIL_Tick frames); replayed as "
                     f"{mode.value}")
    copies: list[can.Message] = []
    if run_dir is not None and log.name == "bus.log" and mode is Mode.LOCKSTEP:
        retx = run_dir / "retransmissions.log"
        if retx.is_file() and retx.stat().st_size:
            copies = list(read_log(retx))
    if dt_s is None:
        if "dt_s" in plant:
            dt_s = float(plant["dt_s"])
        elif mode is Mode.LOCKSTEP:
            dt_s = _dt_from_stamps(frames, codec, tick_id)
            if dt_s is None:
                dt_s = DEFAULT_DT_S
                notes.append(f"base tick not in the log's time stamps: {dt_s:g} s assumed")
        else:
            dt_s = DEFAULT_DT_S
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise RecordingError(f"base tick must be > 0 s, got {dt_s!r}")
    pace = float(plant.get("pace", 1.0) or 1.0)
    truth = load_truth(run_dir / "plant_truth.csv") if run_dir is not None else {}
    return Recording(
        log=log, run_dir=run_dir, scenario=scen, system=system, codec=codec, mode=mode,
        dt_s=dt_s, pace=pace, frames=frames, copies=copies, truth=truth,
        plant_ids=_node_ids(system, codec, system.plant_nodes),
        ecu_ids=_node_ids(system, codec, system.ecu_nodes), read=stats, notes=notes,
        plant_report=plant)


def _dt_from_stamps(frames: Sequence[can.Message], codec: Codec, tick_id: int) -> float | None:
    """``dt`` when every SIL_Tick(k) is stamped ``k·dt`` (a canonical log), else None."""
    pairs: list[tuple[int, float]] = []
    for m in frames:
        if m.arbitration_id != tick_id or m.is_extended_id:
            continue
        try:
            f = codec.decode(m).frame
        except CodecError:
            continue
        if isinstance(f, SilTick) and f.tick > 0:
            pairs.append((f.tick, float(m.timestamp)))
            if len(pairs) >= 50:
                break
    if not pairs:
        return None
    k, ts = pairs[-1]
    dt = ts / k
    if dt <= 0 or not all(abs(t - j * dt) <= 1e-6 + 1e-9 * t for j, t in pairs):
        return None
    return float(f"{dt:.9g}")


# --------------------------------------------------------------------------- lockstep


@dataclass
class TickRecord:
    """One tick of a lockstep recording.

    Attributes
    ----------
    k : int
        Tick index.
    flags : int
        ``SIL_Tick`` flags (``TICK_ANSWER``, ``TICK_END``).
    count : int
        Frames the plant says the segment had.
    plant : list of (int, can.Message)
        The segment's frames (log index, frame), repeats dropped; index -1 for a
        frame taken from ``retransmissions.log``.
    tick_index : int
        Log index of the ``SIL_Tick``.
    ecu : list of (int, can.Message) or None
        The ECU's answer (``None``: no ``SIL_Ack(k)`` in the log).
    ack_count : int or None
        Frames the ECU says the answer had.
    """

    k: int
    flags: int
    count: int
    plant: list[tuple[int, can.Message]]
    tick_index: int
    ecu: list[tuple[int, can.Message]] | None = None
    ack_count: int | None = None

    @property
    def complete(self) -> bool:
        """The segment has every frame the plant counted."""
        return len(self.plant) >= self.count

    @property
    def answer_complete(self) -> bool:
        """The answer has every frame the ECU counted."""
        return self.ecu is not None and self.ack_count is not None \
            and len(self.ecu) >= self.ack_count


def _dedup(frames: list[tuple[int, can.Message]]) -> list[tuple[int, can.Message]]:
    seen: set[tuple[int, bool, bytes]] = set()
    out: list[tuple[int, can.Message]] = []
    for i, m in frames:
        key = frame_key(m)
        if key not in seen:
            seen.add(key)
            out.append((i, m))
    return out


def _older_marker(m: can.Message, tick: bool) -> SilTick | SilAck | None:
    """A marker of an older lockstep protocol, or None: 1 (8-byte ``SIL_Tick``, 6-byte
    ``SIL_Ack``: no digest; read by count as that version was), 2 (a 12-byte
    ``SIL_Tick`` without ``RunId``; its 12-byte ``SIL_Ack`` decodes as this
    version's, with ``RunId`` 0)."""
    d = bytes(m.data)
    if tick and len(d) == 8:
        return SilTick(tick=int.from_bytes(d[0:4], "little"), flags=d[4], count=d[5],
                       gap=int.from_bytes(d[6:8], "little"), version=1)
    if not tick and len(d) == 6:
        return SilAck(tick=int.from_bytes(d[0:4], "little"), count=d[4], flags=d[5], version=1)
    if tick and len(d) == 12 and d[4] >> 4 == 2:  # protocol 2: no RunId (12 bytes)
        return SilTick(tick=int.from_bytes(d[0:4], "little"), flags=d[4] & 0x0F, count=d[5],
                       gap=int.from_bytes(d[6:8], "little"),
                       digest=int.from_bytes(d[8:12], "little"), version=2)
    return None


def _segment(frames: list[tuple[int, can.Message]], count: int, want: int,
             version: int) -> list[tuple[int, can.Message]]:
    """The frames a marker closes: identified by its digest (protocol 2) among the
    frames since the previous marker of that sender (in a ``candump`` of a lossy run
    also late copies), else those frames without repeats."""
    unique = _dedup(frames)
    if version < 2 or (len(unique) == count and digest(frame_record(m) for _, m in unique)
                       == want):
        return unique
    pool = Pool()
    where: dict[bytes, int] = {}
    for i, m in unique:
        pool.add(m)
        where[frame_record(m)] = i
    taken = pool.take(count, want)
    if taken is None:
        return unique
    return sorted(((where[frame_record(m)], m) for m in taken), key=lambda p: p[0])


def _cut(
    frames: Sequence[can.Message], rec: Recording, *, index_base: int | None,
) -> tuple[dict[int, TickRecord], list[str]]:
    """Ticks of one frame stream (the log, or the copies with ``index_base`` None)."""
    codec = rec.codec
    tick_id, ack_id = codec.frame_id("SIL_Tick"), codec.frame_id("SIL_Ack")
    sil = {codec.frame_id(n) for n in codec.message_names if n.startswith("SIL_")}
    ecu_ids = rec.ecu_ids
    ticks: dict[int, TickRecord] = {}
    answers: dict[int, tuple[int, list[tuple[int, can.Message]]]] = {}
    plant_pending: list[tuple[int, can.Message]] = []
    ecu_pending: list[tuple[int, can.Message]] = []
    notes: list[str] = []
    for i, m in enumerate(frames):
        idx = i if index_base is not None else -1
        aid = -1 if m.is_extended_id else m.arbitration_id
        if aid in (tick_id, ack_id):
            try:
                f: SilTick | SilAck | object = codec.decode(m).frame
            except CodecError:
                f = _older_marker(m, aid == tick_id)
                if f is None:
                    notes.append(f"log frame {i}: undecodable {codec.name_of_id(aid)} skipped")
                    continue
            if isinstance(f, SilTick):
                seg = _segment(plant_pending, f.count, f.digest, f.version)
                plant_pending = []
                old = ticks.get(f.tick)
                if old is None:
                    ticks[f.tick] = TickRecord(f.tick, f.flags, f.count, seg, idx)
                elif not old.complete and len(seg) > len(old.plant):
                    old.plant = seg  # a copy of a segment the log has incomplete
            elif isinstance(f, SilAck):
                ans = _segment(ecu_pending, f.count, f.digest, f.version)
                ecu_pending = []
                prev = answers.get(f.tick)
                if prev is None or (len(prev[1]) < prev[0] and len(ans) > len(prev[1])):
                    answers[f.tick] = (f.count, ans)
            continue
        if aid in sil:
            continue
        if aid in ecu_ids:
            ecu_pending.append((idx, m))
        else:
            plant_pending.append((idx, m))
    for k, (count, ans) in answers.items():
        t = ticks.get(k)
        if t is not None:
            t.ecu, t.ack_count = ans, count
    if plant_pending:
        notes.append(f"{len(plant_pending)} plant frame(s) after the last SIL_Tick "
                     "(never closed by a tick) not replayed")
    return ticks, notes


def lockstep_ticks(rec: Recording) -> list[TickRecord]:
    """The ticks of a lockstep recording, in tick order (see the module docstring).

    Incomplete segments and answers are completed from the copies (of the log
    itself or of ``retransmissions.log``); what stays incomplete is noted in
    ``rec.notes``.
    """
    ticks, notes = _cut(rec.frames, rec, index_base=0)
    if rec.copies:
        more, _ = _cut(rec.copies, rec, index_base=None)
        for k, t in ticks.items():
            c = more.get(k)
            if c is None:
                continue
            if not t.complete and c.complete:
                t.plant = c.plant
            if not t.answer_complete and c.answer_complete:
                t.ecu, t.ack_count = c.ecu, c.ack_count
    incomplete = [k for k, t in ticks.items() if not t.complete]
    if incomplete:
        notes.append(f"{len(incomplete)} segment(s) incomplete in the log (first: tick "
                     f"{min(incomplete)}): replayed with the frames there are")
    for n in notes:
        if n not in rec.notes:
            rec.notes.append(n)
    return [ticks[k] for k in sorted(ticks)]

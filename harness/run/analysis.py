"""Post-processing of a run folder: decoded signals, node reports, criteria, summary part.

Inputs (written by the nodes): ``bus.log`` (recorder), ``plant_truth.csv``
(plant), ``plant.json``, ``ecu.json``, ``recorder.json``. Outputs:
``decoded_signals.csv`` and the dict that becomes part of ``summary.json``.

Decoded signals: one row per cycle, every signal of every frame as
``<Message>.<Signal>`` in physical units, holding the last value received. In
lockstep a row is one tick of simulated time (every frame of a tick carries its
time stamp); in realtime a row opens at each frame of the system's
``row_message``.

The system's own criteria and metrics come from :meth:`System.evaluate`; the
criteria every run shares (E2E errors, losses, the ECU alive, the run complete,
the recorder complete, overruns in realtime, bus timing when the scenario has a
``[timing]`` table) are added here.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import heapq
import json
import math
from collections import Counter
from collections.abc import Generator, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
import numpy.typing as npt

from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.diag import diag_ids, is_diag, xcp_ids
from steer_sil.harness.diag.steps import judge_steps
from steer_sil.harness.logs.read import read_log
from steer_sil.harness.logs.strict_json import atomic_output
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.scenario.model import Scenario
from steer_sil.harness.systems.base import Criterion, System
from steer_sil.harness.timing.build import build_spec
from steer_sil.harness.timing.engine import analyse as analyse_timing
from steer_sil.harness.timing.limits import LatencyLimits, TimingLimits, limits_from_dict
from steer_sil.harness.timing.report import write_json, write_outputs
from steer_sil.harness.transport import TransportError, capabilities

__all__ = ["RunContext", "RunData", "RunFolderError", "analyse", "decode_log", "load_truth"]

Array = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class RunContext:
    """How a run was made: time mode, base tick (s), pace, bus spec."""

    mode: Mode
    dt_s: float
    pace: float = 1.0
    bus: str = ""


@dataclass
class RunData:
    """Series extracted from a run folder (SI units, numpy arrays).

    Attributes
    ----------
    truth : dict
        Columns of ``plant_truth.csv``.
    messages : dict
        Per DBC message, its signals as arrays plus ``"t"`` (the frames' time
        stamps: simulated time in lockstep, receive time in realtime).
    frame_counts : dict
        Frames in the log per message (``"<unknown>"`` for ids the DBC lacks).
    crc_failures_seen : int
        Protected frames in the log whose CRC does not check.
    decoded_rows : int
        Rows written to ``decoded_signals.csv``.
    """

    truth: dict[str, Array] = field(default_factory=dict)
    messages: dict[str, dict[str, Array]] = field(default_factory=dict)
    frame_counts: dict[str, int] = field(default_factory=dict)
    crc_failures_seen: int = 0
    decoded_rows: int = 0

    def signal(self, message: str, signal: str) -> tuple[Array, Array]:
        """``(t, values)`` of one signal (empty arrays when the message never came)."""
        series = self.messages.get(message, {})
        empty = np.empty(0)
        return series.get("t", empty), series.get(signal, empty)

    def sim_time(self, t: Array) -> Array:
        """Realtime receive stamps mapped onto the plant's simulated time axis.

        In lockstep the stamps already are simulated time.
        """
        tr = self.truth
        if "wall_time_s" not in tr or "t_s" not in tr or not t.size or not tr["t_s"].size:
            return t
        if np.array_equal(tr["wall_time_s"], tr["t_s"]):
            return t
        out: Array = np.interp(t, tr["wall_time_s"], tr["t_s"])
        return out


class RunFolderError(ValueError):
    """A file of a run folder that is not what the run wrote (binary, not a table, ...)."""


def load_truth(path: Path) -> dict[str, Array]:
    """Columns of ``plant_truth.csv`` as float arrays (empty dict if absent).

    Raises
    ------
    RunFolderError
        The file is not UTF-8 text or not a table of numbers (one line naming it).
    """
    if not path.is_file():
        return {}
    try:
        with path.open(encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
            rows = [line for line in fh if line.strip()]
        if not rows:
            return {h: np.empty(0) for h in header}
        data = np.loadtxt(rows, delimiter=",", ndmin=2)
    except (UnicodeDecodeError, ValueError) as e:
        raise RunFolderError(f"{str(path)!r} is not the plant's truth table "
                             f"({_first_line(e)}); expected the CSV the plant wrote") from None
    return {h: data[:, i] for i, h in enumerate(header)}


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _fmt(v: float | int) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _frames_of(log: Path) -> Iterator[can.Message]:
    """The frames of the run's bus log; a log that is not one is a :class:`RunFolderError`."""
    try:
        yield from can.LogReader(str(log))
    except (UnicodeDecodeError, ValueError) as e:
        raise RunFolderError(f"{str(log)!r} is not a readable bus log ({_first_line(e)}); "
                             "expected the log the recorder wrote") from None


RUN_ID_SIGNALS = frozenset({("SIL_Tick", "RunId"), ("SIL_Ack", "AckRunId"),
                            ("SIL_Control", "ControlRunId"), ("SIL_Request", "RequestRunId")})
"""The ``RunId`` signals, not written to ``decoded_signals.csv``."""


def decode_log(
    log: Path, out_csv: Path | None, mode: Mode, codec: Codec, *, row_message: str
) -> RunData:
    """Decode ``bus.log`` into ``decoded_signals.csv`` and per-message series.

    Parameters
    ----------
    log : Path
        The run's bus log (any python-can format).
    out_csv : Path or None
        Where the decoded rows go (None: not written).
    mode : Mode
        Lockstep: one row per distinct time stamp; realtime: a row per ``row_message``.
    codec : Codec
        The system's codec.
    row_message : str
        Opens a row in realtime mode.

    The ``RunId`` signals of the ``SIL_*`` frames (:data:`RUN_ID_SIGNALS`) are left
    out: they name the run, not its simulation, so two runs of a scenario give the
    same rows whatever their run ids. So are the diagnostic frames (``UDS_*``, a
    tester's ISO-TP traffic: bytes of a transport, no signals of the run); they are
    counted per message like any frame.
    """
    matrix = codec.matrix
    columns: list[str] = ["t_s"]
    for name in codec.message_names:
        if is_diag(name):
            continue
        columns.extend(f"{name}.{s}" for s in codec.signal_names(name)
                       if (name, s) not in RUN_ID_SIGNALS)
    index = {c: i for i, c in enumerate(columns)}
    current: list[str] = [""] * len(columns)
    row_id = codec.frame_id(row_message)
    series: dict[str, dict[str, list[float]]] = {}
    counts: Counter[str] = Counter()
    crc_fail = 0
    rows = 0
    started = False
    last_t: float | None = None
    with contextlib.ExitStack() as files:
        fh = None
        if out_csv is not None:  # complete or not at all: written under NAME.tmp, renamed
            fh = files.enter_context(files.enter_context(atomic_output(out_csv)).open(
                "w", newline="", encoding="utf-8"))
        w = csv.writer(fh) if fh is not None else None
        if w is not None:
            w.writerow(columns)
        if log.is_file():
            for msg in _frames_of(log):
                ts = float(msg.timestamp)
                if mode is Mode.LOCKSTEP:
                    opens = last_t is None or ts != last_t
                else:
                    opens = not msg.is_extended_id and msg.arbitration_id == row_id
                if opens:
                    if started and w is not None:
                        w.writerow(current)
                        rows += 1
                    started = True
                    current[0] = f"{ts:.6f}"
                last_t = ts
                mc = matrix.lookup(msg)
                if mc is None:
                    counts["<unknown>"] += 1
                    continue
                try:
                    values = mc.decode(bytes(msg.data))
                except CodecError:
                    counts[f"{mc.name} (undecodable)"] += 1
                    continue
                counts[mc.name] += 1
                if mc.e2e is not None and mc.check(bytes(msg.data))[1] is False:
                    crc_fail += 1
                s = series.setdefault(mc.name, {"t": []})
                s["t"].append(ts)
                for sig, val in values.items():
                    col = index.get(f"{mc.name}.{sig}")
                    if col is not None:
                        current[col] = _fmt(val)
                    s.setdefault(sig, []).append(float(val))
            if started and w is not None:
                w.writerow(current)
                rows += 1
    return RunData(
        messages={m: {k: np.asarray(v, float) for k, v in s.items()} for m, s in series.items()},
        frame_counts=dict(sorted(counts.items())),
        crc_failures_seen=crc_fail,
        decoded_rows=rows,
    )


def read_json(path: Path) -> dict[str, Any]:
    """A node report (``{}`` when absent or unreadable)."""
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError:
        return {}
    return data if isinstance(data, dict) else {}


def _count(d: dict[str, Any], *keys: str) -> int:
    return sum(int(d.get(k, 0) or 0) for k in keys)


def recorder_completeness(
    plant: dict[str, Any], ecu: dict[str, Any] | None, rec: dict[str, Any],
    log_counts: dict[str, int], *, lockstep: bool = True,
) -> Criterion:
    """Frames each node sent, per message, against the frames in the log.

    The plant's come from its report. The ECU's: in lockstep the answers the
    plant identified (``answer_frames_by_message``: every incarnation of the
    ECU, a bundled or an external one), which the log must hold exactly as
    often (the recorder logs every frame once), and ``ecu.json``'s count of
    the last incarnation, which it must not miss; in realtime ``ecu.json``'s
    count, none missing (an external ECU reports none). The value is the
    number of frames missing plus those in excess; the description names the
    node and the messages.
    """
    checks: list[tuple[str, dict[str, Any], bool]] = [
        ("plant", plant.get("frames_sent_by_message") or {}, lockstep)]
    if lockstep and "answer_frames_by_message" in plant:
        checks.append(("ECU", plant.get("answer_frames_by_message") or {}, True))
    if ecu is not None:
        checks.append(("ECU", ecu.get("frames_sent_by_message") or {}, False))
    if not any(sent for _, sent, _ in checks):
        return Criterion("recorder_complete", "every frame the nodes sent is in bus.log",
                         None, 0, False, note="the node reports carry no per-message counts")
    wrong = 0
    parts: list[str] = []
    for node, sent, exact in checks:
        missing = {n: int(c) - log_counts.get(n, 0) for n, c in sent.items()
                   if log_counts.get(n, 0) < int(c)}
        extra = {n: log_counts.get(n, 0) - int(c) for n, c in sent.items()
                 if exact and log_counts.get(n, 0) > int(c)}
        wrong += sum(missing.values()) + sum(extra.values())
        if missing:
            parts.append(f"{node}: {sum(missing.values())} missing ("
                         + ", ".join(f"{n} {c}" for n, c in sorted(missing.items())[:6]) + ")")
        if extra:
            parts.append(f"{node}: {sum(extra.values())} more than sent ("
                         + ", ".join(f"{n} {c}" for n, c in sorted(extra.items())[:6]) + ")")
    unplaced = int(rec.get("missing_in_segments", 0)) + int(rec.get("segments_missing", 0))
    if unplaced:
        parts.append(f"recorder: {unplaced} frame(s) or segment(s) it could not place")
    return Criterion(
        "recorder_complete",
        "frames the plant and the ECU sent that bus.log misses or holds too often"
        + (f" ({'; '.join(parts)})" if parts else ""),
        wrong, 0, wrong == 0 and not unplaced,
    )


def foreign_frames(rec: dict[str, Any], limit: int) -> Criterion:
    """``foreign_frames``: frames of another run the recorder heard (``foreign.log``).

    A recorder report without the count (a run of an older steer-sil) fails: that
    run was not judged on it.
    """
    n = rec.get("foreign_frames")
    if not isinstance(n, int):
        return Criterion("foreign_frames", "frames of another run on the bus (foreign.log)",
                         None, limit, False,
                         note="recorder.json has no foreign_frames: the run was not judged on it")
    kinds = rec.get("foreign_by_kind") or {}
    names = rec.get("foreign_by_message") or {}
    desc = "frames of another run on the bus (foreign.log)"
    if n:
        by_kind = ", ".join(f"{k} {v}" for k, v in kinds.items())
        top = ", ".join(f"{k} {v}" for k, v in sorted(names.items(), key=lambda kv: -kv[1])[:4])
        desc += f": {by_kind}; {top}"
    return Criterion("foreign_frames", desc, n, limit, n <= limit)


def ecu_alive(plant: dict[str, Any], mode: Mode) -> Criterion:
    """``ecu_alive`` from what the plant saw (an external ECU is judged the same way).

    Lockstep: the value is the number of ``ANSWER`` ticks the plant got no
    answer to (0 to pass, and the ECU never declared lost); realtime: the time
    the ECU was lost at (None to pass: no command timeout standing at the end).
    """
    lost = plant.get("peer_lost_at_s")
    if mode is Mode.LOCKSTEP and "answer_ticks" in plant:
        unanswered = int(plant["answer_ticks"]) - int(plant.get("answered", 0))
        return Criterion(
            "ecu_alive", "ANSWER ticks the ECU did not answer"
            + (f" (lost at {float(lost):.3f} s)" if lost is not None else ""),
            unanswered, 0, unanswered == 0 and lost is None)
    return Criterion("ecu_alive", "the ECU answered until the end of the run (lost at, s)",
                     lost, None, lost is None and bool(plant))


def analyse(
    run_dir: Path, scen: Scenario, system: System, ctx: RunContext, codec: Codec,
    *, has_ecu_report: bool = True, plots: bool = True,
) -> tuple[dict[str, Any], RunData]:
    """Decode the log, compute metrics and criteria; returns (summary part, data).

    ``plots=False`` leaves out the figures of the analysis (``timing.png``).
    """
    mode = ctx.mode
    data = decode_log(run_dir / "bus.log", run_dir / "decoded_signals.csv", mode, codec,
                      row_message=system.row_message)
    data.truth = load_truth(run_dir / "plant_truth.csv")
    plant = read_json(run_dir / "plant.json")
    ecu = read_json(run_dir / "ecu.json")
    rec = read_json(run_dir / "recorder.json")

    ecu_inputs = (ecu.get("controller") or {}).get("inputs", {}) or {}
    ecu_e2e = {
        name: _count(v, "crc_errors", "sequence_errors", "timeouts", "length_errors",
                     "repeat_errors")
        for name, v in ecu_inputs.items() if isinstance(v, dict)
    }
    plant_e2e = _count(plant, "command_crc_errors", "command_sequence_errors",
                       "command_timeouts", "command_length_errors")
    e2e_total = sum(ecu_e2e.values()) + plant_e2e
    lost = int(plant.get("unrecovered_losses", 0))
    c = scen.criteria
    ev = system.evaluate(data, scen, ctx)
    criteria: list[Criterion] = list(ev.criteria)
    if scen.diag:  # the [[diag]] steps, judged on the log (docs/diagnostics.md)
        criteria += judge_steps(scen.diag, read_log(run_dir / "bus.log"),
                                diag_ids(codec.frame_ids), xcp_ids(codec.frame_ids))
    criteria += [
        Criterion("e2e_errors", "CRC + counter + length + timeout errors over all receivers",
                  e2e_total, c.e2e_errors_max, e2e_total <= c.e2e_errors_max),
        Criterion("lost_frames", "transport losses the protocol could not recover",
                  lost, c.lost_frames_max, lost <= c.lost_frames_max),
        ecu_alive(plant, mode),
    ]
    if mode is Mode.REALTIME:
        overruns = int((plant.get("timing") or {}).get("overruns", 0)) + int(
            (ecu.get("timing") or {}).get("overruns", 0))
        criteria.append(Criterion("overruns", "scheduler overruns, plant + ECU", overruns,
                                  c.overruns_max, overruns <= c.overruns_max))
    bus_timing: dict[str, Any] | None = None
    if scen.timing is not None:
        bus_timing, crit = judge_bus_timing(run_dir, scen, codec, ctx, data, plots=plots,
                                            system=system)
        if crit is not None:
            criteria.append(crit)
    elif mode is Mode.REALTIME:
        bus_timing = measure_bus_latency(run_dir, system, codec, ctx, data)
    ticks = int(plant.get("ticks", 0))
    expected_ticks = round(scen.duration_s / ctx.dt_s)
    criteria.append(Criterion("completed", "the plant ran every tick of the scenario",
                              ticks, expected_ticks, ticks == expected_ticks))
    criteria.append(recorder_completeness(plant, ecu if has_ecu_report else None, rec,
                                          data.frame_counts, lockstep=mode is Mode.LOCKSTEP))
    criteria.append(foreign_frames(rec, c.foreign_frames_max))

    sim_t = float(plant.get("sim_time_s", 0.0))
    wall_t = float(plant.get("wall_time_s", 0.0))
    part: dict[str, Any] = {
        "sim_time_s": sim_t,
        "wall_time_s": wall_t,
        "realtime_factor": sim_t / wall_t if wall_t > 0 else None,
        "frames": {
            "in_log": sum(data.frame_counts.values()),
            "per_frame": data.frame_counts,
            "crc_failures_in_log": data.crc_failures_seen,
            "decoded_rows": data.decoded_rows,
            "plant_sent": plant.get("frames_sent"),
            "ecu_sent": ecu.get("frames_sent"),
            "resent": int(plant.get("frames_resent", 0)) + int(ecu.get("frames_resent", 0)),
            "retransmissions": plant.get("retransmissions", 0),
            "losses_recovered": plant.get("lost_frames_recovered", 0),
            "repeats_in_transit": rec.get("repeats"),
            "recorder_missing_in_segments": rec.get("missing_in_segments"),
            "foreign": rec.get("foreign_frames", 0),
            "foreign_by_kind": rec.get("foreign_by_kind", {}),
            "foreign_by_message": rec.get("foreign_by_message", {}),
        },
        "e2e_errors": {"total": e2e_total, "ecu_inputs": ecu_e2e, "plant_command": plant_e2e},
        "timing": {"plant": plant.get("timing", {}), "ecu": ecu.get("timing", {})},
        "metrics": {
            **ev.metrics,
            "dtc_ever": (ecu.get("controller") or {}).get("dtc_ever_names", []),
            "actuator_off_at_s": plant.get("inverter_off_at_s"),
            "inverter_off_at_s": plant.get("inverter_off_at_s"),
        },
        "criteria": [cr.to_dict() for cr in criteria],
        "nodes": {"plant": plant, "ecu": ecu, "recorder": rec},
    }
    if bus_timing is not None:
        part["bus_timing"] = bus_timing
    return part, data


def timestamp_source(bus: str) -> dict[str, str]:
    """Where the time stamps of a run's bus log come from (the recorder's bus).

    >>> timestamp_source("socketcan:vcan0")["source"]
    'kernel'
    """
    try:
        caps = capabilities(bus)
    except TransportError:
        return {"source": "unknown", "detail": f"bus {bus!r}"}
    return {"source": "kernel" if caps.kernel_timestamps else "sender",
            "detail": caps.timestamps}


def _latency_parts(result: Any, pace: float) -> list[dict[str, Any]]:
    """The request -> response latencies of a timing result (ms of log time, limits paced)."""
    out = []
    for ls in result.latency:
        p = ls.pair

        def ms(x: float | None) -> float | None:
            return None if x is None else x * 1e3

        out.append({
            "request": p.request_name, "response": p.response_name,
            "requests": ls.requests, "answered": ls.answered, "unanswered": ls.unanswered,
            "pending_at_end": ls.pending,
            "p50_ms": ms(ls.p50_s), "p99_ms": ms(ls.p99_s), "max_ms": ms(ls.max_s),
            "p99_limit_ms": ms(p.p99_max_s / pace if p.p99_max_s is not None else None),
            "max_limit_ms": ms(p.max_s / pace if p.max_s is not None else None),
            "reason": ls.reason,
        })
    return out


def _frame_parts(result: Any) -> dict[str, dict[str, Any]]:
    """Per cyclic DBC message: count, violations (late, early), timeouts, jitter p99, max gap."""
    out: dict[str, dict[str, Any]] = {}
    for f in result.frames:
        if f.spec.name is None or f.cycle_s is None:
            continue
        out[f.spec.name] = {
            "count": f.count, "violations": f.violations, "late": f.late, "early": f.early,
            "timeouts": None if f.timeouts is None else len(f.timeouts),
            "jitter_p99_ms": None if f.jitter_p99_s is None else f.jitter_p99_s * 1e3,
            "max_gap_ms": None if f.max_s is None else f.max_s * 1e3,
            "cycle_ms": f.cycle_s * 1e3,
        }
    return out


def _run_window(data: RunData, ctx: RunContext) -> tuple[float, float] | None:
    wall = data.truth.get("wall_time_s")
    if wall is None or not wall.size:
        return None
    return float(wall[0]), float(wall[-1]) + ctx.dt_s / ctx.pace


def bus_frames(run_dir: Path) -> Generator[can.Message, None, None]:
    """Realtime: every frame the recorder heard on the bus, in receive order.

    ``bus.log`` merged with ``foreign.log`` (frames of another run, by their
    receive stamps): the bus's load and timing are those of everything on it,
    the run's frames alone are in ``bus.log``. Close the generator (or exhaust
    it) to close the files.
    """
    logs = [read_log(run_dir / "bus.log")]
    if (run_dir / "foreign.log").is_file():
        logs.append(read_log(run_dir / "foreign.log"))
    try:
        yield from heapq.merge(*logs, key=lambda m: float(m.timestamp))
    finally:
        for g in logs:
            g.close()


def measure_bus_latency(
    run_dir: Path, system: System, codec: Codec, ctx: RunContext, data: RunData
) -> dict[str, Any]:
    """A realtime run without ``[timing]``: the sensor -> command latency at the bus, unjudged.

    The pair is the system's row message (the sensor frame that opens a row)
    and its command message, measured on the run's bus log over the plant's
    run window (the recorder's receive stamps, see :func:`timestamp_source`).
    """

    part: dict[str, Any] = {
        "evaluated": False,
        "reason": "no [timing] table: the latency is measured, no limit is judged",
        "timestamps": timestamp_source(ctx.bus), "pace": ctx.pace,
    }
    log = run_dir / "bus.log"
    window = _run_window(data, ctx)
    if not log.is_file() or window is None:
        part["latency"] = []
        return part
    limits = TimingLimits(latency=(LatencyLimits(request=system.row_message,
                                                 response=system.command_message),))
    spec = build_spec(codec.db, limits, time_scale=ctx.pace, start_s=window[0],
                      end_s=window[1])
    frames = bus_frames(run_dir)
    try:
        result = analyse_timing(frames, spec)
    finally:
        frames.close()
    part["latency"] = _latency_parts(result, ctx.pace)
    return part


def judge_bus_timing(
    run_dir: Path, scen: Scenario, codec: Codec, ctx: RunContext, data: RunData,
    *, plots: bool = True, system: System | None = None,
) -> tuple[dict[str, Any], Criterion | None]:
    """The scenario's ``[timing]`` limits judged on the run's bus (realtime runs).

    The frames are ``bus.log``'s and ``foreign.log``'s (:func:`bus_frames`): a
    bus shared with other traffic carries its load.

    The window is the plant's run (its first tick to its last, from the plant
    truth's wall times), expected times are scaled by the pace; ``timing.json``
    and (with ``plots``) ``timing.png`` are written into the run folder. The part
    names the source of the time stamps and carries the request -> response
    latencies (the ``[[timing.latency]]`` pairs, else the system's row message
    -> command message) and the figures per cyclic message. In lockstep the
    frames carry simulated time, so there is nothing to judge: the part says so
    and no criterion is added.
    """

    assert scen.timing is not None
    if ctx.mode is Mode.LOCKSTEP:
        return {"evaluated": False,
                "reason": "lockstep: the frames carry simulated time; bus timing is judged "
                          "in realtime runs"}, None
    log = run_dir / "bus.log"
    wall = data.truth.get("wall_time_s")
    if not log.is_file() or wall is None or not wall.size:
        return {"evaluated": False, "reason": "no bus log or no plant truth"}, Criterion(
            "bus_timing", "the scenario's [timing] limits on the bus log", None, 0, False,
            note="no bus log or no plant truth to judge")
    limits = limits_from_dict(scen.timing, f"{scen.source}: [timing]")
    if not limits.latency and system is not None:
        limits = dataclasses.replace(limits, latency=(
            LatencyLimits(request=system.row_message, response=system.command_message),))
    period = ctx.dt_s / ctx.pace
    spec = build_spec(codec.db, limits, time_scale=ctx.pace,
                      dbc_name=codec.path.name if codec.path is not None else "",
                      start_s=float(wall[0]), end_s=float(wall[-1]) + period)
    frames = bus_frames(run_dir)
    try:
        result = analyse_timing(frames, spec)
    finally:
        frames.close()
    if plots:
        write_outputs(result, run_dir)
    else:
        write_json(result, run_dir / "timing.json")
    failed = list(result.failed)
    checks = len(result.checks)
    names = ", ".join(f"{c.subject} {c.quantity}" for c in failed[:6])
    part = {
        "evaluated": True,
        "passed": result.passed,
        "limits_checked": checks,
        "failed": [{"subject": c.subject, "quantity": c.quantity, "value": c.value,
                    "limit": c.limit, "unit": c.unit} for c in failed],
        "report": "timing.json",
        "timestamps": timestamp_source(ctx.bus),
        "pace": ctx.pace,
        "latency": _latency_parts(result, ctx.pace),
        "frames": _frame_parts(result),
        "bus_load": {"max": result.bus.max_load, "mean": result.bus.mean_load,
                     "limit": (spec.load_max * ctx.pace if spec.load_max is not None
                               else None)},
    }
    crit = Criterion(
        "bus_timing",
        f"limits of [timing] broken on the bus log (of {checks})" + (f": {names}" if names
                                                                      else ""),
        len(failed), 0, not failed)
    return part, crit


def finite_or_none(x: float) -> float | None:
    """``x`` when finite, else None (strict JSON has no NaN)."""
    return x if math.isfinite(x) else None

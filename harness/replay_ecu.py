"""ECU replay: the frames the ECU received drive a fresh ECU in process; its outputs are compared.

``steer-sil replay-ecu RUN_DIR|LOG`` (:mod:`~steer_sil.harness.commands.replay_ecu`).
A fresh ECU (:class:`~steer_sil.ecu.process.EcuCore` around
:func:`~steer_sil.ecu.process.make_ecu`: the scenario's ECU, or another calibration
or class for a what-if) is fed the recorded input frames in the recorded order at
the recorded cycle times, without a bus and as fast as the CPU allows; each output
frame is paired with the recorded one of the same cycle and compared signal by
signal (:mod:`~steer_sil.harness.compare`).

Lockstep recordings
-------------------
The lockstep ECU's feeding is reproduced exactly
(:mod:`~steer_sil.harness.lockstep`, :func:`~steer_sil.harness.recording.lockstep_ticks`):
the frames of the segment closed by ``SIL_Tick(k)`` are fed at ``t = k·dt`` in their
order, a control cycle runs at each ``SIL_Tick`` with the ``ANSWER`` flag, and the
outputs due are :meth:`EcuCore.due_at_tick`. Nothing depends on wall time, so an
unchanged ECU replays **bit-exact** (every payload byte, CRC and counter included).

Realtime recordings
-------------------
The realtime ECU runs its own schedule ``t = n·T`` (``T`` its period); each cycle
takes the frames received since the previous one, stamped with their arrival time
on its clock, and sends the outputs due. The log shows its cycles as its output
frames, so the replay:

* finds the cycles: consecutive ECU frames (no input between them, no message
  twice, within half a period) are one cycle; its index ``n`` counts the periods
  between them (pace included), and the outputs due are the messages the recorded
  cycle sent (outputs the recording never has follow the ECU's own schedule);
* estimates the ECU's clock origin as the earliest ``stamp - n·T/pace`` of its
  cycles, and stamps each input ``min(t, (stamp - origin)·pace)`` as the ECU does;
* feeds the inputs logged before a cycle's frames to that cycle, in log order.

Where the inputs decide the outputs, this is bit-exact. What is not in the log is
the instant the ECU read its queue: an input logged after the cycle's deadline but
before its frames may have been read in this cycle or the next one. For such
*ambiguous* cycles the replay (with the recording's own ECU) tries the assignments
that are physically possible (the last datagrams deferred to the next cycle) and
keeps the one that reproduces the recorded frames; the count of cycles so resolved
is reported, and a what-if replay uses the assignment so found. The arrival stamps
themselves are known only to about the transport latency: two more passes stamp
every input at its cycle's time and one period earlier (the bounds of what the ECU
can have seen); every output signal that changes between these passes **depends on
wall timing** and is named in the verdict (reason ``"arrival stamps"``), as are the
signals that differ at a resolved cycle (reason ``"cycle vs input arrival"``). A
recorded value of such a signal is within tolerance when it lies within the
envelope of the passes (widened by the tolerance).

Inputs from other tools
-----------------------
Any log :func:`~steer_sil.harness.logtools.read_log` reads: a ``candump -l`` of a
lockstep run (epoch time stamps, arrival order, repeats: cut by the SIL frames) or
of a realtime run (no SIL frames but the final stop) is handled like the
recorder's ``bus.log``.
"""

from __future__ import annotations

import copy
import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from steer_sil.ecu.process import EcuCore, load_ecu_class, make_ecu
from steer_sil.harness.compare import (
    Comparator,
    Comparison,
    Tolerances,
    pair_by_message,
    plot_divergence,
)
from steer_sil.harness.lockstep import TICK_ANSWER
from steer_sil.harness.logtools import write_strict_json
from steer_sil.harness.node import Mode
from steer_sil.harness.recording import Recording, RecordingError, load_recording, lockstep_ticks
from steer_sil.harness.scenario import Scenario

__all__ = [
    "EcuReplayResult",
    "TimingReport",
    "replay_ecu",
    "write_verdict",
]

REASON_STAMPS = "arrival stamps"
REASON_CYCLE = "cycle vs input arrival"

_GROUP_GAP = 0.5  # frames of one cycle lie within this many periods (wall, pace included)
_DEADLINE_SLACK = 0.05  # inputs this many periods before a cycle's deadline may be late


@dataclass
class TimingReport:
    """What a realtime replay found out about wall timing (lockstep: nothing depends on it).

    Attributes
    ----------
    dependent : dict
        Signal (``MESSAGE.SIGNAL``) → reasons it depends on wall timing.
    cycles : int
        ECU cycles replayed.
    ambiguous_cycles : int
        Cycles with inputs logged between their deadline and their frames.
    resolved_cycles : int
        Of those, cycles whose recorded frames needed an input deferred to the next cycle.
    unresolved_cycles : int
        Ambiguous cycles whose recorded frames no assignment reproduced.
    clock_origin_lag_s : float or None
        First cycle's frames after the estimated clock origin, s (wall).
    note : str
    """

    dependent: dict[str, list[str]] = field(default_factory=dict)
    cycles: int = 0
    ambiguous_cycles: int = 0
    resolved_cycles: int = 0
    unresolved_cycles: int = 0
    clock_origin_lag_s: float | None = None
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"dependent_signals": {k: v for k, v in sorted(self.dependent.items())},
                "cycles": self.cycles, "ambiguous_cycles": self.ambiguous_cycles,
                "resolved_cycles": self.resolved_cycles,
                "unresolved_cycles": self.unresolved_cycles,
                "clock_origin_lag_s": self.clock_origin_lag_s, "note": self.note}


@dataclass
class EcuReplayResult:
    """The outcome of :func:`replay_ecu`.

    Attributes
    ----------
    comparison : Comparison
    recording : Recording
    ecu : dict
        The replayed ECU: class, calibration, and whether it is a what-if.
    timing : TimingReport
    cycles : int
    frames_fed : int
    wall_time_s : float
    """

    comparison: Comparison
    recording: Recording
    ecu: dict[str, Any]
    timing: TimingReport
    cycles: int
    frames_fed: int
    wall_time_s: float
    tolerances: Tolerances

    @property
    def status(self) -> int:
        """Exit status: 0 same within tolerance, 1 different."""
        return 0 if self.comparison.same else 1

    def verdict(self, plot: str | None = None) -> dict[str, Any]:
        """The strict-JSON verdict."""
        c = self.comparison
        return {
            "tool": "replay-ecu",
            "verdict": "same" if c.same else "different",
            "exit_status": self.status,
            **c.to_dict(),
            "recording": self.recording.describe(),
            "ecu": self.ecu,
            "replay": {"cycles": self.cycles, "frames_fed": self.frames_fed,
                       "wall_time_s": self.wall_time_s,
                       "tolerances": {"source": self.tolerances.source,
                                      "lsb": self.tolerances.lsb}},
            "timing": self.timing.to_dict(),
            "plot": plot,
        }

    def summary_line(self) -> str:
        """One line for the terminal."""
        c = self.comparison
        mode = self.recording.mode.value
        if c.same:
            exact = "bit-exact" if c.bit_exact else f"{c.differences} difference(s) within " \
                "tolerance"
            return (f"same: {c.frames.paired} frame pairs over {self.cycles} cycles "
                    f"({mode}), {exact}")
        assert c.first is not None
        return (f"different: {len(c.diverging())} signal(s) out of tolerance; first "
                f"divergence {c.first.describe()}")


# --------------------------------------------------------------------------- the ECU


def _ecu_for(
    rec: Recording, scen: Scenario, ecu_class: type | None, dt_s: float,
) -> EcuCore:
    return EcuCore(make_ecu(rec.system, scen, rec.codec, ecu_class), rec.codec, dt_s)


def _describe_ecu(core: EcuCore, scen: Scenario, rec: Recording, tag: str | None
                  ) -> dict[str, Any]:
    a = type(core.adapter)
    cal = scen.ecu.calibration or rec.system.default_calibration
    return {"class": f"{a.__module__}:{a.__qualname__}", "calibration": cal,
            "what_if": tag is not None, "what_if_tag": tag,
            "recorded_calibration": rec.scenario.ecu.calibration
            or rec.system.default_calibration,
            "recorded_class": rec.scenario.ecu.class_path or "system"}


def _snapshot(core: EcuCore) -> EcuCore:
    """A deep copy of the ECU's state (the codec is shared, not copied)."""
    memo: dict[int, Any] = {id(core.codec): core.codec}
    return copy.deepcopy(core, memo)


def _same_bytes(recorded: Sequence[can.Message], replayed: Sequence[can.Message],
                name_of: Callable[[can.Message], str]) -> bool:
    for _, r, p in pair_by_message(recorded, replayed, name_of):
        if r is None or p is None or bytes(r.data) != bytes(p.data):
            return False
    return True


# --------------------------------------------------------------------------- lockstep


def _replay_lockstep(
    rec: Recording, core: EcuCore, comp: Comparator,
) -> tuple[int, int]:
    dt = rec.dt_s
    t0 = rec.t0
    cycles = 0
    for tick in lockstep_ticks(rec):
        t = tick.k * dt
        for _, m in tick.plant:
            core.feed(m, t)
        recorded = [m for _, m in tick.ecu or []]
        index = {id(m): i for i, m in tick.ecu or []}
        if tick.flags & TICK_ANSWER:
            out = core.cycle(t, core.due_at_tick(tick.k))
            cycles += 1
        else:
            out = []
        for name, r, p in pair_by_message(recorded, out, rec.name_of):
            i = index.get(id(r), tick.tick_index) if r is not None else tick.tick_index
            comp.frame(t, name, r, p, {"tick": tick.k, "log_index": i,
                                       "log_time_s": _log_time(rec, i, t0)})
    return cycles, core.frames_fed


def _log_time(rec: Recording, i: int, t0: float) -> float | None:
    if 0 <= i < len(rec.frames):
        return float(rec.frames[i].timestamp) - t0
    return None


# --------------------------------------------------------------------------- realtime


@dataclass
class _Cycle:
    n: int
    t: float
    deadline: float  # estimated wall time of the cycle's deadline
    outputs: list[tuple[int, can.Message]]
    inputs: list[tuple[int, can.Message]]


def _realtime_cycles(rec: Recording, period: float) -> tuple[list[_Cycle], float]:
    """The ECU's cycles as the log shows them, and the estimated clock origin (wall s)."""
    sil = {rec.codec.frame_id(n) for n in rec.codec.message_names if n.startswith("SIL_")}
    wall_period = period / rec.pace
    groups: list[tuple[list[tuple[int, can.Message]], list[tuple[int, can.Message]]]] = []
    pending: list[tuple[int, can.Message]] = []
    cur: list[tuple[int, can.Message]] | None = None
    for i, m in enumerate(rec.frames):
        aid = -1 if m.is_extended_id else m.arbitration_id
        if aid in sil:
            continue
        if aid in rec.ecu_ids:
            if cur is not None and not pending \
                    and all(x.arbitration_id != aid for _, x in cur) \
                    and float(m.timestamp) - float(cur[0][1].timestamp) \
                    < _GROUP_GAP * wall_period:
                cur.append((i, m))
                continue
            cur = [(i, m)]
            groups.append((cur, pending))
            pending = []
        else:
            pending.append((i, m))
    if not groups:
        names = ", ".join(sorted(rec.name_of(can.Message(arbitration_id=a,
                                                         is_extended_id=False))
                                 for a in rec.ecu_ids))
        raise RecordingError(f"{str(rec.log)!r} has no frame the ECU sent ({names}): "
                             "nothing to compare the replay with")
    ns = [0]
    for (a, _), (b, _) in itertools.pairwise(groups):
        step = (float(b[0][1].timestamp) - float(a[0][1].timestamp)) / wall_period
        ns.append(ns[-1] + max(1, round(step)))
    origin = min(float(g[0][1].timestamp) - n * wall_period for (g, _), n in zip(groups, ns))
    cycles = [_Cycle(n, n * period, origin + n * wall_period, outs, ins)
              for (outs, ins), n in zip(groups, ns)]
    if pending:
        rec.notes.append(f"{len(pending)} input frame(s) after the ECU's last cycle not "
                         "replayed")
    return cycles, origin


def _batches(frames: list[tuple[int, can.Message]]) -> list[int]:
    """Sizes of the trailing datagram batches (frames with one time stamp), last first."""
    sizes: list[int] = []
    j = len(frames)
    while j > 0:
        stamp = frames[j - 1][1].timestamp
        i = j
        while i > 0 and frames[i - 1][1].timestamp == stamp:
            i -= 1
        sizes.append(j - i)
        j = i
    return sizes


Stamp = Callable[[float, float, float], float]
"""``stamp(wall_stamp, t_cycle, period)`` → the arrival time fed with a frame."""


def _due(core: EcuCore, t: float, recorded: Sequence[str], recorded_ever: set[str]) -> list[str]:
    """Outputs due: as the recorded cycle sent them; those never recorded by the ECU's clock."""
    own = set(core.schedule.due_on_clock(t))
    return [n for n in core.adapter.outputs
            if (n in recorded if n in recorded_ever else n in own)]


def _run_realtime(
    rec: Recording, make: Callable[[], EcuCore], cycles: list[_Cycle], stamp: Stamp,
    *, resolve: bool = False, timing: TimingReport | None = None,
) -> tuple[list[list[can.Message]], list[list[tuple[int, can.Message]]], EcuCore, set[str]]:
    """One pass over the cycles: outputs per cycle, inputs fed per cycle, the core.

    With ``resolve``, ambiguous cycles try the later assignments (see the module
    docstring); returns also the signals that differed at a resolved cycle.
    """
    core = make()
    period = core.period_s
    recorded_ever = {rec.name_of(m) for c in cycles for _, m in c.outputs}
    outputs: list[list[can.Message]] = []
    fed: list[list[tuple[int, can.Message]]] = []
    carry: list[tuple[int, can.Message]] = []
    changed: set[str] = set()
    slack = _DEADLINE_SLACK * period / rec.pace

    def run(c: EcuCore, cyc: _Cycle, inputs: list[tuple[int, can.Message]]) -> list[can.Message]:
        for _, m in inputs:
            c.feed(m, stamp(float(m.timestamp), cyc.t, period))
        rec_names = [rec.name_of(m) for _, m in cyc.outputs]
        return c.cycle(cyc.t, _due(c, cyc.t, rec_names, recorded_ever))

    for cyc in cycles:
        inputs = carry + cyc.inputs
        carry = []
        recorded = [m for _, m in cyc.outputs]
        n_amb = _late_suffix(cyc.inputs, cyc.deadline - slack)
        if not resolve or n_amb == 0:
            out = run(core, cyc, inputs)
            outputs.append(out)
            fed.append(inputs)
            continue
        assert timing is not None
        timing.ambiguous_cycles += 1
        before = _snapshot(core)
        out = run(core, cyc, inputs)
        if _same_bytes(recorded, out, rec.name_of):
            outputs.append(out)
            fed.append(inputs)
            continue
        chosen: tuple[EcuCore, list[can.Message], int] | None = None
        deferred = 0
        for size in _batches(inputs[len(inputs) - n_amb:]):
            deferred += size
            trial = _snapshot(before)
            out2 = run(trial, cyc, inputs[:len(inputs) - deferred])
            if _same_bytes(recorded, out2, rec.name_of):
                chosen = (trial, out2, deferred)
                break
        if chosen is None:
            timing.unresolved_cycles += 1
            outputs.append(out)
            fed.append(inputs)
            continue
        timing.resolved_cycles += 1
        for name, a, b in pair_by_message(out, chosen[1], rec.name_of):
            if a is None or b is None:
                continue
            mc = rec.codec.matrix.lookup(a)
            if mc is None:
                continue
            va, vb = mc.decode(bytes(a.data)), mc.decode(bytes(b.data))
            crc = mc.e2e.crc_signal if mc.e2e is not None else None
            changed.update(f"{name}.{s}" for s in va if s != crc and va[s] != vb.get(s))
        core = chosen[0]
        outputs.append(chosen[1])
        fed.append(inputs[:len(inputs) - chosen[2]])
        carry = inputs[len(inputs) - chosen[2]:]
    return outputs, fed, core, changed


def _replay_realtime(
    rec: Recording, make_recorded: Callable[[], EcuCore], make_replayed: Callable[[], EcuCore],
    what_if: bool, comp: Comparator, timing: TimingReport, *, resolve: bool = True,
) -> tuple[int, int]:
    probe = make_replayed()
    period = probe.period_s
    cycles, origin = _realtime_cycles(rec, period)
    pace = rec.pace
    timing.cycles = len(cycles)
    timing.clock_origin_lag_s = float(cycles[0].outputs[0][1].timestamp) - cycles[0].deadline

    def nominal(ts: float, t: float, period: float) -> float:
        return min(t, (ts - origin) * pace)

    def late(ts: float, t: float, period: float) -> float:
        return t

    def early(ts: float, t: float, period: float) -> float:
        return t - period

    outs, fed, core, changed = _run_realtime(rec, make_recorded, cycles, nominal,
                                             resolve=resolve, timing=timing)
    plan = [_Cycle(c.n, c.t, c.deadline, c.outputs, f) for c, f in zip(cycles, fed)]
    if what_if:
        outs, _, core, _ = _run_realtime(rec, make_replayed, plan, nominal)
    variants = [_run_realtime(rec, make_replayed, plan, s)[0] for s in (late, early)]
    deferred = _run_realtime(rec, make_replayed, _deferred_plan(plan, rec, period), nominal)[0]
    t0 = rec.t0
    stamp_dep: set[str] = set()
    cycle_dep: set[str] = set(changed)
    for ci, cyc in enumerate(plan):
        recorded = [m for _, m in cyc.outputs]
        index = {id(m): i for i, m in cyc.outputs}
        alts = [pair_by_message(recorded, v[ci], rec.name_of) for v in (*variants, deferred)]
        for j, (name, r, p) in enumerate(pair_by_message(recorded, outs[ci], rec.name_of)):
            i = index.get(id(r), -1) if r is not None else (
                cyc.outputs[0][0] if cyc.outputs else -1)
            alternatives = [a[j][2] if j < len(a) and a[j][0] == name else None for a in alts]
            if p is not None:
                stamp_dep.update(_changed_signals(rec, p, alternatives[:2]))
                cycle_dep.update(_changed_signals(rec, p, alternatives[2:]))
            comp.frame(cyc.t, name, r, p,
                       {"cycle": cyc.n, "log_index": i, "log_time_s": _log_time(rec, i, t0)},
                       alternatives=alternatives)
    for name in sorted(cycle_dep):
        timing.dependent.setdefault(name, []).append(REASON_CYCLE)
    for name in sorted(stamp_dep):
        timing.dependent.setdefault(name, []).append(REASON_STAMPS)
    timing.note = (
        "realtime: inputs fed in log order to the cycle whose frames follow them; "
        f"{timing.ambiguous_cycles} cycle(s) had inputs between their deadline and their "
        f"frames, {timing.resolved_cycles} needed one deferred to the next cycle, "
        f"{timing.unresolved_cycles} matched no assignment")
    return len(cycles), core.frames_fed


def _deferred_plan(plan: list[_Cycle], rec: Recording, period: float) -> list[_Cycle]:
    """The plan with every input logged after its cycle's deadline read one cycle later."""
    slack = _DEADLINE_SLACK * period / rec.pace
    out: list[_Cycle] = []
    carry: list[tuple[int, can.Message]] = []
    for c in plan:
        cut = len(c.inputs) - _late_suffix(c.inputs, c.deadline - slack)
        out.append(_Cycle(c.n, c.t, c.deadline, c.outputs, carry + c.inputs[:cut]))
        carry = c.inputs[cut:]
    return out


def _late_suffix(inputs: Sequence[tuple[int, can.Message]], after: float) -> int:
    """How many of the last inputs were logged at or after ``after`` (wall s)."""
    n = 0
    for _, m in reversed(inputs):
        if float(m.timestamp) < after:
            break
        n += 1
    return n


def _changed_signals(
    rec: Recording, ref: can.Message, others: Sequence[can.Message | None],
) -> set[str]:
    mc = rec.codec.matrix.lookup(ref)
    if mc is None:
        return set()
    base = mc.decode(bytes(ref.data))
    crc = mc.e2e.crc_signal if mc.e2e is not None else None
    out: set[str] = set()
    for o in others:
        if o is None or bytes(o.data) == bytes(ref.data):
            continue
        v = mc.decode(bytes(o.data))
        out.update(f"{mc.name}.{s}" for s in base if s != crc and base[s] != v.get(s))
    return out


# --------------------------------------------------------------------------- entry


def replay_ecu(
    source: str | Path | Recording,
    *,
    scenario: str | Path | Scenario | None = None,
    calibration: str | None = None,
    ecu_class: str | type | None = None,
    tolerances: Tolerances | None = None,
    dt_s: float | None = None,
    resolve: bool = True,
) -> EcuReplayResult:
    """Replay a recording into a fresh ECU in process and compare its outputs.

    Parameters
    ----------
    source
        A run folder, a log, or a loaded :class:`Recording`.
    scenario
        The scenario that ran (needed for a bare log; replaces a run folder's).
    calibration
        What-if: another calibration (bundled name or path) for the replayed ECU.
    ecu_class
        What-if: another ECU class (``"package.module:ClassName"`` or the class).
    tolerances
        Per-signal tolerances (default: one LSB of the DBC scale).
    dt_s
        Base tick of the plant, s (default: the recording's).
    resolve
        Realtime: resolve ambiguous cycles against the recorded frames.

    Raises
    ------
    RecordingError, ToleranceError, ScenarioError, CalibrationError, EcuConfigError,
    FileNotFoundError
        One line each (the CLI exits with status 2).
    """
    started = time.perf_counter()
    rec = source if isinstance(source, Recording) else load_recording(
        source, scenario=scenario, dt_s=dt_s)
    if calibration is not None and ecu_class is not None:
        raise RecordingError("a what-if takes another calibration or another ECU class, "
                             "not both")
    tol = tolerances or Tolerances()
    comp = Comparator(rec.codec.matrix, tol, rec.wrapped())
    tol.check_names(signals=comp.signal_names(), what=rec.codec.matrix.source)
    recorded_scen = rec.scenario
    scen = recorded_scen
    if calibration is not None:
        scen = recorded_scen.with_values({"ecu.calibration": calibration})
    cls = load_ecu_class(ecu_class) if isinstance(ecu_class, str) else ecu_class
    what_if = calibration is not None or cls is not None
    tag = Path(calibration).stem if calibration is not None else (
        cls.__name__ if cls is not None else None)
    dt = rec.dt_s

    def make_replayed() -> EcuCore:
        return _ecu_for(rec, scen, cls, dt)

    def make_recorded() -> EcuCore:
        return _ecu_for(rec, recorded_scen, None, dt)

    probe = make_replayed()
    timing = TimingReport()
    if rec.mode is Mode.LOCKSTEP:
        timing.note = "lockstep: simulated time; nothing depends on wall timing"
        cycles, fed = _replay_lockstep(rec, probe, comp)
    else:
        cycles, fed = _replay_realtime(rec, make_recorded, make_replayed, what_if, comp,
                                       timing, resolve=resolve)
    comparison = comp.result()
    for name in timing.dependent:
        if name in comparison.signals:
            comparison.signals[name].timing_dependent = True
    return EcuReplayResult(
        comparison=comparison, recording=rec, ecu=_describe_ecu(probe, scen, rec, tag),
        timing=timing, cycles=cycles, frames_fed=fed,
        wall_time_s=time.perf_counter() - started, tolerances=tol)


def default_out_dir(result: EcuReplayResult | Any, tool: str = "replay-ecu") -> Path:
    """``<run folder or the log's folder>/<tool>[-<what-if>]``."""
    rec = result.recording
    base = rec.run_dir if rec.run_dir is not None else rec.log.parent
    tag = result.ecu.get("what_if_tag") if isinstance(getattr(result, "ecu", None), dict) \
        else None
    return base / (f"{tool}-{tag}" if tag else tool)


def write_verdict(result: EcuReplayResult, out_dir: Path) -> dict[str, Path]:
    """Write ``verdict.json`` and, when signals diverge, ``divergence.png``; their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    png = out_dir / "divergence.png"
    rec = result.recording
    drawn = plot_divergence(
        png, result.comparison,
        f"replay-ecu {rec.scenario.name} ({rec.mode.value}), ECU "
        f"{result.ecu['class'].rpartition(':')[2]} / {result.ecu['calibration']}: "
        f"{'same' if result.comparison.same else 'different'}")
    if drawn:
        paths["plot"] = png
    elif png.exists():
        png.unlink()
    verdict = result.verdict(png.name if drawn else None)
    write_strict_json(out_dir / "verdict.json", verdict)
    paths["verdict"] = out_dir / "verdict.json"
    return paths


__all__ += ["default_out_dir"]

"""Replaying a realtime ECU log: the cycles it read, found again from the arrival stamps."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from steer_sil.harness.nodes.ecu import EcuCore
from steer_sil.harness.replay.compare import (
    Comparator,
    pair_by_message,
)
from steer_sil.harness.replay.ecu_common import (
    _BACKTRACK_BUDGET,
    _BACKTRACK_CYCLES,
    _BACKTRACK_PER_CYCLE,
    _CHECKPOINT_CYCLES,
    _DEADLINE_SLACK_S,
    _GROUP_GAP,
    _READ_DELAY_S,
    _WIDE_WINDOW,
    REASON_CYCLE,
    REASON_STAMPS,
    TimingReport,
    _log_time,
    _same_bytes,
    _snapshot,
)
from steer_sil.harness.replay.recording import (
    Recording,
    RecordingError,
)

__all__: list[str] = []


# --------------------------------------------------------------------------- realtime


@dataclass
class _Cycle:
    n: int  # the ECU's tick index (its time is n·T)
    t: float
    read: float  # estimated wall time the ECU read its receive queue (its deadline), s
    outputs: list[tuple[int, can.Message]]
    logged: list[tuple[int, can.Message]]  # inputs logged after the previous cycle's frames


Inputs = list[tuple[int, can.Message]]


def _realtime_cycles(rec: Recording, period: float) -> tuple[list[_Cycle], float]:
    """The ECU's cycles as the log shows them, and the estimated clock origin (wall s).

    The cycle indices follow the ECU's scheduler
    (:class:`~steer_sil.harness.nodes.clock.RealtimeScheduler`): after a cycle that ended
    before the next deadline the ECU wakes at that deadline; after one that ended
    later (an overrun) it skips every passed deadline and wakes at the next one.
    """
    sil = {rec.codec.frame_id(n) for n in rec.codec.message_names if n.startswith("SIL_")}
    wall_period = period / rec.pace
    groups: list[tuple[Inputs, Inputs]] = []
    pending: Inputs = []
    cur: Inputs | None = None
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
    if pending:
        rec.notes.append(f"{len(pending)} input frame(s) after the ECU's last cycle not "
                         "replayed")
    first = [float(g[0][1].timestamp) for g, _ in groups]
    last = [float(g[-1][1].timestamp) for g, _ in groups]
    ns = [0]
    for a, b in itertools.pairwise(first):
        ns.append(ns[-1] + max(1, round((b - a) / wall_period)))
    origin = min(f - n * wall_period for f, n in zip(first, ns))
    for _ in range(3):
        model = [0]
        for i in range(1, len(groups)):
            k = model[-1] + 1
            if last[i - 1] > origin + k * wall_period:  # overrun: passed deadlines skipped
                k = max(k + 1, math.floor((last[i - 1] - origin) / wall_period) + 1)
                while origin + k * wall_period <= last[i - 1]:
                    k += 1
            model.append(k)
        new_origin = min(f - n * wall_period for f, n in zip(first, model))
        ns = model
        if new_origin == origin:
            break
        origin = new_origin
    cycles = [_Cycle(n, n * period, origin + n * wall_period, outs, ins)
              for (outs, ins), n in zip(groups, ns)]
    return cycles, origin


def _batch_cuts(frames: Inputs, lo: int) -> list[int]:
    """Cut positions between datagram batches (frames of one stamp) from index ``lo`` on."""
    cuts = [len(frames)]
    for i in range(len(frames) - 1, lo - 1, -1):
        if i == 0 or frames[i - 1][1].timestamp != frames[i][1].timestamp or i == lo:
            cuts.append(i)
    return sorted(set(cuts))


def _candidates(pending: Inputs, read: float, slack: float) -> list[int]:
    """Where the ECU's read can have cut the pending inputs, the likeliest first.

    ``pending[:c]`` is fed to the cycle, ``pending[c:]`` to the next one. The
    likeliest cut is at the estimated read time; the others lie between the read
    time minus ``slack`` and the cycle's frames (a late wake-up reads more).
    """
    nominal = len(pending)
    for i, (_, m) in enumerate(pending):
        if float(m.timestamp) >= read + _READ_DELAY_S:
            nominal = i
            break
    lo = nominal
    while lo > 0 and float(pending[lo - 1][1].timestamp) >= read - slack:
        lo -= 1
    cuts = _batch_cuts(pending, lo) if lo < len(pending) else [len(pending)]
    if nominal not in cuts:
        cuts.append(nominal)
    return sorted(set(cuts), key=lambda c: (abs(c - nominal), c))


def _due(core: EcuCore, t: float, recorded: Sequence[str], recorded_ever: set[str]) -> list[str]:
    """Outputs due: as the recorded cycle sent them; those never recorded by the ECU's clock."""
    own = set(core.schedule.due_on_clock(t))
    return [n for n in core.adapter.outputs
            if (n in recorded if n in recorded_ever else n in own)]


Stamp = Callable[[float, float, float], float]
"""``stamp(wall_stamp, t_cycle, period)`` → the arrival time fed with a frame."""


class _Pass:
    """One pass of a fresh ECU over the cycles."""

    def __init__(self, rec: Recording, make: Callable[[], EcuCore], cycles: list[_Cycle],
                 stamp: Stamp) -> None:
        self.rec = rec
        self.core = make()
        self.cycles = cycles
        self.stamp = stamp
        self.recorded_ever = {rec.name_of(m) for c in cycles for _, m in c.outputs}

    def run(self, core: EcuCore, cyc: _Cycle, inputs: Inputs) -> list[can.Message]:
        period = core.period_s
        for _, m in inputs:
            core.feed(m, self.stamp(float(m.timestamp), cyc.t, period))
        names = [self.rec.name_of(m) for _, m in cyc.outputs]
        return core.cycle(cyc.t, _due(core, cyc.t, names, self.recorded_ever))

    def planned(self, plan: list[Inputs]) -> list[list[can.Message]]:
        """Outputs per cycle with the inputs of ``plan``."""
        return [self.run(self.core, c, p) for c, p in zip(self.cycles, plan)]


def _fixed_plan(cycles: list[_Cycle], rule: str, slack: float) -> list[Inputs]:
    """Inputs per cycle by one rule: ``"read"`` (cut at the estimated read time),
    ``"log"`` (everything logged before the cycle's frames) or ``"window"`` (everything
    logged from the read time minus ``slack`` on goes to the next cycle)."""
    plan: list[Inputs] = []
    carry: Inputs = []
    for c in cycles:
        pending = carry + c.logged
        cuts = _candidates(pending, c.read, slack)
        cut = {"read": cuts[0], "log": len(pending), "window": min(cuts)}[rule]
        plan.append(pending[:cut])
        carry = pending[cut:]
    return plan


@dataclass
class _Decision:
    """An ambiguous cycle on the resolution path: where to come back to."""

    i: int
    cuts: list[int]
    alts: list[int]  # the other cuts (indices) that reproduce its frames, to try next
    first: list[can.Message] | None  # the frames of the likeliest cut


def _resolve(
    rec: Recording, make: Callable[[], EcuCore], cycles: list[_Cycle], stamp: Stamp,
    timing: TimingReport, slack: float, wide: float,
) -> tuple[list[Inputs], set[str]]:
    """The inputs per cycle that reproduce the recorded frames (see the module docstring),
    and the signals that differed where the likeliest assignment did not.

    A depth-first search over the ambiguous cycles. Each cycle takes the likeliest of
    its cuts (read time ± ``slack``) that reproduces its recorded frames; when none
    does, the cuts of a ``wide`` window (a late wake-up, a socket served late, a
    receive clock slewed against the ECU's) are tried; when none of those does
    either (two cuts of an earlier cycle may give the same frames but another
    internal state), the search goes back to the latest ambiguous cycle (at most
    :data:`_BACKTRACK_CYCLES` back) with a cut not yet tried. Where no path
    reproduces a cycle, its likeliest cut is kept and the cycle counts as unresolved.
    States are kept at the ambiguous cycles and every :data:`_CHECKPOINT_CYCLES`
    cycles; a state between them is rebuilt by running the cycles again.
    """
    p = _Pass(rec, make, cycles, stamp)
    n = len(cycles)
    plan: list[Inputs] = [[] for _ in cycles]
    carries: list[Inputs] = [[] for _ in cycles]  # inputs carried into each cycle
    chosen = [0] * n
    firsts: dict[int, list[can.Message]] = {}
    outs: dict[int, list[can.Message]] = {}
    saved: dict[int, EcuCore] = {}  # state before cycle i (never run on: copied)
    widened: set[int] = set()
    unresolved: set[int] = set()
    tries: dict[int, int] = {}
    stack: list[_Decision] = []
    budget = _BACKTRACK_BUDGET
    core = p.core
    carry: Inputs = []
    resume: _Decision | None = None
    first: list[can.Message] | None = None
    i = 0

    def state_before(i: int) -> EcuCore:
        c = max(j for j in saved if j <= i)
        st = _snapshot(saved[c])
        for j in range(c, i):
            p.run(st, cycles[j], plan[j])
        return st

    def back(at: int) -> _Decision | None:
        nonlocal budget
        while stack and budget > 0:
            d = stack[-1]
            if at - d.i > _BACKTRACK_CYCLES:
                stack.clear()
                return None
            stack.pop()
            if d.alts:
                budget -= 1
                return d
        return None

    def attempt(before: EcuCore, cyc: _Cycle, pending: Inputs, cuts: list[int],
                order: Sequence[int], recorded: list[can.Message]
                ) -> tuple[tuple[int, EcuCore, list[can.Message]] | None, list[int]]:
        """The first of ``order`` (cut indices) that reproduces the frames, and the
        others that do too (two cuts with the same frames: a choice to revisit)."""
        nonlocal first
        taken: tuple[int, EcuCore, list[can.Message]] | None = None
        others: list[int] = []
        for ci in order:
            if taken is not None and len(others) >= 1 and len(order) > 2:
                break  # one alternative is enough to know the choice is open
            trial = _snapshot(before)
            out = p.run(trial, cyc, pending[:cuts[ci]])
            if ci == 0:
                first = out
            if _same_bytes(recorded, out, rec.name_of):
                if taken is None:
                    taken = (ci, trial, out)
                else:
                    others.append(ci)
        if taken is not None and len(order) > 2 and others:
            rest = list(order)
            others = [c for c in rest[rest.index(others[-1]):] if c != taken[0]]
        return taken, others

    while i < n:
        cyc = cycles[i]
        recorded = [m for _, m in cyc.outputs]
        if resume is not None:
            d, resume = resume, None
            carry = carries[i]
            pending = carry + cyc.logged
            cuts, order, first = d.cuts, d.alts, d.first
        else:
            carries[i] = carry
            pending = carry + cyc.logged
            cuts = _candidates(pending, cyc.read, slack)
            order, first = list(range(len(cuts))), None
        others: list[int] = []
        if i % _CHECKPOINT_CYCLES == 0 and i not in saved:
            saved[i] = _snapshot(core)
        taken: tuple[int, EcuCore, list[can.Message]] | None = None
        if len(cuts) == 1 and order == [0]:
            trial = core if i not in saved else _snapshot(saved[i])
            out = p.run(trial, cyc, pending[:cuts[0]])
            first = out
            if _same_bytes(recorded, out, rec.name_of):
                taken = (0, trial, out)
        else:
            if i not in saved:
                saved[i] = _snapshot(core)
            taken, others = attempt(saved[i], cyc, pending, cuts, order, recorded)
        if taken is None and i not in widened:
            widened.add(i)
            more = [c for c in _candidates(pending, cyc.read, wide) if c not in cuts]
            if more:
                if i not in saved:
                    saved[i] = state_before(i)
                taken, others = attempt(saved[i], cyc, pending, cuts + more,
                                        range(len(cuts), len(cuts) + len(more)), recorded)
                cuts = cuts + more
        if taken is None and i not in unresolved and tries.get(i, 0) < _BACKTRACK_PER_CYCLE:
            tries[i] = tries.get(i, 0) + 1
            d2 = back(i)
            if d2 is not None:
                for dct in (saved, firsts, outs):
                    for j in [j for j in dct if j > d2.i]:
                        del dct[j]
                widened = {j for j in widened if j <= d2.i}
                i, resume = d2.i, d2
                core = _snapshot(saved[i])
                continue
        if taken is None:  # keep the likeliest cut
            unresolved.add(i)
            stack.clear()
            base = saved[i] if i in saved else state_before(i)
            trial = _snapshot(base)
            taken = (0, trial, p.run(trial, cyc, pending[:cuts[0]]))
        ci, core, out = taken
        if len(cuts) > 1:
            if others:
                stack.append(_Decision(i, cuts, others, first))
            if first is not None:
                firsts[i] = first
        for j in [j for j in saved if j < i - 2 * _BACKTRACK_CYCLES - _CHECKPOINT_CYCLES]:
            del saved[j]  # too far back to be needed again
        chosen[i] = ci
        outs[i] = out
        plan[i] = pending[:cuts[ci]]
        carry = pending[cuts[ci]:]
        i += 1
    changed: set[str] = set()
    for i, ci in enumerate(chosen):
        if ci and i in firsts and i not in unresolved:
            timing.resolved_cycles += 1
            changed |= _differing(rec, firsts[i], outs[i])
    timing.unresolved_cycles = len(unresolved)
    timing.first_unresolved = cycles[min(unresolved)].n if unresolved else None
    timing.ambiguous_cycles = len(firsts | {i: [] for i in unresolved})
    return plan, changed


def _differing(rec: Recording, a: Sequence[can.Message], b: Sequence[can.Message]) -> set[str]:
    out: set[str] = set()
    for _, x, y in pair_by_message(a, b, rec.name_of):
        if x is not None and y is not None:
            out |= _changed_signals(rec, x, [y])
    return out


def _replay_realtime(
    rec: Recording, make_recorded: Callable[[], EcuCore], make_replayed: Callable[[], EcuCore],
    comp: Comparator, timing: TimingReport, *, resolve: bool = True,
) -> tuple[int, int]:
    period = make_replayed().period_s
    cycles, origin = _realtime_cycles(rec, period)
    pace = rec.pace
    slack = _slack(period, pace)
    timing.cycles = len(cycles)
    timing.clock_origin_lag_s = float(cycles[0].outputs[0][1].timestamp) - cycles[0].read
    timing.skipped_deadlines = sum(b.n - a.n - 1 for a, b in itertools.pairwise(cycles))

    def nominal(ts: float, t: float, period: float) -> float:
        return min(t, (ts - origin) * pace)

    def late(ts: float, t: float, period: float) -> float:
        return t

    def early(ts: float, t: float, period: float) -> float:
        return t - period

    if resolve:
        plan, changed = _resolve(rec, make_recorded, cycles, nominal, timing, slack,
                                 _WIDE_WINDOW * period / pace)
    else:
        plan, changed = _fixed_plan(cycles, "read", slack), set()
    main = _Pass(rec, make_replayed, cycles, nominal)
    outs = main.planned(plan)
    variants = [_Pass(rec, make_replayed, cycles, s).planned(plan) for s in (late, early)]
    variants += [_Pass(rec, make_replayed, cycles, nominal).planned(_fixed_plan(cycles, r, slack))
                 for r in ("log", "window")]
    t0 = rec.t0
    stamp_dep: set[str] = set()
    cycle_dep: set[str] = set(changed)
    for ci, cyc in enumerate(cycles):
        recorded = [m for _, m in cyc.outputs]
        index = {id(m): i for i, m in cyc.outputs}
        alts = [pair_by_message(recorded, v[ci], rec.name_of) for v in variants]
        for j, (name, r, p) in enumerate(pair_by_message(recorded, outs[ci], rec.name_of)):
            i = index.get(id(r), -1) if r is not None else (
                cyc.outputs[0][0] if cyc.outputs else -1)
            alternatives = [a[j][2] if j < len(a) and a[j][0] == name else None for a in alts]
            if p is not None:
                stamp_dep |= _changed_signals(rec, p, alternatives[:2])
                cycle_dep |= _changed_signals(rec, p, alternatives[2:])
            comp.frame(cyc.t, name, r, p,
                       {"cycle": cyc.n, "log_index": i, "log_time_s": _log_time(rec, i, t0)},
                       alternatives=alternatives)
    for name in sorted(cycle_dep):
        timing.dependent.setdefault(name, []).append(REASON_CYCLE)
    for name in sorted(stamp_dep):
        timing.dependent.setdefault(name, []).append(REASON_STAMPS)
    timing.note = (
        "realtime: cycles at the ECU's frames, their deadlines from its scheduler "
        f"({timing.skipped_deadlines} deadline(s) skipped after overruns); inputs cut at "
        f"each cycle's read time; {timing.ambiguous_cycles} cycle(s) had inputs near it, "
        f"{timing.resolved_cycles} needed another cut to reproduce the recorded frames, "
        f"{timing.unresolved_cycles} matched no cut")
    return len(cycles), main.core.frames_fed


def _slack(period: float, pace: float) -> float:
    return min(_DEADLINE_SLACK_S, 0.25 * period / pace)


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



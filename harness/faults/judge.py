"""Judging a run's faults: each ``[[faults]]`` entry's expected reaction, from ``bus.log``.

For every fault of the scenario the run gets one criterion ``fault_<i>`` and one
entry of ``summary["faults"]`` (``kind``, ``target``, ``detected``,
``detection_latency_cycles``, ``recovered``, ``safe_state``: the shape
:func:`steer_sil.harness.campaign.faults.run_fault_figures` reads, plus the times
behind them). A run without faults gets ``summary["false_positive"]``: whether
the ECU raised a DTC or entered a safe state all the same.

Everything is measured on the decoded frames of the run's bus log (the DTC
word and the state the ECU sends, :class:`~steer_sil.harness.faults.inject.Diagnosis`),
from the **first affected frame** (what the fault injector reports: the first
frame it dropped, edited, delayed or added):

* **detected**: a DTC frame at or after it shows the expected bit;
  ``detection_latency_cycles`` = ⌈(t_DTC − t_first) / cycle⌉ with the cycle of
  the target message or of the DTC frame, the longer (a DTC word sent every
  10 ms cannot show a 1 ms latency);
* **safe state**: a state frame at or after it in one of the system's safe
  states (for a killed ECU: the plant's actuator switched off);
* **recovered** (faults that end before the run does and did not lead to a DTC
  latched for the drive, e.g. a delayed rotor speed caught by the rotor
  plausibility): the bit clears after the window and the ECU is back in a run state
  (a system without run states: the bit clearing is the recovery); with
  ``recover_after_frames = M`` the clearing must come with the M-th good frame
  (two cycles of slack either way, plus the DTC frame's cycle; realtime two more).

Realtime logs carry receive time stamps: they are mapped onto the plant's
simulated time (:meth:`~steer_sil.harness.run.analysis.RunData.sim_time`).
"""

from __future__ import annotations

import math
import signal as _signal
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from steer_sil.harness.faults.inject import (
    ECU_TARGET,
    RECORDER_TARGET,
    Diagnosis,
    default_dtc,
    diagnosis_of,
    fault_cycle_s,
)
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.scenario.model import FaultSpec, Scenario
from steer_sil.harness.systems.base import Criterion

if TYPE_CHECKING:
    from steer_sil.harness.can.codec import Codec
    from steer_sil.harness.run.analysis import RunContext, RunData
    from steer_sil.harness.systems.base import System

__all__ = ["FaultJudgement", "judge_faults"]

Array = Any


@dataclass
class FaultJudgement:
    """The fault figures of a run: summary entries, criteria, the clean run's flag."""

    entries: list[dict[str, Any]] = field(default_factory=list)
    criteria: list[Criterion] = field(default_factory=list)
    false_positive: bool | None = None


def _series(data: RunData, message: str, signal: str, ctx: RunContext) -> tuple[Array, Array]:
    t, v = data.signal(message, signal)
    if ctx.mode is Mode.REALTIME and t.size:
        t = data.sim_time(t)
    return np.asarray(t, float), np.asarray(v, float)


def _first(t: Array, mask: Array, after: float) -> float | None:
    idx = np.nonzero(mask & (t >= after - 1e-9))[0]
    return float(t[idx[0]]) if idx.size else None


def _cycles(dt: float, unit: float) -> int:
    return max(0, math.ceil(round(dt / unit, 6) - 1e-9))


def _report(nodes: Mapping[str, Any], index: int) -> dict[str, Any] | None:
    for node in ("plant", "ecu"):
        for r in (nodes.get(node) or {}).get("faults") or []:
            if isinstance(r, Mapping) and r.get("index") == index:
                return dict(r)
    return None


def _end_text(nodes: Mapping[str, Any], codes: Mapping[str, int],
              criteria: Sequence[Mapping[str, Any]]) -> str:
    parts = [str((nodes.get("plant") or {}).get("end_reason", ""))]
    for name, rc in codes.items():
        text = f"{name} exit status {rc}"
        if rc < 0:
            try:
                text += f" ({_signal.Signals(-rc).name})"
            except ValueError:
                pass
        parts.append(text)
    parts += [str(c.get("name")) for c in criteria if not c.get("passed")]
    return "; ".join(parts)


def judge_faults(
    scen: Scenario, system: System, codec: Codec, ctx: RunContext, data: RunData,
    nodes: Mapping[str, Any], codes: Mapping[str, int],
    criteria: Sequence[Mapping[str, Any]],
) -> FaultJudgement:
    """The fault criteria and figures of a run (see the module docstring).

    Parameters
    ----------
    scen, system, codec, ctx, data
        The run's scenario, system, codec, context and decoded log.
    nodes
        ``plant``, ``ecu``, ``recorder``: the node reports.
    codes
        Exit statuses of the run's processes.
    criteria
        The run's other criteria (their names count for ``end_reason``).
    """
    out = FaultJudgement()
    diag = diagnosis_of(system, scen)
    dtc_t = dtc_v = st_t = st_v = np.empty(0)
    if diag is not None:
        dtc_t, dtc_v = _series(data, diag.dtc_message, diag.dtc_signal, ctx)
        st_t, st_v = _series(data, diag.state_message, diag.state_signal, ctx)
    if not scen.faults:
        if diag is not None and dtc_t.size and st_t.size:
            words = dtc_v.astype(np.int64)
            safe = np.isin(st_v.astype(np.int64), list(diag.safe_states))
            out.false_positive = bool(np.any(words != 0) or np.any(safe))
        return out
    end_text = _end_text(nodes, codes, criteria)
    for i, f in enumerate(scen.faults):
        entry, crit = _judge_one(i, f, scen, system, codec, ctx, diag, nodes, end_text,
                                 dtc_t, dtc_v, st_t, st_v)
        out.entries.append(entry)
        out.criteria.append(crit)
    return out


def _judge_one(
    i: int, f: FaultSpec, scen: Scenario, system: System, codec: Codec, ctx: RunContext,
    diag: Diagnosis | None, nodes: Mapping[str, Any], end_text: str,
    dtc_t: Array, dtc_v: Array, st_t: Array, st_v: Array,
) -> tuple[dict[str, Any], Criterion]:
    realtime = ctx.mode is Mode.REALTIME
    plant = nodes.get("plant") or {}
    window = f"{f.start_s:g}-{'' if f.until_s is None else f'{f.until_s:g}'} s"
    what = f"{f.kind} on {f.target} at {window}"
    problems: list[str] = []
    expect: list[str] = []
    cycle = fault_cycle_s(f, system, codec)
    dtc_cycle = codec.cycle_time_s(diag.dtc_message) if diag is not None else None
    unit = max(c for c in (cycle, dtc_cycle, ctx.dt_s) if c is not None)
    # the first affected frame
    applied: int | None = None
    until = f.until_s  # when the fault ends (None: with the run)
    if f.kind == "kill" and f.target in (ECU_TARGET, RECORDER_TARGET):
        t_first: float | None = f.start_s
    else:
        rep = _report(nodes, i)
        applied = int(rep["applied"]) if rep is not None else 0
        t_first = rep.get("first_t_s") if rep is not None else None
        if not applied or t_first is None:
            problems.append("the fault never acted (no frame of the target in its window)")
            t_first = None
        elif f.frames is not None and applied >= f.frames and rep is not None \
                and rep.get("last_t_s") is not None and cycle is not None:
            # a fault of N frames ends with its last one: the next frame is good again
            end = float(rep["last_t_s"]) + cycle
            until = end if until is None else min(until, end)
    # the expected DTC
    dtc = f.dtc
    if dtc is None and diag is not None:
        dtc = default_dtc(f, diag, system, codec, scen.duration_s)
    bit = diag.bit(dtc) if diag is not None and dtc else 0
    end_reason = f.end_reason
    if end_reason is None and f.kind == "kill" and f.restart_after_s is None:
        end_reason = {ECU_TARGET: "ECU lost", RECORDER_TARGET: "recorder_complete"}.get(
            f.target)
    detected = False
    latency: int | None = None
    t_detect: float | None = None
    safe = False
    t_safe: float | None = None
    recovered: bool | None = None
    t_recovered: float | None = None
    if t_first is not None:
        if f.kind == "kill" and f.target == ECU_TARGET:
            # the first switch-off at or after the kill (an earlier or later command
            # timeout of a slow ECU is not this fault's)
            offs = plant.get("inverter_off_s")
            if offs is None:  # a plant.json of an older release: the first time only
                first_off = plant.get("inverter_off_at_s")
                offs = [] if first_off is None else [first_off]
            off = next((float(x) for x in offs if float(x) >= t_first - 1e-9), None)
            if off is not None:
                detected = safe = True
                t_detect = t_safe = float(off)
                latency = _cycles(t_detect - t_first, cycle or unit)
        elif f.kind == "kill" and f.target == RECORDER_TARGET:
            detected = "recorder_complete" in end_text
        elif diag is not None:
            words = dtc_v.astype(np.int64)
            if bit:
                t_detect = _first(dtc_t, (words & bit) != 0, t_first)
            else:  # no DTC named: any DTC raised after the start counts as a detection
                t_detect = _first(dtc_t, words != 0, t_first)
            if t_detect is not None:
                detected = True
                latency = _cycles(t_detect - t_first, unit)
            t_safe = _first(st_t, np.isin(st_v.astype(np.int64), list(diag.safe_states)),
                            t_first)
            safe = t_safe is not None
        recovered, t_recovered = _recovery(f, until, scen, diag, dtc, bit, t_detect, dtc_t,
                                           dtc_v, st_t, st_v)
    # the judged parts
    if bit:
        lim = f.within_cycles
        expect.append(f"{dtc}" + (f" within {lim} cycles" if lim is not None else ""))
        if not detected:
            problems.append(f"{dtc} never set")
        elif lim is not None and latency is not None and latency > lim:
            problems.append(f"{dtc} after {latency} cycles")
    elif dtc == "" and t_first is not None and diag is not None:
        expect.append("no DTC")
        if detected:
            problems.append("a DTC was raised")
    if f.safe_state_within_cycles is not None:
        lim = f.safe_state_within_cycles
        expect.append(f"safe state within {lim} cycles")
        if t_safe is None or t_first is None:
            problems.append("no safe state")
        else:
            n = _cycles(t_safe - t_first, cycle or unit if f.target == ECU_TARGET else unit)
            if n > lim:
                problems.append(f"safe state after {n} cycles")
    if f.recover_after_frames is not None:
        m = f.recover_after_frames
        expect.append(f"recovery after {m} good frames")
        if recovered is not True:
            problems.append("no recovery" if recovered is False else
                            "no recovery to judge (the fault does not end or its DTC latches)")
        elif until is not None and t_recovered is not None and cycle is not None and bit \
                and not (f.kind == "kill" and f.target == ECU_TARGET):
            t_clear = _clear_time(dtc_t, dtc_v, bit, until)
            if t_clear is not None:
                slack = 2 + (2 if realtime else 0)
                lo = (m - 1 - slack) * cycle
                hi = (m - 1 + slack) * cycle + (dtc_cycle or 0.0)
                if not lo - 1e-9 <= t_clear - until <= hi + 1e-9:
                    problems.append(f"{dtc} cleared {t_clear - until:.4f} s after the window, "
                                    f"expected {max(lo, 0.0):.4f}..{hi:.4f} s")
    if end_reason is not None:
        expect.append(f"run ends with {end_reason!r}")
        if end_reason not in end_text:
            problems.append(f"the run did not end with {end_reason!r} ({end_text})")
    entry = {
        "index": i, "kind": f.kind, "target": f.target, "start_s": f.start_s,
        "end_s": until, "dtc": dtc, "applied": applied, "first_affected_s": t_first,
        "detected": bool(detected), "detection_latency_cycles": latency,
        "detected_at_s": t_detect, "cycle_s": unit, "safe_state": bool(safe),
        "safe_state_at_s": t_safe, "recovered": recovered, "recovered_at_s": t_recovered,
        "passed": not problems,
    }
    crit = Criterion(
        f"fault_{i}",
        f"{what}: " + (", ".join(expect) if expect else "the fault acts"),
        latency, f.within_cycles, not problems, note="; ".join(problems))
    return entry, crit


def _clear_time(dtc_t: Array, dtc_v: Array, bit: int, after: float) -> float | None:
    """First DTC frame at or after ``after`` with ``bit`` clear, after the last one set."""
    words = dtc_v.astype(np.int64)
    set_idx = np.nonzero(((words & bit) != 0) & (dtc_t >= after - 1e-9))[0]
    start = after if not set_idx.size else float(dtc_t[set_idx[-1]]) + 1e-9
    return _first(dtc_t, (words & bit) == 0, start)


def _recovery(
    f: FaultSpec, until: float | None, scen: Scenario, diag: Diagnosis | None, dtc: str | None,
    bit: int, t_detect: float | None, dtc_t: Array, dtc_v: Array, st_t: Array, st_v: Array,
) -> tuple[bool | None, float | None]:
    """Whether the ECU recovered after the fault ended at ``until`` (None: nothing to judge)."""
    if diag is None or until is None or until >= scen.duration_s:
        return None, None
    run = np.isin(st_v.astype(np.int64), list(diag.run_states)) if diag.run_states else None
    if f.kind == "kill" and f.target == ECU_TARGET:
        if run is None:
            return None, None
        t = _first(st_t, run, until)
        return t is not None, t
    if f.kind == "kill" and f.target == RECORDER_TARGET:
        return None, None
    if not bit or t_detect is None or (dtc in diag.latched):
        return None, None
    latched = sum(diag.bit(n) for n in diag.latched)
    words = dtc_v.astype(np.int64)
    if latched and np.any(((words & latched) != 0) & (dtc_t >= t_detect - 1e-9)):
        return None, None  # the fault led to a DTC latched for the drive: no recovery due
    t_clear = _clear_time(dtc_t, dtc_v, bit, max(until, t_detect))
    if t_clear is None:
        return False, None
    if run is None:
        return True, t_clear
    t = _first(st_t, run, t_clear)
    return t is not None, t

"""ECU replay: the frames the ECU received drive a fresh ECU in process; its outputs are compared.

``steer-sil replay-ecu RUN_DIR|LOG`` (:mod:`~steer_sil.harness.cli.commands.replay_ecu`).
A fresh ECU (:class:`~steer_sil.harness.nodes.ecu.EcuCore` around
:func:`~steer_sil.harness.nodes.ecu.make_ecu`: the scenario's ECU, or another calibration
or class for a what-if) is fed the recorded input frames in the recorded order at
the recorded cycle times, without a bus and as fast as the CPU allows; each output
frame is paired with the recorded one of the same cycle and compared signal by
signal (:mod:`~steer_sil.harness.replay.compare`).

Lockstep recordings
-------------------
The lockstep ECU's feeding is reproduced exactly (:mod:`~steer_sil.harness.nodes.lockstep`,
:func:`~steer_sil.harness.replay.recording.lockstep_ticks`):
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
  twice, within half a period) are one cycle; its index ``n`` follows the ECU's
  scheduler (:class:`~steer_sil.harness.nodes.clock.RealtimeScheduler`: after a cycle
  that ended past the next deadline, the passed deadlines are skipped), and the
  outputs due are the messages the recorded cycle sent (outputs the recording
  never has follow the ECU's own schedule);
* estimates the ECU's clock origin as the earliest ``stamp - n·T/pace`` of its
  cycles (a cycle's deadline is its read time), and stamps each input
  ``min(t, (stamp - origin)·pace)`` as the ECU does;
* feeds each input, in log order, to the first cycle whose read time comes after it.

Where the inputs decide the outputs, this is bit-exact. What is not in the log is
the instant the ECU read its queue: an input logged near it (or after it but before
the cycle's frames: a late wake-up reads more) may have been read in this cycle or
the next one. For such *ambiguous* cycles the replay with the recording's own ECU
tries the possible cuts, the likeliest first, keeps the first that reproduces the
cycle's recorded frames and, when a later cycle can be reproduced by no cut, goes
back to the latest ambiguous cycle with a cut not yet tried (:func:`_resolve`). The
counts are reported; a what-if replay uses the assignment so found.

Which output signals **depend on wall timing** is measured: four more passes of the
replayed ECU stamp every input at its cycle's time and one period earlier (the
bounds of what the ECU can have seen: reason ``"arrival stamps"``), and read every
ambiguous input in its cycle and in the next one (reason ``"cycle vs input
arrival"``, as are the signals that differed where a cut had to be resolved). A
recorded value of such a signal is within tolerance when it lies within the
envelope of the passes, widened by the tolerance.

Inputs from other tools
-----------------------
Any log :func:`~steer_sil.harness.logs.read.read_log` reads: a ``candump -l`` of a
lockstep run (epoch time stamps, arrival order, repeats: cut by the SIL frames) or
of a realtime run (no SIL frames but the final stop) is handled like the
recorder's ``bus.log``.
"""

from __future__ import annotations

import time
from pathlib import Path

import can

from steer_sil.harness.nodes.ecu import EcuCore, load_ecu_class
from steer_sil.harness.nodes.lockstep import TICK_ANSWER
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.replay.compare import (
    Comparator,
    Tolerances,
    pair_by_message,
)
from steer_sil.harness.replay.ecu_common import (
    EcuReplayResult,
    TimingReport,
    _describe_ecu,
    _ecu_for,
    _log_time,
)
from steer_sil.harness.replay.ecu_realtime import _replay_realtime
from steer_sil.harness.replay.recording import (
    Recording,
    RecordingError,
    load_recording,
    lockstep_ticks,
)
from steer_sil.harness.replay.verdict import write_replay_verdict
from steer_sil.harness.scenario.model import Scenario
from steer_sil.harness.xcp.ecu import XcpEcu

__all__ = ["default_out_dir", "replay_ecu", "write_verdict"]
# --------------------------------------------------------------------------- lockstep


def _replay_lockstep(
    rec: Recording, core: EcuCore, comp: Comparator,
) -> tuple[int, int]:
    dt = rec.dt_s
    t0 = rec.t0
    cycles = 0
    xcp = core.adapter if isinstance(core.adapter, XcpEcu) else None
    commands: dict[int, list[can.Message]] = {}  # the XCP steps' commands by tick
    if xcp is not None:
        for m in rec.frames:
            if xcp.binding.accepts(m):
                commands.setdefault(round(float(m.timestamp) / dt), []).append(m)
    for tick in lockstep_ticks(rec):
        t = tick.k * dt
        for _, m in tick.plant:
            core.feed(m, t)
        if xcp is not None:
            for m in commands.get(tick.k, ()):  # before the cycle, as the ECU node does
                xcp.on_frame(m, t)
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
        cycles, fed = _replay_realtime(rec, make_recorded, make_replayed, comp, timing,
                                       resolve=resolve)
    comparison = comp.result()
    for name in timing.dependent:
        if name in comparison.signals:
            comparison.signals[name].timing_dependent = True
    return EcuReplayResult(
        comparison=comparison, recording=rec, ecu=_describe_ecu(probe, scen, rec, tag),
        timing=timing, cycles=cycles, frames_fed=fed,
        wall_time_s=time.perf_counter() - started, tolerances=tol)


def default_out_dir(rec: Recording, tool: str = "replay-ecu", tag: str | None = None) -> Path:
    """``<run folder or the log's folder>/<tool>[-<tag>]`` (the tag of a what-if)."""
    base = rec.run_dir if rec.run_dir is not None else rec.log.parent
    return base / (f"{tool}-{tag}" if tag else tool)


def write_verdict(result: EcuReplayResult, out_dir: Path) -> dict[str, Path]:
    """Write ``verdict.json`` and, when signals diverge, ``divergence.png``; their paths."""
    rec = result.recording
    return write_replay_verdict(
        out_dir, result.comparison,
        f"replay-ecu {rec.scenario.name} ({rec.mode.value}), ECU "
        f"{result.ecu['class'].rpartition(':')[2]} / {result.ecu['calibration']}: "
        f"{'same' if result.comparison.same else 'different'}", result.verdict)


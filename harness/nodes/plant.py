"""The plant node: ``receive → decode → step(plant) → encode → send``, for any system.

:class:`PlantCore` is the node without a bus: the system's plant adapter
(:class:`steer_sil.harness.systems.base.PlantAdapter`), the codec, the alive counters
of the frames it sends, and the E2E supervision of the ECU's command
(CRC, counter, length, a timeout of three command periods; a failed check is
counted, reported in the receiver fault bits and acted on: the command is not
used, and on timeout the actuator goes to its safe state). Which messages are
due at a tick comes from their DBC cycle times.

:class:`PlantNode` drives the core on a bus in one of the two time modes
(docs/architecture.md, "Time"):

* **lockstep** — simulated time, the protocol of :mod:`steer_sil.harness.nodes.lockstep`:
  tick k sends the due frames and ``SIL_Tick(k)``, steps the plant while the
  ECU computes, then waits for the ECU's answer (``SIL_Ack(k)`` and the frames
  it counts). A slow ECU is waited for; only frames known to be lost are sent
  again (on the ECU's request, or when the answer is incomplete). The ECU is
  declared lost only when its process has ended (``peer_pid``) or it has been
  silent for ``peer_timeout_s``; then the plant carries on alone, its command
  monitor times out after three missed periods, the actuator goes to its safe
  state, and the run ends with the reason. When the scenario kills the ECU
  with ``restart_after_s`` (``[[faults]]``, docs/faults.md), the plant takes the
  ECU back at the first answer tick at or after the restart time: that
  segment starts the protocol afresh (``gap = 0``) and is offered until the
  new ECU process answers.
* **realtime** — the monotonic clock (``t0 + k·dt/pace``, sleep then spin,
  ``SCHED_FIFO`` when permitted): take in at most a bounded number of received
  frames (stamped with their arrival time), latch the newest valid command,
  send the due frames, step. The ECU runs its own schedule; overruns are counted
  and split into scheduling (woken late) and work (work took longer than the
  period).

The command computed from tick k's samples is realised from tick k+1 in both
modes (zero-order hold, one period of transport delay as on a real bus).

Diagnostic steps: a scenario's ``[[diag]]`` steps make the plant node the run's
tester (:class:`~steer_sil.harness.diag.tester.StepTester`, the matrix's
``TESTER`` node). In lockstep its ISO-TP frames are part of the tick's segment
(counted and digested by ``SIL_Tick``) and the ECU's response frames part of
its answer, so a step's request and response sit at the same ticks in every
run; in realtime it sends at its tick on the clock and takes the responses as
they arrive. Without steps the node ignores the diagnostic frames.
"""

from __future__ import annotations

import os
import select
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO

import can

from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.diag import diag_ids, xcp_ids
from steer_sil.harness.can.sil import (
    NO_RUN,
    SilAck,
    SilControl,
    SilRequest,
    SilTick,
    canonical,
    digest,
    draw_run_id,
    frame_record,
)
from steer_sil.harness.diag.tester import StepTester
from steer_sil.harness.faults.inject import ecu_kill
from steer_sil.harness.nodes.base import NodeBase
from steer_sil.harness.nodes.clock import OwnStalls, RealtimeLoop, WorkStretch
from steer_sil.harness.nodes.ecu import make_ecu
from steer_sil.harness.nodes.lockstep import (
    CROSSING_S,
    MAX_TRIES,
    NO_TICK,
    PEER_TIMEOUT_S,
    REQUEST_FRAMES_MISSING,
    RETRY_TRIES,
    TICK_ANSWER,
    TICK_END,
    Pool,
    decode_marker,
)
from steer_sil.harness.nodes.node import Mode, StopFlag
from steer_sil.harness.nodes.plant_core import (
    END_LIVENESS_S,
    MAX_LISTED_TIMES,
    RX_COAST,
    RX_FRAMES_COLUMN,
    SIL_REASON_END,
    SIL_REASON_PEER_LOST,
    SIL_REASON_USER,
    SIL_STOP,
    PlantCore,
    PlantResult,
    Progress,
    _frame_ref,
    _sil_messages,
    plant_outputs,
)
from steer_sil.harness.scenario.model import Scenario
from steer_sil.harness.systems.base import (
    System,
)
from steer_sil.harness.transport.io import Waiter, recv_ready
from steer_sil.harness.transport.sendpath import SendPath
from steer_sil.harness.xcp.ecu import xcp_values

__all__ = ["PlantNode"]

class _Truth:
    """``plant_truth.csv``: one row per tick, formatted by one ``%`` per row."""

    def __init__(self, path: Path | None, fields: Sequence[str]) -> None:
        self.fh: IO[str] | None = None
        if path is None:
            return
        self.fh = path.open("w", newline="", encoding="utf-8", buffering=1 << 18)
        self.fh.write(",".join(["wall_time_s", *fields]) + "\n")
        self._fmt = ",".join(["%.6f"] + ["%.9g"] * len(fields)) + "\n"

    def write(self, wall: float, values: Sequence[float]) -> None:
        if self.fh is not None:
            self.fh.write(self._fmt % (wall, *values))

    def flush(self) -> None:
        if self.fh is not None:
            self.fh.flush()

    def close(self) -> None:
        if self.fh is not None:
            self.fh.flush()
            self.fh.close()
            self.fh = None


class _Peer:
    """Is the ECU still there? Its process (pidfd where the OS has one) and its traffic."""

    def __init__(self, pid: int | None, timeout_s: float, clock: Callable[[], float],
                 alive: Callable[[], bool] | None = None) -> None:
        self.pid = pid
        self.alive = alive
        self.timeout_s = timeout_s
        self.clock = clock
        self.last_heard = clock()
        self.fd: int | None = None
        self.heard_any = False
        if pid is not None and hasattr(os, "pidfd_open"):
            try:
                self.fd = os.pidfd_open(pid)
            except OSError:
                self.fd = None

    def heard(self) -> None:
        self.last_heard = self.clock()
        self.heard_any = True

    def fds(self) -> list[int]:
        return [] if self.fd is None else [self.fd]

    def gone(self) -> str | None:
        """Why the peer counts as lost, or None while it is alive."""
        if self.alive is not None and not self.alive():
            return "ECU thread ended"
        if self.fd is not None:
            r, _, _ = select.select([self.fd], [], [], 0.0)
            if r:
                return f"ECU process {self.pid} ended"
        elif self.pid is not None:
            try:
                os.kill(self.pid, 0)
            except ProcessLookupError:
                return f"ECU process {self.pid} ended"
            except PermissionError:
                pass
        silent = self.clock() - self.last_heard
        if silent > self.timeout_s:
            return (f"no frame from the ECU for {silent:.1f} s "
                    f"(liveness timeout {self.timeout_s:g} s)")
        return None

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class PlantNode(NodeBase):
    """The plant node on a bus.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (the node does not close it).
    scenario : Scenario
        Scenario to run.
    mode : Mode
        Time mode.
    out_dir : Path or None
        Where ``plant_truth.csv`` goes (None: not written).
    stop : StopFlag
        Stop request (signals, launcher).
    dt_s : float
        Base tick, s.
    system : System, optional
        Default: the scenario's system from the registry.
    codec : Codec, optional
        Default: a codec of the system's DBC and frames.
    peer_pid : int, optional
        Lockstep: the ECU's process id; its end is noticed at once.
    peer_timeout_s : float
        Lockstep: liveness timeout (wall time without any frame from the ECU), s.
    clock : callable
        Wall clock for the realtime factor and the liveness timeout, s.
    rt_priority : int
        Realtime: ``SCHED_FIFO`` priority to ask for (0: do not ask).
    pace : float
        Realtime: simulated seconds per wall second (0.1: ten times slower).
    progress : callable, optional
        Called about every 0.5 s of wall time with the progress figures.
    faults : SendPath, optional
        The transmit path (default: straight onto the bus); e.g. a
        :class:`~steer_sil.harness.transport.sendpath.TransportFaults` test hook. The
        scenario's ``[[faults]]`` on the plant's frames are injected in front of
        it (:class:`~steer_sil.harness.faults.inject.FaultInjector`).
    peer_alive : callable, optional
        Lockstep, ECU in a thread: False once the ECU thread has ended.
    run_id : int, optional
        The run's ``RunId`` (1..65535), sent in every ``SIL_*`` frame; ``SIL_*``
        frames of another run are counted (``foreign_sil_frames``) and not acted
        on. Default: a new one (:func:`~steer_sil.harness.can.sil.draw_run_id`).
    """

    def __init__(
        self,
        bus: can.BusABC,
        scenario: Scenario,
        mode: Mode,
        out_dir: Path | None,
        stop: StopFlag,
        *,
        dt_s: float = 1e-3,
        system: System | None = None,
        codec: Codec | None = None,
        peer_pid: int | None = None,
        peer_timeout_s: float = PEER_TIMEOUT_S,
        clock: Callable[[], float] = time.perf_counter,
        rt_priority: int = 0,
        pace: float = 1.0,
        progress: Progress | None = None,
        faults: SendPath | None = None,
        peer_alive: Callable[[], bool] | None = None,
        run_id: int | None = None,
    ) -> None:
        self._setup(bus, scenario, mode, stop, dt_s, system, codec)
        self.run_id = draw_run_id() if run_id is None else run_id
        self.out_dir = out_dir
        self.core = PlantCore(self.system, scenario, self.codec, dt_s)
        self.peer_pid = peer_pid
        self._setup_pacing(peer_timeout_s, clock, rt_priority, pace)
        self.progress = progress
        self._setup_send_path("plant", faults)
        self._idle = self.injector.idle if self.faults is self.injector else None
        self.peer_alive = peer_alive
        kill = ecu_kill(scenario)
        self._rejoin_at = (None if kill is None or kill.restart_after_s is None
                           else kill.start_s + kill.restart_after_s)
        self.now = 0.0
        """The node's current time (simulated seconds), for the send path."""
        self.result: PlantResult = PlantResult(run_id=self.run_id)
        self.n_ticks = round(scenario.duration_s / dt_s)
        self.answer_every = max(1, round(self.core.command_period_s / dt_s))
        self._stop_sent = False
        self._t_start = 0.0
        self._next_progress = 0.0
        self._status_name = self.system.status_message
        self._sil_ack = self.codec.frame_id("SIL_Ack")
        self._answers = Pool()  # ECU frames no answer has taken yet
        self._sil_request = self.codec.frame_id("SIL_Request")
        self._sil_control = self.codec.frame_id("SIL_Control")
        self._sil_tick = self.codec.frame_id("SIL_Tick")
        self._sil_all = frozenset(self.codec.frame_id(n) for n in _sil_messages(self.codec))
        diag = diag_ids(self.codec.frame_ids)
        xcp = xcp_ids(self.codec.frame_ids)
        self._diag = frozenset({*(diag.all if diag is not None else ()), *(xcp or ())})
        self.tester: StepTester | None = None
        if scenario.diag and diag is not None:
            resolve = xcp_values(make_ecu(self.system, scenario, self.codec)) if any(
                s.xcp is not None for s in scenario.diag) else None
            self.tester = StepTester(scenario.diag, diag, xcp, resolve)
        """The run's tester of the scenario's ``[[diag]]`` steps (None: no steps)."""
        # realtime: which tick read which frame is wall timing; the truth says it
        rx = [RX_FRAMES_COLUMN] if mode is Mode.REALTIME else []
        self._truth = _Truth(out_dir / "plant_truth.csv" if out_dir is not None else None,
                             [*self.core.adapter.truth_fields, *rx])
        self._own = frozenset(self.codec.frame_id(n) for n in [
            *plant_outputs(self.system, self.codec), *_sil_messages(self.codec)])
        self._rx_first: can.Message | None = None
        self._rx_last: can.Message | None = None

    # -- sending ---------------------------------------------------------------
    def _send_stop(self) -> None:
        """Tell the ECU and the recorder that the run is over (once)."""
        if self._stop_sent:
            return
        self._stop_sent = True
        reason = SIL_REASON_END if self.result.end_reason == "end of scenario" else SIL_REASON_USER
        if self.result.peer_lost_at_s is not None:
            reason = SIL_REASON_PEER_LOST
        try:
            self._send([self.codec.encode(SilControl(command=SIL_STOP, reason=reason,
                                                      run=self.run_id))])
        except (can.CanError, OSError):
            pass

    def _report_progress(self, k: int) -> None:
        if self.progress is None:
            return
        now = self.clock()
        if now < self._next_progress:
            return
        self._next_progress = now + 0.5
        wall = now - self._t_start
        sim = k * self.dt_s
        self.progress({
            "sim_time_s": sim, "duration_s": self.scenario.duration_s, "wall_time_s": wall,
            "realtime_factor": sim / wall if wall > 0 else None,
            "retransmissions": self.result.retransmissions,
            "e2e_errors": self.core.monitor.errors,
        })

    # -- run -------------------------------------------------------------------
    def run(self) -> PlantResult:
        """Run the scenario to its end (or a stop request); returns the result."""
        self._t_start = self.clock()
        try:
            if self.mode is Mode.LOCKSTEP:
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            self.result.wall_time_s = self.clock() - self._t_start
            self._send_stop()
            r, core = self.result, self.core
            r.sim_time_s = r.ticks * self.dt_s
            r.frames_sent_by_message = dict(core.encoder.sent_by_message)
            if self.tester is not None:
                r.frames_sent_by_message.update(self.tester.frames_by_message)
                r.diag_steps = self.tester.report()
            r.command_crc_errors = core.monitor.crc_errors
            r.command_sequence_errors = core.monitor.sequence_errors
            r.command_repeats = core.monitor.repeats
            r.command_timeouts = core.command_timeouts
            r.command_length_errors = core.length_errors
            r.inverter_off_at_s = core.actuator_off_at_s
            r.inverter_off_s = list(core.actuator_off_s)
            if self.injector is not None:
                r.faults = self.injector.report()
                r.frames_sent_by_message = self.injector.adjust(r.frames_sent_by_message)
            self._truth.close()
        return self.result

    # -- lockstep ----------------------------------------------------------------
    def _run_lockstep(self) -> None:
        dt = self.dt_s
        core = self.core
        peer = _Peer(self.peer_pid, self.peer_timeout_s, self.clock, self.peer_alive)
        waiter = Waiter(self.bus)
        history: OrderedDict[int, tuple[list[can.Message], float]] = OrderedDict()
        prev_tick: int | None = None
        lost = False
        stretch = WorkStretch()  # 1 unless a test stretches the work (STEER_SIL_WORK_FACTOR)
        try:
            for k in range(self.n_ticks):
                if self.stop.is_set():
                    self.result.end_reason = f"stopped: {self.stop.reason}"
                    return
                t_work = time.perf_counter()
                t = k * dt
                self.now = t
                frames = core.frames(k, core.due_at_tick(k))
                if self.tester is not None:
                    frames = canonical([*frames, *self.tester.frames(t)])
                else:
                    frames = canonical(frames)
                if lost and self._rejoin_at is not None and t >= self._rejoin_at - 1e-9 \
                        and k % self.answer_every == 0:
                    # the killed ECU is started again: this segment starts the protocol
                    # afresh, offered (discovery) until the new ECU process answers
                    lost = False
                    self._rejoin_at = None
                    prev_tick = None
                    history.clear()
                    self._answers.clear()  # what the dead ECU sent is no answer of the new one
                    self.result.stale_frames += len(self._answers.drain_dropped())
                    peer.close()
                    peer = _Peer(None, self.peer_timeout_s, self.clock)
                    self.result.ecu_restarts.append(
                        {"lost_at_s": round(float(self.result.peer_lost_at_s or t), 9),
                         "rejoined_at_s": round(t, 9)})
                    self.result.peer_lost_at_s = None
                    self.result.unrecovered_losses -= 1
                    self.result.answer_ticks -= 1  # the tick the old ECU left unanswered
                    self.result.end_reason = "end of scenario"
                answer = not lost and k % self.answer_every == 0
                if frames or answer:
                    flags = (TICK_ANSWER if answer else 0) | (
                        TICK_END if k == self.n_ticks - 1 else 0)
                    gap = 0 if prev_tick is None else k - prev_tick
                    marker = self.codec.encode(SilTick(
                        tick=k, flags=flags, count=len(frames), gap=gap,
                        digest=digest(frame_record(m) for m in frames), run=self.run_id))
                    segment = [*frames, marker]
                    self._send(segment)
                    if lost:
                        history.clear()  # nobody to send it again to
                    else:
                        history[k] = (segment, time.time())  # when it really went out
                    prev_tick = k
                self._truth.write(t, core.truth())
                core.step()
                stretch(t_work)
                self.result.ticks = k + 1
                if answer:
                    self.result.answer_ticks += 1
                    reason = self._await_answer(k, t, waiter, peer, history)
                    if reason is not None:
                        lost = True
                        self.result.peer_lost_at_s = t
                        self.result.unrecovered_losses += 1
                        self.result.end_reason = f"ECU lost at tick {k} (t = {t:.3f} s): {reason}"
                        history.clear()
                else:
                    for m in recv_ready(self.bus):
                        self._handle(m, t, k, None, history, peer)
                core.latch(t + dt)
                if k % 1000 == 999:
                    self._truth.flush()
                    self._report_progress(k + 1)
        finally:
            peer.close()
            self.result.waits = waiter.stats()

    def _await_answer(
        self, k: int, t: float, waiter: Waiter, peer: _Peer,
        history: OrderedDict[int, tuple[list[can.Message], float]],
    ) -> str | None:
        """Wait for the ECU's complete answer to tick ``k``; the loss reason, or None."""
        answer = _Answer(k, self._answers)
        resent = False
        last_probe = last_check = self.clock()
        while True:
            if answer.frames is not None:
                self.result.answered += 1
                by_message = self.result.answer_frames_by_message
                tester = self.tester
                for m in answer.frames:  # the answer's frames, identified, in canonical order
                    if tester is not None and tester.receive(m):
                        key = self.codec.name_of_id(m.arbitration_id) or "<unknown>"
                        by_message[key] = by_message.get(key, 0) + 1
                        continue
                    name = self.core.receive(m, t)
                    if name == self._status_name:
                        self.result.ecu_status_frames += 1
                    key = name or "<unknown>"
                    by_message[key] = by_message.get(key, 0) + 1
                self.result.stale_frames += len(self._answers.drain_dropped())
                if resent:
                    self.result.lost_frames_recovered += 1
                # the ECU holds every segment up to k now
                for j in [j for j in history if j <= k]:
                    del history[j]
                return None
            if self.stop.is_set():
                return None
            msgs = waiter.wait(0.1, peer.fds())
            if peer.alive is not None and not peer.alive():
                return "ECU thread ended"  # a thread has no pidfd: asked on every wake-up
            if not msgs or self.clock() - last_check >= 0.1:
                # also amid traffic: another run's on a shared bus never lets it be quiet
                last_check = self.clock()
                why = peer.gone()
                if why is not None:
                    return why
                if peer.pid is None and not peer.heard_any \
                        and self.clock() - last_probe > 1.0:
                    # discovery: no ECU has spoken yet (an ECU started by hand may
                    # come up after the plant); send what it has missed once a second
                    last_probe = self.clock()
                    for seg, _ in history.values():
                        self._send(list(seg), resend=True)
            if not msgs:
                continue
            for m in msgs:
                if self._handle(m, t, k, answer, history, peer):
                    resent = True
            if answer.ack_seen and answer.frames is None and not answer.asked:
                # frames of the answer were lost: ask for the cached answer again
                seg, _ = history.get(k, ([], 0.0))
                if seg:
                    answer.asked = True
                    self.result.retransmissions += 1
                    self._send([seg[-1]], resend=True)
                    resent = True

    def _handle(
        self, msg: can.Message, t: float, k: int, answer: _Answer | None,
        history: OrderedDict[int, tuple[list[can.Message], float]], peer: _Peer,
    ) -> bool:
        """One received frame in lockstep; True when it made the plant send again."""
        self.result.frames_received += 1
        aid = msg.arbitration_id
        if aid == self._sil_request and not msg.is_extended_id:
            d = self.codec.decode(msg)
            assert isinstance(d.frame, SilRequest)
            if d.frame.run not in (self.run_id, NO_RUN):  # another run's ECU
                self.result.foreign_sil_frames += 1
                return False
            peer.heard()
            return self._on_request(d.frame, msg, k, answer, history)
        if aid == self._sil_ack and not msg.is_extended_id:
            ack = decode_marker(self.codec, msg, SilAck, "the ECU")
            if ack.run != self.run_id:  # another run's ECU
                self.result.foreign_sil_frames += 1
                return False
            peer.heard()
            if answer is not None and ack.tick == answer.tick:
                answer.on_ack(ack.count, ack.digest)
            return False
        if aid in (self._sil_control, self._sil_tick) and not msg.is_extended_id:
            frame = _decoded(self.codec, msg)
            if getattr(frame, "run", None) != self.run_id:  # another run's plant
                self.result.foreign_sil_frames += 1
            elif isinstance(frame, SilControl) and frame.command in (2, 3):
                self.stop.set("SIL_Control stop received")
            return False
        if aid in self._diag and not msg.is_extended_id and (
                self.tester is None or aid not in self.tester.response_ids):
            return False  # a tester's request or the ECU's response: no part of an answer
        # an ECU frame: it counts once identified as part of the answer (a late copy of
        # an earlier answer never is); the ECU is heard by its run's SIL_Ack and
        # SIL_Request only (frames of its ids may be another run's)
        if answer is not None:
            answer.on_frame(msg)
        elif not self._answers.add(msg):
            self.result.stale_frames += 1
        return False

    def _on_request(
        self, req: SilRequest, msg: can.Message, k: int, answer: _Answer | None,
        history: OrderedDict[int, tuple[list[can.Message], float]],
    ) -> bool:
        after, kind = req.after_tick, req.kind
        self.result.resend_requests += 1
        stamp = float(msg.timestamp)
        missing = [j for j in history if after == NO_TICK or j > after]
        if kind != REQUEST_FRAMES_MISSING:
            # WAITING: the ECU's queue was empty when it asked; a segment sent just
            # before may have crossed the request and is not lost
            missing = [j for j in missing if history[j][1] < stamp - CROSSING_S]
        if missing:
            self.result.retransmissions += 1
            for j in missing:
                self._send(list(history[j][0]), resend=True)
            return True
        if answer is not None and answer.frames is None and after != NO_TICK and after >= k \
                and k in history and history[k][1] < stamp - CROSSING_S:
            # the ECU holds tick k, so its answer to us was lost: ask for it again
            self.result.retransmissions += 1
            self._send([history[k][0][-1]], resend=True)
            return True
        return False

    # -- realtime --------------------------------------------------------------
    def _run_realtime(self) -> None:
        dt = self.dt_s
        core = self.core
        period = dt / self.pace
        limit = 64
        # warm up the per-tick code paths before the schedule (first calls are slow)
        core.frames(0, [])
        for m in recv_ready(self.bus):
            self.result.rx_before_first_tick += self._rt_receive(m, 0.0, 0.0)
        stalls = OwnStalls(period, self.pace)
        self.result.own_stalls = stalls.to_dict()
        with RealtimeLoop(period, self.rt_priority, max(1, self.n_ticks)) as rt:
            epoch0 = 0.0
            d0 = 0.0
            k0: int | None = None
            k = 0  # the next tick to step
            progress_at = 500
            try:
                while k < self.n_ticks:
                    if self.stop.is_set():
                        self.result.end_reason = f"stopped: {self.stop.reason}"
                        return
                    info = rt.sched.wait_next()
                    if k0 is None:
                        k0 = info.k
                        d0 = info.deadline
                        epoch0 = time.time() - (time.perf_counter() - info.deadline)
                    # deadlines the plant missed (an overrun skips them): the physics does
                    # not wait. It steps through them with the actuator held and no frames
                    # (the frames due go out once at this tick, on their grid), so that its
                    # simulated time stays on the clock, the ECU's and the scenario's.
                    k_clock = min(info.k - k0, self.n_ticks - 1)
                    while k < k_clock:
                        core.coast()
                        self._truth.write(epoch0 + k * period, (*core.truth(), RX_COAST))
                        core.step()
                        if len(self.result.catch_up_s) < MAX_LISTED_TIMES:
                            self.result.catch_up_s.append(round(k * dt, 9))
                        k += 1
                        self.result.catch_up_ticks += 1
                        self.result.ticks = k
                    t = k * dt
                    self.now = t
                    # on the epoch, as the ECU's: the report's absences compare with stamps
                    away = stalls.wake(epoch0 + (info.wake - d0), time.thread_time(),
                                       info.idle_s)
                    if away:
                        # the plant itself did not run: the ECU's silence over that
                        # time (up to this tick's lateness) is not a lost command
                        core.monitor.suspend(away * self.pace, t + info.lateness_s * self.pace)
                        self.result.own_stalls = stalls.to_dict()
                    msgs = recv_ready(self.bus, limit)
                    if len(msgs) == limit:
                        self.result.backlog_cycles += 1
                    rx = 0
                    for m in msgs:
                        rx += self._rt_receive(m, t, epoch0)
                    core.latch(t)
                    frames = core.frames(k, core.schedule.due_on_clock(t))
                    if self.tester is not None:
                        frames = [*frames, *self.tester.frames(t)]
                    if frames:
                        self._send(frames)
                    elif self._idle is not None:
                        self._idle(self.bus, t)
                    wall = epoch0 + (info.wake - rt.sched.t0 - k0 * period)
                    self._truth.write(wall, (*core.truth(), rx))
                    core.step()
                    k += 1
                    self.result.ticks = k
                    rt.end_tick(info.wake)
                    if k >= progress_at:
                        self._report_progress(k)
                        progress_at += 500
                # a command timeout at the end: a slow ECU is waited for, a silent one lost
                if core.off_since_s is not None and self._heard_within(
                        END_LIVENESS_S, k * dt, epoch0):
                    self.result.late_at_end = True
            finally:
                self._send_stop()
                self.result.timing = rt.timing()
                self.result.rx_first = _frame_ref(self._rx_first)
                self.result.rx_last = _frame_ref(self._rx_last)
                off = core.off_since_s
                if off is not None and not self.result.late_at_end \
                        and self.result.peer_lost_at_s is None:
                    self.result.peer_lost_at_s = off
                    self.result.end_reason = (
                        f"ECU lost: {core.command_name} timeout at t = {off:.3f} s, "
                        f"actuator switched off"
                    )

    def _heard_within(self, wait_s: float, t: float, epoch0: float) -> bool:
        """Whether a usable command arrives within ``wait_s`` s of wall time (after the run)."""
        n0 = self.core.commands_usable
        deadline = self.clock() + wait_s
        while (left := deadline - self.clock()) > 0.0:
            m = self.bus.recv(min(left, 0.05))
            if m is not None:
                self._rt_receive(m, t, epoch0)
            if self.core.commands_usable > n0:
                return True
        return False

    def _rt_receive(self, msg: can.Message, t: float, epoch0: float) -> bool:
        """A received frame in realtime, stamped with its arrival time (simulated seconds).

        True for a frame of another node (not the plant's own, not a ``SIL_*`` frame):
        those are counted in ``rx_frames``.
        """
        self.result.frames_received += 1
        aid = msg.arbitration_id
        if aid in self._sil_all and not msg.is_extended_id:
            frame = _decoded(self.codec, msg)
            run = getattr(frame, "run", None)
            if run != self.run_id and not (isinstance(frame, SilRequest) and run == NO_RUN):
                self.result.foreign_sil_frames += 1  # another run's (or undecodable)
            elif isinstance(frame, SilControl) and frame.command in (2, 3):
                self.stop.set("SIL_Control stop received")
            return False
        if self.tester is not None and self.tester.receive(msg):
            return False  # the ECU's response to the run's tester
        other = msg.is_extended_id or (aid not in self._own and aid not in self._diag)
        if other:
            if self._rx_first is None:
                self._rx_first = msg
            self._rx_last = msg
        arrival = t
        if epoch0 and msg.timestamp:
            arrival = min(t, (float(msg.timestamp) - epoch0) * self.pace)
        name = self.core.receive(msg, arrival)
        if name == self._status_name:
            self.result.ecu_status_frames += 1
        return other


def _decoded(codec: Codec, msg: can.Message) -> object:
    """The frame of ``msg``, or None when it does not decode."""
    try:
        return codec.decode(msg).frame
    except CodecError:
        return None


class _Answer:
    """The ECU's answer to one tick: the ack's count and digest, the frames once identified."""

    __slots__ = ("asked", "digest", "expected", "frames", "pool", "tick")

    def __init__(self, tick: int, pool: Pool) -> None:
        self.tick = tick
        self.pool = pool
        self.expected: int | None = None
        self.digest = 0
        self.asked = False
        self.frames: list[can.Message] | None = None

    @property
    def ack_seen(self) -> bool:
        return self.expected is not None

    def on_ack(self, count: int, digest: int) -> None:
        self.expected = count
        self.digest = digest
        self.asked = False
        self._try()
        if self.frames is None:
            self.pool.age()  # an ack whose frames were not taken (yet)

    def on_frame(self, msg: can.Message) -> None:
        if self.pool.add(msg):
            self._try(RETRY_TRIES)

    def _try(self, tries: int = MAX_TRIES) -> None:
        if self.frames is None and self.expected is not None:
            self.frames = self.pool.take(self.expected, self.digest, tries)

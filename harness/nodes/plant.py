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
"""

from __future__ import annotations

import math
import os
import select
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import can

from steer_sil.ecu.e2e import E2EMonitor, E2EStatus
from steer_sil.harness import systems
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.sil import SilAck, SilControl, SilRequest, SilTick
from steer_sil.harness.faults.inject import FaultInjector, ecu_kill
from steer_sil.harness.nodes.clock import OwnStalls, RealtimeLoop, WorkStretch
from steer_sil.harness.nodes.lockstep import (
    CROSSING_S,
    NO_TICK,
    PEER_TIMEOUT_S,
    REQUEST_FRAMES_MISSING,
    TICK_ANSWER,
    TICK_END,
    Segment,
)
from steer_sil.harness.nodes.node import Mode, Periodic, StopFlag
from steer_sil.harness.scenario.model import Scenario
from steer_sil.harness.systems.base import (
    RECEIVER_FAULT_COUNTER,
    RECEIVER_FAULT_CRC,
    RECEIVER_FAULT_LENGTH,
    RECEIVER_FAULT_TIMEOUT,
    PlantAdapter,
    System,
)
from steer_sil.harness.transport.io import Waiter, recv_ready
from steer_sil.harness.transport.sendpath import SendPath, TransportFaults

__all__ = ["PlantCore", "PlantNode", "PlantResult", "Progress"]

SIL_STOP = 2
SIL_REASON_END = 1
SIL_REASON_USER = 2
SIL_REASON_PEER_LOST = 3

COMMAND_TIMEOUT_CYCLES = 3
"""The plant's command monitor times out after this many missed command periods."""

END_LIVENESS_S = 0.5
"""Realtime: how long (s of wall time) the plant waits after its last tick for a
command when the command stream is timed out then. An ECU that answers within it
was late (a stall of its own at the end) and its timeout counts as one; only an
ECU that stays silent is lost."""

MAX_LISTED_TIMES = 1000
"""``plant.json`` lists at most this many times of a kind: the actuator-off episodes'
starts (``inverter_off_s``), the ticks stepped late (``catch_up_s``)."""

Progress = Callable[[dict[str, Any]], None]
"""Called about twice a second with the plant's progress figures."""


RX_FRAMES_COLUMN = "rx_frames"
"""Realtime ``plant_truth.csv`` column: frames of other nodes taken in at the tick
(:data:`RX_COAST` for a tick stepped late, which reads nothing and sends nothing)."""
RX_COAST = -1
"""``rx_frames`` of a tick stepped late after missed deadlines (``catch_up_ticks``)."""


def _frame_ref(msg: can.Message | None) -> dict[str, Any] | None:
    """A received frame as ``plant.json`` names it (id, extended, data hex, stamp s)."""
    if msg is None:
        return None
    return {"id": int(msg.arbitration_id), "extended": bool(msg.is_extended_id),
            "data": bytes(msg.data).hex(), "stamp": float(msg.timestamp)}


def _sil_messages(codec: Codec) -> set[str]:
    return {n for n in codec.message_names if n.startswith("SIL_")}


def plant_outputs(system: System, codec: Codec) -> list[str]:
    """Messages the plant process sends: those its DBC nodes transmit, except ``SIL_*``."""
    sil = _sil_messages(codec)
    nodes = set(system.plant_nodes)
    return [
        n for n in codec.message_names
        if n not in sil and nodes.intersection(codec.matrix.message(n).senders)
    ]


class PlantCore:
    """The plant node without a bus (see the module docstring).

    Parameters
    ----------
    system : System
        The system (gives the adapter, the command message, the DBC nodes).
    scenario : Scenario
    codec : Codec
        The system's codec.
    dt_s : float
        Base tick, s.
    """

    def __init__(self, system: System, scenario: Scenario, codec: Codec, dt_s: float) -> None:
        self.system = system
        self.codec = codec
        self.dt_s = dt_s
        self.adapter: PlantAdapter = system.plant(scenario, dt_s, codec)
        self.outputs = plant_outputs(system, codec)
        self.schedule = Periodic({n: codec.cycle_time_s(n) for n in self.outputs},
                                 tolerance_s=0.5 * dt_s)
        self.command_name = system.command_message
        self.command_id = codec.frame_id(self.command_name)
        self.command_period_s = codec.cycle_time_s(self.command_name)
        self.monitor = E2EMonitor(self.command_name, self.command_period_s,
                                  timeout_cycles=COMMAND_TIMEOUT_CYCLES)
        self.monitor.start(0.0)
        self._counters: dict[str, int] = {}
        self._modulus = {n: codec.counter_modulus(n) for n in self.outputs}
        self.faults = 0
        self._latest: object | None = None
        self._fresh = False
        self._timed_out = False
        self._armed = False  # the timeout counts once the ECU has answered once
        self.command_timeouts = 0
        self.commands_usable = 0
        self.length_errors = 0
        self.actuator_off_s: list[float] = []  # every episode's start (the first 1000)
        self._off_since: float | None = None
        self.sent_by_message: dict[str, int] = dict.fromkeys(self.outputs, 0)

    # -- frames ----------------------------------------------------------------
    def frames(self, k: int, due: Sequence[str]) -> list[can.Message]:
        """Encoded frames of the due messages at tick ``k`` (counters advanced)."""
        out: list[can.Message] = []
        enc = self.codec.encode
        for f in self.adapter.outputs(k, due, self.faults):
            name = self.codec.message_name(type(f))
            mod = self._modulus[name]
            if mod:
                c = (self._counters.get(name, -1) + 1) % mod
                self._counters[name] = c
                out.append(enc(f, counter=c))
            else:
                out.append(enc(f))
            self.sent_by_message[name] += 1
        return out

    def due_at_tick(self, k: int) -> list[str]:
        """Messages due at tick ``k`` in simulated time."""
        return self.schedule.due_at_tick(k, self.dt_s)

    # -- command receiver ------------------------------------------------------
    def receive(self, msg: can.Message, t: float) -> str | None:
        """Take in one received frame at time ``t`` (s); its message name, or None if unknown."""
        try:
            d = self.codec.decode(msg)
        except CodecError:
            name = self.codec.name_of_id(msg.arbitration_id) if not msg.is_extended_id else None
            if name == self.command_name:
                self.length_errors += 1
                self.faults |= RECEIVER_FAULT_LENGTH
            return name
        if d.name == self.command_name:
            assert d.counter is not None and d.crc_ok is not None
            st = self.monitor.on_frame(t, d.counter, d.crc_ok)
            if st is E2EStatus.CRC_ERROR:
                self.faults |= RECEIVER_FAULT_CRC
            elif st is E2EStatus.WRONG_SEQUENCE:
                self.faults |= RECEIVER_FAULT_COUNTER
            if st.usable:
                self.commands_usable += 1
                self._latest = d.frame
                self._fresh = True
                self._armed = True
                self.faults &= ~(RECEIVER_FAULT_CRC | RECEIVER_FAULT_COUNTER
                                 | RECEIVER_FAULT_LENGTH)
        return d.name

    def latch(self, t_next: float) -> None:
        """Realise the newest valid command from the next tick on (or go to the safe state)."""
        if self._armed and self.monitor.check_timeout(t_next):
            if not self._timed_out:
                self.command_timeouts += 1
                self._off_since = t_next
                if len(self.actuator_off_s) < MAX_LISTED_TIMES:
                    self.actuator_off_s.append(t_next)
            self._timed_out = True
            self.faults |= RECEIVER_FAULT_TIMEOUT
            self.adapter.command(None, self.faults)
            return
        if self._fresh and self._latest is not None:
            if self._timed_out:
                self._timed_out = False
                self.faults &= ~RECEIVER_FAULT_TIMEOUT
            self.adapter.command(self._latest, self.faults)
        else:
            self.adapter.hold(self.faults)
        self._fresh = False

    def coast(self) -> None:
        """A tick stepped late to catch up with the clock: the actuator holds its state."""
        self.adapter.hold(self.faults)

    @property
    def timed_out(self) -> bool:
        """Whether the command stream is timed out now."""
        return self._timed_out

    @property
    def actuator_off_at_s(self) -> float | None:
        """The first command timeout (actuator switched off), s; None if there was none."""
        return self.actuator_off_s[0] if self.actuator_off_s else None

    @property
    def off_since_s(self) -> float | None:
        """Start of the current timeout (actuator off), s; None while commands flow."""
        return self._off_since if self._timed_out else None

    def step(self) -> None:
        """Advance the plant one tick."""
        self.adapter.step()

    def truth(self) -> Sequence[float]:
        """Plant truth at the current tick."""
        return self.adapter.truth()


@dataclass
class PlantResult:
    """What the plant node reports when it ends (written to ``plant.json``).

    ``frames_sent`` counts each frame once (the original transmission);
    ``frames_resent`` the copies sent again on request. ``ecu_restarts``: per
    restart of a killed ECU (lockstep), when it was lost and taken back (s);
    ``faults``: what the fault injector did to the plant's frames.
    ``inverter_off_at_s``: the first command timeout (actuator switched off), s;
    ``inverter_off_s``: the start of every such episode (the first 1000), s.
    ``catch_up_ticks`` (realtime): ticks stepped late, without frames, after
    deadlines the plant missed, so that its simulated time stays on the clock;
    ``catch_up_s``: the simulated times of those ticks (the first 1000), s.
    ``late_at_end`` (realtime): the command stream was timed out at the last tick
    and a command came within :data:`END_LIVENESS_S` after it (a late ECU, not
    a lost one). ``rx_before_first_tick`` (realtime): frames of other nodes taken
    in before the first tick (at time 0); ``plant_truth.csv``'s column
    ``rx_frames`` counts those taken in at each tick, and ``rx_first`` /
    ``rx_last`` name the first and the last of them (id, extended, data, receive
    stamp), so that a replay reads every frame at the tick the plant read it.
    """

    ticks: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    frames_sent: int = 0
    frames_sent_by_message: dict[str, int] = field(default_factory=dict)
    frames_resent: int = 0
    frames_received: int = 0
    retransmissions: int = 0
    resend_requests: int = 0
    lost_frames_recovered: int = 0
    unrecovered_losses: int = 0
    peer_lost_at_s: float | None = None
    command_timeouts: int = 0
    own_stalls: dict[str, float | int] = field(default_factory=dict)
    command_crc_errors: int = 0
    command_sequence_errors: int = 0
    command_repeats: int = 0
    command_length_errors: int = 0
    inverter_off_at_s: float | None = None
    inverter_off_s: list[float] = field(default_factory=list)
    catch_up_ticks: int = 0
    catch_up_s: list[float] = field(default_factory=list)
    late_at_end: bool = False
    rx_before_first_tick: int = 0
    rx_first: dict[str, Any] | None = None
    rx_last: dict[str, Any] | None = None
    ecu_restarts: list[dict[str, float]] = field(default_factory=list)
    faults: list[dict[str, Any]] = field(default_factory=list)
    ecu_status_frames: int = 0
    backlog_cycles: int = 0
    waits: dict[str, int] = field(default_factory=dict)
    end_reason: str = "end of scenario"
    timing: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dict(self.__dict__)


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


class PlantNode:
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
    ) -> None:
        self.bus = bus
        self.scenario = scenario
        self.mode = mode
        self.out_dir = out_dir
        self.stop = stop
        self.dt_s = dt_s
        self.system = system or systems.get(scenario.system)
        self.codec = codec or systems.codec_for(self.system)
        self.core = PlantCore(self.system, scenario, self.codec, dt_s)
        self.peer_pid = peer_pid
        self.peer_timeout_s = peer_timeout_s
        self.clock = clock
        self.rt_priority = rt_priority
        if not (math.isfinite(pace) and pace > 0.0):
            raise ValueError(f"pace must be a finite value > 0, got {pace}")
        self.pace = pace
        self.progress = progress
        path: SendPath = faults or TransportFaults()
        self.injector: FaultInjector | None = None
        if scenario.faults:
            self.injector = FaultInjector("plant", scenario, self.system, self.codec,
                                          lockstep=mode is Mode.LOCKSTEP, inner=path)
            if self.injector.active:
                path = self.injector
        self.faults: SendPath = path
        self._idle = self.injector.idle if path is self.injector else None
        self.peer_alive = peer_alive
        kill = ecu_kill(scenario)
        self._rejoin_at = (None if kill is None or kill.restart_after_s is None
                           else kill.start_s + kill.restart_after_s)
        self.now = 0.0
        """The node's current time (simulated seconds), for the send path."""
        self.result = PlantResult()
        self.n_ticks = round(scenario.duration_s / dt_s)
        self.answer_every = max(1, round(self.core.command_period_s / dt_s))
        self._stop_sent = False
        self._t_start = 0.0
        self._next_progress = 0.0
        self._status_name = self.system.status_message
        self._sil_ack = self.codec.frame_id("SIL_Ack")
        self._sil_request = self.codec.frame_id("SIL_Request")
        self._sil_control = self.codec.frame_id("SIL_Control")
        # realtime: which tick read which frame is wall timing; the truth says it
        rx = [RX_FRAMES_COLUMN] if mode is Mode.REALTIME else []
        self._truth = _Truth(out_dir / "plant_truth.csv" if out_dir is not None else None,
                             [*self.core.adapter.truth_fields, *rx])
        self._own = frozenset(self.codec.frame_id(n) for n in [
            *plant_outputs(self.system, self.codec), *_sil_messages(self.codec)])
        self._rx_first: can.Message | None = None
        self._rx_last: can.Message | None = None

    # -- sending ---------------------------------------------------------------
    def _send(self, msgs: list[can.Message], *, resend: bool = False) -> None:
        self.faults.send(self.bus, msgs, counted=not resend, t=self.now)
        if resend:
            self.result.frames_resent += len(msgs)
        else:
            self.result.frames_sent += len(msgs)

    def _send_stop(self) -> None:
        """Tell the ECU and the recorder that the run is over (once)."""
        if self._stop_sent:
            return
        self._stop_sent = True
        reason = SIL_REASON_END if self.result.end_reason == "end of scenario" else SIL_REASON_USER
        if self.result.peer_lost_at_s is not None:
            reason = SIL_REASON_PEER_LOST
        try:
            self._send([self.codec.encode(SilControl(command=SIL_STOP, reason=reason))])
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
            r.frames_sent_by_message = dict(core.sent_by_message)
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
                if lost and self._rejoin_at is not None and t >= self._rejoin_at - 1e-9 \
                        and k % self.answer_every == 0:
                    # the killed ECU is started again: this segment starts the protocol
                    # afresh, offered (discovery) until the new ECU process answers
                    lost = False
                    self._rejoin_at = None
                    prev_tick = None
                    history.clear()
                    peer.close()
                    peer = _Peer(None, self.peer_timeout_s, self.clock)
                    self.result.ecu_restarts.append(
                        {"lost_at_s": round(float(self.result.peer_lost_at_s or t), 9),
                         "rejoined_at_s": round(t, 9)})
                    self.result.peer_lost_at_s = None
                    self.result.unrecovered_losses -= 1
                    self.result.end_reason = "end of scenario"
                answer = not lost and k % self.answer_every == 0
                if frames or answer:
                    flags = (TICK_ANSWER if answer else 0) | (
                        TICK_END if k == self.n_ticks - 1 else 0)
                    gap = 0 if prev_tick is None else k - prev_tick
                    marker = self.codec.encode(
                        SilTick(tick=k, flags=flags, count=len(frames), gap=gap))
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
        answer = _Answer(k)
        resent = False
        last_probe = self.clock()
        while True:
            if answer.complete:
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
            if not msgs:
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
                continue
            for m in msgs:
                if self._handle(m, t, k, answer, history, peer):
                    resent = True
            if answer.ack_seen and not answer.complete and not answer.asked:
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
        peer.heard()
        if aid == self._sil_request and not msg.is_extended_id:
            return self._on_request(msg, k, answer, history)
        if aid == self._sil_ack and not msg.is_extended_id:
            d = self.codec.decode(msg)
            assert isinstance(d.frame, SilAck)
            if answer is not None and d.frame.tick == answer.tick:
                answer.on_ack(d.frame.count)
            return False
        if aid == self._sil_control and not msg.is_extended_id:
            d = self.codec.decode(msg)
            assert isinstance(d.frame, SilControl)
            if d.frame.command in (2, 3):
                self.stop.set("SIL_Control stop received")
            return False
        name = self.core.receive(msg, t)
        if answer is not None:
            answer.on_frame(msg)
        if name == self._status_name:
            self.result.ecu_status_frames += 1
        return False

    def _on_request(
        self, msg: can.Message, k: int, answer: _Answer | None,
        history: OrderedDict[int, tuple[list[can.Message], float]],
    ) -> bool:
        d = self.codec.decode(msg)
        assert isinstance(d.frame, SilRequest)
        after, kind = d.frame.after_tick, d.frame.kind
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
        if answer is not None and not answer.complete and after != NO_TICK and after >= k \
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
                    away = stalls.wake(info.wake, time.thread_time(), info.idle_s)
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
        if aid == self._sil_control and not msg.is_extended_id:
            try:
                d = self.codec.decode(msg)
            except CodecError:
                return False
            if isinstance(d.frame, SilControl) and d.frame.command in (2, 3):
                self.stop.set("SIL_Control stop received")
            return False
        other = msg.is_extended_id or aid not in self._own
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


class _Answer:
    """The ECU's answer to one tick: the frames received and the ack's count."""

    __slots__ = ("asked", "expected", "segment", "tick")

    def __init__(self, tick: int) -> None:
        self.tick = tick
        self.segment = Segment()
        self.expected: int | None = None
        self.asked = False

    @property
    def ack_seen(self) -> bool:
        return self.expected is not None

    def on_ack(self, count: int) -> None:
        self.expected = count
        self.asked = False

    def on_frame(self, msg: can.Message) -> None:
        self.segment.add(msg)

    @property
    def complete(self) -> bool:
        return self.expected is not None and len(self.segment) >= self.expected

"""The ECU node: ``receive → decode → ECU software → encode → send``, for any system.

:class:`EcuCore` is the node without a bus: an ECU adapter
(:class:`steer_sil.harness.system.EcuAdapter`: the system's own ECU software or a
user's class named by ``[ecu] class``), the codec, the alive counters of the
frames it sends. It feeds every received input frame to the adapter (which does
the E2E and plausibility checks of the ECU software); a frame of an input that
cannot be decoded (wrong length) is reported to the adapter as invalid. Which
outputs are due in a cycle comes from their DBC cycle times.

:class:`EcuNode` drives the core on a bus:

* **lockstep** — event-driven by the plant (:mod:`steer_sil.harness.lockstep`):
  the frames of a segment are fed when its ``SIL_Tick`` shows it complete; on an
  ``ANSWER`` tick the ECU runs its cycle and sends its frames and
  ``SIL_Ack(k)``. A copy of a tick it has answered makes it send the same
  answer again (cached bytes); an incomplete segment makes it ask for what is
  missing; idle with an empty queue it says what it waits for
  (``SIL_Request``). Before the plant's first frame it waits as long as it
  takes (the launcher or the user supervises start-up); afterwards a plant
  silent for ``peer_timeout_s`` counts as lost.
* **realtime** — its own fixed schedule on the monotonic clock (sleep, then
  spin; ``SCHED_FIFO`` when permitted): each cycle takes in at most a bounded
  number of received frames (the output deadline comes first; a backlog is
  counted), stamps them with their arrival time (the kernel's receive time
  stamp where the bus gives one), runs the ECU software and sends the due
  outputs, scheduled on the clock (skipped cycles do not stretch their period).
"""

from __future__ import annotations

import importlib
import math
import os
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from steer_sil.harness.clock import RealtimeLoop
from steer_sil.harness.codec import Codec, CodecError
from steer_sil.harness.frames import SilAck, SilControl, SilRequest, SilTick
from steer_sil.harness.lockstep import (
    NO_TICK,
    PEER_TIMEOUT_S,
    REQUEST_FRAMES_MISSING,
    REQUEST_WAITING,
    TICK_ANSWER,
    WAITING_FIRST_S,
    WAITING_MAX_S,
    Segment,
)
from steer_sil.harness.node import Mode, Periodic, StopFlag
from steer_sil.harness.scenario import Scenario
from steer_sil.harness.system import EcuAdapter, System
from steer_sil.harness.transport import SendPath, TransportFaults, Waiter, recv_ready

__all__ = ["EcuConfigError", "EcuCore", "EcuNode", "EcuResult", "load_ecu_class", "make_ecu"]


class EcuConfigError(ValueError):
    """``[ecu] class`` names nothing importable, or not an ECU adapter."""


def load_ecu_class(path: str) -> type:
    """Import ``"package.module:ClassName"``.

    Raises
    ------
    EcuConfigError
        The module or the class cannot be found (one line with the cause).
    """
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise EcuConfigError(f"ecu class {path!r}: expected 'package.module:ClassName'")
    try:
        obj: Any = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except ImportError as e:
        raise EcuConfigError(f"ecu class {path!r}: cannot import {module_name!r}: {e}") from e
    except AttributeError:
        raise EcuConfigError(f"ecu class {path!r}: {module_name!r} has no {attr!r}") from None
    if not isinstance(obj, type):
        raise EcuConfigError(f"ecu class {path!r} is a {type(obj).__name__}, expected a class")
    return obj


def make_ecu(
    system: System, scenario: Scenario, codec: Codec, ecu_class: type | None = None
) -> EcuAdapter:
    """The ECU adapter of a run: ``ecu_class``, else ``[ecu] class``, else the system's.

    A user class is constructed as ``cls(scenario, codec)`` and must implement
    :class:`~steer_sil.harness.system.EcuAdapter` (e.g. by subclassing
    :class:`~steer_sil.harness.system.EcuBase`); its inputs and outputs must be
    messages of the system's DBC.
    """
    cls = ecu_class
    if cls is None and scenario.ecu.class_path is not None:
        cls = load_ecu_class(scenario.ecu.class_path)
    if cls is None:
        return system.ecu(scenario, codec)
    name = f"{cls.__module__}:{cls.__qualname__}"
    try:
        ecu = cls(scenario, codec)
    except (TypeError, ValueError) as e:
        raise EcuConfigError(f"ecu class {name}: cannot construct it with "
                             f"(scenario, codec): {e}") from e
    if not isinstance(ecu, EcuAdapter):
        missing = [a for a in ("inputs", "outputs", "period_s", "feed", "invalid", "cycle",
                               "stats") if not hasattr(ecu, a)]
        raise EcuConfigError(f"ecu class {name} is not an ECU adapter: it lacks "
                             f"{', '.join(missing)}")
    known = set(codec.message_names)
    for msg in (*ecu.inputs, *ecu.outputs):
        if msg not in known:
            where = codec.path.name if codec.path is not None else "the system's DBC"
            raise EcuConfigError(f"ecu class {name} names message {msg!r}, which "
                                 f"{where} does not have")
    if not (math.isfinite(ecu.period_s) and ecu.period_s > 0):
        raise EcuConfigError(f"ecu class {name}: period_s must be > 0 s, got {ecu.period_s}")
    return ecu


class EcuCore:
    """The ECU node without a bus (see the module docstring).

    Parameters
    ----------
    adapter : EcuAdapter
        The ECU software.
    codec : Codec
        The system's codec.
    dt_s : float
        Base tick of the plant, s (lockstep output schedule).
    """

    def __init__(self, adapter: EcuAdapter, codec: Codec, dt_s: float = 1e-3) -> None:
        self.adapter = adapter
        self.codec = codec
        self.dt_s = dt_s
        self.period_s = adapter.period_s
        self.inputs = frozenset(adapter.inputs)
        self._input_ids = {codec.frame_id(n): n for n in adapter.inputs}
        self.schedule = Periodic({n: _cycle(codec, n) for n in adapter.outputs},
                                 tolerance_s=0.5 * self.period_s)
        self._counters: dict[str, int] = {}
        self._modulus = {n: codec.counter_modulus(n) for n in adapter.outputs}
        self.frames_fed = 0
        self.invalid_frames = 0
        self.sent_by_message: dict[str, int] = dict.fromkeys(adapter.outputs, 0)

    def feed(self, msg: can.Message, t: float) -> bool:
        """Give a received frame to the ECU software at ``t`` (s); False if not an input."""
        if msg.is_extended_id:
            return False
        name = self._input_ids.get(msg.arbitration_id)
        if name is None:
            return False
        try:
            d = self.codec.decode(msg)
        except CodecError:
            self.invalid_frames += 1
            self.adapter.invalid(name, t, "length")
            return True
        self.frames_fed += 1
        self.adapter.feed(d, t)
        return True

    def cycle(self, t: float, due: Sequence[str]) -> list[can.Message]:
        """Run one control cycle at ``t`` (s); the encoded frames of the due outputs."""
        out: list[can.Message] = []
        enc = self.codec.encode
        for f in self.adapter.cycle(t, due):
            name = self.codec.message_name(type(f))
            mod = self._modulus.get(name, 0)
            if mod:
                c = (self._counters.get(name, -1) + 1) % mod
                self._counters[name] = c
                out.append(enc(f, counter=c))
            else:
                out.append(enc(f))
            self.sent_by_message[name] = self.sent_by_message.get(name, 0) + 1
        return out

    def due_at_tick(self, k: int) -> list[str]:
        """Outputs due at plant tick ``k`` in simulated time."""
        return self.schedule.due_at_tick(k, self.dt_s)


def _cycle(codec: Codec, name: str) -> float | None:
    try:
        return codec.cycle_time_s(name)
    except CodecError:
        return None


@dataclass
class EcuResult:
    """What the ECU node reports when it ends (written to ``ecu.json``)."""

    cycles: int = 0
    frames_sent: int = 0
    frames_sent_by_message: dict[str, int] = field(default_factory=dict)
    frames_resent: int = 0
    frames_received: int = 0
    duplicate_frames: int = 0
    answers_resent: int = 0
    requests_sent: int = 0
    invalid_frames: int = 0
    backlog_cycles: int = 0
    waits: dict[str, int] = field(default_factory=dict)
    end_reason: str = ""
    controller: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dict(self.__dict__)


class EcuNode:
    """The ECU on a bus.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (the node does not close it).
    scenario : Scenario
        Gives the system, the ECU (class, calibration, options) and fault injections.
    mode : Mode
        Time mode.
    stop : StopFlag
        Stop request.
    dt_s : float
        Base tick of the plant, s.
    system, codec : optional
        Default: the scenario's system and its codec.
    ecu_class : type, optional
        A user ECU class (overrides ``[ecu] class``).
    peer_timeout_s : float
        Liveness timeout after the plant's first frame (wall time without a frame), s.
    clock : callable
        Wall clock, s.
    allow_self_kill : bool
        Honour ``faults.ecu_kill_at_s`` by SIGKILL of this process (False in
        thread mode, where it would kill the launcher too).
    rt_priority : int
        Realtime: ``SCHED_FIFO`` priority to ask for (0: do not ask).
    pace : float
        Realtime: simulated seconds per wall second.
    faults : SendPath, optional
        The transmit path (default: straight onto the bus); e.g. a
        :class:`~steer_sil.harness.transport.TransportFaults` test hook, or a
        fault injector that edits frames in the sender's path.
    """

    def __init__(
        self,
        bus: can.BusABC,
        scenario: Scenario,
        mode: Mode,
        stop: StopFlag,
        *,
        dt_s: float = 1e-3,
        system: System | None = None,
        codec: Codec | None = None,
        ecu_class: type | None = None,
        peer_timeout_s: float = PEER_TIMEOUT_S,
        clock: Callable[[], float] = time.perf_counter,
        allow_self_kill: bool = True,
        rt_priority: int = 0,
        pace: float = 1.0,
        faults: SendPath | None = None,
    ) -> None:
        from steer_sil.harness import systems

        self.bus = bus
        self.scenario = scenario
        self.mode = mode
        self.stop = stop
        self.dt_s = dt_s
        self.system = system or systems.get(scenario.system)
        self.codec = codec or systems.codec_for(self.system)
        self.core = EcuCore(make_ecu(self.system, scenario, self.codec, ecu_class),
                            self.codec, dt_s)
        self.peer_timeout_s = peer_timeout_s
        self.clock = clock
        self.allow_self_kill = allow_self_kill
        self.rt_priority = rt_priority
        if not (math.isfinite(pace) and pace > 0.0):
            raise ValueError(f"pace must be a finite value > 0, got {pace}")
        self.pace = pace
        self.faults: SendPath = faults or TransportFaults()
        self.now = 0.0
        """The node's current time (simulated seconds), for the send path."""
        self.result = EcuResult()
        self._ids = {n: self.codec.frame_id(n)
                     for n in ("SIL_Tick", "SIL_Ack", "SIL_Control", "SIL_Request")}

    # -- output ------------------------------------------------------------------
    def _send(self, msgs: list[can.Message], *, resend: bool = False) -> None:
        self.faults.send(self.bus, msgs, counted=not resend, t=self.now)
        if resend:
            self.result.frames_resent += len(msgs)
        else:
            self.result.frames_sent += len(msgs)

    def _request(self, after: int | None, kind: int) -> None:
        """A lockstep request (protocol traffic: not counted among the frames sent)."""
        self.faults.send(self.bus, [self.codec.encode(
            SilRequest(after_tick=NO_TICK if after is None else after, kind=kind))],
            counted=False, t=self.now)
        self.result.requests_sent += 1

    def _maybe_die(self, t: float) -> None:
        kill_at = self.scenario.faults.ecu_kill_at_s
        if kill_at is not None and t >= kill_at and self.allow_self_kill:
            os.kill(os.getpid(), signal.SIGKILL)  # a crashed ECU: no goodbye, no flush

    def _is_stop(self, msg: can.Message) -> bool:
        if msg.arbitration_id != self._ids["SIL_Control"] or msg.is_extended_id:
            return False
        try:
            d = self.codec.decode(msg)
        except CodecError:
            return False
        return isinstance(d.frame, SilControl) and d.frame.command in (2, 3)

    # -- loops -------------------------------------------------------------------
    def run(self) -> EcuResult:
        """Serve until the plant stops the run (or a stop request)."""
        try:
            if self.mode is Mode.LOCKSTEP:
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            self.result.controller = dict(self.core.adapter.stats())
            self.result.frames_sent_by_message = dict(self.core.sent_by_message)
            self.result.invalid_frames = self.core.invalid_frames
            if not self.result.end_reason:
                self.result.end_reason = self.stop.reason or "stopped"
        return self.result

    def _run_lockstep(self) -> None:
        waiter = Waiter(self.bus)
        try:
            self._lockstep_loop(waiter, WAITING_FIRST_S)
        finally:
            self.result.waits = waiter.stats()

    def _lockstep_loop(self, waiter: Waiter, wait_s: float) -> None:
        core, ids, dt = self.core, self._ids, self.dt_s
        segment = Segment()
        last_complete: int | None = None
        cache: list[can.Message] = []
        cache_tick: int | None = None
        asked_after: int | None = -1
        last_rx = self.clock()
        started = False
        while not self.stop.is_set():
            msgs = waiter.wait(wait_s)
            if not msgs:
                idle = self.clock() - last_rx
                if started and idle > self.peer_timeout_s:
                    self.result.end_reason = (
                        f"plant lost: no frame for {idle:.1f} s "
                        f"(liveness timeout {self.peer_timeout_s:g} s)")
                    return
                # idle with an empty queue: say what we wait for (before the plant's
                # first frame too: its first segment may be what was lost)
                self._request(last_complete, REQUEST_WAITING)
                wait_s = min(2.0 * wait_s, WAITING_MAX_S)
                continue
            wait_s = WAITING_FIRST_S
            last_rx = self.clock()
            for msg in msgs:
                self.result.frames_received += 1
                aid = msg.arbitration_id
                if msg.is_extended_id or aid not in (ids["SIL_Tick"], ids["SIL_Control"],
                                                     ids["SIL_Ack"], ids["SIL_Request"]):
                    started = True
                    if not segment.add(msg):
                        self.result.duplicate_frames += 1
                    continue
                if aid == ids["SIL_Control"]:
                    if self._is_stop(msg):
                        self.result.end_reason = "SIL_Control stop received"
                        return
                    continue
                if aid != ids["SIL_Tick"]:
                    continue  # another ECU's ack or request
                started = True
                d = self.codec.decode(msg)
                assert isinstance(d.frame, SilTick)
                tick = d.frame
                j = tick.tick
                if last_complete is not None and j <= last_complete:
                    # a copy of a tick we hold: the plant lost (part of) our answer
                    segment.clear()
                    if cache and cache_tick == j:
                        self._send(list(cache), resend=True)
                        self.result.answers_resent += 1
                    continue
                prev_ok = (last_complete is None and tick.gap == 0) or (
                    last_complete is not None and j - tick.gap == last_complete)
                if not prev_ok or len(segment) != tick.count:
                    segment.clear()
                    if asked_after != last_complete:
                        asked_after = last_complete
                        self._request(last_complete, REQUEST_FRAMES_MISSING)
                    continue
                t = j * dt
                self.now = t
                for f in segment.take():
                    core.feed(f, t)
                last_complete = j
                asked_after = -1
                if tick.flags & TICK_ANSWER:
                    self._maybe_die(t)
                    out = core.cycle(t, core.due_at_tick(j))
                    out.append(self.codec.encode(SilAck(tick=j, count=len(out))))
                    self._send(out)
                    cache, cache_tick = out, j
                    self.result.cycles += 1

    def _run_realtime(self) -> None:
        period = self.core.period_s
        with RealtimeLoop(period / self.pace, self.rt_priority, 1 << 20) as rt:
            try:
                self._realtime_cycles(rt, period)
            finally:
                self.result.timing = rt.timing()

    def _realtime_cycles(self, rt: RealtimeLoop, period: float) -> None:
        core = self.core
        limit = max(16, 8 * len(core.inputs))
        run_t0: float | None = None
        epoch0 = 0.0
        last_rx = self.clock()
        first = True
        while not self.stop.is_set():
            info = rt.sched.wait_next()
            if first:
                epoch0 = time.time() - (time.perf_counter() - info.deadline)
                first = False
            t = info.k * period
            self.now = t
            if run_t0 is not None:
                self._maybe_die(t - run_t0)
            msgs = recv_ready(self.bus, limit)
            if len(msgs) == limit:
                self.result.backlog_cycles += 1
            if msgs:
                last_rx = self.clock()
            elif run_t0 is not None and self.clock() - last_rx > self.peer_timeout_s:
                self.result.end_reason = f"plant lost: no frame for {self.peer_timeout_s:g} s"
                return
            for msg in msgs:
                self.result.frames_received += 1
                if self._is_stop(msg):
                    self.result.end_reason = "SIL_Control stop received"
                    return
                arrival = t
                if msg.timestamp:
                    arrival = min(t, (float(msg.timestamp) - epoch0) * self.pace)
                if core.feed(msg, arrival) and run_t0 is None:
                    run_t0 = t  # the run starts with the plant's first frame
            self._send(core.cycle(t, core.schedule.due_on_clock(t)))
            self.result.cycles += 1
            rt.work.record(time.perf_counter() - info.wake)

"""The ECU process: ``receive → decode → EpsController.step → encode → send``.

The ECU node owns ``EPS_ECU`` of ``eps.dbc``. It feeds every received sensor
frame (value, alive counter, CRC result) to :class:`ecu.controller.EpsController`
— which does the E2E and plausibility checks — and sends ``ECU_MotorCmd``
every cycle and ``ECU_Status`` every 10 ms.

* **lockstep** — event-driven by the plant: after ``SIL_Tick(k)`` and every
  sensor frame due at tick k has arrived (due = cycle time from the DBC), it
  runs cycle k at simulated time ``k·dt``, sends its frames and ``SIL_Ack(k)``.
  A retransmitted tick that was already answered is answered again from the
  cache (same bytes), so a lost answer costs no determinism. Frames whose
  counter repeats the last one (retransmissions) are not fed twice.
* **realtime** — its own fixed 1 kHz schedule on the monotonic clock (sleep,
  then spin; ``SCHED_FIFO`` when permitted): drain the receive queue, step,
  send; overruns are counted. ``SIL_*`` frames are not needed.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from steer_sil.ecu.calibration import load_calibration
from steer_sil.ecu.controller import EcuOutput, EpsController
from steer_sil.harness.clock import RealtimeLoop
from steer_sil.harness.codec import (
    Codec,
    Decoded,
    EcuStatus,
    Frame,
    InvRotor,
    InvStatus,
    MotorCmd,
    SilAck,
    SilControl,
    SilTick,
    TasTorque,
    VgwVehicle,
)
from steer_sil.harness.node import Mode, StopFlag
from steer_sil.harness.scenario import Scenario
from steer_sil.harness.transport import recv_soon

__all__ = ["EcuNode", "EcuResult"]

_SENSOR_FRAMES = ("TAS_Torque", "INV_Rotor", "VGW_Vehicle", "INV_Status")


@dataclass
class EcuResult:
    """What the ECU node reports when it ends (written to ``ecu.json``)."""

    cycles: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    duplicate_frames: int = 0
    answers_resent: int = 0
    end_reason: str = ""
    controller: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dict(self.__dict__)


class EpsEcuSystem:
    """The EPS ECU software behind its CAN interface (``EPS_ECU`` of ``eps.dbc``).

    The adapter between :class:`ecu.controller.EpsController` and the node
    loop: it feeds decoded input frames to the controller and turns its output
    into ``ECU_MotorCmd`` (every cycle) and ``ECU_Status`` (every 10 ms).
    """

    dbc = "eps"
    sensor_frames = _SENSOR_FRAMES
    command_frame = "ECU_MotorCmd"

    def __init__(self, scen: Scenario, codec: Codec, tick_s: float) -> None:
        cal = load_calibration(scen.ecu.calibration)
        # command/status saturation at the frame ranges of the system's matrix
        self.limits = (
            {"current": 600.0, "field": 1000.0, "support": 20000.0, "motor": 1000.0}
            if scen.system == "ebus"
            else {"current": 204.7, "field": 1023.0, "support": 300.0, "motor": 30.0}
        )
        self.period_s = codec.cycle_time_s("ECU_MotorCmd")
        self.controller = EpsController(cal, dt_s=self.period_s, assist_enabled=scen.ecu.assist)
        self._status_every = max(1, round(codec.cycle_time_s("ECU_Status") / tick_s))

    def feed(self, d: Decoded, t: float) -> None:
        """One decoded input frame at time ``t`` (s)."""
        assert d.counter is not None and d.crc_ok is not None
        c = self.controller
        f = d.frame
        if isinstance(f, TasTorque):
            c.on_hand_torque(t, d.counter, d.crc_ok, f.hand_torque_Nm, f.status)
        elif isinstance(f, InvRotor):
            c.on_rotor(t, d.counter, d.crc_ok, f.rotor_speed_rad_s, f.rotor_angle_rad,
                       f.inverter_state)
        elif isinstance(f, VgwVehicle):
            c.on_vehicle(t, d.counter, d.crc_ok, f.vehicle_speed_kph, f.steering_wheel_angle_deg)
        elif isinstance(f, InvStatus):
            c.on_inverter_status(t, d.counter, d.crc_ok, f.ids_A, f.iqs_A, f.dc_voltage_V,
                                 f.inverter_state, f.fault_bits)

    def cycle(self, k: int, t: float) -> list[Frame]:
        """Run the control cycle at tick ``k`` (time ``t``); the frames to send."""
        y: EcuOutput = self.controller.step(t)
        lim = self.limits
        out: list[Frame] = [
            MotorCmd(
                ids_ref_A=_clip(y.ids_ref_A, lim["current"]),
                iqs_ref_A=_clip(y.iqs_ref_A, lim["current"]),
                field_angle_rad=y.field_angle_rad,
                field_speed_rad_s=_clip(y.field_speed_rad_s, lim["field"]),
                enable=y.enable,
            )
        ]
        if k % self._status_every == 0:
            out.append(
                EcuStatus(
                    state=int(y.state),
                    dtc=y.dtc,
                    support_torque_ref_Nm=_clip(y.support_torque_ref_Nm, lim["support"]),
                    motor_torque_ref_Nm=_clip(y.motor_torque_ref_Nm, lim["motor"]),
                )
            )
        return out

    def stats(self) -> dict[str, Any]:
        """Controller statistics for ``ecu.json``."""
        return self.controller.stats().to_dict()


def ecu_system(scen: Scenario, codec: Codec, tick_s: float) -> Any:
    """The ECU adapter of a scenario's system (``eps`` or ``tractor``)."""
    if scen.system == "tractor":
        import importlib

        module = importlib.import_module("steer_sil.ecu.tractor_process")
        return module.TractorEcuSystem(scen, codec, tick_s)
    return EpsEcuSystem(scen, codec, tick_s)


class EcuNode:
    """The EPS ECU on a bus.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (the node does not close it).
    scenario : Scenario
        Gives the calibration, assist on/off and fault injections.
    mode : Mode
        Time mode.
    stop : StopFlag
        Stop request.
    dt_s : float
        Control period (s).
    idle_timeout_s : float
        Lockstep: wall time without any frame after which the ECU gives up.
    clock : callable
        Wall clock (lockstep idle timeout).
    codec : Codec, optional
        Shared codec (default: a new one for ``eps.dbc``).
    allow_self_kill : bool
        Honour ``faults.ecu_kill_at_s`` by SIGKILL of this process (False in
        thread mode, where it would kill the launcher too).
    rt_priority : int
        Realtime mode: ``SCHED_FIFO`` priority to ask for (0: do not ask).
    """

    def __init__(
        self,
        bus: can.BusABC,
        scenario: Scenario,
        mode: Mode,
        stop: StopFlag,
        *,
        dt_s: float = 1e-3,
        idle_timeout_s: float = 20.0,
        clock: Callable[[], float] = time.perf_counter,
        codec: Codec | None = None,
        allow_self_kill: bool = True,
        rt_priority: int = 0,
    ) -> None:
        self.rt_priority = rt_priority
        self.bus = bus
        self.scenario = scenario
        self.mode = mode
        self.stop = stop
        self.dt_s = dt_s
        self.idle_timeout_s = idle_timeout_s
        self.clock = clock
        dbc_name = {"tractor": "tractor", "ebus": "ebus"}.get(scenario.system, "eps")
        self.codec = codec or Codec(dbc_name)
        self.allow_self_kill = allow_self_kill
        self.system = ecu_system(scenario, self.codec, dt_s)
        self.period_ticks = max(1, round(self.system.period_s / dt_s))
        self.result = EcuResult()
        self._counters: dict[str, int] = {}
        self._last_counter: dict[str, int] = {}
        self._fresh: set[str] = set()
        self._every = {
            name: max(1, round(self.codec.cycle_time_s(name) / dt_s))
            for name in self.system.sensor_frames
        }
        self._last_tick = -self.period_ticks
        self._pending_tick: int | None = None
        self._cache: list[can.Message] = []

    # -- input -------------------------------------------------------------------
    def _feed(self, d: Decoded, t: float) -> bool:
        """Give an input frame to the controller; False for a repeated counter."""
        assert d.counter is not None and d.crc_ok is not None
        if self._last_counter.get(d.name) == d.counter and d.crc_ok:
            self.result.duplicate_frames += 1
            return False
        if d.crc_ok:
            self._last_counter[d.name] = d.counter
        self.system.feed(d, t)
        return True

    # -- output ------------------------------------------------------------------
    def _frames(self, k: int, t: float) -> list[can.Message]:
        out = []
        for f in self.system.cycle(k, t):
            name = self.codec.message_name(type(f))
            c = (self._counters.get(name, -1) + 1) & 0x0F
            self._counters[name] = c
            out.append(self.codec.encode(f, counter=c))
        return out

    def _send(self, msgs: list[can.Message]) -> None:
        for m in msgs:
            self.bus.send(m)
        self.result.frames_sent += len(msgs)

    def _maybe_die(self, t: float) -> None:
        kill_at = self.scenario.faults.ecu_kill_at_s
        if kill_at is not None and t >= kill_at and self.allow_self_kill:
            os.kill(os.getpid(), signal.SIGKILL)  # a crashed ECU: no goodbye, no flush

    # -- loops -------------------------------------------------------------------
    def run(self) -> EcuResult:
        """Serve until the plant stops the run (or a stop request)."""
        try:
            if self.mode is Mode.LOCKSTEP:
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            self.result.controller = self.system.stats()
            if not self.result.end_reason:
                self.result.end_reason = self.stop.reason or "stopped"
        return self.result

    def _cycle_lockstep(self, k: int) -> None:
        t = k * self.dt_s
        self._maybe_die(t)
        frames = self._frames(k, t)
        frames.append(self.codec.encode(SilAck(tick=k)))
        self._send(frames)
        self._cache = frames
        self._last_tick = k
        self._pending_tick = None
        self._fresh.clear()
        self.result.cycles += 1

    def _due(self, k: int) -> bool:
        return all(
            name in self._fresh for name, every in self._every.items() if k % every == 0
        )

    def _run_lockstep(self) -> None:
        last_rx = self.clock()
        while not self.stop.is_set():
            msg = recv_soon(self.bus, 0.1)
            if msg is None:
                if self.clock() - last_rx > self.idle_timeout_s:
                    self.result.end_reason = (
                        f"no frame from the plant for {self.idle_timeout_s:g} s (wall)"
                    )
                    return
                continue
            last_rx = self.clock()
            self.result.frames_received += 1
            try:
                d = self.codec.decode(msg)
            except ValueError:
                continue
            name = d.name
            if name in self._every:
                if self._feed(d, (self._last_tick + self.period_ticks) * self.dt_s):
                    self._fresh.add(name)
            elif name == "SIL_Tick":
                assert isinstance(d.frame, SilTick)
                k = d.frame.tick
                if k == self._last_tick and self._cache:
                    self._send(self._cache)
                    self.result.answers_resent += 1
                elif k == self._last_tick + self.period_ticks:
                    self._pending_tick = k
            elif name == "SIL_Control":
                assert isinstance(d.frame, SilControl)
                if d.frame.command in (2, 3):
                    self.result.end_reason = "SIL_Control stop received"
                    return
            if self._pending_tick is not None and self._due(self._pending_tick):
                self._cycle_lockstep(self._pending_tick)

    def _run_realtime(self) -> None:
        period = self.system.period_s
        with RealtimeLoop(period, self.rt_priority, 1 << 20) as rt:
            try:
                self._realtime_ticks(rt, period)
            finally:
                self.result.timing = rt.timing()

    def _realtime_ticks(self, rt: RealtimeLoop, period: float) -> None:
        run_t0: float | None = None
        while not self.stop.is_set():
            info = rt.sched.wait_next()
            k = info.k
            t = k * period
            if run_t0 is not None:
                self._maybe_die(t - run_t0)
            while True:
                msg = self.bus.recv(0.0)
                if msg is None:
                    break
                self.result.frames_received += 1
                try:
                    d = self.codec.decode(msg)
                except ValueError:
                    continue
                if d.name in self._every:
                    if run_t0 is None:
                        run_t0 = t  # the run starts with the plant's first frame
                    self._feed(d, t)
                elif d.name == "SIL_Control":
                    assert isinstance(d.frame, SilControl)
                    if d.frame.command in (2, 3):
                        self.result.end_reason = "SIL_Control stop received"
                        return
            self._send(self._frames(k * self.period_ticks, t))
            self.result.cycles += 1
            rt.work.record(time.perf_counter() - info.wake)

def _clip(v: float, lim: float) -> float:
    return lim if v > lim else (-lim if v < -lim else v)

"""The plant process: ``receive → decode → step(plant) → encode → send``.

The plant node owns the sensor nodes (TAS, VGW) and the inverter (INV) of
``eps.dbc``. Each 1 ms tick it publishes the sensor frames of the plant state
at the tick, advances the plant one tick with the motor command latched at
the previous tick (zero-order hold: the command computed from tick k's
samples is realised from tick k+1, in both time modes), and latches the newest
valid command it received.

Time modes (ARCHITECTURE.md, "Time"):

* **lockstep** — simulated time. Tick k: send ``SIL_Tick(k)`` and the sensor
  frames, step the plant while the ECU computes (the two processes run in
  parallel), then wait for the ECU's answer to tick k (``ECU_MotorCmd``,
  ``ECU_Status`` when due, and ``SIL_Ack(k)``). A frame lost in transit shows up
  as a missing answer after ``ack_timeout_s`` of wall time; the plant then
  retransmits tick k unchanged (same counters, ``TickFlags`` bit 0 set) and the
  ECU answers again from its cache, so the run stays bit-identical. After
  ``max_retries`` unanswered retransmissions the ECU is declared lost: the
  plant carries on without waiting, its command monitor times out after three
  missed cycles and the inverter switches off (manual steering through the
  mechanical path), and the run ends with the reason.
* **realtime** — the monotonic clock. Tick k at ``t0 + k·dt`` (sleep, then
  spin): drain the receive queue, latch the newest valid command, publish,
  step. The ECU runs its own schedule; overruns are counted.

The command receiver applies the E2E checks of ``ecu.e2e`` (CRC, alive
counter, timeout of 3 cycles) — a failed check is counted, reported in
``INV_Status.InverterFault`` and acted on (the command is not used; on timeout
the bridge is switched off).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, ClassVar, TextIO

import can

from steer_sil.ecu.e2e import E2EMonitor, E2EStatus
from steer_sil.harness.clock import RealtimeLoop
from steer_sil.harness.codec import (
    Codec,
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
from steer_sil.plant import vehicle as _vehicle
from steer_sil.plant.car import CarParams, MovingCar
from steer_sil.plant.driver import SineReference
from steer_sil.plant.eps import EpsCommand, EpsPlant, EpsPlantParams, EpsTruth
from steer_sil.plant.track import Iso3888Course

__all__ = ["VEHICLES", "PlantNode", "PlantResult", "build_car", "build_course", "build_plant"]

VEHICLES: dict[str, _vehicle.VehicleParams] = {"touran": _vehicle.TOURAN}
"""Vehicle presets by scenario name (``[vehicle] preset``)."""

FOOTPRINT_CENTRE_AHEAD_OF_CG_M: dict[str, float] = {"touran": -0.07}
"""Where the middle of the bodywork lies ahead of the CG (m), for the cone check.

Touran 1T: overhangs ≈ 0.92 m front / 0.79 m rear (estimate from the 4.391 m length
and 2.678 m wheelbase), CG 0.45·L behind the front axle ⇒ the body centre is 0.07 m
behind the CG."""

FAULT_CMD_TIMEOUT = 0x01
FAULT_CMD_CRC = 0x02
FAULT_CMD_COUNTER = 0x04

SIL_STOP = 2
SIL_REASON_END = 1
SIL_REASON_USER = 2
SIL_REASON_PEER_LOST = 3


def build_course(scen: Scenario) -> Iso3888Course | None:
    """The course of a scenario with a ``[track]`` (None without one)."""
    if scen.track is None:
        return None
    width = VEHICLES[scen.vehicle.preset if scen.vehicle else "touran"].width_m
    return Iso3888Course(
        vehicle_width_m=width,
        entry_length_m=scen.track.entry_m,
        runout_length_m=scen.track.exit_m,
    )


def build_car(scen: Scenario) -> MovingCar | None:
    """The moving car of a scenario with a ``[vehicle]`` (None: parked)."""
    if scen.vehicle is None:
        return None
    d = scen.driver
    base = CarParams(vehicle=VEHICLES[scen.vehicle.preset])
    drv_p = dataclasses.replace(
        base.driver,
        **{
            k: v
            for k, v in (
                ("t_theta_s", d.t_theta_s),
                ("k_psi", d.k_psi),
                ("k_d", d.k_d_rad_m),
                ("preview_distance_m", d.preview_distance_m),
            )
            if v is not None
        },
    )
    params = dataclasses.replace(
        base,
        driver=drv_p,
        speed_gain_Nm_s_m=(
            base.speed_gain_Nm_s_m if d.speed_gain_Nm_s_m is None else d.speed_gain_Nm_s_m
        ),
    )
    course = build_course(scen)
    assert course is not None  # the scenario loader requires a track with a vehicle driver
    target = (d.target_speed_kph if d.target_speed_kph is not None else 0.0) / 3.6
    return MovingCar(
        params, course.trace, target_speed_m_s=target,
        initial_speed_m_s=scen.vehicle.initial_speed_kph / 3.6,
    )


def build_plant(scen: Scenario, dt_s: float = 1e-3) -> EpsPlant:
    """The plant of a scenario (system ``eps``): parked with a sine, or a moving car."""
    d = scen.driver
    params = EpsPlantParams()
    if d.max_hand_torque_Nm is not None:
        params = dataclasses.replace(
            params, hand=dataclasses.replace(params.hand, max_torque_Nm=d.max_hand_torque_Nm)
        )
    car = build_car(scen)
    if car is not None:
        return EpsPlant(params=params, dt_s=dt_s, substeps=scen.plant.substeps, car=car)
    ref = SineReference(
        amplitude_deg=d.amplitude_deg,
        frequency_hz=d.frequency_hz,
        start_s=d.start_s,
        fade_in_s=d.fade_in_s,
    )
    return EpsPlant(
        params=params,
        reference=ref,
        dt_s=dt_s,
        substeps=scen.plant.substeps,
        vehicle_speed_kph=scen.plant.vehicle_speed_kph,
    )


class EpsPlantSystem:
    """The EPS plant behind its CAN nodes (TAS, INV, VGW of ``eps.dbc``).

    The adapter between :class:`plant.eps.EpsPlant` and the node loop: which
    frames the plant's nodes send at a tick, and how a received motor command
    is realised. The node loop (:class:`PlantNode`) is the same for every system.
    """

    dbc = "eps"
    command_frame = "ECU_MotorCmd"
    status_frame = "ECU_Status"
    realtime_row_frame = "TAS_Torque"

    # sensor saturation at the frame ranges (eps.dbc), like a real sensor
    limits: ClassVar[Mapping[str, float]] = MappingProxyType(
        {"hand": 20.0, "speed": 650.0, "current": 204.7, "wheel": 3000.0}
    )

    def __init__(self, scen: Scenario, dt_s: float, codec: Codec) -> None:
        self.plant: Any = self._build(scen, dt_s)
        self.command_period_ticks = max(1, round(codec.cycle_time_s("ECU_MotorCmd") / dt_s))
        self.status_period_ticks = max(1, round(codec.cycle_time_s("ECU_Status") / dt_s))
        self._slow = max(1, round(codec.cycle_time_s("VGW_Vehicle") / dt_s))
        self.truth_fields: tuple[str, ...] = EpsTruth._fields

    def _build(self, scen: Scenario, dt_s: float) -> Any:
        return build_plant(scen, dt_s)

    def frames(self, k: int, fault_bits: int) -> list[Frame]:
        """Sensor frames due at tick ``k`` (the plant state at that tick)."""
        s = self.plant.sensors()
        lim = self.limits
        out: list[Frame] = [
            TasTorque(hand_torque_Nm=_clip(s.hand_torque_Nm, lim["hand"]), status=0),
            InvRotor(
                rotor_speed_rad_s=_clip(s.rotor_speed_rad_s, lim["speed"]),
                rotor_angle_rad=s.rotor_angle_rad,
                inverter_state=s.inverter_state,
            ),
        ]
        if k % self._slow == 0:
            out.append(
                VgwVehicle(
                    vehicle_speed_kph=s.vehicle_speed_kph,
                    steering_wheel_angle_deg=_clip(s.steering_wheel_angle_deg, lim["wheel"]),
                )
            )
            out.append(
                InvStatus(
                    ids_A=_clip(s.ids_A, lim["current"]),
                    iqs_A=_clip(s.iqs_A, lim["current"]),
                    dc_voltage_V=s.dc_voltage_V,
                    inverter_state=s.inverter_state,
                    fault_bits=(s.inverter_fault_bits | fault_bits) & 0xFF,
                )
            )
        return out

    def latch(self, cmd: Frame | None, fault_bits: int) -> None:
        """Realise ``cmd`` from the next tick on; None: command lost → bridge off."""
        if cmd is None:
            self.plant.apply_command(None, fault_bits=fault_bits)
            return
        assert isinstance(cmd, MotorCmd)
        self.plant.apply_command(
            EpsCommand(
                ids_ref_A=cmd.ids_ref_A,
                iqs_ref_A=cmd.iqs_ref_A,
                field_angle_rad=cmd.field_angle_rad,
                field_speed_rad_s=cmd.field_speed_rad_s,
                enable=cmd.enable,
            ),
            fault_bits=fault_bits,
        )

    def hold(self, fault_bits: int) -> None:
        """No new command this tick: keep the last one, update the fault flags."""
        self.plant.fault_bits = (self.plant.fault_bits & 0x08) | fault_bits

    def step(self) -> None:
        """Advance the plant one tick."""
        self.plant.step()

    def truth(self) -> tuple[float, ...]:
        """Plant truth at the current tick (columns :attr:`truth_fields`)."""
        return tuple(self.plant.truth())


class EbusPlantSystem(EpsPlantSystem):
    """The electric-bus steering drive behind the same nodes (``ebus.dbc``, paper 001).

    Same frames and command as the EPS (the same ECU software runs it), with the
    bus plant :class:`plant.ebus.EbusPlant` and the bus matrix's ranges.
    """

    dbc = "ebus"
    limits: ClassVar[Mapping[str, float]] = MappingProxyType(
        {"hand": 100.0, "speed": 400.0, "current": 600.0, "wheel": 3000.0}
    )

    def __init__(self, scen: Scenario, dt_s: float, codec: Codec) -> None:
        from steer_sil.plant.ebus import EbusTruth

        super().__init__(scen, dt_s, codec)
        self.truth_fields = EbusTruth._fields

    def _build(self, scen: Scenario, dt_s: float) -> Any:
        from steer_sil.plant.ebus import E19101, EbusPlant, TorqueStep

        eb = scen.ebus
        assert eb is not None
        return EbusPlant(
            params=E19101.with_gear(eb.gear),
            driver=TorqueStep(eb.driver_torque_Nm, start_s=eb.torque_start_s),
            dt_s=dt_s,
        )


PlantSystem = EpsPlantSystem
"""The plant systems share this interface (duck-typed; see :func:`plant_system`)."""


def plant_system(scen: Scenario, dt_s: float, codec: Codec | None = None) -> Any:
    """The plant adapter of a scenario's system (``eps`` or ``tractor``)."""
    if scen.system == "tractor":
        import importlib

        module = importlib.import_module("steer_sil.plant.tractor_process")
        return module.TractorPlantSystem(scen, dt_s, codec or Codec("tractor"))
    if scen.system == "ebus":
        return EbusPlantSystem(scen, dt_s, codec or Codec("ebus"))
    return EpsPlantSystem(scen, dt_s, codec or Codec("eps"))


def system_dbc(scen: Scenario) -> str:
    """Name of the CAN matrix of a scenario's system."""
    return {"tractor": "tractor", "ebus": "ebus"}.get(scen.system, "eps")


@dataclass
class PlantResult:
    """What the plant node reports when it ends (written to ``plant.json``)."""

    ticks: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    frames_sent: int = 0
    frames_received: int = 0
    retransmissions: int = 0
    lost_frames_recovered: int = 0
    unrecovered_losses: int = 0
    peer_lost_at_s: float | None = None
    command_timeouts: int = 0
    command_crc_errors: int = 0
    command_sequence_errors: int = 0
    command_repeats: int = 0
    inverter_off_at_s: float | None = None
    ecu_status_frames: int = 0
    end_reason: str = "end of scenario"
    timing: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dict(self.__dict__)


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
        Base tick (s).
    ack_timeout_s : float
        Lockstep: wall time to wait for the ECU's answer before retransmitting.
    max_retries : int
        Lockstep: retransmissions before the ECU is declared lost.
    clock : callable
        Wall clock for the realtime factor and realtime scheduling.
    codec : Codec, optional
        Shared codec (default: a new one for ``eps.dbc``).
    rt_priority : int
        Realtime mode: ``SCHED_FIFO`` priority to ask for (0: do not ask).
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
        ack_timeout_s: float = 0.25,
        max_retries: int = 8,
        clock: Callable[[], float] = time.perf_counter,
        codec: Codec | None = None,
        rt_priority: int = 0,
    ) -> None:
        self.bus = bus
        self.scenario = scenario
        self.mode = mode
        self.rt_priority = rt_priority
        self.out_dir = out_dir
        self.stop = stop
        self.dt_s = dt_s
        self.ack_timeout_s = ack_timeout_s
        self.max_retries = max_retries
        self.clock = clock
        self.codec = codec or Codec(system_dbc(scenario))
        self.system = plant_system(scenario, dt_s, self.codec)
        self.result = PlantResult()
        self.n_ticks = round(scenario.duration_s / dt_s)
        self._counters: dict[str, int] = {}
        sysm = self.system
        self._cmd_period = sysm.command_period_ticks
        self._cmd_monitor = E2EMonitor(
            sysm.command_frame, self._cmd_period * dt_s, timeout_cycles=3
        )
        self._latest_cmd: Frame | None = None
        self._cmd_fresh = False
        self._cmd_timed_out = False
        self._cmd_armed = False  # the timeout counts once the ECU has answered once
        self._fault_bits = 0
        self._dropped = False
        self._pending_drop: list[can.Message] = []
        self._stop_sent = False
        self._truth_fh: TextIO | None = None
        self._truth: Any = None

    # -- frames ------------------------------------------------------------------
    def _next_counter(self, name: str) -> int:
        c = (self._counters.get(name, -1) + 1) & 0x0F
        self._counters[name] = c
        return c

    def _sensor_frames(self, k: int) -> list[can.Message]:
        enc = self.codec.encode
        names = self.codec.message_name
        frames = [
            enc(f, counter=self._next_counter(names(type(f))))
            for f in self.system.frames(k, self._fault_bits)
        ]
        f = self.scenario.faults
        if (
            not self._dropped
            and f.drop_frame is not None
            and f.drop_at_s is not None
            and k * self.dt_s >= f.drop_at_s
        ):
            kept = [m for m in frames if self.codec.name_of_id(m.arbitration_id) != f.drop_frame]
            if len(kept) != len(frames):
                self._dropped = True
                self._pending_drop = [m for m in frames if m not in kept]
                return kept
        return frames

    def _send(self, msgs: list[can.Message]) -> None:
        for m in msgs:
            self.bus.send(m)
        self.result.frames_sent += len(msgs)

    # -- receive side ------------------------------------------------------------
    def _handle(self, msg: can.Message, t: float, k: int, answer: dict[str, bool]) -> None:
        self.result.frames_received += 1
        try:
            d = self.codec.decode(msg)
        except ValueError:
            return  # not a frame of this matrix (another node's traffic)
        if d.name == self.system.command_frame:
            assert d.counter is not None and d.crc_ok is not None
            st = self._cmd_monitor.on_frame(t, d.counter, d.crc_ok)
            if st is E2EStatus.CRC_ERROR:
                self._fault_bits |= FAULT_CMD_CRC
            elif st is E2EStatus.WRONG_SEQUENCE:
                self._fault_bits |= FAULT_CMD_COUNTER
            if st.usable:
                self._latest_cmd = d.frame
                self._cmd_fresh = True
                self._cmd_armed = True
                self._fault_bits &= ~(FAULT_CMD_CRC | FAULT_CMD_COUNTER)
            if st is not E2EStatus.REPEATED:
                answer["cmd"] = True
        elif d.name == self.system.status_frame:
            self.result.ecu_status_frames += 1
            answer["status"] = True
        elif d.name == "SIL_Ack":
            assert isinstance(d.frame, SilAck)
            if d.frame.tick == k:
                answer["ack"] = True
        elif d.name == "SIL_Control":
            assert isinstance(d.frame, SilControl)
            if d.frame.command in (2, 3):
                self.stop.set("SIL_Control stop received")

    def _latch(self, t_next: float) -> None:
        """Apply the newest valid command from the next tick on (or switch off)."""
        if self._cmd_armed and self._cmd_monitor.check_timeout(t_next):
            if not self._cmd_timed_out:
                self.result.command_timeouts += 1
                self.result.inverter_off_at_s = t_next  # the latest switch-off
            self._cmd_timed_out = True
            self._fault_bits |= FAULT_CMD_TIMEOUT
            self.system.latch(None, self._fault_bits)
            return
        if self._cmd_fresh and self._latest_cmd is not None:
            if self._cmd_timed_out:
                self._cmd_timed_out = False
                self._fault_bits &= ~FAULT_CMD_TIMEOUT
            self.system.latch(self._latest_cmd, self._fault_bits)
        else:
            self.system.hold(self._fault_bits)
        self._cmd_fresh = False

    # -- truth -------------------------------------------------------------------
    def _open_truth(self) -> None:
        if self.out_dir is None:
            return
        self._truth_fh = (self.out_dir / "plant_truth.csv").open(
            "w", newline="", encoding="utf-8", buffering=1 << 16
        )
        self._truth = csv.writer(self._truth_fh)
        self._truth.writerow(["wall_time_s", *self.system.truth_fields])

    def _write_truth(self, wall: float) -> None:
        if self._truth is not None:
            tr = self.system.truth()
            self._truth.writerow([f"{wall:.6f}", *(f"{v:.9g}" for v in tr)])

    def _close_truth(self) -> None:
        if self._truth_fh is not None:
            self._truth_fh.flush()
            self._truth_fh.close()
            self._truth_fh = None

    # -- loops -------------------------------------------------------------------
    def run(self) -> PlantResult:
        """Run the scenario to its end (or a stop request); returns the result."""
        self._cmd_monitor.start(0.0)
        self._open_truth()
        t_start = self.clock()
        try:
            if self.mode is Mode.LOCKSTEP:
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            self.result.wall_time_s = self.clock() - t_start
            self._send_stop()
            self.result.sim_time_s = self.result.ticks * self.dt_s
            self.result.command_crc_errors = self._cmd_monitor.crc_errors
            self.result.command_sequence_errors = self._cmd_monitor.sequence_errors
            self.result.command_repeats = self._cmd_monitor.repeats
            self._close_truth()
        return self.result

    def _send_stop(self) -> None:
        """Tell the ECU and the recorder that the run is over (once).

        Sent the moment the last tick is done, before any statistics or file
        work, so that the ECU does not take the end of the sensor frames for a
        timeout.
        """
        if self._stop_sent:
            return
        self._stop_sent = True
        reason = SIL_REASON_END if self.result.end_reason == "end of scenario" else SIL_REASON_USER
        if self.result.peer_lost_at_s is not None:
            reason = SIL_REASON_PEER_LOST
        try:
            self.bus.send(self.codec.encode(SilControl(command=SIL_STOP, reason=reason)))
        except (can.CanError, OSError):
            pass

    def _run_lockstep(self) -> None:
        dt = self.dt_s
        peer_lost = False
        for k in range(self.n_ticks):
            if self.stop.is_set():
                self.result.end_reason = f"stopped: {self.stop.reason}"
                return
            t = k * dt
            ecu_tick = k % self._cmd_period == 0
            frames = self._sensor_frames(k)
            self._write_truth(t)
            if ecu_tick:  # the ECU runs on this tick: open it with SIL_Tick
                self._send([self.codec.encode(SilTick(tick=k, flags=0)), *frames])
            else:
                self._send(frames)
            self.system.step()
            self.result.ticks = k + 1
            due_status = k % self.system.status_period_ticks == 0
            if ecu_tick and not peer_lost:
                ok = self._await_answer(k, t, due_status, frames)
                if not ok:
                    peer_lost = True
                    self.result.peer_lost_at_s = t
                    self.result.end_reason = (
                        f"ECU lost: no answer to tick {k} (t = {t:.3f} s) after "
                        f"{self.max_retries} retransmissions"
                    )
            else:
                self._drain(t, k)
            self._latch(t + dt)
            if self._truth_fh is not None and k % 1000 == 999:
                self._truth_fh.flush()

    def _drain(self, t: float, k: int) -> None:
        answer: dict[str, bool] = {}
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                return
            self._handle(msg, t, k, answer)

    def _await_answer(self, k: int, t: float, due_status: bool, frames: list[can.Message]) -> bool:
        answer: dict[str, bool] = {}
        retries = 0
        deadline = self.clock() + self.ack_timeout_s
        while True:
            complete = answer.get("ack", False) and answer.get("cmd", False) and (
                answer.get("status", False) or not due_status
            )
            if complete:
                if retries:
                    self.result.lost_frames_recovered += 1
                return True
            if self.stop.is_set():
                return True
            remaining = deadline - self.clock()
            if remaining <= 0.0:
                if retries >= self.max_retries:
                    self.result.unrecovered_losses += 1
                    return False
                retries += 1
                self.result.retransmissions += 1
                resend = [self.codec.encode(SilTick(tick=k, flags=1)), *frames]
                if self._pending_drop:
                    resend.extend(self._pending_drop)
                    self._pending_drop = []
                self._send(resend)
                deadline = self.clock() + self.ack_timeout_s
                continue
            msg = recv_soon(self.bus, min(remaining, 0.05))
            if msg is not None:
                self._handle(msg, t, k, answer)

    def _warm_up(self) -> None:
        """Run the per-tick code paths once before the schedule (first calls are slow).

        Encoding (cantools, CRC tables), the truth formatting and the plant's
        first evaluation would otherwise make tick 0 overrun in realtime mode.
        """
        for f in self.system.frames(0, 0):
            self.codec.encode(f, counter=0)
        ",".join(f"{v:.9g}" for v in self.system.truth())
        # in realtime the ECU starts first: take in its frames queued so far now,
        # not in tick 0 (hundreds of frames would make tick 0 overrun)
        self._drain(0.0, 0)

    def _run_realtime(self) -> None:
        dt = self.dt_s
        self._warm_up()
        with RealtimeLoop(dt, self.rt_priority, max(1, self.n_ticks)) as rt:
            wall0 = time.time()
            try:
                for k in range(self.n_ticks):
                    if self.stop.is_set():
                        self.result.end_reason = f"stopped: {self.stop.reason}"
                        return
                    info = rt.sched.wait_next()
                    t = k * dt
                    self._drain(t, k)
                    self._latch(t)
                    self._send(self._sensor_frames(k))
                    self._write_truth(wall0 + (info.wake - rt.sched.t0))
                    self.system.step()
                    self.result.ticks = k + 1
                    rt.work.record(time.perf_counter() - info.wake)
            finally:
                self._send_stop()
                self.result.timing = rt.timing()
                if self._cmd_timed_out and self.result.peer_lost_at_s is None:
                    self.result.peer_lost_at_s = self.result.inverter_off_at_s
                    self.result.end_reason = (
                        f"ECU lost: {self.system.command_frame} timeout at t = "
                        f"{self.result.inverter_off_at_s:.3f} s, actuator switched off"
                    )


def _clip(v: float, lim: float) -> float:
    """Saturate a sensor value at the frame's range, like a real sensor does."""
    if math.isnan(v):
        return 0.0
    return lim if v > lim else (-lim if v < -lim else v)


"""What the plant node and the ECU node set up alike: bus, scenario, system, codec, pacing,
and the send path with the scenario's fault injector in it."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import can

from steer_sil.harness import systems
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.faults.inject import FaultInjector
from steer_sil.harness.nodes.node import Mode, StopFlag
from steer_sil.harness.scenario.model import Scenario
from steer_sil.harness.systems.base import System
from steer_sil.harness.transport.sendpath import SendPath, TransportFaults

__all__ = ["NodeBase", "SendCounts"]


class SendCounts(Protocol):
    """The counts of a node's result that :meth:`NodeBase._send` keeps."""

    frames_sent: int
    frames_resent: int


class NodeBase:
    """The shared constructor parts of :class:`~steer_sil.harness.nodes.plant.PlantNode`
    and :class:`~steer_sil.harness.nodes.ecu.EcuNode` (template: a node calls
    :meth:`_setup`, builds its core, then calls :meth:`_setup_pacing` and
    :meth:`_setup_send_path`)."""

    bus: can.BusABC
    scenario: Scenario
    mode: Mode
    stop: StopFlag
    dt_s: float
    system: System
    codec: Codec
    peer_timeout_s: float
    clock: Callable[[], float]
    rt_priority: int
    pace: float
    injector: FaultInjector | None
    faults: SendPath
    now: float
    result: SendCounts

    def _setup(self, bus: can.BusABC, scenario: Scenario, mode: Mode, stop: StopFlag,
               dt_s: float, system: System | None, codec: Codec | None) -> None:
        """The bus, the scenario and its system and codec (the system's own by default)."""
        self.bus = bus
        self.scenario = scenario
        self.mode = mode
        self.stop = stop
        self.dt_s = dt_s
        self.system = system or systems.get(scenario.system)
        self.codec = codec or systems.codec_for(self.system)

    def _setup_pacing(self, peer_timeout_s: float, clock: Callable[[], float],
                      rt_priority: int, pace: float) -> None:
        """The peer timeout, the clock, the realtime priority and the pace (> 0)."""
        self.peer_timeout_s = peer_timeout_s
        self.clock = clock
        self.rt_priority = rt_priority
        if not (math.isfinite(pace) and pace > 0.0):
            raise ValueError(f"pace must be a finite value > 0, got {pace}")
        self.pace = pace

    def _setup_send_path(self, role: str, faults: SendPath | None) -> None:
        """The send path: ``faults`` (or none), behind the injector of the scenario's faults."""
        path: SendPath = faults or TransportFaults()
        self.injector = None
        if self.scenario.faults:
            self.injector = FaultInjector(role, self.scenario, self.system, self.codec,
                                          lockstep=self.mode is Mode.LOCKSTEP, inner=path)
            if self.injector.active:
                path = self.injector
        self.faults = path

    def _send(self, msgs: list[can.Message], *, resend: bool = False) -> None:
        """Send ``msgs`` through the send path at the node's time, counted as sent or resent
        (a resend is not counted again by the injector)."""
        self.faults.send(self.bus, msgs, counted=not resend, t=self.now)
        if resend:
            self.result.frames_resent += len(msgs)
        else:
            self.result.frames_sent += len(msgs)

"""The plant node's core: the plant stepped per tick with its frames in and out (no bus)."""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from steer_sil.ecu.e2e import E2EMonitor, E2EStatus
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.diag import DIAG_MESSAGES
from steer_sil.harness.nodes.node import Periodic
from steer_sil.harness.nodes.outputs import OutputEncoder
from steer_sil.harness.scenario.model import Scenario
from steer_sil.harness.systems.base import (
    RECEIVER_FAULT_COUNTER,
    RECEIVER_FAULT_CRC,
    RECEIVER_FAULT_LENGTH,
    RECEIVER_FAULT_TIMEOUT,
    PlantAdapter,
    System,
)

__all__ = ["PlantCore", "PlantResult", "Progress"]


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


def _sent_by(codec: Codec, nodes: Collection[str]) -> list[str]:
    """Messages that one of ``nodes`` transmits per the DBC, except ``SIL_*`` and ``UDS_*``.

    The diagnostic frames (:mod:`steer_sil.harness.can.diag`) are no output of a
    cycle: the ECU's diagnostic endpoint sends them.
    """
    sil = _sil_messages(codec) | set(DIAG_MESSAGES)
    wanted = set(nodes)
    return [
        n for n in codec.message_names
        if n not in sil and wanted.intersection(codec.matrix.message(n).senders)
    ]


def plant_outputs(system: System, codec: Codec) -> list[str]:
    """Messages the plant process sends: those its DBC nodes transmit (:func:`_sent_by`)."""
    return _sent_by(codec, system.plant_nodes)


def ecu_outputs(system: System, codec: Codec) -> list[str]:
    """Messages of the ECU's cycles: those its DBC nodes transmit (:func:`_sent_by`)."""
    return _sent_by(codec, system.ecu_nodes)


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
        self.encoder = OutputEncoder(codec, self.outputs)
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

    # -- frames ----------------------------------------------------------------
    def frames(self, k: int, due: Sequence[str]) -> list[can.Message]:
        """Encoded frames of the due messages at tick ``k`` (counters advanced)."""
        encode = self.encoder.encode
        message_name = self.codec.message_name
        return [encode(message_name(type(f)), f)
                for f in self.adapter.outputs(k, due, self.faults)]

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
    ``run_id``: the run's ``RunId``; ``foreign_sil_frames``: ``SIL_*`` frames of
    another run (another ``RunId``) heard and not acted on. ``diag_steps``: per
    ``[[diag]]`` step, what the plant's tester sent and reassembled
    (:meth:`~steer_sil.harness.diag.tester.StepTester.report`; empty without
    steps).
    """

    ticks: int = 0
    run_id: int = 0
    foreign_sil_frames: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    frames_sent: int = 0
    frames_sent_by_message: dict[str, int] = field(default_factory=dict)
    frames_resent: int = 0
    frames_received: int = 0
    retransmissions: int = 0
    resend_requests: int = 0
    lost_frames_recovered: int = 0
    stale_frames: int = 0
    answer_ticks: int = 0
    answered: int = 0
    answer_frames_by_message: dict[str, int] = field(default_factory=dict)
    unrecovered_losses: int = 0
    peer_lost_at_s: float | None = None
    command_timeouts: int = 0
    own_stalls: dict[str, Any] = field(default_factory=dict)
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
    diag_steps: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dict(self.__dict__)



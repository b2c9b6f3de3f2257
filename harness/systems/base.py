"""What a system is: the one interface every loop, tool and report works through.

A **system** (``eps``, ``ebus``, ``tractor``, or a user's, registered by entry
point in the group ``steer_sil.systems``; see :mod:`steer_sil.harness.systems`)
names its CAN matrix, maps its frame dataclasses onto the matrix's signals
(:class:`~steer_sil.harness.can.frames.FrameSpec`), builds its plant adapter and its
ECU adapter for a scenario, declares the scenario tables it adds, its
calibrations, evaluates its pass criteria and draws its report panels.

The node loops (:mod:`steer_sil.harness.nodes.plant`, :mod:`steer_sil.harness.nodes.ecu`),
the launcher, the analysis, the report and ``bench`` know only these
protocols; no code outside a system's own module branches on a system's name.

Adapters
--------
:class:`PlantAdapter`
    The plant behind its CAN nodes: the frames of the due messages at a tick,
    the realisation of a received command (zero-order hold from the next tick),
    one tick of simulation, and the plant truth.
:class:`EcuAdapter`
    The ECU software behind its CAN node: decoded input frames in, one control
    cycle, the frames of the due outputs out. A user's ECU implements this
    protocol (or subclasses :class:`EcuBase`) and is named in a scenario by
    ``[ecu] class = "package.module:ClassName"``.

Which messages are due is decided by the node loop from the DBC cycle times
(``GenMsgCycleTime``), on simulated time in lockstep and on the clock in
realtime, so adapters never count ticks for scheduling.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from steer_sil.harness.can.codec import Codec, Decoded
    from steer_sil.harness.can.frames import FrameSpec
    from steer_sil.harness.run.analysis import RunContext, RunData
    from steer_sil.harness.scenario.model import Scenario

__all__ = [
    "RECEIVER_FAULT_COUNTER",
    "RECEIVER_FAULT_CRC",
    "RECEIVER_FAULT_LENGTH",
    "RECEIVER_FAULT_TIMEOUT",
    "Criterion",
    "EcuAdapter",
    "EcuBase",
    "Evaluation",
    "Panel",
    "PlantAdapter",
    "Section",
    "System",
]

RECEIVER_FAULT_TIMEOUT = 0x01
"""Plant command receiver: the command stream timed out (actuator switched off)."""
RECEIVER_FAULT_CRC = 0x02
"""Plant command receiver: a command frame failed its CRC."""
RECEIVER_FAULT_COUNTER = 0x04
"""Plant command receiver: a command frame's alive counter jumped."""
RECEIVER_FAULT_LENGTH = 0x20
"""Plant command receiver: a command frame had the wrong length."""


@runtime_checkable
class PlantAdapter(Protocol):
    """A system's plant behind its CAN nodes (see the module docstring).

    Attributes
    ----------
    truth_fields : tuple of str
        Column names of :meth:`truth` (SI units in the names; the first one is
        the simulated time ``t_s``).
    """

    @property
    def truth_fields(self) -> tuple[str, ...]:
        """Column names of :meth:`truth`."""
        ...

    def outputs(self, k: int, due: Collection[str], receiver_faults: int) -> Sequence[object]:
        """Frames of the messages in ``due`` at tick ``k`` (the plant state at the tick).

        ``receiver_faults`` are the plant command receiver's bits
        (``RECEIVER_FAULT_*``), for a status frame that reports them.
        """
        ...

    def command(self, frame: object | None, receiver_faults: int) -> None:
        """Realise a newly received command from the next tick on.

        ``None``: the command stream is lost (timeout): go to the actuator's
        safe state (bridge off, coils off).
        """
        ...

    def hold(self, receiver_faults: int) -> None:
        """No new command this tick: keep the last one (zero-order hold)."""
        ...

    def step(self) -> None:
        """Advance the plant by one base tick."""
        ...

    def truth(self) -> Sequence[float]:
        """Plant truth at the current tick, in the order of :attr:`truth_fields`."""
        ...


@runtime_checkable
class EcuAdapter(Protocol):
    """A system's ECU software behind its CAN node (see the module docstring).

    Attributes
    ----------
    inputs : tuple of str
        DBC messages the ECU consumes (E2E-supervised by the ECU itself).
    outputs : tuple of str
        DBC messages the ECU sends, each on its DBC cycle time.
    period_s : float
        Control period, s (the cycle time of the command message).
    """

    @property
    def inputs(self) -> tuple[str, ...]:
        """DBC messages the ECU consumes."""
        ...

    @property
    def outputs(self) -> tuple[str, ...]:
        """DBC messages the ECU sends."""
        ...

    @property
    def period_s(self) -> float:
        """Control period, s."""
        ...

    def feed(self, decoded: Decoded, t: float) -> None:
        """One decoded input frame received at time ``t`` (s)."""
        ...

    def invalid(self, name: str, t: float, reason: str) -> None:
        """A frame of input ``name`` arrived at ``t`` but could not be decoded.

        ``reason`` is ``"length"`` (payload length differs from the DBC) or
        ``"range"``; the values never reach the control software.
        """
        ...

    def cycle(self, t: float, due: Collection[str]) -> Sequence[object]:
        """Run one control cycle at time ``t`` (s); the frames of the ``due`` outputs."""
        ...

    def stats(self) -> Mapping[str, Any]:
        """Counts for ``ecu.json`` (JSON-ready)."""
        ...


class EcuBase:
    """A convenient base for user ECUs: implement :meth:`on_frame` and :meth:`step`.

    Parameters
    ----------
    scenario : Scenario
        The scenario being run (its ``[ecu]`` table, calibration, ...).
    codec : Codec
        The system's codec (message names, cycle times, DBC ranges).

    Subclasses set :attr:`inputs` and :attr:`outputs` (DBC message names) and
    implement :meth:`on_frame` (called for each decoded input frame) and
    :meth:`step` (called once per control period, returning the frames of the
    due outputs). :attr:`period_s` defaults to the cycle time of the first
    output. Frames that could not be decoded are counted in :meth:`stats`.
    """

    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()

    def __init__(self, scenario: Scenario, codec: Codec) -> None:
        self.scenario = scenario
        self.codec = codec
        if not self.outputs:
            raise TypeError(f"{type(self).__name__}.outputs must name the messages it sends")
        self.period_s: float = codec.cycle_time_s(self.outputs[0])
        self.frames_in = 0
        self.invalid_frames = 0
        self.cycles = 0

    def on_frame(self, decoded: Decoded, t: float) -> None:
        """One decoded input frame (override)."""

    def step(self, t: float, due: Collection[str]) -> Sequence[object]:
        """One control cycle; the frames of the due outputs (override)."""
        raise NotImplementedError

    # -- EcuAdapter ------------------------------------------------------------
    def feed(self, decoded: Decoded, t: float) -> None:
        """Count the frame and hand it to :meth:`on_frame`."""
        self.frames_in += 1
        self.on_frame(decoded, t)

    def invalid(self, name: str, t: float, reason: str) -> None:
        """Count a frame that could not be decoded."""
        self.invalid_frames += 1

    def cycle(self, t: float, due: Collection[str]) -> Sequence[object]:
        """Count the cycle and run :meth:`step`."""
        self.cycles += 1
        return self.step(t, due)

    def stats(self) -> Mapping[str, Any]:
        """Frames in, invalid frames and cycles."""
        return {"frames_in": self.frames_in, "invalid_frames": self.invalid_frames,
                "cycles": self.cycles}


@dataclass(frozen=True, slots=True)
class Section:
    """A scenario table a system adds (``[driver]``, ``[tractor]``, ...).

    Attributes
    ----------
    name : str
        Table name in the scenario file.
    type : type
        Frozen dataclass the table maps onto (keys are its fields).
    optional : bool
        False: an absent table is built from the dataclass defaults.
        True: an absent table is ``None`` (the system decides what that means).
    description : str
        One line for the scenario-key reference.
    """

    name: str
    type: type
    optional: bool = False
    description: str = ""


@dataclass(frozen=True, slots=True)
class Criterion:
    """One pass criterion of a run (a row of ``summary.json``'s ``criteria``).

    ``value`` and ``limit`` are JSON-ready (numbers, lists, strings or None);
    a value that could not be computed is None with ``note`` saying why.
    """

    name: str
    description: str
    value: Any
    limit: Any
    passed: bool
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        out = {"name": self.name, "description": self.description, "value": self.value,
               "limit": self.limit, "passed": bool(self.passed)}
        if self.note:
            out["note"] = self.note
        return out


@dataclass
class Evaluation:
    """A system's verdict on a run: its criteria and its metrics."""

    criteria: list[Criterion] = field(default_factory=list)
    metrics: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Panel(Protocol):
    """One report panel: a title, a relative height, and how to draw it."""

    @property
    def title(self) -> str:
        """Shown above the panel."""
        ...

    @property
    def height(self) -> float:
        """Relative height."""
        ...

    def draw(self, ax: Axes, data: RunData, summary: Mapping[str, Any]) -> None:
        """Draw onto ``ax`` (matplotlib axes)."""
        ...


@runtime_checkable
class System(Protocol):
    """What a system is (see the module docstring).

    Attributes
    ----------
    name : str
        Registry name (``scenario.system`` in scenario files).
    description : str
        One line.
    dbc : str or Path
        Bundled matrix name or DBC file path.
    frames : sequence of FrameSpec
        The mapping of the system's frame dataclasses onto the DBC (every DBC
        message except the harness's ``SIL_*`` frames).
    plant_nodes, ecu_nodes : tuple of str
        DBC nodes played by the plant process and by the ECU process.
    command_message : str
        The ECU's command to the plant (supervised by the plant: CRC, counter,
        timeout; its cycle time is the ECU's control period).
    status_message : str
        The ECU's status frame (decoded into series for the analysis).
    row_message : str
        Opens a row of ``decoded_signals.csv`` in realtime mode.
    sections : sequence of Section
        Scenario tables the system adds.
    ecu_options : type or None
        Dataclass of the system's own ``[ecu]`` keys (besides ``calibration``
        and ``class``), or None.
    criteria : type
        Dataclass of the system's own ``[criteria]`` keys.
    default_calibration : str
        Bundled calibration used when the scenario names none.
    """

    name: str
    description: str
    dbc: str | Path
    frames: Sequence[FrameSpec]
    plant_nodes: tuple[str, ...]
    ecu_nodes: tuple[str, ...]
    command_message: str
    status_message: str
    row_message: str
    sections: Sequence[Section]
    ecu_options: type | None
    criteria: type
    default_calibration: str

    def calibrations(self) -> Mapping[str, str]:
        """Bundled calibration names and one-line descriptions."""
        ...

    def load_calibration(self, name_or_path: str) -> object:
        """Load a calibration strictly (raise ``CalibrationError`` on a bad one)."""
        ...

    def check(self, scenario: Scenario) -> None:
        """Cross-key checks of a loaded scenario (raise ``ScenarioError``)."""
        ...

    def plant(self, scenario: Scenario, dt_s: float, codec: Codec) -> PlantAdapter:
        """The plant adapter for a scenario, with base tick ``dt_s`` (s)."""
        ...

    def ecu(self, scenario: Scenario, codec: Codec) -> EcuAdapter:
        """The system's own ECU adapter for a scenario."""
        ...

    def evaluate(self, data: RunData, scenario: Scenario, ctx: RunContext) -> Evaluation:
        """The system's criteria and metrics of a run."""
        ...

    def panels(self, scenario: Scenario) -> Sequence[Panel]:
        """The report panels for a scenario's run, top to bottom."""
        ...

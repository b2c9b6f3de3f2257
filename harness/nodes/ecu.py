"""The ECU node: ``receive → decode → ECU software → encode → send``, for any system.

:class:`EcuCore` is the node without a bus: an ECU adapter
(:class:`steer_sil.harness.systems.base.EcuAdapter`: the system's own ECU software or a
user's class named by ``[ecu] class``), the codec, the alive counters of the
frames it sends. It feeds every received input frame to the adapter (which does
the E2E and plausibility checks of the ECU software); a frame of an input that
cannot be decoded (wrong length) is reported to the adapter as invalid. Which
outputs are due in a cycle comes from their DBC cycle times.

:class:`EcuNode` drives the core on a bus:

* **lockstep** — event-driven by the plant (:mod:`steer_sil.harness.nodes.lockstep`):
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

Diagnostics: an ECU adapter with a UDS server
(:class:`~steer_sil.harness.systems.controller_ecu.Diagnosable`, the bundled ECUs) on
a matrix with the diagnostic frames serves UDS on ISO-TP
(:class:`~steer_sil.harness.diag.endpoint.DiagEndpoint`) in both time modes: the
frames of the request ids go to the endpoint, never into a lockstep segment; after
each cycle the server gets the DTC word; its time is the node's (simulated in
lockstep). A hard reset (ECUReset) restarts the ECU software: a new adapter, which
sends nothing for :data:`~steer_sil.ecu.uds.RESET_TIME_S` (in lockstep: answers of
no frames), so the plant sees the command stream stop, as with a ``kill``; the
DTC memory and the calibration values written survive it.
CommunicationControl's disabled transmission leaves the cycle's frames unsent
(their alive counters run on), disabled reception leaves the inputs unfed.
With a scenario's ``[[diag]]`` steps in lockstep the plant node is the run's
tester: the request frames are then plant frames of the segments (fed to the
endpoint at the segment's tick, the endpoint served at every segment) and the
endpoint's frames part of the next answer (before its ``SIL_Ack``), so that the
diagnostic traffic is as deterministic as the rest of the run; another tester's
requests are then no part of any segment and go unanswered.

Faults: the scenario's ``[[faults]]`` on the ECU's own frames are injected in
its transmit path (:class:`~steer_sil.harness.faults.inject.FaultInjector`); a
``kill`` of the ECU ends the process with SIGKILL at its start time (lockstep:
simulated time; realtime: time since the plant's first frame reached the
ECU), like a crashed ECU; in thread mode (``virtual`` bus) the ECU thread ends
there instead. An ECU started again after such a kill (``incarnation`` 1) does
not kill itself again.
"""

from __future__ import annotations

import importlib
import importlib.util
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import can

from steer_sil.ecu.uds import RESET_TIME_S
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
    frame_record,
)
from steer_sil.harness.diag.endpoint import DiagEndpoint
from steer_sil.harness.faults.inject import ecu_kill
from steer_sil.harness.nodes.base import NodeBase
from steer_sil.harness.nodes.clock import OwnStalls, RealtimeLoop, WorkStretch
from steer_sil.harness.nodes.lockstep import (
    MAX_TRIES,
    NO_TICK,
    PEER_TIMEOUT_S,
    REQUEST_FRAMES_MISSING,
    REQUEST_WAITING,
    RETRY_TRIES,
    TICK_ANSWER,
    WAITING_FIRST_S,
    WAITING_MAX_S,
    Pool,
    decode_marker,
)
from steer_sil.harness.nodes.node import Mode, Periodic, StopFlag
from steer_sil.harness.nodes.outputs import OutputEncoder
from steer_sil.harness.scenario.model import Scenario
from steer_sil.harness.systems.base import EcuAdapter, System
from steer_sil.harness.systems.controller_ecu import Diagnosable
from steer_sil.harness.transport.io import Waiter, recv_ready
from steer_sil.harness.transport.sendpath import SendPath
from steer_sil.harness.xcp.can import XcpCanSettings
from steer_sil.harness.xcp.ecu import XcpEcu, XcpUnavailableError

__all__ = [
    "EcuConfigError",
    "EcuCore",
    "EcuNode",
    "EcuResult",
    "ecu_class_spec",
    "load_ecu_class",
    "make_ecu",
]


class EcuConfigError(ValueError):
    """``[ecu] class`` names nothing importable, or not an ECU adapter."""


_FILE_MODULES: dict[str, str] = {}
"""Modules :func:`load_ecu_class` loaded from a file: module name → absolute path."""


def _is_file_spec(module_part: str) -> bool:
    return module_part.endswith(".py") or "/" in module_part or os.sep in module_part


def _load_file_module(file: str, spec_text: str) -> ModuleType:
    """Import a Python file as a module (once per file and process)."""
    path = Path(file).resolve()
    if not path.is_file():
        raise EcuConfigError(f"ecu class {spec_text!r}: file {file!r} not found")
    for name, known in _FILE_MODULES.items():
        if known == str(path) and name in sys.modules:
            return sys.modules[name]
    base = "".join(c if c.isalnum() or c == "_" else "_" for c in path.stem) or "ecu"
    name, n = f"steer_sil_user_ecu_{base}", 1
    while name in sys.modules:
        n += 1
        name = f"steer_sil_user_ecu_{base}_{n}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise EcuConfigError(f"ecu class {spec_text!r}: {file!r} is not a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and pickling look the module up by name
    try:
        spec.loader.exec_module(module)
    except Exception as e:
        del sys.modules[name]
        raise EcuConfigError(f"ecu class {spec_text!r}: importing {file!r} failed: "
                             f"{type(e).__name__}: {e}") from e
    _FILE_MODULES[name] = str(path)
    return module


def load_ecu_class(path: str) -> type:
    """Import ``"package.module:ClassName"`` or ``"path/to/file.py:ClassName"``.

    The module form imports through ``sys.path`` (``PYTHONPATH``); the file
    form loads the file itself (a relative path is taken from the working
    directory), so an ECU needs no installation. ``ClassName`` may be dotted
    (a class nested in a class).

    Raises
    ------
    EcuConfigError
        The module, the file or the class cannot be found (one line with the cause).
    """
    module_name, sep, attr = path.rpartition(":")
    if not sep or not module_name or not attr:
        raise EcuConfigError(f"ecu class {path!r}: expected 'package.module:ClassName' or "
                             "'path/to/file.py:ClassName'")
    try:
        if _is_file_spec(module_name):
            obj: Any = _load_file_module(module_name, path)
        else:
            obj = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except ImportError as e:
        raise EcuConfigError(f"ecu class {path!r}: cannot import {module_name!r}: {e}") from e
    except AttributeError:
        raise EcuConfigError(f"ecu class {path!r}: {module_name!r} has no {attr!r}") from None
    if not isinstance(obj, type):
        raise EcuConfigError(f"ecu class {path!r} is a {type(obj).__name__}, expected a class")
    return obj


def ecu_class_spec(cls: type) -> str:
    """How another process loads ``cls``: ``"module:Class"`` or ``"/abs/file.py:Class"``.

    The module form when the module is importable by its name from ``sys.path``
    (the launcher passes its ``sys.path`` to the node processes as
    ``PYTHONPATH``) and is the same file; the file form otherwise: a script run
    as ``__main__``, a file loaded by :func:`load_ecu_class`, a test module
    imported by pytest under a name that is not importable.

    Raises
    ------
    EcuConfigError
        The class is defined inside a function (no other process can reach it),
        or its module has no file.
    """
    qual = cls.__qualname__
    where = f"{cls.__module__}:{qual}"
    if "<locals>" in qual:
        raise EcuConfigError(f"ecu class {where} is defined inside a function; the ECU "
                             "process cannot import it: define it at module level")
    module = sys.modules.get(cls.__module__)
    file = getattr(module, "__file__", None)
    if cls.__module__ != "__main__" and cls.__module__ not in _FILE_MODULES:
        try:
            spec = importlib.util.find_spec(cls.__module__)
        except (ImportError, ValueError):
            spec = None
        origin = spec.origin if spec is not None else None
        if origin is not None and (file is None or _same_file(origin, file)):
            return where
    if file is None:
        raise EcuConfigError(f"ecu class {where}: its module has no file; the ECU process "
                             "cannot import it")
    return f"{Path(file).resolve()}:{qual}"


def _same_file(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def make_ecu(
    system: System, scenario: Scenario, codec: Codec, ecu_class: type | None = None
) -> EcuAdapter:
    """The ECU adapter of a run: ``ecu_class``, else ``[ecu] class``, else the system's.

    A user class is constructed as ``cls(scenario, codec)`` and must implement
    :class:`~steer_sil.harness.systems.base.EcuAdapter` (e.g. by subclassing
    :class:`~steer_sil.harness.systems.base.EcuBase`); its inputs and outputs must be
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
        self.encoder = OutputEncoder(codec, adapter.outputs)
        self.frames_fed = 0
        self.invalid_frames = 0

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
        encoder = self.encoder
        for f in self.adapter.cycle(t, due):
            name = self.codec.message_name(type(f))
            if name not in encoder.modulus:
                raise EcuConfigError(
                    f"ECU {type(self.adapter).__name__} returned a {type(f).__name__} frame "
                    f"({name}), which is not among its outputs {list(encoder.modulus)}")
            out.append(encoder.encode(name, f))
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
    """What the ECU node reports when it ends (written to ``ecu.json``).

    ``run_id``: the ``RunId`` the ECU served (given, or adopted from the first
    ``SIL_Tick``); ``foreign_sil_frames``: ``SIL_Tick``/``SIL_Control`` frames of
    another run heard and not acted on; ``diag``: UDS requests served, responses
    sent and hard resets (only when there were any).
    """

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
    incarnation: int = 0
    faults: list[dict[str, Any]] = field(default_factory=list)
    own_stalls: dict[str, Any] = field(default_factory=dict)
    run_id: int = 0
    foreign_sil_frames: int = 0
    diag: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dict(self.__dict__)


class _KilledError(Exception):
    """The scenario's kill of the ECU, where the process cannot kill itself (a thread)."""


class EcuNode(NodeBase):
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
        Honour the scenario's ``kill`` of the ECU by SIGKILL of this process
        (False in thread mode, where it would kill the launcher too: the node
        ends its run there instead).
    rt_priority : int
        Realtime: ``SCHED_FIFO`` priority to ask for (0: do not ask).
    pace : float
        Realtime: simulated seconds per wall second.
    faults : SendPath, optional
        The transmit path (default: straight onto the bus); e.g. a
        :class:`~steer_sil.harness.transport.sendpath.TransportFaults` test hook. The
        scenario's ``[[faults]]`` on the ECU's frames are injected in front of it.
    incarnation : int
        0 for the ECU a run starts with, 1 for one started again after the
        scenario killed it (it does not kill itself again).
    run_id : int
        The run's ``RunId``: the ECU acts only on ``SIL_*`` frames of this run and
        sends it in its own. :data:`~steer_sil.harness.can.sil.NO_RUN` (an ECU
        started by hand): it adopts the ``RunId`` of the first ``SIL_Tick`` it
        hears (docs/protocol.md).
    xcp : XcpCanSettings, optional
        Serve XCP on CAN with these ids (:class:`~steer_sil.harness.xcp.ecu.XcpEcu`;
        the bundled EPS, e-bus and tractor ECUs only). Default: none, and the node is as
        without XCP. Commands are answered at the node's time when they arrive
        (lockstep: the last tick's time), a calibration write takes effect at the
        next control cycle, the DAQ frames of a cycle follow its outputs (lockstep:
        after its ``SIL_Ack``; they are no part of the answer).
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
        incarnation: int = 0,
        run_id: int = NO_RUN,
        xcp: XcpCanSettings | None = None,
    ) -> None:
        self._setup(bus, scenario, mode, stop, dt_s, system, codec)
        self.run_id = run_id
        adapter = make_ecu(self.system, scenario, self.codec, ecu_class)
        self.xcp: XcpEcu | None = None
        """The ECU's XCP slave (with ``xcp`` settings), else None."""
        if xcp is not None:
            try:
                adapter = self.xcp = XcpEcu(adapter, xcp)
            except XcpUnavailableError as e:
                raise EcuConfigError(str(e)) from None
            own = xcp_ids(self.codec.frame_ids)  # the matrix's XCP_Req / XCP_Resp
            dbc_ids = {self.codec.frame_id(n) for n in self.codec.message_names}
            for k, (name, i) in enumerate((("request", xcp.request_id),
                                           ("response", xcp.response_id))):
                if i in dbc_ids and not xcp.extended and (own is None or own[k] != i):
                    raise EcuConfigError(f"XCP {name} id 0x{i:X} is a frame of the system's "
                                         "DBC; choose another")
        self.core = EcuCore(adapter, self.codec, dt_s)
        self.allow_self_kill = allow_self_kill
        self._setup_pacing(peer_timeout_s, clock, rt_priority, pace)
        self._setup_send_path("ecu", faults)
        self.incarnation = incarnation
        kill = ecu_kill(scenario) if incarnation == 0 else None
        self._kill_at = kill.start_s if kill is not None else None
        self.now = 0.0
        """The node's current time (run time, simulated seconds), for the send path."""
        self.result: EcuResult = EcuResult(incarnation=incarnation, run_id=run_id)
        self._ids = {n: self.codec.frame_id(n)
                     for n in ("SIL_Tick", "SIL_Ack", "SIL_Control", "SIL_Request")}
        self._ecu_class = ecu_class
        self.diag: DiagEndpoint | None = None
        """The UDS server on ISO-TP (None: the ECU or its matrix has none)."""
        self._diag_ids: frozenset[int] = frozenset()
        self._reset_until: float | None = None
        self._diag_adapter: Diagnosable | None = None
        self.resets = 0
        ids = diag_ids(self.codec.frame_ids)
        adapter = self.core.adapter
        self._diag_out: list[can.Message] = []
        self._own_diag: frozenset[int] = frozenset()
        self._diag_in_segments = False
        """Lockstep with ``[[diag]]`` steps: diagnostic frames travel in segments and answers."""
        if ids is not None and isinstance(adapter, Diagnosable):
            server = adapter.uds_server()
            server.power_up(0.0)
            self._diag_in_segments = mode is Mode.LOCKSTEP and bool(scenario.diag)
            self._own_diag = frozenset({ids.response, *(
                (self.xcp.settings.response_id,) if self.xcp is not None else ())})
            send = self._diag_out.append if self._diag_in_segments else self.bus.send
            self.diag = DiagEndpoint(server, ids, send)
            self._diag_ids = ids.all
            self._diag_adapter = adapter

    # -- diagnostics -------------------------------------------------------------
    def _cycle(self, t: float, due: Sequence[str]) -> list[can.Message]:
        """The core's cycle at ``t`` (s), with the UDS server's part (module docstring)."""
        diag = self.diag
        if diag is None:
            return self.core.cycle(t, due)
        server = diag.server
        if self._reset_until is not None:
            if t < self._reset_until - 1e-9:
                return []  # the ECU software restarts: nothing on the bus
            self._reset_until = None
            server.power_up(t)
        out = self.core.cycle(t, due)
        adapter = self._diag_adapter
        assert adapter is not None
        server.cycle(t, adapter.uds_dtc_word(), adapter.uds_values)
        return out if server.tx_enabled else []

    def _diag_frame(self, msg: can.Message) -> bool:
        """A diagnostic frame: to the endpoint (a request) or ignored (a response); True."""
        if msg.is_extended_id or msg.arbitration_id not in self._diag_ids:
            return False
        diag = self.diag
        if diag is not None and self._reset_until is None:
            diag.feed(msg)
        return True

    def _serve_diag(self, t: float) -> None:
        """Move the endpoint at node time ``t`` (s); a hard reset it answered starts here."""
        diag = self.diag
        if diag is None or self._reset_until is not None:
            return
        diag.service(t)
        if diag.server.reset_requested:
            diag.server.reset_requested = False
            values = diag.server.values()
            self.core.adapter = make_ecu(self.system, self.scenario, self.codec,
                                         self._ecu_class)
            adapter = self.core.adapter
            if not isinstance(adapter, Diagnosable):  # the same class as before
                raise EcuConfigError(f"ECU {type(adapter).__name__} lost its diagnostics")
            for name, value in values.items():
                adapter.apply_calibration(name, value)
            self._diag_adapter = adapter
            self._reset_until = t + RESET_TIME_S
            self.resets += 1

    def _diag_wait(self, wait_s: float) -> float:
        """How long the node may block: briefly while a diagnostic transfer runs."""
        diag = self.diag
        if diag is None or self._diag_in_segments:
            return wait_s  # served at the segments' ticks
        return min(wait_s, 1e-3) if diag.busy else wait_s

    def _diag_answer(self) -> list[can.Message]:
        """The endpoint's frames since the last answer (diagnostics in segments)."""
        out = list(self._diag_out)
        self._diag_out.clear()
        return out

    # -- output ------------------------------------------------------------------
    def _send_xcp(self, msgs: list[can.Message]) -> None:
        """XCP responses and DAQ frames (not counted among the frames sent)."""
        if msgs:
            self.faults.send(self.bus, msgs, counted=False, t=self.now)

    def _request(self, after: int | None, kind: int) -> None:
        """A lockstep request (protocol traffic: not counted among the frames sent)."""
        self.faults.send(self.bus, [self.codec.encode(
            SilRequest(after_tick=NO_TICK if after is None else after, kind=kind,
                       run=self.run_id))],
            counted=False, t=self.now)
        self.result.requests_sent += 1

    def _maybe_die(self, t: float) -> None:
        kill_at = self._kill_at
        if kill_at is not None and t >= kill_at - 1e-9:
            if self.allow_self_kill:
                os.kill(os.getpid(), signal.SIGKILL)  # a crashed ECU: no goodbye, no flush
            raise _KilledError(f"killed by the scenario at t = {t:.3f} s (the ECU thread ends)")

    def _is_stop(self, msg: can.Message) -> bool:
        """A ``SIL_Control`` STOP/ABORT of this run (one of another run is counted).

        An ECU without a run yet (started by hand, before any ``SIL_Tick``) takes
        any run's stop: it cannot tell them apart.
        """
        if msg.arbitration_id != self._ids["SIL_Control"] or msg.is_extended_id:
            return False
        try:
            d = self.codec.decode(msg)
        except CodecError:
            return False
        if not isinstance(d.frame, SilControl):
            return False
        if self.run_id not in (NO_RUN, d.frame.run):
            self.result.foreign_sil_frames += 1
            return False
        return d.frame.command in (2, 3)

    # -- loops -------------------------------------------------------------------
    def run(self) -> EcuResult:
        """Serve until the plant stops the run (or a stop request)."""
        try:
            if self.mode is Mode.LOCKSTEP:
                self._run_lockstep()
            else:
                self._run_realtime()
        except _KilledError as e:
            self.result.end_reason = str(e)
        finally:
            if self.injector is not None:
                self.result.faults = self.injector.report()
            self.result.controller = dict(self.core.adapter.stats())
            self.result.frames_sent_by_message = dict(self.core.encoder.sent_by_message)
            if self.injector is not None:
                self.result.frames_sent_by_message = self.injector.adjust(
                    self.result.frames_sent_by_message)
            self.result.invalid_frames = self.core.invalid_frames
            diag = self.diag
            if diag is not None and (diag.requests or self.resets):
                self.result.diag = {"requests": diag.requests, "responses": diag.responses,
                                    "resets": self.resets}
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
        pool = Pool()  # plant frames no segment has taken yet
        held: SilTick | None = None  # the newest tick whose segment is not complete yet
        last_complete: int | None = None
        cache: list[can.Message] = []
        cache_tick: int | None = None
        asked_after: int | None = -1
        last_rx = self.clock()
        started = False
        stretch = WorkStretch()  # 1 unless a test stretches the work (STEER_SIL_WORK_FACTOR)
        sil = (ids["SIL_Tick"], ids["SIL_Control"], ids["SIL_Ack"], ids["SIL_Request"])
        xcp = self.xcp
        # idle means: no SIL_Tick of this run for wait_s (another run's traffic on a
        # shared bus does not count); the request goes out when the queue is empty
        idle_from = last_rx
        while not self.stop.is_set():
            msgs = waiter.wait(self._diag_wait(max(0.0, idle_from + wait_s - self.clock())))
            if self.diag is not None and self.diag.busy and not self._diag_in_segments:
                self._serve_diag(self.now)
            now = self.clock()
            if started and now - last_rx > self.peer_timeout_s:
                self.result.end_reason = (
                    f"plant lost: no SIL_Tick of this run for {now - last_rx:.1f} s "
                    f"(liveness timeout {self.peer_timeout_s:g} s)")
                return
            if not msgs:
                if now < idle_from + wait_s:
                    continue
                # idle with an empty queue: say what we wait for (before the plant's
                # first frame too: its first segment may be what was lost)
                self._request(last_complete, REQUEST_WAITING)
                wait_s = min(2.0 * wait_s, WAITING_MAX_S)
                idle_from = now
                continue
            for msg in msgs:
                self.result.frames_received += 1
                if xcp is not None and xcp.binding.accepts(msg) and not self._diag_in_segments:
                    self._send_xcp(xcp.on_frame(msg, self.now))
                    continue
                aid = msg.arbitration_id
                tick: SilTick | None
                if msg.is_extended_id or aid not in sil:
                    if self._diag_in_segments:
                        if not msg.is_extended_id and aid in self._own_diag:
                            continue  # an echo of our own response: no plant frame
                    elif self._diag_frame(msg):
                        self._serve_diag(self.now)
                        continue
                    if not pool.add(msg):
                        self.result.duplicate_frames += 1
                        continue
                    if held is None:
                        continue
                    tick = held  # a frame the held segment may have waited for
                elif aid == ids["SIL_Control"]:
                    if self._is_stop(msg):
                        self.result.end_reason = "SIL_Control stop received"
                        return
                    continue
                elif aid != ids["SIL_Tick"]:
                    continue  # another ECU's ack or request
                else:
                    tick = decode_marker(self.codec, msg, SilTick, "the plant")
                    if self.run_id == NO_RUN and tick.run != NO_RUN:
                        self.run_id = self.result.run_id = tick.run  # started by hand: adopt
                    if tick.run != self.run_id:
                        self.result.foreign_sil_frames += 1  # another run's plant
                        continue
                    started = True
                    wait_s = WAITING_FIRST_S
                    last_rx = idle_from = self.clock()
                    j = tick.tick
                    if last_complete is not None and j <= last_complete:
                        # a copy of a tick we hold: the plant lost (part of) our answer
                        if cache and cache_tick == j:
                            self._send(list(cache), resend=True)
                            self.result.answers_resent += 1
                        continue
                j = tick.tick
                prev_ok = (last_complete is None and tick.gap == 0) or (
                    last_complete is not None and j - tick.gap == last_complete)
                frames = pool.take(tick.count, tick.digest, RETRY_TRIES if tick is held
                                   else MAX_TRIES) if prev_ok else None
                if frames is None:
                    if tick is not held:
                        pool.age()  # a new marker whose frames were not taken
                    held = tick if prev_ok else None
                    if asked_after != last_complete:
                        asked_after = last_complete
                        self._request(last_complete, REQUEST_FRAMES_MISSING)
                    continue
                held = None
                self.result.duplicate_frames += len(pool.drain_dropped())
                t_work = time.perf_counter()
                t = j * dt
                self.now = t
                diag = self.diag
                if diag is None or (diag.server.rx_enabled and self._reset_until is None):
                    for f in frames:
                        if not (self._diag_in_segments and (
                                f.arbitration_id in self._diag_ids
                                or (xcp is not None and xcp.binding.accepts(f)))):
                            core.feed(f, t)
                if self._diag_in_segments:
                    for f in frames:
                        if xcp is not None and xcp.binding.accepts(f):
                            self._diag_out.extend(xcp.on_frame(f, t))
                        elif f.arbitration_id in self._diag_ids and not f.is_extended_id:
                            self._diag_frame(f)
                    self._serve_diag(t)
                last_complete = j
                asked_after = -1
                if tick.flags & TICK_ANSWER:
                    self._maybe_die(t)
                    out = self._cycle(t, core.due_at_tick(j))
                    if self._diag_in_segments:  # the diagnostic frames of the tick, and DAQ
                        out = [*out, *self._diag_answer(),
                               *(xcp.take_daq() if xcp is not None else ())]
                    out = canonical(out)
                    out.append(self.codec.encode(SilAck(
                        tick=j, count=len(out), digest=digest(frame_record(m) for m in out),
                        run=self.run_id)))
                    self._send(out)
                    if xcp is not None and not self._diag_in_segments:
                        self._send_xcp(xcp.take_daq())
                    cache, cache_tick = out, j
                    self.result.cycles += 1
                    if self.diag is not None and not self.diag.idle \
                            and not self._diag_in_segments:
                        self._serve_diag(t)
                stretch(t_work)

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
        d0 = 0.0
        last_rx = self.clock()
        first = True
        # the ECU software runs on node time: it stands still while this process
        # itself was not running (clock.OwnStalls), so that its input timeouts count
        # only the time it could see frames; the bus schedule stays on the clock
        stalls = OwnStalls(period / self.pace, self.pace)
        self.result.own_stalls = stalls.to_dict()
        last_c = -math.inf
        xcp = self.xcp
        while not self.stop.is_set():
            info = rt.sched.wait_next()
            if first:
                epoch0 = time.time() - (time.perf_counter() - info.deadline)
                d0 = info.deadline
                first = False
            stalls.wake(epoch0 + (info.wake - d0), time.thread_time(), info.idle_s)
            t = info.k * period
            t_c = t - stalls.warp_s
            self.now = t - run_t0 if run_t0 is not None else -1.0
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
            diag_rx = False
            for msg in msgs:
                self.result.frames_received += 1
                if self._diag_ids and self._diag_frame(msg):
                    diag_rx = True
                    continue
                if self._is_stop(msg):
                    self.result.end_reason = "SIL_Control stop received"
                    return
                arrival = t_c
                if msg.timestamp:
                    stamp = float(msg.timestamp)
                    arrival = min(t_c, max(last_c, (stamp - epoch0) * self.pace
                                           - stalls.warp_at(stamp)))
                last_c = arrival
                if xcp is not None and xcp.binding.accepts(msg):
                    self._send_xcp(xcp.on_frame(msg, arrival))
                    continue
                if self.diag is not None and (not self.diag.server.rx_enabled
                                              or self._reset_until is not None):
                    continue  # reception off, or the software restarting
                if core.feed(msg, arrival) and run_t0 is None:
                    run_t0 = t  # the run starts with the plant's first frame
            if self.diag is not None and (diag_rx or not self.diag.idle):
                self._serve_diag(t_c)
            self._send(self._cycle(t_c, core.schedule.due_on_clock(t)))
            if xcp is not None:
                self._send_xcp(xcp.take_daq())
            self.result.cycles += 1
            if stalls.count != self.result.own_stalls["count"]:
                self.result.own_stalls = stalls.to_dict()
            rt.end_tick(info.wake)

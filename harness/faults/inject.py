"""Faults on the bus: the ``[[faults]]`` of a scenario checked and injected in the sender's path.

A fault (:class:`~steer_sil.harness.scenario.model.FaultSpec`) acts where a real one
would: in the transmit path of the node that sends the frame (a wrong CRC, a
frozen counter, a stuck sensor value, a lost or late frame, a babbling sender,
a node that falls silent), never inside the receiver. :class:`FaultInjector`
is a :class:`~steer_sil.harness.transport.sendpath.SendPath` that wraps a node's
transmit path (the plant's for the frames of its sensor nodes, the ECU's for
its own frames); the frame edits are those of ``steer-sil log mutate``
(:func:`steer_sil.harness.faults.mutate._mutate_frame`, E2E re-signing included), so
a faulty log and a faulty run disturb frames the same way.

Lockstep (simulated time, deterministic): the injector sees each segment the
plant sends (the frames of tick k and ``SIL_Tick(k)``) and each answer of the
ECU (its frames and ``SIL_Ack(k)``); it edits, drops, delays or adds frames and
writes the closing marker again with the new frame count, so the protocol
counts what is really on the bus. A frame delayed by d goes out in the first
segment of a tick at or after t + d; a babbling sender's frames of the interval
are part of the segment that closes it. Copies sent again on request are the
same bytes as the first time (the injector keeps each tick's edited segment).
Identical frames in one segment are one frame (the lockstep transport drops
duplicates), so a fault never puts two identical frames into a segment.

Realtime: the same edits on the node's clock; delayed frames and a babbling
sender's frames also go out between the node's own sends (:meth:`FaultInjector.idle`,
called every tick).

:class:`Diagnosis` is what a system tells the fault checks about its ECU (which
frame carries the DTC word and the state, the DTC names, the safe states); a
system supplies it with an optional method ``diagnosis(scenario)``
(:func:`diagnosis_of`). The checks themselves are in
:mod:`steer_sil.harness.faults.judge`.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import can

from steer_sil.harness import systems
from steer_sil.harness.can.diag import is_diag
from steer_sil.harness.can.sil import canonical, digest, frame_record
from steer_sil.harness.faults.kinds import (
    CHECK_OF_KIND,
    DEFAULT_JUMP,
    EDIT_KINDS,
    KINDS,
    REFERENCED_KINDS,
    SIGNAL_KINDS,
    FaultSpec,
    log_fields,
)
from steer_sil.harness.faults.mutate import (
    FaultSpecError,
    LogFaultSpec,
    _compile_faults,
    _mutate_frame,
)
from steer_sil.harness.scenario.errors import ScenarioError
from steer_sil.harness.transport.sendpath import SendPath

if TYPE_CHECKING:
    from steer_sil.harness.can.codec import Codec
    from steer_sil.harness.scenario.model import Scenario
    from steer_sil.harness.systems.base import System

__all__ = [
    "CHECK_OF_KIND",
    "DEFAULT_BABBLE_HZ",
    "DEFAULT_JUMP",
    "ECU_TARGET",
    "RECORDER_TARGET",
    "Diagnosis",
    "FaultInjector",
    "check_faults",
    "default_dtc",
    "diagnosis_of",
    "ecu_kill",
    "fault_cycle_s",
    "node_messages",
    "recorder_kill",
    "sender_of",
]

ECU_TARGET = "ECU"
"""``kill`` target: the ECU process."""
RECORDER_TARGET = "recorder"
"""``kill`` target: the recorder process."""
DEFAULT_BABBLE_HZ = 5000.0
"""Frames per second of a babbling sender when ``rate_hz`` is not given."""
MAX_BABBLE_PER_SEND = 128
"""A babbling sender puts at most this many frames into one send (a lockstep segment's
frame count is 8 bits); what more would be due is not sent."""


@dataclass(frozen=True)
class Diagnosis:
    """What a system's ECU reports about faults (for :mod:`steer_sil.harness.faults.judge`).

    Attributes
    ----------
    dtc_message, dtc_signal : str
        The frame and signal that carry the full DTC word (``ECU_Diag.DTC``).
    state_message, state_signal : str
        The frame and signal that carry the ECU state (``ECU_Status.EcuState``).
    dtc_bits : mapping
        DTC name → bit value (``{"TAS_CRC": 1, ...}``).
    states : mapping
        State value → name.
    safe_states : frozenset of int
        States of the ECU's fault reaction (no control from faulty inputs).
    run_states : frozenset of int
        States of normal operation: after a fault the ECU must return to one
        (empty: the DTC word clearing is the recovery).
    latched : frozenset of str
        DTCs that stay set until the ECU restarts (no recovery expected).
    inputs : mapping
        Supervised input message → receiver check (``crc``, ``counter``,
        ``timeout``, ``range``, ``repeated``, ``length``) → DTC name.
    stuck : mapping
        ``MESSAGE.SIGNAL`` → the DTC of the plausibility check that catches a
        stuck value of it.
    report_only : frozenset of str
        Inputs whose faults are reported only, by design (no safe state).
    timeout_cycles : int
        Missed cycles of an input before its timeout.
    """

    dtc_message: str
    dtc_signal: str
    state_message: str
    state_signal: str
    dtc_bits: Mapping[str, int]
    states: Mapping[int, str]
    safe_states: frozenset[int]
    run_states: frozenset[int] = frozenset()
    latched: frozenset[str] = frozenset()
    inputs: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    stuck: Mapping[str, str] = field(default_factory=dict)
    report_only: frozenset[str] = frozenset()
    timeout_cycles: int = 3

    def bit(self, name: str) -> int:
        """The bit value of DTC ``name`` (KeyError naming the known ones)."""
        try:
            return int(self.dtc_bits[name])
        except KeyError:
            raise KeyError(f"unknown DTC {name!r}; expected one of "
                           f"{', '.join(self.dtc_bits)}") from None


def diagnosis_of(system: System, scenario: Scenario) -> Diagnosis | None:
    """The system's :class:`Diagnosis` for a scenario (its optional ``diagnosis`` method).

    None when the system declares none: its faults are injected, their DTCs and
    states are not judged.
    """
    method = getattr(system, "diagnosis", None)
    if not callable(method):
        return None
    diag = method(scenario)
    if diag is not None and not isinstance(diag, Diagnosis):
        raise TypeError(f"system {system.name!r}: diagnosis() returned a "
                        f"{type(diag).__name__}, expected a Diagnosis")
    return diag


# ----------------------------------------------------------------------- targets


def _sil(name: str) -> bool:
    """A harness frame or a diagnostic frame: no product message of a node's cycle."""
    return name.startswith("SIL_") or is_diag(name)


def node_messages(system: System, codec: Codec, node: str) -> list[str]:
    """The product messages (no ``SIL_*``) DBC node ``node`` sends."""
    return [n for n in codec.message_names
            if not _sil(n) and node in codec.matrix.message(n).senders]


def sender_of(system: System, codec: Codec, message: str) -> str:
    """``"plant"`` or ``"ecu"``: the process whose nodes send ``message``."""
    senders = set(codec.matrix.message(message).senders)
    if senders & set(system.plant_nodes):
        return "plant"
    if senders & set(system.ecu_nodes):
        return "ecu"
    raise ScenarioError(f"message {message} is sent by {', '.join(sorted(senders)) or 'no node'}"
                        ", neither a plant node nor an ECU node")


def ecu_kill(scen: Scenario) -> FaultSpec | None:
    """The scenario's ``kill`` of the ECU (at most one), or None."""
    for f in scen.faults:
        if f.kind == "kill" and f.target == ECU_TARGET:
            return f
    return None


def recorder_kill(scen: Scenario) -> FaultSpec | None:
    """The scenario's ``kill`` of the recorder, or None."""
    for f in scen.faults:
        if f.kind == "kill" and f.target == RECORDER_TARGET:
            return f
    return None


def fault_cycle_s(f: FaultSpec, system: System, codec: Codec) -> float | None:
    """Cycle time of what the fault hits: its message's, or a killed node's fastest, s."""
    if f.kind == "kill":
        if f.target == ECU_TARGET:
            return codec.cycle_time_s(system.command_message)
        if f.target == RECORDER_TARGET:
            return None
        names = node_messages(system, codec, f.target)
        cycles = [codec.cycle_time_s(n) for n in names]
        return min(cycles) if cycles else None
    try:
        return codec.cycle_time_s(f.message)
    except Exception:  # a message without a cycle time
        return None


def _frames_in(f: FaultSpec, cycle: float, duration_s: float) -> int:
    """How many frames of a message of ``cycle`` fall into the window (on its grid)."""
    end = f.until_s if f.until_s is not None else duration_s
    first = math.ceil(round(f.start_s / cycle, 9))
    last = math.ceil(round(end / cycle, 9))
    n = max(0, last - first)
    return min(n, f.frames) if f.frames is not None else n


def default_dtc(f: FaultSpec, diag: Diagnosis, system: System, codec: Codec,
                duration_s: float) -> str | None:
    """The DTC a fault should raise when the scenario names none (docs/faults.md).

    ``crc`` and ``babble`` the input's CRC DTC, ``length`` its LENGTH DTC,
    ``freeze-counter`` and ``repeat`` its REPEATED DTC, ``counter-jump`` its
    COUNTER DTC, ``out-of-range`` its range DTC, ``drop`` its TIMEOUT DTC (its
    COUNTER DTC when fewer frames than the timeout are dropped), ``delay`` its
    TIMEOUT DTC when the delay reaches the timeout (else none), ``stuck`` the
    plausibility DTC of the signal, ``kill`` of a sensor node the timeout of
    its fastest supervised message. None: no default (``offset``, ``scale``,
    ``loss``, ``kill`` of the ECU or the recorder, an unsupervised message).
    """
    if f.kind == "stuck":
        return diag.stuck.get(f.target)
    check = CHECK_OF_KIND.get(f.kind)
    if check is None:
        return None
    if f.kind == "kill":
        if f.target in (ECU_TARGET, RECORDER_TARGET):
            return None
        names = [n for n in node_messages(system, codec, f.target) if n in diag.inputs]
        if not names:
            return None
        names.sort(key=codec.cycle_time_s)
        return diag.inputs[names[0]].get("timeout")
    checks = diag.inputs.get(f.message)
    if checks is None:
        return None
    cycle = codec.cycle_time_s(f.message)
    if f.kind == "drop" and _frames_in(f, cycle, duration_s) < diag.timeout_cycles:
        check = "counter"
    if f.kind == "delay":
        assert f.delay_ms is not None
        if f.delay_ms * 1e-3 < diag.timeout_cycles * cycle:
            return ""
    return checks.get(check)


def check_faults(scen: Scenario, system: System) -> None:
    """Check a scenario's faults against its system (target, signal, DTC names); one line.

    Raises
    ------
    ScenarioError
        A target that is no message, signal or node of the system, a kind the
        target cannot take (an E2E kind on an unprotected message, a length
        equal to the DBC's), an unknown DTC name, or a reaction to judge on a
        system without a :class:`Diagnosis`.
    """

    codec = systems.codec_for(system)
    diag = diagnosis_of(system, scen)
    src = scen.source
    kills = 0
    for i, f in enumerate(scen.faults):
        where = f"{src}: faults.{i}"
        if f.kind == "kill":
            if f.target == ECU_TARGET:
                kills += 1
                if kills > 1:
                    raise ScenarioError(f"{where}: a second kill of the ECU; expected at most "
                                        "one per scenario")
            elif f.target == RECORDER_TARGET:
                if f.restart_after_s is not None:
                    raise ScenarioError(f"{where}: the recorder is not started again (its log "
                                        "would have a hole); expected no restart_after_s")
            else:
                nodes = [n for n in system.plant_nodes if node_messages(system, codec, n)]
                if f.target not in nodes:
                    raise ScenarioError(
                        f"{where}.target: kill takes {ECU_TARGET}, {RECORDER_TARGET} or a node "
                        f"the plant plays ({', '.join(nodes)}), got {f.target!r}")
        else:
            if f.message not in codec.message_names or _sil(f.message):
                names = [n for n in codec.message_names if not _sil(n)]
                raise ScenarioError(f"{where}.target: no message {f.message!r} in the "
                                    f"{system.name} matrix; expected one of {', '.join(names)}")
            try:
                sender_of(system, codec, f.message)
            except ScenarioError as e:
                raise ScenarioError(f"{where}.target: {e}") from None
            if KINDS[f.kind].edit is not None:
                try:
                    _compile_faults(codec.matrix, [_as_mutation(f)])
                except FaultSpecError as e:
                    raise ScenarioError(f"{where}: {e}") from None
        judged = any(x is not None for x in (f.dtc, f.within_cycles, f.safe_state_within_cycles,
                                             f.recover_after_frames))
        if diag is None:
            if judged:
                raise ScenarioError(f"{where}: system {system.name!r} declares no diagnosis "
                                    "(DTC frame, states): its reactions cannot be judged; "
                                    "expected only end_reason")
            continue
        if f.dtc:
            if f.dtc not in diag.dtc_bits:
                raise ScenarioError(f"{where}.dtc: unknown DTC {f.dtc!r}; expected one of "
                                    f"{', '.join(diag.dtc_bits)}")


def _as_mutation(f: FaultSpec) -> LogFaultSpec:
    """The ``log mutate`` fault of a frame-editing scenario fault (times: run time)."""
    return LogFaultSpec(kind=f.kind, message=f.message, start_s=f.start_s, end_s=f.end_s,
                        signal=f.signal if f.kind in SIGNAL_KINDS else None, **log_fields(f))


# ----------------------------------------------------------------------- injector


def _key(m: can.Message) -> tuple[int, bool, bytes]:
    return (m.arbitration_id, bool(m.is_extended_id), bytes(m.data))


def _copy(m: can.Message) -> can.Message:
    return can.Message(arbitration_id=m.arbitration_id, data=bytearray(m.data),
                       is_extended_id=m.is_extended_id, dlc=len(m.data), timestamp=m.timestamp,
                       is_fd=m.is_fd)


@dataclass
class _Fault:
    """One fault as the injector runs it."""

    index: int
    spec: FaultSpec
    ids: frozenset[int]
    compiled: Any = None  # mutate._Compiled for the frame edits
    applied: int = 0
    first_t: float | None = None
    last_t: float | None = None
    # babble
    rng: random.Random | None = None
    length: int = 8
    next_n: int = 0
    # kill of a sensor node: counters after the restart, per message id
    restart_counters: dict[int, int] = field(default_factory=dict)

    def hit(self, t: float) -> None:
        self.applied += 1
        if self.first_t is None:
            self.first_t = t
        self.last_t = t

    def active(self, t: float) -> bool:
        s = self.spec
        return s.contains(t) and (s.frames is None or self.applied < s.frames)

    def report(self) -> dict[str, Any]:
        s = self.spec
        return {"index": self.index, "kind": s.kind, "target": s.target,
                "applied": self.applied, "first_t_s": self.first_t, "last_t_s": self.last_t}


class FaultInjector:
    """A node's transmit path with the scenario's faults on the frames it sends.

    Parameters
    ----------
    role : str
        ``"plant"`` or ``"ecu"``: which faults act here (those on frames this
        process sends; ``kill`` of a sensor node on the plant).
    scenario : Scenario
    system : System
    codec : Codec
    lockstep : bool
        Lockstep: segments and answers carry a closing marker whose count is
        rewritten; realtime: frames go out on the node's clock.
    inner : SendPath
        Where the frames go (a :class:`~steer_sil.harness.transport.sendpath.TransportFaults`
        or straight onto the bus).

    Attributes
    ----------
    faults : list
        The faults acting here (empty: the injector passes everything through).
    """

    def __init__(self, role: str, scenario: Scenario, system: System, codec: Codec, *,
                 lockstep: bool, inner: SendPath) -> None:
        self.inner = inner
        self.codec = codec
        self.lockstep = lockstep
        self._tick = codec.frame_id("SIL_Tick")
        self._ack = codec.frame_id("SIL_Ack")
        self.faults: list[_Fault] = []
        for i, f in enumerate(scenario.faults):
            if f.kind == "kill":
                if role != "plant" or f.target in (ECU_TARGET, RECORDER_TARGET):
                    continue
                ids = frozenset(codec.frame_id(n) for n in node_messages(system, codec, f.target))
                self.faults.append(_Fault(i, f, ids))
                continue
            if sender_of(system, codec, f.message) != role:
                continue
            fault = _Fault(i, f, frozenset({codec.frame_id(f.message)}))
            if KINDS[f.kind].edit is not None:
                fault.compiled = _compile_faults(codec.matrix, [_as_mutation(f)])[0]
            if f.kind == "babble":
                fault.rng = random.Random(1_000_003 * (i + 1) + codec.frame_id(f.message))
                fault.length = codec.matrix.message(f.message).length
            self.faults.append(fault)
        order = {k: n for n, k in enumerate(EDIT_KINDS)}
        self._edits = sorted((f for f in self.faults if f.compiled is not None),
                             key=lambda f: (order[f.spec.kind], f.index))
        self._kills = [f for f in self.faults if f.spec.kind == "kill"]
        self._losses = [f for f in self.faults if f.spec.kind == "loss"]
        self._babble = [f for f in self.faults if f.spec.kind == "babble"]
        self._held: list[tuple[float, int, can.Message]] = []  # delayed frames
        self._seq = 0
        self._cache: dict[tuple[int, int], tuple[list[can.Message], can.Message]] = {}
        self.sent_delta: dict[str, int] = {}
        """Per message: frames on the bus minus frames the node made (drops, babble,
        delays still held; a frame of the wrong length is not a frame of its message)."""

    @property
    def active(self) -> bool:
        """Whether any fault acts on this node's frames."""
        return bool(self.faults)

    def _tally(self, msgs: Sequence[can.Message], sign: int) -> None:
        matrix = self.codec.matrix
        for m in msgs:
            mc = matrix.lookup(m)
            if mc is not None and not _sil(mc.name) and len(m.data) == mc.length:
                self.sent_delta[mc.name] = self.sent_delta.get(mc.name, 0) + sign

    def adjust(self, counts: Mapping[str, int]) -> dict[str, int]:
        """``counts`` (frames made per message) as frames on the bus (:attr:`sent_delta`)."""
        out = dict(counts)
        for name, d in self.sent_delta.items():
            out[name] = out.get(name, 0) + d
        return out

    def report(self) -> list[dict[str, Any]]:
        """Per fault: index, kind, target, frames affected, first and last affected time (s)."""
        return [f.report() for f in self.faults]

    # -- the edits ----------------------------------------------------------------
    def _edit(self, msgs: Sequence[can.Message], t: float) -> tuple[list[can.Message],
                                                                    list[can.Message]]:
        """The frames on the bus at ``t`` and the frames a loss leaves out (the first time)."""

        out: list[can.Message] = []
        lost: list[can.Message] = []
        matrix = self.codec.matrix
        for orig in msgs:
            aid = orig.arbitration_id
            m: can.Message | None = orig
            for k in self._kills:
                if aid in k.ids and not orig.is_extended_id:
                    m = self._kill(k, orig, t)
                    if m is None:
                        break
            if m is None:
                continue
            edits = [f for f in self._edits if aid in f.ids and not orig.is_extended_id
                     and (f.active(t) or (t <= f.spec.start_s and f.spec.kind in REFERENCED_KINDS))]
            if edits:
                m = _copy(m) if m is orig else m
                before = [f.compiled.result.applied for f in edits]
                mc = matrix.lookup(m)
                assert mc is not None
                new_t = _mutate_frame(m, mc, [f.compiled for f in edits], t, t)
                for f, n in zip(edits, before):
                    if f.compiled.result.applied > n:
                        f.hit(t)
                if new_t is None:
                    continue  # dropped
                if new_t > t:  # delayed
                    self._held.append((round(new_t, 9), self._seq, m))
                    self._seq += 1
                    continue
            lose = next((f for f in self._losses if aid in f.ids and not orig.is_extended_id
                         and f.active(t)), None)
            if lose is not None:
                lose.hit(t)
                lost.append(m)
            out.append(m)
        return out, lost

    def _kill(self, k: _Fault, m: can.Message, t: float) -> can.Message | None:
        """A killed sensor node: silent in the window, then its counters from 0."""
        s = k.spec
        if s.contains(t):
            k.hit(t)
            return None
        until = s.until_s
        if until is None or t < until:
            return m
        mc = self.codec.matrix.lookup(m)
        if mc is None or mc.e2e is None or len(m.data) != mc.length:
            return m
        c = k.restart_counters.get(m.arbitration_id, 0)
        k.restart_counters[m.arbitration_id] = (c + 1) % mc.e2e.counter_modulus
        out = _copy(m)
        out.data = bytearray(mc.sign(bytes(m.data), counter=c))
        return out

    def _due(self, t: float) -> list[can.Message]:
        """Delayed frames due at ``t`` and the babbling senders' frames up to ``t``."""
        out: list[can.Message] = []
        if self._held:
            self._held.sort()
            n = 0
            while n < len(self._held) and self._held[n][0] <= t + 1e-12:
                out.append(self._held[n][2])
                n += 1
            del self._held[:n]
        for b in self._babble:
            out.extend(self._babble_frames(b, t))
        return out

    def _babble_frames(self, b: _Fault, t: float) -> list[can.Message]:
        """A babbling sender's frames due up to ``t``: at ``start_s + n / rate_hz``."""
        s = b.spec
        rate = s.rate_hz or DEFAULT_BABBLE_HZ
        until = s.until_s
        out: list[can.Message] = []
        assert b.rng is not None
        while len(out) < MAX_BABBLE_PER_SEND:
            at = round(s.start_s + b.next_n / rate, 9)
            if at > t or (until is not None and at >= until):
                break
            if s.frames is not None and b.applied >= s.frames:
                break
            b.next_n += 1
            data = bytes(b.rng.getrandbits(8) for _ in range(b.length))
            out.append(can.Message(arbitration_id=next(iter(b.ids)), data=data,
                                   is_extended_id=False, timestamp=t))
            b.hit(t)
        if len(out) == MAX_BABBLE_PER_SEND:  # more is due than one send carries: skip it
            b.next_n = max(b.next_n, math.floor(round((t - s.start_s) * rate, 6)) + 1)
        return out

    # -- SendPath -----------------------------------------------------------------
    def send(self, bus: can.BusABC, msgs: Sequence[can.Message], counted: bool = True,
             t: float = 0.0) -> None:
        """Send ``msgs`` at node time ``t`` (s) with the faults applied (see the class)."""
        if not self.faults:
            self.inner.send(bus, msgs, counted, t)
            return
        t = round(t, 9)
        if not counted:
            self.inner.send(bus, self._again(msgs), counted, t)
            return
        marker = msgs[-1] if msgs and self._is_marker(msgs[-1]) else None
        if self.lockstep and marker is None:
            self.inner.send(bus, msgs, counted, t)  # SIL_Control: not a segment
            return
        body = list(msgs[:-1]) if marker is not None else list(msgs)
        due = self._due(t)  # delayed and babbled frames were due before this send's own
        frames, lost = self._edit(body, t)
        frames = _unique([*due, *frames])
        if marker is not None:
            frames = canonical(frames)  # a segment goes out in canonical order
        self._tally(body, -1)
        if marker is None:
            kept = [m for m in frames if all(m is not x for x in lost)]
            self._tally(kept, 1)
            self.inner.send(bus, kept, counted, t)
            return
        self._tally(frames, 1)  # a frame lost in lockstep is sent again: it is in the log
        new_marker = self._recount(marker, frames)
        key = (marker.arbitration_id, self._marker_tick(marker))
        self._cache[key] = (frames, new_marker)
        if len(self._cache) > 4096:
            for old in list(self._cache)[:2048]:
                del self._cache[old]
        first = [m for m in frames if all(m is not x for x in lost)]
        self.inner.send(bus, [*first, new_marker], counted, t)

    def idle(self, bus: can.BusABC, t: float) -> None:
        """Realtime: a tick without frames of this node; delayed and babbled frames go out."""
        if not self.faults or self.lockstep:
            return
        frames = _unique(self._due(round(t, 9)))
        if frames:
            self._tally(frames, 1)
            self.inner.send(bus, frames, True, t)

    def _is_marker(self, m: can.Message) -> bool:
        return not m.is_extended_id and m.arbitration_id in (self._tick, self._ack)

    def _marker_tick(self, m: can.Message) -> int:
        d = self.codec.matrix.lookup(m)
        assert d is not None
        values = d.decode(bytes(m.data))
        return int(values["TickIndex" if m.arbitration_id == self._tick else "AckTickIndex"])

    def _recount(self, marker: can.Message, frames: Sequence[can.Message]) -> can.Message:
        """The closing marker again, with the count and digest of ``frames``."""
        mc = self.codec.matrix.lookup(marker)
        assert mc is not None
        values = dict(mc.decode(bytes(marker.data)))
        tick = marker.arbitration_id == self._tick
        values["FrameCount" if tick else "AckFrameCount"] = len(frames)
        values["SegmentDigest" if tick else "AckDigest"] = digest(frame_record(m) for m in frames)
        return can.Message(arbitration_id=marker.arbitration_id, data=mc.encode(values),
                           is_extended_id=False, is_fd=marker.is_fd, timestamp=marker.timestamp)

    def _again(self, msgs: Sequence[can.Message]) -> list[can.Message]:
        """Frames sent again (on request): each segment as it went out the first time."""
        out: list[can.Message] = []
        chunk: list[can.Message] = []
        for m in msgs:
            if not self._is_marker(m):
                chunk.append(m)
                continue
            cached = self._cache.get((m.arbitration_id, self._marker_tick(m)))
            if cached is None:
                out.extend([*chunk, m])
            elif chunk:
                out.extend([*cached[0], cached[1]])
            else:
                out.append(cached[1])  # the marker alone: "answer again"
            chunk = []
        out.extend(chunk)
        return out


def _unique(frames: list[can.Message]) -> list[can.Message]:
    """The frames without identical copies (the lockstep transport's duplicate rule)."""
    seen: set[tuple[int, bool, bytes]] = set()
    out = []
    for m in frames:
        k = _key(m)
        if k not in seen:
            seen.add(k)
            out.append(m)
    return out

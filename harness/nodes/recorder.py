"""The recorder: every frame on the bus into a python-can log file, each frame once.

The log is written with python-can's writers (``can.Logger`` picks the format
from the suffix): the default ``bus.log`` is the can-utils ``candump -l``
format, readable by ``canplayer``, ``can.LogReader`` and ``cantools decode``;
``.asc`` and ``.blf`` work the same way. The channel written is the bus's
interface name on SocketCAN (``vcan0``) and the logical name ``can0`` on the
other transports, never a multicast address.

**Lockstep.** Frames are stamped with *simulated* time and logged tick by tick,
each once: the plant's frames of tick k (the segment that ``SIL_Tick(k)``
closes, identified by its count and digest) in canonical order and
``SIL_Tick(k)`` at ``t = k·dt``, then the ECU's answer (identified by
``SIL_Ack(k)``) in canonical order and ``SIL_Ack(k)`` at the same time,
whichever copy of a frame came first and in whatever order they came. Copies
sent again on request, duplicated datagrams and late copies are written to
``retransmissions.log`` instead, together with the protocol's requests
(``SIL_Request``), so two lockstep runs give identical logs whatever was lost,
repeated, delayed or reordered on the way. A segment that cannot be identified
here (this socket lost a frame nobody sent again) is given up
:data:`LAG_TICKS` ticks later or at the end: its marker is logged and its
frames counted missing. Telling the plant's frames from the
ECU's needs the system (its plant nodes in the DBC); without one the recorder
logs every frame as it comes (and says so in its report).

**Foreign frames.** A run hears only its own run. Frames of another run are
written to ``foreign.log`` (beside the log) instead of the log, and counted per
kind (:data:`FOREIGN_KINDS`) in the report: ``other_run``, ``SIL_*`` frames
whose ``RunId`` is not this run's (or that do not decode: another protocol
version); ``not_sent_here``, frames of an id that no node of this run sends
(the system's DBC senders: plant, ECU, ``SIL_*``); ``unclaimed`` (lockstep), frames
of this run's ids that no segment or answer of this run took and that are no
copy of a frame it logged. A frame byte-identical to one of this run's (another
run of the same scenario at the same tick) cannot be told from a copy by its
content: it is a copy (``retransmissions.log``), and the other run's ``SIL_*``
frames still show it.

**Diagnostic frames.** A tester's UDS requests and the ECU's responses
(``UDS_*``, and XCP's ``XCP_*``: :mod:`steer_sil.harness.can.diag`) are no part of the lockstep
protocol: in lockstep they are logged as they come, stamped with the simulated
time of the newest tick logged, and belong to the run (its DBC's ids), never
to ``foreign.log``. With a scenario's ``[[diag]]`` steps in lockstep
(``diag_in_segments``) the plant is the tester and they are part of the
protocol: the requests (and the tester's flow control) are frames of the
plant's segments, the responses frames of the ECU's answers, each logged once
at its tick like every other frame.

**Realtime.** Frames keep their receive time stamps (the kernel's, seconds since
the epoch) and are logged as they come.

**Killed.** A scenario's ``kill`` of the recorder (``[[faults]]``, docs/faults.md)
ends the process with SIGKILL at that run time (lockstep: from the ticks;
realtime: from the plant's first frame), without flushing the log: the run's
recorder check then finds frames missing. In a thread (``virtual`` bus) the
recorder stops recording there instead.

**Stopping.** Started by ``steer-sil run``, the recorder runs until the launcher
asks it to stop, which happens after the plant and the ECU have exited: it then
drains everything the bus still holds (until it has been quiet for
``quiet_s``; frames of ids the system's DBC does not have, background traffic
on a shared bus, do not count, and ``max_drain_s`` caps it), so no frame is cut
off. Started by hand it also stops after the
plant's ``SIL_Control`` stop frame (draining the same way). The log is flushed
and closed in every case; the report counts frames per message so that the
summary can compare them with what the nodes say they sent.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.diag import diag_ids, xcp_ids
from steer_sil.harness.can.sil import (
    NO_RUN,
    TICK_ANSWER,
    SilAck,
    SilControl,
    SilRequest,
    SilTick,
    frame_record,
)
from steer_sil.harness.logs.copy import UNREPRESENTABLE
from steer_sil.harness.nodes.lockstep import MAX_TRIES, RETRY_TRIES, Pool
from steer_sil.harness.nodes.node import Mode, StopFlag
from steer_sil.harness.transport import BusSpec, log_channel
from steer_sil.harness.transport.io import recv_ready

__all__ = ["FOREIGN_KINDS", "LOGICAL_CHANNEL", "Recorder", "RecorderResult"]

LOGICAL_CHANNEL = "can0"
"""Channel name written for transports without an interface name."""
FOREIGN_KINDS = ("other_run", "not_sent_here", "unclaimed")
"""Kinds of foreign frames (see the module docstring)."""
LAG_TICKS = 2000
"""Ticks the run may move on past a segment this recorder cannot identify yet."""


@dataclass
class RecorderResult:
    """What the recorder reports (``recorder.json``).

    ``run_id``: the run's ``RunId`` (given, or adopted from the first ``SIL_*``
    frame of a run heard); ``foreign_frames``: frames of another run, in
    ``foreign.log``, by kind (:data:`FOREIGN_KINDS`) and by message
    (``<unknown>`` for ids the DBC does not have).
    """

    frames: int = 0
    frames_by_message: dict[str, int] = field(default_factory=dict)
    repeats: int = 0
    protocol_frames: int = 0
    missing_in_segments: int = 0
    segments_missing: int = 0
    first_timestamp: float | None = None
    last_timestamp: float | None = None
    drained_after_stop: int = 0
    canonical: bool = False
    end_reason: str = ""
    run_id: int = 0
    foreign_frames: int = 0
    foreign_by_kind: dict[str, int] = field(default_factory=dict)
    foreign_by_message: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dict(self.__dict__)


class Recorder:
    """Write every frame of ``bus`` to ``path`` (see the module docstring).

    Parameters
    ----------
    bus : can.BusABC
        Open bus (not closed here).
    path : Path
        Log file; the suffix selects the python-can writer (``.log``, ``.asc``,
        ``.blf``, ``.csv``, ...).
    mode : Mode
        Lockstep: simulated time stamps, each frame once.
    stop : StopFlag
        Stop request; ``"stop requested by the launcher"`` drains first.
    dt_s : float
        Base tick, s (simulated time stamps).
    codec : Codec
        The system's codec (frame ids, SIL frames).
    plant_ids : collection of int, optional
        Ids the plant process sends (lockstep: tells segments apart). None: the
        recorder logs frames as they come.
    channel : str
        Channel name written into the log.
    stop_on_control : bool
        Also stop (after draining) on the plant's ``SIL_Control`` stop frame.
    quiet_s : float
        Draining ends after this long without a frame of the system's DBC, s
        (frames of other ids, background traffic on a shared bus, go to
        ``foreign.log`` and do not keep the drain going).
    max_drain_s : float
        Draining ends after this long in any case, s.
    poll_s : float
        Sleep between polls of an empty receive queue, s (polling instead of
        blocking spares the senders a wake-up of this process per frame).
    retransmissions_path : Path, optional
        Where copies and protocol requests go (lockstep; default beside ``path``).
    kill_at_s : float, optional
        Run time (s) at which the recorder is killed (the scenario's fault).
    allow_self_kill : bool
        SIGKILL of this process at ``kill_at_s`` (False in a thread: it stops).
    pace : float
        Realtime: simulated seconds per wall second (for ``kill_at_s``).
    also : sequence of Path
        Further logs written with the same frames (the suffix selects the format,
        as in ``can.Logger``: ``.asc``, ``.blf``, ``.trc``, ``.csv``, ...).
    run_id : int
        The run's ``RunId``; :data:`~steer_sil.harness.can.sil.NO_RUN`: the first
        one heard in a ``SIL_Tick``, ``SIL_Ack`` or ``SIL_Control``.
    ecu_ids : collection of int, optional
        Ids the ECU sends; with ``plant_ids``, frames of every other id are
        foreign (``not_sent_here``). None: not judged by id.
    foreign_path : Path, optional
        Where foreign frames go (default ``foreign.log`` beside ``path``).
    diag_in_segments : bool
        Lockstep: the diagnostic requests are frames of the plant's segments and
        the responses frames of the ECU's answers (a scenario with ``[[diag]]``
        steps); else they are logged as they come.
    """

    def __init__(
        self,
        bus: can.BusABC,
        path: Path,
        mode: Mode,
        stop: StopFlag,
        *,
        dt_s: float = 1e-3,
        codec: Codec,
        plant_ids: set[int] | frozenset[int] | None = None,
        channel: str = LOGICAL_CHANNEL,
        stop_on_control: bool = True,
        quiet_s: float = 0.2,
        max_drain_s: float = 10.0,
        poll_s: float = 2e-3,
        retransmissions_path: Path | None = None,
        kill_at_s: float | None = None,
        allow_self_kill: bool = True,
        pace: float = 1.0,
        also: Sequence[Path] = (),
        run_id: int = NO_RUN,
        ecu_ids: set[int] | frozenset[int] | None = None,
        foreign_path: Path | None = None,
        diag_in_segments: bool = False,
    ) -> None:
        self.bus = bus
        self.path = path
        self.mode = mode
        self.stop = stop
        self.dt_s = dt_s
        self.codec = codec
        self.plant_ids = plant_ids
        self.channel = channel
        self.stop_on_control = stop_on_control
        self.quiet_s = quiet_s
        self.max_drain_s = max_drain_s
        self.poll_s = poll_s
        self.retx_path = retransmissions_path or path.with_name("retransmissions.log")
        self.result = RecorderResult()
        self.kill_at_s = kill_at_s
        self.allow_self_kill = allow_self_kill
        self.pace = pace
        self.also = tuple(also)
        self._extra: list[Any] = []
        self._extra_fd: list[bool] = []  # per extra log: can it hold CAN FD frames
        self._first_plant_ts: float | None = None
        self._killed = False
        self._tick = codec.frame_id("SIL_Tick")
        self._ack = codec.frame_id("SIL_Ack")
        self._ctrl = codec.frame_id("SIL_Control")
        self._req = codec.frame_id("SIL_Request")
        self._names: dict[int, str] = {codec.frame_id(n): n for n in codec.message_names}
        self._counts: Counter[str] = Counter()
        self._writer: Any = None
        self._retx: Any = None
        self._sim_t = 0.0
        self._last_tick = -1  # the last plant segment logged
        self._last_ack = -1  # the last answer logged
        self._answer_due: int | None = None  # the tick whose answer is logged next
        self._newest = -1  # the newest tick of any marker seen
        self._pools = {True: Pool(), False: Pool()}  # plant's frames, ECU's frames
        self._held: dict[bool, dict[int, _Held]] = {True: {}, False: {}}
        self._control: list[can.Message] = []
        self.run_id = run_id
        self.result.run_id = run_id
        self.foreign_path = foreign_path or path.with_name("foreign.log")
        self._foreign: Any = None
        self._foreign_kinds: Counter[str] = Counter()
        self._foreign_names: Counter[str] = Counter()
        sil_ids = {self._tick, self._ack, self._ctrl, self._req}
        self._sil_ids = frozenset(sil_ids)
        diag = diag_ids(codec.frame_ids)
        xcp = xcp_ids(codec.frame_ids)
        self._diag_ids = frozenset({*(diag.all if diag is not None else ()), *(xcp or ())})
        self._diag_in_segments = diag_in_segments and diag is not None
        self._tester_ids = frozenset(
            {*((diag.physical, diag.functional) if diag is not None else ()),
             *((xcp[0],) if xcp is not None else ())}) if self._diag_in_segments else frozenset()
        self._own_ids: frozenset[int] | None = (
            None if plant_ids is None or ecu_ids is None
            else frozenset({*plant_ids, *ecu_ids, *sil_ids, *self._diag_ids}))
        self._logged: set[int] = set()  # hash of the record of every frame logged (lockstep)
        self._unclaimed: list[can.Message] = []  # dropped by a pool, not (yet) a copy

    # -- writing -----------------------------------------------------------------
    def _write(self, msg: can.Message, t: float | None = None) -> None:
        if t is not None:
            msg.timestamp = t
        msg.channel = self.channel
        self._writer.on_message_received(msg)
        for w, fd_ok in zip(self._extra, self._extra_fd, strict=True):
            if fd_ok or not msg.is_fd:  # the format cannot hold it (.trc, .csv): left out
                w.on_message_received(msg)
        r = self.result
        r.frames += 1
        if r.first_timestamp is None:
            r.first_timestamp = msg.timestamp
        r.last_timestamp = msg.timestamp
        name = None if msg.is_extended_id else self._names.get(msg.arbitration_id)
        self._counts[name or "<unknown>"] += 1
        if self.result.canonical:
            self._logged.add(hash(frame_record(msg)))

    def _write_foreign(self, msg: can.Message, kind: str) -> None:
        """A frame of another run: to ``foreign.log``, counted by kind and message."""
        if self._foreign is None:
            self._foreign = can.Logger(str(self.foreign_path))
        msg.channel = self.channel
        if self.mode is Mode.LOCKSTEP:
            msg.timestamp = self._sim_t
        self._foreign.on_message_received(msg)
        self.result.foreign_frames += 1
        self._foreign_kinds[kind] += 1
        name = None if msg.is_extended_id else self._names.get(msg.arbitration_id)
        self._foreign_names[name or "<unknown>"] += 1

    def _foreign_kind(self, msg: can.Message) -> str | None:
        """Why ``msg`` is another run's (a kind of :data:`FOREIGN_KINDS`), or None.

        A ``SIL_Tick``, ``SIL_Ack`` or ``SIL_Control`` of a run, heard first by a
        recorder without one, gives it its run (an answer may reach the recorder
        before the segment it answers).
        """
        aid = -1 if msg.is_extended_id else msg.arbitration_id
        if aid not in self._sil_ids:
            if self._own_ids is not None and aid not in self._own_ids:
                return "not_sent_here"
            return None
        try:
            frame = self.codec.decode(msg).frame
        except CodecError:
            return "other_run"  # another protocol version: no run of this steer-sil
        run = getattr(frame, "run", None)
        if self.run_id == NO_RUN and run and isinstance(frame, (SilTick, SilAck, SilControl)):
            self.run_id = self.result.run_id = run
        if run == self.run_id or (run == NO_RUN and isinstance(frame, SilRequest)):
            return None  # (an ECU without a run yet asks any plant)
        return "other_run"

    def _dropped(self, msgs: Sequence[can.Message]) -> None:
        """Frames a pool dropped: copies of logged frames, or unclaimed (judged at the end)."""
        for m in msgs:
            if hash(frame_record(m)) in self._logged:
                self._write_copy(m)
            else:
                self._unclaimed.append(m)

    def _write_copy(self, msg: can.Message, *, protocol: bool = False) -> None:
        if self._retx is None:
            self._retx = can.Logger(str(self.retx_path))
        msg.channel = self.channel
        msg.timestamp = self._sim_t
        self._retx.on_message_received(msg)
        if protocol:
            self.result.protocol_frames += 1
        else:
            self.result.repeats += 1

    def _marker(self, msg: can.Message) -> SilTick | SilAck | None:
        try:
            frame = self.codec.decode(msg).frame
        except CodecError:
            return None
        return frame if isinstance(frame, (SilTick, SilAck)) else None

    def _lockstep(self, msg: can.Message) -> None:
        kind = self._foreign_kind(msg)
        if kind is not None:
            self._write_foreign(msg, kind)
            return
        aid = -1 if msg.is_extended_id else msg.arbitration_id
        if aid == self._req:
            self._write_copy(msg, protocol=True)
            return
        if aid == self._ctrl:
            self._control.append(msg)  # logged after the last tick (the plant's stop)
            return
        if aid in (self._tick, self._ack):
            mark = self._marker(msg)
            assert mark is not None  # else foreign (_foreign_kind)
            plant = isinstance(mark, SilTick)
            if plant:
                self._maybe_die(mark.tick * self.dt_s)
            held = self._held[plant]
            last = self._last_tick if plant else self._last_ack
            if mark.tick <= last or mark.tick in held:
                self._write_copy(msg)  # a copy (or the plant asking for an answer again)
                if mark.tick in held and held[mark.tick].frames is None:
                    self._identify(plant, full=mark.tick)  # its frames sent again, the newest
                    self._advance(final=False)
                return
            new = held[mark.tick] = _Held(mark, msg)
            self._newest = max(self._newest, mark.tick)
            self._identify(plant, full=mark.tick)
            if new.frames is None:
                self._pools[plant].age()  # a marker whose frames were not taken (yet)
            self._advance(final=False)
            return
        if aid in self._diag_ids and not self._diag_in_segments:
            self._write(msg, self._sim_t)  # a tester's traffic: no segment, no answer
            return
        assert self.plant_ids is not None
        plant = aid in self.plant_ids or aid in self._tester_ids
        if not self._pools[plant].add(msg):
            self._write_copy(msg)
            return
        if self._held[plant]:
            self._identify(plant)
            self._advance(final=False)

    def _identify(self, plant: bool, full: int | None = None, final: bool = False) -> None:
        """Find the frames of the held markers of one sender, oldest first.

        The marker of tick ``full`` (one that just came) and, ``final``, every one is
        searched with :data:`MAX_TRIES` candidates, the others (tried again for a
        frame that came) with :data:`RETRY_TRIES`.
        """
        pool = self._pools[plant]
        for tick in sorted(self._held[plant]):
            held = self._held[plant][tick]
            if held.frames is None:
                tries = MAX_TRIES if final or tick == full else RETRY_TRIES
                held.frames = pool.take(held.count, held.digest, tries)
        self._dropped(pool.drain_dropped())

    def _advance(self, *, final: bool) -> None:
        """Log what is identified, tick by tick: segment k, then the answer to k.

        An item that cannot be identified waits until the run is :data:`LAG_TICKS`
        past it (or, ``final``, the end): then its marker is logged and its frames
        are counted missing; an answer whose ack never came is not logged.
        """
        ticks, acks = self._held[True], self._held[False]
        while True:
            due = self._answer_due
            if due is not None:
                held = acks.get(due)
                late = final or self._newest - due > LAG_TICKS
                if held is None:
                    if not late:
                        return
                    self._answer_due = None  # no answer came (the ECU was lost)
                    continue
                if held.frames is None and not late:
                    return
                del acks[due]
                self._log(held, plant=False)
                self._answer_due = None
                continue
            if not ticks:
                break
            k = min(ticks)
            held = ticks[k]
            chained = held.gap == 0 or k - held.gap == self._last_tick
            late = final or self._newest - k > LAG_TICKS
            if (held.frames is None or not chained) and not late:
                return
            if not chained:
                self.result.segments_missing += 1
            del ticks[k]
            self._log(held, plant=True)
            if held.flags & TICK_ANSWER:
                self._answer_due = k
        for tick in [j for j in acks if j <= self._last_tick and j != self._answer_due]:
            held = acks.pop(tick)  # an answer to a tick without ANSWER: a stray, kept
            self._log(held, plant=False)

    def _log(self, held: _Held, *, plant: bool) -> None:
        t = held.tick * self.dt_s
        frames = held.frames
        if frames is None:
            self.result.missing_in_segments += held.count
            frames = []
        if plant:
            self._last_tick = held.tick
            self._sim_t = t
        else:
            self._last_ack = held.tick
        for m in frames:
            self._write(m, t)
        self._write(held.marker, t)

    def _flush_pending(self) -> None:
        """The end: log what is held, then the stop.

        Frames no marker took: after the plant's stop they are late copies or
        strays (to ``retransmissions.log``); in a run cut off without it, those
        that came after their sender's last marker were its unfinished segment,
        on the bus, and are logged as they are.
        """
        self._identify(True, final=True)
        self._identify(False, final=True)
        self._advance(final=True)
        for plant in (True, False):
            for tick in sorted(self._held[plant]):
                self._log(self._held[plant].pop(tick), plant=plant)
        stopped = bool(self._control)
        for m in self._control:
            self._write(m, self._sim_t)
        self._control = []
        for plant in (True, False):
            unfinished, copies = self._pools[plant].rest()
            self._dropped(copies + unfinished if stopped else copies)
            for m in () if stopped else unfinished:
                self._write(m, self._sim_t)
        for m in self._unclaimed:  # no segment of this run took them: another run's
            if hash(frame_record(m)) in self._logged:
                self._write_copy(m)
            else:
                self._write_foreign(m, "unclaimed")
        self._unclaimed = []

    def _realtime(self, msg: can.Message) -> None:
        kind = self._foreign_kind(msg)
        if kind is not None:
            self._write_foreign(msg, kind)
            return
        if self.kill_at_s is not None and self.plant_ids is not None \
                and not msg.is_extended_id and msg.arbitration_id in self.plant_ids:
            if self._first_plant_ts is None:
                self._first_plant_ts = float(msg.timestamp)
            self._maybe_die((float(msg.timestamp) - self._first_plant_ts) * self.pace)
        self._write(msg)

    def _maybe_die(self, t: float) -> None:
        """The scenario's kill of the recorder at run time ``t`` (s)."""
        if self.kill_at_s is None or t < self.kill_at_s - 1e-9:
            return
        if self.allow_self_kill:
            os.kill(os.getpid(), signal.SIGKILL)  # a crashed recorder: no flush
        raise _StoppedError(f"killed by the scenario at t = {t:.3f} s (the recorder thread stops)")

    def _is_own_stop(self, msg: can.Message) -> bool:
        """A ``SIL_Control`` STOP/ABORT of this run (or of any run, before one is known)."""
        if msg.is_extended_id or msg.arbitration_id != self._ctrl:
            return False
        try:
            frame = self.codec.decode(msg).frame
        except CodecError:
            return False
        return (isinstance(frame, SilControl) and frame.command in (2, 3)
                and self.run_id in (NO_RUN, frame.run))

    # -- run -------------------------------------------------------------------
    def run(self) -> RecorderResult:
        """Record until the run ends; returns the counts."""
        self._writer = can.Logger(str(self.path))
        self._extra = [can.Logger(str(p)) for p in self.also]
        self._extra_fd = ["fd" not in UNREPRESENTABLE.get(p.suffix.lower(), ()) for p in self.also]
        canonical = self.mode is Mode.LOCKSTEP and self.plant_ids is not None
        self.result.canonical = canonical
        if self.mode is Mode.LOCKSTEP and not canonical:
            handle = self._raw_lockstep
        else:
            handle = self._lockstep if canonical else self._realtime
        draining_since: float | None = None
        quiet_from = time.monotonic()
        try:
            while True:
                msgs = recv_ready(self.bus, 4096)
                now = time.monotonic()
                if draining_since is not None and now - draining_since >= self.max_drain_s:
                    with contextlib.suppress(_StoppedError):  # what was read is logged
                        for m in msgs:
                            handle(m)
                            self.result.drained_after_stop += 1
                    break
                if msgs:
                    names = self._names
                    if draining_since is None or any(
                            m.arbitration_id in names and not m.is_extended_id for m in msgs):
                        quiet_from = now  # the run's own frames: not quiet yet
                    for m in msgs:
                        if self.kill_at_s is not None and self._killed:
                            break
                        if (self.stop_on_control and draining_since is None
                                and self._is_own_stop(m)):
                            self.result.end_reason = "SIL_Control stop received"
                            draining_since = now
                        try:
                            handle(m)
                        except _StoppedError as e:
                            self._killed = True
                            self.result.end_reason = str(e)
                            break
                        if draining_since is not None:
                            self.result.drained_after_stop += 1
                    if self._killed:
                        break
                    continue
                if draining_since is None and self.stop.is_set():
                    self.result.end_reason = self.stop.reason or "stop requested"
                    if self.stop.reason == "launcher gone":
                        break
                    draining_since = now
                    quiet_from = now
                if draining_since is not None and now - quiet_from >= self.quiet_s:
                    break
                time.sleep(self.poll_s)
        finally:
            if canonical:
                self._flush_pending()
            self._writer.stop()
            for w in self._extra:
                w.stop()
            if self._retx is not None:
                self._retx.stop()
            if self._foreign is not None:
                self._foreign.stop()
            self.result.frames_by_message = dict(sorted(self._counts.items()))
            self.result.foreign_by_kind = {k: self._foreign_kinds[k] for k in FOREIGN_KINDS
                                           if self._foreign_kinds[k]}
            self.result.foreign_by_message = dict(sorted(self._foreign_names.items()))
        return self.result

    def _raw_lockstep(self, msg: can.Message) -> None:
        """Lockstep without the system: simulated time from SIL_Tick, frames as they come
        (another run's ``SIL_*`` frames to ``foreign.log``)."""
        kind = self._foreign_kind(msg)
        if kind is not None:
            self._write_foreign(msg, kind)
            return
        if not msg.is_extended_id and msg.arbitration_id == self._tick:
            mark = self._marker(msg)
            if isinstance(mark, SilTick):
                self._sim_t = mark.tick * self.dt_s
        self._write(msg, self._sim_t)


class _StoppedError(Exception):
    """The recorder's kill where it cannot kill its process (a thread)."""


class _Held:
    """A marker waiting to be logged: its tick, count, digest and, once found, its frames."""

    __slots__ = ("count", "digest", "flags", "frames", "gap", "marker", "tick")

    def __init__(self, mark: SilTick | SilAck, marker: can.Message) -> None:
        self.tick = mark.tick
        self.count = mark.count
        self.digest = mark.digest
        self.flags = mark.flags if isinstance(mark, SilTick) else 0
        self.gap = mark.gap if isinstance(mark, SilTick) else 0
        self.marker = marker
        self.frames: list[can.Message] | None = None


def channel_name(spec: BusSpec) -> str:
    """The channel to write: the bus's own (a SocketCAN interface), else :data:`LOGICAL_CHANNEL`."""
    return log_channel(spec) or LOGICAL_CHANNEL


__all__ += ["channel_name"]

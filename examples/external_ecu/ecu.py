#!/usr/bin/env python3
"""An external ECU for steer-sil's ``eps`` system, written from docs/protocol.md alone.

It uses only python-can and cantools (no steer-sil import): the way an ECU in any
language joins a run that was started with ``steer-sil run SCENARIO --ecu external``::

    python ecu.py --bus udp_multicast:239.74.163.2:50123 --mode lockstep
    steer-sil run eps-standstill-sine --ecu external --bus udp_multicast:239.74.163.2:50123

Control software (the same law as ``examples/user_ecu``, restated here so that
this file stands alone): P + lead assist on the hand torque,
``M*_E = K_a (M_H + T_lead s/(τs+1) M_H)``, ``m*_E = M*_E / 20`` within ±4 N·m,
and indirect rotor-flux-oriented control with a rotor-flux current model and flux
weakening above 110 rad/s. Parameters: the ``eps`` plant's motor (a derived 12 V
EPS-class set) and engineering estimates for the assist; see :class:`Params`.

Protocol (docs/protocol.md, version 3): E2E profile 2 on every protected frame
(section 2), the lockstep rules of section 3 (a pool of plant frames without
repeats; a segment is the ``FrameCount`` frames of the pool whose CRC-32 digest
is ``SegmentDigest``, and its ``TickGap`` must fit; the answer, then ``SIL_Ack``
with its count and digest; byte-identical resends of the cached answer;
``SIL_Request`` FRAMES_MISSING / WAITING), the run's ``RunId`` taken from the
first ``SIL_Tick`` and every other run's frames ignored (section 1), the realtime
contract of section 4, and the end on ``SIL_Control`` STOP/ABORT.

``--drop P`` (with ``--seed``, ``--drop-what answers|acks``) makes this ECU lose
its own frames on the way out, each with probability P: the frames of its
answers (its acks still sent) or its acks (the answers sent): a test of the
protocol's recovery from the ECU's side.

Exit status: 0 after the plant's stop frame, 1 when the plant was lost or never
came (``--start-timeout``), 2 on a usage error.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import random
import sys
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import can
import cantools
from cantools.autosar import compute_profile2_crc

NODE = "EPS_ECU"
DT_S = 1e-3  # base tick, s (docs/protocol.md section 1)
PROTOCOL_VERSION = 3  # docs/protocol.md: SIL_Tick.ProtocolVersion, SIL_Ack.AckProtocolVersion
NO_TICK = 0xFFFF_FFFF
ANSWER, END = 0x01, 0x02
FRAMES_MISSING, WAITING = 1, 2
STOP, ABORT = 2, 3
INIT, FLUX_BUILD, ASSIST = 0, 1, 2  # ECU_Status.EcuState
TWO_PI = 2.0 * math.pi


# ------------------------------------------------------------------ control software


@dataclass(frozen=True)
class Params:
    """Motor model and assist law (SI units; sources in the comments)."""

    pole_pairs: int = 2  # eps plant motor (derived 12 V EPS set)
    rotor_resistance_ohm: float = 0.009  # r'_r, same source
    rotor_inductance_H: float = 0.525e-3  # L'_r = L'_lr + L_m, same source
    magnetizing_H: float = 0.5e-3  # L_m, same source
    rated_flux_Wb: float = 0.02  # i_ds = 40 A (eps calibration)
    base_speed_rad_s: float = 110.0  # flux weakening above (eps calibration)
    speed_filter_s: float = 0.005  # low-pass on |w_rm| for the weakening
    current_limit_A: float = 100.0  # |i_s| peak (eps calibration)
    assist_gain: float = 14.0  # estimate: 35 N·m parking load held with ~2.3 N·m
    lead_time_s: float = 0.01  # lead on the torque sensor (stability)
    derivative_filter_s: float = 0.002
    gear_ratio: float = 20.0  # motor : pinion (eps calibration)
    max_motor_torque_Nm: float = 4.0  # the motor's peak torque
    timeout_cycles: int = 3  # input timeout, cycles of the input


class AssistController:
    """The control law of the module docstring, one call of :meth:`step` per 1 ms."""

    OUTPUTS = ("ECU_MotorCmd", "ECU_Status")
    """The frames :meth:`step` gives the values of."""

    def __init__(self, p: Params, dt_s: float) -> None:
        self.p = p
        self.dt = dt_s
        tau_r = p.rotor_inductance_H / p.rotor_resistance_ohm
        self.tau_r = tau_r
        self.flux_gain = 1.0 - math.exp(-dt_s / tau_r)
        self.k_iqs = (2.0 / 3.0) / p.pole_pairs * p.rotor_inductance_H / p.magnetizing_H
        self.k_slip = p.rotor_resistance_ohm * p.magnetizing_H / p.rotor_inductance_H
        self.lead_a = dt_s / (p.derivative_filter_s + dt_s)
        self.speed_a = 1.0 - math.exp(-dt_s / p.speed_filter_s)
        self.state = INIT
        self.flux = 0.0
        self.theta = 0.0
        self.speed_filt = 0.0
        self.prev_mh: float | None = None
        self.deriv = 0.0

    def _flux_ref(self, w: float) -> float:
        return self.p.rated_flux_Wb * min(1.0, self.p.base_speed_rad_s / max(w, 1e-9))

    def step(self, hand_torque: float, rotor_speed: float, inputs_ok: bool) -> dict[str, Any]:
        """One cycle: the values of ``ECU_MotorCmd`` and ``ECU_Status`` (DBC signal names)."""
        p = self.p
        if not inputs_ok:
            self.state = INIT
        elif self.state == INIT:
            self.state = FLUX_BUILD
        enable = self.state != INIT
        wf = self.speed_filt
        wf_next = wf + (abs(rotor_speed) - wf) * self.speed_a
        self.speed_filt = wf_next
        psi_ref, psi_next = self._flux_ref(wf), self._flux_ref(wf_next)
        ids = 0.0
        if enable:
            ids = (psi_ref + self.tau_r * (psi_next - psi_ref) / self.dt) / p.magnetizing_H
            ids = min(max(ids, -p.current_limit_A), p.current_limit_A)
        if self.state == FLUX_BUILD and self.flux >= 0.95 * psi_ref:
            self.state = ASSIST
        prev = hand_torque if self.prev_mh is None else self.prev_mh
        self.prev_mh = hand_torque
        self.deriv += self.lead_a * ((hand_torque - prev) / self.dt - self.deriv)
        support = p.assist_gain * (hand_torque + p.lead_time_s * self.deriv)
        if self.state != ASSIST:
            support = 0.0
        m_ref = min(max(support / p.gear_ratio, -p.max_motor_torque_Nm), p.max_motor_torque_Nm)
        psi = self.flux
        iqs = slip = torque = 0.0
        if self.state == ASSIST and psi > 0.0:
            iq_max = math.sqrt(max(p.current_limit_A**2 - ids * ids, 0.0))
            iqs = min(max(self.k_iqs * m_ref / psi, -iq_max), iq_max)
            slip = self.k_slip * iqs / psi
            torque = iqs * psi / self.k_iqs
        omega_e = p.pole_pairs * rotor_speed + slip
        self.theta = (self.theta + omega_e * self.dt) % TWO_PI  # applied from the next period
        self.flux += (p.magnetizing_H * ids - psi) * self.flux_gain
        return {
            "ECU_MotorCmd": {"InverterEnable": int(enable), "IdsRef": ids, "IqsRef": iqs,
                             "FieldAngle": self.theta, "FieldSpeed": omega_e},
            "ECU_Status": {"EcuState": self.state, "DTC": 0, "SupportTorqueRef": support,
                           "MotorTorqueRef": torque},
        }


# ------------------------------------------------------------------ CAN: DBC + E2E


class E2EMessage:
    """One DBC message with its E2E parameters (docs/protocol.md section 2)."""

    def __init__(self, msg: Any) -> None:
        self.msg = msg
        self.name: str = msg.name
        attrs = msg.dbc.attributes if msg.dbc is not None else {}
        self.data_id: int | None = int(attrs["E2EDataID"].value) if "E2EDataID" in attrs \
            else None
        self.crc_signal = str(attrs["E2ECRCSignal"].value) if "E2ECRCSignal" in attrs \
            else "CRC"
        self.counter_signal = str(attrs["E2ECounterSignal"].value) \
            if "E2ECounterSignal" in attrs else "Counter"
        if self.data_id is not None:
            crc = msg.get_signal_by_name(self.crc_signal)
            if crc.start != 0 or crc.length != 8:
                raise SystemExit(f"error: {self.name}: this ECU handles a CRC in byte 0 only")
        self.counter = -1
        self.cycle_s = (msg.cycle_time or 0) / 1000.0

    def encode(self, values: dict[str, float]) -> can.Message:
        """A new transmission: counter + 1, CRC over the payload (values clipped to the DBC)."""
        data: dict[str, float] = {}
        for sig in self.msg.signals:
            if sig.name in (self.crc_signal, self.counter_signal) and self.data_id is not None:
                continue
            v = float(values.get(sig.name, 0))
            lo = sig.minimum if sig.minimum is not None else v
            hi = sig.maximum if sig.maximum is not None else v
            data[sig.name] = min(max(v, lo), hi)
        if self.data_id is not None:
            self.counter = (self.counter + 1) % 16
            data[self.counter_signal] = self.counter
            data[self.crc_signal] = 0
        payload = bytearray(self.msg.encode(data, strict=False))
        if self.data_id is not None:
            payload[0] = compute_profile2_crc(bytes(payload), self.data_id) or 0
        return can.Message(arbitration_id=self.msg.frame_id, data=bytes(payload),
                           is_extended_id=False)

    def decode(self, data: bytes) -> tuple[dict[str, Any], int | None, bool]:
        """(values, counter, CRC ok) of a received payload."""
        values = self.msg.decode(data, decode_choices=False)
        if self.data_id is None:
            return values, None, True
        return values, int(values[self.counter_signal]), \
            compute_profile2_crc(data, self.data_id) == data[0]


class Supervisor:
    """E2E check of one input: CRC, counter +1, timeout (counts for the report)."""

    def __init__(self, cycle_s: float, timeout_cycles: int) -> None:
        self.timeout_s = (timeout_cycles + 0.5) * cycle_s
        self.last: int | None = None
        self.last_ok_t: float | None = None
        self.errors = 0

    def frame(self, counter: int | None, crc_ok: bool, t: float) -> bool:
        if not crc_ok:
            self.errors += 1
            return False
        if counter is not None and self.last is not None:
            step = (counter - self.last) % 16
            if step == 0:
                return False  # a repeat: not new data
            if step != 1:
                self.errors += 1
                self.last = counter
                return False
        self.last = counter
        self.last_ok_t = t
        return True

    def ok(self, t: float) -> bool:
        return self.last_ok_t is not None and t - self.last_ok_t <= self.timeout_s


class Ecu:
    """Decoding, supervision and encoding around :class:`AssistController`."""

    def __init__(self, dbc: Path, params: Params) -> None:
        self.db = cantools.database.load_file(str(dbc))
        msgs = self.db.messages
        self.by_id = {m.frame_id: E2EMessage(m) for m in msgs}
        self.by_name = {e.name: e for e in self.by_id.values()}
        self.sil_ids = {m.frame_id for m in msgs if m.name.startswith("SIL_")}
        self.own_ids = {m.frame_id for m in msgs if NODE in m.senders}
        # the frames this ECU computes; others the DBC gives the node (ECU_Diag) it leaves out
        self.outputs = [m.name for m in msgs if NODE in m.senders
                        and m.name in AssistController.OUTPUTS]
        self.id = {m.name: m.frame_id for m in msgs if m.name.startswith("SIL_")}
        self.sup = {n: Supervisor(self.by_name[n].cycle_s, params.timeout_cycles)
                    for n in ("TAS_Torque", "INV_Rotor")}
        self.ctl = AssistController(params, DT_S)
        self.hand_torque = 0.0
        self.rotor_speed = 0.0

    def is_plant_frame(self, msg: can.Message) -> bool:
        """Counts in ``FrameCount``: neither a SIL frame nor one of ours."""
        aid = msg.arbitration_id
        return not msg.is_extended_id and aid not in self.sil_ids and aid not in self.own_ids

    def feed(self, msg: can.Message, t: float) -> None:
        """One plant frame at time ``t`` (s)."""
        e = self.by_id.get(msg.arbitration_id)
        if e is None or e.name not in self.sup or len(msg.data) != e.msg.length:
            return
        values, counter, crc_ok = e.decode(bytes(msg.data))
        if not self.sup[e.name].frame(counter, crc_ok, t):
            return
        if e.name == "TAS_Torque":
            self.hand_torque = float(values["HandTorque"]) if values["TAS_Status"] == 0 else 0.0
        else:
            self.rotor_speed = float(values["RotorSpeed"])

    def cycle(self, t: float, due: list[str]) -> list[can.Message]:
        """One control cycle at ``t`` (s): the encoded due outputs."""
        ok = all(s.ok(t) for s in self.sup.values())
        values = self.ctl.step(self.hand_torque, self.rotor_speed, ok)
        return [self.by_name[n].encode(values[n]) for n in due]

    def due(self, k: int) -> list[str]:
        """Outputs due at tick ``k`` (every multiple of the cycle time, integer ms)."""
        ms = round(k * DT_S * 1000)
        return [n for n in self.outputs
                if self.by_name[n].cycle_s and ms % round(self.by_name[n].cycle_s * 1000) == 0]

    def sil(self, name: str, values: dict[str, int]) -> can.Message:
        m = self.by_name[name].msg
        return can.Message(arbitration_id=m.frame_id, data=m.encode(values),
                           is_extended_id=False, is_fd=m.is_fd)

    def decode_sil(self, msg: can.Message) -> dict[str, int]:
        e = self.by_id[msg.arbitration_id]
        return {k: int(v) for k, v in e.msg.decode(bytes(msg.data), decode_choices=False).items()}

    def is_stop(self, msg: can.Message, run_id: int) -> bool:
        """STOP/ABORT of our run (of any run while we have none: 0)."""
        if msg.arbitration_id != self.id["SIL_Control"] or msg.is_extended_id:
            return False
        ctrl = self.decode_sil(msg)
        return ctrl["SilCommand"] in (STOP, ABORT) and run_id in (0, ctrl["ControlRunId"])


# ------------------------------------------------------------------ the two modes


class Sender:
    """Sends frames; with ``drop`` > 0 it loses some of them on purpose (``--drop``)."""

    def __init__(self, bus: can.BusABC, ack_id: int, drop: float = 0.0, seed: int = 0,
                 what: str = "answers") -> None:
        self.bus, self.ack_id, self.drop, self.what = bus, ack_id, drop, what
        self.rng = random.Random(seed)
        self.dropped = 0

    def send_all(self, msgs: list[can.Message]) -> None:
        for m in msgs:
            is_ack = m.arbitration_id == self.ack_id
            if self.drop and is_ack == (self.what == "acks") and self.rng.random() < self.drop:
                self.dropped += 1
                continue
            self.bus.send(m)


def record(msg: can.Message) -> bytes:
    """A frame's digest record (docs/protocol.md section 3): id, flags, length, data."""
    flags = (1 if msg.is_extended_id else 0) | (2 if msg.is_fd else 0)
    return msg.arbitration_id.to_bytes(4, "big") + bytes((flags, len(msg.data))) + bytes(msg.data)


def digest(records: list[bytes]) -> int:
    """CRC-32 of the records in their order (0 for none)."""
    return zlib.crc32(b"".join(records))


def orders(records: tuple[bytes, ...] | list[bytes]) -> Iterator[list[bytes]]:
    """The canonical orders of a set, lazily: ascending id (and flags), then every order
    within one id, the order they came in first (at most 4096)."""
    groups: dict[bytes, list[bytes]] = {}
    for r in sorted(records, key=lambda r: r[:5]):
        groups.setdefault(r[:5], []).append(r)

    def each(parts: list[list[bytes]]) -> Iterator[list[bytes]]:
        if not parts:
            yield []
            return
        for head in itertools.permutations(parts[0]):
            for tail in each(parts[1:]):
                yield [*head, *tail]

    return itertools.islice(each(list(groups.values())), 4096)


def newest_first(recs: list[bytes], count: int) -> Iterator[tuple[bytes, ...]]:
    """The count-sets of recs (oldest first), those within the newest w frames first."""
    if count == 0:
        yield ()
        return
    for w in range(count, len(recs) + 1):
        oldest = recs[len(recs) - w]
        for rest in itertools.combinations(recs[len(recs) - w + 1:], count - 1):
            yield (oldest, *rest)


class Pool:
    """Plant frames no segment has taken yet, without repeats (section 3)."""

    def __init__(self) -> None:
        self.frames: dict[bytes, tuple[can.Message, int]] = {}  # record -> (frame, age)
        self.recent: list[set[bytes]] = []  # records of the last 8 segments taken

    def add(self, msg: can.Message) -> None:
        rec = record(msg)
        self.frames.pop(rec, None)  # a copy: the one here becomes the newest
        self.frames[rec] = (msg, 0)
        if len(self.frames) > 512:  # the oldest goes (another run's frames, a flood)
            del self.frames[next(iter(self.frames))]

    def take(self, count: int, want: int, tries: int = 4096) -> list[can.Message] | None:
        recs = list(self.frames)
        if len(recs) < count:
            return None
        sets = [recs] if len(recs) == count else itertools.islice(newest_first(recs, count),
                                                                  tries)
        for combo in sets:
            chosen = next((o for o in orders(combo) if digest(o) == want), None)
            if chosen is not None:
                out = [self.frames.pop(r)[0] for r in chosen]
                self.recent = [*self.recent[-7:], set(chosen)]
                late = set().union(*self.recent)
                self.frames = {r: (m, a + 1) for r, (m, a) in self.frames.items()
                               if a < 8 and r not in late}
                return out
        return None

    def age(self) -> None:
        """A new tick whose segment was not complete: every frame ages by one."""
        self.frames = {r: (m, a + 1) for r, (m, a) in self.frames.items() if a < 8}


def run_lockstep(bus: can.BusABC, ecu: Ecu, start_timeout_s: float,
                 peer_timeout_s: float, sender: Sender) -> int:
    """docs/protocol.md section 3."""
    tick_id = ecu.id["SIL_Tick"]
    pool = Pool()
    held: dict[str, int] | None = None  # the newest tick whose segment is not complete
    last_complete: int | None = None
    asked_after: int | None = -1
    cache: list[can.Message] = []
    cache_tick: int | None = None
    wait_s = 0.020
    t_start = last_rx = time.monotonic()
    started = False
    run_id = 0  # none yet: the RunId of the first SIL_Tick heard (section 1)

    def request(kind: int) -> None:
        after = NO_TICK if last_complete is None else last_complete
        bus.send(ecu.sil("SIL_Request", {"RequestAfterTick": after, "RequestKind": kind,
                                         "RequestRunId": run_id}))

    idle_from = t_start  # idle: no SIL_Tick of our run since (other traffic does not count)
    while True:
        now = time.monotonic()
        if started and now - last_rx > peer_timeout_s:
            print(f"plant lost: silent for {now - last_rx:.1f} s", file=sys.stderr)
            return 1
        if not started and now - t_start > start_timeout_s:
            print(f"no plant within {start_timeout_s:g} s", file=sys.stderr)
            return 1
        msg = bus.recv(timeout=max(0.0, idle_from + wait_s - now))
        if msg is None:
            if time.monotonic() < idle_from + wait_s:
                continue
            request(WAITING)  # only here: the receive queue is empty
            wait_s = min(2.0 * wait_s, 1.0)
            idle_from = time.monotonic()
            continue
        aid = msg.arbitration_id
        if ecu.is_plant_frame(msg):
            pool.add(msg)
            if held is None:
                continue
            tick = held  # a frame the held segment may have waited for
        else:
            if msg.is_extended_id or aid in ecu.own_ids:
                continue  # our own echo, or another ECU's ack/request
            if ecu.is_stop(msg, run_id):
                return 0
            if aid != tick_id:
                continue
            if len(msg.data) != 16:
                print(f"the plant speaks another lockstep protocol (SIL_Tick of "
                      f"{len(msg.data)} bytes); this ECU speaks {PROTOCOL_VERSION}",
                      file=sys.stderr)
                return 2
            tick = ecu.decode_sil(msg)
            if tick["ProtocolVersion"] != PROTOCOL_VERSION:
                print(f"the plant speaks lockstep protocol {tick['ProtocolVersion']}; this "
                      f"ECU speaks {PROTOCOL_VERSION}", file=sys.stderr)
                return 2
            if run_id == 0:
                run_id = tick["RunId"]  # our run from now on
            if tick["RunId"] != run_id:
                continue  # another run's plant on the same bus
            started = True
            wait_s = 0.020
            last_rx = idle_from = time.monotonic()
            k = tick["TickIndex"]
            if last_complete is not None and k <= last_complete:
                if cache and cache_tick == k:  # rule 1: a copy; the plant lost our answer
                    sender.send_all(cache)
                continue
        k, flags, gap = tick["TickIndex"], tick["TickFlags"], tick["TickGap"]
        gap_ok = gap == 0 if last_complete is None else k - gap == last_complete
        tries = 64 if tick is held else 4096  # a frame for the held tick: the newest sets
        segment = pool.take(tick["FrameCount"], tick["SegmentDigest"], tries) if gap_ok else None
        if segment is None:  # rule 2
            if tick is not held:
                pool.age()
            held = tick if gap_ok else None
            if asked_after != last_complete:
                asked_after = last_complete
                request(FRAMES_MISSING)
            continue
        held = None
        t = k * DT_S  # rule 3
        for f in segment:
            ecu.feed(f, t)
        last_complete = k
        asked_after = -1
        if flags & ANSWER:
            out = sorted(ecu.cycle(t, ecu.due(k)), key=lambda m: m.arbitration_id)  # canonical
            out.append(ecu.sil("SIL_Ack", {
                "AckTickIndex": k, "AckFrameCount": len(out), "AckFlags": 0,
                "AckProtocolVersion": PROTOCOL_VERSION,
                "AckDigest": digest([record(m) for m in out]), "AckRunId": run_id}))
            sender.send_all(out)
            cache, cache_tick = out, k


def run_realtime(bus: can.BusABC, ecu: Ecu, start_timeout_s: float,
                 peer_timeout_s: float, pace: float = 1.0) -> int:
    """docs/protocol.md section 4: own 1 ms schedule on the monotonic clock.

    At ``pace`` R (the plant's ``--pace``) a cycle of 1 ms of simulated time takes
    1/R ms of wall time.
    """
    period = DT_S / pace
    t0 = time.monotonic()
    while True:  # wait for the plant's first frame
        msg = bus.recv(timeout=0.1)
        if msg is not None and ecu.is_plant_frame(msg):
            break
        if msg is not None and ecu.is_stop(msg, 0):
            return 0
        if time.monotonic() - t0 > start_timeout_s:
            print(f"no plant within {start_timeout_s:g} s", file=sys.stderr)
            return 1
    start = time.monotonic()
    ecu.feed(msg, 0.0)
    last_rx = start
    k = 0
    while True:
        deadline = start + k * period
        while (now := time.monotonic()) < deadline:
            if deadline - now > 3e-4:
                time.sleep(deadline - now - 2e-4)
        t = k * DT_S
        for _ in range(64):  # what has arrived, bounded
            m = bus.recv(timeout=0.0)
            if m is None:
                break
            if ecu.is_plant_frame(m):
                ecu.feed(m, t)
                last_rx = now
            elif ecu.is_stop(m, 0):
                return 0
        if now - last_rx > peer_timeout_s:
            print(f"plant lost: silent for {now - last_rx:.1f} s", file=sys.stderr)
            return 1
        for m in ecu.cycle(t, ecu.due(k)):
            bus.send(m)
        late = int((time.monotonic() - start) / period) - k
        k += 1 + max(0, late - 1)  # skipped cycles keep the grid


def _udp_multicast(spec: str, rest: str) -> can.BusABC:
    group, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit():
        raise SystemExit(f"error: --bus {spec!r}: expected udp_multicast:<group>:<port>")
    return can.Bus(interface="udp_multicast", channel=group, port=int(port), hop_limit=0)


def _socketcan(spec: str, rest: str) -> can.BusABC:
    if not rest:
        _unknown(spec)
    return can.Bus(interface="socketcan", channel=rest, fd=True)  # the markers are CAN FD


def _unknown(spec: str) -> NoReturn:
    raise SystemExit(f"error: --bus {spec!r}: expected udp_multicast:<group>:<port> or "
                     "socketcan:<interface>")


BUSES = {"udp_multicast": _udp_multicast, "socketcan": _socketcan}
"""The buses this ECU opens, by the spec's first part (python-can interface names)."""


def open_bus(spec: str) -> can.BusABC:
    """``udp_multicast:<group>:<port>`` (host-local: hop limit 0) or ``socketcan:<if>``."""
    kind, _, rest = spec.partition(":")
    opener = BUSES.get(kind)
    if opener is None:
        _unknown(spec)
    return opener(spec, rest)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bus", required=True, help="udp_multicast:<group>:<port> or "
                    "socketcan:<interface>")
    ap.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    ap.add_argument("--dbc", type=Path,
                    default=Path(__file__).resolve().parents[2] / "dbc" / "eps.dbc",
                    help="the system's DBC (default: the repository's dbc/eps.dbc)")
    ap.add_argument("--start-timeout", type=float, default=120.0, metavar="S",
                    help="give up when no plant frame came within S seconds")
    ap.add_argument("--peer-timeout", type=float, default=60.0, metavar="S",
                    help="give up on a plant silent for S seconds")
    ap.add_argument("--rt-priority", type=int, default=50, metavar="N",
                    help="realtime: SCHED_FIFO priority when permitted (0: normal scheduler)")
    ap.add_argument("--pace", type=float, default=1.0, metavar="R",
                    help="realtime: simulated seconds per wall second, as the plant's "
                    "--pace (default 1)")
    ap.add_argument("--drop", type=float, default=0.0, metavar="P",
                    help="lockstep: lose each of our own frames with probability P (a test)")
    ap.add_argument("--drop-what", choices=["answers", "acks"], default="answers",
                    help="which of our frames --drop loses: the answers' frames or the acks")
    ap.add_argument("--seed", type=int, default=0, help="seed of --drop")
    args = ap.parse_args(argv)
    if not (0.0 <= args.drop <= 0.5):
        ap.error(f"--drop {args.drop!r}: expected a probability from 0 to 0.5")
    if not (0.001 <= args.pace <= 1000.0):
        ap.error(f"--pace {args.pace!r}: expected a number from 0.001 to 1000")
    if args.mode == "realtime" and args.rt_priority > 0 and hasattr(os, "sched_setscheduler"):
        try:  # as steer-sil's own nodes do: a loaded machine must not delay the ECU
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (OSError, ValueError):
            pass
    if not args.dbc.is_file():
        ap.error(f"--dbc {str(args.dbc)!r} not found")
    ecu = Ecu(args.dbc, Params())
    bus = open_bus(args.bus)
    print("READY", flush=True)
    try:
        if args.mode == "lockstep":
            sender = Sender(bus, ecu.id["SIL_Ack"], args.drop, args.seed, args.drop_what)
            return run_lockstep(bus, ecu, args.start_timeout, args.peer_timeout, sender)
        return run_realtime(bus, ecu, args.start_timeout, args.peer_timeout, args.pace)
    except KeyboardInterrupt:
        return 130
    finally:
        bus.shutdown()


if __name__ == "__main__":
    sys.exit(main())

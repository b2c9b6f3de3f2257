"""Fuzzing a running ECU: 10⁵ random and mutated frames into ``steer-sil ecu`` processes.

For the EPS ECU and the autosteer ECU each, this test plays the plant's side of the
lockstep protocol (docs/protocol.md) against ``steer-sil ecu`` processes on a private
``udp_multicast`` port: every tick the ECU gets plausible sensor frames with running
counters and, in bursts, fuzz frames: random ids (standard and extended) and lengths,
the inputs' ids with a wrong length or random bytes, valid-CRC frames with wild values
(with a random or with the expected counter: the E2E check passes, the values must be
caught by the plausibility checks or the safety limits), and replayed stale frames. The
clean stretches between the bursts let the ECU recover and assist, so the limits are
exercised in operation too. Checked: the ECU never crashes (exit status 0 at the end, no
traceback or error in its stderr log), answers every tick, and every command it sends is
within the safety limits of its calibration (:mod:`steer_sil.ecu.safety`) or the safe
state. Frames and time stamps are simulated (lockstep): nothing depends on wall time.
The run takes about 20 s on an idle two-core host (slow).
"""

from __future__ import annotations

import math
import random
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import pytest
from helpers import free_udp_port

from steer_sil.ecu.autosteer_calibration import load_tractor_calibration
from steer_sil.ecu.calibration import load_calibration
from steer_sil.harness import systems
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.sil import (
    SilAck,
    SilControl,
    SilRequest,
    SilTick,
    canonical,
    digest,
    frame_record,
)
from steer_sil.harness.nodes.lockstep import NO_TICK, TICK_ANSWER, frame_key
from steer_sil.harness.systems.eps.frames import InvRotor, InvStatus, TasTorque, VgwVehicle
from steer_sil.harness.systems.tractor.frames import GuidanceSetPoint, TgwVehicle, WasAngle
from steer_sil.harness.transport import open_bus
from steer_sil.harness.transport.io import Waiter, send_frames
from steer_sil.harness.transport.udp_multicast import DEFAULT_UDP_GROUP

pytestmark = [pytest.mark.slow, pytest.mark.multiprocess]

FUZZ_FRAMES = 50_000
"""Fuzz frames per ECU (two ECUs: 10⁵ in all)."""
PROCESSES = 2
"""ECU processes per ECU (each gets its share of the fuzz frames from a fresh start)."""
SIL_IDS = range(0x7F0, 0x7F4)
"""The harness's lockstep frames: not fuzzed (the protocol itself is not under test)."""
DIAG_IDS = frozenset({0x7A0, 0x7A1, 0x7A8, 0x7A9, 0x7DF, 0x7B0, 0x7B1})
"""The matrices' UDS and XCP ids: not fuzzed here (a tester's requests may reset the ECU or
stop its commands by design; malformed requests are tests/test_uds_server.py's and
tests/test_xcp_slave.py's)."""


@dataclass
class Source:
    """One plant input of the ECU: its period (ticks) and how to make a plausible frame."""

    name: str
    every: int
    make: Any
    counter: int = 0
    history: deque[can.Message] = field(default_factory=lambda: deque(maxlen=40))


class Fuzzer:
    """The plant's side of lockstep with fuzz frames (see the module docstring)."""

    def __init__(self, system: str, codec: Codec, sources: list[Source], period_ticks: int,
                 seed: int) -> None:
        self.codec = codec
        self.sources = sources
        self.period = period_ticks
        self.rng = random.Random(seed)
        self.inputs = [codec.frame_id(s.name) for s in sources]
        self.fuzzed = 0
        self.kinds: dict[str, int] = {}

    def _fuzz(self, rng: random.Random, tick: int) -> can.Message:
        c = self.codec
        kind = rng.choice(("random-id", "extended", "input-length", "input-bytes",
                           "signed-wild", "signed-next", "stale"))
        self.kinds[kind] = self.kinds.get(kind, 0) + 1
        if kind == "random-id":
            fid = rng.randrange(0x7F0)
            while fid in DIAG_IDS:
                fid = rng.randrange(0x7F0)
            return can.Message(arbitration_id=fid, is_extended_id=False,
                               data=bytes(rng.getrandbits(8) for _ in range(rng.randrange(9))))
        if kind == "extended":
            return can.Message(arbitration_id=rng.randrange(1 << 29), is_extended_id=True,
                               data=bytes(rng.getrandbits(8) for _ in range(rng.randrange(9))))
        src = rng.choice(self.sources)
        mc = c.matrix.message(src.name)
        if kind == "stale" and src.history:
            old = rng.choice(list(src.history))
            return can.Message(arbitration_id=old.arbitration_id, data=bytes(old.data),
                               is_extended_id=False)
        if kind == "input-length":
            n = rng.choice([x for x in range(9) if x != mc.length])
            data = bytes(rng.getrandbits(8) for _ in range(n))
        else:
            data = bytes(rng.getrandbits(8) for _ in range(mc.length))
            if kind == "signed-wild":
                data = mc.sign(data, counter=rng.randrange(16))
            elif kind == "signed-next":
                data = mc.sign(data, counter=src.counter % 16)
        return can.Message(arbitration_id=mc.frame_id, data=data, is_extended_id=False)

    def segment(self, tick: int, burst: bool) -> list[can.Message]:
        """The frames of one segment (unique: the lockstep transport drops duplicates)."""
        rng = self.rng
        out: list[can.Message] = []
        for s in self.sources:
            if tick % s.every:
                continue
            msg = self.codec.encode(s.make(tick), counter=s.counter % 16)
            s.counter += 1
            s.history.append(msg)
            if burst and rng.random() < 0.3:
                out.append(self._fuzz(rng, tick))  # the sensor's frame replaced
            else:
                out.append(msg)
        if burst:
            out.extend(self._fuzz(rng, tick) for _ in range(rng.randrange(2, 7)))
        seen: set[tuple[int, bool, bytes]] = set()
        unique = []
        for m in out:
            k = frame_key(m)
            if k not in seen and not (not m.is_extended_id and m.arbitration_id in SIL_IDS):
                seen.add(k)
                unique.append(m)
        self.fuzzed += sum(1 for m in unique if not any(m is h for s in self.sources
                                                        for h in s.history))
        return unique


@dataclass
class Outcome:
    answers: list[tuple[int, list[can.Message]]] = field(default_factory=list)
    returncode: int | None = None
    stderr: str = ""


def _drive(fuzz: Fuzzer, system: str, scenario: str, tmp: Path, n_fuzz: int,
           clean: int, burst: int) -> Outcome:
    """One ECU process through clean stretches and bursts until ``n_fuzz`` fuzz frames."""
    codec = fuzz.codec
    bus_spec = f"udp_multicast:{DEFAULT_UDP_GROUP}:{free_udp_port()}"
    tmp.mkdir(parents=True, exist_ok=True)
    err = tmp / "ecu.stderr.log"
    proc = subprocess.Popen(
        [sys.executable, "-m", "steer_sil.harness.cli", "ecu", "--scenario", scenario, "--bus",
         bus_spec, "--mode", "lockstep", "--out", str(tmp), "--ready", "--lifeline",
         "--rt-priority", "0"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err.open("wb"))
    out = Outcome()
    bus = open_bus(bus_spec)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().decode()
        assert line.startswith("READY"), (line, err.read_text())
        waiter = Waiter(bus)
        ids = {n: codec.frame_id(n) for n in ("SIL_Ack", "SIL_Request")}
        tick = prev = 0
        phase = 0
        while fuzz.fuzzed < n_fuzz:
            in_burst = phase % (clean + burst) >= clean
            frames = canonical(fuzz.segment(tick, in_burst))  # a segment goes out so
            mark = codec.encode(SilTick(tick=tick, flags=TICK_ANSWER, count=len(frames),
                                        gap=0 if tick == 0 else tick - prev,
                                        digest=digest(frame_record(m) for m in frames)))
            seg = [*frames, mark]
            send_frames(bus, seg)
            answer: list[can.Message] = []
            pending: list[can.Message] = []
            deadline = time.monotonic() + 30.0  # generous: a loaded host, never a timing check
            while True:
                msgs = waiter.wait(0.5)
                done = False
                for m in msgs:
                    if m.arbitration_id == ids["SIL_Request"]:
                        req = codec.decode(m).frame
                        assert isinstance(req, SilRequest)
                        if req.after_tick == NO_TICK or req.after_tick < tick:
                            send_frames(bus, seg)  # lost on the way: the segment again
                        continue
                    if m.arbitration_id == ids["SIL_Ack"]:
                        # an answer ends with its SIL_Ack (tick, frame count); a copy of an
                        # earlier tick's answer (sent again) is not this tick's
                        d = codec.decode(m).frame
                        assert isinstance(d, SilAck)
                        if d.tick == tick and len(pending) >= d.count:
                            answer = pending[len(pending) - d.count:]
                            done = True
                            break
                        pending = []
                    else:
                        pending.append(m)
                if done:
                    break
                if time.monotonic() > deadline:  # also while it keeps asking
                    rc = proc.poll()
                    pytest.fail(f"{system} ECU did not answer tick {tick} (exit status {rc}): "
                                f"{err.read_text()[-2000:]}")
            out.answers.append((tick, answer))
            prev = tick
            tick += fuzz.period
            phase += 1
        send_frames(bus, [codec.encode(SilControl(command=2, reason=1))])
        out.returncode = proc.wait(60)
    finally:
        bus.shutdown()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for fh in (proc.stdin, proc.stdout):
            if fh is not None:
                fh.close()
    out.stderr = err.read_text(encoding="utf-8", errors="replace")
    return out


def _eps_sources() -> list[Source]:
    def tas(k: int) -> TasTorque:
        return TasTorque(hand_torque_Nm=2.0 * math.sin(2 * math.pi * k / 1000.0), status=0)

    return [
        Source("TAS_Torque", 1, tas),
        Source("INV_Rotor", 1, lambda k: InvRotor(rotor_speed_rad_s=0.0, rotor_angle_rad=0.0,
                                                  inverter_state=1)),
        Source("VGW_Vehicle", 10, lambda k: VgwVehicle(vehicle_speed_kph=10.0,
                                                       steering_wheel_angle_deg=0.0)),
        Source("INV_Status", 10, lambda k: InvStatus(ids_A=0.0, iqs_A=0.0, dc_voltage_V=12.0,
                                                     inverter_state=1, fault_bits=0)),
    ]


def _tractor_sources() -> list[Source]:
    return [
        Source("WAS_Angle", 10, lambda k: WasAngle(pot_voltage_V=2.32, status=0)),
        Source("GUI_SetPoint", 10, lambda k: GuidanceSetPoint(
            target_angle_deg=5.0 * math.sin(2 * math.pi * k / 4000.0), mode=1,
            test_voltage_V=0.0)),
        Source("TGW_Vehicle", 100, lambda k: TgwVehicle(ground_speed_kph=8.0)),
    ]


def _check_process(system: str, out: Outcome) -> None:
    assert out.returncode == 0, (system, out.stderr[-3000:])
    text = out.stderr.lower()
    assert "traceback" not in text and "error" not in text and "exception" not in text, \
        out.stderr[-3000:]


def _eps_check(out: Outcome, codec: Codec, states: dict[str, int]) -> None:
    s = load_calibration("eps").safety
    lim = s.max_motor_torque_Nm + 1e-3  # one LSB of MotorTorqueRef
    prev: float | None = None
    for tick, frames in out.answers:
        for m in frames:
            d = codec.decode(m)
            f = d.frame
            name = d.name
            assert d.crc_ok is not False, (tick, name)
            if name == "ECU_Status":
                torque = f.motor_torque_ref_Nm
                state = f.state
                states[str(state)] = states.get(str(state), 0) + 1
                assert abs(torque) <= lim, (tick, torque)
                if state == 0:  # INIT: no torque
                    assert torque == 0.0, (tick, torque)
                if state == 4:  # FAULT: zero torque, or falling towards it
                    assert prev is None or abs(torque) <= abs(prev) + 1e-3, (tick, torque, prev)
                if prev is not None:  # 10 cycles apart: at most 10 rate steps
                    step = 10 * max(s.max_torque_rate_up_Nm_per_cycle,
                                    s.max_torque_rate_down_Nm_per_cycle)
                    assert abs(torque - prev) <= step + 2e-3, (tick, torque, prev)
                prev = torque
            elif name == "ECU_MotorCmd":
                assert all(math.isfinite(x) for x in (f.ids_ref_A, f.iqs_ref_A,
                                                      f.field_angle_rad, f.field_speed_rad_s))


def _tractor_check(out: Outcome, codec: Codec, states: dict[str, int]) -> None:
    s = load_tractor_calibration("tractor").safety
    prev: float | None = None
    state = 0
    for tick, frames in out.answers:
        cmd = None
        for m in frames:
            d = codec.decode(m)
            assert d.crc_ok is not False, (tick, d.name)
            if d.name == "AS_Status":
                state = d.frame.state
                states[str(state)] = states.get(str(state), 0) + 1
            elif d.name == "AS_ValveCmd":
                cmd = d.frame
        assert cmd is not None, tick  # the valve command every 10 ms cycle
        a, b = cmd.duty_a_pct, cmd.duty_b_pct
        duty = b - a
        assert abs(duty) <= s.max_duty_pct + 0.1 and (a == 0.0 or b == 0.0), (tick, a, b)
        if state not in (2, 3):  # not CLOSED_LOOP / OPEN_LOOP_TEST: the valve is off
            assert (a, b, cmd.enable) == (0.0, 0.0, False), (tick, state, a, b)
        elif state == 2 and prev is not None:
            assert abs(duty - prev) <= s.max_duty_step_pct + 0.2, (tick, duty, prev)
        prev = duty if cmd.enable else 0.0


@pytest.mark.parametrize("system", ["eps", "tractor"])
def test_fuzzed_frames_never_crash_the_ecu_and_its_commands_stay_within_the_limits(
        tmp_path: Path, system: str, capsys: pytest.CaptureFixture[str]) -> None:
    sy = systems.get(system)
    codec = systems.codec_for(sy)
    # scenario, plant sources, fuzz period (ticks), seed base, clean/burst phases, check
    setup: dict[str, tuple[str, Any, int, int, int, int, Any]] = {
        "eps": ("eps-standstill-sine", _eps_sources, 1, 100, 700, 300, _eps_check),
        "tractor": ("tractor-track", _tractor_sources, 10, 200, 40, 20, _tractor_check),
    }
    scenario, sources, period, seed, clean, burst, check = setup[system]
    states: dict[str, int] = {}
    kinds: dict[str, int] = {}
    total = 0
    for p in range(PROCESSES):
        fuzz = Fuzzer(system, codec, sources(), period, seed=seed + p)
        out = _drive(fuzz, system, scenario, tmp_path / f"p{p}", FUZZ_FRAMES // PROCESSES,
                     clean=clean, burst=burst)
        check(out, codec, states)
        _check_process(system, out)
        total += fuzz.fuzzed
        for k, n in fuzz.kinds.items():
            kinds[k] = kinds.get(k, 0) + n
    with capsys.disabled():
        print(f"\n{system}: {total} fuzz frames ({kinds}); status frames by state {states}")
    assert total >= FUZZ_FRAMES
    # the fuzz reached the ECU in operation and in its safe state
    run, safe = ("2", "4")
    assert states.get(run, 0) > 0 and states.get(safe, 0) > 0, states

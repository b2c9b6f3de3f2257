"""Tests of steer_sil.ecu.controller.EpsController: states, faults, recovery, field angle, cost."""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from typing import ClassVar

import pytest

from steer_sil.ecu.calibration import EpsCalibration, load_calibration
from steer_sil.ecu.controller import EcuOutput, EcuState, EpsController
from steer_sil.ecu.diagnostics import Dtc

DT = 1e-3
N_FLUX = 200  # flux ramp 0.2 s
N_UP = 500  # assist ramp-up 0.5 s
N_DOWN = 200  # ramp-down 0.2 s
RECOVERY = 50


@pytest.fixture(scope="module")
def cal() -> EpsCalibration:
    return load_calibration("eps")


@dataclass
class Plant:
    """Sends the ECU's input frames like the plant would: 1 ms and 10 ms schedules.

    The steering wheel turns with the rotor (θ_sw += i·ω_rm·dt, i = 1/20) and the
    torsion bar twists by M_H/k_tb on top, so that the rotor plausibility check
    sees a consistent drive. ``faults`` injects an E2E fault per input ("tas",
    "rot", "veh", "inv"): "length", "frozen" (counter stops), "jump" (one frame
    lost), "crc" or "timeout" (nothing sent); ``rotor_sign`` scales the rotor
    speed the ECU receives (−1: a sensor of the wrong sign).
    """

    ecu: EpsController
    hand_torque: float = 3.0
    rotor_speed: float = 0.0
    vehicle_speed: float = 0.0
    k: int = 0
    wheel_deg: float = 0.0
    rotor_sign: float = 1.0
    counters: dict[str, int] = field(
        default_factory=lambda: {"tas": 0, "rot": 0, "veh": 0, "inv": 0}
    )
    outputs: list[EcuOutput] = field(default_factory=list)
    faults: dict[str, str] = field(default_factory=dict)

    def _next(self, name: str) -> int:
        c = self.counters[name]
        self.counters[name] = (c + 1) % 16
        return c

    _NAMES: ClassVar[dict[str, str]] = {
        "tas": "TAS_Torque", "rot": "INV_Rotor", "veh": "VGW_Vehicle", "inv": "INV_Status"
    }

    def _send(self, key: str, t: float, send: object, crc_ok: bool = True) -> None:
        """Send one frame of input ``key`` through ``send(t, counter, crc_ok)`` or a fault."""
        fault = self.faults.get(key)
        if fault == "timeout":
            self._next(key)
            return
        if fault == "length":
            self._next(key)
            self.ecu.on_invalid_frame(self._NAMES[key], t, "length")
            return
        if fault == "frozen":
            c = (self.counters[key] - 1) % 16
        else:
            if fault == "jump":
                self._next(key)  # one frame lost
                del self.faults[key]
            c = self._next(key)
        send(t, c, crc_ok and fault != "crc")  # type: ignore[operator]

    def cycle(
        self,
        tas: bool = True,
        tas_crc: bool = True,
        rotor_crc: bool = True,
        hand_torque: float | None = None,
        inverter_state: int = 1,
    ) -> EcuOutput:
        t = self.k * DT
        ecu = self.ecu
        mh = self.hand_torque if hand_torque is None else hand_torque
        if tas:
            self._send("tas", t, lambda t, c, ok: ecu.on_hand_torque(t, c, ok, mh, 0), tas_crc)
        w = self.rotor_sign * self.rotor_speed
        self._send("rot", t, lambda t, c, ok: ecu.on_rotor(t, c, ok, w, 0.0, inverter_state),
                   rotor_crc)  # fmt: skip
        if self.k % 10 == 0:
            sw = self.wheel_deg + math.degrees(self.hand_torque / K_TB)
            v = self.vehicle_speed
            self._send("veh", t, lambda t, c, ok: ecu.on_vehicle(t, c, ok, v, sw))
            self._send("inv", t, lambda t, c, ok: ecu.on_inverter_status(t, c, ok, 0.0, 0.0,
                                                                          12.0, 1, 0))  # fmt: skip
        y = ecu.step(t)
        self.outputs.append(y)
        self.k += 1
        self.wheel_deg += math.degrees(0.05 * self.rotor_speed * DT)
        return y

    def run(self, n: int, **kw: object) -> EcuOutput:
        y = self.outputs[-1] if self.outputs else None
        for _ in range(n):
            y = self.cycle(**kw)  # type: ignore[arg-type]
        assert y is not None
        return y


K_TB = 2.0 * 180.0 / math.pi  # the eps calibration's torsion-bar stiffness, N·m/rad


def states(outputs: list[EcuOutput]) -> list[EcuState]:
    seq: list[EcuState] = []
    for y in outputs:
        if not seq or seq[-1] != y.state:
            seq.append(y.state)
    return seq


def assisted_plant(
    cal: EpsCalibration,
    hand_torque: float = 3.0,
    rotor_speed: float = 0.0,
    vehicle_speed: float = 0.0,
) -> Plant:
    """A plant + ECU run through the flux build and the assist ramp-up."""
    p = Plant(EpsController(cal), hand_torque, rotor_speed, vehicle_speed)
    p.run(N_FLUX + N_UP + 10)
    return p


def test_start_up_sequence(cal: EpsCalibration) -> None:
    ecu = EpsController(cal)
    y0 = ecu.step(-DT)
    assert y0.state is EcuState.INIT and not y0.enable and y0.ids_ref_A == 0.0
    p = Plant(ecu)
    y = p.cycle()
    assert y.state is EcuState.FLUX_BUILD and y.enable
    assert y.support_torque_ref_Nm == 0.0 and y.iqs_ref_A == 0.0
    p.run(N_FLUX + N_UP + 10)
    assert states([y0, *p.outputs]) == [EcuState.INIT, EcuState.FLUX_BUILD, EcuState.ASSIST]
    n_assist = next(i for i, o in enumerate(p.outputs) if o.state is EcuState.ASSIST)
    assert n_assist == N_FLUX
    assert p.outputs[0].ids_ref_A == 0.0
    assert p.outputs[N_FLUX].ids_ref_A == pytest.approx(40.0)
    # no torque during the flux build; then the assist ramps up to the full map value
    assert all(o.motor_torque_ref_Nm == 0.0 for o in p.outputs[:N_FLUX])
    ramp = [o.support_torque_ref_Nm for o in p.outputs[N_FLUX : N_FLUX + N_UP]]
    assert ramp == sorted(ramp) and ramp[0] == pytest.approx(70.0 / N_UP)
    y = p.outputs[-1]
    assert y.support_torque_ref_Nm == pytest.approx(70.0)
    assert y.motor_torque_ref_Nm == pytest.approx(3.5)  # i·M*_E = 70 / 20
    assert y.ids_ref_A == pytest.approx(40.0)
    assert y.iqs_ref_A == pytest.approx(61.25)  # eq. 25: 0.35 · 3.5 / 0.02
    assert y.dtc == 0


def test_waits_for_all_inputs(cal: EpsCalibration) -> None:
    ecu = EpsController(cal)
    for k in range(20):
        ecu.on_hand_torque(k * DT, k % 16, True, 1.0, 0)
        ecu.on_rotor(k * DT, k % 16, True, 0.0, 0.0, 1)
        assert ecu.step(k * DT).state is EcuState.INIT  # no VGW/INV_Status yet
    assert ecu.stats().dtc == 0


def test_support_follows_speed_and_sign(cal: EpsCalibration) -> None:
    p = assisted_plant(cal, vehicle_speed=100.0, hand_torque=-3.0)
    y = p.outputs[-1]
    assert y.support_torque_ref_Nm == pytest.approx(-10.0)
    assert y.motor_torque_ref_Nm == pytest.approx(-0.5)
    assert y.iqs_ref_A < 0.0


def test_crc_fault_ramps_down_and_recovers(cal: EpsCalibration) -> None:
    p = assisted_plant(cal)
    k0 = len(p.outputs)
    # 300 ms of corrupted TAS frames carrying a wrong value that must never be used
    bad = [p.cycle(tas_crc=False, hand_torque=8.0) for _ in range(300)]
    assert bad[0].state is EcuState.RAMP_DOWN
    assert bad[0].dtc & Dtc.TAS_CRC
    for j, y in enumerate(bad[: N_DOWN - 1]):
        assert y.state is EcuState.RAMP_DOWN
        assert y.support_torque_ref_Nm == pytest.approx(70.0 * (1 - (j + 1) / N_DOWN), abs=1e-6)
    assert bad[N_DOWN - 1].state is EcuState.FAULT
    assert all(y.support_torque_ref_Nm == 0.0 and y.motor_torque_ref_Nm == 0.0
               for y in bad[N_DOWN - 1 :])  # fmt: skip
    assert all(y.enable and y.ids_ref_A == pytest.approx(40.0) for y in bad)  # flux held
    # no usable frame for 300 ms is also a timeout
    assert bad[3].dtc == Dtc.TAS_CRC | Dtc.TAS_TIMEOUT
    # good frames again (the first one INITIAL after the timeout): the recovery run
    good = [p.cycle() for _ in range(RECOVERY + N_UP + 10)]
    assert good[0].dtc == Dtc.TAS_CRC | Dtc.TAS_TIMEOUT
    assert good[RECOVERY - 2].state is EcuState.FAULT
    assert good[RECOVERY - 1].state is EcuState.ASSIST and good[RECOVERY - 1].dtc == 0
    assert good[RECOVERY - 1].support_torque_ref_Nm == pytest.approx(70.0 / N_UP)
    assert good[-1].support_torque_ref_Nm == pytest.approx(70.0)
    assert states(p.outputs[k0:]) == [EcuState.RAMP_DOWN, EcuState.FAULT, EcuState.ASSIST]
    s = p.ecu.stats()
    assert s.dtc == 0
    assert s.dtc_ever_names == ("TAS_CRC", "TAS_TIMEOUT")
    assert s.inputs[0].name == "TAS_Torque" and s.inputs[0].crc_errors == 300
    assert s.fault_entries == 1
    assert s.inputs[0].timeouts == 1 and s.inputs[0].sequence_errors == 0
    assert s.to_dict()["inputs"]["TAS_Torque"]["timeouts"] == 1


def test_short_fault_resumes_from_current_factor(cal: EpsCalibration) -> None:
    p = assisted_plant(cal)
    p.cycle(tas_crc=False)
    ys = [p.cycle() for _ in range(RECOVERY + 2)]
    i = next(i for i, y in enumerate(ys) if y.state is EcuState.ASSIST)
    factor_before = ys[i - 1].support_torque_ref_Nm / 70.0
    assert 0.7 < factor_before < 0.8  # ≈ 51 cycles of the 200-cycle ramp
    assert ys[i].support_torque_ref_Nm == pytest.approx(70.0 * (factor_before + 1 / N_UP))


def test_timeout_sets_bit(cal: EpsCalibration) -> None:
    p = assisted_plant(cal)
    ys = [p.cycle(tas=False) for _ in range(6)]
    # last frame at t_k0 - 1 ms; frames due at +1, +2, +3 ms missing; detected at +4 ms
    assert [bool(y.dtc & Dtc.TAS_TIMEOUT) for y in ys] == [False, False, False, True, True, True]
    assert ys[3].state is EcuState.RAMP_DOWN
    assert p.ecu.stats().inputs[0].timeouts == 1


def test_range_fault(cal: EpsCalibration) -> None:
    p = assisted_plant(cal)
    y = p.cycle(hand_torque=20.0)
    assert y.dtc == Dtc.TAS_RANGE and y.state is EcuState.RAMP_DOWN
    assert y.support_torque_ref_Nm == pytest.approx(70.0 * (1 - 1 / N_DOWN))  # 3 N·m kept
    assert p.ecu.stats().inputs[0].range_errors == 1


def test_rotor_fault_disables_inverter_and_rebuilds_flux(cal: EpsCalibration) -> None:
    p = assisted_plant(cal)
    k0 = len(p.outputs)
    y = p.cycle(rotor_crc=False)
    assert y.state is EcuState.FAULT and not y.enable
    assert y.dtc & Dtc.ROTOR_CRC and y.motor_torque_ref_Nm == 0.0 and y.ids_ref_A == 0.0
    p.run(1 + RECOVERY + N_FLUX + N_UP)
    assert states(p.outputs[k0:]) == [
        EcuState.FAULT, EcuState.FLUX_BUILD, EcuState.ASSIST,
    ]  # fmt: skip
    assert p.outputs[-1].support_torque_ref_Nm == pytest.approx(70.0)


def test_inverter_fault_disables_inverter(cal: EpsCalibration) -> None:
    p = assisted_plant(cal)
    y = p.cycle(inverter_state=2)
    assert y.dtc == Dtc.INVERTER_FAULT and y.state is EcuState.FAULT and not y.enable


def test_assist_disabled(cal: EpsCalibration) -> None:
    p = Plant(EpsController(cal, assist_enabled=False))
    p.run(N_FLUX + 100)
    assert states(p.outputs) == [EcuState.FLUX_BUILD, EcuState.ASSIST_OFF]
    y = p.outputs[-1]
    assert y.enable and y.ids_ref_A == pytest.approx(40.0)
    assert y.motor_torque_ref_Nm == 0.0 and y.support_torque_ref_Nm == 0.0
    assert y.iqs_ref_A == 0.0


@pytest.mark.parametrize("advance", [1e-3, 0.0])
def test_field_angle_integration_and_advance(cal: EpsCalibration, advance: float) -> None:
    cal = dataclasses.replace(cal, foc=dataclasses.replace(cal.foc, field_angle_advance_s=advance))
    p = assisted_plant(cal, rotor_speed=30.0)
    ys = []
    for k in range(100):
        p.rotor_speed = 30.0 + 0.5 * k  # accelerating rotor: ω*_e changes every cycle
        ys.append(p.cycle())
    for a, b in itertools.pairwise(ys):
        theta_a = a.field_angle_rad - a.field_speed_rad_s * advance
        theta_b = b.field_angle_rad - b.field_speed_rad_s * advance
        d = math.remainder(theta_b - (theta_a + a.field_speed_rad_s * DT), 2 * math.pi)
        assert abs(d) < 1e-9
        assert 0.0 <= b.field_angle_rad < 2 * math.pi
    y = ys[-1]
    # ω*_e = p_p ω_rm + ω*_2 with ω*_2 = i_qs / (i_ds τ_r) at rated flux
    assert y.field_speed_rad_s == pytest.approx(2 * (30.0 + 0.5 * 99) + 61.25 / 40 / 0.058333,
                                                rel=1e-4)  # fmt: skip


def test_invalid_dt(cal: EpsCalibration) -> None:
    with pytest.raises(ValueError) as e:
        EpsController(cal, dt_s=0.0)
    assert str(e.value) == "EpsController.dt_s must be within [1e-05, 0.1] s, got 0"


def test_many_cycles_in_assist_stay_free_of_dtc(cal: EpsCalibration) -> None:
    """Receive 3 frames + step, 10 000 cycles in ASSIST: no DTC, no state change.

    (The cost per cycle is measured by ``steer-sil bench``, not asserted here.)
    """
    p = assisted_plant(cal, rotor_speed=50.0)
    ecu = p.ecu
    k = [p.k]
    nxt = p._next

    def cycle() -> None:
        n = k[0]
        t = n * DT
        ecu.on_hand_torque(t, nxt("tas"), True, 3.0, 0)
        ecu.on_rotor(t, nxt("rot"), True, 50.0, 0.0, 1)
        ecu.on_vehicle(t, nxt("veh"), True, 0.0, 0.0)  # every ms here (worst case)
        if n % 10 == 0:
            ecu.on_inverter_status(t, nxt("inv"), True, 0.0, 0.0, 12.0, 1, 0)
        ecu.step(t)
        k[0] = n + 1

    for _ in range(10_000):
        cycle()
    assert ecu.state is EcuState.ASSIST and ecu.stats().dtc_ever == 0


# -- E2E faults of every input at the controller: DTC, reaction, recovery ----------------------

INPUT_KEYS = {"tas": "TAS", "rot": "ROTOR", "veh": "VEHICLE", "inv": "INV_STATUS"}
FAULT_BIT = {"length": "LENGTH", "frozen": "REPEATED", "jump": "COUNTER", "crc": "CRC",
             "timeout": "TIMEOUT"}  # fmt: skip


@pytest.mark.parametrize("fault", list(FAULT_BIT))
@pytest.mark.parametrize("key", list(INPUT_KEYS))
def test_input_fault_dtc_reaction_and_recovery(cal: EpsCalibration, key: str, fault: str) -> None:
    p = assisted_plant(cal)
    cycle_ms = 1 if key in ("tas", "rot") else 10
    bit = int(Dtc[f"{INPUT_KEYS[key]}_{FAULT_BIT[fault]}"])
    while p.k % 10:  # start the fault where a 10 ms frame is due
        p.cycle()
    p.faults[key] = fault
    ys = [p.cycle() for _ in range(3 * cycle_ms + 1)]  # 3 cycles of the input, and its check
    first = next(i for i, y in enumerate(ys) if y.dtc)
    assert ys[first].dtc & bit, ys[first].dtc
    assert first <= 3 * cycle_ms
    hard = key == "rot"
    y = ys[-1]
    assert y.dtc & bit
    assert y.state is (EcuState.FAULT if hard else EcuState.RAMP_DOWN)
    assert y.enable is not hard
    # fault over: assist again after the calibrated 50 good frames of that input
    p.faults.pop(key, None)
    n_recover = RECOVERY * cycle_ms + (N_FLUX if hard else 0) + 5
    p.run(n_recover)
    assert p.outputs[-1].state is EcuState.ASSIST and p.outputs[-1].dtc == 0
    assert p.ecu.stats().dtc_ever & bit


def test_invalid_frame_hook(cal: EpsCalibration) -> None:
    p = assisted_plant(cal)
    p.ecu.on_invalid_frame("TAS_Torque", p.k * DT, "length")
    y = p.cycle()
    assert y.dtc == Dtc.TAS_LENGTH and y.state is EcuState.RAMP_DOWN
    assert p.ecu.stats().inputs[0].length_errors == 1
    assert p.ecu.stats().to_dict()["inputs"]["TAS_Torque"]["length_errors"] == 1
    with pytest.raises(ValueError) as e:
        p.ecu.on_invalid_frame("ECU_MotorCmd", 0.0, "length")
    assert str(e.value) == (
        'expected a supervised input (TAS_Torque, INV_Rotor, VGW_Vehicle, INV_Status), '
        'got "ECU_MotorCmd"'
    )


# -- safety limits -------------------------------------------------------------------------------


def with_safety(cal: EpsCalibration, **kw: float) -> EpsCalibration:
    return dataclasses.replace(cal, safety=dataclasses.replace(cal.safety, **kw))


def test_torque_limit(cal: EpsCalibration) -> None:
    p = assisted_plant(with_safety(cal, max_motor_torque_Nm=1.0))
    y = p.outputs[-1]
    assert y.motor_torque_request_Nm == pytest.approx(3.5)  # i·M*_E of the map
    assert y.motor_torque_ref_Nm == pytest.approx(1.0) and y.torque_limited
    assert y.iqs_ref_A == pytest.approx(0.35 * 1.0 / 0.02)  # eq. 25 at the limited torque
    assert max(abs(o.motor_torque_ref_Nm) for o in p.outputs) <= 1.0 + 1e-12
    free = assisted_plant(cal).outputs[-1]  # anti test: the bundled limit does not act
    assert not free.torque_limited and free.motor_torque_ref_Nm == pytest.approx(3.5)


def test_rate_limits_on_hand_torque_steps(cal: EpsCalibration) -> None:
    p = assisted_plant(cal, hand_torque=0.0)
    assert p.outputs[-1].motor_torque_ref_Nm == 0.0
    p.hand_torque = 4.5  # a step (e.g. a sensor jump): the map asks for 4.0 N·m at once
    up = [p.cycle() for _ in range(30)]
    m = [0.0] + [y.motor_torque_ref_Nm for y in up]
    assert max(b - a for a, b in itertools.pairwise(m)) == pytest.approx(0.2)
    assert up[0].rate_limited and up[0].motor_torque_request_Nm > 3.9
    assert m[20] == pytest.approx(4.0) and not up[-1].rate_limited
    p.hand_torque = 0.0
    down = [p.cycle() for _ in range(30)]
    m = [up[-1].motor_torque_ref_Nm] + [y.motor_torque_ref_Nm for y in down]
    assert min(b - a for a, b in itertools.pairwise(m)) == pytest.approx(-0.4)
    assert down[0].rate_limited
    assert p.ecu.stats().safety is not None and p.ecu.stats().safety["rate_limited"] > 20


def test_no_motor_torque_against_a_counter_steering_driver(cal: EpsCalibration) -> None:
    """VGW_Vehicle lost: ramp-down of the frozen support; the driver counter-steers."""
    p = assisted_plant(cal)
    p.faults["veh"] = "timeout"
    ys = p.run(40)  # VGW_Vehicle timed out after 3.5 of its 10 ms cycles
    assert ys.state is EcuState.RAMP_DOWN and ys.motor_torque_ref_Nm > 3.0
    p.hand_torque = -3.0  # beyond the 1 N·m override threshold, against the support
    out = [p.cycle() for _ in range(30)]
    m = [ys.motor_torque_ref_Nm] + [y.motor_torque_ref_Nm for y in out]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(m))  # never grows
    assert all(x >= 0.0 for x in m)  # and never pushes further
    assert m[1] == pytest.approx(m[0] - 0.4)  # released at the rate-down limit
    assert all(x == 0.0 for x in m[10:])
    assert out[0].driver_override and out[0].driver_limited
    # anti test: without the driver's counter-torque the frozen support keeps ramping down slowly
    q = assisted_plant(cal)
    q.faults["veh"] = "timeout"
    q.run(40)
    assert q.run(30).motor_torque_ref_Nm > 2.5


def test_rotor_speed_of_the_wrong_sign_is_implausible(cal: EpsCalibration) -> None:
    p = assisted_plant(cal, rotor_speed=30.0)  # the wheel turns at 1.5 rad/s
    assert p.outputs[-1].state is EcuState.ASSIST and p.ecu.stats().safety["plausibility_checks"] > 50  # type: ignore[index]
    while p.k % 10:
        p.cycle()
    p.rotor_sign = -1.0
    ys = [p.cycle() for _ in range(50)]
    first = next(i for i, y in enumerate(ys) if y.dtc)
    assert ys[first].dtc == Dtc.ROTOR_PLAUSIBILITY and first <= 30  # 3 VGW checks
    assert ys[first].state is EcuState.FAULT and not ys[first].enable
    p.rotor_sign = 1.0  # consistent again: the DTC stays latched (hard, this drive cycle)
    y = p.run(1000)
    assert y.dtc == Dtc.ROTOR_PLAUSIBILITY and y.state is EcuState.FAULT and not y.enable


def test_no_plausibility_verdict_without_a_valid_hand_torque(cal: EpsCalibration) -> None:
    """TAS_Torque lost while the driver twists the torsion bar hard: the twist is unknown."""
    p = assisted_plant(cal)
    ys = []
    for j in range(100):
        p.hand_torque = 3.0 + 0.15 * j  # 150 N·m/s: the wheel turns 1.3 rad/s on the bar alone
        ys.append(p.cycle(tas=False))
    assert ys[-1].dtc == Dtc.TAS_TIMEOUT
    # with the hand torque received, the same twist is compensated
    q = assisted_plant(cal)
    for j in range(70):
        q.hand_torque = min(3.0 + 0.15 * j, 12.0)
        q.cycle()
    assert q.ecu.stats().dtc_ever == 0

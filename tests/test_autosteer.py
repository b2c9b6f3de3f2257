"""Tests of steer_sil.ecu.autosteer (states, faults → safe state, recovery, open loop) and its loader."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import ClassVar

import pytest

from steer_sil.ecu.autosteer import AutosteerController, AutosteerOutput, AutosteerState
from steer_sil.ecu.autosteer_calibration import (
    AsDtc,
    AutosteerCalibration,
    DtcBits,
    load_tractor_calibration,
)
from steer_sil.ecu.calibration import CalibrationError
from steer_sil.ecu.valve_control import ValveOutput

DT = 0.01
V0 = 100.605 / 43.365  # pot volts at L = 0 mm (θ = 0°)
RECOVERY = 20
S = AutosteerState


@pytest.fixture(scope="module")
def cal() -> AutosteerCalibration:
    return load_tractor_calibration()


class Bench:
    """Sends WAS_Angle and GUI_SetPoint every 10 ms (TGW_Vehicle every 100 ms).

    ``faults`` injects an E2E fault per input ("was", "sp", "veh"): "length",
    "frozen" (counter stops), "jump" (one frame lost), "crc", "timeout".
    """

    NAMES: ClassVar[dict[str, str]] = {"was": "WAS_Angle", "sp": "GUI_SetPoint",
                                       "veh": "TGW_Vehicle"}  # fmt: skip

    def __init__(self, cal: AutosteerCalibration, mode: int = 1, target: float = 0.0) -> None:
        self.ecu = AutosteerController(cal, DT)
        self.k = 1
        self.c = {"was": 0, "sp": 0, "veh": 0}
        self.volts = V0
        self.mode = mode
        self.target = target
        self.test_V = 0.0
        self.faults: dict[str, str] = {}

    def nxt(self, name: str) -> int:
        c = self.c[name]
        self.c[name] = (c + 1) % 16
        return c

    def _send(self, key: str, t: float, send: Callable[[float, int, bool], None],
              crc_ok: bool = True) -> None:  # fmt: skip
        fault = self.faults.get(key)
        if fault == "timeout":
            self.nxt(key)
            return
        if fault == "length":
            self.nxt(key)
            self.ecu.on_invalid_frame(self.NAMES[key], t, "length")
            return
        if fault == "frozen":
            c = (self.c[key] - 1) % 16
        else:
            if fault == "jump":
                self.nxt(key)
                del self.faults[key]
            c = self.nxt(key)
        send(t, c, crc_ok and fault != "crc")

    def cycle(
        self, was: bool = True, sp: bool = True, was_crc: bool = True, skip_was_counter: bool = False,
        status: int = 0,
    ) -> AutosteerOutput:  # fmt: skip
        t = self.k * DT
        ecu = self.ecu
        if was:
            if skip_was_counter:
                self.nxt("was")
            v = self.volts
            self._send("was", t, lambda t, c, ok: ecu.on_wheel_angle(t, c, ok, v, status), was_crc)
        if sp:
            self._send("sp", t, lambda t, c, ok: ecu.on_set_point(t, c, ok, self.target,
                                                                   self.mode, self.test_V))  # fmt: skip
        if self.k % 10 == 1:
            self._send("veh", t, lambda t, c, ok: ecu.on_vehicle(t, c, ok, 8.0))
        self.k += 1
        return self.ecu.step(t)

    def run(self, n: int, **kw: bool) -> AutosteerOutput:
        y = self.cycle(**kw)
        for _ in range(n - 1):
            y = self.cycle(**kw)
        return y


def bits(cal: AutosteerCalibration, *names: str) -> int:
    out = 0
    for n in names:
        out |= cal.dtc_bits.mask(n)
    return out


def assert_safe(y: AutosteerOutput, dtc: int) -> None:
    assert y.state is S.SAFE_STATE
    assert y.dtc & dtc == dtc
    assert y.duty_a_pct == 0.0 and y.duty_b_pct == 0.0 and not y.enable


def test_init_then_closed_loop(cal: AutosteerCalibration) -> None:
    b = Bench(cal, target=5.0)
    assert b.ecu.step(0.0).state is S.INIT
    y = b.cycle()
    assert y.state is S.CLOSED_LOOP and y.enable and y.duty_b_pct > 0.0 and y.dtc == 0


def test_mode_off_is_standby(cal: AutosteerCalibration) -> None:
    y = Bench(cal, mode=0, target=5.0).run(5)
    assert y.state is S.STANDBY and y.duty_a_pct == y.duty_b_pct == 0.0 and not y.enable


@pytest.mark.parametrize(
    ("test_V", "duty_a", "duty_b"), [(4.0, 0.0, 40.0), (-5.0, 50.0, 0.0), (9.5, 0.0, 80.0)],
    ids=["4V-coilB-40%", "-5V-coilA-50%", "9.5V-limited-80%"],
)  # fmt: skip
def test_open_loop_test_forwards_voltage(
    cal: AutosteerCalibration, test_V: float, duty_a: float, duty_b: float
) -> None:
    b = Bench(cal, mode=2, target=10.0)
    b.test_V = test_V
    y = b.cycle()
    assert y.state is S.OPEN_LOOP_TEST and y.enable
    assert y.duty_a_pct == pytest.approx(duty_a) and y.duty_b_pct == pytest.approx(duty_b)


def test_angle_conversion(cal: AutosteerCalibration) -> None:
    b = Bench(cal, mode=0)
    b.volts = 2.0  # L = 13.875 mm → θ = -0.0005·L² - 0.3335·L
    L = -43.365 * 2.0 + 100.605
    assert b.cycle().angle_deg == pytest.approx(-0.0005 * L * L - 0.3335 * L)


FAULTS = {
    "volts_low": ("was_volts_low", {"volts": 0.2}, {}),
    "volts_high": ("was_volts_high", {"volts": 4.8}, {}),
    "status": ("was_status", {}, {"status": 1}),
    "crc": ("was_crc", {}, {"was_crc": False}),
    "counter": ("was_counter", {}, {"skip_was_counter": True}),
    "timeout": ("was_timeout", {}, {"was": False}),
    "set_point_timeout": ("set_point_timeout", {}, {"sp": False}),
}


@pytest.mark.parametrize("fault", list(FAULTS), ids=list(FAULTS))
def test_sensor_fault_safe_state(cal: AutosteerCalibration, fault: str) -> None:
    name, attrs, kw = FAULTS[fault]
    b = Bench(cal, target=10.0)
    b.run(30)  # steering left
    assert b.ecu.state is S.CLOSED_LOOP
    for k, v in attrs.items():
        setattr(b, k, v)
    n = 4 if fault.endswith("timeout") else 1  # timeout: 3 cycles + half a cycle
    if fault.endswith("timeout"):
        ys = [b.cycle(**kw) for _ in range(n)]
        assert ys[2].state is S.CLOSED_LOOP  # 3 missed cycles are tolerated
        y = ys[-1]
    else:
        y = b.cycle(**kw)
    assert_safe(y, bits(cal, name))
    assert cal.dtc_bits.names(y.dtc) == (name,)


def test_stuck_sensor(cal: AutosteerCalibration) -> None:
    """Valve commanded hard, angle constant (frozen pot volts): stuck after T_stuck = 0.5 s."""
    b = Bench(cal, target=20.0)
    ys = [b.cycle() for _ in range(60)]
    first = next(i for i, y in enumerate(ys) if y.state is S.SAFE_STATE)
    assert 49 <= first <= 52
    assert_safe(ys[first], bits(cal, "was_stuck"))
    assert b.ecu.stats().stuck_faults == 1


def test_recovery_needs_good_frames_and_mode_rerequest(cal: AutosteerCalibration) -> None:
    b = Bench(cal, target=5.0)
    b.run(10)
    assert_safe(b.cycle(was_crc=False), bits(cal, "was_crc"))
    # the frame after the bad CRC is a counter jump of 2 for E2E (one frame lost): counter DTC
    y = b.cycle()
    assert cal.dtc_bits.names(y.dtc) == ("was_crc", "was_counter")
    # fault gone, mode still CLOSED_LOOP: DTC clears after 20 good frames, state stays safe
    y = b.run(RECOVERY - 1)
    assert y.dtc != 0 and y.state is S.SAFE_STATE
    y = b.cycle()
    assert y.dtc == 0 and y.state is S.SAFE_STATE
    y = b.run(50)
    assert y.state is S.SAFE_STATE and y.duty_b_pct == 0.0
    b.mode = 0
    assert b.cycle().state is S.STANDBY
    b.mode = 1
    assert b.cycle().state is S.CLOSED_LOOP
    st = b.ecu.stats()
    assert st.safe_state_entries == 1 and st.dtc_ever_names == ("was_crc", "was_counter")
    assert st.to_dict()["inputs"]["WAS_Angle"]["crc_errors"] == 1


def test_off_during_fault_counts_as_rerequest(cal: AutosteerCalibration) -> None:
    b = Bench(cal, target=5.0)
    b.run(10)
    b.volts = 5.0
    b.run(5)
    b.mode = 0
    b.run(3)  # OFF seen while the fault is active
    b.volts = V0
    b.mode = 1
    ys = [b.cycle() for _ in range(RECOVERY)]
    assert ys[-2].state is S.SAFE_STATE and ys[-1].state is S.CLOSED_LOOP


def test_vehicle_fault_reported_only(cal: AutosteerCalibration) -> None:
    b = Bench(cal, target=5.0)
    b.run(5)
    t = b.k * DT
    b.ecu.on_vehicle(t, 9, False, 8.0)
    y = b.cycle()
    assert y.state is S.CLOSED_LOOP and y.dtc == bits(cal, "vehicle_crc")


def test_closed_loop_set_point_clamped(cal: AutosteerCalibration) -> None:
    y = Bench(cal, target=40.0).cycle()
    assert y.set_point_deg == cal.control.angle_limit_deg


# -- loader -------------------------------------------------------------------


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "t.toml"
    p.write_text(text, encoding="utf-8")
    return p


def _bundled_text() -> str:
    from importlib import resources

    return resources.files("steer_sil.ecu.calibrations").joinpath("tractor.toml").read_text(encoding="utf-8")


def test_loader_unknown_key(tmp_path: Path) -> None:
    p = _write(tmp_path, _bundled_text().replace("kp_V_per_deg = 0.6", "kp_V_per_dg = 0.6"))
    with pytest.raises(CalibrationError) as e:
        load_tractor_calibration(p)
    assert str(e.value).startswith(
        f'{p}: unknown key "control.kp_V_per_dg" (expected one of: kp_V_per_deg, '
    )


def test_loader_missing_key_and_wrong_type(tmp_path: Path) -> None:
    p = _write(tmp_path, _bundled_text().replace("was_stuck = 5\n", ""))
    with pytest.raises(CalibrationError) as e:
        load_tractor_calibration(p)
    assert str(e.value) == f'{p}: missing key "dtc_bits.was_stuck" (expected an integer)'
    p = _write(
        tmp_path, _bundled_text().replace("valid_band_V = [0.25, 4.75]", 'valid_band_V = "0.25"')
    )
    with pytest.raises(CalibrationError) as e:
        load_tractor_calibration(p)
    assert (
        str(e.value)
        == f"{p}: key \"sensor.valid_band_V\" must be an array of 2 numbers, got a string '0.25'"
    )


def test_loader_range_and_duplicate_bit(tmp_path: Path) -> None:
    p = _write(tmp_path, _bundled_text().replace("was_stuck = 5", "was_stuck = 4"))
    with pytest.raises(CalibrationError) as e:
        load_tractor_calibration(p)
    assert (
        str(e.value)
        == f"{p}: [dtc_bits] DtcBits.was_stuck uses bit 4, already used by was_volts_high"
    )


def test_bundled_matches_defaults(cal: AutosteerCalibration) -> None:
    from steer_sil.ecu.autosteer_calibration import (
        AutosteerDiagnosticParams,
        DtcBits,
        SensorCalibration,
    )
    from steer_sil.ecu.valve_control import ValveControlParams

    assert cal.control == dataclasses.replace(
        ValveControlParams(), model_gain_deg_s_per_V=cal.control.model_gain_deg_s_per_V
    )
    assert cal.sensor == SensorCalibration()
    assert cal.diagnostics == AutosteerDiagnosticParams()
    assert cal.dtc_bits == DtcBits()


def test_many_closed_loop_cycles_stay_free_of_dtc(cal: AutosteerCalibration) -> None:
    """WAS_Angle + GUI_SetPoint + step per 10 ms cycle in CLOSED_LOOP (crude integrating plant)."""
    b = Bench(cal, target=0.0)
    b.run(5)
    ecu = b.ecu
    k = [b.k]
    volts = [V0]

    def cycle() -> None:
        n = k[0]
        t = n * DT
        ecu.on_wheel_angle(t, b.nxt("was"), True, volts[0], 0)
        ecu.on_set_point(t, b.nxt("sp"), True, 5.0 if n % 400 < 200 else -5.0, 1, 0.0)
        if n % 10 == 0:
            ecu.on_vehicle(t, b.nxt("veh"), True, 8.0)
        y = ecu.step(t)
        # dθ/dt ≈ 7.8 deg/s/V, dV/dθ ≈ 1/(43.365·0.3335) V/deg near the centre
        volts[0] += 7.8 * y.input_voltage_V * DT / (43.365 * 0.3335)
        k[0] = n + 1

    for _ in range(20_000):
        cycle()
    # (the cost per cycle is measured by ``steer-sil bench``, not asserted here)
    assert ecu.state is S.CLOSED_LOOP and ecu.stats().dtc_ever == 0


# -- E2E faults of every input: own bit within 3 cycles, reaction, recovery ------------------

PREFIX = {"was": "was", "sp": "set_point", "veh": "vehicle"}
KIND = {"length": "length", "frozen": "repeated", "jump": "counter", "crc": "crc",
        "timeout": "timeout"}  # fmt: skip


@pytest.mark.parametrize("fault", list(KIND))
@pytest.mark.parametrize("key", list(PREFIX))
def test_input_fault_dtc_reaction_and_recovery(
    cal: AutosteerCalibration, key: str, fault: str
) -> None:
    b = Bench(cal, target=5.0)
    b.run(30)
    while b.k % 10 != 1:  # start where a TGW_Vehicle frame is due
        b.cycle()
    cycles = 10 if key == "veh" else 1  # of the 10 ms ECU
    bit = bits(cal, f"{PREFIX[key]}_{KIND[fault]}")
    b.faults[key] = fault
    ys = [b.cycle() for _ in range(3 * cycles + 1)]
    first = next(i for i, y in enumerate(ys) if y.dtc)
    assert ys[first].dtc == bit, cal.dtc_bits.names(ys[first].dtc)
    assert first <= 3 * cycles
    if key == "veh":
        assert all(y.state is S.CLOSED_LOOP for y in ys)  # reported only
    else:
        assert_safe(ys[-1], bit)
    b.faults.pop(key, None)
    b.run(RECOVERY * cycles + 2 * cycles)
    y = b.cycle()
    assert y.dtc == 0 and b.ecu.stats().dtc_ever & bit
    if key != "veh":
        assert y.state is S.SAFE_STATE  # until the operator re-requests guidance
        b.mode = 0
        b.cycle()
        b.mode = 1
        assert b.cycle().state is S.CLOSED_LOOP


def test_invalid_frame_hook(cal: AutosteerCalibration) -> None:
    b = Bench(cal, target=5.0)
    b.run(5)
    b.ecu.on_invalid_frame("GUI_SetPoint", b.k * DT, "length")
    assert_safe(b.cycle(), bits(cal, "set_point_length"))
    assert b.ecu.stats().to_dict()["inputs"]["GUI_SetPoint"]["length_errors"] == 1
    with pytest.raises(ValueError) as e:
        b.ecu.on_invalid_frame("AS_ValveCmd", 0.0, "length")
    assert str(e.value) == (
        'expected a supervised input (WAS_Angle, TGW_Vehicle, GUI_SetPoint), got "AS_ValveCmd"'
    )
    with pytest.raises(ValueError, match=r'^expected an invalid-frame reason \(length, range\), got "crc"$'):
        b.ecu.on_invalid_frame("WAS_Angle", 0.0, "crc")
    b.ecu.on_invalid_frame("WAS_Angle", b.k * DT, "range")
    assert cal.dtc_bits.names(b.cycle().dtc) == ("was_volts_high", "set_point_length")


def test_dtc_layout() -> None:
    """AsDtc is the bundled [dtc_bits]: bits 0..14 as in the 16-bit word, the rest appended."""
    d = DtcBits()
    assert {f.upper(): d.mask(f) for f in d.__dataclass_fields__} == {m.name: int(m) for m in AsDtc}
    assert [int(m) for m in AsDtc] == [1 << i for i in range(22)]
    assert d.names(int(AsDtc.WAS_RATE | AsDtc.WAS_CRC)) == ("was_crc", "was_rate")


# -- wheel-angle-rate plausibility -------------------------------------------------------------


def volts_at(angle_deg: float) -> float:
    """Pot volts of an Ackermann angle (inverse of eqs 6 and 10, the calibration's)."""
    a, b_ = -0.0005, -0.3335
    L = (-b_ - (b_ * b_ + 4 * a * angle_deg) ** 0.5) / (2 * a)
    return (L - 100.605) / -43.365


def test_angle_faster_than_the_cylinders_is_a_sensor_fault(cal: AutosteerCalibration) -> None:
    b = Bench(cal, mode=0)
    b.volts = volts_at(2.0)
    b.run(5)
    assert b.ecu.state is S.STANDBY and b.ecu.angle_deg == pytest.approx(2.0)
    b.volts = volts_at(3.0)  # 1 deg in 10 ms = 100 deg/s: fast, but the cylinders can
    assert b.cycle().dtc == 0 and b.ecu.angle_deg == pytest.approx(3.0)
    b.mode = 1
    b.target = 3.0
    b.run(5)
    b.volts = volts_at(4.5)  # 1.5 deg in 10 ms = 150 deg/s > 130 deg/s
    y = b.cycle()
    assert_safe(y, bits(cal, "was_rate"))
    assert y.angle_deg == pytest.approx(3.0)  # the implausible value is not used
    # the new level persists (an offset of the pot): one fault, then the recovery
    ys = [b.cycle() for _ in range(RECOVERY)]
    assert ys[-2].dtc and ys[-1].dtc == 0 and b.ecu.angle_deg == pytest.approx(4.5)
    assert b.ecu.stats().safety == {"duty_limited": 0, "rate_limited": 0, "angle_rate_faults": 1}


def test_rate_check_needs_consecutive_frames(cal: AutosteerCalibration) -> None:
    """After a gap (timeout) the first frame only sets a new reference: no rate verdict."""
    b = Bench(cal, mode=0)
    b.run(5)
    b.run(10, was=False)  # WAS_Angle lost for 100 ms: timeout
    b.volts = volts_at(10.0)
    y = b.run(RECOVERY + 1)
    assert y.dtc == 0 and b.ecu.stats().dtc_ever == bits(cal, "was_timeout")


# -- duty and duty-rate limits -----------------------------------------------------------------


def test_loop_limits_are_reported(cal: AutosteerCalibration) -> None:
    """The loop's own limits: 40 % per cycle, at most 80 %."""
    b = Bench(cal, target=20.0)
    ys = [b.cycle() for _ in range(5)]
    assert ys[0].rate_limited and ys[0].duty_b_pct == pytest.approx(40.0)
    assert ys[1].duty_b_pct == pytest.approx(80.0) and ys[2].duty_limited
    assert max(y.duty_b_pct for y in ys) == pytest.approx(80.0)


class BrokenLoop:
    """A wheel-angle loop that misbehaves: it asks for whatever duty it is told."""

    def __init__(self) -> None:
        self.u = 0.0
        self.input_voltage_V = 0.0

    def step(self, set_point_deg: float, angle_deg: float) -> ValveOutput:
        u = self.u
        d = min(abs(u) / 10.0, 1.0)
        return ValveOutput(u, d if u < 0 else 0.0, d if u > 0 else 0.0, angle_deg, 0.0, False)

    def hold(self, angle_deg: float, u_V: float = 0.0) -> ValveOutput:
        return self.step(0.0, angle_deg)


def test_independent_duty_limiter_catches_a_broken_loop(cal: AutosteerCalibration) -> None:
    b = Bench(cal, mode=0, target=5.0)
    b.run(3)  # standby: 0 %
    loop = BrokenLoop()
    b.ecu._vc = loop  # type: ignore[assignment]
    b.mode = 1
    loop.u = 10.0  # 100 % duty on coil B
    ys = [b.cycle() for _ in range(3)]
    assert [y.duty_b_pct for y in ys] == pytest.approx([40.0, 80.0, 80.0])
    assert ys[0].rate_limited and ys[2].duty_limited and not ys[2].rate_limited
    assert ys[2].input_voltage_V == pytest.approx(8.0)
    loop.u = -10.0  # full reverse at once: 40 % per cycle through zero
    ys = [b.cycle() for _ in range(4)]
    signed = [y.duty_b_pct - y.duty_a_pct for y in ys]
    assert signed == pytest.approx([40.0, 0.0, -40.0, -80.0])
    assert all(y.duty_a_pct * y.duty_b_pct == 0.0 for y in ys)
    b.mode = 2  # open-loop test: duty limit only (a step by definition)
    b.test_V = 9.0
    loop.u = 10.0
    y = b.cycle()
    assert y.state is S.OPEN_LOOP_TEST and y.duty_b_pct == pytest.approx(80.0) and y.duty_limited
    b.volts = 0.1  # a sensor fault: safe state, off at once
    assert_safe(b.cycle(), bits(cal, "was_volts_low"))


def test_control_limits_must_lie_within_the_safety_limits(cal: AutosteerCalibration) -> None:
    with pytest.raises(ValueError) as e:
        dataclasses.replace(cal, control=dataclasses.replace(cal.control, u_max_V=9.0))
    assert str(e.value) == (
        "AutosteerCalibration: control.u_max_V = 9 V is 90 % duty, above "
        "safety.max_duty_pct = 80 %"
    )
    fast = dataclasses.replace(cal, control=dataclasses.replace(cal.control, rate_limit_V_s=500.0))
    with pytest.raises(ValueError) as e:
        AutosteerController(fast, DT)
    assert str(e.value) == (
        "AutosteerController: control.rate_limit_V_s = 500 V/s is 50 % duty per 0.01 s cycle, "
        "above safety.max_duty_step_pct = 40 %"
    )

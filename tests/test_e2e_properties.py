"""Property tests of the receiver side: the E2E check, the E2E state machine and the ECUs'
input supervision, fed random frame sequences (random counters, CRC results, lengths,
values, timing): never a crash, every faulty frame flagged, no faulty value ever used.

Hypothesis runs without its example database; its cache directory is a temporary one
(as in tests/test_codec_properties.py), nothing is written into the repository.
"""

from __future__ import annotations

import math
import tempfile
from collections import deque

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

from steer_sil.ecu.autosteer import AutosteerController
from steer_sil.ecu.autosteer_calibration import load_tractor_calibration
from steer_sil.ecu.calibration import load_calibration
from steer_sil.ecu.controller import EpsController
from steer_sil.ecu.diagnostics import INPUT_NAMES, Diagnostics, Dtc
from steer_sil.ecu.e2e import (
    COUNTER_MODULUS,
    E2EMonitor,
    E2EStateMachine,
    E2EStatus,
    ProfileStatus,
    SmConfig,
    SmState,
)

_HYPOTHESIS_HOME = tempfile.TemporaryDirectory(prefix="steer-sil-hypothesis-")
set_hypothesis_home_dir(_HYPOTHESIS_HOME.name)

SETTINGS = settings(max_examples=60, deadline=None, database=None)

EPS = load_calibration("eps")
TRACTOR = load_tractor_calibration("tractor")

counters = st.integers(0, COUNTER_MODULUS - 1)
frames = st.lists(st.tuples(st.floats(0.0, 0.02), counters, st.booleans()), max_size=80)


@SETTINGS
@given(seq=frames, max_delta=st.integers(1, 14))
def test_every_frame_gets_the_status_its_counter_and_crc_call_for(
        seq: list[tuple[float, int, bool]], max_delta: int) -> None:
    mon = E2EMonitor("X", 0.001, max_delta_counter=max_delta)
    t = 0.0
    last: int | None = None
    for dt, counter, crc_ok in seq:
        t += dt
        st_ = mon.on_frame(t, counter, crc_ok)
        if not crc_ok:
            assert st_ is E2EStatus.CRC_ERROR  # a bad CRC is always flagged, nothing else
            continue
        if last is None:
            assert st_ is E2EStatus.INITIAL
        else:
            delta = (counter - last) % COUNTER_MODULUS
            expected = (E2EStatus.REPEATED if delta == 0 else E2EStatus.OK
                        if delta <= max_delta else E2EStatus.WRONG_SEQUENCE)
            assert st_ is expected
        last = counter  # the reference follows every frame with a good CRC (resync)
    n_ok = sum(1 for _, _, ok in seq if ok)
    assert mon.ok_frames + mon.repeats + mon.sequence_errors == n_ok
    assert mon.crc_errors == len(seq) - n_ok


@SETTINGS
@given(counter=st.one_of(st.integers(max_value=-1), st.integers(min_value=COUNTER_MODULUS)))
def test_a_counter_outside_its_range_is_refused_not_taken(counter: int) -> None:
    mon = E2EMonitor("X", 0.001)
    with pytest.raises(ValueError, match=r"expected an alive counter 0\.\.15"):
        mon.on_frame(0.001, counter, True)
    assert mon.ok_frames == 0


def _reference_state(cfg: SmConfig, history: list[ProfileStatus]) -> SmState:
    """E2E_SMCheck written the slow way: the windows recounted from the whole history."""
    state = SmState.NODATA
    seen: list[ProfileStatus] = []
    for s in history:
        if state is SmState.NODATA:
            if s is ProfileStatus.NONEWDATA:
                continue
            state = SmState.INIT
        seen.append(s)

        def counts(w: int) -> tuple[int, int]:
            win = seen[-w:]
            ok = sum(x is ProfileStatus.OK for x in win)
            err = sum(x in (ProfileStatus.ERROR, ProfileStatus.WRONGSEQUENCE) for x in win)
            return ok, err

        if state is SmState.VALID:
            ok, err = counts(cfg.window_size_valid)
            if not (err <= cfg.max_error_state_valid and ok >= cfg.min_ok_state_valid):
                state = SmState.INVALID
        elif state is SmState.INVALID:
            ok, err = counts(cfg.window_size_invalid)
            if err <= cfg.max_error_state_invalid and ok >= cfg.min_ok_state_invalid:
                state = SmState.VALID
        else:
            ok, err = counts(cfg.window_size_init)
            if err <= cfg.max_error_state_init and ok >= cfg.min_ok_state_init:
                state = SmState.VALID
            elif err > cfg.max_error_state_init:
                state = SmState.INVALID
    return state


@st.composite
def sm_configs(draw: st.DrawFn) -> SmConfig:
    wv = draw(st.integers(1, 6))
    wi = draw(st.integers(wv, 12))
    w0 = draw(st.integers(1, 6))
    ok_v = draw(st.integers(1, wv))
    ok_0 = draw(st.integers(ok_v, max(ok_v, min(w0, wi))))
    ok_i = draw(st.integers(ok_0, wi))
    if ok_0 > w0:
        w0 = ok_0
    e_v = draw(st.integers(0, wv - 1))
    e_0 = draw(st.integers(0, min(e_v, w0 - 1)))
    e_i = draw(st.integers(0, min(e_0, wi - 1)))
    return SmConfig(window_size_init=w0, window_size_valid=wv, window_size_invalid=wi,
                    min_ok_state_init=ok_0, max_error_state_init=e_0,
                    min_ok_state_valid=ok_v, max_error_state_valid=e_v,
                    min_ok_state_invalid=ok_i, max_error_state_invalid=e_i)


@SETTINGS
@given(cfg=sm_configs(), history=st.lists(st.sampled_from(list(ProfileStatus)), max_size=120))
def test_the_state_machine_equals_the_windows_recounted(cfg: SmConfig,
                                                        history: list[ProfileStatus]) -> None:
    sm = E2EStateMachine(cfg)
    for i, s in enumerate(history):
        state = sm.check_ok() if s is ProfileStatus.OK and i % 2 else sm.check(s)
        assert state is _reference_state(cfg, history[: i + 1])


@SETTINGS
@given(history=st.lists(st.sampled_from(list(ProfileStatus)), max_size=60))
def test_with_the_defaults_an_error_is_never_valid(history: list[ProfileStatus]) -> None:
    sm = E2EStateMachine(SmConfig())
    for s in history:
        state = sm.check(s)
        if s in (ProfileStatus.ERROR, ProfileStatus.WRONGSEQUENCE):
            assert state is SmState.INVALID and not sm.valid_holds


# -- the ECUs' input supervision -----------------------------------------------------------

finite_or_wild = st.one_of(st.floats(-1e6, 1e6), st.sampled_from([math.nan, math.inf, -math.inf]))


@st.composite
def eps_frames(draw: st.DrawFn) -> list[tuple[str, float, int, bool, tuple[float, ...]]]:
    """A random sequence of EPS input frames: random input, time step, counter, CRC, values."""
    out = []
    for _ in range(draw(st.integers(0, 60))):
        name = draw(st.sampled_from((*INPUT_NAMES, "length")))
        values = (draw(finite_or_wild), draw(finite_or_wild), draw(finite_or_wild),
                  draw(st.integers(-3, 70)), draw(st.integers(-3, 70)))
        out.append((name, draw(st.floats(0.0, 0.012)), draw(counters), draw(st.booleans()),
                    values))
    return out


CRC_BIT = {"TAS_Torque": Dtc.TAS_CRC, "INV_Rotor": Dtc.ROTOR_CRC,
           "VGW_Vehicle": Dtc.VEHICLE_CRC, "INV_Status": Dtc.INV_STATUS_CRC}


@SETTINGS
@given(seq=eps_frames())
def test_eps_supervision_flags_every_bad_crc_and_never_uses_a_bad_value(
        seq: list[tuple[str, float, int, bool, tuple[float, ...]]]) -> None:
    d = Diagnostics(EPS.diagnostics)
    lo, hi = EPS.diagnostics.hand_torque_range_Nm
    t = 0.0
    for name, dt, counter, crc_ok, v in seq:
        t += dt
        if name == "length":
            d.on_invalid_frame("TAS_Torque", t, "length")
            assert d.dtc & Dtc.TAS_LENGTH
            continue
        if name == "TAS_Torque":
            usable = d.on_hand_torque(t, counter, crc_ok, v[0], int(v[3]) % 2)
            if usable:
                assert lo <= v[0] <= hi and int(v[3]) % 2 == 0
        elif name == "INV_Rotor":
            usable = d.on_rotor(t, counter, crc_ok, v[0], v[1], int(v[3]))
            if usable:
                assert math.isfinite(v[1]) and int(v[3]) in (0, 1, 2)
        elif name == "VGW_Vehicle":
            usable = d.on_vehicle(t, counter, crc_ok, v[0], v[1])
            if usable:
                assert math.isfinite(v[1])
        else:
            usable = d.on_inverter_status(t, counter, crc_ok, int(v[3]), int(v[4]))
            if usable:
                assert int(v[3]) in (0, 1) and int(v[4]) & ~0x10 == 0
        if not crc_ok:
            assert not usable and d.dtc & CRC_BIT[name], name
        d.check_timeouts(t)
    assert d.dtc & ~(sum(int(m) for m in Dtc)) == 0  # only defined bits


@SETTINGS
@given(seq=eps_frames(), steps=st.integers(1, 5))
def test_the_eps_controller_never_crashes_and_bounds_its_torque(
        seq: list[tuple[str, float, int, bool, tuple[float, ...]]], steps: int) -> None:
    ecu = EpsController(EPS)
    t = 0.0
    last = 0.0
    s = EPS.safety
    for name, dt, counter, crc_ok, v in seq:
        t += dt
        if name == "TAS_Torque":
            ecu.on_hand_torque(t, counter, crc_ok, v[0], int(v[3]) % 2)
        elif name == "INV_Rotor":
            ecu.on_rotor(t, counter, crc_ok, v[0], v[1], int(v[3]))
        elif name == "VGW_Vehicle":
            ecu.on_vehicle(t, counter, crc_ok, v[0], v[1])
        elif name == "INV_Status":
            ecu.on_inverter_status(t, counter, crc_ok, v[0], v[1], v[2], int(v[3]), int(v[4]))
        else:
            ecu.on_invalid_frame("INV_Rotor", t, "length")
        for _ in range(steps):
            t += 0.001
            y = ecu.step(t)
            m = y.motor_torque_ref_Nm
            assert math.isfinite(m) and abs(m) <= s.max_motor_torque_Nm + 1e-9
            assert all(math.isfinite(x) for x in (y.ids_ref_A, y.iqs_ref_A, y.field_angle_rad))
            if y.enable:
                step = abs(m) - abs(last)
                assert step <= s.max_torque_rate_up_Nm_per_cycle + 1e-9 or m * last < 0
            last = m if y.enable else 0.0


@st.composite
def tractor_frames(draw: st.DrawFn) -> list[tuple[str, float, int, bool, float, int, float]]:
    out = []
    for _ in range(draw(st.integers(0, 40))):
        out.append((draw(st.sampled_from(("WAS_Angle", "TGW_Vehicle", "GUI_SetPoint", "length"))),
                    draw(st.floats(0.0, 0.03)), draw(counters), draw(st.booleans()),
                    draw(finite_or_wild), draw(st.integers(-2, 5)), draw(finite_or_wild)))
    return out


@SETTINGS
@given(seq=tractor_frames())
def test_the_autosteer_ecu_never_crashes_flags_bad_crcs_and_bounds_its_duty(
        seq: list[tuple[str, float, int, bool, float, int, float]]) -> None:
    ecu = AutosteerController(TRACTOR)
    bits = TRACTOR.dtc_bits
    s = TRACTOR.safety
    t = 0.0
    prev: deque[float] = deque(maxlen=1)
    for name, dt, counter, crc_ok, x, mode, u in seq:
        t += dt
        if name == "WAS_Angle":
            ecu.on_wheel_angle(t, counter, crc_ok, x, mode % 2)
        elif name == "TGW_Vehicle":
            ecu.on_vehicle(t, counter, crc_ok, x)
        elif name == "GUI_SetPoint":
            ecu.on_set_point(t, counter, crc_ok, x, mode, u)
        else:
            ecu.on_invalid_frame("WAS_Angle", t, "length")
            assert ecu.dtc & bits.mask("was_length")
        if not crc_ok and name != "length":
            prefix = {"WAS_Angle": "was", "TGW_Vehicle": "vehicle",
                      "GUI_SetPoint": "set_point"}[name]
            assert ecu.dtc & bits.mask(f"{prefix}_crc")
        t += 0.01
        y = ecu.step(t)
        d = y.duty_b_pct - y.duty_a_pct
        assert math.isfinite(d) and abs(d) <= s.max_duty_pct + 1e-6
        assert y.duty_a_pct == 0.0 or y.duty_b_pct == 0.0
        if y.state.name not in ("CLOSED_LOOP", "OPEN_LOOP_TEST"):
            assert (y.duty_a_pct, y.duty_b_pct, y.enable) == (0.0, 0.0, False)
        elif y.state.name == "CLOSED_LOOP" and prev:
            assert abs(d - prev[0]) <= s.max_duty_step_pct + 1e-6
        prev.append(d)

"""Tests of steer_sil.ecu.diagnostics: DTC bits, latching and recovery, timeouts, range checks."""

from __future__ import annotations

import doctest
from collections.abc import Callable
from dataclasses import dataclass

import pytest

import steer_sil.ecu.diagnostics
from steer_sil.ecu.calibration import DiagnosticParams
from steer_sil.ecu.diagnostics import DTC_WIDTH, Diagnostics, Dtc, dtc_names
from steer_sil.ecu.e2e import SmState

P = DiagnosticParams(recovery_frames=5)


@pytest.fixture
def diag() -> Diagnostics:
    return Diagnostics(P)


def feed_tas(d: Diagnostics, k0: int, n: int, value: float = 1.0) -> list[bool]:
    """n good TAS_Torque frames at k0, k0+1, … ms (counter = k mod 16)."""
    return [d.on_hand_torque(k * 1e-3, k % 16, True, value, 0) for k in range(k0, k0 + n)]


def test_bit_layout() -> None:
    """32-bit word: bits 0..12 as in the 16-bit word, 13 narrowed to the CRC, the rest appended."""
    assert [int(b) for b in Dtc] == [1 << i for i in range(25)]
    assert max(int(b) for b in Dtc) < 1 << DTC_WIDTH
    assert [b.name for b in Dtc][:13] == [
        "TAS_CRC", "TAS_COUNTER", "TAS_TIMEOUT", "TAS_RANGE",
        "ROTOR_CRC", "ROTOR_COUNTER", "ROTOR_TIMEOUT", "ROTOR_RANGE",
        "VEHICLE_CRC", "VEHICLE_COUNTER", "VEHICLE_TIMEOUT", "VEHICLE_RANGE", "INVERTER_FAULT",
    ]  # fmt: skip
    assert [b.name for b in Dtc][13:] == [
        "INV_STATUS_CRC", "TAS_REPEATED", "TAS_LENGTH", "ROTOR_REPEATED", "ROTOR_LENGTH",
        "VEHICLE_REPEATED", "VEHICLE_LENGTH", "INV_STATUS_COUNTER", "INV_STATUS_TIMEOUT",
        "INV_STATUS_REPEATED", "INV_STATUS_LENGTH", "ROTOR_PLAUSIBILITY",
    ]  # fmt: skip
    assert dtc_names(0x3001) == ("TAS_CRC", "INVERTER_FAULT", "INV_STATUS_CRC")
    assert dtc_names(1 << 24 | 1 << 14) == ("TAS_REPEATED", "ROTOR_PLAUSIBILITY")


def test_good_frames_no_dtc(diag: Diagnostics) -> None:
    assert all(feed_tas(diag, 0, 20))
    assert diag.dtc == 0 and diag.tas.has_value and not diag.all_have_values


def test_crc_fault_latches_until_recovery(diag: Diagnostics) -> None:
    feed_tas(diag, 0, 10)
    assert diag.on_hand_torque(0.010, 10, False, 1.0, 0) is False
    assert diag.dtc == Dtc.TAS_CRC
    # the next frame (counter 11 after the last good 9) is also a sequence error
    assert diag.on_hand_torque(0.011, 11, True, 1.0, 0) is False
    assert diag.dtc == Dtc.TAS_CRC | Dtc.TAS_COUNTER
    good = feed_tas(diag, 12, P.recovery_frames)
    assert all(good)
    assert diag.dtc == 0
    assert diag.dtc_ever == Dtc.TAS_CRC | Dtc.TAS_COUNTER
    assert diag.tas.e2e.crc_errors == 1 and diag.tas.e2e.sequence_errors == 1


def test_recovery_needs_consecutive_good_frames(diag: Diagnostics) -> None:
    feed_tas(diag, 0, 3)
    diag.on_hand_torque(0.003, 3, False, 1.0, 0)
    feed_tas(diag, 4, 1)  # resync (sequence error)
    feed_tas(diag, 5, P.recovery_frames - 1)
    assert diag.dtc != 0
    diag.on_hand_torque(0.009, 9, False, 1.0, 0)  # run broken
    feed_tas(diag, 10, P.recovery_frames)  # 10: sequence error, then 4 good
    assert diag.dtc != 0
    feed_tas(diag, 15, 1)
    assert diag.dtc == 0


def test_repeated_frame_ignored_not_error(diag: Diagnostics) -> None:
    feed_tas(diag, 0, 3)
    assert diag.on_hand_torque(0.0031, 2, True, 9.0, 0) is False  # duplicate counter
    assert diag.dtc == 0
    assert diag.tas.e2e.repeats == 1


@pytest.mark.parametrize(
    ("value", "status"), [(15.5, 0), (-16.0, 0), (float("nan"), 0), (2.0, 1)],
    ids=["high", "low", "nan", "sensor-status"],
)  # fmt: skip
def test_hand_torque_range(diag: Diagnostics, value: float, status: int) -> None:
    feed_tas(diag, 0, 2)
    assert diag.on_hand_torque(0.002, 2, True, value, status) is False
    assert diag.dtc == Dtc.TAS_RANGE
    assert diag.tas.range_errors == 1
    feed_tas(diag, 3, P.recovery_frames)
    assert diag.dtc == 0


def test_rotor_and_vehicle_range(diag: Diagnostics) -> None:
    assert diag.on_rotor(0.0, 0, True, 100.0, 0.0, 1)
    assert not diag.on_rotor(0.001, 1, True, 650.0, 0.0, 1)
    assert diag.on_vehicle(0.0, 0, True, 50.0, 10.0)
    assert not diag.on_vehicle(0.01, 1, True, -1.0, 10.0)
    assert not diag.on_vehicle(0.02, 2, True, 281.0, 10.0)
    assert diag.dtc == Dtc.ROTOR_RANGE | Dtc.VEHICLE_RANGE


def test_timeout_after_three_missed_cycles(diag: Diagnostics) -> None:
    feed_tas(diag, 0, 5)  # last good frame at 4 ms
    for k in (5, 6, 7):  # frames due at 5, 6, 7 ms missing
        diag.check_timeouts(k * 1e-3)
        assert diag.dtc == 0
    diag.check_timeouts(8e-3)
    assert diag.dtc == Dtc.TAS_TIMEOUT
    diag.check_timeouts(9e-3)
    assert diag.tas.e2e.timeouts == 1
    feed_tas(diag, 20, P.recovery_frames - 1)  # first frame after the timeout is INITIAL
    diag.check_timeouts(0.024)
    assert diag.dtc == Dtc.TAS_TIMEOUT
    feed_tas(diag, 24, 1)
    assert diag.dtc == 0


def test_vehicle_timeout_10ms_cycle(diag: Diagnostics) -> None:
    diag.on_vehicle(0.0, 0, True, 0.0, 0.0)
    diag.check_timeouts(0.035)
    assert diag.dtc == 0
    diag.check_timeouts(0.036)
    assert diag.dtc == Dtc.VEHICLE_TIMEOUT


def test_no_timeout_before_first_frame(diag: Diagnostics) -> None:
    diag.check_timeouts(1.0)
    assert diag.dtc == 0 and not diag.all_have_values


def test_inverter_fault_and_status_e2e(diag: Diagnostics) -> None:
    assert diag.on_inverter_status(0.0, 0, True, 1, 0)
    assert not diag.on_inverter_status(0.01, 1, True, 2, 0)
    assert diag.dtc == Dtc.INVERTER_FAULT
    assert not diag.on_inverter_status(0.02, 2, True, 1, 0x4)
    assert not diag.on_inverter_status(0.03, 3, False, 1, 0)
    assert diag.dtc == Dtc.INVERTER_FAULT | Dtc.INV_STATUS_CRC
    diag.on_inverter_status(0.04, 4, True, 1, 0)  # 3 was lost to the CRC: counter jump
    assert diag.dtc == Dtc.INVERTER_FAULT | Dtc.INV_STATUS_CRC | Dtc.INV_STATUS_COUNTER
    for k in range(5, 5 + P.recovery_frames):
        diag.on_inverter_status(k * 0.01, k % 16, True, 1, 0)
    assert diag.dtc == 0


def test_voltage_limit_flag_is_not_an_inverter_fault(diag: Diagnostics) -> None:
    """InverterFault bit 4 (voltage limit active) is normal in flux weakening; bits 0..3 are faults."""
    assert diag.on_inverter_status(0.0, 0, True, 1, 0x10)
    assert diag.dtc == 0
    for k, bit in enumerate((0x1, 0x2, 0x4, 0x8), start=1):
        assert not diag.on_inverter_status(k * 0.01, k, True, 1, bit | 0x10)
    assert diag.dtc == Dtc.INVERTER_FAULT and diag.inverter_status.range_errors == 4


def test_inverter_fault_reported_by_rotor_frame(diag: Diagnostics) -> None:
    diag.on_inverter_status(0.0, 0, True, 1, 0)
    assert diag.on_rotor(0.001, 0, True, 10.0, 0.0, 2)  # value usable, inverter in fault
    assert diag.dtc == Dtc.INVERTER_FAULT
    for k in range(1, 1 + P.recovery_frames):
        diag.on_inverter_status(k * 0.01, k, True, 1, 0)
    assert diag.dtc == 0


def test_all_have_values(diag: Diagnostics) -> None:
    diag.on_hand_torque(0.0, 0, True, 0.0, 0)
    diag.on_rotor(0.0, 0, True, 0.0, 0.0, 0)
    diag.on_vehicle(0.0, 0, True, 0.0, 0.0)
    assert not diag.all_have_values
    diag.on_inverter_status(0.0, 0, False, 0, 0)  # bad CRC: no value
    assert not diag.all_have_values
    diag.on_inverter_status(0.01, 1, True, 0, 0)
    assert diag.all_have_values


# -- every input x every E2E fault: its own bit within 3 cycles, recovery after M frames ------


@dataclass(frozen=True)
class Input:
    name: str
    cycle_ms: int
    send: Callable[[Diagnostics, float, int, bool], bool]
    bits: dict[str, int]


def _bits(prefix: str) -> dict[str, int]:
    return {k: int(Dtc[f"{prefix}_{k.upper()}"])
            for k in ("crc", "counter", "repeated", "length", "timeout")}  # fmt: skip


INPUTS = [
    Input("TAS_Torque", 1, lambda d, t, c, ok: d.on_hand_torque(t, c, ok, 1.0, 0), _bits("TAS")),
    Input("INV_Rotor", 1, lambda d, t, c, ok: d.on_rotor(t, c, ok, 10.0, 0.5, 1), _bits("ROTOR")),
    Input("VGW_Vehicle", 10, lambda d, t, c, ok: d.on_vehicle(t, c, ok, 50.0, 3.0),
          _bits("VEHICLE")),
    Input("INV_Status", 10, lambda d, t, c, ok: d.on_inverter_status(t, c, ok, 1, 0),
          _bits("INV_STATUS")),
]  # fmt: skip
FAULTS = ["length", "frozen", "jump", "crc", "timeout"]
EXPECTED = {"length": "length", "frozen": "repeated", "jump": "counter", "crc": "crc",
            "timeout": "timeout"}  # fmt: skip
EXPECTED_DELAY = {"length": 0, "frozen": 2, "jump": 0, "crc": 0, "timeout": 3}  # cycles


def _run_fault(
    inp: Input, fault: str, n_fault: int = 6, n_after: int = 2 * P.recovery_frames
) -> tuple[list[int], list[int], int, list[bool]]:
    """Good frames, then ``n_fault`` cycles of ``fault``, then good frames again.

    The ECU checks timeouts every 1 ms. Returns the DTC after every ms, the DTC
    right after each frame of the input (cycle), the index of the first fault
    cycle and, per cycle, whether the frame sent in it was usable.
    """
    d = Diagnostics(P)
    per_ms: list[int] = []
    per_cycle: list[int] = []
    usable: list[bool] = []
    counter = 0
    n_good = 10
    for cyc in range(n_good + n_fault + n_after):
        in_fault = n_good <= cyc < n_good + n_fault
        for ms in range(inp.cycle_ms):
            t = (cyc * inp.cycle_ms + ms) * 1e-3
            if ms == 0:
                ok = False
                if not in_fault or fault == "crc":
                    ok = inp.send(d, t, counter, not in_fault)
                elif fault == "frozen":
                    counter = (counter - 1) % 16  # the sender's counter stopped
                    inp.send(d, t, counter, True)
                elif fault == "jump":
                    if cyc == n_good:
                        counter = (counter + 1) % 16  # one frame lost on the way
                    ok = inp.send(d, t, counter, True)
                elif fault == "length":
                    d.on_invalid_frame(inp.name, t, "length")
                # timeout: nothing arrives
                usable.append(ok)
                counter = (counter + 1) % 16
            d.check_timeouts(t)
            per_ms.append(d.dtc)
            if ms == 0:
                per_cycle.append(d.dtc)
    return per_ms, per_cycle, n_good, usable


@pytest.mark.parametrize("fault", FAULTS)
@pytest.mark.parametrize("inp", INPUTS, ids=[i.name for i in INPUTS])
def test_each_input_fault_sets_its_own_bit_within_3_cycles(inp: Input, fault: str) -> None:
    per_ms, _, c0, _ = _run_fault(inp, fault)
    own = inp.bits[EXPECTED[fault]]
    t0 = c0 * inp.cycle_ms  # ms: the first faulty (or missing) frame was due
    assert all(x == 0 for x in per_ms[:t0])
    first = next(i for i, x in enumerate(per_ms) if x)
    delay_cycles = (first - t0) / inp.cycle_ms
    assert delay_cycles <= 3
    # frozen: the third repetition in a row, 2 cycles after the start; timeout: the third
    # missing cycle (> 3.5 cycles after the last frame: 3 ms at 1 ms, 26 ms at 10 ms)
    expected = {"frozen": 2.0, "timeout": 3.0 if inp.cycle_ms == 1 else 2.6}.get(fault, 0.0)
    assert delay_cycles == pytest.approx(expected)
    assert per_ms[first] == own, dtc_names(per_ms[first])  # its own bit, alone
    assert all(x & own for x in per_ms[first : first + 2 * inp.cycle_ms])  # latched


@pytest.mark.parametrize("fault", FAULTS)
@pytest.mark.parametrize("inp", INPUTS, ids=[i.name for i in INPUTS])
def test_each_input_recovers_after_m_good_frames(inp: Input, fault: str) -> None:
    _, per_cycle, _, usable = _run_fault(inp, fault)
    m = P.recovery_frames
    # the M-th consecutive usable frame after the last unusable one clears the bits
    last_bad = max(i for i, u in enumerate(usable) if not u)
    assert all(usable[last_bad + 1 :])
    assert per_cycle[last_bad + m - 1] != 0
    assert per_cycle[last_bad + m] == 0
    assert all(x == 0 for x in per_cycle[last_bad + m :])


def test_two_repetitions_are_tolerated_the_third_is_not(diag: Diagnostics) -> None:
    feed_tas(diag, 0, 4)
    assert diag.on_hand_torque(0.004, 3, True, 9.0, 0) is False  # repeat 1 (value ignored)
    assert diag.on_hand_torque(0.005, 3, True, 9.0, 0) is False  # repeat 2
    assert diag.dtc == 0 and diag.tas.sm.state is SmState.VALID
    assert feed_tas(diag, 4, 1) == [True]  # the sender goes on: no fault
    assert diag.dtc == 0
    d = Diagnostics(P)
    feed_tas(d, 0, 4)
    for k in (4, 5, 6):
        d.on_hand_torque(k * 1e-3, 3, True, 1.0, 0)
    assert d.dtc == Dtc.TAS_REPEATED and d.tas.sm.state is SmState.INVALID


def test_repetitions_and_gaps_mix_in_the_window(diag: Diagnostics) -> None:
    """One cycle without a frame, then two repetitions: three non-OK in a row, both bits."""
    feed_tas(diag, 0, 4)  # last good at 3 ms, counter 3
    diag.check_timeouts(0.0045)  # 1.5 cycles: not yet missing
    diag.check_timeouts(0.0046)  # > 1.5 cycles: one cycle without data
    diag.on_hand_torque(0.0050, 3, True, 1.0, 0)
    assert diag.dtc == 0
    diag.on_hand_torque(0.0051, 3, True, 1.0, 0)
    assert diag.dtc == Dtc.TAS_REPEATED | Dtc.TAS_TIMEOUT
    assert diag.tas.e2e.no_new_data_cycles == 1 and diag.tas.e2e.timeouts == 0


def test_wrong_length_before_the_first_frame_is_reported(diag: Diagnostics) -> None:
    diag.on_invalid_frame("VGW_Vehicle", 0.0, "length")
    assert diag.dtc == Dtc.VEHICLE_LENGTH and not diag.vehicle.has_value
    assert diag.vehicle.e2e.length_errors == 1


@pytest.mark.parametrize(
    ("name", "reason", "text"),
    [
        ("TAS", "length", 'expected a supervised input (TAS_Torque, INV_Rotor, VGW_Vehicle, '
                          'INV_Status), got "TAS"'),
        ("INV_Rotor", "dlc", 'expected an invalid-frame reason (length, range), got "dlc"'),
    ],
    ids=["name", "reason"],
)  # fmt: skip
def test_invalid_frame_arguments(diag: Diagnostics, name: str, reason: str, text: str) -> None:
    with pytest.raises(ValueError) as e:
        diag.on_invalid_frame(name, 0.0, reason)
    assert str(e.value) == text
    assert diag.dtc == 0


def test_state_machine_parameters_from_the_calibration() -> None:
    """A wider VALID window tolerates more repetitions (anti test of the defaults)."""
    d = Diagnostics(DiagnosticParams(recovery_frames=5, e2e_window_valid=5))
    feed_tas(d, 0, 4)
    for k in range(4, 8):
        d.on_hand_torque(k * 1e-3, 3, True, 1.0, 0)  # four repetitions: tolerated
    assert d.dtc == 0
    d.on_hand_torque(0.008, 3, True, 1.0, 0)
    assert d.dtc == Dtc.TAS_REPEATED
    with pytest.raises(ValueError) as e:
        DiagnosticParams(e2e_min_ok_valid=4)
    assert str(e.value) == (
        "DiagnosticParams: SmConfig.min_ok_state_valid must be within [1, 3] "
        "(window_size_valid), got 4"
    )


def test_doctests() -> None:
    assert doctest.testmod(steer_sil.ecu.diagnostics).failed == 0


def test_out_of_range_frame_sets_the_range_bit(diag: Diagnostics) -> None:
    feed_tas(diag, 0, 3)
    diag.on_invalid_frame("TAS_Torque", 0.003, "range")
    assert diag.dtc == Dtc.TAS_RANGE and diag.tas.range_errors == 1
    diag.check_timeouts(0.0044)  # the frame arrived: no cycle without data yet
    assert diag.tas.e2e.no_new_data_cycles == 0
    feed_tas(diag, 4, 1)  # counter 3 went with the undecodable frame: a jump
    assert diag.dtc == Dtc.TAS_RANGE | Dtc.TAS_COUNTER
    feed_tas(diag, 5, P.recovery_frames)
    assert diag.dtc == 0
    diag.on_invalid_frame("INV_Status", 0.1, "range")
    assert diag.dtc == Dtc.INVERTER_FAULT

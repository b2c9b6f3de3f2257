"""Tests of ecu.diagnostics: DTC bits, latching and recovery, timeouts, range checks."""

from __future__ import annotations

import pytest

from steer_sil.ecu.calibration import DiagnosticParams
from steer_sil.ecu.diagnostics import Diagnostics, Dtc, dtc_names

P = DiagnosticParams(recovery_frames=5)


@pytest.fixture
def diag() -> Diagnostics:
    return Diagnostics(P)


def feed_tas(d: Diagnostics, k0: int, n: int, value: float = 1.0) -> list[bool]:
    """n good TAS_Torque frames at k0, k0+1, … ms (counter = k mod 16)."""
    return [d.on_hand_torque(k * 1e-3, k % 16, True, value, 0) for k in range(k0, k0 + n)]


def test_bit_layout() -> None:
    assert [int(b) for b in Dtc] == [1 << i for i in range(14)]
    assert dtc_names(0x3001) == ("TAS_CRC", "INVERTER_FAULT", "INV_STATUS_E2E")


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
    assert diag.dtc == Dtc.INVERTER_FAULT | Dtc.INV_STATUS_E2E
    for k in range(4, 4 + 1 + P.recovery_frames):  # 4: sequence error, then good
        diag.on_inverter_status(k * 0.01, k % 16, True, 1, 0)
    assert diag.dtc == 0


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

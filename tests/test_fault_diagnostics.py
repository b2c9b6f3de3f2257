"""ECU input checks against values the matrix does not define (found by the bus faults)."""

from __future__ import annotations

from steer_sil.ecu.calibration import load_calibration
from steer_sil.ecu.diagnostics import Diagnostics, dtc_names


def _diag() -> Diagnostics:
    return Diagnostics(load_calibration("eps").diagnostics)


def test_an_undefined_inverter_state_in_inv_status_is_an_inverter_fault() -> None:
    d = _diag()
    assert d.on_inverter_status(0.01, 0, True, 1, 0)
    assert not d.on_inverter_status(0.02, 1, True, 3, 0)  # out of the DBC range 0..2
    assert dtc_names(d.dtc) == ("INVERTER_FAULT",)


def test_an_undefined_fault_bit_in_inv_status_is_an_inverter_fault() -> None:
    d = _diag()
    assert d.on_inverter_status(0.01, 0, True, 1, 0x10)  # voltage limit active: no fault
    assert not d.on_inverter_status(0.02, 1, True, 1, 0x40)  # bit 6: not defined
    assert dtc_names(d.dtc) == ("INVERTER_FAULT",)


def test_an_undefined_inverter_state_in_inv_rotor_is_a_rotor_range_fault() -> None:
    d = _diag()
    assert d.on_rotor(0.001, 0, True, 10.0, 1.0, 1)
    assert not d.on_rotor(0.002, 1, True, 10.0, 1.0, 3)
    assert dtc_names(d.dtc) == ("ROTOR_RANGE",)


def test_a_command_length_error_reported_by_the_inverter_is_an_inverter_fault() -> None:
    """InverterFault bit 5 (the inverter's receiver saw a command of the wrong length)."""
    d = _diag()
    assert d.on_inverter_status(0.01, 0, True, 1, 0)
    assert not d.on_inverter_status(0.02, 1, True, 1, 0x20)
    assert dtc_names(d.dtc) == ("INVERTER_FAULT",)


def _drive(d: Diagnostics, hand_Nm: float, status: int, intervals: int = 5) -> None:
    """Rotor speed stuck at 300 rad/s while the wheel stands still; TAS at ``hand_Nm``."""
    from steer_sil.ecu.safety import RotorPlausibility

    assert isinstance(d.plausibility, RotorPlausibility)
    k = 0
    for j in range(intervals * 10 + 1):
        t = j * 0.001
        d.on_hand_torque(t, j % 16, True, hand_Nm, status)
        d.on_rotor(t, j % 16, True, 300.0, 0.0, 1)
        if j % 10 == 0:
            d.on_vehicle(t, k % 16, True, 0.0, 0.0)
            k += 1


def _diag_with_plausibility() -> Diagnostics:
    from steer_sil.ecu.safety import RotorPlausibility

    cal = load_calibration("eps")
    p = cal.diagnostics
    return Diagnostics(p, RotorPlausibility(cal.safety, cal.gear_ratio, p.rotor_cycle_s,
                                            p.vehicle_cycle_s))


def test_a_hand_torque_beyond_its_range_does_not_blind_the_rotor_plausibility() -> None:
    """A wrong rotor speed kicks the wheel (hand torque out of range): still caught."""
    d = _diag_with_plausibility()
    _drive(d, 16.0, 0)  # beyond the 15 N·m range, but measured (sensor status 0)
    assert "ROTOR_PLAUSIBILITY" in dtc_names(d.dtc) and "TAS_RANGE" in dtc_names(d.dtc)


def test_a_sensor_reported_fault_leaves_the_twist_unknown() -> None:
    """Anti test: with the sensor's own status bad the twist is unknown: no check."""
    d = _diag_with_plausibility()
    _drive(d, 2.0, 1)
    assert "ROTOR_PLAUSIBILITY" not in dtc_names(d.dtc)
    d = _diag_with_plausibility()
    _drive(d, 2.0, 0)
    assert "ROTOR_PLAUSIBILITY" in dtc_names(d.dtc)

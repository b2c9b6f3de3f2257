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

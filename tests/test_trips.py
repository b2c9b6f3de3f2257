"""Plant protections: inverter overcurrent trip (EPS, e-bus), valve driver over-duty trip.

And the ECU's reaction to an inverter trip in a closed loop without CAN.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from steer_sil.ecu.calibration import load_calibration
from steer_sil.ecu.controller import EcuState, EpsController
from steer_sil.ecu.diagnostics import Dtc
from steer_sil.plant import hydraulics as hy
from steer_sil.plant import inverter as inv
from steer_sil.plant.ebus import E19101, EbusPlant
from steer_sil.plant.eps import EpsCommand, EpsPlant, EpsPlantParams
from steer_sil.plant.tractor import MAGNUM_8920, TractorPlant

S = inv.InverterState
FAULT_OFF = S.FAULT_OFF


def make(kind: str) -> tuple[Any, float, float]:
    """A plant with its flux current and trip level: (plant, i_ds A, trip A)."""
    if kind == "eps":
        return EpsPlant(), 40.0, inv.EPS_12V_INVERTER.overcurrent_A
    return EbusPlant(params=E19101), 46.2, inv.BUS_575V_INVERTER.overcurrent_A


def cmd(ids: float, iqs: float, enable: bool = True) -> EpsCommand:
    return EpsCommand(ids, iqs, 0.0, 0.0, enable)


@pytest.mark.parametrize("kind", ["eps", "ebus"])
def test_overcurrent_trips_the_bridge_and_latches(kind: str) -> None:
    plant, ids, trip = make(kind)
    plant.apply_command(cmd(ids, 0.0))
    for _ in range(50):
        plant.step()
    assert plant.inverter_state == S.RUNNING and plant.truth().inverter_fault_bits == 0
    plant.apply_command(cmd(ids, 1.2 * trip))  # asks for more than the stage may carry
    n = 0
    while plant.inverter_state == S.RUNNING:
        plant.step()
        n += 1
        assert n < 20
    s = plant.sensors()
    assert s.inverter_state == FAULT_OFF and s.inverter_fault_bits & inv.FAULT_OVERCURRENT
    assert plant.truth().inverter_fault_bits == inv.FAULT_OVERCURRENT
    assert plant.drive.trips == 1 and not plant.drive.enable
    for _ in range(5):
        plant.step()
    tr = plant.truth()
    assert tr.air_gap_torque_Nm == 0.0 and tr.i_qs_A == 0.0 and tr.i_ds_A == 0.0
    # latched: enabled commands are ignored, also after the reset time
    for _ in range(300):
        plant.apply_command(cmd(ids, 0.0))
        plant.step()
    assert plant.inverter_state == FAULT_OFF
    # a switch-off command after trip_reset_s clears it; then the bridge restarts
    plant.apply_command(cmd(0.0, 0.0, enable=False))
    assert plant.inverter_state == S.OFF and plant.fault_bits == 0
    plant.apply_command(cmd(ids, 0.0))
    plant.step()
    assert plant.inverter_state == S.RUNNING and plant.sensors().ids_A > 0.0


@pytest.mark.parametrize("kind", ["eps", "ebus"])
def test_trip_stays_latched_for_the_reset_time(kind: str) -> None:
    plant, ids, trip = make(kind)
    plant.apply_command(cmd(ids, 1.2 * trip))
    while plant.inverter_state != FAULT_OFF:
        plant.step()
    reset_ticks = round(inv.EPS_12V_INVERTER.trip_reset_s / plant.dt_s)
    for _ in range(reset_ticks - 2):
        plant.apply_command(None)  # command stream lost: still latched before the reset time
        plant.step()
        assert plant.inverter_state == FAULT_OFF
    for _ in range(2):
        plant.step()
    plant.apply_command(None)
    assert plant.inverter_state == S.OFF and not plant.fault_bits & inv.FAULT_OVERCURRENT


def test_trip_level_is_the_phase_current_magnitude() -> None:
    """Below the trip level nothing happens (anti test): 150 A of a 160 A trip."""
    plant = EpsPlant()
    plant.apply_command(cmd(40.0, float(np.sqrt(150.0**2 - 40.0**2))))
    for _ in range(100):
        plant.step()
    tr = plant.truth()
    assert 140.0 < np.hypot(tr.i_qs_A, tr.i_ds_A) < 160.0
    assert plant.inverter_state == S.RUNNING and plant.drive.trips == 0


def test_ecu_reacts_to_a_trip_and_restarts_the_command_stream() -> None:
    """Plant and ECU without CAN; a trip level below the flux current trips at every start."""
    params = dataclasses.replace(
        EpsPlantParams(), inverter=dataclasses.replace(inv.EPS_12V_INVERTER, overcurrent_A=30.0)
    )
    plant = EpsPlant(params=params)
    ecu = EpsController(load_calibration("eps"))
    states, bridge, fault = [], [], []
    for k in range(1500):
        t = k * 1e-3
        s = plant.sensors()
        ecu.on_hand_torque(t, k & 15, True, s.hand_torque_Nm, 0)
        ecu.on_rotor(t, k & 15, True, s.rotor_speed_rad_s, s.rotor_angle_rad, s.inverter_state)
        if k % 10 == 0:
            j = (k // 10) & 15
            ecu.on_vehicle(t, j, True, s.vehicle_speed_kph, s.steering_wheel_angle_deg)
            ecu.on_inverter_status(t, j, True, s.ids_A, s.iqs_A, s.dc_voltage_V, s.inverter_state,
                                   s.inverter_fault_bits)  # fmt: skip
        y = ecu.step(t)
        plant.step()
        plant.apply_command(cmd_of(y))
        states.append(y.state)
        bridge.append(plant.inverter_state)
        fault.append(y.dtc)
    first_trip = bridge.index(FAULT_OFF)
    assert states[first_trip - 1] is EcuState.FLUX_BUILD
    # the ECU sees InverterState 2 in INV_Rotor at the next cycle and switches off
    assert states[first_trip + 1] is EcuState.FAULT and fault[first_trip + 1] & Dtc.INVERTER_FAULT
    # the plant releases the trip after trip_reset_s on the ECU's enable = 0
    released = next(i for i in range(first_trip, 1500) if bridge[i] == S.OFF)
    assert released - first_trip == pytest.approx(100, abs=2)
    # INVERTER_FAULT clears after 50 good INV_Status frames; then a new flux build trips again
    rebuilt = next(i for i in range(released, 1500) if states[i] is EcuState.FLUX_BUILD)
    assert 480 <= rebuilt - released <= 520
    again = next(i for i in range(rebuilt, 1500) if bridge[i] == FAULT_OFF)
    assert again - rebuilt < 200 and plant.drive.trips >= 2


def cmd_of(y: Any) -> EpsCommand:
    return EpsCommand(y.ids_ref_A, y.iqs_ref_A, y.field_angle_rad, y.field_speed_rad_s, y.enable)


# -- valve driver over-duty trip -----------------------------------------------------------------


@pytest.mark.parametrize("model", ["nonlinear", "linear"])
def test_over_duty_trips_the_valve_driver(model: str) -> None:
    p = TractorPlant(model=model)
    drv = MAGNUM_8920.hydraulics.driver
    p.apply_command(0.0, 0.95, True)  # above the card's 90 %
    ticks = round(drv.over_duty_trip_s / p.dt_s)
    for _ in range(ticks - 1):
        p.step()
        assert not p.sensors().valve_fault
    assert p.truth().duty_b == pytest.approx(drv.max_duty)  # saturated until the trip
    p.step()
    assert p.valve_fault and p.sensors().valve_fault and p.truth().valve_fault == 1
    assert p.truth().duty_b == 0.0 and p.input_voltage_V == 0.0
    angles = []
    for _ in range(400):
        p.apply_command(0.0, 0.5, True)  # latched: still off
        p.step()
        angles.append(p.ackermann_deg)
    assert p.valve_fault and p.truth().duty_b == 0.0
    assert abs(angles[-1] - angles[-50]) < 0.5  # the wheels have come to rest
    if model == "nonlinear":
        assert p.truth().coil_b_A < 0.01  # the coils are off at once (no dead time)
        assert max(abs(a) for a in angles) < 1.0
    # (the linear option lumps the whole chain's 0.1 s dead time after the card: the last
    # 0.1 s of command still arrives)
    p.apply_command(0.0, 0.0, False)  # the valve disabled resets the card
    assert not p.valve_fault
    p.apply_command(0.0, 0.5, True)
    assert p.truth().duty_b == 0.5


def test_short_over_duty_does_not_trip() -> None:
    p = TractorPlant()
    p.apply_command(0.0, 0.95, True)
    for _ in range(50):
        p.step()
    p.apply_command(0.0, 0.5, True)
    p.step()
    p.apply_command(0.0, 0.95, True)  # the timer restarted
    for _ in range(60):
        p.step()
    assert not p.valve_fault and p.truth().duty_b == pytest.approx(0.9)


def test_pwm_driver_params_validation() -> None:
    with pytest.raises(ValueError, match=r"^PwmDriverParams.max_duty must be in \(0, 1\], got 1.5$"):
        hy.PwmDriverParams(max_duty=1.5)
    with pytest.raises(ValueError) as e:
        inv.InverterParams(dc_voltage_V=12.0, bandwidth_rad_s=100.0, trip_reset_s=-1.0)
    assert str(e.value) == "InverterParams.trip_reset_s must be in [0, 60] s, got -1.0"


def test_without_the_trip_the_valve_keeps_steering() -> None:
    """Anti test: a card that accepts 100 % for ever steers the wheels far in 0.5 s."""
    lax = dataclasses.replace(
        MAGNUM_8920,
        hydraulics=dataclasses.replace(
            MAGNUM_8920.hydraulics, driver=hy.PwmDriverParams(max_duty=1.0, over_duty_trip_s=60.0)
        ),
    )
    p = TractorPlant(params=lax)
    for _ in range(500):
        p.apply_command(0.0, 0.95, True)
        p.step()
    assert not p.valve_fault and p.ackermann_deg > 10.0

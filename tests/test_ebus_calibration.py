"""The electric-bus calibrations (paper 001) run by the unchanged EPS ECU software."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest
from helpers import bundled_codec

from steer_sil import dbc
from steer_sil.ecu import foc
from steer_sil.ecu.calibration import EpsCalibration, bundled_calibrations, load_calibration
from steer_sil.ecu.controller import EcuOutput, EcuState, EpsController
from steer_sil.harness.can.database import load_database
from steer_sil.harness.systems.eps.frames import EcuStatus, MotorCmd

# name: (i_r reducer motor : steering shaft, i_k steering gear shaft : wheel)
VARIANTS = {"ebus": (12, 4), "ebus-8x6": (8, 6), "ebus-8x5": (8, 5)}
T_RESISTANCE_NM = 9585.0  # paper 001: turning-resistance plateau at the wheels
T_K_NM = 20.0  # paper 001: driver torque
BASE_RAD_S = 1780.0 * 2.0 * math.pi / 60.0


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def variant(request: pytest.FixtureRequest) -> tuple[str, EpsCalibration]:
    name = str(request.param)
    return name, load_calibration(name)


def test_bundled() -> None:
    assert set(VARIANTS) <= set(bundled_calibrations())


def test_motor_and_foc_derivations(variant: tuple[str, EpsCalibration]) -> None:
    _, cal = variant
    m, f = cal.motor, cal.foc
    assert (m.pole_pairs, m.stator_resistance_ohm, m.rotor_resistance_ohm) == (2, 0.06183, 0.03461)
    assert (m.stator_leakage_H, m.rotor_leakage_H, m.magnetizing_H) == (0.000608, 0.000608, 0.026)
    assert m.rotor_time_constant_s == pytest.approx(0.77, rel=0.01)  # docs/model-reference.md
    rated_torque = 100 * 745.7 / BASE_RAD_S
    assert rated_torque == pytest.approx(400.0, rel=1e-3)
    assert f.base_speed_rad_s == pytest.approx(BASE_RAD_S, abs=0.01)
    assert f.torque_limit_Nm == pytest.approx(2.0 * rated_torque, rel=0.01)
    assert f.current_limit_A == 240.0  # paper 001, phase peak
    # rated flux: the nameplate point (rated torque at 1780 rpm) needs the rated phase peak
    # voltage 575·sqrt(2/3) V at rated flux (steady state, rotor-flux frame)
    c = foc.foc_constants(m, f)
    ids = f.rated_flux_Wb / m.magnetizing_H
    iqs = c.k_iqs * rated_torque / f.rated_flux_Wb
    w_e = m.pole_pairs * BASE_RAD_S + c.k_slip * iqs / f.rated_flux_Wb
    sigma_ls = m.stator_inductance_H - m.magnetizing_H**2 / m.rotor_inductance_H
    v_d = m.stator_resistance_ohm * ids - w_e * sigma_ls * iqs
    v_q = m.stator_resistance_ohm * iqs + w_e * m.stator_inductance_H * ids
    assert math.hypot(v_d, v_q) == pytest.approx(575.0 * math.sqrt(2.0 / 3.0), rel=0.01)
    assert f.rated_flux_Wb == pytest.approx(1.2, rel=0.02)  # docs/model-reference.md


def test_gear_ratio_is_the_reducer(variant: tuple[str, EpsCalibration]) -> None:
    name, cal = variant
    i_r, _ = VARIANTS[name]
    assert cal.gear_ratio == pytest.approx(1.0 / i_r, rel=1e-12)


def test_support_at_the_papers_driver_torque(variant: tuple[str, EpsCalibration]) -> None:
    name, cal = variant
    i_r, i_k = VARIANTS[name]
    lo, hi = cal.intended_hand_torque_Nm
    assert lo < T_K_NM < hi <= cal.diagnostics.hand_torque_range_Nm[1]
    # standstill: the map plus the driver carry the resistance on the steering shaft
    support = cal.support_map.evaluate(T_K_NM, 0.0)
    assert support == pytest.approx(T_RESISTANCE_NM / i_k - T_K_NM, abs=1e-9)
    assert cal.support_map.evaluate(-T_K_NM, 0.0) == -support
    # at the rotor: the resistance over i_s minus the driver's share over i_r (≈ paper's T_3)
    motor = cal.gear_ratio * support
    assert motor == pytest.approx(T_RESISTANCE_NM / (i_r * i_k) - T_K_NM / i_r, rel=1e-12)
    assert motor < 0.5 * cal.foc.torque_limit_Nm
    # dead zone, saturation within the torque limit, falling with speed
    smap = cal.support_map
    assert smap.evaluate(1.0, 0.0) == 0.0
    assert smap.evaluate(25.0, 0.0) == smap.evaluate(40.0, 0.0) == smap.evaluate(80.0, 0.0)
    assert cal.gear_ratio * smap.evaluate(80.0, 0.0) < cal.foc.torque_limit_Nm
    speeds = (0.0, 10.0, 30.0, 80.0)
    for t_k in (4.0, 10.0, T_K_NM):
        values = [smap.evaluate(t_k, v) for v in speeds]
        assert all(b < a for a, b in pairwise(values)), (t_k, values)


def test_diagnostic_ranges_inside_the_dbc(variant: tuple[str, EpsCalibration]) -> None:
    _, cal = variant
    db = load_database("ebus")
    d = cal.diagnostics

    def sig(message: str, signal: str) -> tuple[float, float]:
        s = db.get_message_by_name(message).get_signal_by_name(signal)
        return (float(s.minimum), float(s.maximum))

    for (lo, hi), (dlo, dhi) in (
        (d.hand_torque_range_Nm, sig("TAS_Torque", "HandTorque")),
        (d.rotor_speed_range_rad_s, sig("INV_Rotor", "RotorSpeed")),
        (d.vehicle_speed_range_kph, sig("VGW_Vehicle", "VehicleSpeed")),
    ):
        assert dlo <= lo < hi <= dhi
    assert d.rotor_speed_range_rad_s[1] > 2.0 * BASE_RAD_S  # flux weakening to 2 x base
    codec = bundled_codec("ebus")
    assert d.tas_cycle_s == codec.cycle_time_s("TAS_Torque")
    assert d.rotor_cycle_s == codec.cycle_time_s("INV_Rotor")
    assert d.vehicle_cycle_s == codec.cycle_time_s("VGW_Vehicle")
    assert d.inverter_status_cycle_s == codec.cycle_time_s("INV_Status")
    assert "ebus" in dbc.available()


def _run(cal: EpsCalibration, hand_torque_Nm: float, rotor_speed_rad_s: float) -> EcuOutput:
    """Feed constant, good inputs at 1 kHz until flux and assist ramps are done.

    The steering wheel turns with the rotor (θ_sw = i·ω_rm·t), as the rotor
    plausibility check requires of a real drive.
    """
    ecu = EpsController(cal)
    cycles = round((cal.foc.flux_ramp_time_s + cal.diagnostics.ramp_up_s + 0.2) / 1e-3)
    y = ecu.step(0.0)
    n_fast = n_slow = 0
    for k in range(cycles):
        t = k * 1e-3
        ecu.on_hand_torque(t, n_fast % 16, True, hand_torque_Nm, 0)
        ecu.on_rotor(t, n_fast % 16, True, rotor_speed_rad_s, 0.0, 1)
        n_fast += 1
        if k % 10 == 0:
            wheel_deg = math.degrees(cal.gear_ratio * rotor_speed_rad_s * t)
            ecu.on_vehicle(t, n_slow % 16, True, 0.0, wheel_deg)
            ecu.on_inverter_status(t, n_slow % 16, True, 0.0, 0.0, 750.0, 1, 0)
            n_slow += 1
        y = ecu.step(t)
    assert y.state is EcuState.ASSIST and ecu.assist_factor == 1.0 and y.dtc == 0
    return y


@pytest.mark.parametrize(
    ("hand_torque_Nm", "rotor_speed_rad_s"),
    [
        (T_K_NM, 0.0),  # turn in place, the paper's case (rotor ≈ 80 rpm and below)
        (8.0, 100.0),
        (-T_K_NM, -150.0),
        (25.0, 1.5 * BASE_RAD_S),  # saturated map, flux weakened to 2/3
        (15.0, 2.0 * BASE_RAD_S),  # flux weakened to 1/2
    ],
)
def test_foc_torque_matches_the_command(
    variant: tuple[str, EpsCalibration], hand_torque_Nm: float, rotor_speed_rad_s: float
) -> None:
    _, cal = variant
    y = _run(cal, hand_torque_Nm, rotor_speed_rad_s)
    command = cal.gear_ratio * cal.support_map.evaluate(hand_torque_Nm, 0.0)
    assert y.support_torque_ref_Nm == pytest.approx(
        cal.support_map.evaluate(hand_torque_Nm, 0.0), rel=1e-12
    )
    assert abs(command) > 30.0
    assert y.motor_torque_ref_Nm == pytest.approx(command, rel=1e-9)  # no limit active
    slip = y.field_speed_rad_s - cal.motor.pole_pairs * rotor_speed_rad_s
    torque = foc.steady_state_torque(y.ids_ref_A, y.iqs_ref_A, slip, cal.motor)
    assert torque == pytest.approx(command, rel=0.005)
    assert math.hypot(y.ids_ref_A, y.iqs_ref_A) <= cal.foc.current_limit_A
    weakening = min(1.0, cal.foc.base_speed_rad_s / max(abs(rotor_speed_rad_s), 1e-9))
    expected_flux = cal.foc.rated_flux_Wb * weakening
    assert y.ids_ref_A == pytest.approx(expected_flux / cal.motor.magnetizing_H, rel=1e-6)
    # the command fits the bus matrix
    codec = bundled_codec("ebus")
    codec.encode(
        MotorCmd(y.ids_ref_A, y.iqs_ref_A, y.field_angle_rad, y.field_speed_rad_s, y.enable),
        counter=0,
    )
    codec.encode(
        EcuStatus(int(y.state), y.dtc, y.support_torque_ref_Nm, y.motor_torque_ref_Nm), counter=0
    )


@pytest.mark.parametrize("speed_factor", [0.0, 0.5, 1.0, 1.5, 2.0])
def test_current_limit_holds_at_the_torque_limit(
    variant: tuple[str, EpsCalibration], speed_factor: float
) -> None:
    _, cal = variant
    c = foc.foc_constants(cal.motor, cal.foc)
    speed = speed_factor * cal.foc.base_speed_rad_s
    state = foc.FocState(c.ramp_time, speed, 0.0)  # flux built, speed filter settled
    for sign in (1.0, -1.0):
        # ask for more than the limit: the FOC clamps to the torque limit, then the current
        _, y = foc.step(state, foc.FocInput(True, sign * 1.5 * c.torque_limit, speed), 1e-3, c)
        i_s = math.hypot(y.ids_ref_A, y.iqs_ref_A)
        assert i_s <= cal.foc.current_limit_A * (1 + 1e-12)
        torque = foc.steady_state_torque(y.ids_ref_A, y.iqs_ref_A, y.slip_speed_rad_s, cal.motor)
        assert torque == pytest.approx(y.torque_Nm, rel=1e-9)
        if speed <= cal.foc.base_speed_rad_s:
            # rated flux: the 800 N·m peak needs 232 A < 240 A, so it is delivered
            assert torque == pytest.approx(sign * cal.foc.torque_limit_Nm, rel=0.005)
            assert i_s < cal.foc.current_limit_A
        else:
            # weakened flux: the current limit binds, i_ds keeps its priority
            assert i_s == pytest.approx(cal.foc.current_limit_A, rel=1e-12)
            assert abs(torque) < cal.foc.torque_limit_Nm
            assert y.ids_ref_A == pytest.approx(y.flux_ref_Wb / cal.motor.magnetizing_H)


def test_flux_build_within_the_current_limit(variant: tuple[str, EpsCalibration]) -> None:
    _, cal = variant
    c = foc.foc_constants(cal.motor, cal.foc)
    state = foc.initial_state()
    peak = 0.0
    for _ in range(round(cal.foc.flux_ramp_time_s / 1e-3) + 2):
        state, y = foc.step(state, foc.FocInput(True, 0.0, 0.0), 1e-3, c)
        peak = max(peak, y.ids_ref_A)
    assert y.flux_ready and y.flux_ref_Wb == cal.foc.rated_flux_Wb
    assert 0.5 * cal.foc.current_limit_A < peak < cal.foc.current_limit_A

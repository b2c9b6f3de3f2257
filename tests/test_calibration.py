"""Tests of steer_sil.ecu.calibration: bundled eps.toml, strict loader errors, parameter checks."""

from __future__ import annotations

import dataclasses
import itertools
from importlib import resources
from pathlib import Path

import pytest

from steer_sil.ecu.calibration import (
    EPS_MOTOR,
    CalibrationError,
    DiagnosticParams,
    EpsCalibration,
    FocParams,
    GearParams,
    bundled_calibrations,
    load_calibration,
)
from steer_sil.ecu.safety import EpsSafetyParams


@pytest.fixture(scope="module")
def eps() -> EpsCalibration:
    return load_calibration("eps")


@pytest.fixture
def eps_text() -> str:
    return resources.files("steer_sil.ecu.calibrations").joinpath("eps.toml").read_text(encoding="utf-8")


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "cal.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_bundled_eps_loads(eps: EpsCalibration) -> None:
    assert "eps" in bundled_calibrations()
    assert eps.name == "eps"
    assert eps.motor == EPS_MOTOR
    assert eps.motor.rotor_inductance_H == pytest.approx(0.525e-3)
    assert eps.motor.rotor_time_constant_s == pytest.approx(0.0583, abs=1e-4)
    assert eps.foc == FocParams()
    assert eps.diagnostics == DiagnosticParams()
    assert eps.safety == EpsSafetyParams()
    assert eps.gear_ratio == pytest.approx(1.0 / 20.0)
    assert eps.intended_hand_torque_Nm == (1.0, 4.5)
    assert eps.foc.rated_flux_Wb / eps.motor.magnetizing_H == pytest.approx(40.0)


def test_load_by_path_equals_by_name(tmp_path: Path, eps_text: str, eps: EpsCalibration) -> None:
    assert load_calibration(_write(tmp_path, eps_text)) == eps
    assert load_calibration(str(_write(tmp_path, eps_text))) == eps


def test_map_values_reference(eps: EpsCalibration) -> None:
    m = eps.support_map
    assert m.evaluate(0.5, 0.0) == 0.0  # dead zone 0.5 N·m
    assert m.evaluate(3.0, 0.0) == pytest.approx(70.0)  # docs/model-reference.md: 60–80 N·m
    assert m.evaluate(8.0, 0.0) == pytest.approx(80.0)  # saturation
    assert eps.gear_ratio * m.evaluate(20.0, 0.0) == pytest.approx(4.0)  # m*_E ≤ 4 N·m
    assert eps.gear_ratio * m.evaluate(20.0, 0.0) <= eps.foc.torque_limit_Nm
    assert m.evaluate(3.0, 100.0) == pytest.approx(10.0)  # docs/model-reference.md: ≈ 10 N·m


def test_map_falls_with_speed_like_fig6(eps: EpsCalibration) -> None:
    m = eps.support_map
    assert m.evaluate(3.0, 100.0) < 0.2 * m.evaluate(3.0, 0.0)
    for mh in (1.0, 2.0, 3.0, 4.0):
        values = [m.evaluate(mh, v) for v in (0.0, 10.0, 20.0, 40.0, 60.0, 80.0, 100.0, 130.0)]
        assert all(b < a for a, b in itertools.pairwise(values))


def test_parking_load_within_intended_range(eps: EpsCalibration) -> None:
    """35 N·m at the pinion (≈ 5 kN at 7.1 mm) needs a hand torque inside the range."""
    lo, hi = eps.intended_hand_torque_Nm
    need = 35.0
    mh = next(
        x / 100 for x in range(0, 1500) if x / 100 + eps.support_map.evaluate(x / 100, 0) >= need
    )
    assert lo < mh < hi


def test_unknown_top_level_key(tmp_path: Path, eps_text: str) -> None:
    p = _write(tmp_path, 'colour = "red"\n' + eps_text)
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == (
        f'{p}: unknown key "colour" (expected one of: name, intended_hand_torque_Nm, '
        "motor, foc, diagnostics, gear, compensation, safety, support_map)"
    )


def test_unknown_section_key(tmp_path: Path, eps_text: str) -> None:
    p = _write(tmp_path, eps_text.replace("base_speed_rad_s =", "base_sped_rad_s ="))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == (
        f'{p}: unknown key "foc.base_sped_rad_s" (expected one of: rated_flux_Wb, '
        "base_speed_rad_s, flux_floor_ratio, flux_ramp_time_s, speed_filter_time_s, "
        "current_limit_A, torque_limit_Nm, field_angle_advance_s)"
    )


def test_missing_key(tmp_path: Path, eps_text: str) -> None:
    text = "\n".join(ln for ln in eps_text.splitlines() if not ln.startswith("pole_pairs"))
    p = _write(tmp_path, text)
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == f'{p}: missing key "motor.pole_pairs" (expected an integer)'


def test_missing_table(tmp_path: Path, eps_text: str) -> None:
    text = eps_text.split("[support_map]")[0]
    p = _write(tmp_path, text)
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == f'{p}: missing key "support_map" (expected a table)'


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "pole_pairs = 2",
            'pole_pairs = "two"',
            "key \"motor.pole_pairs\" must be an integer, got a string 'two'",
        ),
        (
            "pole_pairs = 2",
            "pole_pairs = 2.0",
            'key "motor.pole_pairs" must be an integer, got a float 2.0',
        ),
        (
            "ramp_down_s = 0.2",
            "ramp_down_s = true",
            'key "diagnostics.ramp_down_s" must be a number, got a boolean True',
        ),
        (
            "intended_hand_torque_Nm = [1.0, 4.5]",
            "intended_hand_torque_Nm = [1.0, 4.5, 6.0]",
            'key "intended_hand_torque_Nm" must be an array of 2 numbers, '
            "got an array [1.0, 4.5, 6.0]",
        ),
        (
            'name = "eps"',
            "name = 3",
            'key "name" must be a string, got an integer 3',
        ),
        (
            "max_support_Nm = 100.0",
            'max_support_Nm = "lots"',
            "key \"support_map.max_support_Nm\" must be a number, got a string 'lots'",
        ),
        (
            "vehicle_speed_kph = [0.0,",
            'vehicle_speed_kph = ["0",',
            'key "support_map.vehicle_speed_kph" must be an array of numbers, got an array',
        ),
    ],
    ids=["int-str", "int-float", "float-bool", "pair-length", "str-int", "map-str", "axis-str"],
)
def test_wrong_type(tmp_path: Path, eps_text: str, old: str, new: str, message: str) -> None:
    assert old in eps_text
    p = _write(tmp_path, eps_text.replace(old, new, 1))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value).startswith(f"{p}: {message}")


def test_section_not_a_table(tmp_path: Path, eps_text: str) -> None:
    p = _write(tmp_path, "gear = 3\n" + eps_text.replace("[gear]", "[gear_unused]"))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == (
        f'{p}: unknown key "gear_unused" (expected one of: name, intended_hand_torque_Nm, '
        "motor, foc, diagnostics, gear, compensation, safety, support_map)"
    )


def test_out_of_range_value(tmp_path: Path, eps_text: str) -> None:
    p = _write(tmp_path, eps_text.replace("base_speed_rad_s = 110.0", "base_speed_rad_s = -1.0"))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == f"{p}: [foc] FocParams.base_speed_rad_s must be finite and > 0, got -1"


def test_invalid_map(tmp_path: Path, eps_text: str) -> None:
    p = _write(tmp_path, eps_text.replace("[0.0, 0.0, 0.9, 2.3,", "[0.0, 0.0, 0.9, 0.3,"))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == (
        f"{p}: [support_map] support map: support_Nm must be non-decreasing in hand torque, "
        "but at v = 100 km/h it falls from 0.9 N·m at M_H = 1 N·m to 0.3 N·m at M_H = 1.5 N·m"
    )


def test_intended_range_checked(tmp_path: Path, eps_text: str) -> None:
    p = _write(tmp_path, eps_text.replace("[1.0, 4.5]", "[1.0, 20.0]"))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == (
        f"{p}: EpsCalibration.intended_hand_torque_Nm must satisfy 0 < lo < hi <= 15 N·m, "
        "got (1, 20)"
    )


def test_invalid_toml(tmp_path: Path) -> None:
    p = _write(tmp_path, "name = \n")
    with pytest.raises(CalibrationError, match=r"^.*cal\.toml: invalid TOML: "):
        load_calibration(p)


def test_unknown_name_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError) as e:
        load_calibration("nosuch")
    assert str(e.value) == (
        'unknown calibration "nosuch" (bundled: ebus, ebus-8x5, ebus-8x6, eps, tractor; '
        "or give a path to a .toml file)"
    )
    p = tmp_path / "absent.toml"
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == f"{p}: cannot read calibration: No such file or directory"


@pytest.mark.parametrize(
    ("factory", "message"),
    [
        (
            lambda: dataclasses.replace(EPS_MOTOR, pole_pairs=0),
            "MotorParams.pole_pairs must be within [1, 32], got 0",
        ),
        (
            lambda: dataclasses.replace(EPS_MOTOR, magnetizing_H=0.0),
            "MotorParams.magnetizing_H must be finite and > 0, got 0",
        ),
        (
            lambda: FocParams(flux_floor_ratio=1.5),
            "FocParams.flux_floor_ratio must be within [0.01, 1], got 1.5",
        ),
        (
            lambda: DiagnosticParams(timeout_cycles=0),
            "DiagnosticParams.timeout_cycles must be an integer within [1, 100], got 0",
        ),
        (
            lambda: DiagnosticParams(hand_torque_range_Nm=(5.0, -5.0)),
            "DiagnosticParams.hand_torque_range_Nm must be a finite range (lo, hi) with "
            "lo < hi in N·m, got (5, -5)",
        ),
        (
            lambda: GearParams(servo_gear_ratio=0.5),
            "GearParams.servo_gear_ratio must be within [1, 200], got 0.5",
        ),
    ],
    ids=["pole-pairs", "lm", "floor", "timeout", "range", "gear"],
)
def test_parameter_validation(factory: object, message: str) -> None:
    with pytest.raises(ValueError) as e:
        factory()  # type: ignore[operator]
    assert str(e.value) == message


EPS_FAMILY = [n for n in bundled_calibrations() if n != "tractor"]


@pytest.mark.parametrize("name", EPS_FAMILY)
def test_bundled_safety_limits_leave_the_map_untouched(name: str) -> None:
    """The torque limit never cuts a map value; the override lies in the plausible range."""
    cal = load_calibration(name)
    sf = cal.safety
    top = max(max(row) for row in cal.support_map.support_Nm)
    assert cal.gear_ratio * top <= sf.max_motor_torque_Nm <= cal.foc.torque_limit_Nm
    assert sf.max_torque_rate_down_Nm_per_cycle > sf.max_torque_rate_up_Nm_per_cycle
    dz = cal.support_map.evaluate(sf.driver_allowance_Nm, 0.0)
    assert dz == 0.0  # the allowance lies in the map's dead zone: no deliberate input
    assert sf.driver_override_Nm == cal.intended_hand_torque_Nm[0]
    assert cal.diagnostics.sm_config().min_ok_state_invalid == cal.diagnostics.recovery_frames


def test_override_threshold_within_the_hand_torque_range(tmp_path: Path, eps_text: str) -> None:
    p = _write(tmp_path, eps_text.replace("driver_override_Nm = 1.0", "driver_override_Nm = 16.0"))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == (
        f"{p}: EpsCalibration.safety.driver_override_Nm must be <= 15 N·m "
        "(the plausible hand-torque limit), got 16"
    )
    p = _write(tmp_path, eps_text.replace("rotor_plausibility_checks = 3", "rotor_plausibility_checks = 0"))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == (
        f"{p}: [safety] EpsSafetyParams.rotor_plausibility_checks must be an integer within "
        "[1, 100], got 0"
    )
    p = _write(tmp_path, eps_text.replace("e2e_window_valid = 3", "e2e_window_valid = 0"))
    with pytest.raises(CalibrationError) as e:
        load_calibration(p)
    assert str(e.value) == (
        f"{p}: [diagnostics] DiagnosticParams: SmConfig.window_size_valid must be within "
        "[1, 10000], got 0"
    )


def test_calibration_file_doctests() -> None:
    import doctest

    import steer_sil.ecu.calibration_file

    assert doctest.testmod(steer_sil.ecu.calibration_file).failed == 0

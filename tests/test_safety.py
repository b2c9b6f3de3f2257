"""Tests of steer_sil.ecu.safety: torque limiter (panda-style), rotor plausibility, duty limiter."""

from __future__ import annotations

import dataclasses
import doctest
import math

import pytest

import steer_sil.ecu.safety
from steer_sil.ecu.safety import (
    DutyLimiter,
    DutySafetyParams,
    EpsSafetyParams,
    RotorPlausibility,
    TorqueLimiter,
)

P = EpsSafetyParams()


def run(lim: TorqueLimiter, requests: list[float], hand: float) -> list[float]:
    """Limit a request sequence, committing each result (the FOC delivers it)."""
    return [lim.commit(lim.limit(r, hand)) for r in requests]


def test_magnitude_limit_both_signs() -> None:
    lim = TorqueLimiter(dataclasses.replace(P, max_torque_rate_up_Nm_per_cycle=100.0))
    assert lim.limit(9.0, 0.0) == 4.2 and lim.torque_limited
    assert lim.limit(-9.0, 0.0) == -4.2 and lim.torque_limited
    assert lim.limit(4.0, 0.0) == 4.0 and not lim.torque_limited


def test_rate_up_and_down_per_cycle() -> None:
    lim = TorqueLimiter(P)
    up = run(lim, [4.0] * 30, 2.0)
    assert up[:3] == pytest.approx([0.2, 0.4, 0.6])
    assert max(b - a for a, b in zip([0.0, *up], up)) <= 0.2 + 1e-12
    assert up[-1] == pytest.approx(4.0) and not lim.rate_limited
    down = run(lim, [0.0] * 12, 2.0)
    steps = [a - b for a, b in zip([up[-1], *down], down)]
    assert max(steps) <= 0.4 + 1e-12 and steps[0] == pytest.approx(0.4)
    assert down[-1] == 0.0
    # through zero: down at 0.4 to 0, beyond zero the rate-up limit applies
    lim = TorqueLimiter(P)
    lim.last_Nm = 0.3
    assert lim.limit(-4.0, 0.0) == pytest.approx(-0.1) and lim.rate_limited
    lim.last_Nm = -0.3
    assert lim.limit(4.0, 0.0) == pytest.approx(0.1)
    assert lim.counts["rate_limited"] == 2


def test_no_torque_against_a_driver_beyond_the_override_threshold() -> None:
    fast = dataclasses.replace(P, max_torque_rate_up_Nm_per_cycle=10.0,
                               max_torque_rate_down_Nm_per_cycle=10.0)  # fmt: skip
    lim = TorqueLimiter(fast)
    # driver steers left (+): opposing (negative) torque is cut, assisting torque is free
    assert lim.limit(-2.0, 1.5) == 0.0 and lim.driver_limited and lim.driver_override
    assert lim.limit(3.0, 1.5) == 3.0 and not lim.driver_limited
    assert lim.limit(2.0, -1.5) == 0.0 and lim.driver_limited  # to the right: mirror
    # below the allowance anything goes; in between the opposing limit falls linearly
    assert lim.limit(-2.0, 0.4) == -2.0 and not lim.driver_override
    assert lim.limit(-4.0, 0.75) == pytest.approx(-2.1)  # 4.2 * (1.0 - 0.75) / 0.5
    assert lim.limit(2.0, -0.9) == pytest.approx(0.84)
    assert not lim.driver_override and lim.limit(0.0, 1.0) == 0.0 and lim.driver_override


def test_opposing_torque_decays_at_the_rate_down_limit_never_grows() -> None:
    lim = TorqueLimiter(P)
    lim.last_Nm = 3.0  # e.g. a frozen support of a ramp-down
    out = run(lim, [3.0] * 12, -2.0)  # the driver counter-steers with 2 N·m
    assert out[0] == pytest.approx(2.6)
    assert all(b <= a for a, b in zip([3.0, *out], out))
    assert out[7] == 0.0 and all(x == 0.0 for x in out[7:])  # 3.0 / 0.4 -> 8 cycles
    assert lim.counts["driver_limited"] == 12


def test_safety_params_validation() -> None:
    with pytest.raises(ValueError) as e:
        EpsSafetyParams(driver_allowance_Nm=1.0)
    assert str(e.value) == (
        "EpsSafetyParams.driver_allowance_Nm must be within [0, 1) N·m (driver_override_Nm), got 1"
    )
    with pytest.raises(ValueError, match=r"^EpsSafetyParams.max_motor_torque_Nm must be finite "
                                         r"and > 0, got -1$"):  # fmt: skip
        EpsSafetyParams(max_motor_torque_Nm=-1.0)
    with pytest.raises(ValueError) as e:
        EpsSafetyParams(rotor_plausibility_checks=0)
    assert str(e.value) == (
        "EpsSafetyParams.rotor_plausibility_checks must be an integer within [1, 100], got 0"
    )
    with pytest.raises(ValueError) as e:
        DutySafetyParams(max_duty_pct=120.0)
    assert str(e.value) == "DutySafetyParams.max_duty_pct must be within (0, 100] %, got 120"


# -- rotor plausibility ------------------------------------------------------------------------

GEAR_I = 0.05  # eps gear ratio: steering-wheel angle per rotor angle
K_TB = P.torsion_bar_stiffness_Nm_rad


def drive(
    pl: RotorPlausibility,
    wheel_rate: float,
    rotor_factor: float = 1.0,
    hand: tuple[float, float] = (0.0, 0.0),
    n: int = 30,
    quantise: bool = True,
) -> list[bool]:
    """A steering drive at ``wheel_rate`` (rad/s at the pinion) for n VGW intervals.

    The rotor turns at wheel_rate / i (times ``rotor_factor``: 1 = healthy); the
    hand torque ramps from hand[0] to hand[1] (twist of the torsion bar on top of
    the pinion angle); the steering-wheel angle is sent with 0.1 deg resolution.
    """
    out = []
    th = 0.0
    for k in range(n * 10 + 1):
        t = k * 1e-3
        pl.on_rotor(rotor_factor * wheel_rate / GEAR_I)
        th += wheel_rate * 1e-3
        if k % 10 == 0:
            m_h = hand[0] + (hand[1] - hand[0]) * k / (n * 10)
            sw = math.degrees(th + m_h / K_TB)
            if quantise:
                sw = round(sw * 10.0) / 10.0
            out.append(pl.on_vehicle(t, sw, m_h, 0 if k == 0 else 1))
    return out


def fresh() -> RotorPlausibility:
    return RotorPlausibility(P, GEAR_I, 1e-3, 10e-3)


@pytest.mark.parametrize("rate", [0.0, 0.3, 2.0, 8.0])
def test_plausible_drive_passes_with_quantisation(rate: float) -> None:
    pl = fresh()
    assert not any(drive(pl, rate))
    assert pl.checks == 30 and pl.violations == 0


def test_twist_is_compensated_anti_test() -> None:
    """A hand torque ramp of 200 N·m/s twists the bar at 1.75 rad/s while the rack stands."""
    pl = fresh()
    assert not any(drive(pl, 0.0, hand=(0.0, 60.0)))
    stiff = RotorPlausibility(dataclasses.replace(P, torsion_bar_stiffness_Nm_rad=1e6), GEAR_I,
                              1e-3, 10e-3)  # fmt: skip
    assert any(drive(stiff, 0.0, hand=(0.0, 60.0)))


@pytest.mark.parametrize(
    ("factor", "rate", "checks"), [(-1.0, 1.0, 2), (0.0, 1.0, 3), (2.0, 2.0, 3), (1.0, 0.0, 0)],
    ids=["sign-gross", "stuck-at-zero", "scale-x2", "still"],
)  # fmt: skip
def test_implausible_rotor_speed_detected_after_three_checks_or_two_gross_ones(
        factor: float, rate: float, checks: int) -> None:
    pl = fresh()
    out = drive(pl, rate, rotor_factor=factor, n=5)
    if rate == 0.0:
        assert not any(out)  # nothing moves: nothing to see
        return
    # out[0] only sets the reference; a marginal violation counts 1 (3 latch), a gross one
    # (error above 2.5 x the tolerance: the wrong sign at 1 rad/s, 2.0 against 0.75) counts 2
    assert out[:checks] == [False] * checks
    assert out[checks] and pl.violations >= checks
    ratio = pl.last_error_rad_s / pl.last_tolerance_rad_s
    assert ratio > P.rotor_plausibility_gross_factor if checks == 2 else 1.0 < ratio < 2.5


def test_a_violation_needs_consecutive_checks() -> None:
    pl = fresh()
    for _ in range(4):  # stuck at zero at 2 rad/s: error 2.0 against 1.0, marginal
        assert not any(drive(pl, 2.0, rotor_factor=0.0, n=2))  # 2 violations, then a reset
        assert not any(drive(pl, 2.0, n=2))
    assert pl.violations == 8


def test_a_gross_violation_counts_twice_and_a_plausible_interval_resets() -> None:
    pl = fresh()  # drive(..., n=1): a reference and one check
    assert not any(drive(pl, 2.0, rotor_factor=-1.0, n=1))  # one gross violation: 2 of 3
    assert not any(drive(pl, 2.0, n=1))  # plausible: back to 0
    assert not any(drive(pl, 2.0, rotor_factor=0.0, n=1))  # a marginal one (2.0/1.0): 1, then
    assert drive(pl, 2.0, rotor_factor=-1.0, n=1)[1]  # a gross one: 1 + 2 = 3, latched
    assert pl.violations == 3


def test_gross_factor_is_checked() -> None:
    with pytest.raises(ValueError, match=r"rotor_plausibility_gross_factor must be > 1, got 1\.0"):
        EpsSafetyParams(rotor_plausibility_gross_factor=1.0)


def test_gaps_and_mismatched_intervals_are_skipped() -> None:
    pl = fresh()
    pl.on_rotor(20.0)
    assert not pl.on_vehicle(0.0, 0.0, 0.0, 0)
    for _ in range(9):  # one rotor frame short of the interval
        pl.on_rotor(-20.0)
    assert not pl.on_vehicle(0.01, 5.0, 0.0, 1)
    for _ in range(5):
        pl.on_rotor(-20.0)
    pl.gap()  # a lost rotor frame
    for _ in range(5):
        pl.on_rotor(-20.0)
    assert not pl.on_vehicle(0.02, 10.0, 0.0, 1)
    for _ in range(10):
        pl.on_rotor(-20.0)
    assert not pl.on_vehicle(0.5, 15.0, 0.0, 1)  # feed time does not match the counter step
    assert pl.checks == 0


# -- duty limiter ------------------------------------------------------------------------------


def test_duty_limit_in_every_mode_and_step_limit_in_closed_loop() -> None:
    lim = DutyLimiter(DutySafetyParams())
    assert lim.limit(-1.0, closed_loop=False) == -0.8 and lim.duty_limited
    assert lim.limit(0.8, closed_loop=True) == pytest.approx(-0.4) and lim.rate_limited
    assert lim.limit(0.8, closed_loop=True) == pytest.approx(0.0)
    assert lim.limit(0.8, closed_loop=True) == pytest.approx(0.4)
    assert lim.limit(0.4 + 1e-12, closed_loop=True) == pytest.approx(0.4)
    assert not lim.rate_limited and not lim.duty_limited  # rounding is not a violation
    assert lim.limit(0.8, closed_loop=False) == 0.8 and not lim.rate_limited  # open loop: a step
    assert lim.limit(0.0, closed_loop=False) == 0.0  # off at once


def test_doctests() -> None:
    assert doctest.testmod(steer_sil.ecu.safety).failed == 0


@pytest.mark.parametrize(
    "module",
    ["steer_sil.ecu.calibration", "steer_sil.ecu.autosteer_calibration",
     "steer_sil.ecu.controller", "steer_sil.ecu.autosteer", "steer_sil.ecu.valve_control",
     "steer_sil.plant.hydraulics"],
)  # fmt: skip
def test_doctests_of_the_modules_around_the_limits(module: str) -> None:
    import importlib

    result = doctest.testmod(importlib.import_module(module))
    assert result.attempted > 0 and result.failed == 0

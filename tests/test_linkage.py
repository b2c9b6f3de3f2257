"""Tractor steering-linkage kinematics against paper 002 eqs (6)-(10).

The paper prints no numeric table for eqs (6), (7) and (10), so the expected values
below are the printed coefficients evaluated by hand (shown in the comments).
"""

from __future__ import annotations

import math

import pytest

from steer_sil.plant import linkage as lk

# eq (6): theta_a = -0.0005 L^2 - 0.3335 L
EQ6 = [
    (-60.0, 18.21),  # -1.8 + 20.01
    (-40.0, 12.54),  # -0.8 + 13.34
    (-20.0, 6.47),  # -0.2 + 6.67
    (0.0, 0.0),
    (20.0, -6.87),  # -0.2 - 6.67
    (40.0, -14.14),  # -0.8 - 13.34
    (60.0, -21.81),  # -1.8 - 20.01
]
# eq (7): theta_a = -0.3129 L
EQ7 = [
    (-60.0, 18.774),
    (-40.0, 12.516),
    (-20.0, 6.258),
    (0.0, 0.0),
    (20.0, -6.258),
    (40.0, -12.516),
    (60.0, -18.774),
]
# eq (10): L = -43.365 V + 100.605 (sign of the slope restored, see plant/linkage.py)
EQ10 = [
    (0.0, 100.605),
    (1.0, 57.24),
    (2.0, 13.875),
    (2.5, -7.8075),
    (3.0, -29.49),
    (4.0, -72.855),
    (5.0, -116.22),
]


@pytest.mark.parametrize(("L_mm", "theta_deg"), EQ6, ids=[f"L={p[0]:g}" for p in EQ6])
def test_eq6_quadratic_printed_coefficients(L_mm: float, theta_deg: float) -> None:
    assert lk.ackermann_deg(L_mm) == pytest.approx(theta_deg, abs=1e-12)


@pytest.mark.parametrize(("L_mm", "theta_deg"), EQ7, ids=[f"L={p[0]:g}" for p in EQ7])
def test_eq7_linear_printed_coefficient(L_mm: float, theta_deg: float) -> None:
    assert lk.ackermann_linear_deg(L_mm) == pytest.approx(theta_deg, abs=1e-12)


@pytest.mark.parametrize(("V", "L_mm"), EQ10, ids=[f"V={p[0]:g}" for p in EQ10])
def test_eq10_pot_calibration(V: float, L_mm: float) -> None:
    assert lk.pot_to_mm(V) == pytest.approx(L_mm, abs=1e-12)
    assert lk.mm_to_pot(L_mm) == pytest.approx(V, abs=1e-12)


def test_pot_centre_and_field_range_inside_was_signal() -> None:
    # straight ahead at 100.605 / 43.365 = 2.319958 V; +/-19 deg inside 0..6.5 V PotVoltage
    assert lk.mm_to_pot(0.0) == pytest.approx(2.3199584919, abs=1e-9)
    v_left = lk.ackermann_to_pot(lk.ACKERMANN_LIMIT_FIELD_DEG)
    v_right = lk.ackermann_to_pot(-lk.ACKERMANN_LIMIT_FIELD_DEG)
    assert v_left == pytest.approx(3.7705, abs=1e-4)
    assert v_right == pytest.approx(1.1025, abs=1e-4)
    assert 0.0 < v_right < v_left < 6.5


def test_fig3_legend_slope_kept_for_reference() -> None:
    assert lk.LINEAR_SLOPE_DEG_PER_MM == 0.3129
    assert lk.LINEAR_SLOPE_FIG3_DEG_PER_MM == 0.3192


def test_steer_arms_eqs8_9_at_centre_and_in_fig4_envelope() -> None:
    assert lk.steer_arm_right_mm(0.0) == 165.94
    assert lk.steer_arm_left_mm(0.0) == 165.63
    # Fig. 4 axis 120..170 mm; right arm over the whole -150..100 mm abscissa,
    # left arm over the field range (about -65..+55 mm)
    for i in range(-150, 101):
        assert 120.0 <= lk.steer_arm_right_mm(float(i)) <= 170.0
    for i in range(-65, 56):
        assert 120.0 <= lk.steer_arm_left_mm(float(i)) <= 170.0
    # mirror-image bell shapes: right arm peaks at L < 0, left arm at L > 0
    assert lk.steer_arm_right_mm(-25.0) > lk.steer_arm_right_mm(25.0)
    assert lk.steer_arm_left_mm(25.0) > lk.steer_arm_left_mm(-25.0)
    # hand check of eq (8) at L = 50: 8e-11*312500000 + 4e-8*6250000 - 1e-6*125000
    # - 0.0027*2500 - 0.1329*50 + 165.94 = 0.025 + 0.25 - 0.125 - 6.75 - 6.645 + 165.94
    assert lk.steer_arm_right_mm(50.0) == pytest.approx(152.695, abs=1e-9)


@pytest.mark.parametrize("theta_deg", [-30.0, -19.0, -5.0, -1e-9, 0.0, 1e-9, 5.0, 19.0, 30.0])
def test_inverse_round_trip_angle(theta_deg: float) -> None:
    assert lk.ackermann_deg(lk.actuator_mm(theta_deg)) == pytest.approx(theta_deg, abs=1e-12)
    v = lk.ackermann_to_pot(theta_deg)
    assert lk.pot_to_ackermann_deg(v) == pytest.approx(theta_deg, abs=1e-11)


@pytest.mark.parametrize("L_mm", [-120.0, -60.0, -1.0, 0.0, 1.0, 60.0, 100.0])
def test_inverse_round_trip_displacement(L_mm: float) -> None:
    assert lk.actuator_mm(lk.ackermann_deg(L_mm)) == pytest.approx(L_mm, abs=1e-10)
    assert lk.pot_to_mm(lk.mm_to_pot(L_mm)) == pytest.approx(L_mm, abs=1e-12)


def test_inverse_beyond_vertex_raises() -> None:
    with pytest.raises(ValueError, match=r"theta_deg .* 55\.6111 deg .* but got 60\.0"):
        lk.actuator_mm(60.0)


def test_linear_vs_quadratic_inside_40mm() -> None:
    # difference quad - lin = -0.0005 L^2 - 0.0206 L: max |.| = 1.624 deg at L = +40,
    # 0.2122 deg at L = -20.6 on the other side
    diffs = [
        lk.ackermann_deg(L) - lk.ackermann_linear_deg(L)
        for L in (i * 0.1 for i in range(-400, 401))
    ]
    assert max(abs(d) for d in diffs) == pytest.approx(1.624, abs=1e-9)
    assert max(diffs) == pytest.approx(0.0206**2 / (4 * 0.0005), abs=1e-3)
    # relative to the angle, the linear form is within 11.5 % over |L| <= 40 mm
    assert abs(diffs[-1]) / abs(lk.ackermann_deg(40.0)) < 0.115


@pytest.mark.parametrize("L_mm", [-100.0, -40.0, 0.0, 17.3, 40.0, 90.0])
def test_derivative_by_finite_differences(L_mm: float) -> None:
    h = 1e-4
    fd = (lk.ackermann_deg(L_mm + h) - lk.ackermann_deg(L_mm - h)) / (2 * h)
    assert lk.dtheta_dL_deg_per_mm(L_mm) == pytest.approx(fd, rel=1e-8)
    assert lk.dL_dtheta_mm_per_deg(L_mm) * lk.dtheta_dL_deg_per_mm(L_mm) == pytest.approx(1.0)


@pytest.mark.parametrize("L_mm", [-60.0, 0.0, 50.0])
def test_moment_arm_by_virtual_work(L_mm: float) -> None:
    # F dL = M dtheta (dL in m, dtheta in rad)
    force_N = 10_000.0
    h = 1e-3
    dL_m = 2 * h * 1e-3
    dtheta_rad = math.radians(lk.ackermann_deg(L_mm + h) - lk.ackermann_deg(L_mm - h))
    assert lk.steering_moment_Nm(force_N, L_mm) == pytest.approx(
        force_N * dL_m / dtheta_rad, rel=1e-7
    )


def test_moment_arm_at_centre() -> None:
    # (180/pi) / 0.3335 mm/rad = 171.80 mm/rad; extending the right actuator turns right
    assert lk.moment_arm_m_per_rad(0.0) == pytest.approx(-0.171801, abs=1e-6)

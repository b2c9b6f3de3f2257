"""Magic Formula side force, aligning torque and slip relaxation (steer_sil.plant.tyre)."""

from __future__ import annotations

import dataclasses
import doctest
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from steer_sil.plant import tyre as ty
from steer_sil.plant import vehicle as vh

FZF0, FZR0 = vh.TOURAN.static_axle_loads_N
AXLES = [
    pytest.param(vh.TOURAN_FRONT_AXLE_MF, FZF0, 200e3, id="front"),
    pytest.param(vh.TOURAN_REAR_AXLE_MF, FZR0, 257e3, id="rear"),
]
ALPHAS = [1e-4, 0.003, 0.02, 0.07, 0.12, 0.2, 0.5, 1.2]


@pytest.mark.parametrize(("p", "fz", "c_ref"), AXLES)
def test_side_force_and_aligning_torque_are_odd(
    p: ty.MagicFormulaParams, fz: float, c_ref: float
) -> None:
    for a in ALPHAS:
        assert ty.lateral_force(-a, fz, p) == -ty.lateral_force(a, fz, p)
        assert ty.aligning_torque(-a, fz, p) == -ty.aligning_torque(a, fz, p)
        assert ty.lateral_force(a, fz, p) > 0.0  # convention: positive α → leftward F_y
    assert ty.lateral_force(0.0, fz, p) == 0.0
    assert ty.aligning_torque(0.0, fz, p) == 0.0


@pytest.mark.parametrize(("p", "fz", "c_ref"), AXLES)
def test_linear_range_cornering_stiffness_is_the_reference_axle_value(
    p: ty.MagicFormulaParams, fz: float, c_ref: float
) -> None:
    """dF_y/dα at 0 (central difference) = B·C·D = docs/model-reference.md axle value (static load)."""
    h = 1e-6
    slope = (ty.lateral_force(h, fz, p) - ty.lateral_force(-h, fz, p)) / (2.0 * h)
    assert slope == pytest.approx(c_ref, rel=5e-3)
    assert p.B * p.C * p.D_mu * fz == pytest.approx(c_ref, rel=1e-12)
    assert ty.cornering_stiffness(fz, p) == pytest.approx(c_ref, rel=1e-12)
    assert slope == pytest.approx(ty.cornering_stiffness(fz, p), rel=1e-6)


@pytest.mark.parametrize(("p", "fz", "c_ref"), AXLES)
def test_side_force_saturates_at_mu_fz(p: ty.MagicFormulaParams, fz: float, c_ref: float) -> None:
    alpha = np.linspace(0.0, 1.5, 30001)
    fy = np.array([ty.lateral_force(float(a), fz, p) for a in alpha])
    peak = float(fy.max())
    assert peak <= p.D_mu * fz * (1.0 + 1e-12)
    assert peak >= p.D_mu * fz * (1.0 - 1e-6)  # C > 1: the peak D is reached
    i_peak = int(fy.argmax())
    assert 0.06 < alpha[i_peak] < 0.14  # peak slip angle 3.4–8° (passenger-car range)
    assert np.all(np.diff(fy[: i_peak + 1]) > 0.0)
    assert np.all(np.diff(fy[i_peak + 1 :]) <= 0.0)  # beyond the peak: falls off (sliding)
    assert fy[-1] > 0.8 * p.D_mu * fz  # ... but stays high (C = 1.3)


@pytest.mark.parametrize(("p", "fz", "c_ref"), AXLES)
def test_pneumatic_trail_vanishes_beyond_trail_slip(
    p: ty.MagicFormulaParams, fz: float, c_ref: float
) -> None:
    at = p.trail_slip_rad
    assert ty.pneumatic_trail(0.0, p) == p.pneumatic_trail_m
    assert ty.pneumatic_trail(0.5 * at, p) == pytest.approx(0.5 * p.pneumatic_trail_m)
    for a in (at, 1.0001 * at, 1.5 * at, 0.6, 1.2):
        assert ty.pneumatic_trail(a, p) == 0.0
        assert ty.aligning_torque(a, fz, p) == 0.0
        assert ty.aligning_torque(-a, fz, p) == 0.0
    # below α_t the aligning torque opposes the slip (centres the wheel), and its
    # small-slip slope is −t_p0·C_α
    for a in np.linspace(1e-4, 0.999 * at, 50):
        assert ty.aligning_torque(float(a), fz, p) < 0.0
    h = 1e-7
    assert ty.aligning_torque(h, fz, p) / h == pytest.approx(-p.pneumatic_trail_m * c_ref, rel=1e-4)
    # C¹ at α_t: the trail's slope goes to zero there
    assert ty.pneumatic_trail(at * (1.0 - 1e-4), p) < 1e-7 * p.pneumatic_trail_m


def test_brush_model_trail_slip_of_the_preset() -> None:
    p = vh.TOURAN_FRONT_AXLE_MF
    assert p.trail_slip_rad == pytest.approx(math.atan(3.0 * FZF0 / 200e3))
    assert math.degrees(p.trail_slip_rad) == pytest.approx(7.60, abs=0.01)


@pytest.mark.parametrize(("v", "alpha_k"), [(5.0, 0.02), (22.2, 0.02), (22.2, -0.3), (40.0, 0.1)])
def test_relaxation_step_response_has_time_constant_sigma_over_v(v: float, alpha_k: float) -> None:
    p = vh.TOURAN_FRONT_AXLE_MF
    sigma = p.relaxation_length_m
    tau = sigma / v
    v_lat = -v * math.tan(alpha_k)
    assert ty.kinematic_slip_angle(v, v_lat) == pytest.approx(alpha_k, rel=1e-12)
    sol = solve_ivp(
        lambda t, y: [ty.slip_angle_rate(float(y[0]), v, v_lat, p)],
        (0.0, 6.0 * tau),
        [0.0],
        method="RK45",
        rtol=1e-10,
        atol=1e-13,
        dense_output=True,
    )
    assert sol.success
    # the wheel speed |v_w| = v/cos α_k sets the rate of the exact solution
    # tan((α_k − α)/2) = tan(α_k/2) exp(−|v_w| t/σ)
    vw = math.hypot(v, v_lat)
    for t in (0.3 * tau, tau, 3.0 * tau):
        exact = alpha_k - 2.0 * math.atan(math.tan(0.5 * alpha_k) * math.exp(-vw * t / sigma))
        assert float(sol.sol(t)[0]) == pytest.approx(exact, rel=1e-7)
    # for small slip: the first-order lag with τ = σ/v
    if abs(alpha_k) <= 0.02:
        assert float(sol.sol(tau)[0]) == pytest.approx(alpha_k * (1.0 - math.exp(-1.0)), rel=5e-4)
    assert float(sol.sol(6.0 * tau)[0]) == pytest.approx(alpha_k, rel=5e-3)


def test_relaxed_slip_holds_at_standstill_and_is_a_spring_when_pushed() -> None:
    p = vh.TOURAN_FRONT_AXLE_MF
    assert ty.slip_angle_rate(0.03, 0.0, 0.0, p) == 0.0
    assert ty.kinematic_slip_angle(0.0, 0.0) == 0.0
    # a sideways push at rest deflects the tyre: rate −v_lat/σ (no division by v_x)
    assert ty.slip_angle_rate(0.0, 0.0, 0.1, p) == pytest.approx(-0.1 / p.relaxation_length_m)
    # rolling backwards, the relaxed slip still tends to the angle that opposes sliding
    assert ty.slip_angle_rate(0.0, -10.0, 0.5, p) < 0.0
    assert ty.kinematic_slip_angle(-10.0, 0.5) < 0.0


def test_for_cornering_stiffness_and_validation() -> None:
    p = ty.MagicFormulaParams.for_cornering_stiffness(
        9e4, 4e3, C=1.3, D_mu=0.9, E=0.2, pneumatic_trail_m=0.03, relaxation_length_m=0.4
    )
    assert ty.cornering_stiffness(4e3, p) == pytest.approx(9e4, rel=1e-12)
    with pytest.raises(ValueError) as e:
        dataclasses.replace(p, B=-1.0)
    assert str(e.value) == "MagicFormulaParams.B must be in (0, 100] 1/rad, got -1.0"
    with pytest.raises(ValueError) as e:
        dataclasses.replace(p, E=1.5)
    assert str(e.value) == "MagicFormulaParams.E must be in [-10, 1], got 1.5"
    with pytest.raises(ValueError, match="relaxation_length_m must be in"):
        dataclasses.replace(p, relaxation_length_m=0.0)
    with pytest.raises(ValueError, match="trail_slip_rad"):
        dataclasses.replace(p, trail_slip_rad=2.0)
    with pytest.raises(ValueError, match="cornering_stiffness_N_rad"):
        ty.MagicFormulaParams.for_cornering_stiffness(
            -1.0, 4e3, C=1.3, D_mu=0.9, E=0.2, pneumatic_trail_m=0.03, relaxation_length_m=0.4
        )


def test_bore_torque_api_unchanged() -> None:
    p = ty.PASSENGER_CAR_BORE
    assert p.max_torque_Nm == pytest.approx(253.0, abs=1.0)
    assert ty.bore_torque(0.0, 0.0, p) == 0.0
    assert ty.twist_rate(0.0, 1.0, p) == 1.0


def test_doctests() -> None:
    result = doctest.testmod(ty, raise_on_error=False)
    assert result.attempted > 0
    assert result.failed == 0

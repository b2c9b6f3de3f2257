"""Rack load from the road (steer_sil.plant.steering_load), with the vehicle and the tyre."""

from __future__ import annotations

import dataclasses
import doctest
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from steer_sil.plant import steering_load as sl
from steer_sil.plant import tyre as ty
from steer_sil.plant import vehicle as vh
from steer_sil.plant.eps import EpsPlantParams

P = vh.TOURAN
G = sl.PASSENGER_CAR_STEERING
K_SPEED = 3000.0  # N/(m/s): speed-holding P controller


def _resistance(v: float) -> float:
    return 0.5 * P.air_density_kg_m3 * P.drag_area_m2 * v * v + P.rolling_resistance * (
        P.mass_kg * vh.GRAVITY_M_S2
    ) * math.tanh(v / P.creep_speed_m_s)


def _corner(v: float, delta: float) -> tuple[vh.VehicleState, float, float]:
    """Steady corner at speed v: (state, F_x, lateral acceleration)."""
    f0 = _resistance(v)

    def fx(vx: float) -> float:
        return f0 + K_SPEED * (v - vx)

    def f(t: float, y: np.ndarray) -> tuple[float, ...]:
        yl = [float(x) for x in y]
        return vh.derivative(yl, delta, fx(yl[3]), P)

    sol = solve_ivp(f, (0.0, 12.0), list(vh.VehicleState(vx_m_s=v)), rtol=1e-9, atol=1e-10)
    assert sol.success
    s = vh.VehicleState(*(float(x) for x in sol.y[:, -1]))
    d = vh.derivative(s, delta, fx(s.vx_m_s), P)
    return s, fx(s.vx_m_s), d[4] + s.vx_m_s * s.r_rad_s


def _bore_load_N() -> float:
    """Parking rack load of the EPS plant: two fully twisted front wheels."""
    e = EpsPlantParams()
    return e.n_steered_wheels * e.bore.max_torque_Nm / e.steering_arm_m


def test_default_lever_is_the_eps_plant_lever() -> None:
    assert sl.SteeringGeometryParams().steering_arm_m == EpsPlantParams().steering_arm_m
    assert G.steering_arm_m == pytest.approx(15.6 * 7.1e-3)


def test_blend_weight_is_smooth_from_one_to_zero() -> None:
    v = np.linspace(-3.0, 3.0, 6001)
    w = np.array([sl.blend_weight(float(x), G) for x in v])
    assert np.all((w >= 0.0) & (w <= 1.0))
    assert sl.blend_weight(0.0, G) == 1.0
    assert sl.blend_weight(G.blend_speed_m_s, G) == 0.0
    assert sl.blend_weight(-G.blend_speed_m_s, G) == 0.0
    pos = v >= 0.0
    assert np.all(np.diff(w[pos]) <= 0.0)
    # C¹: the finite-difference slope is continuous and zero at both ends
    slope = np.diff(w) / np.diff(v)
    assert float(np.max(np.abs(slope))) <= 1.5 / G.blend_speed_m_s + 1e-9
    assert float(np.max(np.abs(np.diff(slope)))) < 2e-2
    h = 1e-7
    assert (1.0 - sl.blend_weight(h, G)) / h < 1e-5
    assert sl.blend_weight(G.blend_speed_m_s - h, G) / h < 1e-5


@pytest.mark.parametrize("f_rolling", [1800.0, -600.0, 0.0], ids=["turn", "counter", "straight"])
def test_load_is_continuous_across_standstill_and_exact_at_the_ends(f_rolling: float) -> None:
    f_bore = _bore_load_N()
    dv = 1e-3
    v = np.arange(-3.0, 3.0 + dv / 2, dv)
    load = np.array([sl.rack_load(float(x), f_bore, f_rolling, G) for x in v])
    bound = 1.5 / G.blend_speed_m_s * abs(f_bore - f_rolling) * dv
    assert float(np.max(np.abs(np.diff(load)))) <= bound * (1.0 + 1e-9) + 1e-9
    assert sl.rack_load(0.0, f_bore, f_rolling, G) == f_bore
    assert sl.rack_load(-0.0, f_bore, f_rolling, G) == f_bore
    for vv in (G.blend_speed_m_s, 2.0, 22.2, -5.0):
        assert sl.rack_load(vv, f_bore, f_rolling, G) == f_rolling


def test_load_is_continuous_when_the_car_drives_off_with_the_wheels_steered() -> None:
    """Vehicle + tyre + blend: drive off from rest at δ = 5°; the load never jumps."""
    delta = math.radians(5.0)
    f_bore = _bore_load_N()
    s = vh.VehicleState()
    dt = 1e-3
    loads, speeds = [], []
    for _ in range(4000):
        fy, mz, fz = vh.front_axle_forces(s, delta, P, fx_N=2000.0)
        f_roll = sl.rolling_rack_force(fy, mz, fz, delta, G)
        loads.append(sl.rack_load(s.vx_m_s, f_bore, f_roll, G))
        speeds.append(s.vx_m_s)
        s = vh.step(s, delta, 2000.0, dt, P)
    load = np.array(loads)
    assert load[0] == f_bore
    assert speeds[-1] > G.blend_speed_m_s
    assert float(np.max(np.abs(np.diff(load)))) < 0.01 * f_bore  # per 1 ms tick
    assert 0.0 < load[-1] < f_bore


def test_centring_force_in_a_steady_left_turn() -> None:
    delta = math.radians(2.0)
    s, fx, a_y = _corner(20.0, delta)
    assert s.r_rad_s > 0.0 and a_y > 0.0  # a left turn
    fy, mz, fz = vh.front_axle_forces(s, delta, P, fx_N=fx)
    assert fy > 0.0 and mz < 0.0
    m_kp = sl.kingpin_moment(fy, mz, fz, delta, G)
    assert m_kp < 0.0  # turns the wheels back to the right
    f_rack = sl.rolling_rack_force(fy, mz, fz, delta, G)
    assert f_rack > 0.0  # opposes positive (leftward) rack travel
    assert f_rack == pytest.approx(-m_kp / G.steering_arm_m, rel=1e-12)
    # mirror: a right turn gives the opposite force
    s_r, fx_r, _ = _corner(20.0, -delta)
    fy_r, mz_r, fz_r = vh.front_axle_forces(s_r, -delta, P, fx_N=fx_r)
    assert sl.rolling_rack_force(fy_r, mz_r, fz_r, -delta, G) == pytest.approx(-f_rack, rel=1e-7)


def test_rack_force_at_80_kph_and_04g_is_of_the_order_of_2_kN() -> None:
    """80 km/h, 0.4 g: δ ≈ 1.61°, α_f ≈ 1.07°, F_yf ≈ 3.55 kN, rack force ≈ 1.72 kN."""
    v = 80.0 / 3.6
    target = 0.4 * vh.GRAVITY_M_S2
    gain = v * vh.steady_state_yaw_gain(v, P)  # a_y/δ, linear
    delta = target / gain
    for _ in range(3):  # secant-free fixed point on the (nearly linear) a_y(δ)
        s, fx, a_y = _corner(v, delta)
        delta *= target / a_y
    s, fx, a_y = _corner(v, delta)
    assert a_y == pytest.approx(target, rel=1e-3)
    fy, mz, fz = vh.front_axle_forces(s, delta, P, fx_N=fx)
    f_rack = sl.rolling_rack_force(fy, mz, fz, delta, G)
    assert 1000.0 <= f_rack <= 3000.0
    assert f_rack == pytest.approx(1.72e3, rel=0.02)
    assert fy == pytest.approx(3.55e3, rel=0.01)
    assert math.degrees(delta) == pytest.approx(1.61, abs=0.02)
    # share of the caster trail: t_c / (t_p + t_c) with t_p ≈ t_p0 at ≈ 1° slip
    caster = G.caster_trail_m * fy / G.steering_arm_m
    assert 0.4 < caster / f_rack < 0.5
    # the kingpin lift is a small correction
    lift = fz * G.scrub_radius_m * math.sin(G.kingpin_inclination_rad) * math.sin(delta)
    assert lift / G.steering_arm_m < 0.01 * f_rack


def test_kingpin_moment_terms() -> None:
    fy, mz, fz, delta = 3000.0, -90.0, 8900.0, 0.05
    m = sl.kingpin_moment(fy, mz, fz, delta, G)
    lift = fz * G.scrub_radius_m * math.sin(G.kingpin_inclination_rad) * math.sin(delta)
    assert m == pytest.approx(mz - G.caster_trail_m * fy - lift, rel=1e-12)
    assert sl.rolling_rack_force(fy, mz, fz, delta, G) == pytest.approx(-m / G.steering_arm_m)
    # lift torque alone centres the wheels both ways
    assert sl.rolling_rack_force(0.0, 0.0, fz, delta, G) > 0.0
    assert sl.rolling_rack_force(0.0, 0.0, fz, -delta, G) < 0.0
    # aligning torque from the tyre model is included as given
    mz_t = ty.aligning_torque(0.01, fz, P.front_tyre)
    assert mz_t < 0.0


def test_geometry_validation() -> None:
    with pytest.raises(ValueError) as e:
        dataclasses.replace(G, blend_speed_m_s=0.0)
    assert str(e.value) == (
        "SteeringGeometryParams.blend_speed_m_s must be in (0, 20] m/s, got 0.0"
    )
    with pytest.raises(ValueError, match=r"steering_arm_m must be in \[0.01, 1\] m"):
        dataclasses.replace(G, steering_arm_m=2.0)
    with pytest.raises(ValueError, match="caster_trail_m"):
        dataclasses.replace(G, caster_trail_m=math.nan)
    g2 = dataclasses.replace(G, scrub_radius_m=0.0)
    assert sl.rolling_rack_force(0.0, 0.0, 8900.0, 0.1, g2) == 0.0


def test_doctests() -> None:
    result = doctest.testmod(sl, raise_on_error=False)
    assert result.attempted > 0
    assert result.failed == 0

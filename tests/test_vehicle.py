"""Nonlinear single-track vehicle (steer_sil.plant.vehicle) against the linear theory and solve_ivp."""

from __future__ import annotations

import dataclasses
import doctest
import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from steer_sil.plant import tyre as ty
from steer_sil.plant import vehicle as vh

P = vh.TOURAN
K_SPEED = 3000.0  # N/(m/s): speed-holding P controller (paper 000 eq. 6, as a force)


def _resistance(v: float, p: vh.VehicleParams) -> float:
    return 0.5 * p.air_density_kg_m3 * p.drag_area_m2 * v * v + p.rolling_resistance * (
        p.mass_kg * vh.GRAVITY_M_S2
    ) * math.tanh(v / p.creep_speed_m_s)


def _speed_controller(v_set: float, p: vh.VehicleParams) -> Callable[[float], float]:
    """F_x = resistance(v_set) + k (v_set − v_x): holds v_x close to v_set."""
    f0 = _resistance(v_set, p)
    return lambda vx: f0 + K_SPEED * (v_set - vx)


def _integrate(
    s0: Sequence[float],
    delta: float,
    fx: Callable[[float], float],
    t_end: float,
    p: vh.VehicleParams = P,
    t_eval: np.ndarray | None = None,
) -> object:
    def f(t: float, y: np.ndarray) -> tuple[float, ...]:
        yl = [float(v) for v in y]
        return vh.derivative(yl, delta, fx(yl[3]), p)

    sol = solve_ivp(
        f, (0.0, t_end), list(s0), method="RK45", rtol=1e-9, atol=1e-10, t_eval=t_eval
    )
    assert sol.success, sol.message
    return sol


def _steady_state(v: float, delta: float, p: vh.VehicleParams = P) -> vh.VehicleState:
    sol = _integrate(vh.VehicleState(vx_m_s=v), delta, _speed_controller(v, p), 12.0, p)
    return vh.VehicleState(*(float(x) for x in sol.y[:, -1]))  # type: ignore[attr-defined]


@pytest.mark.parametrize("v", [10.0, 20.0, 30.0], ids=["10mps", "20mps", "30mps"])
def test_steady_state_yaw_rate_gain_matches_linear_theory(v: float) -> None:
    delta = math.radians(0.5)
    s = _steady_state(v, delta)
    d = vh.derivative(s, delta, _speed_controller(v, P)(s.vx_m_s), P)
    assert max(abs(x) for x in d[3:]) < 1e-6  # steady state reached
    gain = s.r_rad_s / delta
    expected = vh.steady_state_yaw_gain(s.vx_m_s, P)
    assert gain == pytest.approx(expected, rel=0.02)
    assert gain == pytest.approx(expected, rel=0.005)  # in fact within 0.5 % at 0.5°
    # the relaxed slips equal the kinematic ones in steady state
    af_kin = delta - math.atan((s.vy_m_s + P.cg_to_front_axle_m * s.r_rad_s) / s.vx_m_s)
    ar_kin = -math.atan((s.vy_m_s - P.cg_to_rear_axle_m * s.r_rad_s) / s.vx_m_s)
    assert s.alpha_f_rad == pytest.approx(af_kin, rel=1e-5)
    assert s.alpha_r_rad == pytest.approx(ar_kin, rel=1e-5)


def test_understeer_gradient_and_gain_figures() -> None:
    k = vh.understeer_gradient(P)
    L, a, b, m = P.wheelbase_m, P.cg_to_front_axle_m, P.cg_to_rear_axle_m, P.mass_kg
    assert k == pytest.approx(m * (b / 200e3 - a / 257e3) / L**2, rel=1e-9)
    assert k == pytest.approx(6.155e-4, rel=1e-3)  # understeer; v_char = 1/√K ≈ 40.3 m/s
    assert vh.steady_state_yaw_gain(22.2, P) == pytest.approx(6.360, abs=1e-3)
    # with C_α ∝ F_z (D = μ F_z) K = (1/(B_f C_f μ_f) − 1/(B_r C_r μ_r))/(g L): a CG
    # shift alone does not change it; a rear axle with less stiffness per load does
    rear_cg = dataclasses.replace(P, cg_to_front_axle_m=0.55 * L)
    assert vh.understeer_gradient(rear_cg) == pytest.approx(k, rel=1e-9)
    f, r = P.front_tyre, P.rear_tyre
    k_per_load = (1.0 / (f.B * f.C * f.D_mu) - 1.0 / (r.B * r.C * r.D_mu)) / (vh.GRAVITY_M_S2 * L)
    assert k == pytest.approx(k_per_load, rel=1e-9)
    soft_rear = dataclasses.replace(P, rear_tyre=dataclasses.replace(r, B=0.8 * f.B))
    assert vh.understeer_gradient(soft_rear) < 0.0  # anti test: oversteer


def test_response_to_plus_and_minus_steer_is_symmetric() -> None:
    t = np.linspace(0.0, 3.0, 31)
    delta = math.radians(2.0)
    ctrl = _speed_controller(20.0, P)
    s0 = vh.VehicleState(vx_m_s=20.0)
    left = _integrate(s0, delta, ctrl, 3.0, t_eval=t).y  # type: ignore[attr-defined]
    right = _integrate(s0, -delta, ctrl, 3.0, t_eval=t).y  # type: ignore[attr-defined]
    even = [0, 3]  # x, v_x
    odd = [1, 2, 4, 5, 6, 7]  # y, ψ, v_y, r, α_f, α_r
    np.testing.assert_allclose(left[even], right[even], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(left[odd], -right[odd], rtol=1e-7, atol=1e-9)
    assert left[5, -1] > 0.0  # positive δ turns left
    assert left[1, -1] > 0.0


def test_standstill_stays_at_rest() -> None:
    s: Sequence[float] = vh.VehicleState()
    for delta in (0.0, math.radians(30.0), -0.5):
        assert vh.derivative(s, delta, 0.0, P) == (0.0,) * 8
    for _ in range(5000):  # 5 s of 1 ms RK4 ticks with the wheels steered
        s = vh.step(s, math.radians(20.0), 0.0, 1e-3, P)
    assert tuple(s) == (0.0,) * 8


def test_starts_from_rest_and_rk4_tick_matches_solve_ivp() -> None:
    """Drive off from v = 0 with the wheels steered; 1 ms RK4 vs the RK45 reference.

    The input is held (no state feedback) so both integrate the same ODE; the
    RK4 tick's error is then that of the method, not of a zero-order hold.
    """
    delta = math.radians(3.0)

    def fx(vx: float) -> float:
        return 1500.0  # net ≈ 0.08 g: ≈ 6.3 m/s after 8 s

    t_end = 8.0
    ref = _integrate(vh.VehicleState(), delta, fx, t_end, t_eval=np.array([1.0, t_end]))
    s: Sequence[float] = vh.VehicleState()
    states = {}
    for i in range(1, round(t_end / 1e-3) + 1):
        s = vh.step(s, delta, fx(s[3]), 1e-3, P)
        if i in (1000, 8000):
            states[i] = np.array(s)
    y = ref.y  # type: ignore[attr-defined]
    for j, i in enumerate((1000, 8000)):
        np.testing.assert_allclose(states[i], y[:, j], rtol=1e-5, atol=1e-6)
    final = vh.VehicleState(*states[8000])
    assert 6.0 < final.vx_m_s < 6.6
    assert final.r_rad_s > 0.0
    assert all(math.isfinite(x) for x in final)


def test_lateral_acceleration_for_a_1deg_step_at_80_kph() -> None:
    """1° front steer step at 80 km/h: a_y ≈ 2.47 m/s² (0.25 g) steady, modest overshoot."""
    v = 80.0 / 3.6
    delta = math.radians(1.0)
    ctrl = _speed_controller(v, P)
    t = np.linspace(0.0, 5.0, 501)
    y = _integrate(vh.VehicleState(vx_m_s=v), delta, ctrl, 5.0, t_eval=t).y  # type: ignore[attr-defined]
    a_y = np.empty(t.size)
    for i in range(t.size):
        s = [float(x) for x in y[:, i]]
        d = vh.derivative(s, delta, ctrl(s[3]), P)
        a_y[i] = d[4] + s[3] * s[5]
    steady = float(a_y[-1])
    linear = v * v * delta / (P.wheelbase_m * (1.0 + vh.understeer_gradient(P) * v * v))
    assert linear == pytest.approx(2.47, abs=0.01)
    assert steady == pytest.approx(linear, rel=0.02)
    assert 0.2 * 9.81 < steady < 0.3 * 9.81
    assert float(a_y.max()) < 1.1 * steady  # well-damped (understeering car at 0.55 v_char)
    t90 = float(t[np.argmax(a_y >= 0.9 * steady)])
    assert 0.1 < t90 < 0.6  # s


def test_front_axle_forces_are_those_of_the_derivative() -> None:
    s = vh.VehicleState(0.0, 0.0, 0.3, 20.0, -0.2, 0.15, 0.012, 0.006)
    delta, fx = 0.03, 800.0
    fy, mz, fz = vh.front_axle_forces(s, delta, P, fx_N=fx)
    fzf, fzr = vh.axle_loads(s.vx_m_s, fx, P)
    assert fz == fzf
    assert fzf + fzr == pytest.approx(P.mass_kg * vh.GRAVITY_M_S2)
    assert fzf < P.static_axle_loads_N[0]  # accelerating: load moves to the rear
    assert fy == ty.lateral_force(s.alpha_f_rad, fzf, P.front_tyre)
    assert mz == pytest.approx(ty.aligning_torque(s.alpha_f_rad, fzf, P.front_tyre), rel=1e-15)
    fyr = ty.lateral_force(s.alpha_r_rad, fzr, P.rear_tyre)
    # composed (slow) right-hand side, written from the module functions
    fxf = P.front_drive_share * fx
    cd, sd = math.cos(delta), math.sin(delta)
    f_res = _resistance(s.vx_m_s, P)
    a, b = P.cg_to_front_axle_m, P.cg_to_rear_axle_m
    vfy = s.vy_m_s + a * s.r_rad_s
    expected = (
        s.vx_m_s * math.cos(s.psi_rad) - s.vy_m_s * math.sin(s.psi_rad),
        s.vx_m_s * math.sin(s.psi_rad) + s.vy_m_s * math.cos(s.psi_rad),
        s.r_rad_s,
        (fxf * cd - fy * sd + fx - fxf - f_res) / P.mass_kg + s.vy_m_s * s.r_rad_s,
        (fxf * sd + fy * cd + fyr) / P.mass_kg - s.vx_m_s * s.r_rad_s,
        (a * (fxf * sd + fy * cd) - b * fyr) / P.yaw_inertia_kgm2,
        ty.slip_angle_rate(
            s.alpha_f_rad, s.vx_m_s * cd + vfy * sd, vfy * cd - s.vx_m_s * sd, P.front_tyre
        ),
        ty.slip_angle_rate(s.alpha_r_rad, s.vx_m_s, s.vy_m_s - b * s.r_rad_s, P.rear_tyre),
    )
    assert vh.derivative(s, delta, fx, P) == pytest.approx(expected, rel=1e-12, abs=1e-12)
    # braking uses the brake share
    d_brake = vh.derivative(s, 0.0, -1000.0, P)
    assert d_brake[3] < 0.0


def test_params_validation_and_replace() -> None:
    with pytest.raises(ValueError) as e:
        dataclasses.replace(P, cg_to_front_axle_m=3.0)
    assert str(e.value) == (
        "VehicleParams.cg_to_front_axle_m must be in (0, wheelbase_m = 2.678) m, got 3.0"
    )
    with pytest.raises(ValueError) as e:
        dataclasses.replace(P, mass_kg=-5.0)
    assert str(e.value) == "VehicleParams.mass_kg must be in (100, 50000] kg, got -5.0"
    with pytest.raises(ValueError, match="front_drive_share"):
        dataclasses.replace(P, front_drive_share=1.5)
    heavy = dataclasses.replace(P, mass_kg=2000.0)
    assert heavy.static_axle_loads_N[0] == pytest.approx(2000.0 * vh.GRAVITY_M_S2 * 0.55)
    assert heavy == dataclasses.replace(P, mass_kg=2000.0)
    assert vh.TOURAN == vh.VehicleParams()
    assert P.wheel_radius_m == pytest.approx(0.31)


def test_doctests() -> None:
    result = doctest.testmod(vh, raise_on_error=False)
    assert result.attempted > 0
    assert result.failed == 0


def test_range_check_doctests() -> None:
    import doctest

    import steer_sil.plant.checks

    assert doctest.testmod(steer_sil.plant.checks).failed == 0

"""Nonlinear E/H tractor plant (paper 002) vs its Fig. 7 linear model, and its physics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from steer_sil.plant import hydraulics as hy
from steer_sil.plant import linkage as lk
from steer_sil.plant import tractor as tr
from steer_sil.plant.tractor import MAGNUM_8920, TractorPlant, TractorPlantParams, WheelLoadSpec

DT = 1e-3
T_REST = 1.0  # s of rest before the step (the paper's Figs 8-11 step at t = 1 s)
T_STEP = 0.6  # s after the step (Figs 8-11 show 1.0..1.6 s; ±15..19 deg reached)


def _duties(u_V: float) -> tuple[float, float]:
    """Contract mapping: u > 0 → coil B (left), duty = |u|/10 V."""
    d = abs(u_V) / 10.0
    return (0.0, d) if u_V > 0 else (d, 0.0)


def _step_record(plant: TractorPlant, u_V: float) -> np.ndarray:
    """Ackermann rate (deg/s) over T_STEP after a step applied at T_REST."""
    n_rest, n_step = round(T_REST / DT), round(T_STEP / DT)
    plant.apply_command(0.0, 0.0, True)
    for _ in range(n_rest):
        plant.step()
    plant.apply_command(*_duties(u_V), True)
    out = np.empty(n_step)
    for k in range(n_step):
        plant.step()
        out[k] = plant.truth().ackermann_rate_deg_s
    return out


@pytest.fixture(scope="module")
def steps() -> dict[float, tuple[np.ndarray, np.ndarray]]:
    res = {}
    for u in (4.0, 5.0, -4.0, -5.0):
        nl = _step_record(TractorPlant(MAGNUM_8920, model="nonlinear"), u)
        lin = _step_record(TractorPlant(MAGNUM_8920, model="linear"), u)
        res[u] = (nl, lin)
    return res


@pytest.mark.parametrize("u", [4.0, 5.0, -4.0, -5.0], ids=["left4V", "left5V", "right4V", "right5V"])
def test_step_response_matches_linear_model(
    steps: dict[float, tuple[np.ndarray, np.ndarray]], u: float
) -> None:
    nl, lin = steps[u]
    steady_lin = MAGNUM_8920.linear.steady_rate_deg_s(u)  # same 0.5 V dead zone
    rms = math.sqrt(float(np.mean((nl - lin) ** 2))) / abs(steady_lin)
    tail = slice(-100, None)
    steady_err = (float(np.mean(nl[tail])) - float(np.mean(lin[tail]))) / abs(float(np.mean(lin[tail])))
    assert rms < 0.10, f"RMS error {rms:.2%} of the steady rate"
    assert abs(steady_err) < 0.05, f"steady-rate error {steady_err:+.2%}"
    # tighter regression figures of the tuned preset (achieved ≈ 1.5..5.3 % / ≤ 1.5 %)
    assert rms < 0.065
    assert abs(steady_err) < 0.02
    # rest before the step: nothing moves
    assert abs(nl[0]) < 0.5


def test_asymmetry_left_over_right(steps: dict[float, tuple[np.ndarray, np.ndarray]]) -> None:
    for mag in (4.0, 5.0):
        left = float(np.mean(steps[mag][0][-100:]))
        right = -float(np.mean(steps[-mag][0][-100:]))
        assert left / right == pytest.approx(1.18, abs=0.03)


def _run(plant: TractorPlant, u_V: float, t_s: float) -> None:
    plant.apply_command(*_duties(u_V), True)
    for _ in range(round(t_s / DT)):
        plant.step()


def test_dead_zone_of_the_spool_overlap() -> None:
    v = MAGNUM_8920.hydraulics.valve
    u_dead = 10.0 * v.x_overlap_m / v.steady_spool_m(1.0)  # overlap-equivalent voltage
    assert u_dead == pytest.approx(MAGNUM_8920.linear.deadband_V, rel=1e-9)
    below = TractorPlant()
    _run(below, 0.8 * u_dead, 1.5)
    assert abs(below.ackermann_deg) < 0.02  # leakage creep only
    above = TractorPlant()
    _run(above, u_dead + 0.2, 1.5)
    rate = above.truth().ackermann_rate_deg_s
    expected = MAGNUM_8920.linear.steady_rate_deg_s(u_dead + 0.2)  # 1.85 deg/s
    assert 0.0 < rate < 5.0
    assert rate == pytest.approx(expected, rel=0.3)


def test_load_slows_the_response_at_standstill() -> None:
    free = TractorPlant()
    _run(free, 5.0, 0.6)
    loaded = TractorPlant(load=WheelLoadSpec(kind="field"))
    _run(loaded, 5.0, 0.6)
    rolling = TractorPlant(load=WheelLoadSpec(kind="field"), ground_speed_kph=10.0)
    _run(rolling, 5.0, 0.6)
    half = TractorPlant(load=WheelLoadSpec(kind="field", scale=0.5))
    _run(half, 5.0, 0.6)
    a_free, a_load = free.ackermann_deg, loaded.ackermann_deg
    assert a_load < 0.9 * a_free
    assert a_load < half.ackermann_deg < a_free  # anti test: the scale changes the result
    assert a_load < rolling.ackermann_deg  # the scrub moment falls with ground speed
    assert loaded.truth().p_b_bar > free.truth().p_b_bar + 10.0


def test_potentiometer_volts_follow_eq_10() -> None:
    plant = TractorPlant()
    for theta in (-15.0, -5.0, 0.0, 7.0, 19.0):
        plant.reset(theta)
        expected = lk.mm_to_pot(lk.actuator_mm(theta))
        assert plant.sensors().pot_voltage_V == pytest.approx(expected, abs=1e-12)
        assert lk.pot_to_ackermann_deg(plant.sensors().pot_voltage_V) == pytest.approx(theta)
    plant.reset(0.0)
    assert plant.sensors().pot_voltage_V == pytest.approx(2.32, abs=1e-3)
    plant.reset(38.0)  # beyond the sensor's 5 V end
    assert plant.sensors().pot_voltage_V == 5.0


def test_safe_state_centres_the_spool_and_holds_under_load() -> None:
    # standstill: tyre scrub plus a constant 2 kN·m pushing the wheels to the right
    load = WheelLoadSpec(kind="field", constant_Nm=2000.0)
    plant = TractorPlant(load=load)
    _run(plant, 5.0, 0.4)
    plant.apply_command(0.7, 0.3, False)  # disabled: both coils off whatever the duties
    for _ in range(300):
        plant.step()
    truth = plant.truth()
    assert truth.duty_a == truth.duty_b == 0.0
    assert abs(truth.spool_mm) < MAGNUM_8920.hydraulics.valve.x_overlap_m * 1e3
    for _ in range(700):
        plant.step()
    held = plant.ackermann_deg
    for _ in range(2000):
        plant.step()
    drift = plant.ackermann_deg - held
    # land leakage only: ≈ -0.003 deg/s (−0.006 deg over the 2 s); bound 0.01 deg/s
    assert abs(drift) < 0.02
    assert abs(plant.truth().ackermann_rate_deg_s) < 0.01
    assert 0.0 < plant.truth().p_a_bar < 140.0 and 0.0 < plant.truth().p_b_bar < 140.0


def test_fixed_step_integrator_matches_radau() -> None:
    params = dataclasses.replace(
        MAGNUM_8920,
        hydraulics=dataclasses.replace(MAGNUM_8920.hydraulics, dead_time_s=0.0),
    )
    plant = TractorPlant(params)
    u = (0.4, 0.0, 0.0)  # -4 V: right turn to ≈ -25 deg in the 1 s
    plant.apply_command(u[0], u[1], True)
    n = 1000
    rk = np.empty((n + 1, tr.N_STATES))
    rk[0] = plant.x
    for k in range(n):
        plant.step()
        rk[k + 1] = plant.x
    t_eval = np.arange(n + 1) * DT

    def f(t: float, y: np.ndarray) -> list[float]:
        return tr.rhs(t, [float(v) for v in y], u, params)

    sol = solve_ivp(
        f, (0.0, n * DT), tr.rest_state(params), method="Radau", t_eval=t_eval,
        rtol=1e-7, atol=[1e-9, 1e-9, 1e-10, 1e-8, 1e-1, 1e-1, 1e-10, 1e-9],
    )
    assert sol.success
    w_ref = sol.y[tr.IDX.w] * 180.0 / math.pi
    w_rk = rk[:, tr.IDX.w] * 180.0 / math.pi
    steady = abs(float(np.mean(w_ref[-100:])))
    assert math.sqrt(float(np.mean((w_rk - w_ref) ** 2))) < 0.01 * steady
    for i in (tr.IDX.p_a, tr.IDX.p_b, tr.IDX.x):
        ref = sol.y[i]
        err = math.sqrt(float(np.mean((rk[:, i] - ref) ** 2)))
        assert err < 0.01 * float(np.max(np.abs(ref)))


def test_readable_hydraulic_rhs_equals_the_inlined_one() -> None:
    rng = np.random.default_rng(7)
    p = MAGNUM_8920
    hp = p.hydraulics
    for _ in range(50):
        x = [
            rng.uniform(0, 2), rng.uniform(0, 2), rng.uniform(-4.5e-3, 4.5e-3),
            rng.uniform(-0.05, 0.05), rng.uniform(5e5, 1.3e7), rng.uniform(5e5, 1.3e7),
            math.radians(rng.uniform(-30, 30)), rng.uniform(-1, 1),
        ]
        u = (rng.uniform(0, 1), rng.uniform(0, 1), 0.0)
        full = tr.rhs(0.0, x, u, p)
        e_r, e_l, a_r, a_l = tr._kin(math.degrees(x[6]))
        s_dot = (a_r + a_l) * x[7]
        dh, force = hy.hydraulic_rhs(tuple(x[:6]), u[0], u[1], e_r + e_l, s_dot, hp)
        assert full[:6] == pytest.approx(dh, rel=1e-12, abs=1e-12)
        m_p = 0.5 * force * (a_r + a_l)
        fric = hp.cylinder.F_coulomb_N * (
            math.tanh(a_r * x[7] / hp.cylinder.v_coulomb_m_s) * a_r
            + math.tanh(a_l * x[7] / hp.cylinder.v_coulomb_m_s) * a_l
        )
        dw = (m_p - fric - p.C_eq_Nms * x[7]) / p.J_eq_kgm2
        assert full[7] == pytest.approx(dw, rel=1e-9, abs=1e-9)


def test_linear_option_keeps_the_truth_columns() -> None:
    plant = TractorPlant(model="linear")
    _run(plant, 5.0, 0.5)
    truth = plant.truth()
    assert truth._fields[0] == "t_s"
    assert math.isnan(truth.spool_mm) and math.isnan(truth.p_a_bar)
    assert truth.input_voltage_V == pytest.approx(5.0)
    assert truth.ackermann_deg == pytest.approx(plant.ackermann_deg)
    assert truth.ackermann_rate_deg_s > 30.0


def test_parameter_validation_names_field_and_value() -> None:
    with pytest.raises(ValueError, match=r"WheelLoadSpec.kind must be 'none' or 'field', got 'mud'"):
        WheelLoadSpec(kind="mud")
    with pytest.raises(ValueError, match=r"TractorPlantParams.J_eq_kgm2 must be a finite value > 0, got -1.0"):
        TractorPlantParams(J_eq_kgm2=-1.0)
    with pytest.raises(ValueError, match=r"CylinderParams.rod_m must be < bore_m = 0.05 m, got 0.06"):
        dataclasses.replace(hy.MAGNUM_8920_HYDRAULICS.cylinder, rod_m=0.06)
    with pytest.raises(ValueError, match=r"TractorPlant.model must be 'nonlinear' or 'linear'"):
        TractorPlant(model="cubic")


def test_valve_preset_realises_the_fig7_valve_mode() -> None:
    v = hy.MAGNUM_8920_HYDRAULICS.valve
    assert v.natural_frequency_rad_s == pytest.approx(50.0)
    assert v.damping_ratio == pytest.approx(0.7)
    assert v.steady_spool_m(1.0) == pytest.approx(v.x_full_m)
    assert hy.orifice_area_m2(v.x_overlap_m, v) == 0.0

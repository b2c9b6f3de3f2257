"""Electric-bus steering plant (paper 001): equations, resistance law, machine, closed loop."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import dblquad, solve_ivp
from scipy.linalg import eigh
from scipy.optimize import brentq

from steer_sil.harness.systems.ebus.analysis import AssistLaw, headline_table, turn_in_place
from steer_sil.plant import ebus, steering_axle
from steer_sil.plant import induction_machine as im
from steer_sil.plant import inverter as inv
from steer_sil.plant.eps import EpsCommand, InverterState

D = ebus.E19101.drive
J4 = ebus.E19101.machine.J_kgm2


# -- equations of motion ---------------------------------------------------------------------


def _lagrange_accelerations(
    q: np.ndarray, qd: np.ndarray, Q: np.ndarray, d: ebus.EbusDriveParams, J4_kgm2: float
) -> np.ndarray:
    """Eq. (1) applied to the energy expressions (2)-(4), differentiated numerically.

    Written independently of steer_sil.plant.ebus: T is diagonal, so d/dt ∂T/∂q̇ = J q̈ and
    ∂T/∂q = 0; ∂Π/∂q and ∂Φ/∂q̇ by central differences (exact for quadratics up
    to rounding).
    """
    ir = d.i_r

    def Pi(q: np.ndarray) -> float:  # eq. 3, i_p → i_r
        return 0.5 * float(d.c1_Nm_rad * (q[0] - q[1]) ** 2 + d.c2_Nm_rad * (q[1] - q[2]) ** 2
                      + d.c3_Nm_rad * (q[3] - q[1] * ir) ** 2)

    def Phi(qd: np.ndarray) -> float:  # eq. 4
        return 0.5 * float(d.beta1_Nms * (qd[0] - qd[1]) ** 2 + d.beta2_Nms * (qd[1] - qd[2]) ** 2
                      + d.beta3_Nms * (qd[3] - qd[1] * ir) ** 2)

    def grad(f, x: np.ndarray, h: float) -> np.ndarray:  # type: ignore[no-untyped-def]
        g = np.empty(4)
        for i in range(4):
            e = np.zeros(4)
            e[i] = h
            g[i] = (f(x + e) - f(x - e)) / (2.0 * h)
        return g

    J = np.array([d.J1_kgm2, d.J2_kgm2, d.J3_kgm2, J4_kgm2])
    acc: np.ndarray = (Q - grad(Pi, q, 1e-4) - grad(Phi, qd, 1e-4)) / J
    return acc


@pytest.mark.parametrize("gear", sorted(ebus.GEARS), ids=sorted(ebus.GEARS))
def test_equations_of_motion_match_a_direct_lagrange_derivation(gear: str) -> None:
    d = ebus.E19101.with_gear(gear).drive
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.normal(0.0, 0.05, 4) * np.array([1.0, 1.0, 1.0, d.i_r])
        qd = rng.normal(0.0, 1.0, 4)
        T_k, T_O, T_e = rng.normal(0.0, [20.0, 2000.0, 200.0])
        got = ebus.mechanics_rhs(np.column_stack([q, qd]).ravel().tolist(), T_k, T_O, T_e, d, J4)
        want = _lagrange_accelerations(q, qd, np.array([T_k, 0.0, -T_O, T_e]), d, J4)
        assert got[0::2] == pytest.approx(qd.tolist(), rel=1e-12)
        assert np.array(got[1::2]) == pytest.approx(want, rel=1e-6, abs=1e-6)


def test_printed_eq5_line3_differs_from_the_lagrange_result() -> None:
    """Anti-test: the printed line 3 (c3, β3 on the J2–J3 link) is not eq. (1) of (2)–(4)."""
    x = [0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
    good = ebus.mechanics_rhs(x, 0.0, 0.0, 0.0, D, J4)[5]
    printed = D.c3_Nm_rad * (0.02 - 0.0) / D.J3_kgm2
    assert good == pytest.approx(D.c2_Nm_rad * 0.02 / D.J3_kgm2)
    assert abs(printed - good) > 0.5 * abs(good)


def _undamped() -> ebus.EbusDriveParams:
    return replace(D, beta1_Nms=0.0, beta2_Nms=0.0, beta3_Nms=0.0)


def _x0() -> list[float]:
    # twisted springs and moving masses: all modes excited
    return [0.05, 0.3, 0.0, -0.2, -0.04, 0.1, 0.3, 2.0]


def test_energy_is_conserved_without_damping_and_forces() -> None:
    """solve_ivp (DOP853, rtol 1e-12): relative drift < 1e-6 over 5 s (≈ 2150 periods of
    the fastest mode, J2 against the reducer: 2722 rad/s = 433 Hz).

    The loop's RK4 at h = 0.25 ms (4 substeps per 1 ms tick) is dissipative for that
    mode: |R(iωh)|² = 1 − 1.3e-3 per step at ωh = 0.68, i.e. −4.2 % of the energy of
    this initial state (82 % of it in the 433 Hz mode) in 10 ms, an energy decay time of
    ≈ 0.19 s against 3.7 ms from the physical β3 (ζ ≈ 0.05). The 8 Hz and 15 Hz modes
    that carry the steering motion are integrated to ≈ 1e-10 per 10 ms.
    """
    d = _undamped()

    def f(t: float, y: np.ndarray) -> list[float]:
        return ebus.mechanics_rhs(y.tolist(), 0.0, 0.0, 0.0, d, J4)

    x0 = _x0()
    e0 = ebus.mechanical_energy(x0, d, J4)
    sol = solve_ivp(f, (0.0, 5.0), x0, method="DOP853", rtol=1e-12, atol=1e-14,
                    t_eval=np.linspace(0.0, 5.0, 51))
    assert sol.success
    drift = max(abs(ebus.mechanical_energy(sol.y[:, k], d, J4) / e0 - 1.0)
                for k in range(sol.y.shape[1]))
    assert drift < 1e-6, f"DOP853 energy drift {drift:.2e}"

    def rk4(x: list[float], h: float, n: int) -> list[float]:
        for _ in range(n):
            k1 = ebus.mechanics_rhs(x, 0.0, 0.0, 0.0, d, J4)
            k2 = ebus.mechanics_rhs([a + 0.5 * h * b for a, b in zip(x, k1)], 0, 0, 0, d, J4)
            k3 = ebus.mechanics_rhs([a + 0.5 * h * b for a, b in zip(x, k2)], 0, 0, 0, d, J4)
            k4 = ebus.mechanics_rhs([a + h * b for a, b in zip(x, k3)], 0, 0, 0, d, J4)
            x = [a + h / 6.0 * (p + 2 * q + 2 * r + s)
                 for a, p, q, r, s in zip(x, k1, k2, k3, k4)]
        return x

    rk4_drift = ebus.mechanical_energy(rk4(x0, 0.25e-3, 40), d, J4) / e0 - 1.0
    assert -0.05 < rk4_drift < -0.03, f"RK4 drift {rk4_drift:.2e}"
    # the two slow modes only (modal initial state from K, M of eqs 2-3): RK4 conserves
    ir = d.i_r
    c1, c2, c3 = d.c1_Nm_rad, d.c2_Nm_rad, d.c3_Nm_rad
    K = np.array([[c1, -c1, 0.0, 0.0], [-c1, c1 + c2 + ir * ir * c3, -c2, -ir * c3],
                  [0.0, -c2, c2, 0.0], [0.0, -ir * c3, 0.0, c3]])
    M = np.diag([d.J1_kgm2, d.J2_kgm2, d.J3_kgm2, J4])
    w2, V = eigh(K, M)
    assert np.sqrt(w2[1:]) == pytest.approx([50.0, 94.9, 2721.6], rel=1e-3)
    q = 0.02 * (V[:, 1] / np.abs(V[:, 1]).max() + V[:, 2] / np.abs(V[:, 2]).max())
    x_slow = [float(v) for qi in q for v in (qi, 0.0)]
    e_slow = ebus.mechanical_energy(x_slow, d, J4)
    slow_drift = ebus.mechanical_energy(rk4(x_slow, 0.25e-3, 40), d, J4) / e_slow - 1.0
    assert abs(slow_drift) < 1e-9
    print(f"energy drift: DOP853 {drift:.1e} over 5 s; RK4 h=0.25 ms over 10 ms "
          f"{rk4_drift:.2e} (all modes), {slow_drift:.1e} (8 Hz + 15 Hz modes)")


# -- turning resistance ---------------------------------------------------------------------


def test_turning_resistance_is_continuous_at_5_deg_and_has_its_plateau() -> None:
    ax = ebus.E19101.axle
    zA, zB = math.radians(5.0), math.radians(13.0)
    M = ax.M_max_Nm
    eps = 1e-9
    f = steering_axle.turning_resistance_Nm
    assert f(zA - eps, ax) == pytest.approx(f(zA + eps, ax), rel=1e-7)
    assert f(zA, ax) == pytest.approx(ax.c_omega_Nm_rad * zA)
    assert f(zB - eps, ax) == pytest.approx(M, rel=1e-7)
    for deg in (13.0, 15.0, 22.0, 40.0):
        assert f(math.radians(deg), ax) == pytest.approx(M)
        assert f(-math.radians(deg), ax) == pytest.approx(-M)
    # zero slope into the plateau, monotone rise (c_ω θ_B ≤ M_φmax in the preset)
    slope_B = (f(zB, ax) - f(zB - 1e-6, ax)) / 1e-6
    assert abs(slope_B) < 1e-4 * ax.c_omega_Nm_rad
    z = np.linspace(0.0, math.radians(20.0), 2001)
    m = np.array([f(float(v), ax) for v in z])
    assert np.all(np.diff(m) >= -1e-9)
    # beyond 13°: sliding stops the twist; reversal sticks again
    th_rate = 0.3
    assert steering_axle.twist_rate(0.0, th_rate, ax) == th_rate
    assert steering_axle.twist_rate(zB, th_rate, ax) == 0.0
    assert steering_axle.twist_rate(zB + 0.01, -th_rate, ax) == -th_rate


def test_rolling_shoulder_and_stabilisation_arm_eqs_8_9() -> None:
    ax = ebus.E19101.axle
    assert ax.l0_m == pytest.approx(0.2582, abs=5e-5)  # docs/model-reference.md
    assert ax.y_m == pytest.approx(0.0209, abs=5e-5)
    assert ax.M_max_Nm == pytest.approx(9585.0, rel=0.01)  # docs/model-reference.md ≈ 9585 N·m


def _uniform_pressure_moment(ax: steering_axle.SteeringAxleParams, a: float, b: float) -> float:
    """∫∫ φ p r dA over the a × b patch, p = G/(ab), r from the kingpin trace at (y, l0)."""
    p = ax.wheel_load_N / (a * b)
    y, l0 = ax.y_m, ax.l0_m
    val, _ = dblquad(lambda v, u: ax.phi * p * math.hypot(u - y, v - l0),
                     -a / 2, a / 2, -b / 2, b / 2, epsabs=1e-6, epsrel=1e-10)
    return float(val)


def _lumped_quadrants_moment(ax: steering_axle.SteeringAxleParams, a: float, b: float) -> float:
    """The formula's assumption, integrated: the patch as signed rectangles spanned by the
    kingpin trace and each corner, each one's friction force φ·p·S (∫∫ dA by dblquad)
    acting at its centroid."""
    p = ax.wheel_load_N / (a * b)
    y, l0 = ax.y_m, ax.l0_m
    total = 0.0
    for cu in (a / 2, -a / 2):
        for cv in (b / 2, -b / 2):
            du, dv = cu - y, cv - l0  # corner relative to the trace
            area, _ = dblquad(lambda v, u: 1.0, 0.0, abs(du), 0.0, abs(dv))
            sign = 1.0 if (cu > 0) == (du > 0) and (cv > 0) == (dv > 0) else -1.0
            total += sign * ax.phi * p * area * math.hypot(du / 2, dv / 2)
    return total


@pytest.mark.parametrize(("a", "b"), [(0.25, 0.20), (0.30, 0.23), (0.275, 0.215)],
                         ids=["preset", "large", "mid"])
def test_eq7_against_integration_over_the_contact_rectangle(a: float, b: float) -> None:
    """Eq. 7 (four terms) is exactly the quadrant-lumped friction moment; against the exact
    uniform-pressure integral it is a lower bound, 3.3–4.2 % low for docs/model-reference.md's
    patch sizes (within 1 % only for patches ≲ 0.1 m, see the next test); the printed
    fifth term would make it 10–12 % low."""
    ax = replace(ebus.E19101.axle, a_m=a, b_m=b)
    formula = ax.M_max_Nm
    assert _lumped_quadrants_moment(ax, a, b) == pytest.approx(formula, rel=1e-9)
    exact = _uniform_pressure_moment(ax, a, b)
    assert 0.02 < exact / formula - 1.0 < 0.045
    A, B = a - 2 * ax.y_m, b - 2 * ax.l0_m
    printed5 = formula + ax.wheel_load_N * ax.phi / (16 * a * b) * A * B * math.hypot(A, B)
    assert printed5 / exact - 1.0 < -0.09


def test_eq7_within_1_percent_of_the_integral_for_a_compact_patch() -> None:
    """The lumping error shrinks with the patch (−0.7 % at 0.08 × 0.08 m) but not to zero:
    even a point contact keeps −0.35 % (the signed rectangles reach the kingpin trace,
    whatever the patch size)."""
    ax = replace(ebus.E19101.axle, a_m=0.08, b_m=0.08)
    exact = _uniform_pressure_moment(ax, 0.08, 0.08)
    assert ax.M_max_Nm == pytest.approx(exact, rel=0.01)
    assert ax.M_max_Nm < exact


# -- machine and inverter presets -----------------------------------------------------------


def test_bus_machine_is_the_460v_set_scaled_and_gives_rated_torque_near_1780_rpm() -> None:
    p = im.BUS_100HP_575V
    k = (575.0 / 460.0) ** 2
    for name, v460 in (("R_s_ohm", 0.03957), ("R_r_ohm", 0.02215), ("L_ls_H", 0.000389),
                       ("L_m_H", 0.01664)):
        assert getattr(p, name) == pytest.approx(v460 * k, rel=2e-3)
    u = 575.0 * math.sqrt(2.0 / 3.0)  # 575 V line-line rms → peak phase
    we = 2.0 * math.pi * 60.0

    def power_minus_100hp(rpm: float) -> float:
        w = rpm * math.pi / 30.0
        return im.equivalent_circuit_torque(u, we, w, p) * w - 100.0 * 745.7

    rated_rpm = brentq(power_minus_100hp, 1770.0, 1799.0)
    rated_T = im.equivalent_circuit_torque(u, we, rated_rpm * math.pi / 30.0, p)
    assert rated_rpm == pytest.approx(1780.0, abs=6.0)  # 1784.5 rpm
    assert rated_T == pytest.approx(400.0, rel=0.02)  # docs/model-reference.md ≈ 400 N·m
    assert p.rotor_time_constant_s == pytest.approx(0.77, abs=0.01)


def test_bus_inverter_reaches_rated_voltage_and_its_loops_are_fast() -> None:
    iv = inv.BUS_575V_INVERTER
    assert iv.dc_voltage_V == pytest.approx(813.2, abs=0.1)
    assert iv.u_max_V == pytest.approx(0.98 * 575.0 * math.sqrt(2.0 / 3.0))
    g = inv.pi_gains(iv, im.BUS_100HP_575V)
    assert g.kp_V_per_A / g.ki_V_per_As < 0.02  # PI zero r_σ/σL_s ≈ 79 rad/s
    assert iv.bandwidth_rad_s > 15.0 * g.ki_V_per_As / g.kp_V_per_A  # ≈ 20×


# -- parameters -----------------------------------------------------------------------------


def test_gear_variants_and_validation() -> None:
    for gear, (i_r, i_k) in ebus.GEARS.items():
        d = ebus.E19101.with_gear(gear).drive
        assert (d.i_r, d.i_k) == (i_r, i_k)
        assert d.J3_kgm2 == pytest.approx(d.J_wheels_kgm2 / i_k**2)
    assert ebus.E19101.with_gear("8x5").drive.i_s == 40.0
    with pytest.raises(ValueError, match=r"^gear must be one of \['12x4', '8x5', '8x6'\], got '9x9'$"):
        ebus.E19101.with_gear("9x9")
    with pytest.raises(ValueError, match=r"^EbusDriveParams.c2_Nm_rad must be a finite value > 0, got -1.0$"):
        replace(D, c2_Nm_rad=-1.0)
    with pytest.raises(ValueError, match=r"^SteeringAxleParams.c_omega_Nm_rad must give c_ω·θ_A < M_φmax"):
        replace(ebus.E19101.axle, c_omega_Nm_rad=2.0e5)
    with pytest.raises(ValueError, match=r"^EbusPlant.solver must be 'rk4' or 'radau', got 'euler'$"):
        ebus.EbusPlant(solver="euler")


# -- closed loop ----------------------------------------------------------------------------


def test_closed_loop_turn_in_place_produces_torque_and_turns_the_wheels() -> None:
    tr = turn_in_place("12x4", duration_s=1.3, start_s=0.7)
    on = tr["driver_torque_Nm"] > 0.0
    assert on.any() and tr["driver_torque_Nm"][on][0] == 20.0
    assert tr["air_gap_torque_Nm"].max() > 150.0  # the machine assists
    assert tr["wheel_angle_deg"][-1] > 10.0  # and the wheels turn into the plateau
    assert tr["turning_resistance_Nm"].max() > 0.9 * ebus.E19101.axle.M_max_Nm
    assert np.all(tr["inverter_state"] == InverterState.RUNNING)
    assert tr["stator_current_A"].max() < inv.BUS_575V_INVERTER.overcurrent_A
    assert abs(tr["rotor_flux_Wb"][-1] - 1.2) < 0.05
    rows = headline_table(tr, "12x4")
    plateau = next(r for r in rows if r["quantity"] == "turning-resistance plateau")
    assert plateau["determined_by_paper"] and abs(plateau["relative_difference"]) < 0.01
    assert {r["quantity"] for r in rows} >= {"T2 peak (c2 link, driven part of the steering shaft)"}
    assert all(set(r) == {"quantity", "paper", "simulated", "unit", "relative_difference",
                          "determined_by_paper", "note"} for r in rows)


def test_sensors_report_the_shaft_torque_and_the_rotor() -> None:
    plant = ebus.EbusPlant(driver=ebus.TorqueStep(20.0, start_s=0.0))
    plant.apply_command(None)
    for _ in range(300):
        plant.step()
    s = plant.sensors()
    tr = plant.truth()
    d = plant.params.drive
    x = plant.x
    assert s.hand_torque_Nm == pytest.approx(
        d.c1_Nm_rad * (x[0] - x[2]) + d.beta1_Nms * (x[1] - x[3]))
    assert s.rotor_speed_rad_s == x[ebus.IDX.w4]
    assert s.steering_wheel_angle_deg == pytest.approx(math.degrees(x[0]))
    assert s.vehicle_speed_kph == 0.0 and s.dc_voltage_V == pytest.approx(813.2, abs=0.1)
    assert tr.air_gap_torque_Nm == 0.0 and tr.t_s == pytest.approx(0.3)
    assert tr.wheel_angle_deg == pytest.approx(math.degrees(x[4] / d.i_k))
    assert abs(tr.hand_torque_Nm) > 5.0  # the driver alone twists the upper shaft


def _magnetised_plant(solver: str) -> ebus.EbusPlant:
    """Plant at rest with the rated rotor flux 1.2 Wb already built up (field frame)."""
    m = im.BUS_100HP_575V
    ids = 1.2 / m.L_m_H
    x = [0.0] * 15
    x[ebus.IDX.psi_ds] = m.L_s_H * ids
    x[ebus.IDX.psi_dr] = m.L_m_H * ids
    x[ebus.IDX.zd] = m.R_s_ohm * ids  # the d regulator's integrator holds r_s·i_ds
    return ebus.EbusPlant(driver=ebus.TorqueStep(20.0, start_s=0.01), solver=solver, x=x)


def _foc(plant: ebus.EbusPlant, theta: float) -> tuple[EpsCommand, float]:
    m = plant.params.machine
    psi = 1.2
    s = plant.sensors()
    m_star = max(-400.0, min(400.0, 12.0 * s.hand_torque_Nm - 2.0 * s.rotor_speed_rad_s))
    iqs = (2.0 / 3.0) / m.pole_pairs * m.L_r_H / m.L_m_H * m_star / psi
    w2 = m.R_r_ohm * m.L_m_H / m.L_r_H * iqs / psi
    we = m.pole_pairs * s.rotor_speed_rad_s + w2
    nxt = (theta + we * plant.dt_s) % (2.0 * math.pi)
    return EpsCommand(psi / m.L_m_H, iqs, nxt, we, True), nxt


def test_rk4_plant_agrees_with_radau_reference() -> None:
    """Closed-loop RK4 commands replayed into the Radau plant: torque and wheel angle
    within 1 % RMS over the first 0.3 s of the turn (torque build-up and the tyre's
    linear range)."""
    n = 300
    plant = _magnetised_plant("rk4")
    theta, cmds = 0.0, []
    a = np.empty((n, 2))
    for k in range(n):
        cmd, theta = _foc(plant, theta)
        cmds.append(cmd)
        plant.apply_command(cmd)
        plant.step()
        tr = plant.truth()
        a[k] = (tr.air_gap_torque_Nm, tr.wheel_angle_deg)
    ref = _magnetised_plant("radau")
    b = np.empty_like(a)
    for k in range(n):
        ref.apply_command(cmds[k])
        ref.step()
        tr = ref.truth()
        b[k] = (tr.air_gap_torque_Nm, tr.wheel_angle_deg)
    rel = np.sqrt(np.mean((a - b) ** 2, axis=0)) / np.sqrt(np.mean(b**2, axis=0))
    assert np.abs(b[:, 0]).max() > 100.0
    assert np.abs(b[:, 1]).max() > 1.0
    assert rel[0] < 0.01, f"torque RMS error {rel[0]:.4%}"
    assert rel[1] < 0.01, f"wheel angle RMS error {rel[1]:.4%}"


def test_assist_law_validation() -> None:
    with pytest.raises(ValueError, match=r"^AssistLaw.gain must be a finite value > 0, got 0.0$"):
        AssistLaw(gain=0.0)

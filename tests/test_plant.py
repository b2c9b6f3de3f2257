"""Plant models: machine vs equivalent circuit, fixed-step vs Radau, subsystems."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from steer_sil.plant import induction_machine as im
from steer_sil.plant import tyre
from steer_sil.plant.driver import DEFAULT_HAND, SineReference, hand_torque
from steer_sil.plant.eps import EpsCommand, EpsPlant, EpsPlantParams
from steer_sil.plant.rack import PASSENGER_CAR_RACK, RackParams


def _steady_state_torque_from_ode(
    p: im.MachineParams, u_peak: float, omega_e: float, omega_rm: float
) -> float:
    """Integrate eqs 13-16 in the synchronous frame until steady state."""

    def f(t: float, y: np.ndarray) -> list[float]:
        return list(im.derivative(tuple(y), u_peak, 0.0, omega_e, p.pole_pairs * omega_rm, p))

    t_end = 12.0 * p.rotor_time_constant_s
    sol = solve_ivp(f, (0.0, t_end), [0.0] * 4, method="Radau", rtol=1e-10, atol=1e-12)
    assert sol.success
    y = sol.y[:, -1]
    _, _, i_qr, i_dr = im.currents(*y, p)
    return im.torque(y[2], y[3], i_qr, i_dr, p.pole_pairs)


@pytest.mark.parametrize(
    ("params", "u_peak", "f_hz", "speed_frac"),
    [
        (im.EPS_12V, 4.0, 40.0, 0.9),
        (im.EPS_12V, 6.0, 80.0, 0.97),
        (im.EPS_12V, 3.0, 30.0, 1.05),  # generating
        (im.SMALL_SCIM_1KW, 325.0, 50.0, 0.95),
    ],
    ids=["eps-motoring", "eps-near-sync", "eps-generating", "scim-1kW"],
)
def test_machine_steady_state_torque_matches_equivalent_circuit(
    params: im.MachineParams, u_peak: float, f_hz: float, speed_frac: float
) -> None:
    omega_e = 2.0 * math.pi * f_hz
    omega_rm = speed_frac * omega_e / params.pole_pairs
    expected = im.equivalent_circuit_torque(u_peak, omega_e, omega_rm, params)
    got = _steady_state_torque_from_ode(params, u_peak, omega_e, omega_rm)
    assert abs(expected) > 0.05
    assert got == pytest.approx(expected, rel=1e-4)
    assert math.copysign(1.0, got) == (1.0 if speed_frac < 1.0 else -1.0)


def test_eps_motor_reaches_4nm_within_the_voltage_limit() -> None:
    """The derived 12 V set: ≈4 N·m at the rotor with |u| ≤ V_dc/√3 at low speed."""
    p = im.EPS_12V
    psi, ids = 0.02, 0.02 / p.L_m_H
    iqs = 4.0 / (1.5 * p.pole_pairs * p.L_m_H / p.L_r_H * psi)
    w2 = p.R_r_ohm * p.L_m_H / p.L_r_H * iqs / psi
    omega_rm = 100.0
    we = p.pole_pairs * omega_rm + w2
    vd = p.R_s_ohm * ids - we * p.sigma * p.L_s_H * iqs
    vq = p.R_s_ohm * iqs + we * p.L_s_H * ids
    assert math.hypot(vd, vq) < 0.98 * 12.0 / math.sqrt(3.0)
    assert math.hypot(ids, iqs) < 100.0


def test_rotate_frame_preserves_magnitude_and_composes() -> None:
    x = im.MachineState(0.01, -0.004, 0.002, 0.019)
    y = im.rotate_frame(im.rotate_frame(x, 0.3), -0.3)
    assert y == pytest.approx(x, abs=1e-15)
    r = im.rotate_frame(x, 1.1)
    assert math.hypot(r.psi_qr, r.psi_dr) == pytest.approx(math.hypot(x.psi_qr, x.psi_dr))


def test_machine_params_validation_message() -> None:
    with pytest.raises(ValueError, match=r"^MachineParams.R_s_ohm must be a finite value > 0, got -1.0$"):
        im.MachineParams(-1.0, 1.0, 1e-3, 1e-3, 1e-2, 2, 1e-3)


def test_bore_torque_law_continuity_plateau_and_hysteresis() -> None:
    p = tyre.PASSENGER_CAR_BORE
    assert p.max_torque_Nm == pytest.approx(252.9, abs=0.5)  # docs/model-reference.md ≈ 250 N·m
    zA, zB = p.z_linear_rad, p.z_breakaway_rad
    eps = 1e-9
    assert tyre.bore_torque(zA - eps, 0.0, p) == pytest.approx(tyre.bore_torque(zA + eps, 0.0, p))
    assert tyre.bore_torque(zB + 0.1, 0.0, p) == pytest.approx(p.max_torque_Nm)
    assert tyre.bore_torque(-zB - 0.1, 0.0, p) == pytest.approx(-p.max_torque_Nm)
    # sticking: twist follows the steer rate; sliding outward stops it; reversal sticks again
    assert tyre.twist_rate(0.0, 0.5, p) == 0.5
    assert tyre.twist_rate(zB, 0.5, p) == 0.0
    assert tyre.twist_rate(zB, -0.5, p) == -0.5


def test_hand_torque_is_limited() -> None:
    assert hand_torque(1.0, 0.0, 0.0, 0.0, DEFAULT_HAND) == DEFAULT_HAND.max_torque_Nm
    assert hand_torque(-1.0, 0.0, 0.0, 0.0, DEFAULT_HAND) == -DEFAULT_HAND.max_torque_Nm
    assert hand_torque(0.01, 0.0, 0.0, 0.0, DEFAULT_HAND) == pytest.approx(1.0)


def test_rack_params_validation_names_field() -> None:
    from dataclasses import replace

    with pytest.raises(ValueError, match=r"^RackParams.servo_efficiency must be in \(0, 1\], got 1.2$"):
        replace(PASSENGER_CAR_RACK, servo_efficiency=1.2)
    assert isinstance(PASSENGER_CAR_RACK, RackParams)
    assert PASSENGER_CAR_RACK.rotor_to_wheel_ratio == pytest.approx(1.0 / 20.0)


# -- fixed-step RK4 plant vs a solve_ivp Radau reference -------------------------


def _reference_foc(plant: EpsPlant, t: float, theta: float) -> tuple[EpsCommand, float]:
    """A compact indirect FOC (paper 000 eqs 24-26) with a linear assist law.

    Independent of the ECU package on purpose: this test is about the plant's
    integrator, not the controller.
    """
    m = plant.params.machine
    t_ramp, psi_rated = 0.2, 0.02
    if t < t_ramp:
        g = 0.5 - 0.5 * math.cos(math.pi * t / t_ramp)
        dg = 0.5 * math.pi / t_ramp * math.sin(math.pi * t / t_ramp)
    else:
        g, dg = 1.0, 0.0
    psi, dpsi = psi_rated * g, psi_rated * dg
    ids = m.L_r_H / (m.R_r_ohm * m.L_m_H) * dpsi + psi / m.L_m_H
    mh = plant.sensors().hand_torque_Nm
    support = 0.0 if t < 0.25 else math.copysign(max(0.0, abs(mh) - 0.5) * 30.0, mh)
    m_star = max(-4.0, min(4.0, support / 20.0))
    iqs = (2.0 / 3.0) / m.pole_pairs * m.L_r_H / m.L_m_H * m_star / psi if psi > 1e-4 else 0.0
    w2 = m.R_r_ohm * m.L_m_H / m.L_r_H * iqs / psi if psi > 1e-4 else 0.0
    we = m.pole_pairs * plant.sensors().rotor_speed_rad_s + w2
    nxt = (theta + we * plant.dt_s) % (2.0 * math.pi)
    return EpsCommand(ids, iqs, nxt, we, True), nxt


def _run(solver: str, n_ticks: int, commands: list[EpsCommand] | None = None):
    plant = EpsPlant(reference=SineReference(180.0, 0.25, start_s=0.3), solver=solver)
    theta = 0.0
    cmds: list[EpsCommand] = []
    out = np.empty((n_ticks, 2))
    for k in range(n_ticks):
        if commands is None:
            cmd, theta = _reference_foc(plant, plant.t_s, theta)
        else:
            cmd = commands[k]
        cmds.append(cmd)
        plant.apply_command(cmd)
        plant.step()
        tr = plant.truth()
        out[k] = (tr.air_gap_torque_Nm, tr.rack_position_m)
    return out, cmds


def test_rk4_plant_agrees_with_radau_reference() -> None:
    """Torque and rack position of the loop integrator within 1 % RMS of Radau.

    The command sequence of a closed-loop RK4 run is replayed into the Radau
    plant (same zero-order hold per tick), over flux build-up and the first
    quarter of the ±180° sine with the tyres sliding.
    """
    n = 1200
    fixed, cmds = _run("rk4", n)
    ref, _ = _run("radau", n, cmds)
    err = fixed - ref
    rms = np.sqrt(np.mean(ref**2, axis=0))
    rel = np.sqrt(np.mean(err**2, axis=0)) / rms
    assert np.abs(ref[:, 0]).max() > 2.0  # real assist torque was produced
    assert np.abs(ref[:, 1]).max() > 0.01  # and the rack moved > 10 mm
    assert rel[0] < 0.01, f"torque RMS error {rel[0]:.4%}"
    assert rel[1] < 0.01, f"rack position RMS error {rel[1]:.4%}"


def test_inverter_off_gives_zero_torque_and_manual_steering() -> None:
    plant = EpsPlant(reference=SineReference(90.0, 0.5, start_s=0.0))
    plant.apply_command(None)
    for _ in range(500):
        plant.step()
    tr = plant.truth()
    assert tr.air_gap_torque_Nm == 0.0
    assert abs(tr.rack_position_m) > 1e-3  # the driver still steers the rack
    assert abs(tr.hand_torque_Nm) > 1.0  # ... and feels the full load


def test_plant_params_validation() -> None:
    with pytest.raises(ValueError, match=r"^EpsPlantParams.n_steered_wheels must be 1 or 2, got 3$"):
        EpsPlantParams(n_steered_wheels=3)
    with pytest.raises(ValueError, match=r"^EpsPlant.solver must be 'rk4' or 'radau', got 'euler'$"):
        EpsPlant(solver="euler")


@pytest.mark.slow
def test_rk4_plant_agrees_with_radau_over_the_whole_scenario() -> None:
    """The bundled eps-standstill-sine (10 s) with the real ECU controller.

    The closed loop runs with the RK4 plant; its command sequence is replayed
    into the Radau plant. Torque and rack position within 1 % RMS.
    """
    from steer_sil.ecu.calibration import load_calibration
    from steer_sil.ecu.controller import EpsController
    from steer_sil.harness import systems
    from steer_sil.harness.scenario.model import load_scenario

    scen = load_scenario("eps-standstill-sine")
    eps = systems.get("eps")

    def build_plant(scen: object) -> EpsPlant:
        plant = eps.plant(scen, 1e-3, systems.codec_for(eps)).plant  # type: ignore[attr-defined]
        assert isinstance(plant, EpsPlant)
        return plant

    fixed = build_plant(scen)
    ecu = EpsController(load_calibration(scen.ecu.calibration or "eps"))
    n = round(scen.duration_s / fixed.dt_s)
    cmds: list[EpsCommand] = []
    a = np.empty((n, 2))
    for k in range(n):
        t = k * fixed.dt_s
        s = fixed.sensors()
        ecu.on_hand_torque(t, k & 15, True, s.hand_torque_Nm, 0)
        ecu.on_rotor(t, k & 15, True, s.rotor_speed_rad_s, s.rotor_angle_rad, s.inverter_state)
        if k % 10 == 0:
            j = (k // 10) & 15
            ecu.on_vehicle(t, j, True, s.vehicle_speed_kph, s.steering_wheel_angle_deg)
            ecu.on_inverter_status(t, j, True, s.ids_A, s.iqs_A, s.dc_voltage_V,
                                   s.inverter_state, 0)
        y = ecu.step(t)
        fixed.step()  # the command of tick k is realised from tick k+1
        cmd = EpsCommand(y.ids_ref_A, y.iqs_ref_A, y.field_angle_rad, y.field_speed_rad_s,
                         y.enable)
        fixed.apply_command(cmd)
        cmds.append(cmd)
        tr = fixed.truth()
        a[k] = (tr.air_gap_torque_Nm, tr.rack_position_m)
    ref_plant = build_plant(scen)
    ref_plant = EpsPlant(params=ref_plant.params, reference=ref_plant.reference,
                         vehicle_speed_kph=0.0, solver="radau")
    b = np.empty_like(a)
    for k in range(n):
        ref_plant.step()
        ref_plant.apply_command(cmds[k])
        tr = ref_plant.truth()
        b[k] = (tr.air_gap_torque_Nm, tr.rack_position_m)
    rel = np.sqrt(np.mean((a - b) ** 2, axis=0)) / np.sqrt(np.mean(b**2, axis=0))
    assert np.abs(b[:, 0]).max() > 1.5
    assert rel[0] < 0.01, f"torque RMS error {rel[0]:.4%}"
    assert rel[1] < 0.01, f"rack position RMS error {rel[1]:.4%}"
    print(f"RK4 vs Radau over 10 s: torque {rel[0]:.4%}, rack position {rel[1]:.4%} RMS")

"""Tests of steer_sil.ecu.foc: eqs. (24)–(26), flux build-up, flux weakening, limits, steady torque."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from steer_sil.ecu import foc
from steer_sil.ecu.calibration import EPS_MOTOR, FocParams, MotorParams

DT = 1e-3
PAR = FocParams()
C = foc.foc_constants(EPS_MOTOR, PAR)

# the paper's symbols, written out for the hand computations below
PP = 2
RR = 0.009
LM = 0.5e-3
LR = 0.525e-3


def settled(omega_rm: float, theta: float = 0.0) -> foc.FocState:
    """Flux built, speed filter settled at |ω_rm|."""
    return foc.FocState(PAR.flux_ramp_time_s, abs(omega_rm), theta)


def run(m: float, omega_rm: float, c: foc.FocConstants = C) -> foc.FocOutput:
    return foc.step(settled(omega_rm), foc.FocInput(True, m, omega_rm), DT, c)[1]


def circuit_torque(
    ids: float, iqs: float, omega_e: float, omega_r: float, motor: MotorParams
) -> float:
    """Air-gap torque of the T equivalent circuit at supply frequency ω_e, slip s, N·m.

    Stator current phasor of peak amplitude |i_s| (the q–d magnitudes with the 2/3
    transform are phase peak values); the current divides between the magnetising
    branch jω_e L_m and the rotor branch r'_r/s + jω_e L'_lr; the air-gap power of
    three phases is (3/2)|I_r|² r'_r/s with peak phasors; torque = P_ag / (ω_e/p_p).
    """
    s = (omega_e - omega_r) / omega_e
    z_m = 1j * omega_e * motor.magnetizing_H
    z_r = motor.rotor_resistance_ohm / s + 1j * omega_e * motor.rotor_leakage_H
    i_s = abs(complex(ids, iqs))
    i_r = i_s * z_m / (z_m + z_r)
    p_ag = 1.5 * abs(i_r) ** 2 * motor.rotor_resistance_ohm / s
    return p_ag * motor.pole_pairs / omega_e


def test_constants() -> None:
    assert C.k_ids == pytest.approx(1.0 / LM)
    assert C.k_ids_dot == pytest.approx(LR / (RR * LM))
    assert C.k_iqs == pytest.approx(2.0 / 3.0 / PP * LR / LM)
    assert C.k_slip == pytest.approx(RR * LM / LR)


def test_eqs_24_26_rated_flux() -> None:
    omega_rm, m, theta = 50.0, 2.0, 1.0
    s, y = foc.step(settled(omega_rm, theta), foc.FocInput(True, m, omega_rm), DT, C)
    psi = 0.02
    ids = psi / LM  # eq. 24 with dΨ/dt = 0
    iqs = (2 / 3) * (1 / PP) * (LR / LM) * m / psi  # eq. 25
    w2 = RR * LM / LR * iqs / psi  # eq. 26
    we = PP * omega_rm + w2
    assert (ids, iqs, w2) == pytest.approx((40.0, 35.0, 15.0))
    assert y.ids_ref_A == pytest.approx(ids)
    assert y.iqs_ref_A == pytest.approx(iqs)
    assert y.slip_speed_rad_s == pytest.approx(w2)
    assert y.field_speed_rad_s == pytest.approx(we)
    assert y.flux_ref_Wb == pytest.approx(psi)
    assert y.flux_ref_dot_Wb_s == 0.0
    assert y.torque_Nm == pytest.approx(m)
    assert y.flux_ready
    assert s.field_angle_rad == pytest.approx(theta + we * DT)
    assert y.field_angle_rad == pytest.approx(theta + we * PAR.field_angle_advance_s)


def test_eqs_24_26_during_ramp() -> None:
    T = PAR.flux_ramp_time_s
    state = foc.FocState(T / 2, 0.0, 0.0)
    _, y = foc.step(state, foc.FocInput(True, 1.0, 0.0), DT, C)
    psi = 0.5 * 0.02
    psi_dot = 0.02 * 0.5 * math.pi / T  # d/dt ½(1 − cos πt/T) at t = T/2
    ids = LR / (RR * LM) * psi_dot + psi / LM
    iqs = (2 / 3) * (1 / PP) * (LR / LM) * 1.0 / psi
    assert y.flux_ref_Wb == pytest.approx(psi)
    assert y.flux_ref_dot_Wb_s == pytest.approx(psi_dot)
    assert y.ids_ref_A == pytest.approx(ids)
    assert y.iqs_ref_A == pytest.approx(iqs)
    assert y.slip_speed_rad_s == pytest.approx(RR * LM / LR * iqs / psi)
    assert not y.flux_ready


def test_flux_build_continuous_and_reaches_rated() -> None:
    s = foc.initial_state()
    ids, psi, ready = [], [], []
    for _ in range(400):
        s, y = foc.step(s, foc.FocInput(True, 3.0, 0.0), DT, C)
        ids.append(y.ids_ref_A)
        psi.append(y.flux_ref_Wb)
        ready.append(y.flux_ready)
        if not y.flux_ready:
            assert y.torque_Nm == 0.0 or y.flux_ref_Wb > 0.0
    assert ids[0] == 0.0 and psi[0] == 0.0
    first = foc.step(foc.initial_state(), foc.FocInput(True, 3.0, 0.0), DT, C)[1]
    assert first.iqs_ref_A == 0.0 and first.slip_speed_rad_s == 0.0  # Ψ* = 0: no torque
    n_ramp = round(PAR.flux_ramp_time_s / DT)
    assert ready.index(True) == n_ramp
    assert psi[n_ramp] == pytest.approx(0.02)
    assert ids[-1] == pytest.approx(40.0)
    assert max(abs(b - a) for a, b in itertools.pairwise(ids)) < 1.0  # continuous
    assert max(ids) < PAR.current_limit_A
    # dΨ*/dt is the derivative of Ψ*: compare with the backward difference
    d_num = np.diff(psi) / DT
    s = foc.initial_state()
    d_an = []
    for _ in range(400):
        s, y = foc.step(s, foc.FocInput(True, 0.0, 0.0), DT, C)
        d_an.append(y.flux_ref_dot_Wb_s)
    np.testing.assert_allclose(d_num, 0.5 * (np.array(d_an[1:]) + d_an[:-1]), atol=2e-4)


@pytest.mark.parametrize(
    ("omega_rm", "ratio"),
    [(0.0, 1.0), (100.0, 1.0), (-110.0, 1.0), (220.0, 0.5), (-330.0, 1 / 3), (1000.0, 0.25)],
)
def test_flux_weakening_steady(omega_rm: float, ratio: float) -> None:
    y = run(0.0, omega_rm)
    assert y.flux_ref_Wb == pytest.approx(0.02 * ratio)
    assert y.ids_ref_A == pytest.approx(0.02 * ratio / LM)


def test_flux_weakening_sweep_is_smooth() -> None:
    s = settled(0.0)
    psi, dpsi, ids = [], [], []
    for k in range(1500):
        w = 400.0 * min(k * DT / 1.0, 1.0)  # 0 → 400 rad/s in 1 s, then hold
        s, y = foc.step(s, foc.FocInput(True, 1.0, w), DT, C)
        psi.append(y.flux_ref_Wb)
        dpsi.append(y.flux_ref_dot_Wb_s)
        ids.append(y.ids_ref_A)
    psi_a = np.array(psi)
    assert np.max(np.abs(np.diff(psi_a))) < 1e-4  # no jumps
    assert psi_a[-1] == pytest.approx(0.02 * 110.0 / 400.0, rel=1e-6)
    # the analytic dΨ*/dt at t_k is the rate of Ψ* over the period t_k … t_(k+1)
    np.testing.assert_allclose(np.diff(psi_a) / DT, dpsi[:-1], rtol=1e-9, atol=1e-12)
    assert min(dpsi) < 0.0  # weakening while accelerating: derivative term is negative
    np.testing.assert_allclose(ids, psi_a / LM + LR / (RR * LM) * np.array(dpsi))


def test_torque_limit() -> None:
    y = run(10.0, 0.0)
    assert y.torque_Nm == pytest.approx(4.2)
    assert y.iqs_ref_A == pytest.approx((2 / 3) / PP * LR / LM * 4.2 / 0.02)
    y = run(-10.0, 0.0)
    assert y.torque_Nm == pytest.approx(-4.2)
    assert y.iqs_ref_A < 0.0 and y.slip_speed_rad_s < 0.0


def test_current_limit_priority_to_ids() -> None:
    y = run(4.0, 300.0)  # Ψ* = 7.33 mWb: i_qs would be 191 A
    assert math.hypot(y.ids_ref_A, y.iqs_ref_A) == pytest.approx(100.0)
    assert y.ids_ref_A == pytest.approx(0.02 * 110 / 300 / LM)
    assert y.torque_Nm < 4.0
    y = run(-4.0, 300.0)
    assert y.iqs_ref_A == pytest.approx(-math.sqrt(100.0**2 - y.ids_ref_A**2))
    small = foc.foc_constants(EPS_MOTOR, dataclasses.replace(PAR, current_limit_A=30.0))
    y = run(2.0, 0.0, small)
    assert (y.ids_ref_A, y.iqs_ref_A, y.torque_Nm) == (30.0, 0.0, 0.0)


def test_disabled() -> None:
    s, y = foc.step(settled(10.0, 0.5), foc.FocInput(False, 3.0, 10.0), DT, C)
    assert (y.ids_ref_A, y.iqs_ref_A, y.torque_Nm, y.flux_ready) == (0.0, 0.0, 0.0, False)
    assert s.ramp_time_s == 0.0  # the flux has to be rebuilt


@pytest.mark.parametrize(
    ("m", "omega_rm"),
    [(0.5, 0.0), (2.0, 0.0), (4.0, 0.0), (-3.0, 40.0), (3.0, -60.0), (1.0, 110.0), (2.0, 220.0),
     (-1.5, -300.0), (0.8, 500.0)],
)  # fmt: skip
def test_commanded_torque_in_steady_state(m: float, omega_rm: float) -> None:
    y = run(m, omega_rm)
    assert y.torque_Nm == pytest.approx(m)  # within the limits
    we = y.field_speed_rad_s
    wr = PP * omega_rm
    assert we - wr == pytest.approx(y.slip_speed_rad_s)
    t_circuit = circuit_torque(y.ids_ref_A, y.iqs_ref_A, we, wr, EPS_MOTOR)
    assert t_circuit == pytest.approx(m, rel=5e-3)
    t_ss = foc.steady_state_torque(y.ids_ref_A, y.iqs_ref_A, y.slip_speed_rad_s, EPS_MOTOR)
    assert t_ss == pytest.approx(t_circuit, rel=1e-9)


def test_detuned_rotor_resistance_misses_torque() -> None:
    """Anti test: a controller with r'_r 30 % too high no longer produces m*_E."""
    wrong = foc.foc_constants(dataclasses.replace(EPS_MOTOR, rotor_resistance_ohm=1.3 * RR), PAR)
    y = run(0.5, 50.0, wrong)
    t = circuit_torque(y.ids_ref_A, y.iqs_ref_A, y.field_speed_rad_s, PP * 50.0, EPS_MOTOR)
    assert abs(t - 0.5) / 0.5 > 0.1


def test_steady_state_torque_zero_slip() -> None:
    assert foc.steady_state_torque(40.0, 30.0, 0.0, EPS_MOTOR) == 0.0


@pytest.mark.parametrize("advance", [0.0, 1e-3, 2.5e-3])
def test_field_angle_integration_and_advance(advance: float) -> None:
    c = foc.foc_constants(EPS_MOTOR, dataclasses.replace(PAR, field_angle_advance_s=advance))
    s = settled(80.0, 6.0)
    for _ in range(50):
        theta_k = s.field_angle_rad
        s, y = foc.step(s, foc.FocInput(True, 2.5, 80.0), DT, c)
        assert 0.0 <= s.field_angle_rad < 2 * math.pi
        assert 0.0 <= y.field_angle_rad < 2 * math.pi
        assert s.field_angle_rad == pytest.approx(
            foc.wrap_angle(theta_k + y.field_speed_rad_s * DT), abs=1e-12
        )
        assert y.field_angle_rad == pytest.approx(
            foc.wrap_angle(theta_k + y.field_speed_rad_s * advance), abs=1e-12
        )


def test_wrap_angle() -> None:
    assert foc.wrap_angle(0.0) == 0.0
    assert foc.wrap_angle(7.0) == pytest.approx(7.0 - 2 * math.pi)
    assert foc.wrap_angle(-1e-18) < 2 * math.pi
    assert foc.wrap_angle(-3 * math.pi) == pytest.approx(math.pi)

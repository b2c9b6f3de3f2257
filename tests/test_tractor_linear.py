"""Linearised E/H tractor model (paper 002 Fig. 7) against scipy.signal and docs/model-reference.md."""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt
import pytest
from scipy import signal

from steer_sil.plant.tractor_linear import (
    PAPER_002,
    PAPER_002_NO_DEADBAND,
    U_FULL_V,
    LinearEhModel,
    LinearEhParams,
    step_response,
)

DT = 1e-3
DC = 94.0 / 12.0  # 7.8333 (deg/s)/V


@pytest.fixture(scope="module")
def g_rate() -> signal.TransferFunction:
    """Continuous G(s) of Fig. 7, volts -> deg/s."""
    return signal.TransferFunction([94.0 * 2500.0], np.polymul([1.0, 12.0], [1.0, 70.0, 2500.0]))


@pytest.fixture(scope="module")
def g_angle() -> signal.TransferFunction:
    """G(s)/s, volts -> deg."""
    return signal.TransferFunction(
        [94.0 * 2500.0], np.polymul(np.polymul([1.0, 12.0], [1.0, 70.0, 2500.0]), [1.0, 0.0])
    )


def _delayed_step(
    sys: signal.TransferFunction, v: float, n: int, delay_samples: int
) -> npt.NDArray[np.float64]:
    """scipy step response of height v, shifted by the delay, sampled at k*DT, k = 0..n."""
    t = np.arange(n + 1 - delay_samples) * DT
    _, y = signal.step(sys, T=t)
    out = np.zeros(n + 1)
    out[delay_samples:] = v * y
    return out


def _crossing_s(t: npt.NDArray[np.float64], y: npt.NDArray[np.float64], level: float) -> float:
    """First time y reaches level, linear interpolation between samples [s]."""
    k = int(np.argmax(y >= level))
    return float(t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]))


CASES = [
    (4.0, "left"),
    (5.0, "left"),
    (4.0, "right"),
    (5.0, "right"),
]


@pytest.mark.parametrize(("u", "direction"), CASES, ids=[f"{c[1]}{c[0]:g}V" for c in CASES])
@pytest.mark.parametrize("params", [PAPER_002, PAPER_002_NO_DEADBAND], ids=["db0.5", "db0"])
def test_step_response_matches_scipy_with_shift(
    g_rate: signal.TransferFunction, u: float, direction: str, params: LinearEhParams
) -> None:
    t, rate = step_response(u, 1.0, DT, params, direction)  # type: ignore[arg-type]
    gain = params.gain_left if direction == "left" else params.gain_right
    sign = 1.0 if direction == "left" else -1.0
    v = sign * (u - params.deadband_V) * gain
    ref = _delayed_step(g_rate, v, len(t) - 1, 100)
    assert t[-1] == pytest.approx(1.0)
    assert np.max(np.abs(rate - ref)) < 1e-9 * abs(v) * DC


def test_delay_after_dynamics_gives_same_output() -> None:
    # linear chain: delaying G's output by 100 samples == delaying its input
    no_delay = dataclasses.replace(PAPER_002, delay_s=0.0)
    m_in = LinearEhModel(PAPER_002)
    m_out = LinearEhModel(no_delay)
    assert (m_in.delay_samples, m_out.delay_samples) == (100, 0)
    u = [3.0 * np.sin(0.01 * k) + (2.0 if k % 300 < 150 else -1.0) for k in range(1500)]
    r_in: list[float] = []
    r_out: list[float] = []
    for uk in u:
        m_in.step(uk)
        m_out.step(uk)
        r_in.append(m_in.rate_deg_s)
        r_out.append(m_out.rate_deg_s)
    assert r_in[:100] == [0.0] * 100
    np.testing.assert_allclose(r_in[100:], r_out[:-100], rtol=0, atol=1e-12)


def test_reference_timing_figures() -> None:
    # docs/model-reference.md: without delay t50 = 88 ms, t63 = 111 ms, t90 = 219 ms, 2 % settling 353 ms
    t, rate = step_response(5.0, 1.5, DT, PAPER_002_NO_DEADBAND, "right")
    y = rate / rate[-1]
    delay = 0.1
    assert _crossing_s(t, y, 0.5) - delay == pytest.approx(0.088, abs=0.002)
    assert _crossing_s(t, y, 1.0 - np.exp(-1.0)) - delay == pytest.approx(0.111, abs=0.002)
    assert _crossing_s(t, y, 0.632) == pytest.approx(0.211, abs=0.002)  # t63 + delay
    assert _crossing_s(t, y, 0.9) - delay == pytest.approx(0.219, abs=0.002)
    outside = np.nonzero(np.abs(y - 1.0) > 0.02)[0]
    assert t[outside[-1] + 1] - delay == pytest.approx(0.353, abs=0.002)
    # nothing moves during the transport delay
    assert np.all(rate[t <= delay + 1e-12] == 0.0)
    assert rate[101] != 0.0


@pytest.mark.parametrize("u", [1.0, 2.0, 4.0, 5.0, 8.0])
@pytest.mark.parametrize("db", [0.0, 0.5, 0.8])
def test_steady_rate_beyond_dead_zone(u: float, db: float) -> None:
    p = dataclasses.replace(PAPER_002, deadband_V=db)
    _, right = step_response(u, 2.0, DT, p, "right")
    _, left = step_response(u, 2.0, DT, p, "left")
    assert right[-1] == pytest.approx(-(u - db) * DC, rel=1e-6)
    assert left[-1] == pytest.approx((u - db) * DC * 1.18, rel=1e-6)
    assert p.steady_rate_deg_s(-u) == pytest.approx(-(u - db) * DC, rel=1e-12)


def test_reference_rates_without_dead_zone() -> None:
    # docs/model-reference.md: 4 V -> 31.3 deg/s, 5 V -> 39.2 deg/s (the direction without 1.18)
    assert PAPER_002_NO_DEADBAND.dc_gain_deg_s_per_V == pytest.approx(7.8333, abs=1e-4)
    _, r4 = step_response(4.0, 2.0, DT, PAPER_002_NO_DEADBAND, "right")
    _, r5 = step_response(5.0, 2.0, DT, PAPER_002_NO_DEADBAND, "right")
    assert r4[-1] == pytest.approx(-31.3, abs=0.05)
    assert r5[-1] == pytest.approx(-39.2, abs=0.05)
    _, l4 = step_response(4.0, 2.0, DT, PAPER_002_NO_DEADBAND, "left")
    _, l5 = step_response(5.0, 2.0, DT, PAPER_002_NO_DEADBAND, "left")
    assert l4[-1] == pytest.approx(36.97, abs=0.01)  # 31.333 * 1.18
    assert l5[-1] == pytest.approx(46.22, abs=0.01)  # 39.167 * 1.18


def test_dead_zone_blocks_small_inputs() -> None:
    m = LinearEhModel(PAPER_002)
    for k in range(1000):
        m.step(0.5 if k % 2 else -0.5)
    assert (m.rate_deg_s, m.angle_deg) == (0.0, 0.0)


@pytest.mark.parametrize("direction", ["left", "right"])
def test_saturation_at_u_full(direction: str) -> None:
    p = PAPER_002
    gain = p.gain_left if direction == "left" else p.gain_right
    sign = 1.0 if direction == "left" else -1.0
    limit = sign * U_FULL_V * DC * gain  # saturation acts after the dead zone
    finals = [step_response(u, 2.0, DT, p, direction)[1][-1] for u in (10.5, 12.0, 50.0)]  # type: ignore[arg-type]
    assert finals == pytest.approx([limit] * 3, rel=1e-6)
    below = step_response(10.0, 2.0, DT, p, direction)[1][-1]  # type: ignore[arg-type]
    assert below == pytest.approx(sign * 9.5 * DC * gain, rel=1e-6)


def test_integrator_accumulates_angle(g_angle: signal.TransferFunction) -> None:
    m = LinearEhModel(PAPER_002)
    m.reset(-3.0)
    assert (m.angle_deg, m.rate_deg_s) == (-3.0, 0.0)
    n = 2000
    angle = np.zeros(n + 1)
    angle[0] = m.angle_deg
    for k in range(1, n + 1):
        m.step(4.0)
        angle[k] = m.angle_deg
    v = (4.0 - 0.5) * 1.18
    ref = -3.0 + _delayed_step(g_angle, v, n, 100)
    np.testing.assert_allclose(angle, ref, rtol=0, atol=1e-8)
    # once settled the angle grows at the steady rate: 1 s at 3.5 V * 1.18 * 7.833 = 32.35 deg/s
    # (the -12 rad/s lag leaves a 2e-6 relative transient at t = 1 s)
    assert angle[2000] - angle[1000] == pytest.approx(v * DC * 1.0, rel=1e-5)
    m.reset(5.0)
    assert (m.angle_deg, m.rate_deg_s) == (5.0, 0.0)
    for _ in range(100):
        m.step(-6.0)
    assert m.angle_deg == 5.0  # reset also empties the delay line


def test_anti_perturbed_parameters_change_response() -> None:
    _, base = step_response(5.0, 0.5, DT, PAPER_002, "left")
    for change in ({"delay_s": 0.11}, {"zeta": 0.6}, {"gain_left": 1.0}, {"deadband_V": 0.6}):
        _, other = step_response(5.0, 0.5, DT, dataclasses.replace(PAPER_002, **change), "left")
        assert np.max(np.abs(other - base)) > 0.1, change


def test_step_response_sign_handling() -> None:
    _, a = step_response(-4.0, 0.5, DT, PAPER_002)
    _, b = step_response(4.0, 0.5, DT, PAPER_002, "right")
    _, c = step_response(-4.0, 0.5, DT, PAPER_002, "right")
    assert np.array_equal(a, b) and np.array_equal(b, c)
    with pytest.raises(
        ValueError, match=r"Expected direction 'left', 'right' or None, but got 'up'\."
    ):
        step_response(4.0, 0.5, DT, PAPER_002, "up")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("deadband_V", -0.1, "Expected deadband_V in [0.0, 10.0], but got -0.1."),
        ("deadband_V", 10.5, "Expected deadband_V in [0.0, 10.0], but got 10.5."),
        ("zeta", 0.0, "Expected zeta in (0.0, 10.0], but got 0.0."),
        ("gain_left", float("nan"), "Expected gain_left in (0.0, 10.0], but got nan."),
        ("delay_s", -0.01, "Expected delay_s in [0.0, 2.0], but got -0.01."),
    ],
    ids=["db-neg", "db-over-sat", "zeta-zero", "gain-nan", "delay-neg"],
)
def test_params_validation(field: str, value: float, message: str) -> None:
    with pytest.raises(ValueError) as exc:
        dataclasses.replace(PAPER_002, **{field: value})
    assert str(exc.value) == message


def test_model_validation_and_frozen() -> None:
    with pytest.raises(ValueError, match=r"^Expected dt_s in \(0\.0, 0\.1\], but got 0\.0\.$"):
        LinearEhModel(PAPER_002, dt_s=0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER_002.deadband_V = 0.0  # type: ignore[misc]

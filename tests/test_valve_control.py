"""Tests of steer_sil.ecu.valve_control: limits, anti-windup, compensations, Smith predictor benefit.

The reference plant is an in-test discrete model of paper 002 Fig. 7 (no plant code):
saturation ±10 V → dead zone ±0.5 V → ×1.18 for u > 0 (left) → 0.1 s delay →
94/(s+12)·2500/(s²+70s+2500) deg/s → integrator, ZOH-discretised at 1 ms with
scipy.signal.cont2discrete; the ECU loop runs at 10 ms.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Callable

import numpy as np
import pytest
from scipy.signal import cont2discrete, tf2ss

from steer_sil.ecu.valve_control import ValveController, ValveControlParams, duties_from_voltage

DT = 0.01
P = ValveControlParams()


class Fig7Plant:
    """Paper 002 Fig. 7 linearised plant, 1 ms ZOH, optional constant input disturbance (V)."""

    def __init__(
        self, dead_band_V: float = 0.5, gain_left: float = 1.18, delay_s: float = 0.1,
        dist_V: float = 0.0, dt: float = 1e-3,
    ) -> None:  # fmt: skip
        A, B, C, _ = tf2ss([94.0 * 2500.0], np.polymul([1.0, 12.0], [1.0, 70.0, 2500.0]))
        n = A.shape[0]
        Aa = np.zeros((n + 1, n + 1))
        Aa[:n, :n] = A
        Aa[n, :n] = C[0]
        Ba = np.vstack([B, [[0.0]]])
        Ad, Bd, *_ = cont2discrete((Aa, Ba, np.eye(n + 1), np.zeros((n + 1, 1))), dt, "zoh")
        self.Ad, self.Bd = Ad, Bd[:, 0]
        self.x = np.zeros(n + 1)
        self.db, self.g, self.dist = dead_band_V, gain_left, dist_V
        self.buf: deque[float] = deque([0.0] * round(delay_s / dt))

    def step(self, u: float) -> None:
        u = max(-10.0, min(10.0, u)) + self.dist
        w = u - self.db if u > self.db else (u + self.db if u < -self.db else 0.0)
        if w > 0.0:
            w *= self.g
        if self.buf:
            self.buf.append(w)
            w = self.buf.popleft()
        self.x = self.Ad @ self.x + self.Bd * w

    @property
    def angle(self) -> float:
        return float(self.x[-1])


def simulate(
    p: ValveControlParams, sp: Callable[[float], float], T: float, **plant_kw: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closed loop; returns t, angle, u, set-point per 10 ms cycle."""
    c = ValveController(p, DT)
    plant = Fig7Plant(**plant_kw)
    n = round(T / DT)
    ts, th, us, sps = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n):
        s = sp(k * DT)
        y = c.step(s, plant.angle)
        for _ in range(10):
            plant.step(y.input_voltage_V)
        ts[k], th[k], us[k], sps[k] = (k + 1) * DT, plant.angle, y.input_voltage_V, s
    return ts, th, us, sps


def step_metrics(ts: np.ndarray, th: np.ndarray, target: float) -> tuple[float, float, float]:
    """Overshoot (% of the step), 2 % settling time (s), IAE (deg·s)."""
    over = max(0.0, (th.max() - target) / target if target > 0 else (th.min() - target) / target)
    out = np.nonzero(np.abs(target - th) > 0.02 * abs(target))[0]
    settle = float(ts[out[-1]]) if len(out) else 0.0
    return 100.0 * over, settle, float(np.sum(np.abs(target - th)) * DT)


def with_predictor(name: str) -> ValveControlParams:
    return dataclasses.replace(P, predictor=name)


def test_duties() -> None:
    assert duties_from_voltage(4.0) == (0.0, 0.4)
    assert duties_from_voltage(-5.0) == (0.5, 0.0)
    assert duties_from_voltage(0.0) == (0.0, 0.0)
    assert duties_from_voltage(12.0) == (0.0, 1.0)


def test_params_validation_names_field() -> None:
    with pytest.raises(
        ValueError, match=r"ValveControlParams.u_max_V must be within \[0, 10\] V, got 11"
    ):
        ValveControlParams(u_max_V=11.0)
    with pytest.raises(ValueError, match="predictor must be one of off, smith, filtered, got 'x'"):
        ValveControlParams(predictor="x")


def test_u_and_rate_limits() -> None:
    p = dataclasses.replace(P, u_max_V=6.0, rate_limit_V_s=200.0, predictor="off")
    c = ValveController(p, DT)
    us = [c.step(30.0, 0.0).input_voltage_V for _ in range(10)]
    assert us[:3] == pytest.approx([2.0, 4.0, 6.0])
    assert max(us) == pytest.approx(6.0)
    assert all(abs(b - a) <= 2.0 + 1e-12 for a, b in zip([0.0, *us], us))
    y = c.step(-30.0, 0.0)
    assert y.input_voltage_V == pytest.approx(4.0) and y.limited
    assert c.hold(0.0, 9.0).duty_b == pytest.approx(0.6)  # hold: |u| limit only


def test_dead_zone_and_asymmetry_compensation() -> None:
    p = dataclasses.replace(P, predictor="off", ki_V_per_deg_s=0.0, rate_limit_V_s=1e4)
    c = ValveController(p, DT)
    left = c.step(2.0, 0.0).input_voltage_V  # (0.6·2 + 0.5)/1.18
    c.reset()
    right = c.step(-2.0, 0.0).input_voltage_V  # -(0.6·2 + 0.5)
    assert left == pytest.approx(1.7 / 1.18) and right == pytest.approx(-1.7)
    c.reset()
    assert c.step(0.01, 0.0).input_voltage_V == pytest.approx((0.006 + 0.1) / 1.18)  # blend


def test_soft_end_stop() -> None:
    c = ValveController(P, DT)
    assert c.step(40.0, 25.0).input_voltage_V == 0.0
    assert c.hold(-25.5, -4.0).input_voltage_V == 0.0
    assert c.hold(-25.5, 4.0).input_voltage_V == 4.0


def _blocked_then_released(p: ValveControlParams) -> tuple[float, float, float]:
    """Valve blocked (plant sees 0 V) for 3 s with a 10° error, then released.

    Returns the peak |I| (V), the overshoot after release (deg) and the time after
    release until the angle stays within 0.2° of 10° (s).
    """
    c = ValveController(p, DT)
    plant = Fig7Plant()
    peak_i = 0.0
    th = []
    for k in range(800):
        y = c.step(10.0, plant.angle)
        peak_i = max(peak_i, abs(y.integral_V))
        for _ in range(10):
            plant.step(y.input_voltage_V if k >= 300 else 0.0)
        th.append(plant.angle)
    after = np.array(th[300:])
    out = np.nonzero(np.abs(after - 10.0) > 0.2)[0]
    return peak_i, float(after.max() - 10.0), (out[-1] + 1) * DT


@pytest.mark.parametrize("name", ["filtered", "off"])
def test_anti_windup_saturated_plant(name: str) -> None:
    peak_i, over, settle = _blocked_then_released(with_predictor(name))
    print(
        f"{name}: blocked 3 s: |I|max {peak_i:.2f} V, overshoot {over:.2f}°, back in 0.2° after {settle:.2f} s"
    )
    assert peak_i <= P.integral_limit_V
    assert over < 4.0 and settle < (2.5 if name == "filtered" else 4.5)
    # saturated command (u_max 2 V), no conditional integration: back-calculation alone
    # keeps the integrator at the saturation and avoids the wind-up overshoot
    sat = dataclasses.replace(P, predictor=name, integral_band_deg=100.0, u_max_V=2.0)
    res = {}
    for label, p in (("back-calc", sat), ("none", dataclasses.replace(sat, antiwindup_time_s=1e6))):
        ts, th, _, _ = simulate(p, lambda t: 10.0, 6.0)
        res[label] = step_metrics(ts, th, 10.0)
        print(
            f"{name}: u_max 2 V, {label}: overshoot {res[label][0]:.1f} %, settling {res[label][1]:.2f} s"
        )
    assert res["back-calc"][0] < 0.5 * res["none"][0]
    assert res["back-calc"][0] < 15.0


def _report(name: str, target: float) -> tuple[float, float, float]:
    ts, th, _, _ = simulate(with_predictor(name), lambda t: target, 5.0)
    m = step_metrics(ts, th, target)
    print(
        f"{name:9s} step {target:+5.1f}°: overshoot {m[0]:5.1f} %, settling {m[1]:.2f} s, IAE {m[2]:.3f} deg·s"
    )
    return m


@pytest.mark.parametrize("target", [5.0, 10.0, -10.0], ids=["5deg", "+10deg", "-10deg"])
def test_smith_predictor_beats_plain_pi(target: float) -> None:
    """Same PI gains: the filtered predictor halves the overshoot; IAE -30 % (5°), -25 % (10°)."""
    off = _report("off", target)
    smith = _report("smith", target)
    fsp = _report("filtered", target)
    assert fsp[0] <= 0.5 * off[0]
    assert fsp[2] <= (0.7 if target == 5.0 else 0.75) * off[2]
    assert fsp[1] < off[1]
    assert smith[2] <= 0.75 * off[2]
    # stated figures (tolerances for regressions)
    # (the 10° figures rose from 0.4/0.0 % when the integrator learnt to unwind outside
    # its band: the price of not stalling under the wheel-ground load, tractor-track)
    expected = {5.0: (7.1, 36.7), 10.0: (5.8, 38.1), -10.0: (7.3, 40.0)}[target]
    assert fsp[0] == pytest.approx(expected[0], abs=1.0)
    assert off[0] == pytest.approx(expected[1], abs=2.0)


def test_filtered_predictor_rejects_input_disturbance() -> None:
    """Constant 0.8 V input disturbance: the classic Smith predictor keeps an offset, FSP not."""
    ends = {}
    for name in ("smith", "filtered"):
        _, th, _, _ = simulate(with_predictor(name), lambda t: 0.0, 8.0, dist_V=0.8)
        ends[name] = abs(th[-1])
    assert ends["smith"] > 0.3
    assert ends["filtered"] < 0.05


def test_sine_tracking_rms() -> None:
    """0.1 Hz ±10° sine after 5 s: RMS tracking error per predictor (figures for the scenarios)."""
    rms = {}
    for name in ("off", "smith", "filtered"):
        ts, th, _, sp = simulate(
            with_predictor(name), lambda t: 10.0 * math.sin(0.2 * math.pi * t), 25.0
        )
        e = (sp - th)[ts > 5.0]
        rms[name] = float(np.sqrt(np.mean(e**2)))
        print(f"{name:9s} sine 0.1 Hz ±10°: RMS error {rms[name]:.3f}°, max {np.abs(e).max():.3f}°")
    # the 0.1 s delay alone costs ≈ 10°·2π·0.1 Hz·0.1 s/√2 ≈ 0.44° RMS
    assert 0.4 < rms["filtered"] < 0.8
    assert rms["off"] < 0.8


def test_deterministic_and_model_mismatch_changes_result() -> None:
    """Anti test: a wrong model delay in the predictor changes (worsens) the step response."""
    ts, a, _, _ = simulate(P, lambda t: 5.0, 3.0)
    _, b, _, _ = simulate(P, lambda t: 5.0, 3.0)
    assert np.array_equal(a, b)
    _, c, _, _ = simulate(dataclasses.replace(P, model_delay_s=0.0), lambda t: 5.0, 3.0)
    assert step_metrics(ts, c, 5.0)[0] > step_metrics(ts, a, 5.0)[0] + 10.0

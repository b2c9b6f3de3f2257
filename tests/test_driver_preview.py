"""Preview trace controller and speed controller, paper 000 eqs 3–6 (plant/driver.py).

The vehicle models live in this test (the plant's own vehicle model is not the
subject): a kinematic bicycle and a linear single-track model, both with the
CG as the reference point, wheelbase 2.68 m, steering ratio 15.6 (δ = Θ_s/15.6).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from steer_sil.plant.driver import (
    COMPACT_CAR_PREVIEW,
    DriverState,
    PreviewDriver,
    PreviewDriverParams,
    preview_driver_rhs,
    preview_driver_sync,
    speed_control,
)
from steer_sil.plant.track import Iso3888Course, Straight, TargetTrace, Transition, cone_hits

WHEELBASE_M = 2.68
STEERING_RATIO = 15.6
CG_TO_FRONT_M = 0.45 * WHEELBASE_M  # docs/model-reference.md: CG 0.45·L behind the front axle
CG_TO_REAR_M = WHEELBASE_M - CG_TO_FRONT_M
MASS_KG, YAW_INERTIA_KGM2 = 1650.0, 3000.0  # docs/model-reference.md, VW Touran 1T
C_FRONT_N_RAD, C_REAR_N_RAD = 200e3, 257e3  # docs/model-reference.md, per axle
WIDTH_M, LENGTH_M = 1.794, 4.39

Rhs = Callable[[float, np.ndarray], list[float]]


def _kinematic_bicycle(trace: TargetTrace, p: PreviewDriverParams, v: float) -> Rhs:
    """z = x, y, ψ (CG, yaw), s, d, Θ_s; the driver's eqs 3–5 integrated as ODEs."""

    def f(_t: float, z: np.ndarray) -> list[float]:
        x, y, psi, s, d, th = z.tolist()
        delta = th / STEERING_RATIO
        beta = math.atan(CG_TO_REAR_M / WHEELBASE_M * math.tan(delta))
        vx, vy = v * math.cos(psi + beta), v * math.sin(psi + beta)
        ds, dd, dth = preview_driver_rhs(DriverState(s, d, th), x, y, psi, vx, vy, trace, p)
        return [vx, vy, v * math.cos(beta) * math.tan(delta) / WHEELBASE_M, ds, dd, dth]

    return f


def _single_track(trace: TargetTrace, p: PreviewDriverParams, v: float) -> Rhs:
    """Linear single-track at constant speed: z = x, y, ψ, v_y (body), r, s, d, Θ_s."""

    def f(_t: float, z: np.ndarray) -> list[float]:
        x, y, psi, vyb, r, s, d, th = z.tolist()
        delta = th / STEERING_RATIO
        f_front = C_FRONT_N_RAD * (delta - (vyb + CG_TO_FRONT_M * r) / v)
        f_rear = C_REAR_N_RAD * (-(vyb - CG_TO_REAR_M * r) / v)
        c, sn = math.cos(psi), math.sin(psi)
        vx, vy = v * c - vyb * sn, v * sn + vyb * c
        ds, dd, dth = preview_driver_rhs(DriverState(s, d, th), x, y, psi, vx, vy, trace, p)
        return [
            vx,
            vy,
            r,
            (f_front + f_rear) / MASS_KG - v * r,
            (CG_TO_FRONT_M * f_front - CG_TO_REAR_M * f_rear) / YAW_INERTIA_KGM2,
            ds,
            dd,
            dth,
        ]

    return f


@pytest.fixture(scope="module")
def straight() -> TargetTrace:
    return TargetTrace.from_segments([Straight(500.0)])


# ---- parameters ----------------------------------------------------------------------


def test_params_validation_text() -> None:
    with pytest.raises(
        ValueError, match=r"^PreviewDriverParams\.t_theta_s must be in \(0, 2\] s, got 0\.0$"
    ):
        PreviewDriverParams(t_theta_s=0.0, k_psi=1.0, k_d=0.1, preview_distance_m=10.0)
    with pytest.raises(
        ValueError, match=r"^PreviewDriverParams\.k_d must be in \[0, 10\] rad/m, got -0\.1$"
    ):
        PreviewDriverParams(t_theta_s=0.1, k_psi=1.0, k_d=-0.1, preview_distance_m=10.0)


def test_speed_scaled_preview_is_an_opt_in_extension() -> None:
    fixed = PreviewDriverParams(0.1, 10.0, 0.1, 12.0)
    scaled = PreviewDriverParams(0.1, 10.0, 0.1, 12.0, preview_time_s=0.8)
    assert fixed.preview_m(30.0) == 12.0
    assert scaled.preview_m(10.0) == 12.0  # s_min
    assert scaled.preview_m(30.0) == pytest.approx(24.0)


# ---- signs ---------------------------------------------------------------------------


@pytest.mark.parametrize(("d0", "sign"), [(0.5, -1.0), (-0.5, 1.0)], ids=["left", "right"])
def test_car_beside_the_trace_steers_back(straight: TargetTrace, d0: float, sign: float) -> None:
    """Car parallel to the trace, d0 to its left (+) or right (−): Θ̇ and the
    demand k_ψ ψ − k_d d point back towards the trace (left → steer right, Θ < 0)."""
    p = COMPACT_CAR_PREVIEW
    st = preview_driver_sync(DriverState(0.0, 0.0, 0.0), 20.0, d0, straight)
    assert st.s_m == pytest.approx(20.0) and st.d_m == pytest.approx(d0)
    ds, dd, dth = preview_driver_rhs(st, 20.0, d0, 0.0, 20.0, 0.0, straight, p)
    assert (ds, dd) == pytest.approx((20.0, 0.0))
    expected = (p.k_psi * math.atan2(-d0, p.preview_distance_m) - p.k_d * d0) / p.t_theta_s
    assert dth == pytest.approx(expected, rel=1e-12)
    assert math.copysign(1.0, dth) == sign
    # the sign of the k_d term alone (no preview angle: k_ψ = 0)
    p_d = PreviewDriverParams(0.1, 0.0, 0.1, 12.0)
    assert (
        math.copysign(1.0, preview_driver_rhs(st, 20.0, d0, 0.0, 20.0, 0.0, straight, p_d)[2])
        == sign
    )


def test_car_on_the_trace_steers_into_a_left_bend() -> None:
    trace = TargetTrace.from_segments([Straight(20.0), Transition(30.0, 3.0), Straight(50.0)])
    _, _, dth = preview_driver_rhs(
        DriverState(15.0, 0.0, 0.0), 15.0, 0.0, 0.0, 20.0, 0.0, trace, COMPACT_CAR_PREVIEW
    )
    assert dth > 0.0
    # heading 5° left of a straight trace, on it: steer right
    _, dd, dth = preview_driver_rhs(
        DriverState(0.0, 0.0, 0.0),
        0.0,
        0.0,
        math.radians(5.0),
        20.0 * math.cos(0.0873),
        20.0 * math.sin(0.0873),
        TargetTrace.from_segments([Straight(100.0)]),
        COMPACT_CAR_PREVIEW,
    )
    assert dd > 0.0 and dth < 0.0


# ---- closed loop ---------------------------------------------------------------------

SETTLING_S = 1.5  # |d| < 2 cm from here on (measured 1.36 s)
OVERSHOOT_M = 0.005  # 1 % of the 0.5 m offset (measured: none)


def test_lateral_offset_settles_on_a_straight_lane(straight: TargetTrace) -> None:
    """Kinematic bicycle at 20 m/s, starting 0.5 m left of a straight trace."""
    p = COMPACT_CAR_PREVIEW
    d0 = 0.5
    sol = solve_ivp(
        _kinematic_bicycle(straight, p, 20.0),
        (0.0, 8.0),
        [0.0, d0, 0.0, 0.0, d0, 0.0],
        method="LSODA",
        rtol=1e-8,
        atol=1e-10,
        max_step=0.01,
        dense_output=True,
    )
    assert sol.success
    t = np.linspace(0.0, 8.0, 8001)
    x, y, _, s, d, th = sol.sol(t)
    assert np.max(np.abs(d - y)) < 1e-6  # integrated d (eq. 4) = geometric offset
    assert np.max(np.abs(s - x)) < 1e-6  # integrated s (eq. 3) = foot point
    t_settle = t[np.flatnonzero(np.abs(d) >= 0.02)[-1] + 1]
    assert 1.2 < t_settle < SETTLING_S  # measured 1.36 s
    assert np.all(np.abs(d[t >= SETTLING_S]) < 0.02)
    assert -np.min(d) < OVERSHOOT_M
    assert np.max(np.abs(th)) < math.radians(20.0)  # gentle: ≈ 17° at most
    assert abs(d[-1]) < 1e-4


def test_preview_driver_step_matches_the_ode(straight: TargetTrace) -> None:
    """The 1 ms tick version (re-projected s, d; exact first-order update of Θ_s)
    follows the solve_ivp solution of eqs 3–5 to within a few mm."""
    p = COMPACT_CAR_PREVIEW
    v, dt, n = 20.0, 1e-3, 4000
    f = _kinematic_bicycle(straight, p, v)
    ref = solve_ivp(
        f,
        (0.0, n * dt),
        [0.0, 0.5, 0.0, 0.0, 0.5, 0.0],
        method="LSODA",
        rtol=1e-9,
        atol=1e-11,
        max_step=0.01,
        dense_output=True,
    )
    drv = PreviewDriver(straight, p)
    x, y, psi, theta = 0.0, 0.5, 0.0, 0.0
    ys = []
    for _ in range(n):
        delta = theta / STEERING_RATIO
        beta = math.atan(CG_TO_REAR_M / WHEELBASE_M * math.tan(delta))
        vx, vy = v * math.cos(psi + beta), v * math.sin(psi + beta)
        theta = drv.step(dt, x, y, psi, vx, vy)
        x, y = x + vx * dt, y + vy * dt
        psi += v * math.cos(beta) * math.tan(delta) / WHEELBASE_M * dt
        ys.append(y)
    t = dt * np.arange(1, n + 1)
    assert np.max(np.abs(np.array(ys) - ref.sol(t)[1])) < 0.005
    assert drv.state.d_m == pytest.approx(ys[-2], abs=1e-9)


def test_iso_lane_change_at_80_kmh_is_clean() -> None:
    """Linear single-track Touran, 80 km/h: no corner leaves the lanes, no cone is hit."""
    course = Iso3888Course(WIDTH_M)
    v = 80.0 / 3.6
    sol = solve_ivp(
        _single_track(course.trace, COMPACT_CAR_PREVIEW, v),
        (0.0, 185.0 / v),
        [0.0] * 8,
        method="LSODA",
        rtol=1e-8,
        atol=1e-10,
        max_step=0.005,
    )
    assert sol.success
    x, y, psi = sol.y[0], sol.y[1], sol.y[2]
    xs = np.arange(0.0, 180.0, 0.05)
    ys, psis = np.interp(xs, x, y), np.interp(xs, x, psi)
    assert cone_hits(xs, ys, psis, LENGTH_M, WIDTH_M, course) == []
    # clearance: every corner stays > 0.15 m inside the bounds (measured ≥ 0.17 m),
    # so a footprint 0.3 m wider (0.15 m per side) still fits
    assert cone_hits(xs, ys, psis, LENGTH_M, WIDTH_M + 0.3, course) == []
    assert np.max(np.abs(sol.y[7])) < math.radians(60.0)
    # eqs 3–4 integrated over the whole run agree with re-projection (no drift)
    st = preview_driver_sync(DriverState(sol.y[5, -1], 0.0, 0.0), x[-1], y[-1], course.trace)
    assert sol.y[5, -1] == pytest.approx(st.s_m, abs=1e-3)
    assert sol.y[6, -1] == pytest.approx(st.d_m, abs=1e-4)


def test_anti_slower_driver_hits_cones() -> None:
    """The same run with a 4× slower steering response (t_Θ = 0.4 s) is not clean."""
    course = Iso3888Course(WIDTH_M)
    v = 80.0 / 3.6
    p = PreviewDriverParams(0.4, COMPACT_CAR_PREVIEW.k_psi, COMPACT_CAR_PREVIEW.k_d, 12.0)
    sol = solve_ivp(
        _single_track(course.trace, p, v),
        (0.0, 185.0 / v),
        [0.0] * 8,
        method="LSODA",
        rtol=1e-8,
        atol=1e-10,
        max_step=0.005,
    )
    xs = np.arange(0.0, 180.0, 0.05)
    ys, psis = np.interp(xs, sol.y[0], sol.y[1]), np.interp(xs, sol.y[0], sol.y[2])
    assert cone_hits(xs, ys, psis, LENGTH_M, WIDTH_M, course) != []


# ---- speed controller (eq. 6) --------------------------------------------------------


def test_speed_control_steady_state() -> None:
    """m v̇ = M_A/r − (c_rr m g + ½ ρ c_w A v²): the P law settles where
    k_A (v_soll − v) = r F(v), below v_soll (no integral action)."""
    m, r, crr, cwa, rho, g = 1650.0, 0.31, 0.012, 0.32 * 2.4, 1.2, 9.81
    k_a, v_soll = 800.0, 80.0 / 3.6

    def resistance(v: float) -> float:
        return crr * m * g + 0.5 * rho * cwa * v * v

    def f(_t: float, z: np.ndarray) -> list[float]:
        v = float(z[0])
        return [(speed_control(v, v_soll, k_a, 3000.0, 8000.0) / r - resistance(v)) / m]

    sol = solve_ivp(f, (0.0, 120.0), [15.0], method="LSODA", rtol=1e-10, atol=1e-12)
    v_end = float(sol.y[0, -1])
    # analytic: k_a (v_soll − v) = r (a + b v²)
    a, b = crr * m * g, 0.5 * rho * cwa
    v_ss = (-k_a + math.sqrt(k_a**2 + 4 * r * b * (k_a * v_soll - r * a))) / (2 * r * b)
    assert v_end == pytest.approx(v_ss, abs=1e-6)
    assert v_soll - v_end == pytest.approx(r * resistance(v_ss) / k_a, rel=1e-9)
    assert 0.05 < v_soll - v_end < 0.2  # ≈ 0.12 m/s below the target


def test_speed_control_limits() -> None:
    assert speed_control(10.0, 30.0, 1000.0, max_drive_Nm=2500.0) == 2500.0
    assert speed_control(30.0, 10.0, 1000.0, max_brake_Nm=3000.0) == -3000.0
    assert speed_control(20.0, 21.0, 1000.0, 2500.0, 3000.0) == 1000.0

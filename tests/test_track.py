"""Target trace and the ISO 3888-1 double lane change course (plant/track.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from steer_sil.plant.track import (
    Iso3888Course,
    Straight,
    TargetTrace,
    Transition,
    cone_hits,
)

TOURAN_WIDTH_M = 1.794  # VW Touran 1T (docs/model-reference.md worked example)
TOURAN_LENGTH_M = 4.39  # estimate: Touran 1T body length ≈ 4.39 m


@pytest.fixture(scope="module")
def course() -> Iso3888Course:
    return Iso3888Course(TOURAN_WIDTH_M)


# ---- course geometry -----------------------------------------------------------------


def test_lane_widths_and_offsets_from_vehicle_width(course: Iso3888Course) -> None:
    a, b, c = (course.section(n) for n in "ABC")
    assert a.width_m == pytest.approx(2.2234, abs=1e-12)
    assert b.width_m == pytest.approx(2.4028, abs=1e-12)
    assert c.width_m == pytest.approx(2.5822, abs=1e-12)
    # lane A centred on y = 0; 3.5 m between the right-hand rows of A and B;
    # lane C's right-hand row in line with A's
    assert a.y_centre_m == pytest.approx(0.0, abs=1e-12)
    assert b.y_right_m - a.y_right_m == pytest.approx(3.5, abs=1e-12)
    assert b.y_centre_m == pytest.approx(3.5 + (2.4028 - 2.2234) / 2, abs=1e-12)
    assert c.y_right_m == pytest.approx(a.y_right_m, abs=1e-12)
    # lengths: entry 50, A 15, 30, B 25, 25, C 15
    assert (a.x_start_m, a.x_end_m) == pytest.approx((50.0, 65.0))
    assert (b.x_start_m, b.x_end_m) == pytest.approx((95.0, 120.0))
    assert (c.x_start_m, c.x_end_m) == pytest.approx((145.0, 160.0))
    assert course.trace.length_m > 160.0 + 50.0


def test_cone_rows_lie_on_the_lane_bounds(course: Iso3888Course) -> None:
    for sec in course.sections:
        for side, y_row in (("right", sec.y_right_m), ("left", sec.y_left_m)):
            row = [k for k in course.cones if k.lane == sec.name and k.side == side]
            xs = np.array([k.x_m for k in row])
            assert all(k.y_m == y_row for k in row)
            assert xs[0] == sec.x_start_m and xs[-1] == pytest.approx(sec.x_end_m)
            gaps = np.diff(xs)
            assert np.all(gaps <= course.cone_spacing_m + 1e-12)
            assert np.allclose(gaps, gaps[0])
    # 15 m at ≤ 2.5 m → 7 cones per row; 25 m → 11
    assert sum(k.lane == "A" for k in course.cones) == 2 * 7
    assert sum(k.lane == "B" for k in course.cones) == 2 * 11
    assert course.cone_array().shape == (len(course.cones), 2)


def test_course_validation_names_field_value_and_range() -> None:
    with pytest.raises(
        ValueError, match=r"^Iso3888Course\.vehicle_width_m must be in \(0\.5, 3\.5\] m, got 0\.3$"
    ):
        Iso3888Course(0.3)
    with pytest.raises(
        ValueError,
        match=r"^Iso3888Course\.lane_c_length_m must be >= 15 m \(ISO 3888-1\), got 12\.0$",
    ):
        Iso3888Course(1.8, lane_c_length_m=12.0)


# ---- target trace --------------------------------------------------------------------


def test_trace_runs_through_the_lane_centres(course: Iso3888Course) -> None:
    tr = course.trace
    for sec in course.sections:
        for x in np.linspace(sec.x_start_m, sec.x_end_m, 7):
            # the trace is a graph over x: find s by projection of (x, centre)
            s = tr.project(x, sec.y_centre_m, x)
            px, py = tr.point(s)
            assert px == pytest.approx(x, abs=1e-9)
            assert py == pytest.approx(sec.y_centre_m, abs=1e-9)
            assert tr.heading(s) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("blend", ["quintic", "cosine"])
def test_trace_is_c1_through_the_transitions(blend: str) -> None:
    course = Iso3888Course(TOURAN_WIDTH_M, blend=blend)  # type: ignore[arg-type]
    tr = course.trace
    ds = 0.01
    s = np.arange(0.0, tr.length_m, ds)
    x, y, h, k = tr.sample(s)
    step = np.hypot(np.diff(x), np.diff(y))
    # position: continuous, and s is the arc length (each step is ds long)
    assert np.max(np.abs(step - ds)) < 1e-6
    # heading: continuous and equal to the direction of the position increments
    assert np.max(np.abs(np.diff(h))) <= 1.01 * np.max(np.abs(k)) * ds  # no jumps
    chord_heading = np.arctan2(np.diff(y), np.diff(x))
    assert np.max(np.abs(chord_heading - 0.5 * (h[:-1] + h[1:]))) < 5e-5  # rad
    # curvature: the heading's derivative (the cosine blend's curvature jumps at
    # the joints, so there the finite difference is compared away from them)
    err = np.abs(np.gradient(h, s) - k)
    if blend == "cosine":
        err[np.min(np.abs(x[:, None] - np.array([65.0, 95.0, 120.0, 145.0])), axis=1) < 0.2] = 0.0
    assert np.max(err) < 0.03 * np.max(np.abs(k))
    # the sharper bend is B → C: 3.4103 m over 25 m; peak y'' = c·offset/length²
    # with c = 10/√3 (quintic) or π²/2 (cosine), reduced by (1 + y'²)^{3/2}
    c = 10.0 / math.sqrt(3.0) if blend == "quintic" else math.pi**2 / 2
    assert np.max(np.abs(k)) == pytest.approx(c * (3.5897 - 0.1794) / 25.0**2, rel=0.03)
    # the joints are at the lane ends, where the heading is zero from both sides
    for xj in (65.0, 95.0, 120.0, 145.0):
        sj = tr.project(xj, 0.0, xj)
        assert tr.heading(sj - 1e-3) == pytest.approx(0.0, abs=1e-4)
        assert tr.heading(sj + 1e-3) == pytest.approx(0.0, abs=1e-4)


def test_project_inverts_point(course: Iso3888Course) -> None:
    tr = course.trace
    rng = np.random.default_rng(3888)
    for s0, off, hint in zip(
        rng.uniform(1.0, tr.length_m - 1.0, 200),
        rng.uniform(-1.5, 1.5, 200),
        rng.uniform(-3.0, 3.0, 200),
    ):
        px, py = tr.point(s0)
        nx, ny = tr.normal(s0)
        s = tr.project(px + off * nx, py + off * ny, s0 + hint)
        assert s == pytest.approx(s0, abs=1e-6)
    # beyond the ends: straight extrapolation along the end tangents
    assert tr.project(-5.0, 0.0, 0.0) == pytest.approx(-5.0, abs=1e-9)
    assert tr.point(-5.0) == pytest.approx((-5.0, 0.0))


def test_polyline_trace_of_a_circle() -> None:
    r = 40.0
    a = np.linspace(0.0, math.pi, 2001)
    tr = TargetTrace.from_polyline(r * np.sin(a), r - r * np.cos(a))  # left turn
    s = 0.5 * tr.length_m
    assert tr.length_m == pytest.approx(math.pi * r, rel=1e-6)
    assert tr.curvature(s) == pytest.approx(1.0 / r, rel=1e-4)
    assert tr.tangent(s) == pytest.approx((0.0, 1.0), abs=1e-4)
    assert tr.normal(s) == pytest.approx((-1.0, 0.0), abs=1e-4)  # left of e_t, to the centre
    x, y = tr.point(s)
    assert (x, y) == pytest.approx((r, r), abs=1e-4)
    assert tr.project(x + 0.7, y, s + 3.0) == pytest.approx(s, abs=1e-3)


def test_segment_validation() -> None:
    with pytest.raises(
        ValueError, match=r"^Straight\.length_m must be a finite value > 0, got -1\.0$"
    ):
        Straight(-1.0)
    with pytest.raises(ValueError, match="blend"):
        Transition(10.0, 1.0, "linear")  # type: ignore[arg-type]


# ---- cone hits -----------------------------------------------------------------------


def test_centred_path_hits_nothing(course: Iso3888Course) -> None:
    s = np.arange(0.0, 200.0, 0.05)
    x, y, h, _ = course.trace.sample(s)
    assert cone_hits(x, y, h, TOURAN_LENGTH_M, TOURAN_WIDTH_M, course) == []


def test_straight_path_that_clips_lane_b_first_right_cone(course: Iso3888Course) -> None:
    """A straight diagonal that leaves lane A 5 cm inside its left bound and
    enters lane B 0.2 m right of its right bound: the front-right and then the
    rear-right corner cross lane B's right bound, and lane B's first right cone
    is inside the footprint. Nothing else."""
    a, b = course.section("A"), course.section("B")
    half_w = 0.5 * TOURAN_WIDTH_M
    e = 0.2
    # reference line y = y0 + m (x − 65); side lines offset by half_w / cos ψ
    m = 0.1
    for _ in range(50):
        off = half_w * math.sqrt(1.0 + m * m)
        y0 = a.y_left_m - 0.05 - off
        m = (b.y_right_m - e + off - y0) / 30.0
    psi = math.atan(m)
    xs = np.arange(64.0, 100.0, 0.02)
    ys = y0 + m * (xs - 65.0)
    hits = cone_hits(xs, ys, np.full_like(xs, psi), TOURAN_LENGTH_M, TOURAN_WIDTH_M, course)

    bounds = [h for h in hits if h.kind == "bound"]
    cones = [h for h in hits if h.kind == "cone"]
    assert [(h.lane, h.side, h.corner) for h in bounds] == [
        ("B", "right", "front-right"),
        ("B", "right", "rear-right"),
    ]
    for h in bounds:
        assert h.x_m == pytest.approx(95.0, abs=0.03)
        assert h.excess_m == pytest.approx(e, abs=0.003)
        assert h.x_first_m == pytest.approx(95.0, abs=0.03)
        assert h.x_last_m == pytest.approx(95.0 + e / m, abs=0.03)
    assert len(cones) == 1
    (hit,) = cones
    cone = course.cones[hit.cone_index]
    assert (cone.lane, cone.side, cone.x_m, cone.y_m) == ("B", "right", 95.0, b.y_right_m)
    assert hit.excess_m == pytest.approx(e * math.cos(psi), abs=1e-9)


def test_reference_point_offset_moves_the_footprint(course: Iso3888Course) -> None:
    """A car parked just behind lane A, 0.5 m right of its right-hand row:
    clean with the reference at the centre, a hit when the body extends 1 m
    further forward into lane A."""
    a = course.section("A")
    x = np.array([a.x_start_m - 0.5 * TOURAN_LENGTH_M - 0.5])
    y = np.array([a.y_right_m - 0.5])
    psi = np.zeros(1)
    assert cone_hits(x, y, psi, TOURAN_LENGTH_M, TOURAN_WIDTH_M, course) == []
    hits = cone_hits(x, y, psi, TOURAN_LENGTH_M, TOURAN_WIDTH_M, course, centre_ahead_m=1.0)
    assert [(h.kind, h.lane, h.side) for h in hits] == [
        ("bound", "A", "right"),
        ("cone", "A", "right"),
    ]
    assert hits[0].excess_m == pytest.approx(0.5 + 0.5 * TOURAN_WIDTH_M, abs=1e-12)
    assert hits[0].corner == "front-right"
    assert hits[1].x_m == a.x_start_m
    assert hits[1].excess_m == pytest.approx(0.5 * TOURAN_WIDTH_M - 0.5, abs=1e-12)

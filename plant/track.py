"""Target traces and the ISO 3888-1 double lane change course.

:class:`TargetTrace` is the plane curve C_t(s) of paper 000, section 2.4 (Fig. 5),
parameterised by its arc length s (m) in the inertial (E_x, E_y) plane. Its
frame at s is the unit tangent e_t(s) and the unit normal e_n(s), which points
to the **left** of e_t (e_n = e_z × e_t, ISO 8855: x forward, y left, z up).
The signed curvature κ = 1/ρ is positive when the trace turns left.

:class:`Iso3888Course` builds the ISO 3888-1 double lane change from the vehicle
width, and :func:`cone_hits` checks a driven path against it (post-processing).

Course coordinates: x along the course, y to the left, origin at the start of
the entry straight on the centre line of lane A; lane A starts at
x = ``entry_length_m``.

Pure: no I/O.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "Blend",
    "Cone",
    "ConeHit",
    "Iso3888Course",
    "LaneSection",
    "Straight",
    "TargetTrace",
    "Transition",
    "cone_hits",
]

FloatArray = npt.NDArray[np.float64]
Blend = Literal["quintic", "cosine"]


def _check_finite_positive(owner: str, name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{owner}.{name} must be a finite value > 0, got {value!r}")


# --------------------------------------------------------------------------------------
# Segments
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Straight:
    """A straight piece of ``length_m`` (m) along the current direction."""

    length_m: float

    def __post_init__(self) -> None:
        _check_finite_positive("Straight", "length_m", self.length_m)


@dataclass(frozen=True, slots=True)
class Transition:
    """A smooth lateral shift by ``offset_m`` (m, + left) over ``length_m`` (m).

    The lateral position over the local longitudinal coordinate u = ξ/length is
    ``offset_m · h(u)`` with

    - ``"quintic"``: h = 10u³ − 15u⁴ + 6u⁵ (slope and curvature zero at both
      ends: the trace is C² and its curvature continuous), the default;
    - ``"cosine"``: h = (1 − cos πu)/2 (slope zero at both ends: C¹; the
      curvature jumps by offset·π²/(2·length²) at the ends).

    The direction at both ends is the direction before the transition, so a
    chain of straights and transitions keeps one base direction.
    """

    length_m: float
    offset_m: float
    blend: Blend = "quintic"

    def __post_init__(self) -> None:
        _check_finite_positive("Transition", "length_m", self.length_m)
        if not math.isfinite(self.offset_m):
            raise ValueError(f"Transition.offset_m must be finite, got {self.offset_m!r}")
        if self.blend not in ("quintic", "cosine"):
            raise ValueError(f"Transition.blend must be 'quintic' or 'cosine', got {self.blend!r}")

    def shape(self, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """h(u), dh/du, d²h/du² for u in [0, 1] (dimensionless)."""
        if self.blend == "quintic":
            h = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
            dh = 30.0 * u**2 * (1.0 - u) ** 2
            ddh = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
        else:
            h = 0.5 - 0.5 * np.cos(np.pi * u)
            dh = 0.5 * np.pi * np.sin(np.pi * u)
            ddh = 0.5 * np.pi**2 * np.cos(np.pi * u)
        return h, dh, ddh


Segment = Straight | Transition


# --------------------------------------------------------------------------------------
# Target trace
# --------------------------------------------------------------------------------------


class TargetTrace:
    """A plane curve C_t(s) sampled at nodes of arc length s_i.

    Between nodes the position is the cubic Hermite interpolant of the node
    positions and unit tangents (C¹ in position), the heading and the curvature
    are interpolated linearly. Beyond both ends the trace continues as a straight
    line along the end tangent (κ = 0), so a preview point C_t(s + s_V) past the
    end is defined.

    Parameters
    ----------
    s_m, x_m, y_m, heading_rad, curvature_1pm : sequence of float, shape (n,)
        Node arc lengths (m, strictly increasing, n ≥ 2), positions (m), headings
        of e_t against E_x (rad, unwrapped: no jumps of 2π) and signed curvatures
        (1/m, + left). The caller keeps them consistent; the factories do.

    Notes
    -----
    Per-call work is pure Python floats (``bisect`` on a list of node
    arc lengths); the arrays are precomputed here. Measured (CPython 3.11,
    ISO 3888-1 trace with 2 101 nodes, best of 5 × 200 000 calls): ``point``
    0.6 µs, ``direction`` 0.44 µs, ``frame`` 1.1 µs, ``project`` 2.7 µs per call
    when the hint is the previous tick's s.
    """

    __slots__ = ("_c", "_h", "_k", "_n", "_s", "_sn", "_x", "_y", "length_m")

    def __init__(
        self,
        s_m: Sequence[float] | FloatArray,
        x_m: Sequence[float] | FloatArray,
        y_m: Sequence[float] | FloatArray,
        heading_rad: Sequence[float] | FloatArray,
        curvature_1pm: Sequence[float] | FloatArray,
    ) -> None:
        arrays = [
            np.asarray(a, dtype=np.float64) for a in (s_m, x_m, y_m, heading_rad, curvature_1pm)
        ]
        n = arrays[0].size
        if n < 2 or any(a.shape != (n,) for a in arrays):
            raise ValueError(
                f"TargetTrace needs 1-D node arrays of one length n >= 2, got shapes "
                f"{[a.shape for a in arrays]}"
            )
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise ValueError("TargetTrace node arrays must be finite")
        if not np.all(np.diff(arrays[0]) > 0.0):
            raise ValueError("TargetTrace.s_m must be strictly increasing")
        s, x, y, h, k = arrays
        self._n = n
        self._s: list[float] = s.tolist()
        self._x: list[float] = x.tolist()
        self._y: list[float] = y.tolist()
        self._h: list[float] = h.tolist()
        self._k: list[float] = k.tolist()
        self._c: list[tuple[float, float]] = list(zip(np.cos(h).tolist(), np.sin(h).tolist()))
        self._sn: FloatArray = s
        self.length_m: float = float(s[-1] - s[0])

    # ---- factories -------------------------------------------------------------------

    @classmethod
    def from_polyline(
        cls, x_m: Sequence[float] | FloatArray, y_m: Sequence[float] | FloatArray
    ) -> TargetTrace:
        """Trace through polyline vertices (m), s = 0 at the first vertex.

        The arc length is the chord length; headings and curvatures come from
        second-order finite differences over s. Sample densely (≲ 0.25 m) for a
        smooth trace; a coarse polyline gives a trace with corners smoothed only
        over one chord.
        """
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        if x.ndim != 1 or x.shape != y.shape or x.size < 2:
            raise ValueError(
                f"TargetTrace.from_polyline needs two 1-D arrays of one length >= 2, "
                f"got shapes {x.shape} and {y.shape}"
            )
        ds = np.hypot(np.diff(x), np.diff(y))
        if not np.all(ds > 0.0):
            raise ValueError("TargetTrace.from_polyline: consecutive vertices must differ")
        s = np.concatenate(([0.0], np.cumsum(ds)))
        if x.size == 2:
            h = np.full(2, math.atan2(y[1] - y[0], x[1] - x[0]))
            k = np.zeros(2)
        else:
            dx = np.gradient(x, s)
            dy = np.gradient(y, s)
            h = np.unwrap(np.arctan2(dy, dx))
            k = np.gradient(h, s)
        return cls(s, x, y, h, k)

    @classmethod
    def from_segments(
        cls,
        segments: Sequence[Segment],
        *,
        x0_m: float = 0.0,
        y0_m: float = 0.0,
        heading0_rad: float = 0.0,
        step_m: float = 0.1,
    ) -> TargetTrace:
        """Trace from straights and lateral transitions along one base direction.

        Each segment is sampled analytically (lateral offset, its slope and its
        second derivative over the base-direction coordinate ξ) at ≈ ``step_m``
        (m); arc length by Simpson's rule between samples, heading
        atan(dy/dξ) + heading0, curvature y''/(1 + y'²)^{3/2}.
        """
        if not segments:
            raise ValueError("TargetTrace.from_segments needs at least one segment")
        _check_finite_positive("TargetTrace.from_segments", "step_m", step_m)
        xis: list[FloatArray] = []
        ys: list[FloatArray] = []
        dys: list[FloatArray] = []
        ddys: list[FloatArray] = []
        xi0, lat0 = 0.0, 0.0
        for i, seg in enumerate(segments):
            n = max(2, math.ceil(seg.length_m / step_m) + 1)
            u = np.linspace(0.0, 1.0, n)
            if i > 0:
                u = u[1:]
            xi = xi0 + u * seg.length_m
            if isinstance(seg, Straight):
                lat = np.full_like(u, lat0)
                dlat = np.zeros_like(u)
                ddlat = np.zeros_like(u)
            else:
                h, dh, ddh = seg.shape(u)
                lat = lat0 + seg.offset_m * h
                dlat = seg.offset_m * dh / seg.length_m
                ddlat = seg.offset_m * ddh / seg.length_m**2
                lat0 += seg.offset_m
            xi0 += seg.length_m
            xis.append(xi)
            ys.append(lat)
            dys.append(dlat)
            ddys.append(ddlat)
        xi = np.concatenate(xis)
        lat = np.concatenate(ys)
        dlat = np.concatenate(dys)
        ddlat = np.concatenate(ddys)
        # Arc length: Simpson on each interval with the midpoint slope from the
        # Hermite cubic of (lat, dlat) — exact enough for the smooth blends.
        dxi = np.diff(xi)
        g = np.sqrt(1.0 + dlat**2)
        slope_mid = 1.5 * np.diff(lat) / dxi - 0.25 * (dlat[:-1] + dlat[1:])
        g_mid = np.sqrt(1.0 + slope_mid**2)
        s = np.concatenate(([0.0], np.cumsum(dxi / 6.0 * (g[:-1] + 4.0 * g_mid + g[1:]))))
        heading_local = np.arctan(dlat)
        kappa = ddlat / g**3
        c, sn = math.cos(heading0_rad), math.sin(heading0_rad)
        x = x0_m + c * xi - sn * lat
        y = y0_m + sn * xi + c * lat
        return cls(s, x, y, heading_local + heading0_rad, kappa)

    # ---- evaluation (hot path: pure floats) ------------------------------------------

    def _index(self, s: float) -> int:
        """Interval index i with s_i <= s < s_{i+1}, clipped to [0, n-2]."""
        i = bisect_right(self._s, s) - 1
        if i < 0:
            return 0
        return i if i < self._n - 1 else self._n - 2

    def point(self, s: float) -> tuple[float, float]:
        """Position C_t(s) (m, m) at arc length ``s`` (m)."""
        S = self._s
        if s <= S[0] or s >= S[-1]:
            j = 0 if s <= S[0] else self._n - 1
            c, sn = self._c[j]
            u = s - S[j]
            return self._x[j] + c * u, self._y[j] + sn * u
        i = self._index(s)
        L = S[i + 1] - S[i]
        t = (s - S[i]) / L
        t2 = t * t
        t3 = t2 * t
        h00 = 2.0 * t3 - 3.0 * t2 + 1.0
        h10 = t3 - 2.0 * t2 + t
        h01 = -2.0 * t3 + 3.0 * t2
        h11 = t3 - t2
        c0, s0 = self._c[i]
        c1, s1 = self._c[i + 1]
        x = h00 * self._x[i] + h10 * L * c0 + h01 * self._x[i + 1] + h11 * L * c1
        y = h00 * self._y[i] + h10 * L * s0 + h01 * self._y[i + 1] + h11 * L * s1
        return x, y

    def heading(self, s: float) -> float:
        """Heading of e_t against E_x (rad) at ``s`` (m), linear between nodes."""
        S = self._s
        if s <= S[0]:
            return self._h[0]
        if s >= S[-1]:
            return self._h[-1]
        i = self._index(s)
        w = (s - S[i]) / (S[i + 1] - S[i])
        return self._h[i] + w * (self._h[i + 1] - self._h[i])

    def tangent(self, s: float) -> tuple[float, float]:
        """Unit tangent e_t(s) (dimensionless)."""
        h = self.heading(s)
        return math.cos(h), math.sin(h)

    def normal(self, s: float) -> tuple[float, float]:
        """Unit normal e_n(s) = e_z × e_t, pointing to the left of e_t."""
        h = self.heading(s)
        return -math.sin(h), math.cos(h)

    def curvature(self, s: float) -> float:
        """Signed curvature 1/ρ (1/m, + left turn) at ``s`` (m); 0 beyond the ends."""
        S = self._s
        if s < S[0] or s > S[-1]:
            return 0.0
        i = self._index(s)
        w = (s - S[i]) / (S[i + 1] - S[i])
        return self._k[i] + w * (self._k[i + 1] - self._k[i])

    def frame(self, s: float) -> tuple[float, float, float, float, float]:
        """``(x, y, cos h, sin h, κ)`` at ``s`` in one call (m, m, -, -, 1/m).

        e_t = (cos h, sin h), e_n = (−sin h, cos h).
        """
        x, y = self.point(s)
        c, sn, k = self.direction(s)
        return x, y, c, sn, k

    def direction(self, s: float) -> tuple[float, float, float]:
        """``(cos h, sin h, κ)`` at ``s`` (m): e_t and the signed curvature (1/m), one search."""
        S = self._s
        if s < S[0] or s > S[-1]:
            c, sn = self._c[0 if s < S[0] else self._n - 1]
            return c, sn, 0.0
        i = self._index(s)
        w = (s - S[i]) / (S[i + 1] - S[i])
        h = self._h[i] + w * (self._h[i + 1] - self._h[i])
        return math.cos(h), math.sin(h), self._k[i] + w * (self._k[i + 1] - self._k[i])

    def project(self, x: float, y: float, s_hint: float) -> float:
        """Arc length s (m) of the point of the trace closest to (x, y) (m), near ``s_hint``.

        A local search, cheap when ``s_hint`` is the previous tick's answer: one
        Newton step from the hint picks the start interval, then a walk over the
        chords to the interval whose chord holds the foot of the perpendicular,
        then one Newton step on the interpolated curve (tangent and curvature).
        It finds the closest point of the branch around the hint, not
        necessarily the global one on a trace that folds back on itself
        (distance to another branch < 1/κ).
        Beyond the ends the result extrapolates along the end tangent.
        """
        # Newton step from the hint.
        px, py = self.point(s_hint)
        h = self.heading(s_hint)
        c, sn = math.cos(h), math.sin(h)
        s = s_hint + (x - px) * c + (y - py) * sn
        S = self._s
        X = self._x
        Y = self._y
        last = self._n - 2
        i = self._index(s)
        for _ in range(self._n):
            ax, ay = X[i], Y[i]
            bx, by = X[i + 1] - ax, Y[i + 1] - ay
            w = ((x - ax) * bx + (y - ay) * by) / (bx * bx + by * by)
            if w < 0.0 and i > 0:
                i -= 1
            elif w > 1.0 and i < last:
                i += 1
            else:
                break
        s = S[i] + w * (S[i + 1] - S[i])
        # Newton refinement on the curve: f(s) = (p - C(s))·e_t(s) = 0,
        # f'(s) = -(1 - κ (p - C)·e_n).
        px, py = self.point(s)
        c, sn, k = self.direction(s)
        rx, ry = x - px, y - py
        f = rx * c + ry * sn
        den = 1.0 - k * (-rx * sn + ry * c)
        return s + f / den if den > 0.1 else s + f

    # ---- vectorised (post-processing) ------------------------------------------------

    def sample(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(x, y, heading, curvature)`` arrays at arc lengths ``s`` (loops over points)."""
        out = np.empty((4, np.size(s)))
        for j, sj in enumerate(np.asarray(s, dtype=np.float64).ravel().tolist()):
            px, py = self.point(sj)
            out[:, j] = (px, py, self.heading(sj), self.curvature(sj))
        return out[0], out[1], out[2], out[3]

    @property
    def s_nodes_m(self) -> FloatArray:
        """Node arc lengths (m), shape (n,) (a copy)."""
        return np.array(self._sn, dtype=np.float64)


# --------------------------------------------------------------------------------------
# ISO 3888-1
# --------------------------------------------------------------------------------------

Side = Literal["left", "right"]


@dataclass(frozen=True, slots=True)
class LaneSection:
    """One coned lane of the course: x in [x_start_m, x_end_m], y in [y_right_m, y_left_m] (m)."""

    name: str
    x_start_m: float
    x_end_m: float
    y_right_m: float
    y_left_m: float

    @property
    def width_m(self) -> float:
        """Lane width between the cone rows (m)."""
        return self.y_left_m - self.y_right_m

    @property
    def y_centre_m(self) -> float:
        """Lateral position of the lane centre (m)."""
        return 0.5 * (self.y_left_m + self.y_right_m)


@dataclass(frozen=True, slots=True)
class Cone:
    """A cone at (x_m, y_m) (m), in ``lane``'s ``side`` row."""

    x_m: float
    y_m: float
    lane: str
    side: Side


@dataclass(frozen=True, slots=True)
class Iso3888Course:
    """ISO 3888-1 double lane change, dimensioned from the vehicle width b.

    Section lengths and widths (ISO 3888-1, "Passenger cars — Test track for a
    severe lane-change manoeuvre — Part 1: Double lane-change"; the values as
    given in ``docs/model-reference.md``):

    ====  ==========  =============  ====================================
    lane  length (m)  width (m)      lateral position
    ====  ==========  =============  ====================================
    A     15          1.1·b + 0.25   centred on y = 0
    A→B   30          —              transition
    B     25          1.2·b + 0.25   right cone row 3.5 m left of A's
    B→C   25          —              transition
    C     ≥ 15        1.3·b + 0.25   right cone row in line with A's
    ====  ==========  =============  ====================================

    The 3.5 m offset is implemented as ISO 3888-1 dimensions it (per the issue;
    the standard's figure itself was not at hand to re-check): between the
    **right-hand cone rows** of lane A and lane B (so the lane centres are
    3.5 + (w_B − w_A)/2 apart, 3.5897 m for b = 1.794 m). Lane C's right-hand
    row is in line with lane A's, the standard's layout (its centre lies
    (w_C − w_A)/2 left of A's). Other readings exist: Project Chrono's
    ``demo_VEH_HMMWV_DoubleLaneChange`` puts lane B's right row 3.5 m from lane
    A's *centre line*; set ``lane_b_offset_m`` to reproduce another convention.

    Cones are **not** at the standard's individual stations: each row has cones
    evenly spaced at most ``cone_spacing_m`` apart from the section start to the
    section end inclusive (the ends are always coned). The lane bounds used by
    :func:`cone_hits` are the straight lines through the cone centres (cone size
    neglected).

    Parameters
    ----------
    vehicle_width_m : float
        b (m), in (0.5, 3.5].
    entry_length_m : float
        Straight before lane A (m) for the car to settle at the test speed;
        default 50 m (≈ 2.3 s at 80 km/h).
    lane_c_length_m : float
        Length of lane C (m), ≥ 15 (the standard's minimum), default 15.
    runout_length_m : float
        Straight trace after lane C (m), default 50.
    lane_b_offset_m : float
        Lateral offset of lane B's right cone row from lane A's (m), default 3.5.
        Positive: lane change to the left.
    cone_spacing_m : float
        Largest spacing of the cones in a row (m), default 2.5.
    blend : {"quintic", "cosine"}
        Shape of the target trace in the two transitions (see :class:`Transition`).
    trace_step_m : float
        Node spacing of the target trace (m), default 0.1.

    Attributes
    ----------
    sections : tuple of LaneSection
        Lanes A, B, C.
    cones : tuple of Cone
        Both rows of every lane, lane by lane, right row first, in x order.
    trace : TargetTrace
        Through the lane centres: entry straight and lane A on y = 0, transition
        over the full 30 m, lane B centre, transition over the full 25 m, lane C
        centre to the end of the run-out. s = 0 at x = 0.
    """

    vehicle_width_m: float
    entry_length_m: float = 50.0
    lane_c_length_m: float = 15.0
    runout_length_m: float = 50.0
    lane_b_offset_m: float = 3.5
    cone_spacing_m: float = 2.5
    blend: Blend = "quintic"
    trace_step_m: float = 0.1
    sections: tuple[LaneSection, ...] = field(init=False, repr=False, compare=False)
    cones: tuple[Cone, ...] = field(init=False, repr=False, compare=False)
    trace: TargetTrace = field(init=False, repr=False, compare=False)

    LANE_A_LENGTH_M = 15.0
    TRANSITION_AB_M = 30.0
    LANE_B_LENGTH_M = 25.0
    TRANSITION_BC_M = 25.0

    def __post_init__(self) -> None:
        b = self.vehicle_width_m
        if not (math.isfinite(b) and 0.5 < b <= 3.5):
            raise ValueError(f"Iso3888Course.vehicle_width_m must be in (0.5, 3.5] m, got {b!r}")
        if not (math.isfinite(self.entry_length_m) and self.entry_length_m >= 0.0):
            raise ValueError(
                f"Iso3888Course.entry_length_m must be >= 0 m, got {self.entry_length_m!r}"
            )
        if not (math.isfinite(self.lane_c_length_m) and self.lane_c_length_m >= 15.0):
            raise ValueError(
                "Iso3888Course.lane_c_length_m must be >= 15 m (ISO 3888-1), "
                f"got {self.lane_c_length_m!r}"
            )
        if not (math.isfinite(self.runout_length_m) and self.runout_length_m >= 0.0):
            raise ValueError(
                f"Iso3888Course.runout_length_m must be >= 0 m, got {self.runout_length_m!r}"
            )
        if not (math.isfinite(self.lane_b_offset_m) and abs(self.lane_b_offset_m) <= 10.0):
            raise ValueError(
                f"Iso3888Course.lane_b_offset_m must be within ±10 m, got {self.lane_b_offset_m!r}"
            )
        if not (math.isfinite(self.cone_spacing_m) and 0.1 <= self.cone_spacing_m <= 25.0):
            raise ValueError(
                f"Iso3888Course.cone_spacing_m must be in [0.1, 25] m, got {self.cone_spacing_m!r}"
            )
        if self.blend not in ("quintic", "cosine"):
            raise ValueError(
                f"Iso3888Course.blend must be 'quintic' or 'cosine', got {self.blend!r}"
            )
        if not (math.isfinite(self.trace_step_m) and 0.01 <= self.trace_step_m <= 1.0):
            raise ValueError(
                f"Iso3888Course.trace_step_m must be in [0.01, 1] m, got {self.trace_step_m!r}"
            )

        w_a, w_b, w_c = 1.1 * b + 0.25, 1.2 * b + 0.25, 1.3 * b + 0.25
        xa0 = self.entry_length_m
        xa1 = xa0 + self.LANE_A_LENGTH_M
        xb0 = xa1 + self.TRANSITION_AB_M
        xb1 = xb0 + self.LANE_B_LENGTH_M
        xc0 = xb1 + self.TRANSITION_BC_M
        xc1 = xc0 + self.lane_c_length_m
        ya_r = -0.5 * w_a
        yb_r = ya_r + self.lane_b_offset_m
        yc_r = ya_r
        sections = (
            LaneSection("A", xa0, xa1, ya_r, ya_r + w_a),
            LaneSection("B", xb0, xb1, yb_r, yb_r + w_b),
            LaneSection("C", xc0, xc1, yc_r, yc_r + w_c),
        )
        cones: list[Cone] = []
        for sec in sections:
            n = math.ceil((sec.x_end_m - sec.x_start_m) / self.cone_spacing_m - 1e-9) + 1
            xs = np.linspace(sec.x_start_m, sec.x_end_m, n).tolist()
            cones += [Cone(xc, sec.y_right_m, sec.name, "right") for xc in xs]
            cones += [Cone(xc, sec.y_left_m, sec.name, "left") for xc in xs]

        a, bb, c = (sec.y_centre_m for sec in sections)
        segs: list[Segment] = []
        if xa1 > 0.0:
            segs.append(Straight(xa1))
        segs += [
            Transition(self.TRANSITION_AB_M, bb - a, self.blend),
            Straight(self.LANE_B_LENGTH_M),
            Transition(self.TRANSITION_BC_M, c - bb, self.blend),
            Straight(self.lane_c_length_m + self.runout_length_m),
        ]
        trace = TargetTrace.from_segments(segs, y0_m=a, step_m=self.trace_step_m)
        object.__setattr__(self, "sections", sections)
        object.__setattr__(self, "cones", tuple(cones))
        object.__setattr__(self, "trace", trace)

    def section(self, name: str) -> LaneSection:
        """The lane section called ``name`` ("A", "B" or "C")."""
        for sec in self.sections:
            if sec.name == name:
                return sec
        raise KeyError(f"no lane section {name!r}; expected one of 'A', 'B', 'C'")

    def cone_array(self) -> FloatArray:
        """Cone positions as an array of shape (n_cones, 2) (m), order of :attr:`cones`."""
        return np.array([(c.x_m, c.y_m) for c in self.cones], dtype=np.float64)


# --------------------------------------------------------------------------------------
# Cone hits
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ConeHit:
    """One violation of the course by the vehicle footprint.

    ``kind == "bound"``: footprint corners outside a lane's bound on ``side``
    over a contiguous run of samples; ``x_m`` is the corner's x at the largest
    excursion, ``excess_m`` that excursion (m, > 0), ``x_first_m``/``x_last_m``
    the x range of the offending corners over the run, ``sample`` the sample
    index of the largest excursion, ``corner`` the footprint corner there
    ("front-left", "front-right", "rear-right", "rear-left"). The front and the
    rear corner crossing the same bound one after the other are two runs.

    ``kind == "cone"``: cone number ``cone_index`` of :attr:`Iso3888Course.cones`
    lies inside the footprint; ``x_m`` is the cone's x, ``excess_m`` its deepest
    penetration (distance to the nearest footprint edge, m), ``sample`` where,
    ``x_first_m``/``x_last_m`` the reference-point x range over which the cone
    is inside.
    """

    kind: Literal["bound", "cone"]
    lane: str
    side: Side
    x_m: float
    excess_m: float
    sample: int
    x_first_m: float
    x_last_m: float
    cone_index: int = -1
    corner: str = ""


_CORNERS = ("front-left", "front-right", "rear-right", "rear-left")


def _runs(mask: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Start/stop index pairs (stop exclusive) of the True runs of ``mask``."""
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def cone_hits(
    xs: Sequence[float] | FloatArray,
    ys: Sequence[float] | FloatArray,
    psis: Sequence[float] | FloatArray,
    length_m: float,
    width_m: float,
    course: Iso3888Course,
    *,
    centre_ahead_m: float = 0.0,
) -> list[ConeHit]:
    """Check a driven path against the lane bounds and the cones of ``course``.

    The footprint is a length × width rectangle aligned with the vehicle's
    longitudinal axis e_x = (cos ψ, sin ψ). The path gives the **reference
    point** (the point whose (x, y) the vehicle model reports, e.g. the CG);
    the rectangle's geometric centre is ``centre_ahead_m`` ahead of it along e_x
    (0: the reference point is the geometric centre; for a CG reference, the
    distance from the CG forward to the middle of the bodywork).

    Parameters
    ----------
    xs, ys, psis : array_like, shape (n,)
        Reference-point positions (m) and yaw angles (rad) of the sampled path.
        Sample finely enough (≲ 0.1 m of travel) for the corner check.
    length_m, width_m : float
        Footprint length and width (m).
    course : Iso3888Course
    centre_ahead_m : float
        Offset of the footprint centre ahead of the reference point (m).

    Returns
    -------
    list of ConeHit
        Bound hits (per lane, side and contiguous run of samples in which any
        corner inside the lane's x range is beyond the bound), then cone hits
        (per cone ever inside the footprint). Empty: a clean run.
    """
    x = np.asarray(xs, dtype=np.float64).ravel()
    y = np.asarray(ys, dtype=np.float64).ravel()
    psi = np.asarray(psis, dtype=np.float64).ravel()
    if not (x.shape == y.shape == psi.shape) or x.size == 0:
        raise ValueError(
            f"cone_hits needs xs, ys, psis of one non-zero length, got {x.shape}, "
            f"{y.shape}, {psi.shape}"
        )
    _check_finite_positive("cone_hits", "length_m", length_m)
    _check_finite_positive("cone_hits", "width_m", width_m)
    c, s = np.cos(psi), np.sin(psi)
    cx = x + centre_ahead_m * c
    cy = y + centre_ahead_m * s
    hl, hw = 0.5 * length_m, 0.5 * width_m
    # corners: (n, 4); ±length along e_x, ±width along e_y = (-sin, cos)
    lon = np.array([hl, hl, -hl, -hl])
    lat = np.array([hw, -hw, -hw, hw])
    kx = cx[:, None] + c[:, None] * lon - s[:, None] * lat
    ky = cy[:, None] + s[:, None] * lon + c[:, None] * lat

    hits: list[ConeHit] = []
    for sec in course.sections:
        inside = (kx >= sec.x_start_m) & (kx <= sec.x_end_m)
        for side, excess in (
            ("right", sec.y_right_m - ky),
            ("left", ky - sec.y_left_m),
        ):
            exc = np.where(inside, excess, -np.inf)
            worst = exc.max(axis=1)
            for i0, i1 in _runs(worst > 0.0):
                run = exc[i0:i1]
                j = int(np.argmax(worst[i0:i1]))
                k = int(np.argmax(run[j]))
                xk = kx[i0:i1][run > 0.0]
                hits.append(
                    ConeHit(
                        kind="bound",
                        lane=sec.name,
                        side=side,  # type: ignore[arg-type]
                        x_m=float(kx[i0 + j, k]),
                        excess_m=float(worst[i0 + j]),
                        sample=i0 + j,
                        x_first_m=float(xk.min()),
                        x_last_m=float(xk.max()),
                        corner=_CORNERS[k],
                    )
                )

    cones = course.cone_array()
    # cone positions in each sample's body frame relative to the footprint centre
    dx = cones[None, :, 0] - cx[:, None]
    dy = cones[None, :, 1] - cy[:, None]
    u = c[:, None] * dx + s[:, None] * dy
    v = -s[:, None] * dx + c[:, None] * dy
    depth = np.minimum(hl - np.abs(u), hw - np.abs(v))  # > 0 inside
    best = depth.max(axis=0)
    for ci in np.flatnonzero(best > 0.0).tolist():
        cone = course.cones[ci]
        col = depth[:, ci]
        j = int(np.argmax(col))
        xin = np.flatnonzero(col > 0.0)
        hits.append(
            ConeHit(
                kind="cone",
                lane=cone.lane,
                side=cone.side,
                x_m=cone.x_m,
                excess_m=float(col[j]),
                sample=j,
                x_first_m=float(x[xin.min()]),
                x_last_m=float(x[xin.max()]),
                cone_index=ci,
            )
        )
    return hits

"""Tests of steer_sil.ecu.support_map: bilinear interpolation, symmetry, clamping, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from steer_sil.ecu.support_map import SupportMap

MH = (0.0, 1.0, 3.0)
V = (0.0, 50.0, 100.0)
TAB = (
    (0.0, 10.0, 40.0),  # v = 0
    (0.0, 6.0, 20.0),  # v = 50
    (0.0, 2.0, 8.0),  # v = 100
)


@pytest.fixture
def smap() -> SupportMap:
    return SupportMap(MH, V, TAB)


@pytest.mark.parametrize(
    ("mh", "v", "expected"),
    [(MH[i], V[j], TAB[j][i]) for i in range(3) for j in range(3)],
)
def test_grid_points(smap: SupportMap, mh: float, v: float, expected: float) -> None:
    assert smap.evaluate(mh, v) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("mh", "v", "expected"),
    [
        # along M_H at v = 0: 10 + (40 - 10) * (2 - 1) / 2 = 25
        (2.0, 0.0, 25.0),
        # along v at M_H = 1: 10 + (6 - 10) * 25 / 50 = 8
        (1.0, 25.0, 8.0),
        # cell centre (M_H 1..3, v 50..100) at (2, 75): mean of 6, 20, 2, 8 = 9
        (2.0, 75.0, 9.0),
        # (0.5, 10): tx = 0.5, ty = 0.2: a = 5, b = 3, 5 + 0.2 * (3 - 5) = 4.6
        (0.5, 10.0, 4.6),
        # (2.5, 60): tx = 0.75, ty = 0.2: a = 6 + 0.75*14 = 16.5, b = 2 + 0.75*6 = 6.5
        # → 16.5 + 0.2 * (6.5 - 16.5) = 14.5
        (2.5, 60.0, 14.5),
    ],
    ids=["mh-edge", "v-edge", "centre", "cell00", "cell11"],
)
def test_bilinear_between(smap: SupportMap, mh: float, v: float, expected: float) -> None:
    assert smap.evaluate(mh, v) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("mh", [0.3, 1.0, 2.5, 3.0, 7.0])
@pytest.mark.parametrize("v", [0.0, 33.0, 100.0, 180.0])
def test_odd_symmetry(smap: SupportMap, mh: float, v: float) -> None:
    assert smap.evaluate(-mh, v) == -smap.evaluate(mh, v)


def test_zero_hand_torque_gives_zero(smap: SupportMap) -> None:
    assert smap.evaluate(0.0, 0.0) == 0.0
    assert smap.evaluate(-0.0, 70.0) == 0.0


def test_clamping(smap: SupportMap) -> None:
    assert smap.evaluate(10.0, 0.0) == 40.0  # beyond last M_H
    assert smap.evaluate(-10.0, 0.0) == -40.0
    assert smap.evaluate(1.0, 250.0) == 2.0  # beyond last v → last row
    assert smap.evaluate(10.0, 250.0) == 8.0
    assert smap.evaluate(2.0, -25.0) == smap.evaluate(2.0, 25.0)  # v < 0 → |v|


def test_non_finite_input_rejected(smap: SupportMap) -> None:
    with pytest.raises(ValueError, match=r"^support map: inputs must be finite, got M_H = nan"):
        smap.evaluate(math.nan, 0.0)


def test_vectorised_matches_scalar(smap: SupportMap) -> None:
    rng = np.random.default_rng(1)
    mh = rng.uniform(-5.0, 5.0, 200)
    v = rng.uniform(-20.0, 200.0, 200)
    vec = smap(mh, v)
    assert vec.shape == (200,)
    np.testing.assert_allclose(vec, [smap.evaluate(a, b) for a, b in zip(mh, v, strict=True)])
    grid = smap(np.linspace(0, 3, 4)[None, :], np.array([[0.0], [100.0]]))
    assert grid.shape == (2, 4)


def test_stored_as_tuples() -> None:
    m = SupportMap([0, 1], [0, 10], [[0, 2], [0, 1]])  # type: ignore[arg-type]
    assert m.hand_torque_Nm == (0.0, 1.0)
    assert m.support_Nm == ((0.0, 2.0), (0.0, 1.0))
    assert isinstance(m.support_Nm[0][1], float)


@pytest.mark.parametrize(
    ("mh", "v", "tab", "kw", "message"),
    [
        (
            (0.0, 1.0, 1.0),
            V,
            TAB,
            {},
            "support map: hand_torque_Nm axis must be strictly increasing, got [0, 1, 1]",
        ),
        (
            MH,
            (0.0, 60.0, 50.0),
            TAB,
            {},
            "support map: vehicle_speed_kph axis must be strictly increasing, got [0, 60, 50]",
        ),
        (
            (0.5, 1.0, 3.0),
            V,
            TAB,
            {},
            "support map: hand_torque_Nm axis must start at 0 N·m, got 0.5",
        ),
        (
            MH,
            (10.0, 50.0, 100.0),
            TAB,
            {},
            "support map: vehicle_speed_kph axis must start at 0 km/h, got 10",
        ),
        (
            (0.0,),
            (0.0,),
            ((0.0,),),
            {},
            "support map: hand_torque_Nm axis needs at least 2 breakpoints, got 1",
        ),
        (
            (0.0, math.inf, 3.0),
            V,
            TAB,
            {},
            "support map: hand_torque_Nm axis must be finite, got [0, inf, 3]",
        ),
        (
            MH,
            V,
            TAB[:2],
            {},
            "support map: support_Nm must have 3 rows (one per vehicle speed), got 2",
        ),
        (
            MH,
            V,
            (TAB[0], (0.0, 6.0), TAB[2]),
            {},
            "support map: support_Nm row 1 (v = 50 km/h) must have 3 values "
            "(one per hand torque), got 2",
        ),
        (
            MH,
            V,
            (TAB[0], (1.0, 6.0, 20.0), TAB[2]),
            {},
            "support map: support_Nm at (M_H = 0 N·m, v = 50 km/h) must be 0, got 1",
        ),
        (
            MH,
            V,
            (TAB[0], (0.0, 6.0, 5.0), ((0.0, 2.0, 4.0))),
            {},
            "support map: support_Nm must be non-decreasing in hand torque, but at v = 50 km/h "
            "it falls from 6 N·m at M_H = 1 N·m to 5 N·m at M_H = 3 N·m",
        ),
        (
            MH,
            V,
            (TAB[0], TAB[1], (0.0, 7.0, 8.0)),
            {},
            "support map: support_Nm must be non-increasing in vehicle speed, but at M_H = 1 N·m "
            "it rises from 6 N·m at v = 50 km/h to 7 N·m at v = 100 km/h",
        ),
        (
            MH,
            V,
            ((0.0, 10.0, math.nan), TAB[1], TAB[2]),
            {},
            "support map: support_Nm at (M_H = 3 N·m, v = 0 km/h) must be finite and within "
            "[0, 150] N·m, got nan",
        ),
        (
            MH,
            V,
            ((0.0, 10.0, 40.0), TAB[1], TAB[2]),
            {"max_support_Nm": 30.0},
            "support map: support_Nm at (M_H = 3 N·m, v = 0 km/h) must be finite and within "
            "[0, 30] N·m, got 40",
        ),
        (
            MH,
            V,
            ((0.0, -1.0, 40.0), TAB[1], TAB[2]),
            {},
            "support map: support_Nm at (M_H = 1 N·m, v = 0 km/h) must be finite and within "
            "[0, 150] N·m, got -1",
        ),
        (
            MH,
            V,
            TAB,
            {"max_support_Nm": 0.0},
            "support map: max_support_Nm must be finite and > 0 N·m, got 0",
        ),
    ],
    ids=[
        "mh-not-increasing",
        "v-not-increasing",
        "mh-start",
        "v-start",
        "too-few",
        "axis-inf",
        "rows",
        "row-length",
        "zero-at-origin",
        "decreasing-in-mh",
        "increasing-in-v",
        "nan",
        "above-max",
        "negative",
        "max-support",
    ],
)
def test_validation_errors(
    mh: tuple[float, ...],
    v: tuple[float, ...],
    tab: tuple[tuple[float, ...], ...],
    kw: dict[str, float],
    message: str,
) -> None:
    with pytest.raises(ValueError) as excinfo:
        SupportMap(mh, v, tab, **kw)
    assert str(excinfo.value) == message


def test_frozen(smap: SupportMap) -> None:
    with pytest.raises(AttributeError):
        smap.max_support_Nm = 1.0  # type: ignore[misc]


def test_doctests() -> None:
    import doctest

    import steer_sil.ecu.support_map

    assert doctest.testmod(steer_sil.ecu.support_map).failed == 0

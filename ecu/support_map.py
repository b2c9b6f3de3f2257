"""Characteristic field of the support torque, M*_E(M_H, v).

The support map gives the desired support torque M*_E at the steering pinion
(N·m) from the driver's hand torque M_H at the torsion bar (N·m) and the vehicle
speed v (km/h), as in paper 000, section 2.5 and Fig. 6: the assist rises with
the hand torque and falls with the vehicle speed. The motor torque reference is
then m*_E = i·M*_E (see :mod:`steer_sil.ecu.calibration`).

The table is stored for M_H >= 0 only and applied odd-symmetric in M_H,
M*_E(-M_H, v) = -M*_E(M_H, v). Between breakpoints it is interpolated
bilinearly; outside the grid it is clamped (|M_H| beyond the last breakpoint
gives the last value, v beyond the last breakpoint gives the last row, and a
negative speed is used as |v|).

Layout of ``support_Nm``: **one row per vehicle-speed breakpoint**, each row
holding one value per hand-torque breakpoint, so ``support_Nm[j][i]`` is
M*_E(hand_torque_Nm[i], vehicle_speed_kph[j]). That is how the TOML calibration
reads best (one line per speed).

:meth:`SupportMap.evaluate` is the per-cycle scalar path (pure Python floats,
``bisect`` on tuples, ≈1 µs); :meth:`SupportMap.__call__` is a vectorised
numpy version for plots and sweeps.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["SupportMap"]


def _fmt(x: float) -> str:
    """Format a number compactly for error messages."""
    return f"{x:g}"


def _fmt_axis(axis: Sequence[float]) -> str:
    return "[" + ", ".join(_fmt(a) for a in axis) + "]"


def _to_float_tuple(name: str, values: Sequence[float]) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in values)
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"support map: {name} must be a sequence of numbers, got {values!r}"
        ) from e


def _cell(axis: Sequence[float], x: float) -> tuple[int, float]:
    """The grid cell of ``x`` (≥ ``axis[0]``) on an ascending axis and the fraction into it;
    beyond the last point the last cell at fraction 1 (the map is held constant there).

    >>> _cell((0.0, 1.0, 3.0), 2.0), _cell((0.0, 1.0, 3.0), 5.0)
    ((1, 0.5), (1, 1.0))
    """
    if x >= axis[-1]:
        return len(axis) - 2, 1.0
    i = bisect_right(axis, x) - 1
    return i, (x - axis[i]) / (axis[i + 1] - axis[i])


@dataclass(frozen=True, slots=True)
class SupportMap:
    """Characteristic field M*_E(M_H, v) with odd symmetry in M_H.

    Parameters
    ----------
    hand_torque_Nm : sequence of float, shape (n,)
        Hand-torque breakpoints M_H in N·m; strictly increasing, starting at 0,
        at least 2 values.
    vehicle_speed_kph : sequence of float, shape (m,)
        Vehicle-speed breakpoints v in km/h; strictly increasing, starting at 0,
        at least 2 values.
    support_Nm : sequence of sequences of float, shape (m, n)
        Support torque M*_E in N·m at the steering pinion, **one row per vehicle
        speed**: ``support_Nm[j][i]`` = M*_E(``hand_torque_Nm[i]``,
        ``vehicle_speed_kph[j]``). Must be 0 at M_H = 0, non-decreasing in M_H,
        non-increasing in v, finite and within [0, ``max_support_Nm``].
    max_support_Nm : float, optional
        Upper bound for any table value in N·m (default 150), > 0.

    Raises
    ------
    ValueError
        With a one-line message naming the violated rule and the offending value.

    Examples
    --------
    >>> m = SupportMap((0.0, 1.0, 2.0), (0.0, 100.0),
    ...                ((0.0, 10.0, 30.0), (0.0, 2.0, 6.0)))
    >>> m.evaluate(1.5, 0.0)
    20.0
    >>> m.evaluate(-1.5, 50.0)
    -12.0
    >>> m.evaluate(5.0, 300.0)  # clamped to the last breakpoints
    6.0
    >>> SupportMap((0.0, 1.0), (0.0, 10.0), ((0.0, 1.0), (0.0, 2.0)))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: support map: support_Nm must be non-increasing in vehicle speed, but at M_H = 1 ...
    """

    hand_torque_Nm: tuple[float, ...]
    vehicle_speed_kph: tuple[float, ...]
    support_Nm: tuple[tuple[float, ...], ...]
    max_support_Nm: float = 150.0

    def __post_init__(self) -> None:
        mh = _to_float_tuple("hand_torque_Nm", self.hand_torque_Nm)
        vs = _to_float_tuple("vehicle_speed_kph", self.vehicle_speed_kph)
        rows = tuple(
            _to_float_tuple(f"support_Nm row {j}", row) for j, row in enumerate(self.support_Nm)
        )
        max_s = float(self.max_support_Nm)
        if not (math.isfinite(max_s) and max_s > 0.0):
            raise ValueError(
                f"support map: max_support_Nm must be finite and > 0 N·m, got {_fmt(max_s)}"
            )
        for name, axis, unit in (
            ("hand_torque_Nm", mh, "N·m"),
            ("vehicle_speed_kph", vs, "km/h"),
        ):
            if len(axis) < 2:
                raise ValueError(
                    f"support map: {name} axis needs at least 2 breakpoints, got {len(axis)}"
                )
            if not all(math.isfinite(a) for a in axis):
                raise ValueError(f"support map: {name} axis must be finite, got {_fmt_axis(axis)}")
            if any(b <= a for a, b in pairwise(axis)):
                raise ValueError(
                    f"support map: {name} axis must be strictly increasing, got {_fmt_axis(axis)}"
                )
            if axis[0] != 0.0:
                raise ValueError(
                    f"support map: {name} axis must start at 0 {unit}, got {_fmt(axis[0])}"
                )
        if len(rows) != len(vs):
            raise ValueError(
                f"support map: support_Nm must have {len(vs)} rows (one per vehicle speed), "
                f"got {len(rows)}"
            )
        for j, row in enumerate(rows):
            if len(row) != len(mh):
                raise ValueError(
                    f"support map: support_Nm row {j} (v = {_fmt(vs[j])} km/h) must have "
                    f"{len(mh)} values (one per hand torque), got {len(row)}"
                )
        for j, row in enumerate(rows):
            for i, val in enumerate(row):
                if not (math.isfinite(val) and 0.0 <= val <= max_s):
                    raise ValueError(
                        f"support map: support_Nm at (M_H = {_fmt(mh[i])} N·m, "
                        f"v = {_fmt(vs[j])} km/h) must be finite and within "
                        f"[0, {_fmt(max_s)}] N·m, got {_fmt(val)}"
                    )
        for j, row in enumerate(rows):
            if row[0] != 0.0:
                raise ValueError(
                    f"support map: support_Nm at (M_H = 0 N·m, v = {_fmt(vs[j])} km/h) "
                    f"must be 0, got {_fmt(row[0])}"
                )
        for j, row in enumerate(rows):
            for i in range(1, len(mh)):
                if row[i] < row[i - 1]:
                    raise ValueError(
                        f"support map: support_Nm must be non-decreasing in hand torque, but at "
                        f"v = {_fmt(vs[j])} km/h it falls from {_fmt(row[i - 1])} N·m at "
                        f"M_H = {_fmt(mh[i - 1])} N·m to {_fmt(row[i])} N·m at "
                        f"M_H = {_fmt(mh[i])} N·m"
                    )
        for i in range(len(mh)):
            for j in range(1, len(vs)):
                if rows[j][i] > rows[j - 1][i]:
                    raise ValueError(
                        f"support map: support_Nm must be non-increasing in vehicle speed, but at "
                        f"M_H = {_fmt(mh[i])} N·m it rises from {_fmt(rows[j - 1][i])} N·m at "
                        f"v = {_fmt(vs[j - 1])} km/h to {_fmt(rows[j][i])} N·m at "
                        f"v = {_fmt(vs[j])} km/h"
                    )
        object.__setattr__(self, "hand_torque_Nm", mh)
        object.__setattr__(self, "vehicle_speed_kph", vs)
        object.__setattr__(self, "support_Nm", rows)
        object.__setattr__(self, "max_support_Nm", max_s)

    def evaluate(self, hand_torque_Nm: float, vehicle_speed_kph: float) -> float:
        """Support torque for one operating point (the per-cycle path).

        Parameters
        ----------
        hand_torque_Nm : float
            Hand torque M_H in N·m (any sign; odd symmetry).
        vehicle_speed_kph : float
            Vehicle speed v in km/h (a negative speed is used as |v|).

        Returns
        -------
        float
            Support torque M*_E in N·m at the steering pinion, same sign as M_H.

        Raises
        ------
        ValueError
            If an input is not finite.
        """
        mh = hand_torque_Nm
        v = vehicle_speed_kph
        if not (math.isfinite(mh) and math.isfinite(v)):
            raise ValueError(
                f"support map: inputs must be finite, got M_H = {_fmt(mh)} N·m, v = {_fmt(v)} km/h"
            )
        sign = 1.0
        if mh < 0.0:
            mh = -mh
            sign = -1.0
        if v < 0.0:
            v = -v
        i, tx = _cell(self.hand_torque_Nm, mh)
        j, ty = _cell(self.vehicle_speed_kph, v)
        r0 = self.support_Nm[j]
        r1 = self.support_Nm[j + 1]
        a = r0[i] + tx * (r0[i + 1] - r0[i])
        b = r1[i] + tx * (r1[i + 1] - r1[i])
        return sign * (a + ty * (b - a))

    def __call__(
        self, hand_torque_Nm: ArrayLike, vehicle_speed_kph: ArrayLike
    ) -> NDArray[np.float64]:
        """Vectorised evaluation (numpy broadcasting), for plots and sweeps.

        Parameters
        ----------
        hand_torque_Nm : array_like
            Hand torque M_H in N·m.
        vehicle_speed_kph : array_like
            Vehicle speed v in km/h; broadcast against ``hand_torque_Nm``.

        Returns
        -------
        numpy.ndarray of float64
            M*_E in N·m with the broadcast shape of the inputs; identical to
            :meth:`evaluate` element by element.

        Examples
        --------
        >>> m = SupportMap((0.0, 1.0, 2.0), (0.0, 100.0),
        ...                ((0.0, 10.0, 30.0), (0.0, 2.0, 6.0)))
        >>> m([-1.5, 0.5, 1.5], [0.0, 0.0, 50.0]).tolist()
        [-20.0, 5.0, 12.0]
        """
        mh_in, v_in = np.broadcast_arrays(
            np.asarray(hand_torque_Nm, dtype=np.float64),
            np.asarray(vehicle_speed_kph, dtype=np.float64),
        )
        sign = np.where(mh_in < 0.0, -1.0, 1.0)
        mh = np.abs(mh_in)
        v = np.abs(v_in)
        xs = np.asarray(self.hand_torque_Nm)
        ys = np.asarray(self.vehicle_speed_kph)
        tab = np.asarray(self.support_Nm)  # shape (len(ys), len(xs))
        i = np.clip(np.searchsorted(xs, mh, side="right") - 1, 0, len(xs) - 2)
        j = np.clip(np.searchsorted(ys, v, side="right") - 1, 0, len(ys) - 2)
        tx = np.clip((mh - xs[i]) / (xs[i + 1] - xs[i]), 0.0, 1.0)
        ty = np.clip((v - ys[j]) / (ys[j + 1] - ys[j]), 0.0, 1.0)
        a = tab[j, i] + tx * (tab[j, i + 1] - tab[j, i])
        b = tab[j + 1, i] + tx * (tab[j + 1, i + 1] - tab[j + 1, i])
        out: NDArray[np.float64] = sign * (a + ty * (b - a))
        return out

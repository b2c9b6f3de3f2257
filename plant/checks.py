"""Range checks of parameter dataclasses: one rule, one error text."""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["Range", "check_ranges"]

Range = tuple[str, float, float, bool, str]
"""``(field, lo, hi, lo_inclusive, unit)``: the field must lie in ``[lo, hi]`` (``(lo, hi]``
when ``lo_inclusive`` is False); ``unit`` is appended to the bounds (``" m"`` or ``""``)."""


def check_ranges(params: object, ranges: Sequence[Range]) -> None:
    """Raise ``ValueError`` naming the class, the field, its range and its value.

    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class P:
    ...     length_m: float
    >>> check_ranges(P(2.0), [("length_m", 0.0, 5.0, False, " m")])
    >>> check_ranges(P(0.0), [("length_m", 0.0, 5.0, False, " m")])
    Traceback (most recent call last):
    ...
    ValueError: P.length_m must be in (0, 5] m, got 0.0
    """
    cls = type(params).__name__
    for name, lo, hi, lo_incl, unit in ranges:
        value = getattr(params, name)
        ok = math.isfinite(value) and (lo <= value if lo_incl else lo < value) and value <= hi
        if not ok:
            bracket = "[" if lo_incl else "("
            raise ValueError(
                f"{cls}.{name} must be in {bracket}{lo:g}, {hi:g}]{unit}, got {value!r}"
            )

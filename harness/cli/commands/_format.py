"""How the commands print a figure of a summary: one short text per value."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

__all__ = ["fmt", "fmt_json"]


def fmt(v: Any, other: Callable[[Any], str] = str) -> str:
    """``v`` for a terminal line: ``n/a`` for None, four significant digits for a float,
    lists element by element, anything else through ``other``.

    >>> fmt(None), fmt(0.123456), fmt([1.0, None]), fmt(True), fmt(True, json.dumps)
    ('n/a', '0.1235', '[1, n/a]', 'True', 'true')
    """
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(fmt(x, other) for x in v) + "]"
    return other(v)


def fmt_json(v: Any) -> str:
    """:func:`fmt` with a non-float scalar as JSON, a string as it is.

    >>> fmt_json(True), fmt_json("x"), fmt_json([2, "y"])
    ('true', 'x', '[2, y]')
    """
    return fmt(v, _json_unless_str)


def _json_unless_str(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v)

"""docs/model-reference.md: every parameter value its tables quote is the code's value."""

from __future__ import annotations

import dataclasses
import importlib
import math
import re
import sys
import types
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

DOC = Path(__file__).resolve().parents[1] / "docs" / "model-reference.md"
ROW_RE = re.compile(r"^\| (?:[^|\\]|\\.)+ \| `([^`]+)` \| ([^|]*) \|")
NUMBER_RE = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?")


def _rows() -> list[tuple[str, str]]:
    rows = []
    for line in DOC.read_text(encoding="utf-8").splitlines():
        m = ROW_RE.match(line)
        if m and (":" in m.group(1)):
            rows.append((m.group(1), m.group(2).strip()))
    return rows


def _step(obj: Any, name: str) -> Any:
    """One step of a reference: attribute, dataclass field default, mapping key or index."""
    if isinstance(obj, (list, tuple)) and name.isdigit():
        return obj[int(name)]
    if isinstance(obj, dict):
        return obj[name]
    if isinstance(obj, type) and dataclasses.is_dataclass(obj):
        fields = {f.name: f for f in dataclasses.fields(obj)}
        if name in fields:
            f = fields[name]
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
    value = getattr(obj, name)
    if isinstance(obj, type) and isinstance(value, (property, types.MemberDescriptorType)):
        return getattr(obj(), name)
    return value


def resolve(ref: str) -> Any:
    """``steer_sil.module:NAME.attr...``, or ``ecu/calibrations/FILE.toml:table.key``."""
    where, _, path = ref.partition(":")
    parts = path.split(".")
    if where.endswith(".toml"):
        package, _, file = where.rpartition("/")
        text = resources.files("steer_sil." + package.replace("/", ".")).joinpath(file) \
            .read_text(encoding="utf-8")
        obj: Any = tomllib.loads(text)
    else:
        obj = importlib.import_module(where)
    for part in parts:
        obj = _step(obj, part)
    return obj


def _flat(value: Any) -> list[Any]:
    if isinstance(value, (list, tuple)):
        return [x for v in value for x in _flat(v)]
    return [value]


ROWS = _rows()


def test_the_reference_quotes_many_values() -> None:
    assert len(ROWS) > 150


@pytest.mark.parametrize(("ref", "cell"), ROWS, ids=[r for r, _ in ROWS])
def test_quoted_value_is_the_codes(ref: str, cell: str) -> None:
    value = resolve(ref)
    if cell.startswith('"'):
        assert value == cell.strip('"'), f"{ref}: code {value!r}, doc {cell}"
        return
    quoted = [float(x) for x in NUMBER_RE.findall(cell.replace("−", "-"))]
    actual = [float(v) for v in _flat(value)]
    assert len(quoted) == len(actual), f"{ref}: code {value!r}, doc {cell!r}"
    for q, a in zip(quoted, actual):
        assert math.isclose(q, a, rel_tol=1e-3, abs_tol=1e-12), f"{ref}: code {a!r}, doc {q!r}"


def test_a_wrong_value_is_caught() -> None:
    """Anti test: the comparison fails for a value that is not the code's."""
    with pytest.raises(AssertionError):
        test_quoted_value_is_the_codes("steer_sil.plant.rack:PASSENGER_CAR_RACK.m_rack_kg", "33.0")
    with pytest.raises(AttributeError):
        resolve("steer_sil.plant.rack:PASSENGER_CAR_RACK.no_such_field")

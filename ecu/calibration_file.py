"""The strict calibration file: one loader for every ECU's TOML calibration.

A calibration file is read the same way for every ECU (:mod:`steer_sil.ecu.calibration`
for the EPS and e-bus, :mod:`steer_sil.ecu.autosteer_calibration` for the tractor):
every key required, unknown keys rejected, each value type-checked before the frozen
dataclasses validate their ranges; every error is one :class:`CalibrationError` line
naming the file and the key. A calibration is found by bundled name (the package
``steer_sil.ecu.calibrations``, so it works from a wheel) or by path. The range checks
the parameter dataclasses share are here too.
"""

from __future__ import annotations

import math
import sys
import typing
from collections.abc import Callable, Mapping
from dataclasses import fields
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib  # type: ignore[import-not-found, unused-ignore]

__all__ = [
    "CalibrationError",
    "bundled_calibrations",
    "check_keys",
    "check_pair",
    "check_positive",
    "check_range",
    "check_table",
    "describe",
    "load_file",
    "read_sections",
    "read_table",
    "read_toml",
    "schema_of",
    "type_name",
]

T = TypeVar("T")


class CalibrationError(ValueError):
    """A calibration file is missing, malformed or out of range (one-line message)."""


def check_positive(cls: str, name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{cls}.{name} must be finite and > 0, got {value:g}")


SUPERVISION_COUNTS: tuple[tuple[str, int, int], ...] = (
    ("timeout_cycles", 1, 100),
    ("max_delta_counter", 1, 14),
    ("recovery_frames", 1, 10000),
)
"""The integer counts of every input supervision (name, lowest, highest)."""


def check_supervision_counts(cls: str, params: object) -> None:
    """The :data:`SUPERVISION_COUNTS` of a diagnostic parameter set are integers in range."""
    for name, lo, hi in SUPERVISION_COUNTS:
        value = getattr(params, name)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ValueError(
                f"{cls}.{name} must be an integer within [{lo}, {hi}], got {value!r}"
            )


def check_range(cls: str, name: str, value: float, lo: float, hi: float, unit: str) -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        u = f" {unit}" if unit else ""
        raise ValueError(f"{cls}.{name} must be within [{lo:g}, {hi:g}]{u}, got {value:g}")


def check_pair(cls: str, name: str, pair: tuple[float, float], unit: str) -> None:
    lo, hi = pair
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(
            f"{cls}.{name} must be a finite range (lo, hi) with lo < hi in {unit}, "
            f"got ({lo:g}, {hi:g})"
        )


def describe(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is str:
        return "a string"
    if tp is bool:
        return "a boolean"
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is tuple:
        return f"an array of {len(args)} numbers"
    if origin is list and args and typing.get_origin(args[0]) is list:
        return "an array of arrays of numbers"
    if origin is list:
        return "an array of numbers"
    return str(tp)  # pragma: no cover - no other types in the schema


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _convert(value: object, tp: Any) -> Any:
    """Return ``value`` converted to ``tp``, or raise TypeError."""
    if tp is float:
        if _is_number(value):
            return float(value)  # type: ignore[arg-type]
        raise TypeError
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise TypeError
    if tp is str:
        if isinstance(value, str):
            return value
        raise TypeError
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is tuple:
        if isinstance(value, list) and len(value) == len(args) and all(map(_is_number, value)):
            return tuple(float(x) for x in value)
        raise TypeError
    if origin is list and args and typing.get_origin(args[0]) is list:
        if isinstance(value, list) and all(
            isinstance(r, list) and all(map(_is_number, r)) for r in value
        ):
            return [[float(x) for x in r] for r in value]
        raise TypeError
    if origin is list:
        if isinstance(value, list) and all(map(_is_number, value)):
            return [float(x) for x in value]
        raise TypeError
    raise TypeError  # pragma: no cover


_TYPE_NAMES: tuple[tuple[type, str], ...] = (
    (bool, "a boolean"), (int, "an integer"), (float, "a float"), (str, "a string"),
    (list, "an array"), (dict, "a table"),
)
"""What an error text calls a TOML value of each type (bool before int: a bool is an int)."""


def type_name(value: object) -> str:
    """The TOML type of ``value`` in words.

    >>> type_name(True), type_name(3), type_name([1.0])
    ('a boolean', 'an integer', 'an array')
    """
    for tp, name in _TYPE_NAMES:
        if isinstance(value, tp):
            return name
    return type(value).__name__


def read_table(
    where: str, table: dict[str, Any], prefix: str, schema: dict[str, Any]
) -> dict[str, Any]:
    """Check keys and types of one TOML table against ``schema`` (key → type)."""
    for key in table:
        if key not in schema:
            raise CalibrationError(
                f'{where}: unknown key "{prefix}{key}" (expected one of: {", ".join(schema)})'
            )
    out: dict[str, Any] = {}
    for key, tp in schema.items():
        if key not in table:
            raise CalibrationError(
                f'{where}: missing key "{prefix}{key}" (expected {describe(tp)})'
            )
        value = table[key]
        try:
            out[key] = _convert(value, tp)
        except TypeError:
            raise CalibrationError(
                f'{where}: key "{prefix}{key}" must be {describe(tp)}, '
                f"got {type_name(value)} {value!r}"
            ) from None
    return out


def schema_of(cls: type[Any]) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in fields(cls)}


def bundled_calibrations() -> tuple[str, ...]:
    """Names of the calibrations bundled in ``steer_sil.ecu.calibrations``.

    >>> "eps" in bundled_calibrations()
    True
    """
    root = resources.files("steer_sil.ecu.calibrations")
    return tuple(sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml")))


def read_toml(where: str, text: str) -> dict[str, Any]:
    """The TOML document of a calibration file."""
    try:
        doc: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CalibrationError(f"{where}: invalid TOML: {e}") from e
    return doc


def check_keys(where: str, doc: Mapping[str, Any], schema: Mapping[str, Any]) -> None:
    """No unknown top-level key, none missing (``dict`` in ``schema``: a table)."""
    for key in doc:
        if key not in schema:
            raise CalibrationError(
                f'{where}: unknown key "{key}" (expected one of: {", ".join(schema)})'
            )
    for key in schema:
        if key not in doc:
            what = "a table" if schema[key] is dict else describe(schema[key])
            raise CalibrationError(f'{where}: missing key "{key}" (expected {what})')


def check_table(where: str, doc: Mapping[str, Any], key: str) -> None:
    """``doc[key]`` is a table."""
    if not isinstance(doc[key], dict):
        raise CalibrationError(
            f'{where}: key "{key}" must be a table, got {type_name(doc[key])} {doc[key]!r}'
        )


def read_sections(where: str, doc: Mapping[str, Any],
                  sections: Mapping[str, type[Any]]) -> dict[str, Any]:
    """Each section table of ``doc`` checked and built as its dataclass."""
    parts: dict[str, Any] = {}
    for section, cls in sections.items():
        check_table(where, doc, section)
        values = read_table(where, doc[section], f"{section}.", schema_of(cls))
        try:
            parts[section] = cls(**values)
        except ValueError as e:
            raise CalibrationError(f"{where}: [{section}] {e}") from e
    return parts


def load_file(name_or_path: str | Path, parse: Callable[[str, str], T], *,
              list_bundled: bool) -> T:
    """A calibration by bundled name or path, parsed by ``parse(where, text)``.

    A ``Path``, or a string containing a path separator or ending in ``.toml``, is
    a path; any other string a bundled name (``list_bundled``: the error for an
    unknown name lists the bundled ones).
    """
    s = str(name_or_path)
    is_path = isinstance(name_or_path, Path) or s.endswith(".toml") or "/" in s or "\\" in s
    if is_path:
        path = Path(name_or_path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise CalibrationError(f"{path}: cannot read calibration: {e.strerror}") from e
        except UnicodeDecodeError as e:
            raise CalibrationError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start}); "
                                   "expected a UTF-8 .toml calibration") from None
        return parse(str(path), text)
    res = resources.files("steer_sil.ecu.calibrations").joinpath(f"{s}.toml")
    if not res.is_file():
        if list_bundled:
            raise CalibrationError(
                f'unknown calibration "{s}" (bundled: {", ".join(bundled_calibrations())}; '
                f"or give a path to a .toml file)"
            )
        raise CalibrationError(f'unknown calibration "{s}" (or give a path to a .toml file)')
    return parse(f"steer_sil.ecu.calibrations/{s}.toml", res.read_text(encoding="utf-8"))

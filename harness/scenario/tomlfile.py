"""The TOML reader of the harness: the standard library's ``tomllib``, or ``tomli`` on Python 3.10.

One place for the Python 3.10 fallback of every TOML file the harness reads (scenarios,
campaigns, timing limits, tolerances, fault lists):
``from steer_sil.harness.scenario.tomlfile import tomllib``, then ``tomllib.loads`` and
``tomllib.TOMLDecodeError`` as in the standard library.
"""

from __future__ import annotations

import sys

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[import-not-found, unused-ignore]

__all__ = ["tomllib"]

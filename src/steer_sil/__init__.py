"""steer-sil: a software-in-the-loop ECU emulator for vehicle steering over CAN.

The one import package of the distribution ``steer-sil``. Its subpackages live in
the repository's top-level folders, linked into ``src/steer_sil/`` (the src layout):

``steer_sil.dbc``
    The CAN matrices (``*.dbc``) and their loader.
``steer_sil.plant``
    Physical models and the plant node.
``steer_sil.ecu``
    Control software and the ECU node.
``steer_sil.harness``
    Transports, clocks, launch, recording, analysis, scenarios, the CLI.

The Python API (:mod:`steer_sil.harness.api`): :func:`run` runs a scenario and
returns a :class:`RunResult`; :func:`scenario` builds a scenario in code. They are
imported when first used (``steer_sil.run``, ``from steer_sil import run``), so
that importing a part of the package, the console script among them, does not
load the whole harness first.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__all__ = ["RunResult", "__version__", "run", "scenario"]

__version__ = "0.2.0"

_API = ("RunResult", "run", "scenario")
"""The names :mod:`steer_sil.harness.api` provides to the package root."""

if TYPE_CHECKING:
    from steer_sil.harness.api import RunResult, run, scenario


def __getattr__(name: str) -> Any:
    """``steer_sil.run``, ``steer_sil.scenario``, ``steer_sil.RunResult`` on first use."""
    if name in _API:
        value = getattr(importlib.import_module("steer_sil.harness.api"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'steer_sil' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))

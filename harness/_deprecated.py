"""The module paths earlier documents called public, kept for one release: they warn.

Before the harness was cut into packages, ``docs/`` and ``examples/`` imported from
flat modules (``steer_sil.harness.system``, ``steer_sil.harness.codec``, ...). Those
paths still import, through an import hook that makes a small forwarding module
and issues a :class:`DeprecationWarning` naming where to import from now
(:mod:`steer_sil.extend` for what out-of-tree code needs). The packages that took
an old module's name (``steer_sil.harness.scenario``, ``...campaign``,
``...timing``) forward the old names the same way (:func:`forward`).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings
from collections.abc import Sequence
from typing import Any

__all__ = ["MOVED", "forward", "install"]

MOVED: dict[str, tuple[str, ...]] = {
    "steer_sil.harness.system": ("steer_sil.extend", "steer_sil.harness.systems.base"),
    "steer_sil.harness.codec": ("steer_sil.extend", "steer_sil.harness.can.codec"),
    "steer_sil.harness.frames": ("steer_sil.extend", "steer_sil.harness.systems.eps.frames",
                                 "steer_sil.harness.can.frames"),
    "steer_sil.harness.node": ("steer_sil.extend", "steer_sil.harness.nodes.node"),
    "steer_sil.harness.analysis": ("steer_sil.extend", "steer_sil.harness.run.analysis"),
    "steer_sil.harness.timing_limits": ("steer_sil.harness.timing.limits",),
    "steer_sil.harness.replay_ecu": ("steer_sil.harness.replay.ecu",),
    "steer_sil.harness.replay_plant": ("steer_sil.harness.replay.plant",),
    "steer_sil.harness.compare": ("steer_sil.harness.replay.compare",),
    "steer_sil.harness.logtools": ("steer_sil.harness.logs.read",
                                   "steer_sil.harness.faults.mutate",
                                   "steer_sil.harness.logs.copy"),
}
"""Old module → the modules its public names live in now (the first that has a name)."""


def _warn(old: str, name: str, where: str) -> None:
    warnings.warn(f"{old} is deprecated: import {name} from {where}", DeprecationWarning,
                  stacklevel=3)


def _lookup(old: str, name: str, targets: Sequence[str]) -> Any:
    for target in targets:
        module = importlib.import_module(target)
        if hasattr(module, name):
            _warn(old, name, target)
            return getattr(module, name)
    raise AttributeError(f"module {old!r} has no attribute {name!r}")


class _Forward(types.ModuleType):
    """A module whose attributes are those of its targets (with a warning)."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return _lookup(self.__name__, name, MOVED[self.__name__])


class _Finder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: types.ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        return _Forward(spec.name, f"Deprecated: see {MOVED[spec.name][0]}.")

    def exec_module(self, module: types.ModuleType) -> None:
        warnings.warn(f"{module.__name__} is deprecated: import from {MOVED[module.__name__][0]}",
                      DeprecationWarning, stacklevel=2)


_FINDER = _Finder()


def install() -> None:
    """Put the import hook for the old paths on ``sys.meta_path`` (once)."""
    if _FINDER not in sys.meta_path:
        sys.meta_path.append(_FINDER)


def forward(package: str, names: dict[str, str]) -> Any:
    """A module ``__getattr__`` for a package that took an old module's name.

    ``names``: old name → the module it lives in now.
    """

    def getattr_(name: str) -> Any:
        if name in names:
            return _lookup(package, name, (names[name],))
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return getattr_

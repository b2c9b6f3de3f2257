"""The lookups a name registry makes: its entry-point group, and ``module:attribute`` targets.

The system registry (:mod:`steer_sil.harness.systems`) and the transport registry
(:mod:`steer_sil.harness.transport`) both name their built-in objects by
``module:attribute`` strings and find third-party ones in an entry-point group;
each keeps its own cache, its own checks and its own error messages.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from typing import Any

__all__ = ["entry_points", "load_target"]


def entry_points(group: str) -> dict[str, metadata.EntryPoint]:
    """The installed entry points of an entry-point group, by name.

    Parameters
    ----------
    group : str
        The group, e.g. ``"steer_sil.systems"``.

    Returns
    -------
    dict of str to importlib.metadata.EntryPoint
    """
    return {ep.name: ep for ep in metadata.entry_points(group=group)}


def load_target(target: str) -> Any:
    """The object a ``module:attribute`` target names (the attribute may be dotted).

    Parameters
    ----------
    target : str
        ``"package.module:NAME"`` or ``"package.module:Class.NAME"``.

    Returns
    -------
    object

    Raises
    ------
    ImportError
        The module cannot be imported (anything its import raises passes through).
    AttributeError
        The module has no such attribute.
    """
    module_name, _, attr = target.partition(":")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj

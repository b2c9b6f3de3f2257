"""The System registry: built-in systems and those of other distributions.

Like python-can's interface registry (``can.interfaces.BACKENDS`` plus the
``can.interface`` entry-point group), the built-in systems are listed by name
and module, and third-party systems register through the entry-point group
``steer_sil.systems``::

    # pyproject.toml of a third-party distribution
    [project.entry-points."steer_sil.systems"]
    dc-column = "my_package.system:SYSTEM"

The entry point names an object implementing :class:`steer_sil.harness.systems.base.System`
(or a zero-argument callable returning one). Systems are loaded when first
asked for. :func:`register` adds one in code (tests, notebooks).

>>> sorted(n for n in available() if n in ("eps", "ebus", "tractor"))
['ebus', 'eps', 'tractor']
>>> get("eps").dbc
'eps'
"""

from __future__ import annotations

from typing import Any

from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.sil import SIL_FRAMES
from steer_sil.harness.registry import entry_points, load_target
from steer_sil.harness.systems.base import System

__all__ = [
    "ENTRY_POINT_GROUP",
    "SystemNotFoundError",
    "available",
    "codec_for",
    "get",
    "register",
]

ENTRY_POINT_GROUP = "steer_sil.systems"

BUILTIN: dict[str, str] = {
    "eps": "steer_sil.harness.systems.eps.system:EPS",
    "ebus": "steer_sil.harness.systems.ebus.system:EBUS",
    "tractor": "steer_sil.harness.systems.tractor.system:TRACTOR",
}
"""Built-in systems: name → ``module:attribute``."""

DEFAULT = "eps"
"""The system a node assumes when started with neither a scenario nor ``--system`` (a
recorder then names the frames of this system's matrix; the ``SIL_*`` frames are the
same in every bundled matrix)."""

_REQUIRED = (
    *System.__annotations__,
    "calibrations", "load_calibration", "check", "plant", "ecu", "evaluate", "panels",
)
_loaded: dict[str, System] = {}
_registered: dict[str, System] = {}


class SystemNotFoundError(LookupError, ValueError):
    """No system of that name is registered, or its entry point is broken."""


def available() -> dict[str, str]:
    """Registered system names → where they come from (``builtin``, a distribution, ``code``)."""
    out = {name: "builtin" for name in BUILTIN}
    for name, ep in entry_points(ENTRY_POINT_GROUP).items():
        dist = ep.dist.name if ep.dist is not None else "entry point"
        out.setdefault(name, dist)
    for name in _registered:
        out[name] = "code"
    return dict(sorted(out.items()))


def register(system: System, *, replace: bool = False) -> None:
    """Register a system object in this process (``system.name`` is its key).

    Raises
    ------
    ValueError
        A system of that name exists and ``replace`` is False.
    TypeError
        ``system`` does not implement the System protocol.
    """
    _check(system, f"register({type(system).__name__})")
    if not replace and (system.name in _registered or system.name in _loaded
                        or system.name in BUILTIN):
        raise ValueError(f"a system named {system.name!r} is already registered")
    _registered[system.name] = system
    _loaded.pop(system.name, None)


def _check(obj: Any, where: str) -> System:
    if not isinstance(obj, System):
        missing = [a for a in _REQUIRED if not hasattr(obj, a)]
        raise TypeError(
            f"{where} is not a steer-sil System: it lacks {', '.join(sorted(missing))}"
        )
    return obj


def _load(target: str, where: str) -> System:
    try:
        obj = load_target(target)
    except (ImportError, AttributeError) as e:
        raise SystemNotFoundError(f"cannot load system {where} from {target!r}: {e}") from e
    if callable(obj) and not isinstance(obj, System):
        obj = obj()
    return _check(obj, f"{target!r} ({where})")


def get(name: str) -> System:
    """The system registered as ``name``.

    Raises
    ------
    SystemNotFoundError
        Unknown name (the message lists the available ones) or a broken entry point.
    """
    if name in _registered:
        return _registered[name]
    if name in _loaded:
        return _loaded[name]
    if name in BUILTIN:
        system = _load(BUILTIN[name], repr(name))
    else:
        ep = entry_points(ENTRY_POINT_GROUP).get(name)
        if ep is None:
            raise SystemNotFoundError(
                f"unknown system {name!r}; expected one of {', '.join(available())} "
                f"(third-party systems register in the entry-point group {ENTRY_POINT_GROUP!r})"
            )
        system = _load(ep.value, f"{name!r} (entry point of {ep.dist.name if ep.dist else '?'})")
    if system.name != name:
        raise SystemNotFoundError(f"system registered as {name!r} calls itself {system.name!r}")
    _loaded[name] = system
    return system


_codecs: dict[str, Codec] = {}


def codec_for(system: System) -> Codec:
    """The codec of a system: its DBC with its frames and the harness's SIL frames.

    Built (checked against the DBC, compiled) once per system and process.

    Raises
    ------
    CodecError
        The DBC and the system's frame mapping do not fit (one line naming the
        message or signal).
    """

    key = f"{system.name}:{system.dbc}"
    codec = _codecs.get(key)
    if codec is None:
        codec = Codec(system.dbc, (*system.frames, *SIL_FRAMES), system=system.name)
        _codecs[key] = codec
    return codec

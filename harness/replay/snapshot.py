"""A deep copy of a node core's state that also copies what its closures hold.

The replays (:mod:`~steer_sil.harness.replay.ecu`, :mod:`~steer_sil.harness.replay.plant`)
try alternatives on copies of an ECU or a plant. :func:`copy.deepcopy` treats
functions as atoms: a closure stored in the object (a reference function built
over a car, a right-hand side bound to its parameters) would go on pointing at the
*original* objects, so the copy would read the original's state, and the original
would see the copy's writes; so would a function generated with ``exec`` into a
namespace of its own, or with its collaborators bound as default arguments (a
compiled right-hand side ``def tick(t, x, ref=ref)`` calling a car's method).
:func:`snapshot` copies closure cells, such namespaces and such defaults with the
same memo, so that the copied functions point at the copied objects (module
functions without a closure stay shared: they hold no state).

>>> class Counter:
...     def __init__(self):
...         self.n = 0
...         self.read = lambda: self.n
>>> a = Counter()
>>> b = snapshot(a)
>>> b.n = 5
>>> a.read(), b.read()
(0, 5)
"""

from __future__ import annotations

import copy
import sys
import threading
import types
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

__all__ = ["snapshot"]

T = TypeVar("T")

_LOCK = threading.Lock()
_SHARED = (types.ModuleType, type, types.BuiltinFunctionType)


def _private_globals(f: types.FunctionType) -> bool:
    """Whether ``f`` runs in a namespace of its own (code generated with ``exec``)
    rather than in its module's."""
    module = sys.modules.get(f.__module__) if f.__module__ else None
    return module is None or getattr(module, "__dict__", None) is not f.__globals__


def _copy_namespace(ns: dict[str, Any], memo: dict[int, Any]) -> dict[str, Any]:
    got = memo.get(id(ns))
    if got is not None:
        return got  # type: ignore[no-any-return]
    new: dict[str, Any] = {}
    memo[id(ns)] = new  # before the values: a generated function refers to its namespace
    for k, v in ns.items():
        if k == "__builtins__" or isinstance(v, _SHARED):
            new[k] = v
            continue
        try:
            new[k] = copy.deepcopy(v, memo)
        except (TypeError, copy.Error):  # a lock, a socket, ...: nothing a copy could own
            new[k] = v
    return new


def _deepcopy_function(f: types.FunctionType, memo: dict[int, Any]) -> types.FunctionType:
    private = _private_globals(f)
    if not f.__closure__ and not private:
        return f
    ns = _copy_namespace(f.__globals__, memo) if private else f.__globals__
    got = memo.get(id(f))  # copied on the way (the namespace holds the function itself)
    if got is not None:
        return got  # type: ignore[no-any-return]
    cells = tuple(types.CellType() for _ in f.__closure__ or ())
    g = types.FunctionType(f.__code__, ns, f.__name__, None, cells or None)
    memo[id(f)] = g  # before the defaults and cells: they may hold the function itself
    # generated code binds its collaborators as defaults (``def tick(..., ref=ref)``)
    g.__defaults__ = copy.deepcopy(f.__defaults__, memo)
    g.__kwdefaults__ = copy.deepcopy(f.__kwdefaults__, memo)
    g.__qualname__ = f.__qualname__
    g.__dict__.update(f.__dict__)
    for old, new in zip(f.__closure__ or (), cells):
        try:
            value = old.cell_contents
        except ValueError:  # an empty cell
            continue
        new.cell_contents = copy.deepcopy(value, memo)
    return g


@contextmanager
def _closures_copied() -> Iterator[None]:
    dispatch: Any = copy._deepcopy_dispatch  # type: ignore[attr-defined]
    with _LOCK:
        previous = dispatch.get(types.FunctionType)
        dispatch[types.FunctionType] = _deepcopy_function
        try:
            yield
        finally:
            if previous is None:
                del dispatch[types.FunctionType]
            else:
                dispatch[types.FunctionType] = previous


def snapshot(obj: T, *shared: object) -> T:
    """A deep copy of ``obj`` with its closures' state copied; ``shared`` objects are not
    copied (e.g. a compiled codec, the system)."""
    memo: dict[int, Any] = {id(s): s for s in shared}
    with _closures_copied():
        return copy.deepcopy(obj, memo)

"""A deep copy of a node core's state that also copies what its closures hold.

The replays (:mod:`~steer_sil.harness.replay_ecu`, :mod:`~steer_sil.harness.replay_plant`)
try alternatives on copies of an ECU or a plant. :func:`copy.deepcopy` treats
functions as atoms: a closure stored in the object (a reference function built
over a car, a right-hand side bound to its parameters) would go on pointing at the
*original* objects, so the copy would read the original's state, and the original
would see the copy's writes. :func:`snapshot` copies the contents of such closure
cells with the same memo, so that a copied closure points at the copied objects
(functions without a closure stay shared: they hold no state).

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
import threading
import types
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

__all__ = ["snapshot"]

T = TypeVar("T")

_LOCK = threading.Lock()


def _deepcopy_function(f: types.FunctionType, memo: dict[int, Any]) -> types.FunctionType:
    if not f.__closure__:
        return f
    cells = tuple(types.CellType() for _ in f.__closure__)
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__, f.__defaults__, cells)
    g.__kwdefaults__ = f.__kwdefaults__
    g.__qualname__ = f.__qualname__
    g.__dict__.update(f.__dict__)
    memo[id(f)] = g  # before the cells: a closure may hold itself
    for old, new in zip(f.__closure__, cells):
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

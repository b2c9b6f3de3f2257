"""Plant right-hand sides generated as straight-line Python, and whole RK4 ticks over them.

Each plant writes its equations twice. The **readable** form composes the subsystem
functions (``steer_sil.plant.induction_machine``, ``steer_sil.plant.rack``,
``steer_sil.plant.tyre``, ...): it is the reference, integrated by the Radau solver and
used by the tests. The **kernel** form is the same right-hand side as one block of
assignments over named scalars, with the parameters as names that the generator replaces
by literals (the spirit of the codec's per-message code and of cantools'
``generate_c_source``: every parameter is a literal of the generated source, ``exec``-ed
once). From one :class:`Kernel` three functions are generated (:func:`compile_kernel`):

* ``rhs(t, x, u) -> list``: ``dx/dt`` (the python-control convention), for tests and
  for :func:`steer_sil.plant.integrate.rk4_steps`;
* ``tick(t, h, n, x, u) -> list``: ``n`` classical RK4 steps of size ``h`` with the
  inputs ``u`` held, the whole state in local variables: no list, tuple or call per
  stage. Bit-identical to ``rk4_steps(rhs, t, x, u, h, n)`` (the same floating-point
  operations in the same order; a test holds them equal);
* ``aux(t, x, u) -> tuple``: the named intermediate values (currents, torques, ...) at
  one point, for the sensors and the plant truth.

What makes a tick cheap in CPython: locals instead of attribute and global look-ups,
literals instead of parameter fields, statements that depend only on the held inputs
(the *prelude*) run once per tick, and the time-dependent inputs (the *sampled*
statement, e.g. the driver's reference angle) evaluated once per distinct stage time
(``2n + 1`` times per tick, not ``4n``): RK4's second and third stages share a time,
and the fourth stage's time is the next step's first. The sampled statement must
therefore be a pure function of ``t``. Constants that multiply floats are best given
as floats: CPython 3.11 specialises float × float, not int × float (the value is the
same either way).

Pure: no I/O.
"""

from __future__ import annotations

import ast
import functools
import inspect
import io
import math
import textwrap
import tokenize
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import CodeType
from typing import Any

__all__ = ["Kernel", "KernelFunctions", "KernelPart", "compile_function", "compile_kernel",
           "fast_callable", "literal", "merge_consts", "substitute"]

_RESERVED = frozenset({"t", "h", "n", "x", "u", "hh", "h6", "ts", "_"})
"""Names the generated functions use themselves (and ``b_<i>``, ``k<s>_<i>``)."""


def literal(value: float) -> str:
    """Python source of a number that evaluates to exactly ``value``.

    Floats are written with ``repr`` (shortest round-trip form), negative numbers
    in parentheses so that the literal can stand anywhere in an expression.

    >>> literal(0.1), literal(-2), literal(1e-300)
    ('0.1', '(-2)', '1e-300')
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"kernel constants must be int or float, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"kernel constants must be finite, got {value!r}")
    text = repr(value)
    return f"({text})" if text.startswith("-") else text


def substitute(source: str, consts: Mapping[str, float]) -> str:
    """``source`` with every bare name of ``consts`` replaced by its :func:`literal`.

    Only NAME tokens are replaced (not attributes after a ``.``, not text in comments);
    the layout of the source is kept.

    >>> substitute("y = k * x  # k: gain", {"k": 2.5})
    'y = 2.5 * x  # k: gain'
    """
    lines = source.splitlines(keepends=True)
    hits: list[tuple[int, int, int, str]] = []
    prev = ""
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.NAME and tok.string in consts and prev != ".":
            (row, col), (_, end) = tok.start, tok.end
            hits.append((row - 1, col, end, literal(consts[tok.string])))
        if tok.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.COMMENT, tokenize.INDENT,
                            tokenize.DEDENT):
            prev = tok.string
    for row, col, end, text in reversed(hits):
        line = lines[row]
        lines[row] = line[:col] + text + line[end:]
    return "".join(lines)


def fast_callable(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` in the form CPython calls fastest from generated code.

    An instance with a Python ``__call__`` (a dataclass such as
    :class:`steer_sil.plant.driver.SineReference`) is called through its bound ``__call__``:
    CPython 3.11 specialises calls of bound Python methods, not of callable instances.
    Functions, builtins and anything else are returned as they are.
    """
    if isinstance(fn, (types.FunctionType, types.BuiltinFunctionType, types.MethodType)):
        return fn
    call = inspect.getattr_static(type(fn), "__call__", None)  # the class's, not bound
    if isinstance(call, types.FunctionType):
        bound: Callable[..., Any] = call.__get__(fn, type(fn))
        return bound
    return fn


@functools.lru_cache(maxsize=256)
def _stored_names(source: str) -> frozenset[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
    return frozenset(names)


@functools.lru_cache(maxsize=128)
def _code(source: str, filename: str) -> CodeType:
    return compile(source, filename, "exec")


def compile_function(
    source: str, name: str, namespace: Mapping[str, Any], filename: str | None = None
) -> Callable[..., Any]:
    """``exec`` the generated ``source`` (one ``def name``) in ``namespace``; the function.

    The compiled code object is cached by source, so plants with the same parameters
    share it; each call still binds its own ``namespace``.
    """
    ns: dict[str, Any] = dict(namespace)
    exec(_code(source, filename or f"<kernel {name}>"), ns)  # generated, see module doc
    fn: Callable[..., Any] = ns[name]
    return fn


def _indent(block: str, level: int) -> list[str]:
    text = textwrap.dedent(block).strip("\n")
    if not text.strip():
        return []
    pad = "    " * level
    return [pad + line if line.strip() else "" for line in text.splitlines()]


def _reserved(name: str) -> bool:
    if name in _RESERVED:
        return True
    head, _, tail = name.partition("_")
    return tail.isdigit() and (head == "b" or (len(head) == 2 and head[0] == "k"))


@dataclass(frozen=True)
class KernelPart:
    """Statements and constants of one subsystem, to be composed into a :class:`Kernel`.

    ``body`` runs at every stage, ``prelude`` once per tick (inputs and constants only).
    """

    body: str
    consts: Mapping[str, float]
    prelude: str = ""


def merge_consts(*parts: Mapping[str, float]) -> dict[str, float]:
    """The union of constant tables; a name given twice must have one value."""
    out: dict[str, float] = {}
    for part in parts:
        for k, v in part.items():
            if k in out and out[k] != v:
                raise ValueError(f"kernel constant {k!r} given twice: {out[k]!r} and {v!r}")
            out[k] = v
    return out


@dataclass(frozen=True)
class Kernel:
    """A right-hand side as straight-line statements over named scalars.

    Parameters
    ----------
    name : str
        Used in the generated functions' file names (``<kernel NAME tick>``).
    states : sequence of str
        Names of the state variables, in the order of the state vector.
    derivatives : sequence of str
        One expression per state: its time derivative, evaluated after ``body``.
    inputs : sequence of str
        Names of the held inputs, in the order of the input tuple ``u``.
    body : str
        Statements computing the derivatives from ``t``, the states, the inputs, the
        prelude's and the sampled statement's names and the constants. It must not
        assign a state, an input, a constant or a sampled name.
    consts : mapping of str to float
        Parameters; each bare name is replaced by its literal (:func:`substitute`).
    prelude : str
        Statements over the inputs and constants only, run once per tick.
    sampled : str
        Statements over ``t`` (and constants) only, run once per distinct stage time;
        a pure function of ``t``.
    namespace : mapping of str to object
        Callables and objects the statements use (``tanh``, the driver's reference);
        bound to locals of the generated functions.
    aux : sequence of str
        Names whose values ``aux(t, x, u)`` returns, in this order.
    """

    name: str
    states: Sequence[str]
    derivatives: Sequence[str]
    inputs: Sequence[str]
    body: str
    consts: Mapping[str, float] = field(default_factory=dict)
    prelude: str = ""
    sampled: str = ""
    namespace: Mapping[str, Any] = field(default_factory=dict)
    aux: Sequence[str] = ()

    def __post_init__(self) -> None:
        if len(self.derivatives) != len(self.states):
            raise ValueError(
                f"Kernel {self.name!r}: {len(self.states)} states but "
                f"{len(self.derivatives)} derivatives"
            )
        given = [*self.states, *self.inputs]
        if len(set(given)) != len(given):
            raise ValueError(f"Kernel {self.name!r}: a state or input name is repeated")
        named = [*given, *self.consts, *self.namespace]
        assigned = set().union(*(_stored_names(textwrap.dedent(s))
                                 for s in (self.body, self.prelude, self.sampled)))
        clash = sorted(n for n in [*named, *assigned] if _reserved(n))
        if clash:
            raise ValueError(
                f"Kernel {self.name!r}: {', '.join(clash)} reserved for the generated code"
            )
        both = sorted(set(self.consts) & set(self.namespace))
        if both:
            raise ValueError(f"Kernel {self.name!r}: {', '.join(both)} both constant and object")
        body = textwrap.dedent(self.body)
        sampled = _stored_names(textwrap.dedent(self.sampled))
        protected = {
            "states": set(self.states), "inputs": set(self.inputs),
            "constants": set(self.consts), "sampled names": sampled,
        }
        for what, names in protected.items():
            bad = _stored_names(body) & names
            if bad:
                raise ValueError(
                    f"Kernel {self.name!r}: the body assigns {what} {', '.join(sorted(bad))}"
                )
        bad = _stored_names(textwrap.dedent(self.prelude)) & (set(self.states) | set(self.consts))
        if bad:
            raise ValueError(f"Kernel {self.name!r}: the prelude assigns {', '.join(sorted(bad))}")

    def _bound(self) -> str:
        return "".join(f", {n}={n}" for n in self.namespace)

    def _unpack(self, level: int) -> list[str]:
        pad = "    " * level
        out = [f"{pad}{', '.join(self.states)}, = x"]
        if self.inputs:
            out.append(f"{pad}{', '.join(self.inputs)}, = u")
        return out

    def _point(self, level: int) -> list[str]:
        return [*self._unpack(level), *_indent(self.prelude, level),
                *_indent(self.sampled, level), *_indent(self.body, level)]

    def rhs_source(self) -> str:
        """Source of ``rhs(t, x, u) -> list`` (constants not yet substituted)."""
        lines = [f"def rhs(t, x, u{self._bound()}):", *self._point(1),
                 f"    return [{', '.join(self.derivatives)}]"]
        return "\n".join(lines) + "\n"

    def aux_source(self) -> str:
        """Source of ``aux(t, x, u) -> tuple`` (constants not yet substituted)."""
        names = ", ".join(self.aux)
        lines = [f"def aux(t, x, u{self._bound()}):", *self._point(1),
                 f"    return ({names}{',' if len(self.aux) == 1 else ''})"]
        return "\n".join(lines) + "\n"

    def tick_source(self) -> str:
        """Source of ``tick(t, h, n, x, u) -> list``: n RK4 steps (see module doc).

        The same operations as :func:`steer_sil.plant.integrate.rk4_steps`: stage inputs
        ``x + (h/2) k``, ``x + h k``, the update ``x + (h/6)(k1 + 2 k2 + 2 k3 + k4)``,
        stage times ``t + h/2`` and ``t + h`` from the running step time.
        """
        n = len(self.states)
        st = list(self.states)
        body = _indent(self.body, 2)
        sampled = _indent(self.sampled, 2)

        def ks(stage: int) -> list[str]:
            return [f"        k{stage}_{i} = {d}" for i, d in enumerate(self.derivatives)]

        lines = [f"def tick(t, h, n, x, u{self._bound()}):", *self._unpack(1),
                 *_indent(self.prelude, 1), *_indent(self.sampled, 1),
                 "    hh = 0.5 * h", "    h6 = h / 6.0", "    ts = t",
                 "    for _ in range(n):",
                 "        # stage 1 at ts", *body, *ks(1),
                 *[f"        b_{i} = {s}" for i, s in enumerate(st)],
                 *[f"        {s} = b_{i} + hh * k1_{i}" for i, s in enumerate(st)],
                 "        # stage 2 at ts + h/2", "        t = ts + hh", *sampled, *body, *ks(2),
                 *[f"        {s} = b_{i} + hh * k2_{i}" for i, s in enumerate(st)],
                 "        # stage 3 at ts + h/2 (same sample)", *body, *ks(3),
                 *[f"        {s} = b_{i} + h * k3_{i}" for i, s in enumerate(st)],
                 "        # stage 4 at ts + h: its sample is the next step's first",
                 "        t = ts + h", *sampled, *body, *ks(4),
                 *[f"        {s} = b_{i} + h6 * (k1_{i} + 2.0 * k2_{i} + 2.0 * k3_{i} + k4_{i})"
                   for i, s in enumerate(st)],
                 "        ts = t",
                 f"    return [{', '.join(st)}]"]
        assert n == len(st)
        return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class KernelFunctions:
    """The functions generated from one :class:`Kernel` and their sources."""

    rhs: Callable[[float, Sequence[float], Sequence[Any]], list[float]]
    tick: Callable[[float, float, int, Sequence[float], Sequence[Any]], list[float]]
    aux: Callable[[float, Sequence[float], Sequence[Any]], tuple[Any, ...]]
    source: str


_SourceKey = tuple[str, tuple[str, ...], tuple[str, ...], tuple[str, ...], str,
                   tuple[tuple[str, float], ...], str, str, tuple[str, ...], tuple[str, ...]]


@functools.lru_cache(maxsize=64)
def _sources(key: _SourceKey) -> tuple[tuple[str, str], ...]:
    name, states, derivatives, inputs, body, consts, prelude, sampled, names, aux = key
    k = Kernel(name, states, derivatives, inputs, body, dict(consts), prelude, sampled,
               dict.fromkeys(names), aux)
    c = dict(consts)
    return (("rhs", substitute(k.rhs_source(), c)), ("tick", substitute(k.tick_source(), c)),
            ("aux", substitute(k.aux_source(), c)))


def compile_kernel(k: Kernel) -> KernelFunctions:
    """Generate ``rhs``, ``tick`` and ``aux`` of ``k`` (constants as literals).

    The sources depend on the statements and constants only, so they (and their
    code objects) are cached; each call binds ``k.namespace`` anew.
    """
    key: _SourceKey = (k.name, tuple(k.states), tuple(k.derivatives), tuple(k.inputs), k.body,
                       tuple(sorted(k.consts.items())), k.prelude, k.sampled,
                       tuple(k.namespace), tuple(k.aux))
    srcs = dict(_sources(key))
    ns = dict(k.namespace)
    fns = {name: compile_function(src, name, ns, f"<kernel {k.name} {name}>")
           for name, src in srcs.items()}
    return KernelFunctions(fns["rhs"], fns["tick"], fns["aux"], "\n".join(srcs.values()))

"""The scenario-key reference (``docs/scenario-keys.md``), built from the loader's own schema.

Nothing here is written by hand twice: every table and key comes from the
code the loader uses (:mod:`steer_sil.harness.scenario.model`), and every
description from the docstrings of the dataclasses the tables map onto
(numpydoc ``Attributes``/``Parameters`` sections; the class docstring's prose
introduces each table). ``steer-sil scenario-keys --out docs/scenario-keys.md``
writes the file, and a test fails when the file in the repository differs from
what :func:`scenario_keys_markdown` builds now.

Where the tables come from
--------------------------
``[scenario]``
    The keys the loader accepts there (``scenario._HEAD_KEYS``), typed and
    described by the fields of the same names of
    :class:`~steer_sil.harness.scenario.model.Scenario`; a field without a default is
    required.
The other harness tables (:data:`~steer_sil.harness.scenario.model.HARNESS_TABLES`)
    The type of the :class:`~steer_sil.harness.scenario.model.Scenario` field of the
    table's name: a dataclass is a table ``[name]``; a ``tuple``/``list`` of a
    dataclass an array of tables ``[[name]]``; ``X | None`` is ``X``. A table
    the loader keeps as raw tables (``[timing]``) is described by the dataclass
    tree that validates it (:data:`RAW_TABLES`). So when the loader's dataclass
    for a table changes, the reference follows by itself; a harness table
    without a dataclass is an error (:class:`ScenarioDocError`) rather than a
    silent gap.
``[ecu]``
    Besides the fields of :class:`~steer_sil.harness.scenario.model.EcuSpec` (a field
    whose description says ``TOML key ``x```` is written as ``x``), every
    system's :attr:`~steer_sil.harness.systems.base.System.ecu_options` dataclass.
Per system
    Each built-in system of the registry
    (:func:`steer_sil.harness.systems.available` with origin ``builtin``): its
    :attr:`~steer_sil.harness.systems.base.System.sections` (a
    :class:`~steer_sil.harness.systems.base.Section` each: name, dataclass, optional,
    description), its ``[ecu]`` options and its ``[criteria]`` dataclass.
    Systems of other distributions are left out, so the file does not depend
    on what is installed.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import types
import typing
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from steer_sil.harness import systems
from steer_sil.harness.scenario import model as sc
from steer_sil.harness.timing.limits import TimingLimits

__all__ = [
    "RAW_TABLES",
    "KeyDoc",
    "ScenarioDocError",
    "TableDoc",
    "field_docs",
    "scenario_keys_markdown",
    "table_docs",
]

COMMAND = "steer-sil scenario-keys --out docs/scenario-keys.md"
"""The command that regenerates ``docs/scenario-keys.md``."""


class ScenarioDocError(ValueError):
    """A scenario table whose schema cannot be found (one line naming the table)."""


def _timing_root() -> type:
    return TimingLimits


RAW_TABLES: dict[str, Callable[[], type]] = {"timing": _timing_root}
"""Harness tables the loader keeps as plain tables: the dataclass tree that checks them."""

_KEYED: dict[tuple[str, str], tuple[str, str, str]] = {
    # TimingLimits.messages: the loader reads [timing.message.<name>] tables and
    # passes the table name as MessageLimits.message (timing_limits.limits_from_dict)
    ("TimingLimits", "messages"): ("message", "<name or id>", "message"),
}
"""Sequence fields written as tables keyed by name: (TOML key, placeholder, key field)."""


# ------------------------------------------------------------------ docstrings


@dataclass(frozen=True, slots=True)
class _Docstring:
    intro: str
    entries: dict[str, str]


_SECTION_RE = re.compile(r"^-{3,}$")
_ROLE_RE = re.compile(r":(?:class|mod|func|meth|attr|data|obj|exc):`(~?)([^`]+)`")


def _clean(text: str) -> str:
    """Docstring text as one Markdown line: roles to code spans, pipes escaped."""

    def role(m: re.Match[str]) -> str:
        target = m.group(2)
        if m.group(1):
            target = target.rsplit(".", 1)[-1]
        return f"`{target}`"

    text = _ROLE_RE.sub(role, text).replace("``", "`")
    text = re.sub(r"\s+", " ", text).strip()
    return text.replace("|", "\\|")


_HEADER_PREFIX_RE = re.compile(r"^`\[\[?[^`]*\]\]?`(?::\s*|\.\s*|\s+)")


def _strip_header(text: str) -> str:
    """``[x]: text`` -> ``Text``: the table's own name at the start of a description."""
    out = _HEADER_PREFIX_RE.sub("", text, count=1)
    return out[:1].upper() + out[1:] if out != text else text


def _parse_docstring(doc: str | None) -> _Docstring:
    """Intro paragraphs and the ``Attributes``/``Parameters`` entries of a docstring."""
    lines = inspect.cleandoc(doc or "").splitlines()
    intro: list[str] = []
    entries: dict[str, list[str]] = {}
    section: str | None = None
    current: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() and _SECTION_RE.match(nxt.strip()) and not line.startswith(" "):
            section = line.strip()
            current = []
            i += 2
            continue
        if section is None:
            intro.append(line)
        elif section in ("Attributes", "Parameters"):
            if line and not line.startswith(" "):
                names = line.split(" : ", 1)[0] if " : " in line else line.rstrip(":")
                current = []
                for name in (n.strip() for n in names.split(",")):
                    if name:
                        entries[name] = current
            elif line.strip():
                current.append(line.strip())
        i += 1
    paragraphs: list[str] = []
    block: list[str] = []
    for line in [*intro, ""]:
        if line.strip():
            block.append(line.strip())
        elif block:
            paragraphs.append(_clean(" ".join(block)))
            block = []
    return _Docstring("\n\n".join(paragraphs), {k: _clean(" ".join(v)) for k, v in
                                                 entries.items()})


def field_docs(cls: type) -> dict[str, str]:
    """One description per field of a dataclass, from its numpydoc sections ("" if none).

    >>> from steer_sil.harness.scenario.model import Criteria
    >>> field_docs(Criteria)["overruns_max"]
    'Largest allowed number of scheduler overruns (realtime mode only).'
    """
    entries = _parse_docstring(cls.__doc__).entries
    return {f.name: entries.get(f.name, "") for f in dataclasses.fields(cls)}


# ------------------------------------------------------------------ types and defaults


def _unoptional(hint: Any) -> Any:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return hint


_SCALARS = {float: "float", int: "int", bool: "bool", str: "string"}


def _plural(text: str) -> str:
    head, sep, rest = text.partition(" ")
    return f"{head}s{sep}{rest}"


def _type_text(hint: Any) -> str:
    hint = _unoptional(hint)
    if hint in _SCALARS:
        return _SCALARS[hint]
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (list, Sequence) and args:
        return "array of " + _plural(_type_text(args[0]))
    if origin is tuple and args:
        if len(args) == 2 and args[1] is Ellipsis:
            return "array of " + _plural(_type_text(args[0]))
        kinds = {_type_text(a) for a in args}
        if len(kinds) == 1:
            return f"array of {len(args)} {_plural(kinds.pop())}"
        return "array (" + ", ".join(_type_text(a) for a in args) + ")"
    if dataclasses.is_dataclass(hint):
        return "table"
    return "any" if hint in (Any, object) else getattr(hint, "__name__", str(hint))


def _toml_value(value: Any) -> str:
    if value is None:
        return "not set"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, (int, float)):
        return f"`{value!r}`"
    if isinstance(value, str):
        return f'`"{value}"`' if value else '`""`'
    if isinstance(value, (list, tuple)):
        return "`[" + ", ".join(_toml_value(v).strip("`") for v in value) + "]`"
    return f"`{value!r}`"


def _default(f: dataclasses.Field[Any]) -> tuple[bool, Any]:
    """(required, default) of a dataclass field."""
    if f.default is not dataclasses.MISSING:
        return False, f.default
    if f.default_factory is not dataclasses.MISSING:
        return False, f.default_factory()
    return True, None


def _hints(cls: type) -> dict[str, Any]:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # pragma: no cover - an unresolvable annotation
        return {f.name: f.type for f in dataclasses.fields(cls)}


def _element(hint: Any) -> tuple[type | None, bool]:
    """(dataclass, is_array) of a field type: ``X``, ``X | None``, ``tuple[X, ...]``, ``list[X]``.
    """
    hint = _unoptional(hint)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return hint, False
    origin = typing.get_origin(hint)
    args = [a for a in typing.get_args(hint) if a is not Ellipsis]
    if origin in (tuple, list, Sequence) and len(args) == 1:
        inner = _unoptional(args[0])
        if isinstance(inner, type) and dataclasses.is_dataclass(inner):
            return inner, True
    return None, False


# ------------------------------------------------------------------ tables


@dataclass(frozen=True, slots=True)
class KeyDoc:
    """One key of a table: its name, type, default and description."""

    key: str
    type: str
    default: str
    description: str


@dataclass(frozen=True, slots=True)
class TableDoc:
    """One scenario table (or array of tables) and its keys."""

    header: str
    intro: str
    keys: tuple[KeyDoc, ...]
    note: str = ""


_TOML_KEY_RE = re.compile(r"TOML key `+([A-Za-z0-9_-]+)`+")


def _key_rows(cls: type, *, skip: Iterable[str] = ()) -> tuple[list[KeyDoc], list[tuple[str, type,
                                                                                       bool]]]:
    """Scalar keys of a dataclass, and its fields that are (arrays of) dataclasses."""
    hints = _hints(cls)
    docs = field_docs(cls)
    rows: list[KeyDoc] = []
    nested: list[tuple[str, type, bool]] = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        hint = hints.get(f.name, f.type)
        sub, array = _element(hint)
        if sub is not None:
            nested.append((f.name, sub, array))
            continue
        if _unoptional(hint) in (object, Any):
            continue  # a placeholder filled from elsewhere (EcuSpec.options)
        desc = docs[f.name]
        key = f.name
        m = _TOML_KEY_RE.search(desc)
        if m:
            key = m.group(1)
        required, default = _default(f)
        expected = f.metadata.get("expected") if f.metadata else None
        if expected:
            desc = f"{desc} Allowed: {expected}." if desc else f"Allowed: {expected}."
        rows.append(KeyDoc(key, _type_text(hint), "required" if required
                           else _toml_value(default), desc))
    return rows, nested


def _tables_of(cls: type, header: str, *, array: bool = False, keyed: str = "",
               skip: Iterable[str] = ()) -> list[TableDoc]:
    """The table of ``cls`` under ``header`` and those of its nested dataclasses."""
    rows, nested = _key_rows(cls, skip=skip)
    head = f"[[{header}]]" if array else f"[{header}]"
    note = keyed
    out = [TableDoc(head, _parse_docstring(cls.__doc__).intro, tuple(rows), note)]
    for name, sub, sub_array in nested:
        spec = _KEYED.get((cls.__name__, name))
        if spec is not None:
            toml_key, placeholder, key_field = spec
            out += _tables_of(sub, f"{header}.{toml_key}.{placeholder}",
                              keyed=f"one table per {placeholder}; the table's name is "
                              f"`{key_field}`", skip=(key_field,))
        else:
            out += _tables_of(sub, f"{header}.{name}", array=sub_array)
    return out


def table_docs(name: str, scenario_type: type | None = None) -> list[TableDoc]:
    """The harness table ``name`` as the loader reads it (see the module docstring).

    Raises
    ------
    ScenarioDocError
        The table has no dataclass in the loader (neither a ``Scenario`` field
        of a dataclass type nor an entry of :data:`RAW_TABLES`).
    """

    scen = scenario_type or sc.Scenario
    hints = _hints(scen)
    if name == "scenario":
        fields_ = {f.name: f for f in dataclasses.fields(scen)}
        docs = field_docs(scen)
        rows = []
        for key in sc._HEAD_KEYS:
            f = fields_.get(key)
            if f is None:
                raise ScenarioDocError(f"[scenario] key {key!r} has no field in {scen.__name__}")
            required, default = _default(f)
            rows.append(KeyDoc(key, _type_text(hints.get(key, f.type)),
                               "required" if required else _toml_value(default), docs[key]))
        return [TableDoc("[scenario]", "The head of every scenario.", tuple(rows))]
    if name in RAW_TABLES:
        return _tables_of(RAW_TABLES[name](), name)
    if name not in hints:
        raise ScenarioDocError(
            f"harness table [{name}] has no field {name!r} in {scen.__name__}; expected a "
            f"dataclass (or a tuple of one) as its type, or an entry in RAW_TABLES"
        )
    cls, array = _element(hints[name])
    if cls is None:
        raise ScenarioDocError(
            f"harness table [{name}]: {scen.__name__}.{name} is not a dataclass nor a tuple of "
            f"one; expected the dataclass the loader builds the table into"
        )
    return _tables_of(cls, name, array=array)


# ------------------------------------------------------------------ Markdown

_KEY_PREFIX_RE = re.compile(r"^`\[[^\]`]+\] [A-Za-z0-9_]+`:\s*")


def _sentence(text: str) -> str:
    text = text.strip()
    if not text:
        return ""
    text = text[:1].upper() + text[1:]
    return text if text.endswith((".", ":", "?", "!")) else text + "."


def _table_md(t: TableDoc, *, lead: Sequence[str] = ()) -> list[str]:
    out = [f"### `{t.header}`", ""]
    for para in (*lead, _strip_header(t.intro) if t.intro else ""):
        if para:
            out += [para, ""]
    if t.note:
        out += [f"*{_sentence(t.note)}*", ""]
    if t.keys:
        out += ["| key | type | default | description |", "|---|---|---|---|"]
        for k in t.keys:
            desc = _KEY_PREFIX_RE.sub("", k.description, count=1)
            out.append(f"| `{k.key}` | {k.type} | {k.default} | {_sentence(desc)} |")
    else:
        out.append("No keys of its own; its tables follow.")
    out.append("")
    return out


def _builtin_systems() -> list[Any]:
    names = systems.available()
    return [systems.get(n) for n in systems.BUILTIN if names.get(n) == "builtin"]


def _besides(intro: str, others: str) -> str:
    """``The X's own keys.`` -> ``The X's own keys (besides OTHERS).``"""
    text = intro.rstrip()
    text = text[:-1] if text.endswith(".") else text
    return f"{text} (besides {others})."


def _raw_intro(name: str, scenario_type: type) -> str:
    """A raw table's intro: the ``Scenario`` field's own description."""
    return _parse_docstring(scenario_type.__doc__).entries.get(name, "")


def scenario_keys_markdown(
    *,
    scenario_type: type | None = None,
    harness_tables: Sequence[str] | None = None,
    system_list: Sequence[Any] | None = None,
) -> str:
    """The Markdown text of ``docs/scenario-keys.md``.

    Parameters
    ----------
    scenario_type : type, optional
        The loaded-scenario dataclass (default :class:`~steer_sil.harness.scenario.model.Scenario`).
    harness_tables : sequence of str, optional
        Table names (default :data:`~steer_sil.harness.scenario.model.HARNESS_TABLES`).
    system_list : sequence of System, optional
        Default: the registry's built-in systems.

    Raises
    ------
    ScenarioDocError
        A harness table without a dataclass (see :func:`table_docs`).
    """

    scen = scenario_type or sc.Scenario
    tables = tuple(harness_tables if harness_tables is not None else sc.HARNESS_TABLES)
    sys_list = list(system_list if system_list is not None else _builtin_systems())
    out = [
        "# Scenario keys",
        "",
        f"<!-- Generated by `{COMMAND}` from the scenario loader's own schema"
        " (harness/scenario/doc.py); do not edit by hand: tests/test_scenario_doc.py fails"
        " when this file and the code differ. -->",
        "",
        "A scenario is a TOML file (or the same tables built in code) with the harness's"
        " tables, the same for every system, and the tables its system adds. Loading is"
        " strict: every table maps onto a frozen dataclass and its keys are passed as"
        " keyword arguments, so an unknown table or key, a value of the wrong type or one"
        " out of range is a one-line error (exit status 2), never ignored. `int` keys take"
        " integers only, `float` keys integers or floats (finite), `bool` keys `true` or"
        " `false`. *not set* means the key is absent (TOML has no null; the code calls it"
        " None); the description says what that means. Checks across keys (ranges that"
        " depend on `duration_s`, keys that need each other) are made by the loader and by"
        " the system and are named in the descriptions.",
        "",
        "Contents: [harness tables](#harness-tables) ("
        + ", ".join(f"`[{t}]`" for t in tables) + "); "
        + "; ".join(f"[system `{s.name}`](#system-{s.name})" for s in sys_list) + ".",
        "",
        "## Harness tables",
        "",
    ]
    for name in tables:
        for i, t in enumerate(table_docs(name, scen)):
            lead: list[str] = []
            if i == 0 and name in RAW_TABLES:  # the Scenario field says what the table is
                lead = [_sentence(_raw_intro(name, scen))]
                t = dataclasses.replace(t, intro="")
            out += _table_md(t, lead=lead)
            if i == 0 and name == "ecu":
                out += ["Each system adds its own `[ecu]` keys (its `ecu_options`), listed"
                        " with the system below.", ""]
            elif i == 0 and name == "criteria":
                out += ["Each system adds its own `[criteria]` keys, listed with the system"
                        " below; all criteria must hold.", ""]
    for s in sys_list:
        out += [f"## System `{s.name}`", "", _sentence(_clean(s.description)), ""]
        cals = ", ".join(f"`{c}`" for c in s.calibrations())
        out += [f"DBC `{s.dbc}`; `[ecu] calibration` not set: `{s.default_calibration}`"
                + (f" (bundled: {cals})" if cals else "") + ".", ""]
        for sec in s.sections:
            absent = ("*If absent: None; the system's check decides whether that is"
                      " allowed.*" if sec.optional else "*If absent: built from the defaults.*")
            docs = _tables_of(sec.type, sec.name)
            out += _table_md(docs[0], lead=[_sentence(_clean(sec.description)), absent])
            for t in docs[1:]:
                out += _table_md(t)
        if s.ecu_options is not None:
            rows, _ = _key_rows(s.ecu_options)
            intro = _parse_docstring(s.ecu_options.__doc__).intro
            out += _table_md(TableDoc("[ecu]", _besides(intro, "`calibration` and `class`"),
                                      tuple(rows)))
        else:
            out += ["### `[ecu]`", "", "No keys besides `calibration` and `class`.", ""]
        rows, _ = _key_rows(s.criteria)
        intro = _parse_docstring(s.criteria.__doc__).intro
        out += _table_md(TableDoc("[criteria]", _besides(intro, "the harness's"),
                                  tuple(rows)))
    while out and out[-1] == "":
        out.pop()
    return "\n".join(out) + "\n"

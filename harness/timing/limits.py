"""Limits of the bus timing analyser (``steer-sil timing``): a frozen dataclass tree.

One loader for a TOML file (:func:`load_limits`) and for a plain mapping
(:func:`limits_from_dict`: a scenario's ``[timing]`` table carries the same
keys). Loading is strict: an unknown key or a bad value is one
:class:`TimingLimitsError` line that names the source, the key and the
expected value. Times are milliseconds of *simulated* time; the analyser
scales them by ``1/R`` for a run at pace ``R`` (:mod:`steer_sil.harness.timing.engine`).

Example::

    [defaults]
    upper_factor = 1.5            # gap > 1.5 x cycle: a (late) violation
    lower_factor = 0.5            # gap < 0.5 x cycle: an (early) violation
    timeout_cycles = 3.0          # silence > 3 x cycle: a timeout
    max_violations_per_id = 0     # the default of max_violations of every message
    max_timeouts_per_id = 0
    max_counter_gaps_per_id = 0
    max_counter_repeats_per_id = 0
    max_crc_failures_per_id = 0
    require_all = false           # every cyclic DBC message must appear in the log

    [message.TAS_Torque]          # a DBC message name, or an id: [message."0x0A0"]
    cycle_ms = 1.0                # instead of GenMsgCycleTime; 0 = not cyclic
    min_gap_ms = 0.2              # absolute lower gap limit instead of lower_factor x cycle
    max_gap_ms = 2.0              # absolute upper gap limit instead of upper_factor x cycle
    max_violations = 3
    jitter_p99_max_ms = 0.3
    max_timeouts = 0
    e2e = { data_id = 33, crc_signal = "CRC", counter_signal = "Counter" }
    required = true               # must appear in the log (default: require_all)

    [[latency]]
    request = "TAS_Torque"
    response = "ECU_MotorCmd"
    p99_max_ms = 1.0
    max_ms = 2.0
    max_unanswered = 0

    [bus]
    load_max = 0.70               # fraction of the bitrate, per 1 s window
    bitrate = 1000000             # instead of the DBC attribute Baudrate
    data_bitrate = 2000000        # CAN FD data phase, instead of the DBC's BaudrateCANFD

>>> limits = limits_from_dict({"defaults": {"upper_factor": 2.0}, "bus": {"load_max": 0.5}})
>>> limits.defaults.upper_factor, limits.defaults.lower_factor, limits.bus.load_max
(2.0, 0.5, 0.5)
>>> limits_from_dict({"defaults": {"uper_factor": 2.0}})
Traceback (most recent call last):
...
steer_sil.harness.timing.limits.TimingLimitsError: <dict>: unknown key defaults.uper_factor; \
expected one of lower_factor, max_counter_gaps_per_id, max_counter_repeats_per_id, \
max_crc_failures_per_id, max_timeouts_per_id, max_violations_per_id, require_all, \
timeout_cycles, upper_factor
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from steer_sil.harness.scenario.tomlfile import tomllib

__all__ = [
    "DEFAULT_LOAD_MAX",
    "BusLimits",
    "DefaultLimits",
    "E2EOverride",
    "LatencyLimits",
    "MessageLimits",
    "TimingLimits",
    "TimingLimitsError",
    "limits_from_dict",
    "load_limits",
]

#: Default bus load limit: the CAN rule of docs/architecture.md ("must stay <= 70 %").
DEFAULT_LOAD_MAX = 0.70


class TimingLimitsError(ValueError):
    """A limits file or ``[timing]`` table with an unknown key or a bad value."""


# ------------------------------------------------------------------- field checks

_T = TypeVar("_T")


def _rule(expected: str, kind: type, ok: Callable[[Any], bool] = lambda v: True) -> dict[str, Any]:
    """Field metadata: the value's type, a predicate and the text of what is expected."""
    return {"expected": expected, "kind": kind, "ok": ok}


def _type_ok(value: Any, kind: type) -> bool:
    if kind is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    if kind is float:
        return isinstance(value, (int, float)) and math.isfinite(float(value))
    return isinstance(value, kind)


def _validate(obj: Any) -> None:
    """Check every field of a limits dataclass against its metadata rule.

    Raises ``ValueError("<field> must be <expected>, got <value>")``; ints given
    for float fields are stored as floats.
    """
    for f in dataclasses.fields(obj):
        rule = f.metadata.get("expected")
        if rule is None:
            continue
        value = getattr(obj, f.name)
        if value is None and f.default is None:
            continue
        kind, ok = f.metadata["kind"], f.metadata["ok"]
        if not _type_ok(value, kind) or not ok(value):
            raise ValueError(f"{f.name} must be {rule}, got {value!r}")
        if kind is float and not isinstance(value, float):
            object.__setattr__(obj, f.name, float(value))


def _count(expected: str = "an integer >= 0") -> dict[str, Any]:
    return _rule(expected, int, lambda v: v >= 0)


def _ms(expected: str = "a number > 0 ms") -> dict[str, Any]:
    return _rule(expected, float, lambda v: v > 0)


# ------------------------------------------------------------------------ tables


@dataclass(frozen=True, slots=True)
class DefaultLimits:
    """``[defaults]``: the rule of the cycle-time check and the per-id default limits.

    Attributes
    ----------
    upper_factor : float
        A gap longer than ``upper_factor`` x cycle time is a (late) violation; > 1.
    lower_factor : float
        A gap shorter than ``lower_factor`` x cycle time is an (early) violation; in [0, 1).
    timeout_cycles : float
        A silence longer than ``timeout_cycles`` x cycle time is a timeout; > 1.
    max_violations_per_id, max_timeouts_per_id, max_counter_gaps_per_id, \
max_counter_repeats_per_id, max_crc_failures_per_id : int
        Default of the per-message limits of the same name (without ``_per_id``).
    require_all : bool
        Every message with a cycle time must appear in the log (a message's own
        ``required`` overrides this).
    """

    upper_factor: float = field(default=1.5, metadata=_rule("a number > 1", float, lambda v: v > 1))
    lower_factor: float = field(
        default=0.5, metadata=_rule("a number in [0, 1)", float, lambda v: 0 <= v < 1)
    )
    timeout_cycles: float = field(
        default=3.0, metadata=_rule("a number > 1", float, lambda v: v > 1)
    )
    max_violations_per_id: int = field(default=0, metadata=_count())
    max_timeouts_per_id: int = field(default=0, metadata=_count())
    max_counter_gaps_per_id: int = field(default=0, metadata=_count())
    max_counter_repeats_per_id: int = field(default=0, metadata=_count())
    max_crc_failures_per_id: int = field(default=0, metadata=_count())
    require_all: bool = field(default=False, metadata=_rule("true or false", bool))

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True, slots=True)
class E2EOverride:
    """``e2e`` of a message: declares or overrides its E2E protection (profile 2 style).

    Attributes
    ----------
    data_id : int or None
        Data id 0..255 (required when the DBC has no ``E2EDataID`` for the message).
    crc_signal, counter_signal : str or None
        Signal names of the CRC and the alive counter (DBC attribute or "CRC"/"Counter").
    """

    data_id: int | None = field(
        default=None, metadata=_rule("an integer 0..255", int, lambda v: 0 <= v <= 255)
    )
    crc_signal: str | None = field(
        default=None, metadata=_rule("a signal name", str, lambda v: v != "")
    )
    counter_signal: str | None = field(
        default=None, metadata=_rule("a signal name", str, lambda v: v != "")
    )

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True, slots=True)
class MessageLimits:
    """``[message.<name or id>]``: the expectations and limits of one frame.

    Attributes
    ----------
    message : str
        DBC message name, or an arbitration id ``"0x1A0"`` / ``"416"`` (ids above
        0x7FF are extended).
    cycle_ms : float or None
        Cycle time instead of ``GenMsgCycleTime``, ms; 0 = not cyclic (counted, not timed).
    min_gap_ms, max_gap_ms : float or None
        Absolute gap limits instead of ``lower_factor``/``upper_factor`` x cycle, ms.
    max_violations, max_timeouts, max_counter_gaps, max_counter_repeats, \
max_crc_failures : int or None
        Limits of the counts; None takes the ``[defaults]`` value.
    jitter_p99_max_ms : float or None
        Limit of the 99th percentile of |gap - cycle|, ms.
    e2e : E2EOverride or None
        E2E declaration/override.
    required : bool or None
        The message must appear in the log; None = ``[defaults] require_all``.
    """

    message: str = field(metadata=_rule("a message name or id", str, lambda v: v != ""))
    cycle_ms: float | None = field(default=None, metadata=_rule("a number >= 0 ms", float,
                                                                lambda v: v >= 0))
    min_gap_ms: float | None = field(default=None, metadata=_rule("a number >= 0 ms", float,
                                                                  lambda v: v >= 0))
    max_gap_ms: float | None = field(default=None, metadata=_ms())
    max_violations: int | None = field(default=None, metadata=_count())
    jitter_p99_max_ms: float | None = field(default=None, metadata=_ms())
    max_timeouts: int | None = field(default=None, metadata=_count())
    max_counter_gaps: int | None = field(default=None, metadata=_count())
    max_counter_repeats: int | None = field(default=None, metadata=_count())
    max_crc_failures: int | None = field(default=None, metadata=_count())
    e2e: E2EOverride | None = None
    required: bool | None = field(default=None, metadata=_rule("true or false", bool))

    def __post_init__(self) -> None:
        _validate(self)
        if (
            self.min_gap_ms is not None
            and self.max_gap_ms is not None
            and not self.min_gap_ms < self.max_gap_ms
        ):
            raise ValueError(
                f"min_gap_ms must be smaller than max_gap_ms {self.max_gap_ms:g}, "
                f"got {self.min_gap_ms:g}"
            )


@dataclass(frozen=True, slots=True)
class LatencyLimits:
    """``[[latency]]``: one request -> response pair and its limits.

    The latency of a request frame is the time to the next response frame in
    the log; a request followed by another request before any response is
    *unanswered*.

    Attributes
    ----------
    request, response : str
        DBC message names or arbitration ids.
    p99_max_ms, max_ms : float or None
        Limits of the 99th percentile and of the largest latency, ms.
    max_unanswered : int or None
        Limit of the unanswered requests.
    """

    request: str = field(metadata=_rule("a message name or id", str, lambda v: v != ""))
    response: str = field(metadata=_rule("a message name or id", str, lambda v: v != ""))
    p99_max_ms: float | None = field(default=None, metadata=_ms())
    max_ms: float | None = field(default=None, metadata=_ms())
    max_unanswered: int | None = field(default=None, metadata=_count())

    def __post_init__(self) -> None:
        _validate(self)
        if self.request == self.response:
            raise ValueError(f"response must differ from request, got {self.response!r} twice")


@dataclass(frozen=True, slots=True)
class BusLimits:
    """``[bus]``.

    Attributes
    ----------
    load_max : float or None
        Limit of the measured load of every 1 s window, fraction in (0, 1];
        None = :data:`DEFAULT_LOAD_MAX`.
    bitrate : int or None
        Bitrate, bit/s, instead of the DBC attribute ``Baudrate``.
    data_bitrate : int or None
        Data bitrate of the CAN FD frames with bit-rate switch, bit/s, for the
        schedule load, instead of the DBC attribute ``BaudrateCANFD``.
    """

    load_max: float | None = field(
        default=None, metadata=_rule("a fraction in (0, 1]", float, lambda v: 0 < v <= 1)
    )
    bitrate: int | None = field(
        default=None, metadata=_rule("an integer > 0 bit/s", int, lambda v: v > 0)
    )
    data_bitrate: int | None = field(
        default=None, metadata=_rule("an integer > 0 bit/s", int, lambda v: v > 0)
    )

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True, slots=True)
class TimingLimits:
    """All limits of one analysis (the root of the tree).

    Attributes
    ----------
    defaults : DefaultLimits
    messages : tuple of MessageLimits
        At most one entry per message.
    latency : tuple of LatencyLimits
    bus : BusLimits
    """

    defaults: DefaultLimits = field(default_factory=DefaultLimits)
    messages: tuple[MessageLimits, ...] = ()
    latency: tuple[LatencyLimits, ...] = ()
    bus: BusLimits = field(default_factory=BusLimits)

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for m in self.messages:
            if m.message in seen:
                raise ValueError(f"messages must name each message once, got {m.message!r} twice")
            seen.add(m.message)

    def message(self, key: str) -> MessageLimits | None:
        """The limits of message ``key`` (as written in the limits), None when absent."""
        for m in self.messages:
            if m.message == key:
                return m
        return None


# ------------------------------------------------------------------------ loading


def _build(cls: type[_T], table: Any, where: str, src: str, **fixed: Any) -> _T:
    """One table -> ``cls(**table)``; unknown keys and bad values as one-line errors."""
    if not isinstance(table, Mapping):
        raise TimingLimitsError(f"{src}: {where} must be a table, got {table!r}")
    names = [f.name for f in dataclasses.fields(cls) if f.name not in fixed]  # type: ignore[arg-type]
    for key in table:
        if key not in names:
            raise TimingLimitsError(
                f"{src}: unknown key {where}.{key}; expected one of {', '.join(sorted(names))}"
            )
    kwargs = dict(table)
    kwargs.update(fixed)
    try:
        return cls(**kwargs)
    except ValueError as e:
        raise TimingLimitsError(f"{src}: {where}.{e}") from e
    except TypeError as e:  # a required key is missing
        missing = [
            f.name
            for f in dataclasses.fields(cls)  # type: ignore[arg-type]
            if f.name not in kwargs
            and f.default is dataclasses.MISSING
            and f.default_factory is dataclasses.MISSING
        ]
        raise TimingLimitsError(
            f"{src}: missing key {where}.{missing[0] if missing else '?'}"
        ) from e


def limits_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> TimingLimits:
    """Build :class:`TimingLimits` from a mapping with the keys of a limits file.

    Parameters
    ----------
    data : mapping
        Tables ``defaults``, ``message`` (a table of tables, keyed by message
        name or id), ``latency`` (a list of tables), ``bus``; all optional.
    source : str
        Named in error messages (the file, or ``"scenario.toml: [timing]"``).

    Raises
    ------
    TimingLimitsError
        Unknown key, wrong type or value out of range; one line naming the key.
    """
    if not isinstance(data, Mapping):
        raise TimingLimitsError(f"{source}: expected a table of timing limits, got {data!r}")
    tables = ("bus", "defaults", "latency", "message")
    for key in data:
        if key not in tables:
            raise TimingLimitsError(
                f"{source}: unknown key {key}; expected one of {', '.join(tables)}"
            )
    defaults = _build(DefaultLimits, data.get("defaults", {}), "defaults", source)
    bus = _build(BusLimits, data.get("bus", {}), "bus", source)
    raw_messages = data.get("message", {})
    if not isinstance(raw_messages, Mapping):
        raise TimingLimitsError(
            f"{source}: message must be a table of [message.<name>] tables, got {raw_messages!r}"
        )
    messages = []
    for name, table in raw_messages.items():
        where = f"message.{name}"
        if not isinstance(table, Mapping):
            raise TimingLimitsError(f"{source}: {where} must be a table, got {table!r}")
        body = dict(table)
        if "e2e" in body:
            body["e2e"] = _build(E2EOverride, body["e2e"], f"{where}.e2e", source)
        messages.append(_build(MessageLimits, body, where, source, message=str(name)))
    raw_latency = data.get("latency", [])
    if not isinstance(raw_latency, list):
        raise TimingLimitsError(
            f"{source}: latency must be a list of [[latency]] tables, got {raw_latency!r}"
        )
    latency = tuple(
        _build(LatencyLimits, t, f"latency[{i}]", source) for i, t in enumerate(raw_latency)
    )
    return TimingLimits(defaults=defaults, messages=tuple(messages), latency=latency, bus=bus)


def load_limits(path: str | Path) -> TimingLimits:
    """Load a limits TOML file (keys as :func:`limits_from_dict`).

    Raises
    ------
    FileNotFoundError
        No such file.
    TimingLimitsError
        Not TOML, or a bad key or value.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no timing limits file {str(p)!r}")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise TimingLimitsError(f"{p}: not valid TOML: {e}") from e
    return limits_from_dict(data, str(p))

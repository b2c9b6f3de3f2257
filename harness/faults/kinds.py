"""The fault kinds: one table of what each kind takes and does.

A scenario's ``[[faults]]`` entry (:class:`FaultSpec`) and ``steer-sil log mutate``
(:mod:`steer_sil.harness.faults.mutate`) both read their kinds from here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

from steer_sil.harness.faults import edits

__all__ = ["CHECK_OF_KIND", "DEFAULT_JUMP", "E2E_KINDS", "EDIT_KINDS", "FAULT_KINDS", "KINDS",
           "REFERENCED_KINDS", "SIGNAL_KINDS", "FaultSpec", "Kind", "log_fields"]


Edit = Callable[[Any, Any, edits.Frame], None]
"""A frame edit: (the compiled fault, the frame's message codec, the frame)."""

DEFAULT_JUMP = 2
"""Counter step of ``counter-jump`` when ``jump`` is not given."""


def _ms_to_s(ms: float) -> float:
    return ms * 1e-3


@dataclass(frozen=True, slots=True)
class Kind:
    """One fault kind: what it takes and what it does (a row of :data:`KINDS`).

    Attributes
    ----------
    args : tuple of str
        The ``[[faults]]`` keys of its argument (besides the window and the reaction).
    signal : bool
        It edits one signal: its target is ``MESSAGE.SIGNAL``.
    check : str or None
        The receiver check that catches it (the key into ``Diagnosis.inputs``).
    edit : callable or None
        Its frame edit (:mod:`steer_sil.harness.faults.edits`); None: not a frame edit
        (the injector acts on the bus or on a node instead).
    edit_order : int or None
        Where its edit comes when several faults hit one frame (lowest first).
    whole_frame : bool
        The edit works on any payload; the others need the DBC length and fail
        (counted) on a frame they cannot decode.
    e2e : bool
        It breaks the E2E protection on purpose (protected messages only).
    referenced : bool
        The edit takes a reference from the last frame at or before the window start.
    log_arg : str or None
        The field of its argument in a ``log mutate`` fault.
    to_log : callable or None
        The scenario argument converted to ``log_arg`` (None: the same value).
    log_default : object
        ``log_arg`` when the scenario does not give the argument.
    """

    args: tuple[str, ...] = ()
    signal: bool = False
    check: str | None = None
    edit: Edit | None = None
    edit_order: int | None = None
    whole_frame: bool = False
    e2e: bool = False
    referenced: bool = False
    log_arg: str | None = None
    to_log: Callable[[Any], Any] | None = None
    log_default: Any = None


KINDS: dict[str, Kind] = {
    "drop": Kind(check="timeout", edit=edits.drop, edit_order=0, whole_frame=True),
    "loss": Kind(),
    "delay": Kind(args=("delay_ms",), check="timeout", edit=edits.delay, edit_order=10,
                  whole_frame=True, log_arg="delay_s", to_log=_ms_to_s),
    "crc": Kind(check="crc", edit=edits.crc, edit_order=8, e2e=True),
    "freeze-counter": Kind(check="repeated", edit=edits.freeze_counter, edit_order=6, e2e=True,
                           referenced=True),
    "counter-jump": Kind(args=("jump",), check="counter", edit=edits.counter_jump,
                         edit_order=7, e2e=True, log_arg="jump", log_default=DEFAULT_JUMP),
    "repeat": Kind(check="repeated", edit=edits.repeat, edit_order=1, referenced=True),
    "stuck": Kind(args=("value",), signal=True, edit=edits.value, edit_order=2,
                  referenced=True, log_arg="value"),
    "offset": Kind(args=("value",), signal=True, edit=edits.value, edit_order=3,
                   log_arg="value"),
    "scale": Kind(args=("factor",), signal=True, edit=edits.value, edit_order=4,
                  log_arg="factor"),
    "out-of-range": Kind(args=("side",), signal=True, check="range", edit=edits.value,
                         edit_order=5, log_arg="side", log_default="high"),
    "length": Kind(args=("length",), check="length", edit=edits.length, edit_order=9,
                   whole_frame=True, log_arg="length"),
    "babble": Kind(args=("rate_hz",), check="crc"),
    "kill": Kind(args=("restart_after_s",), check="timeout"),
}
"""The fault kinds, in the order the documents list them (docs/faults.md says what
each does in lockstep and realtime). A new kind is one row here plus its edit in
:mod:`steer_sil.harness.faults.edits` (or its handling in the injector)."""

FAULT_KINDS = tuple(KINDS)
"""Kinds of ``[[faults]]``."""

SIGNAL_KINDS = frozenset(k for k, row in KINDS.items() if row.signal)
"""Kinds that edit one signal: their target is ``MESSAGE.SIGNAL``."""

EDIT_KINDS = tuple(sorted((k for k, row in KINDS.items() if row.edit is not None),
                          key=lambda k: KINDS[k].edit_order or 0))
"""The frame-editing kinds (``log mutate``'s), in the order they apply to one frame."""

E2E_KINDS = frozenset(k for k, row in KINDS.items() if row.e2e)
"""Kinds that break the E2E protection on purpose (protected messages only)."""

REFERENCED_KINDS = frozenset(k for k, row in KINDS.items() if row.referenced)
"""Edits that take a reference from the last frame at or before the window start."""

CHECK_OF_KIND: dict[str, str] = {k: row.check for k, row in KINDS.items() if row.check}
"""The receiver check that catches each kind (the key into ``Diagnosis.inputs``)."""

@dataclass(frozen=True, slots=True)
class FaultSpec:
    """``[[faults]]``: one fault on the bus, its time window, target and expected reaction.

    The fault acts in the sender's transmit path (or as a disturbance on the
    bus), never inside the receiver; docs/faults.md defines every kind in
    lockstep and realtime and how the reaction is judged.

    Attributes
    ----------
    kind : str
        One of ``drop``, ``loss``, ``delay``, ``crc``, ``freeze-counter``,
        ``counter-jump``, ``repeat``, ``stuck``, ``offset``, ``scale``,
        ``out-of-range``, ``length``, ``babble``, ``kill``; required.
    target : str
        What the fault hits: a DBC message (``TAS_Torque``), a signal
        (``INV_Rotor.RotorSpeed``: the kinds stuck, offset, scale, out-of-range)
        or, for ``kill``, a node: ``ECU``, ``recorder`` or a DBC node the plant
        plays (``TAS``, ``WAS``, ...); required.
    start_s : float
        Start of the window, s of run time (simulated time in lockstep, the
        plant's clock in realtime), >= 0.
    end_s : float or None
        End of the window (exclusive), s; not set: to the end of the run.
    frames : int or None
        At most this many frames are affected (the first ones in the window);
        not set: every frame in the window.
    delay_ms : float or None
        ``delay``: how much later the frames go out, ms (> 0).
    value : float or None
        ``offset``: added to the physical value (DBC unit); ``stuck``: the value
        held (not set: the value at the window start).
    factor : float or None
        ``scale``: the physical value is multiplied by it.
    side : str or None
        ``out-of-range``: ``"high"`` (default) or ``"low"``.
    length : int or None
        ``length``: the wrong payload length, bytes (0..8, not the DBC's).
    jump : int or None
        ``counter-jump``: added to the alive counter, 1..15 (default 2).
    rate_hz : float or None
        ``babble``: frames per second of the babbling sender (default 5000).
    restart_after_s : float or None
        ``kill``: the node starts again this long after the kill, s (not set:
        it stays dead); the ECU is started again by the launcher, a sensor
        node resumes with its counters from 0.
    dtc : str or None
        Expected reaction: the DTC bit (by name, e.g. ``"TAS_CRC"``) the ECU
        must raise; not set: the system's default for the kind and target
        (docs/faults.md), ``""``: no DTC expected.
    within_cycles : int or None
        The DTC must show within this many cycles of the first affected frame
        (cycles of the target message or of the DTC frame, the longer); not
        set: any time before the end of the run.
    safe_state_within_cycles : int or None
        The ECU (for ``kill`` of the ECU: the actuator) must be in a safe state
        within this many cycles; not set: not judged.
    recover_after_frames : int or None
        After the window the DTC must clear after this many good frames (two
        cycles of slack either way, four in realtime, plus the DTC frame's
        cycle) and the ECU
        return to operation by the end of the run; not set: not judged.
    end_reason : str or None
        The run must end with this reason (a part of the run's end reason, the
        exit statuses, or the name of a failed criterion); not set: not judged.
    """

    kind: str
    target: str
    start_s: float = 0.0
    end_s: float | None = None
    frames: int | None = None
    delay_ms: float | None = None
    value: float | None = None
    factor: float | None = None
    side: str | None = None
    length: int | None = None
    jump: int | None = None
    rate_hz: float | None = None
    restart_after_s: float | None = None
    dtc: str | None = None
    within_cycles: int | None = None
    safe_state_within_cycles: int | None = None
    recover_after_frames: int | None = None
    end_reason: str | None = None

    def __post_init__(self) -> None:
        k = self.kind
        if k not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {k!r}")
        if not self.target:
            raise ValueError("target must name a message, a signal or a node")
        if not self.start_s >= 0.0:
            raise ValueError(f"start_s must be >= 0 s, got {self.start_s!r}")
        if self.end_s is not None and not self.end_s > self.start_s:
            raise ValueError(f"end_s must be greater than start_s = {self.start_s:g} s, "
                             f"got {self.end_s!r}")
        wanted = KINDS[k].args
        for name in _ARG_NAMES:
            if getattr(self, name) is not None and name not in wanted:
                raise ValueError(f"{k} takes no {name}")
        signal = "." in self.target
        row = KINDS[k]
        if row.signal and not signal:
            raise ValueError(f"{k} edits a signal: target must be MESSAGE.SIGNAL, "
                             f"got {self.target!r}")
        if not row.signal and signal:
            raise ValueError(f"{k} acts on whole frames: target must be a message"
                             f"{' or a node' if k == 'kill' else ''}, got {self.target!r}")
        for name in ("frames", "within_cycles", "safe_state_within_cycles",
                     "recover_after_frames"):
            v = getattr(self, name)
            if v is not None and v < (1 if name in ("frames", "recover_after_frames") else 0):
                raise ValueError(f"{name} must be >= "
                                 f"{1 if name in ('frames', 'recover_after_frames') else 0}, "
                                 f"got {v!r}")
        if k == "delay" and not (self.delay_ms is not None and self.delay_ms > 0.0):
            raise ValueError(f"delay needs delay_ms > 0, got {self.delay_ms!r}")
        if k == "offset" and self.value is None:
            raise ValueError("offset needs a value (added, in the signal's DBC unit)")
        if k == "scale" and self.factor is None:
            raise ValueError("scale needs a factor")
        if k == "out-of-range" and self.side not in (None, "high", "low"):
            raise ValueError(f"side must be 'high' or 'low', got {self.side!r}")
        if k == "length" and not (self.length is not None and 0 <= self.length <= 8):
            raise ValueError(f"length needs a byte count 0..8, got {self.length!r}")
        if self.jump is not None and not 1 <= self.jump <= 15:
            raise ValueError(f"jump must be within 1..15, got {self.jump!r}")
        if self.rate_hz is not None and not 0.0 < self.rate_hz <= 100_000.0:
            raise ValueError(f"rate_hz must be in (0, 100000] Hz, got {self.rate_hz!r}")
        if self.restart_after_s is not None:
            if not self.restart_after_s > 0.0:
                raise ValueError(f"restart_after_s must be > 0 s, got {self.restart_after_s!r}")
            if self.end_s is not None:
                raise ValueError("kill with restart_after_s takes no end_s (the node is back "
                                 "restart_after_s after start_s)")

    @property
    def message(self) -> str:
        """The message (or node) part of :attr:`target`."""
        return self.target.partition(".")[0]

    @property
    def signal(self) -> str | None:
        """The signal part of :attr:`target` (None for a message or a node)."""
        return self.target.partition(".")[2] or None

    @property
    def until_s(self) -> float | None:
        """When the fault stops acting, s: ``end_s``, or ``start_s + restart_after_s``."""
        if self.restart_after_s is not None:
            return self.start_s + self.restart_after_s
        return self.end_s

    def contains(self, t: float) -> bool:
        """Whether run time ``t`` (s) is inside the window ``[start_s, end_s)``."""
        end = self.until_s
        return self.start_s <= t and (end is None or t < end)


_ARG_NAMES = tuple(f.name for f in fields(FaultSpec)
                   if any(f.name in row.args for row in KINDS.values()))
"""The kinds' argument keys, in the order of :class:`FaultSpec`'s fields."""


def log_fields(f: FaultSpec) -> dict[str, Any]:
    """The argument of a frame-editing scenario fault as ``log mutate`` fields."""
    row = KINDS[f.kind]
    if row.log_arg is None:
        return {}
    arg = getattr(f, row.args[0])
    if arg is None:
        arg = row.log_default
    elif row.to_log is not None:
        arg = row.to_log(arg)
    return {row.log_arg: arg}

"""The fault kinds: one table of what each kind takes and does.

A scenario's ``[[faults]]`` entry (:class:`FaultSpec`) and ``steer-sil log mutate``
(:mod:`steer_sil.harness.faults.mutate`) both read their kinds from here.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["FAULT_KINDS", "SIGNAL_KINDS", "FaultSpec"]


FAULT_KINDS = (
    "drop", "loss", "delay", "crc", "freeze-counter", "counter-jump", "repeat", "stuck",
    "offset", "scale", "out-of-range", "length", "babble", "kill",
)
"""Kinds of ``[[faults]]`` (docs/faults.md says what each does in lockstep and realtime)."""

SIGNAL_KINDS = frozenset({"stuck", "offset", "scale", "out-of-range"})
"""Kinds that edit one signal: their target is ``MESSAGE.SIGNAL``."""

_FAULT_ARGS: dict[str, tuple[str, ...]] = {
    "delay": ("delay_ms",), "stuck": ("value",), "offset": ("value",), "scale": ("factor",),
    "out-of-range": ("side",), "length": ("length",), "counter-jump": ("jump",),
    "babble": ("rate_hz",), "kill": ("restart_after_s",),
}
_ARG_NAMES = ("delay_ms", "value", "factor", "side", "length", "jump", "rate_hz",
              "restart_after_s")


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
        if k not in FAULT_KINDS:
            raise ValueError(f"kind must be one of {', '.join(FAULT_KINDS)}, got {k!r}")
        if not self.target:
            raise ValueError("target must name a message, a signal or a node")
        if not self.start_s >= 0.0:
            raise ValueError(f"start_s must be >= 0 s, got {self.start_s!r}")
        if self.end_s is not None and not self.end_s > self.start_s:
            raise ValueError(f"end_s must be greater than start_s = {self.start_s:g} s, "
                             f"got {self.end_s!r}")
        wanted = _FAULT_ARGS.get(k, ())
        for name in _ARG_NAMES:
            if getattr(self, name) is not None and name not in wanted:
                raise ValueError(f"{k} takes no {name}")
        signal = "." in self.target
        if k in SIGNAL_KINDS and not signal:
            raise ValueError(f"{k} edits a signal: target must be MESSAGE.SIGNAL, "
                             f"got {self.target!r}")
        if k not in SIGNAL_KINDS and signal:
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

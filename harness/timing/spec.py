"""What a timing analysis checks: the frames, their E2E checks, the latency pairs."""

from __future__ import annotations

import math
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from steer_sil.harness.can.database import (
    COUNTER_SIGNAL_ATTRIBUTE,
    CRC_SIGNAL_ATTRIBUTE,
    DATA_ID_ATTRIBUTE,
    CodecError,
)
from steer_sil.harness.can.message import MessageCodec
from steer_sil.harness.logs.ids import SelectionError, format_frame_id, parse_frame_id
from steer_sil.harness.timing.limits import (
    DEFAULT_LOAD_MAX,
    E2EOverride,
)

__all__ = [
    "TOLERANCE_S",
    "E2ECheck",
    "FrameSpec",
    "LatencyPair",
    "TimingConfigError",
    "TimingSpec",
    "parse_frame_key",
]


TOLERANCE_S = 0.5e-6

FrameKey = tuple[int, bool]
FloatArray = NDArray[np.float64]


class TimingConfigError(ValueError):
    """The spec cannot be built: a limit names an unknown message, a bad E2E layout, ..."""


def parse_frame_key(text: str) -> FrameKey | None:
    """An id literal (``0x1A0``, ``416``) as (id, extended), None when ``text`` is no number.

    Ids above 0x7FF are extended.

    >>> parse_frame_key("0x0A0"), parse_frame_key("0x18EBFF00"), parse_frame_key("TAS_Torque")
    ((160, False), (418119424, True), None)
    """
    t = text.strip().lower()
    if not t or not (t[0].isdigit()):
        return None
    try:
        value = parse_frame_id(t)
    except SelectionError as e:
        if t.startswith("0x") or t.isdigit():
            raise TimingConfigError(str(e)) from e
        return None  # a name that starts with a digit
    return value, value > 0x7FF


# ------------------------------------------------------------------------- spec


@dataclass(frozen=True, slots=True)
class E2ECheck:
    """The E2E check of one message: one callable plus the counter modulus.

    Attributes
    ----------
    check : callable
        ``check(data) -> (counter, crc_ok)``; may raise ``ValueError`` for a
        frame it cannot read (counted as a CRC failure).
    counter_modulus : int
        The alive counter counts modulo this (16 for a 4-bit counter).
    data_id : int
    profile : str
    crc_signal, counter_signal : str
    """

    check: Callable[[bytes], tuple[int, bool]]
    counter_modulus: int
    data_id: int
    profile: str = "P02"
    crc_signal: str = "CRC"
    counter_signal: str = "Counter"


@dataclass(frozen=True, slots=True)
class FrameSpec:
    """What is expected of one frame id. Times in *simulated* time, s.

    Attributes
    ----------
    frame_id, extended : int, bool
    name : str or None
        DBC message name; None for an id the DBC does not know.
    dlc : int or None
        DBC length, bytes.
    cycle_s : float or None
        Expected cycle time; None = not cyclic (counted, not timed).
    cycle_source : str
        ``"dbc"``, ``"limits"`` or ``""``.
    min_gap_s, max_gap_s : float or None
        Absolute gap limits (replace ``lower_factor``/``upper_factor`` x cycle).
    e2e : E2ECheck or None
    e2e_note : str or None
        Why a declared E2E protection is not checked.
    max_violations, max_timeouts, max_counter_gaps, max_counter_repeats, \
max_crc_failures : int
    jitter_p99_max_s : float or None
    required : bool
        The id must appear in the log.
    explicit : frozenset of str
        Names of the limits given for this message in the limits (the others
        are defaults; a default limit that cannot be evaluated is "n/a", an
        explicit one fails).
    """

    frame_id: int
    extended: bool
    name: str | None = None
    dlc: int | None = None
    cycle_s: float | None = None
    cycle_source: str = ""
    min_gap_s: float | None = None
    max_gap_s: float | None = None
    e2e: E2ECheck | None = None
    e2e_note: str | None = None
    max_violations: int = 0
    max_timeouts: int = 0
    max_counter_gaps: int = 0
    max_counter_repeats: int = 0
    max_crc_failures: int = 0
    jitter_p99_max_s: float | None = None
    required: bool = False
    explicit: frozenset[str] = frozenset()

    @property
    def key(self) -> FrameKey:
        """(arbitration id, extended flag)."""
        return self.frame_id, self.extended

    @property
    def label(self) -> str:
        """``name (0x0A0)`` or the id alone."""
        ident = format_frame_id(self.frame_id, self.extended)
        return f"{self.name} ({ident})" if self.name else ident


@dataclass(frozen=True, slots=True)
class LatencyPair:
    """A request -> response pair and its limits (simulated time, s)."""

    request: FrameKey
    response: FrameKey
    request_name: str
    response_name: str
    p99_max_s: float | None = None
    max_s: float | None = None
    max_unanswered: int | None = None


@dataclass(frozen=True, slots=True)
class TimingSpec:
    """Everything the analysis needs besides the frames.

    Attributes
    ----------
    frames : tuple of FrameSpec
        The DBC's messages and the ids named in the limits.
    upper_factor, lower_factor, timeout_cycles : float
        The relative rule (see the module docstring).
    time_scale : float
        Pace ``R`` of the run; expected times are multiplied by ``1/R``.
    latency : tuple of LatencyPair
    bitrate : int or None
        bit/s; None = no bus load (reason in ``bus_note``).
    schedule_load : float or None
        Schedule load of the expected cycle times at pace 1, fraction.
    bus_note : str or None
        Why the bitrate or schedule load is missing or partial.
    load_max : float or None
        Limit of the measured load per window; None = not checked.
    load_max_explicit : bool
    window_s : float
        Bus load window, s of log time.
    tolerance_s : float
        Gap comparison tolerance, s.
    start_s, end_s : float or None
        Log start/end timestamps; None = first/last timestamp of the log.
    dbc : str
        Name of the DBC, for the report.
    notes : tuple of str
        Remarks from building the spec (non-strict DBC load, ...).
    """

    frames: tuple[FrameSpec, ...] = ()
    upper_factor: float = 1.5
    lower_factor: float = 0.5
    timeout_cycles: float = 3.0
    time_scale: float = 1.0
    latency: tuple[LatencyPair, ...] = ()
    bitrate: int | None = None
    schedule_load: float | None = None
    bus_note: str | None = None
    load_max: float | None = DEFAULT_LOAD_MAX
    load_max_explicit: bool = False
    window_s: float = 1.0
    tolerance_s: float = TOLERANCE_S
    start_s: float | None = None
    end_s: float | None = None
    dbc: str = ""
    notes: tuple[str, ...] = ()
    _index: dict[FrameKey, FrameSpec] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )

    def __post_init__(self) -> None:
        for name in ("upper_factor", "timeout_cycles"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 1.0):
                raise ValueError(f"{name} must be a number > 1, got {value!r}")
        if not 0.0 <= self.lower_factor < 1.0:
            raise ValueError(f"lower_factor must be in [0, 1), got {self.lower_factor!r}")
        if not (math.isfinite(self.time_scale) and self.time_scale > 0.0):
            raise ValueError(f"time_scale must be a number > 0, got {self.time_scale!r}")
        if not (math.isfinite(self.window_s) and self.window_s > 0.0):
            raise ValueError(f"window_s must be > 0 s, got {self.window_s!r}")
        if not self.tolerance_s >= 0.0:
            raise ValueError(f"tolerance_s must be >= 0 s, got {self.tolerance_s!r}")
        if self.bitrate is not None and self.bitrate <= 0:
            raise ValueError(f"bitrate must be > 0 bit/s, got {self.bitrate!r}")
        index = {f.key: f for f in self.frames}
        if len(index) != len(self.frames):
            raise ValueError("frames must name each frame id once")
        self._index.update(index)

    def frame(self, key: FrameKey) -> FrameSpec | None:
        """The spec of a frame id, None when neither the DBC nor the limits know it."""
        return self._index.get(key)


# ------------------------------------------------------------------------- E2E


class _WithE2E:
    """A cantools message seen with the limits' E2E attributes added to its own.

    :class:`~steer_sil.harness.can.message.MessageCodec` reads the E2E parameters from
    ``message.dbc.attributes[...].value``; this view adds the limits' ``e2e``
    there without changing the loaded database.
    """

    def __init__(self, message: Any, attributes: Mapping[str, Any]) -> None:
        own = dict(message.dbc.attributes) if message.dbc is not None else {}
        own.update({k: types.SimpleNamespace(value=v) for k, v in attributes.items()})
        self._message = message
        self.dbc = types.SimpleNamespace(attributes=own)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._message, name)


def _e2e_for(
    message: Any, override: E2EOverride | None, defaults: Mapping[str, Any], source: str
) -> tuple[E2ECheck | None, str | None]:
    """The E2E check of a DBC message: the compiled :class:`MessageCodec`'s ``check``.

    Declared by the DBC (``E2EDataID``, with ``E2EProfile``/``E2ECRCSignal``/
    ``E2ECounterSignal`` or their DBC-wide defaults) or by the limits' ``e2e``.
    A DBC declaration the codec cannot check (another profile, a CRC that is no
    whole byte, ...) is reported as a note, not an error: the rest of a
    third-party matrix is still timed; a limits declaration that does not fit
    is a :class:`TimingConfigError`.
    """
    declared = message.dbc is not None and DATA_ID_ATTRIBUTE in message.dbc.attributes
    if override is None and not declared:
        return None, None
    target = message
    if override is not None:
        if override.data_id is None and not declared:
            raise TimingConfigError(
                f"limits: message.{message.name}.e2e needs data_id: the DBC has no "
                f"{DATA_ID_ATTRIBUTE} for it"
            )
        extra = {
            key: value
            for key, value in (
                (DATA_ID_ATTRIBUTE, override.data_id),
                (CRC_SIGNAL_ATTRIBUTE, override.crc_signal),
                (COUNTER_SIGNAL_ATTRIBUTE, override.counter_signal),
            )
            if value is not None
        }
        target = _WithE2E(message, extra)
    try:
        codec = MessageCodec(target, source, defaults)
    except CodecError as e:
        if override is None:
            return None, f"E2E not checked: {e}"
        raise TimingConfigError(f"limits: message.{message.name}.e2e: {e}") from e
    e2e = codec.e2e
    if e2e is None:  # pragma: no cover - a DATA_ID_ATTRIBUTE makes the codec protect it
        return None, None

    def check(data: bytes) -> tuple[int, bool]:
        counter, ok = codec.check(data)  # CodecError (a ValueError) for a wrong length
        return int(counter or 0), bool(ok)

    return (
        E2ECheck(
            check=check,
            counter_modulus=e2e.counter_modulus,
            data_id=e2e.data_id,
            profile=e2e.profile,
            crc_signal=e2e.crc_signal,
            counter_signal=e2e.counter_signal,
        ),
        None,
    )



"""E2E receiver: per-frame check (E2E_P02Check) and state machine (E2E_SMCheck).

Pure bookkeeping in the style of the AUTOSAR E2E library: no bus access here,
the CRC itself is verified by the codec, which hands over ``crc_ok``; a frame the
codec could not decode because of its length is reported with
:meth:`E2EMonitor.on_invalid_length`. Time ``t`` is always passed in (s):
simulated time in lockstep mode, the monotonic clock in realtime mode.

Two layers, as in the library:

* :class:`E2EMonitor` checks each received frame (Profile 2 receiver,
  ``E2E_P02Check``) and gives a detailed :class:`E2EStatus`; its
  :attr:`E2EStatus.profile` is the profile-independent check status
  (:class:`ProfileStatus`, ``E2E_PCheckStatusType``): ``OK``, ``REPEATED``,
  ``WRONGSEQUENCE``, ``ERROR`` (CRC or length) and, once per cycle of the
  message without any frame, ``NONEWDATA`` (:meth:`E2EMonitor.no_new_data`).
* :class:`E2EStateMachine` (``E2E_SMCheck``, with the per-state windows of
  AUTOSAR R19-11) turns the sequence of check statuses into the state of the
  communication: NODATA, INIT, VALID, INVALID (:class:`SmState`), with the
  ``MinOkState*`` / ``MaxErrorState*`` thresholds of :class:`SmConfig`. With the
  defaults a VALID input tolerates two consecutive repeated or missing frames
  (window 3, at least one OK) and no CRC, length or sequence error.

Deviations from the AUTOSAR library (stated so a reviewer need not guess):

* one data id per message, not a 16-entry list indexed by the counter (codec);
* ``WRONGSEQUENCE`` counts as an error in the state machine's window (AUTOSAR
  counts only ``ERROR``); lost frames are tolerated by ``max_delta_counter``
  (Profile 2's MaxDeltaCounter: a jump up to it is ``OK``, the ``OKSOMELOST``
  of P02), so a jump beyond it is an error of the sender or the bus;
* NODATA is left by the first received frame whatever its status (AUTOSAR stays
  in NODATA on ``ERROR``) and that status enters the window (AUTOSAR only
  changes the state), so with ``MinOkStateInit = 1`` the first good frame is
  usable at once and a corrupted first frame is reported, not swallowed;
* ``NONEWDATA`` is judged against the message's own cycle time with half a
  cycle of tolerance for sender jitter (the n-th missed cycle is counted once
  more than n + 0.5 cycles passed without a frame), not per call of the check.

Examples
--------
>>> mon = E2EMonitor("TAS_Torque", cycle_s=0.001)
>>> [mon.on_frame(t, c, True).name for t, c in ((0.001, 7), (0.002, 8), (0.003, 8))]
['INITIAL', 'OK', 'REPEATED']
>>> mon.on_frame(0.004, 11, True).name, mon.sequence_errors
('WRONG_SEQUENCE', 1)
>>> mon.on_frame(0.005, 12, False).name, mon.errors
('CRC_ERROR', 2)
>>> mon.on_invalid_length(0.006).profile.name, mon.length_errors
('ERROR', 1)
>>> [mon.no_new_data(t) for t in (0.0075, 0.0085, 0.0085, 0.0086)], mon.no_new_data_cycles
([0, 1, 0, 1], 2)
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields

__all__ = [
    "COUNTER_MODULUS",
    "PROFILE_OF",
    "E2EMonitor",
    "E2EStateMachine",
    "E2EStatus",
    "ProfileStatus",
    "SmConfig",
    "SmState",
    "counter_next",
]

COUNTER_MODULUS = 16
"""The alive counter runs 0..15 and wraps to 0."""


class ProfileStatus(enum.IntEnum):
    """Profile-independent check status (AUTOSAR ``E2E_PCheckStatusType`` values)."""

    OK = 0x00
    """The frame is new and good (also the first frame and an accepted counter jump)."""
    REPEATED = 0x01
    """Same alive counter as the last good frame: no new data."""
    WRONGSEQUENCE = 0x02
    """Counter jumped by more than ``max_delta_counter``."""
    ERROR = 0x03
    """CRC wrong or frame of the wrong length."""
    NONEWDATA = 0x05
    """No frame at all in one cycle of the message."""


class E2EStatus(enum.Enum):
    """Result of checking one received frame (or of a cycle without one).

    ``OK`` and ``INITIAL`` frames carry a value the receiver may use; for all
    other results the frame's value must be ignored. :attr:`profile` maps the
    detailed result to the :class:`ProfileStatus` that feeds the state machine.
    """

    OK = "ok"
    """Counter advanced by 1..max_delta_counter and CRC good."""
    INITIAL = "initial"
    """First good frame after construction, ``start`` or a timeout (no counter reference)."""
    REPEATED = "repeated"
    """Same counter as the last good frame: value ignored (not new)."""
    WRONG_SEQUENCE = "wrong_sequence"
    """Counter jumped by more than max_delta_counter (frames lost): error, value ignored."""
    CRC_ERROR = "crc_error"
    """CRC check failed: error, value ignored."""
    LENGTH_ERROR = "length_error"
    """The frame had the wrong length and could not be decoded: error."""
    NO_NEW_DATA = "no_new_data"
    """One cycle of the message passed without any frame."""
    TIMEOUT = "timeout"
    """No good frame for longer than the timeout."""

    @property
    def usable(self) -> bool:
        """True when the frame's value may be used (``OK`` or ``INITIAL``).

        >>> E2EStatus.OK.usable, E2EStatus.REPEATED.usable
        (True, False)
        """
        return self is E2EStatus.OK or self is E2EStatus.INITIAL

    @property
    def profile(self) -> ProfileStatus:
        """The :class:`ProfileStatus` of this result.

        >>> E2EStatus.INITIAL.profile.name, E2EStatus.LENGTH_ERROR.profile.name
        ('OK', 'ERROR')
        """
        return PROFILE_OF[self]


PROFILE_OF: dict[E2EStatus, ProfileStatus] = {
    E2EStatus.OK: ProfileStatus.OK,
    E2EStatus.INITIAL: ProfileStatus.OK,
    E2EStatus.REPEATED: ProfileStatus.REPEATED,
    E2EStatus.WRONG_SEQUENCE: ProfileStatus.WRONGSEQUENCE,
    E2EStatus.CRC_ERROR: ProfileStatus.ERROR,
    E2EStatus.LENGTH_ERROR: ProfileStatus.ERROR,
    E2EStatus.NO_NEW_DATA: ProfileStatus.NONEWDATA,
    E2EStatus.TIMEOUT: ProfileStatus.NONEWDATA,
}
"""Detailed result → profile status (the P02 → P mapping of the library)."""


def counter_next(c: int) -> int:
    """The alive counter that follows ``c`` (0..15, wraps 15 → 0).

    >>> counter_next(3), counter_next(15)
    (4, 0)

    Raises
    ------
    ValueError
        ``c`` outside 0..15.
    """
    _check_counter(c)
    return (c + 1) % COUNTER_MODULUS


def _check_counter(c: int) -> None:
    if not 0 <= c < COUNTER_MODULUS:
        raise ValueError(f"expected an alive counter 0..{COUNTER_MODULUS - 1}, got {c}")


class E2EMonitor:
    """Receiver-side E2E check of one protected message (``E2E_P02Check``).

    Parameters
    ----------
    name : str
        Message name (for reports).
    cycle_s : float
        Nominal cycle time of the message, s (> 0).
    timeout_cycles : int
        Number of missed cycles after which the message is timed out (>= 1).
    max_delta_counter : int
        Largest accepted counter increment (1..14); 1 accepts no lost frame.
    t0 : float
        Reference time of the timeout at construction, s (default 0.0,
        the start of simulated time); see :meth:`start`.

    Attributes
    ----------
    ok_frames : int
        Frames whose value may be used (``OK`` and ``INITIAL``).
    repeats : int
        ``REPEATED`` frames.
    crc_errors, sequence_errors, length_errors, timeouts : int
        Error counts; each timeout episode counts once.
    no_new_data_cycles : int
        Cycles without any frame (``NONEWDATA``), counted by :meth:`no_new_data`.
    last_delta : int
        Counter increment of the last usable frame (0 for ``INITIAL``).

    Notes
    -----
    The timeout limit is ``(timeout_cycles + 0.5) * cycle_s`` after the last
    usable frame: with a 1 ms cycle and 3 cycles, the last good frame at
    ``t0`` and frames due at ``t0 + 1, 2, 3`` ms missing, :meth:`check_timeout`
    becomes True after ``t0 + 3.5`` ms (in a 1 ms lockstep: at the tick
    ``t0 + 4`` ms). The half cycle absorbs jitter of the sender.

    After a wrong sequence the counter reference is resynchronised to the
    received counter, so a burst of lost frames costs one error, not one per
    following frame. After a timeout the next good frame is ``INITIAL``.
    """

    __slots__ = (
        "_in_timeout",
        "_last_counter",
        "_last_rx_t",
        "_last_valid_t",
        "_nnd",
        "crc_errors",
        "cycle_s",
        "last_delta",
        "length_errors",
        "max_delta_counter",
        "name",
        "no_new_data_cycles",
        "ok_frames",
        "repeats",
        "sequence_errors",
        "timeout_cycles",
        "timeout_s",
        "timeouts",
    )

    def __init__(
        self,
        name: str,
        cycle_s: float,
        timeout_cycles: int = 3,
        max_delta_counter: int = 1,
        *,
        t0: float = 0.0,
    ) -> None:
        if not cycle_s > 0.0:
            raise ValueError(f"{name}: expected cycle_s > 0 s, got {cycle_s}")
        if timeout_cycles < 1:
            raise ValueError(f"{name}: expected timeout_cycles >= 1, got {timeout_cycles}")
        if not 1 <= max_delta_counter <= COUNTER_MODULUS - 2:
            raise ValueError(
                f"{name}: expected max_delta_counter 1..{COUNTER_MODULUS - 2}, "
                f"got {max_delta_counter}"
            )
        self.name = name
        self.cycle_s = float(cycle_s)
        self.timeout_cycles = timeout_cycles
        self.max_delta_counter = max_delta_counter
        self.timeout_s = (timeout_cycles + 0.5) * self.cycle_s
        self.ok_frames = 0
        self.repeats = 0
        self.crc_errors = 0
        self.sequence_errors = 0
        self.length_errors = 0
        self.timeouts = 0
        self.no_new_data_cycles = 0
        self.last_delta = 0
        self._last_counter: int | None = None
        self._last_valid_t = float(t0)
        self._last_rx_t = float(t0)
        self._nnd = 0
        self._in_timeout = False

    def start(self, t: float) -> None:
        """Restart supervision at time ``t`` (s): timeout reference ``t``, next frame INITIAL.

        The counts are kept.
        """
        self._last_counter = None
        self._last_valid_t = float(t)
        self._last_rx_t = float(t)
        self._nnd = 0
        self._in_timeout = False

    @property
    def errors(self) -> int:
        """Sum of the error counts (CRC, sequence, length, timeout episodes)."""
        return self.crc_errors + self.sequence_errors + self.length_errors + self.timeouts

    @property
    def last_valid_t(self) -> float:
        """Time of the last usable frame (or of ``start``/construction), s."""
        return self._last_valid_t

    @property
    def last_rx_t(self) -> float:
        """Time of the last received frame of any status (or of ``start``), s."""
        return self._last_rx_t

    def on_frame(self, t: float, counter: int, crc_ok: bool) -> E2EStatus:
        """Check one received frame.

        Parameters
        ----------
        t : float
            Reception time, s.
        counter : int
            Alive counter of the frame, 0..15.
        crc_ok : bool
            Result of the CRC check done by the codec.

        Returns
        -------
        E2EStatus
            ``CRC_ERROR`` (counted), ``INITIAL``, ``OK``, ``REPEATED`` (counted in
            ``repeats``) or ``WRONG_SEQUENCE`` (counted). Only usable frames
            (``OK``, ``INITIAL``) restart the timeout; every frame restarts the
            ``NONEWDATA`` count.

        Raises
        ------
        ValueError
            ``counter`` outside 0..15.
        """
        _check_counter(counter)
        self._last_rx_t = max(self._last_rx_t, t)
        self._nnd = 0
        if not crc_ok:
            self.crc_errors += 1
            return E2EStatus.CRC_ERROR
        last = self._last_counter
        self._last_counter = counter
        if last is None:
            status = E2EStatus.INITIAL
            self.last_delta = 0
        else:
            delta = (counter - last) % COUNTER_MODULUS
            if delta == 0:
                self.repeats += 1
                return E2EStatus.REPEATED
            if delta > self.max_delta_counter:
                self.sequence_errors += 1
                return E2EStatus.WRONG_SEQUENCE
            status = E2EStatus.OK
            self.last_delta = delta
        self.ok_frames += 1
        self._last_valid_t = max(self._last_valid_t, float(t))
        self._in_timeout = False
        return status

    def on_invalid_length(self, t: float) -> E2EStatus:
        """A frame of this message arrived at ``t`` (s) but had the wrong length.

        Its bytes cannot be decoded (no counter, no CRC): the result is
        ``LENGTH_ERROR`` (counted in ``length_errors``); the counter reference
        and the timeout are untouched, the ``NONEWDATA`` count restarts (a frame
        did arrive).
        """
        self._last_rx_t = max(self._last_rx_t, t)
        self._nnd = 0
        self.length_errors += 1
        return E2EStatus.LENGTH_ERROR

    def on_received(self, t: float) -> None:
        """A frame arrived at ``t`` (s) whose E2E fields could not be read.

        Restarts the ``NONEWDATA`` count only (nothing else is known of it).
        """
        self._last_rx_t = max(self._last_rx_t, t)
        self._nnd = 0

    def no_new_data(self, t: float) -> int:
        """Number of cycles newly passed without any frame up to ``t`` (s).

        The n-th missed cycle after the last received frame is reported once
        more than ``n + 0.5`` cycles have passed (half a cycle of jitter
        tolerance, as the timeout); each is reported once and added to
        ``no_new_data_cycles``. Call once per control cycle.
        """
        x = (t - self._last_rx_t) / self.cycle_s - 0.5 - 1e-6
        if x <= 1.0:
            return 0
        missed = math.ceil(x) - 1
        new = missed - self._nnd
        if new <= 0:
            return 0
        self._nnd = missed
        self.no_new_data_cycles += new
        return new

    def suspend(self, duration_s: float, t: float) -> None:
        """The receiver itself did not run for ``duration_s`` (s) before ``t`` (s).

        Its silence over that time is not the sender's (on a stalled host both
        stop at once): the timeout and the ``NONEWDATA`` count are moved on by
        the absence, at most to ``t``.

        >>> mon = E2EMonitor("MotorCmd", cycle_s=0.001)
        >>> mon.on_frame(0.010, 1, True).name
        'INITIAL'
        >>> mon.suspend(0.030, 0.045)  # the receiver was away 30 ms
        >>> mon.check_timeout(0.0425), mon.check_timeout(0.0436)
        (False, True)
        """
        d = max(0.0, float(duration_s))
        self._last_valid_t = max(self._last_valid_t, min(t, self._last_valid_t + d))
        self._last_rx_t = max(self._last_rx_t, min(t, self._last_rx_t + d))

    def check_timeout(self, t: float) -> bool:
        """True while no usable frame arrived for more than the timeout before ``t``.

        Each episode (from the first True until the next usable frame) adds one
        to ``timeouts``; the counter reference is dropped so that the next good
        frame is ``INITIAL``.

        >>> mon = E2EMonitor("VGW_Vehicle", cycle_s=0.010)
        >>> mon.check_timeout(0.035), mon.check_timeout(0.036), mon.timeouts
        (False, True, 1)
        """
        if t - self._last_valid_t > self.timeout_s + 1e-9 * self.cycle_s:
            if not self._in_timeout:
                self._in_timeout = True
                self.timeouts += 1
                self._last_counter = None
            return True
        return False

    def __repr__(self) -> str:
        return (
            f"E2EMonitor({self.name!r}, ok={self.ok_frames}, repeats={self.repeats}, "
            f"crc_errors={self.crc_errors}, sequence_errors={self.sequence_errors}, "
            f"length_errors={self.length_errors}, timeouts={self.timeouts})"
        )


class SmState(enum.IntEnum):
    """State of the E2E state machine (AUTOSAR ``E2E_SMStateType`` values)."""

    VALID = 0x00
    """Enough OK and few enough errors in the window: the data may be used."""
    NODATA = 0x02
    """No frame received since the start."""
    INIT = 0x03
    """Frames received, not yet enough OK ones."""
    INVALID = 0x04
    """Too many errors or too few OK statuses in the window."""


@dataclass(frozen=True, slots=True)
class SmConfig:
    """Thresholds of :class:`E2EStateMachine` (AUTOSAR ``E2E_SMConfigType``, R19-11 windows).

    ======================  =============================================================
    field                   meaning
    ======================  =============================================================
    window_size_init        statuses looked at in INIT
    window_size_valid       statuses looked at in VALID
    window_size_invalid     statuses looked at in INVALID
    min_ok_state_init       OK statuses (in the window) needed to go INIT → VALID
    max_error_state_init    errors tolerated in INIT (more → INVALID)
    min_ok_state_valid      OK statuses needed to stay VALID
    max_error_state_valid   errors tolerated in VALID
    min_ok_state_invalid    OK statuses needed to go INVALID → VALID
    max_error_state_invalid errors tolerated for INVALID → VALID
    ======================  =============================================================

    "Error" = ``ERROR`` or ``WRONGSEQUENCE``; ``REPEATED`` and ``NONEWDATA`` are
    neither OK nor error, they only take the place of an OK status in the window.
    As AUTOSAR requires, ``min_ok_state_valid <= min_ok_state_init <=
    min_ok_state_invalid`` and ``max_error_state_valid >= max_error_state_init >=
    max_error_state_invalid`` (entering VALID is never easier than staying in it).

    Defaults: VALID tolerates two consecutive repeated/missing frames (window 3,
    one OK) and no error; INVALID → VALID needs 50 consecutive OK statuses.
    """

    window_size_init: int = 1
    window_size_valid: int = 3
    window_size_invalid: int = 50
    min_ok_state_init: int = 1
    max_error_state_init: int = 0
    min_ok_state_valid: int = 1
    max_error_state_valid: int = 0
    min_ok_state_invalid: int = 50
    max_error_state_invalid: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"SmConfig.{f.name} must be an integer, got {v!r}")
        for state in ("init", "valid", "invalid"):
            w = getattr(self, f"window_size_{state}")
            if not 1 <= w <= 10000:
                raise ValueError(f"SmConfig.window_size_{state} must be within [1, 10000], got {w}")
            ok = getattr(self, f"min_ok_state_{state}")
            if not 1 <= ok <= w:
                raise ValueError(
                    f"SmConfig.min_ok_state_{state} must be within [1, {w}] "
                    f"(window_size_{state}), got {ok}"
                )
            err = getattr(self, f"max_error_state_{state}")
            if not 0 <= err < w:
                raise ValueError(
                    f"SmConfig.max_error_state_{state} must be within [0, {w - 1}], got {err}"
                )
        if not self.min_ok_state_valid <= self.min_ok_state_init <= self.min_ok_state_invalid:
            raise ValueError(
                "SmConfig: expected min_ok_state_valid <= min_ok_state_init <= "
                f"min_ok_state_invalid, got {self.min_ok_state_valid}, "
                f"{self.min_ok_state_init}, {self.min_ok_state_invalid}"
            )
        if not (
            self.max_error_state_valid >= self.max_error_state_init
            >= self.max_error_state_invalid
        ):
            raise ValueError(
                "SmConfig: expected max_error_state_valid >= max_error_state_init >= "
                f"max_error_state_invalid, got {self.max_error_state_valid}, "
                f"{self.max_error_state_init}, {self.max_error_state_invalid}"
            )


_OK = ProfileStatus.OK
_ERROR = ProfileStatus.ERROR
_WRONGSEQUENCE = ProfileStatus.WRONGSEQUENCE
_NONEWDATA = ProfileStatus.NONEWDATA
_NODATA = SmState.NODATA
_INIT = SmState.INIT
_VALID = SmState.VALID
_INVALID = SmState.INVALID


class E2EStateMachine:
    """The E2E state machine of one input (``E2E_SMCheck``), I/O-free.

    Feed one :class:`ProfileStatus` per received frame and one ``NONEWDATA``
    per cycle without a frame; :meth:`check` returns the new state. The OK and
    error counts of the three windows are kept incrementally (a ring of the
    last ``max(window sizes)`` statuses), so a check costs the same for any
    window size.

    Parameters
    ----------
    cfg : SmConfig

    Attributes
    ----------
    state : SmState
        Current state.
    valid_holds : bool
        The VALID state's condition (errors <= ``max_error_state_valid`` and OK
        >= ``min_ok_state_valid`` in the VALID window) after the last status,
        evaluated in every state: :mod:`steer_sil.ecu.diagnostics` raises a DTC when it
        fails, whatever the state.

    Examples
    --------
    >>> sm = E2EStateMachine(SmConfig(window_size_invalid=2, min_ok_state_invalid=2))
    >>> P = ProfileStatus
    >>> [sm.check(s).name for s in (P.OK, P.REPEATED, P.REPEATED, P.REPEATED, P.OK, P.OK)]
    ['VALID', 'VALID', 'VALID', 'INVALID', 'INVALID', 'VALID']
    >>> sm.check(P.ERROR).name, sm.valid_holds
    ('INVALID', False)
    """

    __slots__ = (
        "_e0",
        "_e1",
        "_e2",
        "_err",
        "_i",
        "_k0",
        "_k1",
        "_k2",
        "_max_e0",
        "_max_e1",
        "_max_e2",
        "_min_k0",
        "_min_k1",
        "_min_k2",
        "_ok",
        "_size",
        "_w0",
        "_w1",
        "_w2",
        "cfg",
        "state",
        "valid_holds",
    )

    def __init__(self, cfg: SmConfig) -> None:
        self.cfg = cfg
        self._w0, self._w1, self._w2 = (
            cfg.window_size_init, cfg.window_size_valid, cfg.window_size_invalid
        )  # fmt: skip
        self._size = max(self._w0, self._w1, self._w2)
        self._min_k0, self._max_e0 = cfg.min_ok_state_init, cfg.max_error_state_init
        self._min_k1, self._max_e1 = cfg.min_ok_state_valid, cfg.max_error_state_valid
        self._min_k2, self._max_e2 = cfg.min_ok_state_invalid, cfg.max_error_state_invalid
        self.reset()

    def reset(self) -> None:
        """Back to NODATA with an empty window (``E2E_SMCheckInit``)."""
        self._ok = [False] * self._size
        self._err = [False] * self._size
        self._k0 = self._k1 = self._k2 = 0  # OK statuses in the INIT/VALID/INVALID windows
        self._e0 = self._e1 = self._e2 = 0  # errors in them
        self._i = 0
        self.state = _NODATA
        self.valid_holds = True

    def ok_count(self, state: SmState | None = None) -> int:
        """OK statuses in the window of ``state`` (default: the current state)."""
        k = self._index(state)
        return self._k0 if k == 0 else (self._k1 if k == 1 else self._k2)

    def error_count(self, state: SmState | None = None) -> int:
        """Errors (``ERROR``, ``WRONGSEQUENCE``) in the window of ``state``."""
        k = self._index(state)
        return self._e0 if k == 0 else (self._e1 if k == 1 else self._e2)

    def _index(self, state: SmState | None) -> int:
        s = self.state if state is None else state
        return 0 if s is _INIT or s is _NODATA else (1 if s is _VALID else 2)

    def _add(self, ok: bool, err: bool) -> None:
        """Append one status to the ring; update the three windows' counts (unrolled).

        The status that leaves a window of ``w`` statuses is the one ``w`` places
        back, ``ring[i - w]`` (a negative index wraps the ring). Until the ring has
        taken ``w`` statuses that slot has never been written and still holds its
        initial ``False``, so nothing leaves the window while it fills.
        """
        i = self._i
        oka = self._ok
        erra = self._err
        j = i - self._w0
        self._k0 += ok - oka[j]
        self._e0 += err - erra[j]
        j = i - self._w1
        k1 = self._k1 + ok - oka[j]
        e1 = self._e1 + err - erra[j]
        self._k1 = k1
        self._e1 = e1
        j = i - self._w2
        self._k2 += ok - oka[j]
        self._e2 += err - erra[j]
        oka[i] = ok
        erra[i] = err
        i += 1
        self._i = 0 if i == self._size else i
        self.valid_holds = e1 <= self._max_e1 and k1 >= self._min_k1

    def check(self, status: ProfileStatus) -> SmState:
        """Add one check status and return the new state (``E2E_SMCheck``)."""
        st = self.state
        if st is _NODATA:
            if status is _NONEWDATA:
                return st
            st = _INIT  # deviation: the leaving status enters the window (module docstring)
        self._add(status is _OK, status is _ERROR or status is _WRONGSEQUENCE)
        return self._transition(st)

    def check_ok(self) -> SmState:
        """:meth:`check` of an ``OK`` status (the fast path of a good frame)."""
        st = self.state
        if st is _NODATA:
            st = _INIT
        self._add(True, False)
        if st is _VALID and self.valid_holds:
            return st
        return self._transition(st)

    def _transition(self, st: SmState) -> SmState:
        if st is _VALID:
            if not self.valid_holds:
                st = _INVALID
        elif st is _INVALID:
            if self._e2 <= self._max_e2 and self._k2 >= self._min_k2:
                st = _VALID
        else:  # INIT
            if self._e0 <= self._max_e0 and self._k0 >= self._min_k0:
                st = _VALID
            elif self._e0 > self._max_e0:
                st = _INVALID
        self.state = st
        return st

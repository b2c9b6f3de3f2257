"""Signal-by-signal comparison of a replay with its recording: tolerances, verdict, plot.

Shared by :mod:`~steer_sil.harness.replay.ecu` (``steer-sil replay-ecu``) and
:mod:`~steer_sil.harness.replay.plant` (``steer-sil replay-plant``), in the manner of
openpilot's ``process_replay``/``compare_logs``: the replayed process's outputs are
paired with the recorded ones and compared field by field with a tolerance per
field; the first field out of tolerance is named.

What is compared
----------------
* **CAN frames**: a recorded and a replayed frame of the same message and the same
  position (tick or cycle) form a pair; each signal of the DBC message is compared
  in physical units. The E2E CRC signal is not compared as a signal (it follows
  from the others); the byte-for-byte equality of the payloads (CRC included) is
  counted separately (``bit_exact``). A recorded frame without a replayed one is a
  ``missing`` divergence, a replayed frame without a recorded one an ``extra`` one.
* **Columns** (plant truth): the replayed value, written as ``plant_truth.csv``
  writes it (``%.9g``), against the recorded one.

Tolerances
----------
A difference ``|replayed - recorded|`` within the tolerance is *the same*. Default:
``lsb`` (1) times one LSB: for a CAN signal the scale of its DBC raw value, for a
truth column one unit of the 9th significant digit of the larger of the two values
(the resolution of the CSV). Signals that are not quantities are compared exactly
(an LSB of 0): the E2E alive counter, float signals, and states, flags, bit fields
(:func:`is_discrete`: a value table, one bit, or no unit at scale 1 and offset 0),
since one step of those is a different state, not a rounding. Angles the frames
wrap into [0, 2π) are compared modulo 2π. A TOML file overrides the tolerances
(:func:`load_tolerances`)::

    lsb = 1                           # default, in LSBs (>= 0)

    [signals]                         # CAN signals, absolute, in the DBC unit
    "ECU_MotorCmd.IqsRef" = 0.5
    "ECU_Status.*" = 0                # fnmatch patterns; the first match counts

    [truth]                           # plant truth columns, absolute, in their unit
    "i_qs_A" = 1e-3

Unknown keys, values that are not finite numbers >= 0 and patterns that match
nothing are errors (:class:`ToleranceError`, one line).

Verdict
-------
:class:`Comparison` holds per signal the count of pairs, of differing pairs, of
pairs out of tolerance, the max and RMS difference, and the first divergence;
:meth:`Comparison.to_dict` is strict JSON (``null`` for a figure that does not
exist). :func:`plot_divergence` draws the signals that diverge, recorded over
replayed, with the difference below (PNG).
"""

from __future__ import annotations

import fnmatch
import math
import os
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
import numpy.typing as npt

from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.matrix import Matrix
from steer_sil.harness.scenario.tomlfile import tomllib

__all__ = [
    "TRUTH_DIGITS",
    "Comparator",
    "Comparison",
    "Divergence",
    "FrameCounts",
    "SignalDiff",
    "ToleranceError",
    "Tolerances",
    "is_discrete",
    "load_tolerances",
    "pair_by_message",
    "plot_divergence",
    "truth_lsb",
]

Array = npt.NDArray[np.float64]

TRUTH_DIGITS = 9
"""Significant digits of ``plant_truth.csv`` (its ``%.9g`` format)."""

_EPS = 1e-6
"""Relative slack on a tolerance: a difference of exactly one LSB is within it (the
difference of two 9-digit decimals carries a relative rounding error of about 1e-8)."""


class ToleranceError(ValueError):
    """A tolerance file that cannot be used (syntax, unknown key, bad value, no match)."""


def truth_lsb(values: Array) -> Array:
    """One unit of the 9th significant digit of each value (0 for 0).

    >>> truth_lsb(np.array([1.0, 123.456, 0.0, -2e-5])).tolist()
    [1e-08, 1e-06, 0.0, 1e-13]
    """
    a = np.abs(np.asarray(values, float))
    out = np.zeros_like(a)
    nz = (a > 0) & np.isfinite(a)
    out[nz] = 10.0 ** (np.floor(np.log10(a[nz])) - (TRUTH_DIGITS - 1))
    return np.asarray(out, float)


def _round_truth(values: Array) -> Array:
    """Values as ``plant_truth.csv`` writes and reads them back (``%.9g``)."""
    return np.array([float(f"{v:.9g}") for v in values], float)


@dataclass(frozen=True, slots=True)
class Tolerances:
    """Tolerances of a comparison (see the module docstring).

    Attributes
    ----------
    lsb : float
        Default tolerance in LSBs (>= 0).
    signals : mapping
        ``"MESSAGE.SIGNAL"`` fnmatch pattern → absolute tolerance in the signal's unit.
    truth : mapping
        Truth column pattern → absolute tolerance in the column's unit.
    source : str
        Where they come from (for messages).
    """

    lsb: float = 1.0
    signals: Mapping[str, float] = field(default_factory=dict)
    truth: Mapping[str, float] = field(default_factory=dict)
    source: str = "default tolerances"

    def __post_init__(self) -> None:
        _check_value(self.lsb, "lsb", self.source)
        for table, entries in (("signals", self.signals), ("truth", self.truth)):
            for key, value in entries.items():
                _check_value(value, f"[{table}] {key!r}", self.source)

    def for_signal(self, name: str, lsb: float) -> float:
        """Tolerance of CAN signal ``"MESSAGE.SIGNAL"`` whose raw LSB is ``lsb``."""
        for pattern, value in self.signals.items():
            if fnmatch.fnmatchcase(name, pattern):
                return float(value)
        return self.lsb * lsb

    def for_column(self, name: str) -> float | None:
        """Absolute tolerance of a truth column, None: ``lsb`` units of the CSV's resolution."""
        for pattern, value in self.truth.items():
            if fnmatch.fnmatchcase(name, pattern):
                return float(value)
        return None

    def check_names(
        self, *, signals: Collection[str] | None = None, columns: Collection[str] | None = None,
        what: str = "the DBC",
    ) -> None:
        """Every pattern must match a known name (a misspelt one would do nothing).

        Raises
        ------
        ToleranceError
            One line naming the pattern and examples of what was expected.
        """
        for table, entries, known, kind in (
            ("signals", self.signals, signals, f"signal of {what} (MESSAGE.SIGNAL)"),
            ("truth", self.truth, columns, "column of plant_truth.csv"),
        ):
            if known is None:
                continue
            for pattern in entries:
                if not any(fnmatch.fnmatchcase(n, pattern) for n in known):
                    # the names of the same message first (a misspelt signal)
                    head = pattern.split(".", 1)[0] + "."
                    ranked = sorted(known, key=lambda n: (not n.startswith(head), n))
                    examples = ", ".join(ranked[:4])
                    raise ToleranceError(
                        f"{self.source}: [{table}] {pattern!r} matches no {kind}; "
                        f"expected e.g. {examples}")


def is_discrete(signal: Any) -> bool:
    """A state, flag, bit field or counter rather than a quantity: compared exactly.

    A cantools signal with a value table, of one bit, or without a unit (``""``
    or ``"-"``) at scale 1 and offset 0.
    """
    if signal.choices or signal.length == 1:
        return True
    return (signal.unit or "-") == "-" and float(signal.scale) == 1.0 \
        and float(signal.offset) == 0.0


def _check_value(value: Any, key: str, source: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value < 0:
        raise ToleranceError(f"{source}: {key} must be a finite number >= 0, got {value!r}")


def load_tolerances(path: str | os.PathLike[str]) -> Tolerances:
    """Load a tolerance file (TOML, see the module docstring), strictly.

    Raises
    ------
    FileNotFoundError
        No such file.
    ToleranceError
        Not TOML, an unknown key, a value that is not a finite number >= 0.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such tolerance file: {str(p)!r}")
    src = str(p)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ToleranceError(f"{src}: not valid TOML: {e}") from None
    extra = sorted(set(data) - {"lsb", "signals", "truth"})
    if extra:
        raise ToleranceError(f"{src}: unknown key {extra[0]!r}; expected lsb, [signals], "
                             "[truth]")
    tables: dict[str, dict[str, float]] = {}
    for table in ("signals", "truth"):
        entries = data.get(table, {})
        if not isinstance(entries, dict):
            raise ToleranceError(f"{src}: {table} must be a table ([{table}]), got "
                                 f"{entries!r}")
        for key, value in entries.items():
            if isinstance(value, dict):
                raise ToleranceError(f"{src}: [{table}] {key!r} must be a number; quote "
                                     f'dotted names ("{key}.{next(iter(value), "")}" = ...)')
        tables[table] = dict(entries)
    lsb = data.get("lsb", 1.0)
    return Tolerances(lsb=lsb, signals=tables["signals"], truth=tables["truth"], source=src)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, slots=True)
class Divergence:
    """The first pair out of tolerance of one signal (or a missing/extra frame).

    Attributes
    ----------
    kind : str
        ``"value"`` (out of tolerance), ``"missing"`` (recorded, not replayed),
        ``"extra"`` (replayed, not recorded), ``"undecodable"`` (a payload the
        DBC cannot decode).
    t_s : float
        Time of the pair: simulated time of the tick or the ECU's cycle, s.
    source : str
        ``"bus.log"`` (a CAN frame) or ``"plant_truth.csv"``.
    message, signal : str or None
        The frame's message and the signal (a truth column: ``signal`` only).
    recorded, replayed, difference, tolerance : float or None
    position : dict
        Where it is: ``tick``/``cycle``, ``log_index`` (0-based frame in the log),
        ``log_time_s`` (from the log's first frame), ``row`` (truth).
    """

    kind: str
    t_s: float
    source: str
    message: str | None
    signal: str | None
    recorded: float | None
    replayed: float | None
    difference: float | None
    tolerance: float | None
    position: Mapping[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """``MESSAGE.SIGNAL``, the message, or the column."""
        if self.message and self.signal:
            return f"{self.message}.{self.signal}"
        return self.message or self.signal or "?"

    def describe(self) -> str:
        """One line (what the CLI prints)."""
        where = ", ".join(f"{k} {_num(v)}" for k, v in self.position.items() if v is not None)
        head = f"t = {self.t_s:.6f} s" + (f" ({where})" if where else "")
        if self.kind == "value":
            return (f"{head}: {self.name} recorded {_num(self.recorded)}, replayed "
                    f"{_num(self.replayed)} (difference {_num(self.difference)}, tolerance "
                    f"{_num(self.tolerance)})")
        if self.kind == "missing":
            return f"{head}: {self.name} recorded but not replayed"
        if self.kind == "extra":
            return f"{head}: {self.name} replayed but not recorded"
        return f"{head}: {self.name} cannot be decoded"

    def to_dict(self) -> dict[str, Any]:
        """Strict-JSON-ready dict."""
        return {"kind": self.kind, "t_s": _finite(self.t_s), "source": self.source,
                "name": self.name, "message": self.message, "signal": self.signal,
                "recorded": _finite(self.recorded), "replayed": _finite(self.replayed),
                "difference": _finite(self.difference), "tolerance": _finite(self.tolerance),
                **{k: _finite(v) for k, v in self.position.items()}}


def _wrap(d: Any, period: float) -> Any:
    """``d`` modulo ``period`` into [-period/2, period/2) (scalars or arrays)."""
    return (d + 0.5 * period) % period - 0.5 * period


def _within(rec: float, lo: float, hi: float, tol: float) -> bool:
    slack = tol * (1.0 + _EPS)
    return lo - slack <= rec <= hi + slack


def _num(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.9g}"
    return str(v)


def _finite(v: Any) -> Any:
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


@dataclass
class SignalDiff:
    """The comparison of one signal or column over the whole replay.

    Attributes
    ----------
    name : str
        ``MESSAGE.SIGNAL`` or the truth column.
    unit : str
    tolerance : float or None
        Absolute tolerance (None: per value, ``lsb`` units of the CSV's resolution).
    pairs : int
        Recorded/replayed value pairs compared.
    differing : int
        Pairs that are not identical.
    beyond : int
        Pairs out of tolerance.
    max_abs, rms : float
        Max and RMS of ``replayed - recorded`` over the pairs (0 when none differ).
    max_at_s : float or None
        Time of the max difference.
    first : Divergence or None
        The first pair out of tolerance.
    timing_dependent : bool
        The signal depends on wall timing (realtime replays; see ``replay_ecu``).
    wrap_period : float or None
        An angle compared modulo this period.
    """

    name: str
    unit: str = ""
    tolerance: float | None = None
    pairs: int = 0
    differing: int = 0
    beyond: int = 0
    max_abs: float = 0.0
    rms: float = 0.0
    max_at_s: float | None = None
    first: Divergence | None = None
    timing_dependent: bool = False
    wrap_period: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """Strict-JSON-ready dict."""
        return {"unit": self.unit, "wrap_period": _finite(self.wrap_period),
                "tolerance": _finite(self.tolerance), "pairs": self.pairs,
                "differing": self.differing, "beyond_tolerance": self.beyond,
                "max_abs_difference": _finite(self.max_abs), "rms_difference": _finite(self.rms),
                "max_at_s": _finite(self.max_at_s),
                "first_divergence": self.first.to_dict() if self.first else None,
                "timing_dependent": self.timing_dependent}


@dataclass
class FrameCounts:
    """Frames of the comparison: recorded, replayed, paired, identical, missing, extra."""

    recorded: int = 0
    replayed: int = 0
    paired: int = 0
    identical: int = 0
    missing: int = 0
    extra: int = 0
    undecodable: int = 0
    by_message: dict[str, dict[str, int]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"recorded": self.recorded, "replayed": self.replayed, "paired": self.paired,
                "identical_bytes": self.identical, "missing": self.missing,
                "extra": self.extra, "undecodable": self.undecodable,
                "by_message": self.by_message}


@dataclass
class Comparison:
    """The verdict of a replay (see the module docstring).

    ``same``: no signal out of tolerance, no missing or extra frame. ``bit_exact``:
    every frame pair byte-identical, no missing or extra frame, every column
    identical to the CSV's resolution.
    """

    signals: dict[str, SignalDiff]
    frames: FrameCounts
    first: Divergence | None
    series: dict[str, tuple[Array, Array, Array]] = field(default_factory=dict)
    """Per signal ``(t, recorded, replayed)`` (for the plot)."""

    @property
    def same(self) -> bool:
        """Within tolerance everywhere."""
        return self.first is None

    @property
    def bit_exact(self) -> bool:
        """Identical bytes and values everywhere."""
        f = self.frames
        return (f.missing == 0 and f.extra == 0 and f.undecodable == 0
                and f.identical == f.paired
                and all(s.differing == 0 for s in self.signals.values()))

    @property
    def differences(self) -> int:
        """Pairs that differ at all, over every signal, plus missing and extra frames."""
        return (sum(s.differing for s in self.signals.values()) + self.frames.missing
                + self.frames.extra + self.frames.undecodable)

    def diverging(self) -> list[SignalDiff]:
        """Signals out of tolerance, by the time of their first divergence."""
        out = [s for s in self.signals.values() if s.beyond]
        return sorted(out, key=lambda s: (s.first.t_s if s.first else math.inf, s.name))

    def to_dict(self) -> dict[str, Any]:
        """Strict-JSON-ready dict."""
        return {
            "same": self.same,
            "bit_exact": self.bit_exact,
            "differences": self.differences,
            "first_divergence": self.first.to_dict() if self.first else None,
            "diverging_signals": [s.name for s in self.diverging()],
            "frames": self.frames.to_dict(),
            "signals": {n: s.to_dict() for n, s in sorted(self.signals.items())},
        }


# --------------------------------------------------------------------------- comparator


class _Series:
    __slots__ = ("first", "hi", "lo", "name", "pos", "rec", "rep", "t", "tol", "unit")

    def __init__(self, name: str, unit: str, tol: float | None) -> None:
        self.name = name
        self.unit = unit
        self.tol = tol
        self.t: list[float] = []
        self.rec: list[float] = []
        self.rep: list[float] = []
        self.lo: list[float] = []  # envelope of the replayed value over the alternatives
        self.hi: list[float] = []
        self.pos: list[int] = []  # index into the comparator's position table
        self.first: Divergence | None = None


class Comparator:
    """Collects recorded/replayed pairs and turns them into a :class:`Comparison`.

    Parameters
    ----------
    matrix : Matrix
        The DBC (signal names, units, LSBs; E2E CRC signals are not compared as signals).
    tolerances : Tolerances
    wrapped : mapping, optional
        ``MESSAGE.SIGNAL`` → period of an angle signal that wraps (2π for the
        frames' ``wrap`` fields): its difference is taken modulo the period, so
        0.01 rad against 6.27 rad differs by 0.023 rad, not 6.26 rad.
    """

    def __init__(self, matrix: Matrix, tolerances: Tolerances | None = None,
                 wrapped: Mapping[str, float] | None = None) -> None:
        self.matrix = matrix
        self.tol = tolerances or Tolerances()
        self.wrapped = dict(wrapped or {})
        self._series: dict[str, _Series] = {}
        self.frames = FrameCounts()
        self._first: tuple[tuple[float, int, int], Divergence] | None = None
        self._seq = 0
        self._positions: list[Mapping[str, Any]] = []
        self._units: dict[str, str] = {}
        self._lsb: dict[str, float] = {}
        for msg in matrix.db.messages:
            for sig in msg.signals:
                key = f"{msg.name}.{sig.name}"
                self._units[key] = sig.unit or ""
                self._lsb[key] = 0.0 if sig.is_float or is_discrete(sig) \
                    else abs(float(sig.scale))
            e2e = matrix.messages[msg.name].e2e
            if e2e is not None:
                self._lsb[f"{msg.name}.{e2e.counter_signal}"] = 0.0
        self._skip = {f"{n}.{m.e2e.crc_signal}" for n, m in matrix.messages.items()
                      if m.e2e is not None}

    def signal_names(self) -> list[str]:
        """Every compared ``MESSAGE.SIGNAL`` of the DBC (E2E CRCs excluded)."""
        return [n for n in self._units if n not in self._skip]

    def tolerance_of(self, name: str) -> float:
        """The tolerance of CAN signal ``MESSAGE.SIGNAL`` (override or default)."""
        return self.tol.for_signal(name, self._lsb.get(name, 0.0))

    def _count(self, message: str, key: str) -> None:
        per = self.frames.by_message.setdefault(
            message, {"recorded": 0, "replayed": 0, "identical_bytes": 0, "missing": 0,
                      "extra": 0})
        per[key] += 1

    def _note(self, d: Divergence, rank: int = 0) -> None:
        key = (d.t_s, rank, self._seq)
        if self._first is None or key < self._first[0]:
            self._first = (key, d)

    def _get(self, name: str, unit: str, tol: float | None) -> _Series:
        s = self._series.get(name)
        if s is None:
            s = self._series[name] = _Series(name, unit, tol)
        return s

    def frame(
        self, t_s: float, message: str, recorded: can.Message | None,
        replayed: can.Message | None, position: Mapping[str, Any] | None = None,
        alternatives: Sequence[can.Message | None] = (),
    ) -> None:
        """One pair of frames of ``message`` at ``t_s`` (either may be None).

        ``alternatives``: frames the replay would have produced under other
        plausible conditions (e.g. other arrival times of the inputs); a recorded
        value within the envelope of the replayed one and these, widened by the
        tolerance, is within tolerance. The differences are those of ``replayed``.
        """
        self._seq += 1
        pos = dict(position or {})
        f = self.frames
        if recorded is not None:
            f.recorded += 1
            self._count(message, "recorded")
        if replayed is not None:
            f.replayed += 1
            self._count(message, "replayed")
        if recorded is None or replayed is None:
            kind = "missing" if replayed is None else "extra"
            if kind == "missing":
                f.missing += 1
            else:
                f.extra += 1
            self._count(message, kind)
            self._note(Divergence(kind, t_s, "bus.log", message, None, None, None, None, None,
                                  pos))
            return
        f.paired += 1
        if bytes(recorded.data) == bytes(replayed.data):
            f.identical += 1
            self._count(message, "identical_bytes")
        mc = self.matrix.lookup(recorded)
        try:
            if mc is None:
                raise CodecError("unknown id")
            rec = mc.decode(bytes(recorded.data))
            rep = mc.decode(bytes(replayed.data))
        except CodecError:
            if bytes(recorded.data) != bytes(replayed.data):
                f.undecodable += 1
                self._note(Divergence("undecodable", t_s, "bus.log", message, None, None,
                                      None, None, None, pos))
            return
        alts: list[dict[str, float | int]] = []
        for a in alternatives:
            if a is not None:
                try:
                    alts.append(mc.decode(bytes(a.data)))
                except CodecError:
                    continue
        self._positions.append(pos)
        ip = len(self._positions) - 1
        for sig, rv in rec.items():
            name = f"{message}.{sig}"
            if name in self._skip:
                continue
            pv = float(rep.get(sig, math.nan))
            s = self._series.get(name)
            if s is None:
                s = self._get(name, self._units.get(name, ""),
                              self.tol.for_signal(name, self._lsb.get(name, 0.0)))
            rvf = float(rv)
            lo = hi = pv
            for alt in alts:
                av = float(alt.get(sig, pv))
                lo, hi = min(lo, av), max(hi, av)
            s.t.append(t_s)
            s.rec.append(rvf)
            s.rep.append(pv)
            s.lo.append(lo)
            s.hi.append(hi)
            s.pos.append(ip)
            if s.first is None and rvf != pv:
                tol = s.tol or 0.0
                diff = pv - rvf
                period = self.wrapped.get(name)
                if period is not None:
                    diff = _wrap(diff, period)
                if not _within(rvf, lo, hi, tol) and not (
                        period is not None and abs(diff) <= tol * (1.0 + _EPS)):
                    s.first = Divergence("value", t_s, "bus.log", message, sig, rvf, pv, diff,
                                         tol, pos)
                    self._note(s.first)

    def columns(
        self, t_s: Array, recorded: Mapping[str, Array], replayed: Mapping[str, Array],
        *, skip: Collection[str] = (), row0: int = 0,
    ) -> None:
        """Truth columns, row by row (``replayed`` is rounded as the CSV writes it)."""
        n = len(t_s)
        for name, rec in recorded.items():
            if name in skip or name not in replayed:
                continue
            rec_a = np.asarray(rec[:n], float)
            rep_a = _round_truth(np.asarray(replayed[name][:n], float))
            m = min(len(rec_a), len(rep_a))
            rec_a, rep_a, tt = rec_a[:m], rep_a[:m], np.asarray(t_s[:m], float)
            absolute = self.tol.for_column(name)
            if absolute is None:
                tol = self.tol.lsb * np.maximum(truth_lsb(rec_a), truth_lsb(rep_a))
            else:
                tol = np.full(m, absolute)
            s = self._get(name, "", absolute)
            s.t.extend(tt.tolist())
            s.rec.extend(rec_a.tolist())
            s.rep.extend(rep_a.tolist())
            s.lo.extend(rep_a.tolist())
            s.hi.extend(rep_a.tolist())
            diff = rep_a - rec_a
            same_nan = np.isnan(rec_a) & np.isnan(rep_a)
            bad = ~(np.abs(diff) <= tol * (1.0 + _EPS)) & ~same_nan
            if bad.any() and s.first is None:
                i = int(np.argmax(bad))
                s.first = Divergence("value", float(tt[i]), "plant_truth.csv", None, name,
                                     float(rec_a[i]), float(rep_a[i]), float(diff[i]),
                                     float(tol[i]), {"row": row0 + i})
                self._note(s.first, rank=-1)

    def result(self) -> Comparison:
        """The comparison of everything given so far."""
        signals: dict[str, SignalDiff] = {}
        series: dict[str, tuple[Array, Array, Array]] = {}
        for name, s in self._series.items():
            t = np.asarray(s.t, float)
            rec = np.asarray(s.rec, float)
            rep = np.asarray(s.rep, float)
            diff = rep - rec
            period = self.wrapped.get(name)
            if period is not None:
                diff = _wrap(diff, period)
            same_nan = np.isnan(rec) & np.isnan(rep)
            d = np.where(same_nan, 0.0, diff)
            differing = int(np.count_nonzero(d != 0) + np.count_nonzero(np.isnan(d)))
            if s.tol is None:
                tol = self.tol.lsb * np.maximum(truth_lsb(rec), truth_lsb(rep))
            else:
                tol = np.full(len(d), s.tol)
            lo = np.asarray(s.lo, float)
            hi = np.asarray(s.hi, float)
            slack = tol * (1.0 + _EPS)
            inside = ((rec >= lo - slack) & (rec <= hi + slack)) | same_nan
            if period is not None:
                inside |= np.abs(d) <= slack
            beyond = int(np.count_nonzero(~inside))
            absd = np.abs(np.nan_to_num(d, nan=np.inf))
            imax = int(np.argmax(absd)) if len(d) else 0
            sd = SignalDiff(
                name=name, wrap_period=period, unit=s.unit, tolerance=s.tol, pairs=len(d),
                differing=differing, beyond=beyond,
                max_abs=float(absd[imax]) if len(d) else 0.0,
                rms=float(np.sqrt(np.mean(np.square(np.nan_to_num(d, nan=np.inf)))))
                if len(d) else 0.0,
                max_at_s=float(t[imax]) if len(d) and absd[imax] > 0 else None,
                first=s.first,
            )
            signals[name] = sd
            series[name] = (t, rec, rep)
        return Comparison(signals, self.frames, self._first[1] if self._first else None,
                          series)


# --------------------------------------------------------------------------- plot


def plot_divergence(
    path: Path, comparison: Comparison, title: str, *, max_panels: int = 6,
    names: Sequence[str] | None = None,
) -> list[str]:
    """Draw the diverging signals, recorded over replayed and the difference (PNG).

    Returns the names drawn (nothing is written when there are none).
    """
    chosen = list(names) if names is not None else [s.name for s in comparison.diverging()]
    chosen = [n for n in chosen if n in comparison.series][:max_panels]
    if not chosen:
        return []
    # heavy (≈ 0.5 s): matplotlib is loaded only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy, see above

    fig, axes = plt.subplots(len(chosen), 2, figsize=(12, 2.4 * len(chosen) + 0.8),
                             squeeze=False, sharex=True,
                             gridspec_kw={"width_ratios": [3, 2]})
    for row, name in enumerate(chosen):
        t, rec, rep = comparison.series[name]
        sd = comparison.signals[name]
        ax, axd = axes[row]
        ax.plot(t, rec, lw=1.2, label="recorded")
        ax.plot(t, rep, lw=1.0, ls="--", label="replayed")
        unit = f" [{sd.unit}]" if sd.unit else ""
        ax.set_title(f"{name}{unit}", fontsize=9, loc="left")
        d = rep - rec
        if sd.wrap_period:
            d = _wrap(d, sd.wrap_period)
        axd.plot(t, d, lw=1.0, color="C3")
        axd.set_title(f"replayed − recorded: max {sd.max_abs:.4g}, RMS {sd.rms:.4g}, "
                      f"{sd.beyond} beyond {_tol_text(sd)}", fontsize=8, loc="left")
        if sd.first is not None:
            for a in (ax, axd):
                a.axvline(sd.first.t_s, color="C3", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
        axd.grid(alpha=0.3)
        if row == 0:
            ax.legend(fontsize=8, loc="best")
    for a in axes[-1]:
        a.set_xlabel("t [s]")
    more = len(comparison.diverging()) - len(chosen)
    fig.suptitle(title + (f"  (+{more} more diverging signals)" if more > 0 else ""),
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return chosen


def _tol_text(sd: SignalDiff) -> str:
    return "the CSV's resolution" if sd.tolerance is None else f"±{sd.tolerance:.4g}"


def pair_by_message(
    recorded: Iterable[can.Message], replayed: Iterable[can.Message], name_of: Any,
) -> list[tuple[str, can.Message | None, can.Message | None]]:
    """Pair two frame lists of one position by message, in order of appearance.

    The i-th frame of a message on one side goes with the i-th of the same
    message on the other; ``name_of(msg)`` gives the message name.
    """
    rec_by: dict[str, list[can.Message]] = {}
    order: list[str] = []
    for m in recorded:
        n = name_of(m)
        if n not in rec_by:
            order.append(n)
        rec_by.setdefault(n, []).append(m)
    rep_by: dict[str, list[can.Message]] = {}
    for m in replayed:
        n = name_of(m)
        if n not in rec_by and n not in rep_by:
            order.append(n)
        rep_by.setdefault(n, []).append(m)
    out: list[tuple[str, can.Message | None, can.Message | None]] = []
    for n in order:
        a, b = rec_by.get(n, []), rep_by.get(n, [])
        for i in range(max(len(a), len(b))):
            out.append((n, a[i] if i < len(a) else None, b[i] if i < len(b) else None))
    return out


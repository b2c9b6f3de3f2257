"""``steer-sil log mutate``: a copy of a log with faults injected, E2E-aware.

A fault of a log (:class:`LogFaultSpec`, text form ``KIND:MESSAGE[.SIGNAL]@START-[END][:ARG]``
or a ``[[fault]]`` TOML table) names one kind of the fault table
(:mod:`steer_sil.harness.faults.kinds`), a message, a window in seconds from the
first frame of the log and the kind's argument; the frame edits are the table's,
the same ones the fault injector applies in a run.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.matrix import Matrix
from steer_sil.harness.faults.edits import Frame
from steer_sil.harness.faults.kinds import E2E_KINDS, EDIT_KINDS, KINDS, SIGNAL_KINDS
from steer_sil.harness.logs.copy import _chain_first, _check_out, _writer
from steer_sil.harness.logs.read import LogError, ReadStats, read_log
from steer_sil.harness.scenario.tomlfile import tomllib

# --------------------------------------------------------------------------- mutate

_NUM = r"(?:\d+(?:\.\d*)?|\.\d+)"
_SPEC_RE = re.compile(
    rf"^(?P<kind>[a-z-]+):(?P<message>[A-Za-z_][A-Za-z0-9_]*)"
    rf"(?:\.(?P<signal>[A-Za-z_][A-Za-z0-9_]*))?"
    rf"@(?P<start>{_NUM})-(?P<end>{_NUM})?(?::(?P<arg>.*))?$"
)
_DURATION_RE = re.compile(rf"^(?P<value>{_NUM})(?P<unit>s|ms|us|µs)$")
_UNIT_S = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
SPEC_FORM = "KIND:MESSAGE[.SIGNAL]@START-[END][:ARG]"


class FaultSpecError(LogError, ValueError):
    """A fault spec that cannot be parsed or does not fit the DBC."""


@dataclass(frozen=True, slots=True)
class LogFaultSpec:
    """One fault of :func:`mutate_log`.

    Text form (see :func:`parse_fault`): ``KIND:MESSAGE[.SIGNAL]@START-[END][:ARG]``;
    TOML form (see :func:`load_faults`): one ``[[fault]]`` table with these fields.

    Parameters
    ----------
    kind
        One of :data:`~steer_sil.harness.faults.kinds.EDIT_KINDS`.
    message
        DBC message name.
    start_s, end_s
        Window in seconds from the first frame of the log, half-open
        ``[start_s, end_s)``; ``end_s=None``: to the end of the log.
    signal
        Signal name; required for the value kinds, forbidden for the others.
    delay_s
        ``delay``: how much later the frames are sent, s (> 0).
    value
        ``offset``: added to the physical value, in the signal's DBC unit;
        ``stuck``: the value held (default: the value at the window start).
    factor
        ``scale``: the physical value is multiplied by it.
    length
        ``length``: the wrong payload length, bytes (0..8, or a CAN FD length of an
        FD message; not the DBC length).
    side
        ``out-of-range``: ``"high"`` (the first raw value above the DBC maximum,
        default) or ``"low"`` (the first below the minimum).
    jump
        ``counter-jump``: added to the alive counter (modulo its range), 1..15.

    Raises
    ------
    FaultSpecError
        An unknown kind, a missing or a superfluous field, a value out of range.
    """

    kind: str
    message: str
    start_s: float
    end_s: float | None = None
    signal: str | None = None
    delay_s: float | None = None
    value: float | None = None
    factor: float | None = None
    length: int | None = None
    side: str | None = None
    jump: int | None = None

    def __post_init__(self) -> None:
        k = self.kind
        if k not in EDIT_KINDS:
            raise FaultSpecError(
                f"unknown fault kind {k!r}; expected one of {', '.join(EDIT_KINDS)}"
            )
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise FaultSpecError(f"{self}: start must be a finite value >= 0 s, got "
                                 f"{self.start_s}")
        if self.end_s is not None and not (math.isfinite(self.end_s)
                                           and self.end_s > self.start_s):
            raise FaultSpecError(f"{self}: end must be greater than the start {self.start_s} s, "
                                 f"got {self.end_s}")
        if k in SIGNAL_KINDS and self.signal is None:
            raise FaultSpecError(f"{k} edits a signal: expected {k}:MESSAGE.SIGNAL@START-END, "
                                 f"got {self}")
        if k not in SIGNAL_KINDS and self.signal is not None:
            raise FaultSpecError(f"{k} acts on whole frames: expected {k}:MESSAGE@START-END "
                                 f"without a signal, got {self}")
        wanted = KINDS[k].log_arg
        for name in ("delay_s", "value", "factor", "length", "side", "jump"):
            given = getattr(self, name) is not None
            if given and name != wanted:
                raise FaultSpecError(f"{self}: {k} takes no {name}")
        if k == "delay" and not (self.delay_s is not None and math.isfinite(self.delay_s)
                                 and self.delay_s > 0.0):
            raise FaultSpecError(f"{self}: delay needs a duration > 0 (e.g. :5ms), got "
                                 f"{self.delay_s}")
        if k == "offset" and not (self.value is not None and math.isfinite(self.value)):
            raise FaultSpecError(f"{self}: offset needs a finite value (e.g. :+2.5)")
        if k == "stuck" and self.value is not None and not math.isfinite(self.value):
            raise FaultSpecError(f"{self}: stuck takes a finite value (e.g. :1.5)")
        if k == "scale" and not (self.factor is not None and math.isfinite(self.factor)):
            raise FaultSpecError(f"{self}: scale needs a finite factor (e.g. :1.5)")
        if k == "length" and not (isinstance(self.length, int) and 0 <= self.length <= 64):
            raise FaultSpecError(f"{self}: length needs a byte count 0..64 (e.g. :3), got "
                                 f"{self.length}")
        if k == "out-of-range" and self.side not in (None, "high", "low"):
            raise FaultSpecError(f"{self}: out-of-range takes high or low, got {self.side!r}")
        if k == "counter-jump" and not (isinstance(self.jump, int)
                                        and not isinstance(self.jump, bool)
                                        and 1 <= self.jump <= 15):
            raise FaultSpecError(f"{self}: counter-jump needs a counter step 1..15 (e.g. :2), "
                                 f"got {self.jump}")

    def __str__(self) -> str:
        target = self.message if self.signal is None else f"{self.message}.{self.signal}"
        end = "" if self.end_s is None else f"{self.end_s:g}"
        text = f"{self.kind}:{target}@{self.start_s:g}-{end}"
        if self.delay_s is not None:
            text += f":{self.delay_s * 1e3:g}ms"
        elif self.value is not None:
            text += f":{self.value:g}" if self.kind == "stuck" else f":{self.value:+g}"
        elif self.factor is not None:
            text += f":{self.factor:g}"
        elif self.length is not None:
            text += f":{self.length}"
        elif self.jump is not None:
            text += f":{self.jump}"
        elif self.side is not None:
            text += f":{self.side}"
        return text

    def contains(self, rel_s: float) -> bool:
        """Whether a time from the log start (s) is inside the window."""
        return self.start_s <= rel_s and (self.end_s is None or rel_s < self.end_s)


def _duration(text: str, arg: str) -> float:
    d = _DURATION_RE.match(arg)
    if d is None:
        raise FaultSpecError(
            f"{text!r}: expected a duration with a unit (5ms, 250us, 0.01s), got {arg!r}"
        )
    return float(d["value"]) * _UNIT_S[d["unit"]]


def _number(text: str, arg: str) -> float:
    try:
        return float(arg)
    except ValueError:
        raise FaultSpecError(f"{text!r}: expected a number after ':', got {arg!r}") from None


def _count(what: str) -> Callable[[str, str], int]:
    def parse(text: str, arg: str) -> int:
        if not arg.isdigit():
            raise FaultSpecError(f"{text!r}: expected {what} after ':', got {arg!r}")
        return int(arg)

    return parse


_LOG_ARGS: dict[str, Callable[[str, str], Any]] = {
    "delay_s": _duration,
    "value": _number,
    "factor": _number,
    "length": _count("a byte count"),
    "jump": _count("a counter step"),
    "side": lambda text, arg: arg,
}
"""How the ``:ARG`` of a fault spec is read, by the kind's ``log_arg``
(:data:`steer_sil.harness.faults.kinds.KINDS`)."""


def parse_fault(text: str) -> LogFaultSpec:
    """Parse a fault spec ``KIND:MESSAGE[.SIGNAL]@START-[END][:ARG]``.

    ``START``/``END`` are decimal seconds from the first frame of the log (``END``
    exclusive, empty: to the end). ``ARG`` by kind: ``delay`` a duration with a unit
    (``5ms``, ``250us``, ``0.01s``); ``offset`` a signed number in the signal's unit;
    ``scale`` a factor; ``length`` a byte count; ``out-of-range`` ``high`` (default)
    or ``low``; ``counter-jump`` the counter step; the other kinds take none.

    Examples
    --------
    >>> parse_fault("delay:TAS_Torque@2.0-2.5:5ms")
    LogFaultSpec(kind='delay', message='TAS_Torque', start_s=2.0, end_s=2.5, signal=None, \
delay_s=0.005, value=None, factor=None, length=None, side=None, jump=None)
    >>> str(parse_fault("offset:TAS_Torque.HandTorque@5-6:+2.5"))
    'offset:TAS_Torque.HandTorque@5-6:+2.5'
    """
    m = _SPEC_RE.match(text.strip())
    if m is None:
        raise FaultSpecError(
            f"expected a fault spec {SPEC_FORM} (e.g. drop:TAS_Torque@2.0-2.1), got {text!r}"
        )
    kind, arg = m["kind"], m["arg"]
    fields: dict[str, Any] = {}
    if arg is not None and arg != "":
        row = KINDS.get(kind)
        field_name = row.log_arg if row is not None else None
        if field_name is None:
            raise FaultSpecError(f"{text!r}: {kind} takes no argument, got {arg!r}")
        fields[field_name] = _LOG_ARGS[field_name](text, arg)
    return LogFaultSpec(
        kind=kind, message=m["message"], signal=m["signal"], start_s=float(m["start"]),
        end_s=None if m["end"] is None else float(m["end"]), **fields,
    )


def load_faults(path: str | os.PathLike[str]) -> list[LogFaultSpec]:
    """Faults from a TOML file: a list of ``[[fault]]`` tables with :class:`LogFaultSpec` fields.

    A table may also be a one-key ``{spec = "drop:TAS_Torque@2.0-2.1"}``.

    Raises
    ------
    FaultSpecError
        Not TOML, no ``fault`` list, an unknown key (misspelt keys never pass
        silently), or a bad fault.
    """
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise FaultSpecError(f"{str(p)!r} is not valid TOML: {e}") from e
    extra = set(doc) - {"fault"}
    if extra:
        raise FaultSpecError(f"{str(p)!r}: unknown top-level key(s) {sorted(extra)}; "
                             "expected only [[fault]] tables")
    tables = doc.get("fault")
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise FaultSpecError(f"{str(p)!r}: expected a list of [[fault]] tables")
    allowed = [f.name for f in dataclasses.fields(LogFaultSpec)]
    out: list[LogFaultSpec] = []
    for i, t in enumerate(tables, 1):
        if set(t) == {"spec"}:
            out.append(parse_fault(str(t["spec"])))
            continue
        unknown = set(t) - set(allowed)
        if unknown:
            raise FaultSpecError(f"{str(p)!r}: fault {i}: unknown key(s) {sorted(unknown)}; "
                                 f"expected some of {', '.join(allowed)} (or only spec)")
        try:
            out.append(LogFaultSpec(**t))
        except TypeError as e:
            raise FaultSpecError(f"{str(p)!r}: fault {i}: {e}") from e
    return out


@dataclass
class FaultResult:
    """What one fault did (counts of frames)."""

    spec: str
    matched: int = 0
    applied: int = 0
    clipped: int = 0
    failed: int = 0
    first_failure: str | None = None
    detail: dict[str, Any] = field(default_factory=dict)

    def fail(self, why: str) -> None:
        self.failed += 1
        if self.first_failure is None:
            self.first_failure = why


@dataclass
class MutationReport:
    """What :func:`mutate_log` wrote."""

    log: str
    out: str
    dbc: str
    frames_read: int = 0
    frames_written: int = 0
    malformed_lines: int = 0
    faults: list[FaultResult] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "log": self.log, "out": self.out, "dbc": self.dbc,
            "frames_read": self.frames_read, "frames_written": self.frames_written,
            "malformed_lines": self.malformed_lines,
            "faults": [dict(r.__dict__) for r in self.faults],
        }

    def format(self) -> str:
        """One line per fault."""
        lines = [f"mutated {self.log} -> {self.out} ({self.frames_read} frames read, "
                 f"{self.frames_written} written, DBC {self.dbc})"]
        for r in self.faults:
            line = f"  {r.spec}: {r.applied} of {r.matched} frames"
            if r.clipped:
                line += f", {r.clipped} clipped to the DBC range"
            if r.failed:
                line += f", {r.failed} failed (first: {r.first_failure})"
            if r.detail:
                line += " (" + ", ".join(f"{k} {v}" for k, v in r.detail.items()) + ")"
            lines.append(line)
        return "\n".join(lines)


def _out_of_range_raw(message: Any, signal: str, side: str) -> tuple[int, float]:
    """The raw value nearest to the DBC bound on ``side`` whose value lies outside it."""
    sig = message.get_signal_by_name(signal)
    where = f'signal "{signal}" of message "{message.name}"'
    if sig.is_float:
        raise FaultSpecError(f"out-of-range of the float {where} is not supported; "
                             "expected an integer signal")
    bound = sig.maximum if side == "high" else sig.minimum
    if bound is None:
        raise FaultSpecError(f"{where} has no DBC {'maximum' if side == 'high' else 'minimum'}")
    scale, offset = float(sig.scale), float(sig.offset)
    raw_min = -(1 << (sig.length - 1)) if sig.is_signed else 0
    raw_max = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    tol = abs(scale) * 1e-6
    step = 1 if (side == "high") == (scale > 0) else -1
    raw = round((bound - offset) / scale)
    for _ in range(4):
        phys = raw * scale + offset
        if (phys > bound + tol) if side == "high" else (phys < bound - tol):
            break
        raw += step
    if not raw_min <= raw <= raw_max:
        beyond = "above its maximum" if side == "high" else "below its minimum"
        raise FaultSpecError(
            f"{where} has no raw value {beyond} "
            f"{bound} (raw range {raw_min}..{raw_max}, scale {sig.scale}, offset {sig.offset})"
        )
    return raw, raw * scale + offset


@dataclass
class _Compiled:
    spec: LogFaultSpec
    codec: Any  # MessageCodec
    message: Any  # cantools message
    result: FaultResult
    bounds: tuple[float | None, float | None] = (None, None)
    ref: Any = None  # value (stuck) or counter (freeze-counter) at the window start
    raw: tuple[int, float] | None = None


def _compile_faults(matrix: Any, faults: Sequence[LogFaultSpec]) -> list[_Compiled]:

    out: list[_Compiled] = []
    for spec in faults:
        try:
            codec = matrix.message(spec.message)
        except CodecError as e:
            raise FaultSpecError(f"{spec}: {e}") from e
        message = matrix.db.get_message_by_name(spec.message)
        c = _Compiled(spec, codec, message, FaultResult(str(spec)))
        if spec.signal is not None:
            data_signals = codec.data_signals()
            if spec.signal not in data_signals:
                e2e = f" ({spec.signal} is an E2E signal)" if spec.signal in codec.signal_names \
                    else ""
                raise FaultSpecError(
                    f'{spec}: no data signal "{spec.signal}" in message "{spec.message}"{e2e}; '
                    f"expected one of {', '.join(data_signals)}"
                )
            sig = message.get_signal_by_name(spec.signal)
            c.bounds = (sig.minimum, sig.maximum)
        if spec.kind in E2E_KINDS and codec.e2e is None:
            raise FaultSpecError(f'{spec}: message "{spec.message}" is not E2E protected')
        if spec.kind == "out-of-range":
            assert spec.signal is not None
            c.raw = _out_of_range_raw(message, spec.signal, spec.side or "high")
            c.result.detail = {"raw": c.raw[0], "value": c.raw[1]}
        if spec.kind == "length":
            assert spec.length is not None
            ok = _FD_LENGTHS if codec.is_fd else range(9)
            if spec.length not in ok or spec.length == codec.length:
                raise FaultSpecError(
                    f"{spec}: expected a length other than the DBC's {codec.length} bytes, in "
                    f"{'a CAN FD length' if codec.is_fd else '0..8'}, got {spec.length}"
                )
        out.append(c)
    return out


_FD_LENGTHS = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64})


def mutate_log(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    dbc: Any,
    faults: Sequence[LogFaultSpec],
) -> MutationReport:
    """Write a copy of a log with faults injected, E2E-aware.

    Parameters
    ----------
    path
        Any log python-can reads.
    out
        Output log; its suffix selects the writer.
    dbc
        A :class:`steer_sil.harness.can.matrix.Matrix`, a bundled matrix name or a DBC path.
    faults
        The faults; several may hit one frame.

    Returns
    -------
    MutationReport
        Per fault: frames in its window (``matched``), changed (``applied``), values
        clipped to the DBC range, frames that could not be edited (``failed``: a
        payload of the wrong length, or another signal already outside its range).

    Notes
    -----
    Frames are those of the fault's message (id and extended flag), at a time from
    the log start inside the window. On one frame the kinds apply in the table's
    edit order, :data:`~steer_sil.harness.faults.kinds.EDIT_KINDS` (faults of one kind
    in the given order):

    ``drop``
        The frame is not written.
    ``repeat``
        The payload is the last frame's at or before the window start (else the
        first frame in the window), bytes, counter and CRC alike: a stale frame
        sent again and again (the receiver sees a repeated counter).
    ``stuck``
        The signal keeps the value it had at the window start (the last frame at or
        before ``start_s``; else the first frame in the window), or ``value`` when
        given (clipped to the DBC range).
    ``offset``, ``scale``
        ``v + value``, ``v * factor``, clipped to the DBC minimum/maximum (counted).
    ``out-of-range``
        The signal's raw field is set to the first raw value beyond the DBC maximum
        (``high``) or minimum (``low``).

        After each of these value edits the frame is re-signed: the Matrix's
        ``encode`` with the frame's own counter, which recomputes the CRC.
    ``freeze-counter``
        The counter keeps its value at the window start; the CRC is recomputed, so
        it stays valid (a frozen sender, not a corrupted frame).
    ``counter-jump``
        The counter is advanced by ``jump`` (modulo its range) and the CRC
        recomputed: the receiver sees one jump at the window start and one back
        at its end.
    ``crc``
        The CRC is replaced by its bitwise complement: always invalid.
    ``length``
        The payload is cut or zero-padded to ``length`` bytes (DLC to match).
    ``delay``
        The timestamp is ``delay_s`` later; the output stays in time order.
    """
    src, dst = Path(path), Path(out)
    _check_out(src, dst)
    if isinstance(dbc, Matrix):
        matrix = dbc
    else:
        try:
            matrix = Matrix(dbc)
        except CodecError as e:
            raise FaultSpecError(str(e)) from e
    compiled = _compile_faults(matrix, faults)
    by_message: dict[str, list[_Compiled]] = {}
    for kind in EDIT_KINDS:
        for c in compiled:
            if c.spec.kind == kind:
                by_message.setdefault(c.spec.message, []).append(c)
    report = MutationReport(log=str(src), out=str(dst), dbc=str(matrix.source),
                            faults=[c.result for c in compiled])
    stats = ReadStats()
    frames = read_log(src, stats)
    first = next(frames, None)
    writer = _writer(dst)
    pending: list[tuple[float, int, can.Message]] = []
    seq = 0
    log_start: float | None = None
    try:
        for msg in _chain_first(first, frames):
            report.frames_read += 1
            t_in = float(msg.timestamp)
            if log_start is None:
                log_start = t_in
            codec = None if msg.is_error_frame or msg.is_remote_frame else matrix.lookup(msg)
            targets = by_message.get(codec.name, ()) if codec is not None else ()
            t_out: float | None = t_in
            if targets:
                t_out = _mutate_frame(msg, codec, targets, round(t_in - log_start, 9), t_in)
            if t_out is None:
                continue  # dropped
            # delayed frames wait in the heap until the input has reached their time
            heapq.heappush(pending, (t_out, seq, msg))
            seq += 1
            while pending and pending[0][0] <= t_in:
                _, _, m = heapq.heappop(pending)
                writer.on_message_received(m)
                report.frames_written += 1
        while pending:
            _, _, m = heapq.heappop(pending)
            writer.on_message_received(m)
            report.frames_written += 1
    finally:
        writer.stop()
    report.malformed_lines = stats.malformed
    return report


def _mutate_frame(msg: can.Message, codec: Any, targets: Sequence[_Compiled], rel: float,
                  ts: float) -> float | None:
    """Apply the faults of ``targets`` to ``msg`` in place; the new timestamp, None: dropped."""

    data = bytes(msg.data)
    decodable = len(data) == codec.length
    values: dict[str, Any] | None = None
    if decodable and any(c.spec.kind in ("stuck", "freeze-counter") for c in targets):
        values = codec.decode(data)
    # the reference of stuck / freeze-counter / repeat: the last one at or before the start
    for c in targets:
        if decodable and rel <= c.spec.start_s and c.spec.kind == "repeat":
            c.ref = data
        if values is not None and rel <= c.spec.start_s:
            if c.spec.kind == "stuck" and c.spec.value is None:
                assert c.spec.signal is not None
                c.ref = values[c.spec.signal]
            elif c.spec.kind == "freeze-counter":
                c.ref = codec.check(data)[0]
    frame = Frame(msg, data, ts, ts)
    for c in targets:
        spec, r = c.spec, c.result
        if not spec.contains(rel):
            continue
        r.matched += 1
        kind = KINDS[spec.kind]
        assert kind.edit is not None
        if not kind.whole_frame and len(frame.data) != codec.length:
            r.fail(f"t={rel:.6f} s: payload of {len(frame.data)} bytes, expected {codec.length}")
            continue
        try:
            kind.edit(c, codec, frame)
        except CodecError as e:
            r.fail(f"t={rel:.6f} s: {e}")
            continue
        r.applied += 1
        if frame.dropped:
            return None
    if frame.data != bytes(msg.data):
        msg.data = bytearray(frame.data)
        msg.dlc = len(frame.data)
    return frame.new_ts

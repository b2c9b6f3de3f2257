"""The frame edits of the fault kinds, one function per edit.

Each edit takes the compiled fault (its spec, its reference, its DBC message), the
frame's message codec and the :class:`Frame` being edited, and changes the frame in
place. ``log mutate`` and the fault injector apply them through the kind table
(:data:`steer_sil.harness.faults.kinds.KINDS`), in its edit order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import can

__all__ = ["Frame", "counter_jump", "crc", "delay", "drop", "freeze_counter", "length",
           "repeat", "value"]


@dataclass
class Frame:
    """A frame under edit: its payload, its times and whether it is dropped."""

    msg: can.Message
    data: bytes
    ts: float
    """The frame's time as it came in, s."""
    new_ts: float
    """Its time on the bus after the edits, s (``delay`` moves it)."""
    dropped: bool = False


def drop(c: Any, codec: Any, f: Frame) -> None:
    """``drop``: the frame is not sent."""
    f.dropped = True


def delay(c: Any, codec: Any, f: Frame) -> None:
    """``delay``: the frame goes out ``delay_s`` later."""
    assert c.spec.delay_s is not None
    f.new_ts = f.ts + c.spec.delay_s
    f.msg.timestamp = f.new_ts


def length(c: Any, codec: Any, f: Frame) -> None:
    """``length``: the payload cut or zero-padded to ``length`` bytes."""
    n = c.spec.length
    assert n is not None
    f.data = f.data[:n].ljust(n, b"\0")


def repeat(c: Any, codec: Any, f: Frame) -> None:
    """``repeat``: the payload of the reference frame, counter and CRC alike."""
    if c.ref is None:
        c.ref = f.data
    f.data = bytes(c.ref)


def value(c: Any, codec: Any, f: Frame) -> None:
    """``stuck``, ``offset``, ``scale``, ``out-of-range``: one signal edited, re-signed."""
    f.data = _apply_value(c, f.data, codec.decode(f.data))


def freeze_counter(c: Any, codec: Any, f: Frame) -> None:
    """``freeze-counter``: the counter of the reference frame, the CRC recomputed."""
    if c.ref is None:
        c.ref = codec.check(f.data)[0]
    f.data = bytes(codec.sign(f.data, counter=c.ref))


def counter_jump(c: Any, codec: Any, f: Frame) -> None:
    """``counter-jump``: the counter advanced by ``jump`` (modulo), the CRC recomputed."""
    assert c.spec.jump is not None and codec.e2e is not None
    counter = int(codec.check(f.data)[0])
    f.data = bytes(codec.sign(f.data, counter=(counter + c.spec.jump) % codec.e2e.counter_modulus))


def crc(c: Any, codec: Any, f: Frame) -> None:
    """``crc``: the CRC replaced by its bitwise complement."""
    crc_signal = codec.e2e.crc_signal
    good = bytes(codec.sign(f.data))
    good_crc = int(codec.decode(good)[crc_signal])
    f.data = _raw_bits(c.message, good, crc_signal, good_crc ^ 0xFF)


def _raw_bits(message: Any, data: bytes, signal: str, raw: int) -> bytes:
    """``data`` with the raw field of one signal set to ``raw``; every other bit kept.

    The bits are cantools' own encoding of the DBC layout (unscaled, non-strict): the
    signal encoded alone with ``raw`` gives its bits, encoded alone with all ones its
    mask. No offset or length is written here by hand. (Stopgap until the Matrix
    offers a raw-value helper: its strict encoder cannot write a value outside the
    DBC range on purpose.)
    """
    sig = message.get_signal_by_name(signal)
    zeros = {s.name: 0 for s in message.signals}
    ones = -1 if sig.is_signed else (1 << sig.length) - 1
    bits = message.encode({**zeros, signal: raw}, scaling=False, strict=False, padding=False)
    mask = message.encode({**zeros, signal: ones}, scaling=False, strict=False, padding=False)
    n = len(data)
    cur = int.from_bytes(data, "little")
    b = int.from_bytes(bytes(bits)[:n].ljust(n, b"\0"), "little")
    m = int.from_bytes(bytes(mask)[:n].ljust(n, b"\0"), "little")
    return ((cur & ~m) | b).to_bytes(n, "little")


def _clip(c: Any, v: float) -> float:
    lo, hi = c.bounds
    if lo is not None and v < lo:
        c.result.clipped += 1
        return float(lo)
    if hi is not None and v > hi:
        c.result.clipped += 1
        return float(hi)
    return v


def _apply_value(c: Any, data: bytes, values: dict[str, Any]) -> bytes:
    """One value fault on a decodable payload; returns the new, re-signed payload."""
    spec, codec = c.spec, c.codec
    sig = spec.signal
    assert sig is not None
    counter = codec.check(data)[0]
    if spec.kind == "out-of-range":
        assert c.raw is not None
        new = _raw_bits(c.message, data, sig, c.raw[0])
        return bytes(codec.sign(new)) if codec.e2e is not None else new
    old = values[sig]
    if spec.kind == "stuck":
        if spec.value is not None:
            v = _clip(c, spec.value)
        else:
            if c.ref is None:  # no frame at or before the start: the first one in the window
                c.ref = old
            v = c.ref
    elif spec.kind == "offset":
        assert spec.value is not None
        v = _clip(c, old + spec.value)
    else:
        assert spec.factor is not None
        v = _clip(c, old * spec.factor)
    edited = dict(values)
    edited[sig] = v
    return bytes(codec.encode(edited, counter=counter))

"""The straight-line Python generated per DBC message: signal layouts, sources, error texts.

Every shift, mask, scale, offset and range of a signal is a constant of the
generated source (the spirit of cantools' ``generate_c_source``), ``exec``-ed once
per message by :class:`~steer_sil.harness.can.message.MessageCodec` and per frame
type by :class:`~steer_sil.harness.can.codec.Codec`.

What keeps the generated functions short on interpreter work:

* the P02 CRC of a classic frame is one expression, a xor of independent
  lookups of its two-byte windows in tables of their positions
  (:func:`_sign_lines`, :func:`_check_lines`; :mod:`steer_sil.harness.can.e2e`);
* a signal of up to 12 bits decodes by one lookup in a table of the values its
  expression gives (:func:`_value_of`);
* a scaled value is rounded by its quotient's ``__round__``, the method
  ``round()`` would look up;
* the encoded ``can.Message`` is built slot by slot, not through its keyword
  constructor (:func:`_message_lines`, checked against the installed
  python-can at import).
"""

from __future__ import annotations

import math
import struct
import sys
from dataclasses import dataclass
from typing import Any

import can

from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.e2e import _T1, _T2, _affine_constant, _window_table

# ---------------------------------------------------------------- signal layouts

_FLOAT_MAX = sys.float_info.max
_F32_MAX = 3.4028234663852886e38
_TOLERANCE = 1e-6  # cantools: a value may exceed a bound by 1e-6 of a step


@dataclass(frozen=True, slots=True)
class _Layout:
    """Where one signal sits in the payload integer and how it scales (precomputed)."""

    name: str
    big_endian: bool  # position in the big-endian payload integer, else little-endian
    shift: int  # bit position of the LSB in that integer
    length: int
    signed: bool
    float_bits: int  # 32 or 64 for IEEE float signals, else 0
    scale: float | int
    offset: float | int
    integer: bool  # integer scale and offset: decodes to int
    minimum: float | int | None
    maximum: float | int | None
    lo: float | int  # accepted range on encode (cantools' tolerance included)
    hi: float | int
    raw_min: int
    raw_max: int
    raw_check: bool  # the accepted range can round outside the raw range

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1

    def physical_range(self) -> tuple[float, float]:
        """DBC minimum/maximum; a missing bound is the raw range's."""
        if self.float_bits:
            span = (_F32_MAX if self.float_bits == 32 else _FLOAT_MAX) * abs(self.scale)
            raw_lo, raw_hi = -span + self.offset, span + self.offset
        else:
            a = self.raw_min * self.scale + self.offset
            b = self.raw_max * self.scale + self.offset
            raw_lo, raw_hi = min(a, b), max(a, b)
        lo = raw_lo if self.minimum is None else self.minimum
        hi = raw_hi if self.maximum is None else self.maximum
        return float(lo), float(hi)

    def encodable_range(self) -> tuple[float, float]:
        """The DBC range clipped to what the raw range can carry (saturation limits)."""
        lo, hi = self.physical_range()
        if not self.float_bits:
            a = self.raw_min * self.scale + self.offset
            b = self.raw_max * self.scale + self.offset
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        return float(lo), float(hi)


def _build_layout(message: Any, signal: Any, where: str) -> _Layout:
    length = int(signal.length)
    nbits = 8 * int(message.length)
    if signal.byte_order == "little_endian":
        big, shift = False, int(signal.start)
        fits = 0 <= shift and shift + length <= nbits
    else:  # Motorola: start is the MSB in the DBC's sawtooth numbering
        byte, bit = divmod(int(signal.start), 8)
        big = True
        shift = (int(message.length) - 1 - byte) * 8 + bit - length + 1
        fits = byte < int(message.length) and shift >= 0
    if not fits:
        raise CodecError(
            f'signal "{signal.name}" of message "{message.name}" in {where} does not fit '
            f"in {message.length} bytes"
        )
    float_bits = 0
    if signal.is_float:
        if length not in (32, 64):
            raise CodecError(
                f'float signal "{signal.name}" of message "{message.name}" in {where} has '
                f"{length} bits; expected 32 or 64"
            )
        float_bits = length
    scale, offset = signal.scale, signal.offset
    if not scale:
        raise CodecError(
            f'signal "{signal.name}" of message "{message.name}" in {where} has scale 0'
        )
    integer = not float_bits and float(scale).is_integer() and float(offset).is_integer()
    if integer:
        scale, offset = int(scale), int(offset)
    signed = bool(signal.is_signed)
    raw_min = -(1 << (length - 1)) if signed else 0
    raw_max = (1 << (length - 1)) - 1 if signed else (1 << length) - 1
    minimum, maximum = signal.minimum, signal.maximum
    tol = abs(signal.scale) * _TOLERANCE
    lo = -_FLOAT_MAX if minimum is None else minimum - tol
    hi = _FLOAT_MAX if maximum is None else maximum + tol
    raw_check = False
    if not float_bits:
        if minimum is None or maximum is None:
            raw_check = True
        else:
            a, b = round((lo - offset) / scale), round((hi - offset) / scale)
            raw_check = not (raw_min <= min(a, b) and max(a, b) <= raw_max)
    return _Layout(
        name=str(signal.name),
        big_endian=big,
        shift=shift,
        length=length,
        signed=signed,
        float_bits=float_bits,
        scale=scale,
        offset=offset,
        integer=integer,
        minimum=minimum,
        maximum=maximum,
        lo=lo,
        hi=hi,
        raw_min=raw_min,
        raw_max=raw_max,
        raw_check=raw_check,
    )


# --------------------------------------------------------------- code generation
# The generated functions see only these helpers (and their own constants).

_F32 = struct.Struct("<f")
_F64 = struct.Struct("<d")


def _f32_bits(x: float) -> int:
    return int.from_bytes(_F32.pack(x), "little")


def _f64_bits(x: float) -> int:
    return int.from_bytes(_F64.pack(x), "little")


def _bits_f32(r: int) -> float:
    value: float = _F32.unpack(r.to_bytes(4, "little"))[0]
    return value


def _bits_f64(r: int) -> float:
    value: float = _F64.unpack(r.to_bytes(8, "little"))[0]
    return value


def _int_raw(x: float | int, scale: int) -> int:
    """cantools' integer conversion: exact division when it divides, else rounded."""
    q, r = divmod(x, scale)
    return round(q) if r == 0 else round(x / scale)


_HELPERS: dict[str, Any] = {
    "_round": round,
    "_fb": int.from_bytes,
    "_T1": _T1,
    "_T2": _T2,
    "_TAU": math.tau,
    "_f32_bits": _f32_bits,
    "_f64_bits": _f64_bits,
    "_bits_f32": _bits_f32,
    "_bits_f64": _bits_f64,
    "_int_raw": _int_raw,
    "_new": object.__new__,
    "_Message": can.Message,
    "_bytearray": bytearray,
}


_TABLES: dict[str, tuple[Any, ...]] = {}
"""The CRC window and signal value tables of the generated functions, by their name
in the source (built when a source first needs them, shared by all)."""


def _compile(source: str, name: str, filename: str, namespace: dict[str, Any]) -> Any:
    ns = {**_HELPERS, **_TABLES, **namespace}
    exec(compile(source, filename, "exec"), ns)  # generated from the DBC, see module doc
    return ns[name]


def _raw_of(lay: _Layout, value: str) -> str:
    """Source of the raw integer (bits for floats) of the physical value in the local ``value``."""
    if lay.float_bits:
        x = value
        if lay.offset != 0:
            x = f"({x} - {lay.offset!r})"
        if lay.scale != 1:
            x = f"{x} / {lay.scale!r}"
        return f"_f{lay.float_bits}_bits({x})"
    if lay.integer:
        if lay.scale == 1 and lay.offset == 0:  # an int is its own round()
            return f"({value} if {value}.__class__ is int else _round({value}))"
        x = value if lay.offset == 0 else f"{value} - {lay.offset!r}"
        return f"_int_raw({x}, {lay.scale!r})"
    x = value if lay.offset == 0 else f"({value} - {lay.offset!r})"
    return f"({x} / {lay.scale!r}).__round__()"  # what round() calls, without its lookup


def _field_of(lay: _Layout, int_var: str, nbytes: int) -> str:
    """Source of the raw field of ``lay`` from the payload integer ``int_var``."""
    x = f"({int_var} >> {lay.shift})" if lay.shift else int_var
    if lay.shift + lay.length < 8 * nbytes:
        x = f"({x} & {lay.mask:#x})"
    return x


def _scaled(lay: _Layout, x: str) -> str:
    """Source of the physical value of ``lay`` from the source ``x`` of its raw field."""
    if lay.float_bits:
        x = f"_bits_f{lay.float_bits}({x})"
    elif lay.signed:
        half = 1 << (lay.length - 1)
        x = f"(({x} ^ {half:#x}) - {half:#x})"
    if lay.scale != 1:
        x = f"{x} * {lay.scale!r}"
    if lay.offset != 0 or (not lay.integer and lay.scale < 0):
        x = f"{x} + {lay.offset!r}"
    return x


_VALUE_TABLE_BITS = 12
"""Signals up to this many bits decode by one lookup in a table of their values."""

_VALUE_TABLES: dict[tuple[str, int], str] = {}
"""Table name (in ``_TABLES``) by (value source of ``x``, signal length)."""


def _value_of(lay: _Layout, nbytes: int, convert: str = "{}") -> str:
    """Source of the physical value of ``lay`` from ``r`` (little) / ``b`` (big endian).

    ``convert``: a format applied to the value source (e.g. ``"{} != 0"``). The
    value of a signal of at most ``_VALUE_TABLE_BITS`` bits that takes any
    arithmetic (sign, scale, offset, conversion) is a lookup, by its raw field,
    in a table of what that very source gives for each raw value.
    """
    field = _field_of(lay, "b" if lay.big_endian else "r", nbytes)
    expr = convert.format(_scaled(lay, "x"))
    if expr == "x":
        return field
    if lay.length > _VALUE_TABLE_BITS:
        return convert.format(_scaled(lay, field))
    name = _VALUE_TABLES.get((expr, lay.length))
    if name is None:
        name = f"_V{len(_VALUE_TABLES)}"
        value = eval(f"lambda x: {expr}", dict(_HELPERS))  # generated from the DBC
        _TABLES[name] = tuple(value(x) for x in range(1 << lay.length))
        _VALUE_TABLES[(expr, lay.length)] = name
    return f"{name}[{field}]"


def _chain_lines(crc_byte: int, data_id: int, nbytes: int, var: str) -> list[str]:
    """Lines computing ``c``, the P02 CRC before its xor-out, of the payload integer ``var``.

    The CRC input is the payload bytes except ``crc_byte``, in order, then the
    data id (a constant); two input bytes per lookup of ``_T2``.
    """
    seq: list[int | None] = [i for i in range(nbytes) if i != crc_byte]
    seq.append(None)  # the data id

    def one(i: int | None) -> str:
        if i is None:
            return ""
        x = f"({var} >> {8 * i})" if i else var
        return f"({x} & 0xff)" if i < nbytes - 1 else x

    lines: list[str] = []
    first = True
    for k in range(0, len(seq), 2):
        pair = seq[k : k + 2]
        a = pair[0]
        if len(pair) == 2:
            b = pair[1]
            table, lut = "_T2", _T2
            if a is not None and b is not None and b == a + 1:
                x = f"({var} >> {8 * a})" if a else var
                expr, const = (f"({x} & 0xffff)" if b < nbytes - 1 else x), 0
            else:  # around the CRC byte, or a byte and the data id
                parts = [one(a)] + ([f"({one(b)} << 8)"] if b is not None else [])
                expr = " | ".join(p for p in parts if p)
                const = data_id << 8 if b is None else 0
        else:
            table, lut = "_T1", _T1
            expr, const = one(a), data_id if a is None else 0
        if first:  # the initial state 0xff folds into the constant
            first = False
            const ^= 0xFF
            # parenthesised: ``a | b << 8`` must take the xor whole (| binds last)
            lines.append(
                f"    c = {table}[({expr}) ^ {const:#x}]" if expr else f"    c = {lut[const]:#x}"
            )
        else:
            inner = f"{expr} | {const:#x}" if expr and const else (expr or f"{const:#x}")
            lines.append(f"    c = {table}[({inner}) ^ c]")
    return lines


_WINDOWED_MAX = 8
"""Payloads up to this many bytes get the CRC by position tables (512 KB per table:
an FD payload is chained instead)."""

def _window_terms(crc_byte: int, nbytes: int, var: str, check: bool) -> list[str]:
    """Source of the table lookups of the two-byte windows of the payload integer ``var``.

    Their xor with :func:`~steer_sil.harness.can.e2e._affine_constant` is the P02
    CRC; with ``check``, the CRC byte's value is xored in too (a good payload
    gives the constant). A window holding only the CRC byte contributes nothing
    to the CRC and is left out unless ``check``.
    """

    def after(i: int) -> int | None:  # input bytes following payload byte i
        if i == crc_byte:
            return None
        return nbytes - 1 - (i if i < crc_byte else i - 1)

    terms = []
    for a in range(0, nbytes, 2):
        two = a + 1 < nbytes
        low, high = after(a), after(a + 1) if two else -1
        if not check and low is None and high in (None, -1):
            continue
        crc = crc_byte - a if check and crc_byte in (a, a + 1) else -1
        name = "_W_" + "_".join("c" if n is None else str(n) for n in (low, high) if n != -1)
        name += f"_k{crc}" if crc >= 0 else ""
        if name not in _TABLES:
            _TABLES[name] = _window_table(low, high, crc)
        x = f"{var} >> {8 * a}" if a else var
        if a + (2 if two else 1) < nbytes:  # not the top window: masked
            x = f"({x}) & " if a else f"{x} & "
            x += "0xffff" if two else "0xff"
        terms.append(f"{name}[{x}]")
    return terms


def _sign_lines(crc_byte: int, data_id: int, nbytes: int, var: str) -> list[str]:
    """Lines that set the P02 CRC into byte ``crc_byte`` of the payload integer ``var``.

    ``var`` holds the payload with a zero CRC byte.
    """
    shift = f" << {8 * crc_byte}" if crc_byte else ""
    if nbytes > _WINDOWED_MAX:
        lines = _chain_lines(crc_byte, data_id, nbytes, var)
        return [*lines, f"    {var} |= (c ^ 0xff){shift}"]
    const = _affine_constant(nbytes, data_id)
    terms = " ^ ".join([*_window_terms(crc_byte, nbytes, var, False), f"{const:#x}"])
    return [f"    {var} |= ({terms}){shift}" if shift else f"    {var} |= {terms}"]


def _check_lines(crc_byte: int, data_id: int, nbytes: int, var: str) -> tuple[list[str], str]:
    """(lines, expression): whether the payload integer ``var`` carries its P02 CRC."""
    if nbytes > _WINDOWED_MAX:
        lines = _chain_lines(crc_byte, data_id, nbytes, var)
        shift = 8 * crc_byte
        crc = f"({var} >> {shift})" if shift else var
        if crc_byte < nbytes - 1:
            crc = f"({crc} & 0xff)"
        return lines, f"(c ^ 0xff) == {crc}"
    const = _affine_constant(nbytes, data_id)
    return [], f"({' ^ '.join(_window_terms(crc_byte, nbytes, var, True))}) == {const:#x}"


# ------------------------------------------------------------------ can.Message

_MESSAGE_DEFAULTS = {
    "is_remote_frame": False,
    "is_error_frame": False,
    "channel": None,
    "is_rx": True,
    "bitrate_switch": False,
    "error_state_indicator": False,
}
"""The attributes ``can.Message(...)`` sets that a codec leaves at their defaults."""


def _slotwise_message() -> bool:
    """Whether a ``can.Message`` can be built slot by slot, as its constructor builds it.

    The constructor takes every argument by keyword and converts the payload to a
    ``bytearray``: a third of an encode. Filling the slots of ``object.__new__``
    straight from the generated source does the same when the constructor sets
    exactly these slots (checked against this python-can: its slots, no
    ``__setattr__``, and one message built both ways).
    """
    names = {"timestamp", "arbitration_id", "is_extended_id", "is_fd", "data", "dlc"}
    names |= set(_MESSAGE_DEFAULTS)
    if set(can.Message.__slots__) - {"__weakref__"} != names:
        return False
    if can.Message.__setattr__ is not object.__setattr__:
        return False
    lines = ["def build(raw, timestamp):", *_message_lines(0x123, True, 3, "raw", slotwise=True)]
    a = _compile("\n".join(lines) + "\n", "build", "<can.Message check>", {})(0x0A0B0C, 1.5)
    b = can.Message(
        timestamp=1.5, arbitration_id=0x123, is_extended_id=False, is_fd=True, dlc=3,
        data=(0x0A0B0C).to_bytes(3, "little"),
    )  # fmt: skip
    return all(
        getattr(a, n) == getattr(b, n) and type(getattr(a, n)) is type(getattr(b, n))
        for n in names
    )


def _message_lines(
    frame_id: int, is_fd: bool, length: int, raw: str, slotwise: bool | None = None
) -> list[str]:
    """Lines returning the 11-bit ``can.Message`` of the payload integer ``raw``.

    Slot by slot when :func:`_slotwise_message` holds (``slotwise``: its
    result, default the one of this process), else through the constructor.
    """
    data = f'{raw}.to_bytes({length}, "little")'
    if not (_SLOTWISE if slotwise is None else slotwise):
        return [
            f"    return _Message(timestamp=timestamp, arbitration_id={frame_id}, "
            f"is_extended_id=False, is_fd={is_fd}, dlc={length}, data={data})"
        ]
    values = {
        "timestamp": "timestamp",
        "arbitration_id": str(frame_id),
        "is_extended_id": "False",
        **{k: repr(v) for k, v in _MESSAGE_DEFAULTS.items()},
        "is_fd": str(is_fd),
        "data": f"_bytearray({data})",
        "dlc": str(length),
    }
    lines = [f"    m.{k} = {v}" for k, v in values.items()]
    return ["    m = _new(_Message)", *lines, "    return m"]


_SLOTWISE = _slotwise_message()


# ------------------------------------------------------------------ error texts


class _Errors:
    """The one-line errors of one compiled encoder/decoder (called from generated code)."""

    __slots__ = ("layouts", "message", "modulus", "prefix", "source", "who")

    def __init__(
        self, message: str, layouts: tuple[_Layout, ...], prefix: str, modulus: int, source: str
    ) -> None:
        self.message = message
        self.layouts = layouts
        self.prefix = prefix
        self.who = prefix or f'message "{message}": '
        self.modulus = modulus
        self.source = source

    def value(self, i: int, v: Any) -> CodecError:
        lay = self.layouts[i]
        where = f'signal "{lay.name}" in message "{self.message}"'
        if not isinstance(v, (int, float)):
            return CodecError(f"{self.prefix}expected a number for {where}, but got {v!r}.")
        if not math.isfinite(v):
            return CodecError(f"{self.prefix}expected a finite value for {where}, but got {v}.")
        if lay.minimum is not None and v < lay.lo:
            return CodecError(
                f'{self.prefix}Expected signal "{lay.name}" value greater than or equal to '
                f'{lay.minimum} in message "{self.message}", but got {v}.'
            )
        if lay.maximum is not None and v > lay.hi:
            return CodecError(
                f'{self.prefix}Expected signal "{lay.name}" value smaller than or equal to '
                f'{lay.maximum} in message "{self.message}", but got {v}.'
            )
        return self.raw(i, v)  # only the raw range is left

    def raw(self, i: int, v: Any) -> CodecError:
        lay = self.layouts[i]
        if not isinstance(v, (int, float)):
            return self.value(i, v)
        if not math.isfinite(v):
            return self.value(i, v)
        r = round((v - lay.offset) / lay.scale)
        if r < lay.raw_min:
            bound = f"greater than or equal to {lay.raw_min}"
        else:
            bound = f"smaller than or equal to {lay.raw_max}"
        return CodecError(
            f'{self.prefix}Expected signal "{lay.name}" raw value {bound} in message '
            f'"{self.message}", but got {r} (value {v}).'
        )

    def angle(self, i: int, v: Any) -> CodecError:
        lay = self.layouts[i]
        if not isinstance(v, (int, float)):
            return self.value(i, v)
        return CodecError(
            f'{self.prefix}expected a finite angle for signal "{lay.name}" in message '
            f'"{self.message}", but got {v}.'
        )

    def counter(self, c: Any) -> CodecError:
        top = self.modulus - 1
        if c is None:
            return CodecError(
                f'{self.prefix}message "{self.message}" is E2E protected; '
                f"expected a counter 0..{top}, got None"
            )
        return CodecError(f"{self.who}expected a counter 0..{top}, got {c!r}")

    def no_counter(self, c: Any) -> CodecError:
        return CodecError(
            f'{self.prefix}message "{self.message}" is not E2E protected; '
            f"expected counter None, got {c!r}"
        )

    def length(self, n: int, expected: int) -> CodecError:
        return CodecError(
            f'cannot decode message "{self.message}": Wrong data size: {n} instead of '
            f"{expected} bytes"
        )

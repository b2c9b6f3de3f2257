"""The one codec between typed frame dataclasses and CAN frames, compiled from the DBC.

Three layers, each built once from the strictly loaded DBC:

* :class:`MessageCodec` — one DBC message compiled into straight-line Python
  (the spirit of cantools' ``generate_c_source``: every shift, mask, scale,
  offset and range is a constant of the generated source, ``exec``-ed once):
  ``encode(values) -> bytes``, ``decode(data) -> dict``, ``check`` and ``sign``
  of the E2E protection. Intel and Motorola byte order, signed and unsigned,
  IEEE float signals, CAN FD lengths up to 64 bytes and extended ids.
* :class:`Matrix` — every message of any DBC (a bundled name, a path or a
  loaded cantools database), dict-based: ``decode(can.Message)``,
  ``encode(name, values)``.
* :class:`Codec` — typed: one generated encoder and decoder per
  :class:`FrameSpec` (frame dataclass ↔ DBC message), straight from the
  dataclass attributes to the payload integer and back, without an
  intermediate dict. The frames of the bundled systems and their specs live in
  :mod:`steer_sil.harness.can.frames`.

Strictness follows cantools' ``strict=True``: every signal must be given and be
within its DBC minimum/maximum (a missing bound means no limit beyond the raw
range; the same 1e-6-step tolerance as cantools), values must be finite, and a
payload must have exactly the DBC length. Value tables (choices) are ignored:
values are numbers.

E2E protection
--------------
A message is protected iff it sets the attribute ``E2EDataID`` explicitly. Its
parameters are message attributes with DBC-wide defaults: ``E2EProfile``
(default ``"P02"``), ``E2ECRCSignal`` (``"CRC"``) and ``E2ECounterSignal``
(``"Counter"``). Profile ``P02`` (AUTOSAR E2E Profile 2 style) is the only one
implemented: CRC-8/AUTOSAR (polynomial 0x2F, init 0xFF, xor-out 0xFF, check
value 0xDF) over the payload bytes except the CRC byte, in order, followed by
the one-byte data id — :func:`cantools.autosar.compute_profile2_crc` when the
CRC is byte 0. The CRC signal is an unsigned, byte-aligned 8-bit signal; the
counter an unsigned signal counting modulo 2**length. Deviation from the full
profile: one data id per message instead of a 16-entry list indexed by the
counter. The CRC runs on the payload integer with a 65 536-entry two-byte table
(half the lookups of the classic byte table).

Timing
------
:func:`steer_sil.harness.can.bench.bench_codec` measures, in one run, the
typed round trip (dataclass → ``can.Message`` → :class:`Decoded`, CRC
included) against cantools' ``Message.encode`` + ``Message.decode`` of the
same frames. On the development machine (CPython 3.11, cantools 45.1,
python-can 4.6; medians of 9 x 20 000 calls, idle machine): ``ECU_MotorCmd``
and ``AS_Status`` (8 bytes, E2E) 3.7-3.9 µs per frame compiled vs 10.3-10.7 µs
with cantools, which builds neither the ``can.Message`` nor the CRC (the
cantools-based codec this one replaced took 15-22 µs for these frames). A
constructed codec costs about 15 ms (the generated source is compiled once).

Examples
--------
>>> from steer_sil.harness.can.frames import TasTorque
>>> codec = Codec()
>>> msg = codec.encode(TasTorque(hand_torque_Nm=1.5), counter=3)
>>> hex(msg.arbitration_id), msg.dlc, msg.data.hex()
('0xa0', 4, '1603dc05')
>>> d = codec.decode(msg)
>>> d.name, d.frame, d.counter, d.crc_ok
('TAS_Torque', TasTorque(hand_torque_Nm=1.5, status=0), 3, True)
>>> codec.matrix.message("TAS_Torque").decode(msg.data)
{'CRC': 22, 'Counter': 3, 'TAS_Status': 0, 'HandTorque': 1.5}
"""

from __future__ import annotations

import difflib
import math
import struct
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal, get_type_hints

import can
import cantools

from steer_sil import dbc as _dbc

if TYPE_CHECKING:  # re-exported lazily at run time (frames imports this module)
    from steer_sil.harness.can.frames import (
        DEFAULT_FRAMES,
        EPS_FRAMES,
        SIL_FRAMES,
        TRACTOR_FRAMES,
        AutosteerStatus,
        EcuStatus,
        Frame,
        GuidanceSetPoint,
        InvRotor,
        InvStatus,
        MotorCmd,
        SilAck,
        SilControl,
        SilRequest,
        SilTick,
        TasTorque,
        TgwVehicle,
        ValveCmd,
        VgwVehicle,
        WasAngle,
    )

__all__ = [
    "DATA_ID_ATTRIBUTE",
    "DEFAULT_FRAMES",
    "EPS_FRAMES",
    "SIL_FRAMES",
    "TRACTOR_FRAMES",
    "AutosteerStatus",
    "Codec",
    "CodecError",
    "Decoded",
    "DecodedMessage",
    "E2ESpec",
    "EcuStatus",
    "Frame",
    "FrameSpec",
    "GuidanceSetPoint",
    "InvRotor",
    "InvStatus",
    "Matrix",
    "MessageCodec",
    "MotorCmd",
    "SilAck",
    "SilControl",
    "SilRequest",
    "SilTick",
    "TasTorque",
    "TgwVehicle",
    "ValveCmd",
    "VgwVehicle",
    "WasAngle",
    "load_database",
    "profile2_crc",
]

DATA_ID_ATTRIBUTE = "E2EDataID"
PROFILE_ATTRIBUTE = "E2EProfile"
CRC_SIGNAL_ATTRIBUTE = "E2ECRCSignal"
COUNTER_SIGNAL_ATTRIBUTE = "E2ECounterSignal"
_E2E_FALLBACKS = {
    PROFILE_ATTRIBUTE: "P02",
    CRC_SIGNAL_ATTRIBUTE: "CRC",
    COUNTER_SIGNAL_ATTRIBUTE: "Counter",
}
_PROFILES = ("P02",)

# Names of the frame module that this module re-exports (see __getattr__).
_FRAME_EXPORTS = frozenset(
    {
        "DEFAULT_FRAMES",
        "EPS_FRAMES",
        "SIL_FRAMES",
        "TRACTOR_FRAMES",
        "AutosteerStatus",
        "EcuStatus",
        "Frame",
        "GuidanceSetPoint",
        "InvRotor",
        "InvStatus",
        "MotorCmd",
        "SilAck",
        "SilControl",
        "SilRequest",
        "SilTick",
        "TasTorque",
        "TgwVehicle",
        "ValveCmd",
        "VgwVehicle",
        "WasAngle",
    }
)


def __getattr__(name: str) -> Any:
    """The frame classes and tables of :mod:`steer_sil.harness.can.frames`, imported lazily.

    ``frames`` imports :class:`FrameSpec` from this module, so this module cannot
    import ``frames`` at its top; ``from steer_sil.harness.can.codec import MotorCmd``
    keeps working through this hook (PEP 562).
    """
    if name in _FRAME_EXPORTS:
        from steer_sil.harness.can import frames

        value = getattr(frames, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class CodecError(ValueError):
    """A frame cannot be encoded or decoded, or the DBC does not fit the codec."""


# --------------------------------------------------------------------- data types


@dataclass(frozen=True, slots=True)
class FrameSpec:
    """How one frame dataclass maps onto one DBC message (a row of a mapping table).

    Attributes
    ----------
    message : str
        DBC message name.
    type : type
        Frozen dataclass; field types ``float``, ``int`` or ``bool``.
    fields : Mapping[str, str]
        Dataclass field -> DBC signal; every signal of the message except the
        E2E CRC and counter must be mapped, every field must have a signal.
    wrap : tuple of str
        Angle fields wrapped into [0, 2π) and quantised on encode: the signal
        must be unsigned, offset 0, scale 2π/2**n; a value that rounds to 2**n
        counts (just below 2π) is sent as 0 counts. Never rejected for range,
        only for being non-finite.
    saturate : bool
        The sender saturates at the DBC minimum/maximum (a real sensor or
        actuator does) instead of raising; NaN still raises.
    """

    message: str
    type: type
    fields: Mapping[str, str]
    wrap: tuple[str, ...] = ()
    saturate: bool = False

    def __post_init__(self) -> None:
        # a read-only copy: the tables are module constants
        object.__setattr__(self, "fields", MappingProxyType(dict(self.fields)))
        object.__setattr__(self, "wrap", tuple(self.wrap))


@dataclass(frozen=True, slots=True)
class E2ESpec:
    """E2E protection of one message, from the DBC attributes.

    Attributes
    ----------
    profile : str
        ``E2EProfile``; only ``"P02"`` is implemented.
    data_id : int
        ``E2EDataID``, 0..255.
    crc_signal : str
        ``E2ECRCSignal``: an unsigned byte-aligned 8-bit signal.
    counter_signal : str
        ``E2ECounterSignal``: an unsigned integer signal.
    counter_modulus : int
        2**length of the counter signal (16 for 4 bits: counter 0..15).
    """

    profile: str
    data_id: int
    crc_signal: str
    counter_signal: str
    counter_modulus: int


@dataclass(frozen=True, slots=True)
class Decoded:
    """A decoded CAN frame of the typed :class:`Codec`.

    Attributes
    ----------
    frame : object
        The frame dataclass instance of the message's spec (also when the CRC is
        bad: the receiver decides); narrow it with ``isinstance``.
    name : str
        DBC message name.
    counter : int or None
        E2E alive counter, None for unprotected messages.
    crc_ok : bool or None
        E2E CRC check result, None for unprotected messages.
    timestamp : float
        Timestamp of the CAN message, s.
    """

    frame: object
    name: str
    counter: int | None
    crc_ok: bool | None
    timestamp: float


@dataclass(frozen=True, slots=True)
class DecodedMessage:
    """A CAN frame decoded by a :class:`Matrix` (signal names, no dataclass).

    Attributes
    ----------
    name : str
        DBC message name.
    signals : dict
        Physical value of every signal (E2E signals included) in DBC order;
        ``int`` for integer-valued signals (integer scale and offset).
    counter : int or None
        E2E alive counter, None for unprotected messages.
    crc_ok : bool or None
        E2E CRC check result, None for unprotected messages.
    timestamp : float
        Timestamp of the CAN message, s.
    """

    name: str
    signals: dict[str, float | int]
    counter: int | None
    crc_ok: bool | None
    timestamp: float


# ------------------------------------------------------------------- CRC-8/AUTOSAR


def _crc8_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ 0x2F) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


_T1 = _crc8_table()
"""One CRC-8/AUTOSAR step: ``crc = _T1[crc ^ byte]`` (MSB first, poly 0x2F)."""
_T2 = tuple(_T1[_T1[x] ^ b] for b in range(256) for x in range(256))
"""Two steps at once: ``crc = _T2[(a | b << 8) ^ crc]`` for bytes ``a`` then ``b``."""


def profile2_crc(data: bytes, data_id: int, crc_byte: int = 0) -> int:
    """E2E profile P02 CRC of a payload: CRC-8/AUTOSAR over the bytes except the CRC byte,
    then the data id.

    Parameters
    ----------
    data : bytes
        The payload (the value of its CRC byte does not matter).
    data_id : int
        The message's ``E2EDataID``, 0..255.
    crc_byte : int
        Index of the CRC byte.

    Returns
    -------
    int
        The CRC, 0..255.

    Examples
    --------
    >>> hex(profile2_crc(bytes([0x00, 0x03, 0xDC, 0x05]), 0x21))
    '0x16'
    >>> from cantools.autosar import compute_profile2_crc
    >>> compute_profile2_crc(bytes([0x00, 0x03, 0xDC, 0x05]), 0x21)
    22
    """
    crc = 0xFF
    for i, byte in enumerate(data):
        if i != crc_byte:
            crc = _T1[crc ^ byte]
    return _T1[crc ^ data_id] ^ 0xFF


# ------------------------------------------------------------------------ loading


def load_database(dbc: str | Path = "eps") -> Any:
    """Load a CAN matrix strictly with cantools.

    Parameters
    ----------
    dbc : str or Path
        A bundled matrix name (``"eps"``, see :func:`steer_sil.dbc.dbc_path`) or a
        file path. A string without a path separator that names a bundled matrix
        (with or without ``.dbc``) is the bundled one; anything else is a file path.

    Returns
    -------
    cantools.database.can.Database

    Raises
    ------
    FileNotFoundError
        Neither a bundled name nor an existing file.
    CodecError
        The file is not a valid CAN database (cantools' message included).
    """
    path = _resolve(dbc)
    try:
        db = cantools.database.load_file(str(path), strict=True)
    except Exception as e:  # cantools raises parser, KeyError and ValueError variants
        raise CodecError(f"cannot load CAN matrix {str(path)!r}: {e}") from e
    if not isinstance(db, cantools.database.can.Database):
        raise CodecError(f"{str(path)!r} is not a CAN database, got {type(db).__name__}")
    return db


def _resolve(dbc: str | Path) -> Path:
    """Bundled name (a string without a path separator) first, then a file path."""
    if isinstance(dbc, str) and "/" not in dbc and "\\" not in dbc:
        stem = dbc[:-4] if dbc.endswith(".dbc") else dbc
        if stem in _dbc.available():
            return _dbc.dbc_path(stem)
    path = Path(dbc)
    if not path.is_file():
        raise FileNotFoundError(
            f"no CAN matrix {str(dbc)!r}: neither a file nor a bundled name {_dbc.available()}"
        )
    return path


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
}


def _compile(source: str, name: str, filename: str, namespace: dict[str, Any]) -> Any:
    ns = {**_HELPERS, **namespace}
    exec(compile(source, filename, "exec"), ns)  # generated from the DBC, see module doc
    return ns[name]


def _raw_of(lay: _Layout, value: str) -> str:
    """Source of the raw integer (bits for floats) of a physical value expression."""
    if lay.float_bits:
        x = value
        if lay.offset != 0:
            x = f"({x} - {lay.offset!r})"
        if lay.scale != 1:
            x = f"{x} / {lay.scale!r}"
        return f"_f{lay.float_bits}_bits({x})"
    if lay.integer:
        if lay.scale == 1 and lay.offset == 0:
            return f"_round({value})"
        x = value if lay.offset == 0 else f"{value} - {lay.offset!r}"
        return f"_int_raw({x}, {lay.scale!r})"
    x = value if lay.offset == 0 else f"({value} - {lay.offset!r})"
    return f"_round({x} / {lay.scale!r})"


def _field_of(lay: _Layout, int_var: str, nbytes: int) -> str:
    """Source of the raw field of ``lay`` from the payload integer ``int_var``."""
    x = f"({int_var} >> {lay.shift})" if lay.shift else int_var
    if lay.shift + lay.length < 8 * nbytes:
        x = f"({x} & {lay.mask:#x})"
    return x


def _value_of(lay: _Layout, nbytes: int) -> str:
    """Source of the physical value of ``lay`` from ``r`` (little) / ``b`` (big endian)."""
    x = _field_of(lay, "b" if lay.big_endian else "r", nbytes)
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


def _crc_lines(crc_byte: int, data_id: int, nbytes: int, var: str) -> list[str]:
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


# ------------------------------------------------------------------ MessageCodec


class MessageCodec:
    """One DBC message, compiled once into generated encode/decode functions.

    Parameters
    ----------
    message : cantools.database.can.Message
        The message of a strictly loaded database.
    source : str
        Name of the DBC for error messages (e.g. ``"eps.dbc"``).
    attribute_defaults : Mapping[str, Any] or None
        DBC-wide defaults of the message attributes (``BA_DEF_DEF_``), for the
        E2E parameters a protected message does not set itself.

    Attributes
    ----------
    name : str
    frame_id : int
    is_extended : bool
    is_fd : bool
    length : int
        Payload bytes (CAN FD up to 64).
    cycle_time_s : float or None
        ``GenMsgCycleTime`` in s, None when the message has none.
    senders : tuple of str
    signal_names : tuple of str
        In DBC order (E2E signals included).
    e2e : E2ESpec or None
        The E2E protection, None for an unprotected message.

    Raises
    ------
    CodecError
        A multiplexed or container message, a signal that does not fit, or E2E
        attributes that do not fit the profile (one line each).

    Examples
    --------
    >>> m = Matrix("eps").message("ECU_MotorCmd")
    >>> data = m.encode({"InverterEnable": 1, "IdsRef": 1.0, "IqsRef": -2.5,
    ...                  "FieldAngle": 0.0, "FieldSpeed": 4.0}, counter=7)
    >>> m.check(data), m.decode(data)["IqsRef"]
    ((7, True), -2.5)
    """

    __slots__ = (
        "_check",
        "_crc_byte",
        "_decode",
        "_encode",
        "_layouts",
        "_n_data",
        "_source",
        "cycle_time_s",
        "e2e",
        "frame_id",
        "is_extended",
        "is_fd",
        "length",
        "name",
        "senders",
        "signal_names",
        "source",
    )

    def __init__(
        self,
        message: Any,
        source: str = "",
        attribute_defaults: Mapping[str, Any] | None = None,
    ) -> None:
        self.name: str = str(message.name)
        self.source = source or "the database"
        where = self.source
        if message.is_container:
            raise CodecError(f'message "{self.name}" of {where} is a container: not supported')
        if message.is_multiplexed():
            raise CodecError(f'message "{self.name}" of {where} is multiplexed: not supported')
        self.frame_id: int = int(message.frame_id)
        self.is_extended: bool = bool(message.is_extended_frame)
        self.is_fd: bool = bool(message.is_fd)
        self.length: int = int(message.length)
        cycle = message.cycle_time
        self.cycle_time_s: float | None = float(cycle) / 1000.0 if cycle else None
        self.senders: tuple[str, ...] = tuple(message.senders)
        self.signal_names: tuple[str, ...] = tuple(s.name for s in message.signals)
        self._layouts: dict[str, _Layout] = {
            s.name: _build_layout(message, s, where) for s in message.signals
        }
        self.e2e: E2ESpec | None = self._e2e_spec(message, attribute_defaults or {})
        self._crc_byte = -1  # index of the CRC byte in the payload
        if self.e2e is not None:
            lay = self._layouts[self.e2e.crc_signal]
            byte = lay.shift // 8
            self._crc_byte = self.length - 1 - byte if lay.big_endian else byte
        self._n_data = len(self.data_signals())
        self._encode, src_e = self._gen_encode()
        self._decode, src_d = self._gen_decode()
        self._check, src_c = self._gen_check()
        self._source = "\n".join((src_e, src_d, src_c))

    # ------------------------------------------------------------ E2E attributes

    def _e2e_spec(self, message: Any, defaults: Mapping[str, Any]) -> E2ESpec | None:
        attrs = message.dbc.attributes if message.dbc is not None else {}
        if DATA_ID_ATTRIBUTE not in attrs:
            return None
        where = f'message "{self.name}" of {self.source}'

        def attr(key: str) -> str:
            if key in attrs:
                return str(attrs[key].value)
            default = defaults.get(key)
            return _E2E_FALLBACKS[key] if default in (None, "") else str(default)

        data_id = attrs[DATA_ID_ATTRIBUTE].value
        if not isinstance(data_id, int) or not 0 <= data_id <= 255:
            raise CodecError(f"{where} has {DATA_ID_ATTRIBUTE} {data_id!r}; expected 0..255")
        profile = attr(PROFILE_ATTRIBUTE)
        if profile not in _PROFILES:
            raise CodecError(
                f'{where} has {PROFILE_ATTRIBUTE} "{profile}"; expected one of '
                f"{', '.join(_PROFILES)} (the profiles implemented)"
            )
        crc, counter = attr(CRC_SIGNAL_ATTRIBUTE), attr(COUNTER_SIGNAL_ATTRIBUTE)
        if crc == counter:
            raise CodecError(
                f'{where}: {CRC_SIGNAL_ATTRIBUTE} and {COUNTER_SIGNAL_ATTRIBUTE} both name "{crc}"'
            )
        for key, name in ((CRC_SIGNAL_ATTRIBUTE, crc), (COUNTER_SIGNAL_ATTRIBUTE, counter)):
            if name not in self._layouts:
                raise CodecError(
                    f'{where} has an {DATA_ID_ATTRIBUTE} but no signal "{name}" ({key})'
                )
        lay = self._layouts[crc]
        aligned = lay.shift % 8 == 0
        if not (lay.length == 8 and aligned and not lay.signed and not lay.float_bits) or (
            lay.scale,
            lay.offset,
        ) != (1, 0):
            raise CodecError(
                f'E2E CRC signal "{crc}" of {where} is not an unsigned byte-aligned 8-bit '
                f"signal with scale 1 and offset 0"
            )
        lay = self._layouts[counter]
        if lay.signed or lay.float_bits or (lay.scale, lay.offset) != (1, 0):
            raise CodecError(
                f'E2E counter signal "{counter}" of {where} is not an unsigned integer '
                f"signal with scale 1 and offset 0"
            )
        return E2ESpec(
            profile=profile,
            data_id=int(data_id),
            crc_signal=crc,
            counter_signal=counter,
            counter_modulus=1 << lay.length,
        )

    # -------------------------------------------------------------- generation

    def _layout(self, signal: str) -> _Layout:
        """The precomputed layout of ``signal`` (internal to the codec module)."""
        return self._layouts[signal]

    def _errors(self, prefix: str, order: tuple[str, ...]) -> _Errors:
        """An error formatter for generated code that indexes signals by ``order``."""
        modulus = self.e2e.counter_modulus if self.e2e is not None else 0
        return _Errors(
            self.name, tuple(self._layouts[n] for n in order), prefix, modulus, self.source
        )

    def data_signals(self) -> tuple[str, ...]:
        """Signal names without the E2E CRC and counter, DBC order."""
        if self.e2e is None:
            return self.signal_names
        skip = (self.e2e.crc_signal, self.e2e.counter_signal)
        return tuple(n for n in self.signal_names if n not in skip)

    def _pack_lines(
        self,
        values: Mapping[str, str],
        wrap: Iterable[str] = (),
        saturate: bool = False,
    ) -> list[str]:
        """Generated lines that leave the payload integer (E2E applied) in ``raw``.

        ``values``: signal -> source expression of its physical value (every data
        signal); ``wrap``: signals wrapped into [0, 2π); ``saturate``: clip to the
        encodable range. Expects ``counter`` and ``_e`` (an :class:`_Errors` over
        ``tuple(values)``) in scope.
        """
        wrapped = set(wrap)
        order = tuple(values)
        lines: list[str] = []
        terms_le: list[str] = []
        terms_be: list[str] = []
        for i, name in enumerate(order):
            lay = self._layouts[name]
            v = f"v{i}"
            lines.append(f"    {v} = {values[name]}")
            if name in wrapped:
                lines.append(f"    if {v} - {v} != 0:")
                lines.append(f"        raise _e.angle({i}, {v})")
                modulus = 1 << lay.length
                lines.append(f"    r{i} = _round(({v} % _TAU) / {lay.scale!r})")
                lines.append(f"    if r{i} >= {modulus}:")
                lines.append(f"        r{i} = 0")
                raw = f"r{i}"
            else:
                if saturate:
                    clo, chi = lay.encodable_range()
                    lines.append(f"    if {v} < {clo!r}:")
                    lines.append(f"        {v} = {clo!r}")
                    lines.append(f"    elif {v} > {chi!r}:")
                    lines.append(f"        {v} = {chi!r}")
                lines.append(f"    if not {lay.lo!r} <= {v} <= {lay.hi!r}:")
                lines.append(f"        raise _e.value({i}, {v})")
                raw = _raw_of(lay, v)
                if lay.raw_check:
                    lines.append(f"    r{i} = {raw}")
                    lines.append(f"    if not {lay.raw_min} <= r{i} <= {lay.raw_max}:")
                    lines.append(f"        raise _e.raw({i}, {v})")
                    raw = f"r{i}"
                if lay.signed:
                    raw = f"({raw} & {lay.mask:#x})"
            term = f"({raw} << {lay.shift})" if lay.shift else raw
            (terms_be if lay.big_endian else terms_le).append(term)
        if self.e2e is not None:
            top = self.e2e.counter_modulus - 1
            lines.append(f"    if counter.__class__ is not int or not 0 <= counter <= {top}:")
            lines.append("        raise _e.counter(counter)")
            lay = self._layouts[self.e2e.counter_signal]
            term = f"(counter << {lay.shift})" if lay.shift else "counter"
            (terms_be if lay.big_endian else terms_le).append(term)
        else:
            lines.append("    if counter is not None:")
            lines.append("        raise _e.no_counter(counter)")
        parts = list(terms_le)
        if terms_be:  # Motorola signals: built big-endian, then byte-swapped into raw
            be = " | ".join(terms_be)
            parts.append(f'_fb(({be}).to_bytes({self.length}, "big"), "little")')
        lines.append(f"    raw = {' | '.join(parts) if parts else '0'}")
        if self.e2e is not None:
            lines += _crc_lines(self._crc_byte, self.e2e.data_id, self.length, "raw")
            shift = 8 * self._crc_byte
            lines.append(f"    raw |= (c ^ 0xff) << {shift}" if shift else "    raw |= c ^ 0xff")
        return lines

    def _unpack_lines(self) -> list[str]:
        """Generated lines that read ``data`` into ``r`` (and ``b`` for Motorola signals)."""
        lines = [
            f"    if len(data) != {self.length}:",
            f"        raise _e.length(len(data), {self.length})",
            '    r = _fb(data, "little")',
        ]
        if any(lay.big_endian for lay in self._layouts.values()):
            lines.append('    b = _fb(data, "big")')
        return lines

    def _value_expr(self, signal: str) -> str:
        """Source of the physical value of ``signal`` from ``r``/``b``."""
        return _value_of(self._layouts[signal], self.length)

    def _e2e_exprs(self) -> tuple[list[str], str, str]:
        """(lines computing ``c``, counter expression, CRC-ok expression) from ``r``/``b``."""
        if self.e2e is None:
            return [], "None", "None"
        lines = _crc_lines(self._crc_byte, self.e2e.data_id, self.length, "r")
        shift = 8 * self._crc_byte
        crc = f"(r >> {shift})" if shift else "r"
        if self._crc_byte < self.length - 1:
            crc = f"({crc} & 0xff)"
        counter = self._value_expr(self.e2e.counter_signal)
        return lines, counter, f"(c ^ 0xff) == {crc}"

    def _gen_encode(self) -> tuple[Callable[[Mapping[str, Any], int | None], bytes], str]:
        order = self.data_signals()
        values = {n: f"values[{n!r}]" for n in order}
        lines = ["def encode(values, counter):", *self._pack_lines(values)]
        lines.append(f'    return raw.to_bytes({self.length}, "little")')
        src = "\n".join(lines) + "\n"
        fn = _compile(src, "encode", f"<codec {self.name} encode>", {"_e": self._errors("", order)})
        return fn, src

    def _gen_decode(self) -> tuple[Callable[[bytes | bytearray], dict[str, float | int]], str]:
        items = ", ".join(f"{n!r}: {self._value_expr(n)}" for n in self.signal_names)
        lines = ["def decode(data):", *self._unpack_lines(), f"    return {{{items}}}"]
        src = "\n".join(lines) + "\n"
        fn = _compile(src, "decode", f"<codec {self.name} decode>", {"_e": self._errors("", ())})
        return fn, src

    def _gen_check(
        self,
    ) -> tuple[Callable[[bytes | bytearray], tuple[int | None, bool | None]], str]:
        crc_lines, counter, ok = self._e2e_exprs()
        lines = ["def check(data):"]
        if self.e2e is None:
            lines += [
                f"    if len(data) != {self.length}:",
                f"        raise _e.length(len(data), {self.length})",
                "    return None, None",
            ]
        else:
            lines += [*self._unpack_lines(), *crc_lines, f"    return {counter}, {ok}"]
        src = "\n".join(lines) + "\n"
        fn = _compile(src, "check", f"<codec {self.name} check>", {"_e": self._errors("", ())})
        return fn, src

    # -------------------------------------------------------------- public API

    def encode(self, values: Mapping[str, float], counter: int | None = None) -> bytes:
        """Encode physical signal values into the payload, strictly.

        Parameters
        ----------
        values : Mapping[str, float]
            Every signal of the message by DBC name. The E2E CRC and counter
            are filled by the codec: they may be present (e.g. a decoded dict)
            and are then ignored.
        counter : int or None
            E2E alive counter, 0..modulus-1; required for a protected message,
            must be None for an unprotected one.

        Returns
        -------
        bytes
            ``length`` bytes; the CRC computed last for a protected message.

        Raises
        ------
        CodecError
            A missing or unknown signal, a value out of the DBC range (cantools'
            wording), not finite or not a number, a missing, out-of-range or
            forbidden counter.
        """
        try:
            data: bytes = self._encode(values, counter)
        except (KeyError, TypeError, OverflowError) as e:
            raise self._values_error(values, e) from None
        if len(values) != self._n_data and any(n not in self._layouts for n in values):
            raise self._values_error(values, None)
        return data

    def _values_error(self, values: Mapping[str, Any], error: Exception | None) -> CodecError:
        order = self.data_signals()
        missing = [n for n in order if n not in values]
        if missing:
            names = ", ".join(f'"{n}"' for n in missing)
            return CodecError(f'missing signal(s) {names} for message "{self.name}"')
        unknown = [n for n in values if n not in self._layouts]
        if unknown:
            names = ", ".join(f'"{n}"' for n in unknown)
            return CodecError(f'message "{self.name}" has no signal(s) {names}')
        errors = self._errors("", order)
        for i, n in enumerate(order):
            if not isinstance(values[n], (int, float)):
                return errors.value(i, values[n])
        return CodecError(f'cannot encode message "{self.name}": {error}')

    def decode(self, data: bytes | bytearray) -> dict[str, float | int]:
        """Physical values of every signal (E2E included), DBC order.

        Integer-valued signals (integer scale and offset) give ``int``, others
        ``float``. No range check (a receiver judges the values).

        Raises
        ------
        CodecError
            ``data`` does not have exactly ``length`` bytes.
        """
        values: dict[str, float | int] = self._decode(data)
        return values

    def check(self, data: bytes | bytearray) -> tuple[int | None, bool | None]:
        """(counter, CRC ok) of a protected message's payload; (None, None) when unprotected.

        Raises
        ------
        CodecError
            ``data`` does not have exactly ``length`` bytes.
        """
        result: tuple[int | None, bool | None] = self._check(data)
        return result

    def sign(self, data: bytes | bytearray, counter: int | None = None) -> bytes:
        """Set the counter (if given) and recompute the CRC of a protected payload.

        For log editing tools: values edited in place keep a valid E2E
        protection.

        Raises
        ------
        CodecError
            Unprotected message, wrong length or counter out of range.
        """
        if self.e2e is None:
            raise CodecError(f'message "{self.name}" of {self.source} is not E2E protected')
        if len(data) != self.length:
            raise self._errors("", ()).length(len(data), self.length)
        payload = bytearray(data)
        if counter is not None:
            if counter.__class__ is not int or not 0 <= counter < self.e2e.counter_modulus:
                raise self._errors("", ()).counter(counter)
            lay = self._layouts[self.e2e.counter_signal]
            order: Literal["big", "little"] = "big" if lay.big_endian else "little"
            raw = int.from_bytes(payload, order)
            raw = (raw & ~(lay.mask << lay.shift)) | (counter << lay.shift)
            payload = bytearray(raw.to_bytes(self.length, order))
        payload[self._crc_byte] = profile2_crc(bytes(payload), self.e2e.data_id, self._crc_byte)
        return bytes(payload)

    def __repr__(self) -> str:
        ident = f"0x{self.frame_id:08X}" if self.is_extended else f"0x{self.frame_id:03X}"
        return f"MessageCodec({self.name!r}, {ident}, {self.length} bytes)"


# ------------------------------------------------------------------------ Matrix

_EXTENDED = 1 << 31  # lookup key bit of an extended id


def _ident(frame_id: int, extended: bool) -> str:
    return f"0x{frame_id:08X} (extended)" if extended else f"0x{frame_id:03X} (standard)"


class Matrix:
    """Every message of a DBC, compiled: dict-based encode/decode for any matrix.

    Parameters
    ----------
    dbc : str, Path or cantools.database.can.Database
        A bundled matrix name (``"eps"``), a DBC path (loaded strictly) or an
        already loaded database.

    Attributes
    ----------
    db : cantools.database.can.Database
    path : Path or None
        The DBC file, None for a database passed in.
    source : str
        File name for messages (``"eps.dbc"``).
    messages : dict[str, MessageCodec]
        By name, DBC order.
    nodes : tuple of str

    Raises
    ------
    FileNotFoundError
        Neither a bundled name nor a file.
    CodecError
        Not a valid DBC, or a message that cannot be compiled (one line).

    Examples
    --------
    >>> m = Matrix("tractor")
    >>> msg = m.encode("SIL_Request", {"RequestAfterTick": 41, "RequestKind": 1})
    >>> hex(msg.arbitration_id), msg.data.hex()
    ('0x7f3', '2900000001')
    >>> m.decode(msg).signals
    {'RequestAfterTick': 41, 'RequestKind': 1}
    """

    __slots__ = ("_by_key", "db", "messages", "nodes", "path", "source")

    def __init__(self, dbc: str | Path | Any = "eps") -> None:
        if isinstance(dbc, cantools.database.can.Database):
            self.path: Path | None = None
            self.db: Any = dbc
            name = dbc.dbc.attributes.get("DBName") if dbc.dbc is not None else None
            self.source = f'database "{name.value}"' if name is not None else "the database"
        else:
            self.path = _resolve(dbc)
            self.db = load_database(self.path)
            self.source = self.path.name
        defaults: dict[str, Any] = {}
        if self.db.dbc is not None:
            for key, definition in self.db.dbc.attribute_definitions.items():
                defaults[key] = definition.default_value
        self.messages: dict[str, MessageCodec] = {}
        self._by_key: dict[int, MessageCodec] = {}
        for message in self.db.messages:
            codec = MessageCodec(message, self.source, defaults)
            self.messages[codec.name] = codec
            self._by_key[codec.frame_id | (_EXTENDED if codec.is_extended else 0)] = codec
        self.nodes: tuple[str, ...] = tuple(n.name for n in self.db.nodes)

    def lookup(self, msg: can.Message) -> MessageCodec | None:
        """The message codec of a CAN frame's id (and extended flag), None when unknown."""
        key = msg.arbitration_id | _EXTENDED if msg.is_extended_id else msg.arbitration_id
        return self._by_key.get(key)

    def _unknown(self, msg: can.Message) -> CodecError:
        return CodecError(
            f"unknown frame id {_ident(msg.arbitration_id, bool(msg.is_extended_id))}: "
            f"not a message of {self.source}"
        )

    def decode(self, msg: can.Message) -> DecodedMessage:
        """Decode a CAN frame by its id.

        Raises
        ------
        CodecError
            Unknown id, or a payload length other than the DBC's.
        """
        codec = self.lookup(msg)
        if codec is None:
            raise self._unknown(msg)
        data = msg.data
        signals = codec._decode(data)
        counter, crc_ok = codec._check(data)
        return DecodedMessage(codec.name, signals, counter, crc_ok, msg.timestamp)

    def encode(
        self,
        name: str,
        values: Mapping[str, float],
        counter: int | None = None,
        timestamp: float = 0.0,
    ) -> can.Message:
        """Encode message ``name`` (see :meth:`MessageCodec.encode`) into a ``can.Message``."""
        codec = self.message(name)
        return can.Message(
            timestamp=timestamp,
            arbitration_id=codec.frame_id,
            is_extended_id=codec.is_extended,
            is_fd=codec.is_fd,
            dlc=codec.length,
            data=codec.encode(values, counter),
        )

    def message(self, name: str) -> MessageCodec:
        """The compiled message ``name``.

        Raises
        ------
        CodecError
            No such message (the names are listed for a small matrix, the
            closest ones for a large one).
        """
        codec = self.messages.get(name)
        if codec is None:
            names = list(self.messages)
            if len(names) <= 20:
                hint = f"expected one of {sorted(names)}"
            else:
                close = difflib.get_close_matches(name, names, n=3)
                hint = f"closest {close}" if close else f"{len(names)} messages"
            raise CodecError(f"unknown message {name!r} in {self.source}; {hint}")
        return codec

    def cycle_time_s(self, name: str) -> float:
        """Nominal cycle time of message ``name`` (``GenMsgCycleTime``), s.

        Raises
        ------
        CodecError
            Unknown message, or no positive cycle time in the DBC.
        """
        cycle = self.message(name).cycle_time_s
        if cycle is None:
            raise CodecError(f"message {name!r} has no GenMsgCycleTime; expected a value > 0 ms")
        return cycle

    def protected(self, name: str) -> bool:
        """True when message ``name`` is E2E protected (sets ``E2EDataID``)."""
        return self.message(name).e2e is not None

    def data_id(self, name: str) -> int | None:
        """``E2EDataID`` of message ``name``, None when unprotected."""
        e2e = self.message(name).e2e
        return None if e2e is None else e2e.data_id

    def senders(self, name: str) -> tuple[str, ...]:
        """Sending nodes of message ``name``."""
        return self.message(name).senders

    def __repr__(self) -> str:
        return f"Matrix({self.source!r}, {len(self.messages)} messages)"


# ------------------------------------------------------------------------- Codec

_FIELD_TYPES = {"float": float, "int": int, "bool": bool}


def _field_types(spec: FrameSpec) -> dict[str, type]:
    cls = spec.type
    if not (isinstance(cls, type) and is_dataclass(cls)):
        raise CodecError(f'FrameSpec "{spec.message}": {cls!r} is not a dataclass type')
    try:
        hints = get_type_hints(cls)
    except Exception as e:  # unresolvable annotations
        raise CodecError(f"cannot resolve the field types of {cls.__name__}: {e}") from e
    out: dict[str, type] = {}
    for f in fields(cls):
        hint = hints.get(f.name)
        if hint not in (float, int, bool):
            shown = getattr(hint, "__name__", repr(hint))
            raise CodecError(
                f'field "{f.name}" of {cls.__name__} has type {shown}; expected float, int or bool'
            )
        out[f.name] = hint
    return out


def _ctor_lines(var: str, cls_name: str, setters: list[str] | None, exprs: list[str]) -> list[str]:
    """Lines constructing ``var``: positional call, or the slot setters (see _fast_setters)."""
    if setters is None:
        return [f"    {var} = {cls_name}({', '.join(exprs)})"]
    lines = [f"    {var} = _new({cls_name})"]
    lines += [f"    {s}({var}, {x})" for s, x in zip(setters, exprs)]
    return lines


def _fast_setters(cls: type, prefix: str, ns: dict[str, Any]) -> list[str] | None:
    """Slot setters of a plain frozen slotted dataclass, or None to call its ``__init__``.

    A frozen dataclass' ``__init__`` sets each field through
    ``object.__setattr__``; setting the slots through their descriptors does the
    same in about half the time. Only for dataclasses whose ``__init__`` is the
    generated one and that have no ``__post_init__`` (nothing to skip).
    """
    init = cls.__dict__.get("__init__")
    code = getattr(init, "__code__", None)
    if (
        "__slots__" not in cls.__dict__
        or code is None
        or code.co_filename != "<string>"  # written by dataclasses, not by hand
        or hasattr(cls, "__post_init__")
        or any(not f.init for f in fields(cls))
    ):
        return None
    names = []
    for i, f in enumerate(fields(cls)):
        descriptor = cls.__dict__.get(f.name)
        if descriptor is None or not hasattr(descriptor, "__set__"):
            return None
        ns[f"{prefix}{i}"] = descriptor.__set__
        names.append(f"{prefix}{i}")
    return names


@dataclass(frozen=True, slots=True)
class _Typed:
    """One compiled FrameSpec of a Codec."""

    spec: FrameSpec
    codec: MessageCodec
    encode: Callable[..., can.Message]
    decode: Callable[[can.Message], Decoded]
    signal_of: Mapping[str, str]  # field -> signal
    source: str


class Codec:
    """Encode typed frames to ``can.Message`` and back, compiled from the DBC.

    Parameters
    ----------
    dbc : str, Path, Matrix or cantools.database.can.Database
        Bundled matrix name (default ``"eps"``; ``"ebus"``, ``"tractor"``), DBC
        path (loaded strictly), or a :class:`Matrix`/database already loaded.
    frames : iterable of FrameSpec or None
        The mapping of this system: exactly one spec per DBC message. None
        takes :data:`~steer_sil.harness.can.frames.DEFAULT_FRAMES` of the bundled
        matrix (by the DBC's file stem).
    system : str
        System name for error messages (default: the DBC's stem).

    Attributes
    ----------
    matrix : Matrix
    db : cantools.database.can.Database
    path : Path or None

    Raises
    ------
    CodecError
        One line per mismatch between the specs and the DBC: a DBC message no
        spec maps, a spec message missing from the DBC, a mapped signal missing
        from its message, a DBC signal left unmapped, a field without a signal,
        an unsupported field type, a wrapped angle of the wrong scale, an
        extended id (typed frames are 11-bit).
    """

    __slots__ = (
        "_by_id",
        "_by_name",
        "_by_type",
        "_decoders",
        "_encoders",
        "db",
        "matrix",
        "path",
        "system",
    )

    def __init__(
        self,
        dbc: str | Path | Matrix | Any = "eps",
        frames: Iterable[FrameSpec] | None = None,
        *,
        system: str = "",
    ) -> None:
        self.matrix = dbc if isinstance(dbc, Matrix) else Matrix(dbc)
        self.db = self.matrix.db
        self.path = self.matrix.path
        source = self.matrix.source
        stem = self.path.stem if self.path is not None else ""
        if frames is None:
            from steer_sil.harness.can.frames import DEFAULT_FRAMES

            if stem not in DEFAULT_FRAMES:
                raise CodecError(
                    f"no default frames for {source}; expected frames=... or one of the "
                    f"bundled matrices {sorted(DEFAULT_FRAMES)}"
                )
            frames = DEFAULT_FRAMES[stem]
        specs = tuple(frames)
        self.system = system or stem or "<unnamed>"
        by_message: dict[str, FrameSpec] = {}
        by_type: dict[type, FrameSpec] = {}
        for spec in specs:
            if spec.message in by_message:
                raise CodecError(
                    f'message "{spec.message}" is mapped twice by system "{self.system}"'
                )
            if spec.type in by_type:
                raise CodecError(
                    f"frame type {spec.type.__name__} is mapped twice by system "
                    f'"{self.system}" (messages "{by_type[spec.type].message}" and '
                    f'"{spec.message}")'
                )
            by_message[spec.message] = spec
            by_type[spec.type] = spec
        for name in self.matrix.messages:
            if name not in by_message:
                raise CodecError(
                    f'message "{name}" of {source} is not mapped by system "{self.system}"; '
                    f"expected a FrameSpec for every message of the DBC"
                )
        for spec in specs:
            if spec.message not in self.matrix.messages:
                raise CodecError(
                    f'FrameSpec "{spec.message}" ({spec.type.__name__}) of system '
                    f'"{self.system}" names no message of {source}'
                )
        self._by_type: dict[type, _Typed] = {}
        self._by_id: dict[int, _Typed] = {}
        self._by_name: dict[str, _Typed] = {}
        for name, mcodec in self.matrix.messages.items():  # DBC order
            typed = self._compile(by_message[name], mcodec)
            self._by_type[typed.spec.type] = typed
            self._by_id[mcodec.frame_id] = typed
            self._by_name[name] = typed
        self._encoders = {t: e.encode for t, e in self._by_type.items()}
        self._decoders = {i: e.decode for i, e in self._by_id.items()}

    # -------------------------------------------------------------- compilation

    def _check_spec(self, spec: FrameSpec, mcodec: MessageCodec) -> dict[str, type]:
        """Every one-line mismatch between a spec and its message; the field types."""
        source = self.matrix.source
        cls = spec.type
        cname = cls.__name__
        if mcodec.is_extended:
            raise CodecError(
                f'message "{mcodec.name}" has an extended id 0x{mcodec.frame_id:X}; '
                f"expected 11-bit ids only"
            )
        types = _field_types(spec)
        e2e = set() if mcodec.e2e is None else {mcodec.e2e.crc_signal, mcodec.e2e.counter_signal}
        for field, signal in spec.fields.items():
            if field not in types:
                raise CodecError(
                    f'FrameSpec "{spec.message}" maps "{field}", which is not a field of {cname}'
                )
            if signal in e2e:
                raise CodecError(
                    f'FrameSpec "{spec.message}" maps field "{field}" to the E2E signal '
                    f'"{signal}"; the codec fills it'
                )
            if signal not in mcodec.signal_names:
                raise CodecError(
                    f'FrameSpec "{spec.message}" maps field "{field}" of {cname} to signal '
                    f'"{signal}", which is not in message "{mcodec.name}" of {source}'
                )
        for field in types:
            if field not in spec.fields:
                raise CodecError(
                    f'field "{field}" of {cname} has no signal in FrameSpec "{spec.message}"'
                )
        field_of: dict[str, str] = {}
        for field, signal in spec.fields.items():
            if signal in field_of:
                raise CodecError(
                    f'FrameSpec "{spec.message}" maps fields "{field_of[signal]}" and '
                    f'"{field}" to the same signal "{signal}"'
                )
            field_of[signal] = field
        for signal in mcodec.data_signals():
            if signal not in field_of:
                raise CodecError(
                    f'signal "{signal}" of message "{mcodec.name}" in {source} is not mapped '
                    f'by FrameSpec "{spec.message}" ({cname})'
                )
        for field in spec.wrap:
            if field not in spec.fields:
                raise CodecError(
                    f'FrameSpec "{spec.message}" wraps "{field}", which is not one of its fields'
                )
            lay = mcodec._layout(spec.fields[field])
            modulus = 1 << lay.length
            if lay.signed or lay.offset != 0 or lay.float_bits:
                raise CodecError(
                    f'angle signal "{lay.name}" in message "{mcodec.name}" is signed, float or '
                    f"offset; expected an unsigned integer signal with offset 0"
                )
            if not math.isclose(lay.scale * modulus, math.tau, rel_tol=1e-12):
                raise CodecError(
                    f'angle signal "{lay.name}" in message "{mcodec.name}" has scale '
                    f"{lay.scale}; expected 2π/{modulus} = {math.tau / modulus}"
                )
        for field, signal in spec.fields.items():
            lay = mcodec._layout(signal)
            if types[field] is not float and not lay.integer:
                raise CodecError(
                    f'field "{field}" of {cname} is {types[field].__name__} but signal '
                    f'"{signal}" of message "{mcodec.name}" has scale {lay.scale} and offset '
                    f"{lay.offset}; expected integers"
                )
        return types

    def _compile(self, spec: FrameSpec, mcodec: MessageCodec) -> _Typed:
        """The generated encoder and decoder of one spec (checked first)."""
        types = self._check_spec(spec, mcodec)
        cls = spec.type
        cname = cls.__name__
        field_of = {signal: field for field, signal in spec.fields.items()}
        order = mcodec.data_signals()  # every one mapped (checked), DBC order
        wrap = {spec.fields[f] for f in spec.wrap}
        ns: dict[str, Any] = {"_C": cls, "_D": Decoded}
        # encode: attribute reads straight into the payload integer
        ns["_e"] = mcodec._errors(f"{cname}: ", order)
        values = {s: f"frame.{field_of[s]}" for s in order}
        lines = ["def encode(frame, counter=None, timestamp=0.0):"]
        lines += mcodec._pack_lines(values, wrap, spec.saturate)
        lines.append(
            f"    return _Message(timestamp=timestamp, arbitration_id={mcodec.frame_id}, "
            f"is_extended_id=False, is_fd={mcodec.is_fd}, dlc={mcodec.length}, "
            f'data=raw.to_bytes({mcodec.length}, "little"))'
        )
        src_e = "\n".join(lines) + "\n"
        encode = _compile(src_e, "encode", f"<codec {cname} encode>", ns)
        # decode: payload integer straight into the dataclass and Decoded
        ns = {"_C": cls, "_D": Decoded, "_e": mcodec._errors("", ())}
        exprs = []
        for f in fields(cls):
            signal = spec.fields[f.name]
            x = mcodec._value_expr(signal)
            lay = mcodec._layout(signal)
            if types[f.name] is bool:
                x = f"{x} != 0"
            elif types[f.name] is float and lay.integer:
                x = f"float({x})"
            exprs.append(x)
        crc_lines, counter, ok = mcodec._e2e_exprs()
        lines = ["def decode(msg):", "    data = msg.data", *mcodec._unpack_lines(), *crc_lines]
        lines += _ctor_lines("f", "_C", _fast_setters(cls, "_s", ns), exprs)
        lines += _ctor_lines(
            "o",
            "_D",
            _fast_setters(Decoded, "_d", ns),
            ["f", repr(mcodec.name), counter, ok, "msg.timestamp"],
        )
        lines.append("    return o")
        src_d = "\n".join(lines) + "\n"
        decode = _compile(src_d, "decode", f"<codec {cname} decode>", ns)
        return _Typed(
            spec, mcodec, encode, decode, MappingProxyType(dict(spec.fields)), src_e + src_d
        )

    # ------------------------------------------------------------------ encode

    def encode(
        self, frame: object, counter: int | None = None, timestamp: float = 0.0
    ) -> can.Message:
        """Encode a typed frame into a CAN message.

        Parameters
        ----------
        frame : object
            An instance of a frame dataclass of this codec's specs.
        counter : int or None
            E2E alive counter 0..15 (0..modulus-1); required for protected
            messages, must be None for unprotected ones.
        timestamp : float
            Timestamp stored in the message, s.

        Returns
        -------
        can.Message
            11-bit id, ``dlc`` from the DBC; for protected messages the P02 CRC
            (see the module docstring).

        Raises
        ------
        CodecError
            A value out of the DBC range (cantools' wording, prefixed with the
            frame class name), not finite, a missing/forbidden/out-of-range
            counter (also a ``ValueError``), or a frame type that this codec's
            DBC does not carry.

        Notes
        -----
        Wrapped angle fields (``rotor_angle_rad``, ``field_angle_rad``) are
        wrapped into [0, 2π) and quantised here; fields of a ``saturate`` spec
        are clipped to the DBC range.
        """
        try:
            encode = self._encoders[frame.__class__]
        except KeyError:
            raise self._not_here(type(frame)) from None
        try:
            msg: can.Message = encode(frame, counter, timestamp)
        except (TypeError, OverflowError) as e:
            raise self._type_error(frame, e) from None
        return msg

    def _type_error(self, frame: Any, error: Exception) -> CodecError:
        typed = self._by_type[type(frame)]
        for field, signal in typed.signal_of.items():
            value = getattr(frame, field)
            if not isinstance(value, (int, float)):
                return CodecError(
                    f'{type(frame).__name__}: expected a number for signal "{signal}" in '
                    f'message "{typed.codec.name}", but got {value!r}.'
                )
        return CodecError(f"{type(frame).__name__}: {error}")

    # ------------------------------------------------------------------ decode

    def decode(self, msg: can.Message) -> Decoded:
        """Decode a CAN message into its typed frame.

        Parameters
        ----------
        msg : can.Message
            A received CAN message with a standard id.

        Returns
        -------
        Decoded
            The frame, DBC name, E2E counter and CRC result (None for
            unprotected messages) and the message timestamp. A bad CRC still
            yields the values, with ``crc_ok=False``.

        Raises
        ------
        CodecError
            Unknown id (an extended id is never known), or a payload length
            different from the DBC.
        """
        decode = self._decoders.get(msg.arbitration_id)
        if decode is None or msg.is_extended_id:
            raise self.matrix._unknown(msg)
        return decode(msg)

    def decode_signals(self, msg: can.Message) -> dict[str, float]:
        """Physical values of all signals of ``msg`` by DBC signal name, as floats (for CSV).

        Raises
        ------
        CodecError
            Unknown id, or a payload length different from the DBC.
        """
        codec = None if msg.is_extended_id else self.matrix.lookup(msg)
        if codec is None:
            raise self.matrix._unknown(msg)
        return {k: float(v) for k, v in codec._decode(msg.data).items()}

    # ----------------------------------------------------------------- helpers

    @property
    def message_names(self) -> tuple[str, ...]:
        """DBC names of the messages this codec can encode and decode (DBC order)."""
        return tuple(self._by_name)

    @property
    def frame_ids(self) -> dict[str, int]:
        """Arbitration id by DBC message name."""
        return {name: t.codec.frame_id for name, t in self._by_name.items()}

    def frame_id(self, name: str) -> int:
        """Arbitration id of DBC message ``name``."""
        return self.matrix.message(name).frame_id

    def name_of_id(self, frame_id: int) -> str | None:
        """DBC message name of an (11-bit) arbitration id, None when not in the matrix."""
        typed = self._by_id.get(frame_id)
        return None if typed is None else typed.codec.name

    def signal_names(self, name: str) -> tuple[str, ...]:
        """Signal names of message ``name`` in DBC order (CRC and Counter included)."""
        return self.matrix.message(name).signal_names

    def message_name(self, frame_type: type[Any]) -> str:
        """DBC message name of a frame dataclass type."""
        typed = self._by_type.get(frame_type)
        if typed is None:
            raise self._not_here(frame_type)
        return typed.codec.name

    @property
    def frame_types(self) -> tuple[type[Any], ...]:
        """Frame dataclass types of this codec's DBC, in DBC order."""
        return tuple(t.spec.type for t in self._by_name.values())

    def range(self, message: str, field: str) -> tuple[float, float]:
        """DBC range (minimum, maximum) of the signal that ``field`` of ``message`` maps to.

        In field units (the signal's). A bound the DBC leaves out is the raw
        range's. The limits a ``saturate`` spec clips to (further clipped to what
        the raw range carries).

        Raises
        ------
        CodecError
            Unknown message or field.
        """
        self.matrix.message(message)  # the unknown-message error
        typed = self._by_name[message]
        signal = typed.signal_of.get(field)
        if signal is None:
            raise CodecError(
                f'message "{message}" has no field {field!r}; expected one of '
                f"{list(typed.signal_of)}"
            )
        return typed.codec._layout(signal).physical_range()

    def _not_here(self, frame_type: type[Any]) -> CodecError:
        """The error for encoding a frame type that this codec's DBC does not carry."""
        expected = ", ".join(t.__name__ for t in self.frame_types)
        message = _known_message_of(frame_type)
        if message is None:
            return CodecError(
                f"{frame_type.__name__} is not a frame dataclass of the codec; "
                f"expected one of {expected}"
            )
        return CodecError(
            f'frame type {frame_type.__name__} (message "{message}") is not in '
            f"{self.matrix.source}; expected one of {expected}"
        )

    def cycle_time_s(self, name: str) -> float:
        """Nominal cycle time of message ``name`` (``GenMsgCycleTime``), s.

        Raises
        ------
        CodecError
            Unknown message, or no positive cycle time in the DBC.
        """
        return self.matrix.cycle_time_s(name)

    def protected(self, name: str) -> bool:
        """True when message ``name`` is E2E protected (sets ``E2EDataID``)."""
        return self.matrix.protected(name)

    def data_id(self, name: str) -> int | None:
        """``E2EDataID`` of message ``name``, None when unprotected."""
        return self.matrix.data_id(name)

    def counter_modulus(self, name: str) -> int:
        """Alive-counter modulus of message ``name`` (16 for a 4-bit counter), 0 if unprotected."""
        e2e = self.matrix.message(name).e2e
        return 0 if e2e is None else e2e.counter_modulus

    def senders(self, name: str) -> tuple[str, ...]:
        """Sending nodes of message ``name``."""
        return self.matrix.senders(name)

    def __repr__(self) -> str:
        return f"Codec({self.matrix.source!r}, system={self.system!r})"


def _known_message_of(frame_type: type[Any]) -> str | None:
    """The message a frame type maps to in any bundled system's table."""
    from steer_sil.harness.can.frames import DEFAULT_FRAMES

    for specs in DEFAULT_FRAMES.values():
        for spec in specs:
            if spec.type is frame_type:
                return spec.message
    return None

"""The typed codec: frame dataclasses to ``can.Message`` and back, compiled from the DBC.

One generated encoder and decoder per :class:`~steer_sil.harness.can.frames.FrameSpec`
(frame dataclass ↔ DBC message), straight from the dataclass attributes to the
payload integer and back, without an intermediate dict, on top of the compiled
messages of a :class:`~steer_sil.harness.can.matrix.Matrix`
(:class:`~steer_sil.harness.can.message.MessageCodec`: the spirit of cantools'
``generate_c_source``). A system's frames and their specs live with the system
(e.g. :mod:`steer_sil.harness.systems.eps.frames`).

Strictness follows cantools' ``strict=True``: every signal must be given and be
within its DBC minimum/maximum (a missing bound means no limit beyond the raw
range; the same 1e-6-step tolerance as cantools), values must be finite, and a
payload must have exactly the DBC length. Value tables (choices) are ignored:
values are numbers. E2E protection (profile P02, from the DBC attributes:
:mod:`steer_sil.harness.can.database`, :mod:`steer_sil.harness.can.e2e`) is
checked on decode and signed on encode.

Timing
------
``steer-sil bench`` measures, in one run, the typed round trip (dataclass →
``can.Message`` → :class:`Decoded`, CRC included) against cantools'
``Message.encode`` + ``Message.decode`` of the same frames, which builds neither
the ``can.Message`` nor the CRC. For ``ECU_MotorCmd`` and ``AS_Status`` (8 bytes,
E2E; CPython 3.11, cantools 45.1, python-can 4.6, a shared 2-core machine, the
two measured alternately) the compiled round trip is 4.2-5.3 times as fast, 4.7
times in the median of the bench figure (the slower frame's). What
the generated source leaves to the interpreter is little besides the attribute
reads, range comparisons and shifts themselves:

* every shift, mask, scale and bound is a literal; a scaled value is rounded by
  its quotient's ``__round__`` (what ``round()`` calls, without the lookup);
* the E2E CRC is a xor of independent lookups in position tables, one per two
  payload bytes (:mod:`steer_sil.harness.can.e2e`);
* the ``can.Message`` is built slot by slot rather than through its keyword
  constructor (checked against the installed python-can:
  :mod:`steer_sil.harness.can.generate`);
* a decoded signal of up to 12 bits is one lookup in a table of its values;
* the frame dataclass and :class:`Decoded`, both frozen, are filled as
  instances of a plain twin class with the same slots whose ``__class__`` is
  then set (:func:`_twin`), instead of a ``object.__setattr__`` call per field.

A constructed codec costs about 15 ms (the generated source is compiled once);
the first codec of a process also builds the CRC and value tables it needs
(some 7 ms per CRC table), which later codecs share.

Examples
--------
>>> from steer_sil.harness.can.sil import SIL_FRAMES
>>> from steer_sil.harness.systems.eps.frames import EPS_FRAMES, TasTorque
>>> codec = Codec("eps", EPS_FRAMES + SIL_FRAMES)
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

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, get_type_hints

import can

from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.diag import DIAG_FRAMES
from steer_sil.harness.can.frames import FrameSpec, message_of_type
from steer_sil.harness.can.generate import _compile, _message_lines
from steer_sil.harness.can.matrix import Matrix
from steer_sil.harness.can.message import MessageCodec

__all__ = ["Codec", "Decoded"]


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


def _ctor_lines(
    var: str, cls_name: str, cls: type, ns: dict[str, Any], exprs: list[str]
) -> list[str]:
    """Lines constructing ``var``, an instance of ``cls`` (``cls_name`` in ``ns``).

    Through its twin when it has one (:func:`_twin`), else by a positional call.
    """
    twin = _twin(cls)
    if twin is None:
        return [f"    {var} = {cls_name}({', '.join(exprs)})"]
    ns[f"{cls_name}_twin"] = twin
    lines = [f"    {var} = {cls_name}_twin()"]
    lines += [f"    {var}.{f.name} = {x}" for f, x in zip(fields(cls), exprs)]
    return [*lines, f"    {var}.__class__ = {cls_name}"]


def _twin(cls: type) -> type | None:
    """A plain class with the slots of the slotted dataclass ``cls``, or None.

    A frozen dataclass' ``__init__`` sets each field through
    ``object.__setattr__``: a call per field. The generated decoder fills an
    instance of the twin by plain attribute stores instead and then assigns
    its ``__class__`` (Python allows it between classes of the same slots):
    the object is a ``cls`` like any other, in half the time of the descriptors'
    ``__set__`` and under a third of that of ``__init__``. Only for a
    dataclass whose ``__init__`` is the generated one, with no
    ``__post_init__``, no base but ``object`` and a slot per field (nothing
    else for ``__init__`` to do); the assignment is tried once here.
    """
    init = cls.__dict__.get("__init__")
    code = getattr(init, "__code__", None)
    slots = cls.__dict__.get("__slots__")
    names = [f.name for f in fields(cls)]
    if (
        not isinstance(slots, tuple)
        or cls.__bases__ != (object,)
        or code is None
        or code.co_filename != "<string>"  # written by dataclasses, not by hand
        or hasattr(cls, "__post_init__")
        or any(not f.init for f in fields(cls))
        or sorted(set(slots) - {"__weakref__"}) != sorted(names)
    ):
        return None
    twin = type(f"_{cls.__name__}Twin", (), {"__slots__": slots, "__module__": __name__})
    probe: Any = twin()
    values = {n: object() for n in names}
    try:
        for n, v in values.items():
            setattr(probe, n, v)
        probe.__class__ = cls
    except (TypeError, AttributeError):
        return None
    if type(probe) is not cls or any(getattr(probe, n) is not v for n, v in values.items()):
        return None
    return twin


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
        Bundled matrix name (``"eps"``, ``"ebus"``, ``"tractor"``), DBC path
        (loaded strictly), or a :class:`Matrix`/database already loaded.
    frames : iterable of FrameSpec
        The mapping of this system: exactly one spec per DBC message (a system's
        codec, its frames and the ``SIL_*`` frames, is
        :func:`steer_sil.harness.systems.codec_for`).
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
        dbc: str | Path | Matrix | Any,
        frames: Iterable[FrameSpec],
        *,
        system: str = "",
    ) -> None:
        self.matrix = dbc if isinstance(dbc, Matrix) else Matrix(dbc)
        self.db = self.matrix.db
        self.path = self.matrix.path
        source = self.matrix.source
        stem = self.path.stem if self.path is not None else ""
        specs = tuple(frames)
        mapped = {s.message for s in specs}
        # the diagnostic frames of a matrix that has them need no mapping by the system
        specs += tuple(s for s in DIAG_FRAMES
                       if s.message in self.matrix.messages and s.message not in mapped)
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
        lines += _message_lines(mcodec.frame_id, mcodec.is_fd, mcodec.length, "raw")
        src_e = "\n".join(lines) + "\n"
        encode = _compile(src_e, "encode", f"<codec {cname} encode>", ns)
        # decode: payload integer straight into the dataclass and Decoded
        ns = {"_C": cls, "_D": Decoded, "_e": mcodec._errors("", ())}
        exprs = []
        for f in fields(cls):
            signal = spec.fields[f.name]
            convert = "{}"
            if types[f.name] is bool:
                convert = "{} != 0"
            elif types[f.name] is float and mcodec._layout(signal).integer:
                convert = "float({})"
            exprs.append(mcodec._value_expr(signal, convert))
        crc_lines, counter, ok = mcodec._e2e_exprs()
        lines = ["def decode(msg):", "    data = msg.data", *mcodec._unpack_lines(), *crc_lines]
        lines += _ctor_lines("f", "_C", cls, ns, exprs)
        lines += _ctor_lines(
            "o", "_D", Decoded, ns, ["f", repr(mcodec.name), counter, ok, "msg.timestamp"]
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
        message = message_of_type(frame_type)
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

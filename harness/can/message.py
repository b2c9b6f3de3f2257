"""One DBC message compiled into generated encode, decode, E2E check and sign functions."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any, Literal

from steer_sil.harness.can.database import (
    _E2E_FALLBACKS,
    _PROFILES,
    COUNTER_SIGNAL_ATTRIBUTE,
    CRC_SIGNAL_ATTRIBUTE,
    DATA_ID_ATTRIBUTE,
    PROFILE_ATTRIBUTE,
    CodecError,
    E2ESpec,
)
from steer_sil.harness.can.e2e import profile2_crc
from steer_sil.harness.can.generate import (
    _build_layout,
    _check_lines,
    _compile,
    _Errors,
    _Layout,
    _raw_of,
    _sign_lines,
    _value_of,
)

__all__ = ["MessageCodec"]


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
                lines.append(f"    r{i} = (({v} % _TAU) / {lay.scale!r}).__round__()")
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
            lines += _sign_lines(self._crc_byte, self.e2e.data_id, self.length, "raw")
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

    def _value_expr(self, signal: str, convert: str = "{}") -> str:
        """Source of the physical value of ``signal`` from ``r``/``b``, through ``convert``."""
        return _value_of(self._layouts[signal], self.length, convert)

    def _e2e_exprs(self) -> tuple[list[str], str, str]:
        """(lines before the CRC check, counter expression, CRC-ok expression) from ``r``/``b``."""
        if self.e2e is None:
            return [], "None", "None"
        lines, ok = _check_lines(self._crc_byte, self.e2e.data_id, self.length, "r")
        return lines, self._value_expr(self.e2e.counter_signal), ok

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

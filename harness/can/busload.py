"""Bus load of a CAN schedule computed from the DBC (no I/O, no printing).

Frame lengths follow the worst-case bit-stuffing bound of classic CAN from
R. I. Davis, A. Burns, R. J. Bril, J. J. Lukkien, "Controller Area Network (CAN)
schedulability analysis: Refuted, revisited and revised", Real-Time Systems
35(3), 239-272, 2007, eq. (1)::

    C = (g + 8 s + 13 + floor((g + 8 s - 1) / 4)) * tau_bit

with ``s`` data bytes and ``g`` = 34 (11-bit id) or 54 (29-bit id) bits subject
to stuffing (SOF, arbitration, control, data, CRC). The 13 unstuffed bits are
the CRC delimiter (1), ACK slot and delimiter (2), end of frame (7) **and the
3-bit interframe space**, so the figures here *include* the interframe space
and nothing is added on top: 8-byte standard frame 111 bits without stuffing,
135 bits worst case.

CAN FD frames (ISO 11898-1:2015) have ``g`` = 22 (11-bit id) or 41 (29-bit id)
bits before the data subject to dynamic stuffing, then the stuff count (4 bits)
and a CRC of 17 (up to 16 data bytes) or 21 bits with one fixed stuff bit before
the stuff count and after every fourth bit, then the same 13 bits::

    C = (g + 8 s + 4 + c + ceil((4 + c) / 4) + 13 + floor((g + 8 s - 1) / 4)) * tau_bit

(:func:`fd_frame_bits`; 12-byte standard frame 158 bits without dynamic
stuffing, 187 worst case). With a bit-rate switch (BRS) the bits from ESI to
the CRC delimiter are sent at the data bitrate, the arbitration bits (SOF to
BRS: 17 standard, 36 extended, and their worst-case stuff bits, 4 or 8) and the
last 12 (ACK, EOF, interframe space) at the nominal one
(:func:`fd_frame_phase_bits`); the frame takes nominal bits / nominal bitrate +
data bits / data bitrate.

Which frames are CAN FD, and which switch, is read from the DBC as Vector tools
write it: a message is CAN FD when its ``VFrameFormat`` is ``StandardCAN_FD`` or
``ExtendedCAN_FD``; a longer message than 8 bytes that is not is sent as CAN FD
too (no classic frame carries it; counted, and named in a note), in the
smallest CAN FD length that holds it. A CAN FD frame switches when its
``CANFD_BRS`` (message value or the DBC default) is 1, or, in a DBC without that
attribute, when a data bitrate is given. The nominal bitrate is the DBC's
``Baudrate`` or the caller's; the data bitrate the DBC's ``BaudrateCANFD`` or
the caller's. Without a data bitrate every CAN FD frame is counted at the
nominal bitrate all through, an upper bound (said in a note when a frame would
switch).

Load of a frame = frame time / cycle time; the total is the sum over the
periodic frames. A message without a cycle time (``GenMsgCycleTime`` 0 or
absent), whatever its ``GenMsgSendType`` (event, spontaneous, on request), has
no schedule to load the bus with: it is listed in :attr:`BusLoadReport.sporadic`
and left out of the total (the lockstep ``SIL_Request``, sent only when frames
are missing or the ECU waits). The lockstep markers ``SIL_Tick`` and ``SIL_Ack``
are listed with their lengths in :attr:`BusLoadReport.lockstep` and left out
too: a realtime run, the one that loads a bus in real time, does not send them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["FD_LENGTHS", "LOCKSTEP_MARKERS", "BusLoadError", "BusLoadReport", "FrameLoad",
           "bus_load", "fd_frame_bits", "fd_frame_phase_bits", "frame_bits"]

LOCKSTEP_MARKERS = ("SIL_Tick", "SIL_Ack")
"""The harness's lockstep frames: absent from a realtime bus, left out of the total."""
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
"""The data lengths a CAN FD frame can have, bytes."""

BAUDRATE_ATTRIBUTE = "Baudrate"
DATA_BAUDRATE_ATTRIBUTE = "BaudrateCANFD"  # the data-phase bitrate of a CAN FD bus
BRS_ATTRIBUTE = "CANFD_BRS"  # per message: 1 = bit-rate switch
_FD_ARBITRATION_BITS = {False: 17, True: 36}  # SOF .. BRS, sent at the nominal bitrate
_TAIL_BITS = 12  # ACK slot and delimiter, EOF, interframe space: nominal bitrate


class BusLoadError(ValueError):
    """The schedule cannot be evaluated (no cycle time, no bitrate, bad frame)."""


def frame_bits(dlc: int, extended: bool = False, worst_case_stuffing: bool = True) -> int:
    """Length of one classic CAN data frame on the wire, bits, incl. 3-bit interframe space.

    Parameters
    ----------
    dlc : int
        Number of data bytes, 0..8.
    extended : bool
        29-bit identifier (extended format) instead of 11-bit.
    worst_case_stuffing : bool
        Add the worst-case number of stuff bits, floor((g + 8 n - 1) / 4).

    Returns
    -------
    int
        Bits: 47 + 8 n (+ floor((34 + 8 n - 1) / 4)) standard,
        67 + 8 n (+ floor((54 + 8 n - 1) / 4)) extended (Davis et al. 2007).

    Raises
    ------
    ValueError
        ``dlc`` outside 0..8.

    Examples
    --------
    >>> frame_bits(8), frame_bits(8, worst_case_stuffing=False), frame_bits(8, extended=True)
    (135, 111, 160)
    >>> frame_bits(0)
    55
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"expected a classic CAN dlc 0..8 bytes, got {dlc}")
    g = 54 if extended else 34
    stuffable = g + 8 * dlc
    bits = stuffable + 13
    if worst_case_stuffing:
        bits += (stuffable - 1) // 4
    return bits


def fd_frame_bits(length: int, extended: bool = False, worst_case_stuffing: bool = True) -> int:
    """Length of one CAN FD data frame on the wire at one bit rate, bits, incl. 3-bit IFS.

    Parameters
    ----------
    length : int
        Number of data bytes, one of :data:`FD_LENGTHS`.
    extended : bool
        29-bit identifier (extended format) instead of 11-bit.
    worst_case_stuffing : bool
        Add the worst-case number of dynamic stuff bits, floor((g + 8 n - 1) / 4)
        (the fixed stuff bits of the CRC field are always counted).

    Returns
    -------
    int
        Bits (see the module docstring).

    Raises
    ------
    ValueError
        ``length`` not a CAN FD data length.

    Examples
    --------
    >>> fd_frame_bits(12), fd_frame_bits(12, worst_case_stuffing=False)
    (187, 158)
    >>> fd_frame_bits(64, extended=True) > fd_frame_bits(64)
    True
    """
    if length not in FD_LENGTHS:
        raise ValueError(f"expected a CAN FD data length {FD_LENGTHS}, got {length}")
    g = 41 if extended else 22
    crc = 17 if length <= 16 else 21
    stuffable = g + 8 * length
    bits = stuffable + 4 + crc + -(-(4 + crc) // 4) + 13
    if worst_case_stuffing:
        bits += (stuffable - 1) // 4
    return bits


def fd_frame_phase_bits(length: int, extended: bool = False,
                        worst_case_stuffing: bool = True) -> tuple[int, int]:
    """Bits of a CAN FD frame with bit-rate switch: (at the nominal, at the data bitrate).

    The arbitration phase (SOF to BRS, with its worst-case stuff bits) and the
    last 12 bits (ACK, EOF, interframe space) are sent at the nominal bitrate,
    ESI to the CRC delimiter at the data bitrate; the two add up to
    :func:`fd_frame_bits`.

    Examples
    --------
    >>> fd_frame_phase_bits(12), fd_frame_bits(12)
    ((33, 154), 187)
    >>> fd_frame_phase_bits(64, extended=True)
    (56, 680)
    """
    total = fd_frame_bits(length, extended=extended, worst_case_stuffing=worst_case_stuffing)
    arbitration = _FD_ARBITRATION_BITS[bool(extended)]
    if worst_case_stuffing:
        arbitration += (arbitration - 1) // 4
    nominal = arbitration + _TAIL_BITS
    return nominal, total - nominal


@dataclass(frozen=True, slots=True)
class FrameLoad:
    """Load contribution of one periodic frame.

    Attributes
    ----------
    name : str
        DBC message name.
    frame_id : int
        Arbitration id.
    extended : bool
        29-bit id.
    dlc : int
        Data bytes on the wire (a CAN FD length: the message's, or the smallest
        CAN FD length that holds it).
    cycle_ms : float
        Cycle time, ms.
    bits : int
        Worst-case frame length incl. stuffing and interframe space, bits.
    load : float
        Fraction of the bus time, 0..1.
    fd : bool
        Sent as a CAN FD frame.
    data_bits : int
        Of ``bits``, those sent at the data bitrate (bit-rate switch); 0 when the
        whole frame is at the nominal bitrate.
    """

    name: str
    frame_id: int
    extended: bool
    dlc: int
    cycle_ms: float
    bits: int
    load: float
    fd: bool = False
    data_bits: int = 0

    @property
    def kind(self) -> str:
        """``"CAN"``, ``"FD"`` (CAN FD at the nominal bitrate) or ``"FD+BRS"``."""
        return "FD+BRS" if self.data_bits else "FD" if self.fd else "CAN"


@dataclass(frozen=True, slots=True)
class BusLoadReport:
    """Bus load of a schedule.

    Attributes
    ----------
    bitrate : int
        Nominal bitrate used, bit/s.
    frames : tuple of FrameLoad
        Per frame, in DBC order.
    total : float
        Sum of the frame loads, fraction 0..1 (may exceed 1 for an infeasible schedule).
    sporadic : tuple of str
        Messages without a cycle time (event, spontaneous, on request: not in the
        total), DBC order.
    lockstep : tuple of FrameLoad
        The lockstep markers (:data:`LOCKSTEP_MARKERS`): sent only in lockstep,
        where simulated time does not pass on the bus, so not in the total.
    data_bitrate : int or None
        Data bitrate of the CAN FD frames with bit-rate switch, bit/s (None: none
        given, every frame at the nominal bitrate).
    messages : int
        Messages of the DBC.
    notes : tuple of str
        How CAN FD frames were counted where the DBC leaves it open.
    """

    bitrate: int
    frames: tuple[FrameLoad, ...]
    total: float
    sporadic: tuple[str, ...] = ()
    lockstep: tuple[FrameLoad, ...] = ()
    data_bitrate: int | None = None
    messages: int = 0
    notes: tuple[str, ...] = ()

    @property
    def bits_per_second(self) -> float:
        """Offered load at the nominal bitrate, bit/s (nominal-bit equivalents)."""
        return self.total * self.bitrate


def _attribute(owner: Any, definitions: Any, name: str) -> Any:
    """An attribute's value (an ENUM as its choice) on ``owner``, else its DBC default."""
    attrs = getattr(owner, "attributes", None) or {}
    definition = definitions.get(name) if definitions is not None else None
    if name in attrs:
        value = attrs[name].value
        if definition is not None and definition.type_name == "ENUM" and isinstance(value, int):
            choices = definition.choices or []
            return choices[value] if 0 <= value < len(choices) else value
        return value
    return definition.default_value if definition is not None else None


def _switches(message: Any, definitions: Any) -> bool | None:
    """``CANFD_BRS`` of a message (its value, else the DBC default); None: not declared."""
    if definitions is None or BRS_ATTRIBUTE not in definitions:
        return None
    return str(_attribute(getattr(message, "dbc", None), definitions, BRS_ATTRIBUTE)).strip() == "1"


def _bitrate(value: Any, what: str) -> int:
    try:
        rate = int(float(value))
    except (TypeError, ValueError):
        raise BusLoadError(f"expected {what} as a number of bit/s, got {value!r}") from None
    if rate <= 0:
        raise BusLoadError(f"expected {what} > 0 bit/s, got {rate}")
    return rate


def _count(n: int, what: str) -> str:
    """``"3 messages"``, ``"1 message"``."""
    return f"{n} {what}" if n != 1 else f"1 {what[:-1]}"


def _names(names: list[str], shown: int = 5) -> str:
    head = ", ".join(names[:shown])
    return head + (f" and {len(names) - shown} more" if len(names) > shown else "")


def bus_load(db: Any, bitrate: int | None = None, data_bitrate: int | None = None) -> BusLoadReport:
    """Worst-case bus load of all periodic frames of a CAN database.

    Parameters
    ----------
    db : cantools.database.can.Database
        The loaded matrix. Messages without a cycle time (``GenMsgCycleTime`` 0 or
        absent) are listed as sporadic, not summed; CAN FD frames as the module
        docstring says.
    bitrate : int or None
        Nominal bitrate, bit/s; None takes the DBC attribute ``Baudrate``.
    data_bitrate : int or None
        Data bitrate of CAN FD frames with bit-rate switch, bit/s; None takes the
        DBC attribute ``BaudrateCANFD``, and without it every frame is counted at
        the nominal bitrate.

    Returns
    -------
    BusLoadReport

    Raises
    ------
    BusLoadError
        No bitrate or one <= 0, a message longer than 64 bytes.
    """
    dbc = getattr(db, "dbc", None)
    attrs = dbc.attributes if dbc is not None else {}
    definitions = dbc.attribute_definitions if dbc is not None else None
    if bitrate is None:
        if BAUDRATE_ATTRIBUTE not in attrs:
            raise BusLoadError(
                f"no bitrate: the DBC has no {BAUDRATE_ATTRIBUTE!r} attribute; expected "
                f'BA_ "{BAUDRATE_ATTRIBUTE}" <bit/s> or an explicit bitrate'
            )
        bitrate = _bitrate(attrs[BAUDRATE_ATTRIBUTE].value, f"the DBC's {BAUDRATE_ATTRIBUTE}")
    else:
        bitrate = _bitrate(bitrate, "a bitrate")
    if data_bitrate is None and DATA_BAUDRATE_ATTRIBUTE in attrs:
        data_bitrate = _bitrate(attrs[DATA_BAUDRATE_ATTRIBUTE].value,
                                f"the DBC's {DATA_BAUDRATE_ATTRIBUTE}")
    elif data_bitrate is not None:
        data_bitrate = _bitrate(data_bitrate, "a data bitrate")
    frames: list[FrameLoad] = []
    sporadic: list[str] = []
    lockstep: list[FrameLoad] = []
    unmarked: list[str] = []  # longer than 8 bytes, not marked CAN FD
    padded: list[str] = []  # not a CAN FD length: sent in the next one
    at_nominal: list[str] = []  # would switch, no data bitrate
    messages = list(db.messages)
    for message in messages:
        name = str(message.name)
        length = int(message.length)
        fd = bool(message.is_fd) or length > 8
        if length > FD_LENGTHS[-1]:
            raise BusLoadError(
                f'message "{name}" is {length} bytes; expected at most {FD_LENGTHS[-1]} '
                f"(CAN FD), 8 for classic CAN"
            )
        cycle = message.cycle_time
        if not cycle or cycle <= 0:
            sporadic.append(name)
            continue
        extended = bool(message.is_extended_frame)
        data_bits = 0
        if fd:
            wire = min(n for n in FD_LENGTHS if n >= length)
            if length > 8 and not message.is_fd and name not in LOCKSTEP_MARKERS:
                unmarked.append(name)
            if wire != length:
                padded.append(name)
            bits = fd_frame_bits(wire, extended=extended)
            seconds = bits / bitrate
            switch = _switches(message, definitions)
            if switch is not False and data_bitrate is not None:
                data_bits = fd_frame_phase_bits(wire, extended=extended)[1]
                seconds = (bits - data_bits) / bitrate + data_bits / data_bitrate
            elif switch is not False and name not in LOCKSTEP_MARKERS:
                at_nominal.append(name)
        else:
            wire = length
            bits = frame_bits(length, extended=extended)
            seconds = bits / bitrate
        (lockstep if name in LOCKSTEP_MARKERS else frames).append(
            FrameLoad(
                name=name,
                frame_id=int(message.frame_id),
                extended=extended,
                dlc=wire,
                cycle_ms=float(cycle),
                bits=bits,
                load=seconds / (float(cycle) / 1000.0),
                fd=fd,
                data_bits=data_bits,
            )
        )
    notes = []
    if unmarked:
        notes.append(
            f"{_count(len(unmarked), 'messages')} longer than 8 bytes without VFrameFormat "
            f"CAN FD counted as CAN FD frames: {_names(unmarked)}"
        )
    if padded:
        notes.append(
            f"{_count(len(padded), 'messages')} of a length no CAN FD frame has counted in the "
            f"next CAN FD length: {_names(padded)}"
        )
    if at_nominal:
        notes.append(
            f"{_count(len(at_nominal), 'CAN FD frames')} counted at the nominal bitrate all "
            f"through, an upper bound: no data bitrate for a bit-rate switch (expected "
            f'BA_ "{DATA_BAUDRATE_ATTRIBUTE}" <bit/s> or an explicit one)'
        )
    return BusLoadReport(
        bitrate=bitrate,
        frames=tuple(frames),
        total=sum(f.load for f in frames),
        sporadic=tuple(sporadic),
        lockstep=tuple(lockstep),
        data_bitrate=data_bitrate,
        messages=len(messages),
        notes=tuple(notes),
    )

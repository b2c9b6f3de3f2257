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

CAN FD frames (ISO 11898-1:2015; here without bit-rate switch, so every bit at
the nominal rate, as the lockstep markers ``SIL_Tick`` and ``SIL_Ack`` are
sent) have ``g`` = 22 (11-bit id) or 41 (29-bit id) bits before the data
subject to dynamic stuffing, then the stuff count (4 bits) and a CRC of 17
(up to 16 data bytes) or 21 bits with one fixed stuff bit before the stuff
count and after every fourth bit, then the same 13 bits::

    C = (g + 8 s + 4 + c + ceil((4 + c) / 4) + 13 + floor((g + 8 s - 1) / 4)) * tau_bit

(:func:`fd_frame_bits`; 12-byte standard frame 158 bits without dynamic
stuffing, 187 worst case).

Load of a frame = bits / (cycle time · bitrate); the total is the sum over the
periodic frames. A frame sent spontaneously (``GenMsgSendType`` ``Spontaneous``)
without a cycle time has no schedule to load the bus with: it is listed in
:attr:`BusLoadReport.sporadic` and left out of the total (the lockstep
``SIL_Request``, sent only when frames are missing or the ECU waits). The
lockstep markers ``SIL_Tick`` and ``SIL_Ack`` are listed with their lengths in
:attr:`BusLoadReport.lockstep` and left out too: a realtime run, the one that
loads a bus in real time, does not send them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["FD_LENGTHS", "LOCKSTEP_MARKERS", "BusLoadError", "BusLoadReport", "FrameLoad",
           "bus_load", "fd_frame_bits", "frame_bits"]

LOCKSTEP_MARKERS = ("SIL_Tick", "SIL_Ack")
"""The harness's lockstep frames: absent from a realtime bus, left out of the total."""
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
"""The data lengths a CAN FD frame can have, bytes."""

BAUDRATE_ATTRIBUTE = "Baudrate"
SPONTANEOUS = "Spontaneous"  # GenMsgSendType of an event frame without a schedule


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
        Data bytes.
    cycle_ms : float
        Cycle time, ms.
    bits : int
        Worst-case frame length incl. stuffing and interframe space, bits.
    load : float
        Fraction of the bus time, 0..1.
    """

    name: str
    frame_id: int
    extended: bool
    dlc: int
    cycle_ms: float
    bits: int
    load: float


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
        Spontaneous frames without a cycle time (not in the total), DBC order.
    lockstep : tuple of FrameLoad
        The lockstep markers (:data:`LOCKSTEP_MARKERS`): sent only in lockstep,
        where simulated time does not pass on the bus, so not in the total.
    """

    bitrate: int
    frames: tuple[FrameLoad, ...]
    total: float
    sporadic: tuple[str, ...] = ()
    lockstep: tuple[FrameLoad, ...] = ()

    @property
    def bits_per_second(self) -> float:
        """Offered load, bit/s."""
        return self.total * self.bitrate


def bus_load(db: Any, bitrate: int | None = None) -> BusLoadReport:
    """Worst-case bus load of all periodic frames of a CAN database.

    Parameters
    ----------
    db : cantools.database.can.Database
        The loaded matrix; every message needs ``GenMsgCycleTime`` > 0, except
        spontaneous ones (``GenMsgSendType`` ``Spontaneous``) without a cycle
        time, which are listed as sporadic.
    bitrate : int or None
        Bitrate, bit/s; None takes the DBC attribute ``Baudrate``.

    Returns
    -------
    BusLoadReport

    Raises
    ------
    BusLoadError
        A non-spontaneous message without a positive cycle time, a message longer
        than 8 bytes, a CAN FD message, or no bitrate.
    """
    if bitrate is None:
        attrs = db.dbc.attributes if db.dbc is not None else {}
        if BAUDRATE_ATTRIBUTE not in attrs:
            raise BusLoadError(
                f"no bitrate: the DBC has no {BAUDRATE_ATTRIBUTE!r} attribute; expected "
                f'BA_ "{BAUDRATE_ATTRIBUTE}" <bit/s> or an explicit bitrate'
            )
        bitrate = int(float(attrs[BAUDRATE_ATTRIBUTE].value))
    if bitrate <= 0:
        raise BusLoadError(f"expected a bitrate > 0 bit/s, got {bitrate}")
    frames: list[FrameLoad] = []
    sporadic = []
    lockstep: list[FrameLoad] = []
    for message in db.messages:
        if (message.length > 8 and not message.is_fd) or message.length not in FD_LENGTHS:
            raise BusLoadError(
                f'message "{message.name}" is {message.length} bytes'
                f"{' (CAN FD)' if message.is_fd else ''}; expected a classic CAN frame of 0..8 "
                f"or a CAN FD frame of {', '.join(map(str, FD_LENGTHS))} bytes"
            )
        cycle = message.cycle_time
        if not cycle or cycle <= 0:
            if message.send_type == SPONTANEOUS:
                sporadic.append(str(message.name))
                continue
            raise BusLoadError(
                f'message "{message.name}" has GenMsgCycleTime {cycle}; expected a value > 0 ms'
            )
        bits = (fd_frame_bits if message.is_fd else frame_bits)(
            message.length, extended=bool(message.is_extended_frame))
        (lockstep if message.name in LOCKSTEP_MARKERS else frames).append(
            FrameLoad(
                name=message.name,
                frame_id=int(message.frame_id),
                extended=bool(message.is_extended_frame),
                dlc=int(message.length),
                cycle_ms=float(cycle),
                bits=bits,
                load=bits / (float(cycle) / 1000.0 * bitrate),
            )
        )
    return BusLoadReport(
        bitrate=bitrate,
        frames=tuple(frames),
        total=sum(f.load for f in frames),
        sporadic=tuple(sporadic),
        lockstep=tuple(lockstep),
    )

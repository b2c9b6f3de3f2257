"""E2E protection on the bus: the profile P02 CRC (CRC-8/AUTOSAR).

Profile ``P02`` (AUTOSAR E2E Profile 2 style): CRC-8/AUTOSAR (polynomial 0x2F,
init 0xFF, xor-out 0xFF, check value 0xDF) over the payload bytes except the CRC
byte, in order, followed by the one-byte data id —
:func:`cantools.autosar.compute_profile2_crc` when the CRC is byte 0.

The generated codecs (:mod:`steer_sil.harness.can.generate`) run the CRC on the
payload integer. A CRC is affine over GF(2): the CRC of a payload is the xor of
what each of its bytes contributes, and the contribution of a byte depends only
on its value and on how many input bytes follow it. A classic frame (8 bytes at
most) is therefore cut into two-byte windows, each looked up in a 65 536-entry
table of its position (:func:`_window_table`), the lookups independent of each
other and xored together with one constant (the initial value, the data id and
the xor-out: :func:`_affine_constant`); a longer (CAN FD) payload is chained
two bytes at a time through ``_T2``, which needs no table per position.
"""

from __future__ import annotations

from functools import cache

__all__ = ["profile2_crc"]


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


@cache
def _zeros(n: int) -> tuple[int, ...]:
    """The CRC register after ``n`` more zero input bytes, by register value (linear)."""
    if n == 0:
        return tuple(range(256))
    prev = _zeros(n - 1)
    return tuple(_T1[c] for c in prev)


def _byte_term(after: int | None) -> tuple[int, ...]:
    """What an input byte contributes to the CRC register, by byte value.

    ``after``: how many input bytes follow it; None for the CRC byte itself,
    which is no input (contributes nothing).
    """
    if after is None:
        return (0,) * 256
    z = _zeros(after)
    return tuple(z[_T1[b]] for b in range(256))


@cache
def _window_table(low: int | None, high: int | None, crc: int = -1) -> tuple[int, ...]:
    """The table of one payload window of two bytes (one if ``high`` is -1).

    Entry ``x`` (low byte ``x & 0xff``, high byte ``x >> 8``) is the xor of the
    two bytes' contributions (:func:`_byte_term`: ``low``/``high`` input bytes
    follow them, None for the CRC byte). ``crc`` 0 or 1 names the window's byte
    that is the CRC byte when the table checks a received payload: its value is
    xored in, so that a good payload's windows xor to the constant.
    """
    lo = _byte_term(low)
    if crc == 0:
        lo = tuple(t ^ b for b, t in enumerate(lo))
    if high == -1:
        return lo
    hi = _byte_term(high)
    if crc == 1:
        hi = tuple(t ^ b for b, t in enumerate(hi))
    return tuple([a ^ b for b in hi for a in lo])


def _affine_constant(nbytes: int, data_id: int) -> int:
    """The CRC of an all-zero payload of ``nbytes`` (its CRC byte aside) and ``data_id``.

    The initial value carried through every input byte, the data id (the last
    input byte) and the xor-out; the CRC of a payload is this xor the
    contributions of its bytes.
    """
    return _zeros(nbytes)[0xFF] ^ _T1[data_id] ^ 0xFF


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

"""E2E protection on the bus: the profile P02 CRC (CRC-8/AUTOSAR).

Profile ``P02`` (AUTOSAR E2E Profile 2 style): CRC-8/AUTOSAR (polynomial 0x2F,
init 0xFF, xor-out 0xFF, check value 0xDF) over the payload bytes except the CRC
byte, in order, followed by the one-byte data id —
:func:`cantools.autosar.compute_profile2_crc` when the CRC is byte 0. The CRC runs
on the payload integer with a 65 536-entry two-byte table (half the lookups of the
classic byte table) in the generated codecs (:mod:`steer_sil.harness.can.generate`).
"""

from __future__ import annotations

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

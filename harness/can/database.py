"""A CAN matrix loaded strictly with cantools, and the E2E attributes it may set.

A message is E2E protected iff it sets the attribute ``E2EDataID`` explicitly.
Its parameters are message attributes with DBC-wide defaults: ``E2EProfile``
(default ``"P02"``), ``E2ECRCSignal`` (``"CRC"``) and ``E2ECounterSignal``
(``"Counter"``); :class:`E2ESpec` holds them for one message.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cantools

from steer_sil import dbc as _dbc

__all__ = [
    "COUNTER_SIGNAL_ATTRIBUTE",
    "CRC_SIGNAL_ATTRIBUTE",
    "DATA_ID_ATTRIBUTE",
    "PROFILE_ATTRIBUTE",
    "CodecError",
    "E2ESpec",
    "load_database",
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


class CodecError(ValueError):
    """A frame cannot be encoded or decoded, or the DBC does not fit the codec."""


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


# ------------------------------------------------------------------------ loading


def load_database(dbc: str | Path) -> Any:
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

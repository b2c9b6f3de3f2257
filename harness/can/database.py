"""A CAN matrix loaded with cantools, and the E2E attributes it may set.

:func:`load_database` loads strictly (the codec of a system, fault injection:
frames are encoded). :func:`load_dbc` is the rule of every command that only
reads a DBC (``timing``, ``busload``, ``log info``, ``log cut``, ``replay``):
strictly, else non-strictly with a note, so that a third-party matrix with
overlapping signals or a signal past its message's end is still read.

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
    "load_dbc",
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
    return _load(_resolve(dbc), strict=True)


def _load(path: Path, *, strict: bool) -> Any:
    """``path`` loaded by cantools (``strict`` or not); a :class:`CodecError` if it is none."""
    try:
        db = cantools.database.load_file(str(path), strict=strict)
    except Exception as e:  # cantools raises parser, KeyError and ValueError variants
        raise CodecError(f"cannot load CAN matrix {str(path)!r}: {_one_line(e)}") from e
    if not isinstance(db, cantools.database.can.Database):
        raise CodecError(f"{str(path)!r} is not a CAN database, got {type(db).__name__}")
    return db


def load_dbc(dbc: str | Path) -> tuple[Any, tuple[str, ...]]:
    """Load a CAN matrix strictly with cantools, else non-strictly with a note.

    The commands that read a DBC for its ids, lengths, senders, cycle times and
    E2E signals, not to encode frames, take it this way: a matrix that cantools
    rejects strictly (overlapping signals, a signal that does not fit its
    message, ...) but parses non-strictly is read, and the note says why.

    Parameters
    ----------
    dbc : str or Path
        A bundled matrix name or a file path, as for :func:`load_database`.

    Returns
    -------
    (cantools.database.can.Database, tuple of str)
        The database and its notes: ``"<file> loaded non-strictly: <cantools'
        strict error>"``, or none.

    Raises
    ------
    FileNotFoundError
        Neither a bundled name nor an existing file.
    CodecError
        Not a CAN database even non-strictly (cantools' message included).
    """
    path = _resolve(dbc)
    try:
        return load_database(path), ()
    except CodecError as e:
        strict_error = e.__cause__ if e.__cause__ is not None else e
    db = _load(path, strict=False)
    return db, (f"{path.name} loaded non-strictly: {_one_line(strict_error)}",)


def _one_line(error: BaseException) -> str:
    """cantools' message on one line (an "unused VAL_ entries" list spans several)."""
    return " ".join(str(error).split())


def _resolve(dbc: str | Path) -> Path:
    """Bundled name (a string without a path separator) first, then a file path."""
    if isinstance(dbc, str) and "/" not in dbc and "\\" not in dbc:
        stem = dbc[:-4] if dbc.endswith(".dbc") else dbc
        if stem in _dbc.available():
            return _dbc.dbc_path(stem)
    path = Path(dbc)
    if not path.is_file():
        raise FileNotFoundError(
            f"no CAN matrix {str(dbc)!r}: neither a file nor a bundled name "
            f"({', '.join(_dbc.available())})"
        )
    return path

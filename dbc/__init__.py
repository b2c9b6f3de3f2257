"""CAN matrices of steer-sil (the single source of truth for frames).

The ``*.dbc`` files live beside this module so that they ship inside the wheel
and load the same way from an installed package and from a checkout.
"""

from __future__ import annotations

if __name__ != "steer_sil.dbc":  # the folder imported by its bare name, e.g. from a checkout
    raise ImportError(f"import steer_sil.dbc, not {__name__}: this folder is part of steer_sil")

from importlib import resources
from pathlib import Path

__all__ = ["available", "dbc_path"]


def available() -> list[str]:
    """Names (without ``.dbc``) of the bundled CAN matrices, sorted."""
    root = resources.files(__name__)
    return sorted(p.name[:-4] for p in root.iterdir() if p.name.endswith(".dbc"))


def dbc_path(name: str) -> Path:
    """Path of the bundled DBC file ``name`` (e.g. ``"eps"``).

    Raises
    ------
    FileNotFoundError
        If no such matrix is bundled; the message lists the available ones.
    """
    stem = name[:-4] if name.endswith(".dbc") else name
    candidate = resources.files(__name__) / f"{stem}.dbc"
    if not candidate.is_file():
        raise FileNotFoundError(
            f"no bundled CAN matrix {name!r}; expected one of {available()}"
        )
    return Path(str(candidate))

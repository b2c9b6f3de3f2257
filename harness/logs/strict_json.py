"""Output files written atomically, and the strict JSON (no NaN or infinity) of runs and replays.

Every output goes to a temporary name beside its real one and is renamed when it is
complete (:func:`atomic_output`): a full disk, a signal or any error leaves the real
name as it was and no temporary file behind.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

__all__ = ["atomic_output", "write_strict_json"]


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path beside ``path`` (``NAME.tmp``) that becomes ``path`` on success.

    Write the whole output to the path the block is given. When the block ends
    normally the file is renamed to ``path`` (atomic on one file system); when it
    raises (``OSError`` of a full disk, ``KeyboardInterrupt``, ...) the temporary
    file is removed and ``path`` is untouched, then the exception goes on.
    """
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    try:
        yield tmp
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


# --------------------------------------------------------------------------- JSON


def write_strict_json(path: str | os.PathLike[str], data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented strict JSON (NaN/inf refused), atomically."""
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")

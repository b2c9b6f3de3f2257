"""JSON files of runs, replays and campaigns: strict (no NaN or infinity), written atomically."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["write_strict_json"]


# --------------------------------------------------------------------------- JSON


def write_strict_json(path: str | os.PathLike[str], data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented strict JSON (NaN/inf refused), atomically."""
    p = Path(path)
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, p)

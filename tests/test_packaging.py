"""The distribution installs one import package, ``steer_sil``, and nothing else."""

from __future__ import annotations

import json
from importlib import metadata

import steer_sil


def _editable(dist: metadata.Distribution) -> bool:
    text = dist.read_text("direct_url.json")
    if not text:
        return False
    return bool(json.loads(text).get("dir_info", {}).get("editable", False))


def _top_level_names(dist: metadata.Distribution) -> set[str]:
    names: set[str] = set()
    for f in dist.files or []:
        top = f.parts[0]
        if top in ("..", "__pycache__") or top.endswith((".dist-info", ".pth")):
            continue
        if top.startswith("__editable__"):
            continue
        names.add(top[:-3] if top.endswith(".py") else top)
    return names


def _installed() -> metadata.Distribution:
    """The installed distribution (a ``.dist-info``), not a build's ``.egg-info`` that a
    checkout on ``sys.path`` may hold."""
    found = [d for d in metadata.distributions(name="steer-sil")
             if str(getattr(d, "_path", "")).endswith(".dist-info")]
    assert found, "steer-sil is not installed (no .dist-info on sys.path)"
    return found[0]


def test_only_top_level_import_name_is_steer_sil() -> None:
    dist = _installed()
    declared = (dist.read_text("top_level.txt") or "").split()
    assert declared == ["steer_sil"]
    names = _top_level_names(dist)
    if _editable(dist):
        # an editable install lists only its hook files; what it maps is top_level.txt
        assert names <= {"steer_sil"}
    else:
        assert names == {"steer_sil"}, f"the wheel installs {sorted(names)}"


def test_version_matches_the_distribution() -> None:
    assert steer_sil.__version__ == _installed().version

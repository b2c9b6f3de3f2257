"""The distribution installs one import package, ``steer_sil``, and nothing else."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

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


REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["plant", "ecu", "harness", "dbc"])
def test_a_bare_folder_import_from_the_checkout_fails_with_one_line(name: str) -> None:
    # as a user types it at the repository root: the root is on sys.path (no safe path)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONSAFEPATH", "PYTHONPATH")}
    got = subprocess.run([sys.executable, "-c", f"import {name}"], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=60)
    assert got.returncode != 0
    assert got.stderr.strip().splitlines()[-1] == (
        f"ImportError: import steer_sil.{name}, not {name}: this folder is part of steer_sil")


def test_the_package_folders_are_the_checkouts_folders() -> None:
    # a checkout's src/steer_sil links the top-level folders: one copy of every module
    for name in ("plant", "ecu", "harness", "dbc"):
        link = REPO / "src" / "steer_sil" / name
        assert link.is_symlink() and link.resolve() == REPO / name

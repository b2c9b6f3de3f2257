"""The out-of-tree system installed the way a user installs it (issue 8 item 6).

Builds the steer-sil wheel from a copy of the checkout, installs it and
``examples/dc_column_eps`` into a fresh venv, and runs there: the system's
scenario by name on udp_multicast (the entry point found in every node process),
the example package's tests and the pytest-plugin examples (the ``pytest11``
entry point of the wheel). Everything is written under ``tmp_path``.

No package index is needed (the suite runs in a loopback-only network
namespace): the fresh venv sees this environment's dependencies through a
``.pth`` file placed after its own site-packages, and pip installs the two
packages' wheels (built here, as steer-sil's) with ``--no-index --no-deps
--ignore-installed`` (this environment's own steer-sil, visible through the
``.pth``, must not count as installed). The venv's own steer-sil comes first on
its path, which the test asserts (``importlib.metadata`` keeps the first
distribution of a name).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_IGNORE = shutil.ignore_patterns(".git", "build", "dist", "*.egg-info", "__pycache__",
                                 ".ruff_cache", ".hypothesis", ".mypy_cache", "runs",
                                 ".pytest_cache")


def _run(argv: list[str], cwd: Path, timeout: float = 900.0) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    proc = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)
    assert proc.returncode == 0, (f"{' '.join(argv)} -> {proc.returncode}\n"
                                  f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


@pytest.mark.slow
@pytest.mark.multiprocess
def test_dc_column_package_in_a_fresh_venv(tmp_path: Path) -> None:
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=_IGNORE)
    wheels = tmp_path / "wheels"
    for package in (src, src / "examples" / "dc_column_eps"):
        _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels),
              str(package)], tmp_path)
    (wheel,) = wheels.glob("steer_sil-*.whl")
    (example,) = wheels.glob("steer_sil_dc_column-*.whl")
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path)
    py = venv / "bin" / "python"
    (site,) = (venv / "lib").glob("python*/site-packages")
    parent = dict.fromkeys([sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    (site / "zz_parent_environment.pth").write_text("\n".join(parent) + "\n", encoding="utf-8")
    _run([str(py), "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--ignore-installed",
          str(wheel), str(example)], tmp_path)
    where = _run([str(py), "-c", "import steer_sil; print(steer_sil.__file__)"], tmp_path)
    assert where.stdout.strip().startswith(str(site)), where.stdout

    listed = _run([str(py), "-c", "from steer_sil.harness import systems; "
                   "print(systems.available()['dc-column'])"], tmp_path)
    assert listed.stdout.strip() == "steer-sil-dc-column"

    out = tmp_path / "run"
    _run([str(venv / "bin" / "steer-sil"), "run", "dc-column-sine", "--bus", "udp_multicast",
          "--out", str(out), "--quiet", "--no-report"], tmp_path)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["passed"], summary["reason"]
    assert summary["scenario"]["system"] == "dc-column"
    assert summary["processes"]["exit_status"] == {"plant": 0, "ecu": 0, "recorder": 0}
    crit = {c["name"]: c for c in summary["criteria"]}
    assert crit["assist_tracking"]["value"] < 0.05
    assert 1.0 <= crit["hand_torque_peak"]["value"] <= 5.0

    tests = _run([str(py), "-m", "pytest", "-q", "-p", "no:cacheprovider",
                  str(src / "examples" / "dc_column_eps" / "tests"),
                  str(src / "examples" / "pytest_plugin")], tmp_path)
    assert " passed" in tests.stdout and "failed" not in tests.stdout

"""Nothing a user owns is lost: a full disk and a signal during a run's analysis.

A full disk is a real small tmpfs (root and ``mount`` needed, else skipped); the
signal is sent by the run's own analysis, at a chosen row of ``decoded_signals.csv``,
so it lands mid-file every time.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from steer_sil.harness.cli.main import main
from steer_sil.harness.run import analysis

SCENARIO = """
[scenario]
name = "robust"
system = "eps"
description = "robustness test"
duration_s = 0.4

[driver]
kind = "sine"
amplitude_deg = 180.0
frequency_hz = 0.5
start_s = 0.1
fade_in_s = 0.1

[criteria]
hand_torque_in_calibration_range = false
torque_tracking_rms_max = 1.0
"""


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        status = main(argv)
    except SystemExit as e:
        status = int(e.code or 0)
    return status, capsys.readouterr().err


def _tmp_files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*.tmp"))


@contextlib.contextmanager
def _small_disk(where: Path, size: str) -> Iterator[Path]:
    where.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a small tmpfs needs root and mount")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


@pytest.mark.parametrize(("size", "expected"), [
    ("32k", "is full"),                 # the nodes' logs do not fit
    ("400k", "run `steer-sil report"),  # the logs fit, the report does not
])
def test_a_full_disk_is_one_line_exit_2_and_leaves_no_partial_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], size: str, expected: str
) -> None:
    scen = tmp_path / "robust.toml"
    scen.write_text(SCENARIO, encoding="utf-8")
    with _small_disk(tmp_path / "disk", size) as disk:
        status, err = _cli(["run", str(scen), "--bus", "virtual", "--out", str(disk / "r"),
                            "--quiet"], capsys)
        assert status == 2 and err.startswith("error: ") and err.count("\n") == 1, err
        assert expected in err and "Traceback" not in err, err
        assert _tmp_files(disk) == []
        assert not (disk / "r" / "report.png").exists()  # never a truncated one
    assert scen.read_text(encoding="utf-8") == SCENARIO


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_the_analysis_leaves_complete_logs_and_names_the_rebuild(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
    sig: signal.Signals,
) -> None:
    scen = tmp_path / "robust.toml"
    scen.write_text(SCENARIO, encoding="utf-8")
    out = tmp_path / "r"
    real_fmt = analysis._fmt
    calls = [0]

    def fmt(v: object) -> str:  # the signal arrives while decoded_signals.csv is half written
        calls[0] += 1
        if calls[0] == 2000:
            os.kill(os.getpid(), sig)
        return real_fmt(v)

    monkeypatch.setattr(analysis, "_fmt", fmt)
    status, err = _cli(["run", str(scen), "--bus", "virtual", "--out", str(out), "--quiet",
                        "--no-report"], capsys)
    assert calls[0] >= 2000
    assert status == 130 and err.count("\n") == 1, err
    assert sig.name in err and f"steer-sil report {out}" in err, err
    assert not (out / "decoded_signals.csv").exists() and not (out / "summary.json").exists()
    assert _tmp_files(out) == []
    for f in ("bus.log", "plant.json", "recorder.json", "ecu.json", "plant_truth.csv"):
        assert (out / f).is_file(), f
    monkeypatch.setattr(analysis, "_fmt", real_fmt)
    status, _ = _cli(["report", str(out)], capsys)  # the line's cure works
    assert status == 0 and (out / "summary.json").is_file()
    assert (out / "decoded_signals.csv").is_file()

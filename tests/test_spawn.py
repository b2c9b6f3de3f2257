"""Node processes forked from the launcher (harness/nodes/spawn.py), and the exec fallback."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest

from steer_sil.harness.cli.main import main
from steer_sil.harness.nodes import spawn


@pytest.mark.parametrize("how", ["fork", "exec"])
def test_a_node_process_runs_a_command_and_reports_its_exit_status(
        tmp_path: Path, how: str) -> None:
    env = {**os.environ, spawn.SPAWN_ENV: how}
    with (tmp_path / "err.log").open("wb") as err:
        proc = spawn.start(["scenarios"], err, env)
        assert isinstance(proc, spawn.ForkedNode) is (how == "fork")
        assert proc.stdout is not None and proc.stdin is not None
        out = proc.stdout.read().decode()
        assert proc.wait(60) == 0 and proc.returncode == 0
        proc.stdout.close()
        proc.stdin.close()
    assert "eps-standstill-sine" in out and "tractor-track" in out
    assert proc.pid != os.getpid()


def test_a_forked_node_waits_for_go_and_a_signal_ends_it(tmp_path: Path) -> None:
    env = {**os.environ, spawn.SPAWN_ENV: "fork"}
    with (tmp_path / "err.log").open("wb") as err:
        proc = spawn.start(["plant", "--scenario", "eps-standstill-sine", "--bus",
                            "virtual:spawn-test", "--out", str(tmp_path / "run"), "--ready",
                            "--lifeline", "--wait-go"], err, env)
        assert proc.stdout is not None and proc.stdin is not None
        assert proc.stdout.readline().decode().startswith("READY")
        assert proc.poll() is None  # waits for GO: nothing sent
        with pytest.raises(subprocess.TimeoutExpired):
            proc.wait(0.05)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(30) == -signal.SIGKILL
        proc.stdout.close()
        proc.stdin.close()
    truth = tmp_path / "run" / "plant_truth.csv"  # it never ran a tick
    assert not truth.exists() or len(truth.read_text().splitlines()) <= 1


def test_a_forked_node_stops_when_its_lifeline_ends(tmp_path: Path) -> None:
    env = {**os.environ, spawn.SPAWN_ENV: "fork"}
    with (tmp_path / "err.log").open("wb") as err:
        proc = spawn.start(["ecu", "--scenario", "eps-standstill-sine", "--bus",
                            "virtual:spawn-test-2", "--out", str(tmp_path / "run"), "--ready",
                            "--lifeline", "--wait-go"], err, env)
        assert proc.stdout is not None and proc.stdin is not None
        assert proc.stdout.readline().decode().startswith("READY")
        proc.stdin.close()  # the launcher is gone
        assert proc.wait(30) == 130
        proc.stdout.close()


def test_a_bad_spawn_setting_is_a_usage_error(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv(spawn.SPAWN_ENV, "thread")
    assert main(["run", "eps-standstill-sine", "--bus", "virtual", "--out",
                 str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: STEER_SIL_SPAWN must be 'fork' or 'exec', got 'thread'"]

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


def _small_log(tmp_path: Path) -> Path:
    import can

    log = tmp_path / "drive.log"
    with can.Logger(str(log)) as w:
        for i in range(500):
            w.on_message_received(can.Message(timestamp=i / 100, arbitration_id=0x100 + i % 7,
                                              data=bytes([i % 256] * 8), is_extended_id=False))
    return log


def test_a_scenario_that_is_not_utf8_is_one_line_for_every_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(SCENARIO.replace("robustness test", "Lenkung prüfen").encode("latin-1"))
    log = _small_log(tmp_path)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for argv in (["run", str(bad), "--bus", "virtual", "--out", str(tmp_path / "o")],
                 ["report", str(run_dir), "--scenario", str(bad)],
                 ["timing", str(log), "--scenario", str(bad)],
                 ["campaign", str(bad), "--list"],
                 ["replay-ecu", str(log), "--tolerances", str(bad)],
                 ["log", "mutate", str(log), str(tmp_path / "m.log"), "--dbc", "eps",
                  "--faults", str(bad)]):
        status, err = _cli(argv, capsys)
        assert status == 2 and err.startswith("error: ") and err.count("\n") == 1, (argv, err)
        assert ("UTF-8" in err or "utf-8" in err) and "Traceback" not in err, (argv, err)
        assert str(bad) in err, (argv, err)  # the line names the file
    assert not (tmp_path / "o").exists()


def test_a_folder_where_a_file_is_expected_is_one_line_and_leaves_no_tmp(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _small_log(tmp_path)
    folder = tmp_path / "adir"
    folder.mkdir()
    for argv in (["log", "info", str(log), "--json", str(folder)],
                 ["run", str(folder), "--bus", "virtual"]):
        status, err = _cli(argv, capsys)
        assert status == 2 and err.startswith("error: ") and err.count("\n") == 1, (argv, err)
        assert "folder" in err, (argv, err)
    assert _tmp_files(tmp_path) == [] and list(folder.iterdir()) == []


def test_output_into_a_closed_pipe_is_one_line_not_a_traceback(tmp_path: Path) -> None:
    import sys

    log = _small_log(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "steer_sil.harness.cli", "log", "info",
                             str(log)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # as `| head -0` does
    err = proc.stderr.read().decode()
    proc.wait(60)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert err.count("\n") <= 1, err


@pytest.mark.parametrize(("edit", "expected"), [
    (('name = "robust"', 'name = "../../escaped"'), "must be one folder name"),
    (('name = "robust"', 'name = ".hidden"'), "must be one folder name"),
    (('name = "robust"', 'name = "a/b"'), "must be one folder name"),
])
def test_a_scenario_name_cannot_put_the_run_folder_elsewhere(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
    edit: tuple[str, str], expected: str,
) -> None:
    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO.replace(*edit), encoding="utf-8")
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    status, err = _cli(["run", str(scen), "--bus", "virtual"], capsys)
    assert status == 2 and expected in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "s.toml"]
    assert list(work.iterdir()) == []


def test_a_pace_beyond_any_machine_is_refused(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO, encoding="utf-8")
    status, err = _cli(["run", str(scen), "--bus", "virtual", "--mode", "realtime", "--pace",
                        "1e9", "--out", str(tmp_path / "o")], capsys)
    assert status == 2 and "pace must be a value in (0, 100]" in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("extra", "expected"), [
    ('\n[timing.message.TAS_Torqe]\njitter_p99_max_ms = 0.25\n', "TAS_Torqe"),
    ('\n[timing.defaults]\nuper_factor = 2.0\n', "uper_factor"),
    ('\n[compare]\nscenario = "no-such-scenario"\n', "no-such-scenario"),
    ('\n[ecu]\nclass = "no_such_module:Ecu"\n', "no_such_module"),
])
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_every_scenario_setting_is_checked_before_anything_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: str, expected: str, mode: str,
) -> None:
    # they were found only after the whole run (a traceback, or exit 2 and a half folder),
    # or never (a [timing] typo in lockstep)
    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO + extra, encoding="utf-8")
    status, err = _cli(["run", str(scen), "--bus", "virtual", "--mode", mode, "--out",
                        str(tmp_path / "o")], capsys)
    assert status == 2 and err.startswith("error: ") and err.count("\n") == 1, err
    assert expected in err, err
    assert not (tmp_path / "o").exists()


def _has_open(pid: int, path: Path) -> bool:
    try:
        fds = list(Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return False
    for fd in fds:
        with contextlib.suppress(OSError):
            if os.readlink(fd) == str(path):
                return True
    return False


def test_sigterm_ends_a_replay_with_its_summary(tmp_path: Path) -> None:
    import json
    import sys
    import time

    log = _small_log(tmp_path)
    summary = tmp_path / "replay.json"
    proc = subprocess.Popen([sys.executable, "-m", "steer_sil.harness.cli", "replay", str(log),
                             "--bus", "virtual", "--loop", "0", "--summary", str(summary)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60.0
        while not _has_open(proc.pid, log):  # it is playing the log
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.01)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err and out.strip(), (out, err)
    assert json.loads(summary.read_text())["end_reason"] == "interrupted"


def test_a_replay_summary_that_cannot_be_written_is_refused_before_playing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = _small_log(tmp_path)
    for bad, expected in ((tmp_path / "nodir" / "x.json", "does not exist"),
                          (tmp_path, "is a folder")):
        status = main(["replay", str(log), "--bus", "virtual", "--fast", "--summary", str(bad)])
        out, err = capsys.readouterr()
        assert status == 2 and expected in err and err.count("\n") == 1, err
        assert out == ""  # nothing was played (a replay prints its summary)


def test_a_second_run_into_a_folder_another_run_writes_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import sys

    from steer_sil.harness.run.launcher import RUN_MARKER, prepare_out_dir, release_run_dir

    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO, encoding="utf-8")
    out = tmp_path / "run"
    assert _cli(["run", str(scen), "--bus", "virtual", "--out", str(out), "--no-report",
                 "--quiet"], capsys)[0] == 0
    # another process holds the folder as a run does while it writes there
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys; fd = os.open(sys.argv[1], os.O_RDWR); "
         "fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); sys.stdin.read()",
         str(out / RUN_MARKER)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline() == "held\n"
        status, err = _cli(["run", str(scen), "--bus", "virtual", "--out", str(out),
                            "--overwrite", "--no-report", "--quiet"], capsys)
        assert status == 2 and "in use by another run" in err and err.count("\n") == 1, err
        assert (out / "summary.json").is_file()  # the other run's folder was not emptied
    finally:
        holder.communicate("")
    # within one process too; and released at the end, so the next run may have it
    prepare_out_dir(out, overwrite=True, lock=True)
    try:
        with pytest.raises(Exception, match="in use by another run"):
            prepare_out_dir(out, overwrite=True, lock=True)
    finally:
        release_run_dir(out)
    assert _cli(["run", str(scen), "--bus", "virtual", "--out", str(out), "--overwrite",
                 "--no-report", "--quiet"], capsys)[0] == 0


def test_bench_says_on_stderr_what_it_is_measuring(capsys: pytest.CaptureFixture[str]) -> None:
    # it printed nothing for minutes
    assert main(["bench", "--system", "tractor", "--repeat", "1", "--plant-seconds", "0.1",
                 "--skip-e2e"]) == 0
    out, err = capsys.readouterr()
    assert "bench (idle): tractor, in process, 1 runs" in err
    assert "plant alone" in out and "bench (" not in out


@pytest.mark.parametrize("name", ["bus.log", "plant_truth.csv"])
def test_report_on_a_run_folder_with_a_binary_file_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    # a traceback and exit 1, which means "criteria failed"
    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO, encoding="utf-8")
    run = tmp_path / "run"
    assert _cli(["run", str(scen), "--bus", "virtual", "--out", str(run), "--quiet",
                 "--no-report"], capsys)[0] == 0
    (run / name).write_bytes(bytes(range(256)) * 8)
    status, err = _cli(["report", str(run), "--no-report"], capsys)
    assert status == 2 and err.count("\n") == 1 and name in err, err
    assert _tmp_files(run) == []

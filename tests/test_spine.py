"""The lockstep spine on a busy machine: determinism under losses, duplicates and delays,
environment errors, no orphans, a rebuildable run folder, progress output."""

from __future__ import annotations

import functools
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir
from pace import realtime_pace

from steer_sil.harness.cli.commands.bench import hogs
from steer_sil.harness.cli.commands.run import ProgressLine
from steer_sil.harness.cli.main import main
from steer_sil.harness.nodes.node import Mode, StopFlag, progress_writer
from steer_sil.harness.run.launcher import RunOutDirError, prepare_out_dir
from steer_sil.harness.run.launcher import run_scenario as _run_scenario
from steer_sil.harness.transport import BusSpec, BusUnavailableError, check_bus, open_bus

SCENARIO = """
[scenario]
name = "{name}"
system = "eps"
description = "spine test"
duration_s = {duration}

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

RESULTS = ("bus.log", "decoded_signals.csv", "plant_truth.csv")
RUN_ID = 0x5A17
"""The RunId of the runs compared here: runs of one scenario with the same RunId log
byte-identical frames (with others their SIL_* frames differ in that field)."""
run_scenario = functools.partial(_run_scenario, run_id=RUN_ID)

_HYPOTHESIS_HOME = tempfile.TemporaryDirectory(prefix="steer-sil-hypothesis-")
set_hypothesis_home_dir(_HYPOTHESIS_HOME.name)  # nothing written into the checkout


def _scenario(tmp_path: Path, duration: float = 0.4, extra: str = "") -> Path:
    path = tmp_path / "spine.toml"
    path.write_text(SCENARIO.format(name="spine", duration=duration) + extra, encoding="utf-8")
    return path


def _metrics(run_dir: Path) -> str:
    s = json.loads((run_dir / "summary.json").read_text())
    return json.dumps([s["metrics"], [(c["name"], c["value"]) for c in s["criteria"]]],
                      sort_keys=True)


def _same(a: Path, b: Path) -> None:
    for name in RESULTS:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert _metrics(a) == _metrics(b)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A clean lockstep run on the in-process bus."""
    tmp = tmp_path_factory.mktemp("reference")
    out = run_scenario(_scenario(tmp), bus="virtual", out_dir=tmp / "run", report=False)
    assert out.status == 0, out.summary["reason"]
    return out.run_dir


# ------------------------------------------------------------------ determinism


@pytest.mark.parametrize(
    "inject",
    [
        {"plant": "drop@5"},                       # a whole segment lost (SIL_Tick too)
        {"plant": "dropone@7:0"},                  # one sensor frame of a segment lost
        {"plant": "dup@9,dup@10"},                 # duplicated datagrams
        {"ecu": "drop@4"},                         # the ECU's whole answer lost
        {"ecu": "dropone@6:0"},                    # the ECU's command lost, its ack arrives
        {"ecu": "dup@8"},                          # the ECU's answer duplicated
        {"ecu": "delay@12:0.3", "plant": "delay@30:0.2"},  # slow peers: waited for
    ],
    ids=["plant-drop", "plant-dropone", "plant-dup", "ecu-drop", "ecu-dropone", "ecu-dup",
         "delays"],
)
def test_faults_in_transit_leave_the_results_identical_virtual(
    tmp_path: Path, reference: Path, inject: dict[str, str]
) -> None:
    out = run_scenario(_scenario(tmp_path), bus="virtual", out_dir=tmp_path / "run",
                       report=False, inject=inject)
    assert out.status == 0, out.summary["reason"]
    _same(out.run_dir, reference)
    rows = (out.run_dir / "decoded_signals.csv").read_text().count("\n") - 1
    assert rows == 400  # exactly one row per cycle
    frames = out.summary["frames"]
    if any(k.startswith(("drop", "dropone")) for spec in inject.values()
           for k in spec.split(",")):
        assert frames["retransmissions"] >= 1
        assert frames["losses_recovered"] >= 1
    if "delays" not in str(inject) and all("delay" in v for v in inject.values()):
        assert frames["retransmissions"] == 0


KINDS = ("data", "tick", "ack", "request")


@settings(max_examples=12, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    plant=st.tuples(st.integers(0, 2**31), st.floats(0.01, 0.10),
                    st.sets(st.sampled_from(KINDS), min_size=1)),
    ecu=st.tuples(st.integers(0, 2**31), st.floats(0.01, 0.10),
                  st.sets(st.sampled_from(KINDS), min_size=1)),
)
def test_random_loss_duplication_and_reordering_both_ways_leave_the_run_exact(
    tmp_path_factory: pytest.TempPathFactory, reference: Path,
    plant: tuple[int, float, set[str]], ecu: tuple[int, float, set[str]],
) -> None:
    # every kind of frame, on either side: lost, sent twice, or held back to the
    # sender's next send (delayed and reordered), each with 1-10 %; the run must be
    # the loss-free one byte for byte, and the recorder complete
    def spec(seed: int, p: float, kinds: set[str]) -> str:
        return f"random@{seed}:{p:.4f}:{'+'.join(sorted(kinds))}"

    tmp = tmp_path_factory.mktemp("random")
    out = run_scenario(_scenario(tmp), bus="virtual", out_dir=tmp / "run", report=False,
                       inject={"plant": spec(*plant), "ecu": spec(*ecu)})
    assert out.status == 0, out.summary["reason"]
    _same(out.run_dir, reference)
    crit = {c["name"]: c for c in out.summary["criteria"]}
    assert crit["recorder_complete"]["passed"] and crit["recorder_complete"]["value"] == 0
    assert crit["ecu_alive"]["value"] == 0


def test_the_random_injector_really_loses_copies_and_reorders(tmp_path: Path,
                                                              reference: Path) -> None:
    # the same at 10 % on everything: the protocol had to repair, and copies arrived
    out = run_scenario(_scenario(tmp_path), bus="virtual", out_dir=tmp_path / "run",
                       report=False, inject={"plant": "random@1:0.1", "ecu": "random@2:0.1"})
    assert out.status == 0, out.summary["reason"]
    _same(out.run_dir, reference)
    frames = out.summary["frames"]
    assert frames["retransmissions"] > 10 and frames["losses_recovered"] > 5
    assert out.summary["nodes"]["plant"]["stale_frames"] + frames["repeats_in_transit"] > 0


class _Version1Ecu(threading.Thread):
    """An ECU of lockstep protocol 1 on a virtual bus: it answers every tick with a
    6-byte SIL_Ack (no digest), as that version did."""

    def __init__(self, channel: str) -> None:
        super().__init__(name="v1-ecu", daemon=True)
        self.bus = open_bus(f"virtual:{channel}")
        self.done = threading.Event()

    def run(self) -> None:
        try:
            while not self.done.is_set():
                m = self.bus.recv(0.05)
                if m is not None and m.arbitration_id == 0x7F0:
                    tick = bytes(m.data[0:4])
                    self.bus.send(can.Message(arbitration_id=0x7F1, data=tick + b"\x00\x00",
                                              is_extended_id=False))
        finally:
            self.bus.shutdown()


def test_an_ecu_of_another_protocol_version_is_one_line_and_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ecu = _Version1Ecu("v1")
    ecu.start()
    try:
        status, err = _cli(["run", str(_scenario(tmp_path)), "--ecu", "external",
                            "--bus", "virtual:v1", "--out", str(tmp_path / "o"),
                            "--no-report", "--quiet"], capsys)
    finally:
        ecu.done.set()
        ecu.join(5.0)
    assert status == 2
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert "the ECU speaks lockstep protocol 1 (SIL_Ack of 6 bytes)" in err
    assert "speaks protocol 3" in err


def test_a_plant_of_another_protocol_version_stops_the_ecu_with_one_line() -> None:
    from steer_sil.harness.nodes.lockstep import ProtocolVersionError, check_version

    v1_tick = can.Message(arbitration_id=0x7F0, data=bytes(8), is_extended_id=False)
    with pytest.raises(ProtocolVersionError, match=r"^the plant speaks lockstep protocol 1 "
                       r"\(SIL_Tick of 8 bytes\); this steer-sil speaks protocol 3 "
                       r"\(SIL_Tick of 16 bytes"):
        check_version("SIL_Tick", v1_tick, None, "the plant")
    v2_tick = can.Message(arbitration_id=0x7F0, data=bytes(12), is_extended_id=False)
    with pytest.raises(ProtocolVersionError, match=r"^the plant speaks lockstep protocol 2 "
                       r"\(SIL_Tick of 12 bytes\)"):
        check_version("SIL_Tick", v2_tick, None, "the plant")
    with pytest.raises(ProtocolVersionError, match=r"^the plant speaks lockstep protocol 2 "):
        check_version("SIL_Tick", v1_tick, 2, "the plant")
    check_version("SIL_Tick", v1_tick, 3, "the plant")  # this version: no error


def test_a_slow_peer_is_waited_for_not_retransmitted_to(tmp_path: Path, reference: Path) -> None:
    out = run_scenario(_scenario(tmp_path), bus="virtual", out_dir=tmp_path / "run",
                       report=False, inject={"ecu": "delay@12:0.4,delay@200:0.3"})
    assert out.status == 0
    _same(out.run_dir, reference)
    assert out.summary["frames"]["retransmissions"] == 0
    assert out.summary["frames"]["resent"] == 0


@pytest.mark.multiprocess
@pytest.mark.parametrize(
    "inject",
    [{"plant": "drop@5,dup@20"}, {"ecu": "drop@4,dup@9,delay@30:0.3"}],
    ids=["plant", "ecu"],
)
def test_faults_in_transit_leave_the_results_identical_processes(
    tmp_path: Path, reference: Path, inject: dict[str, str]
) -> None:
    out = run_scenario(_scenario(tmp_path), bus="udp_multicast", out_dir=tmp_path / "run",
                       report=False, inject=inject)
    assert out.status == 0, out.summary["reason"]
    _same(out.run_dir, reference)
    assert out.summary["frames"]["retransmissions"] >= 1


@pytest.mark.multiprocess
def test_lockstep_identical_with_two_hogs(tmp_path: Path, reference: Path) -> None:
    with hogs(2):
        out = run_scenario(_scenario(tmp_path), bus="udp_multicast", out_dir=tmp_path / "run",
                           report=False)
    assert out.status == 0, out.summary["reason"]
    _same(out.run_dir, reference)


# ------------------------------------------------------------------ environment errors


def test_socketcan_without_kernel_support_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    from steer_sil.harness.transport import socketcan

    monkeypatch.setattr(socketcan, "_socketcan_usable", lambda: False)
    with pytest.raises(BusUnavailableError) as e:
        check_bus(BusSpec("socketcan", "vcan0"))
    msg = str(e.value)
    assert "no SocketCAN" in msg and "modprobe vcan" in msg and "\n" not in msg


def test_socketcan_interface_missing_or_down(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    from steer_sil.harness.transport import socketcan

    monkeypatch.setattr(socketcan, "_socketcan_usable", lambda: True)
    with pytest.raises(BusUnavailableError, match=r"no network interface 'vcan7'.*"
                       r"ip link add dev vcan7 type vcan"):
        check_bus(BusSpec("socketcan", "vcan7"), sysfs_net=tmp_path)
    (tmp_path / "vcan7").mkdir()
    (tmp_path / "vcan7" / "flags").write_text("0x80\n")
    with pytest.raises(BusUnavailableError, match=r"'vcan7' is down.*ip link set up vcan7"):
        check_bus(BusSpec("socketcan", "vcan7"), sysfs_net=tmp_path)


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        status = main(argv)
    except SystemExit as e:  # a usage error found by the argument parser
        status = int(e.code or 0)
    err = capsys.readouterr().err
    return status, err


def test_cli_socketcan_on_this_kernel_exit_2(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from steer_sil.harness.transport.socketcan import _socketcan_usable

    if _socketcan_usable():  # a kernel with CAN: the interface is what is missing
        expected = "no network interface"
    else:
        expected = "no SocketCAN"
    status, err = _cli(["run", str(_scenario(tmp_path)), "--bus", "socketcan:vcan9",
                        "--out", str(tmp_path / "o")], capsys)
    assert status == 2
    assert err.startswith("error: ") and expected in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.multiprocess
def test_no_multicast_route_is_one_line_with_the_cure(tmp_path: Path) -> None:
    unshare = shutil.which("unshare")
    if unshare is None or os.geteuid() != 0:
        pytest.fail("this test needs root and unshare(1) for a network namespace without "
                    "routes", pytrace=False)
    proc = subprocess.run(
        [unshare, "--net", sys.executable, "-m", "steer_sil.harness.cli", "run",
         str(_scenario(tmp_path)), "--bus", "udp_multicast", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1
    assert "ip route add 239.0.0.0/8 dev lo" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_out_dir_problems_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scen = str(_scenario(tmp_path))
    afile = tmp_path / "afile"
    afile.write_text("x")
    status, err = _cli(["run", scen, "--bus", "virtual", "--out", str(afile)], capsys)
    assert status == 2 and "is a file" in err and err.count("\n") == 1
    full = tmp_path / "full"
    full.mkdir()
    (full / "report.png").write_text("stale")
    status, err = _cli(["run", scen, "--bus", "virtual", "--out", str(full)], capsys)
    assert status == 2 and "not empty" in err and "--overwrite" in err
    assert (full / "report.png").read_text() == "stale"  # nothing mixed, nothing lost
    status, err = _cli(["run", scen, "--bus", "virtual", "--out", "/proc/steer-sil-run"], capsys)
    assert status == 2 and "cannot be written" in err and err.count("\n") == 1
    status, err = _cli(["run", scen, "--bus", "virtual", "--out", str(full), "--overwrite",
                        "--no-report", "--quiet"], capsys)  # a folder made by hand: kept
    assert status == 2 and "not made by steer-sil" in err and err.count("\n") == 1
    assert (full / "report.png").read_text() == "stale"
    made = tmp_path / "made"
    assert _cli(["run", scen, "--bus", "virtual", "--out", str(made), "--no-report",
                 "--quiet"], capsys)[0] == 0
    (made / "report.png").write_text("stale")
    status, _ = _cli(["run", scen, "--bus", "virtual", "--out", str(made), "--overwrite",
                      "--no-report", "--quiet"], capsys)  # a run folder: emptied, run again
    assert status == 0
    assert not (made / "report.png").exists()
    assert (made / "summary.json").is_file()


def test_overwrite_never_empties_the_current_folder_its_parents_or_the_scenarios_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    scen = _scenario(work)  # the scenario file lives in the folder
    (work / "notes.txt").write_text("mine")
    monkeypatch.chdir(work)
    for out in ("", ".", str(work), str(tmp_path)):
        status, err = _cli(["run", str(scen), "--bus", "virtual", "--out", out, "--overwrite",
                            "--no-report", "--quiet"], capsys)
        assert status == 2 and err.count("\n") == 1, (out, err)
        assert "empty" in err or "current folder" in err, (out, err)
    # a run folder steer-sil made, that the scenario was then put into by hand
    run = tmp_path / "run"
    assert _cli(["run", str(scen), "--bus", "virtual", "--out", str(run), "--no-report",
                 "--quiet"], capsys)[0] == 0
    moved = run / "mine.toml"
    moved.write_text(scen.read_text())
    status, err = _cli(["run", str(moved), "--bus", "virtual", "--out", str(run), "--overwrite",
                        "--no-report", "--quiet"], capsys)
    assert status == 2 and "which this run reads" in err
    assert sorted(p.name for p in work.iterdir()) == ["notes.txt", scen.name]
    assert moved.is_file() and (work / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("argv", [["run", "x", "--mode", "fast"], ["bogus"], [],
                                  ["run", "x", "--out", ""], ["timing"]])
def test_usage_errors_are_one_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    status, err = _cli(argv, capsys)
    assert status == 2 and err.startswith("error: steer-sil") and err.count("\n") == 1, err
    assert "--help" in err and "usage:" not in err


def test_prepare_out_dir_under_a_file(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("")
    with pytest.raises(RunOutDirError, match="cannot be written"):
        prepare_out_dir(tmp_path / "f" / "run")


@pytest.mark.multiprocess
def test_a_child_that_fails_to_start_shows_its_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # an ECU class that the launcher builds (its check before the run) but that fails
    # in its own process
    (tmp_path / "child_fails.py").write_text(
        "import os\n"
        "from steer_sil.harness import systems\n"
        f"PARENT = {os.getpid()}\n"
        "class Ecu:  # the system's own ECU, but not in a process of its own\n"
        "    def __new__(cls, scenario, codec):\n"
        "        if os.getpid() != PARENT:\n"
        "            raise RuntimeError('no_such_thing_in_the_child')\n"
        "        return systems.get('eps').ecu(scenario, codec)\n", encoding="utf-8")
    scen = _scenario(tmp_path, extra='\n[ecu]\nclass = "child_fails.py:Ecu"\n')
    status, err = _cli(["run", str(scen), "--bus", "udp_multicast", "--out",
                        str(tmp_path / "o"), "--quiet"], capsys)
    assert status == 2
    assert err.startswith("error: ecu did not start") and err.count("\n") == 1, err
    assert "no_such_thing_in_the_child" in err  # the child's own error line, inline


# ------------------------------------------------------------------ no orphans, report


def _children_of(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            out |= {int(p) for p in task.read_text().split()}
        except OSError:
            continue
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _describe(pid: int) -> str:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        wchan = Path(f"/proc/{pid}/wchan").read_text()
    except OSError as exc:
        return f"{pid}: {exc}"
    return f"{pid} state {stat.split(')')[-1].split()[0]} wchan {wchan} {cmd[:160]}"


@pytest.mark.multiprocess
def test_sigkilled_launcher_leaves_no_process_and_report_rebuilds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scen = _scenario(tmp_path, duration=60.0)
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "steer_sil.harness.cli", "run", str(scen), "--bus",
         "udp_multicast", "--out", str(out), "--no-report", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )
    try:
        truth = out / "plant_truth.csv"
        deadline = time.monotonic() + 120.0
        kids: set[int] = set()
        while time.monotonic() < deadline:  # wait for the event: the plant is stepping
            kids |= _children_of(proc.pid)
            if truth.is_file() and truth.stat().st_size > 100_000 and len(kids) >= 3:
                break
            assert proc.poll() is None, "the run ended early"
            time.sleep(0.05)
        assert len(kids) == 3, kids
        proc.kill()
        proc.wait(10)
        t0 = time.monotonic()
        while any(_alive(k) for k in kids) and time.monotonic() - t0 < 5.0:
            time.sleep(0.02)
        gone_after = time.monotonic() - t0
        assert not any(_alive(k) for k in kids), (
            f"children outlived the launcher: {[_describe(k) for k in kids if _alive(k)]}")
        assert gone_after < 1.0, f"children took {gone_after:.2f} s to stop"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # the nodes closed their logs: the folder can be judged afterwards
    assert (out / "plant.json").is_file() and (out / "recorder.json").is_file()
    status = main(["report", str(out)])
    capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert status == 1 and not summary["passed"]  # it did not complete
    assert any(c["name"] == "completed" and not c["passed"] for c in summary["criteria"])
    assert summary["frames"]["in_log"] > 0


def test_a_progress_line_to_a_dead_launcher_stops_the_node_instead_of_ending_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # A SIGKILLed launcher leaves the plant's stdout a pipe nobody reads: the next
    # PROGRESS line fails with EPIPE. That must stop the node ("launcher gone", so it
    # still writes plant.json), not raise out of its loop.
    r, w = os.pipe()
    out = io.TextIOWrapper(io.FileIO(w, "w", closefd=True), line_buffering=True)
    monkeypatch.setattr(sys, "stdout", out)
    stop = StopFlag()
    write = progress_writer(stop)
    write({"sim_time_s": 0.5})  # the launcher reads: the line arrives, nothing stops
    assert os.read(r, 4096) == b'PROGRESS {"sim_time_s": 0.5}\n' and not stop.is_set()
    os.close(r)  # the launcher is gone
    write({"sim_time_s": 1.0})
    assert stop.is_set() and stop.reason == "launcher gone"
    write({"sim_time_s": 1.5})  # later lines go nowhere, without an error
    out.close()


def test_report_rebuilds_a_folder_made_by_hand(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = run_scenario(_scenario(tmp_path), bus="virtual", out_dir=tmp_path / "run",
                       report=False)
    first = json.loads((out.run_dir / "summary.json").read_text())
    (out.run_dir / "summary.json").unlink()
    assert main(["report", str(out.run_dir)]) == 0
    capsys.readouterr()
    again = json.loads((out.run_dir / "summary.json").read_text())
    assert again["criteria"] == first["criteria"]
    assert (out.run_dir / "report.png").is_file()


def test_report_of_a_folder_without_scenario(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    status, err = _cli(["report", str(tmp_path)], capsys)
    assert status == 2 and "no scenario.toml" in err


# ------------------------------------------------------------------ never silent


class _Stream:
    def __init__(self, tty: bool) -> None:
        self.tty = tty
        self.text = ""

    def isatty(self) -> bool:
        return self.tty

    def write(self, s: str) -> None:
        self.text += s

    def flush(self) -> None:
        pass


def test_progress_line_refreshes_on_a_terminal_and_prints_every_few_seconds_otherwise() -> None:
    p = {"sim_time_s": 1.0, "duration_s": 10.0, "realtime_factor": 3.0, "retransmissions": 2,
         "e2e_errors": 0}
    tty = _Stream(True)
    line = ProgressLine(tty)
    line(p)
    line(p)
    line.close()
    assert tty.text.count("\r") == 2 and tty.text.endswith("\n")
    assert "retransmissions 2" in tty.text and "realtime factor 3.00" in tty.text
    plain = _Stream(False)
    line = ProgressLine(plain, every_s=3600.0)
    line(p)
    line(p)  # within the interval: not printed again
    assert plain.text.count("\n") == 1 and "\r" not in plain.text


def test_run_prints_its_folder_first(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(_scenario(tmp_path)), "--bus", "virtual", "--out",
                 str(tmp_path / "o"), "--no-report"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"run folder: {tmp_path / 'o'}"


# ------------------------------------------------------------------ realtime


@pytest.mark.multiprocess
@pytest.mark.realtime
def test_realtime_with_two_hogs_logs_every_frame_sent(tmp_path: Path) -> None:
    # at the pace this machine keeps with the two hogs running (tests/pace.py)
    pace = realtime_pace("eps", "udp_multicast", background=lambda bus, pace: hogs(2),
                         background_key="2 hogs").require()
    with hogs(2):
        out = run_scenario(_scenario(tmp_path, duration=2.0), bus="udp_multicast",
                           mode=Mode.REALTIME, out_dir=tmp_path / "rt", report=False,
                           pace=pace)
    s = out.summary
    crit = {c["name"]: c for c in s["criteria"]}
    assert crit["recorder_complete"]["passed"], crit["recorder_complete"]
    sent = s["nodes"]["plant"]["frames_sent"] + s["nodes"]["ecu"]["frames_sent"]
    assert s["frames"]["in_log"] == sent

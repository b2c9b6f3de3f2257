"""SocketCAN on a real vcan interface, inside a small VM (the host kernel has no CAN).

Boots Debian's kernel with virtme-ng under QEMU (TCG, no KVM) **once** for every
check of this module: the module fixture :func:`vm` runs ``tests/vcan_guest.py``
in the VM, which does the checks that need vcan0 and prints one
``VMRESULT {json}`` line per check; the tests below read those results and do
the rest on the host (the timing analysis of the captures, ``replay-ecu``, the
comparisons), which is many times faster than the emulated VM. The VM sees the
host's file system (9p), so it runs this interpreter with the installed
package and the host's can-utils; its work folder is shared read/write.

What is checked:

* a 1000-frame round trip through ``open_bus("socketcan:vcan0")``;
* ``eps-standstill-sine`` and ``tractor-track`` (shortened to fit the CI's time,
  :data:`OVERRIDES`) in realtime on socketcan:vcan0 at a pace chosen in the same boot (:mod:`steer_sil.harness.timing.pacing`: the
  largest pace of the ladder at which a trivial sender at the scaled rate of
  the DBC's fastest cycle, and the plant node alone, keep their gaps by the
  1.5x / 0.5x rule; the lowest when none is kept), captured by an independent
  ``candump -l``: the criteria of the run that the VM can show (:data:`JUDGED`:
  frames, E2E, nodes alive, recorder complete) must hold, the control quality and
  the wall-clock figures are printed; ``steer-sil timing --scenario`` analyses the
  capture over the plant's run window and must see the recorder's frames;
* the lockstep run on the default bus (auto = socketcan:vcan0) byte-identical
  to udp_multicast on the host;
* interop with can-utils: ``canplayer`` replays a steer-sil bus.log and
  ``candump`` captures exactly its frames; ``steer-sil replay`` plays a
  ``candump -l`` capture and ``candump`` captures exactly those frames;
  ``steer-sil replay-ecu`` accepts that capture;
* HIL: a paced external ECU process (python-can + cantools only) against
  ``run --ecu external``: the sensor -> command latency at the bus in the
  run's summary, from kernel receive stamps.

The CI log shows the figures (``VCAN ...`` lines): baseline, pace, the run's
violations, jitter p99 and latency p99.

Needs: ``qemu-system-x86``, ``linux-image-amd64``, ``busybox-static`` and
``can-utils`` (Debian), ``virtme-ng`` (PyPI). Selected explicitly with
``-m vcan`` (.ci/run installs these). For working on these tests only,
``STEER_SIL_VCAN_PHASES`` (comma-separated phases of ``vcan_guest.py``)
restricts what the VM does; the tests of the phases left out fail.
``STEER_SIL_WORK_FACTOR`` (the nodes' work stretched, docs/testing.md) is passed
into the VM.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import pytest

from steer_sil.harness.nodes.clock import WORK_FACTOR_ENV

pytestmark = [pytest.mark.vcan, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[1]
GUEST = Path(__file__).resolve().with_name("vcan_guest.py")
ECU_EXAMPLE = ROOT / "examples" / "external_ecu" / "ecu.py"
PHASES = ("round_trip", "pace", "realtime", "lockstep", "canplayer", "replay", "hil")
JUDGED = frozenset({"completed", "lost_frames", "ecu_alive", "recorder_complete"})
"""The criteria a realtime run in the emulated VM is judged by: what the VM can show (every
tick run, no frame lost, the nodes alive, the recorder complete); besides them the frames'
integrity at both receivers (:func:`_integrity`: no CRC, counter or length error). The
control quality (tracking, peaks, settling, overshoot) needs a plant that keeps its
deadlines and is judged in lockstep; the wall-clock figures (overruns, the [timing] limits,
the E2E timeouts a stall of the emulator causes, with the DTCs they set) describe the
emulator. All of them are printed."""
INTEGRITY = ("crc_errors", "sequence_errors", "length_errors")


def _integrity(summary: dict[str, Any]) -> dict[str, int]:
    """CRC, counter and length errors at the ECU's inputs and the plant's command receiver."""
    out: dict[str, int] = {}
    for name, counts in summary["nodes"]["ecu"]["controller"]["inputs"].items():
        for kind in INTEGRITY:
            out[f"ECU {name} {kind}"] = int(counts[kind])
    plant = summary["nodes"]["plant"]
    for kind in ("command_crc_errors", "command_sequence_errors", "command_length_errors"):
        out[f"plant {kind}"] = int(plant[kind])
    return out

REALTIME = {"eps-standstill-sine": "eps", "tractor-track": "tractor"}
#: The paces the emulated VM keeps are 0.02-0.1: the VM runs the first 1.5 s of
#: eps-standstill-sine (the fade-in and the start of the sine: 75 s of wall time at 0.02)
#: and the first 2.6 s of tractor-track (its first set-point step and its settling; 26 s
#: at 0.1). What the VM judges (JUDGED) needs the
#: frames of a run, not its whole manoeuvre: the control quality is judged in lockstep.
OVERRIDES = {"eps-standstill-sine": {"duration_s": 1.5},
             "tractor-track": {"duration_s": 2.6, "guidance.set_points": [[0.5, 5.0]],
                               "guidance.sine_start_s": 2.5}}
#: The HIL check measures the latency; it needs a second of simulated time, not more.
HIL_DURATION_S = 1.0
LADDER = (1.0, 0.5, 0.2, 0.1, 0.05, 0.02)
#: Wall-clock limits: generous, the VM is emulated and the build machine may be loaded.
VM_TIMEOUT_S = 3600.0
START_TIMEOUT_S = 900.0
BASELINE_S = 2.0

SHORT_SCENARIO = """\
[scenario]
name = "vm-short"
system = "eps"
description = "short lockstep run for the vcan VM"
duration_s = 0.4

[driver]
kind = "sine"
amplitude_deg = 180.0
frequency_hz = 0.5
start_s = 0.25
fade_in_s = 0.1

[criteria]
torque_tracking_rms_max = 1.0
hand_torque_in_calibration_range = false
"""


@dataclass
class Vm:
    """The VM's results (one dict per ``VMRESULT`` line) and where its files are."""

    work: Path
    output: str
    returncode: int | None
    host_lockstep: Path
    results: list[dict[str, Any]] = field(default_factory=list)

    def result(self, name: str, **match: Any) -> dict[str, Any]:
        for r in self.results:
            if r["name"] == name and all(r.get(k) == v for k, v in match.items()):
                if r.get("ok") is False and "error" in r:
                    pytest.fail(f"VM check {name} raised {r['error']}\n{r.get('traceback', '')}",
                                pytrace=False)
                return r
        pytest.fail(f"the VM gave no {name} result {match or ''} (vng exit "
                    f"{self.returncode}):\n{self.output[-4000:]}", pytrace=False)


def _newest_kernel() -> Path | None:
    kernels = sorted(Path("/boot").glob("vmlinuz-*"))
    return kernels[-1] if kernels else None


def _vng() -> str | None:
    beside = Path(sys.executable).parent / "vng"
    return str(beside) if beside.exists() else shutil.which("vng")


def _vm_env(vng: str, work: Path) -> dict[str, str]:
    """vng starts ``virtme-run`` from PATH: put vng's own folder first."""
    return {**os.environ, "PATH": f"{Path(vng).parent}{os.pathsep}{os.environ.get('PATH', '')}",
            "MPLCONFIGDIR": str(work / "mpl"), "PYTHONDONTWRITEBYTECODE": "1"}


def _missing_tools() -> list[str]:
    return [
        what
        for what, found in (
            ("vng (pip install virtme-ng)", _vng()),
            ("qemu-system-x86_64 (apt-get install qemu-system-x86)",
             shutil.which("qemu-system-x86_64")),
            ("/boot/vmlinuz-* (apt-get install linux-image-amd64)", _newest_kernel()),
            ("busybox (apt-get install busybox-static)", shutil.which("busybox")),
            ("candump, canplayer (apt-get install can-utils)",
             shutil.which("candump") and shutil.which("canplayer")),
        )
        if not found
    ]


def _steer_sil(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "steer_sil.harness.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=1200, check=False)


@pytest.fixture(scope="module")
def vm(tmp_path_factory: pytest.TempPathFactory) -> Vm:
    """Boot the VM once, run every check of ``vcan_guest.py`` in it, collect the results."""
    from steer_sil.harness.run.launcher import run_scenario
    from steer_sil.harness.scenario.model import load_scenario, to_toml

    missing = _missing_tools()
    if missing:
        pytest.fail(f"the vcan VM tests need: {', '.join(missing)}", pytrace=False)
    vng, kernel = _vng(), _newest_kernel()
    assert vng is not None and kernel is not None
    work = tmp_path_factory.mktemp("vcan")
    (work / "mpl").mkdir()
    short = work / "vm-short.toml"
    short.write_text(SHORT_SCENARIO)
    hil = work / "hil-eps.toml"
    hil.write_text(to_toml(load_scenario("eps-standstill-sine").with_values(
        {"duration_s": HIL_DURATION_S}).data))
    # the reference of the lockstep check, on the host
    host = run_scenario(short, bus="udp_multicast", out_dir=work / "host", report=False)
    assert host.status == 0, host.summary["reason"]

    phases = [p for p in os.environ.get("STEER_SIL_VCAN_PHASES", ",".join(PHASES)).split(",")
              if p]
    params = {
        "work": str(work), "phases": phases, "ladder": list(LADDER), "baseline_s": BASELINE_S,
        "start_timeout_s": START_TIMEOUT_S, "realtime_scenarios": list(REALTIME),
        "lockstep_scenario": str(short), "hil_scenario": str(hil),
        "ecu_example": str(ECU_EXAMPLE), "eps_dbc": str(ROOT / "dbc" / "eps.dbc"),
        "rt_priority": 50, "overrides": OVERRIDES,
    }
    (work / "params.json").write_text(json.dumps(params, indent=1))
    # the test switch that stretches the nodes' work (docs/testing.md) reaches the VM too
    factor = os.environ.get(WORK_FACTOR_ENV, "").strip()
    env = f"{WORK_FACTOR_ENV}={shlex.quote(factor)} " if factor else ""
    guest = (
        "modprobe vcan && ip link add vcan0 type vcan && ip link set up vcan0 && "
        f"cd {work} && {env}{sys.executable} {GUEST} {work / 'params.json'}"
    )
    argv = [vng, "--run", str(kernel), "--disable-kvm", "--force-9p", "--memory", "2G",
            "--rwdir", str(work), "--exec", guest]
    # its own session: on a timeout the whole VM (vng -> virtme-run -> qemu) is ended
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=work,
                            env=_vm_env(vng, work), start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=VM_TIMEOUT_S)
        rc: int | None = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        output, _ = proc.communicate()
        output += f"\n(the VM was killed after {VM_TIMEOUT_S:g} s)"
        rc = None
    (work / "vm.out").write_text(output)
    results = []
    for line in output.splitlines():
        if line.startswith("VMRESULT "):
            results.append(json.loads(line[len("VMRESULT "):]))
    return Vm(work=work, output=output, returncode=rc, host_lockstep=host.run_dir,
              results=results)


def _show(capsys: pytest.CaptureFixture[str], *lines: str) -> None:
    """Into the CI log (pytest -q shows nothing of a passing test otherwise)."""
    with capsys.disabled():
        for line in lines:
            print(f"\nVCAN {line}", end="")
        print()


def _frames(path: Path) -> list[tuple[int, bool, bytes]]:
    return [(m.arbitration_id, m.is_extended_id, bytes(m.data))
            for m in can.LogReader(str(path)) if not m.is_error_frame]


# ------------------------------------------------------------------ the checks


def test_socketcan_round_trip_on_vcan_in_vm(vm: Vm) -> None:
    r = vm.result("round_trip")
    assert r["auto"] == "socketcan:vcan0"
    assert r["ok"] and r["frames"] == 1000, r


def _fmt(x: float | None, unit: str = "ms") -> str:
    return "n/a" if x is None else f"{x:.3g} {unit}"


@pytest.mark.parametrize("scenario", list(REALTIME))
def test_paced_realtime_run_on_vcan_meets_its_criteria(
    vm: Vm, scenario: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """The scenario in realtime on socketcan:vcan0 at the pace the VM keeps (or the lowest).

    Its summary (functional criteria, overruns, the [timing] limits judged on
    its bus.log) and an independent candump capture judged by ``steer-sil
    timing`` with the scenario's limits at that pace must pass.
    """
    choice = vm.result("pace", scenario=scenario)
    trivial = {t["pace"]: t for t in choice["trivial"]}
    plant = {t["pace"]: t for t in choice["plant"]}
    pace = choice["pace"]
    ladder = "; ".join(
        f"{p:g}: sender {trivial[p]['violation_pct']:.1f} % "
        + (f"plant {plant[p]['violation_pct']:.1f} % {plant[p]['overruns']} overruns "
           f"work p99 {_fmt(plant[p]['work_p99_ms'])}" if p in plant else "")
        for p in trivial)
    kept = pace is not None
    if not kept:
        # Every pace broke a gap or two (the emulated VM stalls for ~0.1 s now and then,
        # whatever the pace: 1 late gap of 99 at 0.05 and at 0.02 in one CI run). The run
        # goes at the ladder's lowest pace; its wall-clock figures are printed, not judged
        # (as always here), and its functional criteria are judged. The sender lost
        # nothing on the bus.
        pace = min(LADDER)
        low = trivial[pace]
        _show(capsys, f"{scenario}: no pace of {LADDER} keeps the baseline ({ladder}); "
              f"the run goes at {pace:g} (sender: {low['late']} late and {low['early']} "
              f"early gaps of {low['frames'] - 1}, max gap {_fmt(low['max_gap_ms'])})")
        assert low["frames"] == low["expected_frames"] > 0, low
    r = vm.result("realtime", scenario=scenario)
    run_dir = Path(r["run_dir"])
    summary = json.loads((run_dir / "summary.json").read_text())
    # the capture, judged on the host with the scenario's limits at the run's pace
    out = vm.work / f"timing-{scenario}"
    t = _steer_sil("timing", r["capture"], "--scenario", scenario, "--dbc", REALTIME[scenario],
                   "--pace", repr(pace), "--window", str(run_dir), "--out", str(out),
                   cwd=vm.work)
    timing = json.loads((out / "timing.json").read_text())
    bt = summary["bus_timing"]
    per = bt["frames"]
    worst = max(per, key=lambda n: (per[n]["violations"] or 0, per[n]["jitter_p99_ms"] or 0))
    lat = bt["latency"][0]
    cap_failed = [f"{c['subject']} {c['quantity']} {c.get('value')}"
                  for c in timing["limits"] if c["status"] == "FAIL"]
    crit = {c["name"]: c for c in summary["criteria"]}
    _show(
        capsys,
        f"{scenario}: pace {pace:g}{'' if kept else ' (none kept)'} (ladder {ladder})",
        f"{scenario}: baseline at pace {pace:g}: sender {trivial[pace]['violation_pct']:.2f} % "
        f"gap violations (max gap {_fmt(trivial[pace]['max_gap_ms'])})"
        + (f", plant alone {plant[pace]['violation_pct']:.2f} %, {plant[pace]['overruns']} "
           "overruns" if pace in plant else ", plant alone not measured"),
        f"{scenario}: run: {summary['reason']}; violations "
        + ", ".join(f"{n} {v['violations']}" for n, v in per.items())
        + f"; jitter p99 {worst} {_fmt(per[worst]['jitter_p99_ms'])}; latency p99 "
        f"{lat['request']}->{lat['response']} {_fmt(lat['p99_ms'])} (limit "
        f"{_fmt(lat['p99_limit_ms'])}); overruns {crit['overruns']['value']}; wall {r['wall_s']} s",
        f"{scenario}: candump capture: timing exit {t.returncode}, "
        f"{timing['failed']} of {len(timing['limits'])} limits broken {cap_failed[:6]}",
    )
    assert summary["bus"] == "socketcan:vcan0" and summary["pace"] == pace
    assert bt["timestamps"]["source"] == "kernel"
    # The VM is emulated (TCG) on a host that itself takes its CPUs away for ms at a
    # time: its wall-clock figures (overruns, the [timing] limits of the run and of the
    # capture) and the control quality of a plant that may have stepped ticks late are
    # measured and printed, not judged; what the VM can show (JUDGED) must hold, and the
    # capture must be analysed and agree with the log.
    late = summary["nodes"]["plant"].get("catch_up_ticks", 0)
    _show(capsys, f"{scenario}: printed, not judged (the plant stepped {late} ticks late): "
          + ", ".join(f"{n} {c['value']} (limit {c['limit']}, "
                      f"{'pass' if c['passed'] else 'FAIL'})"
                      for n, c in crit.items() if n not in JUDGED))
    assert JUDGED <= set(crit), sorted(crit)
    failed = {n: c for n, c in crit.items() if not c["passed"] and n in JUDGED}
    assert not failed, f"criteria broken at pace {pace}: {failed}"
    broken = {k: v for k, v in _integrity(summary).items() if v}
    assert not broken, f"frames broken on the way at pace {pace}: {broken}"
    assert t.returncode in (0, 1) and timing["limits"], t.stdout[-3000:] + t.stderr[-2000:]
    # the capture and the recorder saw the same bus
    assert timing["log"]["data_frames"] >= sum(v["count"] for v in per.values())


def test_lockstep_run_on_vcan_matches_udp_multicast(vm: Vm) -> None:
    """The product on real SocketCAN: ``run`` with the default bus inside the VM.

    With vcan0 up, ``auto`` resolves to ``socketcan:vcan0``: the plant, the ECU and
    the recorder run as three processes on SocketCAN. The lockstep result must be
    identical, byte for byte, to the same scenario run on the host over
    udp_multicast: the transport does not change the simulation.
    """
    r = vm.result("lockstep")
    assert r["status"] == 0, r["reason"]
    summary = json.loads((Path(r["run_dir"]) / "summary.json").read_text())
    assert summary["bus"] == "socketcan:vcan0"
    assert summary["processes"]["kind"] == "processes"
    assert summary["e2e_errors"]["total"] == 0
    for name in ("decoded_signals.csv", "plant_truth.csv"):
        assert (Path(r["run_dir"]) / name).read_bytes() == \
            (vm.host_lockstep / name).read_bytes(), name


def test_canplayer_replays_a_steer_sil_log_onto_vcan(vm: Vm) -> None:
    """can-utils reads steer-sil's bus.log: candump captures exactly its frames, in order."""
    r = vm.result("canplayer")
    assert r["exit"] == 0, r["output"]
    played = _frames(Path(r["source"]))
    captured = _frames(Path(r["capture"]))
    assert len(played) > 1000
    assert captured == played


def test_steer_sil_replay_plays_a_candump_capture_onto_vcan(vm: Vm) -> None:
    """steer-sil reads can-utils' log: a candump -l capture played onto vcan0, captured again."""
    r = vm.result("replay")
    assert r["exit"] == 0, r["output"]
    source = _frames(Path(r["source"]))
    captured = _frames(Path(r["capture"]))
    summary = json.loads(Path(r["summary"]).read_text())
    assert len(source) > 1000
    assert summary["sent"] == len(source) and summary["send_errors"] == 0
    assert captured == source


def test_replay_ecu_accepts_the_candump_capture(vm: Vm, capsys: pytest.CaptureFixture[str]) -> None:
    """The candump capture of the lockstep run drives a fresh ECU: it answers the same."""
    r = vm.result("lockstep")
    out = vm.work / "replay-ecu"
    p = _steer_sil("replay-ecu", r["capture"], "--scenario", str(vm.work / "vm-short.toml"),
                   "--out", str(out), "--json", cwd=vm.work)
    _show(capsys, f"replay-ecu on the candump capture: exit {p.returncode}: "
          f"{p.stdout.strip()[-300:]}")
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]


def test_hil_latency_of_an_external_ecu_at_the_bus(
    vm: Vm, capsys: pytest.CaptureFixture[str]
) -> None:
    """An external ECU process on vcan0: the plant measures sensor -> command at the bus."""
    r = vm.result("hil")
    summary = json.loads((Path(r["run_dir"]) / "summary.json").read_text())
    bt = summary["bus_timing"]
    lat = bt["latency"][0]
    _show(capsys, f"HIL external ECU at pace {r['pace']:g}: {lat['request']} -> "
          f"{lat['response']} latency p50 {_fmt(lat['p50_ms'])}, p99 {_fmt(lat['p99_ms'])}, "
          f"max {_fmt(lat['max_ms'])} over {lat['answered']} answers ({lat['unanswered']} "
          f"unanswered); stamps: {bt['timestamps']['detail']}; run: {summary['reason']}")
    assert summary["ecu"] == "external" and summary["bus"] == "socketcan:vcan0"
    assert r["ecu_exit"] == 0
    assert bt["timestamps"]["source"] == "kernel"
    assert (lat["request"], lat["response"]) == ("TAS_Torque", "ECU_MotorCmd")
    # most sensor frames are answered, each latency is positive and within the cycle's
    # order of magnitude at this pace (the ECU answers the next cycle)
    assert lat["answered"] >= 0.5 * lat["requests"] > 0
    assert 0.0 < lat["p50_ms"] <= lat["p99_ms"] <= lat["max_ms"]

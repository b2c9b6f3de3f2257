"""What runs inside the vcan VM of ``tests/test_vcan_vm.py`` (one boot for every check).

Started as ``python vcan_guest.py PARAMS.json`` after ``vcan0`` is up. Each
check prints one machine-readable line ``VMRESULT {json}`` (and appends it to
``results.jsonl`` in the work folder) as soon as it is done, so that one
failing check does not hide the others. Everything that needs no SocketCAN
(the timing analysis of the captures, ``replay-ecu``, the comparisons) is left
to the host, which is many times faster than the emulated VM.

Checks (``phases`` in the parameters):

``round_trip``
    1000 frames through :func:`~steer_sil.harness.transport.open_bus` on vcan0.
``pace``
    Per realtime scenario: the pace ladder (:mod:`steer_sil.harness.timing.pacing`);
    at each pace the trivial sender at the scaled rate of the DBC's fastest
    cycle and the plant node alone; the chosen pace is the largest at which
    both keep their gaps (and the plant does not overrun).
``realtime``
    Per realtime scenario: ``run_scenario(..., bus="socketcan:vcan0",
    mode=realtime, pace=P)`` with an independent ``candump -l`` capture.
``lockstep``
    The short lockstep scenario on the default bus (``auto`` = socketcan:vcan0),
    with a capture.
``canplayer``
    can-utils ``canplayer`` replays the lockstep run's bus.log; a capture.
``replay``
    ``steer-sil replay`` plays the lockstep capture onto vcan0; a capture.
``hil``
    The example external ECU (``examples/external_ecu/ecu.py``, python-can +
    cantools only) in realtime at the pace (its ``--pace``) and
    ``run_scenario(..., external_ecu=True)``.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

T0 = time.monotonic()
CANDUMP_RCVBUF = 16 << 20


def log(text: str) -> None:
    print(f"[guest {time.monotonic() - T0:7.1f} s] {text}", flush=True)


class Guest:
    def __init__(self, params: dict[str, Any]) -> None:
        self.p = params
        self.work = Path(params["work"])
        self.results = self.work / "results.jsonl"

    def emit(self, name: str, **payload: Any) -> None:
        payload = {"name": name, "t_s": round(time.monotonic() - T0, 1), **payload}
        line = json.dumps(payload, default=str)
        with self.results.open("a", encoding="utf-8") as fh:
            fh.write(line + "\n")
        print("VMRESULT " + line, flush=True)

    @contextlib.contextmanager
    def check(self, name: str) -> Iterator[None]:
        log(f"{name} ...")
        try:
            yield
        except Exception as e:  # reported, the next check still runs
            self.emit(name, ok=False, error=f"{type(e).__name__}: {e}",
                      traceback=traceback.format_exc()[-3000:])
        log(f"{name} done")


# ------------------------------------------------------------------ candump


def _can_receivers() -> int:
    """Receivers registered on vcan0 (``/proc/net/can/rcvlist_all``)."""
    try:
        text = Path("/proc/net/can/rcvlist_all").read_text()
    except OSError:
        return 0
    return sum(1 for line in text.splitlines() if line.strip().startswith("vcan0"))


class Candump:
    """``candump -l`` on vcan0 into its own folder, until :meth:`stop`."""

    def __init__(self, folder: Path, timeout_s: float) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        before = _can_receivers()
        self.out = (folder / "candump.stdout").open("wb")
        self.proc = subprocess.Popen(
            ["candump", "-l", "-d", "-r", str(CANDUMP_RCVBUF), "vcan0"], cwd=folder,
            stdin=subprocess.DEVNULL, stdout=self.out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout_s
        while _can_receivers() <= before:  # its socket is bound: nothing is missed
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"candump did not open vcan0 (exit {self.proc.poll()})")
            time.sleep(0.05)

    def stop(self) -> Path:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(60.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.out.close()
        logs = sorted(self.folder.glob("candump-*.log"))
        if len(logs) != 1:
            raise RuntimeError(f"expected one candump log in {self.folder}, got {logs}")
        return logs[0]

    def drops(self) -> str:
        return (self.folder / "candump.stdout").read_text(errors="replace").strip()[-500:]


# ------------------------------------------------------------------ checks


def round_trip(g: Guest) -> None:
    import can

    from steer_sil.harness.transport import open_bus, parse_bus_spec

    n = int(g.p.get("round_trip_frames", 1000))
    with open_bus("socketcan:vcan0") as tx, open_bus("socketcan:vcan0") as rx:
        for i in range(n):
            tx.send(can.Message(arbitration_id=0x123, data=i.to_bytes(4, "little"),
                                is_extended_id=False))
        got = []
        while len(got) < n:
            msg = rx.recv(timeout=5.0)
            if msg is None:
                break
            got.append(int.from_bytes(msg.data, "little"))
    g.emit("round_trip", ok=got == list(range(n)), frames=len(got),
           auto=str(parse_bus_spec("auto")))


def choose(g: Guest, scenario: str) -> float | None:
    from steer_sil.harness import systems
    from steer_sil.harness.scenario.model import load_scenario
    from steer_sil.harness.timing.pacing import (
        PaceChoice,
        choose_pace,
        fastest_rate_hz,
        measure_baseline,
        measure_plant,
    )
    from steer_sil.harness.transport import open_bus

    scen = load_scenario(scenario)
    codec = systems.codec_for(systems.get(scen.system))
    rate = fastest_rate_hz(codec)
    ladder = [float(x) for x in g.p["ladder"]]
    seconds = float(g.p["baseline_s"])
    prio = int(g.p.get("rt_priority", 50))
    trivial: list[Any] = []
    plant: list[Any] = []

    sensor_s = codec.cycle_time_s(systems.get(scen.system).row_message)

    def both(pace: float) -> Any:
        t = measure_baseline(tx, rx, rate * pace, seconds, rt_priority=prio)
        trivial.append((pace, t))
        if not t.kept:
            return t
        # at least 20 sensor frames
        n = measure_plant(tx, rx, scen, pace, max(seconds, 20.0 * sensor_s / pace),
                          rt_priority=prio)
        plant.append((pace, n))
        return n

    with open_bus("socketcan:vcan0") as tx, open_bus("socketcan:vcan0") as rx:
        choice = choose_pace(both, rate, ladder)
    t_table = PaceChoice(None, rate, tuple(trivial)).format().rsplit("\n", 1)[0]
    p_table = PaceChoice(None, 1000.0, tuple(plant)).format().rsplit("\n", 1)[0]
    log(f"{scenario}: trivial sender\n{t_table}\nplant node alone\n{p_table}\n"
        f"pace {choice.pace}")
    g.emit("pace", scenario=scenario, pace=choice.pace, base_rate_hz=rate,
           trivial=[{"pace": p, **c.to_dict()} for p, c in trivial],
           plant=[{"pace": p, **c.to_dict()} for p, c in plant])
    return choice.pace


def realtime(g: Guest, scenario: str, pace: float) -> None:
    from steer_sil.harness.nodes.node import Mode
    from steer_sil.harness.run.launcher import run_scenario
    from steer_sil.harness.scenario.model import load_scenario

    stem = Path(scenario).stem
    out = g.work / f"rt-{stem}"
    scen = load_scenario(scenario)
    overrides = g.p.get("overrides", {}).get(scenario)
    if overrides:
        scen = scen.with_values(overrides)
    cap = Candump(g.work / f"cap-{stem}", float(g.p["start_timeout_s"]))
    t = time.monotonic()
    try:
        r = run_scenario(scen, bus="socketcan:vcan0", mode=Mode.REALTIME, pace=pace,
                         out_dir=out, report=False, overwrite=True,
                         start_timeout_s=float(g.p["start_timeout_s"]))
    finally:
        capture = cap.stop()
    g.emit("realtime", scenario=scenario, pace=pace, overrides=overrides, status=r.status,
           run_dir=str(out),
           capture=str(capture), candump=cap.drops(), wall_s=round(time.monotonic() - t, 1),
           reason=r.summary["reason"])


def lockstep(g: Guest) -> None:
    from steer_sil.harness.run.launcher import run_scenario

    out = g.work / "vm"
    cap = Candump(g.work / "cap-lockstep", float(g.p["start_timeout_s"]))
    try:
        r = run_scenario(g.p["lockstep_scenario"], out_dir=out, report=False, overwrite=True,
                         start_timeout_s=float(g.p["start_timeout_s"]))
    finally:
        capture = cap.stop()
    g.emit("lockstep", status=r.status, run_dir=str(out), capture=str(capture),
           bus=r.summary["bus"], reason=r.summary["reason"], candump=cap.drops())


def canplayer(g: Guest) -> None:
    log_path = g.work / "vm" / "bus.log"
    cap = Candump(g.work / "cap-canplayer", float(g.p["start_timeout_s"]))
    try:
        proc = subprocess.run(["canplayer", "-I", str(log_path)], capture_output=True,
                              text=True, timeout=600, check=False)
    finally:
        capture = cap.stop()
    g.emit("canplayer", exit=proc.returncode, output=(proc.stdout + proc.stderr)[-1000:],
           source=str(log_path), capture=str(capture), candump=cap.drops())


def replay(g: Guest) -> None:
    source = next((g.work / "cap-lockstep").glob("candump-*.log"))
    cap = Candump(g.work / "cap-replay", float(g.p["start_timeout_s"]))
    summary = g.work / "replay-summary.json"
    out = io.StringIO()
    try:  # in this process: it has imported steer-sil already (a new one takes ~15 s here)
        from steer_sil.harness.cli.main import main as cli

        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            rc = cli(["replay", str(source), "--bus", "socketcan:vcan0", "--max-gap", "0.005",
                      "--summary", str(summary)])
    finally:
        capture = cap.stop()
    g.emit("replay", exit=rc, output=out.getvalue()[-1500:],
           source=str(source), capture=str(capture), summary=str(summary),
           candump=cap.drops())


def hil(g: Guest, pace: float) -> None:
    from steer_sil.harness.nodes.node import Mode
    from steer_sil.harness.run.launcher import run_scenario

    out = g.work / "hil"
    stderr = (g.work / "hil-ecu.stderr").open("w")
    # the example ECU (python-can + cantools only) on its own paced 1 ms schedule
    ecu = subprocess.Popen(
        [sys.executable, g.p["ecu_example"], "--bus", "socketcan:vcan0", "--mode", "realtime",
         "--dbc", g.p["eps_dbc"], "--pace", repr(pace), "--rt-priority", "50",
         "--start-timeout", "1200", "--peer-timeout", "600"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=stderr, text=True)
    try:
        assert ecu.stdout is not None
        line = ecu.stdout.readline().strip()
        if line != "READY":
            raise RuntimeError(f"the external ECU did not start: {line!r}")
        r = run_scenario(g.p["hil_scenario"], bus="socketcan:vcan0", mode=Mode.REALTIME,
                         pace=pace, out_dir=out, report=False, overwrite=True,
                         external_ecu=True, start_timeout_s=float(g.p["start_timeout_s"]))
        try:
            ecu_rc: int | None = ecu.wait(120.0)
        except subprocess.TimeoutExpired:
            ecu_rc = None
    finally:
        if ecu.poll() is None:
            ecu.kill()
            ecu.wait()
        if ecu.stdout is not None:
            ecu.stdout.close()
        stderr.close()
    g.emit("hil", status=r.status, run_dir=str(out), pace=pace, ecu_exit=ecu_rc,
           reason=r.summary["reason"])


def main(params_file: str) -> int:
    g = Guest(json.loads(Path(params_file).read_text()))
    os.environ.setdefault("MPLCONFIGDIR", str(g.work / "mpl"))
    phases = set(g.p["phases"])
    g.emit("env", cpus=os.cpu_count(), kernel=os.uname().release, python=sys.version.split()[0])
    if "round_trip" in phases:
        with g.check("round_trip"):
            round_trip(g)
    paces: dict[str, float | None] = {}
    for scenario in g.p["realtime_scenarios"]:
        if "pace" in phases:
            with g.check("pace"):
                paces[scenario] = choose(g, scenario)
        # no pace kept (the emulated VM stalls now and then at any pace): the run goes at
        # the ladder's lowest, where the wall-clock figures are printed, not judged
        pace = paces.get(scenario) or min(g.p["ladder"])
        if "realtime" in phases:
            with g.check("realtime"):
                realtime(g, scenario, float(pace))
    if "lockstep" in phases:
        with g.check("lockstep"):
            lockstep(g)
    if "canplayer" in phases:
        with g.check("canplayer"):
            canplayer(g)
    if "replay" in phases:
        with g.check("replay"):
            replay(g)
    if "hil" in phases:
        # the EPS pace; without one (none kept) the ladder's lowest: the check measures the
        # latency, it judges no timing limit
        pace = paces.get(g.p["realtime_scenarios"][0]) or min(g.p["ladder"])
        with g.check("hil"):
            hil(g, float(pace))
    g.emit("done")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))

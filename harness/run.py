"""``steer-sil run``: plant and ECU side by side, a recorder, and the run folder.

On ``socketcan`` and ``udp_multicast`` the plant, the ECU and the recorder are
three OS processes (``steer-sil plant|ecu|record``, started with this Python);
on ``virtual`` they are threads of this process (python-can's virtual bus only
connects buses of one process). The launcher starts the recorder, then the
ECU, then the plant, each after the previous one has reported its bus open
(``READY`` on its stdout), waits for the plant to finish, lets the ECU and
recorder end on the plant's ``SIL_Control`` stop frame, and then builds the run
folder (ARCHITECTURE.md, "Run folder")::

    scenario.toml          the scenario as run
    bus.log                every frame (can-utils candump format, python-can writer)
    decoded_signals.csv    every signal, one row per cycle
    plant_truth.csv        plant internal states, one row per tick
    plant.json ecu.json recorder.json   node reports (counts, timing)
    *.stderr.log           each process's stderr
    summary.json           scenario, mode, bus, times, frames, E2E, metrics, criteria
    report.png             plots

Ctrl-C or SIGTERM: the children get SIGTERM, close their files and bus and
exit; any child still alive after a grace period is killed; every child is
reaped; the summary records the interruption. Exit status: 0 pass, 1 fail,
2 usage/configuration error, 130 interrupted.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import IO, Any

from steer_sil.harness.analysis import analyse
from steer_sil.harness.codec import Codec
from steer_sil.harness.node import Mode, StopFlag, announce_ready, install_stop_handlers, write_json
from steer_sil.harness.scenario import Scenario, ScenarioError, load_scenario
from steer_sil.harness.transport import DEFAULT_UDP_PORT, BusSpec, open_bus, parse_bus_spec

__all__ = ["RunError", "RunOutcome", "default_run_dir", "node_main", "run_scenario"]

DT_S = 1e-3
READY_TIMEOUT_S = 30.0
GRACE_S = 5.0
RT_PRIORITY = 50
"""Default SCHED_FIFO priority of plant and ECU in realtime mode (asked for, if permitted)."""


class RunError(RuntimeError):
    """A run could not be carried out (a node failed to start, ...)."""


class RunOutcome:
    """Result of :func:`run_scenario`: exit status, run folder and summary."""

    def __init__(self, status: int, run_dir: Path, summary: dict[str, Any]) -> None:
        self.status = status
        self.run_dir = run_dir
        self.summary = summary


def _free_udp_port() -> int:
    """A UDP port that is free on this host right now (the kernel's pick)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("", 0))
        port: int = sock.getsockname()[1]
        return port


def default_run_dir(scen: Scenario, root: Path = Path("runs")) -> Path:
    """``runs/<scenario>-<UTC timestamp>/`` (unique)."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S")
    base = root / f"{scen.name}-{stamp}"
    path, n = base, 1
    while path.exists():
        n += 1
        path = Path(f"{base}-{n}")
    return path


# ---------------------------------------------------------------------------- nodes


def node_main(
    role: str,
    *,
    scenario: str | None,
    bus: str | None,
    mode: Mode,
    out_dir: Path,
    ready: bool,
    log_path: Path | None = None,
    rt_priority: int = RT_PRIORITY,
) -> int:
    """Body of ``steer-sil plant|ecu|record``: one node on a bus until the run ends.

    Returns the process exit status: 0 normal end, 1 the run ended abnormally
    (peer lost), 130 interrupted.
    """
    from steer_sil.ecu.process import EcuNode
    from steer_sil.harness.recorder import Recorder
    from steer_sil.plant.process import PlantNode

    scen = load_scenario(scenario) if scenario is not None else None
    spec = parse_bus_spec(bus)
    out_dir.mkdir(parents=True, exist_ok=True)
    stop = StopFlag()
    install_stop_handlers(stop)
    b = open_bus(spec)
    status = 0
    try:
        if ready:
            announce_ready(role)
        if role == "plant":
            assert scen is not None
            pres = PlantNode(b, scen, mode, out_dir, stop, dt_s=DT_S, rt_priority=rt_priority).run()
            write_json(out_dir / "plant.json", pres.to_dict())
            status = 0 if pres.end_reason == "end of scenario" else 1
        elif role == "ecu":
            assert scen is not None
            eres = EcuNode(b, scen, mode, stop, dt_s=DT_S, rt_priority=rt_priority).run()
            write_json(out_dir / "ecu.json", eres.to_dict())
        elif role == "record":
            rres = Recorder(b, log_path or out_dir / "bus.log", mode, stop, dt_s=DT_S).run()
            write_json(out_dir / "recorder.json", rres.to_dict())
        else:  # pragma: no cover - guarded by argparse choices
            raise ValueError(f"unknown node role {role!r}")
    finally:
        b.shutdown()
    if stop.reason in ("SIGINT", "SIGTERM"):
        return 130
    return status


# ---------------------------------------------------------------------------- launcher


class _Child:
    def __init__(self, name: str, argv: Sequence[str], run_dir: Path) -> None:
        self.name = name
        self.stderr: IO[bytes] = (run_dir / f"{name}.stderr.log").open("wb")
        self.proc = subprocess.Popen(
            list(argv),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self.stderr,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )

    def wait_ready(self, timeout: float) -> None:
        assert self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        deadline = time.monotonic() + timeout
        buf = b""
        while time.monotonic() < deadline:
            r, _, _ = select.select([fd], [], [], 0.1)
            if r:
                chunk = os.read(fd, 4096)
                if not chunk:
                    break
                buf += chunk
                if b"READY" in buf:
                    return
            elif self.proc.poll() is not None:
                break
        raise RunError(
            f"{self.name} did not start (exit status {self.proc.poll()}); "
            f"see {self.name}.stderr.log"
        )

    def terminate(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)

    def reap(self, timeout: float) -> int:
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.terminate()
            try:
                rc = self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                rc = self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self.stderr.close()
        return rc


def _run_processes(
    spec: BusSpec, mode: Mode, run_dir: Path, scen_file: Path, interrupted: StopFlag,
    rt_priority: int,
) -> dict[str, int]:
    base = [sys.executable, "-m", "steer_sil.harness.cli"]
    common = ["--bus", str(spec), "--mode", mode.value, "--out", str(run_dir), "--ready"]
    rt = ["--rt-priority", str(rt_priority)]
    children: list[_Child] = []
    codes: dict[str, int] = {}
    try:
        rec = _Child("recorder", [*base, "record", *common], run_dir)
        children.append(rec)
        rec.wait_ready(READY_TIMEOUT_S)
        ecu = _Child("ecu", [*base, "ecu", "--scenario", str(scen_file), *common, *rt], run_dir)
        children.append(ecu)
        ecu.wait_ready(READY_TIMEOUT_S)
        plant = _Child(
            "plant", [*base, "plant", "--scenario", str(scen_file), *common, *rt], run_dir
        )
        children.append(plant)
        plant.wait_ready(READY_TIMEOUT_S)
        while plant.proc.poll() is None:
            if interrupted.wait(0.05):
                for c in children:
                    c.terminate()
                break
        codes["plant"] = plant.reap(GRACE_S * 4)
        codes["ecu"] = ecu.reap(GRACE_S)
        codes["recorder"] = rec.reap(GRACE_S)
    finally:
        for c in children:  # whatever happened: nobody is left behind
            if c.name not in codes:
                c.terminate()
                codes[c.name] = c.reap(GRACE_S)
    return codes


def _run_threads(
    spec: BusSpec, mode: Mode, run_dir: Path, scen: Scenario, interrupted: StopFlag
) -> dict[str, int]:
    from steer_sil.ecu.process import EcuNode
    from steer_sil.harness.recorder import Recorder
    from steer_sil.plant.process import PlantNode

    buses = [open_bus(spec) for _ in range(3)]
    stops = [StopFlag() for _ in range(3)]
    codes: dict[str, int] = {}
    results: dict[str, Any] = {}
    try:
        rec = Recorder(buses[0], run_dir / "bus.log", mode, stops[0], dt_s=DT_S)
        ecu = EcuNode(buses[1], scen, mode, stops[1], dt_s=DT_S, allow_self_kill=False)
        plant = PlantNode(buses[2], scen, mode, run_dir, stops[2], dt_s=DT_S)

        def body(name: str, node: Any) -> None:
            results[name] = node.run()

        threads = [
            threading.Thread(target=body, args=("recorder", rec), daemon=True),
            threading.Thread(target=body, args=("ecu", ecu), daemon=True),
        ]
        for th in threads:
            th.start()
        watcher_done = threading.Event()

        def watch() -> None:
            while not watcher_done.is_set():
                if interrupted.wait(0.05):
                    for s in stops:
                        s.set(interrupted.reason)
                    return

        w = threading.Thread(target=watch, daemon=True)
        w.start()
        body("plant", plant)
        watcher_done.set()
        for th in threads:
            th.join(GRACE_S)
            if th.is_alive():
                for s in stops:
                    s.set("plant ended")
                th.join(GRACE_S)
        for name in ("plant", "ecu", "recorder"):
            if name in results:
                write_json(run_dir / f"{'plant' if name == 'plant' else name}.json",
                           results[name].to_dict())
                codes[name] = 0
            else:
                codes[name] = -1
    finally:
        for b in buses:
            b.shutdown()
    return codes


def run_scenario(
    scenario: str | Path,
    *,
    bus: str | None = None,
    mode: Mode = Mode.LOCKSTEP,
    out_dir: Path | None = None,
    report: bool = True,
    handle_signals: bool = True,
    rt_priority: int = RT_PRIORITY,
    shared_port: bool = False,
) -> RunOutcome:
    """Run a scenario and build its run folder.

    On ``udp_multicast`` with python-can's default port, the run's processes
    use a private port (a free one picked per run) unless ``shared_port``: two
    runs on one host (or a run beside the test suite) never hear each other.
    An explicitly chosen non-default port is used as given.

    Raises
    ------
    ScenarioError, BusSpecError
        Configuration errors (the CLI maps them to exit status 2).
    """
    scen = load_scenario(scenario)
    spec = parse_bus_spec(bus)
    if spec.interface == "udp_multicast" and spec.port == DEFAULT_UDP_PORT and not shared_port:
        spec = dataclasses.replace(spec, port=_free_udp_port())
    run_dir = out_dir if out_dir is not None else default_run_dir(scen)
    run_dir.mkdir(parents=True, exist_ok=True)
    scen_file = run_dir / "scenario.toml"
    src = Path(scen.source)
    if src.is_file():
        scen_file.write_text(src.read_text(encoding="utf-8"), encoding="utf-8")
    else:
        from importlib import resources

        scen_file.write_text(
            (resources.files("steer_sil.harness.scenarios") / f"{scen.name}.toml").read_text(
                encoding="utf-8"
            ),
            encoding="utf-8",
        )
    load_scenario(scen_file)  # the copy must load as the original did

    interrupted = StopFlag()
    old: dict[int, Any] = {}
    if handle_signals and threading.current_thread() is threading.main_thread():

        def handler(signum: int, frame: FrameType | None) -> None:
            interrupted.set("SIGINT" if signum == signal.SIGINT else "SIGTERM")

        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, handler)
    t0 = time.perf_counter()
    try:
        if spec.interface == "virtual":
            codes = _run_threads(spec, mode, run_dir, scen, interrupted)
        else:
            codes = _run_processes(spec, mode, run_dir, scen_file, interrupted, rt_priority)
    finally:
        for signum, h in old.items():
            signal.signal(signum, h)
    launcher_wall = time.perf_counter() - t0

    codec = Codec({"tractor": "tractor", "ebus": "ebus"}.get(scen.system, "eps"))
    part, data = analyse(run_dir, scen, mode, DT_S, codec)
    criteria = part["criteria"]
    passed = all(c["passed"] for c in criteria) and not interrupted.is_set()
    failed = [c["name"] for c in criteria if not c["passed"]]
    plant_info = part["nodes"].get("plant", {})
    if interrupted.is_set():
        reason = f"interrupted ({interrupted.reason})"
    elif passed:
        reason = "all criteria passed"
    else:
        reason = "failed: " + ", ".join(failed)
        end = plant_info.get("end_reason")
        if end and end != "end of scenario":
            reason += f"; {end}"
    ecu_rc = codes.get("ecu")
    if ecu_rc is not None and ecu_rc < 0 and spec.interface != "virtual":
        sig_name = signal.Signals(-ecu_rc).name
        reason += f"; ECU process ended by signal {-ecu_rc} ({sig_name})"
    summary: dict[str, Any] = {
        "scenario": {"name": scen.name, "description": scen.description, "source": scen.source},
        "mode": mode.value,
        "bus": str(spec),
        "passed": passed,
        "reason": reason,
        "launcher_wall_time_s": launcher_wall,
        **{k: v for k, v in part.items() if k != "nodes"},
        "processes": {
            "kind": "threads" if spec.interface == "virtual" else "processes",
            "exit_status": codes,
        },
        "nodes": part["nodes"],
        "scenario_definition": scen.to_dict(),
    }
    if scen.compare is not None and not interrupted.is_set():
        other = run_scenario(
            scen.compare.scenario, bus=bus, mode=mode, out_dir=run_dir / "compare",
            report=report, handle_signals=handle_signals, rt_priority=rt_priority,
            shared_port=shared_port,
        )
        o = other.summary
        mine = summary["metrics"]["hand_torque_peak_Nm"]
        theirs = o["metrics"]["hand_torque_peak_Nm"]
        summary["metrics"]["hand_torque_peak_both_Nm"] = {
            scen.name: mine, o["scenario"]["name"]: theirs,
        }
        summary["comparison"] = {
            "scenario": o["scenario"]["name"],
            "run_dir": str(other.run_dir),
            "passed": o["passed"],
            "hand_torque_peak_Nm": theirs,
            "hand_torque_ratio": mine / theirs if theirs else None,
        }
    write_json(run_dir / "summary.json", summary)
    if report:
        from steer_sil.harness.report import write_report

        write_report(run_dir / "report.png", data, summary, mode, DT_S, scen)
    status = 130 if interrupted.is_set() else (0 if passed else 1)
    return RunOutcome(status, run_dir, summary)


__all__ += ["ScenarioError"]

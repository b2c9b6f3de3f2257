"""``steer-sil run``: plant and ECU side by side, a recorder, and the run folder.

On ``socketcan`` and ``udp_multicast`` the plant, the ECU and the recorder are
three OS processes (``steer-sil plant|ecu|record``, started with this Python);
on ``virtual`` they are threads of this process (python-can's virtual bus only
connects buses of one process). With ``ecu="external"`` no ECU is started: the
plant waits for any ECU on the bus (docs/protocol.md).

Start-up: the recorder, then the ECU, then the plant, each after the previous
one has reported its bus open (``READY`` on its stdout); each wait ends at once
when the child has exited (its stderr's last lines are shown) and otherwise
after ``start_timeout_s``, which is long enough for a slow VM. The plant reports
its progress on its stdout; the launcher shows one refreshing line on a
terminal (every few seconds otherwise). When the plant has ended, the ECU ends
on the plant's stop frame; then the recorder is asked to stop and drains what
the bus still holds; then the run folder is analysed (docs/architecture.md, "Run
folder")::

    scenario.toml          the scenario as run
    bus.log                every frame once (candump format by default)
    retransmissions.log    lockstep: frames sent again and protocol requests
    decoded_signals.csv    every signal, one row per cycle
    plant_truth.csv        plant internal states, one row per tick
    plant.json ecu.json recorder.json   node reports (counts, timing)
    *.stderr.log           each process's stderr
    summary.json           strict JSON, versioned (schema: summary.schema.json)
    report.png             the system's panels

No orphans: every child reads a pipe from the launcher on its stdin and stops
(closing its files) when the pipe ends, so a launcher killed by SIGKILL leaves
nothing behind; ``steer-sil report RUN_DIR`` then rebuilds the summary.
Ctrl-C or SIGTERM: the children are stopped and reaped; the summary records
the interruption. Exit status: 0 pass, 1 fail, 2 usage/configuration/
environment error, 130 interrupted.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import datetime as _dt
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import FrameType
from typing import IO, Any, Protocol

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: run folders are not locked
    fcntl = None  # type: ignore[assignment]

from steer_sil.harness import systems
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.sil import NO_RUN, draw_run_id
from steer_sil.harness.faults.inject import ecu_kill, recorder_kill
from steer_sil.harness.nodes import spawn
from steer_sil.harness.nodes.clock import try_realtime_priority, work_factor
from steer_sil.harness.nodes.ecu import (
    EcuNode,
    ecu_class_spec,
    load_ecu_class,
    make_ecu,
)
from steer_sil.harness.nodes.lockstep import PEER_TIMEOUT_S, ProtocolVersionError
from steer_sil.harness.nodes.node import (
    Lifeline,
    Mode,
    StopFlag,
    announce_ready,
    install_stop_handlers,
    progress_writer,
    write_json,
)
from steer_sil.harness.nodes.plant import PlantNode
from steer_sil.harness.nodes.plant_core import ecu_outputs, plant_outputs
from steer_sil.harness.nodes.recorder import LOGICAL_CHANNEL, Recorder, channel_name
from steer_sil.harness.run.summary import (
    DT_S,
    _ecu_label,
    build_summary,
    write_outputs,
)
from steer_sil.harness.scenario.model import Scenario, ScenarioError, load_scenario, to_toml
from steer_sil.harness.systems.base import System
from steer_sil.harness.timing.build import build_spec
from steer_sil.harness.timing.limits import TimingLimitsError, limits_from_dict
from steer_sil.harness.timing.spec import TimingConfigError
from steer_sil.harness.transport import (
    BusSpec,
    capabilities,
    check_bus,
    open_bus,
    parse_bus_spec,
    private_spec,
)
from steer_sil.harness.transport.io import recv_ready
from steer_sil.harness.transport.sendpath import TransportFaults
from steer_sil.harness.xcp.can import XcpCanSettings
from steer_sil.harness.xcp.ecu import XcpUnavailableError, xcp_for_steps, xcp_values

__all__ = [
    "DEFAULT_START_TIMEOUT_S",
    "LOG_FORMATS",
    "MAX_PACE",
    "RUN_MARKER",
    "AnalysisInterruptedError",
    "Cancel",
    "RunError",
    "RunOutDirError",
    "RunOutcome",
    "default_run_dir",
    "mark_run_dir",
    "node_main",
    "prepare_out_dir",
    "release_run_dir",
    "run_scenario",
]

DEFAULT_START_TIMEOUT_S = 120.0

MAX_PACE = 100.0
"""The fastest ``--pace``: simulated seconds per wall second (a 1 kHz tick every 10 µs)."""
"""How long a child may take to open its bus (a software-emulated VM needs tens of s)."""
RT_PRIORITY = 50
"""Default SCHED_FIFO priority of plant and ECU in realtime mode (asked for, if permitted)."""

Progress = Callable[[Mapping[str, Any]], None]


EXIT_PROTOCOL = 2
"""Exit status of a node whose peer speaks another version of the lockstep protocol."""


class RunError(RuntimeError):
    """A run could not be carried out (a node failed to start, ...): exit status 2."""


class AnalysisInterruptedError(KeyboardInterrupt):
    """SIGINT or SIGTERM after the nodes had finished, while the run was analysed.

    The logs are complete and no partial output stands (each is written under a
    temporary name): ``steer-sil report RUN`` writes the summary and the report.
    A :class:`KeyboardInterrupt`, so that nothing catching ``Exception`` stops it;
    the CLI prints its one line and exits with status 130.
    """

    def __init__(self, signal_name: str, run_dir: Path) -> None:
        super().__init__(
            f"interrupted by {signal_name} while analysing {str(run_dir)!r}; its logs are "
            f"complete: `steer-sil report {run_dir}` writes summary.json and report.png")


#: Free bytes below which the disk of a run folder counts as full after the nodes ended.
DISK_FULL_BYTES = 64 * 1024


class Cancel(Protocol):
    """What :func:`run_scenario` asks whether the run is to stop (an event)."""

    def is_set(self) -> bool:
        """Whether the run is to stop."""
        ...


class _CancelWatch:
    """A thread that raises the run's stop flag once ``cancel`` is set."""

    def __init__(self, cancel: Cancel, flag: StopFlag, poll_s: float = 0.5) -> None:
        self._done = threading.Event()

        def watch() -> None:
            while not self._done.wait(poll_s):
                try:
                    if cancel.is_set():
                        flag.set("cancelled")
                        return
                except Exception:  # the event's owner is gone (a lost scheduler): go on
                    return

        self._thread = threading.Thread(target=watch, name="cancel-watch", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """End the thread."""
        self._done.set()
        self._thread.join(5.0)


def _check_before_run(scen: Scenario, ecu_class: type | None, *, external_ecu: bool,
                      in_process: bool) -> None:
    """Every scenario-level setting that is used only later, checked before any folder or
    process is made: the ``[timing]`` limits against the system's DBC, the ``[compare]``
    scenario, the ECU class (given, or the scenario's ``[ecu] class``).

    Raises
    ------
    ScenarioError
        One line naming the scenario, the table and what was wrong.
    """
    system = systems.get(scen.system)
    codec = systems.codec_for(system)
    if scen.timing is not None:
        try:
            build_spec(codec.db, limits_from_dict(scen.timing, f"{scen.source}: [timing]"))
        except TimingLimitsError as e:
            raise ScenarioError(str(e)) from None
        except TimingConfigError as e:
            raise ScenarioError(f"{scen.source}: [timing]: {e}") from None
    if scen.compare is not None:
        try:
            load_scenario(scen.compare.scenario)
        except ScenarioError as e:
            raise ScenarioError(f"{scen.source}: [compare] scenario: {e}") from None
    _check_xcp_steps(scen, system, codec)
    if not external_ecu:
        make_ecu(system, scen, codec, ecu_class)  # imports and builds it: fails early, clearly
        if ecu_class is not None and not in_process:
            ecu_class_spec(ecu_class)  # the ECU process must be able to import it


def _check_xcp_steps(scen: Scenario, system: System, codec: Codec) -> None:
    """The ``[[diag]]`` XCP steps: the matrix has XCP frames, the ECU an A2L with each
    value (one line naming the step otherwise)."""
    steps = [(i, s) for i, s in enumerate(scen.diag) if s.xcp is not None]
    if not steps:
        return
    if xcp_for_steps(scen, codec) is None:
        raise ScenarioError(f"{scen.source}: diag.{steps[0][0]}.xcp: the system's matrix has "
                            "no XCP_Req/XCP_Resp frames")
    try:
        resolve = xcp_values(make_ecu(system, scen, codec))
        for i, step in steps:
            try:
                resolve(*step.xcp_download)
            except (XcpUnavailableError, ValueError) as e:
                raise ScenarioError(f"{scen.source}: diag.{i}.xcp: {e}") from None
    except XcpUnavailableError as e:
        raise ScenarioError(f"{scen.source}: diag.{steps[0][0]}.xcp: {e}") from None


def _check_disk_left(run_dir: Path) -> None:
    """A run whose disk filled up while the nodes wrote is an environment error."""
    try:
        free = shutil.disk_usage(run_dir).free
    except OSError:
        return
    if free < DISK_FULL_BYTES:
        raise RunError(
            f"the disk holding {str(run_dir)!r} is full ({free} bytes free): the nodes could "
            "not write their logs; expected room for the run (free space and run it again)")


def _write_failure(run_dir: Path, e: OSError, codes: Mapping[str, int]) -> str:
    """The one line for an OS error while the results of a run were written."""
    what = (f"cannot write {str(e.filename)!r}" if e.filename
            else f"cannot write the results of {str(run_dir)!r}")
    complete = all(c in (0, 1) for c in codes.values()) and all(
        (run_dir / f).is_file() for f in ("plant.json", "recorder.json"))
    cure = (f"the logs are complete: free the space (or fix the folder) and run "
            f"`steer-sil report {run_dir}`" if complete
            else "the run's logs are incomplete: fix that and run it again")
    return f"{what}: {e.strerror or e}; {cure}"


def _check_work_factor() -> None:
    """A bad ``STEER_SIL_WORK_FACTOR`` (the nodes' test switch) or ``STEER_SIL_SPAWN`` is a
    usage error: exit 2."""
    try:
        work_factor()
        spawn.use_fork(os.environ)
    except ValueError as e:
        raise RunError(str(e)) from None


class RunOutDirError(RunError, ValueError):
    """``--out`` names a file, an unwritable folder, or a non-empty one without overwrite."""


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


RUN_MARKER = ".steer-sil-run"
"""The file every run folder holds from its start: ``--overwrite`` empties only a
folder that holds it, that is one that steer-sil made."""


def _overwrite_refusal(path: Path, keep: Sequence[Path]) -> str | None:
    """Why ``--overwrite`` must not empty ``path`` (None: it may)."""
    here = path.resolve()
    cwd = Path.cwd().resolve()
    if here == cwd or here in cwd.parents:
        return "is the current folder or one of its parents"
    for k in keep:
        kept = Path(k).resolve()
        if here == kept or here in kept.parents:
            return f"holds {str(k)!r}, which this run reads"
    if not (path / RUN_MARKER).is_file():
        return (f"was not made by steer-sil (it has no {RUN_MARKER} marker); "
                "empty or delete it yourself")
    return None


def prepare_out_dir(path: Path, *, overwrite: bool = False, keep: Sequence[Path] = (),
                    lock: bool = False) -> Path:
    """Create the run folder, refusing what would mix or lose runs.

    Parameters
    ----------
    path
        The run folder.
    overwrite
        Empty ``path`` first when it is not empty. Only a folder steer-sil made
        (one holding :data:`RUN_MARKER`) is emptied; never the current folder,
        one of its parents, or a folder holding one of ``keep``.
    keep
        Files the run reads (its scenario file): a folder holding one is never emptied.
    lock
        Hold an exclusive lock on the folder (its marker) until :func:`release_run_dir`:
        a second run into the same folder is refused while the first writes there.

    Raises
    ------
    RunOutDirError
        ``path`` is a file; cannot be created or written; is a non-empty folder
        and ``overwrite`` is False; or ``overwrite`` is refused (see above).
    """
    if path.exists() and not path.is_dir():
        raise RunOutDirError(f"--out {str(path)!r} is a file; expected a folder for the run")
    if path.is_dir() and any(path.iterdir()):
        if not overwrite:
            raise RunOutDirError(
                f"--out {str(path)!r} is not empty; expected a new or empty folder "
                "(--overwrite empties a run folder steer-sil made)")
        refusal = _overwrite_refusal(path, keep)
        if refusal is not None:
            raise RunOutDirError(f"--overwrite refused: {str(path)!r} {refusal}")
        if lock:  # another run writing there keeps its folder
            _lock_run_dir(path)
        for entry in path.iterdir():
            if entry.name == RUN_MARKER:
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
    try:
        mark_run_dir(path)
    except OSError as e:
        raise RunOutDirError(
            f"--out {str(path)!r} cannot be written: {e.strerror or e}; expected a "
            "writable folder") from None
    if lock and path.resolve() not in _HELD:
        _lock_run_dir(path)
    return path


def mark_run_dir(path: Path) -> None:
    """Make ``path`` (and its parents) a folder steer-sil made: it gets :data:`RUN_MARKER`.

    For the folders that hold a run's files without :func:`prepare_out_dir` (a
    campaign variant that raised before its run began), so that ``--overwrite`` and
    a campaign's re-run may empty them later.
    """
    path.mkdir(parents=True, exist_ok=True)
    marker = path / RUN_MARKER
    if not marker.exists():
        marker.write_text(
            "steer-sil run folder: `steer-sil run --overwrite` may empty it\n", encoding="utf-8")


_HELD: dict[Path, int] = {}
"""Run folders this process writes into, with the descriptor of their locked marker."""


def _lock_run_dir(path: Path) -> None:
    """Hold an exclusive lock on the folder's marker while the run writes there."""
    if fcntl is None:  # pragma: no cover - not on POSIX
        return
    key = path.resolve()
    if key in _HELD:
        raise RunOutDirError(f"--out {str(path)!r} is in use by another run of this process")
    fd = os.open(path / RUN_MARKER, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise RunOutDirError(
            f"--out {str(path)!r} is in use by another run; expected a folder no other run "
            "writes into") from None
    _HELD[key] = fd


def release_run_dir(path: Path) -> None:
    """Let other runs use ``path`` again (the end of :func:`run_scenario`)."""
    fd = _HELD.pop(path.resolve(), None)
    if fd is not None:
        os.close(fd)


#: Formats of the bus log besides candump ``bus.log`` (``run --log-format``): the
#: suffixes python-can's ``can.Logger`` writes without extra packages.
LOG_FORMATS = ("asc", "blf", "trc", "csv")

# ---------------------------------------------------------------------------- nodes


def _die_with_parent() -> None:
    """Linux: get SIGTERM when the launcher dies (besides the stdin lifeline)."""
    if sys.platform != "linux":
        return
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG


def _ecu_ids(system: System, codec: Codec) -> set[int]:
    """Ids the ECU of a run sends (the DBC's senders; ``SIL_*`` excluded)."""
    return {codec.frame_id(n) for n in ecu_outputs(system, codec)}


def node_main(
    role: str,
    *,
    scenario: str | None,
    bus: str | None,
    mode: Mode,
    out_dir: Path,
    ready: bool,
    log_path: Path | None = None,
    also_logs: Sequence[Path] = (),
    rt_priority: int = RT_PRIORITY,
    pace: float = 1.0,
    peer_pid: int | None = None,
    peer_timeout_s: float | None = None,
    lifeline: bool = False,
    batch: bool = False,
    progress: bool = False,
    inject: str = "",
    stop_on_control: bool = True,
    system_name: str | None = None,
    ecu_class_path: str | None = None,
    incarnation: int = 0,
    wait_go: bool = False,
    run_id: int | None = None,
    xcp: XcpCanSettings | None = None,
) -> int:
    """Body of ``steer-sil plant|ecu|record``: one node on a bus until the run ends.

    With ``wait_go`` (and ``lifeline``) the node opens its bus, says READY and
    waits for the launcher's ``GO`` line before it runs: the launcher starts
    every node at once and lets the plant go once the others are ready.
    ``run_id``: the run's ``RunId`` (None: the plant draws one, the ECU and the
    recorder adopt the first one they hear). ``xcp``: the ECU serves XCP on CAN
    with these settings (:class:`~steer_sil.harness.nodes.ecu.EcuNode`).

    Returns the process exit status: 0 normal end, 1 the run ended abnormally
    (peer lost), :data:`EXIT_PROTOCOL` (2) the peer speaks another version of the
    lockstep protocol, 130 interrupted (signal, or the launcher gone).
    """

    if lifeline:
        _die_with_parent()
    _check_work_factor()
    scen = load_scenario(scenario) if scenario is not None else None
    spec = parse_bus_spec(bus)
    out_dir.mkdir(parents=True, exist_ok=True)
    stop = StopFlag()
    install_stop_handlers(stop)
    watch = Lifeline(stop).start() if lifeline else None
    faults = TransportFaults(inject)
    timeout = PEER_TIMEOUT_S if peer_timeout_s is None else peer_timeout_s
    name = scen.system if scen is not None else system_name
    system = systems.get(name) if name is not None else None
    codec = systems.codec_for(system) if system is not None else None
    b = open_bus(spec, batch=batch)
    status = 0
    try:
        node: Any
        if role == "plant":
            assert scen is not None and system is not None
            if not (out_dir / "scenario.toml").exists():
                (out_dir / "scenario.toml").write_text(to_toml(scen.data), encoding="utf-8")
            report = progress_writer(stop)
            node = PlantNode(b, scen, mode, out_dir, stop, dt_s=DT_S, system=system,
                             codec=codec, peer_pid=peer_pid, peer_timeout_s=timeout,
                             rt_priority=rt_priority, pace=pace,
                             progress=report if progress else None, faults=faults,
                             run_id=run_id)
        elif role == "ecu":
            assert scen is not None and system is not None

            cls = load_ecu_class(ecu_class_path) if ecu_class_path else None
            node = EcuNode(b, scen, mode, stop, dt_s=DT_S, system=system, codec=codec,
                           ecu_class=cls, peer_timeout_s=timeout, rt_priority=rt_priority,
                           pace=pace, faults=faults, incarnation=incarnation,
                           run_id=run_id or NO_RUN,
                           xcp=xcp if xcp is not None else xcp_for_steps(scen, codec))
        elif role == "record":
            if codec is None:
                codec = systems.codec_for(systems.get(systems.DEFAULT))
            plant_ids = None
            if system is not None:
                sil_plant = {codec.frame_id(n) for n in ("SIL_Tick", "SIL_Control")}
                plant_ids = {codec.frame_id(n) for n in plant_outputs(system, codec)} | sil_plant
            if mode is Mode.REALTIME and rt_priority:
                try_realtime_priority(max(1, rt_priority - 10))

            kill = recorder_kill(scen) if scen is not None else None
            node = Recorder(b, log_path or out_dir / "bus.log", mode, stop, dt_s=DT_S,
                            codec=codec, plant_ids=plant_ids,
                            channel=channel_name(spec),
                            stop_on_control=stop_on_control,
                            kill_at_s=kill.start_s if kill is not None else None, pace=pace,
                            also=also_logs, run_id=run_id or NO_RUN,
                            ecu_ids=_ecu_ids(system, codec) if system is not None else None,
                            diag_in_segments=scen is not None and bool(scen.diag))
        else:  # pragma: no cover - guarded by argparse choices
            raise ValueError(f"unknown node role {role!r}")
        if ready:
            announce_ready(role)
        if wait_go and watch is not None and not watch.wait_go():
            return 130  # stopped before the run began: nothing was sent
        try:
            res = node.run()
        except ProtocolVersionError as e:  # the peer speaks another version: one line
            sys.stderr.write(f"{e}\n")
            return EXIT_PROTOCOL
        data = res.to_dict()
        if role == "plant":
            assert system is not None
            data.update(mode=mode.value, dt_s=DT_S, pace=pace, bus=str(spec), system=system.name)
            status = 0 if res.end_reason == "end of scenario" else 1
        write_json(out_dir / f"{'recorder' if role == 'record' else role}.json", data)
    finally:
        b.shutdown()
    if stop.reason in ("SIGINT", "SIGTERM", "launcher gone"):
        sys.stderr.write(f"error: {stop.reason}: the {role} stopped before the end of the run; "
                         f"what it did is in {out_dir}\n")
        return 130
    return status


# ---------------------------------------------------------------------------- launcher


def _tail(path: Path, lines: int = 6) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(line.strip() for line in text[-lines:] if line.strip())


class _Child:
    """One node process, with a lifeline on its stdin and its stdout read by a thread."""

    def __init__(self, name: str, argv: Sequence[str], run_dir: Path,
                 on_line: Callable[[str], None] | None = None, log_name: str | None = None
                 ) -> None:
        self.name = name
        self.stderr_path = run_dir / f"{log_name or name}.stderr.log"
        self.stderr: IO[bytes] = self.stderr_path.open("wb")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        # a new interpreter imports what this process imports (user ECU classes, test
        # modules); a forked node has them already (harness/nodes/spawn.py)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        self.proc = spawn.start(list(argv), self.stderr, env)
        self.ready = threading.Event()
        self._on_line = on_line
        self._reader = threading.Thread(target=self._read, name=f"{name}-stdout", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            line = raw.decode("utf-8", "replace").strip()
            if line.startswith("READY"):
                self.ready.set()
            elif self._on_line is not None:
                self._on_line(line)

    def wait_ready(self, timeout: float) -> None:
        """Until the child has opened its bus; RunError at once if it exits first."""
        deadline = time.monotonic() + timeout
        while not self.ready.wait(0.05):
            rc = self.proc.poll()
            if rc is not None:
                self.ready.wait(0.2)
                if self.ready.is_set():
                    return
                self.stderr.flush()
                tail = _tail(self.stderr_path)
                raise RunError(f"{self.name} did not start (exit status {rc})"
                               + (f": {tail}" if tail else "")
                               + f"; see {self.stderr_path}")
            if time.monotonic() > deadline:
                raise RunError(f"{self.name} did not open its bus within {timeout:g} s "
                               f"(--start-timeout); see {self.stderr_path}")

    def tell(self, line: str) -> None:
        """Write a line to the child's lifeline (``STOP``)."""
        if self.proc.stdin is not None and self.proc.poll() is None:
            with contextlib.suppress(OSError, ValueError):
                self.proc.stdin.write((line + "\n").encode())
                self.proc.stdin.flush()

    def terminate(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)

    def reap(self, timeout: float) -> int:
        """Wait for the exit (SIGTERM, then SIGKILL after ``timeout`` each)."""
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.terminate()
            try:
                rc = self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                rc = self.proc.wait()
        self._reader.join(2.0)
        for fh in (self.proc.stdin, self.proc.stdout):
            if fh is not None:
                with contextlib.suppress(OSError):
                    fh.close()
        self.stderr.close()
        return rc


@dataclasses.dataclass
class _Launch:
    spec: BusSpec
    mode: Mode
    run_dir: Path
    rt_priority: int
    pace: float
    start_timeout_s: float
    peer_timeout_s: float | None
    external_ecu: bool
    batch: bool
    inject: Mapping[str, str]
    ecu_class: type | None
    ecu_restart_after_s: float | None = None
    log_formats: tuple[str, ...] = ()
    run_id: int = NO_RUN

    def also_logs(self) -> list[Path]:
        """The logs written beside bus.log (``--log-format``)."""
        return [self.run_dir / f"bus.{fmt}" for fmt in self.log_formats]


def _run_processes(
    launch: _Launch, scen_file: Path, interrupted: StopFlag, progress: Progress | None
) -> dict[str, int]:
    base: list[str] = []  # steer-sil's command line after the program name
    lau = launch
    common = ["--bus", str(lau.spec), "--mode", lau.mode.value, "--out", str(lau.run_dir),
              "--ready", "--lifeline", "--pace", repr(lau.pace), "--run-id", str(lau.run_id)]
    if lau.batch:
        common.append("--batch")
    if lau.peer_timeout_s is not None:
        common += ["--peer-timeout", repr(lau.peer_timeout_s)]
    rt = ["--rt-priority", str(lau.rt_priority)]
    scen = ["--scenario", str(scen_file)]
    children: list[_Child] = []
    codes: dict[str, int] = {}

    def on_plant_line(line: str) -> None:
        if progress is not None and line.startswith("PROGRESS "):
            with contextlib.suppress(ValueError):
                progress(json.loads(line[9:]))

    def inject(name: str) -> list[str]:
        spec = lau.inject.get(name, "")
        return ["--inject", spec] if spec else []

    try:
        also = [a for path in lau.also_logs() for a in ("--also", str(path))]
        # The three start at once (each imports for a while). The ECU and the plant open
        # their buses and wait for GO: the ECU gets it once the recorder listens, the
        # plant once the ECU does too, so nothing is sent before its listeners are there.
        rec = _Child("recorder", [*base, "record", *scen, *common, *rt, "--no-stop-on-control",
                                  *also], lau.run_dir)
        children.append(rec)
        ecu: _Child | None = None
        peer: list[str] = []
        ecu_argv: list[str] = []
        if not lau.external_ecu:
            ecu_argv = [*base, "ecu", *scen, *common, *rt, *inject("ecu")]
            if lau.ecu_class is not None:
                ecu_argv += ["--ecu-class", ecu_class_spec(lau.ecu_class)]
            ecu = _Child("ecu", [*ecu_argv, "--wait-go"], lau.run_dir)
            children.append(ecu)
            peer = ["--peer-pid", str(ecu.proc.pid)]
        plant = _Child("plant", [*base, "plant", *scen, *common, *rt, *peer, "--progress",
                                 "--wait-go", *inject("plant")], lau.run_dir,
                       on_line=on_plant_line)
        children.append(plant)
        rec.wait_ready(lau.start_timeout_s)
        if ecu is not None:
            ecu.wait_ready(lau.start_timeout_s)
            ecu.tell("GO")
        plant.wait_ready(lau.start_timeout_s)
        plant.tell("GO")
        restart = lau.ecu_restart_after_s
        while plant.proc.poll() is None:
            if interrupted.wait(0.05):
                for c in children:
                    c.terminate()
                break
            if restart is not None and ecu is not None and ecu.proc.poll() is not None:
                # the scenario killed the ECU and starts it again (docs/faults.md): in
                # realtime restart_after_s later on the clock, in lockstep at once (the
                # plant takes it back at the restart time of simulated time)
                codes["ecu.0"] = ecu.reap(5.0)
                if lau.mode is Mode.REALTIME and interrupted.wait(restart / lau.pace):
                    break
                ecu = _Child("ecu", [*ecu_argv, "--incarnation", "1"], lau.run_dir,
                             log_name="ecu.1")
                children.append(ecu)
                ecu.wait_ready(lau.start_timeout_s)
                restart = None
        codes["plant"] = plant.reap(60.0)
        if ecu is not None:
            codes["ecu"] = ecu.reap(30.0)
        rec.tell("STOP")
        codes["recorder"] = rec.reap(120.0)
        for c in children:
            if codes.get(c.name) == EXIT_PROTOCOL:
                raise RunError(_tail(c.stderr_path, 1) or f"{c.name}: lockstep protocol "
                               "version mismatch")
    finally:
        for c in children:  # whatever happened: nobody is left behind
            if c.name not in codes:
                c.tell("STOP")
                c.terminate()
                codes[c.name] = c.reap(10.0)
    return codes


def _run_threads(
    launch: _Launch, scen: Scenario, interrupted: StopFlag, progress: Progress | None
) -> dict[str, int]:
    lau = launch
    system = systems.get(scen.system)
    codec = systems.codec_for(system)
    names = ["recorder", "plant"] + ([] if lau.external_ecu else ["ecu"])
    buses = {n: open_bus(lau.spec) for n in names}
    stops = {n: StopFlag() for n in names}
    codes: dict[str, int] = {}
    results: dict[str, Any] = {}
    errors: dict[str, BaseException] = {}
    plant_ids = {codec.frame_id(n) for n in plant_outputs(system, codec)} | {
        codec.frame_id("SIL_Tick"), codec.frame_id("SIL_Control")}

    peer_timeout = lau.peer_timeout_s if lau.peer_timeout_s is not None else PEER_TIMEOUT_S

    rec_kill = recorder_kill(scen)
    kill = ecu_kill(scen)
    try:
        rec = Recorder(buses["recorder"], lau.run_dir / "bus.log", lau.mode, stops["recorder"],
                       dt_s=DT_S, codec=codec, plant_ids=plant_ids, channel=LOGICAL_CHANNEL,
                       stop_on_control=False, allow_self_kill=False, pace=lau.pace,
                       kill_at_s=rec_kill.start_s if rec_kill is not None else None,
                       also=lau.also_logs(), run_id=lau.run_id, ecu_ids=_ecu_ids(system, codec),
                       diag_in_segments=bool(scen.diag))

        def make_ecu(incarnation: int) -> EcuNode:
            return EcuNode(
                buses["ecu"], scen, lau.mode, stops["ecu"], dt_s=DT_S, system=system,
                codec=codec, ecu_class=lau.ecu_class, allow_self_kill=False, pace=lau.pace,
                faults=TransportFaults(lau.inject.get("ecu", "")), peer_timeout_s=peer_timeout,
                incarnation=incarnation, run_id=lau.run_id, xcp=xcp_for_steps(scen, codec))

        ecu = None if lau.external_ecu else make_ecu(0)
        ecu_thread: dict[str, threading.Thread] = {}

        def ecu_alive() -> bool:
            """The first ECU thread (a restarted one is taken back by the plant itself)."""
            th = ecu_thread.get("first")
            return th is None or th.is_alive()

        plant = PlantNode(buses["plant"], scen, lau.mode, lau.run_dir, stops["plant"],
                          dt_s=DT_S, system=system, codec=codec, pace=lau.pace,
                          progress=progress, faults=TransportFaults(lau.inject.get("plant", "")),
                          peer_timeout_s=peer_timeout,
                          peer_alive=ecu_alive if kill is not None and ecu is not None else None,
                          run_id=lau.run_id)

        def body(name: str, node: Any) -> None:
            try:
                results[name] = node.run()
            except BaseException as e:  # reported below, never lost in a thread
                errors[name] = e

        threads = {"recorder": threading.Thread(target=body, args=("recorder", rec),
                                                name="recorder", daemon=True)}
        if ecu is not None:
            threads["ecu"] = threading.Thread(target=body, args=("ecu", ecu), name="ecu",
                                              daemon=True)
            ecu_thread["first"] = threads["ecu"]
        for th in threads.values():
            th.start()
        done = threading.Event()
        plant_done = threading.Event()
        restart = kill.restart_after_s if kill is not None and ecu is not None else None

        def watch() -> None:
            nonlocal restart
            while not done.is_set():
                if interrupted.wait(0.05):
                    for s in stops.values():
                        s.set(interrupted.reason)
                    return
                if restart is not None and not threads["ecu"].is_alive():
                    # the scenario's kill of the ECU thread, then its restart (lockstep:
                    # at once, the plant takes it back at the restart time; realtime:
                    # restart_after_s later on the clock)
                    if lau.mode is Mode.REALTIME and interrupted.wait(restart / lau.pace):
                        continue
                    restart = None
                    if plant_done.is_set():
                        continue
                    recv_ready(buses["ecu"])  # what the dead ECU did not take in
                    th = threading.Thread(target=body, args=("ecu", make_ecu(1)), name="ecu",
                                          daemon=True)
                    threads["ecu"] = th
                    th.start()

        w = threading.Thread(target=watch, name="interrupt-watch", daemon=True)
        w.start()
        body("plant", plant)
        plant_done.set()
        if "ecu" in threads:
            threads["ecu"].join(30.0)
            if threads["ecu"].is_alive():
                stops["ecu"].set("plant ended")
                threads["ecu"].join(10.0)
        stops["recorder"].set("stop requested by the launcher")
        threads["recorder"].join(120.0)
        done.set()
        w.join(1.0)
        for name in names:
            if name in results:
                data = results[name].to_dict()
                if name == "plant":
                    data.update(mode=lau.mode.value, dt_s=DT_S, pace=lau.pace,
                                bus=str(lau.spec), system=system.name)
                write_json(lau.run_dir / f"{name}.json", data)
                codes[name] = 0
            else:
                codes[name] = -1
                if name in errors:
                    e = errors[name]
                    with contextlib.suppress(OSError):  # a full disk may be what failed
                        (lau.run_dir / f"{name}.stderr.log").write_text(
                            f"{type(e).__name__}: {e}\n", encoding="utf-8")
    finally:
        for b in buses.values():
            b.shutdown()
    if errors:
        name, e = next(iter(errors.items()))
        if not isinstance(e, Exception):
            raise e
        if isinstance(e, ProtocolVersionError):
            raise RunError(str(e)) from e
        if isinstance(e, OSError):
            raise RunError(f"{name} failed: {_write_failure(lau.run_dir, e, {name: -1})}") from e
        raise RunError(f"{name} failed: {type(e).__name__}: {e}") from e
    return codes


def run_scenario(
    scenario: str | Path | Scenario | Mapping[str, Any],
    *,
    bus: str | None = None,
    mode: Mode = Mode.LOCKSTEP,
    out_dir: str | os.PathLike[str] | None = None,
    report: bool = True,
    handle_signals: bool = True,
    rt_priority: int = RT_PRIORITY,
    shared_port: bool = False,
    overwrite: bool = False,
    external_ecu: bool = False,
    ecu_class: type | None = None,
    pace: float = 1.0,
    start_timeout_s: float = DEFAULT_START_TIMEOUT_S,
    peer_timeout_s: float | None = None,
    progress: Progress | None = None,
    on_start: Callable[[Path], None] | None = None,
    inject: Mapping[str, str] | None = None,
    log_formats: Sequence[str] = (),
    cancel: Cancel | None = None,
    run_id: int | None = None,
) -> RunOutcome:
    """Run a scenario and build its run folder.

    On ``udp_multicast`` with python-can's default port, the run's processes use
    a private port (a free one picked per run) unless ``shared_port``: two runs
    on one host (or a run beside the test suite) never hear each other. An
    explicitly chosen non-default port is used as given. On a private port with
    the run's own ECU, frames are batched into datagrams.

    Parameters
    ----------
    scenario
        Bundled name, path, mapping (tables built in code) or Scenario.
    out_dir
        The run folder (a path or a string); default: a new folder under ``runs/``.
    report
        Write the figures: ``report.png`` and, in realtime with ``[timing]``,
        ``timing.png`` (``timing.json`` is written either way).
    external_ecu
        Start no ECU: the plant waits for any ECU on the bus (docs/protocol.md).
    ecu_class
        A user ECU class (overrides the scenario's ``[ecu] class``).
    pace
        Realtime: simulated seconds per wall second.
    progress
        Called with the plant's progress figures about twice a second.
    on_start
        Called with the run folder before anything is started.
    inject
        Test hook: transport faults per node (``{"ecu": "delay@5:0.3"}``).
    log_formats
        Further formats of the bus log, written beside ``bus.log`` with the same
        frames (:data:`LOG_FORMATS`: ``"asc"``, ``"blf"``, ``"trc"``, ``"csv"``).
    cancel
        Asked about twice a second while the nodes run; when its ``is_set()`` is true
        the run stops as on SIGINT ("cancelled"): a campaign stops its running
        variants that way (a ``multiprocessing`` or Dask event).
    run_id
        The run's ``RunId`` (1..65535), carried in every ``SIL_*`` frame; the
        nodes act only on frames of their own run (docs/protocol.md). Default: a
        new random one. Two lockstep runs of one scenario with the same
        ``run_id`` log byte-identical ``bus.log`` files; with other ids their
        ``SIL_*`` frames differ in that field.

    Raises
    ------
    ScenarioError, BusSpecError, BusUnavailableError, RunError
        Configuration and environment errors (the CLI maps them to exit status 2).
    """
    scen = load_scenario(scenario)
    _check_work_factor()
    if run_id is not None and not 1 <= run_id <= 0xFFFF:
        raise ScenarioError(f"run_id must be 1..65535, got {run_id!r}")
    spec = parse_bus_spec(bus)
    private = False
    own = None if shared_port else private_spec(spec, _free_udp_port())
    if own is not None:  # a channel of this run alone: concurrent runs never hear each other
        spec = own
        private = True
    if not (math.isfinite(pace) and 0.0 < pace <= MAX_PACE):
        raise ScenarioError(f"pace must be a value in (0, {MAX_PACE:g}], got {pace!r}")
    formats = tuple(dict.fromkeys(f for f in log_formats if f != "log"))
    bad = [f for f in formats if f not in LOG_FORMATS]
    if bad:
        raise ScenarioError(f"log format {bad[0]!r} is not one of "
                            f"{', '.join(('log', *LOG_FORMATS))}")
    check_bus(spec)
    _check_before_run(scen, ecu_class, external_ecu=external_ecu,
                      in_process=capabilities(spec).in_process)
    if out_dir is not None and str(out_dir) == "":
        raise RunOutDirError("--out '' is empty; expected a folder path")
    keep = [Path(scenario)] if isinstance(scenario, (str, Path)) and Path(scenario).is_file() \
        else []
    run_dir = prepare_out_dir(Path(out_dir) if out_dir is not None else default_run_dir(scen),
                              overwrite=overwrite, keep=keep, lock=True)
    try:
        if on_start is not None:
            on_start(run_dir)
        scen_file = run_dir / "scenario.toml"
        scen_file.write_text(to_toml(scen.data), encoding="utf-8")

        kill = ecu_kill(scen)
        launch = _Launch(
            spec=spec, mode=mode, run_dir=run_dir, rt_priority=rt_priority, pace=pace,
            start_timeout_s=start_timeout_s, peer_timeout_s=peer_timeout_s,
            external_ecu=external_ecu, batch=private and not external_ecu,
            inject=dict(inject or {}), ecu_class=ecu_class,
            ecu_restart_after_s=kill.restart_after_s if kill is not None else None,
            log_formats=formats, run_id=draw_run_id() if run_id is None else run_id,
        )
        interrupted = StopFlag()
        old: dict[int, Any] = {}
        analysing = False

        def analyse(codes: dict[str, int], launcher_wall: float) -> dict[str, Any]:
            summary, data = build_summary(
                run_dir, scen, mode=mode, bus=str(spec), codes=codes,
                interrupted=interrupted.reason if interrupted.is_set() else None,
                launcher_wall_s=launcher_wall, external_ecu=external_ecu, pace=pace,
                ecu_class=None if ecu_class is None else _ecu_label(ecu_class), plots=report,
            )
            if scen.compare is not None and not interrupted.is_set():
                other = run_scenario(
                    scen.compare.scenario, bus=bus, mode=mode, out_dir=run_dir / "compare",
                    report=report, handle_signals=handle_signals, rt_priority=rt_priority,
                    shared_port=shared_port, overwrite=True, pace=pace,
                    start_timeout_s=start_timeout_s, peer_timeout_s=peer_timeout_s,
                )
                o = other.summary
                mine = summary["metrics"].get("hand_torque_peak_Nm")
                theirs = o["metrics"].get("hand_torque_peak_Nm")
                summary["metrics"]["hand_torque_peak_both_Nm"] = {
                    scen.name: mine, o["scenario"]["name"]: theirs}
                summary["comparison"] = {
                    "scenario": o["scenario"]["name"], "run_dir": str(other.run_dir),
                    "passed": o["passed"], "hand_torque_peak_Nm": theirs,
                    "hand_torque_ratio": mine / theirs if mine is not None and theirs else None,
                }
            write_outputs(run_dir, scen, summary, data, report=report)
            return summary

        def handler(signum: int, frame: FrameType | None) -> None:
            name = "SIGINT" if signum == signal.SIGINT else "SIGTERM"
            interrupted.set(name)
            if analysing:  # the nodes are done: stop the analysis, the logs stay complete
                raise AnalysisInterruptedError(name, run_dir)

        if handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, handler)
        watch = _CancelWatch(cancel, interrupted) if cancel is not None else None
        try:
            t0 = time.perf_counter()
            try:
                if capabilities(spec).in_process:
                    codes = _run_threads(launch, scen, interrupted, progress)
                else:
                    codes = _run_processes(launch, scen_file, interrupted, progress)
            except OSError as e:  # the launcher's own writes (the nodes' reports in process)
                _check_disk_left(run_dir)
                raise RunError(_write_failure(run_dir, e, {"launcher": -1})) from None
            launcher_wall = time.perf_counter() - t0
            _check_disk_left(run_dir)
            analysing = not interrupted.is_set()
            try:
                summary = analyse(codes, launcher_wall)
            except OSError as e:
                raise RunError(_write_failure(run_dir, e, codes)) from None
            finally:
                analysing = False
        finally:
            if watch is not None:
                watch.stop()
            for signum, h in old.items():
                signal.signal(signum, h)
        status = 130 if interrupted.is_set() else (0 if summary["passed"] else 1)
        return RunOutcome(status, run_dir, summary)
    finally:
        release_run_dir(run_dir)

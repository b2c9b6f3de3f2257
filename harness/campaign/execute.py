"""Running a campaign's variants: one task each, the local process pool, the Dask executor."""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import io
import json
import multiprocessing
import os
import shutil
import signal
import socket
import sys
import tarfile
import tempfile
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol

from steer_sil.harness.campaign.spec import CampaignError, _plain
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.launcher import mark_run_dir, run_scenario
from steer_sil.harness.run.summary import SCHEMA_VERSION
from steer_sil.harness.scenario.model import (
    scenario_from_dict,
)
from steer_sil.harness.transport import variant_spec

__all__ = [
    "DaskExecutor",
    "Executor",
    "LocalExecutor",
    "VariantResult",
    "VariantTask",
    "compact_summary",
    "default_jobs",
    "execute_task",
    "pack_run_dir",
    "sees_campaign_folder",
    "stored_summary",
    "unpack_run_dir",
    "worker_versions",
]


# ------------------------------------------------------------------------ running


@dataclass(frozen=True)
class VariantTask:
    """What a worker needs to run one variant (picklable; no path resolution on the worker)."""

    variant_id: str
    params: dict[str, Any]
    scenario_data: dict[str, Any]
    source: str
    bus: str
    run_dir: str
    report: bool = False
    probe: str = ""
    """``PATH=TOKEN``: a file of the campaign folder and its content. A worker that
    cannot read it there shares no file system with the client: it runs the variant
    in a folder of its own and ships the folder back in the result (:func:`execute_task`)."""


@dataclass
class VariantResult:
    """The outcome of one variant.

    Attributes
    ----------
    variant_id : str
    status : str
        ``passed``, ``failed`` (criteria not met), ``error`` (the run raised or
        the worker died) or ``interrupted``.
    summary : dict or None
        :func:`compact_summary` of the run's ``summary.json`` (None on error).
    error : str or None
        One line: the exception's type and message.
    wall_s : float or None
        Wall time of the run on its worker (s).
    resumed : bool
        Taken from a run folder of an earlier session (not run now).
    worker : str
        ``host:pid`` that ran it.
    archive : bytes or None
        The run folder as a gzip'ed tar, from a worker that shares no file system with
        the client (:func:`unpack_run_dir` puts it in place); None otherwise.
    """

    variant_id: str
    status: str
    summary: dict[str, Any] | None = None
    error: str | None = None
    wall_s: float | None = None
    resumed: bool = False
    worker: str = ""
    archive: bytes | None = None


def sees_campaign_folder(probe: str) -> bool:
    """Whether this process reads the client's probe file (``PATH=TOKEN``) as written."""
    if not probe:
        return True
    path, _, token = probe.partition("=")
    try:
        return Path(path).read_text(encoding="utf-8") == token
    except (OSError, UnicodeDecodeError):
        return False


def pack_run_dir(run_dir: Path) -> bytes:
    """A run folder as a gzip'ed tar (its files at the top level)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for p in sorted(run_dir.rglob("*")):
            tar.add(p, arcname=str(p.relative_to(run_dir)), recursive=False)
    return buf.getvalue()


def unpack_run_dir(archive: bytes, run_dir: Path) -> None:
    """Put a shipped run folder in place (emptied first; only plain files and folders)."""
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        tar.extractall(run_dir, filter="data")


_COMPACT_KEYS = ("passed", "reason", "criteria", "metrics", "faults", "false_positive",
                 "sim_time_s", "wall_time_s", "launcher_wall_time_s", "realtime_factor")


def compact_summary(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The part of a run's summary a campaign keeps (criteria, metrics, faults, times)."""
    out = {k: copy.deepcopy(summary[k]) for k in _COMPACT_KEYS if k in summary}
    out["criteria"] = [
        {k: c.get(k) for k in ("name", "value", "limit", "passed")}
        for c in summary.get("criteria", []) if isinstance(c, Mapping)
    ]
    return out


def stored_summary(run_dir: Path, scenario_data: Mapping[str, Any]) -> dict[str, Any] | None:
    """The run folder's ``summary.json`` if it is a complete run of this scenario, else None.

    Valid: strict JSON of the current schema version, a verdict, criteria, not
    interrupted, and ``scenario_definition`` equal to ``scenario_data``.
    """

    path = run_dir / "summary.json"
    try:
        s = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(s, dict) or s.get("schema_version") != SCHEMA_VERSION:
        return None
    if not isinstance(s.get("passed"), bool) or not isinstance(s.get("criteria"), list):
        return None
    reason = s.get("reason")
    if not isinstance(reason, str) or reason.startswith("interrupted"):
        return None
    try:
        expected = json.loads(json.dumps(_plain(scenario_data)))
    except ValueError:  # pragma: no cover - non-finite values cannot be in a scenario
        return None
    if s.get("scenario_definition") != expected:
        return None
    return s


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _run_bus(bus: str, vid: str) -> str:
    """The variant's bus: a channel of its own where runs share this process (``virtual``)."""
    return variant_spec(bus, vid)


def execute_task(task: VariantTask, handle_signals: bool = False,
                 cancel_event: str | None = None) -> VariantResult:
    """Run one variant (on any worker); never raises for a failing run.

    The run folder gets ``variant.json`` (id and parameters) and, when the run
    raised, ``variant-error.log`` with the traceback. The run stops early
    (``interrupted``) when the campaign is interrupted: in a local pool's worker
    through the pool's event, on a Dask worker through the Dask event named
    ``cancel_event``.
    """
    cancel: Any = _CANCEL
    if cancel_event is not None:
        # optional heavy dependency (the dask extra), only on a Dask worker
        from distributed import Event

        cancel = Event(cancel_event)

    if not sees_campaign_folder(task.probe):
        # no shared file system: run in a folder of this worker, ship the folder back
        local = Path(tempfile.mkdtemp(prefix="steer-sil-variant-"))
        try:
            res = execute_task(dataclasses.replace(task, run_dir=str(local / "run"), probe=""),
                               handle_signals, cancel_event)
            if (local / "run").is_dir():
                res.archive = pack_run_dir(local / "run")
            return res
        finally:
            shutil.rmtree(local, ignore_errors=True)
    run_dir = Path(task.run_dir)
    worker = _worker_name()
    t0 = time.perf_counter()
    status: str
    summary: dict[str, Any] | None = None
    error: str | None = None
    try:
        scen = scenario_from_dict(task.scenario_data, source=task.source)
        outcome = run_scenario(
            scen, bus=_run_bus(task.bus, task.variant_id), mode=Mode.LOCKSTEP, out_dir=run_dir,
            report=task.report, overwrite=True, handle_signals=handle_signals, progress=None,
            cancel=cancel,
        )
        # the table is made from the file (as for a resumed variant): the same values
        summary = compact_summary(json.loads((run_dir / "summary.json").read_text("utf-8")))
        if outcome.status == 130:
            status = "interrupted"
        else:
            status = "passed" if summary.get("passed") is True else "failed"
    except Exception as e:
        status, error = "error", _one_line(e)
        with contextlib.suppress(OSError):
            mark_run_dir(run_dir)  # the campaign's folder: its re-run may empty it
            (run_dir / "variant-error.log").write_text(traceback.format_exc(), encoding="utf-8")
    wall = time.perf_counter() - t0
    with contextlib.suppress(OSError):
        mark_run_dir(run_dir)
        (run_dir / "variant.json").write_text(
            json.dumps({"id": task.variant_id, "params": task.params, "status": status,
                        "error": error}, indent=1) + "\n", encoding="utf-8")
    return VariantResult(task.variant_id, status, summary, error, wall, False, worker)


def _failed(task: VariantTask, message: str) -> VariantResult:
    return VariantResult(task.variant_id, "error", None, message, None, False, "")


OnResult = Callable[[VariantResult], None]


class Executor(Protocol):
    """Runs variant tasks somewhere and reports each result as it comes in."""

    @property
    def kind(self) -> str:
        """``local`` or ``dask`` (for the summary)."""
        ...

    @property
    def workers(self) -> int:
        """How many variants run at once (known after :meth:`run` started)."""
        ...

    def run(self, tasks: Sequence[VariantTask], on_result: OnResult) -> None:
        """Run every task; call ``on_result`` once per task (in the caller's thread).

        Raises KeyboardInterrupt when interrupted (the results so far were reported).
        """
        ...


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


_CANCEL: Any = None
"""In a local pool's worker: the pool's event, set when the campaign is interrupted."""


def _worker_init(cancel: Any = None) -> None:
    """Pool workers leave Ctrl-C to the campaign, which sets ``cancel`` to stop their runs."""
    global _CANCEL
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _CANCEL = cancel


def _say_stopped(unfinished: int) -> None:
    sys.stderr.write(f"campaign interrupted: {unfinished} unfinished variant(s) cancelled, "
                     "the running ones stopped (a later run of the campaign does them)\n")
    sys.stderr.flush()


class LocalExecutor:
    """This host: one variant after another in this process (``jobs=1``) or a process pool.

    The pool's workers are started with ``spawn`` (no forked threads) and run
    their variants on the campaign's bus (``virtual``: threads of the worker).
    """

    kind = "local"

    def __init__(self, jobs: int | None = None) -> None:
        if jobs is not None and jobs < 1:
            raise CampaignError(f"--jobs must be >= 1, got {jobs}")
        self.jobs = jobs if jobs is not None else default_jobs()
        self._workers = self.jobs

    @property
    def workers(self) -> int:
        """Processes that run variants (1: this process)."""
        return self._workers

    def run(self, tasks: Sequence[VariantTask], on_result: OnResult) -> None:
        """Run the tasks (see :class:`Executor`)."""
        self._workers = max(1, min(self.jobs, len(tasks)))
        if not tasks:
            return
        if self._workers == 1:
            main = threading.current_thread() is threading.main_thread()
            for task in tasks:
                res = execute_task(task, handle_signals=main)
                on_result(res)
                if res.status == "interrupted":
                    raise KeyboardInterrupt
            return

        ctx = multiprocessing.get_context("spawn")
        cancel = ctx.Event()
        pool = ProcessPoolExecutor(max_workers=self._workers, initializer=_worker_init,
                                   initargs=(cancel,), mp_context=ctx)
        try:
            futures = {pool.submit(execute_task, t): t for t in tasks}
            try:
                for fut in as_completed(futures):
                    task = futures[fut]
                    try:
                        res = fut.result()
                    except Exception as e:  # the worker died (BrokenProcessPool), pickling, ...
                        res = _failed(task, f"worker failed: {_one_line(e)}")
                    on_result(res)
            except KeyboardInterrupt:
                cancel.set()  # the running runs stop within a second, as on Ctrl-C
                _say_stopped(sum(1 for f in futures if not f.done()))
                raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def worker_versions() -> str:
    """What a worker must share with the client: steer-sil's and Python's versions."""
    try:
        dist = metadata.version("steer-sil")
    except metadata.PackageNotFoundError:
        dist = "not installed"
    return f"steer-sil {dist}, Python {sys.version_info[0]}.{sys.version_info[1]}"


def _check_workers(client: Any, address: str) -> None:
    """Every worker of the cluster imports steer-sil, of the client's version (one line)."""
    mine = worker_versions()
    try:
        theirs = client.run(worker_versions)
    except Exception as e:  # a worker that cannot import steer-sil cannot unpickle the call
        raise CampaignError(f"a worker of {address} cannot run steer-sil: {_one_line(e)}; "
                            "expected steer-sil installed on every worker") from None
    if not theirs:
        raise CampaignError(f"the Dask scheduler {address} has no worker; expected at least one")
    for worker, version in sorted(theirs.items()):
        if version != mine:
            raise CampaignError(f"worker {worker} has {version}; expected {mine} as the client "
                                "(the same steer-sil and Python on every worker)")


class DaskExecutor:
    """A ``dask.distributed`` scheduler (``tcp://HOST:PORT``): variants on many machines.

    Every worker needs steer-sil installed and the campaign folder at the same
    path (a shared file system): the runs write their folders there. Start
    workers with one thread each (``dask worker ADDRESS --nthreads 1 --nworkers
    N``): a run is CPU-bound Python, threads of one worker share one core.
    """

    kind = "dask"

    def __init__(self, address: str, *, connect_timeout_s: float = 30.0) -> None:
        if "://" not in address:
            raise CampaignError(f"--scheduler {address!r}: expected tcp://HOST:PORT")
        self.address = address
        self.connect_timeout_s = connect_timeout_s
        self._workers = 0

    @property
    def workers(self) -> int:
        """Worker threads of the cluster (when the run started)."""
        return self._workers

    def run(self, tasks: Sequence[VariantTask], on_result: OnResult) -> None:
        """Run the tasks on the cluster (see :class:`Executor`)."""
        try:
            # optional heavy dependency (the dask extra), only for --scheduler
            from distributed import Client, as_completed
        except ImportError:
            raise CampaignError("--scheduler needs dask.distributed; expected it installed "
                                "(pip install 'steer-sil[dask]')") from None
        if not tasks:
            return
        try:
            client = Client(self.address, timeout=f"{self.connect_timeout_s}s",
                            set_as_default=False)
        except Exception as e:
            raise CampaignError(f"cannot reach the Dask scheduler {self.address}: "
                                f"{_one_line(e)}; expected a running scheduler") from None
        try:
            _check_workers(client, self.address)
            info = client.scheduler_info()
            self._workers = sum(int(w.get("nthreads", 1)) for w in info["workers"].values())
            token = uuid.uuid4().hex[:8]
            keys = [f"steer-sil-variant-{t.variant_id}-{token}" for t in tasks]
            stop_name = f"steer-sil-cancel-{token}"
            futures = client.map(execute_task, list(tasks), key=keys, pure=False,
                                 cancel_event=stop_name)
            by_key = {f.key: t for f, t in zip(futures, tasks)}
            try:
                for fut in as_completed(futures, loop=client.loop):
                    task = by_key[fut.key]
                    try:
                        res = fut.result()
                    except Exception as e:  # the worker died, the task was lost, ...
                        res = _failed(task, f"worker failed: {_one_line(e)}")
                    on_result(res)
                    fut.release()
            except KeyboardInterrupt:
                self._stop(client, futures, stop_name, set(keys))
                raise
        finally:
            client.close()

    def _stop(self, client: Any, futures: Sequence[Any], stop_name: str,
              keys: set[str], wait_s: float = 30.0) -> None:
        """Stop the running variants (the event their runs watch), drop the waiting ones."""
        from distributed import Event  # optional heavy dependency, as above

        left = [f for f in futures if not f.done()]
        Event(stop_name, client=client).set()
        client.cancel(left)
        _say_stopped(len(left))
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:  # until no variant of ours runs on the cluster
            if not {k for ws in client.processing().values() for k in ws} & keys:
                return
            time.sleep(0.2)



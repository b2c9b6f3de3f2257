"""Every command against every way its input or output can go wrong, and every signal.

One table (:data:`COMMANDS`) gives, for each ``steer-sil`` command, its arguments for
a case of each kind; a kind a command has no place for is left out with the reason.
A test checks that the table names every command the parser has, so a new command
cannot be left out of the sweep.

Kinds (:data:`KINDS`): an input that does not exist, a text input that is not UTF-8,
a folder where a file is expected (input or output), a file where a folder is
expected, an output on a full disk (a real tmpfs filled to the last byte), standard
output on a full device (``/dev/full``), and SIGINT and SIGTERM at each phase of the
command: while it starts (the imports), once it works (its first own function), when
it first reads its input and when it first writes its output. The signals are sent
by the command's own process at that very moment (an audit hook on ``open`` and
``import``, a profile hook on the first call), so every case hits its phase every
time; each case proves that it did. The signal cases run in a child forked from a
process that has imported the command line once (:data:`ZYGOTE`, as ``steer-sil run``
forks its nodes); the cases of the imports run the installed console script in a fresh
interpreter (:data:`DRIVER`), and so do those on ``/dev/full`` (the interpreter's own
flush at exit is part of them).

Every case must end with: no traceback, exit status 2 (130 for a signal) and one
``error:`` line, nothing of the user's changed or deleted, and no ``*.tmp`` left.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from steer_sil.harness.cli.main import build_parser, main

SCENARIO = """
[scenario]
name = "sweep"
system = "eps"
description = "Lenkung pr\u00fcfen"
duration_s = 0.3

[driver]
kind = "sine"
amplitude_deg = 90.0
frequency_hz = 0.5
start_s = 0.05
fade_in_s = 0.05

[criteria]
hand_torque_in_calibration_range = false
torque_tracking_rms_max = 1.0
"""

CAMPAIGN = """
[campaign]
name = "sweep-campaign"
bus = "virtual"
scenario = "{scenario}"

[[sweep]]
name = "grid"
[sweep.grid]
driver.amplitude_deg = [60.0]
"""

FAULTS = """
[[fault]]
kind = "drop"
message = "TAS_Torque"
start_s = 0.1
end_s = 0.15
"""

HOOKS = r'''
import os, signal, sys


def install_hooks():
    # SWEEP_SIGNAL at the phase SWEEP_PHASE ("start": the import of SWEEP_TARGET; "read" /
    # "write": the first open of SWEEP_TARGET (or below it) to read / write; "work": the
    # first call of a command's own function, once armed), then a mark file SWEEP_MARK
    sig = getattr(signal, os.environ["SWEEP_SIGNAL"])
    phase = os.environ["SWEEP_PHASE"]
    target = os.environ["SWEEP_TARGET"]
    mark = os.environ["SWEEP_MARK"]
    fired = []

    def fire():
        fired.append(1)
        with open(mark, "w") as f:
            f.write(phase)
        os.kill(os.getpid(), sig)

    def writes(mode, flags):
        if mode is not None:
            return any(c in mode for c in "wxa+")
        return bool(flags & (os.O_WRONLY | os.O_RDWR))

    def audit(event, args):
        if fired:
            return
        if phase == "start" and event == "import" and args[0] == target:
            fire()
        elif phase in ("read", "write") and event == "open":
            path, mode, flags = args
            if not isinstance(path, (str, bytes, os.PathLike)):
                return
            p = os.path.abspath(os.fsdecode(path))
            w = writes(mode, flags)
            if phase == "read" and not w and p == target:
                fire()
            elif phase == "write" and w and (p == target or p.startswith(target + os.sep)
                                             or p.startswith(target + ".")):
                fire()

    def profile(frame, event, arg):
        if fired or event != "call":
            return
        g = frame.f_globals.get("__name__", "")
        if g.startswith("steer_sil.harness.cli.commands.") and \
                frame.f_code.co_name not in ("<module>", "add_subparser", "add_node_subparser"):
            sys.setprofile(None)
            fire()

    sys.addaudithook(audit)
    return (lambda: sys.setprofile(profile)) if phase == "work" else (lambda: None)
'''
"""The signal of a case at its phase (installed in the process of the case)."""

DRIVER = HOOKS + r'''
arm = install_hooks()
from importlib.metadata import entry_points

(ep,) = entry_points(group="console_scripts", name="steer-sil")
sys.argv = ["steer-sil", *sys.argv[1:]]
command_line = ep.load()
arm()  # from here on: the parser is built, then the command runs
sys.exit(command_line())
'''
"""The console script as installed, in a fresh interpreter (the imports are a phase)."""

ZYGOTE = HOOKS + r'''
import json, traceback
from steer_sil.harness.cli.main import build_parser, main

build_parser()  # every command module imported once, as a forked node has them
print("ready", flush=True)
for line in sys.stdin:
    req = json.loads(line)
    pid = os.fork()
    if pid == 0:
        status = 1
        try:
            os.chdir(req["cwd"])
            os.environ.update(req["env"])
            err = os.open(req["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(err, 2)
            out = os.open(os.devnull, os.O_WRONLY)
            os.dup2(out, 1)
            signal.signal(signal.SIGINT, signal.default_int_handler)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            arm = install_hooks()
            sys.argv = ["steer-sil", *req["argv"]]
            arm()
            try:
                status = main(req["argv"])
            except SystemExit as e:
                status = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
            sys.stdout.flush()
            sys.stderr.flush()
        except BaseException:  # what the interpreter prints of an exception that escaped
            traceback.print_exc()
            sys.stderr.flush()
        os._exit(status)
    _, code = os.waitpid(pid, 0)
    print(json.dumps(os.waitstatus_to_exitcode(code)), flush=True)
'''
"""A process that has imported the command line and forks one child per case, as
``steer-sil run`` forks its nodes: each child is a process of its own, with its own
signals, exit status and standard error, without paying for the imports again."""


@dataclass
class Place:
    """The files of one case, all under ``root`` (the user's)."""

    root: Path
    scen: Path
    bad: Path        # not UTF-8
    adir: Path       # an empty folder
    afile: Path      # a file where a folder is expected
    log: Path
    run_dir: Path
    dbc: Path
    campaign: Path
    faults: Path
    disk: Path | None = None  # a full tmpfs, with ``full`` set

    def o(self, name: str) -> str:
        """An output path of the case (in the user's folder; does not exist yet)."""
        return str(self.root / name)


Args = Callable[[Place], list[str]]


@dataclass
class Command:
    """One command of the sweep: its arguments for each kind; ``read``/``write``: the paths
    whose first read or write is the phase of a signal case."""

    kinds: dict[str, Args]
    read: Callable[[Place], Path] | None = None
    write: Callable[[Place], Path] | None = None
    not_here: str = ""


def _run(p: Place) -> list[str]:
    return ["run", str(p.scen), "--bus", "virtual", "--out", p.o("r"), "--quiet", "--no-report"]


def _node(name: str) -> Command:
    """A node started by hand: the plant alone ends at its peer timeout (no ECU answers);
    the ECU and the recorder wait for a plant, and write only when it has been there."""
    base = [name, "--bus", "virtual", "--peer-timeout", "2"]
    kinds: dict[str, Args] = {
        "missing": lambda p: [*base, "--scenario", str(p.root / "nope.toml"), "--out", p.o("n")],
        "not_utf8": lambda p: [*base, "--scenario", str(p.bad), "--out", p.o("n")],
        "dir_as_file": lambda p: [*base, "--scenario", str(p.adir), "--out", p.o("n")],
        "file_as_dir": lambda p: [*base, "--scenario", str(p.scen), "--out", str(p.afile / "n")],
        "signal": lambda p: [*base, "--scenario", str(p.scen), "--out", p.o("n")],
    }
    if name != "plant":
        return Command(kinds=kinds, read=lambda p: p.scen,
                       not_here="full_disk, stdout_full and a signal while writing: by hand "
                                "it waits for a plant (`run` covers them with one)")
    kinds["full_disk"] = lambda p: [*base, "--scenario", str(p.scen), "--out",
                                    str(p.disk / "n")] if p.disk else []
    return Command(kinds=kinds, read=lambda p: p.scen, write=lambda p: p.root / "n",
                   not_here="stdout_full: it prints nothing unless asked to (--ready)")


def _uds(action: str, args: list[str]) -> Command:
    """A tester's action; with nobody on the bus it waits for its answer until the timeout."""
    def argv(dbc: Path | str) -> list[str]:
        return ["uds", "--bus", "virtual", "--dbc", str(dbc), "--timeout", "30", action, *args]

    kinds: dict[str, Args] = {
        "missing": lambda p: argv(p.root / "nope.dbc"),
        "dir_as_file": lambda p: argv(p.adir),
        "signal": lambda p: argv(p.dbc),
    }
    if action == "describe":
        kinds = {"stdout_full": lambda p: ["uds", "describe"],
                 "signal": lambda p: ["uds", "describe"]}
        return Command(kinds=kinds, not_here="no file, in or out")
    return Command(kinds=kinds, read=lambda p: p.dbc,
                   not_here="no output file (its answer is one line on stdout, which needs "
                            "an ECU); not_utf8: a DBC is cp1252 by the format's convention")


COMMANDS: dict[str, Command] = {
    "run": Command(
        kinds={
            "missing": lambda p: ["run", str(p.root / "nope.toml"), "--bus", "virtual",
                                  "--out", p.o("r")],
            "not_utf8": lambda p: ["run", str(p.bad), "--bus", "virtual", "--out", p.o("r")],
            "dir_as_file": lambda p: ["run", str(p.adir), "--bus", "virtual", "--out", p.o("r")],
            "file_as_dir": lambda p: ["run", str(p.scen), "--bus", "virtual",
                                      "--out", str(p.afile / "r")],
            "full_disk": lambda p: ["run", str(p.scen), "--bus", "virtual", "--quiet",
                                    "--out", str(p.disk / "r")] if p.disk else [],
            "stdout_full": lambda p: ["run", str(p.scen), "--bus", "virtual", "--no-report",
                                      "--out", p.o("r")],
            "signal": _run,
        },
        read=lambda p: p.scen, write=lambda p: p.root / "r",
    ),
    "report": Command(
        kinds={
            "missing": lambda p: ["report", str(p.root / "no-run")],
            "not_utf8": lambda p: ["report", str(p.run_dir), "--scenario", str(p.bad)],
            "dir_as_file": lambda p: ["report", str(p.run_dir), "--scenario", str(p.adir)],
            "file_as_dir": lambda p: ["report", str(p.afile)],
            "full_disk": lambda p: ["report", str(p.disk / "run"), "--no-report"]
            if p.disk else [],
            "stdout_full": lambda p: ["report", str(p.run_dir), "--no-report"],
            "signal": lambda p: ["report", str(p.run_dir), "--no-report"],
        },
        read=lambda p: p.run_dir / "bus.log", write=lambda p: p.run_dir / "decoded_signals.csv",
    ),
    "timing": Command(
        kinds={
            "missing": lambda p: ["timing", str(p.root / "nope.log"), "--dbc", str(p.dbc)],
            "not_utf8": lambda p: ["timing", str(p.log), "--scenario", str(p.bad),
                                   "--out", p.o("t")],
            "dir_as_file": lambda p: ["timing", str(p.adir), "--dbc", str(p.dbc)],
            "file_as_dir": lambda p: ["timing", str(p.log), "--dbc", str(p.dbc),
                                      "--out", str(p.afile / "t")],
            "full_disk": lambda p: ["timing", str(p.log), "--dbc", str(p.dbc),
                                    "--out", str(p.disk / "t")] if p.disk else [],
            "stdout_full": lambda p: ["timing", str(p.log), "--dbc", str(p.dbc),
                                      "--out", p.o("t")],
            "signal": lambda p: ["timing", str(p.log), "--dbc", str(p.dbc), "--out", p.o("t")],
        },
        read=lambda p: p.log, write=lambda p: p.root / "t",
    ),
    "replay": Command(
        kinds={
            "missing": lambda p: ["replay", str(p.root / "nope.log"), "--bus", "virtual",
                                  "--fast"],
            "dir_as_file": lambda p: ["replay", str(p.log), "--bus", "virtual", "--fast",
                                      "--summary", str(p.adir)],
            "file_as_dir": lambda p: ["replay", str(p.log), "--bus", "virtual", "--fast",
                                      "--summary", str(p.afile / "s.json")],
            "full_disk": lambda p: ["replay", str(p.log), "--bus", "virtual", "--fast",
                                    "--summary", str(p.disk / "s.json")] if p.disk else [],
            "stdout_full": lambda p: ["replay", str(p.log), "--bus", "virtual", "--fast"],
            "signal": lambda p: ["replay", str(p.log), "--bus", "virtual", "--fast",
                                 "--summary", p.o("s.json")],
        },
        read=lambda p: p.log, write=lambda p: p.root / "s.json",
        not_here="not_utf8: a log's text is read line by line (a bad line is counted and "
                 "warned of), a DBC is cp1252 by the format's convention",
    ),
    "replay-ecu": Command(
        kinds={
            "missing": lambda p: ["replay-ecu", str(p.root / "no-run"), "--out", p.o("e")],
            "not_utf8": lambda p: ["replay-ecu", str(p.run_dir), "--tolerances", str(p.bad),
                                   "--out", p.o("e")],
            "dir_as_file": lambda p: ["replay-ecu", str(p.run_dir), "--tolerances",
                                      str(p.adir), "--out", p.o("e")],
            "file_as_dir": lambda p: ["replay-ecu", str(p.run_dir), "--out", str(p.afile)],
            "full_disk": lambda p: ["replay-ecu", str(p.run_dir), "--out", str(p.disk / "e")]
            if p.disk else [],
            "stdout_full": lambda p: ["replay-ecu", str(p.run_dir), "--out", p.o("e")],
            "signal": lambda p: ["replay-ecu", str(p.run_dir), "--out", p.o("e")],
        },
        read=lambda p: p.run_dir / "bus.log", write=lambda p: p.root / "e",
    ),
    "replay-plant": Command(
        kinds={
            "missing": lambda p: ["replay-plant", str(p.root / "no-run"), "--out", p.o("e")],
            "not_utf8": lambda p: ["replay-plant", str(p.run_dir), "--tolerances", str(p.bad),
                                   "--out", p.o("e")],
            "dir_as_file": lambda p: ["replay-plant", str(p.run_dir), "--tolerances",
                                      str(p.adir), "--out", p.o("e")],
            "file_as_dir": lambda p: ["replay-plant", str(p.run_dir), "--out", str(p.afile)],
            "full_disk": lambda p: ["replay-plant", str(p.run_dir), "--out",
                                    str(p.disk / "e")] if p.disk else [],
            "stdout_full": lambda p: ["replay-plant", str(p.run_dir), "--out", p.o("e")],
            "signal": lambda p: ["replay-plant", str(p.run_dir), "--out", p.o("e")],
        },
        read=lambda p: p.run_dir / "bus.log", write=lambda p: p.root / "e",
    ),
    "log info": Command(
        kinds={
            "missing": lambda p: ["log", "info", str(p.root / "nope.log")],
            "dir_as_file": lambda p: ["log", "info", str(p.log), "--json", str(p.adir)],
            "file_as_dir": lambda p: ["log", "info", str(p.log), "--json",
                                      str(p.afile / "i.json")],
            "full_disk": lambda p: ["log", "info", str(p.log), "--json", str(p.disk / "i.json")]
            if p.disk else [],
            "stdout_full": lambda p: ["log", "info", str(p.log)],
            "signal": lambda p: ["log", "info", str(p.log), "--json", p.o("i.json")],
        },
        read=lambda p: p.log, write=lambda p: p.root / "i.json",
        not_here="not_utf8: no text input besides the log and the DBC (see replay)",
    ),
    "log cut": Command(
        kinds={
            "missing": lambda p: ["log", "cut", str(p.root / "nope.log"), p.o("c.log")],
            "dir_as_file": lambda p: ["log", "cut", str(p.log), str(p.adir)],
            "file_as_dir": lambda p: ["log", "cut", str(p.log), str(p.afile / "c.log")],
            "full_disk": lambda p: ["log", "cut", str(p.log), str(p.disk / "c.log")]
            if p.disk else [],
            "stdout_full": lambda p: ["log", "cut", str(p.log), p.o("c.log")],
            "signal": lambda p: ["log", "cut", str(p.log), p.o("c.log")],
        },
        read=lambda p: p.log, write=lambda p: p.root / "c.log",
        not_here="not_utf8: see replay",
    ),
    "log convert": Command(
        kinds={
            "missing": lambda p: ["log", "convert", str(p.root / "nope.log"), p.o("c.asc")],
            "dir_as_file": lambda p: ["log", "convert", str(p.log), str(p.adir)],
            "file_as_dir": lambda p: ["log", "convert", str(p.log), str(p.afile / "c.asc")],
            "full_disk": lambda p: ["log", "convert", str(p.log), str(p.disk / "c.asc")]
            if p.disk else [],
            "stdout_full": lambda p: ["log", "convert", str(p.log), p.o("c.asc")],
            "signal": lambda p: ["log", "convert", str(p.log), p.o("c.asc")],
        },
        read=lambda p: p.log, write=lambda p: p.root / "c.asc",
        not_here="not_utf8: see replay",
    ),
    "log mutate": Command(
        kinds={
            "missing": lambda p: ["log", "mutate", str(p.root / "nope.log"), p.o("m.log"),
                                  "--dbc", "eps", "--faults", str(p.faults)],
            "not_utf8": lambda p: ["log", "mutate", str(p.log), p.o("m.log"), "--dbc", "eps",
                                   "--faults", str(p.bad)],
            "dir_as_file": lambda p: ["log", "mutate", str(p.log), str(p.adir), "--dbc", "eps",
                                      "--faults", str(p.faults)],
            "file_as_dir": lambda p: ["log", "mutate", str(p.log), str(p.afile / "m.log"),
                                      "--dbc", "eps", "--faults", str(p.faults)],
            "full_disk": lambda p: ["log", "mutate", str(p.log), str(p.disk / "m.log"),
                                    "--dbc", "eps", "--faults", str(p.faults)] if p.disk else [],
            "stdout_full": lambda p: ["log", "mutate", str(p.log), p.o("m.log"), "--dbc", "eps",
                                      "--faults", str(p.faults)],
            "signal": lambda p: ["log", "mutate", str(p.log), p.o("m.log"), "--dbc", "eps",
                                 "--faults", str(p.faults)],
        },
        read=lambda p: p.log, write=lambda p: p.root / "m.log",
    ),
    "busload": Command(
        kinds={
            "missing": lambda p: ["busload", str(p.root / "nope.dbc"), "--bitrate", "500000"],
            "dir_as_file": lambda p: ["busload", str(p.adir), "--bitrate", "500000"],
            "stdout_full": lambda p: ["busload", str(p.dbc), "--bitrate", "500000"],
            "signal": lambda p: ["busload", str(p.dbc), "--bitrate", "500000"],
        },
        read=lambda p: p.dbc,
        not_here="no output file; not_utf8: a DBC is cp1252 by the format's convention",
    ),
    "campaign": Command(
        kinds={
            "missing": lambda p: ["campaign", str(p.root / "nope.toml"), "--out", p.o("c")],
            "not_utf8": lambda p: ["campaign", str(p.bad), "--out", p.o("c")],
            "dir_as_file": lambda p: ["campaign", str(p.adir), "--out", p.o("c")],
            "file_as_dir": lambda p: ["campaign", str(p.campaign), "--out", str(p.afile)],
            "full_disk": lambda p: ["campaign", str(p.campaign), "--out", str(p.disk / "c"),
                                    "--jobs", "1", "--quiet"] if p.disk else [],
            "stdout_full": lambda p: ["campaign", str(p.campaign), "--out", p.o("c"),
                                      "--jobs", "1"],
            "signal": lambda p: ["campaign", str(p.campaign), "--out", p.o("c"), "--jobs", "1",
                                 "--quiet"],
        },
        read=lambda p: p.campaign, write=lambda p: p.root / "c",
    ),
    "scenario-keys": Command(
        kinds={
            "dir_as_file": lambda p: ["scenario-keys", "--out", str(p.adir)],
            "file_as_dir": lambda p: ["scenario-keys", "--out", str(p.afile / "k.md")],
            "full_disk": lambda p: ["scenario-keys", "--out", str(p.disk / "k.md")]
            if p.disk else [],
            "stdout_full": lambda p: ["scenario-keys"],
            "signal": lambda p: ["scenario-keys", "--out", p.o("k.md")],
        },
        write=lambda p: p.root / "k.md",
        not_here="no input file",
    ),
    "scenarios": Command(
        kinds={"stdout_full": lambda p: ["scenarios"], "signal": lambda p: ["scenarios"]},
        not_here="no file, in or out",
    ),
    "bench": Command(
        kinds={"signal": lambda p: ["bench", "--system", "eps", "--repeat", "1",
                                    "--plant-seconds", "0.05", "--skip-e2e"]},
        not_here="no file, in or out; what it prints comes after minutes of measuring",
    ),
    "a2l": Command(
        kinds={
            "missing": lambda p: ["a2l", "--calibration", str(p.root / "nope.toml"),
                                  "-o", p.o("x.a2l")],
            "not_utf8": lambda p: ["a2l", "--calibration", str(p.bad), "-o", p.o("x.a2l")],
            "dir_as_file": lambda p: ["a2l", "-o", str(p.adir)],
            "file_as_dir": lambda p: ["a2l", "-o", str(p.afile / "x.a2l")],
            "full_disk": lambda p: ["a2l", "-o", str(p.disk / "x.a2l")] if p.disk else [],
            "stdout_full": lambda p: ["a2l"],
            "signal": lambda p: ["a2l", "-o", p.o("x.a2l")],
        },
        write=lambda p: p.root / "x.a2l",
    ),
    **{f"uds {action}": _uds(action, args) for action, args in (
        ("read-dtc", []), ("clear", []), ("read-did", ["0xF187"]), ("write-did", ["0xF187", "00"]),
        ("session", ["3"]), ("security", []), ("reset", []), ("routine", ["0x0201"]),
        ("raw", ["1001"]), ("describe", []))},
    "plant": _node("plant"),
    "ecu": _node("ecu"),
    "record": _node("record"),
}

KINDS = ("missing", "not_utf8", "dir_as_file", "file_as_dir", "full_disk")
"""The kinds run in process (``main(argv)``); ``stdout_full`` and the signals need a process."""


def _commands_of_the_parser() -> set[str]:
    import argparse

    names: set[str] = set()
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        nested = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        if nested:
            names |= {f"{name} {n}" for n in nested[0].choices}
        else:
            names.add(name)
    return names


def test_the_sweep_covers_every_command() -> None:
    assert set(COMMANDS) == _commands_of_the_parser()
    for name, c in COMMANDS.items():
        every = {*KINDS, "stdout_full", "signal"}
        assert set(c.kinds) == every or c.not_here, f"{name}: say why a kind is left out"


@pytest.fixture(scope="module")
def material(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A scenario, its run folder and its log, made once."""
    root = tmp_path_factory.mktemp("material")
    scen = root / "sweep.toml"
    scen.write_text(SCENARIO, encoding="utf-8")
    status = main(["run", str(scen), "--bus", "virtual", "--out", str(root / "run"), "--quiet",
                   "--no-report", "--run-id", "7"])
    assert status in (0, 1) and (root / "run" / "summary.json").is_file()
    return root


@pytest.fixture
def place(tmp_path: Path, material: Path) -> Place:
    root = tmp_path / "user"
    root.mkdir()
    scen = root / "sweep.toml"
    scen.write_text(SCENARIO, encoding="utf-8")
    bad = root / "latin1.toml"
    bad.write_bytes(SCENARIO.encode("latin-1"))
    (root / "adir").mkdir()
    afile = root / "afile"
    afile.write_text("a file\n", encoding="utf-8")
    run_dir = root / "run"
    shutil.copytree(material / "run", run_dir)
    for f in ("summary.json", "decoded_signals.csv", "report.png"):
        (run_dir / f).unlink(missing_ok=True)
    log = root / "drive.log"
    shutil.copyfile(run_dir / "bus.log", log)
    dbc = Path(__file__).resolve().parents[1] / "dbc" / "eps.dbc"
    user_dbc = root / "eps.dbc"
    shutil.copyfile(dbc, user_dbc)
    campaign = root / "campaign.toml"
    campaign.write_text(CAMPAIGN.format(scenario=scen), encoding="utf-8")
    faults = root / "faults.toml"
    faults.write_text(FAULTS, encoding="utf-8")
    return Place(root=root, scen=scen, bad=bad, adir=root / "adir", afile=afile, log=log,
                 run_dir=run_dir, dbc=user_dbc, campaign=campaign, faults=faults)


def _snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _check_ends_well(before: dict[str, str], root: Path, status: int, err: str, expected: int,
                     case: str) -> None:
    assert "Traceback" not in err and "Exception ignored" not in err, (case, err)
    assert status == expected, (case, status, err)
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and err.rstrip("\n").splitlines()[-1] == errors[0], (case, err)
    after = _snapshot(root)
    changed = [f for f, h in before.items() if after.get(f) != h]
    assert changed == [], (case, "the user's files were changed or deleted", changed)
    left = [str(p) for p in root.rglob("*") if p.name.endswith(".tmp") or ".tmp." in p.name]
    assert left == [], (case, "left behind", left)


@pytest.fixture
def full_disk(place: Place) -> Iterator[Place]:
    """``place`` with ``disk``: a small tmpfs filled to its last byte (holding a run folder)."""
    disk = place.root / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a small tmpfs needs root and mount")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        shutil.copytree(place.run_dir, disk / "run")
        fd = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT)
        try:
            for size in (1 << 16, 4096, 512, 1):  # to the last byte
                while True:
                    os.write(fd, b"\0" * size)
        except OSError:
            pass
        finally:
            os.close(fd)
        place.disk = disk
        yield place
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


_CASES = [(name, kind) for name, c in COMMANDS.items() for kind in KINDS if kind in c.kinds]


@pytest.mark.parametrize(("name", "kind"), _CASES, ids=[f"{n}-{k}" for n, k in _CASES])
def test_a_bad_path_is_one_line_exit_2_and_harms_nothing(
    request: pytest.FixtureRequest, place: Place, capsys: pytest.CaptureFixture[str],
    name: str, kind: str,
) -> None:
    if kind == "full_disk":
        place = request.getfixturevalue("full_disk")
    argv = COMMANDS[name].kinds[kind](place)
    before = _snapshot(place.root)
    try:
        status = main(argv)
    except SystemExit as e:
        status = int(e.code or 0)
    _check_ends_well(before, place.root, status, capsys.readouterr().err, 2, f"{name} {kind}")


def _in_a_process(argv: list[str], env: dict[str, str], stdout: int | object,
                  tmp_path: Path) -> tuple[int, str]:
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER, encoding="utf-8")
    done = subprocess.run([sys.executable, str(driver), *argv], env={**os.environ, **env},
                          stdout=stdout, stderr=subprocess.PIPE, text=True, timeout=600,
                          check=False, preexec_fn=_default_signals)
    return done.returncode, done.stderr


class _Zygote:
    """The :data:`ZYGOTE` process of one test worker; :meth:`run` forks a case from it."""

    def __init__(self, tmp: Path) -> None:
        script = tmp / "zygote.py"
        script.write_text(ZYGOTE, encoding="utf-8")
        self.proc = subprocess.Popen([sys.executable, str(script)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, cwd=tmp,
                                     preexec_fn=_default_signals)
        assert self.proc.stdout is not None and self.proc.stdout.readline() == "ready\n"

    def run(self, argv: list[str], env: dict[str, str], tmp_path: Path) -> tuple[int, str]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        err = tmp_path / "stderr.txt"
        self.proc.stdin.write(json.dumps({"argv": argv, "env": env, "stderr": str(err),
                                          "cwd": str(tmp_path)}) + "\n")
        self.proc.stdin.flush()
        status = json.loads(self.proc.stdout.readline())
        return int(status), err.read_text(encoding="utf-8")

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(60)


@pytest.fixture(scope="module")
def zygote(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_Zygote]:
    z = _Zygote(tmp_path_factory.mktemp("zygote"))
    try:
        yield z
    finally:
        z.close()


def _default_signals() -> None:  # test workers may start children with SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


_OUT_CASES = [n for n, c in COMMANDS.items() if "stdout_full" in c.kinds]


@pytest.mark.parametrize("name", _OUT_CASES)
def test_standard_output_on_a_full_device_is_one_line_exit_2(
    place: Place, tmp_path: Path, name: str
) -> None:
    argv = COMMANDS[name].kinds["stdout_full"](place)
    before = _snapshot(place.root)
    with open("/dev/full", "w") as full:
        status, err = _in_a_process(argv, {"SWEEP_SIGNAL": "SIGINT", "SWEEP_PHASE": "none",
                                           "SWEEP_TARGET": "", "SWEEP_MARK": os.devnull},
                                    full, tmp_path)
    _check_ends_well(before, place.root, status, err, 2, f"{name} > /dev/full")


_SIGNAL_CASES = [(name, phase, sig) for name, c in COMMANDS.items() if "signal" in c.kinds
                 for phase in ("work", "read", "write")
                 if phase == "work" or getattr(c, phase) is not None
                 for sig in ("SIGINT", "SIGTERM")]


@pytest.mark.parametrize(("name", "phase", "sig"), _SIGNAL_CASES,
                         ids=[f"{n}-{p}-{s}" for n, p, s in _SIGNAL_CASES])
def test_a_signal_at_each_phase_is_one_line_exit_130_and_harms_nothing(
    place: Place, tmp_path: Path, zygote: _Zygote, name: str, phase: str, sig: str
) -> None:
    c = COMMANDS[name]
    target = "" if phase == "work" else str(getattr(c, phase)(place))
    mark = tmp_path / "fired"
    before = _snapshot(place.root)
    status, err = zygote.run(c.kinds["signal"](place),
                             {"SWEEP_SIGNAL": sig, "SWEEP_PHASE": phase,
                              "SWEEP_TARGET": target, "SWEEP_MARK": str(mark)}, tmp_path)
    assert mark.is_file(), (name, phase, "the phase never came", status, err)
    _check_ends_well(before, place.root, status, err, 130, f"{name} {phase} {sig}")


@pytest.mark.parametrize("module", ["numpy", "can", "cantools", "steer_sil.harness.cli.main"])
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_while_the_command_line_loads_is_one_line_not_a_traceback(
    tmp_path: Path, module: str, sig: str
) -> None:
    mark = tmp_path / "fired"
    status, err = _in_a_process(["scenarios"], {"SWEEP_SIGNAL": sig, "SWEEP_PHASE": "start",
                                                "SWEEP_TARGET": module,
                                                "SWEEP_MARK": str(mark)},
                                subprocess.DEVNULL, tmp_path)
    assert mark.is_file(), (module, "was not imported after the console script started", err)
    assert "Traceback" not in err, err
    assert status == 130 and err.count("\n") == 1 and err.startswith("error: "), (status, err)
    assert sig in err, err

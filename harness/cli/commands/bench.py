"""``steer-sil bench``: speed figures, as medians of repeated runs, side by side in one run.

For the codec and for every registered system (or those given with ``--system``):

1. **codec** — µs per frame for encode + decode of 8-byte E2E frames, the
   compiled codec and cantools' ``Message.encode/decode``, measured in the same run;
2. **plant alone** — the system's plant adapter stepped in process, fed by the
   system's ECU adapter called in the same loop with typed frames (no codec, no
   bus); only the time in ``step`` counts: simulated seconds per wall second;
3. **plant + ECU in process** — the same loop, all of it timed;
4. **end-to-end lockstep** — ``steer-sil run`` in lockstep over ``udp_multicast``
   (plant, ECU and recorder as three processes); its realtime factor.

With ``--hogs N`` every figure is measured twice, first on the machine as it is
and then with N CPU-bound competing processes running, and the ratio is
printed. ``--mode realtime`` adds a realtime run of the first system's bench
scenario (overruns, lateness and work time per tick of plant and ECU).

No pass/fail: the machines are shared and noisy; compare the ratios.
"""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from steer_sil.harness import systems
from steer_sil.harness.can.bench import bench_codec
from steer_sil.harness.can.codec import Codec, Decoded
from steer_sil.harness.can.sil import SIL_FRAMES
from steer_sil.harness.cli.main import ConfigError
from steer_sil.harness.nodes.ecu import make_ecu
from steer_sil.harness.nodes.node import Mode, Periodic
from steer_sil.harness.nodes.plant_core import plant_outputs
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import ScenarioError, bundled_scenarios, load_scenario
from steer_sil.harness.systems.eps.frames import EPS_FRAMES, MotorCmd
from steer_sil.harness.systems.tractor.frames import TRACTOR_FRAMES, AutosteerStatus

__all__ = ["add_subparser", "bench_plant", "bench_scenario", "hogs", "run"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``bench``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "bench", help="codec, plant and end-to-end speed (medians, side by side)",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--system", action="append", default=None,
                   help="a system to measure (repeatable; default: every registered one)")
    p.add_argument("--repeat", type=int, default=5, help="runs per figure (median)")
    p.add_argument("--plant-seconds", type=float, default=3.0,
                   help="simulated seconds per in-process run")
    p.add_argument("--e2e-seconds", type=float, default=3.0,
                   help="simulated seconds per end-to-end run")
    p.add_argument("--bus", default="udp_multicast", help="bus of the end-to-end runs")
    p.add_argument("--skip-e2e", action="store_true", help="only the in-process figures")
    p.add_argument("--hogs", type=int, default=0, metavar="N",
                   help="measure again with N CPU-bound competing processes")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="realtime: add a realtime run (overruns, lateness, work per tick)")
    p.add_argument("--realtime-seconds", type=float, default=10.0,
                   help="simulated seconds of the realtime run")
    p.set_defaults(func=run)
    return p


def _spin() -> None:  # pragma: no cover - runs in a child process
    while True:
        pass


@contextlib.contextmanager
def hogs(n: int) -> Iterator[None]:
    """``n`` CPU-bound processes (at normal priority) while the block runs."""
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_spin, name=f"hog-{i}", daemon=True) for i in range(n)]
    for p in procs:
        p.start()
    try:
        time.sleep(0.2 if n else 0.0)
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.join(5.0)


def bench_scenario(system_name: str) -> str:
    """The scenario a system is measured with (its ``bench_scenario``, else its first)."""

    system = systems.get(system_name)
    name = getattr(system, "bench_scenario", None)
    if isinstance(name, str):
        return name
    for scen in bundled_scenarios():
        if load_scenario(scen).system == system_name:
            return scen
    raise ValueError(f"system {system_name!r} has no bundled scenario to measure")


def shortened(scenario: str, seconds: float) -> Any:
    """The scenario cut to ``seconds`` where that keeps it valid, else as it is."""

    scen = load_scenario(scenario)
    if seconds >= scen.duration_s:
        return scen
    try:
        return scen.with_values({"duration_s": seconds})
    except ScenarioError:  # e.g. set-points beyond the shorter run
        return scen


def bench_plant(scenario: str, seconds: float) -> tuple[float, float, float]:
    """One in-process run: plant-alone rate, plant+ECU rate (sim s / wall s), and the
    ECU adapter's µs per control cycle (feeding its inputs and running the cycle)."""

    scen = shortened(scenario, seconds)
    system = systems.get(scen.system)
    codec = systems.codec_for(system)
    dt = 1e-3
    plant = system.plant(scen, dt, codec)
    ecu = make_ecu(system, scen, codec)
    outs = plant_outputs(system, codec)
    p_sched = Periodic({n: codec.cycle_time_s(n) for n in outs})
    e_sched = Periodic({n: codec.cycle_time_s(n) for n in ecu.outputs})
    every = max(1, round(ecu.period_s / dt))
    inputs = set(ecu.inputs)
    command = system.command_message
    n = round(scen.duration_s / dt)
    counters: dict[str, int] = {}
    in_step = 0.0
    in_ecu = 0.0
    cycles = 0
    clock = time.perf_counter
    t_all = clock()
    for k in range(n):
        t = k * dt
        frames = plant.outputs(k, p_sched.due_at_tick(k, dt), 0)
        t0 = clock()
        for f in frames:
            name = codec.message_name(type(f))
            if name in inputs:
                c = counters[name] = (counters.get(name, -1) + 1) & 15
                ecu.feed(Decoded(f, name, c, True, t), t)
        cmd = None
        if k % every == 0:
            cycles += 1
            for f in ecu.cycle(t, e_sched.due_at_tick(k, dt)):
                if codec.message_name(type(f)) == command:
                    cmd = f
        in_ecu += clock() - t0
        t0 = clock()
        plant.step()
        in_step += clock() - t0
        if cmd is not None:
            plant.command(cmd, 0)
        else:
            plant.hold(0)
    total = clock() - t_all
    sim = n * dt
    return sim / in_step, sim / total, in_ecu / max(1, cycles) * 1e6


def _e2e(scenario: str, seconds: float, bus: str, tmp: Path, tag: str) -> float:
    scen = shortened(scenario, seconds)
    out = run_scenario(scen, bus=bus, mode=Mode.LOCKSTEP, out_dir=tmp / tag, report=False,
                       overwrite=True)
    rate = out.summary.get("realtime_factor")
    return float(rate) if rate is not None else float("nan")


def codec_samples() -> list[tuple[Codec, object]]:
    """The frames of the codec figure: 8-byte E2E frames of the bundled matrices."""
    return [
        (Codec("eps", EPS_FRAMES + SIL_FRAMES), MotorCmd(
            ids_ref_A=12.3, iqs_ref_A=-56.7, field_angle_rad=1.2345, field_speed_rad_s=-311.5,
            enable=True)),
        (Codec("tractor", TRACTOR_FRAMES + SIL_FRAMES), AutosteerStatus(
            state=2, dtc=0x0102, angle_deg=-12.35, set_point_deg=10.05, input_voltage_V=-3.14)),
    ]  # fmt: skip


def _med(xs: list[float]) -> float:
    return statistics.median(xs) if xs else float("nan")


def _say(line: str) -> None:
    """A progress line on stderr (the figures take minutes; stdout gets the results)."""
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


def _measure(args: argparse.Namespace, names: list[str], tmp: Path, tag: str) -> dict[str, Any]:
    out: dict[str, Any] = {"codec": bench_codec(codec_samples(), repeat=max(3, args.repeat),
                                                number=4000)}
    for name in names:
        scen = bench_scenario(name)
        alone, loop, ecu_us, e2e = [], [], [], []
        _say(f"bench ({tag}): {name}, in process, {args.repeat} runs")
        for _ in range(args.repeat):
            a, b, c = bench_plant(scen, args.plant_seconds)
            alone.append(a)
            loop.append(b)
            ecu_us.append(c)
        if not args.skip_e2e:
            for i in range(args.repeat):
                _say(f"bench ({tag}): {name}, end-to-end lockstep, run {i + 1} of {args.repeat}")
                e2e.append(_e2e(scen, args.e2e_seconds, args.bus, tmp, f"{tag}-{name}-{i}"))
        out[name] = {"scenario": scen, "alone": alone, "loop": loop, "ecu_us": ecu_us,
                     "e2e": e2e}
    return out


def _print(label: str, res: dict[str, Any], names: list[str], bus: str) -> None:
    c = res["codec"]
    print(f"== {label}")
    print(f"codec, encode + decode of an 8-byte E2E frame (worst of "
          f"{', '.join(c['frames'])}): compiled {c['compiled_us']:.2f} µs/frame, cantools "
          f"Message.encode/decode {c['cantools_us']:.2f} µs/frame "
          f"({c['cantools_us'] / c['compiled_us']:.1f}x)")
    for name in names:
        r = res[name]
        a, b = _med(r["alone"]), _med(r["loop"])
        line = (f"{name:<8} ({r['scenario']}): plant alone {a:7.2f}x, plant + ECU in process "
                f"{b:7.2f}x, ECU {_med(r['ecu_us']):.1f} µs/cycle")
        if r["e2e"]:
            e = _med(r["e2e"])
            line += (f", end-to-end lockstep over {bus} {e:6.2f}x "
                     f"(= {e / a:.2f} of plant alone; runs "
                     f"{', '.join(f'{x:.2f}' for x in r['e2e'])})")
        print(line)


def _realtime(scenario: str, seconds: float, tmp: Path, tag: str) -> dict[str, Any]:
    scen = shortened(scenario, seconds)
    out = run_scenario(scen, mode=Mode.REALTIME, out_dir=tmp / tag, report=False,
                       overwrite=True)
    s = out.summary
    return {"passed": s["passed"], "timing": s["timing"], "wall": s.get("wall_time_s"),
            "reason": s["reason"]}


def _print_rt(label: str, r: dict[str, Any]) -> None:
    print(f"== realtime {label}: {'PASSED' if r['passed'] else 'FAILED'} ({r['reason']})")
    for node in ("plant", "ecu"):
        t = r["timing"].get(node, {})
        if not t:
            continue
        print(f"  {node:<5} SCHED_FIFO {t.get('sched_fifo')}, overruns {t.get('overruns')} "
              f"(scheduling {t.get('overruns_scheduling', '?')}, work "
              f"{t.get('overruns_work', '?')}), lateness p99 {t.get('lateness_p99_us', 0):.1f} "
              f"µs, work p50/p99/max {t.get('work_p50_us', 0):.0f}/"
              f"{t.get('work_p99_us', 0):.0f}/{t.get('work_max_us', 0):.0f} µs "
              f"(period {t.get('period_us', '?')} µs)")


def run(args: argparse.Namespace) -> int:
    """Handler of ``bench``."""

    if args.repeat < 1:
        raise ConfigError(f"--repeat must be >= 1, got {args.repeat}")
    if args.hogs < 0:
        raise ConfigError(f"--hogs must be >= 0, got {args.hogs}")
    names = args.system or list(systems.available())
    for n in names:
        systems.get(n)
    with tempfile.TemporaryDirectory(prefix="steer-sil-bench-") as tmpname:
        tmp = Path(tmpname)
        idle = _measure(args, names, tmp, "idle")
        _print("as the machine is" if args.hogs else "results", idle, names, args.bus)
        loaded = None
        if args.hogs:
            with hogs(args.hogs):
                loaded = _measure(args, names, tmp, "hogs")
            _print(f"with {args.hogs} CPU-bound competing processes", loaded, names, args.bus)
            print("== ratio with hogs / without")
            for name in names:
                a = _med(loaded[name]["alone"]) / _med(idle[name]["alone"])
                line = f"{name:<8} plant alone {a:.2f}"
                if idle[name]["e2e"]:
                    e = _med(loaded[name]["e2e"]) / _med(idle[name]["e2e"])
                    line += f", end-to-end lockstep {e:.2f}"
                print(line)
        if args.mode == "realtime":
            scen = bench_scenario(names[0])
            _print_rt(f"{scen}, {args.realtime_seconds:g} s",
                      _realtime(scen, args.realtime_seconds, tmp, "rt-idle"))
            if args.hogs:
                with hogs(args.hogs):
                    _print_rt(f"{scen}, {args.realtime_seconds:g} s, {args.hogs} hogs",
                              _realtime(scen, args.realtime_seconds, tmp, "rt-hogs"))
    return 0

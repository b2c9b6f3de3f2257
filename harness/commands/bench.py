"""``steer-sil bench``: throughput figures, as medians of repeated runs.

1. **plant alone** — the scenario's plant stepped in process with no bus; the
   commands come from the real ECU controller called in the same loop (no
   codec, no bus), and only the time spent in ``EpsPlant.step`` counts:
   simulated seconds per wall second.
2. **plant + controller in process** — the same loop, all of it timed.
3. **end-to-end lockstep over udp_multicast** — ``steer-sil run`` in lockstep
   (plant, ECU and recorder as three processes), realtime factor from its
   summary.

Figures are medians over ``--repeat`` runs, printed side by side in one run (no
pass/fail: the machines are shared and noisy).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["add_subparser", "bench_plant", "run"]


def add_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``bench``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "bench", help="plant throughput and end-to-end lockstep rate (medians)",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--scenario", default="eps-standstill-sine", help="scenario to measure")
    p.add_argument("--repeat", type=int, default=5, help="runs per figure (median)")
    p.add_argument("--plant-seconds", type=float, default=3.0,
                   help="simulated seconds per plant-alone run")
    p.add_argument("--e2e-seconds", type=float, default=3.0,
                   help="simulated seconds per end-to-end run")
    p.add_argument("--bus", default="udp_multicast", help="bus of the end-to-end runs")
    p.add_argument("--skip-e2e", action="store_true", help="only the in-process figures")
    p.set_defaults(func=run)
    return p


def bench_plant(scenario: str, seconds: float) -> tuple[float, float]:
    """One in-process run: (plant-alone rate, plant+controller rate) in sim s / wall s."""
    from steer_sil.ecu.calibration import load_calibration
    from steer_sil.ecu.controller import EpsController
    from steer_sil.harness.scenario import load_scenario
    from steer_sil.plant.eps import EpsCommand
    from steer_sil.plant.process import build_plant

    scen = load_scenario(scenario)
    plant = build_plant(scen)
    ecu = EpsController(load_calibration(scen.ecu.calibration), assist_enabled=scen.ecu.assist)
    n = round(seconds / plant.dt_s)
    in_step = 0.0
    clock = time.perf_counter
    t_all = clock()
    for k in range(n):
        t = k * plant.dt_s
        s = plant.sensors()
        ecu.on_hand_torque(t, k & 15, True, s.hand_torque_Nm, 0)
        ecu.on_rotor(t, k & 15, True, s.rotor_speed_rad_s, s.rotor_angle_rad, s.inverter_state)
        if k % 10 == 0:
            j = (k // 10) & 15
            ecu.on_vehicle(t, j, True, s.vehicle_speed_kph, s.steering_wheel_angle_deg)
            ecu.on_inverter_status(t, j, True, s.ids_A, s.iqs_A, s.dc_voltage_V,
                                   s.inverter_state, 0)
        y = ecu.step(t)
        t0 = clock()
        plant.step()
        in_step += clock() - t0
        plant.apply_command(EpsCommand(y.ids_ref_A, y.iqs_ref_A, y.field_angle_rad,
                                       y.field_speed_rad_s, y.enable))
    total = clock() - t_all
    sim = n * plant.dt_s
    return sim / in_step, sim / total


def run(args: argparse.Namespace) -> int:
    """Handler of ``bench``."""
    from steer_sil.harness.node import Mode
    from steer_sil.harness.run import run_scenario
    from steer_sil.harness.scenario import load_scenario

    if args.repeat < 1:
        from steer_sil.harness.cli import ConfigError

        raise ConfigError(f"--repeat must be >= 1, got {args.repeat}")
    alone: list[float] = []
    loop: list[float] = []
    for _ in range(args.repeat):
        a, b = bench_plant(args.scenario, args.plant_seconds)
        alone.append(a)
        loop.append(b)
    print(f"plant alone (in process, no bus):      median {statistics.median(alone):7.2f} "
          f"sim s / wall s  (runs: {', '.join(f'{x:.1f}' for x in alone)})")
    print(f"plant + ECU controller (in process):   median {statistics.median(loop):7.2f} "
          f"sim s / wall s")
    if args.skip_e2e:
        return 0
    scen = load_scenario(args.scenario)
    short = dataclasses.replace(scen, duration_s=args.e2e_seconds)
    rates: list[float] = []
    with tempfile.TemporaryDirectory(prefix="steer-sil-bench-") as tmp:
        src = Path(tmp) / "bench.toml"
        text = Path(scen.source).read_text(encoding="utf-8") if Path(scen.source).is_file() \
            else _bundled_text(scen.name)
        src.write_text(_with_duration(text, short.duration_s), encoding="utf-8")
        for i in range(args.repeat):
            out = run_scenario(str(src), bus=args.bus, mode=Mode.LOCKSTEP,
                               out_dir=Path(tmp) / f"run{i}", report=False)
            rates.append(float(out.summary["realtime_factor"]))
    print(f"end-to-end lockstep over {args.bus}: median {statistics.median(rates):7.2f} "
          f"sim s / wall s  (runs: {', '.join(f'{x:.2f}' for x in rates)})")
    return 0


def _bundled_text(name: str) -> str:
    from importlib import resources

    entry = resources.files("steer_sil.harness.scenarios") / f"{name}.toml"
    return entry.read_text(encoding="utf-8")


def _with_duration(text: str, duration: float) -> str:
    out = []
    for line in text.splitlines():
        if line.strip().startswith("duration_s"):
            line = f"duration_s = {duration!r}"
        out.append(line)
    return "\n".join(out) + "\n"

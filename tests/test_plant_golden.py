"""Golden trajectories of the bundled plants: recorded commands replayed, truth compared.

For each bundled plant (eps parked and moving, ebus, tractor) the first 2 s of its
scenario were run once in process with the system's own ECU in the loop (as
``steer-sil bench`` does: typed frames, no codec, no bus), and the ECU's commands of
every tick and the plant truth of every 10th tick were stored in
``tests/data/plant_golden/<scenario>.npz``. The test replays those commands open loop
into today's plant and compares the truth column by column: the largest difference,
relative to the column's largest magnitude (floor :data:`FLOOR` of its unit), must stay
within :data:`REL_TOL`. Open loop, so that neither a change of the ECU nor the
quantisation of a closed loop hides or amplifies a change of the plant.

The stored files were recorded with the plant implementation of commit 41f7f9a (the
pre-generated right-hand sides; the integrators are those of 20517f9); regenerate them
only for an intended change of the physics::

    python tests/test_plant_golden.py tests/data/plant_golden

The anti-test replays the eps commands into a plant with 3 instead of 4 RK4 substeps
and shows that such a change is far outside the tolerance.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

GOLDEN_DIR = Path(__file__).parent / "data" / "plant_golden"
SCENARIOS = ("eps-standstill-sine", "eps-iso-lane-change", "ebus-turn-in-place-12x4",
             "tractor-track")
SECONDS = 2.0
DT = 1e-3
EVERY = 10
REL_TOL = 1e-9
"""Largest per-column difference over the 2 s, relative to the column's largest |value|."""
FLOOR = 1e-9
"""Smallest column scale (in the column's unit): columns that stay ~0 compare absolutely."""


def _frame_values(frame: Any) -> list[float]:
    return [float(getattr(frame, f.name)) for f in dataclasses.fields(frame)]


def _frame_of(cls: type, values: Sequence[float]) -> Any:
    kinds = {"bool": bool, "int": int}
    args = [kinds.get(str(f.type), float)(v) for f, v in zip(dataclasses.fields(cls), values)]
    return cls(*args)


def _setup(scenario: str, overrides: dict[str, Any] | None = None) -> tuple[Any, ...]:
    from steer_sil.harness import systems
    from steer_sil.harness.nodes.node import Periodic
    from steer_sil.harness.nodes.plant_core import plant_outputs
    from steer_sil.harness.scenario.model import load_scenario

    scen = load_scenario(scenario)
    if overrides:
        scen = scen.with_values(overrides)
    system = systems.get(scen.system)
    codec = systems.codec_for(system)
    plant = system.plant(scen, DT, codec)
    outs = plant_outputs(system, codec)
    sched = Periodic({n: codec.cycle_time_s(n) for n in outs})
    return scen, system, codec, plant, sched


def record(scenario: str) -> dict[str, np.ndarray]:
    """Closed loop in process (the bench loop): commands of every tick, truth every 10th."""
    from steer_sil.harness.can.codec import Decoded
    from steer_sil.harness.nodes.ecu import make_ecu
    from steer_sil.harness.nodes.node import Periodic

    scen, system, codec, plant, sched = _setup(scenario)
    ecu = make_ecu(system, scen, codec)
    e_sched = Periodic({n: codec.cycle_time_s(n) for n in ecu.outputs})
    every = max(1, round(ecu.period_s / DT))
    inputs = set(ecu.inputs)
    n = round(SECONDS / DT)
    counters: dict[str, int] = {}
    cmds: list[list[float]] = []
    has_cmd = np.zeros(n, dtype=np.int8)
    truth: list[Sequence[float]] = []
    cmd_cls: type | None = None
    for k in range(n):
        t = k * DT
        for f in plant.outputs(k, sched.due_at_tick(k, DT), 0):
            name = codec.message_name(type(f))
            if name in inputs:
                c = counters[name] = (counters.get(name, -1) + 1) & 15
                ecu.feed(Decoded(f, name, c, True, t), t)
        cmd = None
        if k % every == 0:
            for f in ecu.cycle(t, e_sched.due_at_tick(k, DT)):
                if codec.message_name(type(f)) == system.command_message:
                    cmd = f
        plant.step()
        if cmd is not None:
            cmd_cls = type(cmd)
            has_cmd[k] = 1
            cmds.append(_frame_values(cmd))
            plant.command(cmd, 0)
        else:
            plant.hold(0)
        if k % EVERY == EVERY - 1:
            truth.append(plant.truth())
    assert cmd_cls is not None
    return {
        "has_cmd": has_cmd,
        "cmds": np.array(cmds, dtype=float),
        "truth": np.array(truth, dtype=float),
        "fields": np.array(plant.truth_fields),
        "command_class": np.array(f"{cmd_cls.__module__}:{cmd_cls.__qualname__}"),
    }


def replay(scenario: str, golden: dict[str, np.ndarray],
           overrides: dict[str, Any] | None = None) -> np.ndarray:
    """The recorded commands open loop into today's plant: truth of every 10th tick."""
    _, system, _, plant, sched = _setup(scenario, overrides)
    # the command's frame class is the system's (the golden file names it as it was
    # recorded, module:qualname; the module may have moved since)
    qual = str(golden["command_class"]).partition(":")[2]
    cls = next(s.type for s in system.frames if s.message == system.command_message)
    assert cls.__qualname__ == qual, (cls, golden["command_class"])
    cmds = iter(golden["cmds"])
    n = len(golden["has_cmd"])
    out: list[Sequence[float]] = []
    for k in range(n):
        plant.outputs(k, sched.due_at_tick(k, DT), 0)
        plant.step()
        if golden["has_cmd"][k]:
            plant.command(_frame_of(cls, next(cmds)), 0)
        else:
            plant.hold(0)
        if k % EVERY == EVERY - 1:
            out.append(plant.truth())
    return np.array(out, dtype=float)


def column_errors(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Per column: max |got − want| / max(max |want|, FLOOR) (NaN columns: equal NaN → 0)."""
    both_nan = np.isnan(got) & np.isnan(want)
    diff = np.where(both_nan, 0.0, np.abs(got - want))
    scale = np.maximum(np.nanmax(np.abs(np.where(np.isnan(want), 0.0, want)), axis=0), FLOOR)
    return np.asarray(np.nanmax(np.where(np.isnan(diff), np.inf, diff), axis=0) / scale)


def _load(scenario: str) -> dict[str, np.ndarray]:
    with np.load(GOLDEN_DIR / f"{scenario}.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_plant_truth_equals_the_recorded_trajectory(scenario: str) -> None:
    golden = _load(scenario)
    got = replay(scenario, golden)
    fields = [str(f) for f in golden["fields"]]
    assert got.shape == golden["truth"].shape
    err = column_errors(got, golden["truth"])
    worst = int(np.argmax(err))
    assert err[worst] <= REL_TOL, (
        f"{scenario}: column {fields[worst]!r} differs by {err[worst]:.3e} of its scale "
        f"(tolerance {REL_TOL:g}); all above: "
        + ", ".join(f"{f}={e:.2e}" for f, e in zip(fields, err) if e > REL_TOL))


def test_anti_fewer_substeps_is_far_outside_the_tolerance() -> None:
    golden = _load("eps-standstill-sine")
    got = replay("eps-standstill-sine", golden, {"plant.substeps": 3})
    assert column_errors(got, golden["truth"]).max() > 1e3 * REL_TOL


def main(argv: Sequence[str]) -> int:
    """Record the golden files into the folder ``argv[0]``."""
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    for scen in SCENARIOS:
        np.savez_compressed(out / f"{scen}.npz", **record(scen))
        print(f"recorded {scen}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Every bundled scenario, full length, lockstep: the ECU and the plant replay bit-exact, and
a changed calibration is a divergence (slow: about a minute per scenario on a busy host)."""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

import pytest

from steer_sil.harness import systems
from steer_sil.harness.replay.ecu import replay_ecu
from steer_sil.harness.replay.plant import replay_plant
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import bundled_scenarios, load_scenario

#: A calibration change per system that shows from the first cycles on: the flux ramp of
#: the EPS ECU (both eps and ebus), the potentiometer offset of the autosteer ECU.
WHAT_IF = {
    "eps": (r"^flux_ramp_time_s = ([0-9.]+)", 1.5),
    "ebus": (r"^flux_ramp_time_s = ([0-9.]+)", 1.5),
    "tractor": (r"^pot_offset_mm = ([0-9.]+)", 1.01),
}


def _what_if(tmp: Path, system: str, calibration: str) -> Path:
    text = (resources.files("steer_sil.ecu.calibrations") / f"{calibration}.toml").read_text(
        encoding="utf-8")
    pattern, factor = WHAT_IF[system]
    new, n = re.subn(pattern, lambda m: m.group(0).replace(
        m.group(1), repr(float(m.group(1)) * factor)), text, count=1, flags=re.M)
    assert n == 1
    path = tmp / f"{calibration}-what-if.toml"
    path.write_text(new, encoding="utf-8")
    return path


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(bundled_scenarios()))
def test_bundled_scenario_replays(name: str, tmp_path: Path) -> None:
    scen = load_scenario(name)
    run = tmp_path / "run"
    run_scenario(scen, bus="virtual", out_dir=run, report=False)
    e = replay_ecu(run)
    assert e.status == 0 and e.comparison.bit_exact and e.comparison.differences == 0
    p = replay_plant(run)
    # the plant replay sends no [[faults]]: a corrupted frame's CRC byte is not replayed
    assert p.status == 0 and (p.comparison.bit_exact or scen.faults) \
        and p.comparison.differences == 0
    assert p.ticks == round(scen.duration_s / 1e-3)
    cal = scen.ecu.calibration or systems.get(scen.system).default_calibration
    w = replay_ecu(run, calibration=str(_what_if(tmp_path, scen.system, cal)))
    assert w.status == 1 and w.comparison.first is not None

"""Plant replay: bit-exact lockstep replays, the zero-order hold of a command (realised from
the next tick), truth tolerances, a realtime run over udp_multicast, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import run_into, strict_json
from hoststall import Witnesses
from pace import realtime_pace

from steer_sil.harness.cli.main import main
from steer_sil.harness.faults.mutate import mutate_log, parse_fault
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.replay.compare import Tolerances, load_tolerances
from steer_sil.harness.replay.plant import replay_plant, write_plant_verdict
from steer_sil.harness.replay.recording import RecordingError


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("replay-plant")
    return {
        "eps": run_into(root, "eps", "eps-standstill-sine", {"duration_s": 1.0}),
        "tractor": run_into(root, "tractor", "tractor-step-left-4v",
                        {"duration_s": 1.0, "guidance.start_s": 0.5}),
        "ebus": run_into(root, "ebus", "ebus-turn-in-place-8x5", {"duration_s": 0.8}),
    }


@pytest.mark.parametrize("system", ["eps", "tractor", "ebus"])
def test_lockstep_plant_replay_is_bit_exact(runs: dict[str, Path], system: str) -> None:
    run = runs[system]
    r = replay_plant(run)
    c = r.comparison
    plant = json.loads((run / "plant.json").read_text())
    assert r.status == 0 and c.same and c.bit_exact and c.differences == 0
    assert r.truth_compared and r.ticks == plant["ticks"]
    sent = sum(plant["frames_sent_by_message"].values())  # SIL_Tick not among them
    assert c.frames.recorded == c.frames.paired == sent
    truth_cols = [n for n in c.signals if "." not in n]
    assert "t_s" in truth_cols and "wall_time_s" not in truth_cols
    assert all(c.signals[n].pairs == plant["ticks"] for n in truth_cols)


def test_a_command_is_realised_from_the_next_tick(runs: dict[str, Path]) -> None:
    """The answer to tick 700 is latched for tick 701: the applied reference differs in the
    truth row of tick 701 and the plant's state from tick 702 on, never before."""
    run = runs["eps"]
    mutated = run / "mutated-command.log"
    mutate_log(run / "bus.log", mutated, "eps",
               [parse_fault("offset:ECU_MotorCmd.IqsRef@0.7-0.7005:+20")])
    r = replay_plant(mutated, tolerances=Tolerances(lsb=0))
    c = r.comparison
    assert r.status == 1 and c.first is not None
    assert (c.first.name, c.first.position["row"]) == ("iqs_ref_A", 701)
    assert c.first.difference == pytest.approx(20.0)
    firsts = {n: s.first.t_s for n, s in c.signals.items() if s.first is not None}
    assert min(firsts.values()) == pytest.approx(0.701)
    state = {n: t for n, t in firsts.items() if n not in ("iqs_ref_A", "u_qs_V", "u_ds_V")}
    assert min(state.values()) == pytest.approx(0.702)
    assert firsts["TAS_Torque.HandTorque"] >= 0.702 - 1e-9


def test_truth_tolerances_and_column_names(runs: dict[str, Path], tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    run = runs["eps"]
    mutated = run / "mutated-command-2.log"
    mutate_log(run / "bus.log", mutated, "eps",
               [parse_fault("offset:ECU_MotorCmd.IqsRef@0.7-0.7005:+20")])
    loose = tmp_path / "loose.toml"
    loose.write_text('[truth]\n"*" = 1e9\n[signals]\n"*" = 1e9\n', encoding="utf-8")
    r = replay_plant(mutated, tolerances=load_tolerances(loose))
    assert r.status == 0 and not r.comparison.bit_exact and r.comparison.differences > 0
    bad = tmp_path / "bad.toml"
    bad.write_text('[truth]\n"no_such_column" = 1\n', encoding="utf-8")
    assert main(["replay-plant", str(run), "--tolerances", str(bad),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"error: {bad}: [truth] 'no_such_column' matches no column of "
                          "plant_truth.csv; expected e.g. ")


def test_verdict_and_plot(runs: dict[str, Path], tmp_path: Path) -> None:
    run = runs["tractor"]
    mutated = run / "mutated-valve.log"
    mutate_log(run / "bus.log", mutated, "tractor",
               [parse_fault("offset:AS_ValveCmd.DutyCoilA@0.6-0.62:+30")])
    r = replay_plant(mutated)
    assert r.status == 1
    paths = write_plant_verdict(r, tmp_path / "v")
    v = strict_json(paths["verdict"])
    assert v["tool"] == "replay-plant" and v["verdict"] == "different"
    assert v["first_divergence"]["t_s"] > 0.6 and v["plot"] == "divergence.png"
    assert paths["plot"].stat().st_size > 10_000


def test_cli_replay_plant(runs: dict[str, Path], tmp_path: Path,
                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay-plant", str(runs["ebus"]), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("same: frames and truth over 800 ticks (lockstep), bit-exact")
    v = strict_json(tmp_path / "a" / "verdict.json")
    assert v["same"] and v["bit_exact"] and v["plot"] is None
    # a bare log: frames only, with --scenario
    log = tmp_path / "bus.log"
    log.write_bytes((runs["ebus"] / "bus.log").read_bytes())
    assert main(["replay-plant", str(log), "--out", str(tmp_path / "b")]) == 2
    assert "expected --scenario" in capsys.readouterr().err
    assert main(["replay-plant", str(log), "--scenario", str(runs["ebus"] / "scenario.toml"),
                 "--out", str(tmp_path / "b")]) == 0
    assert "frames (no plant_truth.csv)" in capsys.readouterr().out


@pytest.mark.multiprocess
@pytest.mark.realtime
def test_realtime_run_plant_replay(tmp_path: Path) -> None:
    pace = realtime_pace("eps", "udp_multicast").require()  # the pace this machine keeps
    with Witnesses() as witnesses:
        run = run_into(tmp_path, "rt", "eps-standstill-sine", {"duration_s": 1.0},
                   bus="udp_multicast", mode=Mode.REALTIME, pace=pace)
    r = replay_plant(run)
    assert r.recording.mode is Mode.REALTIME
    why = (r.comparison.first.describe() if r.comparison.first else "") + "; " + r.note
    if r.status != 0:  # a stall of one plant tick changes when a command was read
        witnesses.explain(1e-3 / pace, f"the replay does not settle: {why[:200]}")
    assert r.status == 0, why
    assert r.comparison.bit_exact, why
    assert r.ticks == json.loads((run / "plant.json").read_text())["ticks"]
    (run / "plant_truth.csv").unlink()
    with pytest.raises(RecordingError, match="wall_time_s"):
        replay_plant(run)

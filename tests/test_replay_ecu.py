"""ECU replay: bit-exact lockstep replays, what-ifs with the exact first divergence, logs of
other tools, the realtime cycle reconstruction (synthetic and on a real realtime run), CLI."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from importlib import resources
from pathlib import Path

import can
import pytest
from helpers import run_into, strict_json
from pace import realtime_pace

from steer_sil.harness import systems
from steer_sil.harness.cli.main import main
from steer_sil.harness.faults.mutate import mutate_log, parse_fault
from steer_sil.harness.nodes.lockstep import TICK_ANSWER
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.replay.compare import Tolerances
from steer_sil.harness.replay.ecu import default_out_dir, replay_ecu, write_verdict
from steer_sil.harness.replay.ecu_common import REASON_CYCLE
from steer_sil.harness.replay.recording import RecordingError, load_recording, lockstep_ticks

EPS_S = 1.0  # the hand starts at 0.5 s (fade-in 0.5 s): the inputs decide the outputs
TRACTOR_S = 1.0


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("replay-ecu")
    return {
        "eps": run_into(root, "eps", "eps-standstill-sine", {"duration_s": EPS_S}),
        "tractor": run_into(root, "tractor", "tractor-step-left-4v",
                        {"duration_s": TRACTOR_S, "guidance.start_s": 0.5}),
    }


def _calibration_copy(tmp: Path, name: str, old: str, new: str) -> Path:
    text = (resources.files("steer_sil.ecu.calibrations") / f"{name}.toml").read_text(
        encoding="utf-8")
    assert text.count(old) == 1, old
    path = tmp / f"{name}-whatif.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


def _ecu_frames(run: Path, system: str) -> list[can.Message]:
    """The ECU's frames in a log, by their DBC sender (independent of the replay code)."""
    codec = systems.codec_for(systems.get(system))
    nodes = set(systems.get(system).ecu_nodes)
    ids = {codec.frame_id(n) for n in codec.message_names
           if not n.startswith("SIL_") and nodes & set(codec.senders(n))}
    return [m for m in can.LogReader(str(run / "bus.log")) if m.arbitration_id in ids]


# --------------------------------------------------------------------------- lockstep


@pytest.mark.parametrize("system", ["eps", "tractor"])
def test_lockstep_replay_is_bit_exact(runs: dict[str, Path], system: str) -> None:
    run = runs[system]
    r = replay_ecu(run)
    c = r.comparison
    recorded = _ecu_frames(run, system)
    assert r.status == 0 and c.same and c.bit_exact
    assert c.differences == 0
    assert c.frames.recorded == c.frames.paired == c.frames.identical == len(recorded)
    ecu = json.loads((run / "ecu.json").read_text())
    assert r.cycles == ecu["cycles"]
    assert r.timing.dependent == {}
    assert all(s.max_abs == 0.0 and s.rms == 0.0 for s in c.signals.values())


def test_lockstep_ticks_follow_the_protocol(runs: dict[str, Path]) -> None:
    rec = load_recording(runs["tractor"])
    ticks = lockstep_ticks(rec)
    # tractor: plant frames every 10 ms, the ECU answers every 10th tick of 1 ms
    assert [t.k for t in ticks[:3]] == [0, 10, 20]
    assert all(t.flags & TICK_ANSWER for t in ticks)
    assert all(t.complete and t.answer_complete for t in ticks)
    assert rec.mode is Mode.LOCKSTEP and rec.dt_s == 1e-3


def test_whatif_calibration_names_the_exact_first_divergence(
    runs: dict[str, Path], tmp_path: Path,
) -> None:
    """Oracle: a lockstep run with the other calibration. Up to the first differing ECU frame
    both runs saw the same inputs, so that frame is the replay's first divergence."""
    cal = _calibration_copy(tmp_path, "eps", "lead_time_s = 0.01", "lead_time_s = 0.02")
    other = run_into(tmp_path, "other", "eps-standstill-sine",
                 {"duration_s": EPS_S, "ecu.calibration": str(cal)})
    matrix = systems.codec_for(systems.get("eps")).matrix
    expected = None
    for a, b in zip(_ecu_frames(runs["eps"], "eps"), _ecu_frames(other, "eps"), strict=True):
        if bytes(a.data) != bytes(b.data):
            va, vb = matrix.decode(a).signals, matrix.decode(b).signals
            sig = next(s for s in va if s != "CRC" and va[s] != vb[s])
            expected = (a.timestamp, matrix.decode(a).name, sig, va[sig], vb[sig])
            break
    assert expected is not None
    r = replay_ecu(runs["eps"], calibration=str(cal), tolerances=Tolerances(lsb=0))
    f = r.comparison.first
    assert r.status == 1 and f is not None
    assert (f.t_s, f.message, f.signal, f.recorded, f.replayed) == pytest.approx(expected)
    assert f.position["tick"] == round(expected[0] / 1e-3)
    assert r.ecu["what_if"] and r.ecu["calibration"] == str(cal)
    # with the default tolerance (one LSB) the first divergence is at or after that one
    r1 = replay_ecu(runs["eps"], calibration=str(cal))
    assert r1.status == 1 and r1.comparison.first is not None
    assert r1.comparison.first.t_s >= expected[0]
    paths = write_verdict(r1, tmp_path / "v")
    assert paths["plot"].stat().st_size > 10_000
    verdict = strict_json(paths["verdict"])
    assert verdict["verdict"] == "different" and verdict["exit_status"] == 1
    assert verdict["first_divergence"]["name"] == r1.comparison.first.name
    assert verdict["plot"] == "divergence.png"
    assert r1.comparison.first.name in verdict["diverging_signals"]


def test_a_mutated_output_is_the_first_divergence(runs: dict[str, Path]) -> None:
    run = runs["eps"]
    mutated = run / "mutated-output.log"
    mutate_log(run / "bus.log", mutated, "eps",
               [parse_fault("offset:ECU_MotorCmd.IqsRef@0.7-0.7005:+20")])
    r = replay_ecu(mutated)
    f = r.comparison.first
    assert f is not None and r.status == 1
    assert (f.name, f.t_s, f.difference) == ("ECU_MotorCmd.IqsRef", pytest.approx(0.7),
                                             pytest.approx(-20.0))
    assert r.comparison.signals["ECU_MotorCmd.IqsRef"].beyond == 1
    assert r.comparison.diverging()[0].name == "ECU_MotorCmd.IqsRef"
    assert len(r.comparison.diverging()) == 1


def test_a_mutated_input_changes_the_answer_of_its_tick(runs: dict[str, Path]) -> None:
    run = runs["eps"]
    mutated = run / "mutated-input.log"
    mutate_log(run / "bus.log", mutated, "eps",
               [parse_fault("offset:TAS_Torque.HandTorque@0.7-0.7005:+2")])
    r = replay_ecu(mutated)
    f = r.comparison.first
    assert f is not None and f.t_s == pytest.approx(0.7) and f.message == "ECU_MotorCmd"
    assert f.position["tick"] == 700


def test_tolerance_overrides_decide_the_verdict(runs: dict[str, Path], tmp_path: Path) -> None:
    cal = _calibration_copy(tmp_path, "eps", "lead_time_s = 0.01", "lead_time_s = 0.02")
    loose = tmp_path / "loose.toml"
    loose.write_text('[signals]\n"ECU_*" = 1e6\n', encoding="utf-8")
    from steer_sil.harness.replay.compare import load_tolerances

    r = replay_ecu(runs["eps"], calibration=str(cal), tolerances=load_tolerances(loose))
    assert r.status == 0 and r.comparison.same and not r.comparison.bit_exact
    assert r.comparison.differences > 0
    # loosen only IqsRef: the first divergence moves to another signal
    part = tmp_path / "part.toml"
    part.write_text('lsb = 1\n[signals]\n"ECU_MotorCmd.IqsRef" = 1e6\n', encoding="utf-8")
    r2 = replay_ecu(runs["eps"], calibration=str(cal), tolerances=load_tolerances(part))
    assert r2.status == 1 and r2.comparison.first is not None
    assert r2.comparison.first.name != "ECU_MotorCmd.IqsRef"
    assert r2.comparison.signals["ECU_MotorCmd.IqsRef"].beyond == 0


def test_candump_of_a_lockstep_run_with_repeats(runs: dict[str, Path], tmp_path: Path) -> None:
    """Epoch time stamps, a segment and an answer sent twice (a retransmission)."""
    frames = list(can.LogReader(str(runs["eps"] / "bus.log")))
    matrix = systems.codec_for(systems.get("eps")).matrix
    out: list[can.Message] = []
    since: list[can.Message] = []  # frames since the last SIL marker
    epoch = 1.7e9
    for m in frames:
        out.append(m)
        name = matrix.decode(m).name
        if name in ("SIL_Tick", "SIL_Ack"):
            key = "TickIndex" if name == "SIL_Tick" else "AckTickIndex"
            if matrix.decode(m).signals[key] == 300:
                out.extend([*since, m])  # sent again: the segment, then the answer
            since = []
        else:
            since.append(m)
    log = tmp_path / "candump.log"
    with can.Logger(str(log)) as w:
        for i, m in enumerate(out):
            w.on_message_received(can.Message(timestamp=epoch + i * 1e-5,
                                              arbitration_id=m.arbitration_id,
                                              data=m.data, is_extended_id=False,
                                              channel="vcan0"))
    with pytest.raises(RecordingError, match="expected --scenario"):
        replay_ecu(log)
    scen = tmp_path / "scenario.toml"
    scen.write_text((runs["eps"] / "scenario.toml").read_text())
    r = replay_ecu(log, scenario=scen)
    assert r.recording.mode is Mode.LOCKSTEP and r.recording.dt_s == 1e-3
    assert r.comparison.bit_exact and r.status == 0


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_other_log_formats(runs: dict[str, Path], tmp_path: Path, suffix: str) -> None:
    from steer_sil.harness.logs.copy import convert_log

    log = tmp_path / f"bus{suffix}"
    convert_log(runs["tractor"] / "bus.log", log)
    r = replay_ecu(log, scenario=runs["tractor"] / "scenario.toml")
    assert r.recording.mode is Mode.LOCKSTEP
    assert r.comparison.bit_exact and r.status == 0
    assert r.comparison.frames.paired == len(_ecu_frames(runs["tractor"], "tractor"))


def test_a_csv_log_cannot_carry_the_lockstep_markers(runs: dict[str, Path],
                                                      tmp_path: Path) -> None:
    # python-can's CSV format has no CAN FD flag: the 12-byte markers are left out and
    # counted, never written as classic frames that would read back wrong
    from steer_sil.harness.logs.copy import convert_log

    src = runs["tractor"] / "bus.log"
    markers = sum(1 for m in can.LogReader(str(src)) if m.is_fd)
    res = convert_log(src, tmp_path / "bus.csv")
    assert markers > 0 and res.unrepresentable == {"fd": markers}


def test_a_run_with_a_lost_frame_replays_bit_exact(tmp_path: Path) -> None:
    run = run_into(tmp_path, "drop", "eps-standstill-sine",
               {"duration_s": 0.6, "faults.0.kind": "loss", "faults.0.target": "TAS_Torque",
                "faults.0.start_s": 0.55, "faults.0.frames": 1})
    assert (run / "retransmissions.log").stat().st_size > 0
    r = replay_ecu(run)
    assert r.comparison.bit_exact and r.status == 0


def _candump_with_loss(run: Path, out: Path, tick: int, *, copy: bool) -> None:
    """A candump of a lockstep run in which the first TAS_Torque of ``tick`` was lost on
    the way and (``copy``) the plant sent the whole segment again on the ECU's request."""
    matrix = systems.codec_for(systems.get("eps")).matrix
    rows: list[can.Message] = []
    seg: list[can.Message] = []
    for m in can.LogReader(str(run / "bus.log")):
        d = matrix.decode(m)
        if d.name == "SIL_Tick" and d.signals["TickIndex"] == tick:
            rows.extend(x for x in seg if x.arbitration_id != 0xA0)  # lost
            rows.append(m)
            if copy:
                rows.append(matrix.encode("SIL_Request", {"RequestAfterTick": tick - 1,
                                                          "RequestKind": 1,
                                                          "RequestRunId": 0}))
                rows.extend([*seg, m])
            seg = []
            continue
        if d.name in ("TAS_Torque", "INV_Rotor", "VGW_Vehicle", "INV_Status"):
            seg.append(m)
            continue
        rows.extend(seg)
        seg = []
        rows.append(m)
    with can.Logger(str(out)) as w:
        for i, m in enumerate(rows):
            m.timestamp = 1.7e9 + i * 1e-5
            w.on_message_received(m)


def test_a_segment_lost_and_sent_again_is_replayed_from_the_copy(
    runs: dict[str, Path], tmp_path: Path,
) -> None:
    scen = runs["eps"] / "scenario.toml"
    log = tmp_path / "loss-and-copy.log"
    _candump_with_loss(runs["eps"], log, 600, copy=True)
    rec = load_recording(log, scenario=scen)
    assert all(t.complete for t in lockstep_ticks(rec))
    r = replay_ecu(rec)
    assert r.comparison.bit_exact and r.status == 0
    # without the copy the ECU of the replay misses a frame the recorded ECU had
    lost = tmp_path / "loss.log"
    _candump_with_loss(runs["eps"], lost, 600, copy=False)
    rec2 = load_recording(lost, scenario=scen)
    assert [t.k for t in lockstep_ticks(rec2) if not t.complete] == [600]
    r2 = replay_ecu(rec2)
    assert r2.status == 1 and r2.comparison.first is not None
    assert r2.comparison.first.position["tick"] >= 600
    assert any("incomplete" in n for n in r2.recording.notes)


# --------------------------------------------------------------------------- realtime (synthetic)


def _as_realtime(run: Path, out: Path, system: str, *, move_tick: int | None = None,
                 epoch: float = 1.7e9, plant_lead: float = 3e-4, ecu_lag: float = 2e-4) -> int:
    """A realtime-style log of a lockstep run: no SIL frames, epoch stamps; the plant's
    frames of tick k arrive ``plant_lead`` before the ECU's deadline k·dt, the ECU's frames
    ``ecu_lag`` after it. ``move_tick``: that tick's plant frames are logged just before the
    previous cycle's ECU frames (after its deadline): read one cycle later than logged.
    Returns the period between the moved frames and their cycle, in ticks."""
    rec = load_recording(run)
    ticks = lockstep_ticks(rec)
    dt = rec.dt_s
    rows: list[tuple[float, can.Message]] = []
    prev_answer = None
    step = 0
    for t in ticks:
        plant = [m for _, m in t.plant]
        if move_tick is not None and t.k == move_tick and prev_answer is not None:
            j = prev_answer
            step = t.k - j
            rows.extend((epoch + j * dt + ecu_lag - 2e-5, m) for m in plant)
        else:
            rows.extend((epoch + t.k * dt - plant_lead, m) for m in plant)
        rows.extend((epoch + t.k * dt + ecu_lag, m) for _, m in t.ecu or [])
        prev_answer = t.k
    rows.sort(key=lambda r: r[0])
    with can.Logger(str(out)) as w:
        for ts, m in rows:
            w.on_message_received(can.Message(timestamp=ts, arbitration_id=m.arbitration_id,
                                              data=m.data, is_extended_id=False))
    return step


@pytest.mark.parametrize("system", ["eps", "tractor"])
def test_realtime_reconstruction_is_bit_exact(runs: dict[str, Path], system: str,
                                              tmp_path: Path) -> None:
    log = tmp_path / "rt.log"
    _as_realtime(runs[system], log, system)
    r = replay_ecu(log, scenario=runs[system] / "scenario.toml")
    assert r.recording.mode is Mode.REALTIME
    assert r.comparison.bit_exact and r.status == 0
    assert r.cycles == json.loads((runs[system] / "ecu.json").read_text())["cycles"]
    assert r.timing.ambiguous_cycles == 0 and r.timing.resolved_cycles == 0


def test_realtime_ambiguous_input_is_resolved(runs: dict[str, Path], tmp_path: Path) -> None:
    log = tmp_path / "rt-moved.log"
    _as_realtime(runs["eps"], log, "eps", move_tick=701)
    scen = runs["eps"] / "scenario.toml"
    naive = replay_ecu(log, scenario=scen, resolve=False)
    assert not naive.comparison.bit_exact  # the manipulation matters
    r = replay_ecu(log, scenario=scen)
    assert r.comparison.bit_exact and r.status == 0
    assert (r.timing.ambiguous_cycles, r.timing.resolved_cycles, r.timing.unresolved_cycles) \
        == (1, 1, 0)
    assert REASON_CYCLE in r.timing.dependent["ECU_MotorCmd.IqsRef"]
    assert r.comparison.signals["ECU_MotorCmd.IqsRef"].timing_dependent


def test_realtime_whatif_uses_the_resolved_assignment(runs: dict[str, Path],
                                                      tmp_path: Path) -> None:
    log = tmp_path / "rt-moved.log"
    _as_realtime(runs["eps"], log, "eps", move_tick=701)
    cal = _calibration_copy(tmp_path, "eps", "lead_time_s = 0.01", "lead_time_s = 0.02")
    lockstep = replay_ecu(runs["eps"], calibration=str(cal), tolerances=Tolerances(lsb=0))
    r = replay_ecu(log, scenario=runs["eps"] / "scenario.toml", calibration=str(cal),
                   tolerances=Tolerances(lsb=0))
    assert r.status == 1 and r.comparison.first is not None and lockstep.comparison.first
    assert r.comparison.first.name == lockstep.comparison.first.name
    assert r.comparison.first.t_s == pytest.approx(lockstep.comparison.first.t_s)
    assert r.comparison.first.replayed == lockstep.comparison.first.replayed


def test_realtime_log_without_ecu_frames_is_an_error(runs: dict[str, Path],
                                                     tmp_path: Path) -> None:
    log = tmp_path / "plant-only.log"
    with can.Logger(str(log)) as w:
        for m in can.LogReader(str(runs["eps"] / "bus.log")):
            if m.arbitration_id in (0xA0, 0xA8):
                w.on_message_received(m)
    with pytest.raises(RecordingError, match="no frame the ECU sent"):
        replay_ecu(log, scenario="eps-standstill-sine")


# --------------------------------------------------------------------------- realtime (processes)


@pytest.fixture(scope="module")
def realtime_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    root = tmp_path_factory.mktemp("replay-rt")
    pace = realtime_pace("eps", "udp_multicast").require()  # the pace this machine keeps
    yield run_into(root, "rt", "eps-standstill-sine", {"duration_s": 1.0}, bus="udp_multicast",
               mode=Mode.REALTIME, pace=pace)


@pytest.mark.multiprocess
@pytest.mark.realtime
def test_realtime_run_replays_where_inputs_decide(realtime_run: Path, tmp_path: Path) -> None:
    """Bit-exact where the log settles which cycle read which input (docs/replay.md: when
    the two schedules run in phase it may not; then only the cycles before the first
    unresolved one are held to it)."""
    r = replay_ecu(realtime_run)
    c = r.comparison
    assert r.recording.mode is Mode.REALTIME
    assert r.cycles == json.loads((realtime_run / "ecu.json").read_text())["cycles"]
    assert c.frames.missing == c.frames.extra == 0
    settled = r.timing.first_unresolved
    why = r.summary_line() + "; " + r.timing.note
    if settled is None:
        assert r.status == 0, why
        for name, s in c.signals.items():
            if name not in r.timing.dependent:
                assert s.differing == 0, name  # bit-exact where the inputs decide
    else:
        assert c.first is None or c.first.position["cycle"] >= settled, why
    verdict = r.verdict()
    assert set(verdict["timing"]["dependent_signals"]) == set(r.timing.dependent)
    cal = _calibration_copy(tmp_path, "eps", "flux_ramp_time_s = 0.2 ", "flux_ramp_time_s = 0.3 ")
    w = replay_ecu(realtime_run, calibration=str(cal))
    assert w.status == 1 and w.comparison.first is not None
    assert w.comparison.first.name == "ECU_MotorCmd.IdsRef"


# --------------------------------------------------------------------------- CLI


def test_cli_replay_ecu(runs: dict[str, Path], tmp_path: Path,
                        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay-ecu", str(runs["tractor"]), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("same: ") and "bit-exact" in out
    v = strict_json(tmp_path / "a" / "verdict.json")
    assert v["same"] and v["bit_exact"] and v["differences"] == 0 and v["plot"] is None
    cal = _calibration_copy(tmp_path, "tractor", "pot_offset_mm = 100.605",
                            "pot_offset_mm = 101.605")
    assert main(["replay-ecu", str(runs["tractor"]), "--calibration", str(cal),
                 "--out", str(tmp_path / "b")]) == 1
    out = capsys.readouterr().out
    assert out.startswith("different: ") and "AS_Status.AngleMeasured" in out
    assert (tmp_path / "b" / "divergence.png").is_file()


def test_cli_default_out_dir_and_errors(runs: dict[str, Path], tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "copy"
    run.mkdir()
    for f in ("bus.log", "scenario.toml", "plant.json"):
        (run / f).write_bytes((runs["tractor"] / f).read_bytes())
    assert main(["replay-ecu", str(run)]) == 0
    assert (run / "replay-ecu" / "verdict.json").is_file()
    r = replay_ecu(run, calibration="tractor")
    assert default_out_dir(r.recording, "replay-ecu", r.ecu["what_if_tag"]) \
        == run / "replay-ecu-tractor"
    assert main(["replay-ecu", str(run), "--calibration", "tractor"]) == 0
    assert (run / "replay-ecu-tractor" / "verdict.json").is_file()
    assert main(["replay-ecu", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: no such run folder or log: {str(tmp_path / 'nothing')!r}"]
    assert main(["replay-ecu", str(run), "--calibration", "no-such-cal"]) == 2
    assert capsys.readouterr().err.startswith("error: ")


@pytest.mark.parametrize(("text", "message"), [
    ("lsb = -1\n", "lsb must be a finite number >= 0, got -1"),
    ("tolerance = 1\n", "unknown key 'tolerance'; expected lsb, [signals], [truth]"),
    ("[signals]\nECU_MotorCmd.IqsRef = 0.5\n",
     "[signals] 'ECU_MotorCmd' must be a number; quote dotted names "
     '("ECU_MotorCmd.IqsRef" = ...)'),
    ('[signals]\n"ECU_MotorCmd.Iqs" = 0.5\n',
     "[signals] 'ECU_MotorCmd.Iqs' matches no signal of eps.dbc (MESSAGE.SIGNAL); expected "
     "e.g. ECU_MotorCmd.Counter, ECU_MotorCmd.FieldAngle, ECU_MotorCmd.FieldSpeed, "
     "ECU_MotorCmd.IdsRef"),
    ('[signals]\n"ECU_MotorCmd.IqsRef" = "big"\n',
     "[signals] 'ECU_MotorCmd.IqsRef' must be a finite number >= 0, got 'big'"),
    ("lsb = \n", "not valid TOML"),
])
def test_tolerance_file_errors_are_one_line(
    runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
    text: str, message: str,
) -> None:
    path = tmp_path / "tol.toml"
    path.write_text(text, encoding="utf-8")
    status = main(["replay-ecu", str(runs["eps"]), "--tolerances", str(path),
                   "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith(f"error: {path}: ")
    assert message in err


def test_discrete_signals_are_exact_by_default() -> None:
    from steer_sil.harness.replay.compare import Comparator

    comp = Comparator(systems.codec_for(systems.get("eps")).matrix)
    tol = {n: comp.tolerance_of(n) for n in comp.signal_names()}
    assert "ECU_MotorCmd.CRC" not in tol
    assert tol["ECU_MotorCmd.IqsRef"] == pytest.approx(0.1)
    assert tol["ECU_MotorCmd.Counter"] == tol["ECU_Status.EcuState"] == 0.0
    assert tol["ECU_Status.DTC"] == tol["ECU_MotorCmd.InverterEnable"] == 0.0
    assert math.isclose(tol["ECU_MotorCmd.FieldAngle"], 2 * math.pi / 4096)


def test_a_run_folder_of_lockstep_protocol_1_replays_bit_exact(runs: dict[str, Path],
                                                               tmp_path: Path) -> None:
    # a run recorded before the digest (8-byte SIL_Tick, 6-byte SIL_Ack, classic CAN):
    # the replay reads its segments by their counts, as that version was
    import shutil

    old = tmp_path / "v1"
    shutil.copytree(runs["eps"], old, ignore=shutil.ignore_patterns("replay-*"))
    frames = []
    for m in can.LogReader(str(runs["eps"] / "bus.log")):
        d = bytes(m.data)
        if m.arbitration_id == 0x7F0:  # TickIndex, TickFlags, FrameCount, TickGap
            m = can.Message(timestamp=m.timestamp, arbitration_id=0x7F0,
                            data=d[0:4] + bytes([d[4] & 0x0F]) + d[5:8], is_extended_id=False,
                            channel=m.channel)
        elif m.arbitration_id == 0x7F1:  # AckTickIndex, AckFrameCount, AckFlags
            m = can.Message(timestamp=m.timestamp, arbitration_id=0x7F1,
                            data=d[0:4] + bytes([d[4], 0]), is_extended_id=False,
                            channel=m.channel)
        frames.append(m)
    assert sum(m.arbitration_id == 0x7F0 and len(m.data) == 8 for m in frames) > 100
    with can.Logger(str(old / "bus.log")) as w:
        for m in frames:
            w.on_message_received(m)
    r = replay_ecu(old)
    assert r.recording.mode is Mode.LOCKSTEP
    assert r.comparison.bit_exact and r.status == 0

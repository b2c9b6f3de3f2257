"""``log mutate``: every fault kind on an EPS log, E2E re-signing, grammar, CLI."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest
from helpers import strict_json

from steer_sil.harness.can.matrix import Matrix
from steer_sil.harness.cli.main import main
from steer_sil.harness.faults.mutate import (
    FaultSpecError,
    LogFaultSpec,
    load_faults,
    mutate_log,
    parse_fault,
)
from steer_sil.harness.logs.read import read_log

SECONDS = 7.0


@pytest.fixture(scope="module")
def matrix() -> Matrix:
    return Matrix("eps")


def _values(name: str, t: float) -> dict[str, float]:
    return {
        "TAS_Torque": {"TAS_Status": 0, "HandTorque": 3.0 * math.sin(2.0 * t)},
        "INV_Rotor": {"InverterState": 1, "RotorSpeed": 10.0 + t, "RotorAngle": (10.0 * t) % 6.28},
        "VGW_Vehicle": {"VehicleSpeed": 50.0 + t, "SteeringWheelAngle": 10.0 * math.sin(t)},
    }[name]


@pytest.fixture(scope="module")
def eps_log(tmp_path_factory: pytest.TempPathFactory, matrix: Matrix) -> Path:
    """Plant side of an EPS run encoded by the Matrix: TAS_Torque and INV_Rotor at 1 ms,
    VGW_Vehicle at 10 ms, counters running, valid CRCs; timestamps start at 1000 s."""
    frames = []
    for name in ("TAS_Torque", "INV_Rotor", "VGW_Vehicle"):
        c = matrix.message(name)
        assert c.cycle_time_s is not None
        for k in range(round(SECONDS / c.cycle_time_s)):
            t = round(k * c.cycle_time_s, 9)
            frames.append(can.Message(
                timestamp=1000.0 + t, arbitration_id=c.frame_id, is_extended_id=False,
                data=c.encode(_values(name, t), counter=k % 16)))
    frames.sort(key=lambda m: (m.timestamp, m.arbitration_id))
    path = tmp_path_factory.mktemp("mutate") / "eps.log"
    with can.Logger(path) as w:
        for m in frames:
            w.on_message_received(m)
    return path


Row = tuple[float, bytes]


def frames_of(path: Path, matrix: Matrix, name: str) -> list[Row]:
    """(time from 1000 s, payload) of message ``name``."""
    fid = matrix.message(name).frame_id
    return [(round(m.timestamp - 1000.0, 6), bytes(m.data)) for m in read_log(path)
            if m.arbitration_id == fid]


def inside(rows: list[Row], start: float, end: float) -> list[Row]:
    return [r for r in rows if start <= r[0] < end]


def outside(rows: list[Row], start: float, end: float) -> list[Row]:
    return [r for r in rows if not start <= r[0] < end]


@pytest.fixture
def mutate(tmp_path: Path, eps_log: Path, matrix: Matrix) -> Iterator[Any]:
    def run(*specs: str) -> tuple[Path, Any]:
        out = tmp_path / "out.log"
        report = mutate_log(eps_log, out, matrix, [parse_fault(s) for s in specs])
        return out, report

    yield run


# ----------------------------------------------------------------------------- kinds


def test_drop(mutate: Any, eps_log: Path, matrix: Matrix) -> None:
    out, rep = mutate("drop:TAS_Torque@2.0-2.1")
    before, after = frames_of(eps_log, matrix, "TAS_Torque"), frames_of(out, matrix, "TAS_Torque")
    assert inside(after, 2.0, 2.1) == []
    assert after == outside(before, 2.0, 2.1)
    assert (rep.faults[0].matched, rep.faults[0].applied) == (100, 100)
    assert rep.frames_written == rep.frames_read - 100
    assert frames_of(out, matrix, "INV_Rotor") == frames_of(eps_log, matrix, "INV_Rotor")


def test_delay_keeps_data_and_time_order(mutate: Any, eps_log: Path, matrix: Matrix) -> None:
    out, rep = mutate("delay:TAS_Torque@2.0-2.5:5ms")
    before, after = frames_of(eps_log, matrix, "TAS_Torque"), frames_of(out, matrix, "TAS_Torque")
    moved = {round(t + 0.005, 6): d for t, d in inside(before, 2.0, 2.5)}
    kept = dict(outside(before, 2.0, 2.5))
    assert len(after) == len(before)
    # 2.500..2.504 are occupied twice: a delayed copy and the frame sent on time
    for t, d in after:
        assert d in (moved.get(t), kept.get(t))
    assert sorted(moved.items()) == sorted(
        (t, d) for t, d in after if 2.005 <= t < 2.505 and moved.get(t) == d)
    stamps = [m.timestamp for m in read_log(out)]
    assert stamps == sorted(stamps)
    assert rep.faults[0].applied == 500


def test_crc_is_corrupted_and_nothing_else(mutate: Any, eps_log: Path, matrix: Matrix) -> None:
    out, _ = mutate("crc:INV_Rotor@3.0-3.05")
    c = matrix.message("INV_Rotor")
    before, after = frames_of(eps_log, matrix, "INV_Rotor"), frames_of(out, matrix, "INV_Rotor")
    assert len(inside(after, 3.0, 3.05)) == 50
    for (t, d0), (t1, d1) in zip(before, after, strict=True):
        assert t == t1
        counter, ok = c.check(d1)
        assert counter == c.check(d0)[0]
        if 3.0 <= t < 3.05:
            assert ok is False
            v0, v1 = c.decode(d0), c.decode(d1)
            assert {k: v for k, v in v1.items() if k != "CRC"} == {
                k: v for k, v in v0.items() if k != "CRC"}
            assert v1["CRC"] == v0["CRC"] ^ 0xFF
        else:
            assert ok is True and d1 == d0


def test_freeze_counter_holds_the_counter_with_a_valid_crc(
    mutate: Any, eps_log: Path, matrix: Matrix
) -> None:
    out, _ = mutate("freeze-counter:TAS_Torque@4.0-4.1")
    c = matrix.message("TAS_Torque")
    after = frames_of(out, matrix, "TAS_Torque")
    win = inside(after, 4.0, 4.1)
    assert len(win) == 100
    checks = [c.check(d) for _, d in win]
    assert {ctr for ctr, _ in checks} == {4000 % 16}  # the counter at the window start
    assert all(ok for _, ok in checks)
    before = frames_of(eps_log, matrix, "TAS_Torque")
    assert [c.decode(d)["HandTorque"] for _, d in win] == [
        c.decode(d)["HandTorque"] for _, d in inside(before, 4.0, 4.1)]
    assert c.check(dict(after)[4.1])[0] == 4100 % 16  # counting again after the window


def test_stuck_holds_the_value_at_the_window_start(
    mutate: Any, eps_log: Path, matrix: Matrix
) -> None:
    out, rep = mutate("stuck:TAS_Torque.HandTorque@5.0-6.0")
    c = matrix.message("TAS_Torque")
    before, after = frames_of(eps_log, matrix, "TAS_Torque"), frames_of(out, matrix, "TAS_Torque")
    held = c.decode(dict(before)[5.0])["HandTorque"]
    win = inside(after, 5.0, 6.0)
    assert {c.decode(d)["HandTorque"] for _, d in win} == {held}
    for (_, d0), (_, d1) in zip(inside(before, 5.0, 6.0), win, strict=True):
        assert c.check(d1) == (c.check(d0)[0], True)  # re-signed, counter kept
    assert outside(after, 5.0, 6.0) == outside(before, 5.0, 6.0)
    assert rep.faults[0].applied == 1000


def test_stuck_without_an_earlier_frame_uses_the_first_in_the_window(
    mutate: Any, eps_log: Path, matrix: Matrix
) -> None:
    out, _ = mutate("stuck:VGW_Vehicle.VehicleSpeed@5.005-5.5")
    c = matrix.message("VGW_Vehicle")
    before = dict(frames_of(eps_log, matrix, "VGW_Vehicle"))
    win = inside(frames_of(out, matrix, "VGW_Vehicle"), 5.005, 5.5)
    # the last frame at or before 5.005 s is the one at 5.000 s
    assert {c.decode(d)["VehicleSpeed"] for _, d in win} == {
        c.decode(before[5.0])["VehicleSpeed"]}


@pytest.mark.parametrize(("spec", "fn"), [
    ("offset:TAS_Torque.HandTorque@5.0-6.0:+2.5", lambda v: v + 2.5),
    ("offset:TAS_Torque.HandTorque@5.0-6.0:-1", lambda v: v - 1.0),
    ("scale:TAS_Torque.HandTorque@5.0-6.0:1.5", lambda v: v * 1.5),
], ids=["offset-plus", "offset-minus", "scale"])
def test_value_edits_are_re_signed(mutate: Any, eps_log: Path, matrix: Matrix, spec: str,
                                   fn: Any) -> None:
    out, rep = mutate(spec)
    c = matrix.message("TAS_Torque")
    before = inside(frames_of(eps_log, matrix, "TAS_Torque"), 5.0, 6.0)
    after = inside(frames_of(out, matrix, "TAS_Torque"), 5.0, 6.0)
    assert len(after) == 1000
    for (_, d0), (_, d1) in zip(before, after, strict=True):
        v0, v1 = c.decode(d0), c.decode(d1)
        assert v1["HandTorque"] == pytest.approx(fn(v0["HandTorque"]), abs=0.0015)
        assert v1["TAS_Status"] == v0["TAS_Status"]
        assert c.check(d1) == (c.check(d0)[0], True)
    assert rep.faults[0].clipped == 0


def test_offset_is_clipped_to_the_dbc_range(mutate: Any, eps_log: Path, matrix: Matrix) -> None:
    out, rep = mutate("offset:TAS_Torque.HandTorque@0.0-1.0:+19")  # 3 sin(2t) up to 2.7 N·m
    c = matrix.message("TAS_Torque")
    vals = [c.decode(d)["HandTorque"] for _, d in
            inside(frames_of(out, matrix, "TAS_Torque"), 0.0, 1.0)]
    orig = [c.decode(d)["HandTorque"] for _, d in
            inside(frames_of(eps_log, matrix, "TAS_Torque"), 0.0, 1.0)]
    assert max(vals) == 20.0
    assert min(vals) == pytest.approx(19.0)
    assert all(v == min(o + 19, 20.0) or v == pytest.approx(o + 19, abs=0.0015)
               for o, v in zip(orig, vals, strict=True))
    assert rep.faults[0].clipped == sum(o + 19 > 20.0 for o in orig) > 100


@pytest.mark.parametrize(("spec", "signal", "expected"), [
    ("out-of-range:VGW_Vehicle.VehicleSpeed@1.0-1.2", "VehicleSpeed", 300.01),
    ("out-of-range:VGW_Vehicle.SteeringWheelAngle@1.0-1.2:low", "SteeringWheelAngle", -3000.1),
    ("out-of-range:VGW_Vehicle.SteeringWheelAngle@1.0-1.2:high", "SteeringWheelAngle", 3000.1),
], ids=["speed-high", "angle-low", "angle-high"])
def test_out_of_range_writes_a_raw_value_beyond_the_dbc_bound(
    mutate: Any, eps_log: Path, matrix: Matrix, spec: str, signal: str, expected: float
) -> None:
    out, rep = mutate(spec)
    c = matrix.message("VGW_Vehicle")
    before = inside(frames_of(eps_log, matrix, "VGW_Vehicle"), 1.0, 1.2)
    after = inside(frames_of(out, matrix, "VGW_Vehicle"), 1.0, 1.2)
    assert len(after) == 20
    other = next(s for s in c.data_signals() if s != signal)
    for (_, d0), (_, d1) in zip(before, after, strict=True):
        v0, v1 = c.decode(d0), c.decode(d1)
        assert v1[signal] == pytest.approx(expected)
        assert v1[other] == v0[other]
        assert c.check(d1) == (c.check(d0)[0], True)
        with pytest.raises(ValueError, match=f'signal "{signal}"'):
            c.encode(v1, counter=0)  # the strict encoder refuses it: truly out of range
    assert rep.faults[0].detail["value"] == pytest.approx(expected)


def test_length(mutate: Any, eps_log: Path, matrix: Matrix) -> None:
    out, _ = mutate("length:TAS_Torque@2.0-2.01:3", "length:INV_Rotor@2.0-2.01:8")
    tas = frames_of(out, matrix, "TAS_Torque")
    before = dict(frames_of(eps_log, matrix, "TAS_Torque"))
    assert {len(d) for _, d in inside(tas, 2.0, 2.01)} == {3}
    assert all(d == before[t][:3] for t, d in inside(tas, 2.0, 2.01))
    assert {len(d) for _, d in outside(tas, 2.0, 2.01)} == {4}
    inv = inside(frames_of(out, matrix, "INV_Rotor"), 2.0, 2.01)
    assert {len(d) for _, d in inv} == {8} and all(d.endswith(b"\0\0") for _, d in inv)
    dlcs = {m.dlc for m in read_log(out) if m.arbitration_id == 0xA0 and len(m.data) == 3}
    assert dlcs == {3}


def test_a_value_edit_and_crc_on_one_frame_stays_corrupted(
    mutate: Any, eps_log: Path, matrix: Matrix
) -> None:
    # the crc fault is given first but applies after the re-signing value edit
    out, _ = mutate("crc:TAS_Torque@5.0-5.1", "offset:TAS_Torque.HandTorque@5.0-5.2:+1")
    c = matrix.message("TAS_Torque")
    after = frames_of(out, matrix, "TAS_Torque")
    assert not any(c.check(d)[1] for _, d in inside(after, 5.0, 5.1))
    assert all(c.check(d)[1] for _, d in inside(after, 5.1, 5.2))
    before = dict(frames_of(eps_log, matrix, "TAS_Torque"))
    assert all(c.decode(d)["HandTorque"] == pytest.approx(
        c.decode(before[t])["HandTorque"] + 1, abs=0.0015) for t, d in inside(after, 5.0, 5.2))


def test_faults_on_a_wrong_length_frame_are_counted_as_failed(
    tmp_path: Path, eps_log: Path, matrix: Matrix
) -> None:
    first = tmp_path / "short.log"
    mutate_log(eps_log, first, matrix, [parse_fault("length:TAS_Torque@1.0-1.01:2")])
    rep = mutate_log(first, tmp_path / "second.log", matrix,
                     [parse_fault("offset:TAS_Torque.HandTorque@1.0-1.02:+1")])
    r = rep.faults[0]
    assert (r.matched, r.applied, r.failed) == (20, 10, 10)
    assert r.first_failure == "t=1.000000 s: payload of 2 bytes, expected 4"


# ----------------------------------------------------------------------------- grammar


@pytest.mark.parametrize(("text", "message"), [
    ("drop:TAS_Torque", "expected a fault spec KIND:MESSAGE[.SIGNAL]@START-[END][:ARG] "
                        "(e.g. drop:TAS_Torque@2.0-2.1), got 'drop:TAS_Torque'"),
    ("dorp:TAS_Torque@1-2", "unknown fault kind 'dorp'; expected one of drop, repeat, stuck, "
                            "offset, scale, out-of-range, freeze-counter, counter-jump, crc, "
                            "length, delay"),
    ("offset:TAS_Torque@1-2:+1", "offset edits a signal: expected offset:MESSAGE.SIGNAL@START-END, "
                                 "got offset:TAS_Torque@1-2:+1"),
    ("drop:TAS_Torque.HandTorque@1-2", "drop acts on whole frames: expected "
                                       "drop:MESSAGE@START-END without a signal, got "
                                       "drop:TAS_Torque.HandTorque@1-2"),
    ("delay:TAS_Torque@1-2:5", "'delay:TAS_Torque@1-2:5': expected a duration with a unit "
                               "(5ms, 250us, 0.01s), got '5'"),
    ("delay:TAS_Torque@1-2", "delay:TAS_Torque@1-2: delay needs a duration > 0 (e.g. :5ms), "
                             "got None"),
    ("offset:TAS_Torque.HandTorque@1-2:abc", "'offset:TAS_Torque.HandTorque@1-2:abc': expected "
                                             "a number after ':', got 'abc'"),
    ("crc:TAS_Torque@1-2:7", "'crc:TAS_Torque@1-2:7': crc takes no argument, got '7'"),
    ("drop:TAS_Torque@2-1", "drop:TAS_Torque@2-1: end must be greater than the start 2.0 s, "
                            "got 1.0"),
    ("out-of-range:VGW_Vehicle.VehicleSpeed@1-2:up",
     "out-of-range:VGW_Vehicle.VehicleSpeed@1-2:up: out-of-range takes high or low, got 'up'"),
], ids=["no-window", "kind", "no-signal", "signal", "unit", "no-arg", "number", "extra-arg",
        "window", "side"])
def test_bad_fault_specs_say_what_was_expected(text: str, message: str) -> None:
    with pytest.raises(FaultSpecError) as e:
        parse_fault(text)
    assert str(e.value) == message


def test_open_window_and_round_trip_of_the_text_form() -> None:
    f = parse_fault("scale:TAS_Torque.HandTorque@5-:0.5")
    assert f.end_s is None and f.contains(1e9) and not f.contains(4.999)
    for text in ("drop:TAS_Torque@2-2.1", "delay:TAS_Torque@2-2.5:5ms",
                 "out-of-range:VGW_Vehicle.VehicleSpeed@1-1.2:low", "length:TAS_Torque@2-:3"):
        assert str(parse_fault(text)) == text
        assert parse_fault(str(parse_fault(text))) == parse_fault(text)


@pytest.mark.parametrize(("spec", "message"), [
    ("drop:TAS_Torqe@1-2", "unknown message"),
    ("offset:TAS_Torque.HandTorqe@1-2:+1",
     'no data signal "HandTorqe" in message "TAS_Torque"; expected one of TAS_Status, HandTorque'),
    ("offset:TAS_Torque.Counter@1-2:+1",
     'no data signal "Counter" in message "TAS_Torque" (Counter is an E2E signal)'),
    ("crc:SIL_Tick@1-2", 'message "SIL_Tick" is not E2E protected'),
    ("length:TAS_Torque@1-2:4", "expected a length other than the DBC's 4 bytes, in 0..8, got 4"),
    ("length:TAS_Torque@1-2:12", "expected a length other than the DBC's 4 bytes, in 0..8, got 12"),
    ("out-of-range:SIL_Tick.TickIndex@1-2",
     'signal "TickIndex" of message "SIL_Tick" has no raw value above its maximum 4294967295'),
], ids=["message", "signal", "e2e-signal", "unprotected", "same-length", "fd-length", "no-room"])
def test_faults_that_do_not_fit_the_dbc(tmp_path: Path, eps_log: Path, matrix: Matrix,
                                        spec: str, message: str) -> None:
    with pytest.raises(FaultSpecError, match=message.replace("(", r"\(").replace(")", r"\)")):
        mutate_log(eps_log, tmp_path / "x.log", matrix, [parse_fault(spec)])
    assert not (tmp_path / "x.log").exists()


def test_toml_fault_list(tmp_path: Path) -> None:
    path = tmp_path / "faults.toml"
    path.write_text(
        '[[fault]]\nkind = "offset"\nmessage = "TAS_Torque"\nsignal = "HandTorque"\n'
        'start_s = 5.0\nend_s = 6.0\nvalue = 2.5\n\n'
        '[[fault]]\nspec = "delay:TAS_Torque@2.0-2.5:5ms"\n', encoding="utf-8")
    assert load_faults(path) == [
        LogFaultSpec(kind="offset", message="TAS_Torque", signal="HandTorque", start_s=5.0,
                  end_s=6.0, value=2.5),
        parse_fault("delay:TAS_Torque@2.0-2.5:5ms"),
    ]
    path.write_text('[[fault]]\nkind = "drop"\nmessage = "TAS_Torque"\nstart = 1.0\n',
                    encoding="utf-8")
    with pytest.raises(FaultSpecError, match=r"fault 1: unknown key\(s\) \['start'\]; expected "
                                             r"some of kind, message, start_s, end_s"):
        load_faults(path)
    path.write_text('[[fault]]\nkind = "drop"\nmessage = "TAS_Torque"\n', encoding="utf-8")
    with pytest.raises(FaultSpecError, match=r"fault 1: .*missing 1 required .*'start_s'"):
        load_faults(path)
    path.write_text("[[fault]\n", encoding="utf-8")
    with pytest.raises(FaultSpecError, match="is not valid TOML"):
        load_faults(path)


# ----------------------------------------------------------------------------- CLI


def test_mutate_cli(tmp_path: Path, eps_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, report = tmp_path / "m.asc", tmp_path / "r.json"
    faults = tmp_path / "f.toml"
    faults.write_text('[[fault]]\nspec = "crc:INV_Rotor@3.0-3.05"\n', encoding="utf-8")
    assert main(["log", "mutate", str(eps_log), str(out), "--dbc", "eps",
                 "--fault", "drop:TAS_Torque@2.0-2.1", "freeze-counter:TAS_Torque@4.0-4.1",
                 "--faults", str(faults), "--report", str(report)]) == 0
    text = capsys.readouterr().out
    assert "drop:TAS_Torque@2-2.1: 100 of 100 frames" in text
    d = strict_json(report)
    assert [f["applied"] for f in d["faults"]] == [100, 100, 50]
    assert main(["log", "info", str(out), "--dbc", "eps"]) == 0
    assert "bad E2E CRC 50 frames" in capsys.readouterr().out


def test_mutate_cli_exit_codes(tmp_path: Path, eps_log: Path,
                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.log"
    assert main(["log", "mutate", str(eps_log), str(out), "--dbc", "eps",
                 "--fault", "drop:TAS_Torque@100-101"]) == 1  # matched no frame
    assert "0 of 0 frames" in capsys.readouterr().out
    assert main(["log", "mutate", str(eps_log), str(out), "--dbc", "eps",
                 "--fault", "drop:TAS_Torque"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: expected a fault spec") and "\n" not in err
    assert main(["log", "mutate", str(eps_log), str(out), "--dbc", "eps"]) == 2
    assert capsys.readouterr().err.strip() == (
        "error: expected at least one --fault SPEC or --faults FILE")
    assert main(["log", "mutate", str(eps_log), str(out), "--dbc", "nope",
                 "--fault", "drop:TAS_Torque@1-2"]) == 2
    assert capsys.readouterr().err.startswith("error: no CAN matrix 'nope'")

"""Bus load: frame lengths (Davis et al. 2007), the EPS schedule, the CLI."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from steer_sil.harness.can.busload import BusLoadError, bus_load, frame_bits
from steer_sil.harness.can.database import load_database
from steer_sil.harness.cli.commands import busload as busload_cmd


@pytest.mark.parametrize(
    ("dlc", "extended", "stuffing", "bits"),
    [
        (8, False, True, 135),  # 111 + 24 stuff bits, incl. 3-bit interframe space
        (8, False, False, 111),
        (0, False, True, 55),
        (0, False, False, 47),
        (4, False, True, 95),
        (8, True, True, 160),
        (8, True, False, 131),
        (0, True, True, 80),
    ],
)
def test_frame_bits(dlc: int, extended: bool, stuffing: bool, bits: int) -> None:
    assert frame_bits(dlc, extended=extended, worst_case_stuffing=stuffing) == bits


def test_frame_bits_rejects_fd_lengths() -> None:
    with pytest.raises(ValueError, match=r"^expected a classic CAN dlc 0..8 bytes, got 9$"):
        frame_bits(9)


def test_eps_schedule_within_limit() -> None:
    report = bus_load(load_database("eps"))
    assert report.bitrate == 1_000_000
    assert len(report.frames) == 7
    assert report.sporadic == ("SIL_Control", "SIL_Request")  # spontaneous: not in the total
    by_name = {f.name: f for f in report.frames}
    assert by_name["ECU_MotorCmd"].bits == 135
    assert by_name["ECU_MotorCmd"].load == pytest.approx(0.135)
    # the lockstep markers: CAN FD frames of 16 and 12 bytes, never on a realtime bus
    assert [(f.name, f.bits) for f in report.lockstep] == [("SIL_Tick", 227), ("SIL_Ack", 187)]
    # 1 ms: 95 + 115 + 135 bits, 10 ms: 115 + 135 + 135 + 135
    assert report.total == pytest.approx((345 + 52) / 1000)
    assert report.total <= 0.70


def test_bitrate_override() -> None:
    db = load_database("eps")
    assert bus_load(db, bitrate=500_000).total == pytest.approx(2 * bus_load(db).total)


TWO_FRAMES = """VERSION ""

BS_:

BU_: A B

BO_ 1 Fast: 8 A
 SG_ X : 0|8@1+ (1,0) [0|255] "-" B

BO_ 2 Slow: 8 A
 SG_ Y : 0|8@1+ (1,0) [0|255] "-" B

BA_DEF_  "Baudrate" INT 10000 1000000;
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_DEF_  "Baudrate" 500000;
BA_DEF_DEF_  "GenMsgCycleTime" 0;
BA_ "Baudrate" 125000;
BA_ "GenMsgCycleTime" BO_ 1 1;
BA_ "GenMsgCycleTime" BO_ 2 {slow};
"""


def write(tmp_path: Path, slow: int) -> Path:
    path = tmp_path / "two.dbc"
    path.write_text(TWO_FRAMES.format(slow=slow), encoding="utf-8")
    return path


def test_missing_cycle_time_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(BusLoadError) as info:
        bus_load(load_database(write(tmp_path, 0)))
    assert str(info.value) == 'message "Slow" has GenMsgCycleTime None; expected a value > 0 ms'


def test_spontaneous_frame_without_cycle_is_sporadic(tmp_path: Path) -> None:
    text = TWO_FRAMES.format(slow=0).replace(
        'BA_DEF_DEF_  "Baudrate" 500000;',
        'BA_DEF_ BO_  "GenMsgSendType" ENUM  "Cyclic","Spontaneous";\n'
        'BA_DEF_DEF_  "GenMsgSendType" "Cyclic";\n'
        'BA_DEF_DEF_  "Baudrate" 500000;',
    ) + 'BA_ "GenMsgSendType" BO_ 2 1;\n'
    path = tmp_path / "sporadic.dbc"
    path.write_text(text, encoding="utf-8")
    report = bus_load(load_database(path))
    assert [f.name for f in report.frames] == ["Fast"]
    assert report.sporadic == ("Slow",)
    assert report.total == pytest.approx(135 / (1e-3 * 125_000))


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="steer-sil")
    busload_cmd.add_subparser(parser.add_subparsers())
    args = parser.parse_args(argv)
    result: int = args.func(args)
    return result


def test_cli_overloaded_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, 10)  # 135 bits per 1 ms at 125 kbit/s = 108 %
    assert run_cli(["busload", str(path)]) == 1
    out = capsys.readouterr().out
    assert "Fast" in out and "Slow" in out
    assert "FAIL: total bus load 118.80 % exceeds the limit 70.00 %" in out


def test_cli_eps_ok(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli(["busload"]) == 0
    out = capsys.readouterr().out
    assert "total 39.70 % of 1000000 bit/s" in out
    assert "lockstep only, not in the total: SIL_Tick (227 bits CAN FD)" in out
    assert "sporadic, not in the total: SIL_Control, SIL_Request" in out
    assert "ECU_MotorCmd" in out


def test_cli_limit_and_bitrate(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli(["busload", "eps", "--limit", "0.3"]) == 1
    assert run_cli(["busload", "eps", "--bitrate", "250000", "--limit", "1.0"]) == 1
    capsys.readouterr()


def test_cli_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli(["busload", str(tmp_path / "missing.dbc")]) == 2
    assert capsys.readouterr().err.startswith("error: no CAN matrix")
    assert run_cli(["busload", "--limit", "1.5"]) == 2
    assert capsys.readouterr().err == "error: expected --limit in (0, 1], got 1.5\n"
    path = write(tmp_path, 0)
    assert run_cli(["busload", str(path)]) == 2
    assert 'message "Slow" has GenMsgCycleTime' in capsys.readouterr().err


def test_doctests() -> None:
    import doctest

    import steer_sil.harness.can.busload

    assert doctest.testmod(steer_sil.harness.can.busload).failed == 0

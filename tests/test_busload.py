"""Bus load: frame lengths (Davis et al. 2007), the EPS schedule, CAN FD, the CLI."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from steer_sil.harness.can.busload import (
    bus_load,
    fd_frame_bits,
    fd_frame_phase_bits,
    frame_bits,
)
from steer_sil.harness.can.database import load_database, load_dbc
from steer_sil.harness.cli.commands import busload as busload_cmd

OPENDBC = Path(__file__).parent / "data" / "opendbc"  # excerpts, see tests/data/README.md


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
    # spontaneous: not in the total
    assert report.sporadic == ("SIL_Control", "SIL_Request", "UDS_PhysReq", "UDS_FuncReq",
                               "UDS_Resp", "XCP_Req", "XCP_Resp")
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


def test_message_without_cycle_time_is_left_out(tmp_path: Path) -> None:
    """Any send type: no cycle time, no schedule; counted, not an error (was: an error)."""
    report = bus_load(load_database(write(tmp_path, 0)))
    assert [f.name for f in report.frames] == ["Fast"]
    assert report.sporadic == ("Slow",) and report.messages == 2
    assert report.total == pytest.approx(135 / (1e-3 * 125_000))


def test_opendbc_event_messages_are_left_out_with_a_count(
        capsys: pytest.CaptureFixture[str]) -> None:
    """FORD_CADS: XCP_MRR_DAQ_RESP has no cycle time and a send type "Yes" (was: exit 2)."""
    dbc = OPENDBC / "FORD_CADS_excerpt.dbc"
    assert run_cli(["busload", str(dbc), "--bitrate", "500000"]) == 0
    out = capsys.readouterr().out
    assert "no cycle time, not in the total: 1 of 3 messages (XCP_MRR_DAQ_RESP)" in out
    # 135 bits every 30 ms and every 1000 ms at 500 kbit/s
    assert f"total {100 * 135 * (1 / 0.03 + 1 / 1.0) / 500_000:.2f} % of 500000 bit/s" in out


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
    assert ("no cycle time, not in the total: 7 of 16 messages (SIL_Control, SIL_Request, "
            "UDS_PhysReq, UDS_FuncReq, UDS_Resp, XCP_Req, XCP_Resp)") in out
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
    assert run_cli(["busload", str(OPENDBC / "FORD_CADS_excerpt.dbc")]) == 2
    assert capsys.readouterr().err == (
        "error: no bitrate: the DBC has no 'Baudrate' attribute; expected "
        'BA_ "Baudrate" <bit/s> or an explicit bitrate\n')
    assert run_cli(["busload", "--data-bitrate", "0"]) == 2
    assert capsys.readouterr().err == "error: expected a data bitrate > 0 bit/s, got 0\n"


# ------------------------------------------------------------------------- CAN FD


def test_fd_phase_bits_add_up() -> None:
    for length in (0, 8, 12, 64):
        for extended in (False, True):
            nominal, data = fd_frame_phase_bits(length, extended=extended)
            assert nominal + data == fd_frame_bits(length, extended=extended)
            assert nominal == (33 if not extended else 56)  # arbitration + stuff + 12 tail bits


FD_FRAMES = """VERSION ""

BS_:

BU_: A B

BO_ 1 Long: 64 A
 SG_ X : 0|8@1+ (1,0) [0|255] "-" B

BO_ 2 Odd: 10 A
 SG_ Y : 0|8@1+ (1,0) [0|255] "-" B

BO_ 3 Switch: 16 A
 SG_ Z : 0|8@1+ (1,0) [0|255] "-" B

BA_DEF_  "Baudrate" INT 10000 1000000;
BA_DEF_  "BaudrateCANFD" INT 10000 8000000;
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_ BO_  "VFrameFormat" ENUM  "StandardCAN","ExtendedCAN","reserved","J1939PG","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","StandardCAN_FD","ExtendedCAN_FD";
BA_DEF_ BO_  "CANFD_BRS" ENUM  "0","1";
BA_DEF_DEF_  "Baudrate" 500000;
BA_DEF_DEF_  "BaudrateCANFD" 2000000;
BA_DEF_DEF_  "GenMsgCycleTime" 0;
BA_DEF_DEF_  "VFrameFormat" "StandardCAN";
BA_DEF_DEF_  "CANFD_BRS" "0";
BA_ "Baudrate" 500000;
BA_ "BaudrateCANFD" 2000000;
BA_ "GenMsgCycleTime" BO_ 1 10;
BA_ "GenMsgCycleTime" BO_ 2 10;
BA_ "GenMsgCycleTime" BO_ 3 10;
BA_ "VFrameFormat" BO_ 3 14;
BA_ "CANFD_BRS" BO_ 3 1;
"""


def test_fd_frames_by_vframeformat_brs_and_bitrates(tmp_path: Path) -> None:
    """A 64-byte message not marked CAN FD is a CAN FD frame (was: a self-contradictory
    error); a 10-byte one goes in a 12-byte frame; CANFD_BRS 1 switches to BaudrateCANFD."""
    path = tmp_path / "fd.dbc"
    path.write_text(FD_FRAMES, encoding="utf-8")
    report = bus_load(load_database(path))
    by_name = {f.name: f for f in report.frames}
    assert report.data_bitrate == 2_000_000
    assert (by_name["Long"].kind, by_name["Long"].dlc, by_name["Long"].bits) == (
        "FD", 64, fd_frame_bits(64))
    assert (by_name["Odd"].kind, by_name["Odd"].dlc) == ("FD", 12)
    switch = by_name["Switch"]
    nominal, data = fd_frame_phase_bits(16)
    assert (switch.kind, switch.data_bits) == ("FD+BRS", data)
    assert switch.load == pytest.approx((nominal / 500_000 + data / 2_000_000) / 0.01)
    assert report.notes == (
        "2 messages longer than 8 bytes without VFrameFormat CAN FD counted as CAN FD frames: "
        "Long, Odd",
        "1 message of a length no CAN FD frame has counted in the next CAN FD length: Odd",
    )
    # an explicit data bitrate wins over the DBC's
    faster = bus_load(load_database(path), data_bitrate=4_000_000)
    assert faster.frames[2].load == pytest.approx((nominal / 500_000 + data / 4_000_000) / 0.01)


def test_opendbc_all_fd_matrix(capsys: pytest.CaptureFixture[str]) -> None:
    """ford_lincoln_base_pt: every message CAN FD (VFrameFormat), BusType "CAN FD", no
    CANFD_BRS, no bitrates in the DBC."""
    dbc = OPENDBC / "ford_lincoln_base_pt_excerpt.dbc"
    db, notes = load_dbc(dbc)
    assert notes == ()
    bits = fd_frame_bits(8)
    at_nominal = bus_load(db, bitrate=500_000)  # no data bitrate: nominal all through
    assert [f.kind for f in at_nominal.frames] == ["FD"] * 4
    assert at_nominal.sporadic == ("TesterPhysicalReqVDM_FD1",)
    assert at_nominal.total == pytest.approx(bits * (3 / 0.01 + 1 / 0.5) / 500_000)
    assert at_nominal.notes[0].startswith("4 CAN FD frames counted at the nominal bitrate")
    nominal, data = fd_frame_phase_bits(8)
    assert run_cli(["busload", str(dbc), "--bitrate", "500000",
                    "--data-bitrate", "2000000"]) == 0
    out = capsys.readouterr().out
    total = (nominal / 500_000 + data / 2_000_000) * (3 / 0.01 + 1 / 0.5)
    assert (f"total {100 * total:.2f} % of 500000 bit/s, CAN FD data phase at 2000000 bit/s"
            in out)
    assert "AWD_Torque_Data" in out and "FD+BRS" in out and "note:" not in out


def test_doctests() -> None:
    import doctest

    import steer_sil.harness.can.busload

    assert doctest.testmod(steer_sil.harness.can.busload).failed == 0

"""One DBC loading rule for every command that reads a DBC: strictly, else non-strictly
with a note (an opendbc matrix with overlapping signals, tests/data/README.md)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from steer_sil.harness.can.database import CodecError, load_database, load_dbc
from steer_sil.harness.cli.main import main

VW_MQB = Path(__file__).parent / "data" / "opendbc" / "vw_mqb_excerpt.dbc"
NOTE = ('vw_mqb_excerpt.dbc loaded non-strictly: DBC: "The signals PLA_Bremsverzoegerung and '
        'PLA_Bremsmoment are overlapping in message PLA_01."')


@pytest.fixture
def log(tmp_path: Path) -> Path:
    path = tmp_path / "bus.log"  # PLA_01 (0x130) twice, Airbag_03 (0x041) once, 0x7FF unknown
    path.write_text("(0.000000) vcan0 130#0000000000000000\n"
                    "(0.010000) vcan0 041#0000000000000000\n"
                    "(0.020000) vcan0 130#0000000000000000\n"
                    "(0.030000) vcan0 7FF#00\n", encoding="utf-8")
    return path


def test_load_dbc_falls_back_with_a_one_line_note() -> None:
    with pytest.raises(CodecError, match="overlapping"):
        load_database(VW_MQB)  # the codec's rule stays strict
    db, notes = load_dbc(VW_MQB)
    assert [m.name for m in db.messages] == ["PLA_01", "Airbag_03"]
    assert notes == (NOTE,)
    assert load_dbc("eps")[1] == ()


def test_load_dbc_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no CAN matrix"):
        load_dbc(tmp_path / "none.dbc")
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ x\n", encoding="utf-8")
    with pytest.raises(CodecError, match=r"^cannot load CAN matrix"):
        load_dbc(bad)


def test_log_info_reads_it_with_the_note(log: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out_json = tmp_path / "info.json"
    assert main(["log", "info", str(log), "--dbc", str(VW_MQB), "--json", str(out_json)]) == 0
    out = capsys.readouterr().out
    assert f"DBC {VW_MQB}: known 2 ids / 3 frames, unknown 1 ids / 1 frames" in out
    assert f"note: {NOTE}" in out
    assert json.loads(out_json.read_text())["dbc_notes"] == [NOTE]


def test_log_cut_reads_it_with_the_note(log: Path, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cut.log"
    assert main(["log", "cut", str(log), str(out), "--dbc", str(VW_MQB), "--id", "PLA_01"]) == 0
    captured = capsys.readouterr()
    assert captured.err == f"note: {NOTE}\n"
    assert "cut 2 of 4 frames" in captured.out
    assert out.read_text().count("130#") == 2


def test_replay_reads_it_with_the_note(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(log), "--bus", "virtual:dbc-loading", "--fast",
                 "--dbc", str(VW_MQB), "--exclude-id", "Airbag_03"]) == 0
    captured = capsys.readouterr()
    assert captured.err.startswith(f"note: {NOTE}\n")


def test_busload_reads_it_with_the_note(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["busload", str(VW_MQB), "--bitrate", "500000"]) == 0
    out = capsys.readouterr().out
    assert f"note: {NOTE}" in out
    assert "no cycle time, not in the total: 2 of 2 messages (PLA_01, Airbag_03)" in out


def test_timing_reads_it_with_the_same_note(log: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["timing", str(log), "--dbc", str(VW_MQB), "--out", str(tmp_path / "t")]) in (0, 1)
    assert f"note: {NOTE}" in capsys.readouterr().out


def test_a_dbc_no_mode_reads_is_one_line_exit_2(log: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ x\n", encoding="utf-8")
    for argv in (["log", "info", str(log), "--dbc", str(bad)],
                 ["log", "cut", str(log), str(tmp_path / "c.log"), "--dbc", str(bad)],
                 ["replay", str(log), "--bus", "virtual:dbc-bad", "--dbc", str(bad)],
                 ["busload", str(bad), "--bitrate", "500000"],
                 ["timing", str(log), "--dbc", str(bad)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("error: cannot load CAN matrix") and err.count("\n") == 1, err

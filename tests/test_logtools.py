"""Log tools: robust reading, info, cut, convert (the ``steer-sil log`` subcommands)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can
import pytest
from helpers import strict_json

from steer_sil.harness.cli.main import main
from steer_sil.harness.logs.copy import convert_log, cut_log
from steer_sil.harness.logs.info import log_info
from steer_sil.harness.logs.read import LogFormatError, ReadStats, read_log
from steer_sil.harness.logs.select import FrameSelection, build_selection

DATA = Path(__file__).parent / "data"
ASC = DATA / "python-can_logfile.asc"
BLF_FD = DATA / "python-can_issue_1905.blf"
TRC = DATA / "python-can_test_CanMessage_V2_1.trc"


def write_log(path: Path, frames: Sequence[can.Message]) -> Path:
    with can.Logger(path) as w:
        for msg in frames:
            w.on_message_received(msg)
    return path


def frame(t: float, fid: int, data: bytes = b"\x01\x02", **kw: Any) -> can.Message:
    return can.Message(timestamp=t, arbitration_id=fid, is_extended_id=fid > 0x7FF, data=data,
                       **kw)


# ----------------------------------------------------------------------------- reading


@pytest.mark.parametrize(
    ("name", "text", "frames", "first"),
    [
        ("bad.log", "(0.0) can0 0A0#01\n(0.1) can0 0A0#zz\n(0.2) can0 0A0#02\n", 2, "line 2"),
        ("bad.csv", "timestamp,arbitration_id,extended,remote,error,dlc,data\n"
                    "0.0,0xa0,0,0,0,1,AQ==\nbroken\n0.1,0xa0,0,0,0,1,Ag==\n", 2, "line 3"),
        ("bad.asc", ASC.read_text(encoding="utf-8").replace(
            "3.148421 1  18EBFF00x       Rx d 8 02 1F DE 80 25",
            "3.148421 1  18EBFF00x       Rx d 8 02 1F DE 80 ZZ"), 19, "line 20"),
    ],
    ids=["candump", "csv", "asc"],
)
def test_a_malformed_line_is_skipped_and_counted(
    tmp_path: Path, name: str, text: str, frames: int, first: str
) -> None:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    stats = ReadStats()
    msgs = list(read_log(path, stats))
    assert len(msgs) == stats.frames == frames
    assert stats.malformed == 1
    assert stats.first_malformed is not None and stats.first_malformed.startswith(first + ":")
    # the frames around the bad line are the reader's own, none repeated
    assert len({m.timestamp for m in msgs}) == frames


def test_stateful_reader_restart_delivers_each_frame_once(tmp_path: Path) -> None:
    text = ASC.read_text(encoding="utf-8")
    bad = text.replace("17.876708 1  6F9             Rx   d 8 05",
                       "17.876708 1  6F9             Rx   d 8 QQ")
    path = tmp_path / "bad.asc"
    path.write_text(bad, encoding="utf-8")
    good = [(m.timestamp, m.arbitration_id) for m in read_log(ASC)]
    got = [(m.timestamp, m.arbitration_id) for m in read_log(path)]
    assert got == [g for g in good if g[1] != 0x6F9]


def test_too_many_malformed_lines_is_one_error(tmp_path: Path) -> None:
    path = tmp_path / "junk.log"
    path.write_text("".join(f"junk line {k}\n" for k in range(20)), encoding="utf-8")
    with pytest.raises(LogFormatError, match=r"more than 5 malformed lines \(first: line 1: "):
        list(read_log(path, max_malformed=5))


def test_undecodable_bytes_are_a_malformed_line(tmp_path: Path) -> None:
    path = tmp_path / "bin.log"
    path.write_bytes(b"(0.0) can0 0A0#01\n\xff\xfe\x00garbage\n(0.1) can0 0A0#02\n")
    stats = ReadStats()
    assert len(list(read_log(path, stats))) == 2 and stats.malformed == 1


def test_gzip_text_logs_are_read(tmp_path: Path) -> None:
    import gzip

    path = tmp_path / "a.asc.gz"
    path.write_bytes(gzip.compress(ASC.read_bytes()))
    assert len(list(read_log(path))) == 20


def test_a_broken_binary_log_is_one_error(tmp_path: Path) -> None:
    path = tmp_path / "g.blf"
    path.write_bytes(b"not a blf file at all, but long enough to look at" * 3)
    with pytest.raises(LogFormatError, match=r"^cannot read .*g\.blf.: can\.io\.blf\.BLFParseError: Unexpected file format$"):
        list(read_log(path))


def test_unknown_suffix_fails_at_the_call(tmp_path: Path) -> None:
    (tmp_path / "a.xyz").write_text("x", encoding="utf-8")
    with pytest.raises(LogFormatError, match=r"unknown log format '\.xyz'; expected one of"):
        read_log(tmp_path / "a.xyz")


# ----------------------------------------------------------------------------- info


def test_info_of_a_third_party_asc() -> None:
    info = log_info(ASC)
    assert (info.frames, info.error_frames, info.remote_frames, info.fd_frames,
            info.extended_frames) == (20, 4, 4, 4, 9)
    assert info.duration_s == pytest.approx(28.305898)
    j1939 = info.ids[(0x18EBFF00, True)]
    assert j1939.count == 8
    assert j1939.first_s == pytest.approx(0.597426)
    assert j1939.last_s == pytest.approx(17.747887)
    assert j1939.mean_rate_hz == pytest.approx(7 / (17.747887 - 0.597426))
    assert info.ids[(0x4EE, False)].lengths == {64}
    assert info.channels == {"0": 8, "1": 7, "2": 2, "3": 2, "4": 1}
    assert info.coverage() is None


def test_info_with_a_dbc_reports_coverage(tmp_path: Path) -> None:
    frames = [frame(k * 1e-3, 0xA0, bytes(4)) for k in range(10)]       # TAS_Torque, 4 bytes
    frames += [frame(0.011, 0xA0, bytes(3)), frame(0.012, 0xA0, bytes(5))]  # wrong length
    frames += [frame(0.02, 0x123, bytes(8)), frame(0.03, 0x18EBFF00, bytes(8))]  # unknown
    path = write_log(tmp_path / "a.log", frames)
    info = log_info(path, "eps")
    cov = info.coverage()
    assert cov == {
        "dbc": "eps", "known_ids": 1, "unknown_ids": 2, "known_frames": 12,
        "unknown_frames": 2, "length_mismatch_frames": 2, "crc_bad_frames": 10,
        "unknown": ["0x123", "0x18EBFF00"],
    }
    assert info.ids[(0xA0, False)].message == "TAS_Torque"
    text = info.format()
    assert "TAS_Torque" in text and "(unknown)" in text
    assert ("known 1 ids / 12 frames, unknown 2 ids / 2 frames, length mismatch 2 frames, "
            "bad E2E CRC 10 frames") in text  # zero payloads: CRC 0 is not their CRC
    assert info.ids[(0xA0, False)].crc_bad == 10


def test_info_cli_writes_strict_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "info.json"
    assert main(["log", "info", str(TRC), "--json", str(out)]) == 0
    d = strict_json(out)
    assert d["frames"] == 11 and d["remote_frames"] == 1 and d["extended_frames"] == 7
    single = [i for i in d["ids"] if i["count"] == 1]
    assert all(i["mean_rate_hz"] is None for i in single)
    assert "frames: 11" in capsys.readouterr().out


# ----------------------------------------------------------------------------- cut


def test_cut_window_is_half_open_and_keeps_timestamps(tmp_path: Path) -> None:
    src = write_log(tmp_path / "a.log", [frame(50.0 + k * 0.01, 0x100 + k) for k in range(10)])
    first = cut_log(src, tmp_path / "first.log", FrameSelection(end_s=0.05))
    second = cut_log(src, tmp_path / "second.log", FrameSelection(start_s=0.05))
    a = [m.arbitration_id for m in read_log(tmp_path / "first.log")]
    b = [m.arbitration_id for m in read_log(tmp_path / "second.log")]
    assert a == [0x100 + k for k in range(5)] and b == [0x100 + k for k in range(5, 10)]
    assert first.frames_written + second.frames_written == 10
    assert first.rejected == {"window": 5}
    assert next(read_log(tmp_path / "second.log")).timestamp == pytest.approx(50.05)


def test_cut_by_ids_and_nodes(tmp_path: Path) -> None:
    frames = [frame(k * 1e-3, fid, bytes(4)) for k in range(4) for fid in (0xA0, 0x90, 0xB0)]
    src = write_log(tmp_path / "a.log", frames)
    cut_log(src, tmp_path / "ids.log", build_selection(ids=["0x90"], exclude_ids=[]))
    assert {m.arbitration_id for m in read_log(tmp_path / "ids.log")} == {0x90}
    cut_log(src, tmp_path / "names.log",
            build_selection(dbc="eps", exclude_ids=["TAS_Torque"]))
    assert {m.arbitration_id for m in read_log(tmp_path / "names.log")} == {0x90, 0xB0}
    result = cut_log(src, tmp_path / "ecu.log", build_selection(dbc="eps",
                                                                 from_nodes=["EPS_ECU"]))
    assert {m.arbitration_id for m in read_log(tmp_path / "ecu.log")} == {0x90}
    assert result.rejected == {"node": 8}


def test_cut_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "j1939.asc"
    assert main(["log", "cut", str(ASC), str(out), "--start", "3", "--end", "20.2",
                 "--id", "0x18EBFF00"]) == 0
    assert [m.arbitration_id for m in read_log(out)] == [0x18EBFF00] * 4
    assert "cut 4 of 20 frames" in capsys.readouterr().out
    assert main(["log", "cut", str(ASC), str(ASC)]) == 2
    assert "is the input log" in capsys.readouterr().err


# ----------------------------------------------------------------------------- convert


@pytest.mark.parametrize("chain", [[".asc", ".blf", ".log"], [".csv", ".log"], [".trc", ".asc"],
                                   [".log.gz", ".blf"]],
                         ids=["asc-blf-log", "csv-log", "trc-asc", "gz-blf"])
def test_convert_round_trip_keeps_classic_frames(tmp_path: Path, chain: list[str]) -> None:
    frames = [frame(10.0 + k * 0.001, 0xA0 + k % 3, bytes([k % 256, 1, 2, 3])) for k in range(50)]
    frames.append(frame(10.1, 0x18EBFF00, bytes(8)))
    src = write_log(tmp_path / "src.log", frames)
    prev = src
    for i, suffix in enumerate(chain):
        nxt = tmp_path / f"step{i}{suffix}"
        r = convert_log(prev, nxt)
        assert r.frames_written == r.frames_read == 51
        prev = nxt
    got = list(read_log(prev))
    start = got[0].timestamp
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == [
        (m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in frames]
    assert [m.timestamp - start for m in got] == pytest.approx(
        [m.timestamp - 10.0 for m in frames], abs=2e-6)


def test_convert_counts_what_the_format_cannot_store(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    r = convert_log(ASC, tmp_path / "a.trc")
    assert r.unrepresentable == {"error": 4, "remote": 4, "fd": 2}
    assert r.frames_written == 10 == len(list(read_log(tmp_path / "a.trc")))
    assert main(["log", "convert", str(ASC), str(tmp_path / "b.trc")]) == 1
    out = capsys.readouterr().out
    assert "(left out: frames a .trc file cannot store: error 4, fd 2, remote 4)" in out
    assert out.count("left out") == 1  # it said "(left out: none)" and then the kinds
    assert main(["log", "convert", str(BLF_FD), str(tmp_path / "fd.blf")]) == 0
    assert sum(m.is_fd for m in read_log(tmp_path / "fd.blf")) == 22


def test_convert_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["log", "convert", str(ASC), str(tmp_path / "a.xyz")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: cannot write") and "\n" not in err
    assert not (tmp_path / "a.xyz").exists()
    assert main(["log", "convert", str(tmp_path / "none.asc"), str(tmp_path / "b.log")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: no such log file: {str(tmp_path / 'none.asc')!r}")


def test_doctests() -> None:
    import doctest

    from steer_sil.harness.faults import mutate
    from steer_sil.harness.logs import ids
    from steer_sil.harness.replay import player as replay

    assert doctest.testmod(ids).failed == 0
    assert doctest.testmod(mutate).failed == 0
    assert doctest.testmod(replay).failed == 0


def _write_log(path: Path, n: int = 20) -> None:
    with can.Logger(str(path)) as w:
        for i in range(n):
            w.on_message_received(can.Message(timestamp=1.0 + i / 100, arbitration_id=0x100 + i,
                                              data=bytes([i] * 8), is_extended_id=False))


@pytest.mark.parametrize("suffix", [".log", ".asc", ".trc", ".csv", ".blf", ".db", ".asc.gz",
                                    ".log.gz"])
def test_each_format_is_recognised_by_its_content(tmp_path: Path, suffix: str) -> None:
    from steer_sil.harness.logs.read import sniff_format

    path = tmp_path / f"x{suffix}"
    _write_log(path)
    assert sniff_format(path) == suffix.removesuffix(".gz")
    assert sum(1 for _ in read_log(path)) == 20


@pytest.mark.parametrize(("holds", "named"), [(".log", ".asc"), (".asc", ".log"),
                                              (".blf", ".asc"), (".trc", ".csv"), (".log", ".blf")])
def test_a_log_whose_content_is_another_format_is_refused_in_one_line_by_every_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], holds: str, named: str
) -> None:
    # candump text in a .asc read as 0 frames, exit 0, and `log convert` wrote an empty file
    real = tmp_path / f"real{holds}"
    _write_log(real)
    wrong = tmp_path / f"drive{named}"
    wrong.write_bytes(real.read_bytes())
    out = tmp_path / "out.log"
    for argv in (["log", "info", str(wrong)], ["log", "convert", str(wrong), str(out)],
                 ["log", "cut", str(wrong), str(tmp_path / "cut.log"), "--start", "0"],
                 ["replay", str(wrong), "--bus", "virtual"], ["timing", str(wrong), "--dbc", "eps"]):
        try:
            status = main(argv)
        except SystemExit as e:
            status = int(e.code or 0)
        err = capsys.readouterr().err
        assert status == 2 and err.count("\n") == 1, (argv, err)
        assert "holds" in err and f"drive{holds}" in err, (argv, err)
        assert not out.exists() and not (tmp_path / "cut.log").exists()
    with pytest.raises(LogFormatError, match="rename it"):
        read_log(wrong)


def _corrupt(suffix: str, line: str) -> str:
    """``line`` of a log of that format made unparsable for its reader."""
    if suffix == ".csv":
        return "x" + line
    parts = line.split()
    parts[-1] = "ZZ"  # a data byte that is not hex
    return " ".join(parts) + "\n"


@pytest.mark.parametrize("suffix", [".asc", ".trc", ".csv", ".log"])
def test_malformed_lines_cost_linear_time_and_keep_every_other_frame_exact(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, suffix: str
) -> None:
    # each bad line made the stateful readers start again from the top (quadratic: an
    # 82 558-frame ASC took 3.7 s clean, 70.4 s with 40 bad lines)
    from steer_sil.harness.logs import read as read_mod

    clean = tmp_path / f"clean{suffix}"
    with can.Logger(str(clean)) as w:
        for i in range(4000):
            w.on_message_received(can.Message(timestamp=100.0 + i / 1000,
                                              arbitration_id=0x100 + i % 50,
                                              data=bytes([i % 256] * 8), is_extended_id=False))
    lines = clean.read_text(encoding="utf-8").splitlines(keepends=True)
    frame_lines = [k for k, ln in enumerate(lines)
                   if any(f"{0x100 + j:X}" in ln.upper() for j in range(50))
                   and not ln.startswith((";", "timestamp", "date", "base"))]
    bad_at = frame_lines[100::90][:40]
    assert len(bad_at) == 40
    for k in bad_at:
        lines[k] = _corrupt(suffix, lines[k])
    dirty = tmp_path / f"dirty{suffix}"
    dirty.write_text("".join(lines), encoding="utf-8")

    read_lines = [0]
    real_open = read_mod._open_bytes

    class Counting:
        def __init__(self, f: Any) -> None:
            self.f = f

        def readline(self) -> bytes:
            read_lines[0] += 1
            return bytes(self.f.readline())

        def seek(self, offset: int) -> int:
            return int(self.f.seek(offset))

        def close(self) -> None:
            self.f.close()

        @property
        def closed(self) -> bool:
            return bool(self.f.closed)

    monkeypatch.setattr(read_mod, "_open_bytes", lambda p: Counting(real_open(p)))
    want = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in read_log(clean)]
    read_lines[0] = 0
    stats = ReadStats()
    got = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in read_log(dirty, stats)]
    assert stats.malformed == 40 and len(got) == len(want) - 40
    gone = {lines_k for lines_k in bad_at}
    assert got == [w for w, k in zip(want, frame_lines) if k not in gone]
    assert read_lines[0] <= len(lines) + 2 * 41, (read_lines[0], len(lines))  # each line once


def test_lines_the_reader_drops_with_a_warning_are_counted_and_warned_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a TRC whose lines the reader cannot split printed one warning line each (67 589)
    good = tmp_path / "good.trc"
    _write_log(good, 30)
    lines = good.read_text(encoding="utf-8").splitlines(keepends=True)
    frame_at = [k for k, ln in enumerate(lines) if ln.strip() and not ln.startswith(";")]
    for k in frame_at[5:25]:
        lines[k] = "      7)\n"  # too few columns: the reader drops the line and warns
    bad = tmp_path / "bad.trc"
    bad.write_text("".join(lines), encoding="utf-8")
    stats = ReadStats()
    assert len(list(read_log(bad, stats))) == 10
    assert stats.malformed == 20 and stats.first_malformed is not None
    assert "dropped by the reader" in stats.first_malformed
    assert capsys.readouterr().err.count("Failed to parse") == 0


def test_a_truncated_blf_is_read_as_far_as_it_goes_and_said_so(tmp_path: Path) -> None:
    # it was read with no warning
    data = BLF_FD.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: len(data) * 2 // 3])
    whole = ReadStats()
    n_whole = len(list(read_log(BLF_FD, whole)))
    stats = ReadStats()
    n_cut = len(list(read_log(cut, stats)))
    assert whole.malformed == 0 and 0 < n_cut < n_whole
    assert stats.malformed == 1 and stats.first_malformed is not None
    assert stats.first_malformed.startswith(f"truncated: its header says {len(data)} bytes")


def test_copies_keep_channels_stamps_and_remote_dlcs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # each TRC copy added 1 to the channel; ASC moved the time origin (to the first frame)
    # and dated the header at the conversion; candump dropped the DLC of remote frames
    def key(m: can.Message) -> tuple[Any, ...]:
        return (round(m.timestamp, 6), m.arbitration_id, m.channel, m.dlc, m.is_remote_frame,
                bytes(m.data))

    src = list(read_log(TRC))
    convert_log(TRC, tmp_path / "a.trc")
    convert_log(tmp_path / "a.trc", tmp_path / "b.trc")
    want = [key(m) for m in src if not m.is_remote_frame]  # TRC cannot store remote frames
    assert [key(m) for m in read_log(tmp_path / "b.trc")] == want

    asc_src = list(read_log(ASC))
    assert asc_src[0].timestamp > 1.0  # its first frame is not at the trigger block's start
    convert_log(ASC, tmp_path / "a.asc")
    assert [key(m) for m in read_log(tmp_path / "a.asc")] == [key(m) for m in asc_src]

    r = convert_log(BLF_FD, tmp_path / "d.asc")  # absolute stamps: dated by the log
    first = next(iter(read_log(BLF_FD))).timestamp
    import datetime

    day = datetime.datetime.fromtimestamp(first).strftime("%b %d")
    assert (tmp_path / "d.asc").read_text(encoding="utf-8").splitlines()[0].startswith(
        f"date {datetime.datetime.fromtimestamp(first).strftime('%a')} {day}")
    assert r.time_shift_s != 0.0  # python-can reads ASC stamps from the trigger block: said
    assert main(["log", "convert", str(BLF_FD), str(tmp_path / "e.asc")]) == 0
    assert "note: read back, the stamps of" in capsys.readouterr().out

    remote = tmp_path / "r.asc"
    with can.Logger(str(remote)) as w:
        w.on_message_received(can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=5,
                                          is_extended_id=False, timestamp=1.0))
    convert_log(remote, tmp_path / "r.log")
    assert [m.dlc for m in read_log(tmp_path / "r.log")] == [5]


def test_long_reads_say_how_far_they_are(tmp_path: Path) -> None:
    # a long replay or timing run printed nothing for minutes when stderr was no terminal
    import io

    from steer_sil.harness.logs.read import with_progress

    ticks = iter(float(k) for k in range(10_000))
    out = io.StringIO()
    frames = (can.Message(arbitration_id=k % 100) for k in range(3000))
    got = list(with_progress(frames, "timing big.log", out, every_s=5.0, clock=lambda: next(ticks)))
    assert len(got) == 3000
    lines = out.getvalue().splitlines()
    assert lines and all(ln.startswith("timing big.log: ") for ln in lines)

"""``steer-sil run --log-format``: the bus log also as ASC / BLF / TRC / CSV, the same frames."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from steer_sil.harness.cli.main import main
from steer_sil.harness.run.launcher import LOG_FORMATS, run_scenario
from steer_sil.harness.scenario.model import load_scenario


def _frames(path: Path) -> list[tuple[int, bool, bytes]]:
    return [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in can.LogReader(str(path))]


@pytest.mark.parametrize("bus", ["virtual", pytest.param("udp_multicast",
                                                         marks=pytest.mark.multiprocess)])
def test_every_format_holds_the_frames_of_bus_log(tmp_path: Path, bus: str) -> None:
    scen = load_scenario("eps-standstill-sine").with_values({"duration_s": 0.2})
    out = run_scenario(scen, bus=bus, out_dir=tmp_path / "r", report=False,
                       log_formats=("asc", "blf", "log"))
    crit = {c["name"]: c for c in out.summary["criteria"]}
    assert crit["recorder_complete"]["passed"] and crit["completed"]["passed"]
    ref = _frames(out.run_dir / "bus.log")
    assert len(ref) > 1000
    for fmt in ("asc", "blf"):
        assert _frames(out.run_dir / f"bus.{fmt}") == ref, fmt
    assert not (out.run_dir / "bus.trc").exists()


def test_the_formats_are_the_ones_python_can_writes() -> None:
    from can.io.logger import MESSAGE_WRITERS

    assert {f".{f}" for f in LOG_FORMATS} <= set(MESSAGE_WRITERS)


def test_an_unknown_format_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["run", "eps-standstill-sine", "--log-format", "mf5"])
    assert e.value.code == 2
    assert "invalid choice: 'mf5'" in capsys.readouterr().err


def test_csv_and_trc_hold_every_frame_but_the_lockstep_markers(tmp_path: Path) -> None:
    # neither format can store a CAN FD frame: the 12-byte SIL_Tick / SIL_Ack are left
    # out (never written as classic frames that would read back wrong), the rest is there
    scen = load_scenario("eps-standstill-sine").with_values({"duration_s": 0.05})
    out = run_scenario(scen, bus="virtual", out_dir=tmp_path / "r", report=False,
                       log_formats=("csv", "trc"))
    frames = list(can.LogReader(str(out.run_dir / "bus.log")))
    classic = [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in frames
               if not m.is_fd]
    assert len(classic) < len(frames)  # the markers are FD frames
    assert _frames(out.run_dir / "bus.csv") == classic
    assert len(list(can.LogReader(str(out.run_dir / "bus.trc")))) == len(classic)

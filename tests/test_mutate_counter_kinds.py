"""``log mutate`` kinds ``repeat`` and ``counter-jump``: what the receiver's E2E check sees."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from steer_sil.ecu.e2e import E2EMonitor, E2EStatus
from steer_sil.harness.can.matrix import Matrix
from steer_sil.harness.faults.mutate import FaultSpecError, mutate_log, parse_fault
from steer_sil.harness.logs.read import read_log


@pytest.fixture(scope="module")
def matrix() -> Matrix:
    return Matrix("eps")


def _log(path: Path, matrix: Matrix, n: int = 40) -> Path:
    c = matrix.message("TAS_Torque")
    with can.Logger(path) as w:
        for k in range(n):
            w.on_message_received(can.Message(
                timestamp=5.0 + k * 1e-3, arbitration_id=c.frame_id, is_extended_id=False,
                data=c.encode({"TAS_Status": 0, "HandTorque": 0.01 * k}, counter=k % 16)))
    return path


def _statuses(path: Path, matrix: Matrix) -> list[tuple[E2EStatus, float]]:
    c = matrix.message("TAS_Torque")
    mon = E2EMonitor("TAS_Torque", 1e-3)
    out = []
    for m in read_log(path):
        counter, ok = c.check(bytes(m.data))
        assert counter is not None and ok is not None
        out.append((mon.on_frame(m.timestamp, counter, ok), c.decode(bytes(m.data))["HandTorque"]))
    return out


def test_repeat_sends_the_last_frame_before_the_window_again(tmp_path: Path,
                                                              matrix: Matrix) -> None:
    src = _log(tmp_path / "in.log", matrix)
    report = mutate_log(src, tmp_path / "out.log", matrix, [parse_fault("repeat:TAS_Torque@0.010-0.015")])
    assert report.faults[0].matched == 5 and report.faults[0].applied == 5
    st = _statuses(tmp_path / "out.log", matrix)
    # frame 10 is at the start (its own reference), 11..14 repeat it: counter, value and CRC;
    # frame 15 then jumps from counter 10 to 15
    assert [s for s, _ in st[10:17]] == [E2EStatus.OK] + [E2EStatus.REPEATED] * 4 + [
        E2EStatus.WRONG_SEQUENCE, E2EStatus.OK]
    assert [v for _, v in st[10:15]] == [pytest.approx(0.10)] * 5
    assert all(s is E2EStatus.OK for s, _ in st[1:10])


def test_counter_jump_is_one_jump_in_and_one_back_with_valid_crcs(tmp_path: Path,
                                                                  matrix: Matrix) -> None:
    src = _log(tmp_path / "in.log", matrix)
    mutate_log(src, tmp_path / "out.log", matrix, [parse_fault("counter-jump:TAS_Torque@0.020-0.025:3")])
    st = [s for s, _ in _statuses(tmp_path / "out.log", matrix)]
    assert st[20] is E2EStatus.WRONG_SEQUENCE and st[25] is E2EStatus.WRONG_SEQUENCE
    assert [s for i, s in enumerate(st) if i not in (0, 20, 25)] == [E2EStatus.OK] * 37
    assert str(parse_fault("counter-jump:TAS_Torque@1-2:3")) == "counter-jump:TAS_Torque@1-2:3"


@pytest.mark.parametrize(("text", "message"), [
    ("counter-jump:TAS_Torque@1-2", "counter-jump:TAS_Torque@1-2: counter-jump needs a counter "
                                    "step 1..15 (e.g. :2), got None"),
    ("counter-jump:TAS_Torque@1-2:16", "counter-jump:TAS_Torque@1-2:16: counter-jump needs a "
                                       "counter step 1..15 (e.g. :2), got 16"),
    ("counter-jump:TAS_Torque@1-2:x", "'counter-jump:TAS_Torque@1-2:x': expected a counter step "
                                      "after ':', got 'x'"),
    ("repeat:TAS_Torque@1-2:3", "'repeat:TAS_Torque@1-2:3': repeat takes no argument, got '3'"),
], ids=["no-step", "step-16", "not-a-number", "repeat-arg"])
def test_bad_specs_of_the_new_kinds(text: str, message: str) -> None:
    with pytest.raises(FaultSpecError) as e:
        parse_fault(text)
    assert str(e.value) == message


def test_stuck_at_a_given_value_from_the_first_frame_of_the_window(tmp_path: Path,
                                                                    matrix: Matrix) -> None:
    src = _log(tmp_path / "in.log", matrix)
    f = parse_fault("stuck:TAS_Torque.HandTorque@0.010-0.013:2.5")
    assert f.value == 2.5 and str(f) == "stuck:TAS_Torque.HandTorque@0.01-0.013:2.5"
    mutate_log(src, tmp_path / "out.log", matrix, [f])
    st = _statuses(tmp_path / "out.log", matrix)
    assert [v for _, v in st[9:14]] == [pytest.approx(x) for x in (0.09, 2.5, 2.5, 2.5, 0.13)]
    assert all(s is E2EStatus.OK for s, _ in st[1:])  # re-signed: valid CRC, counter kept

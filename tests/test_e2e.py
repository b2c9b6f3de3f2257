"""E2E receiver checks: counter sequence, CRC, timeout."""

from __future__ import annotations

import doctest

import pytest

import steer_sil.ecu.e2e
from steer_sil.ecu.e2e import E2EMonitor, E2EStatus, counter_next

S = E2EStatus
CYCLE = 0.001


def feed(mon: E2EMonitor, counters: list[int], crc: list[bool] | None = None) -> list[E2EStatus]:
    oks = crc if crc is not None else [True] * len(counters)
    return [
        mon.on_frame((k + 1) * CYCLE, c, ok)
        for k, (c, ok) in enumerate(zip(counters, oks, strict=True))
    ]


def test_ok_sequence_and_wrap() -> None:
    mon = E2EMonitor("TAS_Torque", CYCLE)
    counters = [13, 14, 15, 0, 1]
    assert feed(mon, counters) == [S.INITIAL, S.OK, S.OK, S.OK, S.OK]
    assert (mon.ok_frames, mon.errors, mon.repeats) == (5, 0, 0)


def test_repeated_is_not_an_error() -> None:
    mon = E2EMonitor("TAS_Torque", CYCLE)
    assert feed(mon, [4, 5, 5, 6]) == [S.INITIAL, S.OK, S.REPEATED, S.OK]
    assert (mon.repeats, mon.errors, mon.ok_frames) == (1, 0, 3)
    assert not S.REPEATED.usable


def test_wrong_sequence_counted_then_resynchronised() -> None:
    mon = E2EMonitor("TAS_Torque", CYCLE)
    assert feed(mon, [0, 1, 3, 4, 15]) == [
        S.INITIAL,
        S.OK,
        S.WRONG_SEQUENCE,
        S.OK,
        S.WRONG_SEQUENCE,
    ]
    assert mon.sequence_errors == 2
    assert mon.errors == 2


def test_backwards_counter_is_wrong_sequence() -> None:
    mon = E2EMonitor("TAS_Torque", CYCLE)
    assert feed(mon, [5, 4]) == [S.INITIAL, S.WRONG_SEQUENCE]


def test_max_delta_counter_allows_lost_frames() -> None:
    mon = E2EMonitor("VGW_Vehicle", 0.010, max_delta_counter=2)
    assert feed(mon, [14, 0, 3]) == [S.INITIAL, S.OK, S.WRONG_SEQUENCE]


def test_crc_error_counted_and_not_used_as_reference() -> None:
    mon = E2EMonitor("TAS_Torque", CYCLE)
    result = feed(mon, [0, 1, 2, 2, 3], crc=[True, True, False, True, True])
    assert result == [S.INITIAL, S.OK, S.CRC_ERROR, S.OK, S.OK]
    assert (mon.crc_errors, mon.errors, mon.ok_frames) == (1, 1, 4)


def test_timeout_after_exactly_three_missed_cycles() -> None:
    mon = E2EMonitor("TAS_Torque", CYCLE, timeout_cycles=3)
    # lockstep ticks of 1 ms; frames at ticks 1..5, then none
    missed_before_timeout = None
    for tick in range(1, 20):
        t = tick * CYCLE
        if tick <= 5:
            mon.on_frame(t, tick % 16, True)
        if mon.check_timeout(t):
            missed_before_timeout = tick - 5 - 1  # ticks 6.. lacked a frame, this one included
            break
    # frames due at ticks 6, 7, 8 missed; detected at tick 9 (8.5 ms limit + jitter margin)
    assert missed_before_timeout == 3
    assert mon.timeouts == 1


def test_timeout_boundary_is_half_a_cycle_tolerance() -> None:
    mon = E2EMonitor("VGW_Vehicle", 0.010)
    mon.on_frame(1.000, 0, True)
    assert not mon.check_timeout(1.035)
    assert mon.check_timeout(1.035001)
    assert mon.timeouts == 1


def test_timeout_episode_counted_once_and_recovery_is_initial() -> None:
    mon = E2EMonitor("TAS_Torque", CYCLE)
    mon.on_frame(0.001, 3, True)
    assert [mon.check_timeout(t) for t in (0.004, 0.005, 0.006, 0.1)] == [False, True, True, True]
    assert mon.timeouts == 1
    assert mon.on_frame(0.101, 9, True) is S.INITIAL
    assert not mon.check_timeout(0.102)
    assert mon.check_timeout(0.2)
    assert mon.timeouts == 2
    assert mon.errors == 2


def test_timeout_counts_from_construction_and_start() -> None:
    mon = E2EMonitor("INV_Status", 0.010)
    assert not mon.check_timeout(0.035)
    assert mon.check_timeout(0.036)
    mon.start(10.0)
    assert not mon.check_timeout(10.035)
    assert mon.check_timeout(10.036)
    assert mon.timeouts == 2
    late = E2EMonitor("INV_Status", 0.010, t0=5.0)
    assert not late.check_timeout(5.03)


def test_bad_frames_do_not_restart_the_timeout() -> None:
    mon = E2EMonitor("TAS_Torque", CYCLE)
    mon.on_frame(0.001, 0, True)
    mon.on_frame(0.002, 0, True)  # repeated
    mon.on_frame(0.003, 1, False)  # CRC error
    mon.on_frame(0.004, 7, True)  # wrong sequence
    assert mon.last_valid_t == 0.001
    assert mon.check_timeout(0.0046)


def test_counter_next() -> None:
    assert [counter_next(c) for c in (0, 14, 15)] == [1, 15, 0]
    with pytest.raises(ValueError, match=r"^expected an alive counter 0..15, got 16$"):
        counter_next(16)


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [
        ({"cycle_s": 0.0}, "X: expected cycle_s > 0 s, got 0.0"),
        ({"cycle_s": 0.001, "timeout_cycles": 0}, "X: expected timeout_cycles >= 1, got 0"),
        (
            {"cycle_s": 0.001, "max_delta_counter": 15},
            "X: expected max_delta_counter 1..14, got 15",
        ),
    ],
    ids=["cycle", "timeout", "delta"],
)
def test_invalid_parameters(kwargs: dict[str, float], text: str) -> None:
    with pytest.raises(ValueError) as info:
        E2EMonitor("X", **kwargs)  # type: ignore[arg-type]
    assert str(info.value) == text


def test_invalid_counter_rejected() -> None:
    mon = E2EMonitor("TAS_Torque", CYCLE)
    with pytest.raises(ValueError, match=r"^expected an alive counter 0..15, got -1$"):
        mon.on_frame(0.0, -1, True)


def test_doctests() -> None:
    assert doctest.testmod(steer_sil.ecu.e2e).failed == 0

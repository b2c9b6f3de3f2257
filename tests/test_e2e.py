"""E2E receiver checks: counter sequence, CRC, timeout."""

from __future__ import annotations

import doctest

import pytest

import steer_sil.ecu.e2e
from steer_sil.ecu.e2e import (
    E2EMonitor,
    E2EStateMachine,
    E2EStatus,
    ProfileStatus,
    SmConfig,
    SmState,
    counter_next,
)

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


# -- Profile 2 check: length, no new data, profile status -------------------------------------


def test_profile_status_of_every_result() -> None:
    P = ProfileStatus
    assert {s: s.profile for s in S} == {
        S.OK: P.OK, S.INITIAL: P.OK, S.REPEATED: P.REPEATED, S.WRONG_SEQUENCE: P.WRONGSEQUENCE,
        S.CRC_ERROR: P.ERROR, S.LENGTH_ERROR: P.ERROR, S.NO_NEW_DATA: P.NONEWDATA,
        S.TIMEOUT: P.NONEWDATA,
    }  # fmt: skip
    assert [int(p) for p in P] == [0x00, 0x01, 0x02, 0x03, 0x05]  # E2E_PCheckStatusType


def test_wrong_length_is_an_error_that_keeps_the_counter_reference() -> None:
    mon = E2EMonitor("TAS_Torque", CYCLE)
    assert feed(mon, [3, 4]) == [S.INITIAL, S.OK]
    assert mon.on_invalid_length(0.003) is S.LENGTH_ERROR
    assert (mon.length_errors, mon.errors, mon.last_valid_t) == (1, 1, 0.002)
    assert mon.on_frame(0.004, 6, True) is S.WRONG_SEQUENCE  # 5 was the broken frame
    assert mon.on_frame(0.005, 7, True) is S.OK


def test_no_new_data_once_per_missed_cycle_with_half_a_cycle_tolerance() -> None:
    mon = E2EMonitor("VGW_Vehicle", 0.010)
    mon.on_frame(1.000, 0, True)
    ts = [1.010, 1.015, 1.0151, 1.020, 1.025, 1.0251, 1.0351]
    assert [mon.no_new_data(t) for t in ts] == [0, 0, 1, 0, 0, 1, 1]
    assert mon.no_new_data_cycles == 3
    assert mon.no_new_data(1.100) == 6  # a long gap at once: each cycle once
    mon.on_frame(1.101, 1, False)  # any frame, even a corrupted one, is data arriving
    assert mon.no_new_data(1.111) == 0 and mon.no_new_data(1.1161) == 1
    mon.on_invalid_length(1.120)
    assert mon.no_new_data(1.135) == 0


def test_last_delta_counts_accepted_lost_frames() -> None:
    mon = E2EMonitor("VGW_Vehicle", 0.010, max_delta_counter=3)
    assert feed(mon, [0, 1, 4]) == [S.INITIAL, S.OK, S.OK]
    assert mon.last_delta == 3
    mon.on_frame(0.004, 9, True)
    assert mon.last_delta == 3  # a wrong sequence does not change it


# -- state machine -----------------------------------------------------------------------------


P_ = ProfileStatus


def test_state_machine_starts_in_nodata_and_ignores_no_new_data_there() -> None:
    sm = E2EStateMachine(SmConfig())
    assert sm.state is SmState.NODATA
    assert sm.check(P_.NONEWDATA) is SmState.NODATA
    assert sm.check(P_.OK) is SmState.VALID  # MinOkStateInit = 1: first good frame usable
    sm.reset()
    assert sm.state is SmState.NODATA and sm.ok_count() == 0


def test_state_machine_init_needs_min_ok_and_fails_on_errors() -> None:
    cfg = SmConfig(window_size_init=3, min_ok_state_init=2, max_error_state_init=0,
                   min_ok_state_invalid=50)  # fmt: skip
    sm = E2EStateMachine(cfg)
    assert [sm.check(s) for s in (P_.OK, P_.REPEATED, P_.OK)] == [
        SmState.INIT, SmState.INIT, SmState.VALID]  # fmt: skip
    sm.reset()
    assert [sm.check(s) for s in (P_.OK, P_.ERROR)] == [SmState.INIT, SmState.INVALID]
    sm.reset()
    assert sm.check(P_.ERROR) is SmState.INVALID  # a corrupted first frame is not swallowed


def test_state_machine_valid_window_tolerance_and_recovery() -> None:
    sm = E2EStateMachine(SmConfig(window_size_invalid=4, min_ok_state_invalid=4))
    seq = [P_.OK, P_.REPEATED, P_.NONEWDATA, P_.OK, P_.NONEWDATA, P_.REPEATED]
    assert all(sm.check(s) is SmState.VALID for s in seq)  # never 3 non-OK in a row
    assert sm.check(P_.NONEWDATA) is SmState.INVALID
    assert (sm.ok_count(SmState.VALID), sm.error_count()) == (0, 0)
    out = [sm.check(P_.OK) for _ in range(4)]
    assert out == [SmState.INVALID] * 3 + [SmState.VALID]
    assert sm.check(P_.WRONGSEQUENCE) is SmState.INVALID  # counts as an error (deviation)
    assert sm.error_count() == 1 and not sm.valid_holds


def test_state_machine_with_tolerated_errors_anti_test() -> None:
    """max_error_state_valid = 1 keeps one error in the window VALID; the default does not."""
    lenient = E2EStateMachine(SmConfig(window_size_valid=5, min_ok_state_valid=3,
                                       max_error_state_valid=1, min_ok_state_init=3,
                                       window_size_init=5, max_error_state_init=1))  # fmt: skip
    strict = E2EStateMachine(SmConfig())
    seq = [P_.OK] * 5 + [P_.ERROR] + [P_.OK] * 4 + [P_.ERROR, P_.ERROR]
    a = [lenient.check(s) for s in seq]
    b = [strict.check(s) for s in seq]
    assert a[5] is SmState.VALID and b[5] is SmState.INVALID
    assert a[-1] is SmState.INVALID  # two errors in the window


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [
        ({"window_size_valid": 0}, "SmConfig.window_size_valid must be within [1, 10000], got 0"),
        ({"min_ok_state_valid": 4},
         "SmConfig.min_ok_state_valid must be within [1, 3] (window_size_valid), got 4"),
        ({"max_error_state_invalid": 50},
         "SmConfig.max_error_state_invalid must be within [0, 49], got 50"),
        ({"min_ok_state_init": 2, "window_size_init": 2, "min_ok_state_invalid": 1,
          "window_size_invalid": 1},
         "SmConfig: expected min_ok_state_valid <= min_ok_state_init <= min_ok_state_invalid, "
         "got 1, 2, 1"),
        ({"max_error_state_init": 1, "window_size_init": 2},
         "SmConfig: expected max_error_state_valid >= max_error_state_init >= "
         "max_error_state_invalid, got 0, 1, 0"),
        ({"window_size_init": 1.0}, "SmConfig.window_size_init must be an integer, got 1.0"),
    ],
    ids=["window", "min-ok", "max-error", "min-ok-order", "max-error-order", "type"],
)  # fmt: skip
def test_state_machine_config_validation(kwargs: dict[str, int], text: str) -> None:
    with pytest.raises(ValueError) as info:
        SmConfig(**kwargs)
    assert str(info.value) == text

"""Bus timing analyser (``steer_sil.harness.timing.engine``, ``timing_limits``, ``timing_report``, ``steer-sil timing``).

The synthetic log has integer-microsecond timestamps with known gaps, a burst,
boundary gaps, a timeout, counter skips and repeats, a CRC failure, unknown
ids, an error and a remote frame. Every count is recomputed here from those
integer timestamps with a few lines of numpy (not with the engine's code).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from helpers import strict_json

from steer_sil.harness.cli.main import main
from steer_sil.harness.timing.build import build_spec
from steer_sil.harness.timing.engine import analyse
from steer_sil.harness.timing.limits import (
    TimingLimits,
    TimingLimitsError,
    limits_from_dict,
    load_limits,
)
from steer_sil.harness.timing.report import format_report, timing_to_dict, write_outputs
from steer_sil.harness.timing.results import TimingResult
from steer_sil.harness.timing.spec import TimingConfigError

DATA = Path(__file__).parent / "data" / "timing"

# A matrix of three messages: Sensor (E2E, CRC byte 0), Command (E2E with the CRC in
# the last byte and own signal names), Status (no E2E, 100 ms).
DBC_TEXT = """VERSION ""

NS_ :

BS_:

BU_: SEN ECU

BO_ 256 Sensor: 4 SEN
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" ECU
 SG_ Counter : 8|4@1+ (1,0) [0|15] "" ECU
 SG_ Value : 16|16@1+ (1,0) [0|65535] "" ECU

BO_ 257 Command: 4 ECU
 SG_ Cnt : 0|4@1+ (1,0) [0|15] "" SEN
 SG_ Torque : 8|16@1- (0.01,0) [-300|300] "Nm" SEN
 SG_ Chk : 24|8@1+ (1,0) [0|255] "" SEN

BO_ 512 Status: 2 ECU
 SG_ State : 0|8@1+ (1,0) [0|255] "" SEN

BA_DEF_  "Baudrate" INT 10000 1000000;
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_ BO_  "E2EDataID" INT 0 255;
BA_DEF_ BO_  "E2ECRCSignal" STRING ;
BA_DEF_ BO_  "E2ECounterSignal" STRING ;
BA_DEF_DEF_  "Baudrate" 500000;
BA_DEF_DEF_  "GenMsgCycleTime" 0;
BA_DEF_DEF_  "E2EDataID" 0;
BA_DEF_DEF_  "E2ECRCSignal" "CRC";
BA_DEF_DEF_  "E2ECounterSignal" "Counter";
BA_ "Baudrate" 500000;
BA_ "GenMsgCycleTime" BO_ 256 10;
BA_ "E2EDataID" BO_ 256 33;
BA_ "GenMsgCycleTime" BO_ 257 10;
BA_ "E2EDataID" BO_ 257 66;
BA_ "E2ECRCSignal" BO_ 257 "Chk";
BA_ "E2ECounterSignal" BO_ 257 "Cnt";
BA_ "GenMsgCycleTime" BO_ 512 100;
"""

BITRATE = 500_000
T0 = 5_000_000  # log start, µs
CYCLE_US = 10_000


def crc8_autosar(data: bytes) -> int:
    """CRC-8/AUTOSAR (poly 0x2F, init 0xFF, xor-out 0xFF), bit by bit."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def wire_bits(dlc: int, extended: bool) -> int:
    """Worst-case classic frame length incl. interframe space (Davis et al. 2007, eq. 1)."""
    g = 54 if extended else 34
    return g + 8 * dlc + 13 + (g + 8 * dlc - 1) // 4


@dataclass
class Synthetic:
    """The synthetic log and what it contains, in integer µs."""

    messages: list[can.Message] = field(default_factory=list)
    sensor_us: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    command_us: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    status_us: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    sensor_counters: list[int] = field(default_factory=list)
    sensor_crc_ok: list[bool] = field(default_factory=list)
    unknown: dict[tuple[int, bool], int] = field(default_factory=dict)
    frames_us: list[tuple[int, int, bool]] = field(default_factory=list)  # (t, dlc, ext)


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    return cantools.database.load_string(DBC_TEXT, database_format="dbc")


@pytest.fixture
def dbc_file(tmp_path: Path) -> Path:
    p = tmp_path / "mini.dbc"
    p.write_text(DBC_TEXT)
    return p


def make_synthetic(db: cantools.database.can.Database, pace: float = 1.0) -> Synthetic:
    """Build the synthetic bus; ``pace`` divides every time from the log start."""
    rng = np.random.default_rng(7)
    sensor, command, status = (db.get_message_by_name(n) for n in ("Sensor", "Command", "Status"))
    gaps = list(CYCLE_US + 2 * rng.integers(-150, 151, 100))  # even: jitter ±300 µs
    gaps[10] = 15_000  # exactly 1.5 x cycle: no violation
    gaps[20] = 15_002  # just above: late
    gaps[30] = gaps[31] = 2_000  # burst of 3 frames (2 early gaps)
    gaps[40] = 5_000  # exactly 0.5 x cycle: no violation
    gaps[41] = 4_998  # just below: early (a burst of 2)
    gaps[50] = 45_000  # timeout (> 30 ms) and late
    sensor_us = T0 + 1_000 + np.concatenate(([0], np.cumsum(gaps))).astype(np.int64)
    counters, crc_ok = [], []
    c = 0
    for k in range(sensor_us.size):
        if k == 60:
            c = (c + 3) % 16  # two counters skipped
        elif k == 70:
            pass  # a repeat
        elif k > 0:
            c = (c + 1) % 16
        counters.append(c)
        crc_ok.append(k != 80)
    latencies = 2 * rng.integers(500, 1500, sensor_us.size) + 1  # odd: 1001..2999 µs
    answered = [k for k in range(sensor_us.size) if k not in (5, 6, 90)]
    command_us = np.array([sensor_us[k] + latencies[k] for k in answered], np.int64)
    status_us = T0 + np.arange(400_000, 700_001, 100_000, dtype=np.int64)
    end_us = int(max(sensor_us[-1], command_us[-1]))

    events: list[tuple[int, can.Message]] = []

    def scaled(t_us: int) -> float:
        return (T0 + (t_us - T0) / pace) / 1e6

    for k, t in enumerate(sensor_us):
        data = bytearray(sensor.encode({"CRC": 0, "Counter": counters[k], "Value": k}))
        data[0] = crc8_autosar(bytes(data[1:]) + bytes([33])) ^ (0 if crc_ok[k] else 0xFF)
        events.append((int(t), can.Message(arbitration_id=0x100, is_extended_id=False,
                                           data=bytes(data))))
    for i, t in enumerate(command_us):
        data = bytearray(command.encode({"Cnt": i % 16, "Chk": 0, "Torque": 1.5}))
        data[3] = crc8_autosar(bytes(data[:3]) + bytes([66]))
        events.append((int(t), can.Message(arbitration_id=0x101, is_extended_id=False,
                                           data=bytes(data))))
    for t in status_us:
        events.append((int(t), can.Message(arbitration_id=0x200, is_extended_id=False,
                                           data=bytes(status.encode({"State": 1})))))
    unknown = {(0x300, False): 0, (0x18FF0001, True): 0}
    for t in (T0, T0 + 250_003, T0 + 500_005):
        events.append((t, can.Message(arbitration_id=0x300, is_extended_id=False, data=b"\x01\x02")))
        unknown[(0x300, False)] += 1
    for j in range(5):
        events.append((T0 + 100_007 + 10_000 * j,
                       can.Message(arbitration_id=0x18FF0001, is_extended_id=True, data=bytes(8))))
        unknown[(0x18FF0001, True)] += 1
    events.append((T0 + 333_333, can.Message(arbitration_id=0x200, is_extended_id=False,
                                             is_remote_frame=True, dlc=2)))
    events.append((T0 + 444_441, can.Message(arbitration_id=0, is_error_frame=True, dlc=0,
                                             is_extended_id=False)))
    events.sort(key=lambda e: e[0])
    syn = Synthetic(sensor_us=sensor_us, command_us=command_us, status_us=status_us,
                    sensor_counters=counters, sensor_crc_ok=crc_ok, unknown=unknown)
    for t, msg in events:
        msg.timestamp = scaled(t)
        syn.messages.append(msg)
        if not msg.is_error_frame:
            syn.frames_us.append((t, 0 if msg.is_remote_frame else msg.dlc, msg.is_extended_id))
    assert syn.frames_us[-1][0] == end_us
    return syn


def write_log(tmp_path: Path, syn: Synthetic, suffix: str = "log") -> Path:
    path = tmp_path / f"bus.{suffix}"
    with can.Logger(path) as writer:
        for msg in syn.messages:
            writer.on_message_received(msg)
    return path


def analyse_file(path: Path, db: cantools.database.can.Database, **kwargs: object) -> TimingResult:
    limits = kwargs.pop("limits", None)
    spec = build_spec(db, limits, **kwargs)  # type: ignore[arg-type]
    with can.LogReader(path) as reader:
        return analyse(reader, spec)


# ------------------------------------------------------------ independent counts


def expected_gap_counts(t_us: np.ndarray, cycle_us: int, upper: float = 1.5, lower: float = 0.5,
                        timeout: float = 3.0, start_us: int = T0,
                        end_us: int | None = None) -> dict[str, object]:
    gaps = np.diff(t_us)
    late = gaps > upper * cycle_us
    early = gaps < lower * cycle_us
    runs, n = [], 0
    for e in [*early, False]:
        if e:
            n += 1
        elif n:
            runs.append(n + 1)
            n = 0
    timeouts = int((gaps > timeout * cycle_us).sum())
    timeouts += int(t_us[0] - start_us > timeout * cycle_us)
    if end_us is not None:
        timeouts += int(end_us - t_us[-1] > timeout * cycle_us)
    return {"late": int(late.sum()), "early": int(early.sum()), "bursts": runs,
            "timeouts": timeouts}


def test_synthetic_log_counts_match_an_independent_computation(
    tmp_path: Path, db: cantools.database.can.Database
) -> None:
    syn = make_synthetic(db)
    r = analyse_file(write_log(tmp_path, syn), db)
    end_us = syn.frames_us[-1][0]
    assert r.origin == pytest.approx(T0 / 1e6)
    assert r.total_frames == len(syn.messages)
    assert (r.error_frames, r.remote_frames) == (1, 1)

    sensor = r.frame("Sensor")
    assert sensor is not None
    exp = expected_gap_counts(syn.sensor_us, CYCLE_US, end_us=end_us)
    assert sensor.count == syn.sensor_us.size
    assert (sensor.late, sensor.early) == (exp["late"], exp["early"]) == (2, 3)
    assert [b.frames for b in sensor.bursts] == exp["bursts"] == [3, 2]
    assert sensor.largest_burst == 3
    assert sensor.timeouts is not None and len(sensor.timeouts) == exp["timeouts"] == 1
    (timeout,) = sensor.timeouts
    assert timeout.kind == "gap"
    assert timeout.length_s == pytest.approx(0.045, abs=1e-9)
    assert timeout.start_s == pytest.approx((syn.sensor_us[50] - T0) / 1e6, abs=1e-9)
    gaps_s = np.diff(syn.sensor_us) / 1e6
    assert sensor.mean_s == pytest.approx(gaps_s.mean(), abs=1e-9)
    assert sensor.min_s == pytest.approx(gaps_s.min(), abs=1e-9)
    assert sensor.max_s == pytest.approx(gaps_s.max(), abs=1e-9)
    assert sensor.jitter_std_s == pytest.approx(gaps_s.std(), abs=1e-9)
    assert sensor.jitter_p99_s == pytest.approx(
        np.percentile(np.abs(gaps_s - 0.010), 99), abs=1e-9
    )

    # E2E: counters of the frames with a good CRC, step modulo 16
    good = [c for c, ok in zip(syn.sensor_counters, syn.sensor_crc_ok) if ok]
    steps = np.diff(good) % 16
    assert sensor.e2e is not None
    assert sensor.e2e.checked == syn.sensor_us.size
    assert sensor.e2e.crc_failures == syn.sensor_crc_ok.count(False) == 1
    assert sensor.e2e.counter_repeats == int((steps == 0).sum()) == 1
    # the skip at frame 60 and the frame lost to the CRC failure at 80
    assert sensor.e2e.counter_gaps == int((steps > 1).sum()) == 2
    assert sensor.e2e.lost_frames == int((steps[steps > 1] - 1).sum()) == 3

    command = r.frame("Command")
    assert command is not None and command.e2e is not None
    exp = expected_gap_counts(syn.command_us, CYCLE_US, end_us=end_us)
    assert (command.late, command.early, len(command.timeouts or ())) == (
        exp["late"], exp["early"], exp["timeouts"])
    assert (command.e2e.crc_failures, command.e2e.counter_gaps,
            command.e2e.counter_repeats) == (0, 0, 0)

    status = r.frame("Status")
    assert status is not None and status.timeouts is not None
    exp = expected_gap_counts(syn.status_us, 100_000, end_us=end_us)
    assert [t.kind for t in status.timeouts] == ["leading", "trailing"]
    assert len(status.timeouts) == exp["timeouts"]
    assert status.timeouts[0].length_s == pytest.approx(0.4, abs=1e-9)
    assert status.timeouts[1].length_s == pytest.approx((end_us - syn.status_us[-1]) / 1e6,
                                                        abs=1e-9)
    assert status.remote_frames == 1 and status.e2e is None

    unknown = {(f.spec.frame_id, f.spec.extended): f.count for f in r.unknown}
    assert unknown == syn.unknown
    assert all(f.violations is None and f.timeouts is None for f in r.unknown)


@pytest.mark.parametrize("suffix", ["log", "asc", "blf", "csv", "trc"])
def test_every_log_format_gives_the_same_counts(
    tmp_path: Path, db: cantools.database.can.Database, suffix: str
) -> None:
    syn = make_synthetic(db)
    r = analyse_file(write_log(tmp_path, syn, suffix), db)
    sensor = r.frame("Sensor")
    assert sensor is not None and sensor.e2e is not None
    assert (sensor.count, sensor.late, sensor.early, len(sensor.bursts)) == (101, 2, 3, 2)
    assert (sensor.e2e.crc_failures, sensor.e2e.counter_gaps, sensor.e2e.counter_repeats) == (
        1, 2, 1)
    assert {(f.spec.frame_id, f.spec.extended): f.count for f in r.unknown} == syn.unknown
    if suffix != "trc":  # python-can's TRC writer drops remote and error frames
        assert (r.error_frames, r.remote_frames) == (1, 1)


def test_relative_rule_boundaries_and_factors(
    tmp_path: Path, db: cantools.database.can.Database
) -> None:
    syn = make_synthetic(db)
    path = write_log(tmp_path, syn)
    sensor = analyse_file(path, db).frame("Sensor")
    assert sensor is not None
    late = [round(t * 1e6) + T0 for t in sensor.late_times_s]
    early = [round(t * 1e6) + T0 for t in sensor.early_times_s]
    # 15 000 µs (exactly 1.5 x) and 5 000 µs (exactly 0.5 x) are no violations
    assert syn.sensor_us[11] not in late and syn.sensor_us[41] not in early
    assert syn.sensor_us[21] in late and syn.sensor_us[42] in early
    # the factors are configurable: at 1.4 the 15 ms gaps are late too
    limits = limits_from_dict({"defaults": {"upper_factor": 1.4, "lower_factor": 0.1}})
    wide = analyse_file(path, db, limits=limits).frame("Sensor")
    assert wide is not None
    exp = expected_gap_counts(syn.sensor_us, CYCLE_US, upper=1.4, lower=0.1)
    assert (wide.late, wide.early) == (exp["late"], exp["early"]) == (3, 0)
    assert wide.bursts == ()


def test_absolute_gap_limits_replace_the_factors(
    tmp_path: Path, db: cantools.database.can.Database
) -> None:
    syn = make_synthetic(db)
    limits = limits_from_dict(
        {"message": {"Sensor": {"min_gap_ms": 9.8, "max_gap_ms": 10.2, "max_violations": 1000}}}
    )
    sensor = analyse_file(write_log(tmp_path, syn), db, limits=limits).frame("Sensor")
    assert sensor is not None
    gaps = np.diff(syn.sensor_us)
    assert sensor.late == int((gaps > 10_200).sum())
    assert sensor.early == int((gaps < 9_800).sum())
    assert sensor.upper_s == pytest.approx(0.0102) and sensor.lower_s == pytest.approx(0.0098)
    assert sensor.late > 2 and sensor.early > 3  # tighter than the relative rule


def test_pace_scales_every_expected_time(
    tmp_path: Path, db: cantools.database.can.Database
) -> None:
    limits = limits_from_dict({"latency": [{"request": "Sensor", "response": "Command",
                                            "max_ms": 3.0}]})
    base = analyse_file(write_log(tmp_path, make_synthetic(db)), db, limits=limits)
    (tmp_path / "fast").mkdir()
    fast_log = write_log(tmp_path / "fast", make_synthetic(db, pace=2.0), "asc")
    fast = analyse_file(fast_log, db, limits=limits, time_scale=2.0)
    b, f = base.frame("Sensor"), fast.frame("Sensor")
    assert b is not None and f is not None
    assert f.cycle_s == pytest.approx(0.005) and f.upper_s == pytest.approx(0.0075)
    assert (f.late, f.early, len(f.bursts), len(f.timeouts or ())) == (
        b.late, b.early, len(b.bursts), len(b.timeouts or ())) == (2, 3, 2, 1)
    assert f.mean_s == pytest.approx(b.mean_s / 2, abs=1e-9)
    # odd µs latencies halve to half µs, which the 1 µs ASC resolution rounds
    assert fast.latency[0].max_s == pytest.approx(base.latency[0].max_s / 2, abs=1e-6)
    lat_checks = [c for c in fast.checks if c.subject.startswith("latency")]
    assert lat_checks[0].limit == pytest.approx(1.5)  # 3 ms simulated at pace 2
    assert fast.bus.expected_load == pytest.approx(2 * base.bus.schedule_load)
    # anti test: the fast log judged at pace 1: every gap below 5 ms is early
    wrong = analyse_file(fast_log, db, limits=limits).frame("Sensor")
    halved = np.diff(make_synthetic(db).sensor_us) / 2
    assert wrong is not None and wrong.early == int((halved < 5_000).sum()) > 3


def test_latency_pairs(tmp_path: Path, db: cantools.database.can.Database) -> None:
    syn = make_synthetic(db)
    limits = limits_from_dict({"latency": [
        {"request": "Sensor", "response": "Command", "p99_max_ms": 2.95, "max_ms": 5.0,
         "max_unanswered": 2},
    ]})
    r = analyse_file(write_log(tmp_path, syn), db, limits=limits)
    (ls,) = r.latency
    req, resp = syn.sensor_us, syn.command_us
    latencies, unanswered = [], 0
    for i, t in enumerate(req):
        nxt = req[i + 1] if i + 1 < req.size else math.inf
        later = resp[resp > t]
        if later.size and later[0] < nxt:
            latencies.append((later[0] - t) / 1e6)
        elif i + 1 < req.size:
            unanswered += 1
    lat = np.array(latencies)
    assert ls.requests == req.size
    assert ls.answered == lat.size
    # 5 and 6 unanswered; request 30 in the 2 ms burst when its response comes late
    assert ls.unanswered == unanswered >= 2
    assert ls.pending == 0
    assert ls.p50_s == pytest.approx(np.percentile(lat, 50), abs=1e-9)
    assert ls.p99_s == pytest.approx(np.percentile(lat, 99), abs=1e-9)
    assert ls.max_s == pytest.approx(lat.max(), abs=1e-9)
    verdicts = {c.quantity: c.passed for c in r.checks if c.subject.startswith("latency")}
    assert verdicts == {"p99": ls.p99_s * 1e3 <= 2.95, "max": True,
                        "unanswered": unanswered <= 2}


def test_bus_load_per_second(tmp_path: Path, db: cantools.database.can.Database) -> None:
    syn = make_synthetic(db)
    r = analyse_file(write_log(tmp_path, syn), db)
    t = np.array([f[0] for f in syn.frames_us])
    bits = np.array([wire_bits(f[1], f[2]) for f in syn.frames_us])
    end = int(t.max())
    window = (t - T0) // 1_000_000
    lengths = [1.0, (end - T0 - 1_000_000) / 1e6]
    expected = [bits[window == k].sum() / (BITRATE * lengths[k]) for k in (0, 1)]
    b = r.bus
    assert b.bitrate == BITRATE and b.full_windows == 1
    assert list(b.window_bits) == [bits[window == 0].sum(), bits[window == 1].sum()]
    np.testing.assert_allclose(b.window_loads, expected, rtol=1e-6)
    assert b.max_load == pytest.approx(expected[0], rel=1e-6)  # the partial window is left out
    assert b.mean_load == pytest.approx(bits.sum() / (BITRATE * (end - T0) / 1e6), rel=1e-6)
    # schedule: Sensor and Command every 10 ms, Status every 100 ms
    schedule = (wire_bits(4, False) * 100 * 2 + wire_bits(2, False) * 10) / BITRATE
    assert b.schedule_load == pytest.approx(schedule)
    load_check = [c for c in r.checks if c.quantity == "load_max"]
    assert load_check[0].passed is True
    tight = analyse_file(write_log(tmp_path, syn), db,
                         limits=limits_from_dict({"bus": {"load_max": 0.01, "bitrate": 125_000}}))
    assert tight.bus.max_load == pytest.approx(expected[0] * 4, rel=1e-6)
    assert [c.passed for c in tight.checks if c.quantity == "load_max"] == [False]


def test_limit_checks_and_verdict(tmp_path: Path, db: cantools.database.can.Database) -> None:
    syn = make_synthetic(db)
    path = write_log(tmp_path, syn)
    strict = analyse_file(path, db)
    failed = {(c.subject, c.quantity) for c in strict.failed}
    assert ("Sensor (0x100)", "violations") in failed
    assert ("Sensor (0x100)", "crc_failures") in failed
    assert ("Status (0x200)", "timeouts") in failed
    assert not strict.passed
    lenient = limits_from_dict({
        "defaults": {"max_violations_per_id": 10, "max_timeouts_per_id": 5,
                     "max_counter_gaps_per_id": 5, "max_counter_repeats_per_id": 5,
                     "max_crc_failures_per_id": 5},
        "message": {"Sensor": {"jitter_p99_max_ms": 30.0}},
    })
    ok = analyse_file(path, db, limits=lenient)
    assert ok.passed, [c for c in ok.failed]
    assert any(c.quantity == "jitter_p99" and c.passed for c in ok.checks)
    # an explicit limit that cannot be measured fails; a missing named message fails
    named = limits_from_dict({"message": {"0x7FF": {"cycle_ms": 5, "required": True}}})
    missing = analyse_file(path, db, limits=named)
    assert [(c.quantity, c.passed) for c in missing.checks if c.subject == "0x7FF"] == [
        ("present", False)]


def test_e2e_override_from_the_limits(tmp_path: Path, db: cantools.database.can.Database) -> None:
    path = write_log(tmp_path, make_synthetic(db))
    wrong_id = limits_from_dict({"message": {"Sensor": {"e2e": {"data_id": 34}}}})
    sensor = analyse_file(path, db, limits=wrong_id).frame("Sensor")
    assert sensor is not None and sensor.e2e is not None
    assert sensor.e2e.data_id == 34 and sensor.e2e.crc_failures == sensor.count
    with pytest.raises(TimingConfigError, match=r"message\.Status\.e2e needs data_id"):
        build_spec(db, limits_from_dict({"message": {"Status": {"e2e": {"crc_signal": "State"}}}}))
    with pytest.raises(TimingConfigError, match=r'no signal "CRC"'):
        build_spec(db, limits_from_dict({"message": {"Status": {"e2e": {"data_id": 1}}}}))


def test_e2e_crc_in_byte_1(db: cantools.database.can.Database) -> None:
    moved = cantools.database.load_string(
        DBC_TEXT.replace(" SG_ Torque : 8|16@1- ", " SG_ Torque : 16|16@1- ")
        .replace(" SG_ Chk : 24|8@1+ ", " SG_ Chk : 8|8@1+ "),
        database_format="dbc",
    )
    command = moved.get_message_by_name("Command")
    data = bytearray(command.encode({"Cnt": 5, "Chk": 0, "Torque": 1.5}))
    data[1] = crc8_autosar(bytes(data[:1] + data[2:]) + bytes([66]))
    msgs = [can.Message(timestamp=0.01 * k, arbitration_id=0x101, is_extended_id=False,
                        data=bytes(data)) for k in range(2)]
    frame = analyse(msgs, build_spec(moved)).frame("Command")
    assert frame is not None and frame.e2e is not None
    assert frame.e2e.crc_failures == 0 and frame.e2e.counter_repeats == 1


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"defaults": {"uper_factor": 2}},
         "<dict>: unknown key defaults.uper_factor; expected one of lower_factor, "
         "max_counter_gaps_per_id, max_counter_repeats_per_id, max_crc_failures_per_id, "
         "max_timeouts_per_id, max_violations_per_id, require_all, timeout_cycles, upper_factor"),
        ({"defaults": {"upper_factor": 0.9}},
         "<dict>: defaults.upper_factor must be a number > 1, got 0.9"),
        ({"defaults": {"max_violations_per_id": -1}},
         "<dict>: defaults.max_violations_per_id must be an integer >= 0, got -1"),
        ({"message": {"Sensor": {"cycle_ms": "10"}}},
         "<dict>: message.Sensor.cycle_ms must be a number >= 0 ms, got '10'"),
        ({"message": {"Sensor": {"e2e": {"data_id": 256}}}},
         "<dict>: message.Sensor.e2e.data_id must be an integer 0..255, got 256"),
        ({"latency": [{"request": "Sensor"}]}, "<dict>: missing key latency[0].response"),
        ({"bus": {"load_max": 0}}, "<dict>: bus.load_max must be a fraction in (0, 1], got 0"),
        ({"timing": {}}, "<dict>: unknown key timing; expected one of bus, defaults, latency, "
                         "message"),
    ],
    ids=["unknown-key", "factor", "negative-count", "type", "data-id", "missing", "load",
         "table"],
)
def test_limits_loader_errors(data: dict[str, object], message: str) -> None:
    with pytest.raises(TimingLimitsError) as exc:
        limits_from_dict(data)
    assert str(exc.value) == message


def test_limits_file_and_spec_errors(tmp_path: Path, db: cantools.database.can.Database) -> None:
    p = tmp_path / "limits.toml"
    p.write_text('[defaults]\nupper_factor = 2.0\n[message.Sensor]\nmax_gap_ms = 12.5\n'
                 '[[latency]]\nrequest = "Sensor"\nresponse = "0x101"\n')
    limits = load_limits(p)
    assert limits.defaults.upper_factor == 2.0
    assert limits.message("Sensor") is not None and limits.latency[0].response == "0x101"
    assert build_spec(db, limits).latency[0].response == (0x101, False)
    p.write_text("[defaults\n")
    with pytest.raises(TimingLimitsError, match=r"limits\.toml: not valid TOML"):
        load_limits(p)
    with pytest.raises(TimingConfigError, match=r"message\.Nope names 'Nope', which is not a "
                                                r"message of the DBC nor an id"):
        build_spec(db, limits_from_dict({"message": {"Nope": {}}}))
    with pytest.raises(TimingConfigError, match="name the same frame 0x100"):
        build_spec(db, limits_from_dict({"message": {"Sensor": {}, "0x100": {}}}))
    assert TimingLimits() == limits_from_dict({})


def test_json_is_strict_with_reasons_for_nulls(
    tmp_path: Path, db: cantools.database.can.Database
) -> None:
    msgs = [can.Message(timestamp=1.0, arbitration_id=0x100, is_extended_id=False, data=bytes(4)),
            can.Message(timestamp=1.5, arbitration_id=0x123, is_extended_id=False, data=b"")]
    nobitrate = cantools.database.load_string(DBC_TEXT.replace('BA_ "Baudrate" 500000;\n', "")
                                              .replace('BA_DEF_DEF_  "Baudrate" 500000;\n', ""))
    r = analyse(msgs, build_spec(nobitrate))
    json_path, png_path = write_outputs(r, tmp_path / "out")

    data = strict_json(json_path)
    assert png_path.stat().st_size > 10_000
    sensor = next(f for f in data["frames"] if f["name"] == "Sensor")
    assert sensor["mean_period_ms"] is None
    assert sensor["null_reasons"]["mean_period_ms"] == "fewer than 2 frames"
    assert sensor["e2e"]["crc_failures"] == 1  # an all-zero payload has a wrong CRC
    assert data["bus"]["max_load"] is None and "no bitrate" in data["bus"]["null_reasons"][
        "max_load"]
    assert data["unknown_ids"] == ["0x123"]
    assert {m["name"] for m in data["missing"]} == {"Command", "Status"}
    assert data["passed"] is False and data == timing_to_dict(r)


# ------------------------------------------------------------------------ the CLI


def test_cli_exit_codes(tmp_path: Path, db: cantools.database.can.Database, dbc_file: Path,
                        capsys: pytest.CaptureFixture[str]) -> None:
    log = write_log(tmp_path, make_synthetic(db))
    out = tmp_path / "out"
    assert main(["timing", str(log), "--dbc", str(dbc_file), "--out", str(out)]) == 1
    printed = capsys.readouterr().out
    assert "Sensor" in printed and "FAIL:" in printed
    assert (out / "timing.json").is_file() and (out / "timing.png").is_file()
    limits = tmp_path / "lenient.toml"
    limits.write_text(
        "[defaults]\nmax_violations_per_id = 10\nmax_timeouts_per_id = 5\n"
        "max_counter_gaps_per_id = 5\nmax_counter_repeats_per_id = 5\n"
        "max_crc_failures_per_id = 5\n"
    )
    args = ["timing", str(log), "--dbc", str(dbc_file), "--out", str(out), "--limits", str(limits)]
    assert main(args) == 0
    assert "ok: all" in capsys.readouterr().out
    # a CLI factor overrides the limits file: 1.4 makes the 15 ms gaps late
    assert main([*args, "--upper-factor", "1.4", "--latency", "Sensor:Command"]) == 0
    report = json.loads((out / "timing.json").read_text())
    assert report["rule"]["upper_factor"] == 1.4 and report["latency"][0]["request"] == "Sensor"
    assert next(f for f in report["frames"] if f["name"] == "Sensor")["violations"]["late"] == 3


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--dbc", "nope"], "error: no CAN matrix 'nope'"),
        (["--dbc", "{dbc}", "--pace", "0"], "error: expected --pace R > 0, got 0.0"),
        (["--dbc", "{dbc}", "--upper-factor", "0.8"],
         "error: --upper-factor must be a number > 1, got 0.8"),
        (["--dbc", "{dbc}", "--latency", "Sensor"], "error: --latency expects REQ:RESP, got "
                                                    "'Sensor'"),
        (["--dbc", "{dbc}", "--latency", "Sensor:Nope"], "error: limits: latency[0].response "
                                                         "names 'Nope'"),
        (["--dbc", "{dbc}", "--limits", "{limits}"], "error: {limits}: unknown key bus.speed; "
                                                     "expected one of bitrate, data_bitrate, load_max"),
        (["--dbc", "{dbc}", "--limits", "missing.toml"], "error: no timing limits file"),
    ],
    ids=["dbc", "pace", "factor", "latency-form", "latency-name", "limits-key", "limits-file"],
)
def test_cli_usage_errors_exit_2(tmp_path: Path, db: cantools.database.can.Database,
                                 dbc_file: Path, capsys: pytest.CaptureFixture[str],
                                 extra: list[str], message: str) -> None:
    log = write_log(tmp_path, make_synthetic(db))
    limits = tmp_path / "bad.toml"
    limits.write_text("[bus]\nspeed = 1\n")
    argv = [a.format(dbc=dbc_file, limits=limits) for a in extra]
    assert main(["timing", str(log), "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(message.format(limits=limits)), err
    assert not (tmp_path / "o").exists()


def test_cli_missing_log_and_debug_traceback(tmp_path: Path, dbc_file: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["timing", str(tmp_path / "none.log"), "--dbc", str(dbc_file)]) == 2
    assert capsys.readouterr().err.startswith("error: no such log file")
    bad = tmp_path / "bus.xyz"
    bad.write_text("")
    assert main(["timing", str(bad), "--dbc", str(dbc_file)]) == 2
    assert "unknown log format '.xyz'" in capsys.readouterr().err
    with pytest.raises(Exception, match="unknown log format"):
        main(["--debug", "timing", str(bad), "--dbc", str(dbc_file)])


def test_cli_skips_a_malformed_log_line(tmp_path: Path, db: cantools.database.can.Database,
                                        dbc_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = write_log(tmp_path, make_synthetic(db))
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join([*lines[:50], "(5.3) vcan0 garbage\n", *lines[50:]]))
    main(["timing", str(log), "--dbc", str(dbc_file), "--out", str(tmp_path / "o")])
    assert "note: 1 malformed log lines skipped (first: line 51" in capsys.readouterr().out
    data = json.loads((tmp_path / "o" / "timing.json").read_text())
    assert data["log"]["frames"] == len(lines) and data["notes"][0].startswith("1 malformed")


# ------------------------------------------------------------ third-party data


def test_third_party_dbc_and_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A real test-drive log and its reverse-engineered DBC (tests/data/timing/README.md)."""
    log = DATA / "testdrive_excerpt.log"
    dbc = DATA / "ReferenceDBC.dbc"
    limits = DATA / "testdrive_limits.toml"
    out = tmp_path / "out"
    status = main(["timing", str(log), "--dbc", str(dbc), "--limits", str(limits),
                   "--out", str(out), "--latency", "Msg_0CC:Msg_0AF"])
    assert status in (0, 1)
    printed = capsys.readouterr().out
    lines = log.read_text().splitlines()
    count_0cc = sum(1 for line in lines if line.split()[2].startswith("0CC#"))
    row = next(line for line in printed.splitlines() if line.startswith("Msg_0CC "))
    assert row.split()[1:3] == ["0x0CC", str(count_0cc)]
    assert "loaded non-strictly" in printed  # overlapping signals: cantools' strict mode refuses
    data = json.loads((out / "timing.json").read_text())
    ids_in_log = {line.split()[2].split("#")[0] for line in lines}
    assert len(data["frames"]) == len(ids_in_log)
    assert (out / "timing.png").stat().st_size > 10_000
    frame_0cc = next(f for f in data["frames"] if f["name"] == "Msg_0CC")
    assert frame_0cc["cycle_ms"] == 10.0 and frame_0cc["cycle_source"] == "limits"


def test_report_text_lists_every_limit(tmp_path: Path, db: cantools.database.can.Database) -> None:
    r = analyse_file(write_log(tmp_path, make_synthetic(db)), db)
    text = format_report(r)
    limit_lines = [line for line in text.splitlines()
                   if line.startswith(("  pass", "  FAIL", "  n/a"))]
    assert len(limit_lines) == len(r.checks) > 10
    assert text.splitlines()[-1] == f"FAIL: {len(r.failed)} of {len(r.checks)} limits broken"


def test_doctests() -> None:
    import doctest

    import steer_sil.harness.timing.limits
    import steer_sil.harness.timing.spec

    for module in (steer_sil.harness.timing.spec, steer_sil.harness.timing.limits):
        result = doctest.testmod(module)
        assert result.attempted > 0 and result.failed == 0, module.__name__


def test_schedule_load_of_an_all_fd_matrix(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """opendbc's ford_lincoln_base_pt (excerpt): every message CAN FD; the schedule load
    counts them (it said "no DBC message has a cycle time"), by the limits' bitrates."""
    from steer_sil.harness.can.busload import fd_frame_bits, fd_frame_phase_bits

    dbc = Path(__file__).parent / "data" / "opendbc" / "ford_lincoln_base_pt_excerpt.dbc"
    log = tmp_path / "bus.log"
    log.write_text("(0.000000) vcan0 20C##00000000000000000\n"
                   "(0.010000) vcan0 20C##00000000000000000\n", encoding="utf-8")
    limits = tmp_path / "limits.toml"
    limits.write_text("[bus]\nbitrate = 500000\n", encoding="utf-8")
    out = tmp_path / "out"
    main(["timing", str(log), "--dbc", str(dbc), "--limits", str(limits), "--out", str(out)])
    printed = capsys.readouterr().out
    assert "no DBC message has a cycle time" not in printed
    bus = json.loads((out / "timing.json").read_text())["bus"]
    per_s = 3 / 0.010 + 1 / 0.500  # three 10 ms frames, one 500 ms frame
    assert bus["schedule_load"] == pytest.approx(fd_frame_bits(8) * per_s / 500_000)
    assert "schedule load over 4 of 5 messages (1 without a cycle time)" in bus["note"]
    assert "4 CAN FD frames counted at the nominal bitrate all through" in bus["note"]
    limits.write_text("[bus]\nbitrate = 500000\ndata_bitrate = 2000000\n", encoding="utf-8")
    main(["timing", str(log), "--dbc", str(dbc), "--limits", str(limits), "--out", str(out)])
    nominal, data = fd_frame_phase_bits(8)
    bus = json.loads((out / "timing.json").read_text())["bus"]
    assert bus["schedule_load"] == pytest.approx((nominal / 500_000 + data / 2_000_000) * per_s)
    assert bus["note"] == "schedule load over 4 of 5 messages (1 without a cycle time)"

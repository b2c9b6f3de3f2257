"""Replay: absolute schedule on an injected clock, filters, routing, skip accounting, CLI."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from cantools.autosar import apply_profile2_crc
from helpers import strict_json

from steer_sil.harness.can.database import load_database
from steer_sil.harness.cli.main import main
from steer_sil.harness.logs.select import FrameSelection, build_selection
from steer_sil.harness.replay.player import Replayer, ReplayOptions, unplayable
from steer_sil.harness.transport import BusSpec, open_bus

DATA = Path(__file__).parent / "data"
ASC = DATA / "python-can_logfile.asc"
BLF_FD = DATA / "python-can_issue_1905.blf"
BLF_INVALID = DATA / "python-can_test_CanMessage.blf"
TRC = DATA / "python-can_test_CanMessage_V2_1.trc"


# ----------------------------------------------------------------------------- helpers


class FakeClock:
    """Monotonic fake: each read costs ``read_cost_s``; each sleep overshoots."""

    def __init__(self, read_cost_s: float = 1e-6, overshoot_s: float = 0.0) -> None:
        self.t = 1000.0
        self.read_cost_s = read_cost_s
        self.overshoot_s = overshoot_s
        self.sleeps = 0

    def clock(self) -> float:
        self.t += self.read_cost_s
        return self.t

    def sleep(self, dt: float) -> None:
        assert dt >= 0.0, dt
        self.sleeps += 1
        self.t += dt + self.overshoot_s


class SinkBus(can.BusABC):
    """Records (fake time, frame) of every send."""

    def __init__(
        self, clock: FakeClock | None = None, protocol: can.CanProtocol = can.CanProtocol.CAN_20,
        fail_ids: Sequence[int] = (),
    ) -> None:
        super().__init__(channel="sink")
        self._can_protocol = protocol
        self._fake = clock
        self._fail = set(fail_ids)
        self.channel_info = "sink"
        self.sent: list[tuple[float, can.Message]] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id in self._fail:
            raise can.CanOperationError("refused by the test bus")
        self.sent.append((self._fake.t if self._fake is not None else 0.0, msg))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False


@pytest.fixture
def sink() -> Iterator[SinkBus]:
    bus = SinkBus()
    yield bus
    bus.shutdown()


def write_log(path: Path, frames: Sequence[tuple[float, int] | can.Message]) -> Path:
    """A candump log of frames (timestamp, id) or messages."""
    with can.Logger(path) as w:
        for f in frames:
            msg = f if isinstance(f, can.Message) else can.Message(
                timestamp=f[0], arbitration_id=f[1], is_extended_id=False, data=b"\x01\x02")
            w.on_message_received(msg)
    return path


def periodic_log(path: Path, n: int, period_s: float, frame_id: int = 0x100) -> Path:
    return write_log(path, [(k * period_s, frame_id) for k in range(n)])


def eps_log(path: Path, seconds: float) -> int:
    """An EPS-shaped candump log from the bundled DBC: every periodic message at its
    GenMsgCycleTime, E2E counter and CRC as the matrix defines them, signals at 0 (or
    their minimum), and one SIL_Control STOP frame at the end. Returns the frame count."""
    db = load_database("eps")
    events: list[tuple[float, int, bytes, bool]] = []
    for m in db.messages:
        if not m.cycle_time or m.name == "SIL_Control":
            continue
        attrs = m.dbc.attributes
        data_id = int(attrs["E2EDataID"].value) if "E2EDataID" in attrs else None
        base = {s.name: (0 if s.minimum is None or s.minimum <= 0 <= s.maximum else s.minimum)
                for s in m.signals}
        for k in range(round(seconds * 1000 / m.cycle_time)):
            values = dict(base)
            if data_id is not None:
                values["Counter"] = k % 16
            data = m.encode(values, strict=True)
            if data_id is not None:
                data = apply_profile2_crc(data, data_id)
            events.append((k * m.cycle_time / 1000, int(m.frame_id), bytes(data), m.is_fd))
    stop = db.get_message_by_name("SIL_Control")
    events.append((seconds, int(stop.frame_id),
                   bytes(stop.encode({"SilCommand": 2, "SilReason": 1, "ControlRunId": 0})), False))
    events.sort(key=lambda e: (e[0], e[1]))
    write_log(path, [can.Message(timestamp=t, arbitration_id=i, is_extended_id=False, data=d,
                                 is_fd=fd) for t, i, d, fd in events])
    return len(events)


# ----------------------------------------------------------------------------- kinds


@pytest.mark.parametrize(
    ("msg", "fd_ok", "extended_ok", "kind"),
    [
        (can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01"), False, True,
         None),
        (can.Message(is_error_frame=True), True, True, "error"),
        (can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=8, is_extended_id=False),
         True, True, "remote"),
        (can.Message(arbitration_id=0x123, is_fd=True, data=bytes(64), is_extended_id=False),
         False, True, "fd"),
        (can.Message(arbitration_id=0x123, is_fd=True, data=bytes(64), is_extended_id=False),
         True, True, None),
        (can.Message(arbitration_id=0x123, is_fd=True, data=bytes(13), is_extended_id=False,
                     check=False), True, True, "invalid"),
        (can.Message(arbitration_id=0x4444444, is_extended_id=False, check=False), True, True,
         "invalid"),
        (can.Message(arbitration_id=0x123, is_extended_id=False, dlc=81, data=bytes(8),
                     check=False), True, True, "invalid"),
        (can.Message(arbitration_id=0x18EBFF00, data=bytes(8)), True, True, None),
        (can.Message(arbitration_id=0x18EBFF00, data=bytes(8)), True, False, "extended"),
    ],
    ids=["classic", "error", "remote", "fd-on-classic", "fd-on-fd", "fd-bad-length",
         "std-id-too-big", "dlc-81", "extended-ok", "extended-refused"],
)
def test_unplayable_kinds(msg: can.Message, fd_ok: bool, extended_ok: bool,
                          kind: str | None) -> None:
    assert unplayable(msg, fd_ok=fd_ok, extended_ok=extended_ok) == kind


# ----------------------------------------------------------------------------- schedule


def _replay(path: Path, clock: FakeClock, options: ReplayOptions,
            **kw: Any) -> tuple[Any, SinkBus]:
    bus = SinkBus(clock, **kw)
    try:
        summary = Replayer(path, bus, options=options, clock=clock.clock,
                           sleep=clock.sleep).run()
    finally:
        bus.shutdown()
    return summary, bus


def test_frames_leave_at_their_recorded_offsets(tmp_path: Path) -> None:
    log = write_log(tmp_path / "a.log", [(5.0, 1), (5.010, 2), (5.0105, 3), (5.300, 4)])
    clock = FakeClock()
    summary, bus = _replay(log, clock, ReplayOptions(spin_s=200e-6))
    t0 = bus.sent[0][0]
    offsets = [t - t0 for t, _ in bus.sent]
    assert offsets == pytest.approx([0.0, 0.010, 0.0105, 0.300], abs=5e-6)
    assert [m.arbitration_id for _, m in bus.sent] == [1, 2, 3, 4]
    assert summary.sent == 4
    late = summary.to_dict()["lateness"]
    assert late["samples"] == 4 and late["reason"] is None
    assert late["max_us"] < 5.0
    assert clock.sleeps == 3  # the first frame is due at once; the others sleep, then spin


def test_absolute_schedule_does_not_drift_over_10000_frames(tmp_path: Path) -> None:
    # Every sleep overshoots by 2 ms, twice the frame period and four times the spin:
    # a player that sleeps frame-to-frame gaps would end 10000 * 2 ms = 20 s late.
    log = periodic_log(tmp_path / "p.log", 10_000, 1e-3)
    clock = FakeClock(read_cost_s=1e-6, overshoot_s=2e-3)
    summary, bus = _replay(log, clock, ReplayOptions(spin_s=500e-6))
    t0 = bus.sent[0][0]
    t_last = bus.sent[-1][0]
    assert summary.sent == 10_000
    assert abs((t_last - t0) - 9.999) < 3e-3
    lat = summary.lateness_s
    assert float(np.max(lat)) < 2e-3  # bounded by the overshoot, not growing
    # later frames are no later than early ones: no accumulation
    assert float(np.mean(lat[-1000:])) == pytest.approx(float(np.mean(lat[:1000])), abs=1e-4)
    assert summary.to_dict()["lateness"]["max_us"] == pytest.approx(float(np.max(lat)) * 1e6,
                                                                    abs=1e-3)


def test_late_start_is_reported_as_lateness_not_hidden(tmp_path: Path) -> None:
    log = write_log(tmp_path / "a.log", [(0.0, 1), (0.001, 2), (0.002, 3)])
    clock = FakeClock(read_cost_s=1e-6, overshoot_s=5e-3)
    summary, _ = _replay(log, clock, ReplayOptions(spin_s=100e-6))
    late = summary.to_dict()["lateness"]
    assert late["max_us"] > 4000.0  # the second frame woke 5 ms late


@pytest.mark.parametrize("rate", [0.5, 2.0, 10.0], ids=["half", "double", "x10"])
def test_rate_scales_the_schedule(tmp_path: Path, rate: float) -> None:
    log = periodic_log(tmp_path / "p.log", 101, 0.01)
    clock = FakeClock()
    _, bus = _replay(log, clock, ReplayOptions(rate=rate))
    assert bus.sent[-1][0] - bus.sent[0][0] == pytest.approx(1.0 / rate, abs=1e-5)


def test_fast_sends_back_to_back_without_lateness(tmp_path: Path) -> None:
    log = periodic_log(tmp_path / "p.log", 50, 1.0)
    clock = FakeClock(read_cost_s=0.0)
    summary, bus = _replay(log, clock, ReplayOptions(fast=True))
    assert summary.sent == 50 and clock.sleeps == 0
    assert bus.sent[-1][0] == bus.sent[0][0]
    late = summary.to_dict()["lateness"]
    assert late == {"p50_us": None, "p99_us": None, "max_us": None, "samples": 0,
                    "reason": "--fast: no schedule"}


def test_loop_continues_with_the_logs_own_period(tmp_path: Path) -> None:
    log = periodic_log(tmp_path / "p.log", 5, 0.01)
    clock = FakeClock()
    summary, bus = _replay(log, clock, ReplayOptions(loops=3))
    t0 = bus.sent[0][0]
    assert summary.passes == 3 and summary.sent == 15 and summary.frames_read == 15
    assert [t - t0 for t, _ in bus.sent] == pytest.approx([k * 0.01 for k in range(15)],
                                                          abs=5e-6)
    assert summary.schedule_span_s == pytest.approx(0.14)


def test_loop_gap_is_inserted_between_passes(tmp_path: Path) -> None:
    log = periodic_log(tmp_path / "p.log", 3, 0.01)
    clock = FakeClock()
    _, bus = _replay(log, clock, ReplayOptions(loops=2, loop_gap_s=0.5))
    t0 = bus.sent[0][0]
    assert [t - t0 for t, _ in bus.sent] == pytest.approx([0, 0.01, 0.02, 0.52, 0.53, 0.54],
                                                          abs=5e-6)


def test_loop_zero_runs_until_interrupted(tmp_path: Path) -> None:
    log = periodic_log(tmp_path / "p.log", 4, 0.01)
    clock = FakeClock()
    calls = 0

    def sleep(dt: float) -> None:
        nonlocal calls
        calls += 1
        if calls == 30:
            raise KeyboardInterrupt
        clock.sleep(dt)

    bus = SinkBus(clock)
    try:
        s = Replayer(log, bus, options=ReplayOptions(loops=0), clock=clock.clock,
                     sleep=sleep).run()
    finally:
        bus.shutdown()
    assert s.end_reason == "interrupted"
    assert s.passes >= 7 and s.sent == 30


def test_window_keeps_timing_from_the_window_start(tmp_path: Path) -> None:
    log = write_log(tmp_path / "a.log", [(100.0 + k * 0.01, k) for k in range(10)])
    clock = FakeClock()
    summary, bus = _replay(log, clock, ReplayOptions(
        selection=FrameSelection(start_s=0.015, end_s=0.05)))
    assert [m.arbitration_id for _, m in bus.sent] == [2, 3, 4]  # [0.015, 0.05)
    assert summary.filtered["window"] == 7
    # the first played frame is due 5 ms after the window start, not at once
    assert bus.sent[1][0] - bus.sent[0][0] == pytest.approx(0.01, abs=5e-6)
    assert summary.lateness_s.size == 3


def test_id_filters(tmp_path: Path, sink: SinkBus) -> None:
    log = write_log(tmp_path / "a.log", [(k * 0.001, 0x100 + k % 3) for k in range(9)])
    keep = Replayer(log, sink, options=ReplayOptions(
        fast=True, selection=build_selection(ids=["0x100", "258"]))).run()
    assert keep.sent == 6 and keep.filtered["id"] == 3
    assert {m.arbitration_id for _, m in sink.sent} == {0x100, 0x102}
    sink.sent.clear()
    drop = Replayer(log, sink, options=ReplayOptions(
        fast=True, selection=build_selection(exclude_ids=["0x100"]))).run()
    assert drop.sent == 6
    assert {m.arbitration_id for _, m in sink.sent} == {0x101, 0x102}


def test_node_filter_plays_only_the_plant_side(tmp_path: Path, sink: SinkBus) -> None:
    n = eps_log(tmp_path / "eps.log", 0.1)
    sel = build_selection(dbc="eps", from_nodes=["TAS", "INV", "VGW"])
    s = Replayer(tmp_path / "eps.log", sink, options=ReplayOptions(fast=True, selection=sel)).run()
    db = load_database("eps")
    plant = {int(m.frame_id) for m in db.messages if set(m.senders) & {"TAS", "INV", "VGW"}}
    sent_ids = {m.arbitration_id for _, m in sink.sent}
    assert sent_ids == plant == {0xA0, 0xA8, 0xB0, 0xC0}
    assert s.sent + s.filtered["node"] == n
    assert s.sent == 100 + 100 + 10 + 10


def test_channel_map_routes_recorded_channels(tmp_path: Path) -> None:
    frames = [can.Message(timestamp=k * 0.001, arbitration_id=k, is_extended_id=False,
                          channel="can0" if k % 2 else "can1", is_rx=True) for k in range(10)]
    log = write_log(tmp_path / "two.log", frames)
    default = SinkBus()
    mapped = SinkBus()
    try:
        s = Replayer(log, default, routes={"can1": mapped},
                     options=ReplayOptions(fast=True)).run()
        assert [m.arbitration_id for _, m in mapped.sent] == [0, 2, 4, 6, 8]
        assert [m.arbitration_id for _, m in default.sent] == [1, 3, 5, 7, 9]
        assert all(m.channel is None and not m.is_rx for _, m in mapped.sent + default.sent)
        assert s.sent_by_bus == {"sink": 10}  # both test buses are called "sink"
        mapped.sent.clear()
        only = Replayer(log, None, routes={"can1": mapped},
                        options=ReplayOptions(fast=True)).run()
        assert only.sent == 5 and only.filtered["unmapped_channel"] == 5
    finally:
        default.shutdown()
        mapped.shutdown()


def test_frames_keep_their_data_and_flags(tmp_path: Path, sink: SinkBus) -> None:
    log = write_log(tmp_path / "x.log", [
        can.Message(timestamp=0.0, arbitration_id=0x18EBFF00, is_extended_id=True,
                    data=b"\x01\xa0\x0f", channel="can0"),
        can.Message(timestamp=0.1, arbitration_id=0x7FF, is_extended_id=False,
                    data=bytes(range(8)), channel="can0"),
    ])
    Replayer(log, sink, options=ReplayOptions(fast=True)).run()
    (_, a), (_, b) = sink.sent
    assert (a.arbitration_id, a.is_extended_id, bytes(a.data)) == (0x18EBFF00, True,
                                                                   b"\x01\xa0\x0f")
    assert (b.arbitration_id, b.is_extended_id, bytes(b.data)) == (0x7FF, False, bytes(range(8)))


def test_fd_frames_go_to_an_fd_bus_unless_refused(sink: SinkBus) -> None:
    fd_bus = SinkBus(protocol=can.CanProtocol.CAN_FD)
    try:
        s = Replayer(BLF_FD, fd_bus, options=ReplayOptions(fast=True)).run()
        assert s.sent == 22 and s.skipped["fd"] == 0
        fd_bus.sent.clear()
        s = Replayer(BLF_FD, fd_bus, options=ReplayOptions(fast=True, fd=False)).run()
        assert s.sent == 0 and s.skipped["fd"] == 22
    finally:
        fd_bus.shutdown()
    s = Replayer(BLF_FD, sink, options=ReplayOptions(fast=True)).run()
    assert s.sent == 0 and s.skipped["fd"] == 22


def test_send_errors_are_counted_not_raised(tmp_path: Path) -> None:
    log = write_log(tmp_path / "a.log", [(k * 0.001, 0x100 + k % 2) for k in range(6)])
    bus = SinkBus(fail_ids=[0x101])
    try:
        s = Replayer(log, bus, options=ReplayOptions(fast=True)).run()
    finally:
        bus.shutdown()
    assert s.sent == 3 and s.send_errors == 3
    assert s.first_send_error is not None and "0x101" in s.first_send_error
    assert "refused by the test bus" in s.first_send_error


def test_non_monotonic_timestamps_are_sent_at_once_and_counted(tmp_path: Path) -> None:
    log = write_log(tmp_path / "a.log", [(1.0, 1), (1.5, 2), (1.2, 3), (2.0, 4)])
    clock = FakeClock()
    s, bus = _replay(log, clock, ReplayOptions())
    t = [x - bus.sent[0][0] for x, _ in bus.sent]
    assert s.non_monotonic == 1
    assert t == pytest.approx([0.0, 0.5, 0.5, 1.0], abs=1e-5)


def test_replay_and_log_info_count_the_same_steps_back(tmp_path: Path) -> None:
    # one step back, then frames that stay behind the latest stamp: replay counted every
    # frame behind it (388 on a real log where `log info` counted 1)
    from steer_sil.harness.logs.info import log_info

    frames = [(1.0, 1), (1.5, 2), (1.2, 3), (1.3, 4), (1.4, 5), (2.0, 6)]
    log = write_log(tmp_path / "a.log", frames)
    s, _ = _replay(log, FakeClock(), ReplayOptions(loops=2))
    assert s.non_monotonic == log_info(log).non_monotonic == 1


def test_max_gap_shortens_pauses(tmp_path: Path) -> None:
    log = write_log(tmp_path / "a.log", [(0.0, 1), (0.01, 2), (100.0, 3), (100.01, 4)])
    clock = FakeClock()
    _, bus = _replay(log, clock, ReplayOptions(max_gap_s=0.5))
    t = [x - bus.sent[0][0] for x, _ in bus.sent]
    assert t == pytest.approx([0.0, 0.01, 0.51, 0.52], abs=1e-5)


def test_malformed_lines_are_counted_and_the_rest_played(tmp_path: Path,
                                                         sink: SinkBus) -> None:
    log = tmp_path / "bad.log"
    log.write_text("(0.000) can0 0A0#01020304\n"
                   "(0.001) can0 XYZ#01\n"
                   "not a candump line\n"
                   "(0.002) can0 0A0#05060708\n", encoding="utf-8")
    s = Replayer(log, sink, options=ReplayOptions(fast=True, loops=2)).run()
    assert s.sent == 4
    assert s.skipped["malformed"] == 2  # lines of the file, counted once over 2 passes
    assert s.first_malformed is not None and s.first_malformed.startswith("line 2: ValueError")


# ----------------------------------------------------------------------------- CLI


@pytest.mark.parametrize(
    ("log", "extra", "sent", "skipped"),
    [
        (ASC, [], 10, {"error": 4, "remote": 4, "fd": 2}),
        (ASC, ["--no-extended"], 2, {"error": 4, "remote": 4, "fd": 2, "extended": 8}),
        (BLF_FD, [], 0, {"fd": 22}),
        (BLF_INVALID, [], 0, {"invalid": 2}),
        (TRC, [], 10, {"remote": 1}),
        (TRC, ["--no-extended"], 3, {"remote": 1, "extended": 7}),
    ],
    ids=["asc", "asc-no-extended", "blf-fd", "blf-invalid", "trc", "trc-no-extended"],
)
def test_third_party_logs_onto_a_classic_virtual_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], log: Path, extra: list[str], sent: int,
    skipped: dict[str, int],
) -> None:
    channel = f"replay-{tmp_path.name}"
    summary_path = tmp_path / "summary.json"
    with open_bus(f"virtual:{channel}") as rx:
        status = main(["replay", str(log), "--bus", f"virtual:{channel}", "--fast",
                       "--summary", str(summary_path), *extra])
        received = 0
        while rx.recv(0.0) is not None:
            received += 1
    out = capsys.readouterr()
    assert status == 0, out.err
    s = strict_json(summary_path)
    assert s["sent"] == sent == received
    expected = {"error": 0, "remote": 0, "fd": 0, "invalid": 0, "extended": 0, "malformed": 0}
    expected.update(skipped)
    assert s["skipped"] == expected
    assert s["lateness"]["p50_us"] is None and s["lateness"]["reason"] == "--fast: no schedule"
    assert f"replayed {sent} of" in out.out


def test_asc_on_the_real_clock_reports_lateness(tmp_path: Path) -> None:
    summary_path = tmp_path / "s.json"
    assert main(["replay", str(ASC), "--bus", "virtual:asc-rt", "--rate", "1000",
                 "--summary", str(summary_path)]) == 0
    s = strict_json(summary_path)
    late = s["lateness"]
    assert late["samples"] == 10 and late["reason"] is None
    assert 0.0 <= late["p50_us"] <= late["p99_us"] <= late["max_us"]
    assert s["wall_s"] >= s["schedule_span_s"] / 1000


def test_channel_map_on_the_command_line(tmp_path: Path) -> None:
    summary_path = tmp_path / "s.json"
    with open_bus("virtual:cm-a") as a, open_bus("virtual:cm-b") as b:
        assert main(["replay", str(ASC), "--bus", "virtual:cm-a", "--fast",
                     "--channel-map", "1=virtual:cm-b", "--summary", str(summary_path)]) == 0
        got_a = [m.arbitration_id for m in iter(lambda: a.recv(0.0), None)]
        got_b = [m.arbitration_id for m in iter(lambda: b.recv(0.0), None)]
    # ASC channel 2 (python-can channel 1): four J1939 frames; the rest to --bus
    assert got_b == [0x18EBFF00] * 4
    assert sorted(got_a) == sorted([0x18EBFF00] * 4 + [0x6F9, 0x6F8])
    s = strict_json(summary_path)
    assert s["sent_by_bus"] == {"virtual:cm-a": 6, "virtual:cm-b": 4}
    assert s["buses"] == {"default": "virtual:cm-a", "channel 1": "virtual:cm-b"}
    with open_bus("virtual:cm-c") as c:
        assert main(["replay", str(ASC), "--fast", "--channel-map", "1=virtual:cm-c",
                     "--only-mapped"]) == 0
        assert len(list(iter(lambda: c.recv(0.0), None))) == 4


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--rate", "0"], "error: --rate must be a finite value > 0, got 0.0"),
        (["--rate", "nan"], "error: --rate must be a finite value > 0, got nan"),
        (["--loop", "-1"], "error: --loop must be >= 0 (0 = until interrupted), got -1"),
        (["--start", "2", "--end", "1"], "error: --end must be greater than --start=2.0 s, got 1.0"),
        (["--id", "0xZZ"], "error: expected a frame id as 0x<hex> or a decimal integer, "
                           "got '0xZZ' (message names need --dbc)"),
        (["--from-node", "TAS"], "error: --from-node needs --dbc (the DBC names each message's "
                                 "sender)"),
        (["--dbc", "eps", "--from-node", "ABS"],
         "error: unknown node 'ABS' in eps; expected one of TAS, INV, VGW, EPS_ECU, SIL, TESTER, CALTOOL"),
        (["--only-mapped"], "error: --only-mapped needs --channel-map"),
        (["--channel-map", "can0"], "error: expected --channel-map REC=TARGET (e.g. "
                                    "can0=vcan0), got 'can0'"),
        (["--channel-map", "0=virtual:x", "0=virtual:y"],
         "error: recorded channel '0' is mapped twice in --channel-map"),
    ],
    ids=["rate-0", "rate-nan", "loop", "window", "id", "node-no-dbc", "node-unknown",
         "only-mapped", "map-syntax", "map-twice"],
)
def test_cli_usage_errors_are_one_line_exit_2(
    capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    assert main(["replay", str(ASC), "--bus", "virtual:err", *argv]) == 2
    err = capsys.readouterr().err
    assert err.strip() == message


def test_cli_unreadable_logs_are_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "broken.blf"
    broken.write_bytes(BLF_FD.read_bytes()[:300])  # cut off inside an object
    garbage = tmp_path / "garbage.blf"
    garbage.write_bytes(b"this is not a BLF file\n" * 4)
    unknown = tmp_path / "x.xyz"
    unknown.write_text("1 2 3\n", encoding="utf-8")
    cases = {
        broken: None,  # may end cleanly or with a read error, never with a traceback
        garbage: "error: cannot read",
        unknown: "error: cannot read",
        tmp_path / "missing.asc": "error: no such log file",
    }
    for path, prefix in cases.items():
        status = main(["replay", str(path), "--bus", "virtual:broken", "--fast"])
        err = capsys.readouterr().err.strip()
        if prefix is None:
            assert status in (0, 2)
            assert err == "" or (err.startswith("error: cannot read") and "\n" not in err)
        else:
            assert status == 2, path
            assert err.startswith(prefix) and "\n" not in err and "Traceback" not in err


# ----------------------------------------------------------------------------- udp


RECEIVER = r"""
import sys
from steer_sil.harness.transport import open_bus
count = 0
with open_bus(sys.argv[1]) as bus:
    print("READY", flush=True)
    while True:
        msg = bus.recv(float(sys.argv[2]))
        if msg is None:
            print("TIMEOUT", flush=True)
            break
        count += 1
        if msg.arbitration_id == 0x7F2 and msg.data[0] == 2:  # SIL_Control STOP
            break
print(count, flush=True)
"""


@pytest.mark.multiprocess
def test_fast_replay_of_an_eps_log_over_udp_multicast_loses_nothing(
    tmp_path: Path, udp_bus_spec: BusSpec
) -> None:
    log = tmp_path / "eps10s.log"
    n = eps_log(log, 10.0)
    assert n == 10 * (5 * 1000 + 4 * 100) + 1
    rx = subprocess.Popen([sys.executable, "-c", RECEIVER, str(udp_bus_spec), "20"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert rx.stdout is not None
        assert rx.stdout.readline().strip() == "READY"
        summary_path = tmp_path / "s.json"
        status = main(["replay", str(log), "--bus", str(udp_bus_spec), "--fast",
                       "--summary", str(summary_path)])
        out, err = rx.communicate(timeout=60)
    finally:
        if rx.poll() is None:
            rx.kill()
            rx.communicate()
    assert status == 0
    assert "TIMEOUT" not in out, err
    s = strict_json(summary_path)
    assert s["sent"] == n
    assert int(out.split()[-1]) == s["sent"]
    assert math.isclose(s["log_span_s"], 10.0)

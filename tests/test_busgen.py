"""Background traffic (``steer-sil busload --generate``): ids, schedule, achieved load, CLI."""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import can
import numpy as np
import pytest

from steer_sil.harness.can.busgen import LoadGenerator, LoadPlan, id_bands
from steer_sil.harness.can.busload import frame_bits
from steer_sil.harness.can.database import load_database
from steer_sil.harness.cli.commands import busload as busload_cmd
from steer_sil.harness.transport import open_bus

EPS_IDS = {0x090, 0x098, 0x0A0, 0x0A8, 0x0B0, 0x0C0, 0x7F0, 0x7F1, 0x7F2, 0x7F3}
EPS_SYSTEM = {0x090, 0x098, 0x0A0, 0x0A8, 0x0B0, 0x0C0}


class FakeClock:
    """Time advances only by sleeping (and by ``step`` per reading, if given)."""

    def __init__(self, step: float = 0.0) -> None:
        self.t = 0.0
        self.step = step

    def __call__(self) -> float:
        self.t += self.step
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += max(0.0, dt)


class ListBus(can.BusABC):
    """Keeps what is sent (with the fake send time); no I/O."""

    def __init__(self, clock: FakeClock) -> None:
        self.sent: list[can.Message] = []
        self.clock = clock
        super().__init__(channel="list")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        msg.timestamp = self.clock.t
        self.sent.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        return None, False


def _plan(load: float = 0.5, **kw: object) -> LoadPlan:
    below, above = id_bands(EPS_IDS, system_ids=EPS_SYSTEM)
    return LoadPlan(load=load, bitrate=1_000_000, below=below, above=above, seed=7, **kw)  # type: ignore[arg-type]


def test_id_bands_lie_outside_the_systems_span_and_never_hit_a_dbc_id() -> None:
    below, above = id_bands(EPS_IDS, system_ids=EPS_SYSTEM)
    assert below == tuple(range(0x090))
    assert above[0] == 0x0C1 and above[-1] == 0x7FF
    assert not EPS_IDS & set(above) and 0x7EF in above and 0x7F4 in above
    assert len(above) == 0x7FF - 0x0C0 - 4  # the SIL ids are left out
    every, whole = id_bands(EPS_IDS, allow_dbc_ids=True)
    assert every == () and whole == tuple(range(0x800))


def test_schedule_spends_the_load_of_the_bus_time() -> None:
    plan = _plan(0.5)
    frames = list(itertools.islice(plan.frames(), 5000))
    due = np.array([d for d, _ in frames])
    bits = np.array([frame_bits(m.dlc) for _, m in frames], dtype=float)
    # frame i is due when the bits before it have taken 50 % of 1 Mbit/s
    assert due[0] == 0.0
    assert due[1:] == pytest.approx(np.cumsum(bits)[:-1] / 500_000.0)
    ids = {m.arbitration_id for _, m in frames}
    assert not ids & EPS_IDS
    below = sum(1 for _, m in frames if m.arbitration_id < 0x090)
    assert 0.45 < below / len(frames) < 0.55  # each band with probability 1/2
    assert {m.dlc for _, m in frames} == set(range(9))
    assert all(len(m.data) == m.dlc and not m.is_extended_id for _, m in frames)
    # seeded: the same frames again; another seed, other frames (anti test)
    again = list(itertools.islice(plan.frames(), 50))
    assert [(m.arbitration_id, bytes(m.data)) for _, m in again] == \
        [(m.arbitration_id, bytes(m.data)) for _, m in frames[:50]]
    other = LoadPlan(load=0.5, bitrate=1_000_000, below=plan.below, above=plan.above, seed=8)
    assert [m.arbitration_id for _, m in itertools.islice(other.frames(), 50)] != \
        [m.arbitration_id for _, m in frames[:50]]


def test_pace_slows_the_wall_clock_rate() -> None:
    fast = list(itertools.islice(_plan(0.5).frames(), 100))
    slow = list(itertools.islice(_plan(0.5, pace=0.1).frames(), 100))
    assert [d * 10 for d, _ in fast] == pytest.approx([d for d, _ in slow])


def test_generator_keeps_the_schedule_and_measures_the_load() -> None:
    clock = FakeClock()
    bus = ListBus(clock)
    r = LoadGenerator(bus, _plan(0.5), clock=clock, sleep=clock.sleep).run(2.0)
    bus.shutdown()
    assert r.end_reason == "duration reached" and r.elapsed_s == pytest.approx(2.0)
    assert r.frames == len(bus.sent) > 9000
    assert r.bits == sum(frame_bits(m.dlc) for m in bus.sent)
    assert r.achieved_load == pytest.approx(0.5, abs=2e-4)  # within the last frame
    assert r.max_window_load == pytest.approx(0.5, abs=2e-4)
    assert r.below + r.above == r.frames
    assert float(np.max(r.lateness_s)) == 0.0  # the fake clock is never late
    text = r.format()
    assert text.startswith("generated 50.00 % of 1000000 bit/s (target 50.00 %")
    # anti test: another target, another load
    clock2 = FakeClock()
    r2 = LoadGenerator(ListBus(clock2), _plan(0.2), clock=clock2, sleep=clock2.sleep).run(2.0)
    assert r2.achieved_load == pytest.approx(0.2, abs=2e-4)


def test_a_late_sender_catches_up_on_the_absolute_schedule() -> None:
    clock = FakeClock(step=2e-5)  # every clock reading costs 20 us: always a bit late
    bus = ListBus(clock)
    r = LoadGenerator(bus, _plan(0.5), clock=clock, sleep=clock.sleep).run(1.0)
    bus.shutdown()
    # lateness is measured and does not accumulate: the load still holds
    assert r.lateness_s.max() > 0.0
    assert r.achieved_load == pytest.approx(0.5, rel=0.01)


def test_stop_request_ends_the_run() -> None:
    clock = FakeClock()
    bus = ListBus(clock)
    calls = itertools.count()
    r = LoadGenerator(bus, _plan(0.5), clock=clock, sleep=clock.sleep,
                      should_stop=lambda: next(calls) >= 100).run(None)
    bus.shutdown()
    assert r.end_reason == "stopped" and r.frames == 100


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"load": 0.0}, "load must be a fraction in (0, 1], got 0.0"),
        ({"load": 1.5}, "load must be a fraction in (0, 1], got 1.5"),
        ({"pace": 0.0}, "pace must be a finite value > 0, got 0.0"),
        ({"min_dlc": 5, "max_dlc": 4}, "expected 0 <= min_dlc <= max_dlc <= 8, got 5..4"),
        ({"below": (), "above": ()}, "no id to send: both id bands are empty"),
        ({"above": (0x800,)}, "band ids must be 11-bit ids 0..0x7FF"),
    ],
    ids=["zero", "above-one", "pace", "dlc", "no-ids", "29-bit"],
)
def test_plan_rejects_bad_values(kwargs: dict[str, object], message: str) -> None:
    base: dict[str, object] = {"load": 0.5, "bitrate": 500_000, "below": (1,), "above": (2,)}
    base.update(kwargs)
    with pytest.raises(ValueError) as e:
        LoadPlan(**base)  # type: ignore[arg-type]
    assert str(e.value) == message


# ------------------------------------------------------------------ command line


def run_cli(argv: list[str]) -> int:
    from steer_sil.harness.cli.main import main

    return main(argv)


def test_cli_generates_on_a_bus_and_prints_the_achieved_load(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with open_bus("virtual:busgen-cli") as rx:
        assert run_cli(["busload", "--generate", "20", "--bus", "virtual:busgen-cli",
                        "--dbc", "tractor", "--duration", "0.2", "--seed", "3"]) == 0
        got = []
        while (m := rx.recv(0.0)) is not None:
            got.append(m)
    out = capsys.readouterr().out
    assert out.startswith("generated ") and "of 250000 bit/s (target 20.00 %" in out
    assert "seed 3" in out and "end: duration reached" in out
    tractor = {int(m.frame_id) for m in load_database("tractor").messages}
    assert len(got) > 10 and not {m.arbitration_id for m in got} & tractor
    assert {m.arbitration_id < 0x100 for m in got} == {True, False}  # both bands


@pytest.mark.parametrize(
    ("argv", "error"),
    [
        (["--generate", "0"], "error: expected --generate PCT in (0, 100], got 0.0"),
        (["--generate", "120"], "error: expected --generate PCT in (0, 100], got 120.0"),
        (["--generate", "10", "--duration", "-1"], "error: expected --duration S > 0, got -1.0"),
        (["--generate", "10", "--pace", "0"], "error: expected --pace R > 0, got 0.0"),
        (["--generate", "10", "--dlc", "3-9"],
         "error: --dlc expects 0 <= MIN <= MAX <= 8, got '3-9'"),
        (["--generate", "10", "--dlc", "x"], "error: --dlc expects MIN-MAX bytes, e.g. 0-8, "
         "got 'x'"),
        (["--generate", "10", "--dbc", "nope"], "error: no CAN matrix"),
    ],
    ids=["zero", "above-100", "duration", "pace", "dlc-range", "dlc-text", "dbc"],
)
def test_cli_usage_errors(argv: list[str], error: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli(["busload", *argv, "--bus", "virtual:busgen-err"]) == 2
    assert capsys.readouterr().err.startswith(error)


def test_cli_report_still_works_with_the_dbc_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = argparse.ArgumentParser(prog="steer-sil")
    busload_cmd.add_subparser(parser.add_subparsers())
    args = parser.parse_args(["busload", "--dbc", "tractor"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "WAS_Angle" in out and " % of 250000 bit/s" in out  # the tractor matrix


def test_doctests() -> None:
    import doctest

    import steer_sil.harness.can.busgen

    assert doctest.testmod(steer_sil.harness.can.busgen).failed == 0

"""Stress on the run's bus (issue 11 item 4): background load, a second sender of a plant id.

Both run ``eps-standstill-sine`` (shortened) in realtime on a fixed udp_multicast
port with a separate process on the same bus:

* ``steer-sil busload --generate 50``: 50 % of the DBC's 1 Mbit/s in random frames
  above and below the system's ids. The run's frame timing (its own ``[timing]``
  limits: cycle-time rule, timeouts, jitter, E2E counters and CRCs, the sensor ->
  command latency) must hold; the bus load limit must be broken (38 % of the run's
  own realtime frames + 50 % is more than the 70 % a real bus may carry, and the
  analyser must see it, on the whole bus: ``bus.log`` and ``foreign.log``). The
  background is no frame of the run (ids no node of it sends): it is in
  ``foreign.log``, not in ``bus.log``, and fails ``foreign_frames``.
* a cloned torque sensor: a process sending ``TAS_Torque`` with its own alive
  counters (valid CRCs) at 1.1 times the cycle rate. The ECU must raise its
  counter DTCs (``metrics.dtc_ever``) and ``steer-sil timing`` must report the
  counter gaps/repeats and early gaps of TAS_Torque. In realtime a frame of the
  run's own id cannot be told from the run's by the recorder (no segments): it is
  in ``bus.log`` and ``foreign_frames`` stays 0; the ECU and the timing tell it.

The pace is the one this host keeps right now (:mod:`steer_sil.harness.timing.pacing`,
the trivial sender and the plant alone on the same bus, as in the vcan VM),
lowered to where plant and ECU do their work per tick within 40 % of their period
with the background on (``tests/pace.py``); where no pace down to its floor is
kept, the test is skipped with the figures. The product's timing criteria are
judged at that pace, never loosened. The figures are printed (``STRESS ...``).

A host can stall every process at once (a virtual machine's vCPUs taken away by
its hypervisor: here several times a minute, for 1-36 ms, seen by a bare
``SCHED_FIFO`` loop on each core). No sender keeps a cycle through that, so the
background-load test runs a *witness* on each CPU during the run: a
``SCHED_FIFO`` process (priority above the nodes') that only sleeps to 1 ms
deadlines and records every wake-up later than 0.5 ms. A broken gap of the run's
frames counts as the host's only where a witness stall overlaps it; every other
broken gap fails the test.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import signal
import subprocess
import sys
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from helpers import free_udp_port
from hoststall import Witnesses
from pace import LADDER, realtime_pace

from steer_sil.harness import systems
from steer_sil.harness.nodes.node import Mode
from steer_sil.harness.run.launcher import run_scenario
from steer_sil.harness.scenario.model import load_scenario
from steer_sil.harness.timing.pacing import choose_pace, measure_baseline, measure_plant
from steer_sil.harness.transport import open_bus
from steer_sil.harness.transport.udp_multicast import DEFAULT_UDP_GROUP

pytestmark = [pytest.mark.multiprocess, pytest.mark.realtime]

SCENARIO = "eps-standstill-sine"
HOST_LADDER = (1.0, 0.5, 0.2, 0.1)
DURATION_S = 3.0
BASELINE_S = 2.0
#: The host baselines must keep their gaps within half the rule's margin (1.25 / 0.75
#: instead of 1.5 / 0.5): they are one sender for two seconds, the run is three
#: processes and a second sender for several times as long on a machine others share.
MARGIN = {"upper_factor": 1.25, "lower_factor": 0.75}

def _broken_gaps(run: Path, timing: dict[str, Any]) -> list[tuple[str, float, float]]:
    """Every gap of the run's own periodic frames outside the rule: (name, start, end)."""
    limits = {int(f["frame_id"]): (f["name"], f["lower_limit_ms"], f["upper_limit_ms"])
              for f in timing["frames"] if f["known"] and f["upper_limit_ms"] is not None}
    stamps: dict[int, list[float]] = defaultdict(list)
    with (run / "bus.log").open(encoding="ascii") as fh:
        for line in fh:
            parts = line.split()
            fid = int(parts[2].split("#", 1)[0], 16)
            if fid in limits:
                stamps[fid].append(float(parts[0].strip("()")))
    out = []
    for fid, ts in stamps.items():
        name, lo, hi = limits[fid]
        for a, b in itertools.pairwise(ts):
            gap_ms = (b - a) * 1e3
            if gap_ms > hi + 1e-3 or (lo is not None and gap_ms < lo - 1e-3):
                out.append((name, a, b))
    return out


def _host_stall_near(stalls: list[tuple[float, float]], a: float, b: float,
                     slack_s: float) -> bool:
    """A witness stall overlapping [a - slack, b] (an early gap follows a late one)."""
    return any(s0 < b and s1 > a - slack_s for s0, s1 in stalls)


CLONE = """\
import signal, sys, time
from steer_sil.harness import systems
from steer_sil.harness.systems.eps.frames import TasTorque
from steer_sil.harness.transport import open_bus

codec = systems.codec_for(systems.get("eps"))
modulus = codec.counter_modulus("TAS_Torque")
period = float(sys.argv[2])
stop = []
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
with open_bus(sys.argv[1]) as bus:
    print("READY", flush=True)
    t0 = time.perf_counter()
    k = 0
    while not stop:  # its own counters, valid CRCs, an absolute schedule
        bus.send(codec.encode(TasTorque(hand_torque_Nm=0.5), counter=k % modulus))
        k += 1
        wait = t0 + k * period - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
print("sent", k, flush=True)
"""


def _host_pace(bus: str) -> tuple[float, str]:
    """The largest pace of :data:`HOST_LADDER` this host keeps now, and the figures."""
    found: list[str] = []

    def both(pace: float) -> Any:
        t = measure_baseline(tx, rx, 1000.0 * pace, BASELINE_S, rt_priority=50, **MARGIN)
        found.append(f"{pace:g}: sender {t.violation_pct:.2f} % (max gap "
                     f"{1e3 * (t.max_gap_s or 0):.2f} ms)")
        if not t.kept:
            return t
        p = measure_plant(tx, rx, SCENARIO, pace, BASELINE_S, rt_priority=50, **MARGIN)
        found[-1] += f", plant {p.violation_pct:.2f} % {p.overruns} overruns"
        return p

    with open_bus(bus) as tx, open_bus(bus) as rx:
        choice = choose_pace(both, 1000.0, HOST_LADDER)
    if choice.pace is None:  # the host, measured now, cannot carry the test at any pace
        pytest.skip(f"this host keeps none of the paces {HOST_LADDER} now: {'; '.join(found)}")
    return choice.pace, "; ".join(found)


def _steer_sil(*args: str) -> list[str]:
    return [sys.executable, "-m", "steer_sil.harness.cli", *args]


def _stop(proc: subprocess.Popen[str]) -> tuple[int, str]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out


@contextlib.contextmanager
def _clone(bus: str, pace: float) -> Iterator[dict[str, Any]]:
    """A second TAS_Torque sender at 1.1 times the cycle rate at ``pace`` while inside
    (the dict holds its exit status ``rc`` and output ``out`` after the block)."""
    clone = subprocess.Popen(
        [sys.executable, "-c", CLONE, bus, repr(1e-3 / pace / 1.1)],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
    result: dict[str, Any] = {}
    try:
        assert clone.stdout is not None
        assert clone.stdout.readline().strip() == "READY"
        yield result
    finally:
        result["rc"], result["out"] = _stop(clone)


def _run(bus: str, pace: float, out: Path) -> dict[str, Any]:
    scen = load_scenario(SCENARIO).with_values({"duration_s": DURATION_S})
    return run_scenario(scen, bus=bus, mode=Mode.REALTIME, pace=pace, out_dir=out,
                        report=False).summary


@contextlib.contextmanager
def _generator(bus: str, pace: float) -> Iterator[dict[str, Any]]:
    """``steer-sil busload --generate 50`` at ``pace`` on ``bus`` while inside.

    Yields a dict that holds the generator's exit status (``rc``) and its output
    (``out``) after the block.
    """
    gen = subprocess.Popen(
        _steer_sil("busload", "--generate", "50", "--bus", bus, "--dbc", "eps", "--pace",
                   repr(pace), "--seed", "11"),
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    result: dict[str, Any] = {}
    try:
        assert gen.stderr is not None
        started = gen.stderr.readline()  # "generating ..." once its bus is open
        assert started.startswith("generating 50 % of 1000000 bit/s"), started
        yield result
    finally:
        result["rc"], result["out"] = _stop(gen)
        if gen.stderr is not None:
            gen.stderr.close()


def _pace_under(bus: str, background: Any, key: str) -> tuple[float, str]:
    """The pace of the host baselines, lowered to where plant and ECU carry the run's work
    with the background on (tests/pace.py); skips when no pace down to the floor is kept."""
    pace, baseline = _host_pace(bus)
    fit = realtime_pace("eps", bus, background=background, background_key=key, start=pace)
    return min(pace, fit.require()), f"{baseline}; {fit.describe()}"


def test_eps_frame_timing_holds_under_50_percent_background_load(
    tmp_path: Path, figures: Any
) -> None:
    bus = f"udp_multicast:{DEFAULT_UDP_GROUP}:{free_udp_port()}"
    pace, baseline = _pace_under(bus, _generator, "busload 50 %")
    # A rung of margin: the generator's own process competes for the CPUs with plant, ECU,
    # recorder and witnesses (the recorder stamps frames when it reads them), and at the
    # baselines' pace a CI run broke one gap of 2 ms by 1.4 ms with no host stall seen.
    pace = next((p for p in LADDER if p < pace), pace)
    with _generator(bus, pace) as gen:
        with Witnesses() as witnesses:
            s = _run(bus, pace, tmp_path / "run")
        stalls = witnesses.stalls
    rc, gen_out = gen["rc"], gen["out"]
    bt = s["bus_timing"]
    failed = {(f["subject"], f["quantity"]): f for f in bt["failed"]}
    load = failed.get(("bus", "load_max"))
    lat = bt["latency"][0]
    per = bt["frames"]
    timing = json.loads((tmp_path / "run" / "timing.json").read_text())
    crit = {c["name"]: c for c in s["criteria"]}
    rec = s["nodes"]["recorder"]
    figures(
        "STRESS",
        f"background 50 %: pace {pace:g} ({baseline}); generator: {gen_out.strip()}; "
        f"foreign frames {rec['foreign_frames']} {rec['foreign_by_kind']}",
        f"background 50 %: run {s['reason']}; bus load max {bt['bus_load']['max']:.3f} "
        f"(limit {bt['bus_load']['limit']:.3f}); violations "
        + ", ".join(f"{n} {v['violations']}" for n, v in per.items())
        + f"; jitter p99 TAS_Torque {per['TAS_Torque']['jitter_p99_ms']:.3f} ms; latency p99 "
        f"{lat['p99_ms']:.3f} ms (limit {lat['p99_limit_ms']:.3f} ms); overruns "
        f"{crit['overruns']['value']}; unknown ids in the log {len(timing['unknown_ids'])}",
    )
    assert rc == 0 and gen_out.startswith("generated "), gen_out
    # the background is on the bus, in ids the DBC does not have, and the analyser sees
    # the overload; it collides with nothing (no E2E error, every frame where it belongs)
    assert len(timing["unknown_ids"]) > 500
    assert load is not None and load["value"] > load["limit"], bt["bus_load"]
    assert crit["e2e_errors"]["passed"] and crit["recorder_complete"]["passed"]
    # the background is no frame of the run: logged apart, counted, and it fails the run
    assert set(rec["foreign_by_kind"]) == {"not_sent_here"}, rec["foreign_by_kind"]
    assert rec["foreign_frames"] > 500 and not crit["foreign_frames"]["passed"]
    codec = systems.codec_for(systems.get("eps"))
    dbc_ids = {codec.frame_id(n) for n in codec.message_names}
    with (tmp_path / "run" / "bus.log").open(encoding="ascii") as fh:
        in_log = {int(line.split()[2].split("#", 1)[0], 16) for line in fh}
    assert in_log <= dbc_ids, sorted(in_log - dbc_ids)[:5]
    # the run's own frame timing holds at its pace, except where the host stalled: seen
    # by the witnesses, or by a node itself (its own absences: not scheduled, though its
    # work was done and its sleep over; clock.OwnStalls)
    broken = _broken_gaps(tmp_path / "run", timing)
    slack = 3e-3 / pace  # a few cycles: the gap after a stall's catch-up
    absent = [(float(a), float(b)) for node in ("plant", "ecu")
              for a, b in (s["nodes"].get(node, {}).get("own_stalls") or {}).get("spans", [])]
    ours = [g for g in broken if not _host_stall_near(stalls + absent, g[1], g[2], slack)]
    host = len(broken) - len(ours)
    figures("STRESS", f"background 50 %: {len(broken)} broken gaps of the run's frames, {host} "
          f"during a host stall ({len(stalls)} witness stalls, longest "
          f"{max((b - a for a, b in stalls), default=0.0) * 1e3:.2f} ms; {len(absent)} "
          f"absences of the nodes themselves, longest "
          f"{max((b - a for a, b in absent), default=0.0) * 1e3:.2f} ms)")
    assert not ours, f"frame timing broken under background load, no host stall: {ours[:5]}"
    others = {k: v for k, v in failed.items() if k != ("bus", "load_max")
              and not (host and k[1] in ("violations", "timeouts"))}
    assert not others, f"frame timing broken under background load: {others}"


def test_a_cloned_torque_sensor_is_detected_by_the_ecu_and_by_timing(
    tmp_path: Path, figures: Any
) -> None:
    bus = f"udp_multicast:{DEFAULT_UDP_GROUP}:{free_udp_port()}"
    pace, baseline = _pace_under(bus, _clone, "cloned TAS_Torque")
    with _clone(bus, pace) as clone:
        s = _run(bus, pace, tmp_path / "run")
    rc, clone_out = clone["rc"], clone["out"]
    out = tmp_path / "timing"
    t = subprocess.run(
        _steer_sil("timing", str(tmp_path / "run" / "bus.log"), "--scenario", SCENARIO,
                   "--pace", repr(pace), "--window", str(tmp_path / "run"), "--out", str(out)),
        capture_output=True, text=True, timeout=300, check=False)
    timing = json.loads((out / "timing.json").read_text())
    tas = next(f for f in timing["frames"] if f["name"] == "TAS_Torque")
    rotor = next(f for f in timing["frames"] if f["name"] == "INV_Rotor")
    dtcs = s["metrics"]["dtc_ever"]
    plant_sent = s["nodes"]["plant"]["frames_sent_by_message"]["TAS_Torque"]
    figures(
        "STRESS",
        f"cloned TAS_Torque: pace {pace:g} ({baseline}); clone {clone_out.strip()}",
        f"cloned TAS_Torque: ECU DTCs ever {dtcs}; timing exit {t.returncode}: TAS_Torque "
        f"{tas['count']} frames (plant sent {plant_sent}), counter gaps "
        f"{tas['e2e']['counter_gaps']}, repeats {tas['e2e']['counter_repeats']}, early gaps "
        f"{tas['violations']['early']}, late {tas['violations']['late']}; run {s['reason']}",
    )
    assert rc == 0 and clone_out.startswith("sent ")
    # the recorder cannot tell a realtime frame of the run's own id from the run's
    crit = {c["name"]: c for c in s["criteria"]}
    assert crit["foreign_frames"]["value"] == 0, crit["foreign_frames"]
    # the ECU: counter supervision of TAS_Torque
    assert {"TAS_COUNTER", "TAS_REPEATED"} & set(dtcs), dtcs
    # the timing analyser on the log: two senders of one id
    assert t.returncode == 1
    assert tas["count"] > plant_sent
    assert tas["e2e"]["counter_gaps"] + tas["e2e"]["counter_repeats"] > 10
    assert tas["violations"]["early"] > 10
    failed = {(c["subject"], c["quantity"]) for c in timing["limits"] if c["status"] == "FAIL"}
    assert ("TAS_Torque (0x0A0)", "violations") in failed
    assert {("TAS_Torque (0x0A0)", "counter_gaps"), ("TAS_Torque (0x0A0)", "counter_repeats")} \
        & failed
    # anti test: the sensor frames nobody cloned keep their counters
    assert rotor["e2e"]["counter_gaps"] == rotor["e2e"]["counter_repeats"] == 0

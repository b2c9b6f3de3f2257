"""UDS on ISO-TP: the ECU's diagnostic endpoint on a python-can bus, and during a run.

The tester is udsoncan's ``Client`` on can-isotp's ``CanStack`` (its own transport,
its own threads) on python-can's in-process ``virtual`` bus: the same libraries a
user's tester takes. The endpoint alone is driven by a loop that blocks on the bus
(no sleeps); the run is ``steer_sil.run`` on a virtual channel with the ECU node in
a thread, as ``steer-sil run --bus virtual`` runs it.
"""

from __future__ import annotations

import itertools
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import isotp
import pytest
import udsoncan
from helpers import bundled_codec, free_udp_port
from test_uds_server import _config
from udsoncan.client import Client
from udsoncan.connections import PythonIsoTpConnection
from udsoncan.exceptions import TimeoutException

import steer_sil
from steer_sil.ecu.diagnostics import Dtc
from steer_sil.ecu.dtc import EPS_DTCS, DtcStore, dtc_number
from steer_sil.ecu.uds import EPS_CALIBRATION, EPS_LIVE, P2_S, S3_S, EcuIdentity, UdsServer
from steer_sil.harness.can.diag import DiagIds
from steer_sil.harness.can.sil import SilTick
from steer_sil.harness.diag.endpoint import PADDING, DiagEndpoint
from steer_sil.harness.scenario import bundled

IDS = DiagIds(physical=0x7A0, functional=0x7DF, response=0x7A8)
TAS_CRC = dtc_number("C0545-83")


def _tester(bus: can.BusABC, txid: int = 0x7A0, p2_s: float = 1.0) -> Client:
    address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=txid, rxid=0x7A8)
    stack = isotp.CanStack(bus, address=address, params={"tx_padding": PADDING,
                                                        "blocking_send": False})
    config: dict[str, Any] = _config()
    config["p2_timeout"] = p2_s
    config["request_timeout"] = 5 * p2_s
    return Client(PythonIsoTpConnection(stack), config=config)


class _EndpointThread:
    """An endpoint served by a thread that blocks on its bus (the ECU node's part)."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.server = UdsServer(EcuIdentity("SSIL-EPS-0001", "0.2.0", "SN000042", "eps", 1),
                                DtcStore(EPS_DTCS), EPS_LIVE, EPS_CALIBRATION)
        self.server.power_up(0.0)
        self.endpoint = DiagEndpoint(self.server, IDS, self.bus.send)
        self.sent: list[can.Message] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, name="endpoint")

    def _loop(self) -> None:
        while not self.stop.is_set():
            msg = self.bus.recv(0.01 if not self.endpoint.busy else 1e-3)
            if msg is not None and self.endpoint.feed(msg):
                pass
            self.endpoint.service(0.0)

    def __enter__(self) -> _EndpointThread:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5.0)
        self.bus.shutdown()


@pytest.fixture
def channel() -> str:
    return f"uds-{uuid.uuid4().hex[:8]}"


def test_multi_frame_requests_and_responses_on_isotp(channel: str) -> None:
    bus = can.Bus(interface="virtual", channel=channel)
    spy = can.Bus(interface="virtual", channel=channel)
    try:
        with _EndpointThread(channel) as ep:
            ep.server.cycle(0.0, int(Dtc.TAS_CRC | Dtc.ROTOR_TIMEOUT), {"hand_torque_Nm": 1.0})
            with _tester(bus) as client:
                supported = client.get_supported_dtc()  # 3 + 25 · 4 bytes: multi-frame
                assert supported is not None
                assert len(supported.service_data.dtcs) == len(EPS_DTCS.entries)
                # a request of 11 bytes: multi-frame towards the ECU
                r = client.read_data_by_identifier([0xF187, 0xF189, 0xF18C, 0xF1A0, 0xF1A1])
                assert r is not None and r.service_data.values[0xF187] == "SSIL-EPS-0001"
                confirmed = client.get_dtc_by_status_mask(0x08)
                assert confirmed is not None
                assert {d.id for d in confirmed.service_data.dtcs} == {
                    TAS_CRC, dtc_number("C0476-87")}
        frames = []
        while (m := spy.recv(0)) is not None:
            frames.append(m)
        responses = [m for m in frames if m.arbitration_id == 0x7A8]
        assert responses and all(len(m.data) == 8 for m in responses)  # padded
        assert {m.arbitration_id for m in frames} <= {0x7A0, 0x7A8}
    finally:
        bus.shutdown()
        spy.shutdown()


def test_functional_requests_are_answered_on_the_response_id(channel: str) -> None:
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        with _EndpointThread(channel), _tester(bus, txid=0x7DF, p2_s=0.2) as client:
            r = client.tester_present()
            assert r is not None and r.positive
            client.conn.send(b"\x22\x12\x34")  # functional: an NRC 0x31 is not sent
            with pytest.raises(TimeoutException):
                client.conn.wait_frame(timeout=0.2, exception=True)
    finally:
        bus.shutdown()


def _scenario(tmp_path: Path) -> Path:
    text = (Path(bundled.__file__).parent / "eps-standstill-sine.toml").read_text()
    path = tmp_path / "uds-crc.toml"
    path.write_text(text + '\n[[faults]]\nkind = "crc"\ntarget = "TAS_Torque"\n'
                    'start_s = 0.5\nend_s = 0.55\n', encoding="utf-8")
    return path


@pytest.fixture
def tester_bus(channel: str) -> Iterator[can.BusABC]:
    bus = can.Bus(interface="virtual", channel=channel)
    yield bus
    bus.shutdown()


def test_a_tester_reads_and_clears_dtcs_while_a_lockstep_run_goes(
        tmp_path: Path, channel: str, tester_bus: can.BusABC) -> None:
    seen: dict[str, Any] = {}

    def tester() -> None:
        with _tester(tester_bus, p2_s=0.5) as client:
            for _ in range(200):  # until the ECU node is up (a request before is lost)
                try:
                    client.tester_present()
                    break
                except TimeoutException:
                    continue
            ident = client.read_data_by_identifier(0xF1A0)
            assert ident is not None
            seen["calibration_id"] = ident.service_data.values[0xF1A0].strip()
            for _ in range(100_000):  # until the fault of 0.5 s is confirmed
                r = client.get_dtc_by_status_mask(0x08)
                assert r is not None
                if any(d.id == TAS_CRC for d in r.service_data.dtcs):
                    break
            snap = client.get_dtc_snapshot_by_dtc_number(TAS_CRC, 0x01)
            assert snap is not None
            seen["snapshot_time_ms"] = next(s.data for s in snap.service_data.dtcs[0].snapshots
                                            if s.did == 0xDD00)
            for _ in range(100_000):  # until the condition is gone (recovered frames)
                r = client.get_dtc_by_status_mask(0x01)
                assert r is not None
                if not any(d.id == TAS_CRC for d in r.service_data.dtcs):
                    break
            client.clear_dtc(0xFFFFFF)
            after = client.get_dtc_by_status_mask(0x08)
            assert after is not None
            seen["confirmed_after_clear"] = [d.id for d in after.service_data.dtcs]
            seen["done"] = True

    errors: list[BaseException] = []

    def guarded() -> None:
        try:
            tester()
        except BaseException as e:  # reported by the test
            errors.append(e)

    thread = threading.Thread(target=guarded, name="tester")
    thread.start()
    try:
        result = steer_sil.run(_scenario(tmp_path), bus=f"virtual:{channel}",
                               out_dir=tmp_path / "run", duration_s=10.0)
    finally:
        thread.join(60.0)
    assert not thread.is_alive() and not errors, errors
    assert seen.get("done"), seen
    assert seen["calibration_id"] == "eps"
    assert 500 <= seen["snapshot_time_ms"] <= 600  # the fault's window, ECU time
    assert seen["confirmed_after_clear"] == []
    criteria = {c["name"]: c for c in result.summary["criteria"]}
    assert criteria["recorder_complete"]["passed"], criteria["recorder_complete"]
    assert criteria["foreign_frames"]["passed"], criteria["foreign_frames"]
    assert criteria["completed"]["passed"]
    ecu = result.summary["nodes"]["ecu"]
    assert ecu["diag"]["requests"] >= 5 and ecu["diag"]["resets"] == 0
    log = (tmp_path / "run" / "bus.log").read_text()
    assert " 7A0#" in log and " 7A8#" in log


def _in_thread(work: Any) -> tuple[threading.Thread, list[BaseException]]:
    errors: list[BaseException] = []

    def guarded() -> None:
        try:
            work()
        except BaseException as e:  # reported by the test
            errors.append(e)

    thread = threading.Thread(target=guarded, name="tester")
    thread.start()
    return thread, errors


def _wait_for_ecu(client: Client) -> None:
    for _ in range(200):  # a request before the ECU node is up is lost
        try:
            client.tester_present()
            return
        except TimeoutException:
            continue
    raise AssertionError("the ECU never answered")


def _tractor_tester(bus: can.BusABC) -> Client:
    address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=0x7A1, rxid=0x7A9)
    stack = isotp.CanStack(bus, address=address, params={"tx_padding": PADDING})
    config: dict[str, Any] = _config()
    config["data_identifiers"] = {**config["data_identifiers"], 0xFD10: _config_raw("H"),
                                  0xDD04: _config_raw("h"), 0xF187: udsoncan.AsciiCodec(12)}
    config["p2_timeout"] = 0.5
    return Client(PythonIsoTpConnection(stack), config=config)


def _config_raw(fmt: str) -> Any:
    from test_uds_server import _Raw  # the test module's one-integer DID codec

    return _Raw(fmt)


def test_the_tractor_ecu_writes_calibration_runs_a_routine_and_resets_in_lockstep(
        tmp_path: Path, channel: str, tester_bus: can.BusABC) -> None:
    seen: dict[str, Any] = {}

    def work() -> None:
        with _tractor_tester(tester_bus) as client:
            _wait_for_ecu(client)
            ident = client.read_data_by_identifier([0xF187, 0xF1A0])
            assert ident is not None
            seen["part"] = ident.service_data.values[0xF187]
            client.change_session(3)
            client.unlock_security_access(1)
            client.write_data_by_identifier(0xFD10, 150)  # 1.5 s
            r = client.start_routine(0x0200)  # 0.3 s of simulated time: 0x78 first
            seen["routine"] = r is not None and r.positive
            reset = client.ecu_reset(1)
            seen["reset"] = reset is not None and reset.positive
            _wait_for_ecu(client)  # silent while the software restarts
            after = client.read_data_by_identifier([0xF186, 0xFD10])
            assert after is not None
            seen["session_after_reset"] = after.service_data.values[0xF186]
            seen["stuck_after_reset"] = after.service_data.values[0xFD10]
            seen["done"] = True

    thread, errors = _in_thread(work)
    try:
        result = steer_sil.run("tractor-step-left-4v", bus=f"virtual:{channel}",
                               out_dir=tmp_path / "run", duration_s=20.0)
    finally:
        thread.join(60.0)
    assert not thread.is_alive() and not errors, errors
    assert seen.get("done"), seen
    assert seen["part"] == "SSIL-TRACTOR" and seen["routine"] and seen["reset"]
    assert seen["session_after_reset"] == 1  # a reset returns to the default session
    assert seen["stuck_after_reset"] == 150  # the written value survives the reset
    ecu = result.summary["nodes"]["ecu"]
    assert ecu["diag"]["resets"] == 1
    criteria = {c["name"]: c for c in result.summary["criteria"]}
    for name in ("recorder_complete", "foreign_frames", "completed", "ecu_alive"):
        assert criteria[name]["passed"], criteria[name]
    # the command stream stopped for the restart (0.25 s) and came back
    stamps = [float(line.split()[0].strip("()")) for line in
              (tmp_path / "run" / "bus.log").read_text().splitlines() if " 100#" in line]
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert max(gaps) >= 0.25 - 1e-6 and stamps[-1] > stamps[gaps.index(max(gaps)) + 1] - 1e-9


@pytest.mark.realtime
def test_realtime_responses_come_within_p2(tmp_path: Path, channel: str,
                                           tester_bus: can.BusABC) -> None:
    times: list[float] = []

    def work() -> None:
        with _tester(tester_bus, p2_s=0.5) as client:
            _wait_for_ecu(client)
            for i in range(200):
                t0 = time.perf_counter()
                if i % 2:
                    client.get_supported_dtc()  # a multi-frame response
                else:
                    client.read_data_by_identifier(0xDD02)
                times.append(time.perf_counter() - t0)

    thread, errors = _in_thread(work)
    try:
        steer_sil.run("eps-standstill-sine", bus=f"virtual:{channel}", mode="realtime",
                      out_dir=tmp_path / "run", duration_s=8.0)
    finally:
        thread.join(60.0)
    assert not thread.is_alive() and not errors, errors
    times.sort()
    p99 = times[int(0.99 * (len(times) - 1))]
    print(f"UDS round trip on the virtual bus, realtime ECU: median "
          f"{1e3 * times[len(times) // 2]:.2f} ms, p99 {1e3 * p99:.2f} ms (P2 {P2_S * 1e3:g} ms)")
    assert len(times) == 200 and p99 < P2_S


@pytest.mark.multiprocess
def test_a_tester_reads_dtcs_of_an_ecu_process_on_udp_multicast(tmp_path: Path) -> None:
    port = free_udp_port()
    group = "239.74.163.20"
    bus = can.Bus(interface="udp_multicast", channel=group, port=port, hop_limit=0)
    seen: dict[str, Any] = {}

    def work() -> None:
        with _tester(bus, p2_s=0.5) as client:
            _wait_for_ecu(client)
            for _ in range(100_000):  # until the CRC fault of 0.5 s is confirmed
                r = client.get_dtc_by_status_mask(0x08)
                assert r is not None
                if any(d.id == TAS_CRC for d in r.service_data.dtcs):
                    break
            seen["confirmed"] = True

    thread, errors = _in_thread(work)
    try:
        result = steer_sil.run(_scenario(tmp_path), bus=f"udp_multicast:{group}:{port}",
                               out_dir=tmp_path / "run", duration_s=10.0)
    finally:
        thread.join(60.0)
        bus.shutdown()
    assert not thread.is_alive() and not errors, errors
    assert seen.get("confirmed")
    criteria = {c["name"]: c for c in result.summary["criteria"]}
    for name in ("recorder_complete", "foreign_frames", "completed", "ecu_alive"):
        assert criteria[name]["passed"], criteria[name]
    assert result.summary["nodes"]["ecu"]["diag"]["requests"] >= 2


def test_communication_control_stops_the_commands_until_s3_ends_the_session(
        tmp_path: Path, channel: str, tester_bus: can.BusABC) -> None:
    spy = can.Bus(interface="virtual", channel=channel)
    codec = bundled_codec("eps")
    tick_id = codec.frame_id("SIL_Tick")
    seen: dict[str, Any] = {}

    def sim_time() -> float:
        """The newest SIL_Tick's time on the bus (the tester listens, sends nothing)."""
        newest: float | None = None
        while True:
            msg = spy.recv(0.0 if newest is not None else 1.0)
            if msg is None:
                if newest is None:
                    raise AssertionError("no SIL_Tick: the run ended")
                return newest
            if msg.arbitration_id == tick_id:
                frame = codec.decode(msg).frame
                assert isinstance(frame, SilTick)
                newest = float(frame.tick) * 1e-3

    def work() -> None:
        with _tester(tester_bus, p2_s=0.5) as client:
            _wait_for_ecu(client)  # (the ECU node answers before the run's first tick)
            while sim_time() < 0.5:  # the run goes
                pass
            client.change_session(3)
            client.communication_control(3, 1)  # disable rx and tx, normal messages
            t0 = sim_time()
            seen["t_disabled"] = t0
            while sim_time() < t0 + S3_S + 0.5:  # silent for longer than S3
                pass
            r = client.read_data_by_identifier(0xF186)
            assert r is not None
            seen["session"] = r.service_data.values[0xF186]

    thread, errors = _in_thread(work)
    try:
        steer_sil.run("eps-standstill-sine", bus=f"virtual:{channel}",
                      out_dir=tmp_path / "run", duration_s=12.0)
    finally:
        thread.join(60.0)
        spy.shutdown()
    assert not thread.is_alive() and not errors, errors
    assert seen["session"] == 1  # S3 ended the extended session
    stamps = [float(line.split()[0].strip("()")) for line in
              (tmp_path / "run" / "bus.log").read_text().splitlines() if " 090#" in line]
    gap = max(itertools.pairwise(stamps), key=lambda ab: ab[1] - ab[0])
    # no command from the disabling until S3 (5 s without a request) ended the session
    assert S3_S - 0.01 <= gap[1] - gap[0] <= S3_S + 0.5, (gap, seen)
    assert gap[0] <= seen["t_disabled"] + 0.01 and stamps[-1] > gap[1]

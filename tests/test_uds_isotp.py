"""UDS on ISO-TP: the ECU's diagnostic endpoint on a python-can bus, and during a run.

The tester is udsoncan's ``Client`` on can-isotp's ``CanStack`` (its own transport,
its own threads) on python-can's in-process ``virtual`` bus: the same libraries a
user's tester takes. The endpoint alone is driven by a loop that blocks on the bus
(no sleeps); the run is ``steer_sil.run`` on a virtual channel with the ECU node in
a thread, as ``steer-sil run --bus virtual`` runs it.
"""

from __future__ import annotations

import threading
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import isotp
import pytest
from test_uds_server import _config
from udsoncan.client import Client
from udsoncan.connections import PythonIsoTpConnection
from udsoncan.exceptions import TimeoutException

import steer_sil
from steer_sil.ecu.diagnostics import Dtc
from steer_sil.ecu.dtc import EPS_DTCS, DtcStore, dtc_number
from steer_sil.ecu.uds import EPS_CALIBRATION, EPS_LIVE, EcuIdentity, UdsServer
from steer_sil.harness.can.diag import DiagIds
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
    assert not errors, errors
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

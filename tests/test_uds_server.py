"""The UDS service logic (steer_sil.ecu.uds) through a udsoncan client.

Every service, sub-function and negative response of the server, with udsoncan's
``Client`` on a connection straight to the server (``ServerConnection``: simulated
time, no bus, no waiting on a clock). Malformed requests, which the client would
not build, go as raw ``Request`` payloads.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

import pytest
import udsoncan
from udsoncan import DidCodec, Request, services
from udsoncan.client import Client
from udsoncan.exceptions import NegativeResponseException

from steer_sil.ecu.diagnostics import Dtc
from steer_sil.ecu.dtc import EPS_DTCS, EPS_SNAPSHOT, DtcStore, dtc_number
from steer_sil.ecu.uds import (
    EPS_CALIBRATION,
    EPS_LIVE,
    LOCKOUT_S,
    S3_S,
    EcuIdentity,
    UdsServer,
    security_key,
)
from steer_sil.harness.diag.loopback import ServerConnection

IDENT = EcuIdentity("SSIL-EPS-0001", "0.2.0", "SN000042", "eps", 0xDEADBEEF)
TAS_CRC = dtc_number("C0545-83")
TAS_TIMEOUT = dtc_number("C0545-87")


def _algo(level: int, seed: bytes, params: object) -> bytes:
    return security_key(int.from_bytes(seed, "big")).to_bytes(4, "big")


class _Raw(DidCodec):  # type: ignore[misc]
    """One big-endian integer (udsoncan's format codec gives a tuple)."""

    def __init__(self, fmt: str) -> None:
        self.fmt = ">" + fmt

    def encode(self, value: int) -> bytes:
        return struct.pack(self.fmt, value)

    def decode(self, data: bytes) -> int:
        return int(struct.unpack(self.fmt, data)[0])

    def __len__(self) -> int:
        return struct.calcsize(self.fmt)


def _config() -> dict[str, object]:
    dids: dict[int, object] = {0xF187: udsoncan.AsciiCodec(13), 0xF189: udsoncan.AsciiCodec(5),
                               0xF18C: udsoncan.AsciiCodec(8), 0xF1A0: udsoncan.AsciiCodec(16),
                               0xF1A1: _Raw("I"), 0xF186: _Raw("B")}
    for f in (*EPS_LIVE, *(c.field for c in EPS_CALIBRATION)):
        dids[f.did] = _Raw(f.fmt)
    return {"data_identifiers": dids, "security_algo": _algo, "extended_data_size": 1,
            "exception_on_negative_response": True}


class Bench:
    """A server, a udsoncan client on it, what the server applied."""

    def __init__(self) -> None:
        self.applied: list[tuple[str, float]] = []
        self.server = UdsServer(IDENT, DtcStore(EPS_DTCS), EPS_LIVE, EPS_CALIBRATION,
                                {"assist_enabled": 1.0},
                                apply=lambda n, v: self.applied.append((n, v)))
        self.server.power_up(0.0)
        self.conn = ServerConnection(self.server)
        self.client = Client(self.conn, config=_config())

    def raw(self, payload: bytes) -> bytes | None:
        """Send ``payload`` as it is; the response (None: none)."""
        self.conn.empty_rxqueue()
        self.conn.send(payload)
        try:
            return self.conn.wait_frame(timeout=0.1, exception=True)
        except udsoncan.exceptions.TimeoutException:
            return None

    def nrc(self, payload: bytes) -> int:
        r = self.raw(payload)
        assert r is not None and r[0] == 0x7F and r[1] == payload[0], r
        return r[2]

    def unlock(self) -> None:
        self.client.change_session(3)
        self.client.unlock_security_access(1)

    def cycle(self, word: int, **env: float) -> None:
        self.server.cycle(self.conn.t_s, word, env)


@pytest.fixture
def bench() -> Iterator[Bench]:
    b = Bench()
    with b.client:
        yield b


def _code(e: NegativeResponseException) -> int:
    return int(e.response.code)


# -- 0x10 DiagnosticSessionControl -------------------------------------------------------
def test_session_control_default_and_extended_report_p2_and_p2_star(bench: Bench) -> None:
    r = bench.client.change_session(3)
    assert r is not None and r.service_data.session_echo == 3
    assert r.service_data.p2_server_max == 0.05 and r.service_data.p2_star_server_max == 5.0
    assert bench.server.session == 3
    bench.client.change_session(1)
    assert bench.server.session == 1


def test_programming_session_is_refused(bench: Bench) -> None:
    with pytest.raises(NegativeResponseException) as e:
        bench.client.change_session(2)
    assert _code(e.value) == 0x7E  # not from the default session
    bench.client.change_session(3)
    with pytest.raises(NegativeResponseException) as e:
        bench.client.change_session(2)
    assert _code(e.value) == 0x22  # no boot loader


def test_session_control_nrcs_and_suppressed_response(bench: Bench) -> None:
    assert bench.nrc(b"\x10\x05") == 0x12
    assert bench.nrc(b"\x10") == 0x13
    assert bench.nrc(b"\x10\x03\x00") == 0x13
    assert bench.raw(b"\x10\x83") is None  # suppressPosRspMsgIndicationBit
    assert bench.server.session == 3


# -- 0x11 ECUReset ------------------------------------------------------------------------
def test_hard_reset_sets_the_flag_and_power_up_starts_a_new_cycle(bench: Bench) -> None:
    bench.client.change_session(3)
    r = bench.client.ecu_reset(1)
    assert r is not None and r.service_data.reset_type_echo == 1
    assert bench.server.reset_requested
    bench.server.power_up(bench.conn.t_s)
    assert not bench.server.reset_requested and bench.server.session == 1


def test_reset_nrcs(bench: Bench) -> None:
    assert bench.nrc(b"\x11\x03") == 0x12
    assert bench.nrc(b"\x11") == 0x13
    bench.cycle(0, vehicle_speed_kph=30.0)
    with pytest.raises(NegativeResponseException) as e:
        bench.client.ecu_reset(1)
    assert _code(e.value) == 0x22
    bench.cycle(0, vehicle_speed_kph=0.0)
    assert bench.raw(b"\x11\x81") is None and bench.server.reset_requested


# -- 0x14 ClearDiagnosticInformation, 0x19 ReadDTCInformation ------------------------------
def test_read_dtc_by_status_mask_count_and_supported(bench: Bench) -> None:
    bench.cycle(int(Dtc.TAS_CRC), time_s=0.5, hand_torque_Nm=1.5)
    r = bench.client.get_dtc_by_status_mask(0x08)
    assert r is not None
    assert [(d.id, d.status.get_byte_as_int()) for d in r.service_data.dtcs] == [(TAS_CRC, 0xAF)]
    assert r.service_data.status_availability.get_byte_as_int() == 0xFF
    n = bench.client.get_number_of_dtc_by_status_mask(0x01)
    assert n is not None and n.service_data.dtc_count == 1
    s = bench.client.get_supported_dtc()
    assert s is not None and len(s.service_data.dtcs) == len(EPS_DTCS.entries)
    assert {d.status.get_byte_as_int() for d in s.service_data.dtcs} == {0x00, 0xAF}  # tested


def test_snapshot_records_first_and_latest(bench: Bench) -> None:
    bench.cycle(int(Dtc.TAS_CRC), hand_torque_Nm=1.5, vehicle_speed_kph=12.0, ecu_state=2)
    bench.conn.t_s = 1.0
    bench.cycle(0)
    bench.cycle(int(Dtc.TAS_CRC), hand_torque_Nm=-2.25)
    r = bench.client.get_dtc_snapshot_by_dtc_number(TAS_CRC, 0xFF)
    assert r is not None
    (dtc,) = r.service_data.dtcs
    ids = [f.did for f in EPS_SNAPSHOT]
    assert [(s.record_number, s.did) for s in dtc.snapshots] == [(1, d) for d in ids] + [
        (2, d) for d in ids]
    one = bench.client.get_dtc_snapshot_by_dtc_number(TAS_CRC, 0x02)
    assert one is not None
    values = {s.did: s.data for s in one.service_data.dtcs[0].snapshots}
    assert values[0xDD00] == 1000 and values[0xDD02] == -225  # 1 s in ms, 0.01 N·m
    none = bench.client.get_dtc_snapshot_by_dtc_number(TAS_TIMEOUT, 0xFF)
    assert none is not None and none.service_data.dtcs[0].snapshots == []


def test_extended_data_carries_occurrence_and_aging_counters(bench: Bench) -> None:
    for word in (int(Dtc.TAS_CRC), 0, int(Dtc.TAS_CRC), 0):
        bench.cycle(word)
    bench.server.dtcs.new_operation_cycle()
    r = bench.client.get_dtc_extended_data_by_dtc_number(TAS_CRC, 0xFF)
    assert r is not None
    data = {e.record_number: e.raw_data for e in r.service_data.dtcs[0].extended_data}
    assert data[0x01] == b"\x02"  # two occurrences
    assert data[0x04] == b"\x01"  # one failed operation cycle
    bench.cycle(0)
    bench.server.dtcs.new_operation_cycle()
    r = bench.client.get_dtc_extended_data_by_dtc_number(TAS_CRC, 0x02)
    assert r is not None and r.service_data.dtcs[0].extended_data[0].raw_data == b"\x01"


def test_read_dtc_nrcs(bench: Bench) -> None:
    assert bench.nrc(b"\x19\x05\xff") == 0x12
    assert bench.nrc(b"\x19\x82\xff") == 0x12  # no suppressed response for 0x19
    assert bench.nrc(b"\x19\x02") == 0x13
    assert bench.nrc(b"\x19") == 0x13
    assert bench.nrc(b"\x19\x04\x12\x34\x56\x01") == 0x31  # no such DTC
    assert bench.nrc(b"\x19\x04" + TAS_CRC.to_bytes(3, "big") + b"\x07") == 0x31
    assert bench.nrc(b"\x19\x06" + TAS_CRC.to_bytes(3, "big") + b"\x09") == 0x31
    assert bench.nrc(b"\x19\x06" + TAS_CRC.to_bytes(3, "big")) == 0x13


def test_clear_all_one_and_nrcs(bench: Bench) -> None:
    bench.cycle(int(Dtc.TAS_CRC | Dtc.TAS_TIMEOUT))
    bench.client.clear_dtc(TAS_CRC)
    statuses = {n: s for n, s in bench.server.dtcs.all_statuses()}
    assert statuses[TAS_CRC] == 0x50 and statuses[TAS_TIMEOUT] == 0xAF
    bench.client.clear_dtc(0xFFFFFF)
    r = bench.client.get_dtc_by_status_mask(0xFF & ~0x50)
    assert r is not None and r.service_data.dtcs == []
    assert bench.nrc(b"\x14\x12\x34\x56") == 0x31
    assert bench.nrc(b"\x14\xff\xff") == 0x13


# -- 0x22 ReadDataByIdentifier, 0x2E WriteDataByIdentifier --------------------------------
def test_read_identification_calibration_id_and_live_values(bench: Bench) -> None:
    bench.cycle(int(Dtc.TAS_CRC), hand_torque_Nm=2.5, motor_torque_ref_Nm=-0.75, ecu_state=2,
                dtc_word=1)
    r = bench.client.read_data_by_identifier([0xF187, 0xF189, 0xF18C, 0xF1A0, 0xF1A1])
    assert r is not None
    v = r.service_data.values
    assert (v[0xF187], v[0xF189], v[0xF18C]) == ("SSIL-EPS-0001", "0.2.0", "SN000042")
    assert v[0xF1A0].strip() == "eps" and v[0xF1A1] == 0xDEADBEEF
    live = bench.client.read_data_by_identifier([0xDD02, 0xDD05, 0xDD03, 0xDD06, 0xF186])
    assert live is not None
    assert live.service_data.values == {0xDD02: 250, 0xDD05: -750, 0xDD03: 2, 0xDD06: 1,
                                        0xF186: 1}


def test_read_did_nrcs(bench: Bench) -> None:
    assert bench.nrc(b"\x22\x12\x34") == 0x31
    assert bench.nrc(b"\x22\xf1") == 0x13
    assert bench.nrc(b"\x22") == 0x13
    r = bench.raw(b"\x22\x12\x34\xf1\x86")  # an unknown DID among known ones is left out
    assert r == b"\x62\xf1\x86\x01"


def test_write_did_needs_the_extended_session_and_security(bench: Bench) -> None:
    with pytest.raises(NegativeResponseException) as e:
        bench.client.write_data_by_identifier(0xFD00, 0)
    assert _code(e.value) == 0x7F
    bench.client.change_session(3)
    with pytest.raises(NegativeResponseException) as e:
        bench.client.write_data_by_identifier(0xFD00, 0)
    assert _code(e.value) == 0x33
    bench.client.unlock_security_access(1)
    bench.client.write_data_by_identifier(0xFD00, 0)
    assert bench.applied == [("assist_enabled", 0.0)]
    r = bench.client.read_data_by_identifier(0xFD00)
    assert r is not None and r.service_data.values[0xFD00] == 0


def test_write_did_nrcs(bench: Bench) -> None:
    bench.unlock()
    assert bench.nrc(b"\x2e\xfd\x00\x02") == 0x31  # out of range
    assert bench.nrc(b"\x2e\xf1\x87\x41") == 0x31  # not writable
    assert bench.nrc(b"\x2e\xfd\x00\x00\x00") == 0x13
    assert bench.nrc(b"\x2e\xfd") == 0x13
    assert bench.applied == []


# -- 0x27 SecurityAccess -------------------------------------------------------------------
def test_seed_and_key_unlock(bench: Bench) -> None:
    with pytest.raises(NegativeResponseException) as e:
        bench.client.request_seed(1)
    assert _code(e.value) == 0x7F
    bench.client.change_session(3)
    bench.client.unlock_security_access(1)
    assert bench.server.unlocked
    r = bench.client.request_seed(1)
    assert r is not None and r.service_data.seed == b"\x00\x00\x00\x00"  # already unlocked


def test_wrong_keys_lock_out_for_the_delay(bench: Bench) -> None:
    bench.client.change_session(3)
    assert bench.nrc(b"\x27\x02\x00\x00\x00\x00") == 0x24  # a key without a seed
    for expected in (0x35, 0x35, 0x36):
        seed = bench.client.request_seed(1)
        assert seed is not None
        assert bench.nrc(b"\x27\x02\x00\x00\x00\x01") == expected
    assert bench.nrc(b"\x27\x01") == 0x37
    for _ in range(3):  # tester present every 0.3 · lockout (within S3)
        bench.conn.t_s += 0.3 * LOCKOUT_S
        bench.client.tester_present()
        assert bench.nrc(b"\x27\x01") == 0x37
    bench.conn.t_s += 0.1 * LOCKOUT_S + 0.01
    bench.client.unlock_security_access(1)
    assert bench.server.unlocked


def test_security_nrcs(bench: Bench) -> None:
    bench.client.change_session(3)
    assert bench.nrc(b"\x27\x05") == 0x12
    assert bench.nrc(b"\x27\x01\x00") == 0x13
    assert bench.nrc(b"\x27\x02\x00") == 0x13
    assert bench.raw(b"\x27\x81") is None  # a seed, its response suppressed
    bench.client.change_session(1)
    bench.client.change_session(3)
    assert not bench.server.unlocked  # a session change locks


# -- 0x31 RoutineControl ---------------------------------------------------------------------
def test_a_long_routine_start_is_answered_0x78_then_positively(bench: Bench) -> None:
    pending: list[int] = []
    bench.client.config["nrc78_callback"] = lambda: pending.append(1)
    bench.unlock()
    t0 = bench.conn.t_s
    r = bench.client.start_routine(0x0200)
    assert r is not None and r.service_data.routine_id_echo == 0x0200
    assert pending == [1] and bench.conn.t_s - t0 >= 0.3 - 1e-9
    res = bench.client.get_routine_result(0x0200)
    assert res is not None and res.service_data.routine_status_record == b"\x00\x00"


def test_a_request_while_a_response_is_pending_is_busy(bench: Bench) -> None:
    bench.unlock()
    assert bench.nrc(b"\x31\x01\x02\x00") == 0x78
    assert bench.server.busy
    assert bench.nrc(b"\x3e\x00") == 0x21
    assert bench.server.poll(bench.conn.t_s + 0.3) == [b"\x71\x01\x02\x00"]


def test_a_background_routine_stops_and_reports(bench: Bench) -> None:
    bench.unlock()
    bench.cycle(int(Dtc.TAS_CRC))
    with pytest.raises(NegativeResponseException) as e:
        bench.client.get_routine_result(0x0202)
    assert _code(e.value) == 0x24  # never started
    bench.client.start_routine(0x0202)
    with pytest.raises(NegativeResponseException) as e:
        bench.client.start_routine(0x0202)
    assert _code(e.value) == 0x24  # running
    r = bench.client.get_routine_result(0x0202)
    assert r is not None and r.service_data.routine_status_record == b"\x01"  # running
    bench.client.stop_routine(0x0202)
    r = bench.client.get_routine_result(0x0202)
    assert r is not None and r.service_data.routine_status_record == b"\x02"  # stopped
    with pytest.raises(NegativeResponseException) as e:
        bench.client.stop_routine(0x0202)
    assert _code(e.value) == 0x24
    bench.client.start_routine(0x0201)
    r = bench.client.get_routine_result(0x0201)
    assert r is not None and r.service_data.routine_status_record == b"\x00\x01"  # 1 confirmed


def test_routine_nrcs(bench: Bench) -> None:
    assert bench.nrc(b"\x31\x01\x02\x01") == 0x7F
    bench.client.change_session(3)
    assert bench.nrc(b"\x31\x01\x02\x01") == 0x33
    bench.client.unlock_security_access(1)
    assert bench.nrc(b"\x31\x01\x99\x99") == 0x31
    assert bench.nrc(b"\x31\x04\x02\x01") == 0x12
    assert bench.nrc(b"\x31\x01\x02") == 0x13
    assert bench.raw(b"\x31\x81\x02\x01") is None


# -- 0x3E TesterPresent and the S3 timer -----------------------------------------------------
def test_tester_present_keeps_the_session_and_s3_ends_it(bench: Bench) -> None:
    bench.unlock()
    for _ in range(4):
        bench.conn.t_s += 0.8 * S3_S
        bench.client.tester_present()
    assert bench.server.session == 3 and bench.server.unlocked
    bench.conn.t_s += 0.8 * S3_S
    assert bench.raw(b"\x3e\x80") is None  # suppressed, still keeps the session
    assert bench.server.session == 3
    bench.server.poll(bench.conn.t_s + S3_S + 0.01)
    assert bench.server.session == 1 and not bench.server.unlocked


def test_tester_present_nrcs(bench: Bench) -> None:
    assert bench.nrc(b"\x3e\x01") == 0x12
    assert bench.nrc(b"\x3e") == 0x13


# -- 0x28 CommunicationControl, 0x85 ControlDTCSetting ---------------------------------------
def test_communication_control(bench: Bench) -> None:
    with pytest.raises(NegativeResponseException) as e:
        bench.client.communication_control(3, 1)
    assert _code(e.value) == 0x7F
    bench.client.change_session(3)
    bench.client.communication_control(3, 1)
    assert not bench.server.tx_enabled and not bench.server.rx_enabled
    bench.client.communication_control(0, 1)
    assert bench.server.tx_enabled and bench.server.rx_enabled
    assert bench.nrc(b"\x28\x04\x01") == 0x12
    assert bench.nrc(b"\x28\x00\x00") == 0x31
    assert bench.nrc(b"\x28\x00") == 0x13
    bench.client.communication_control(1, 1)
    bench.client.change_session(1)
    assert bench.server.tx_enabled  # the default session enables it again


def test_control_dtc_setting_freezes_the_statuses(bench: Bench) -> None:
    with pytest.raises(NegativeResponseException) as e:
        bench.client.control_dtc_setting(2)
    assert _code(e.value) == 0x7F
    bench.client.change_session(3)
    bench.client.control_dtc_setting(2)
    bench.cycle(int(Dtc.TAS_CRC))
    assert bench.server.dtcs.records[TAS_CRC].status == 0x50
    bench.client.control_dtc_setting(1)
    bench.cycle(int(Dtc.TAS_CRC))
    assert bench.server.dtcs.records[TAS_CRC].status == 0xAF
    assert bench.nrc(b"\x85\x03") == 0x12
    assert bench.raw(b"\x85\x82") is None and not bench.server.dtcs.setting_enabled


# -- general -----------------------------------------------------------------------------------
def test_an_unknown_service_and_functional_addressing(bench: Bench) -> None:
    assert bench.nrc(b"\x23\x00") == 0x11
    functional = ServerConnection(bench.server, bench.conn.t_s, functional=True)
    for silent in (b"\x23\x00", b"\x10\x05", b"\x22\x12\x34", b"\x2e\xfd\x00\x00"):
        assert bench.server.request(silent, 0.0, functional=True) == [], silent
    assert bench.server.request(b"\x10\x03\x00", 0.0, functional=True) == [b"\x7f\x10\x13"]
    assert bench.server.request(b"\x3e\x00", 0.0, functional=True) == [b"\x7e\x00"]
    functional.close()


def test_raw_request_objects_reach_the_server(bench: Bench) -> None:
    r = bench.client.send_request(Request(services.TesterPresent, subfunction=0))
    assert r is not None and r.positive

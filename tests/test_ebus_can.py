"""The electric-bus CAN matrix (dbc/ebus.dbc): eps' frames with the bus scalings."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import cantools
import pytest
from helpers import bundled_codec

from steer_sil import dbc
from steer_sil.harness.can.busload import bus_load
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError, load_database
from steer_sil.harness.can.sil import SilAck, SilControl, SilRequest, SilTick
from steer_sil.harness.systems.eps.frames import (
    EcuStatus,
    InvRotor,
    InvStatus,
    MotorCmd,
    TasTorque,
    VgwVehicle,
)


@pytest.fixture(scope="module")
def db() -> Any:
    return cantools.database.load_file(str(dbc.dbc_path("ebus")), strict=True)


@pytest.fixture(scope="module")
def eps_db() -> Any:
    return cantools.database.load_file(str(dbc.dbc_path("eps")), strict=True)


@pytest.fixture(scope="module")
def codec() -> Codec:
    return bundled_codec("ebus")


def _data_ids(database: Any) -> set[int]:
    return {
        int(m.dbc.attributes["E2EDataID"].value)
        for m in database.messages
        if "E2EDataID" in m.dbc.attributes
    }


# ------------------------------------------------------------------------ the DBC


def test_bundled_and_strict(db: Any) -> None:
    assert "ebus" in dbc.available()
    assert dbc.dbc_path("ebus").name == "ebus.dbc"
    assert [m.name for m in load_database("ebus").messages] == [m.name for m in db.messages]


def test_bus_attributes(db: Any) -> None:
    attrs = db.dbc.attributes
    assert attrs["Baudrate"].value == 1_000_000
    assert attrs["BusType"].value == "CAN"
    assert attrs["DBName"].value == "ebus"
    assert "1 Mbit/s" in db.buses[0].comment and "E19101" in db.buses[0].comment
    assert {n.name for n in db.nodes} == {"TAS", "INV", "VGW", "EPS_ECU", "SIL", "TESTER",
                                                 "CALTOOL"}
    assert all(n.comment for n in db.nodes)


def test_same_messages_and_signal_names_as_eps(db: Any, eps_db: Any) -> None:
    def shape(database: Any) -> dict[str, Any]:
        return {
            m.name: (m.frame_id, m.senders, m.length, m.cycle_time, m.send_type,
                     [s.name for s in m.signals])
            for m in database.messages
        }  # fmt: skip

    assert shape(db) == shape(eps_db)
    for m in db.messages:
        # classic frames, except the lockstep markers (12-byte CAN FD)
        fd = m.name in ("SIL_Tick", "SIL_Ack")
        assert (m.length <= 8) != fd and not m.is_extended_frame and m.is_fd == fd, m.name
        assert m.comment, m.name


def test_every_signal_documented_and_in_raw_range(db: Any) -> None:
    for m in db.messages:
        occupied: set[int] = set()
        for s in m.signals:
            where = f"{m.name}.{s.name}"
            assert s.unit and s.comment and s.receivers, where
            assert s.minimum is not None and s.maximum is not None and s.minimum < s.maximum
            assert s.byte_order == "little_endian", where
            lo = -(1 << (s.length - 1)) if s.is_signed else 0
            hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
            # as eps: a written bound may exceed the last raw value by less than one step
            # (the wrapped angles: RotorAngle 6.2831 rad vs 65535 counts = 6.28309 rad)
            assert s.minimum > lo * s.scale + s.offset - s.scale, where
            assert s.maximum < hi * s.scale + s.offset + s.scale, where
            bits = set(range(s.start, s.start + s.length))
            assert not bits & occupied, where  # no overlapping signals
            occupied |= bits
        assert max(occupied) < 8 * m.length, m.name


def test_bus_ranges(db: Any) -> None:
    def rng(message: str, signal: str) -> tuple[float, float]:
        s = db.get_message_by_name(message).get_signal_by_name(signal)
        return (s.minimum, s.maximum)

    assert rng("TAS_Torque", "HandTorque") == (-100, 100)  # paper 001: T_k = 20 N·m inside
    assert rng("INV_Rotor", "RotorSpeed") == (-400, 400)  # 2 x 186.4 rad/s base + margin
    for message, signal in (
        ("ECU_MotorCmd", "IdsRef"),
        ("ECU_MotorCmd", "IqsRef"),
        ("INV_Status", "IdsActual"),
        ("INV_Status", "IqsActual"),
    ):
        assert rng(message, signal) == (-600, 600), signal  # 240 A limit, >= 300 A headroom
    assert rng("ECU_MotorCmd", "FieldSpeed") == (-1000, 1000)  # 2 x 400 rad/s + slip
    assert rng("INV_Status", "DcLinkVoltage") == (0, 1000)
    assert rng("ECU_Status", "SupportTorqueRef") == (-20000, 20000)
    assert rng("ECU_Status", "MotorTorqueRef") == (-1000, 1000)


def test_e2e_layout_and_distinct_data_ids(db: Any, eps_db: Any) -> None:
    data_ids = []
    for m in db.messages:
        protected = not m.name.startswith(("SIL_", "UDS_", "XCP_"))
        assert ("E2EDataID" in m.dbc.attributes) == protected, m.name
        if not protected:
            assert {"CRC", "Counter"}.isdisjoint(s.name for s in m.signals)
            continue
        crc = m.get_signal_by_name("CRC")
        counter = m.get_signal_by_name("Counter")
        assert (crc.start, crc.length, crc.is_signed) == (0, 8, False), m.name
        assert (counter.start, counter.length, counter.is_signed) == (8, 4, False), m.name
        data_ids.append(int(m.dbc.attributes["E2EDataID"].value))
    tractor = cantools.database.load_file(str(dbc.dbc_path("tractor")), strict=True)
    assert len(data_ids) == len(set(data_ids)) == 7
    assert set(data_ids).isdisjoint(_data_ids(eps_db))
    assert set(data_ids).isdisjoint(_data_ids(tractor))


def test_bus_load_within_limit(db: Any) -> None:
    report = bus_load(db)
    assert report.bitrate == 1_000_000
    # same schedule as eps: 1 ms 95 + 115 + 135 bits, 10 ms 115 + 135 + 135 + 135
    # (worst-case stuffing, Davis et al. 2007); SIL_Control and SIL_Request are spontaneous,
    # the lockstep markers SIL_Tick and SIL_Ack never on a realtime bus
    assert report.total == pytest.approx((345 + 52) / 1000)
    assert [f.name for f in report.lockstep] == ["SIL_Tick", "SIL_Ack"]
    assert report.sporadic == ("SIL_Control", "SIL_Request", "UDS_PhysReq", "UDS_FuncReq",
                               "UDS_Resp", "XCP_Req", "XCP_Resp")
    assert report.total <= 0.70


# ---------------------------------------------------------------------- the codec

# frame at bus magnitudes, counter (None = unprotected), field -> DBC signal
CASES: list[tuple[object, int | None, dict[str, str]]] = [
    (TasTorque(hand_torque_Nm=-20.0013, status=0), 3, {"hand_torque_Nm": "HandTorque"}),
    (TasTorque(hand_torque_Nm=99.998, status=1), 4, {"hand_torque_Nm": "HandTorque"}),
    (
        InvRotor(rotor_speed_rad_s=-372.81, rotor_angle_rad=5.4321, inverter_state=1),
        5,
        {"rotor_speed_rad_s": "RotorSpeed", "rotor_angle_rad": "RotorAngle"},
    ),
    (
        VgwVehicle(vehicle_speed_kph=62.345, steering_wheel_angle_deg=-1234.56),
        6,
        {"vehicle_speed_kph": "VehicleSpeed", "steering_wheel_angle_deg": "SteeringWheelAngle"},
    ),
    (
        MotorCmd(46.1538, -227.4188, 3.21, -758.3, True),
        7,
        {
            "ids_ref_A": "IdsRef",
            "iqs_ref_A": "IqsRef",
            "field_angle_rad": "FieldAngle",
            "field_speed_rad_s": "FieldSpeed",
        },
    ),
    (
        MotorCmd(-599.9, 599.9, 0.0, 999.0, False),
        8,
        {
            "ids_ref_A": "IdsRef",
            "iqs_ref_A": "IqsRef",
            "field_angle_rad": "FieldAngle",
            "field_speed_rad_s": "FieldSpeed",
        },
    ),
    (
        InvStatus(ids_A=46.07, iqs_A=239.93, dc_voltage_V=812.6, inverter_state=1, fault_bits=31),
        9,
        {"ids_A": "IdsActual", "iqs_A": "IqsActual", "dc_voltage_V": "DcLinkVoltage"},
    ),
    (
        EcuStatus(state=2, dtc=0x3FFF, support_torque_ref_Nm=-2376.25, motor_torque_ref_Nm=198.02),
        10,
        {"support_torque_ref_Nm": "SupportTorqueRef", "motor_torque_ref_Nm": "MotorTorqueRef"},
    ),
    (
        EcuStatus(state=4, dtc=1, support_torque_ref_Nm=19999.0, motor_torque_ref_Nm=-999.99),
        11,
        {"support_torque_ref_Nm": "SupportTorqueRef", "motor_torque_ref_Nm": "MotorTorqueRef"},
    ),
    (SilTick(tick=2**32 - 1, flags=3, count=12, gap=1), None, {}),
    (SilAck(tick=123456, count=3), None, {}),
    (SilRequest(after_tick=9, kind=1), None, {}),
    (SilControl(command=3, reason=4), None, {}),
]


@pytest.mark.parametrize(("frame", "counter", "scaled"), CASES, ids=lambda c: type(c).__name__)
def test_round_trip_within_half_a_step(
    codec: Codec, frame: object, counter: int | None, scaled: dict[str, str]
) -> None:
    msg = codec.encode(frame, counter=counter, timestamp=0.5)
    name = codec.message_name(type(frame))
    message = codec.db.get_message_by_name(name)
    assert msg.dlc == message.length == len(msg.data) <= (16 if message.is_fd else 8)
    decoded = codec.decode(msg)
    assert (decoded.name, decoded.counter, decoded.timestamp) == (name, counter, 0.5)
    assert decoded.crc_ok is (None if counter is None else True)
    assert type(decoded.frame) is type(frame)
    for f in fields(frame):
        sent, got = getattr(frame, f.name), getattr(decoded.frame, f.name)
        if f.name in scaled:
            assert isinstance(got, float), f.name
            half_step = message.get_signal_by_name(scaled[f.name]).scale / 2
            assert abs(got - sent) <= half_step * (1 + 1e-9), f.name
        else:
            assert got == sent and type(got) is type(sent), f.name


def test_codec_encodes_a_240_A_400_Nm_command(codec: Codec) -> None:
    # rated flux current 46.15 A and 240 A torque current (> |i_s| limit: range headroom),
    # 400 N·m motor torque (rated) and its support 400 x 12 = 4800 N·m on the steering shaft
    cmd = codec.decode(codec.encode(MotorCmd(46.15, 240.0, 1.0, 760.0, True), counter=0))
    assert cmd.crc_ok and isinstance(cmd.frame, MotorCmd)
    assert cmd.frame.iqs_ref_A == pytest.approx(240.0, abs=0.075)
    assert cmd.frame.ids_ref_A == pytest.approx(46.15, abs=0.075)
    status = codec.decode(
        codec.encode(
            EcuStatus(state=2, dtc=0, support_torque_ref_Nm=4800.0, motor_torque_ref_Nm=400.0),
            counter=1,
        )
    )
    assert isinstance(status.frame, EcuStatus)
    assert status.frame.motor_torque_ref_Nm == pytest.approx(400.0, abs=0.025)
    assert status.frame.support_torque_ref_Nm == pytest.approx(4800.0, abs=0.3125)
    # the same command does not fit the eps matrix
    with pytest.raises(CodecError, match=r'"IqsRef" value smaller than or equal to 204.7'):
        bundled_codec("eps").encode(MotorCmd(46.15, 240.0, 1.0, 760.0, True), counter=0)


def test_out_of_range_still_rejected(codec: Codec) -> None:
    with pytest.raises(CodecError) as info:
        codec.encode(TasTorque(hand_torque_Nm=100.5), counter=0)
    assert str(info.value) == (
        'TasTorque: Expected signal "HandTorque" value smaller than or equal to 100 in '
        'message "TAS_Torque", but got 100.5.'
    )


def test_same_payload_other_matrix_fails_the_crc(codec: Codec) -> None:
    # distinct E2EDataIDs: an eps TAS_Torque frame is not accepted on the bus matrix
    eps_msg = bundled_codec("eps").encode(TasTorque(hand_torque_Nm=1.0), counter=2)
    assert codec.decode(eps_msg).crc_ok is False

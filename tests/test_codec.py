"""Codec: round trips within quantisation, angle wrap, strict errors, E2E CRC."""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import can
import pytest
from cantools.autosar import compute_profile2_crc
from crccheck.crc import Crc8Autosar
from helpers import bundled_codec

from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError
from steer_sil.harness.can.frames import FrameSpec
from steer_sil.harness.can.sil import SIL_FRAMES, SilAck, SilControl, SilRequest, SilTick
from steer_sil.harness.systems.eps.frames import (
    EPS_FRAMES,
    EcuStatus,
    InvRotor,
    InvStatus,
    MotorCmd,
    TasTorque,
    VgwVehicle,
)


def crc8_autosar_reference(data: bytes) -> int:
    """Bitwise CRC-8/AUTOSAR: poly 0x2F, init 0xFF, not reflected, xor-out 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


@pytest.fixture(scope="module")
def codec() -> Codec:
    return bundled_codec("eps")


# frame, counter (None = unprotected), field -> DBC signal for the tolerance
CASES: list[tuple[object, int | None, dict[str, str]]] = [
    (TasTorque(hand_torque_Nm=-3.2567, status=1), 0, {"hand_torque_Nm": "HandTorque"}),
    (
        InvRotor(rotor_speed_rad_s=123.457, rotor_angle_rad=4.0001, inverter_state=1),
        7,
        {"rotor_speed_rad_s": "RotorSpeed", "rotor_angle_rad": "RotorAngle"},
    ),
    (
        VgwVehicle(vehicle_speed_kph=87.654, steering_wheel_angle_deg=-123.45),
        15,
        {"vehicle_speed_kph": "VehicleSpeed", "steering_wheel_angle_deg": "SteeringWheelAngle"},
    ),
    (
        MotorCmd(
            ids_ref_A=12.34,
            iqs_ref_A=-56.78,
            field_angle_rad=1.2345,
            field_speed_rad_s=-311.3,
            enable=True,
        ),
        9,
        {
            "ids_ref_A": "IdsRef",
            "iqs_ref_A": "IqsRef",
            "field_angle_rad": "FieldAngle",
            "field_speed_rad_s": "FieldSpeed",
        },
    ),
    (
        InvStatus(
            ids_A=-204.7, iqs_A=204.7, dc_voltage_V=12.63, inverter_state=2, fault_bits=0b11010
        ),
        4,
        {"ids_A": "IdsActual", "iqs_A": "IqsActual", "dc_voltage_V": "DcLinkVoltage"},
    ),
    (
        EcuStatus(state=2, dtc=0x2001, support_torque_ref_Nm=-299.99, motor_torque_ref_Nm=1.2345),
        1,
        {"support_torque_ref_Nm": "SupportTorqueRef", "motor_torque_ref_Nm": "MotorTorqueRef"},
    ),
    (SilTick(tick=2**32 - 1, flags=3, count=255, gap=65535), None, {}),
    (SilTick(tick=7), None, {}),
    (SilAck(tick=123456, count=4), None, {}),
    (SilRequest(after_tick=2**32 - 1, kind=1), None, {}),
    (SilRequest(after_tick=41, kind=2), None, {}),
    (SilControl(command=3, reason=4), None, {}),
]


@pytest.mark.parametrize(("frame", "counter", "scaled"), CASES, ids=lambda c: type(c).__name__)
def test_round_trip_within_half_a_step(
    codec: Codec, frame: object, counter: int | None, scaled: dict[str, str]
) -> None:
    if not isinstance(frame, (TasTorque, InvRotor, VgwVehicle, MotorCmd, InvStatus, EcuStatus)):
        assert counter is None
    msg = codec.encode(frame, counter=counter, timestamp=12.5)
    name = codec.message_name(type(frame))
    message = codec.db.get_message_by_name(name)
    assert msg.arbitration_id == codec.frame_ids[name]
    assert not msg.is_extended_id
    assert msg.dlc == message.length == len(msg.data)
    decoded = codec.decode(msg)
    assert decoded.name == name
    assert decoded.timestamp == 12.5
    assert decoded.counter == counter
    assert decoded.crc_ok is (None if counter is None else True)
    assert type(decoded.frame) is type(frame)
    for f in fields(frame):
        sent, got = getattr(frame, f.name), getattr(decoded.frame, f.name)
        if f.name in scaled:
            half_step = message.get_signal_by_name(scaled[f.name]).scale / 2
            assert abs(got - sent) <= half_step * (1 + 1e-9), f.name
        else:
            assert got == sent and type(got) is type(sent), f.name


def test_encode_is_deterministic(codec: Codec) -> None:
    frame = MotorCmd(1.0, 2.0, 3.0, 4.0, False)
    assert codec.encode(frame, counter=5).data == codec.encode(frame, counter=5).data


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (-0.5, 2 * math.pi - 0.5),
        (2 * math.pi + 1.0, 1.0),
        (-20 * math.pi + 0.25, 0.25),
        (2 * math.pi - 1e-9, 0.0),  # rounds to 65536 counts -> 0
        (-1e-20, 0.0),  # -1e-20 % 2π == 2π in floating point
        (2 * math.pi, 0.0),
    ],
    ids=["negative", "above-2pi", "many-turns", "top-rounds-to-zero", "tiny-negative", "2pi"],
)
def test_rotor_angle_wraps(codec: Codec, angle: float, expected: float) -> None:
    step = codec.db.get_message_by_name("INV_Rotor").get_signal_by_name("RotorAngle").scale
    got = codec.decode(codec.encode(InvRotor(0.0, angle, 1), counter=0)).frame
    assert isinstance(got, InvRotor)
    assert 0.0 <= got.rotor_angle_rad < 2 * math.pi
    assert abs(got.rotor_angle_rad - expected) <= step / 2


def test_field_angle_top_count_and_rounding_to_zero(codec: Codec) -> None:
    step = 2 * math.pi / 4096
    top = codec.decode(codec.encode(MotorCmd(0, 0, 4095 * step, 0, True), counter=0)).frame
    assert isinstance(top, MotorCmd)
    assert top.field_angle_rad == pytest.approx(4095 * step)
    near = codec.decode(codec.encode(MotorCmd(0, 0, 2 * math.pi - step / 4, 0, True), counter=0))
    assert isinstance(near.frame, MotorCmd)
    assert near.frame.field_angle_rad == 0.0
    assert codec.decode_signals(codec.encode(MotorCmd(0, 0, -step, 0, True), counter=0))[
        "FieldAngle"
    ] == pytest.approx(4095 * step)


@pytest.mark.parametrize(
    ("frame", "text"),
    [
        (
            TasTorque(hand_torque_Nm=25.0),
            'TasTorque: Expected signal "HandTorque" value smaller than or equal to 20 in '
            'message "TAS_Torque", but got 25.0.',
        ),
        (
            VgwVehicle(vehicle_speed_kph=-1.0, steering_wheel_angle_deg=0.0),
            'VgwVehicle: Expected signal "VehicleSpeed" value greater than or equal to 0 in '
            'message "VGW_Vehicle", but got -1.0.',
        ),
        (
            MotorCmd(
                ids_ref_A=0.0, iqs_ref_A=204.8, field_angle_rad=0, field_speed_rad_s=0, enable=True
            ),
            'MotorCmd: Expected signal "IqsRef" value smaller than or equal to 204.7 in '
            'message "ECU_MotorCmd", but got 204.8.',
        ),
        (
            EcuStatus(state=6, dtc=0, support_torque_ref_Nm=0.0, motor_torque_ref_Nm=0.0),
            'EcuStatus: Expected signal "EcuState" value smaller than or equal to 5 in '
            'message "ECU_Status", but got 6.',
        ),
        (
            InvRotor(rotor_speed_rad_s=math.nan, rotor_angle_rad=0.0, inverter_state=0),
            'InvRotor: expected a finite value for signal "RotorSpeed" in message '
            '"INV_Rotor", but got nan.',
        ),
        (
            InvRotor(rotor_speed_rad_s=0.0, rotor_angle_rad=math.inf, inverter_state=0),
            'InvRotor: expected a finite angle for signal "RotorAngle" in message '
            '"INV_Rotor", but got inf.',
        ),
    ],
    ids=["above-max", "below-min", "current", "enum", "nan", "inf-angle"],
)
def test_out_of_range_raises_with_exact_text(codec: Codec, frame: object, text: str) -> None:
    with pytest.raises(CodecError) as info:
        codec.encode(frame, counter=0)
    assert str(info.value) == text
    assert isinstance(info.value, ValueError)


def test_unprotected_tick_out_of_range(codec: Codec) -> None:
    with pytest.raises(CodecError, match=r'^SilTick: Expected signal "TickIndex" value smaller'):
        codec.encode(SilTick(tick=2**32))


def test_counter_rules(codec: Codec) -> None:
    with pytest.raises(ValueError, match=r"^TasTorque: expected a counter 0..15, got 16$"):
        codec.encode(TasTorque(0.0), counter=16)
    with pytest.raises(ValueError, match=r'^TasTorque: message "TAS_Torque" is E2E protected'):
        codec.encode(TasTorque(0.0))
    with pytest.raises(ValueError, match=r"expected counter None, got 1$"):
        codec.encode(SilAck(1), counter=1)


def test_crc_check_values() -> None:
    # Check value of CRC-8/AUTOSAR (reveng catalogue), and the all-zero vector.
    assert crc8_autosar_reference(b"123456789") == 0xDF
    assert Crc8Autosar.calc(b"123456789") == 0xDF
    assert crc8_autosar_reference(b"\x00\x00\x00\x00") == 0x12
    assert Crc8Autosar.calc(b"\x00\x00\x00\x00") == 0x12


def test_e2e_profile2_vector(codec: Codec) -> None:
    # TAS_Torque, HandTorque 1.5 N·m = 1500 = 0x05DC, status 0, counter 3, E2EDataID 33 = 0x21.
    # CRC-8/AUTOSAR over 03 DC 05 21, computed independently with the bitwise reference: 0x16.
    assert crc8_autosar_reference(bytes([0x03, 0xDC, 0x05, 0x21])) == 0x16
    assert codec.data_id("TAS_Torque") == 33
    msg = codec.encode(TasTorque(hand_torque_Nm=1.5), counter=3)
    assert bytes(msg.data) == bytes([0x16, 0x03, 0xDC, 0x05])


@pytest.mark.parametrize("name", ["INV_Rotor", "ECU_MotorCmd", "ECU_Status"])
def test_cantools_crc_matches_reference(codec: Codec, name: str) -> None:
    data_id = codec.data_id(name)
    assert data_id is not None
    payload = bytes([0x00, 0x0A, 0x12, 0x34, 0x56, 0x78, 0x9A, 0xBC])[
        : 6 if name == "INV_Rotor" else 8
    ]
    assert compute_profile2_crc(payload, data_id) == crc8_autosar_reference(
        payload[1:] + bytes([data_id])
    )


def test_bad_crc_detected_values_still_returned(codec: Codec) -> None:
    good = codec.encode(TasTorque(hand_torque_Nm=2.0), counter=4)
    corrupted = bytearray(good.data)
    corrupted[0] ^= 0x01
    decoded = codec.decode(can.Message(arbitration_id=0xA0, is_extended_id=False, data=corrupted))
    assert decoded.crc_ok is False
    assert decoded.counter == 4
    assert decoded.frame == TasTorque(hand_torque_Nm=2.0)
    flipped = bytearray(good.data)
    flipped[2] ^= 0x80  # a data bit
    assert (
        codec.decode(can.Message(arbitration_id=0xA0, is_extended_id=False, data=flipped)).crc_ok
        is False
    )


def test_unknown_id(codec: Codec) -> None:
    with pytest.raises(CodecError) as info:
        codec.decode(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x00"))
    # names the id and the DBC, lists nothing (a third-party DBC has hundreds of ids)
    assert str(info.value) == "unknown frame id 0x123 (standard): not a message of eps.dbc"
    with pytest.raises(CodecError) as info:
        codec.decode(can.Message(arbitration_id=0xA0, is_extended_id=True, data=b"\x00" * 4))
    assert str(info.value) == "unknown frame id 0x000000A0 (extended): not a message of eps.dbc"


def test_wrong_length_is_an_error(codec: Codec) -> None:
    for data in (b"\x00" * 3, b"\x00" * 5):
        with pytest.raises(CodecError) as info:
            codec.decode(can.Message(arbitration_id=0xA0, is_extended_id=False, data=data))
        assert str(info.value) == (
            f'cannot decode message "TAS_Torque": Wrong data size: {len(data)} instead of 4 bytes'
        )


def test_decode_signals(codec: Codec) -> None:
    msg = codec.encode(
        VgwVehicle(vehicle_speed_kph=50.0, steering_wheel_angle_deg=-10.0), counter=2
    )
    signals = codec.decode_signals(msg)
    assert set(signals) == {"CRC", "Counter", "VehicleSpeed", "SteeringWheelAngle"}
    assert signals["Counter"] == 2.0
    assert signals["VehicleSpeed"] == pytest.approx(50.0)
    assert all(isinstance(v, float) for v in signals.values())


def test_helpers(codec: Codec) -> None:
    assert codec.cycle_time_s("TAS_Torque") == 0.001
    assert codec.cycle_time_s("VGW_Vehicle") == 0.010
    with pytest.raises(CodecError, match=r"SIL_Control.*no GenMsgCycleTime"):
        codec.cycle_time_s("SIL_Control")  # spontaneous
    assert codec.protected("ECU_MotorCmd") and not codec.protected("SIL_Tick")
    assert codec.data_id("SIL_Tick") is None
    assert len(codec.message_names) == 16  # with the three UDS_* and the two XCP_* frames
    assert codec.cycle_time_s("SIL_Tick") == 0.001
    assert codec.senders("SIL_Request") == ("EPS_ECU",)
    with pytest.raises(CodecError, match=r"^message 'SIL_Request' has no GenMsgCycleTime"):
        codec.cycle_time_s("SIL_Request")
    assert codec.frame_ids["ECU_MotorCmd"] == 0x090
    with pytest.raises(CodecError, match=r"^unknown message 'Nope' in eps.dbc; expected one of"):
        codec.cycle_time_s("Nope")


def test_codec_from_path_and_missing(tmp_path: Path) -> None:
    from steer_sil import dbc

    assert (Codec(dbc.dbc_path("eps"), EPS_FRAMES + SIL_FRAMES).message_names
            == bundled_codec("eps.dbc").message_names)
    with pytest.raises(FileNotFoundError, match=r"^no CAN matrix 'nope'"):
        Codec("nope", EPS_FRAMES)
    with pytest.raises(FileNotFoundError):
        Codec(tmp_path / "missing.dbc", EPS_FRAMES)


TINY_DBC = """VERSION ""

BS_:

BU_: TAS EPS_ECU

BO_ 160 TAS_Torque: 4 TAS
 SG_ CRC : 0|8@1+ (1,0) [0|255] "-" EPS_ECU
 SG_ Counter : 8|4@1+ (1,0) [0|15] "-" EPS_ECU
 SG_ HandTorque : 16|16@1- (0.001,0) [-20|20] "Nm" EPS_ECU

BA_DEF_ BO_  "E2EDataID" INT 0 255;
BA_DEF_DEF_  "E2EDataID" 0;
BA_ "E2EDataID" BO_ 160 33;
"""


TAS_SPEC = FrameSpec("TAS_Torque", TasTorque, {"hand_torque_Nm": "HandTorque", "status": "TAS_Status"})


def test_dbc_that_does_not_match_the_spec(tmp_path: Path) -> None:
    path = tmp_path / "tiny.dbc"
    path.write_text(TINY_DBC, encoding="utf-8")
    with pytest.raises(TypeError, match="frames"):
        Codec(path)  # type: ignore[call-arg]  # the frames are the system's: no default
    with pytest.raises(CodecError) as info:
        Codec(path, [TAS_SPEC], system="tiny")
    assert str(info.value) == (
        'FrameSpec "TAS_Torque" maps field "status" of TasTorque to signal "TAS_Status", '
        'which is not in message "TAS_Torque" of tiny.dbc'
    )


def test_dbc_with_bad_e2e_layout(tmp_path: Path) -> None:
    # the counter may sit anywhere now (E2ECounterSignal); the CRC must be a whole byte
    path = tmp_path / "bad_e2e.dbc"
    text = TINY_DBC.replace(
        ' SG_ CRC : 0|8@1+ (1,0) [0|255] "-" EPS_ECU\n'
        ' SG_ Counter : 8|4@1+ (1,0) [0|15] "-" EPS_ECU\n',
        ' SG_ CRC : 4|8@1+ (1,0) [0|255] "-" EPS_ECU\n'
        ' SG_ Counter : 0|4@1+ (1,0) [0|15] "-" EPS_ECU\n'
        ' SG_ TAS_Status : 12|4@1+ (1,0) [0|1] "-" EPS_ECU\n',
    )
    path.write_text(text, encoding="utf-8")
    with pytest.raises(CodecError) as info:
        Codec(path, [TAS_SPEC])
    assert str(info.value) == (
        'E2E CRC signal "CRC" of message "TAS_Torque" of bad_e2e.dbc is not an unsigned '
        "byte-aligned 8-bit signal with scale 1 and offset 0"
    )


def test_frames_are_frozen() -> None:
    frame: Any = TasTorque(1.0)
    with pytest.raises(AttributeError):
        frame.hand_torque_Nm = 2.0
    assert not hasattr(frame, "__dict__")


def test_module_doctest() -> None:
    import doctest

    import steer_sil.harness.can.codec

    assert doctest.testmod(steer_sil.harness.can.codec).failed == 0

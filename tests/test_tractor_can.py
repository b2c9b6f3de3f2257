"""The tractor CAN matrix (dbc/tractor.dbc) and its frames in the global codec."""

from __future__ import annotations

import argparse
from dataclasses import fields
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
from crccheck.crc import Crc8Autosar
from helpers import bundled_codec

from steer_sil import dbc
from steer_sil.harness.can.busload import bus_load
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError, load_database
from steer_sil.harness.can.diag import UdsFuncReq, UdsPhysReq, UdsResp, XcpReq, XcpResp
from steer_sil.harness.can.frames import FrameSpec
from steer_sil.harness.can.sil import SilAck, SilControl, SilRequest, SilTick
from steer_sil.harness.cli.commands import busload as busload_cmd
from steer_sil.harness.systems.eps.frames import TasTorque
from steer_sil.harness.systems.tractor.frames import (
    TRACTOR_FRAMES,
    AutosteerDiag,
    AutosteerStatus,
    GuidanceSetPoint,
    TgwVehicle,
    ValveCmd,
    WasAngle,
)

# name: (id, sender, receivers of the first signal, length, cycle ms, protected)
EXPECTED = {
    "WAS_Angle": (0x110, "WAS", {"AS_ECU"}, 4, 10, True),
    "TGW_Vehicle": (0x118, "TGW", {"AS_ECU"}, 4, 100, True),
    "GUI_SetPoint": (0x120, "SIL", {"AS_ECU"}, 6, 10, True),
    "AS_ValveCmd": (0x100, "AS_ECU", {"VLV"}, 5, 10, True),
    "AS_Status": (0x108, "AS_ECU", {"SIL"}, 8, 10, True),
    "AS_Diag": (0x109, "AS_ECU", {"SIL"}, 8, 10, True),
    "SIL_Tick": (0x7F0, "SIL", {"WAS", "VLV", "TGW", "AS_ECU"}, 16, 10, False),
    "SIL_Ack": (0x7F1, "AS_ECU", {"SIL"}, 12, 10, False),
    "SIL_Control": (0x7F2, "SIL", {"WAS", "VLV", "TGW", "AS_ECU"}, 4, None, False),
    "SIL_Request": (0x7F3, "AS_ECU", {"SIL"}, 7, None, False),  # spontaneous
    "UDS_PhysReq": (0x7A1, "TESTER", {"AS_ECU"}, 8, None, False),  # diagnostics: spontaneous
    "UDS_FuncReq": (0x7DF, "TESTER", {"AS_ECU"}, 8, None, False),
    "UDS_Resp": (0x7A9, "AS_ECU", {"TESTER"}, 8, None, False),
    "XCP_Req": (0x7B0, "CALTOOL", {"AS_ECU"}, 8, None, False),  # calibration: spontaneous
    "XCP_Resp": (0x7B1, "AS_ECU", {"CALTOOL"}, 8, None, False),
}


@pytest.fixture(scope="module")
def db() -> Any:
    return cantools.database.load_file(str(dbc.dbc_path("tractor")), strict=True)


@pytest.fixture(scope="module")
def eps_db() -> Any:
    return cantools.database.load_file(str(dbc.dbc_path("eps")), strict=True)


@pytest.fixture(scope="module")
def codec() -> Codec:
    return bundled_codec("tractor")


# ------------------------------------------------------------------------ the DBC


def test_bundled_and_strict(db: Any) -> None:
    assert "tractor" in dbc.available()
    assert dbc.dbc_path("tractor").name == "tractor.dbc"
    assert load_database("tractor").messages[0].name == db.messages[0].name


def test_bus_attributes(db: Any) -> None:
    attrs = db.dbc.attributes
    assert attrs["Baudrate"].value == 250_000
    assert attrs["BusType"].value == "CAN"
    assert attrs["DBName"].value == "tractor"
    assert db.buses[0].baudrate == 250_000
    comment = db.buses[0].comment
    assert "250 kbit/s" in comment and "ISOBUS" in comment and "J1939" in comment
    assert {n.name for n in db.nodes} == {"WAS", "VLV", "TGW", "AS_ECU", "SIL", "TESTER",
                                                 "CALTOOL"}
    assert all(n.comment for n in db.nodes)


def test_messages_as_specified(db: Any) -> None:
    assert {m.name for m in db.messages} == set(EXPECTED)
    for m in db.messages:
        frame_id, sender, receivers, length, cycle, _ = EXPECTED[m.name]
        assert (m.frame_id, m.senders, m.length, m.cycle_time) == (
            frame_id,
            [sender],
            length,
            cycle,
        ), m.name
        assert set(m.signals[0].receivers) == receivers, m.name
        assert not m.is_extended_frame and m.is_fd == (m.name in ("SIL_Tick", "SIL_Ack"))
        assert m.send_type == ("Spontaneous" if cycle is None else "Cyclic"), m.name
        assert m.comment


def test_every_signal_documented_and_in_raw_range(db: Any) -> None:
    for m in db.messages:
        for s in m.signals:
            where = f"{m.name}.{s.name}"
            assert s.unit and s.comment and s.receivers, where
            assert s.minimum is not None and s.maximum is not None, where
            assert s.minimum < s.maximum, where
            assert s.byte_order == "little_endian", where
            lo = -(1 << (s.length - 1)) if s.is_signed else 0
            hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
            assert s.minimum >= lo * s.scale + s.offset - 1e-9, where
            assert s.maximum <= hi * s.scale + s.offset + 1e-9, where


def test_signal_layout_and_scaling(db: Any) -> None:
    layout = {
        m.name: {s.name: (s.start, s.length, s.is_signed, s.scale) for s in m.signals}
        for m in db.messages
        if not m.name.startswith(("SIL_", "UDS_", "XCP_"))
    }
    e2e = {"CRC": (0, 8, False, 1), "Counter": (8, 4, False, 1)}
    assert layout == {
        "WAS_Angle": {
            **e2e,
            "WasStatus": (12, 4, False, 1),
            "PotVoltage": (16, 16, False, 0.0001),
        },
        "TGW_Vehicle": {**e2e, "GroundSpeed": (16, 16, False, 0.01)},
        "GUI_SetPoint": {
            **e2e,
            "GuidanceMode": (12, 4, False, 1),
            "TargetAngle": (16, 16, True, 0.01),
            "TestVoltage": (32, 16, True, 0.001),
        },
        "AS_ValveCmd": {
            **e2e,
            "ValveEnable": (12, 1, False, 1),
            "DutyCoilA": (16, 10, False, 0.1),
            "DutyCoilB": (26, 10, False, 0.1),
        },
        # 8 bytes: 16-bit angles, voltage and DTC of the first draft needed 10.
        "AS_Status": {
            **e2e,
            "AsState": (12, 4, False, 1),
            "AsDtc": (16, 16, False, 1),
            "AngleMeasured": (32, 11, True, 0.05),
            "AngleSetPoint": (43, 11, True, 0.05),
            "InputVoltage": (54, 10, True, 0.02),
        },
        # the full 32-bit DTC word and the duty-limiter flags
        "AS_Diag": {
            **e2e,
            "DutyLimited": (12, 1, False, 1),
            "RateLimited": (13, 1, False, 1),
            "AsDtc": (16, 32, False, 1),
        },
    }


def test_e2e_layout_on_every_product_frame(db: Any, eps_db: Any) -> None:
    data_ids = []
    for m in db.messages:
        protected = EXPECTED[m.name][5]
        assert protected == (not m.name.startswith(("SIL_", "UDS_", "XCP_"))), m.name
        assert ("E2EDataID" in m.dbc.attributes) == protected, m.name
        if not protected:
            assert {"CRC", "Counter"}.isdisjoint(s.name for s in m.signals)
            continue
        crc = m.get_signal_by_name("CRC")
        counter = m.get_signal_by_name("Counter")
        assert (crc.start, crc.length, crc.is_signed) == (0, 8, False), m.name
        assert (counter.start, counter.length, counter.is_signed) == (8, 4, False), m.name
        assert (counter.minimum, counter.maximum) == (0, 15)
        attrs = m.dbc.attributes
        assert (attrs["E2EProfile"].value, attrs["E2ECRCSignal"].value) == ("P02", "CRC")
        assert attrs["E2ECounterSignal"].value == "Counter"
        data_ids.append(attrs["E2EDataID"].value)
    eps_ids = {
        m.dbc.attributes["E2EDataID"].value
        for m in eps_db.messages
        if "E2EDataID" in m.dbc.attributes
    }
    assert len(data_ids) == len(set(data_ids)) == 6
    assert all(0 <= i <= 255 for i in data_ids)
    assert set(data_ids).isdisjoint(eps_ids)


@pytest.mark.parametrize("name", ["SIL_Tick", "SIL_Ack", "SIL_Control", "SIL_Request"])
def test_sil_frames_identical_to_eps(db: Any, eps_db: Any, name: str) -> None:
    def layout(m: Any) -> Any:
        return (
            m.frame_id,
            m.length,
            [
                (s.name, s.start, s.length, s.is_signed, s.scale, s.offset, s.minimum, s.maximum)
                for s in m.signals
            ],
            {s.name: s.choices for s in m.signals},
        )

    assert layout(db.get_message_by_name(name)) == layout(eps_db.get_message_by_name(name))


def test_value_tables(db: Any) -> None:
    def choices(message: str, signal: str) -> dict[int, str]:
        sig = db.get_message_by_name(message).get_signal_by_name(signal)
        return {int(k): str(v) for k, v in sig.choices.items()}

    assert choices("WAS_Angle", "WasStatus") == {0: "OK", 1: "FAULT"}
    assert choices("GUI_SetPoint", "GuidanceMode") == {
        0: "OFF",
        1: "CLOSED_LOOP",
        2: "OPEN_LOOP_TEST",
    }
    assert choices("AS_Status", "AsState") == {
        0: "INIT",
        1: "STANDBY",
        2: "CLOSED_LOOP",
        3: "OPEN_LOOP_TEST",
        4: "SAFE_STATE",
    }
    assert choices("SIL_Control", "SilCommand") == {0: "NONE", 1: "START", 2: "STOP", 3: "ABORT"}


def test_bus_load_within_limit(db: Any) -> None:
    report = bus_load(db)
    assert report.bitrate == 250_000
    assert len(report.frames) == 6
    # spontaneous: not in the total
    assert report.sporadic == ("SIL_Control", "SIL_Request", "UDS_PhysReq", "UDS_FuncReq",
                               "UDS_Resp", "XCP_Req", "XCP_Resp")
    assert [f.name for f in report.lockstep] == ["SIL_Tick", "SIL_Ack"]  # lockstep only
    # 10 ms: 95 + 105 + 135 + 135 + 115 bits, 100 ms: 95 bits (worst-case stuffing)
    assert report.total == pytest.approx((585 / 10e-3 + 95 / 100e-3) / 250_000)
    assert report.total == pytest.approx(0.2378)
    assert report.total <= 0.70


def test_busload_cli_prints_the_total(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="steer-sil")
    busload_cmd.add_subparser(parser.add_subparsers())
    args = parser.parse_args(["busload", "tractor"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "total 23.78 % of 250000 bit/s" in out
    assert "AS_ValveCmd" in out and "SIL_Tick" in out


# ---------------------------------------------------------------------- the codec

# frame, counter (None = unprotected), field -> DBC signal for the tolerance
CASES: list[tuple[object, int | None, dict[str, str]]] = [
    (WasAngle(pot_voltage_V=2.34567, status=1), 0, {"pot_voltage_V": "PotVoltage"}),
    (TgwVehicle(ground_speed_kph=12.345), 15, {"ground_speed_kph": "GroundSpeed"}),
    (
        GuidanceSetPoint(target_angle_deg=-12.345, mode=2, test_voltage_V=-4.0005),
        7,
        {"target_angle_deg": "TargetAngle", "test_voltage_V": "TestVoltage"},
    ),
    (
        ValveCmd(duty_a_pct=40.04, duty_b_pct=99.96, enable=True),
        9,
        {"duty_a_pct": "DutyCoilA", "duty_b_pct": "DutyCoilB"},
    ),
    (
        AutosteerStatus(
            state=4, dtc=0xA5, angle_deg=-19.004, set_point_deg=45.0, input_voltage_V=-9.995
        ),
        3,
        {
            "angle_deg": "AngleMeasured",
            "set_point_deg": "AngleSetPoint",
            "input_voltage_V": "InputVoltage",
        },
    ),
    (SilTick(tick=2**32 - 1, flags=3, count=4, gap=2), None, {}),
    (SilAck(tick=123456, count=2), None, {}),
    (SilRequest(after_tick=0, kind=2), None, {}),
    (SilControl(command=2, reason=1), None, {}),
]


@pytest.mark.parametrize(("frame", "counter", "scaled"), CASES, ids=lambda c: type(c).__name__)
def test_round_trip_within_half_a_step(
    codec: Codec, frame: object, counter: int | None, scaled: dict[str, str]
) -> None:
    msg = codec.encode(frame, counter=counter, timestamp=0.25)
    name = codec.message_name(type(frame))
    message = codec.db.get_message_by_name(name)
    assert msg.arbitration_id == codec.frame_ids[name] == EXPECTED[name][0]
    assert not msg.is_extended_id
    assert msg.dlc == message.length == len(msg.data)
    decoded = codec.decode(msg)
    assert (decoded.name, decoded.counter, decoded.timestamp) == (name, counter, 0.25)
    assert decoded.crc_ok is (None if counter is None else True)
    assert type(decoded.frame) is type(frame)
    for f in fields(frame):
        sent, got = getattr(frame, f.name), getattr(decoded.frame, f.name)
        if f.name in scaled:
            half_step = message.get_signal_by_name(scaled[f.name]).scale / 2
            assert abs(got - sent) <= half_step * (1 + 1e-9), f.name
        else:
            assert got == sent and type(got) is type(sent), f.name


def test_frame_types_and_helpers(codec: Codec) -> None:
    assert codec.frame_types == (
        WasAngle,
        TgwVehicle,
        GuidanceSetPoint,
        ValveCmd,
        AutosteerStatus,
        AutosteerDiag,
        SilTick,
        SilAck,
        SilControl,
        SilRequest,
        UdsPhysReq,
        UdsFuncReq,
        UdsResp,
        XcpReq,
        XcpResp,
    )
    assert codec.cycle_time_s("SIL_Tick") == 0.010
    assert codec.cycle_time_s("TGW_Vehicle") == 0.100
    assert codec.protected("AS_ValveCmd") and not codec.protected("SIL_Ack")
    assert codec.data_id("WAS_Angle") is not None


@pytest.mark.parametrize(
    ("frame", "text"),
    [
        (
            WasAngle(pot_voltage_V=6.6),
            'WasAngle: Expected signal "PotVoltage" value smaller than or equal to 6.5 in '
            'message "WAS_Angle", but got 6.6.',
        ),
        (
            TgwVehicle(ground_speed_kph=-0.5),
            'TgwVehicle: Expected signal "GroundSpeed" value greater than or equal to 0 in '
            'message "TGW_Vehicle", but got -0.5.',
        ),
        (
            GuidanceSetPoint(target_angle_deg=45.5, mode=1, test_voltage_V=0.0),
            'GuidanceSetPoint: Expected signal "TargetAngle" value smaller than or equal to 45 '
            'in message "GUI_SetPoint", but got 45.5.',
        ),
        (
            GuidanceSetPoint(target_angle_deg=0.0, mode=3, test_voltage_V=0.0),
            'GuidanceSetPoint: Expected signal "GuidanceMode" value smaller than or equal to 2 '
            'in message "GUI_SetPoint", but got 3.',
        ),
        (
            ValveCmd(duty_a_pct=100.1, duty_b_pct=0.0, enable=True),
            'ValveCmd: Expected signal "DutyCoilA" value smaller than or equal to 100 in '
            'message "AS_ValveCmd", but got 100.1.',
        ),
        (
            AutosteerStatus(
                state=0, dtc=65536, angle_deg=0.0, set_point_deg=0.0, input_voltage_V=0.0
            ),
            'AutosteerStatus: Expected signal "AsDtc" value smaller than or equal to 65535 in '
            'message "AS_Status", but got 65536.',
        ),
        (
            AutosteerStatus(
                state=0, dtc=0, angle_deg=0.0, set_point_deg=0.0, input_voltage_V=-10.5
            ),
            'AutosteerStatus: Expected signal "InputVoltage" value greater than or equal to -10.24 '
            'in message "AS_Status", but got -10.5.',
        ),
        (
            ValveCmd(duty_a_pct=float("nan"), duty_b_pct=0.0, enable=True),
            'ValveCmd: expected a finite value for signal "DutyCoilA" in message '
            '"AS_ValveCmd", but got nan.',
        ),
    ],
    ids=["pot", "speed", "target", "mode", "duty", "dtc", "voltage", "nan"],
)
def test_out_of_range_raises_with_exact_text(codec: Codec, frame: object, text: str) -> None:
    with pytest.raises(CodecError) as info:
        codec.encode(frame, counter=0)
    assert str(info.value) == text


def test_e2e_vector_matches_an_independent_crc(codec: Codec) -> None:
    # AS_ValveCmd: enable, coil A 40.0 % = 400 = 0x190, coil B 0, counter 5:
    # byte 1 = 0x15, bytes 2-4 = 90 01 00 (bits 16..35), CRC over bytes 1..4 + data id.
    data_id = codec.data_id("AS_ValveCmd")
    assert data_id is not None
    msg = codec.encode(ValveCmd(duty_a_pct=40.0, duty_b_pct=0.0, enable=True), counter=5)
    body = bytes([0x15, 0x90, 0x01, 0x00])
    assert bytes(msg.data) == bytes([Crc8Autosar.calc(body + bytes([data_id]))]) + body


@pytest.mark.parametrize("byte", [0, 1, 3])
def test_corruption_detected_values_still_returned(codec: Codec, byte: int) -> None:
    frame = WasAngle(pot_voltage_V=1.5)
    good = codec.encode(frame, counter=4)
    data = bytearray(good.data)
    data[byte] ^= 0x02
    decoded = codec.decode(can.Message(arbitration_id=0x110, is_extended_id=False, data=data))
    assert decoded.crc_ok is False
    if byte in (0, 3):
        assert decoded.counter == 4
    if byte == 0:
        assert decoded.frame == frame


def test_same_frame_type_other_data_id_fails_the_crc(codec: Codec) -> None:
    # A WAS_Angle payload replayed under TGW_Vehicle's id (same length, other
    # E2EDataID) fails the CRC check: the data id separates the messages.
    msg = codec.encode(WasAngle(pot_voltage_V=1.0), counter=1)
    other = can.Message(arbitration_id=0x118, is_extended_id=False, data=msg.data)
    assert codec.decode(other).crc_ok is False


def test_cross_dbc_frames_are_rejected(codec: Codec) -> None:
    eps = bundled_codec("eps")
    with pytest.raises(CodecError) as info:
        eps.encode(ValveCmd(duty_a_pct=10.0, duty_b_pct=0.0, enable=True), counter=0)
    assert str(info.value) == (
        'frame type ValveCmd (message "AS_ValveCmd") is not in eps.dbc; expected one of '
        "TasTorque, InvRotor, VgwVehicle, MotorCmd, InvStatus, EcuStatus, EcuDiag, "
        "SilTick, SilAck, SilControl, SilRequest, UdsPhysReq, UdsFuncReq, UdsResp, XcpReq, "
        "XcpResp"
    )
    with pytest.raises(CodecError, match=r'^frame type TasTorque \(message "TAS_Torque"\) is not '):
        codec.encode(TasTorque(hand_torque_Nm=1.0), counter=0)
    with pytest.raises(CodecError, match=r"^frame type AutosteerStatus .* is not in eps\.dbc"):
        eps.message_name(AutosteerStatus)
    not_a_frame: Any = 3.0
    with pytest.raises(CodecError, match=r"^float is not a frame dataclass of the codec; "):
        codec.encode(not_a_frame)
    with pytest.raises(CodecError, match=r"^unknown frame id 0x0A0 \(standard\): not a message "):
        codec.decode(can.Message(arbitration_id=0xA0, is_extended_id=False, data=b"\x00" * 4))


EXTRA_MESSAGE_DBC = """VERSION ""

BS_:

BU_: TGW AS_ECU

BO_ 280 TGW_Vehicle: 4 TGW
 SG_ CRC : 0|8@1+ (1,0) [0|255] "-" AS_ECU
 SG_ Counter : 8|4@1+ (1,0) [0|15] "-" AS_ECU
 SG_ GroundSpeed : 16|16@1+ (0.01,0) [0|60] "km/h" AS_ECU

BO_ 300 TGW_Hitch: 1 TGW
 SG_ HitchPosition : 0|8@1+ (1,0) [0|100] "%" AS_ECU

BA_DEF_ BO_  "E2EDataID" INT 0 255;
BA_DEF_DEF_  "E2EDataID" 0;
BA_ "E2EDataID" BO_ 280 130;
"""


TGW_SPEC = FrameSpec("TGW_Vehicle", TgwVehicle, {"ground_speed_kph": "GroundSpeed"})


def test_unmapped_dbc_message_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "extra.dbc"
    path.write_text(EXTRA_MESSAGE_DBC, encoding="utf-8")
    with pytest.raises(CodecError) as info:
        Codec(path, [TGW_SPEC], system="tiny")
    assert str(info.value) == (
        'message "TGW_Hitch" of extra.dbc is not mapped by system "tiny"; '
        "expected a FrameSpec for every message of the DBC"
    )
    mapped_only = EXTRA_MESSAGE_DBC.split("BO_ 300")[0] + EXTRA_MESSAGE_DBC.split('"%" AS_ECU')[1]
    path.write_text(mapped_only, encoding="utf-8")
    assert Codec(path, [TGW_SPEC]).frame_types == (TgwVehicle,)
    # a spec whose message the DBC lacks
    with pytest.raises(CodecError) as info:
        Codec(path, [TGW_SPEC, *TRACTOR_FRAMES[:1]], system="tiny")
    assert str(info.value) == (
        'FrameSpec "WAS_Angle" (WasAngle) of system "tiny" names no message of extra.dbc'
    )

"""The compiled codec: MessageCodec, Matrix and the typed Codec's checks and errors.

Tiny fixture DBCs (written into tmp_path) cover what the bundled matrices do not:
Motorola signals, extended ids, CAN FD, IEEE floats, the E2E CRC at other bytes,
E2E attribute defaults, and every one-line error of the codec.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
from helpers import bundled_codec

from steer_sil.harness import systems
from steer_sil.harness.can.bench import bench_codec
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.can.database import CodecError, E2ESpec
from steer_sil.harness.can.e2e import profile2_crc
from steer_sil.harness.can.frames import FrameSpec
from steer_sil.harness.can.matrix import DecodedMessage, Matrix
from steer_sil.harness.can.message import MessageCodec
from steer_sil.harness.can.sil import (
    NO_TICK,
    REQUEST_FRAMES_MISSING,
    SIL_FRAMES,
    TICK_ANSWER,
    TICK_END,
    SilAck,
    SilControl,
    SilRequest,
    SilTick,
)
from steer_sil.harness.cli.commands.bench import codec_samples
from steer_sil.harness.systems.eps.frames import EPS_FRAMES, MotorCmd, TasTorque


def crc8_autosar_reference(data: bytes) -> int:
    """Bitwise CRC-8/AUTOSAR: poly 0x2F, init 0xFF, not reflected, xor-out 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


# ----------------------------------------------------------------------- fixtures

E2E_DEFS = """BA_DEF_ BO_  "E2EDataID" INT 0 255;
BA_DEF_ BO_  "E2EProfile" STRING ;
BA_DEF_ BO_  "E2ECRCSignal" STRING ;
BA_DEF_ BO_  "E2ECounterSignal" STRING ;
"""

# Motorola + extended id; CAN FD (64 bytes) with IEEE floats and the CRC in byte 3
# under DBC-wide attribute defaults; a Motorola E2E frame with the CRC in byte 7.
LAYOUTS_DBC = (
    """VERSION ""

BS_:

BU_: A B

BO_ 2566844926 ExtFrame: 8 A
 SG_ Speed : 7|16@0+ (0.01,0) [0|655.35] "km/h" B
 SG_ Temp : 23|10@0- (0.5,-40) [-296|215.5] "degC" B
 SG_ Flags : 29|3@0+ (1,0) [0|7] "-" B
 SG_ Mixed : 32|12@1- (1,100) [-1948|2147] "-" B
 SG_ Nib : 44|4@1+ (1,0) [0|0] "-" B
 SG_ Wide : 55|16@0+ (1,0) [0|0] "-" B

BO_ 1024 FdFrame: 64 A
 SG_ Low : 0|8@1+ (1,0) [0|255] "-" B
 SG_ Chk : 24|8@1+ (1,0) [0|255] "-" B
 SG_ Value32 : 32|32@1- (1,0) [-1000|1000] "-" B
 SG_ Alive : 87|4@0+ (1,0) [0|15] "-" B
 SG_ Value64 : 128|64@1- (2,1) [0|0] "-" B
 SG_ Wide40 : 192|40@1+ (3,0) [0|3298534883325] "-" B
 SG_ Tail : 503|16@0- (0.25,0) [-8192|8191.75] "-" B

BO_ 300 MotoE2E: 8 A
 SG_ Crc : 63|8@0+ (1,0) [0|255] "-" B
 SG_ Cnt : 7|4@0+ (1,0) [0|15] "-" B
 SG_ Level : 15|16@0- (0.1,0) [-3276.8|3276.7] "-" B
 SG_ On : 3|1@0+ (1,0) [0|1] "-" B

BA_DEF_ BO_  "VFrameFormat" ENUM  "StandardCAN","ExtendedCAN","reserved","J1939PG","reserved",\
"reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved",\
"StandardCAN_FD","ExtendedCAN_FD";
"""
    + E2E_DEFS
    + """BA_DEF_DEF_  "VFrameFormat" "StandardCAN";
BA_DEF_DEF_  "E2EDataID" 0;
BA_DEF_DEF_  "E2EProfile" "P02";
BA_DEF_DEF_  "E2ECRCSignal" "Chk";
BA_DEF_DEF_  "E2ECounterSignal" "Alive";
BA_ "VFrameFormat" BO_ 2566844926 1;
BA_ "VFrameFormat" BO_ 1024 14;
BA_ "E2EDataID" BO_ 1024 90;
BA_ "E2EDataID" BO_ 300 7;
BA_ "E2ECRCSignal" BO_ 300 "Crc";
BA_ "E2ECounterSignal" BO_ 300 "Cnt";
SIG_VALTYPE_ 1024 Value32 : 1;
SIG_VALTYPE_ 1024 Value64 : 2;
"""
)

# One protected message; {attrs} is replaced by the attribute lines of a test.
ONE_DBC = (
    """VERSION ""

BS_:

BU_: A B

BO_ 160 TAS_Torque: 4 A
 SG_ CRC : 0|8@1+ (1,0) [0|255] "-" B
 SG_ Counter : 8|4@1+ (1,0) [0|15] "-" B
 SG_ TAS_Status : 12|4@1+ (1,0) [0|1] "-" B
 SG_ HandTorque : 16|16@1- (0.001,0) [-20|20] "Nm" B

"""
    + E2E_DEFS
    + """BA_DEF_DEF_  "E2EDataID" 0;
BA_ "E2EDataID" BO_ 160 33;
{attrs}"""
)


@pytest.fixture(scope="module")
def layouts(tmp_path_factory: pytest.TempPathFactory) -> Matrix:
    path = tmp_path_factory.mktemp("dbc") / "layouts.dbc"
    path.write_text(LAYOUTS_DBC, encoding="utf-8")
    return Matrix(path)


@pytest.fixture(scope="module")
def eps() -> Matrix:
    return Matrix("eps")


def write(tmp_path: Path, text: str, name: str = "one.dbc") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# ------------------------------------------------------------------ MessageCodec


def test_message_codec_attributes(eps: Matrix) -> None:
    m = eps.message("ECU_MotorCmd")
    assert (m.name, m.frame_id, m.is_extended, m.is_fd, m.length) == (
        "ECU_MotorCmd",
        0x090,
        False,
        False,
        8,
    )
    assert (m.cycle_time_s, m.senders) == (0.001, ("EPS_ECU",))
    assert m.signal_names == (
        "CRC",
        "Counter",
        "InverterEnable",
        "IdsRef",
        "IqsRef",
        "FieldAngle",
        "FieldSpeed",
    )
    assert m.e2e == E2ESpec("P02", 17, "CRC", "Counter", 16)
    request = eps.message("SIL_Request")
    assert (request.cycle_time_s, request.e2e, request.senders) == (None, None, ("EPS_ECU",))


def test_decode_types_and_round_trip_with_e2e_keys(eps: Matrix) -> None:
    m = eps.message("ECU_Status")
    data = m.encode(
        {"EcuState": 2, "DTC": 0x2001, "SupportTorqueRef": -12.34, "MotorTorqueRef": 1.5},
        counter=9,
    )
    values = m.decode(data)
    assert values == {
        "CRC": data[0],
        "Counter": 9,
        "EcuState": 2,
        "DTC": 0x2001,
        "SupportTorqueRef": pytest.approx(-12.34),
        "MotorTorqueRef": pytest.approx(1.5),
    }
    assert [type(v) for v in values.values()] == [int, int, int, int, float, float]
    # a decoded dict (E2E signals included) encodes back to the same payload
    assert m.encode(values, counter=9) == data
    assert m.check(data) == (9, True)
    assert eps.message("SIL_Tick").check(bytes(16)) == (None, None)


def test_sign_recomputes_the_crc(eps: Matrix) -> None:
    m = eps.message("TAS_Torque")
    data = bytearray(m.encode({"TAS_Status": 0, "HandTorque": 1.5}, counter=3))
    data[2] ^= 0x10  # an edited value
    assert m.check(data) == (3, False)
    assert m.check(m.sign(data)) == (3, True)
    signed = m.sign(data, counter=12)
    assert m.check(signed) == (12, True)
    assert m.decode(signed)["HandTorque"] == m.decode(data)["HandTorque"]
    with pytest.raises(CodecError) as info:
        eps.message("SIL_Ack").sign(bytes(6))
    assert str(info.value) == 'message "SIL_Ack" of eps.dbc is not E2E protected'
    with pytest.raises(CodecError) as info:
        m.sign(data, counter=16)
    assert str(info.value) == 'message "TAS_Torque": expected a counter 0..15, got 16'
    with pytest.raises(CodecError) as info:
        m.sign(bytes(3))
    assert str(info.value) == (
        'cannot decode message "TAS_Torque": Wrong data size: 3 instead of 4 bytes'
    )


MOTOR = {"InverterEnable": 1, "IdsRef": 1.0, "IqsRef": -2.5, "FieldAngle": 0.0, "FieldSpeed": 4.0}


@pytest.mark.parametrize(
    ("change", "counter", "text"),
    [
        (
            {"IqsRef": -300.0},
            1,
            'Expected signal "IqsRef" value greater than or equal to -204.7 in message '
            '"ECU_MotorCmd", but got -300.0.',
        ),
        (
            {"FieldSpeed": 1023.5},
            1,
            'Expected signal "FieldSpeed" value smaller than or equal to 1023 in message '
            '"ECU_MotorCmd", but got 1023.5.',
        ),
        (
            {"IdsRef": math.nan},
            1,
            'expected a finite value for signal "IdsRef" in message "ECU_MotorCmd", but got nan.',
        ),
        (
            {"IdsRef": -math.inf},
            1,
            'expected a finite value for signal "IdsRef" in message "ECU_MotorCmd", '
            "but got -inf.",
        ),
        (
            {"IdsRef": "7"},
            1,
            "expected a number for signal \"IdsRef\" in message \"ECU_MotorCmd\", but got '7'.",
        ),
        ({"IqsRef": None}, 1, 'expected a number for signal "IqsRef" in message '
         '"ECU_MotorCmd", but got None.'),
        (
            {"Bogus": 1.0},
            1,
            'message "ECU_MotorCmd" has no signal(s) "Bogus"',
        ),
        (
            {},
            None,
            'message "ECU_MotorCmd" is E2E protected; expected a counter 0..15, got None',
        ),
        ({}, 16, 'message "ECU_MotorCmd": expected a counter 0..15, got 16'),
        ({}, 2.0, 'message "ECU_MotorCmd": expected a counter 0..15, got 2.0'),
    ],
    ids=["min", "max", "nan", "inf", "str", "none", "unknown", "no-counter", "counter-16",
         "counter-float"],
)  # fmt: skip
def test_message_encode_errors(
    eps: Matrix, change: dict[str, Any], counter: Any, text: str
) -> None:
    with pytest.raises(CodecError) as info:
        eps.message("ECU_MotorCmd").encode({**MOTOR, **change}, counter=counter)
    assert str(info.value) == text


def test_range_errors_are_worded_like_cantools(eps: Matrix) -> None:
    cm = eps.db.get_message_by_name("ECU_MotorCmd")
    for change in ({"IqsRef": -300.0}, {"IdsRef": 204.8}, {"InverterEnable": 2}):
        values = {**MOTOR, "CRC": 0, "Counter": 0, **change}
        with pytest.raises(cantools.database.EncodeError) as theirs:
            cm.encode(values, strict=True)
        with pytest.raises(CodecError) as ours:
            eps.message("ECU_MotorCmd").encode(values, counter=0)
        assert str(ours.value) == str(theirs.value)


def test_missing_signals_and_counter_on_unprotected(eps: Matrix) -> None:
    with pytest.raises(CodecError) as info:
        eps.message("ECU_MotorCmd").encode({"IdsRef": 1.0}, counter=0)
    assert str(info.value) == (
        'missing signal(s) "InverterEnable", "IqsRef", "FieldAngle", "FieldSpeed" for message '
        '"ECU_MotorCmd"'
    )
    with pytest.raises(CodecError) as info:
        eps.message("SIL_Control").encode({"SilCommand": 1, "SilReason": 0, "ControlRunId": 0},
                                          counter=1)
    assert str(info.value) == (
        'message "SIL_Control" is not E2E protected; expected counter None, got 1'
    )


def test_raw_range_when_the_dbc_has_no_bounds(layouts: Matrix) -> None:
    m = layouts.message("ExtFrame")
    good = {"Speed": 1.0, "Temp": 0.0, "Flags": 1, "Mixed": 0, "Nib": 15, "Wide": 65535}
    assert m.decode(m.encode(good))["Wide"] == 65535
    with pytest.raises(CodecError) as info:
        m.encode({**good, "Nib": 16})
    assert str(info.value) == (
        'Expected signal "Nib" raw value smaller than or equal to 15 in message "ExtFrame", '
        "but got 16 (value 16)."
    )
    with pytest.raises(CodecError) as info:
        m.encode({**good, "Wide": -1})
    assert str(info.value) == (
        'Expected signal "Wide" raw value greater than or equal to 0 in message "ExtFrame", '
        "but got -1 (value -1)."
    )


def test_decode_wrong_length(eps: Matrix) -> None:
    for fn in (eps.message("INV_Rotor").decode, eps.message("INV_Rotor").check):
        with pytest.raises(CodecError) as info:
            fn(bytes(8))
        assert str(info.value) == (
            'cannot decode message "INV_Rotor": Wrong data size: 8 instead of 6 bytes'
        )


# ----------------------------------------------- layouts against cantools (oracle)


@pytest.mark.parametrize("name", ["ExtFrame", "FdFrame", "MotoE2E"])
def test_layouts_match_cantools(layouts: Matrix, name: str) -> None:
    """Random payloads decode as cantools decodes them; re-encoding gives cantools' bytes."""
    m = layouts.message(name)
    cm = layouts.db.get_message_by_name(name)
    rng = random.Random(20240601)
    encoded = 0
    for _ in range(300):
        data = bytes(rng.randrange(256) for _ in range(m.length))
        ours, theirs = m.decode(data), cm.decode(data, decode_choices=False)
        assert list(ours) == list(theirs)
        for key, value in ours.items():
            other = theirs[key]
            assert type(value) is type(other), key
            assert value == other or (math.isnan(value) and math.isnan(other)), key
        counter = None if m.e2e is None else int(ours[m.e2e.counter_signal])
        try:
            payload = m.encode(ours, counter=counter)
        except CodecError:
            continue  # a random raw value outside the DBC range, or a non-finite float
        encoded += 1
        reference = bytearray(cm.encode(ours, scaling=True, strict=False))
        if m.e2e is not None:
            index = {"FdFrame": 3, "MotoE2E": 7}[name]
            reference[index] = profile2_crc(bytes(reference), m.e2e.data_id, index)
            assert m.check(payload) == (counter, True)
        assert payload == bytes(reference)
    assert encoded > 30


def test_crc_at_other_bytes_matches_the_bitwise_reference(layouts: Matrix) -> None:
    for name, index in (("FdFrame", 3), ("MotoE2E", 7)):
        m = layouts.message(name)
        assert m.e2e is not None
        data = m.sign(bytes(range(1, m.length + 1)))
        rest = data[:index] + data[index + 1 :]
        assert data[index] == crc8_autosar_reference(rest + bytes([m.e2e.data_id])), name
    assert layouts.message("FdFrame").e2e == E2ESpec("P02", 90, "Chk", "Alive", 16)
    assert layouts.message("MotoE2E").e2e == E2ESpec("P02", 7, "Crc", "Cnt", 16)


CRC_POSITIONS = [(n, k) for n in (2, 3, 4, 8) for k in range(n)] + [(64, k) for k in (1, 2, 62, 63)]


@pytest.mark.parametrize(("length", "crc_byte"), CRC_POSITIONS, ids=lambda c: str(c))
def test_generated_crc_at_every_byte(tmp_path: Path, length: int, crc_byte: int) -> None:
    """The generated CRC chain (pairs of bytes around the CRC byte) equals profile2_crc."""
    counter_byte = (crc_byte + 1) % length
    fd = (
        'BA_DEF_ BO_  "VFrameFormat" ENUM  "StandardCAN","ExtendedCAN","reserved","J1939PG",'
        + ",".join(['"reserved"'] * 10)
        + ',"StandardCAN_FD","ExtendedCAN_FD";\nBA_DEF_DEF_  "VFrameFormat" "StandardCAN";\n'
        'BA_ "VFrameFormat" BO_ 300 14;\n'
        if length > 8
        else ""
    )
    text = (
        f'VERSION ""\n\nBS_:\n\nBU_: A B\n\nBO_ 300 M: {length} A\n'
        f' SG_ CRC : {8 * crc_byte}|8@1+ (1,0) [0|255] "-" B\n'
        f' SG_ Counter : {8 * counter_byte}|4@1+ (1,0) [0|15] "-" B\n\n'
        + E2E_DEFS
        + fd
        + 'BA_DEF_DEF_  "E2EDataID" 0;\nBA_ "E2EDataID" BO_ 300 165;\n'
    )
    m = Matrix(write(tmp_path, text, "crc.dbc")).message("M")
    rng = random.Random(length * 100 + crc_byte)
    for _ in range(50):
        payload = bytes(rng.randrange(256) for _ in range(length))
        signed = m.sign(payload)  # the byte loop of profile2_crc
        assert signed[crc_byte] == profile2_crc(signed, 165, crc_byte)
        assert m.check(signed) == (signed[counter_byte] & 0x0F, True)  # the generated chain
        flipped = bytearray(signed)
        flipped[rng.randrange(length)] ^= rng.randrange(1, 256)
        assert m.check(flipped)[1] is False
        counter = rng.randrange(16)
        data = m.encode({}, counter=counter)  # the generated encoder's chain
        assert data[crc_byte] == profile2_crc(data, 165, crc_byte)
        assert m.check(data) == (counter, True)


def test_profile2_crc_check_value() -> None:
    # CRC-8/AUTOSAR check value 0xDF of "123456789": byte 0 skipped, "9" as the data id
    assert profile2_crc(b"\x00" + b"12345678", ord("9")) == 0xDF
    assert profile2_crc(b"1234" + b"\x00" + b"5678", ord("9"), crc_byte=4) == 0xDF


# ------------------------------------------------------------------------ Matrix


def test_matrix_extended_and_fd(layouts: Matrix) -> None:
    msg = layouts.encode(
        "ExtFrame",
        {"Speed": 123.45, "Temp": -20.5, "Flags": 5, "Mixed": -7, "Nib": 3, "Wide": 40000},
        timestamp=1.25,
    )
    assert (msg.arbitration_id, msg.is_extended_id, msg.is_fd, msg.dlc) == (
        0x18FEF1FE,
        True,
        False,
        8,
    )
    d = layouts.decode(msg)
    assert isinstance(d, DecodedMessage)
    assert (d.name, d.counter, d.crc_ok, d.timestamp) == ("ExtFrame", None, None, 1.25)
    assert d.signals["Speed"] == pytest.approx(123.45)
    assert (d.signals["Temp"], d.signals["Mixed"], d.signals["Wide"]) == (-20.5, -7, 40000)
    # the same id as a standard frame is another frame
    std = can.Message(arbitration_id=0x18FEF1FE & 0x7FF, is_extended_id=False, data=msg.data)
    assert layouts.lookup(std) is None
    fd = layouts.encode(
        "FdFrame",
        {"Low": 1, "Value32": -2.5, "Value64": 1e300, "Wide40": 3 * 12345678901, "Tail": -3.25},
        counter=11,
    )
    assert (fd.is_fd, fd.is_extended_id, fd.dlc, len(fd.data)) == (True, False, 64, 64)
    d = layouts.decode(fd)
    assert (d.counter, d.crc_ok) == (11, True)
    assert (d.signals["Value32"], d.signals["Value64"], d.signals["Tail"]) == (-2.5, 1e300, -3.25)
    assert d.signals["Wide40"] == 3 * 12345678901 and type(d.signals["Wide40"]) is int
    corrupted = can.Message(
        arbitration_id=0x400, is_fd=True, is_extended_id=False, data=bytes(fd.data[:-1]) + b"\x01"
    )
    assert layouts.decode(corrupted).crc_ok is False


def test_matrix_unknown_id_and_message(tmp_path: Path, eps: Matrix) -> None:
    with pytest.raises(CodecError) as info:
        eps.decode(can.Message(arbitration_id=0x18FEF1FE, is_extended_id=True, data=b""))
    assert str(info.value) == "unknown frame id 0x18FEF1FE (extended): not a message of eps.dbc"
    with pytest.raises(CodecError) as info:
        eps.message("ECU_MotorCmnd")
    assert str(info.value).startswith(
        "unknown message 'ECU_MotorCmnd' in eps.dbc; expected one of ['ECU_Diag', 'ECU_MotorCmd', "
    )
    # a large matrix: the closest names, not all of them
    body = "".join(
        f'BO_ {100 + i} Msg{i:03d}: 1 A\n SG_ S{i} : 0|8@1+ (1,0) [0|255] "-" B\n\n'
        for i in range(30)
    )
    big = Matrix(write(tmp_path, f'VERSION ""\n\nBS_:\n\nBU_: A B\n\n{body}', "big.dbc"))
    with pytest.raises(CodecError) as info:
        big.message("Msg0x7")
    assert str(info.value) == (
        "unknown message 'Msg0x7' in big.dbc; closest ['Msg027', 'Msg017', 'Msg007']"
    )
    with pytest.raises(CodecError) as info:
        big.message("Zzz")
    assert str(info.value) == "unknown message 'Zzz' in big.dbc; 30 messages"
    with pytest.raises(CodecError) as info:
        big.decode(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x00"))
    assert str(info.value) == "unknown frame id 0x7FF (standard): not a message of big.dbc"


def test_matrix_from_a_loaded_database(eps: Matrix) -> None:
    m = Matrix(eps.db)
    assert (m.path, m.source) == (None, 'database "eps"')
    assert list(m.messages) == list(eps.messages)
    assert m.nodes == ("TAS", "INV", "VGW", "EPS_ECU", "SIL", "TESTER", "CALTOOL")
    assert m.senders("SIL_Tick") == ("SIL",)
    assert (m.protected("TAS_Torque"), m.data_id("TAS_Torque"), m.data_id("SIL_Ack")) == (
        True,
        33,
        None,
    )
    assert m.cycle_time_s("VGW_Vehicle") == 0.010
    typed = Codec(m, EPS_FRAMES + SIL_FRAMES, system="eps-copy")
    assert typed.matrix is m and typed.path is None
    with pytest.raises(TypeError, match="frames"):
        Codec(m)  # type: ignore[call-arg]  # the frames are the system's: no default


# ------------------------------------------------------------- E2E attribute errors


@pytest.mark.parametrize(
    ("attrs", "text"),
    [
        (
            'BA_ "E2EProfile" BO_ 160 "P05";\n',
            'message "TAS_Torque" of one.dbc has E2EProfile "P05"; expected one of P02 '
            "(the profiles implemented)",
        ),
        (
            'BA_ "E2ECRCSignal" BO_ 160 "Checksum";\n',
            'message "TAS_Torque" of one.dbc has an E2EDataID but no signal "Checksum" '
            "(E2ECRCSignal)",
        ),
        (
            'BA_ "E2ECounterSignal" BO_ 160 "Alive";\n',
            'message "TAS_Torque" of one.dbc has an E2EDataID but no signal "Alive" '
            "(E2ECounterSignal)",
        ),
        (
            'BA_ "E2ECounterSignal" BO_ 160 "CRC";\n',
            'message "TAS_Torque" of one.dbc: E2ECRCSignal and E2ECounterSignal both name "CRC"',
        ),
        (
            'BA_ "E2ECRCSignal" BO_ 160 "HandTorque";\n',
            'E2E CRC signal "HandTorque" of message "TAS_Torque" of one.dbc is not an unsigned '
            "byte-aligned 8-bit signal with scale 1 and offset 0",
        ),
        (
            'BA_ "E2ECounterSignal" BO_ 160 "HandTorque";\n',
            'E2E counter signal "HandTorque" of message "TAS_Torque" of one.dbc is not an '
            "unsigned integer signal with scale 1 and offset 0",
        ),
    ],
    ids=["profile", "no-crc", "no-counter", "same", "crc-layout", "counter-layout"],
)
def test_e2e_attribute_errors(tmp_path: Path, attrs: str, text: str) -> None:
    path = write(tmp_path, ONE_DBC.format(attrs=attrs))
    with pytest.raises(CodecError) as info:
        Matrix(path)
    assert str(info.value) == text


def test_e2e_data_id_range(tmp_path: Path) -> None:
    path = write(tmp_path, ONE_DBC.format(attrs="").replace("BO_ 160 33;", "BO_ 160 300;"))
    with pytest.raises(CodecError) as info:
        Matrix(path)
    assert str(info.value) == 'message "TAS_Torque" of one.dbc has E2EDataID 300; expected 0..255'


def test_e2e_defaults_without_attribute_definitions(tmp_path: Path) -> None:
    # a third-party DBC that only knows E2EDataID: the built-in defaults P02/CRC/Counter
    text = ONE_DBC.format(attrs="").replace(E2E_DEFS, 'BA_DEF_ BO_  "E2EDataID" INT 0 255;\n')
    m = Matrix(write(tmp_path, text)).message("TAS_Torque")
    assert m.e2e == E2ESpec("P02", 33, "CRC", "Counter", 16)
    # a message without an explicit E2EDataID is unprotected even with a default
    unprotected = text.replace('BA_ "E2EDataID" BO_ 160 33;\n', "")
    assert Matrix(write(tmp_path, unprotected, "plain.dbc")).message("TAS_Torque").e2e is None


def test_multiplexed_message_is_not_supported(tmp_path: Path) -> None:
    text = """VERSION ""

BS_:

BU_: A B

BO_ 200 Muxed: 2 A
 SG_ Sel M : 0|8@1+ (1,0) [0|1] "-" B
 SG_ V0 m0 : 8|8@1+ (1,0) [0|255] "-" B
 SG_ V1 m1 : 8|8@1+ (1,0) [0|255] "-" B
"""
    with pytest.raises(CodecError) as info:
        Matrix(write(tmp_path, text, "mux.dbc"))
    assert str(info.value) == 'message "Muxed" of mux.dbc is multiplexed: not supported'


# --------------------------------------------------------------- typed Codec errors

TAS_FIELDS = {"hand_torque_Nm": "HandTorque", "status": "TAS_Status"}


@dataclass(frozen=True, slots=True)
class Torque:
    hand_torque_Nm: float
    status: int = 0


@dataclass(frozen=True, slots=True)
class TorqueText:
    hand_torque_Nm: str
    status: int = 0


@dataclass(frozen=True, slots=True)
class TorqueCount:
    hand_torque_Nm: int
    status: int = 0


@dataclass(frozen=True, slots=True)
class TorqueExtra:
    hand_torque_Nm: float
    status: int
    spare: float


class NotADataclass:
    hand_torque_Nm: float


def typed_error(tmp_path: Path, specs: list[FrameSpec], dbc_text: str | None = None) -> str:
    path = write(tmp_path, dbc_text or ONE_DBC.format(attrs=""))
    with pytest.raises(CodecError) as info:
        Codec(path, specs, system="tiny")
    return str(info.value)


@pytest.mark.parametrize(
    ("specs", "text"),
    [
        (
            [FrameSpec("TAS_Torque", Torque, {"hand_torque_Nm": "HandTorque"})],
            'field "status" of Torque has no signal in FrameSpec "TAS_Torque"',
        ),
        (
            [FrameSpec("TAS_Torque", TorqueExtra, {**TAS_FIELDS, "spare": "HandTorque"})],
            'FrameSpec "TAS_Torque" maps fields "hand_torque_Nm" and "spare" to the same '
            'signal "HandTorque"',
        ),
        (
            [FrameSpec("TAS_Torque", Torque, {**TAS_FIELDS, "nope": "HandTorque"})],
            'FrameSpec "TAS_Torque" maps "nope", which is not a field of Torque',
        ),
        (
            [FrameSpec("TAS_Torque", Torque, {"hand_torque_Nm": "HandTorque", "status": "CRC"})],
            'FrameSpec "TAS_Torque" maps field "status" to the E2E signal "CRC"; the codec '
            "fills it",
        ),
        (
            [FrameSpec("TAS_Torque", Torque, {"hand_torque_Nm": "Torque", "status": "TAS_Status"})],
            'FrameSpec "TAS_Torque" maps field "hand_torque_Nm" of Torque to signal "Torque", '
            'which is not in message "TAS_Torque" of one.dbc',
        ),
        (
            [FrameSpec("TAS_Torque", TorqueText, TAS_FIELDS)],
            'field "hand_torque_Nm" of TorqueText has type str; expected float, int or bool',
        ),
        (
            [FrameSpec("TAS_Torque", TorqueCount, TAS_FIELDS)],
            'field "hand_torque_Nm" of TorqueCount is int but signal "HandTorque" of message '
            '"TAS_Torque" has scale 0.001 and offset 0; expected integers',
        ),
        (
            [FrameSpec("TAS_Torque", NotADataclass, TAS_FIELDS)],
            "FrameSpec \"TAS_Torque\": <class 'test_codec_compiled.NotADataclass'> is not a "
            "dataclass type",
        ),
        (
            [FrameSpec("TAS_Torque", Torque, TAS_FIELDS, wrap=("angle",))],
            'FrameSpec "TAS_Torque" wraps "angle", which is not one of its fields',
        ),
        (
            [FrameSpec("TAS_Torque", Torque, TAS_FIELDS, wrap=("hand_torque_Nm",))],
            'angle signal "HandTorque" in message "TAS_Torque" is signed, float or offset; '
            "expected an unsigned integer signal with offset 0",
        ),
        (
            [FrameSpec("TAS_Torque", Torque, TAS_FIELDS, wrap=("status",))],
            'angle signal "TAS_Status" in message "TAS_Torque" has scale 1; expected '
            f"2π/16 = {math.tau / 16}",
        ),
        (
            [FrameSpec("TAS_Torque", Torque, TAS_FIELDS), FrameSpec("TAS_Torque", TasTorque,
                                                                    TAS_FIELDS)],
            'message "TAS_Torque" is mapped twice by system "tiny"',
        ),
        (
            [FrameSpec("TAS_Torque", Torque, TAS_FIELDS), FrameSpec("INV_Rotor", Torque,
                                                                    TAS_FIELDS)],
            'frame type Torque is mapped twice by system "tiny" (messages "TAS_Torque" and '
            '"INV_Rotor")',
        ),
    ],
    ids=["field-unmapped", "same-signal", "not-a-field", "e2e-signal", "signal-missing",
         "field-type", "int-field", "not-dataclass", "wrap-unknown", "wrap-signed",
         "wrap-scale", "message-twice", "type-twice"],
)  # fmt: skip
def test_typed_codec_construction_errors(tmp_path: Path, specs: list[FrameSpec], text: str) -> None:
    assert typed_error(tmp_path, specs) == text


def test_unmapped_dbc_signal(tmp_path: Path) -> None:
    text = (
        ONE_DBC.format(attrs="")
        .replace(
            ' SG_ HandTorque : 16|16@1- (0.001,0) [-20|20] "Nm" B\n',
            ' SG_ HandTorque : 16|16@1- (0.001,0) [-20|20] "Nm" B\n'
            ' SG_ Spare : 32|8@1+ (1,0) [0|255] "-" B\n',
        )
        .replace("TAS_Torque: 4 A", "TAS_Torque: 5 A")
    )
    assert typed_error(tmp_path, [FrameSpec("TAS_Torque", Torque, TAS_FIELDS)], text) == (
        'signal "Spare" of message "TAS_Torque" in one.dbc is not mapped by FrameSpec '
        '"TAS_Torque" (Torque)'
    )


def test_extended_ids_rejected_for_typed_frames(tmp_path: Path) -> None:
    text = ONE_DBC.format(attrs="").replace("BO_ 160 TAS_Torque", "BO_ 2147483808 TAS_Torque")
    text = text.replace("BO_ 160 33;", "BO_ 2147483808 33;")
    assert typed_error(tmp_path, [FrameSpec("TAS_Torque", Torque, TAS_FIELDS)], text) == (
        'message "TAS_Torque" has an extended id 0xA0; expected 11-bit ids only'
    )


def test_typed_encode_of_a_non_number(tmp_path: Path) -> None:
    codec = Codec(write(tmp_path, ONE_DBC.format(attrs="")), [FrameSpec("TAS_Torque", Torque,
                                                                        TAS_FIELDS)])  # fmt: skip
    bad: Any = Torque(hand_torque_Nm=None)  # type: ignore[arg-type]
    with pytest.raises(CodecError) as info:
        codec.encode(bad, counter=0)
    assert str(info.value) == (
        'Torque: expected a number for signal "HandTorque" in message "TAS_Torque", but got None.'
    )


# ------------------------------------------------------------ saturation and range


def test_saturating_spec_clips_finite_values_only() -> None:
    specs = [
        FrameSpec(s.message, s.type, s.fields, s.wrap, saturate=s.type is TasTorque)
        for s in EPS_FRAMES + SIL_FRAMES
    ]
    codec = Codec("eps", specs, system="eps-saturating")
    assert codec.range("TAS_Torque", "hand_torque_Nm") == (-20.0, 20.0)
    assert codec.range("SIL_Tick", "gap") == (0.0, 65535.0)
    for value, expected in ((25.0, 20.0), (-1e9, -20.0), (math.inf, 20.0), (3.25, 3.25)):
        frame = codec.decode(codec.encode(TasTorque(value), counter=0)).frame
        assert frame == TasTorque(expected), value
    with pytest.raises(CodecError) as info:
        codec.encode(TasTorque(math.nan), counter=0)
    assert str(info.value) == (
        'TasTorque: expected a finite value for signal "HandTorque" in message "TAS_Torque", '
        "but got nan."
    )
    # the other frames still raise
    with pytest.raises(CodecError, match=r'^MotorCmd: Expected signal "IqsRef" value smaller'):
        codec.encode(MotorCmd(0.0, 300.0, 0.0, 0.0, True), counter=0)
    # a bundled (non-saturating) codec raises for the same torque
    with pytest.raises(CodecError, match=r'^TasTorque: Expected signal "HandTorque" value'):
        bundled_codec("eps").encode(TasTorque(25.0), counter=0)


def test_range_errors() -> None:
    codec = bundled_codec("eps")
    assert codec.range("ECU_MotorCmd", "iqs_ref_A") == (-204.7, 204.7)
    with pytest.raises(CodecError, match=r"^unknown message 'Nope' in eps.dbc"):
        codec.range("Nope", "x")
    with pytest.raises(CodecError) as info:
        codec.range("TAS_Torque", "torque")
    assert str(info.value) == (
        "message \"TAS_Torque\" has no field 'torque'; expected one of ['hand_torque_Nm', 'status']"
    )


# --------------------------------------------------------------- frames and SIL


@dataclass(frozen=True, slots=True)
class CheckedTorque:
    """A frame type with a __post_init__: the decoder must call its constructor."""

    hand_torque_Nm: float
    status: int = 0

    def __post_init__(self) -> None:
        if self.hand_torque_Nm < 0:
            raise ValueError(f"expected a torque >= 0, got {self.hand_torque_Nm}")


def test_post_init_of_a_frame_type_runs_on_decode(tmp_path: Path) -> None:
    codec = Codec(write(tmp_path, ONE_DBC.format(attrs="")), [FrameSpec("TAS_Torque",
                  CheckedTorque, TAS_FIELDS)])  # fmt: skip
    assert codec.decode(codec.encode(CheckedTorque(2.0), counter=1)).frame == CheckedTorque(2.0)
    m = codec.matrix.message("TAS_Torque")
    data = m.encode({"TAS_Status": 0, "HandTorque": -1.0}, counter=1)
    with pytest.raises(ValueError, match=r"^expected a torque >= 0, got -1.0$"):
        codec.decode(can.Message(arbitration_id=0xA0, is_extended_id=False, data=data))


def test_sil_frames_of_the_lockstep_protocol() -> None:
    codec = bundled_codec("eps")
    tick = SilTick(tick=41, flags=TICK_ANSWER | TICK_END, count=5, gap=3, digest=0x12345678,
                   run=0xBEEF)
    msg = codec.encode(tick)
    # flags in bits 32-35, the protocol version (3) in 36-39, the digest in bytes 8-11,
    # the RunId in bytes 12-13, bytes 14-15 reserved
    assert bytes(msg.data) == bytes([41, 0, 0, 0, 0x33, 5, 3, 0, 0x78, 0x56, 0x34, 0x12,
                                     0xEF, 0xBE, 0, 0])
    assert msg.is_fd and msg.dlc == 16
    assert codec.decode(msg).frame == tick
    ack = SilAck(tick=7, count=2, digest=0xCAFEF00D, run=0xBEEF)
    msg = codec.encode(ack)
    assert bytes(msg.data) == bytes([7, 0, 0, 0, 2, 0x30, 0x0D, 0xF0, 0xFE, 0xCA, 0xEF, 0xBE])
    assert codec.decode(msg).frame == ack
    request = SilRequest(after_tick=NO_TICK, kind=REQUEST_FRAMES_MISSING, run=0xBEEF)
    msg = codec.encode(request)
    assert (msg.arbitration_id, bytes(msg.data)) == (0x7F3, b"\xff\xff\xff\xff\x01\xef\xbe")
    assert codec.decode(msg).frame == request
    control = SilControl(command=2, reason=1, run=0xBEEF)
    assert bytes(codec.encode(control).data) == b"\x02\x01\xef\xbe"
    with pytest.raises(CodecError, match=r'^SilRequest: Expected signal "RequestKind" value '):
        codec.encode(SilRequest(after_tick=0, kind=0))


def test_frame_specs_are_read_only() -> None:
    spec = EPS_FRAMES[0]
    fields: Any = spec.fields
    with pytest.raises(TypeError):
        fields["hand_torque_Nm"] = "X"
    for name in ("ebus", "eps", "tractor"):  # every bundled system's codec has the SIL frames
        codec = systems.codec_for(systems.get(name))
        assert all(codec.frame_id(spec.message) for spec in SIL_FRAMES)


def test_codec_compiles_once_per_spec() -> None:
    codec = bundled_codec("eps")
    assert isinstance(codec.matrix.message("TAS_Torque"), MessageCodec)
    assert repr(codec) == "Codec('eps.dbc', system='eps')"
    assert repr(codec.matrix) == "Matrix('eps.dbc', 16 messages)"


# -------------------------------------------------------------------------- bench


def test_bench_codec_figures() -> None:
    result = bench_codec(codec_samples(), repeat=3, number=300)
    assert (result["repeat"], result["number"]) == (3, 300)
    assert set(result["frames"]) == {"ECU_MotorCmd", "AS_Status"}
    for figures in result["frames"].values():
        assert 0 < figures["compiled_us"] < figures["cantools_us"]
        assert figures["speedup"] == pytest.approx(figures["cantools_us"] / figures["compiled_us"])
    assert result["compiled_us"] == max(f["compiled_us"] for f in result["frames"].values())
    with pytest.raises(ValueError, match=r"^expected repeat >= 1 and number >= 1, got 0 and 5$"):
        bench_codec(codec_samples(), repeat=0, number=5)


def test_doctests() -> None:
    import doctest

    import steer_sil.harness.can.bench
    import steer_sil.harness.can.frames

    assert doctest.testmod(steer_sil.harness.can.frames).failed == 0
    assert doctest.testmod(steer_sil.harness.can.bench).failed == 0

"""The one codec between typed frame dataclasses and CAN frames of the DBC.

Everything outside this module works with the frozen dataclasses below; only
this module knows DBC message and signal names. Encoding and decoding go
through cantools, strictly (range checks on encode, exact length on decode);
no byte is packed by hand.

E2E protection (AUTOSAR E2E Profile 2 style) of the protected messages (those
with an explicit ``E2EDataID`` attribute in the DBC): signal ``CRC`` is byte 0,
signal ``Counter`` is the low nibble of byte 1 (alive counter 0..15). The CRC
is CRC-8/AUTOSAR (SAE-J1850 0x2F polynomial, init 0xFF, xor-out 0xFF, check
value 0xDF) over payload bytes 1..n-1 followed by the one-byte data id, as
computed by :func:`cantools.autosar.apply_profile2_crc`. Deviation from the
full profile: one data id per message instead of a 16-entry data id list
indexed by the counter.

The mapping table between DBC messages and dataclasses is global for all
matrices (``eps``, ``tractor``): a :class:`Codec` uses the rows whose message is
in its DBC, rejects a DBC message without a row, and refuses to encode a frame
whose message is in another matrix (``ValveCmd`` with the ``eps`` codec).

Units of the dataclass fields are in their names (``_Nm``, ``_rad_s``, ...).

Timing (measured on the development machine, CPython 3.11, cantools 45.1,
python-can 4.6; mean of 20 000 calls, encode + decode of one frame):
``ECU_MotorCmd`` (8 bytes, E2E) 13 + 9 = 22 µs, ``EcuStatus`` 21 µs,
``INV_Rotor`` 18 µs, ``TAS_Torque`` (4 bytes, E2E) 9 + 6 = 15 µs,
``SIL_Tick``/``SIL_Ack`` (unprotected) 5-7 µs; i.e. about 0.1 ms for the 3-6
frames of one 1 ms tick. Tractor (re-measured the same way, min of 3 runs):
``AS_Status`` (8 bytes, E2E) 13 + 9 = 22 µs, ``GUI_SetPoint`` 18 µs,
``AS_ValveCmd`` 17 µs, ``WAS_Angle`` 15 µs, ``TGW_Vehicle`` 14 µs; about
0.1 ms per 10 ms ECU period. The cost is mostly cantools' strict range check and
``can.Message`` construction; message objects, data ids and angle scales are
looked up once per frame type at construction.

Examples
--------
>>> codec = Codec()
>>> msg = codec.encode(TasTorque(hand_torque_Nm=1.5), counter=3)
>>> hex(msg.arbitration_id), msg.dlc
('0xa0', 4)
>>> d = codec.decode(msg)
>>> d.name, d.frame, d.counter, d.crc_ok
('TAS_Torque', TasTorque(hand_torque_Nm=1.5, status=0), 3, True)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeAlias

import can
import cantools
from cantools.autosar import apply_profile2_crc, compute_profile2_crc

from steer_sil import dbc as _dbc

__all__ = [
    "AutosteerStatus",
    "Codec",
    "CodecError",
    "Decoded",
    "EcuStatus",
    "Frame",
    "GuidanceSetPoint",
    "InvRotor",
    "InvStatus",
    "MotorCmd",
    "SilAck",
    "SilControl",
    "SilTick",
    "TasTorque",
    "TgwVehicle",
    "ValveCmd",
    "VgwVehicle",
    "WasAngle",
    "load_database",
]

CRC_SIGNAL = "CRC"
COUNTER_SIGNAL = "Counter"
DATA_ID_ATTRIBUTE = "E2EDataID"
_E2E_SIGNALS = frozenset({CRC_SIGNAL, COUNTER_SIGNAL})


class CodecError(ValueError):
    """A frame cannot be encoded or decoded, or the DBC does not fit the codec."""


# --------------------------------------------------------------------------- frames


@dataclass(frozen=True, slots=True)
class TasTorque:
    """``TAS_Torque``: hand torque from the torque/angle sensor.

    Attributes
    ----------
    hand_torque_Nm : float
        Hand torque on the torsion bar, N·m, -20..20.
    status : int
        Sensor status, 0 ok, 1 fault.
    """

    hand_torque_Nm: float
    status: int = 0


@dataclass(frozen=True, slots=True)
class InvRotor:
    """``INV_Rotor``: mechanical rotor speed and angle of the servo motor.

    Attributes
    ----------
    rotor_speed_rad_s : float
        Mechanical rotor speed, rad/s, -650..650.
    rotor_angle_rad : float
        Mechanical rotor angle, rad; any value, wrapped into [0, 2π) on encode.
    inverter_state : int
        0 off, 1 running, 2 fault-off.
    """

    rotor_speed_rad_s: float
    rotor_angle_rad: float
    inverter_state: int


@dataclass(frozen=True, slots=True)
class VgwVehicle:
    """``VGW_Vehicle``: vehicle speed and steering wheel angle from the gateway.

    Attributes
    ----------
    vehicle_speed_kph : float
        Vehicle speed, km/h, 0..300.
    steering_wheel_angle_deg : float
        Steering wheel angle, degrees, -3000..3000.
    """

    vehicle_speed_kph: float
    steering_wheel_angle_deg: float


@dataclass(frozen=True, slots=True)
class MotorCmd:
    """``ECU_MotorCmd``: field-oriented current command to the inverter.

    Attributes
    ----------
    ids_ref_A : float
        Field-forming stator current reference i*_ds, A, -204.7..204.7.
    iqs_ref_A : float
        Torque-forming stator current reference i*_qs, A, -204.7..204.7.
    field_angle_rad : float
        Electrical rotor-field angle, rad; any value, wrapped into [0, 2π) on encode.
    field_speed_rad_s : float
        Electrical rotor-field speed, rad/s, -1023..1023.
    enable : bool
        Power stage enabled.
    """

    ids_ref_A: float
    iqs_ref_A: float
    field_angle_rad: float
    field_speed_rad_s: float
    enable: bool


@dataclass(frozen=True, slots=True)
class InvStatus:
    """``INV_Status``: measured currents, DC link voltage and faults of the inverter.

    Attributes
    ----------
    ids_A : float
        Measured stator current i_ds in the rotor-field frame, A.
    iqs_A : float
        Measured stator current i_qs in the rotor-field frame, A.
    dc_voltage_V : float
        DC link voltage, V, 0..25.5.
    inverter_state : int
        0 off, 1 running, 2 fault-off.
    fault_bits : int
        Bit0 command timeout, bit1 command CRC error, bit2 command counter
        error, bit3 overcurrent, bit4 voltage limit active.
    """

    ids_A: float
    iqs_A: float
    dc_voltage_V: float
    inverter_state: int
    fault_bits: int


@dataclass(frozen=True, slots=True)
class EcuStatus:
    """``ECU_Status``: ECU state, DTC bits and torque references.

    Attributes
    ----------
    state : int
        0 INIT, 1 FLUX_BUILD, 2 ASSIST, 3 RAMP_DOWN, 4 FAULT, 5 ASSIST_OFF.
    dtc : int
        Diagnostic bits (see the DBC comment of signal ``DTC``).
    support_torque_ref_Nm : float
        Support torque reference M*_E on the pinion/column side, N·m, -300..300.
    motor_torque_ref_Nm : float
        Motor torque reference m*_E at the rotor, N·m, -30..30.
    """

    state: int
    dtc: int
    support_torque_ref_Nm: float
    motor_torque_ref_Nm: float


@dataclass(frozen=True, slots=True)
class SilTick:
    """``SIL_Tick``: lockstep base tick of the harness.

    Attributes
    ----------
    tick : int
        Tick index, 0..2**32-1.
    flags : int
        Bit0 retransmission, bit1 end of run.
    """

    tick: int
    flags: int = 0


@dataclass(frozen=True, slots=True)
class SilAck:
    """``SIL_Ack``: the ECU has processed tick ``tick``."""

    tick: int


@dataclass(frozen=True, slots=True)
class SilControl:
    """``SIL_Control``: scenario control.

    Attributes
    ----------
    command : int
        0 NONE, 1 START, 2 STOP, 3 ABORT.
    reason : int
        0 NONE, 1 END_OF_SCENARIO, 2 USER_INTERRUPT, 3 PEER_LOST, 4 ERROR.
    """

    command: int
    reason: int = 0


# ------------------------------------------------------------------ tractor frames


@dataclass(frozen=True, slots=True)
class WasAngle:
    """``WAS_Angle``: raw potentiometer voltage of the wheel-angle sensor (tractor).

    Attributes
    ----------
    pot_voltage_V : float
        Potentiometer voltage, V, 0..6.5 (actuator displacement
        L = 43.365 mm/V · V + 100.605 mm, paper 002).
    status : int
        Sensor status, 0 ok, 1 fault.
    """

    pot_voltage_V: float
    status: int = 0


@dataclass(frozen=True, slots=True)
class TgwVehicle:
    """``TGW_Vehicle``: ground speed from the tractor gateway.

    Attributes
    ----------
    ground_speed_kph : float
        Ground speed, km/h, 0..60.
    """

    ground_speed_kph: float


@dataclass(frozen=True, slots=True)
class GuidanceSetPoint:
    """``GUI_SetPoint``: guidance set point from the SIL/guidance node (tractor).

    Attributes
    ----------
    target_angle_deg : float
        Target Ackermann angle θ_a, degrees, -45..45, positive = left turn.
    mode : int
        0 OFF, 1 CLOSED_LOOP, 2 OPEN_LOOP_TEST.
    test_voltage_V : float
        Open-loop steering input voltage u, V, -10..10, positive = steer left.
    """

    target_angle_deg: float
    mode: int
    test_voltage_V: float


@dataclass(frozen=True, slots=True)
class ValveCmd:
    """``AS_ValveCmd``: PWM duties of the dual-coil steering valve (tractor).

    Attributes
    ----------
    duty_a_pct : float
        Duty of coil A (steers right, θ_a decreasing), %, 0..100, step 0.1 %.
    duty_b_pct : float
        Duty of coil B (steers left, θ_a increasing), %, 0..100, step 0.1 %.
    enable : bool
        Driver card may energise the coils.
    """

    duty_a_pct: float
    duty_b_pct: float
    enable: bool


@dataclass(frozen=True, slots=True)
class AutosteerStatus:
    """``AS_Status``: autosteer ECU state, diagnostics, angles and input voltage.

    Attributes
    ----------
    state : int
        0 INIT, 1 STANDBY, 2 CLOSED_LOOP, 3 OPEN_LOOP_TEST, 4 SAFE_STATE.
    dtc : int
        Diagnostic bits, 0..255 (8 bits: the 8-byte frame has no room for 16).
    angle_deg : float
        Measured Ackermann angle, degrees, -81.91..81.91, step 0.01.
    set_point_deg : float
        Ackermann angle set point, degrees, -81.91..81.91, step 0.01.
    input_voltage_V : float
        Equivalent input voltage u = 10 V · (duty B − duty A) commanded, V,
        -10..10, step 0.01 V (the step of the 0.1 % duty resolution).
    """

    state: int
    dtc: int
    angle_deg: float
    set_point_deg: float
    input_voltage_V: float


Frame: TypeAlias = (
    TasTorque
    | InvRotor
    | VgwVehicle
    | MotorCmd
    | InvStatus
    | EcuStatus
    | SilTick
    | SilAck
    | SilControl
    | WasAngle
    | TgwVehicle
    | GuidanceSetPoint
    | ValveCmd
    | AutosteerStatus
)
"""Any of the frame dataclasses."""


@dataclass(frozen=True, slots=True)
class Decoded:
    """A decoded CAN frame.

    Attributes
    ----------
    frame : Frame
        The typed values (also when the CRC is bad: the receiver decides).
    name : str
        DBC message name.
    counter : int or None
        E2E alive counter, None for unprotected messages.
    crc_ok : bool or None
        E2E CRC check result, None for unprotected messages.
    timestamp : float
        Timestamp of the CAN message, s.
    """

    frame: Frame
    name: str
    counter: int | None
    crc_ok: bool | None
    timestamp: float


# --------------------------------------------------------------- the mapping table

_Signals = dict[str, Any]


@dataclass(frozen=True, slots=True)
class _Mapping:
    message: str
    frame_type: type[Any]
    to_signals: Callable[[Any], _Signals]
    from_signals: Callable[[Mapping[str, Any]], Any]
    wrapped_angles: tuple[str, ...] = ()


# The one table between DBC messages and dataclasses, global for all matrices (eps,
# tractor, ...; a Codec uses the rows whose message is in its DBC). Signal names
# appear only here.
_TABLE: tuple[_Mapping, ...] = (
    _Mapping(
        "TAS_Torque",
        TasTorque,
        lambda f: {"HandTorque": f.hand_torque_Nm, "TAS_Status": f.status},
        lambda s: TasTorque(hand_torque_Nm=s["HandTorque"], status=int(s["TAS_Status"])),
    ),
    _Mapping(
        "INV_Rotor",
        InvRotor,
        lambda f: {
            "RotorSpeed": f.rotor_speed_rad_s,
            "RotorAngle": f.rotor_angle_rad,
            "InverterState": f.inverter_state,
        },
        lambda s: InvRotor(
            rotor_speed_rad_s=s["RotorSpeed"],
            rotor_angle_rad=s["RotorAngle"],
            inverter_state=int(s["InverterState"]),
        ),
        wrapped_angles=("RotorAngle",),
    ),
    _Mapping(
        "VGW_Vehicle",
        VgwVehicle,
        lambda f: {
            "VehicleSpeed": f.vehicle_speed_kph,
            "SteeringWheelAngle": f.steering_wheel_angle_deg,
        },
        lambda s: VgwVehicle(
            vehicle_speed_kph=s["VehicleSpeed"],
            steering_wheel_angle_deg=s["SteeringWheelAngle"],
        ),
    ),
    _Mapping(
        "ECU_MotorCmd",
        MotorCmd,
        lambda f: {
            "IdsRef": f.ids_ref_A,
            "IqsRef": f.iqs_ref_A,
            "FieldAngle": f.field_angle_rad,
            "FieldSpeed": f.field_speed_rad_s,
            "InverterEnable": 1 if f.enable else 0,
        },
        lambda s: MotorCmd(
            ids_ref_A=s["IdsRef"],
            iqs_ref_A=s["IqsRef"],
            field_angle_rad=s["FieldAngle"],
            field_speed_rad_s=s["FieldSpeed"],
            enable=bool(s["InverterEnable"]),
        ),
        wrapped_angles=("FieldAngle",),
    ),
    _Mapping(
        "INV_Status",
        InvStatus,
        lambda f: {
            "IdsActual": f.ids_A,
            "IqsActual": f.iqs_A,
            "DcLinkVoltage": f.dc_voltage_V,
            "InverterState": f.inverter_state,
            "InverterFault": f.fault_bits,
        },
        lambda s: InvStatus(
            ids_A=s["IdsActual"],
            iqs_A=s["IqsActual"],
            dc_voltage_V=s["DcLinkVoltage"],
            inverter_state=int(s["InverterState"]),
            fault_bits=int(s["InverterFault"]),
        ),
    ),
    _Mapping(
        "ECU_Status",
        EcuStatus,
        lambda f: {
            "EcuState": f.state,
            "DTC": f.dtc,
            "SupportTorqueRef": f.support_torque_ref_Nm,
            "MotorTorqueRef": f.motor_torque_ref_Nm,
        },
        lambda s: EcuStatus(
            state=int(s["EcuState"]),
            dtc=int(s["DTC"]),
            support_torque_ref_Nm=s["SupportTorqueRef"],
            motor_torque_ref_Nm=s["MotorTorqueRef"],
        ),
    ),
    _Mapping(
        "SIL_Tick",
        SilTick,
        lambda f: {"TickIndex": f.tick, "TickFlags": f.flags},
        lambda s: SilTick(tick=int(s["TickIndex"]), flags=int(s["TickFlags"])),
    ),
    _Mapping(
        "SIL_Ack",
        SilAck,
        lambda f: {"AckTickIndex": f.tick},
        lambda s: SilAck(tick=int(s["AckTickIndex"])),
    ),
    _Mapping(
        "SIL_Control",
        SilControl,
        lambda f: {"SilCommand": f.command, "SilReason": f.reason},
        lambda s: SilControl(command=int(s["SilCommand"]), reason=int(s["SilReason"])),
    ),
    # tractor (dbc/tractor.dbc); the SIL_* mappings above serve every matrix
    _Mapping(
        "WAS_Angle",
        WasAngle,
        lambda f: {"PotVoltage": f.pot_voltage_V, "WasStatus": f.status},
        lambda s: WasAngle(pot_voltage_V=s["PotVoltage"], status=int(s["WasStatus"])),
    ),
    _Mapping(
        "TGW_Vehicle",
        TgwVehicle,
        lambda f: {"GroundSpeed": f.ground_speed_kph},
        lambda s: TgwVehicle(ground_speed_kph=s["GroundSpeed"]),
    ),
    _Mapping(
        "GUI_SetPoint",
        GuidanceSetPoint,
        lambda f: {
            "TargetAngle": f.target_angle_deg,
            "GuidanceMode": f.mode,
            "TestVoltage": f.test_voltage_V,
        },
        lambda s: GuidanceSetPoint(
            target_angle_deg=s["TargetAngle"],
            mode=int(s["GuidanceMode"]),
            test_voltage_V=s["TestVoltage"],
        ),
    ),
    _Mapping(
        "AS_ValveCmd",
        ValveCmd,
        lambda f: {
            "DutyCoilA": f.duty_a_pct,
            "DutyCoilB": f.duty_b_pct,
            "ValveEnable": 1 if f.enable else 0,
        },
        lambda s: ValveCmd(
            duty_a_pct=s["DutyCoilA"],
            duty_b_pct=s["DutyCoilB"],
            enable=bool(s["ValveEnable"]),
        ),
    ),
    _Mapping(
        "AS_Status",
        AutosteerStatus,
        lambda f: {
            "AsState": f.state,
            "AsDtc": f.dtc,
            "AngleMeasured": f.angle_deg,
            "AngleSetPoint": f.set_point_deg,
            "InputVoltage": f.input_voltage_V,
        },
        lambda s: AutosteerStatus(
            state=int(s["AsState"]),
            dtc=int(s["AsDtc"]),
            angle_deg=s["AngleMeasured"],
            set_point_deg=s["AngleSetPoint"],
            input_voltage_V=s["InputVoltage"],
        ),
    ),
)

_BY_MESSAGE: dict[str, _Mapping] = {m.message: m for m in _TABLE}
_MESSAGE_OF_TYPE: dict[type[Any], str] = {m.frame_type: m.message for m in _TABLE}


# ------------------------------------------------------------------------ loading


def load_database(dbc: str | Path = "eps") -> Any:
    """Load a CAN matrix strictly with cantools.

    Parameters
    ----------
    dbc : str or Path
        A bundled matrix name (``"eps"``, see :func:`dbc.dbc_path`) or a file path.
        A string without a path separator that names a bundled matrix (with or
        without ``.dbc``) is the bundled one; anything else is a file path.

    Returns
    -------
    cantools.database.can.Database

    Raises
    ------
    FileNotFoundError
        Neither a bundled name nor an existing file.
    CodecError
        The file is not a valid CAN database (cantools' message included).
    """
    path = _resolve(dbc)
    try:
        db = cantools.database.load_file(str(path), strict=True)
    except Exception as e:  # cantools raises parser, KeyError and ValueError variants
        raise CodecError(f"cannot load CAN matrix {str(path)!r}: {e}") from e
    if not isinstance(db, cantools.database.can.Database):
        raise CodecError(f"{str(path)!r} is not a CAN database, got {type(db).__name__}")
    return db


def _resolve(dbc: str | Path) -> Path:
    """Bundled name (a string without a path separator) first, then a file path."""
    if isinstance(dbc, str) and "/" not in dbc and "\\" not in dbc:
        stem = dbc[:-4] if dbc.endswith(".dbc") else dbc
        if stem in _dbc.available():
            return _dbc.dbc_path(stem)
    path = Path(dbc)
    if not path.is_file():
        raise FileNotFoundError(
            f"no CAN matrix {str(dbc)!r}: neither a file nor a bundled name {_dbc.available()}"
        )
    return path


# -------------------------------------------------------------------------- codec


@dataclass(frozen=True, slots=True)
class _Angle:
    """Precomputed wrap of one angle signal: ``modulus`` counts per 2π."""

    signal: str
    scale: float
    modulus: int


@dataclass(frozen=True, slots=True)
class _Entry:
    mapping: _Mapping
    message: Any  # cantools.database.can.Message
    frame_id: int
    dlc: int
    data_id: int | None
    angles: tuple[_Angle, ...]
    finite_checked: tuple[str, ...]
    cycle_time_s: float | None


class Codec:
    """Encode typed frames to ``can.Message`` and back, through a DBC.

    Parameters
    ----------
    dbc : str or Path
        Bundled matrix name (default ``"eps"``; ``"tractor"``, ...) or DBC file
        path; loaded strictly. The mapping table is global for all matrices:
        every DBC message must have a row in it, and carry exactly the row's
        signals (plus ``CRC``/``Counter`` when protected); frame types whose
        message is not in this DBC cannot be encoded (:class:`CodecError`).

    Raises
    ------
    CodecError
        A DBC message without a frame dataclass, or a DBC that does not match
        the mapping table or the E2E layout.
    """

    __slots__ = ("_by_id", "_by_name", "_by_type", "db", "path")

    def __init__(self, dbc: str | Path = "eps") -> None:
        self.path = _resolve(dbc)
        self.db = load_database(self.path)
        self._by_type: dict[type[Any], _Entry] = {}
        self._by_id: dict[int, _Entry] = {}
        self._by_name: dict[str, Any] = {m.name: m for m in self.db.messages}
        for message in self.db.messages:
            if message.is_extended_frame:
                raise CodecError(
                    f'message "{message.name}" has an extended id 0x{message.frame_id:X}; '
                    f"expected 11-bit ids only"
                )
            mapping = _BY_MESSAGE.get(message.name)
            if mapping is None:
                raise CodecError(
                    f'message "{message.name}" of {self.path.name} has no frame dataclass; '
                    f"expected one of the codec's messages {sorted(_BY_MESSAGE)}"
                )
            entry = self._build_entry(mapping, message)
            self._by_type[mapping.frame_type] = entry
            self._by_id[entry.frame_id] = entry

    @staticmethod
    def _build_entry(mapping: _Mapping, message: Any) -> _Entry:
        attrs = message.dbc.attributes if message.dbc is not None else {}
        data_id: int | None = None
        if DATA_ID_ATTRIBUTE in attrs:
            data_id = int(attrs[DATA_ID_ATTRIBUTE].value)
            _check_e2e_layout(message)
        names = {s.name for s in message.signals}
        probe = mapping.to_signals(_probe(mapping.frame_type))
        expected = set(probe) | (set(_E2E_SIGNALS) if data_id is not None else set())
        if names != expected:
            raise CodecError(
                f'message "{message.name}" has signals {sorted(names)}; expected {sorted(expected)}'
            )
        angles = []
        for name in mapping.wrapped_angles:
            sig = message.get_signal_by_name(name)
            modulus = 1 << sig.length
            if not math.isclose(sig.scale * modulus, math.tau, rel_tol=1e-12):
                raise CodecError(
                    f'angle signal "{name}" in message "{message.name}" has scale '
                    f"{sig.scale}; expected 2π/{modulus} = {math.tau / modulus}"
                )
            angles.append(_Angle(name, float(sig.scale), modulus))
        finite = tuple(
            n for n, v in probe.items() if isinstance(v, float) and n not in mapping.wrapped_angles
        )
        cycle = message.cycle_time
        return _Entry(
            mapping=mapping,
            message=message,
            frame_id=int(message.frame_id),
            dlc=int(message.length),
            data_id=data_id,
            angles=tuple(angles),
            finite_checked=finite,
            cycle_time_s=cycle / 1000.0 if cycle else None,
        )

    # ------------------------------------------------------------------ encode

    def encode(
        self, frame: Frame, counter: int | None = None, timestamp: float = 0.0
    ) -> can.Message:
        """Encode a typed frame into a classic CAN message.

        Parameters
        ----------
        frame : Frame
            One of the frame dataclasses.
        counter : int or None
            E2E alive counter 0..15; required for protected messages, must be
            None for unprotected ones.
        timestamp : float
            Timestamp stored in the message, s.

        Returns
        -------
        can.Message
            11-bit id, ``dlc`` from the DBC; for protected messages byte 0 is
            the CRC-8/AUTOSAR (poly 0x2F, init 0xFF, xor-out 0xFF) of bytes
            1..n-1 and the message's ``E2EDataID``
            (:func:`cantools.autosar.apply_profile2_crc`).

        Raises
        ------
        CodecError
            A value is out of the DBC range (cantools' message and the frame
            class name), not finite, or the frame type's message is not in this
            codec's DBC (e.g. ``ValveCmd`` with the ``eps`` codec).
        ValueError
            ``counter`` missing, given for an unprotected message, or outside 0..15.

        Notes
        -----
        Angle fields (``rotor_angle_rad``, ``field_angle_rad``) are wrapped into
        [0, 2π) and quantised here: a value that would round to 2**n counts
        (just below 2π) is sent as 0 counts, the same angle. They are never
        rejected for range, only for being non-finite.
        """
        entry = self._by_type.get(type(frame))
        if entry is None:
            raise self._not_here(type(frame))
        cls = type(frame).__name__
        signals = entry.mapping.to_signals(frame)
        for name in entry.finite_checked:
            value = signals[name]
            if not math.isfinite(value):
                raise CodecError(
                    f'{cls}: expected a finite value for signal "{name}" in message '
                    f'"{entry.mapping.message}", but got {value}.'
                )
        for angle in entry.angles:
            value = signals[angle.signal]
            if not math.isfinite(value):
                raise CodecError(
                    f'{cls}: expected a finite angle for signal "{angle.signal}" in message '
                    f'"{entry.mapping.message}", but got {value}.'
                )
            counts = round((value % math.tau) / angle.scale)
            if counts >= angle.modulus:
                counts = 0
            signals[angle.signal] = counts * angle.scale
        if entry.data_id is not None:
            if counter is None:
                raise ValueError(
                    f'{cls}: message "{entry.mapping.message}" is E2E protected; '
                    f"expected a counter 0..15, got None"
                )
            if not 0 <= counter <= 15:
                raise ValueError(f"{cls}: expected a counter 0..15, got {counter}")
            signals[COUNTER_SIGNAL] = counter
            signals[CRC_SIGNAL] = 0
        elif counter is not None:
            raise ValueError(
                f'{cls}: message "{entry.mapping.message}" is not E2E protected; '
                f"expected counter None, got {counter}"
            )
        try:
            payload = entry.message.encode(signals, scaling=True, strict=True)
        except cantools.database.EncodeError as e:
            raise CodecError(f"{cls}: {e}") from e
        if entry.data_id is not None:
            payload = apply_profile2_crc(payload, entry.data_id)
        return can.Message(
            timestamp=timestamp,
            arbitration_id=entry.frame_id,
            is_extended_id=False,
            dlc=entry.dlc,
            data=payload,
        )

    # ------------------------------------------------------------------ decode

    def _entry_for(self, msg: can.Message) -> _Entry:
        entry = None if msg.is_extended_id else self._by_id.get(msg.arbitration_id)
        if entry is None:
            kind = "extended" if msg.is_extended_id else "standard"
            raise CodecError(
                f"unknown frame id 0x{msg.arbitration_id:03X} ({kind}); "
                f"expected one of {', '.join(f'0x{i:03X}' for i in sorted(self._by_id))}"
            )
        return entry

    def _raw_decode(self, entry: _Entry, msg: can.Message) -> dict[str, Any]:
        try:
            signals: dict[str, Any] = entry.message.decode(
                bytes(msg.data),
                decode_choices=False,
                scaling=True,
                allow_truncated=False,
                allow_excess=False,
            )
        except cantools.database.DecodeError as e:
            raise CodecError(f'cannot decode message "{entry.mapping.message}": {e}') from e
        return signals

    def decode(self, msg: can.Message) -> Decoded:
        """Decode a CAN message into its typed frame.

        Parameters
        ----------
        msg : can.Message
            A received classic CAN message with a standard id.

        Returns
        -------
        Decoded
            The frame, DBC name, E2E counter and CRC result (None for
            unprotected messages) and the message timestamp. A bad CRC still
            yields the values, with ``crc_ok=False``.

        Raises
        ------
        CodecError
            Unknown id, or a payload length different from the DBC.
        """
        entry = self._entry_for(msg)
        signals = self._raw_decode(entry, msg)
        counter: int | None = None
        crc_ok: bool | None = None
        if entry.data_id is not None:
            counter = int(signals.pop(COUNTER_SIGNAL))
            crc = compute_profile2_crc(bytes(msg.data), entry.data_id)
            crc_ok = int(signals.pop(CRC_SIGNAL)) == crc
        return Decoded(
            frame=entry.mapping.from_signals(signals),
            name=entry.mapping.message,
            counter=counter,
            crc_ok=crc_ok,
            timestamp=float(msg.timestamp),
        )

    def decode_signals(self, msg: can.Message) -> dict[str, float]:
        """Physical values of all signals of ``msg`` by DBC signal name (for CSV).

        Raises
        ------
        CodecError
            Unknown id, or a payload length different from the DBC.
        """
        entry = self._entry_for(msg)
        return {k: float(v) for k, v in self._raw_decode(entry, msg).items()}

    # ----------------------------------------------------------------- helpers

    @property
    def message_names(self) -> tuple[str, ...]:
        """DBC names of the messages this codec can encode and decode."""
        return tuple(e.mapping.message for e in self._by_id.values())

    @property
    def frame_ids(self) -> dict[str, int]:
        """Arbitration id by DBC message name."""
        return {e.mapping.message: e.frame_id for e in self._by_id.values()}

    def frame_id(self, name: str) -> int:
        """Arbitration id of DBC message ``name``."""
        return int(self._message(name).frame_id)

    def name_of_id(self, frame_id: int) -> str | None:
        """DBC message name of an arbitration id, None when not in the matrix."""
        entry = self._by_id.get(frame_id)
        return None if entry is None else entry.mapping.message

    def signal_names(self, name: str) -> tuple[str, ...]:
        """Signal names of message ``name`` in DBC order (CRC and Counter included)."""
        return tuple(s.name for s in self._message(name).signals)

    def message_name(self, frame_type: type[Any]) -> str:
        """DBC message name of a frame dataclass type."""
        entry = self._by_type.get(frame_type)
        if entry is None:
            raise self._not_here(frame_type)
        return entry.mapping.message

    @property
    def frame_types(self) -> tuple[type[Any], ...]:
        """Frame dataclass types of this codec's DBC, in DBC order."""
        return tuple(e.mapping.frame_type for e in self._by_id.values())

    def _not_here(self, frame_type: type[Any]) -> CodecError:
        """The error for encoding a frame type that this codec's DBC does not carry."""
        expected = ", ".join(t.__name__ for t in self.frame_types)
        message = _MESSAGE_OF_TYPE.get(frame_type)
        if message is None:
            return CodecError(
                f"{frame_type.__name__} is not a frame dataclass of the codec; "
                f"expected one of {expected}"
            )
        return CodecError(
            f'frame type {frame_type.__name__} (message "{message}") is not in '
            f"{self.path.name}; expected one of {expected}"
        )

    def _message(self, name: str) -> Any:
        message = self._by_name.get(name)
        if message is None:
            raise CodecError(f"unknown message {name!r}; expected one of {sorted(self._by_name)}")
        return message

    def cycle_time_s(self, name: str) -> float:
        """Nominal cycle time of message ``name`` (``GenMsgCycleTime``), s.

        Raises
        ------
        CodecError
            Unknown message, or no positive cycle time in the DBC.
        """
        cycle = self._message(name).cycle_time
        if not cycle:
            raise CodecError(f"message {name!r} has no GenMsgCycleTime; expected a value > 0 ms")
        return float(cycle) / 1000.0

    def protected(self, name: str) -> bool:
        """True when message ``name`` is E2E protected (has an ``E2EDataID``)."""
        message = self._message(name)
        return message.dbc is not None and DATA_ID_ATTRIBUTE in message.dbc.attributes

    def data_id(self, name: str) -> int | None:
        """``E2EDataID`` of message ``name``, None when unprotected."""
        message = self._message(name)
        if not self.protected(name):
            return None
        return int(message.dbc.attributes[DATA_ID_ATTRIBUTE].value)


def _check_e2e_layout(message: Any) -> None:
    for name, start, length in ((CRC_SIGNAL, 0, 8), (COUNTER_SIGNAL, 8, 4)):
        try:
            sig = message.get_signal_by_name(name)
        except KeyError:
            raise CodecError(
                f'message "{message.name}" has an {DATA_ID_ATTRIBUTE} but no signal "{name}"'
            ) from None
        if (sig.start, sig.length, sig.byte_order, sig.is_signed) != (
            start,
            length,
            "little_endian",
            False,
        ):
            raise CodecError(
                f'signal "{name}" in message "{message.name}" is {sig.start}|{sig.length}; '
                f"expected unsigned little-endian {start}|{length}"
            )


def _probe(frame_type: type[Any]) -> Any:
    """An instance of ``frame_type`` with float 0.0 / int 0 fields (signal set probe)."""
    kwargs: dict[str, Any] = {}
    for name, annotation in frame_type.__annotations__.items():
        kwargs[name] = {"float": 0.0, "int": 0, "bool": False}[str(annotation)]
    return frame_type(**kwargs)

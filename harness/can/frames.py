"""The typed frames of the bundled systems and their mapping onto the DBC messages.

Everything outside the codec works with these frozen dataclasses; the tables at
the end of this module (:data:`SIL_FRAMES`, :data:`EPS_FRAMES`,
:data:`TRACTOR_FRAMES`, :data:`DEFAULT_FRAMES`) are the only place where DBC
message and signal names meet the field names. They are data: the codec
(:class:`steer_sil.harness.can.codec.Codec`) compiles one encoder and one decoder per
row from the loaded DBC, so a layout, scale or range lives only in the DBC.

Units of the fields are in their names (``_Nm``, ``_rad_s``, ...), the same as the
units of the DBC signals they map to (the mapping never converts units).

Examples
--------
>>> spec = next(s for s in EPS_FRAMES if s.type is MotorCmd)
>>> spec.message, spec.fields["iqs_ref_A"], spec.wrap
('ECU_MotorCmd', 'IqsRef', ('field_angle_rad',))
>>> sorted(DEFAULT_FRAMES)
['ebus', 'eps', 'tractor']
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TypeAlias

from steer_sil.harness.can.codec import FrameSpec

__all__ = [
    "DEFAULT_FRAMES",
    "EPS_FRAMES",
    "NO_TICK",
    "REQUEST_FRAMES_MISSING",
    "REQUEST_WAITING",
    "SIL_FRAMES",
    "TICK_ANSWER",
    "TICK_END",
    "TRACTOR_FRAMES",
    "AutosteerDiag",
    "AutosteerStatus",
    "EcuDiag",
    "EcuStatus",
    "Frame",
    "GuidanceSetPoint",
    "InvRotor",
    "InvStatus",
    "MotorCmd",
    "SilAck",
    "SilControl",
    "SilRequest",
    "SilTick",
    "TasTorque",
    "TgwVehicle",
    "ValveCmd",
    "VgwVehicle",
    "WasAngle",
    "saturating",
]

# ------------------------------------------------------------- lockstep constants

TICK_ANSWER = 0x01
"""``SIL_Tick.TickFlags`` bit 0: the ECU must answer this tick (frames, then ``SIL_Ack``)."""
TICK_END = 0x02
"""``SIL_Tick.TickFlags`` bit 1: the last tick of the run."""
REQUEST_FRAMES_MISSING = 1
"""``SIL_Request.RequestKind``: plant frames after ``RequestAfterTick`` are missing."""
REQUEST_WAITING = 2
"""``SIL_Request.RequestKind``: the ECU waits for the next tick."""
NO_TICK = 0xFFFF_FFFF
"""``SIL_Request.RequestAfterTick`` when the ECU holds no complete tick yet."""


# ------------------------------------------------------------------- EPS / e-bus frames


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
class EcuDiag:
    """``ECU_Diag``: the full DTC word and the flags of the ECU's safety limits.

    Attributes
    ----------
    dtc : int
        All 32 DTC bits (:class:`steer_sil.ecu.diagnostics.Dtc`).
    torque_limited, rate_limited : bool
        The motor torque request was cut by the torque limit / slowed by the rate limit.
    driver_override, driver_limited : bool
        The hand torque is above the override threshold / an opposing torque was reduced.
    motor_torque_request_Nm : float
        Motor torque requested by the assist law before the safety limits, N·m.
    """

    dtc: int
    torque_limited: bool
    rate_limited: bool
    driver_override: bool
    driver_limited: bool
    motor_torque_request_Nm: float


# ------------------------------------------------------------------- SIL frames


@dataclass(frozen=True, slots=True)
class SilTick:
    """``SIL_Tick``: lockstep tick of the harness; closes the plant frames sent before it.

    Attributes
    ----------
    tick : int
        Tick index, 0..2**32-1.
    flags : int
        Bit0 :data:`TICK_ANSWER` (the ECU must answer this tick), bit1
        :data:`TICK_END` (last tick of the run); bits 2-7 reserved (0).
    count : int
        Plant frames the tick closes: those sent since the previous ``SIL_Tick``, 0..255.
    gap : int
        Ticks since the previous ``SIL_Tick``, 0 for the first, 0..65535.
    """

    tick: int
    flags: int = 0
    count: int = 0
    gap: int = 0


@dataclass(frozen=True, slots=True)
class SilAck:
    """``SIL_Ack``: the ECU has answered tick ``tick``.

    Attributes
    ----------
    tick : int
        Index of the answered tick, 0..2**32-1.
    count : int
        ECU frames in the answer (sent before the ack), 0..255.
    flags : int
        Reserved, 0.
    """

    tick: int
    count: int = 0
    flags: int = 0


@dataclass(frozen=True, slots=True)
class SilRequest:
    """``SIL_Request``: the ECU asks the harness for frames (spontaneous).

    Attributes
    ----------
    after_tick : int
        The last tick whose frames the ECU holds complete, 0..2**32-1;
        :data:`NO_TICK` (2**32-1) when none yet.
    kind : int
        :data:`REQUEST_FRAMES_MISSING` (1) or :data:`REQUEST_WAITING` (2).
    """

    after_tick: int
    kind: int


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


@dataclass(frozen=True, slots=True)
class AutosteerDiag:
    """``AS_Diag``: the full DTC word of the autosteer ECU and its duty-limiter flags.

    Attributes
    ----------
    dtc : int
        All 32 DTC bits (:class:`steer_sil.ecu.autosteer_calibration.AsDtc`).
    duty_limited, rate_limited : bool
        A coil duty was cut by the duty limit / a duty step slowed by the step limit.
    """

    dtc: int
    duty_limited: bool
    rate_limited: bool


Frame: TypeAlias = (
    TasTorque
    | InvRotor
    | VgwVehicle
    | MotorCmd
    | InvStatus
    | EcuStatus
    | SilTick
    | SilAck
    | SilRequest
    | SilControl
    | WasAngle
    | TgwVehicle
    | GuidanceSetPoint
    | ValveCmd
    | AutosteerStatus
    | EcuDiag
    | AutosteerDiag
)
"""Any of the frame dataclasses of the bundled systems."""


# ------------------------------------------------------------------ mapping tables
# One row per DBC message: dataclass field -> DBC signal (E2E CRC and counter are
# filled by the codec and not mapped). Signal names appear only here.

SIL_FRAMES: tuple[FrameSpec, ...] = (
    FrameSpec(
        "SIL_Tick",
        SilTick,
        {"tick": "TickIndex", "flags": "TickFlags", "count": "FrameCount", "gap": "TickGap"},
    ),
    FrameSpec(
        "SIL_Ack",
        SilAck,
        {"tick": "AckTickIndex", "count": "AckFrameCount", "flags": "AckFlags"},
    ),
    FrameSpec("SIL_Request", SilRequest, {"after_tick": "RequestAfterTick", "kind": "RequestKind"}),
    FrameSpec("SIL_Control", SilControl, {"command": "SilCommand", "reason": "SilReason"}),
)
"""The harness frames, identical in every bundled matrix."""

EPS_FRAMES: tuple[FrameSpec, ...] = (
    FrameSpec("TAS_Torque", TasTorque, {"hand_torque_Nm": "HandTorque", "status": "TAS_Status"}),
    FrameSpec(
        "INV_Rotor",
        InvRotor,
        {
            "rotor_speed_rad_s": "RotorSpeed",
            "rotor_angle_rad": "RotorAngle",
            "inverter_state": "InverterState",
        },
        wrap=("rotor_angle_rad",),
    ),
    FrameSpec(
        "VGW_Vehicle",
        VgwVehicle,
        {"vehicle_speed_kph": "VehicleSpeed", "steering_wheel_angle_deg": "SteeringWheelAngle"},
    ),
    FrameSpec(
        "ECU_MotorCmd",
        MotorCmd,
        {
            "ids_ref_A": "IdsRef",
            "iqs_ref_A": "IqsRef",
            "field_angle_rad": "FieldAngle",
            "field_speed_rad_s": "FieldSpeed",
            "enable": "InverterEnable",
        },
        wrap=("field_angle_rad",),
    ),
    FrameSpec(
        "INV_Status",
        InvStatus,
        {
            "ids_A": "IdsActual",
            "iqs_A": "IqsActual",
            "dc_voltage_V": "DcLinkVoltage",
            "inverter_state": "InverterState",
            "fault_bits": "InverterFault",
        },
    ),
    FrameSpec(
        "ECU_Status",
        EcuStatus,
        {
            "state": "EcuState",
            "dtc": "DTC",
            "support_torque_ref_Nm": "SupportTorqueRef",
            "motor_torque_ref_Nm": "MotorTorqueRef",
        },
    ),
    FrameSpec(
        "ECU_Diag",
        EcuDiag,
        {
            "dtc": "DTC",
            "torque_limited": "TorqueLimited",
            "rate_limited": "RateLimited",
            "driver_override": "DriverOverride",
            "driver_limited": "DriverLimited",
            "motor_torque_request_Nm": "MotorTorqueRequest",
        },
    ),
)
"""The EPS frames (``eps.dbc``; ``ebus.dbc`` has the same messages with the bus ranges)."""

TRACTOR_FRAMES: tuple[FrameSpec, ...] = (
    FrameSpec("WAS_Angle", WasAngle, {"pot_voltage_V": "PotVoltage", "status": "WasStatus"}),
    FrameSpec("TGW_Vehicle", TgwVehicle, {"ground_speed_kph": "GroundSpeed"}),
    FrameSpec(
        "GUI_SetPoint",
        GuidanceSetPoint,
        {
            "target_angle_deg": "TargetAngle",
            "mode": "GuidanceMode",
            "test_voltage_V": "TestVoltage",
        },
    ),
    FrameSpec(
        "AS_ValveCmd",
        ValveCmd,
        {"duty_a_pct": "DutyCoilA", "duty_b_pct": "DutyCoilB", "enable": "ValveEnable"},
    ),
    FrameSpec(
        "AS_Status",
        AutosteerStatus,
        {
            "state": "AsState",
            "dtc": "AsDtc",
            "angle_deg": "AngleMeasured",
            "set_point_deg": "AngleSetPoint",
            "input_voltage_V": "InputVoltage",
        },
    ),
    FrameSpec(
        "AS_Diag",
        AutosteerDiag,
        {"dtc": "AsDtc", "duty_limited": "DutyLimited", "rate_limited": "RateLimited"},
    ),
)
"""The tractor frames (``tractor.dbc``)."""

def saturating(frames: Iterable[FrameSpec], messages: Iterable[str]) -> tuple[FrameSpec, ...]:
    """``frames`` with the specs of ``messages`` made saturating (the sender clips at the
    DBC range, like a real sensor or actuator), the others unchanged.

    >>> [s.saturate for s in saturating(SIL_FRAMES[:2], ["SIL_Ack"])]
    [False, True]
    """
    names = set(messages)
    out = tuple(dataclasses.replace(s, saturate=True) if s.message in names else s
                for s in frames)
    missing = names - {s.message for s in out}
    if missing:
        raise ValueError(f"saturating: no frame spec for {sorted(missing)}")
    return out


DEFAULT_FRAMES: dict[str, tuple[FrameSpec, ...]] = {
    "eps": EPS_FRAMES + SIL_FRAMES,
    "ebus": EPS_FRAMES + SIL_FRAMES,
    "tractor": TRACTOR_FRAMES + SIL_FRAMES,
}
"""Frames of each bundled matrix (system frames + SIL frames), by DBC name; the
:class:`~steer_sil.harness.can.codec.Codec` of a bundled matrix uses them when it is
given no frames."""

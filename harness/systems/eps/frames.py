"""The frames of the ``eps`` and ``ebus`` systems and their mapping onto the DBC messages.

The tables :data:`EPS_FRAMES` are data: the codec
(:class:`steer_sil.harness.can.codec.Codec`) compiles one encoder and one decoder
per row from the loaded DBC (``eps.dbc``; ``ebus.dbc`` has the same messages with
the bus ranges), so a layout, scale or range lives only in the DBC. Units of the
fields are in their names (``_Nm``, ``_rad_s``, ...), the same as the units of the
DBC signals they map to (the mapping never converts units).

Examples
--------
>>> spec = next(s for s in EPS_FRAMES if s.type is MotorCmd)
>>> spec.message, spec.fields["iqs_ref_A"], spec.wrap
('ECU_MotorCmd', 'IqsRef', ('field_angle_rad',))
"""

from __future__ import annotations

from dataclasses import dataclass

from steer_sil.harness.can.frames import FrameSpec

__all__ = [
    "EPS_FRAMES",
    "EcuDiag",
    "EcuStatus",
    "InvRotor",
    "InvStatus",
    "MotorCmd",
    "TasTorque",
    "VgwVehicle",
]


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

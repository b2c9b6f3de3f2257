"""The frames of the ``tractor`` system and their mapping onto ``tractor.dbc``.

The table :data:`TRACTOR_FRAMES` is data: the codec compiles one encoder and one
decoder per row from the loaded DBC. Units of the fields are in their names.
"""

from __future__ import annotations

from dataclasses import dataclass

from steer_sil.harness.can.frames import FrameSpec

__all__ = [
    "TRACTOR_FRAMES",
    "AutosteerDiag",
    "AutosteerStatus",
    "GuidanceSetPoint",
    "TgwVehicle",
    "ValveCmd",
    "WasAngle",
]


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

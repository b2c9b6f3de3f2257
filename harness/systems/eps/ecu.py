"""The EPS ECU software behind its CAN node (``EPS_ECU`` of ``eps.dbc``/``ebus.dbc``).

The adapter between :class:`steer_sil.ecu.controller.EpsController` and the
generic ECU node (:mod:`steer_sil.harness.nodes.ecu`): decoded ``TAS_Torque``,
``INV_Rotor``, ``VGW_Vehicle`` and ``INV_Status`` frames go to the controller
(which checks CRC, counter, timeout and plausibility itself); its output becomes
``ECU_MotorCmd``, ``ECU_Status`` (the low 16 DTC bits) and ``ECU_Diag`` (all 32
DTC bits and the flags of the safety limits) whenever they are due. Command and status
values saturate at the DBC ranges in the codec.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

from steer_sil.ecu.calibration import EpsCalibration
from steer_sil.ecu.controller import EcuOutput, EpsController
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.systems.controller_ecu import ControllerEcu, Route
from steer_sil.harness.systems.eps.frames import (
    EcuDiag,
    EcuStatus,
    InvRotor,
    InvStatus,
    MotorCmd,
    TasTorque,
    VgwVehicle,
)

__all__ = ["EpsEcu"]


class EpsEcu(ControllerEcu):
    """The EPS ECU (support map + FOC + diagnostics) as an ECU adapter.

    Parameters
    ----------
    calibration : EpsCalibration
    codec : Codec
        The system's codec (cycle time of ``ECU_MotorCmd`` = control period).
    assist : bool
        False: the ECU holds the flux and commands no torque (ASSIST_OFF).
    """

    inputs: tuple[str, ...] = ("TAS_Torque", "INV_Rotor", "VGW_Vehicle", "INV_Status")
    outputs: tuple[str, ...] = ("ECU_MotorCmd", "ECU_Status", "ECU_Diag")
    command = "ECU_MotorCmd"

    def __init__(self, calibration: EpsCalibration, codec: Codec, assist: bool = True) -> None:
        period_s = self.period_of(codec)
        self.controller: EpsController
        super().__init__(EpsController(calibration, dt_s=period_s, assist_enabled=assist),
                         period_s)
        self.last_output: EcuOutput | None = None
        """The controller's output of the last cycle (what an XCP slave publishes)."""

    def routes(self) -> Sequence[Route]:
        """The four input frames, each to its controller method."""
        c = self.controller
        return (
            (TasTorque, lambda t, n, ok, f: c.on_hand_torque(t, n, ok, f.hand_torque_Nm,
                                                             f.status)),
            (InvRotor, lambda t, n, ok, f: c.on_rotor(t, n, ok, f.rotor_speed_rad_s,
                                                      f.rotor_angle_rad, f.inverter_state)),
            (VgwVehicle, lambda t, n, ok, f: c.on_vehicle(t, n, ok, f.vehicle_speed_kph,
                                                          f.steering_wheel_angle_deg)),
            (InvStatus, lambda t, n, ok, f: c.on_inverter_status(
                t, n, ok, f.ids_A, f.iqs_A, f.dc_voltage_V, f.inverter_state, f.fault_bits)),
        )

    def cycle(self, t: float, due: Collection[str]) -> Sequence[object]:
        """One control cycle at ``t``; the command and, when due, the status."""
        y = self.last_output = self.controller.step(t)
        out: list[object] = []
        if "ECU_MotorCmd" in due:
            out.append(MotorCmd(ids_ref_A=y.ids_ref_A, iqs_ref_A=y.iqs_ref_A,
                                field_angle_rad=y.field_angle_rad,
                                field_speed_rad_s=y.field_speed_rad_s, enable=y.enable))
        if "ECU_Status" in due:
            out.append(EcuStatus(state=int(y.state), dtc=y.dtc & 0xFFFF,
                                 support_torque_ref_Nm=y.support_torque_ref_Nm,
                                 motor_torque_ref_Nm=y.motor_torque_ref_Nm))
        if "ECU_Diag" in due:
            out.append(EcuDiag(dtc=y.dtc, torque_limited=y.torque_limited,
                               rate_limited=y.rate_limited, driver_override=y.driver_override,
                               driver_limited=y.driver_limited,
                               motor_torque_request_Nm=y.motor_torque_request_Nm))
        return out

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

import math
from collections.abc import Collection, Mapping, Sequence

from steer_sil.ecu.calibration import EpsCalibration
from steer_sil.ecu.controller import EcuOutput, EpsController
from steer_sil.ecu.dtc import EPS_DTCS, DtcStore
from steer_sil.ecu.uds import EPS_CALIBRATION, EPS_LIVE, UdsServer
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.systems.controller_ecu import ControllerEcu, Route, identity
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
        self.calibration = calibration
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

    # -- diagnostics (steer_sil.harness.systems.controller_ecu.Diagnosable) ---------------
    def uds_server(self) -> UdsServer:
        """The EPS ECU's UDS server (DTC table :data:`steer_sil.ecu.dtc.EPS_DTCS`)."""
        cal = self.calibration
        return UdsServer(identity("eps", cal.name, cal), DtcStore(EPS_DTCS), EPS_LIVE,
                         EPS_CALIBRATION,
                         {"assist_enabled": float(self.controller.assist_enabled)},
                         apply=self.apply_calibration)

    def uds_dtc_word(self) -> int:
        """The DTC word of the last cycle (0 before the first)."""
        y = self.last_output
        return 0 if y is None else y.dtc

    def uds_values(self) -> Mapping[str, float]:
        """The live values after the last cycle (NaN before the first frame of an input)."""
        y = self.last_output
        tas = self.last_input.get(TasTorque)
        veh = self.last_input.get(VgwVehicle)
        return {
            "hand_torque_Nm": tas.hand_torque_Nm if tas is not None else math.nan,
            "vehicle_speed_kph": veh.vehicle_speed_kph if veh is not None else math.nan,
            "motor_torque_ref_Nm": y.motor_torque_ref_Nm if y is not None else math.nan,
            "ecu_state": float(int(y.state)) if y is not None else 0.0,
            "dtc_word": float(y.dtc) if y is not None else 0.0,
        }

    def apply_calibration(self, name: str, value: float) -> None:
        """``assist_enabled``: 0 turns the assist off (ASSIST_OFF), 1 on."""
        if name == "assist_enabled":
            self.controller.assist_enabled = bool(value)

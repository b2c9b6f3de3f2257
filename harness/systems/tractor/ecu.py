"""The autosteer ECU behind its CAN node (``AS_ECU`` of ``tractor.dbc``).

The adapter between :class:`steer_sil.ecu.autosteer.AutosteerController` and the
generic ECU node (:mod:`steer_sil.harness.nodes.ecu`): decoded ``WAS_Angle``,
``TGW_Vehicle`` and ``GUI_SetPoint`` frames go to the controller; its output
becomes ``AS_ValveCmd`` and ``AS_Status`` whenever they are due (every 10 ms
cycle). Values saturate at the DBC ranges in the codec.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence

from steer_sil.ecu.autosteer import AutosteerController, AutosteerOutput
from steer_sil.ecu.autosteer_calibration import AutosteerCalibration
from steer_sil.ecu.dtc import DtcStore, tractor_dtcs
from steer_sil.ecu.uds import TRACTOR_CALIBRATION, TRACTOR_LIVE, UdsServer
from steer_sil.harness.can.codec import Codec
from steer_sil.harness.systems.controller_ecu import ControllerEcu, Route, identity
from steer_sil.harness.systems.tractor.frames import (
    AutosteerDiag,
    AutosteerStatus,
    GuidanceSetPoint,
    TgwVehicle,
    ValveCmd,
    WasAngle,
)

__all__ = ["AutosteerEcu"]


class AutosteerEcu(ControllerEcu):
    """The autosteer ECU as an ECU adapter.

    Parameters
    ----------
    calibration : AutosteerCalibration
    codec : Codec
        The system's codec (cycle time of ``AS_ValveCmd`` = control period).
    """

    inputs: tuple[str, ...] = ("WAS_Angle", "TGW_Vehicle", "GUI_SetPoint")
    outputs: tuple[str, ...] = ("AS_ValveCmd", "AS_Status", "AS_Diag")
    command = "AS_ValveCmd"

    def __init__(self, calibration: AutosteerCalibration, codec: Codec) -> None:
        period_s = self.period_of(codec)
        self.controller: AutosteerController
        super().__init__(AutosteerController(calibration, dt_s=period_s), period_s)
        self.calibration = calibration
        self.last_output: AutosteerOutput | None = None
        """The controller's output of the last cycle (what an XCP slave publishes)."""

    def routes(self) -> Sequence[Route]:
        """The three input frames, each to its controller method."""
        c = self.controller
        return (
            (WasAngle, lambda t, n, ok, f: c.on_wheel_angle(t, n, ok, f.pot_voltage_V,
                                                            f.status)),
            (TgwVehicle, lambda t, n, ok, f: c.on_vehicle(t, n, ok, f.ground_speed_kph)),
            (GuidanceSetPoint, lambda t, n, ok, f: c.on_set_point(
                t, n, ok, f.target_angle_deg, f.mode, f.test_voltage_V)),
        )

    def cycle(self, t: float, due: Collection[str]) -> Sequence[object]:
        """One 10 ms control cycle; the valve command and the status when due."""
        y = self.last_output = self.controller.step(t)
        out: list[object] = []
        if "AS_ValveCmd" in due:
            out.append(ValveCmd(duty_a_pct=y.duty_a_pct, duty_b_pct=y.duty_b_pct,
                                enable=y.enable))
        if "AS_Status" in due:
            out.append(AutosteerStatus(state=int(y.state), dtc=y.dtc & 0xFFFF,
                                       angle_deg=y.angle_deg, set_point_deg=y.set_point_deg,
                                       input_voltage_V=y.input_voltage_V))
        if "AS_Diag" in due:
            out.append(AutosteerDiag(dtc=y.dtc, duty_limited=y.duty_limited,
                                     rate_limited=y.rate_limited))
        return out

    # -- diagnostics (steer_sil.harness.systems.controller_ecu.Diagnosable) ---------------
    def uds_server(self) -> UdsServer:
        """The autosteer ECU's UDS server (its DTC table for the calibration's bits)."""
        cal = self.calibration
        return UdsServer(identity("tractor", cal.name, cal),
                         DtcStore(tractor_dtcs(cal.dtc_bits)), TRACTOR_LIVE,
                         TRACTOR_CALIBRATION, {"stuck_time_s": self.controller.stuck_time_s},
                         apply=self.apply_calibration)

    def uds_dtc_word(self) -> int:
        """The DTC word of the last cycle (0 before the first)."""
        y = self.last_output
        return 0 if y is None else y.dtc

    def uds_values(self) -> Mapping[str, float]:
        """The live values after the last cycle (NaN before the first frame of an input)."""
        y = self.last_output
        veh = self.last_input.get(TgwVehicle)
        return {
            "vehicle_speed_kph": veh.ground_speed_kph if veh is not None else math.nan,
            "wheel_angle_deg": y.angle_deg if y is not None else math.nan,
            "set_point_deg": y.set_point_deg if y is not None else math.nan,
            "ecu_state": float(int(y.state)) if y is not None else 0.0,
            "dtc_word": float(y.dtc) if y is not None else 0.0,
        }

    def apply_calibration(self, name: str, value: float) -> None:
        """``stuck_time_s``: the WAS_STUCK detection time, s."""
        if name == "stuck_time_s":
            self.controller.set_stuck_time(value)

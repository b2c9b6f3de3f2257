"""The autosteer ECU behind its CAN node (``AS_ECU`` of ``tractor.dbc``).

The adapter between :class:`steer_sil.ecu.autosteer.AutosteerController` and the
generic ECU node (:mod:`steer_sil.harness.nodes.ecu`): decoded ``WAS_Angle``,
``TGW_Vehicle`` and ``GUI_SetPoint`` frames go to the controller; its output
becomes ``AS_ValveCmd`` and ``AS_Status`` whenever they are due (every 10 ms
cycle). Values saturate at the DBC ranges in the codec.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from typing import Any

from steer_sil.ecu.autosteer import AutosteerController
from steer_sil.ecu.autosteer_calibration import AutosteerCalibration
from steer_sil.harness.can.codec import Codec, Decoded
from steer_sil.harness.systems.tractor.frames import (
    AutosteerDiag,
    AutosteerStatus,
    GuidanceSetPoint,
    TgwVehicle,
    ValveCmd,
    WasAngle,
)

__all__ = ["AutosteerEcu"]


class AutosteerEcu:
    """The autosteer ECU as an ECU adapter.

    Parameters
    ----------
    calibration : AutosteerCalibration
    codec : Codec
        The system's codec (cycle time of ``AS_ValveCmd`` = control period).
    """

    inputs: tuple[str, ...] = ("WAS_Angle", "TGW_Vehicle", "GUI_SetPoint")
    outputs: tuple[str, ...] = ("AS_ValveCmd", "AS_Status", "AS_Diag")

    def __init__(self, calibration: AutosteerCalibration, codec: Codec) -> None:
        self.period_s = codec.cycle_time_s("AS_ValveCmd")
        self.controller = AutosteerController(calibration, dt_s=self.period_s)
        self.invalid_frames: dict[str, int] = {}

    def feed(self, decoded: Decoded, t: float) -> None:
        """One decoded input frame at time ``t`` (s)."""
        assert decoded.counter is not None and decoded.crc_ok is not None
        c = self.controller
        f = decoded.frame
        n, ok = decoded.counter, decoded.crc_ok
        if isinstance(f, WasAngle):
            c.on_wheel_angle(t, n, ok, f.pot_voltage_V, f.status)
        elif isinstance(f, TgwVehicle):
            c.on_vehicle(t, n, ok, f.ground_speed_kph)
        elif isinstance(f, GuidanceSetPoint):
            c.on_set_point(t, n, ok, f.target_angle_deg, f.mode, f.test_voltage_V)

    def invalid(self, name: str, t: float, reason: str) -> None:
        """A frame of input ``name`` that could not be decoded (e.g. wrong length)."""
        self.invalid_frames[name] = self.invalid_frames.get(name, 0) + 1
        self.controller.on_invalid_frame(name, t, reason)

    def cycle(self, t: float, due: Collection[str]) -> Sequence[object]:
        """One 10 ms control cycle; the valve command and the status when due."""
        y = self.controller.step(t)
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

    def stats(self) -> Mapping[str, Any]:
        """Controller statistics for ``ecu.json`` (same shape as the EPS ECU's)."""
        out = dict(self.controller.stats().to_dict())
        out["invalid_frames"] = dict(self.invalid_frames)
        return out

"""The autosteer ECU behind its CAN interface (``AS_ECU`` of ``tractor.dbc``).

The adapter between :class:`ecu.autosteer.AutosteerController` and the
generic ECU node loop of :mod:`ecu.process`: decoded ``WAS_Angle``,
``TGW_Vehicle`` and ``GUI_SetPoint`` frames go to the controller; its output
becomes ``AS_ValveCmd`` and ``AS_Status`` every 10 ms cycle.
"""

from __future__ import annotations

from typing import Any

from steer_sil.ecu.autosteer import AutosteerController
from steer_sil.ecu.autosteer_calibration import load_tractor_calibration
from steer_sil.harness.codec import (
    AutosteerStatus,
    Codec,
    Decoded,
    Frame,
    GuidanceSetPoint,
    TgwVehicle,
    ValveCmd,
    WasAngle,
)
from steer_sil.harness.scenario import Scenario

__all__ = ["TractorEcuSystem"]


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


class TractorEcuSystem:
    """ECU adapter of the tractor (see module docstring)."""

    dbc = "tractor"
    sensor_frames = ("WAS_Angle", "TGW_Vehicle", "GUI_SetPoint")
    command_frame = "AS_ValveCmd"

    def __init__(self, scen: Scenario, codec: Codec, tick_s: float) -> None:
        cal = load_tractor_calibration(scen.ecu.calibration)
        self.period_s = codec.cycle_time_s("AS_ValveCmd")
        self.controller = AutosteerController(cal, dt_s=self.period_s)

    def feed(self, d: Decoded, t: float) -> None:
        """One decoded input frame at time ``t`` (s)."""
        assert d.counter is not None and d.crc_ok is not None
        c = self.controller
        f = d.frame
        if isinstance(f, WasAngle):
            c.on_wheel_angle(t, d.counter, d.crc_ok, f.pot_voltage_V, f.status)
        elif isinstance(f, TgwVehicle):
            c.on_vehicle(t, d.counter, d.crc_ok, f.ground_speed_kph)
        elif isinstance(f, GuidanceSetPoint):
            c.on_set_point(t, d.counter, d.crc_ok, f.target_angle_deg, f.mode, f.test_voltage_V)

    def cycle(self, k: int, t: float) -> list[Frame]:
        """One 10 ms control cycle; the valve command and the status."""
        y = self.controller.step(t)
        return [
            ValveCmd(
                duty_a_pct=_clip(y.duty_a_pct, 0.0, 100.0),
                duty_b_pct=_clip(y.duty_b_pct, 0.0, 100.0),
                enable=y.enable,
            ),
            AutosteerStatus(
                state=int(y.state),
                dtc=y.dtc,
                angle_deg=_clip(y.angle_deg, -45.0, 45.0),
                set_point_deg=_clip(y.set_point_deg, -45.0, 45.0),
                input_voltage_V=_clip(y.input_voltage_V, -10.0, 10.0),
            ),
        ]

    def stats(self) -> dict[str, Any]:
        """Controller statistics for ``ecu.json`` (same shape as the EPS ECU's)."""
        return self.controller.stats().to_dict()

"""The tractor plant behind its CAN nodes (WAS, VLV, TGW and the guidance node).

The adapter between :class:`steer_sil.plant.tractor.TractorPlant` and the
generic plant node (:mod:`steer_sil.harness.nodes.plant`): it sends the frames of the
due messages (``WAS_Angle`` and ``GUI_SetPoint`` every 10 ms, ``TGW_Vehicle``
every 100 ms, per the DBC) and realises the autosteer ECU's valve command
(``AS_ValveCmd``, zero-order hold from the next tick; a lost command stream
puts the valve driver in its safe state: both coils off, the spool centres).

The plant process also plays the SIL/guidance node of ``tractor.dbc``: the
set-point frame carries the scenario's guidance (closed-loop set-points or the
open-loop test voltage).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence

from steer_sil.harness.systems.tractor.frames import (
    GuidanceSetPoint,
    TgwVehicle,
    ValveCmd,
    WasAngle,
)
from steer_sil.plant.tractor import TractorPlant, TractorTruth, WheelLoadSpec

__all__ = ["TractorPlantAdapter"]

Guidance = Callable[[float], tuple[int, float, float]]
"""``t -> (mode, target_angle_deg, test_voltage_V)`` of the guidance node."""


class TractorPlantAdapter:
    """Plant adapter of the tractor (see the module docstring).

    Parameters
    ----------
    model : {"nonlinear", "linear"}
    ground_speed_kph : float
    load : {"none", "field"}
    load_scale : float
    guidance : callable
        What the guidance node sends at time t.
    dt_s : float
        Base tick, s.
    """

    def __init__(self, model: str, ground_speed_kph: float, load: str, load_scale: float,
                 guidance: Guidance, dt_s: float) -> None:
        self.dt_s = dt_s
        self.plant = TractorPlant(model=model, dt_s=dt_s, ground_speed_kph=ground_speed_kph,
                                  load=WheelLoadSpec(kind=load, scale=load_scale))
        self.guidance = guidance
        self._sent = (0, 0.0, 0.0)
        self.truth_fields: tuple[str, ...] = (
            *TractorTruth._fields, "guidance_mode", "set_point_deg", "test_voltage_V",
        )

    def outputs(self, k: int, due: Collection[str], receiver_faults: int) -> Sequence[object]:
        """Frames of the due messages at tick ``k``."""
        out: list[object] = []
        for name in due:
            if name == "WAS_Angle":
                out.append(WasAngle(pot_voltage_V=self.plant.sensors().pot_voltage_V, status=0))
            elif name == "GUI_SetPoint":
                mode, angle, volts = self.guidance(k * self.dt_s)
                self._sent = (mode, angle, volts)
                out.append(GuidanceSetPoint(target_angle_deg=angle, mode=mode,
                                            test_voltage_V=volts))
            elif name == "TGW_Vehicle":
                out.append(TgwVehicle(ground_speed_kph=self.plant.sensors().ground_speed_kph))
        return out

    def command(self, frame: object | None, receiver_faults: int) -> None:
        """Realise the valve command from the next tick (None: driver safe state)."""
        if frame is None:
            self.plant.apply_command(0.0, 0.0, False)
            return
        assert isinstance(frame, ValveCmd)
        self.plant.apply_command(frame.duty_a_pct / 100.0, frame.duty_b_pct / 100.0,
                                 frame.enable)

    def hold(self, receiver_faults: int) -> None:
        """No new command this tick: the driver holds the last duties."""

    def step(self) -> None:
        """Advance one tick."""
        self.plant.step()

    def truth(self) -> Sequence[float]:
        """Plant truth plus what the guidance node sent."""
        return (*self.plant.truth(), *self._sent)

"""The tractor plant behind its CAN nodes (WAS, VLV, TGW and the guidance node).

The adapter between :class:`plant.tractor.TractorPlant` and the generic plant
node loop of :mod:`plant.process`: at each 1 ms tick it sends the frames that
are due (``WAS_Angle`` and ``GUI_SetPoint`` every 10 ms, ``TGW_Vehicle`` every
100 ms, per the DBC) and realises the valve command of the autosteer ECU
(``AS_ValveCmd``, zero-order hold from the next tick; a lost command stream puts
the valve driver in its safe state: both coils off, the spool centres).

The plant process also plays the SIL/guidance node of ``tractor.dbc``: the
set-point frame carries the scenario's guidance (closed-loop set-points or the
open-loop test voltage, :meth:`harness.scenario.GuidanceSpec.at`).
"""

from __future__ import annotations

from steer_sil.harness.codec import Codec, Frame, GuidanceSetPoint, TgwVehicle, ValveCmd, WasAngle
from steer_sil.harness.scenario import Scenario
from steer_sil.plant.tractor import TractorPlant, TractorTruth, WheelLoadSpec

__all__ = ["TractorPlantSystem", "build_tractor"]


def build_tractor(scen: Scenario, dt_s: float = 1e-3) -> TractorPlant:
    """The :class:`plant.tractor.TractorPlant` of a tractor scenario."""
    spec = scen.tractor
    assert spec is not None
    return TractorPlant(
        model=spec.model,
        dt_s=dt_s,
        ground_speed_kph=spec.ground_speed_kph,
        load=WheelLoadSpec(kind=spec.load, scale=spec.load_scale),
    )


class TractorPlantSystem:
    """Plant adapter of the tractor (see module docstring)."""

    dbc = "tractor"
    command_frame = "AS_ValveCmd"
    status_frame = "AS_Status"
    realtime_row_frame = "WAS_Angle"

    def __init__(self, scen: Scenario, dt_s: float, codec: Codec) -> None:
        self.scenario = scen
        self.dt_s = dt_s
        self.plant = build_tractor(scen, dt_s)
        self.command_period_ticks = max(1, round(codec.cycle_time_s("AS_ValveCmd") / dt_s))
        self.status_period_ticks = max(1, round(codec.cycle_time_s("AS_Status") / dt_s))
        self._was = max(1, round(codec.cycle_time_s("WAS_Angle") / dt_s))
        self._gui = max(1, round(codec.cycle_time_s("GUI_SetPoint") / dt_s))
        self._tgw = max(1, round(codec.cycle_time_s("TGW_Vehicle") / dt_s))
        self._guidance = (0, 0.0, 0.0)
        self.truth_fields: tuple[str, ...] = (
            *TractorTruth._fields, "guidance_mode", "set_point_deg", "test_voltage_V",
        )

    def frames(self, k: int, fault_bits: int) -> list[Frame]:
        """Frames due at tick ``k``."""
        t = k * self.dt_s
        p = self.plant
        out: list[Frame] = []
        if k % self._was == 0:
            s = p.sensors()
            out.append(WasAngle(pot_voltage_V=min(max(s.pot_voltage_V, 0.0), 6.5), status=0))
        if k % self._gui == 0:
            assert self.scenario.guidance is not None
            mode, angle, volts = self.scenario.guidance.at(t)
            self._guidance = (mode, angle, volts)
            out.append(GuidanceSetPoint(target_angle_deg=angle, mode=mode, test_voltage_V=volts))
        if k % self._tgw == 0:
            s = p.sensors()
            out.append(TgwVehicle(ground_speed_kph=min(max(s.ground_speed_kph, 0.0), 60.0)))
        return out

    def latch(self, cmd: Frame | None, fault_bits: int) -> None:
        """Realise the valve command from the next tick (None: driver safe state)."""
        if cmd is None:
            self.plant.apply_command(0.0, 0.0, False)
            return
        assert isinstance(cmd, ValveCmd)
        self.plant.apply_command(
            cmd.duty_a_pct / 100.0, cmd.duty_b_pct / 100.0, cmd.enable
        )

    def hold(self, fault_bits: int) -> None:
        """No new command this tick: the driver holds the last duties."""

    def step(self) -> None:
        """Advance one 1 ms tick."""
        self.plant.step()

    def truth(self) -> tuple[float, ...]:
        """Plant truth plus what the guidance node sent."""
        return (*self.plant.truth(), *self._guidance)

"""The tractor autosteer ECU's XCP memory: its loop gains and live signals at fixed addresses.

The one table (:func:`tractor_table`) lists what a calibration engineer sees of
:class:`steer_sil.ecu.autosteer.AutosteerController`:

* calibration (segment 0, ``FLOAT64_IEEE``): the wheel-angle loop's gains and
  limits as ``VALUE`` (the fields of
  :attr:`ValveController.RETUNABLE <steer_sil.ecu.valve_control.ValveController.RETUNABLE>`:
  PI gains, integral band and limit, anti-windup time, dead band, |u| and rate
  limits); the model, the predictor, the sensor and the diagnostics are not
  calibratable while running;
* measurements (``FLOAT32_IEEE``, states ``UBYTE``, DTC word ``ULONG``): the inputs
  the controller uses, its command and state, and ``XcpCalStatus`` (as in
  :mod:`steer_sil.ecu.xcp_eps`).

A page change is taken at the next cycle boundary
(:meth:`~steer_sil.ecu.xcp_memory.ControllerImage.apply`) through
:meth:`AutosteerController.recalibrate`; the calibration's own checks decide
whether the page's values are valid (e.g. |u| within the safety duty limit).
Event channels: 0 every control cycle (10 ms), 1 every 100 ms. ``GET_ID`` 1:
``steer_sil_tractor``. Pure: no I/O.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from steer_sil.ecu.autosteer import AutosteerController, AutosteerOutput
from steer_sil.ecu.autosteer_calibration import AutosteerCalibration
from steer_sil.ecu.xcp_memory import ControllerImage, MemoryImage, Variable
from steer_sil.ecu.xcp_slave import EventChannel

__all__ = ["TractorXcpImage", "tractor_events", "tractor_table", "tractor_values"]

_VALUES: tuple[tuple[str, str, str, float, float], ...] = (
    # name, [control] field, unit, lower, upper
    ("Ctrl_Kp", "kp_V_per_deg", "V/deg", 0.0, 10.0),
    ("Ctrl_Ki", "ki_V_per_deg_s", "V/(deg*s)", 0.0, 50.0),
    ("Ctrl_IntegralBand", "integral_band_deg", "deg", 0.0, 45.0),
    ("Ctrl_IntegralLimit", "integral_limit_V", "V", 0.0, 10.0),
    ("Ctrl_AntiWindupTime", "antiwindup_time_s", "s", 0.0, 10.0),
    ("Ctrl_DeadBand", "dead_band_V", "V", 0.0, 5.0),
    ("Ctrl_DeadBandError", "dead_band_error_deg", "deg", 0.0, 5.0),
    ("Ctrl_UMax", "u_max_V", "V", 0.0, 10.0),
    ("Ctrl_RateLimit", "rate_limit_V_s", "V/s", 0.0, 10000.0),
)
"""The calibration scalars: A2L name, field of the calibration's ``[control]``, unit, limits."""

_MEASUREMENTS: tuple[tuple[str, str, str, float, float, str], ...] = (
    ("PotVoltage", "FLOAT32_IEEE", "V", 0.0, 10.0, "wheel-angle potentiometer (last valid)"),
    ("WheelAngle", "FLOAT32_IEEE", "deg", -45.0, 45.0, "measured Ackermann angle"),
    ("TargetAngle", "FLOAT32_IEEE", "deg", -45.0, 45.0, "guidance set-point received"),
    ("SetPointUsed", "FLOAT32_IEEE", "deg", -45.0, 45.0, "set-point in use (clamped)"),
    ("GroundSpeed", "FLOAT32_IEEE", "km/h", 0.0, 60.0, "ground speed (last valid)"),
    ("InputVoltage", "FLOAT32_IEEE", "V", -10.0, 10.0, "equivalent input voltage u (> 0 left)"),
    ("DutyA", "FLOAT32_IEEE", "%", 0.0, 100.0, "coil A (right) duty"),
    ("DutyB", "FLOAT32_IEEE", "%", 0.0, 100.0, "coil B (left) duty"),
    ("AsState", "UBYTE", "", 0.0, 4.0, "ECU state (0 INIT .. 4 SAFE_STATE)"),
    ("GuidanceMode", "UBYTE", "", 0.0, 2.0, "guidance mode received (0 OFF .. 2 OPEN_LOOP_TEST)"),
    ("Dtc", "ULONG", "", 0.0, 4294967295.0, "DTC word (32 bits)"),
    ("XcpCalStatus", "UBYTE", "", 0.0, 1.0,
     "1: the ECU page holds no valid calibration (the last valid one runs)"),
)
"""The measurements: A2L name, data type, unit, limits, description."""


def tractor_table(cal: AutosteerCalibration) -> list[Variable]:
    """The autosteer ECU's memory table (the same for every calibration)."""
    rows = [Variable(name, "VALUE", "FLOAT64_IEEE", unit, f"calibration [control] {fld}", lo, hi)
            for name, fld, unit, lo, hi in _VALUES]
    rows += [Variable(name, "MEASUREMENT", dt, unit, desc, lo, hi)
             for name, dt, unit, lo, hi, desc in _MEASUREMENTS]
    return rows


def tractor_values(cal: AutosteerCalibration) -> dict[str, object]:
    """The calibration variables' values of ``cal`` (the reference page)."""
    return {name: getattr(cal.control, fld) for name, fld, *_ in _VALUES}


def tractor_events(dt_s: float) -> tuple[EventChannel, EventChannel]:
    """The event channels of an autosteer ECU of control period ``dt_s`` (s).

    >>> [(e.name, e.cycle_ms) for e in tractor_events(0.01)]
    [('cycle_10ms', 10), ('cycle_100ms', 100)]
    """
    ms = round(dt_s * 1e3)
    return EventChannel(f"cycle_{ms}ms", ms, 0), EventChannel("cycle_100ms", 100, 0)


class TractorXcpImage(ControllerImage):
    """The XCP memory of one autosteer controller (see the module docstring).

    Parameters
    ----------
    controller : AutosteerController
        The ECU software; its calibration is the reference page.
    """

    def __init__(self, controller: AutosteerController) -> None:
        cal = controller.cal
        super().__init__(controller, MemoryImage(tractor_table(cal), tractor_values(cal)),
                         tractor_events(controller.dt_s),
                         {0: f"steer-sil autosteer ECU, calibration {cal.name}",
                          1: "steer_sil_tractor"})
        self.controller = controller
        self.reference: AutosteerCalibration = cal

    def calibration(self, page: int | None = None) -> AutosteerCalibration:
        """The calibration a page's values make (default: the ECU's page).

        Raises
        ------
        ValueError
            The values are no valid calibration (the calibration's own message).
        """
        ref = self.reference
        kw: dict[str, Any] = {fld: self.values(name, page)[0] for name, fld, *_ in _VALUES}
        return dataclasses.replace(ref, control=dataclasses.replace(ref.control, **kw))

    def live(self, y: AutosteerOutput) -> dict[str, float]:
        """The measurements after a cycle with output ``y``."""
        c = self.controller
        return {
            "PotVoltage": c.pot_voltage_V,
            "WheelAngle": y.angle_deg,
            "TargetAngle": c.target_angle_deg,
            "SetPointUsed": y.set_point_deg,
            "GroundSpeed": c.ground_speed_kph,
            "InputVoltage": y.input_voltage_V,
            "DutyA": y.duty_a_pct,
            "DutyB": y.duty_b_pct,
            "AsState": int(y.state),
            "GuidanceMode": int(c.mode),
            "Dtc": y.dtc,
            "XcpCalStatus": self.status,
        }

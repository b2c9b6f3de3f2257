"""The EPS ECU's XCP memory: its calibration and live signals at fixed addresses.

The one table (:func:`eps_table`) lists what a calibration engineer sees of the
``eps`` (and ``ebus``) ECU software, :class:`steer_sil.ecu.controller.EpsController`:

* calibration (segment 0, ``FLOAT64_IEEE`` so that the reference page holds the
  calibration exactly): the support map M*_E(M_H, v) as a ``MAP`` on two
  ``AXIS_PTS`` (hand torque, vehicle speed), the torque-lead compensation and
  the torque limits as ``VALUE``;
* measurements (``FLOAT32_IEEE``, state ``UBYTE``, DTC word ``ULONG``): the inputs
  the controller uses, its references and its state, published after every
  control cycle, and ``XcpCalStatus`` (0: the ECU runs on its page's values;
  1: its page holds values that are no valid calibration, and it runs on the
  last valid ones).

:class:`EpsXcpImage` ties the table's :class:`~steer_sil.ecu.xcp_memory.MemoryImage`
to a controller. At each cycle boundary (:meth:`EpsXcpImage.apply`, before the
controller's step) it takes a changed page: it builds an
:class:`~steer_sil.ecu.calibration.EpsCalibration` from the page's values (the
calibration's own checks decide whether it is valid) and gives it to
:meth:`EpsController.recalibrate`. So a write takes effect at the first cycle
after it, the same cycle for the same sequence of writes and cycles.

The event channels (:func:`eps_events`): 0 every control cycle, 1 every 10 ms
(the ``ECU_Status`` cycle); ``GET_ID`` 1 (the A2L's name): ``steer_sil_eps``. Pure: no I/O.
"""

from __future__ import annotations

import dataclasses
import math

from steer_sil.ecu.calibration import EpsCalibration
from steer_sil.ecu.controller import EcuOutput, EpsController
from steer_sil.ecu.support_map import SupportMap
from steer_sil.ecu.xcp_memory import ControllerImage, MemoryImage, Variable
from steer_sil.ecu.xcp_slave import EventChannel

__all__ = ["EpsXcpImage", "eps_events", "eps_table", "eps_values"]

_AXIS_MH = "SupportMap_HandTorque"
_AXIS_V = "SupportMap_VehicleSpeed"

_VALUES: tuple[tuple[str, str, str, str, float, float], ...] = (
    # name, section, field, unit, lower, upper
    ("Comp_LeadTime", "compensation", "lead_time_s", "s", 0.0, 0.1),
    ("Comp_DerivativeFilter", "compensation", "derivative_filter_s", "s", 1e-4, 0.1),
    ("Safety_MaxMotorTorque", "safety", "max_motor_torque_Nm", "Nm", 0.0, 50.0),
    ("Safety_RateUp", "safety", "max_torque_rate_up_Nm_per_cycle", "Nm", 0.0, 50.0),
    ("Safety_RateDown", "safety", "max_torque_rate_down_Nm_per_cycle", "Nm", 0.0, 50.0),
    ("Safety_DriverAllowance", "safety", "driver_allowance_Nm", "Nm", 0.0, 15.0),
    ("Safety_DriverOverride", "safety", "driver_override_Nm", "Nm", 0.0, 15.0),
)
"""The calibration scalars: A2L name, calibration section and field, unit, limits."""

_MEASUREMENTS: tuple[tuple[str, str, str, float, float, str], ...] = (
    # name, datatype, unit, lower, upper, description
    ("HandTorque", "FLOAT32_IEEE", "Nm", -15.0, 15.0, "hand torque M_H (last valid)"),
    ("VehicleSpeed", "FLOAT32_IEEE", "km/h", 0.0, 280.0, "vehicle speed v (last valid)"),
    ("RotorSpeed", "FLOAT32_IEEE", "rad/s", -600.0, 600.0,
     "mechanical rotor speed (last valid)"),
    ("SteeringWheelAngle", "FLOAT32_IEEE", "deg", -1000.0, 1000.0,
     "steering-wheel angle (last valid)"),
    ("DcVoltage", "FLOAT32_IEEE", "V", 0.0, 1000.0, "inverter DC voltage (last valid)"),
    ("SupportTorqueRef", "FLOAT32_IEEE", "Nm", -150.0, 150.0,
     "support torque M*_E at the pinion after the assist factor"),
    ("MotorTorqueRequest", "FLOAT32_IEEE", "Nm", -50.0, 50.0,
     "motor torque i*M*_E before the safety limits"),
    ("MotorTorqueRef", "FLOAT32_IEEE", "Nm", -50.0, 50.0, "motor torque m*_E commanded"),
    ("IdsRef", "FLOAT32_IEEE", "A", -1000.0, 1000.0, "d-axis current reference i*_ds"),
    ("IqsRef", "FLOAT32_IEEE", "A", -1000.0, 1000.0, "q-axis current reference i*_qs"),
    ("FieldSpeed", "FLOAT32_IEEE", "rad/s", -10000.0, 10000.0,
     "field speed w*_e (electrical)"),
    ("AssistFactor", "FLOAT32_IEEE", "", 0.0, 1.0, "assist factor (ramps on faults)"),
    ("EcuState", "UBYTE", "", 0.0, 5.0, "ECU state (0 INIT .. 5 ASSIST_OFF)"),
    ("Dtc", "ULONG", "", 0.0, 4294967295.0, "DTC word (32 bits)"),
    ("XcpCalStatus", "UBYTE", "", 0.0, 1.0,
     "1: the ECU page holds no valid calibration (the last valid one runs)"),
)
"""The measurements: A2L name, data type, unit, limits, description."""


def eps_table(cal: EpsCalibration) -> list[Variable]:
    """The EPS ECU's memory table for calibration ``cal`` (its map's size).

    Examples
    --------
    >>> from steer_sil.ecu.calibration import load_calibration
    >>> [v.name for v in eps_table(load_calibration("eps"))][:3]
    ['SupportMap_HandTorque', 'SupportMap_VehicleSpeed', 'SupportMap']
    """
    m = cal.support_map
    nx, ny = len(m.hand_torque_Nm), len(m.vehicle_speed_kph)
    hi_mh = cal.diagnostics.hand_torque_range_Nm[1]
    rows = [
        Variable(_AXIS_MH, "AXIS_PTS", "FLOAT64_IEEE", "Nm",
                 "support map: hand-torque breakpoints M_H", 0.0, hi_mh, (nx,)),
        Variable(_AXIS_V, "AXIS_PTS", "FLOAT64_IEEE", "km/h",
                 "support map: vehicle-speed breakpoints v", 0.0, 1000.0, (ny,)),
        Variable("SupportMap", "MAP", "FLOAT64_IEEE", "Nm",
                 "support torque M*_E(M_H, v) at the steering pinion", 0.0,
                 m.max_support_Nm, (ny, nx), (_AXIS_MH, _AXIS_V)),
    ]
    rows += [Variable(name, "VALUE", "FLOAT64_IEEE", unit, f"calibration [{sec}] {fld}", lo, hi)
             for name, sec, fld, unit, lo, hi in _VALUES]
    rows += [Variable(name, "MEASUREMENT", dt, unit, desc, lo, hi)
             for name, dt, unit, lo, hi, desc in _MEASUREMENTS]
    return rows


def eps_values(cal: EpsCalibration) -> dict[str, object]:
    """The calibration variables' values of ``cal`` (the reference page)."""
    m = cal.support_map
    out: dict[str, object] = {
        _AXIS_MH: m.hand_torque_Nm,
        _AXIS_V: m.vehicle_speed_kph,
        "SupportMap": m.support_Nm,
    }
    for name, sec, fld, *_ in _VALUES:
        out[name] = getattr(getattr(cal, sec), fld)
    return out


def eps_events(dt_s: float) -> tuple[EventChannel, EventChannel]:
    """The event channels of an EPS ECU of control period ``dt_s`` (s).

    >>> [(e.name, e.cycle_ms) for e in eps_events(1e-3)]
    [('cycle_1ms', 1), ('cycle_10ms', 10)]
    """
    ms = round(dt_s * 1e3)
    if ms < 1 or not math.isclose(ms * 1e-3, dt_s) or 10 % ms:
        raise ValueError(f"eps_events: the control period must be 1, 2, 5 or 10 ms, got "
                         f"{dt_s * 1e3:g} ms")
    return EventChannel(f"cycle_{ms}ms", ms, 0), EventChannel("cycle_10ms", 10, 0)


class EpsXcpImage(ControllerImage):
    """The XCP memory of one EPS controller (see the module docstring and
    :class:`~steer_sil.ecu.xcp_memory.ControllerImage`).

    Parameters
    ----------
    controller : EpsController
        The ECU software; its calibration is the reference page.

    Attributes
    ----------
    memory : MemoryImage
        What the slave serves.
    events : tuple of EventChannel
        The event channels (:func:`eps_events`).
    """

    def __init__(self, controller: EpsController) -> None:
        cal = controller.cal
        super().__init__(controller, MemoryImage(eps_table(cal), eps_values(cal)),
                         eps_events(controller.dt_s),
                         {0: f"steer-sil EPS ECU, calibration {cal.name}", 1: "steer_sil_eps"})
        self.controller = controller
        self.reference: EpsCalibration = cal

    def calibration(self, page: int | None = None) -> EpsCalibration:
        """The calibration a page's values make (default: the ECU's page).

        Raises
        ------
        ValueError
            The values are no valid calibration (the calibration's own message).
        """
        ref = self.reference
        mh, v = self.values(_AXIS_MH, page), self.values(_AXIS_V, page)
        flat = self.values("SupportMap", page)
        rows = tuple(flat[j * len(mh):(j + 1) * len(mh)] for j in range(len(v)))
        smap = SupportMap(mh, v, rows, ref.support_map.max_support_Nm)
        sections: dict[str, dict[str, float]] = {}
        for name, sec, fld, *_ in _VALUES:
            sections.setdefault(sec, {})[fld] = self.values(name, page)[0]
        parts = {sec: dataclasses.replace(getattr(ref, sec), **kw)
                 for sec, kw in sections.items()}
        return dataclasses.replace(ref, support_map=smap, **parts)

    def live(self, y: EcuOutput) -> dict[str, float]:
        """The measurements after a cycle with output ``y``."""
        c = self.controller
        return {
            "HandTorque": c.hand_torque_Nm,
            "VehicleSpeed": c.vehicle_speed_kph,
            "RotorSpeed": c.rotor_speed_rad_s,
            "SteeringWheelAngle": c.steering_wheel_angle_deg,
            "DcVoltage": c.dc_voltage_V,
            "SupportTorqueRef": y.support_torque_ref_Nm,
            "MotorTorqueRequest": y.motor_torque_request_Nm,
            "MotorTorqueRef": y.motor_torque_ref_Nm,
            "IdsRef": y.ids_ref_A,
            "IqsRef": y.iqs_ref_A,
            "FieldSpeed": y.field_speed_rad_s,
            "AssistFactor": c.assist_factor,
            "EcuState": int(y.state),
            "Dtc": y.dtc,
            "XcpCalStatus": self.status,
        }

"""The EPS and e-bus plants behind their CAN nodes (TAS, INV, VGW of ``eps.dbc``/``ebus.dbc``).

The adapters between :class:`steer_sil.plant.eps.EpsPlant` (paper 000) or
:class:`steer_sil.plant.ebus.EbusPlant` (paper 001) and the generic plant node
(:mod:`steer_sil.harness.nodes.plant`): which sensor frames the plant's nodes send for
the due messages, and how a received motor command is realised. Sensor values
saturate at the DBC ranges in the codec (the frames are declared saturating),
like a real sensor.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Collection, Sequence

from steer_sil.harness.systems.eps.frames import (
    InvRotor,
    InvStatus,
    MotorCmd,
    TasTorque,
    VgwVehicle,
)
from steer_sil.plant import vehicle as _vehicle
from steer_sil.plant.car import CarParams, MovingCar
from steer_sil.plant.driver import SineReference
from steer_sil.plant.ebus import E19101, EbusPlant, EbusTruth, TorqueStep
from steer_sil.plant.eps import EpsCommand, EpsPlant, EpsPlantParams, EpsSensors, EpsTruth
from steer_sil.plant.track import Iso3888Course

__all__ = [
    "FOOTPRINT_CENTRE_AHEAD_OF_CG_M",
    "VEHICLES",
    "EbusPlantAdapter",
    "EpsPlantAdapter",
    "build_car",
    "build_course",
    "build_eps_plant",
]

VEHICLES: dict[str, _vehicle.VehicleParams] = {"touran": _vehicle.TOURAN}
"""Vehicle presets by scenario name (``[vehicle] preset``)."""

FOOTPRINT_CENTRE_AHEAD_OF_CG_M: dict[str, float] = {"touran": -0.07}
"""Where the middle of the bodywork lies ahead of the CG (m), for the cone check.

Touran 1T: overhangs ≈ 0.92 m front / 0.79 m rear (estimate from the 4.391 m length
and 2.678 m wheelbase), CG 0.45·L behind the front axle ⇒ the body centre is 0.07 m
behind the CG."""


def build_course(vehicle_preset: str, entry_m: float, exit_m: float) -> Iso3888Course:
    """The ISO 3888-1 course for a vehicle preset (cone lanes from its width)."""
    return Iso3888Course(
        vehicle_width_m=VEHICLES[vehicle_preset].width_m,
        entry_length_m=entry_m,
        runout_length_m=exit_m,
    )


def build_car(
    vehicle_preset: str,
    initial_speed_kph: float,
    course: Iso3888Course,
    *,
    target_speed_kph: float,
    driver_overrides: dict[str, float],
    speed_gain_Nm_s_m: float | None,
) -> MovingCar:
    """The moving car: vehicle preset, the paper's driver model on ``course``."""
    base = CarParams(vehicle=VEHICLES[vehicle_preset])
    drv = dataclasses.replace(base.driver, **driver_overrides)
    params = dataclasses.replace(
        base, driver=drv,
        speed_gain_Nm_s_m=base.speed_gain_Nm_s_m if speed_gain_Nm_s_m is None
        else speed_gain_Nm_s_m,
    )
    return MovingCar(params, course.trace, target_speed_m_s=target_speed_kph / 3.6,
                     initial_speed_m_s=initial_speed_kph / 3.6)


def build_eps_plant(
    *,
    dt_s: float,
    substeps: int,
    max_hand_torque_Nm: float | None,
    car: MovingCar | None,
    sine: SineReference | None,
    vehicle_speed_kph: float,
) -> EpsPlant:
    """The EPS plant: parked with a sine reference, or in a moving car."""
    params = EpsPlantParams()
    if max_hand_torque_Nm is not None:
        params = dataclasses.replace(
            params, hand=dataclasses.replace(params.hand, max_torque_Nm=max_hand_torque_Nm))
    if car is not None:
        return EpsPlant(params=params, dt_s=dt_s, substeps=substeps, car=car)
    if sine is None:
        raise ValueError("build_eps_plant: a parked car needs a sine reference")
    return EpsPlant(params=params, reference=sine, dt_s=dt_s, substeps=substeps,
                    vehicle_speed_kph=vehicle_speed_kph)


class EpsPlantAdapter:
    """The EPS plant behind TAS, INV and VGW (``eps.dbc``).

    ``INV_Status.InverterFault`` carries the inverter's own fault bits ORed with
    the command receiver's (timeout, CRC, counter, length).

    Parameters
    ----------
    plant : EpsPlant or EbusPlant
        The plant (anything with ``sensors()``, ``apply_command``, ``step``,
        ``truth`` and ``fault_bits`` like :class:`~steer_sil.plant.eps.EpsPlant`).
    truth_fields : tuple of str
        The plant's truth columns.
    """

    def __init__(self, plant: EpsPlant, truth_fields: tuple[str, ...] = EpsTruth._fields) -> None:
        self.plant = plant
        self.truth_fields = truth_fields
        self._build: dict[str, Callable[[EpsSensors, int], object]] = {
            "TAS_Torque": lambda s, f: TasTorque(hand_torque_Nm=s.hand_torque_Nm, status=0),
            "INV_Rotor": lambda s, f: InvRotor(
                rotor_speed_rad_s=s.rotor_speed_rad_s, rotor_angle_rad=s.rotor_angle_rad,
                inverter_state=s.inverter_state),
            "VGW_Vehicle": lambda s, f: VgwVehicle(
                vehicle_speed_kph=s.vehicle_speed_kph,
                steering_wheel_angle_deg=s.steering_wheel_angle_deg),
            "INV_Status": lambda s, f: InvStatus(
                ids_A=s.ids_A, iqs_A=s.iqs_A, dc_voltage_V=s.dc_voltage_V,
                inverter_state=s.inverter_state,
                fault_bits=(s.inverter_fault_bits | f) & 0xFF),
        }

    def outputs(self, k: int, due: Collection[str], receiver_faults: int) -> Sequence[object]:
        """Sensor frames of the due messages (the plant state at tick ``k``)."""
        s = self.plant.sensors()
        build = self._build
        return [build[n](s, receiver_faults) for n in due if n in build]

    def command(self, frame: object | None, receiver_faults: int) -> None:
        """Realise ``frame`` from the next tick on; None: command lost → bridge off."""
        if frame is None:
            self.plant.apply_command(None, fault_bits=receiver_faults)
            return
        assert isinstance(frame, MotorCmd)
        self.plant.apply_command(
            EpsCommand(ids_ref_A=frame.ids_ref_A, iqs_ref_A=frame.iqs_ref_A,
                       field_angle_rad=frame.field_angle_rad,
                       field_speed_rad_s=frame.field_speed_rad_s, enable=frame.enable),
            fault_bits=receiver_faults,
        )

    def hold(self, receiver_faults: int) -> None:
        """No new command this tick: keep the last one, update the receiver's fault flags."""
        self.plant.fault_bits = (self.plant.fault_bits & 0x08) | receiver_faults

    def step(self) -> None:
        """Advance the plant one tick."""
        self.plant.step()

    def truth(self) -> Sequence[float]:
        """Plant truth at the current tick."""
        return tuple(self.plant.truth())


class EbusPlantAdapter(EpsPlantAdapter):
    """The electric-bus steering drive behind the same nodes (``ebus.dbc``, paper 001)."""

    def __init__(self, gear: str, driver_torque_Nm: float, torque_start_s: float,
                 dt_s: float) -> None:
        plant = EbusPlant(params=E19101.with_gear(gear),
                          driver=TorqueStep(driver_torque_Nm, start_s=torque_start_s),
                          dt_s=dt_s)
        super().__init__(plant, EbusTruth._fields)  # type: ignore[arg-type]

"""ECU calibration: motor, field-oriented control, diagnostics, gear, safety limits, support map.

A calibration is one :class:`EpsCalibration` built from a strict TOML file (the
bundled ones live in the package ``steer_sil.ecu.calibrations``, e.g. ``eps.toml``).
Every key of the file is required, unknown keys are rejected, and each value is
type-checked before the frozen dataclasses validate their ranges, so a misspelt
key raises a :class:`CalibrationError` instead of silently doing nothing.

Units are SI unless the field name says otherwise (``_kph`` km/h, ``_Nm`` N·m,
``_deg`` degrees). Currents are peak values of the amplitude-invariant q–d–0
transform of paper 000, eq. (13) (factor 2/3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from steer_sil.ecu.calibration_file import (
    CalibrationError,
    bundled_calibrations,
    check_keys,
    check_pair,
    check_positive,
    check_range,
    check_supervision_counts,
    check_table,
    load_file,
    read_sections,
    read_table,
    read_toml,
)
from steer_sil.ecu.compensation import CompensationParams
from steer_sil.ecu.e2e import SmConfig
from steer_sil.ecu.safety import EPS_SAFETY, EpsSafetyParams
from steer_sil.ecu.support_map import SupportMap

__all__ = [
    "EPS_MOTOR",
    "CalibrationError",
    "DiagnosticParams",
    "EpsCalibration",
    "FocParams",
    "GearParams",
    "MotorParams",
    "SupervisionParams",
    "bundled_calibrations",
    "load_calibration",
]


@dataclass(frozen=True, slots=True)
class MotorParams:
    """Induction servo motor, q–d–0 model of paper 000, eqs. (13)–(16).

    ============================  ====  =============================================
    field                         unit  meaning
    ============================  ====  =============================================
    pole_pairs                    –     p_p (integer >= 1)
    stator_resistance_ohm         Ω     r_s
    rotor_resistance_ohm          Ω     r'_r (referred to the stator)
    stator_leakage_H              H     L_ls
    rotor_leakage_H               H     L'_lr
    magnetizing_H                 H     L_m = (3/2)·L_sr
    ============================  ====  =============================================

    The EPS preset (:data:`EPS_MOTOR`) is **derived**, not published: a 12 V
    EPS-class set (docs/model-reference.md: no published 12 V induction set was found)
    whose peak torque is ≈ 4 N·m at the rotor, matching the plant's motor.
    """

    pole_pairs: int
    stator_resistance_ohm: float
    rotor_resistance_ohm: float
    stator_leakage_H: float
    rotor_leakage_H: float
    magnetizing_H: float

    def __post_init__(self) -> None:
        if isinstance(self.pole_pairs, bool) or not isinstance(self.pole_pairs, int):
            raise ValueError(
                f"MotorParams.pole_pairs must be an integer >= 1, got {self.pole_pairs!r}"
            )
        if not 1 <= self.pole_pairs <= 32:
            raise ValueError(
                f"MotorParams.pole_pairs must be within [1, 32], got {self.pole_pairs}"
            )
        for name in (
            "stator_resistance_ohm",
            "rotor_resistance_ohm",
            "stator_leakage_H",
            "rotor_leakage_H",
            "magnetizing_H",
        ):
            check_positive("MotorParams", name, getattr(self, name))

    @property
    def rotor_inductance_H(self) -> float:
        """L'_r = L'_lr + L_m, H."""
        return self.rotor_leakage_H + self.magnetizing_H

    @property
    def stator_inductance_H(self) -> float:
        """L_s = L_ls + L_m, H."""
        return self.stator_leakage_H + self.magnetizing_H

    @property
    def rotor_time_constant_s(self) -> float:
        """τ_r = L'_r / r'_r, s."""
        return self.rotor_inductance_H / self.rotor_resistance_ohm


@dataclass(frozen=True, slots=True)
class FocParams:
    """Indirect rotor-field-oriented control (paper 000, eqs. (24)–(26)).

    ==============================  ======  ==========================================
    field                           unit    meaning
    ==============================  ======  ==========================================
    rated_flux_Wb                   Wb      rated rotor flux Ψ*_dr (peak convention)
    base_speed_rad_s                rad/s   mechanical rotor speed above which the
                                            flux is weakened, Ψ* = Ψ_rated·ω_b/|ω_rm|
    flux_floor_ratio                –       lower bound of Ψ*/Ψ_rated in weakening
    flux_ramp_time_s                s       raised-cosine flux build-up 0 → Ψ_rated
    speed_filter_time_s             s       first-order low-pass on |ω_rm| feeding
                                            the flux weakening (gives dΨ*/dt)
    current_limit_A                 A       |i*_s| limit (peak), priority to i*_ds
    torque_limit_Nm                 N·m     |m*_E| limit at the rotor
    field_angle_advance_s           s       the sent θ*_e is advanced by ω*_e times
                                            this (the plant applies a command from
                                            the start of the next period)
    ==============================  ======  ==========================================
    """

    rated_flux_Wb: float = 0.02
    base_speed_rad_s: float = 110.0
    flux_floor_ratio: float = 0.25
    flux_ramp_time_s: float = 0.2
    speed_filter_time_s: float = 0.005
    current_limit_A: float = 100.0
    torque_limit_Nm: float = 4.2
    field_angle_advance_s: float = 1e-3

    def __post_init__(self) -> None:
        for name in (
            "rated_flux_Wb",
            "base_speed_rad_s",
            "flux_ramp_time_s",
            "speed_filter_time_s",
            "current_limit_A",
            "torque_limit_Nm",
        ):
            check_positive("FocParams", name, getattr(self, name))
        check_range("FocParams", "flux_floor_ratio", self.flux_floor_ratio, 0.01, 1.0, "")
        check_range(
            "FocParams", "field_angle_advance_s", self.field_angle_advance_s, 0.0, 0.1, "s"
        )


@dataclass(frozen=True, slots=True)
class SupervisionParams:
    """The E2E supervision of an ECU's inputs: the part every ECU's diagnostics share.

    ==============================  ======  ==========================================
    field                           unit    meaning
    ==============================  ======  ==========================================
    timeout_cycles                  –       missed cycles before a timeout (E2E)
    max_delta_counter               –       largest accepted alive-counter step
    recovery_frames                 –       consecutive good frames that clear a DTC
    e2e_window_init                 –       E2E state machine: WindowSizeInit
    e2e_min_ok_init                 –       MinOkStateInit
    e2e_max_error_init              –       MaxErrorStateInit
    e2e_window_valid                –       WindowSizeValid
    e2e_min_ok_valid                –       MinOkStateValid
    e2e_max_error_valid             –       MaxErrorStateValid
    e2e_max_error_invalid           –       MaxErrorStateInvalid
    ==============================  ======  ==========================================

    The E2E state machine (:class:`steer_sil.ecu.e2e.E2EStateMachine`) of each input uses
    ``recovery_frames`` as WindowSizeInvalid and MinOkStateInvalid: a faulty
    input is VALID again after that many consecutive OK frames
    (:meth:`sm_config`). A subclass adds its ECU's range checks and cycle times
    and validates the whole set in its ``__post_init__``.
    """

    timeout_cycles: int = 3
    max_delta_counter: int = 1
    recovery_frames: int = 50
    e2e_window_init: int = 1
    e2e_min_ok_init: int = 1
    e2e_max_error_init: int = 0
    e2e_window_valid: int = 3
    e2e_min_ok_valid: int = 1
    e2e_max_error_valid: int = 0
    e2e_max_error_invalid: int = 0

    def sm_config(self) -> SmConfig:
        """The E2E state machine thresholds of every input.

        WindowSizeInvalid and MinOkStateInvalid are ``recovery_frames``.

        >>> SupervisionParams().sm_config().min_ok_state_invalid
        50
        """
        n = self.recovery_frames
        return SmConfig(
            window_size_init=self.e2e_window_init,
            window_size_valid=self.e2e_window_valid,
            window_size_invalid=n,
            min_ok_state_init=self.e2e_min_ok_init,
            max_error_state_init=self.e2e_max_error_init,
            min_ok_state_valid=self.e2e_min_ok_valid,
            max_error_state_valid=self.e2e_max_error_valid,
            min_ok_state_invalid=n,
            max_error_state_invalid=self.e2e_max_error_invalid,
        )


@dataclass(frozen=True, slots=True)
class DiagnosticParams(SupervisionParams):
    """Input monitoring (E2E, range checks) and the safe-state ramps of the EPS ECU.

    The fields of :class:`SupervisionParams`, then:

    ==============================  ======  ==========================================
    field                           unit    meaning
    ==============================  ======  ==========================================
    ramp_down_s                     s       assist factor 1 → 0 on a fault
    ramp_up_s                       s       assist factor 0 → 1 after recovery
    hand_torque_range_Nm            N·m     plausible hand torque (lo, hi)
    rotor_speed_range_rad_s         rad/s   plausible mechanical rotor speed (lo, hi)
    vehicle_speed_range_kph         km/h    plausible vehicle speed (lo, hi)
    tas_cycle_s                     s       TAS_Torque cycle time (DBC)
    rotor_cycle_s                   s       INV_Rotor cycle time (DBC)
    vehicle_cycle_s                 s       VGW_Vehicle cycle time (DBC)
    inverter_status_cycle_s         s       INV_Status cycle time (DBC)
    ==============================  ======  ==========================================

    With the defaults a VALID input tolerates two
    consecutive repeated or missing frames (window 3, one OK) and no CRC,
    length or sequence error; the third repetition in a row raises its DTC.
    """

    ramp_down_s: float = 0.2
    ramp_up_s: float = 0.5
    hand_torque_range_Nm: tuple[float, float] = (-15.0, 15.0)
    rotor_speed_range_rad_s: tuple[float, float] = (-600.0, 600.0)
    vehicle_speed_range_kph: tuple[float, float] = (0.0, 280.0)
    tas_cycle_s: float = 1e-3
    rotor_cycle_s: float = 1e-3
    vehicle_cycle_s: float = 10e-3
    inverter_status_cycle_s: float = 10e-3

    def __post_init__(self) -> None:
        check_supervision_counts("DiagnosticParams", self)
        try:
            self.sm_config()
        except ValueError as e:
            raise ValueError(f"DiagnosticParams: {e}") from None
        for name in (
            "ramp_down_s",
            "ramp_up_s",
            "tas_cycle_s",
            "rotor_cycle_s",
            "vehicle_cycle_s",
            "inverter_status_cycle_s",
        ):
            check_positive("DiagnosticParams", name, getattr(self, name))
        check_pair("DiagnosticParams", "hand_torque_range_Nm", self.hand_torque_range_Nm, "N·m")
        check_pair(
            "DiagnosticParams", "rotor_speed_range_rad_s", self.rotor_speed_range_rad_s, "rad/s"
        )
        check_pair(
            "DiagnosticParams", "vehicle_speed_range_kph", self.vehicle_speed_range_kph, "km/h"
        )


@dataclass(frozen=True, slots=True)
class GearParams:
    """Double-pinion rack with a servo gear (paper 000, Fig. 1).

    ==============================  ====  =============================================
    field                           unit  meaning
    ==============================  ====  =============================================
    servo_gear_ratio                –     i_g, motor : servo pinion (≈ 20, docs/model-reference.md)
    steering_pinion_radius_m        m     steering pinion pitch radius (≈ 7.1 mm)
    servo_pinion_radius_m           m     servo pinion pitch radius (same rack)
    ==============================  ====  =============================================
    """

    servo_gear_ratio: float = 20.0
    steering_pinion_radius_m: float = 0.0071
    servo_pinion_radius_m: float = 0.0071

    def __post_init__(self) -> None:
        check_range("GearParams", "servo_gear_ratio", self.servo_gear_ratio, 1.0, 200.0, "")
        for name in ("steering_pinion_radius_m", "servo_pinion_radius_m"):
            check_range("GearParams", name, getattr(self, name), 1e-3, 0.05, "m")

    @property
    def ratio(self) -> float:
        """i = r_servo / (r_steering · i_g): steering-wheel angle per rotor angle.

        By the power balance of the ideal gear, the motor torque for a support
        torque M*_E at the steering pinion is m*_E = i·M*_E (paper 000, sec. 2.5).
        The servo gear efficiency is **not** compensated.

        >>> GearParams().ratio
        0.05
        """
        return (self.servo_pinion_radius_m / self.steering_pinion_radius_m) / self.servo_gear_ratio


@dataclass(frozen=True, slots=True)
class EpsCalibration:
    """Complete ECU calibration of one steering system.

    Parameters
    ----------
    name : str
        Calibration name (e.g. ``"eps"``).
    motor : MotorParams
    foc : FocParams
    diagnostics : DiagnosticParams
    gear : GearParams
    compensation : CompensationParams
        Torque-derivative (lead) compensation before the map (steer_sil.ecu.compensation).
    support_map : SupportMap
        M*_E(M_H, v) at the steering pinion, N·m.
    intended_hand_torque_Nm : tuple of float
        (lo, hi): the peak hand-torque range the map is designed for when
        parking, N·m; 0 < lo < hi <= the plausible hand-torque limit.
    safety : EpsSafetyParams
        Torque, rate and driver-override limits and the rotor plausibility
        check (:mod:`steer_sil.ecu.safety`); default: the ``eps`` values.
    """

    name: str
    motor: MotorParams
    foc: FocParams
    diagnostics: DiagnosticParams
    gear: GearParams
    compensation: CompensationParams
    support_map: SupportMap
    intended_hand_torque_Nm: tuple[float, float]
    safety: EpsSafetyParams = EPS_SAFETY

    def __post_init__(self) -> None:
        lo, hi = self.intended_hand_torque_Nm
        hi_max = self.diagnostics.hand_torque_range_Nm[1]
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi <= hi_max):
            raise ValueError(
                f"EpsCalibration.intended_hand_torque_Nm must satisfy 0 < lo < hi <= "
                f"{hi_max:g} N·m, got ({lo:g}, {hi:g})"
            )
        over = self.safety.driver_override_Nm
        if over > hi_max:
            raise ValueError(
                f"EpsCalibration.safety.driver_override_Nm must be <= {hi_max:g} N·m "
                f"(the plausible hand-torque limit), got {over:g}"
            )

    @property
    def gear_ratio(self) -> float:
        """i (rotor → steering-wheel angle), m*_E = i·M*_E; see :attr:`GearParams.ratio`."""
        return self.gear.ratio


EPS_MOTOR = MotorParams(
    pole_pairs=2,  # derived (plant engineer's 12 V EPS set)
    stator_resistance_ohm=0.012,  # derived
    rotor_resistance_ohm=0.009,  # derived
    stator_leakage_H=25e-6,  # derived
    rotor_leakage_H=25e-6,  # derived
    magnetizing_H=0.5e-3,  # derived: L'_r = 0.525 mH, τ_r = 58.3 ms
)
"""12 V EPS-class induction servo motor, the plant's set (derived, see MotorParams)."""


# ---------------------------------------------------------------------------
# TOML loader
# ---------------------------------------------------------------------------

_SECTIONS: dict[str, type[Any]] = {
    "motor": MotorParams,
    "foc": FocParams,
    "diagnostics": DiagnosticParams,
    "gear": GearParams,
    "compensation": CompensationParams,
    "safety": EpsSafetyParams,
}
_TOP_SCALARS: dict[str, Any] = {
    "name": str,
    "intended_hand_torque_Nm": tuple[float, float],
}
_MAP_KEYS: dict[str, Any] = {
    "hand_torque_Nm": list[float],
    "vehicle_speed_kph": list[float],
    "support_Nm": list[list[float]],
    "max_support_Nm": float,
}


def _parse(where: str, text: str) -> EpsCalibration:
    doc = read_toml(where, text)
    top_schema: dict[str, Any] = {**_TOP_SCALARS, **{s: dict for s in _SECTIONS}}
    top_schema["support_map"] = dict
    check_keys(where, doc, top_schema)
    for key, tp in top_schema.items():
        if tp is dict:
            check_table(where, doc, key)
    top = read_table(where, {k: doc[k] for k in _TOP_SCALARS}, "", _TOP_SCALARS)
    parts = read_sections(where, doc, _SECTIONS)
    m = read_table(where, doc["support_map"], "support_map.", _MAP_KEYS)
    try:
        smap = SupportMap(
            tuple(m["hand_torque_Nm"]),
            tuple(m["vehicle_speed_kph"]),
            tuple(tuple(r) for r in m["support_Nm"]),
            m["max_support_Nm"],
        )
    except ValueError as e:
        raise CalibrationError(f"{where}: [support_map] {e}") from e
    try:
        return EpsCalibration(support_map=smap, **top, **parts)
    except ValueError as e:
        raise CalibrationError(f"{where}: {e}") from e


def load_calibration(name_or_path: str | Path) -> EpsCalibration:
    """Load a calibration by bundled name (``"eps"``) or from a TOML file path.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A bundled name (file ``ecu/calibrations/<name>.toml``, found with
        :mod:`importlib.resources`, so it works from a wheel) or a path to a
        ``.toml`` file. A ``Path`` or a string containing a path separator or
        ending in ``.toml`` is treated as a path.

    Returns
    -------
    EpsCalibration

    Raises
    ------
    CalibrationError
        One line naming the file, the key path and what was expected.

    Examples
    --------
    >>> cal = load_calibration("eps")
    >>> cal.gear_ratio, cal.motor.pole_pairs
    (0.05, 2)
    """
    return load_file(name_or_path, _parse, list_bundled=True)

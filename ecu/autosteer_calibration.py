"""Calibration of the tractor autosteer ECU (paper 002 E/H steering), strict TOML loader.

The bundled file is ``ecu/calibrations/tractor.toml``; :func:`load_tractor_calibration`
reads it (or any path) with the same strict rules as :mod:`steer_sil.ecu.calibration`: every
key required, unknown keys rejected, types checked, then the frozen dataclasses
validate their ranges; every error is one line naming the file and the key.
(``steer_sil.ecu.calibration.load_calibration`` loads EPS calibrations only.)

Units: SI unless the key says otherwise (``_deg``, ``_mm``, ``_kph``, ``_V``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from steer_sil.ecu.calibration import SupervisionParams
from steer_sil.ecu.calibration_file import (
    CalibrationError,
    check_keys,
    check_pair,
    check_positive,
    check_supervision_counts,
    load_file,
    read_sections,
    read_table,
    read_toml,
)
from steer_sil.ecu.safety import TRACTOR_SAFETY, DutySafetyParams
from steer_sil.ecu.valve_control import ValveControlParams

__all__ = [
    "AsDtc",
    "AutosteerCalibration",
    "AutosteerDiagnosticParams",
    "DtcBits",
    "SensorCalibration",
    "load_tractor_calibration",
]


@dataclass(frozen=True, slots=True)
class SensorCalibration:
    """Wheel-angle potentiometer: volts → right-actuator mm → Ackermann deg.

    =============================  ========  ============================================
    field                          unit      meaning
    =============================  ========  ============================================
    pot_gain_mm_per_V              mm/V      eq. (10) slope:  L = gain·V + offset
    pot_offset_mm                  mm        eq. (10) offset
    ackermann_quad_deg_per_mm2     deg/mm²   eq. (6):  θ = quad·L² + lin·L
    ackermann_lin_deg_per_mm       deg/mm    eq. (6) linear coefficient
    valid_band_V                   V         (lo, hi) plausible pot volts
    =============================  ========  ============================================
    """

    pot_gain_mm_per_V: float = -43.365
    pot_offset_mm: float = 100.605
    ackermann_quad_deg_per_mm2: float = -0.0005
    ackermann_lin_deg_per_mm: float = -0.3335
    valid_band_V: tuple[float, float] = (0.25, 4.75)

    def __post_init__(self) -> None:
        for name in (
            "pot_gain_mm_per_V",
            "pot_offset_mm",
            "ackermann_quad_deg_per_mm2",
            "ackermann_lin_deg_per_mm",
        ):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"SensorCalibration.{name} must be finite")
        if self.pot_gain_mm_per_V == 0.0 or self.ackermann_lin_deg_per_mm == 0.0:
            raise ValueError("SensorCalibration: pot_gain_mm_per_V and ackermann_lin "
                             "must be non-zero")  # fmt: skip
        check_pair("SensorCalibration", "valid_band_V", self.valid_band_V, "V")
        lo, hi = self.valid_band_V
        if not 0.0 <= lo < hi <= 6.5:
            raise ValueError(
                f"SensorCalibration.valid_band_V must lie within [0, 6.5] V, got ({lo:g}, {hi:g})"
            )

    def angle_deg(self, pot_V: float) -> float:
        """Ackermann angle θ (deg, positive left) for the pot volts ``pot_V`` (eqs 10, 6).

        >>> abs(SensorCalibration().angle_deg(100.605 / 43.365)) < 1e-9
        True
        """
        L = self.pot_gain_mm_per_V * pot_V + self.pot_offset_mm
        return (self.ackermann_quad_deg_per_mm2 * L + self.ackermann_lin_deg_per_mm) * L


@dataclass(frozen=True, slots=True)
class AutosteerDiagnosticParams(SupervisionParams):
    """Input supervision of the autosteer ECU.

    The fields of :class:`steer_sil.ecu.calibration.SupervisionParams` (here
    ``recovery_frames`` 20 by default), then:

    =============================  ======  ============================================
    field                          unit    meaning
    =============================  ======  ============================================
    was_cycle_s                    s       WAS_Angle cycle (DBC: 10 ms)
    set_point_cycle_s              s       GUI_SetPoint cycle (DBC: 10 ms)
    vehicle_cycle_s                s       TGW_Vehicle cycle (DBC: 100 ms)
    stuck_time_s                   s       T_stuck: hard command without movement
    stuck_noise_deg                deg     movement below this is "no change"
    stuck_command_V                V       |u| at or above this is "commanded hard"
    ground_speed_range_kph         km/h    plausible ground speed (lo, hi)
    target_angle_range_deg         deg     plausible set-point (lo, hi)
    test_voltage_range_V           V       plausible open-loop test voltage (lo, hi)
    =============================  ======  ============================================
    """

    recovery_frames: int = 20
    was_cycle_s: float = 0.01
    set_point_cycle_s: float = 0.01
    vehicle_cycle_s: float = 0.1
    stuck_time_s: float = 0.5
    stuck_noise_deg: float = 0.5
    stuck_command_V: float = 3.0
    ground_speed_range_kph: tuple[float, float] = (0.0, 60.0)
    target_angle_range_deg: tuple[float, float] = (-45.0, 45.0)
    test_voltage_range_V: tuple[float, float] = (-10.0, 10.0)

    def __post_init__(self) -> None:
        check_supervision_counts("AutosteerDiagnosticParams", self)
        for name in (
            "was_cycle_s",
            "set_point_cycle_s",
            "vehicle_cycle_s",
            "stuck_time_s",
            "stuck_noise_deg",
            "stuck_command_V",
        ):
            check_positive("AutosteerDiagnosticParams", name, getattr(self, name))
        check_pair("AutosteerDiagnosticParams", "ground_speed_range_kph",
                    self.ground_speed_range_kph, "km/h")  # fmt: skip
        check_pair("AutosteerDiagnosticParams", "target_angle_range_deg",
                    self.target_angle_range_deg, "deg")  # fmt: skip
        check_pair("AutosteerDiagnosticParams", "test_voltage_range_V",
                    self.test_voltage_range_V, "V")  # fmt: skip
        try:
            self.sm_config()
        except ValueError as e:
            raise ValueError(f"AutosteerDiagnosticParams: {e}") from None


class AsDtc(enum.IntFlag):
    """DTC word of the autosteer ECU (``AsDtc``, 32 bit): the bundled bit layout.

    Bits 0..14 keep their 16-bit meaning; new bits are appended. The bit numbers
    are the defaults of :class:`DtcBits` (the calibration's ``[dtc_bits]``).

    =====  ==================  =====================================================
    bit    name                set when
    =====  ==================  =====================================================
    0      WAS_CRC             a WAS_Angle frame fails its CRC
    1      WAS_COUNTER         its alive counter jumps (> max_delta_counter)
    2      WAS_TIMEOUT         no usable frame for 3 cycles / 3 cycles without any
    3      WAS_VOLTS_LOW       pot volts below the valid band (also NaN)
    4      WAS_VOLTS_HIGH      pot volts above the valid band
    5      WAS_STUCK           hard command, angle does not move for T_stuck
    6      WAS_STATUS          WasStatus != 0
    7-10   SET_POINT_*         GUI_SetPoint CRC, counter, timeout, range
    11-14  VEHICLE_*           TGW_Vehicle CRC, counter, timeout, range
    15     WAS_REPEATED        3 WAS_Angle frames in a row repeat the counter
    16     WAS_LENGTH          a WAS_Angle frame of the wrong length
    17     SET_POINT_REPEATED  the same for GUI_SetPoint
    18     SET_POINT_LENGTH
    19     VEHICLE_REPEATED    the same for TGW_Vehicle
    20     VEHICLE_LENGTH
    21     WAS_RATE            the angle changed faster than the cylinders can
                               move it (``safety.max_angle_rate_deg_s``)
    22-31  –                   reserved (0)
    =====  ==================  =====================================================
    """

    WAS_CRC = 1 << 0
    WAS_COUNTER = 1 << 1
    WAS_TIMEOUT = 1 << 2
    WAS_VOLTS_LOW = 1 << 3
    WAS_VOLTS_HIGH = 1 << 4
    WAS_STUCK = 1 << 5
    WAS_STATUS = 1 << 6
    SET_POINT_CRC = 1 << 7
    SET_POINT_COUNTER = 1 << 8
    SET_POINT_TIMEOUT = 1 << 9
    SET_POINT_RANGE = 1 << 10
    VEHICLE_CRC = 1 << 11
    VEHICLE_COUNTER = 1 << 12
    VEHICLE_TIMEOUT = 1 << 13
    VEHICLE_RANGE = 1 << 14
    WAS_REPEATED = 1 << 15
    WAS_LENGTH = 1 << 16
    SET_POINT_REPEATED = 1 << 17
    SET_POINT_LENGTH = 1 << 18
    VEHICLE_REPEATED = 1 << 19
    VEHICLE_LENGTH = 1 << 20
    WAS_RATE = 1 << 21


@dataclass(frozen=True, slots=True)
class DtcBits:
    """Bit number (0..31) of each DTC in the 32-bit ``AsDtc``; all distinct.

    WAS_Angle faults and the GUI_SetPoint faults put the ECU into SAFE_STATE;
    TGW_Vehicle faults are reported only (the ground speed is not used by the
    wheel-angle loop). The defaults are :class:`AsDtc`.
    """

    was_crc: int = 0
    was_counter: int = 1
    was_timeout: int = 2
    was_volts_low: int = 3
    was_volts_high: int = 4
    was_stuck: int = 5
    was_status: int = 6
    set_point_crc: int = 7
    set_point_counter: int = 8
    set_point_timeout: int = 9
    set_point_range: int = 10
    vehicle_crc: int = 11
    vehicle_counter: int = 12
    vehicle_timeout: int = 13
    vehicle_range: int = 14
    was_repeated: int = 15
    was_length: int = 16
    set_point_repeated: int = 17
    set_point_length: int = 18
    vehicle_repeated: int = 19
    vehicle_length: int = 20
    was_rate: int = 21

    def __post_init__(self) -> None:
        seen: dict[int, str] = {}
        for f in fields(self):
            b = getattr(self, f.name)
            if isinstance(b, bool) or not isinstance(b, int) or not 0 <= b <= 31:
                raise ValueError(f"DtcBits.{f.name} must be an integer within [0, 31], got {b!r}")
            if b in seen:
                raise ValueError(f"DtcBits.{f.name} uses bit {b}, already used by {seen[b]}")
            seen[b] = f.name

    def mask(self, name: str) -> int:
        """The bit value ``1 << bit`` of the DTC ``name``.

        >>> DtcBits().mask("was_stuck")
        32
        """
        return 1 << int(getattr(self, name))

    def names(self, dtc: int) -> tuple[str, ...]:
        """Names of the DTCs set in ``dtc``, lowest bit first.

        >>> DtcBits().names(0b101)
        ('was_crc', 'was_timeout')
        """
        pairs = sorted((getattr(self, f.name), f.name) for f in fields(self))
        return tuple(n for b, n in pairs if dtc >> b & 1)


@dataclass(frozen=True, slots=True)
class AutosteerCalibration:
    """Complete calibration of the autosteer ECU.

    Parameters
    ----------
    name : str
    control : ValveControlParams
        Wheel-angle loop (:mod:`steer_sil.ecu.valve_control`).
    sensor : SensorCalibration
    diagnostics : AutosteerDiagnosticParams
    dtc_bits : DtcBits
    safety : DutySafetyParams
        Duty, duty-step and wheel-angle-rate limits (:mod:`steer_sil.ecu.safety`); the
        control's own limits must lie within them.
    """

    name: str
    control: ValveControlParams
    sensor: SensorCalibration
    diagnostics: AutosteerDiagnosticParams
    dtc_bits: DtcBits
    safety: DutySafetyParams = TRACTOR_SAFETY

    def __post_init__(self) -> None:
        c, s = self.control, self.safety
        duty = 100.0 * c.u_max_V / c.u_full_V
        if duty > s.max_duty_pct + 1e-9:
            raise ValueError(
                f"AutosteerCalibration: control.u_max_V = {c.u_max_V:g} V is {duty:g} % duty, "
                f"above safety.max_duty_pct = {s.max_duty_pct:g} %"
            )


_SECTIONS: dict[str, type[Any]] = {
    "control": ValveControlParams,
    "sensor": SensorCalibration,
    "diagnostics": AutosteerDiagnosticParams,
    "dtc_bits": DtcBits,
    "safety": DutySafetyParams,
}


def _parse(where: str, text: str) -> AutosteerCalibration:
    doc = read_toml(where, text)
    check_keys(where, doc, {"name": str, **{s: dict for s in _SECTIONS}})
    top = read_table(where, {"name": doc["name"]}, "", {"name": str})
    parts = read_sections(where, doc, _SECTIONS)
    try:
        return AutosteerCalibration(name=top["name"], **parts)
    except ValueError as e:
        raise CalibrationError(f"{where}: {e}") from e


def load_tractor_calibration(name_or_path: str | Path = "tractor") -> AutosteerCalibration:
    """Load an autosteer calibration by bundled name (``"tractor"``) or from a TOML path.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A bundled name (``ecu/calibrations/<name>.toml``) or a path (a ``Path``, or
        a string containing a separator or ending in ``.toml``).

    Returns
    -------
    AutosteerCalibration

    Raises
    ------
    CalibrationError
        One line naming the file, the key and what was expected.

    Examples
    --------
    >>> cal = load_tractor_calibration()
    >>> cal.control.asymmetry_gain, cal.dtc_bits.was_stuck
    (1.18, 5)
    """
    return load_file(name_or_path, _parse, list_bundled=False)

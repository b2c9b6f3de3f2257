"""EPS ECU control function: support map → motor torque → field-oriented control.

:class:`EpsController` is the whole per-cycle control software of the ``eps``
ECU without any I/O: ``harness/nodes/ecu.py`` decodes the CAN frames, calls the
``on_*`` methods with plain values, calls :meth:`EpsController.step` once per
1 ms cycle and encodes the returned :class:`EcuOutput`.

Per cycle (paper 000, Fig. 9): M*_E = SupportMap(M_H, v) (N·m at the pinion);
m*_E = i·M*_E·(assist factor) at the rotor (i = 1/20, servo gear efficiency not
compensated); the safety limits of :class:`steer_sil.ecu.safety.TorqueLimiter` bound m*_E
(magnitude, no torque against a driver who steers beyond the override
threshold, rate up/down per cycle); :func:`steer_sil.ecu.foc.step` turns m*_E and ω_rm
into i*_ds, i*_qs, θ*_e, ω*_e (eqs. 24–26). Signs: a positive hand torque gives
a positive M*_E and m*_E (same direction of rotation as the driver's torque
through the gear).

States (:class:`EcuState`)
--------------------------
INIT
    Inverter disabled until every input (TAS_Torque, INV_Rotor, VGW_Vehicle,
    INV_Status) has delivered a good frame and no DTC is set.
FLUX_BUILD
    Inverter enabled, raised-cosine flux build-up, no torque.
ASSIST
    Assist; the assist factor ramps 0 → 1 over ``ramp_up_s`` (after start-up
    and after a recovery), then stays 1.
ASSIST_OFF
    ``assist_enabled=False``: flux held, m*_E = 0, M*_E = 0.
RAMP_DOWN
    A DTC is active: the assist factor falls linearly to 0 over ``ramp_down_s``,
    applied to the last valid M*_E, frozen at the entry of the ramp (for a
    TAS_Torque fault that is the map of the last valid hand torque); then FAULT.
FAULT
    Zero torque. The inverter stays enabled and holds the flux, so that assist
    resumes without a new flux build, **except** when an INV_Rotor bit (4..7,
    16, 17), ROTOR_PLAUSIBILITY (24) or the inverter-fault bit (12) is set:
    without a valid rotor speed the slip
    frequency of eq. (26) cannot orient the field (an error of a few rad/s in
    ω_r is of the order of the rated slip), and a faulty inverter cannot realise
    a command, so these faults skip the ramp (immediate zero torque) and
    disable the inverter; the flux is rebuilt (FLUX_BUILD) after the recovery.

When all DTC bits have cleared (each input delivered ``recovery_frames``
consecutive good frames) the state returns to ASSIST (via FLUX_BUILD when the
flux is not established) and the assist factor ramps back up.

Every value used is the last one from a good frame: frames with a bad CRC, a
wrong length, a wrong or repeated counter, or implausible values never update
the inputs (:mod:`steer_sil.ecu.diagnostics` gives the DTC word and when each bit is set).

Node-loop interface
-------------------
``on_hand_torque``, ``on_rotor``, ``on_vehicle``, ``on_inverter_status`` for each
decoded frame (alive counter and CRC result included); :meth:`EpsController.on_invalid_frame`
for a frame of a supervised input (:data:`steer_sil.ecu.diagnostics.INPUT_NAMES`) that
could not be decoded because of its length; :meth:`EpsController.step` once per
cycle; :meth:`EpsController.stats` at the end.

Step cost
---------
Measured with ``timeit`` on the development machine (CPython 3.11): receiving
TAS_Torque + INV_Rotor every cycle, VGW_Vehicle + INV_Status every 10th, and
one :meth:`EpsController.step` in ASSIST at 50 rad/s take **≈ 11 µs** per 1 ms
cycle (best of 7 × 20 000 cycles; pure Python floats, no numpy in the hot
path). The E2E state machines, the safety limiter and the rotor plausibility
check added ≈ 4 µs (the same loop took 7.2 µs without them); see
``tests/test_controller.py::test_step_cost``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

from steer_sil.ecu import foc
from steer_sil.ecu.calibration import EpsCalibration
from steer_sil.ecu.compensation import TorqueLead
from steer_sil.ecu.diagnostics import ROTOR_BITS, Diagnostics, Dtc, InputMonitor, dtc_names
from steer_sil.ecu.safety import RotorPlausibility, TorqueLimiter

__all__ = ["ControllerStats", "EcuOutput", "EcuState", "EpsController", "InputStats", "RunCounts"]

_HARD_BITS = ROTOR_BITS | int(Dtc.INVERTER_FAULT)


class EcuState(enum.IntEnum):
    """ECU operating state (sent in the status frame)."""

    INIT = 0
    FLUX_BUILD = 1
    ASSIST = 2
    RAMP_DOWN = 3
    FAULT = 4
    ASSIST_OFF = 5


_INIT = EcuState.INIT
_FLUX_BUILD = EcuState.FLUX_BUILD
_ASSIST = EcuState.ASSIST
_RAMP_DOWN = EcuState.RAMP_DOWN
_FAULT = EcuState.FAULT
_ASSIST_OFF = EcuState.ASSIST_OFF


@dataclass(frozen=True, slots=True)
class EcuOutput:
    """Motor command and status of one cycle.

    Attributes
    ----------
    enable : bool
        Inverter enable.
    ids_ref_A, iqs_ref_A : float
        i*_ds, i*_qs in the rotor-field frame, A (peak, 2/3 transform).
    field_angle_rad : float
        θ*_e advanced by ``field_angle_advance_s``, rad electrical, [0, 2π).
    field_speed_rad_s : float
        ω*_e, rad/s electrical.
    state : EcuState
    dtc : int
        The full DTC word, 32 bits (see :class:`steer_sil.ecu.diagnostics.Dtc`).
    support_torque_ref_Nm : float
        M*_E at the steering pinion after the assist factor (the request), N·m.
    motor_torque_ref_Nm : float
        m*_E at the rotor as commanded after the safety limits and the FOC
        torque/current limits, N·m (= i·M*_E within the limits).
    torque_limited, rate_limited : bool
        The magnitude / the rate limit of :class:`steer_sil.ecu.safety.TorqueLimiter`
        changed m*_E this cycle.
    driver_override : bool
        |M_H| >= ``safety.driver_override_Nm``: no torque against the driver.
    driver_limited : bool
        The driver-override bound changed m*_E this cycle.
    motor_torque_request_Nm : float
        i·M*_E before the safety limits, N·m.
    """

    enable: bool
    ids_ref_A: float
    iqs_ref_A: float
    field_angle_rad: float
    field_speed_rad_s: float
    state: EcuState
    dtc: int
    support_torque_ref_Nm: float
    motor_torque_ref_Nm: float
    torque_limited: bool = False
    rate_limited: bool = False
    driver_override: bool = False
    driver_limited: bool = False
    motor_torque_request_Nm: float = 0.0


@dataclass(frozen=True, slots=True)
class InputStats:
    """E2E and plausibility counts of one input."""

    name: str
    ok_frames: int
    repeats: int
    crc_errors: int
    sequence_errors: int
    timeouts: int
    range_errors: int
    length_errors: int = 0
    no_new_data: int = 0
    e2e_state: str = "NODATA"

    def counts(self) -> dict[str, int]:
        """The counts by name (for ``summary.json``)."""
        return {
            "ok_frames": self.ok_frames,
            "repeats": self.repeats,
            "crc_errors": self.crc_errors,
            "sequence_errors": self.sequence_errors,
            "timeouts": self.timeouts,
            "range_errors": self.range_errors,
            "length_errors": self.length_errors,
            "no_new_data": self.no_new_data,
        }

    @classmethod
    def of(cls, m: InputMonitor) -> InputStats:
        """Snapshot of a monitor's counts."""
        e = m.e2e
        return cls(
            e.name, e.ok_frames, e.repeats, e.crc_errors, e.sequence_errors, e.timeouts,
            m.range_errors, e.length_errors, e.no_new_data_cycles, m.sm.state.name,
        )  # fmt: skip


@dataclass(frozen=True, slots=True)
class RunCounts:
    """What every controller counts in a run: cycles, its inputs' counts, its DTCs.

    A subclass adds its controller's own counts as fields and names them in
    :meth:`own_dict`; ``safety`` (keyword only) holds its safety layer's counts.
    """

    cycles: int
    inputs: tuple[InputStats, ...]
    dtc: int
    dtc_ever: int
    dtc_ever_names: tuple[str, ...]
    safety: dict[str, int] | None = field(default=None, kw_only=True)
    """The safety layer's counts by name (cycles with each limit acting, checks, faults)."""

    def own_dict(self) -> dict[str, Any]:
        """The counts only this controller keeps, JSON-ready (none here)."""
        return {}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary in ``summary.json``'s order: shared, own, safety counts."""
        return {
            "cycles": self.cycles,
            "inputs": {s.name: s.counts() for s in self.inputs},
            "dtc": self.dtc,
            "dtc_ever": self.dtc_ever,
            "dtc_ever_names": list(self.dtc_ever_names),
            **self.own_dict(),
            "safety": dict(self.safety or {}),
        }


@dataclass(frozen=True, slots=True)
class ControllerStats(RunCounts):
    """Counts of one EPS controller run (for ``summary.json``).

    Its ``safety`` counts: cycles with each safety flag set, plausibility checks
    and violations.
    """

    fault_entries: int
    """How often RAMP_DOWN or FAULT was entered from a fault-free state."""

    def own_dict(self) -> dict[str, Any]:
        """``fault_entries``, JSON-ready."""
        return {"fault_entries": self.fault_entries}


class EpsController:
    """The EPS control software (support map + FOC + diagnostics), I/O-free.

    Parameters
    ----------
    cal : EpsCalibration
    dt_s : float
        Control period, s (default 1 ms), 1e-5 … 0.1.
    assist_enabled : bool
        False: after the flux build stay in ASSIST_OFF (flux held, no torque).

    Examples
    --------
    >>> from steer_sil.ecu.calibration import load_calibration
    >>> ecu = EpsController(load_calibration("eps"))
    >>> ecu.step(0.0).state.name
    'INIT'
    >>> ecu.on_hand_torque(0.001, 0, True, 3.0, 0)
    >>> ecu.on_rotor(0.001, 0, True, 0.0, 0.0, 1)
    >>> ecu.on_vehicle(0.001, 0, True, 0.0, 0.0)
    >>> ecu.on_inverter_status(0.001, 0, True, 0.0, 0.0, 12.0, 1, 0)
    >>> y = ecu.step(0.001)
    >>> y.state.name, y.enable, y.ids_ref_A
    ('FLUX_BUILD', True, 0.0)
    """

    def __init__(self, cal: EpsCalibration, dt_s: float = 1e-3, assist_enabled: bool = True):
        if not (math.isfinite(dt_s) and 1e-5 <= dt_s <= 0.1):
            raise ValueError(f"EpsController.dt_s must be within [1e-05, 0.1] s, got {dt_s:g}")
        self.cal = cal
        self.dt_s = float(dt_s)
        self.assist_enabled = bool(assist_enabled)
        self._c = foc.foc_constants(cal.motor, cal.foc)
        self._map = cal.support_map.evaluate
        self._lead = TorqueLead(cal.compensation, self.dt_s)
        self._i = cal.gear_ratio
        d = cal.diagnostics
        self._plausibility = RotorPlausibility(
            cal.safety, cal.gear_ratio, d.rotor_cycle_s, d.vehicle_cycle_s
        )
        self._diag = Diagnostics(d, self._plausibility)
        self._limiter = TorqueLimiter(cal.safety)
        self._up = self.dt_s / cal.diagnostics.ramp_up_s
        self._down = self.dt_s / cal.diagnostics.ramp_down_s
        self._foc_state = foc.initial_state()
        self._state = EcuState.INIT
        self._factor = 0.0
        self._frozen_support = 0.0
        self._cycles = 0
        self._fault_entries = 0
        # last valid input values
        self.hand_torque_Nm = 0.0
        self.rotor_speed_rad_s = 0.0
        self.rotor_angle_rad = 0.0
        self.rotor_inverter_state = 0
        self.vehicle_speed_kph = 0.0
        self.steering_wheel_angle_deg = 0.0
        self.inverter_ids_A = 0.0
        self.inverter_iqs_A = 0.0
        self.dc_voltage_V = 0.0
        self.inverter_state = 0
        self.inverter_fault_bits = 0

    # -- inputs ---------------------------------------------------------------

    def on_hand_torque(
        self, t: float, counter: int, crc_ok: bool, hand_torque_Nm: float, status: int
    ) -> None:
        """TAS_Torque frame received at ``t`` (s): hand torque M_H (N·m), sensor status."""
        if self._diag.on_hand_torque(t, counter, crc_ok, hand_torque_Nm, status):
            self.hand_torque_Nm = hand_torque_Nm

    def on_rotor(
        self,
        t: float,
        counter: int,
        crc_ok: bool,
        rotor_speed_rad_s: float,
        rotor_angle_rad: float,
        inverter_state: int,
    ) -> None:
        """INV_Rotor frame: ω_rm (rad/s mechanical), rotor angle (rad), InverterState."""
        if self._diag.on_rotor(
            t, counter, crc_ok, rotor_speed_rad_s, rotor_angle_rad, inverter_state
        ):
            self.rotor_speed_rad_s = rotor_speed_rad_s
            self.rotor_angle_rad = rotor_angle_rad
            self.rotor_inverter_state = inverter_state

    def on_vehicle(
        self,
        t: float,
        counter: int,
        crc_ok: bool,
        vehicle_speed_kph: float,
        steering_wheel_angle_deg: float,
    ) -> None:
        """VGW_Vehicle frame: vehicle speed (km/h), steering-wheel angle (deg)."""
        if self._diag.on_vehicle(t, counter, crc_ok, vehicle_speed_kph, steering_wheel_angle_deg):
            self.vehicle_speed_kph = vehicle_speed_kph
            self.steering_wheel_angle_deg = steering_wheel_angle_deg

    def on_inverter_status(
        self,
        t: float,
        counter: int,
        crc_ok: bool,
        ids_A: float,
        iqs_A: float,
        dc_voltage_V: float,
        inverter_state: int,
        fault_bits: int,
    ) -> None:
        """INV_Status frame: measured i_ds, i_qs (A), DC voltage (V), state, fault bits."""
        if self._diag.on_inverter_status(t, counter, crc_ok, inverter_state, fault_bits):
            self.inverter_ids_A = ids_A
            self.inverter_iqs_A = iqs_A
            self.dc_voltage_V = dc_voltage_V
            self.inverter_state = inverter_state
            self.inverter_fault_bits = fault_bits

    def on_invalid_frame(self, input_name: str, t: float, reason: str) -> None:
        """A frame of a supervised input could not be decoded (node-loop hook).

        Parameters
        ----------
        input_name : str
            DBC message name: ``"TAS_Torque"``, ``"INV_Rotor"``, ``"VGW_Vehicle"``
            or ``"INV_Status"``.
        t : float
            Reception time, s.
        reason : str
            ``"length"``: the frame's length is not the DBC's, so its bytes never
            reached the decoder: sets the input's LENGTH DTC bit at once.
            ``"range"``: a raw value lies outside the DBC's range: sets the
            input's RANGE bit (INV_Status: INVERTER_FAULT). The input's values
            are not touched.

        Raises
        ------
        ValueError
            Unknown input name or reason (message names the accepted ones).
        """
        self._diag.on_invalid_frame(input_name, t, reason)

    # -- calibration ------------------------------------------------------------

    def recalibrate(self, cal: EpsCalibration) -> None:
        """Run on ``cal`` from the next :meth:`step` on (a calibration write, at a cycle boundary).

        The support map, the torque-lead compensation and the torque limits of
        :class:`~steer_sil.ecu.safety.TorqueLimiter` change; the controller's state
        (filters, last command, ramps, DTCs, counts) is kept.

        Parameters
        ----------
        cal : EpsCalibration
            The new calibration; its motor, FOC, diagnostic and gear parameters and
            the safety section's rotor-plausibility parameters must equal the
            current ones (they set up state that is not re-derived while running).

        Raises
        ------
        ValueError
            A part that cannot change while running differs (names it).
        """
        old = self.cal
        fixed = [n for n in ("motor", "foc", "diagnostics", "gear")
                 if getattr(cal, n) != getattr(old, n)]
        fixed += [f"safety.{n}" for n in ("torsion_bar_stiffness_Nm_rad",
                                          "rotor_plausibility_tolerance_rad_s",
                                          "rotor_plausibility_tolerance_ratio",
                                          "rotor_plausibility_checks",
                                          "rotor_plausibility_gross_factor")
                  if getattr(cal.safety, n) != getattr(old.safety, n)]
        if fixed:
            raise ValueError(f"EpsController.recalibrate: {', '.join(fixed)} cannot change "
                             "while the ECU runs")
        self.cal = cal
        self._map = cal.support_map.evaluate
        self._lead.retune(cal.compensation)
        self._limiter.retune(cal.safety)

    # -- cycle ----------------------------------------------------------------

    @property
    def state(self) -> EcuState:
        """Current state."""
        return self._state

    @property
    def assist_factor(self) -> float:
        """Assist factor 0 … 1 (ramps on faults and recovery)."""
        return self._factor

    def step(self, t: float) -> EcuOutput:
        """Run one control cycle at time ``t`` (s) and return the command.

        Parameters
        ----------
        t : float
            Cycle time, s (timeouts are judged against it).

        Returns
        -------
        EcuOutput
            The command for the period starting at ``t``.
        """
        diag = self._diag
        diag.check_timeouts(t)
        dtc = diag.dtc
        st = self._state
        c = self._c
        fs = self._foc_state
        flux_ready = fs.ramp_time_s >= c.ramp_time
        run_state = _ASSIST if self.assist_enabled else _ASSIST_OFF

        if st is _INIT:
            if dtc == 0 and diag.all_have_values:
                st = _FLUX_BUILD
                fs = foc.initial_state(self.rotor_speed_rad_s)
                flux_ready = False
        elif dtc:
            if st is _ASSIST or st is _ASSIST_OFF or st is _FLUX_BUILD:
                self._fault_entries += 1
            if dtc & _HARD_BITS:
                st = _FAULT
                self._factor = 0.0
            elif st is _ASSIST:
                st = _RAMP_DOWN
                self._frozen_support = self._map(self.hand_torque_Nm, self.vehicle_speed_kph)
            elif st is not _RAMP_DOWN:
                st = _FAULT
        elif st is _FAULT or st is _RAMP_DOWN:
            st = run_state if flux_ready else _FLUX_BUILD
        elif st is _FLUX_BUILD and flux_ready:
            st = run_state

        enable = st is not _INIT and not (dtc & _HARD_BITS)
        support = 0.0
        if st is _ASSIST:
            f = self._factor + self._up
            if f > 1.0:
                f = 1.0
            self._factor = f
            support = f * self._map(self._lead.update(self.hand_torque_Nm),
                                    self.vehicle_speed_kph)
        elif st is _RAMP_DOWN:
            f = self._factor - self._down
            if f <= 1e-9:
                f = 0.0
                st = _FAULT
            self._factor = f
            support = f * self._frozen_support
        else:
            self._factor = 0.0
        if st is not _ASSIST:
            self._lead.reset(self.hand_torque_Nm)
        self._state = st

        lim = self._limiter
        request = self._i * support
        m = lim.limit(request, self.hand_torque_Nm) if enable else 0.0
        self._foc_state, y = foc.step(
            fs, foc.FocInput(enable, m, self.rotor_speed_rad_s), self.dt_s, c
        )
        lim.commit(y.torque_Nm)
        self._cycles += 1
        if not enable:
            return EcuOutput(enable, y.ids_ref_A, y.iqs_ref_A, y.field_angle_rad,
                             y.field_speed_rad_s, st, dtc, support, y.torque_Nm,
                             motor_torque_request_Nm=request)  # fmt: skip
        return EcuOutput(
            enable,
            y.ids_ref_A,
            y.iqs_ref_A,
            y.field_angle_rad,
            y.field_speed_rad_s,
            st,
            dtc,
            support,
            y.torque_Nm,
            lim.torque_limited,
            lim.rate_limited,
            lim.driver_override,
            lim.driver_limited,
            request,
        )

    def stats(self) -> ControllerStats:
        """E2E counts per input and the DTC history."""
        d = self._diag
        ever = d.dtc_ever
        pl = self._plausibility
        safety = {
            **self._limiter.counts,
            "plausibility_checks": pl.checks,
            "plausibility_violations": pl.violations,
        }
        return ControllerStats(
            cycles=self._cycles,
            inputs=tuple(InputStats.of(m) for m in d.monitors),
            dtc=d.dtc,
            dtc_ever=ever,
            dtc_ever_names=dtc_names(ever),
            fault_entries=self._fault_entries,
            safety=safety,
        )

"""Autosteer ECU of the E/H tractor steering (paper 002): diagnostics, modes, wheel-angle loop.

:class:`AutosteerController` is the per-cycle software of the ``AS_ECU`` node without
any I/O: the process decodes WAS_Angle, TGW_Vehicle and GUI_SetPoint, calls the
``on_*`` methods with plain values, calls :meth:`AutosteerController.step` every
10 ms and encodes the :class:`AutosteerOutput` into AS_ValveCmd and AS_Status.

The ECU converts the raw potentiometer volts itself, with the sensor calibration
of its own calibration file (paper 002 eq. 10: L = gain·V + offset mm; eq. 6:
θ = quad·L² + lin·L deg); it never uses plant code.

States (:class:`AutosteerState`, the ``AsState`` values)
--------------------------------------------------------
INIT (0)
    Until WAS_Angle and GUI_SetPoint have each delivered a good frame; 0 % duty.
STANDBY (1)
    GuidanceMode OFF: 0 % duty on both coils, valve disabled.
CLOSED_LOOP (2)
    GuidanceMode CLOSED_LOOP: :class:`steer_sil.ecu.valve_control.ValveController` steers
    the measured angle to TargetAngle (clamped to ±``angle_limit_deg``).
OPEN_LOOP_TEST (3)
    GuidanceMode OPEN_LOOP_TEST: TestVoltage is forwarded as u with the duty
    (|u| ≤ u_max) limit and the soft end stop only: no compensation, no rate
    limit, as in the paper's step tests (Figs 8–11): 4 V → 40 % on coil B.
SAFE_STATE (4)
    Any WAS_Angle or GUI_SetPoint DTC: both coils 0 %, valve disabled (the
    closed-centre valve springs back to centre).

From INIT the ECU enters the state of the received mode directly. **Recovery
from SAFE_STATE** needs both: (1) every DTC cleared, i.e. each faulty input
delivered ``recovery_frames`` consecutive good frames (usable by E2E and
plausible); (2) a usable GUI_SetPoint frame with mode OFF received after the
entry into SAFE_STATE (the operator switches guidance off, then on again). Then
the state follows the mode; with mode OFF it is STANDBY. TGW_Vehicle faults are
reported in the DTC but do not enter SAFE_STATE (the loop does not use the
ground speed).

DTCs (bit numbers from the calibration, :class:`steer_sil.ecu.autosteer_calibration.DtcBits`)
------------------------------------------------------------------------------------
The 32-bit word of :class:`steer_sil.ecu.autosteer_calibration.AsDtc` (bundled layout).
Each input has an :class:`steer_sil.ecu.diagnostics.InputMonitor` (E2E check + state
machine, raised and cleared as described in :mod:`steer_sil.ecu.diagnostics`): CRC,
counter jump, repeated counter (3 in a row), wrong length
(:meth:`AutosteerController.on_invalid_frame`), timeout (3 cycles, from the
first good frame on). WAS_Angle plausibility: volts below / above
``valid_band_V``, WasStatus ≠ 0, **rate**: the angle changed by more than
``safety.max_angle_rate_deg_s`` times the time between two consecutive good
frames (more than the cylinders can move the wheels: a sensor fault; its value
is not used), **stuck**: while |u| ≥ ``stuck_command_V`` the angle has not moved
by more than ``stuck_noise_deg`` for ``stuck_time_s``. GUI_SetPoint: range (mode
not 0..2, target or test voltage out of range). TGW_Vehicle: range.

Safety limits (:class:`steer_sil.ecu.safety.DutyLimiter`, calibration ``[safety]``)
------------------------------------------------------------------------
Behind the wheel-angle loop (which has the same limits built in:
``u_max_V``, ``rate_limit_V_s``) an independent limiter bounds the signed duty:
``|duty_B − duty_A| ≤ max_duty_pct`` in every state, and in CLOSED_LOOP its
change per cycle ``≤ max_duty_step_pct`` (both directions). The open-loop test
is not rate limited (a step by definition) and switching off (INIT, STANDBY,
SAFE_STATE: 0 % on both coils, whatever the loop computes) is immediate.
``duty_limited`` / ``rate_limited`` of the output report when a limit (of the
loop or of the limiter) acted.

Step cost
---------
Measured with ``timeit`` on the development machine (CPython 3.11, pure floats):
``on_wheel_angle`` + ``on_set_point`` + :meth:`AutosteerController.step` in
CLOSED_LOOP take **≈ 11 µs** per 10 ms cycle (best of 5 × 20 000; 6.9 µs before
the E2E state machines, the rate check and the duty limiter); see
``tests/test_autosteer.py::test_step_cost``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

from steer_sil.ecu.autosteer_calibration import AutosteerCalibration
from steer_sil.ecu.controller import InputStats, RunCounts
from steer_sil.ecu.diagnostics import InputMonitor
from steer_sil.ecu.e2e import COUNTER_MODULUS, E2EMonitor, E2EStatus
from steer_sil.ecu.safety import DutyLimiter
from steer_sil.ecu.valve_control import ValveController, ValveOutput

__all__ = [
    "INPUT_NAMES",
    "AutosteerController",
    "AutosteerOutput",
    "AutosteerState",
    "AutosteerStats",
    "GuidanceMode",
]

INPUT_NAMES = ("WAS_Angle", "TGW_Vehicle", "GUI_SetPoint")
"""The supervised inputs (DBC message names)."""


class AutosteerState(enum.IntEnum):
    """ECU operating state (``AsState`` of AS_Status)."""

    INIT = 0
    STANDBY = 1
    CLOSED_LOOP = 2
    OPEN_LOOP_TEST = 3
    SAFE_STATE = 4


class GuidanceMode(enum.IntEnum):
    """``GuidanceMode`` of GUI_SetPoint."""

    OFF = 0
    CLOSED_LOOP = 1
    OPEN_LOOP_TEST = 2


_INIT = AutosteerState.INIT
_STANDBY = AutosteerState.STANDBY
_CL = AutosteerState.CLOSED_LOOP
_OL = AutosteerState.OPEN_LOOP_TEST
_SAFE = AutosteerState.SAFE_STATE
_MODE_STATE = (_STANDBY, _CL, _OL)


@dataclass(frozen=True, slots=True)
class AutosteerOutput:
    """Valve command and status of one cycle.

    Attributes
    ----------
    enable : bool
        ValveEnable: True in CLOSED_LOOP and OPEN_LOOP_TEST only.
    duty_a_pct, duty_b_pct : float
        Coil A (right) and coil B (left) duty, %, 0..100.
    state : AutosteerState
    dtc : int
        The full DTC word, 32 bits (:class:`steer_sil.ecu.autosteer_calibration.AsDtc`).
    angle_deg : float
        Measured Ackermann angle (last good WAS_Angle), deg.
    set_point_deg : float
        Angle set-point in use (clamped), deg.
    input_voltage_V : float
        Equivalent input voltage u commanded, V (> 0 left).
    duty_limited, rate_limited : bool
        The duty limit / the duty-rate limit changed the command this cycle.
    """

    enable: bool
    duty_a_pct: float
    duty_b_pct: float
    state: AutosteerState
    dtc: int
    angle_deg: float
    set_point_deg: float
    input_voltage_V: float
    duty_limited: bool = False
    rate_limited: bool = False


@dataclass(frozen=True, slots=True)
class AutosteerStats(RunCounts):
    """Counts of one autosteer run (for ``summary.json``).

    Its ``safety`` counts: cycles with a duty / rate limit acting, wheel-angle-rate
    faults.
    """

    safe_state_entries: int
    stuck_faults: int

    def own_dict(self) -> dict[str, Any]:
        """``safe_state_entries`` and ``stuck_faults``, JSON-ready."""
        return {"safe_state_entries": self.safe_state_entries, "stuck_faults": self.stuck_faults}


class AutosteerController:
    """The autosteer control software (diagnostics + modes + wheel-angle loop), I/O-free.

    Parameters
    ----------
    cal : AutosteerCalibration
    dt_s : float
        Control period, s (default 10 ms).

    Examples
    --------
    >>> from steer_sil.ecu.autosteer_calibration import load_tractor_calibration
    >>> ecu = AutosteerController(load_tractor_calibration())
    >>> ecu.step(0.0).state.name
    'INIT'
    >>> ecu.on_wheel_angle(0.01, 0, True, 2.32, 0)
    >>> ecu.on_set_point(0.01, 0, True, 0.0, 2, 4.0)
    >>> y = ecu.step(0.01)
    >>> y.state.name, y.duty_a_pct, round(y.duty_b_pct, 6)
    ('OPEN_LOOP_TEST', 0.0, 40.0)
    """

    def __init__(self, cal: AutosteerCalibration, dt_s: float = 0.01) -> None:
        if not (math.isfinite(dt_s) and 1e-3 <= dt_s <= 0.1):
            raise ValueError(
                f"AutosteerController.dt_s must be within [0.001, 0.1] s, got {dt_s:g}"
            )
        self.cal = cal
        self.dt_s = float(dt_s)
        d = cal.diagnostics
        b = cal.dtc_bits
        sf = cal.safety
        step_pct = 100.0 * cal.control.rate_limit_V_s * self.dt_s / cal.control.u_full_V
        if step_pct > sf.max_duty_step_pct + 1e-9:
            raise ValueError(
                f"AutosteerController: control.rate_limit_V_s = {cal.control.rate_limit_V_s:g} V/s "
                f"is {step_pct:g} % duty per {self.dt_s:g} s cycle, above "
                f"safety.max_duty_step_pct = {sf.max_duty_step_pct:g} %"
            )
        sm = d.sm_config()

        def mon(name: str, cycle_s: float, prefix: str, range_name: str) -> InputMonitor:
            e2e = E2EMonitor(name, cycle_s, d.timeout_cycles, d.max_delta_counter)
            return InputMonitor(
                e2e, b.mask(f"{prefix}_crc"), b.mask(f"{prefix}_counter"),
                b.mask(f"{prefix}_timeout"), b.mask(range_name), d.recovery_frames,
                repeated_bit=b.mask(f"{prefix}_repeated"), length_bit=b.mask(f"{prefix}_length"),
                sm=sm,
            )  # fmt: skip

        self._was = mon("WAS_Angle", d.was_cycle_s, "was", "was_volts_low")
        self._sp = mon("GUI_SetPoint", d.set_point_cycle_s, "set_point", "set_point_range")
        self._veh = mon("TGW_Vehicle", d.vehicle_cycle_s, "vehicle", "vehicle_range")
        self._by_name = {"WAS_Angle": self._was, "TGW_Vehicle": self._veh,
                         "GUI_SetPoint": self._sp}  # fmt: skip
        self._bit_low = b.mask("was_volts_low")
        self._bit_high = b.mask("was_volts_high")
        self._bit_status = b.mask("was_status")
        self._bit_stuck = b.mask("was_stuck")
        self._bit_rate = b.mask("was_rate")
        self._max_step_deg = sf.max_angle_rate_deg_s * d.was_cycle_s
        self._was_cycle = d.was_cycle_s
        self._max_delta = d.max_delta_counter
        self._rate_ref: tuple[float, int, float] | None = None
        self._rate_faults = 0
        self._limiter = DutyLimiter(sf)
        self._ufull = cal.control.u_full_V
        self._n_duty_limited = 0
        self._n_rate_limited = 0
        self._vlo, self._vhi = cal.sensor.valid_band_V
        self._angle_of = cal.sensor.angle_deg
        self._tlo, self._thi = d.target_angle_range_deg
        self._ulo, self._uhi = d.test_voltage_range_V
        self._slo, self._shi = d.ground_speed_range_kph
        self._stuck_s = d.stuck_time_s
        self._stuck_noise = d.stuck_noise_deg
        self._stuck_u = d.stuck_command_V
        self._stuck_t0: float | None = None
        self._stuck_ref = 0.0
        self._stuck_faults = 0
        self._lim = cal.control.angle_limit_deg
        self._vc = ValveController(cal.control, self.dt_s)
        self._state = _INIT
        self._need_off = False
        self._cycles = 0
        self._safe_entries = 0
        # last valid input values
        self.pot_voltage_V = 0.0
        self.angle_deg = 0.0
        self.target_angle_deg = 0.0
        self.mode = GuidanceMode.OFF
        self.test_voltage_V = 0.0
        self.ground_speed_kph = 0.0

    # -- inputs ---------------------------------------------------------------

    def on_wheel_angle(
        self, t: float, counter: int, crc_ok: bool, pot_voltage_V: float, status: int
    ) -> None:
        """WAS_Angle: raw potentiometer volts (V) and the sensor status (0 ok)."""
        m = self._was
        angle = 0.0
        in_band = False
        if status != 0:
            m.range_bit = self._bit_status
            ok = False
        elif not pot_voltage_V >= self._vlo:  # also NaN
            m.range_bit = self._bit_low
            ok = False
        elif pot_voltage_V > self._vhi:
            m.range_bit = self._bit_high
            ok = False
        else:
            in_band = ok = True
            angle = self._angle_of(pot_voltage_V)
            ref = self._rate_ref
            if ref is not None:
                # rate against the last good in-band frame, if it is the previous one(s)
                delta = (counter - ref[1]) % COUNTER_MODULUS
                dt = delta * self._was_cycle
                if (
                    1 <= delta <= self._max_delta
                    and abs(t - ref[0] - dt) <= 0.5 * self._was_cycle
                    and abs(angle - ref[2]) > self._max_step_deg * delta
                ):
                    m.range_bit = self._bit_rate
                    ok = False
        usable = m.on_frame(t, counter, crc_ok, ok)
        st = m.last_status
        if in_band and (st is E2EStatus.OK or st is E2EStatus.INITIAL):
            if not ok:
                self._rate_faults += 1
            self._rate_ref = (t, counter, angle)
        if usable:
            self.pot_voltage_V = pot_voltage_V
            self.angle_deg = angle

    @property
    def stuck_time_s(self) -> float:
        """The WAS_STUCK detection time in use, s."""
        return self._stuck_s

    def set_stuck_time(self, stuck_time_s: float) -> None:
        """Change the WAS_STUCK detection time while running (a calibration write), s.

        Raises
        ------
        ValueError
            Not a finite time > 0 s.
        """
        if not 0.0 < stuck_time_s < float("inf"):
            raise ValueError(f"stuck_time_s must be a finite time > 0 s, got {stuck_time_s}")
        self._stuck_s = float(stuck_time_s)

    def on_vehicle(self, t: float, counter: int, crc_ok: bool, ground_speed_kph: float) -> None:
        """TGW_Vehicle: ground speed, km/h."""
        ok = self._slo <= ground_speed_kph <= self._shi
        if self._veh.on_frame(t, counter, crc_ok, ok):
            self.ground_speed_kph = ground_speed_kph

    def on_set_point(
        self,
        t: float,
        counter: int,
        crc_ok: bool,
        target_angle_deg: float,
        mode: int,
        test_voltage_V: float,
    ) -> None:
        """GUI_SetPoint: target angle (deg), GuidanceMode (0..2), test voltage (V)."""
        ok = (
            0 <= mode <= 2
            and self._tlo <= target_angle_deg <= self._thi
            and self._ulo <= test_voltage_V <= self._uhi
        )
        if self._sp.on_frame(t, counter, crc_ok, ok):
            self.target_angle_deg = target_angle_deg
            self.mode = GuidanceMode(mode)
            self.test_voltage_V = test_voltage_V
            if mode == 0:
                self._need_off = False

    def on_invalid_frame(self, input_name: str, t: float, reason: str) -> None:
        """A frame of a supervised input could not be decoded (node-loop hook).

        Parameters
        ----------
        input_name : str
            DBC message name: ``"WAS_Angle"``, ``"TGW_Vehicle"`` or ``"GUI_SetPoint"``.
        t : float
            Reception time, s.
        reason : str
            ``"length"``: the frame's length is not the DBC's, its bytes never
            reached the decoder: sets the input's ``*_length`` DTC bit at once.
            ``"range"``: a raw value outside the DBC's range: the input's range
            bit (WAS_Angle: ``was_volts_high``, the only value that can exceed
            it). WAS_Angle and GUI_SetPoint faults: SAFE_STATE.

        Raises
        ------
        ValueError
            Unknown input name or reason.
        """
        mon = self._by_name.get(input_name)
        if mon is None:
            raise ValueError(
                f'expected a supervised input ({", ".join(INPUT_NAMES)}), got "{input_name}"'
            )
        if reason == "range" and mon is self._was:
            mon.range_bit = self._bit_high
        mon.on_invalid_frame(t, reason)

    # -- state ----------------------------------------------------------------

    @property
    def state(self) -> AutosteerState:
        """The current state."""
        return self._state

    @property
    def dtc(self) -> int:
        """Active DTC bits."""
        return self._was.dtc | self._sp.dtc | self._veh.dtc

    def _check_stuck(self, t: float) -> None:
        if abs(self._vc.input_voltage_V) < self._stuck_u:
            self._stuck_t0 = None
            return
        a = self.angle_deg
        if self._stuck_t0 is None or abs(a - self._stuck_ref) > self._stuck_noise:
            self._stuck_t0 = t
            self._stuck_ref = a
        elif t - self._stuck_t0 >= self._stuck_s - 1e-9:
            self._was.fault(self._bit_stuck)
            self._stuck_faults += 1
            self._stuck_t0 = None

    def recalibrate(self, cal: AutosteerCalibration) -> None:
        """Run on ``cal`` from the next :meth:`step` on (a calibration write, at a cycle boundary).

        Only the loop's gains and limits change
        (:attr:`ValveController.RETUNABLE <steer_sil.ecu.valve_control.ValveController.RETUNABLE>`);
        the loop's state is kept.

        Raises
        ------
        ValueError
            Another part of ``cal`` differs from the current calibration (named).
        """
        fixed = [n for n in ("sensor", "diagnostics", "dtc_bits", "safety")
                 if getattr(cal, n) != getattr(self.cal, n)]
        if fixed:
            raise ValueError(f"AutosteerController.recalibrate: {', '.join(fixed)} cannot "
                             "change while the ECU runs")
        self._vc.retune(cal.control)
        self.cal = cal

    def step(self, t: float) -> AutosteerOutput:
        """One 10 ms cycle at time ``t`` (s)."""
        self._cycles += 1
        was = self._was
        sp = self._sp
        was.check_timeout(t)
        sp.check_timeout(t)
        self._veh.check_timeout(t)
        st = self._state
        if st is _CL or st is _OL:
            self._check_stuck(t)
        safety = was.dtc | sp.dtc
        if safety:
            if st is not _SAFE:
                self._safe_entries += 1
                self._need_off = True
            st = _SAFE
        elif st is _INIT:
            if was.has_value and sp.has_value:
                st = _MODE_STATE[self.mode]
        elif st is not _SAFE or not self._need_off:
            st = _MODE_STATE[self.mode]
        if st is not self._state:
            self._stuck_t0 = None
        self._state = st
        angle = self.angle_deg
        sp_deg = self.target_angle_deg
        y: ValveOutput
        closed = st is _CL
        if closed:
            lim = self._lim
            sp_deg = lim if sp_deg > lim else (-lim if sp_deg < -lim else sp_deg)
            y = self._vc.step(sp_deg, angle)
        elif st is _OL:
            y = self._vc.hold(angle, self.test_voltage_V)
        else:
            y = self._vc.hold(angle, 0.0)
        # the independent safety limiter on the signed duty (steer_sil.ecu.safety.DutyLimiter);
        # outside CLOSED_LOOP / OPEN_LOOP_TEST the valve is off whatever the loop says
        loop = y.duty_b - y.duty_a
        limiter = self._limiter
        d = limiter.limit(loop if closed or st is _OL else 0.0, closed)
        u = y.input_voltage_V
        duty_a = 100.0 * y.duty_a
        duty_b = 100.0 * y.duty_b
        if d != loop:
            u = d * self._ufull
            duty_a = -100.0 * d if d < 0.0 else 0.0
            duty_b = 100.0 * d if d > 0.0 else 0.0
        duty_limited = y.duty_limited or limiter.duty_limited
        rate_limited = y.rate_limited or limiter.rate_limited
        self._n_duty_limited += duty_limited
        self._n_rate_limited += rate_limited
        return AutosteerOutput(
            closed or st is _OL,
            duty_a,
            duty_b,
            st,
            was.dtc | sp.dtc | self._veh.dtc,
            angle,
            sp_deg,
            u,
            duty_limited,
            rate_limited,
        )

    def stats(self) -> AutosteerStats:
        """E2E counts per input and the DTC history."""
        mons = (self._was, self._sp, self._veh)
        ever = 0
        for m in mons:
            ever |= m.ever
        return AutosteerStats(
            cycles=self._cycles,
            inputs=tuple(InputStats.of(m) for m in mons),
            dtc=self.dtc,
            dtc_ever=ever,
            dtc_ever_names=self.cal.dtc_bits.names(ever),
            safe_state_entries=self._safe_entries,
            stuck_faults=self._stuck_faults,
            safety={
                "duty_limited": self._n_duty_limited,
                "rate_limited": self._n_rate_limited,
                "angle_rate_faults": self._rate_faults,
            },
        )

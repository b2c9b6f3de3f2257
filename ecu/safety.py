"""Safety limits of the ECUs, independent of the control laws (in the spirit of panda).

openpilot's ``panda`` firmware checks every torque command against fixed limits
before it reaches the steering: a maximum, a maximum change per frame up and
down, and a driver-torque allowance (``driver_limit_check``). The same kind of
layer sits here between the control law and the actuator command, with its own
calibration (section ``[safety]``), so that a fault of the control software
(a wrong map, a sensor spike, a stale value) cannot command more than these
bounds:

:class:`TorqueLimiter` (EPS and e-bus ECU, :class:`steer_sil.ecu.controller.EpsController`)
    on the motor torque reference m*_E at the rotor, per 1 ms cycle:

    1. magnitude: ``|m*_E| <= max_motor_torque_Nm``;
    2. driver override: a driver who steers with more than ``driver_override_Nm``
       of hand torque is never opposed. Torque against the hand torque's
       direction is allowed in full up to ``driver_allowance_Nm`` (below that the
       hand torque is no deliberate input: the support map's dead zone), falls
       linearly to zero at ``driver_override_Nm`` and is zero above; torque in
       the driver's direction (the assist) is not restricted. Rationale: an
       assist ECU exists to help the driver, so motor torque against a driver
       who deliberately steers can only come from a fault (a wrong sign, a
       stale or frozen value during a ramp-down, an overshooting lead term) and
       the driver must win; panda applies the same rule to lateral control;
    3. rate: the command moves away from zero by at most
       ``max_torque_rate_up_Nm_per_cycle`` and towards zero by at most
       ``max_torque_rate_down_Nm_per_cycle`` per cycle (release faster than
       build-up, as panda's MAX_RATE_UP < MAX_RATE_DOWN). When a bound of step 1
       or 2 falls below the last command, the command follows it at the
       rate-down limit: an opposing torque can never grow, it decays to zero
       within ``max_motor_torque_Nm / max_torque_rate_down_Nm_per_cycle`` cycles.
       A change of sign within one cycle is bounded by both (down to zero, then
       at most the rate-up limit beyond it).

    The rate limiter starts from the torque actually commanded in the previous
    cycle (after the FOC's own torque and current limits). A switched-off
    inverter (hard fault) is not rate limited: zero torque at once.

:class:`RotorPlausibility` (EPS and e-bus ECU)
    ω_rm against the steering-wheel rate: between two VGW_Vehicle frames the
    mean rotor speed times the gear ratio i must match the rate of the
    steering-pinion angle θ_p = θ_sw − M_H/k_tb (steering-wheel angle minus the
    torsion-bar twist), within ``tol + ratio·|rate|``. A counter of consecutive
    violations (AUTOSAR-style counter debouncing) latches ``ROTOR_PLAUSIBILITY``
    (a hard fault: without a trusted ω_rm the field cannot be oriented) when it
    reaches ``rotor_plausibility_checks``: a violation adds 1, a gross one (error
    above ``rotor_plausibility_gross_factor`` × the tolerance) adds 2, a plausible
    interval resets it. So a rotor speed far off (stuck, or of the wrong sign at
    speed) is found in two intervals, a marginal error only in three in a row.

:class:`DutyLimiter` (tractor ECU, :class:`steer_sil.ecu.autosteer.AutosteerController`)
    on the signed valve duty d = duty_B − duty_A: ``|d| <= max_duty`` in every
    mode; ``|Δd| <= max_duty_step`` per cycle in closed loop (the open-loop test
    is a step by definition, paper 002 Figs 8–11; switching the valve off is
    never limited: the closed-centre valve springs back to centre).

Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from steer_sil.ecu.calibration_file import check_positive

__all__ = [
    "EPS_SAFETY",
    "TRACTOR_SAFETY",
    "DutyLimiter",
    "DutySafetyParams",
    "EpsSafetyParams",
    "RotorPlausibility",
    "TorqueLimiter",
    "clamp",
]


def clamp(value: float, lo: float, hi: float) -> tuple[float, bool]:
    """``value`` limited to ``[lo, hi]``, and whether the limit acted.

    The upper limit is tested first; NaN passes unchanged and unflagged.

    >>> clamp(5.0, -2.0, 2.0), clamp(-1.0, -2.0, 2.0)
    ((2.0, True), (-1.0, False))
    """
    if value > hi:
        return hi, True
    if value < lo:
        return lo, True
    return value, False


@dataclass(frozen=True, slots=True)
class EpsSafetyParams:
    """Safety limits of the EPS/e-bus ECU (calibration section ``[safety]``).

    ====================================  =========  ======================================
    field                                 unit       meaning
    ====================================  =========  ======================================
    max_motor_torque_Nm                   N·m        |m*_E| limit at the rotor
    max_torque_rate_up_Nm_per_cycle       N·m        largest step of |m*_E| away from 0
    max_torque_rate_down_Nm_per_cycle     N·m        largest step of m*_E towards 0
    driver_allowance_Nm                   N·m        |M_H| up to which opposing torque is free
    driver_override_Nm                    N·m        |M_H| from which no torque opposes M_H
    torsion_bar_stiffness_Nm_rad          N·m/rad    k_tb: twist = M_H / k_tb
    rotor_plausibility_tolerance_rad_s    rad/s      absolute tolerance at the steering wheel
    rotor_plausibility_tolerance_ratio    –          relative tolerance (of the larger rate)
    rotor_plausibility_checks             –          debounce count of violations → DTC
    rotor_plausibility_gross_factor       –          error / tolerance of a gross violation
    ====================================  =========  ======================================

    Defaults are the ``eps`` calibration (``ecu/calibrations/eps.toml``, where
    each value is argued).
    """

    max_motor_torque_Nm: float = 4.2
    max_torque_rate_up_Nm_per_cycle: float = 0.2
    max_torque_rate_down_Nm_per_cycle: float = 0.4
    driver_allowance_Nm: float = 0.5
    driver_override_Nm: float = 1.0
    torsion_bar_stiffness_Nm_rad: float = 2.0 * 180.0 / math.pi
    rotor_plausibility_tolerance_rad_s: float = 0.5
    rotor_plausibility_tolerance_ratio: float = 0.25
    rotor_plausibility_checks: int = 3
    rotor_plausibility_gross_factor: float = 2.5

    def __post_init__(self) -> None:
        for name in (
            "max_motor_torque_Nm",
            "max_torque_rate_up_Nm_per_cycle",
            "max_torque_rate_down_Nm_per_cycle",
            "driver_override_Nm",
            "torsion_bar_stiffness_Nm_rad",
            "rotor_plausibility_tolerance_rad_s",
        ):
            check_positive("EpsSafetyParams", name, getattr(self, name))
        a, o = self.driver_allowance_Nm, self.driver_override_Nm
        if not (math.isfinite(a) and 0.0 <= a < o):
            raise ValueError(
                f"EpsSafetyParams.driver_allowance_Nm must be within [0, {o:g}) N·m "
                f"(driver_override_Nm), got {a:g}"
            )
        r = self.rotor_plausibility_tolerance_ratio
        if not (math.isfinite(r) and 0.0 <= r <= 1.0):
            raise ValueError(
                "EpsSafetyParams.rotor_plausibility_tolerance_ratio must be within [0, 1], "
                f"got {r:g}"
            )
        n = self.rotor_plausibility_checks
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 100:
            raise ValueError(
                f"EpsSafetyParams.rotor_plausibility_checks must be an integer within [1, 100], "
                f"got {n!r}"
            )
        g = self.rotor_plausibility_gross_factor
        if not (math.isfinite(g) and g > 1.0):
            raise ValueError(
                f"EpsSafetyParams.rotor_plausibility_gross_factor must be > 1, got {g!r}"
            )


EPS_SAFETY = EpsSafetyParams()
"""The ``eps`` calibration's safety limits (the defaults)."""


class TorqueLimiter:
    """Magnitude, driver-override and rate limits of m*_E (see the module docstring).

    Parameters
    ----------
    p : EpsSafetyParams

    Attributes
    ----------
    last_Nm : float
        Torque commanded in the previous cycle (set by :meth:`commit`).
    torque_limited, driver_limited, rate_limited, driver_override : bool
        What acted in the last :meth:`limit` call; ``driver_override`` is
        ``|M_H| >= driver_override_Nm`` whether or not it changed the torque.
    counts : dict of str to int
        Cycles in which each flag was set.

    Examples
    --------
    >>> lim = TorqueLimiter(EpsSafetyParams())
    >>> [round(lim.commit(lim.limit(4.0, 2.0)), 3) for _ in range(3)]  # rate up 0.2/cycle
    [0.2, 0.4, 0.6]
    >>> # no torque against a 2 N·m driver: the request is cut to 0, reached at 0.4/cycle
    >>> round(lim.limit(-1.0, 2.0), 3), lim.driver_limited, lim.rate_limited
    (0.2, True, True)
    >>> round(lim.limit(9.0, 0.0), 3), lim.torque_limited  # 4.2 N·m at most, 0.2 up/cycle
    (0.8, True)
    """

    __slots__ = (
        "_allow",
        "_down",
        "_inv_span",
        "_max",
        "_over",
        "_up",
        "counts",
        "driver_limited",
        "driver_override",
        "last_Nm",
        "rate_limited",
        "torque_limited",
    )

    def __init__(self, p: EpsSafetyParams) -> None:
        self.retune(p)
        self.last_Nm = 0.0
        self.torque_limited = False
        self.driver_limited = False
        self.rate_limited = False
        self.driver_override = False
        self.counts = {"torque_limited": 0, "driver_limited": 0, "rate_limited": 0,
                       "driver_override": 0}  # fmt: skip

    def retune(self, p: EpsSafetyParams) -> None:
        """Take new limits, keeping the last command and the counts (a calibration change)."""
        self._max = p.max_motor_torque_Nm
        self._up = p.max_torque_rate_up_Nm_per_cycle
        self._down = p.max_torque_rate_down_Nm_per_cycle
        self._allow = p.driver_allowance_Nm
        self._over = p.driver_override_Nm
        self._inv_span = 1.0 / (p.driver_override_Nm - p.driver_allowance_Nm)

    def reset(self) -> None:
        """Forget the last command (the inverter is off: the next one starts from 0)."""
        self.last_Nm = 0.0

    def commit(self, commanded_Nm: float) -> float:
        """Record the torque actually commanded this cycle; returns it."""
        self.last_Nm = commanded_Nm
        return commanded_Nm

    def limit(self, request_Nm: float, hand_torque_Nm: float) -> float:
        """The limited motor torque for a requested ``request_Nm`` (N·m at the rotor).

        Parameters
        ----------
        request_Nm : float
            m*_E asked by the control law, N·m.
        hand_torque_Nm : float
            Last valid hand torque M_H, N·m (positive = to the left). During a
            TAS_Torque fault it is the value frozen at the fault, the same one
            the frozen ramp-down support was computed from, so the two agree.
        """
        t_max = self._max
        m, tl = clamp(request_Nm, -t_max, t_max)
        dl = False
        ah = hand_torque_Nm if hand_torque_Nm >= 0.0 else -hand_torque_Nm
        if ah > self._allow:
            k = (self._over - ah) * self._inv_span
            against = t_max * k if k > 0.0 else 0.0
            if hand_torque_Nm > 0.0:
                if m < -against:
                    m = -against
                    dl = True
            elif m > against:
                m = against
                dl = True
        last = self.last_Nm
        up = self._up
        if last > 0.0:
            hi = last + up
            lo = last - self._down
            if lo < -up:
                lo = -up
        elif last < 0.0:
            lo = last - up
            hi = last + self._down
            if hi > up:
                hi = up
        else:
            hi = up
            lo = -up
        m, rl = clamp(m, lo, hi)
        ov = ah >= self._over
        self.torque_limited = tl
        self.driver_limited = dl
        self.rate_limited = rl
        self.driver_override = ov
        if tl or dl or rl or ov:
            c = self.counts
            c["torque_limited"] += tl
            c["driver_limited"] += dl
            c["rate_limited"] += rl
            c["driver_override"] += ov
        return m


class RotorPlausibility:
    """Plausibility of the rotor speed against the steering-wheel rate (see module docstring).

    Per VGW_Vehicle interval (``delta`` frames of ``vehicle_cycle_s``) the
    rotor angle travelled is the trapezoidal sum of the valid INV_Rotor speeds
    (``rotor_cycle_s`` each); the check is made only when exactly the expected
    number of consecutive rotor frames arrived in between, and when the feed
    times agree with the counter step, so that both rates cover the same
    interval; otherwise the interval is skipped.

    Parameters
    ----------
    p : EpsSafetyParams
    gear_ratio : float
        i = steering-wheel angle per rotor angle (calibration ``gear_ratio``).
    rotor_cycle_s, vehicle_cycle_s : float
        Cycle times of INV_Rotor and VGW_Vehicle, s.

    Attributes
    ----------
    checks, violations : int
        Intervals compared and intervals outside the tolerance.
    last_error_rad_s, last_tolerance_rad_s : float
        |i·ω̄_rm − θ̇_p| and the tolerance of the last check, rad/s at the steering wheel.

    Examples
    --------
    >>> pl = RotorPlausibility(EpsSafetyParams(), 0.05, 0.001, 0.01)
    >>> def interval(t, angle_deg, omega):
    ...     for _ in range(10):
    ...         pl.on_rotor(omega)
    ...     return pl.on_vehicle(t, angle_deg, 0.0, 1)
    >>> pl.on_rotor(20.0); pl.on_vehicle(0.0, 0.0, 0.0, 0)  # reference
    False
    >>> interval(0.01, math.degrees(0.01), 20.0)  # 20 rad/s · 0.05 = 1 rad/s: plausible
    False
    >>> # the wheel keeps turning at 1 rad/s, the rotor says 0: 1 against 0.75, 3 violations
    >>> [interval(0.01 * k, math.degrees(0.01 * k), 0.0) for k in (2, 3, 4)]
    [False, False, True]
    >>> pl = RotorPlausibility(EpsSafetyParams(), 0.05, 0.001, 0.01)
    >>> pl.on_rotor(20.0); pl.on_vehicle(0.0, 0.0, 0.0, 0)
    False
    >>> # the rotor speed changes sign: 2 against 0.75, gross (> 2.5 x): counted twice
    >>> [interval(0.01 * k, math.degrees(0.01 * k), -20.0) for k in (1, 2)]
    [False, True]
    """

    __slots__ = (
        "_acc",
        "_broken",
        "_gross",
        "_i",
        "_k",
        "_n",
        "_need",
        "_ratio",
        "_ref",
        "_ref_t",
        "_rot_dt",
        "_run",
        "_tol",
        "_veh_dt",
        "_w_last",
        "checks",
        "last_error_rad_s",
        "last_tolerance_rad_s",
        "violations",
    )

    def __init__(
        self, p: EpsSafetyParams, gear_ratio: float, rotor_cycle_s: float, vehicle_cycle_s: float
    ) -> None:
        self._k = p.torsion_bar_stiffness_Nm_rad
        self._tol = p.rotor_plausibility_tolerance_rad_s
        self._ratio = p.rotor_plausibility_tolerance_ratio
        self._need = p.rotor_plausibility_checks
        self._gross = p.rotor_plausibility_gross_factor
        self._i = float(gear_ratio)
        self._rot_dt = float(rotor_cycle_s)
        self._veh_dt = float(vehicle_cycle_s)
        self._acc = 0.0
        self._n = 0
        self._broken = True
        self._w_last: float | None = None
        self._ref: float | None = None
        self._ref_t = 0.0
        self._run = 0
        self.checks = 0
        self.violations = 0
        self.last_error_rad_s = 0.0
        self.last_tolerance_rad_s = 0.0

    def on_rotor(self, rotor_speed_rad_s: float) -> None:
        """A usable INV_Rotor frame: accumulate the rotor angle (trapezoid)."""
        w_last = self._w_last
        if w_last is not None:
            self._acc += 0.5 * (w_last + rotor_speed_rad_s)
            self._n += 1
        self._w_last = rotor_speed_rad_s

    def gap(self) -> None:
        """An INV_Rotor frame was lost or unusable: the current interval is not checked."""
        self._w_last = None
        self._broken = True

    def drop_reference(self) -> None:
        """A VGW_Vehicle frame was unusable: the next good one only sets a new reference."""
        self._ref = None

    def on_vehicle(
        self, t: float, steering_wheel_angle_deg: float, hand_torque_Nm: float, delta: int
    ) -> bool:
        """A usable VGW_Vehicle frame at ``t`` (s); True when the DTC is to be latched.

        Parameters
        ----------
        t : float
            Feed time, s.
        steering_wheel_angle_deg : float
            θ_sw, deg.
        hand_torque_Nm : float
            Last valid hand torque (for the twist M_H/k_tb), N·m.
        delta : int
            Counter step of this frame over the last usable one (0: first frame).
        """
        th = math.radians(steering_wheel_angle_deg) - hand_torque_Nm / self._k
        ref, ref_t, n, acc, broken = self._ref, self._ref_t, self._n, self._acc, self._broken
        self._ref = th
        self._ref_t = t
        self._acc = 0.0
        self._n = 0
        self._broken = self._w_last is None
        if ref is None or delta < 1 or broken:
            return False
        dt = delta * self._veh_dt
        if n != round(dt / self._rot_dt) or abs(t - ref_t - dt) > 0.5 * self._veh_dt:
            return False
        rate_sw = (th - ref) / dt
        rate_rot = self._i * acc * self._rot_dt / dt
        err = abs(rate_rot - rate_sw)
        tol = self._tol + self._ratio * max(abs(rate_sw), abs(rate_rot))
        self.checks += 1
        self.last_error_rad_s = err
        self.last_tolerance_rad_s = tol
        if err > tol:
            self.violations += 1
            self._run += 2 if err > self._gross * tol else 1
            return self._run >= self._need
        self._run = 0
        return False


@dataclass(frozen=True, slots=True)
class DutySafetyParams:
    """Safety limits of the tractor ECU's valve command (calibration section ``[safety]``).

    ========================  =======  ==================================================
    field                     unit     meaning
    ========================  =======  ==================================================
    max_duty_pct              %        |duty_B − duty_A| limit, every mode
    max_duty_step_pct         %        largest change of the signed duty per cycle
                                       (closed loop)
    max_angle_rate_deg_s      deg/s    wheel-angle rate beyond what the cylinders can
                                       produce: WAS_Angle implausible
    ========================  =======  ==================================================

    Defaults are the ``tractor`` calibration (``ecu/calibrations/tractor.toml``).
    """

    max_duty_pct: float = 80.0
    max_duty_step_pct: float = 40.0
    max_angle_rate_deg_s: float = 130.0

    def __post_init__(self) -> None:
        for name, hi in (("max_duty_pct", 100.0), ("max_duty_step_pct", 200.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 < v <= hi):
                raise ValueError(f"DutySafetyParams.{name} must be within (0, {hi:g}] %, got {v:g}")
        check_positive("DutySafetyParams", "max_angle_rate_deg_s", self.max_angle_rate_deg_s)


_DUTY_EPS = 1e-9
"""Duty tolerance of the limiter: a command exactly at a limit (up to rounding) is not cut."""


TRACTOR_SAFETY = DutySafetyParams()
"""The ``tractor`` calibration's safety limits (the defaults)."""


class DutyLimiter:
    """Duty and duty-step limits of the signed valve duty (see the module docstring).

    Parameters
    ----------
    p : DutySafetyParams

    Attributes
    ----------
    last : float
        Signed duty applied in the previous cycle, −1..1.
    duty_limited, rate_limited : bool
        What acted in the last :meth:`limit` call.

    Examples
    --------
    >>> lim = DutyLimiter(DutySafetyParams())
    >>> lim.limit(0.95, closed_loop=False), lim.duty_limited
    (0.8, True)
    >>> lim.limit(-0.8, closed_loop=True), lim.rate_limited  # 40 % per cycle
    (0.4, True)
    >>> lim.limit(0.0, closed_loop=False)  # off: never limited
    0.0
    """

    __slots__ = ("_max", "_step", "duty_limited", "last", "rate_limited")

    def __init__(self, p: DutySafetyParams) -> None:
        self._max = p.max_duty_pct / 100.0
        self._step = p.max_duty_step_pct / 100.0
        self.last = 0.0
        self.duty_limited = False
        self.rate_limited = False

    def limit(self, duty: float, closed_loop: bool) -> float:
        """The signed duty to apply for a requested ``duty`` (−1..1, > 0 = coil B, left)."""
        d = duty
        dl = rl = False
        m = self._max
        eps = _DUTY_EPS
        if d > m + eps:
            d = m
            dl = True
        elif d < -m - eps:
            d = -m
            dl = True
        if closed_loop:
            last = self.last
            s = self._step
            if d > last + s + eps:
                d = last + s
                rl = True
            elif d < last - s - eps:
                d = last - s
                rl = True
        self.last = d
        self.duty_limited = dl
        self.rate_limited = rl
        return d

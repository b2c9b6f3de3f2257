"""The plant adapter: :mod:`.model` behind the TSU and MDU nodes of ``dc_column.dbc``.

steer-sil's plant node calls, per 1 ms base tick: :meth:`DcColumnPlant.outputs`
(the frames due now), then :meth:`step` (one tick of simulation, RK4
substeps), then :meth:`command`/:meth:`hold` with what the ECU sent (realised
from the next tick on: zero-order hold).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence

from steer_sil_dc_column.frames import CurrentCmd, HandTorque, MotorFeedback
from steer_sil_dc_column.model import Inputs, PlantParams, State, hand_torque, rk4_step

__all__ = ["TRUTH_FIELDS", "DcColumnPlant", "SineReference"]

TRUTH_FIELDS = (
    "t_s", "wheel_angle_rad", "wheel_speed_rad_s", "column_angle_rad", "column_speed_rad_s",
    "current_A", "current_ref_A", "hand_torque_Nm", "motor_torque_column_Nm",
    "wheel_ref_rad", "drive_enabled",
)
"""Columns of the plant truth (SI units in the names)."""


class SineReference:
    """θ_ref(t) = A·sin(2πf(t − t0))·r(t) after ``start_s``, r a raised-cosine fade-in.

    Parameters
    ----------
    amplitude_rad, frequency_hz, start_s, fade_in_s : float
    """

    def __init__(self, amplitude_rad: float, frequency_hz: float, start_s: float,
                 fade_in_s: float) -> None:
        self.a = amplitude_rad
        self.w = 2.0 * math.pi * frequency_hz
        self.t0 = start_s
        self.fade = fade_in_s

    def __call__(self, t: float) -> tuple[float, float]:
        """(θ_ref, dθ_ref/dt) at ``t`` (s), rad and rad/s."""
        tau = t - self.t0
        if tau <= 0.0:
            return 0.0, 0.0
        s, c = math.sin(self.w * tau), math.cos(self.w * tau)
        if self.fade > 0.0 and tau < self.fade:
            r = 0.5 * (1.0 - math.cos(math.pi * tau / self.fade))
            dr = 0.5 * math.pi / self.fade * math.sin(math.pi * tau / self.fade)
            return self.a * s * r, self.a * (self.w * c * r + s * dr)
        return self.a * s, self.a * self.w * c


class DcColumnPlant:
    """The column EPS plant as a steer-sil ``PlantAdapter``.

    Parameters
    ----------
    params : PlantParams
    reference : SineReference
        The driver's steering-wheel angle reference.
    dt_s : float
        Base tick, s.
    substeps : int
        RK4 steps per tick (the current loop needs steps ≪ 0.16 ms; 10 per 1 ms).
    """

    truth_fields = TRUTH_FIELDS

    def __init__(self, params: PlantParams, reference: SineReference, dt_s: float,
                 substeps: int = 10) -> None:
        self.p = params
        self.ref = reference
        self.dt = dt_s
        self.h = dt_s / substeps
        self.substeps = substeps
        self.k = 0
        self.x = State(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.current_ref_A = 0.0
        self.enabled = False

    # -- PlantAdapter ------------------------------------------------------------
    def outputs(self, k: int, due: Collection[str], receiver_faults: int) -> Sequence[object]:
        """The sensor frames due at tick ``k``."""
        out: list[object] = []
        if "TSU_Torque" in due:
            out.append(HandTorque(hand_torque(self.x, self.p)))
        if "MDU_Motor" in due:
            state = 1 if self.enabled else 0
            out.append(MotorFeedback(self.x.current_A,
                                     self.x.column_speed_rad_s * self.p.motor.gear_ratio,
                                     state, receiver_faults))
        return out

    def command(self, frame: object | None, receiver_faults: int) -> None:
        """A new current command from the next tick on; None: bridge off (safe state)."""
        if isinstance(frame, CurrentCmd) and frame.enable:
            if not self.enabled:  # restart the current loop from zero
                self.x = self.x._replace(integrator_V=0.0)
            self.current_ref_A = frame.current_ref_A
            self.enabled = True
        else:
            self.current_ref_A = 0.0
            self.enabled = False

    def hold(self, receiver_faults: int) -> None:
        """Keep the last command (zero-order hold)."""

    def step(self) -> None:
        """One base tick: ``substeps`` RK4 steps with the inputs held."""
        t = self.k * self.dt
        x, p, h = self.x, self.p, self.h
        for j in range(self.substeps):
            tj = t + j * h
            ref, dref = self.ref(tj + 0.5 * h)
            x = rk4_step(tj, x, Inputs(ref, dref, self.current_ref_A, self.enabled), h, p)
        self.x = x
        self.k += 1

    def truth(self) -> Sequence[float]:
        """Truth at the current tick, in the order of :data:`TRUTH_FIELDS`."""
        x, p = self.x, self.p
        ref, _ = self.ref(self.k * self.dt)
        return (self.k * self.dt, x.wheel_angle_rad, x.wheel_speed_rad_s, x.column_angle_rad,
                x.column_speed_rad_s, x.current_A, self.current_ref_A, hand_torque(x, p),
                p.motor.gear_ratio * p.motor.torque_constant_Nm_A * x.current_A, ref,
                1.0 if self.enabled else 0.0)

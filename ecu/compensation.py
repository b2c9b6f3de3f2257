"""Stability compensation of the assist loop: torque-derivative (phase-lead) filter.

The support map alone closes a high-gain loop around the torsion bar: with a
map slope dM*_E/dM_H of 30–40 at parking, the steering wheel and the rack
oscillate against the torsion bar (≈ 25–50 Hz) once the sample-and-hold and
command delays of the digital loop add their phase lag. Production EPS ECUs
therefore shape the torque-sensor signal before the boost curve; Badawy et
al. (1999, SAE 1999-01-0399, paper 000's ref. 2) analyse exactly this with a
lead "torque compensator". Here::

    M_H,comp = M_H + T_lead · s/(τ s + 1) · M_H

discretised with a backward difference and a first-order low-pass of time
constant τ on the derivative (to keep sensor noise out). ``T_lead = 0`` turns
it off. The compensated torque feeds the map; diagnostics and the frozen
ramp-down value use the raw, checked M_H.

Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["CompensationParams", "TorqueLead"]


@dataclass(frozen=True, slots=True)
class CompensationParams:
    """Torque-derivative compensation.

    ======================  ====  ==================================================
    field                   unit  meaning
    ======================  ====  ==================================================
    lead_time_s             s     T_lead, gain of the filtered derivative (0: off)
    derivative_filter_s     s     τ, low-pass time constant of the derivative (> 0)
    ======================  ====  ==================================================
    """

    lead_time_s: float = 0.01
    derivative_filter_s: float = 0.002

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lead_time_s) and 0.0 <= self.lead_time_s <= 0.1):
            raise ValueError(
                f"CompensationParams.lead_time_s must be within [0, 0.1] s, "
                f"got {self.lead_time_s:g}"
            )
        tau = self.derivative_filter_s
        if not (math.isfinite(tau) and 1e-4 <= tau <= 0.1):
            raise ValueError(
                "CompensationParams.derivative_filter_s must be within [0.0001, 0.1] s, "
                f"got {self.derivative_filter_s:g}"
            )


class TorqueLead:
    """Discrete lead filter on the hand torque (see module docstring).

    >>> f = TorqueLead(CompensationParams(lead_time_s=0.01, derivative_filter_s=0.002), 1e-3)
    >>> f.update(0.0)
    0.0
    >>> round(f.update(1.0), 4)  # a 1 N·m step: 1 + 0.01 · (1/1e-3) · 1e-3/(2e-3+1e-3)
    4.3333
    """

    __slots__ = ("_a", "_d", "_dt", "_prev", "_started", "_tl")

    def __init__(self, p: CompensationParams, dt_s: float) -> None:
        self._tl = p.lead_time_s
        self._a = dt_s / (p.derivative_filter_s + dt_s)
        self._dt = dt_s
        self._prev = 0.0
        self._d = 0.0
        self._started = False

    def retune(self, p: CompensationParams) -> None:
        """Take new parameters, keeping the filter's state (a calibration change)."""
        self._tl = p.lead_time_s
        self._a = self._dt / (p.derivative_filter_s + self._dt)

    def reset(self, value: float = 0.0) -> None:
        """Restart with the derivative at zero and ``value`` as the last sample."""
        self._prev = value
        self._d = 0.0
        self._started = True

    def update(self, m_h: float) -> float:
        """One sample (N·m) → compensated hand torque (N·m)."""
        if not self._started:
            self.reset(m_h)
        deriv = (m_h - self._prev) / self._dt
        self._prev = m_h
        self._d += self._a * (deriv - self._d)
        return m_h + self._tl * self._d

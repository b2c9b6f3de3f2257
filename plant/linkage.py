"""Steering-linkage kinematics of the Case-IH Magnum 8920 E/H steering (paper 002).

Source: Qiu, Zhang, Reid & Wu, "Modeling and simulation of an electrohydraulic
steering system", ASAE paper 993076 (1999), section "Kinematics of the steering
linkage", eqs (6)-(10), Figs 3 and 4.  docs/model-reference.md, section "E/H tractor steering".

Conventions (docs/model-reference.md (tractor conventions)): the Ackermann angle ``theta_a`` is in
degrees, **positive = left turn**; ``L`` is the paper's displacement of the
right-side actuator in mm (``L > 0`` gives ``theta_a < 0``, a right turn, with the
paper's coefficients).

Equations implemented (numbering as printed in the paper)
--------------------------------------------------------
* eq (6), quadratic least-squares fit (Fig. 3, R^2 = 1):
  ``theta_a = -0.0005 L^2 - 0.3335 L``                                   [deg, L mm]
* eq (7), linearisation "if the displacement L is small (less than 40 mm)":
  ``theta_a = -0.3129 L``.  The legend of Fig. 3 prints ``y = -0.3192x``
  (R^2 = 0.9869) for the same line: a digit transposition in one of the two
  places.  The contract and docs/model-reference.md use the text value 0.3129; the figure
  value is kept as :data:`LINEAR_SLOPE_FIG3_DEG_PER_MM` for reference.
* eqs (8), (9): effective steer arms of the right- and left-side cylinders (mm)
  as 5th-order polynomials in ``L`` (Fig. 4).  They are *steer arms*, not wheel
  angles: the paper prints no wheel-angle formula (eqs 1-5 need the linkage
  coordinates, which are not printed numerically), so no wheel-angle function
  is offered here; the Ackermann coordinate of eq (6) is the one the plant uses.
* eq (10), potentiometer calibration ``L = -43.365 V + 100.605`` [mm, V volts].
  See :data:`POT_GAIN_MM_PER_V` for why the slope is negative.

Signs of eqs (8)-(10)
---------------------
The extracted text of the paper drops every minus and equals sign (symbol font)
but keeps ``+``.  Eq (6) reads ``L L a 3335 . 0 0005 . 0 2``: both minuses gone.

* Eq (10) reads ``605 . 100 365 . 43 + V L``: the ``+`` before 100.605 is printed,
  so the only sign that can be missing is a *leading* minus on 43.365 V.  With
  ``+43.365`` (as docs/model-reference.md / the contract transcribe it) ``L = 0`` would sit at
  ``V = -2.32 V`` and the whole field range at -3.8 ... -1.1 V, impossible for the
  unsigned 0..6.5 V ``PotVoltage`` of ``WAS_Angle``.  With ``-43.365`` the straight-
  ahead position is at 2.320 V and +/-19 deg maps to 3.77 V (left) ... 1.10 V
  (right): a normal 0-5 V potentiometer.  This module uses the negative slope.
* Eqs (8), (9): each has exactly two printed ``+`` (one before the constant) and
  needs a negative ``L^2`` term for the bell shape of Fig. 4 (maximum near
  ``L = 0``, 120..170 mm axis).  For eq (8) this leaves
  ``(+-)8e-11 L^5 + 4e-8 L^4 - 1e-6 L^3 - 0.0027 L^2 - 0.1329 L + 165.94``, which
  stays inside Fig. 4's axis over its whole -150..100 mm abscissa; for eq (9)
  ``(+-)2e-9 L^5 - 3e-7 L^4 - 1e-5 L^3 - 0.0017 L^2 + 0.1356 L + 165.63`` is the
  reading whose maximum mirrors eq (8)'s (+26 mm vs -25 mm).  The leading signs
  are chosen as the mirror pair (+ for eq 8, - for eq 9).  Eq (9) leaves Fig. 4's
  axis for ``L > 75 mm``, so the exponents of eq (9) are probably also garbled;
  treat both steer arms as approximate (+/-2 mm inside the field range
  -65 ... +55 mm, where the higher-order signs change them by < 2 mm).

Steering moment by virtual work
-------------------------------
A force ``F`` (N) on the right actuator, positive in the direction of increasing
``L``, does work ``F dL = M dtheta`` with ``theta`` in rad, so the moment about the
Ackermann coordinate is ``M = F * dL/dtheta`` (see :func:`moment_arm_m_per_rad`).
At ``L = 0`` this arm is 171.8 mm/rad in magnitude; the paper's eq (22) instead sums
force times the steer arms of eqs (8), (9) (165.9 / 165.6 mm at ``L = 0``), i.e.
it takes each wheel angle rate equal to the Ackermann rate.

All functions take and return plain floats (called every 1 ms by the plant).
"""

from __future__ import annotations

import math

__all__ = [
    "ACKERMANN_LIMIT_FIELD_DEG",
    "LINEAR_LIMIT_MM",
    "LINEAR_SLOPE_DEG_PER_MM",
    "LINEAR_SLOPE_FIG3_DEG_PER_MM",
    "POT_GAIN_MM_PER_V",
    "POT_OFFSET_MM",
    "QUAD_A_DEG_PER_MM2",
    "QUAD_B_DEG_PER_MM",
    "ackermann_deg",
    "ackermann_linear_deg",
    "ackermann_to_pot",
    "actuator_mm",
    "dL_dtheta_mm_per_deg",
    "dtheta_dL_deg_per_mm",
    "mm_to_pot",
    "moment_arm_m_per_rad",
    "pot_to_ackermann_deg",
    "pot_to_mm",
    "steer_arm_left_mm",
    "steer_arm_right_mm",
    "steering_moment_Nm",
]

#: eq (6) quadratic coefficient: theta_a = -A L^2 - B L (paper 002 eq 6) [deg/mm^2].
QUAD_A_DEG_PER_MM2: float = 0.0005
#: eq (6) linear coefficient (paper 002 eq 6) [deg/mm].
QUAD_B_DEG_PER_MM: float = 0.3335
#: eq (7) slope magnitude, theta_a = -0.3129 L (paper 002 eq 7 text) [deg/mm].
LINEAR_SLOPE_DEG_PER_MM: float = 0.3129
#: The same slope as printed in the legend of paper 002 Fig. 3 ("y = -0.3192x") [deg/mm].
LINEAR_SLOPE_FIG3_DEG_PER_MM: float = 0.3192
#: eq (7) validity: "if the displacement L is small (less than 40 mm)" (paper 002) [mm].
LINEAR_LIMIT_MM: float = 40.0
#: Field-test range of the Ackermann angle, -19..+19 deg (paper 002 conclusions,
#: docs/model-reference.md) [deg].
ACKERMANN_LIMIT_FIELD_DEG: float = 19.0
#: eq (10) slope, L = GAIN V + OFFSET (paper 002 eq 10, magnitude 43.365 printed; sign
#: restored as negative, see module docstring) [mm/V].
POT_GAIN_MM_PER_V: float = -43.365
#: eq (10) offset (paper 002 eq 10) [mm].
POT_OFFSET_MM: float = 100.605

_DEG_PER_RAD: float = 180.0 / math.pi
# Vertex of the eq (6) parabola, L = -B / (2 A) = -333.5 mm: eq (6) is monotonic
# decreasing for L > vertex, and the maximum angle there is B^2 / (4 A) = 55.6 deg.
_VERTEX_MM: float = -QUAD_B_DEG_PER_MM / (2.0 * QUAD_A_DEG_PER_MM2)
_THETA_MAX_DEG: float = QUAD_B_DEG_PER_MM**2 / (4.0 * QUAD_A_DEG_PER_MM2)

# eqs (8), (9) coefficients, highest power first (signs reconstructed, see docstring) [mm/mm^k].
_ARM_RIGHT: tuple[float, ...] = (8e-11, 4e-8, -1e-6, -0.0027, -0.1329, 165.94)
_ARM_LEFT: tuple[float, ...] = (-2e-9, -3e-7, -1e-5, -0.0017, 0.1356, 165.63)


def ackermann_deg(L_mm: float) -> float:
    """Ackermann angle from the right-actuator displacement, paper 002 eq (6).

    Parameters
    ----------
    L_mm : float
        Right-side actuator displacement L [mm].

    Returns
    -------
    float
        Ackermann angle theta_a [deg], positive = left turn.

    Examples
    --------
    >>> round(ackermann_deg(20.0), 4)
    -6.87
    """
    return -QUAD_A_DEG_PER_MM2 * L_mm * L_mm - QUAD_B_DEG_PER_MM * L_mm


def ackermann_linear_deg(L_mm: float) -> float:
    """Linearised Ackermann angle, paper 002 eq (7), valid for ``|L| < 40 mm``.

    Parameters
    ----------
    L_mm : float
        Right-side actuator displacement L [mm].

    Returns
    -------
    float
        Ackermann angle theta_a = -0.3129 L [deg].

    Examples
    --------
    >>> round(ackermann_linear_deg(-40.0), 3)
    12.516
    """
    return -LINEAR_SLOPE_DEG_PER_MM * L_mm


def actuator_mm(theta_deg: float) -> float:
    """Right-actuator displacement for an Ackermann angle, inverse of eq (6).

    Solves ``A L^2 + B L + theta = 0`` on the branch through the origin (the
    monotonic branch ``L > -333.5 mm``), written as
    ``L = -2 theta / (B + sqrt(B^2 - 4 A theta))`` to avoid cancellation near 0.

    Parameters
    ----------
    theta_deg : float
        Ackermann angle [deg], at most 55.6 deg (the vertex of eq 6).

    Returns
    -------
    float
        Displacement L [mm].

    Raises
    ------
    ValueError
        If ``theta_deg`` exceeds the maximum of eq (6).

    Examples
    --------
    >>> round(actuator_mm(-6.87), 6)
    20.0
    """
    disc = QUAD_B_DEG_PER_MM * QUAD_B_DEG_PER_MM - 4.0 * QUAD_A_DEG_PER_MM2 * theta_deg
    if disc < 0.0:
        raise ValueError(
            f"Expected theta_deg smaller than or equal to {_THETA_MAX_DEG:.4f} deg "
            f"(vertex of paper 002 eq 6), but got {theta_deg}."
        )
    return -2.0 * theta_deg / (QUAD_B_DEG_PER_MM + math.sqrt(disc))


def dtheta_dL_deg_per_mm(L_mm: float) -> float:
    """Derivative of eq (6), ``dtheta_a/dL = -2 A L - B``.

    Converts an actuator velocity (mm/s) to the Ackermann rate (deg/s).

    Parameters
    ----------
    L_mm : float
        Right-side actuator displacement L [mm].

    Returns
    -------
    float
        Slope [deg/mm]; negative on the working branch.

    Examples
    --------
    >>> dtheta_dL_deg_per_mm(0.0)
    -0.3335
    """
    return -2.0 * QUAD_A_DEG_PER_MM2 * L_mm - QUAD_B_DEG_PER_MM


def dL_dtheta_mm_per_deg(L_mm: float) -> float:
    """Inverse slope ``dL/dtheta_a`` of eq (6) [mm/deg].

    Parameters
    ----------
    L_mm : float
        Right-side actuator displacement L [mm], not the vertex -333.5 mm.

    Returns
    -------
    float
        ``1 / dtheta_dL_deg_per_mm(L_mm)`` [mm/deg].
    """
    return 1.0 / dtheta_dL_deg_per_mm(L_mm)


def moment_arm_m_per_rad(L_mm: float) -> float:
    """Virtual-work moment arm ``dL/dtheta_a`` with L in m and theta_a in rad.

    ``M = F * moment_arm_m_per_rad(L)`` is the moment [N m] about the Ackermann
    coordinate (positive = towards left) produced by a force ``F`` [N] on the
    right actuator, positive in the direction of increasing ``L``.  Equivalently
    ``F_equiv = M / arm`` maps a steering moment back to an actuator force.

    Parameters
    ----------
    L_mm : float
        Right-side actuator displacement L [mm].

    Returns
    -------
    float
        Signed arm [m/rad]; about -0.1718 m/rad at ``L = 0`` (negative because
        extending the right actuator turns right).

    Examples
    --------
    >>> round(moment_arm_m_per_rad(0.0), 5)
    -0.1718
    """
    return 1e-3 * _DEG_PER_RAD / dtheta_dL_deg_per_mm(L_mm)


def steering_moment_Nm(force_N: float, L_mm: float) -> float:
    """Moment about the Ackermann coordinate from a right-actuator force (virtual work).

    Parameters
    ----------
    force_N : float
        Net actuator force along increasing L [N] (both cylinders referred to
        the right actuator's displacement).
    L_mm : float
        Right-side actuator displacement L [mm].

    Returns
    -------
    float
        Moment [N m], positive = towards a left turn.
    """
    return force_N * moment_arm_m_per_rad(L_mm)


def _poly5(c: tuple[float, ...], x: float) -> float:
    return ((((c[0] * x + c[1]) * x + c[2]) * x + c[3]) * x + c[4]) * x + c[5]


def steer_arm_right_mm(L_mm: float) -> float:
    """Effective steer arm of the right-side cylinder, paper 002 eq (8), Fig. 4.

    ``8e-11 L^5 + 4e-8 L^4 - 1e-6 L^3 - 0.0027 L^2 - 0.1329 L + 165.94`` (signs
    reconstructed from the mangled text, see module docstring).

    Parameters
    ----------
    L_mm : float
        Right-side actuator displacement L [mm], Fig. 4 range -150..100 mm.

    Returns
    -------
    float
        Steer arm [mm].

    Examples
    --------
    >>> steer_arm_right_mm(0.0)
    165.94
    """
    return _poly5(_ARM_RIGHT, L_mm)


def steer_arm_left_mm(L_mm: float) -> float:
    """Effective steer arm of the left-side cylinder, paper 002 eq (9), Fig. 4.

    ``-2e-9 L^5 - 3e-7 L^4 - 1e-5 L^3 - 0.0017 L^2 + 0.1356 L + 165.63`` (signs
    reconstructed, approximate beyond the field range, see module docstring).

    Parameters
    ----------
    L_mm : float
        Right-side actuator displacement L [mm], field range about -65..+55 mm.

    Returns
    -------
    float
        Steer arm [mm].

    Examples
    --------
    >>> steer_arm_left_mm(0.0)
    165.63
    """
    return _poly5(_ARM_LEFT, L_mm)


def pot_to_mm(V: float) -> float:
    """Potentiometer volts to right-actuator displacement, paper 002 eq (10).

    Parameters
    ----------
    V : float
        Potentiometer output [V].

    Returns
    -------
    float
        ``L = -43.365 V + 100.605`` [mm].

    Examples
    --------
    >>> round(pot_to_mm(2.0), 3)
    13.875
    """
    return POT_GAIN_MM_PER_V * V + POT_OFFSET_MM


def mm_to_pot(L_mm: float) -> float:
    """Right-actuator displacement to potentiometer volts, inverse of eq (10).

    Parameters
    ----------
    L_mm : float
        Right-side actuator displacement L [mm].

    Returns
    -------
    float
        Potentiometer output [V]; 2.320 V at ``L = 0``.

    Examples
    --------
    >>> round(mm_to_pot(0.0), 4)
    2.32
    """
    return (L_mm - POT_OFFSET_MM) / POT_GAIN_MM_PER_V


def pot_to_ackermann_deg(V: float) -> float:
    """Potentiometer volts to Ackermann angle, eqs (10) then (6).

    Parameters
    ----------
    V : float
        Potentiometer output [V].

    Returns
    -------
    float
        Ackermann angle [deg], positive = left.
    """
    return ackermann_deg(pot_to_mm(V))


def ackermann_to_pot(theta_deg: float) -> float:
    """Ackermann angle to potentiometer volts, inverse of eq (6) then of eq (10).

    Parameters
    ----------
    theta_deg : float
        Ackermann angle [deg], at most 55.6 deg.

    Returns
    -------
    float
        Potentiometer output [V].

    Raises
    ------
    ValueError
        If ``theta_deg`` exceeds the maximum of eq (6).
    """
    return mm_to_pot(actuator_mm(theta_deg))

"""Tyre bore (parking) torque at standstill with torsional elasticity and break-away.

At standstill the steered wheel twists its contact patch elastically until the
friction torque of the patch is exhausted; then the patch slides and the torque
stays at its maximum. The torque–twist law has the form of paper 001, eq. (6)
(linear to θ_A, a quadratic blend to the plateau M_max at θ_B)::

    M(z) = c z                                                |z| ≤ z_A
    M(z) = M_max − (M_max − c z)((z_B − z)/(z_B − z_A))²      z_A < |z| ≤ z_B
    M(z) = M_max                                              |z| > z_B

(odd in z). Here z is the *twist* of the tyre between rim and contact patch,
not the absolute steer angle, so that the law also holds after a reversal:
z follows the steer angle δ while the patch sticks and stops growing while it
slides (an elasto-plastic element)::

    dz/dt = δ'·(1 − s),   s = clip((|z| − z_B)/ε + 1, 0, 1) if z·δ' > 0 else 0

The maximum torque per wheel is the classical bore-torque estimate
M_max = (2/3)·μ·W·R with the contact radius R = √(W/(π p)) (docs/model-reference.md;
uniform pressure p over a circular patch of load W). A small torsional damping
``d z'`` is added to the elastic torque.

Rolling tyre: lateral force and aligning torque
-----------------------------------------------
For the moving vehicle the module also holds Pacejka's simple ("magic")
formula for the pure-slip side force, a pneumatic-trail aligning torque and a
first-order relaxation of the slip angle (Pacejka, *Tire and Vehicle
Dynamics*, 3rd ed. 2012, §4.3.2 and ch. 7)::

    F_y   = D sin(C atan(B α − E (B α − atan(B α)))),    D = μ F_z
    M_z   = −t_p(α) F_y,   t_p = t_p0 (1 + cos(π α/α_t))/2 for |α| < α_t, else 0
    C_α   = dF_y/dα|₀ = B C D
    σ α'  = −(v_wy cos α + |v_wx| sin α)        (relaxed slip α, see below)

**Sign convention** (Rajamani, *Vehicle Dynamics and Control*, 2nd ed. 2012,
§2.3; *not* ISO 8855): vertical axis up, angles positive counter-clockwise
seen from above. The slip angle α is the angle from the wheel's velocity
vector to the wheel's heading (α = δ − θ_v); a positive α gives a positive
(leftward) F_y, and M_z is the moment about the upward axis, so the
aligning torque of a positive α is negative: it turns the wheel back towards
its velocity vector. ISO 8855's slip angle is the negative of this one.

The trail falls with a raised cosine (C¹, one ``cos``) from t_p0 at zero slip
to 0 at α_t; beyond α_t, where the whole contact patch slides, the trail is
zero (brush model, Pacejka 2012 §3.2; the slightly negative trail measured
beyond that is not modelled). The MF parameters may describe one tyre or, as
in the single-track vehicle, a whole axle (F_z and C_α of the axle).

*Relaxation.* The relaxed slip angle is the lateral deflection of the contact
patch divided by the relaxation length σ (Pacejka 2012 §7.2, single contact
point model). With the velocity of the wheel centre (v_wx, v_wy) in wheel
axes the kinematic slip is α_k = atan2(−v_wy, |v_wx|) and the equation above
is ``σ α' = |v_w| sin(α_k − α)``: to first order in the slip the linear
relaxation ``α' = (|v_x|/σ)(α_k − α)`` with the time constant σ/|v_x|, its
steady state is α = α_k at any slip, and it is well defined at standstill —
with no wheel motion α simply holds, and a sideways push deflects the tyre
like a lateral spring of stiffness C_α/σ (undamped in this model) instead of
dividing by v_x.

Pure: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from steer_sil.plant.checks import Range, check_ranges

__all__ = [
    "PASSENGER_CAR_BORE",
    "BoreTorqueParams",
    "MagicFormulaParams",
    "aligning_torque",
    "bore_torque",
    "cornering_stiffness",
    "kinematic_slip_angle",
    "lateral_force",
    "pneumatic_trail",
    "slip_angle_rate",
    "twist_kernel",
    "twist_rate",
]


@dataclass(frozen=True, slots=True)
class BoreTorqueParams:
    """Parking-torque model of one steered wheel (SI units).

    Parameters
    ----------
    wheel_load_N : float
        Vertical load W on the wheel (N).
    inflation_pressure_Pa : float
        Tyre inflation (contact) pressure p (Pa).
    mu : float
        Tyre–road friction coefficient (–).
    z_linear_rad : float
        End of the linear range z_A (rad), paper 001: θ_A.
    z_breakaway_rad : float
        Twist at break-away z_B (rad), paper 001: θ_B; > z_linear_rad.
    linear_fraction : float
        M(z_A)/M_max (–): sets the torsional stiffness c = fraction·M_max/z_A.
    damping_Nms : float
        Torsional damping of the tyre (N·m·s/rad).
    slide_band_rad : float
        Width ε of the stick/slide transition (rad).
    """

    wheel_load_N: float
    inflation_pressure_Pa: float
    mu: float
    z_linear_rad: float
    z_breakaway_rad: float
    linear_fraction: float = 0.6
    damping_Nms: float = 20.0
    slide_band_rad: float = math.radians(0.1)

    def __post_init__(self) -> None:
        for name in (
            "wheel_load_N", "inflation_pressure_Pa", "mu", "z_linear_rad", "slide_band_rad"
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(
                    f"BoreTorqueParams.{name} must be a finite value > 0, got {value!r}"
                )
        if not (self.z_breakaway_rad > self.z_linear_rad):
            raise ValueError(
                "BoreTorqueParams.z_breakaway_rad must be > z_linear_rad "
                f"({self.z_linear_rad!r}), got {self.z_breakaway_rad!r}"
            )
        if not (0.0 < self.linear_fraction < 1.0):
            raise ValueError(
                f"BoreTorqueParams.linear_fraction must be in (0, 1), got {self.linear_fraction!r}"
            )
        if not (math.isfinite(self.damping_Nms) and self.damping_Nms >= 0.0):
            raise ValueError(
                f"BoreTorqueParams.damping_Nms must be >= 0, got {self.damping_Nms!r}"
            )

    @property
    def contact_radius_m(self) -> float:
        """R = √(W/(π p)) (m)."""
        return math.sqrt(self.wheel_load_N / (math.pi * self.inflation_pressure_Pa))

    @property
    def max_torque_Nm(self) -> float:
        """M_max = (2/3) μ W R (N·m)."""
        return 2.0 / 3.0 * self.mu * self.wheel_load_N * self.contact_radius_m

    @property
    def stiffness_Nm_rad(self) -> float:
        """Torsional stiffness c of the linear range (N·m/rad)."""
        return self.linear_fraction * self.max_torque_Nm / self.z_linear_rad


PASSENGER_CAR_BORE = BoreTorqueParams(
    wheel_load_N=4700.0,  # docs/model-reference.md (compact car front wheel, ≈ 250 N·m case)
    inflation_pressure_Pa=230e3,  # docs/model-reference.md
    mu=1.0,  # docs/model-reference.md (dry asphalt)
    z_linear_rad=math.radians(2.0),  # estimate: linear torsion range of a 205/55 R16 tyre
    z_breakaway_rad=math.radians(6.0),  # estimate: full sliding of the patch
    linear_fraction=0.6,  # estimate: c ≈ 4.3 kN·m/rad
    damping_Nms=20.0,  # estimate
)
"""One front wheel of a compact car: M_max ≈ 253 N·m (docs/model-reference.md ≈ 250 N·m)."""


def bore_torque(z: float, z_rate: float, p: BoreTorqueParams) -> float:
    """Torque of the twisted tyre resisting the steer motion (N·m, odd in z)."""
    m_max = p.max_torque_Nm
    c = p.stiffness_Nm_rad
    a = abs(z)
    if a <= p.z_linear_rad:
        m = c * a
    elif a <= p.z_breakaway_rad:
        r = (p.z_breakaway_rad - a) / (p.z_breakaway_rad - p.z_linear_rad)
        m = m_max - (m_max - c * a) * r * r
    else:
        m = m_max
    return math.copysign(m, z) + p.damping_Nms * z_rate


def twist_rate(z: float, steer_rate: float, p: BoreTorqueParams) -> float:
    """dz/dt of the elasto-plastic twist for a steer rate δ' (rad/s)."""
    if z * steer_rate > 0.0:
        s = (abs(z) - p.z_breakaway_rad) / p.slide_band_rad + 1.0
        if s >= 1.0:
            return 0.0
        if s > 0.0:
            return steer_rate * (1.0 - s)
    return steer_rate


_TWIST_BODY = """
az = z if z >= 0.0 else -z  # abs(z) without a call (the same value downstream, ±0 too)
dz = {rate}
if z * {rate} > 0.0:
    s_slide = (az - zB) * inv_band + 1.0
    if s_slide >= 1.0:
        dz = 0.0
    elif s_slide > 0.0:
        dz = {rate} * (1.0 - s_slide)
if az <= zA:
    mt = cz * az
elif az <= zB:
    r_ab = (zB - az) * inv_dzAB
    mt = Mmax - (Mmax - cz * az) * r_ab * r_ab
else:
    mt = Mmax
"""


def twist_kernel(rate: str) -> str:
    """Kernel statements (:mod:`steer_sil.plant.kernel`) of the twist and its torque.

    :func:`twist_rate` and :func:`bore_torque`'s elasto-plastic part for the twist
    ``z`` driven by the steer rate named ``rate``: they set ``dz`` (its rate), ``az``
    (``|z|``) and ``mt`` (the torque magnitude, to be signed as ``z``), with the
    constants ``zA`` and ``zB`` (linear and breakaway twist), ``inv_band`` (1 / slide
    band), ``inv_dzAB`` (1 / (zB − zA)), ``cz`` (stiffness) and ``Mmax`` (the maximum).

    >>> "dz = w * (1.0 - s_slide)" in twist_kernel("w")
    True
    """
    return _TWIST_BODY.replace("{rate}", rate).strip("\n")


# --------------------------------------------------------------------------
# Rolling tyre: Magic Formula side force, aligning torque, relaxation
# --------------------------------------------------------------------------

_HALF_PI = 0.5 * math.pi


@dataclass(frozen=True, slots=True)
class MagicFormulaParams:
    """Pacejka's simple Magic Formula for the side force, with trail and relaxation.

    Parameters
    ----------
    B : float
        Stiffness factor (1/rad), in (0, 100].
    C : float
        Shape factor (–), in (0, 2]; ≈ 1.3 for the side force (Pacejka 2012 §4.3.2).
    D_mu : float
        Friction coefficient μ (–), in (0, 2]: the peak factor is D = μ F_z.
    E : float
        Curvature factor (–), in [−10, 1] (E ≤ 1 keeps F_y(α) single-peaked).
    pneumatic_trail_m : float
        Pneumatic trail t_p0 at zero slip (m), in [0, 0.2].
    trail_slip_rad : float
        Slip angle α_t at which the pneumatic trail has fallen to zero (rad), in
        (0, π/2].
    relaxation_length_m : float
        Relaxation length σ of the slip angle (m), in (0, 5].
    """

    B: float
    C: float
    D_mu: float
    E: float
    pneumatic_trail_m: float
    trail_slip_rad: float
    relaxation_length_m: float

    def __post_init__(self) -> None:
        checks: tuple[Range, ...] = (
            # name, low, high, low inclusive, unit
            ("B", 0.0, 100.0, False, " 1/rad"),
            ("C", 0.0, 2.0, False, ""),
            ("D_mu", 0.0, 2.0, False, ""),
            ("E", -10.0, 1.0, True, ""),
            ("pneumatic_trail_m", 0.0, 0.2, True, " m"),
            ("trail_slip_rad", 0.0, _HALF_PI, False, " rad"),
            ("relaxation_length_m", 0.0, 5.0, False, " m"),
        )
        check_ranges(self, checks)

    @classmethod
    def for_cornering_stiffness(
        cls,
        cornering_stiffness_N_rad: float,
        Fz_N: float,
        *,
        C: float,
        D_mu: float,
        E: float,
        pneumatic_trail_m: float,
        relaxation_length_m: float,
        trail_slip_rad: float | None = None,
    ) -> MagicFormulaParams:
        """Parameters whose B·C·μ·F_z equals a given cornering stiffness at F_z.

        Parameters
        ----------
        cornering_stiffness_N_rad : float
            C_α at the load ``Fz_N`` (N/rad).
        Fz_N : float
            Vertical load at which C_α holds (N).
        trail_slip_rad : float, optional
            α_t (rad); default: the brush model's full-sliding slip angle
            α_sl = atan(3 μ F_z / C_α) (Pacejka 2012 §3.2).

        Examples
        --------
        >>> p = MagicFormulaParams.for_cornering_stiffness(
        ...     1e5, 5e3, C=1.3, D_mu=1.0, E=0.0, pneumatic_trail_m=0.03,
        ...     relaxation_length_m=0.5)
        >>> round(cornering_stiffness(5e3, p))
        100000
        """
        if not (math.isfinite(cornering_stiffness_N_rad) and cornering_stiffness_N_rad > 0.0):
            raise ValueError(
                "cornering_stiffness_N_rad must be a finite value > 0 N/rad, "
                f"got {cornering_stiffness_N_rad!r}"
            )
        if not (math.isfinite(Fz_N) and Fz_N > 0.0):
            raise ValueError(f"Fz_N must be a finite value > 0 N, got {Fz_N!r}")
        B = cornering_stiffness_N_rad / (C * D_mu * Fz_N)
        if trail_slip_rad is None:
            trail_slip_rad = math.atan(3.0 * D_mu * Fz_N / cornering_stiffness_N_rad)
        return cls(
            B=B,
            C=C,
            D_mu=D_mu,
            E=E,
            pneumatic_trail_m=pneumatic_trail_m,
            trail_slip_rad=trail_slip_rad,
            relaxation_length_m=relaxation_length_m,
        )


def lateral_force(alpha: float, Fz: float, p: MagicFormulaParams) -> float:
    """Side force F_y = μ F_z sin(C atan(Bα − E(Bα − atan Bα))) (N).

    Parameters
    ----------
    alpha : float
        (Relaxed) slip angle α (rad); positive gives a positive (leftward) force.
    Fz : float
        Vertical load (N), ≥ 0.
    p : MagicFormulaParams
        Tyre (or axle) parameters.

    Notes
    -----
    Odd in α; saturates at ±μ F_z. ≈ 0.15 µs per call (CPython 3.11).

    Examples
    --------
    >>> p = MagicFormulaParams(10.0, 1.3, 1.0, 0.0, 0.03, 0.2, 0.5)
    >>> lateral_force(0.0, 4000.0, p)
    0.0
    >>> lateral_force(-0.05, 4000.0, p) == -lateral_force(0.05, 4000.0, p)
    True
    """
    x = p.B * alpha
    return p.D_mu * Fz * math.sin(p.C * math.atan(x - p.E * (x - math.atan(x))))


def pneumatic_trail(alpha: float, p: MagicFormulaParams) -> float:
    """Pneumatic trail t_p(α) = t_p0 (1 + cos(π α/α_t))/2, 0 beyond α_t (m).

    Even in α and C¹ (zero slope at 0 and at α_t).
    """
    if abs(alpha) >= p.trail_slip_rad:
        return 0.0
    return 0.5 * p.pneumatic_trail_m * (1.0 + math.cos(math.pi * alpha / p.trail_slip_rad))


def aligning_torque(alpha: float, Fz: float, p: MagicFormulaParams) -> float:
    """Self-aligning torque M_z = −t_p(α) F_y(α) about the upward axis (N·m).

    Odd in α; negative for positive α (it turns the wheel towards its
    velocity vector). Pacejka 2012 §1.2/§3.2: the side force acts the
    pneumatic trail behind the contact centre. ≈ 0.3 µs per call.
    """
    return -pneumatic_trail(alpha, p) * lateral_force(alpha, Fz, p)


def cornering_stiffness(Fz: float, p: MagicFormulaParams) -> float:
    """Cornering stiffness C_α = dF_y/dα at α = 0: B C μ F_z (N/rad)."""
    return p.B * p.C * p.D_mu * Fz


def kinematic_slip_angle(v_long: float, v_lat: float) -> float:
    """Kinematic slip angle α_k = atan2(−v_lat, |v_long|) of a wheel (rad).

    Parameters
    ----------
    v_long, v_lat : float
        Velocity of the wheel centre along and across the wheel's heading
        (m/s, v_lat positive to the left). At standstill (0, 0) the result is 0;
        rolling backwards it is still the angle that opposes the lateral sliding.

    Examples
    --------
    >>> round(math.degrees(kinematic_slip_angle(10.0, -1.0)), 3)
    5.711
    """
    return math.atan2(-v_lat, abs(v_long))


def slip_angle_rate(
    alpha_rel: float, v_long: float, v_lat: float, p: MagicFormulaParams
) -> float:
    """dα/dt of the relaxed slip angle: −(v_lat cos α + |v_long| sin α)/σ (rad/s).

    Equal to ``|v_w| sin(α_k − α)/σ`` (α_k: :func:`kinematic_slip_angle`),
    i.e. the first-order lag ``(|v_long|/σ)(α_k − α)`` for small slip, with
    its steady state exactly at α_k. At standstill with no lateral wheel
    motion the rate is zero: the relaxed slip holds. ≈ 0.12 µs per call.
    """
    return -(v_lat * math.cos(alpha_rel) + abs(v_long) * math.sin(alpha_rel)) / (
        p.relaxation_length_m
    )

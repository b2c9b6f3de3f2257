"""The e-bus's steered axle: its parameters and the turning resistance at standstill.

Paper 001, eqs 5-6: the maximum turning moment of a tyre on its contact patch, the
blend of the linear and the plateau range of the resistance over the tyre's twist,
the twist rate with its stick/slide band, and the end stop at the wheel lock. The
plant (:mod:`steer_sil.plant.ebus`) puts them into its right-hand side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "SteeringAxleParams",
    "check_finite_positive",
    "lock_torque",
    "max_turning_moment_Nm",
    "resistance_moment",
    "rolling_shoulder_m",
    "stabilization_arm_m",
    "turning_resistance_Nm",
    "twist_rate",
    "twist_rate_banded",
]


def check_finite_positive(cls: str, name: str, value: float, *, zero_ok: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0.0 if zero_ok else value > 0.0)
    if not ok:
        bound = ">= 0" if zero_ok else "> 0"
        raise ValueError(f"{cls}.{name} must be a finite value {bound}, got {value!r}")

@dataclass(frozen=True, slots=True)
class SteeringAxleParams:
    """Steered axle, tyre contact patch and turning-resistance law (SI units, angles in deg).

    Parameters
    ----------
    wheel_load_N : float
        Vertical load G_k on one steered wheel (N).
    phi : float
        Tyre–road adhesion coefficient φ (–).
    a_m, b_m : float
        Sides of the equivalent contact rectangle: a along the stabilisation
        arm y (longitudinal), b along the rolling shoulder l0 (lateral) (m).
    l_c_m : float
        Trunnion length l_c (m).
    r_k_m : float
        Wheel radius r_k (m).
    alpha_sh_deg, gamma_sh0_deg, beta_sh_deg : float
        Kingpin inclination α_sh, camber γ_sh0, caster β_sh (deg).
    theta_A_deg, theta_B_deg : float
        End of the linear range θ_A and start of the plateau θ_B (deg).
    c_omega_Nm_rad : float
        Torsional stiffness c_ω of the tyre in the linear range (N·m/rad).
    slide_band_deg : float
        Width of the stick/slide transition of the twist (deg).
    lock_deg : float
        Wheel angle of the end stop (deg).
    k_lock_Nm_rad, d_lock_Nms : float
        Stiffness and damping of the end stop at the wheel (N·m/rad, N·m·s/rad).
    n_resisting_wheels : int
        Wheels whose turning resistance loads the drive (1: the paper; 2: axle).
    """

    wheel_load_N: float
    phi: float
    a_m: float
    b_m: float
    l_c_m: float
    r_k_m: float
    alpha_sh_deg: float
    gamma_sh0_deg: float
    beta_sh_deg: float
    theta_A_deg: float
    theta_B_deg: float
    c_omega_Nm_rad: float
    slide_band_deg: float = 0.1
    lock_deg: float = 46.0
    k_lock_Nm_rad: float = 1.0e6
    d_lock_Nms: float = 1.0e4
    n_resisting_wheels: int = 1

    def __post_init__(self) -> None:
        for name in ("wheel_load_N", "phi", "a_m", "b_m", "l_c_m", "r_k_m", "theta_A_deg",
                     "c_omega_Nm_rad", "slide_band_deg", "lock_deg", "k_lock_Nm_rad"):
            check_finite_positive("SteeringAxleParams", name, getattr(self, name))
        for name in ("alpha_sh_deg", "gamma_sh0_deg", "beta_sh_deg", "d_lock_Nms"):
            check_finite_positive("SteeringAxleParams", name, getattr(self, name), zero_ok=True)
        if not self.theta_B_deg > self.theta_A_deg:
            raise ValueError(
                f"SteeringAxleParams.theta_B_deg must be > theta_A_deg = {self.theta_A_deg!r}, "
                f"got {self.theta_B_deg!r}"
            )
        if self.n_resisting_wheels not in (1, 2):
            raise ValueError(
                "SteeringAxleParams.n_resisting_wheels must be 1 or 2, "
                f"got {self.n_resisting_wheels!r}"
            )
        lin = self.c_omega_Nm_rad * math.radians(self.theta_A_deg)
        if not lin < self.M_max_Nm:
            raise ValueError(
                "SteeringAxleParams.c_omega_Nm_rad must give c_ω·θ_A < M_φmax = "
                f"{self.M_max_Nm:.1f} N·m, got {self.c_omega_Nm_rad!r} (c_ω·θ_A = {lin:.1f} N·m)"
            )

    @property
    def l0_m(self) -> float:
        """Rolling shoulder l0, eq. 8 (m)."""
        return rolling_shoulder_m(self.l_c_m, self.r_k_m, self.alpha_sh_deg, self.gamma_sh0_deg)

    @property
    def y_m(self) -> float:
        """Stabilisation arm y, eq. 9 (m)."""
        return stabilization_arm_m(self.r_k_m, self.beta_sh_deg)

    @property
    def M_max_Nm(self) -> float:
        """Plateau M_φmax of one wheel, eq. 7 without the duplicated term (N·m)."""
        return max_turning_moment_Nm(
            self.wheel_load_N, self.phi, self.a_m, self.b_m, self.l0_m, self.y_m
        )


# -- subsystem functions -------------------------------------------------------------------


def rolling_shoulder_m(
    l_c_m: float, r_k_m: float, alpha_sh_deg: float, gamma_sh0_deg: float
) -> float:
    """Rolling shoulder l0 = l_c − r_k tan(α_sh + γ_sh0), eq. 8 (m).

    >>> round(rolling_shoulder_m(0.3, 0.478, 4.0, 1.0), 4)
    0.2582
    """
    return l_c_m - r_k_m * math.tan(math.radians(alpha_sh_deg + gamma_sh0_deg))


def stabilization_arm_m(r_k_m: float, beta_sh_deg: float) -> float:
    """Stabilisation arm y = r_k tan β_sh, eq. 9 (m).

    >>> round(stabilization_arm_m(0.478, 2.5), 4)
    0.0209
    """
    return r_k_m * math.tan(math.radians(beta_sh_deg))


def max_turning_moment_Nm(G_N: float, phi: float, a_m: float, b_m: float, l0_m: float,
                          y_m: float) -> float:
    """Plateau of the turning resistance of one wheel, eq. 7 (four terms) (N·m).

    Parameters
    ----------
    G_N : float
        Wheel load (N).
    phi : float
        Adhesion coefficient (–).
    a_m, b_m : float
        Contact rectangle along y and along l0 (m).
    l0_m, y_m : float
        Rolling shoulder and stabilisation arm (m).
    """
    s = 0.0
    for sa in (1.0, -1.0):
        A = a_m + sa * 2.0 * y_m
        for sb in (1.0, -1.0):
            B = b_m + sb * 2.0 * l0_m
            s += A * B * math.sqrt(A * A + B * B)
    return G_N * phi / (16.0 * a_m * b_m) * s


def turning_resistance_Nm(z_rad: float, ax: SteeringAxleParams) -> float:
    """Turning resistance of one wheel at tyre twist ``z_rad``, eq. 6 at the wheel (N·m).

    Odd in z; the plateau M_φmax beyond θ_B.
    """
    return resistance_moment(z_rad, ax.c_omega_Nm_rad, ax.M_max_Nm, math.radians(ax.theta_A_deg),
                       math.radians(ax.theta_B_deg))


def resistance_moment(z: float, c: float, M: float, zA: float, zB: float) -> float:
    az = abs(z)
    if az <= zA:
        m = c * az
    elif az <= zB:
        r = (zB - az) / (zB - zA)
        m = M - (M - c * az) * r * r
    else:
        m = M
    return math.copysign(m, z)


def twist_rate(z_rad: float, wheel_rate_rad_s: float, ax: SteeringAxleParams) -> float:
    """Rate of the tyre twist: follows the wheel while sticking, stops while sliding (rad/s)."""
    return twist_rate_banded(z_rad, wheel_rate_rad_s, math.radians(ax.theta_B_deg),
                       1.0 / math.radians(ax.slide_band_deg))


def twist_rate_banded(z: float, rate: float, zB: float, inv_band: float) -> float:
    if z * rate > 0.0:
        s = (abs(z) - zB) * inv_band + 1.0
        if s >= 1.0:
            return 0.0
        if s > 0.0:
            return rate * (1.0 - s)
    return rate


def lock_torque(theta: float, theta_rate: float, ax: SteeringAxleParams) -> float:
    over = abs(theta) - math.radians(ax.lock_deg)
    if over <= 0.0:
        return 0.0
    return math.copysign(ax.k_lock_Nm_rad * over, theta) + ax.d_lock_Nms * theta_rate



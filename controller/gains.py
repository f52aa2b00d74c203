"""Typed, validated gain records shared by several laws (units and sources on every field).

The limits every law runs under (:class:`CascadeLimits`), the EFESO observer, and the loop records
two laws share (homogeneous loops: fnhntsmc, finite_time; backstepping loops: ibsmc, rbssmc). A
law's own gains record lives in its module under ``controller/laws/``. Every record is a frozen
dataclass; ``__post_init__`` raises ``ValueError`` naming the offending field (``check_*``
helpers). Triples are per axis: (x, y, z) for position, (phi, theta, psi) for attitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

Triple = tuple[float, float, float]


def check_positive(obj: Any, *names: str, allow_zero: bool = False) -> None:
    for name in names:
        val = getattr(obj, name)
        vals = val if isinstance(val, tuple) else (val,)
        for v in vals:
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{type(obj).__name__}.{name}={val!r} must be finite numbers")
            if v < 0.0 or (v == 0.0 and not allow_zero):
                raise ValueError(
                    f"{type(obj).__name__}.{name}={val!r} must be {'>= 0' if allow_zero else '> 0'}"
                )


def check_triples(obj: Any) -> None:
    for f in fields(obj):
        val = getattr(obj, f.name)
        if isinstance(val, tuple) and len(val) != 3:
            raise ValueError(f"{type(obj).__name__}.{f.name}={val!r} must have 3 entries")


def check_open(obj: Any, name: str, lo: float, hi: float) -> None:
    v = getattr(obj, name)
    if not (isinstance(v, (int, float)) and lo < v < hi):
        raise ValueError(f"{type(obj).__name__}.{name}={v!r} must lie in ({lo}, {hi})")


# ----------------------------------------------------------------------------- limits
#: Choices of the RATES_THRUST attitude -> rate outer loop (``CascadeLimits.rate_outer_loop``).
RATE_OUTER_LOOPS = ("proportional", "reaching_law")


@dataclass(frozen=True, slots=True)
class CascadeLimits:
    """Actuator/set-point limits and the RATES_THRUST outer loop, shared by every law (fairness).

    The defaults are engineering choices for the seed's 1.8 kg, 0.225 m-arm quadrotor
    (Table 1), with PX4 defaults where PX4 has a parameter for the same thing.
    """

    #: Max total thrust / weight [-] (engineering choice for a 450-class quadrotor).
    thrust_to_weight: float = 2.0
    #: Min thrust as a fraction of max thrust [-] (PX4 ``MPC_THR_MIN`` = 0.12).
    min_thrust_fraction: float = 0.12
    #: Max tilt of the thrust vector [rad] (PX4 ``MPC_TILTMAX_AIR`` = 45 deg).
    max_tilt_rad: float = math.radians(45.0)
    #: Arm length l [m] (seed Table 1): roll/pitch torque max = l * T_max / 2 (eq. (9)).
    arm_length_m: float = 0.225
    #: Yaw moment per thrust c_d / c_t [m] (engineering choice, 10-inch props): yaw max = c * T_max / 2.
    yaw_moment_coeff_m: float = 0.016
    #: Body-rate set-point limits [rad/s] (PX4 ``MC_ROLLRATE_MAX``/``PITCH``/``YAW`` = 220/220/200 deg/s).
    max_rates_rad_s: Triple = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    #: Time constant of the dirty derivative of position used when velocity is NaN [s] (choice).
    velocity_derivative_tau_s: float = 0.03
    #: Low-pass time constant of the gyro derivative for PID D terms [s] (PX4 ``IMU_DGYRO_CUTOFF`` 30 Hz).
    rate_derivative_tau_s: float = 1.0 / (2.0 * math.pi * 30.0)
    #: Time constant of the filtered derivatives of (phi_d, theta_d) fed forward as
    #: theta_dot_d, theta_ddot_d to the attitude loop [s]; 0 disables (choice, not in the seed;
    #: not used by PID, which follows PX4). See README "cascade".
    setpoint_derivative_tau_s: float = 0.05
    #: Every error is clipped to this magnitude before any power law [m, m/s, rad, rad/s] (no inf).
    error_limit: float = 1e6
    #: RATES_THRUST outer loop: theta_dot_sp = theta_dot_d - k1 sign^alpha(e1) - k2 sign^beta(e1);
    #: the seed's reaching law (68) applied to e1, gains k_1^s / k_2^s of §4 (roll, pitch, yaw).
    rate_k1_s: Triple = (8.0, 8.0, 4.0)
    rate_k2_s: Triple = (8.0, 8.0, 4.0)
    #: Exponents of that outer loop: alpha, beta of §4 [-].
    rate_alpha: float = 1.2
    rate_beta: float = 0.8
    #: Attitude -> rate outer loop of the non-PID laws in RATES_THRUST (design choice, the seed does not
    #: say; controller/README.md "RATES_THRUST outer loop"): ``"proportional"`` (default) is PX4's
    #: AttitudeControl, omega_sp = W(eta)^-1 (psi_dot_d e_3 - K_P e_1) with ``rate_p`` and no roll/pitch
    #: set-point feed-forward; ``"reaching_law"`` is (68) on e_1 with ``rate_k*_s`` and the
    #: feed-forward of ``setpoint_derivative_tau_s`` (limit-cycles at the rate limits on seed §5.2).
    rate_outer_loop: str = "proportional"
    #: Gains K_P of the proportional outer loop [1/s] (PX4 ``MC_ROLL_P``/``MC_PITCH_P``/``MC_YAW_P``
    #: v1.14 defaults 6.5/6.5/2.8, the gains PX4's own rate loop is tuned to follow).
    rate_p: Triple = (6.5, 6.5, 2.8)

    def __post_init__(self) -> None:
        check_triples(self)
        check_positive(self, "thrust_to_weight", "arm_length_m", "yaw_moment_coeff_m", "max_rates_rad_s")
        check_positive(self, "velocity_derivative_tau_s", "rate_derivative_tau_s", "error_limit")
        check_positive(self, "rate_k1_s", "rate_k2_s", "rate_p")
        if self.rate_outer_loop not in RATE_OUTER_LOOPS:
            raise ValueError(
                f"CascadeLimits.rate_outer_loop={self.rate_outer_loop!r} must be one of {RATE_OUTER_LOOPS}"
            )
        check_positive(self, "setpoint_derivative_tau_s", allow_zero=True)
        if self.thrust_to_weight <= 1.0:
            raise ValueError(f"CascadeLimits.thrust_to_weight={self.thrust_to_weight} must exceed 1")
        check_open(self, "min_thrust_fraction", 0.0, 1.0 / self.thrust_to_weight)
        check_open(self, "max_tilt_rad", 0.0, math.radians(80.0))
        if not self.rate_alpha > 1.0:
            raise ValueError(f"CascadeLimits.rate_alpha={self.rate_alpha} must exceed 1")
        check_open(self, "rate_beta", 0.0, 1.0)


# ----------------------------------------------------------------------------- EFESO
@dataclass(frozen=True, slots=True)
class EfesoGains:
    """EFESO (74)-(76) of one loop. Units: d_bar in [m/s^3] (position) or [rad/s^3] (attitude).

    Defaults are the seed's §4 position observer values. The gains of the fractional
    phase are derived from ``d_bar`` (§3.3): rho_1 = 2 d^(1/3), rho_2 = 1.5 d^(2/3),
    rho_3 = 1.1 d. The seed prints "rho_2 = 1.5 rho_3", but its own numbers
    (4.3, 6.96, 11 for d = 10) need 1.5 d^(2/3) = 6.96 (see README, findings).
    """

    #: Lipschitz bound of d^lum (Assumption 2), seed §4: d_xi = 10.
    d_bar: float = 10.0
    #: sigma_bar in (1 - eps3, 1), seed §4 = 0.7; sigma_i = i sigma_bar - (i - 1).
    sigma_bar: float = 0.7
    #: rho_bar in (1, 1 + eps4), seed §4 = 1.2; rho_i = i rho_bar - (i - 1).
    rho_bar: float = 1.2
    #: rho_bar_i^xi gains of the high-power phase, seed §4 = (5, 10, 12); A_ob must be Hurwitz.
    rho_bar_gains: Triple = (5.0, 10.0, 12.0)
    #: Switching time T_u of Lambda(t) [s], seed §4 = 0.1.
    t_u_s: float = 0.1
    #: Time constant tau_bar of the equivalent-control low-pass (76) [s]: "small", choice 0.02 s.
    tau_bar_s: float = 0.02
    #: Explicit-Euler sub-steps per control period (stiff high-gain terms), choice.
    substeps: int = 4
    #: Clip of the output error e_1^ob fed to the power terms [m or rad] (stiffness guard), choice.
    error_limit: float = 5.0
    #: Use the equivalent-control term (75)-(76) in r_3's equation.
    equivalent_control: bool = False
    #: Observer on; off means d_hat = 0 and the measured/differentiated velocity is used.
    enabled: bool = True
    #: Sample-aware output injection (position observer, sample-and-hold GPS / lidar), choice:
    #: between fresh samples the last sample is extrapolated with the observer's own rate r2
    #: instead of being re-injected as if it were new. False (default, chosen on the tuning
    #: scenario) = inject the held measurement every tick. See controller/README.md, findings.
    held_sample_injection: bool = False

    def __post_init__(self) -> None:
        check_triples(self)
        check_positive(self, "d_bar", "rho_bar_gains", "t_u_s", "tau_bar_s", "error_limit")
        check_open(self, "sigma_bar", 2.0 / 3.0, 1.0)  # sigma_3 = 3 sigma_bar - 2 > 0
        check_open(self, "rho_bar", 1.0, 2.0)
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 64):
            raise ValueError(f"EfesoGains.substeps={self.substeps!r} must be an int in [1, 64]")
        a = self.observer_matrix()
        if not np.all(np.linalg.eigvals(a).real < 0.0):
            raise ValueError(f"EfesoGains.rho_bar_gains={self.rho_bar_gains}: A_ob of §3.3 is not Hurwitz")

    @property
    def sigma(self) -> Triple:
        """sigma_i = i sigma_bar - (i - 1), i = 1..3 (§3.3)."""
        s = self.sigma_bar
        return (s, 2 * s - 1, 3 * s - 2)

    @property
    def rho_exponents(self) -> Triple:
        """rho_i = i rho_bar - (i - 1), i = 1..3 (§3.3)."""
        r = self.rho_bar
        return (r, 2 * r - 1, 3 * r - 2)

    @property
    def rho_gains(self) -> Triple:
        """rho_i^xi from d_bar: (2 d^(1/3), 1.5 d^(2/3), 1.1 d) (§3.3, corrected, see README)."""
        d = self.d_bar
        return (2.0 * d ** (1.0 / 3.0), 1.5 * d ** (2.0 / 3.0), 1.1 * d)

    def observer_matrix(self) -> np.ndarray:
        """A_ob^xi of §3.3 built from ``rho_bar_gains``."""
        r1, r2, r3 = self.rho_bar_gains
        return np.array([[-r1, 1.0, 0.0], [-r2, 0.0, 1.0], [-r3, 0.0, 0.0]])


#: Attitude observer: the seed gives no values. Choice: the position observer time-scaled by
#: c = 3 (rho_bar_i -> c^i rho_bar_i, d_bar -> c^3 d_bar), since the attitude loop is ~3x faster.
ATTITUDE_EFESO = EfesoGains(d_bar=270.0, rho_bar_gains=(15.0, 90.0, 324.0), error_limit=1.0)


# ------------------------------------------------------------ homogeneous loops (fnhntsmc, finite_time)
@dataclass(frozen=True, slots=True)
class HomogeneousLoopGains:
    """Gains of one FNHNTSMC loop, eqs. (64)-(68) / (73). Units: k1 [1/s^2 per unit^(g1-1)] etc."""

    k1: Triple  # k_1 of nu (65)
    k2: Triple  # k_2 of nu (65)
    k1_bar: Triple  # kbar_1 of omega (66)
    k2_bar: Triple  # kbar_2 of omega (66)
    k1_s: Triple  # k_1^s of the reaching law (68)
    k2_s: Triple  # k_2^s of the reaching law (68)
    #: Anti-windup clip of int(nu + omega) [m/s or rad/s] (engineering choice, not in the seed).
    integral_limit: float = 20.0

    def __post_init__(self) -> None:
        check_triples(self)
        check_positive(self, "k1", "k2", "k1_s", "k2_s", "integral_limit")
        check_positive(self, "k1_bar", "k2_bar", allow_zero=True)


#: Seed §4 (i): attitude gains.
SEED_ATTITUDE = HomogeneousLoopGains(
    k1=(4.0, 4.0, 3.0),
    k2=(3.0, 3.0, 2.0),
    k1_bar=(4.0, 4.0, 3.0),
    k2_bar=(3.0, 3.0, 2.0),
    k1_s=(8.0, 8.0, 4.0),
    k2_s=(8.0, 8.0, 4.0),
    integral_limit=20.0,
)
#: Seed §4 (ii): position gains. kbar not given: choice kbar = k, as the seed does for attitude.
SEED_POSITION = HomogeneousLoopGains(
    k1=(1.75, 1.75, 3.2),
    k2=(2.28, 2.28, 1.2),
    k1_bar=(1.75, 1.75, 3.2),
    k2_bar=(2.28, 2.28, 1.2),
    k1_s=(1.2, 1.2, 1.2),
    k2_s=(1.2, 1.2, 1.2),
    integral_limit=10.0,
)


# ------------------------------------------------------------ backstepping loops (ibsmc, rbssmc)
@dataclass(frozen=True, slots=True)
class BacksteppingLoopGains:
    """One loop of integral backstepping SMC (ref. [21] style): s = e2 + c1 e1 + lam int e1,
    v = acc_d - c1 e2 - lam e1 - e1 - c2 s - K sign(s). ``lam = 0`` gives RBSSMC."""

    c1: Triple  # [1/s]
    c2: Triple  # [1/s]
    lam: Triple  # [1/s^2] integral gain (0 for RBSSMC)
    k_sw: Triple  # [unit/s^2] switching gain K (robustness to |d| <= K)
    integral_limit: float = 5.0  # [unit s] clip of int e1 (anti-windup), choice

    def __post_init__(self) -> None:
        check_triples(self)
        check_positive(self, "c1", "c2", "integral_limit")
        check_positive(self, "lam", "k_sw", allow_zero=True)

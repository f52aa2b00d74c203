"""Typed, validated gain records of every law (units and sources on every field).

Every record is a frozen dataclass; ``__post_init__`` raises ``ValueError`` naming the
offending field. Triples are per axis: (x, y, z) for position, (phi, theta, psi) for attitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

Triple = tuple[float, float, float]


def _positive(obj: Any, *names: str, allow_zero: bool = False) -> None:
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


def _triples(obj: Any) -> None:
    for f in fields(obj):
        val = getattr(obj, f.name)
        if isinstance(val, tuple) and len(val) != 3:
            raise ValueError(f"{type(obj).__name__}.{f.name}={val!r} must have 3 entries")


def _in(obj: Any, name: str, lo: float, hi: float) -> None:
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
        _triples(self)
        _positive(self, "thrust_to_weight", "arm_length_m", "yaw_moment_coeff_m", "max_rates_rad_s")
        _positive(self, "velocity_derivative_tau_s", "rate_derivative_tau_s", "error_limit")
        _positive(self, "rate_k1_s", "rate_k2_s", "rate_p")
        if self.rate_outer_loop not in RATE_OUTER_LOOPS:
            raise ValueError(
                f"CascadeLimits.rate_outer_loop={self.rate_outer_loop!r} must be one of {RATE_OUTER_LOOPS}"
            )
        _positive(self, "setpoint_derivative_tau_s", allow_zero=True)
        if self.thrust_to_weight <= 1.0:
            raise ValueError(f"CascadeLimits.thrust_to_weight={self.thrust_to_weight} must exceed 1")
        _in(self, "min_thrust_fraction", 0.0, 1.0 / self.thrust_to_weight)
        _in(self, "max_tilt_rad", 0.0, math.radians(80.0))
        if not self.rate_alpha > 1.0:
            raise ValueError(f"CascadeLimits.rate_alpha={self.rate_alpha} must exceed 1")
        _in(self, "rate_beta", 0.0, 1.0)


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
        _triples(self)
        _positive(self, "d_bar", "rho_bar_gains", "t_u_s", "tau_bar_s", "error_limit")
        _in(self, "sigma_bar", 2.0 / 3.0, 1.0)  # sigma_3 = 3 sigma_bar - 2 > 0
        _in(self, "rho_bar", 1.0, 2.0)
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


# ----------------------------------------------------------------------------- FNHNTSMC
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
        _triples(self)
        _positive(self, "k1", "k2", "k1_s", "k2_s", "integral_limit")
        _positive(self, "k1_bar", "k2_bar", allow_zero=True)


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


@dataclass(frozen=True, slots=True)
class FnhntsmcGains:
    """FNHNTSMC + EFESO (seed §3.1-3.3), defaults = seed §4."""

    attitude: HomogeneousLoopGains = SEED_ATTITUDE
    position: HomogeneousLoopGains = SEED_POSITION
    gamma1: float = 0.6  # gamma_1 = gamma / (2 - gamma) (Remark 10 / §2.3), §4
    gamma2: float = 0.75  # gamma_2 = gamma, §4
    gamma1_bar: float = 1.67  # gammabar_1 = gammabar / (2 - gammabar), §4
    gamma2_bar: float = 1.25  # gammabar_2 = gammabar, §4
    alpha: float = 1.2  # reaching law (68), > 1, §4
    beta: float = 0.8  # reaching law (68), in (0, 1), §4
    observer_position: EfesoGains = field(default_factory=EfesoGains)
    observer_attitude: EfesoGains = ATTITUDE_EFESO

    def __post_init__(self) -> None:
        _in(self, "gamma1", 0.0, 1.0)
        _in(self, "gamma2", 0.0, 1.0)
        _in(self, "gamma1_bar", 1.0, 3.0)
        _in(self, "gamma2_bar", 1.0, 2.0)
        _in(self, "alpha", 1.0, 3.0)
        _in(self, "beta", 0.0, 1.0)
        # homogeneity recurrence with gamma_3 = 1: gamma_1 = gamma_2 / (2 - gamma_2)
        if abs(self.gamma1 - self.gamma2 / (2.0 - self.gamma2)) > 0.02 * self.gamma1:
            raise ValueError(
                f"FnhntsmcGains.gamma1={self.gamma1} violates gamma1 = gamma2/(2-gamma2) (Rem. 10)"
            )
        if abs(self.gamma1_bar - self.gamma2_bar / (2.0 - self.gamma2_bar)) > 0.02 * self.gamma1_bar:
            raise ValueError(
                f"FnhntsmcGains.gamma1_bar={self.gamma1_bar} violates gamma1_bar = gamma2_bar/(2-gamma2_bar)"
            )

    @property
    def gamma(self) -> float:
        """gamma = gamma_n = gamma_2 (§2.3)."""
        return self.gamma2

    @property
    def gamma_bar(self) -> float:
        """gammabar = gammabar_n = gammabar_2 (Remark 10)."""
        return self.gamma2_bar


@dataclass(frozen=True, slots=True)
class FiniteTimeGains:
    """The finite-time law (33) ([59]) in the same sliding-mode structure, no omega, no observer.

    Default gains: the seed's FNHNTSMC k1, k2, k^s (so the comparison isolates omega and the observer).
    """

    attitude: HomogeneousLoopGains = SEED_ATTITUDE
    position: HomogeneousLoopGains = SEED_POSITION
    gamma1: float = 0.6
    gamma2: float = 0.75
    alpha: float = 1.2
    beta: float = 0.8

    def __post_init__(self) -> None:
        _in(self, "gamma1", 0.0, 1.0)
        _in(self, "gamma2", 0.0, 1.0)
        _in(self, "alpha", 1.0, 3.0)
        _in(self, "beta", 0.0, 1.0)


# ----------------------------------------------------------------------------- PID (PX4)
@dataclass(frozen=True, slots=True)
class PidGains:
    """PX4 cascaded PID (FCS 1), defaults = PX4 v1.14 parameter defaults (names in comments).

    Source: PX4-Autopilot ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``,
    ``src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp``,
    ``src/lib/rate_control/rate_control.cpp`` and their ``*_params.c``.
    """

    xy_p: float = 0.95  # MPC_XY_P [1/s]
    z_p: float = 1.0  # MPC_Z_P [1/s]
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC [1/s]
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC [1/s^2]
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC [-]
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC [1/s]
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC [1/s^2]
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC [-]
    xy_vel_max: float = 12.0  # MPC_XY_VEL_MAX [m/s]
    z_vel_max_up: float = 3.0  # MPC_Z_VEL_MAX_UP [m/s]
    z_vel_max_dn: float = 1.5  # MPC_Z_VEL_MAX_DN [m/s]
    vel_int_limit: float = 9.81  # PX4 clamps the vertical velocity integral at g [m/s^2]
    vel_deriv_lp_hz: float = 5.0  # MPC_VELD_LP [Hz]: low-pass cutoff of the velocity derivative (D term)
    att_p: Triple = (6.5, 6.5, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P [1/s]
    rate_p: Triple = (0.15, 0.15, 0.2)  # MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P [s/rad, normalized]
    rate_i: Triple = (0.2, 0.2, 0.1)  # MC_*RATE_I [1/rad, normalized]
    rate_d: Triple = (0.003, 0.003, 0.0)  # MC_*RATE_D [s^2/rad, normalized]
    rate_int_limit: Triple = (0.3, 0.3, 0.3)  # MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM [normalized]

    def __post_init__(self) -> None:
        _triples(self)
        _positive(self, "xy_p", "z_p", "xy_vel_p", "z_vel_p", "xy_vel_max", "z_vel_max_up", "z_vel_max_dn")
        _positive(self, "vel_int_limit", "vel_deriv_lp_hz", "att_p", "rate_p", "rate_int_limit")
        _positive(self, "xy_vel_i", "xy_vel_d", "z_vel_i", "z_vel_d", "rate_i", "rate_d", allow_zero=True)


# ----------------------------------------------------------------------------- IBSMC / RBSSMC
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
        _triples(self)
        _positive(self, "c1", "c2", "integral_limit")
        _positive(self, "lam", "k_sw", allow_zero=True)


@dataclass(frozen=True, slots=True)
class IbsmcGains:
    """FCS 2 (ref. [21]): IBSMC on position and attitude. Base values, then tuned (tuning.py)."""

    position: BacksteppingLoopGains = BacksteppingLoopGains(
        c1=(1.5, 1.5, 1.5), c2=(1.5, 1.5, 1.5), lam=(0.5, 0.5, 0.5), k_sw=(0.5, 0.5, 0.5)
    )
    attitude: BacksteppingLoopGains = BacksteppingLoopGains(
        c1=(6.0, 6.0, 4.0), c2=(6.0, 6.0, 4.0), lam=(2.0, 2.0, 1.0), k_sw=(3.0, 3.0, 1.0)
    )


@dataclass(frozen=True, slots=True)
class RbssmcGains:
    """Robust backstepping SMC (ref. [21]), attitude comparisons of §5.1.3 (no integral)."""

    position: BacksteppingLoopGains = BacksteppingLoopGains(
        c1=(1.5, 1.5, 1.5), c2=(1.5, 1.5, 1.5), lam=(0.0, 0.0, 0.0), k_sw=(0.5, 0.5, 0.5)
    )
    attitude: BacksteppingLoopGains = BacksteppingLoopGains(
        c1=(6.0, 6.0, 4.0), c2=(6.0, 6.0, 4.0), lam=(0.0, 0.0, 0.0), k_sw=(3.0, 3.0, 1.0)
    )


# ----------------------------------------------------------------------------- CNTSMC + CTC
@dataclass(frozen=True, slots=True)
class CntsmcLoopGains:
    """CNTSMC ([59] as summarised by the seed): s = e2 + int(k1 sign^g1 e1 + k2 sign^g2 e2),
    v = u_n - (eta + T |u_n|) sign(s), u_n = -k1 sign^g1 e1 - k2 sign^g2 e2 + acc_d."""

    k1: Triple
    k2: Triple
    eta: Triple  # [unit/s^2]
    t_gain: Triple  # T [-]
    gamma1: float = 0.6
    gamma2: float = 0.75
    integral_limit: float = 10.0

    def __post_init__(self) -> None:
        _triples(self)
        _positive(self, "k1", "k2", "integral_limit")
        _positive(self, "eta", "t_gain", allow_zero=True)
        _in(self, "gamma1", 0.0, 1.0)
        _in(self, "gamma2", 0.0, 1.0)


@dataclass(frozen=True, slots=True)
class CtcLoopGains:
    """Continuous twisting algorithm (ref. [14], Torres-Gonzalez, Fridman, Moreno 2015):
    v = -k1 sign^(1/3)(e1) - k2 sign^(1/2)(e2) + eta, eta' = -k3 sign(e1) - k4 sign(e2),
    k_i = c_i L^(2/3, 1/2, 1, 1) with c = (7, 5, 2.3, 1.1) and L the disturbance-derivative bound."""

    lipschitz: Triple  # L [rad/s^3]
    coeffs: tuple[float, float, float, float] = (7.0, 5.0, 2.3, 1.1)
    eta_limit: float = 100.0  # [rad/s^2] clip of the integral state, choice

    def __post_init__(self) -> None:
        _positive(self, "lipschitz", "coeffs", "eta_limit")
        if len(self.lipschitz) != 3 or len(self.coeffs) != 4:
            raise ValueError("CtcLoopGains.lipschitz needs 3 entries and coeffs 4")

    def k(self, j: int) -> tuple[float, float, float, float]:
        lj = self.lipschitz[j]
        c = self.coeffs
        return (c[0] * lj ** (2 / 3), c[1] * lj**0.5, c[2] * lj, c[3] * lj)


@dataclass(frozen=True, slots=True)
class CntsmcCtcGains:
    """FCS 3: CNTSMC [59] for position + CTC [14] for attitude. Base values, then tuned."""

    position: CntsmcLoopGains = CntsmcLoopGains(
        k1=(1.75, 1.75, 3.2), k2=(2.28, 2.28, 1.2), eta=(0.3, 0.3, 0.3), t_gain=(0.05, 0.05, 0.05)
    )
    attitude: CtcLoopGains = CtcLoopGains(lipschitz=(4.0, 4.0, 2.0))


# ----------------------------------------------------------------------------- RANFTSMC
@dataclass(frozen=True, slots=True)
class RanftsmcLoopGains:
    """Robust adaptive nonsingular fast TSMC (ref. [70] style, NFTSM of Yang & Yang 2011):
    s = e1 + a sign^g(e1) + b sign^(p/q)(e2), 1 < p/q < 2, g > p/q;
    v = acc_d - (1/(b p/q)) sign^(2-p/q)(e2)(1 + a g |e1|^(g-1)) - (k_hat + k0) sign(s),
    k_hat' = mu |s| - leak k_hat (sigma-modification), 0 <= k_hat <= k_max."""

    a: Triple  # [unit^(1-g)]
    b: Triple  # [unit s^(p/q) / unit^(p/q)]
    gamma: float = 2.0
    p_over_q: float = 1.4
    mu: float = 2.0
    leak: float = 0.1
    k_max: float = 20.0
    k0: float = 0.1

    def __post_init__(self) -> None:
        _triples(self)
        _positive(self, "a", "b", "mu", "k_max")
        _positive(self, "leak", "k0", allow_zero=True)
        _in(self, "p_over_q", 1.0, 2.0)
        if not self.gamma > self.p_over_q:
            raise ValueError(f"RanftsmcLoopGains.gamma={self.gamma} must exceed p_over_q={self.p_over_q}")


@dataclass(frozen=True, slots=True)
class RanftsmcGains:
    position: RanftsmcLoopGains = RanftsmcLoopGains(a=(0.5, 0.5, 0.5), b=(0.8, 0.8, 0.8), k_max=5.0)
    attitude: RanftsmcLoopGains = RanftsmcLoopGains(a=(0.2, 0.2, 0.3), b=(0.25, 0.25, 0.35), k_max=30.0)

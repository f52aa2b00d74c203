"""Typed, validated gain records shared by several laws (units and sources on every field).

The limits every law runs under (:class:`CascadeLimits`), the EFESO observer, and the loop records
two laws share (homogeneous loops: fnhntsmc, finite_time; backstepping loops: ibsmc, rbssmc). A
law's own gains record lives in its module under ``controller/laws/``. Every record is a frozen
dataclass whose fields are declared with :func:`specs.param` (unit, range, source, doc);
``__post_init__`` raises ``ValueError`` naming the offending field (:func:`specs.check_ranges`,
plus the cross-field rules of each law). Triples are per axis: (x, y, z) for position,
(phi, theta, psi) for attitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from specs import check_ranges, param
from specs import seed as seed_table1

Triple = tuple[float, float, float]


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

    thrust_to_weight: float = param(
        2.0, doc="max total thrust / weight", min=1.0, open_min=True, source="bench choice (450-class)"
    )
    min_thrust_fraction: float = param(
        0.12,
        doc="min thrust as a fraction of max thrust (below 1 / thrust_to_weight)",
        min=0,
        max=1,
        open_min=True,
        open_max=True,
        source="PX4 MPC_THR_MIN = 0.12",
    )
    max_tilt_deg: float = param(
        45.0,
        doc="max tilt of the thrust vector (the horizontal demand is scaled down to it)",
        unit="deg",
        min=0,
        max=80.0,
        open_min=True,
        source="PX4 MPC_TILTMAX_AIR = 45 deg (the seed's §4 simulations state none: seed-condition "
        "scenarios set 80, a safety bound reported when it binds)",
    )
    arm_length_m: float = param(
        seed_table1.ARM_LENGTH_M,
        doc="arm length l: roll/pitch torque max = l T_max / 2 (eq. (9))",
        unit="m",
        min=0,
        open_min=True,
        source="seed Table 1",
    )
    yaw_moment_coeff_m: float = param(
        0.016,
        doc="yaw moment per thrust c_d / c_t: yaw torque max = c T_max / 2",
        unit="m",
        min=0,
        open_min=True,
        source="bench choice (10-inch props)",
    )
    max_rates_deg_s: Triple = param(
        (220.0, 220.0, 200.0),
        doc="body-rate set-point limits",
        unit="deg/s",
        min=0,
        open_min=True,
        source="PX4 MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MC_YAWRATE_MAX = 220/220/200 deg/s",
    )
    velocity_derivative_tau_s: float = param(
        0.03,
        doc="time constant of the dirty derivative of position used when velocity is NaN",
        unit="s",
        min=0,
        open_min=True,
        source="bench choice",
    )
    rate_derivative_tau_s: float = param(
        1.0 / (2.0 * math.pi * 30.0),
        doc="low-pass time constant of the gyro derivative of the PID D terms",
        unit="s",
        min=0,
        open_min=True,
        source="PX4 IMU_DGYRO_CUTOFF = 30 Hz",
    )
    setpoint_derivative_tau_s: float = param(
        0.05,
        doc="filtered derivatives of (phi_d, theta_d) fed forward to the attitude loop (0: off; not PID)",
        unit="s",
        min=0,
        source="bench choice, not in the seed (controller/README.md, cascade)",
    )
    error_limit: float = param(
        1e6,
        doc="every error is clipped to this magnitude before any power law (no inf)",
        min=0,
        open_min=True,
        source="bench choice",
    )
    rate_k1_s: Triple = param(
        (8.0, 8.0, 4.0),
        doc="reaching-law RATES_THRUST outer loop: k_1 of theta_dot_sp = theta_dot_d - k1 sign^alpha(e1) "
        "- k2 sign^beta(e1)",
        unit="1/s",
        min=0,
        open_min=True,
        source="seed §4 k_1^s",
    )
    rate_k2_s: Triple = param(
        (8.0, 8.0, 4.0),
        doc="k_2 of that outer loop",
        unit="1/s",
        min=0,
        open_min=True,
        source="seed §4 k_2^s",
    )
    rate_alpha: float = param(1.2, doc="alpha of that outer loop", min=1, open_min=True, source="seed §4")
    rate_beta: float = param(
        0.8, doc="beta of that outer loop", min=0, max=1, open_min=True, open_max=True, source="seed §4"
    )
    rate_outer_loop: str = param(
        "proportional",
        doc="attitude -> rate outer loop of the non-PID laws in RATES_THRUST: 'proportional' (PX4's "
        "AttitudeControl, K_P = rate_p, no roll/pitch feed-forward) or 'reaching_law' ((68) on e_1, "
        "limit-cycles at the rate limits on seed §5.2)",
        source="bench choice; the seed does not say (controller/README.md)",
    )
    rate_p: Triple = param(
        (6.5, 6.5, 2.8),
        doc="K_P of the proportional outer loop",
        unit="1/s",
        min=0,
        open_min=True,
        source="PX4 MC_ROLL_P / MC_PITCH_P / MC_YAW_P v1.14 = 6.5/6.5/2.8",
    )

    def __post_init__(self) -> None:
        check_triples(self)
        check_ranges(self)
        if self.rate_outer_loop not in RATE_OUTER_LOOPS:
            raise ValueError(
                f"CascadeLimits.rate_outer_loop={self.rate_outer_loop!r} must be one of {RATE_OUTER_LOOPS}"
            )
        check_open(self, "min_thrust_fraction", 0.0, 1.0 / self.thrust_to_weight)

    @property
    def max_tilt_rad(self) -> float:
        """:attr:`max_tilt_deg` in radians (what the kernel uses)."""
        return math.radians(self.max_tilt_deg)

    @property
    def max_rates_rad_s(self) -> tuple[float, float, float]:
        """:attr:`max_rates_deg_s` in radians per second (what the kernel uses)."""
        r, p, y = self.max_rates_deg_s
        return (math.radians(r), math.radians(p), math.radians(y))


# ----------------------------------------------------------------------------- EFESO
@dataclass(frozen=True, slots=True)
class EfesoGains:
    """EFESO (74)-(76) of one loop. Units: d_bar in [m/s^3] (position) or [rad/s^3] (attitude).

    Defaults are the seed's §4 position observer values. The gains of the fractional
    phase are derived from ``d_bar`` (§3.3): rho_1 = 2 d^(1/3), rho_2 = 1.5 d^(2/3),
    rho_3 = 1.1 d. The seed prints "rho_2 = 1.5 rho_3", but its own numbers
    (4.3, 6.96, 11 for d = 10) need 1.5 d^(2/3) = 6.96 (see README, findings).
    """

    d_bar: float = param(
        10.0, doc="Lipschitz bound of d^lum (Assumption 2)", min=0, open_min=True, source="seed §4: d_xi = 10"
    )
    sigma_bar: float = param(
        0.7,
        doc="sigma_bar in (1 - eps3, 1); sigma_i = i sigma_bar - (i - 1), sigma_3 > 0",
        min=2.0 / 3.0,
        max=1.0,
        open_min=True,
        open_max=True,
        source="seed §4",
    )
    rho_bar: float = param(
        1.2,
        doc="rho_bar in (1, 1 + eps4); rho_i = i rho_bar - (i - 1)",
        min=1.0,
        max=2.0,
        open_min=True,
        open_max=True,
        source="seed §4",
    )
    rho_bar_gains: Triple = param(
        (5.0, 10.0, 12.0),
        doc="rho_bar_i^xi of the high-power phase (A_ob must be Hurwitz)",
        min=0,
        open_min=True,
        source="seed §4",
    )
    t_u_s: float = param(
        0.1, doc="switching time T_u of Lambda(t)", unit="s", min=0, open_min=True, source="seed §4"
    )
    tau_bar_s: float = param(
        0.02,
        doc="time constant tau_bar of the equivalent-control low-pass (76) ('small')",
        unit="s",
        min=0,
        open_min=True,
        source="bench choice",
    )
    substeps: int = param(
        4,
        doc="explicit-Euler sub-steps per control period (stiff high-gain terms)",
        min=1,
        max=64,
        source="bench choice",
    )
    error_limit: float = param(
        5.0,
        doc="clip of the output error e_1^ob fed to the power terms [m or rad] (stiffness guard)",
        min=0,
        open_min=True,
        source="bench choice",
    )
    equivalent_control: bool = param(False, doc="use the equivalent-control term (75)-(76) in r_3's equation")
    enabled: bool = param(True, doc="observer on; off: d_hat = 0 and the measured/differentiated velocity")
    held_sample_injection: bool = param(
        False,
        doc="sample-aware output injection (held GPS / lidar): extrapolate the last sample with r2 "
        "between fresh samples instead of re-injecting it",
        source="bench choice: off, chosen on the tuning scenario (controller/README.md, findings)",
    )

    def __post_init__(self) -> None:
        check_triples(self)
        if not isinstance(self.substeps, int):
            raise ValueError(f"EfesoGains.substeps={self.substeps!r} must be an int in [1, 64]")
        check_ranges(self)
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
    """Gains of one FNHNTSMC loop, eqs. (64)-(68) / (73), per axis. Units: k1 [1/s^2 per unit^(g1-1)] etc."""

    k1: Triple = param(doc="k_1 of nu (65)", min=0, open_min=True, source="seed §4")
    k2: Triple = param(doc="k_2 of nu (65)", min=0, open_min=True, source="seed §4")
    k1_bar: Triple = param(doc="kbar_1 of omega (66)", min=0, source="seed §4 (attitude); position: kbar = k")
    k2_bar: Triple = param(doc="kbar_2 of omega (66)", min=0, source="seed §4 (attitude); position: kbar = k")
    k1_s: Triple = param(doc="k_1^s of the reaching law (68)", min=0, open_min=True, source="seed §4")
    k2_s: Triple = param(doc="k_2^s of the reaching law (68)", min=0, open_min=True, source="seed §4")
    integral_limit: float = param(
        20.0,
        doc="anti-windup clip of int(nu + omega) [m/s or rad/s]",
        min=0,
        open_min=True,
        source="bench choice, not in the seed",
    )

    def __post_init__(self) -> None:
        check_triples(self)
        check_ranges(self)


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

    c1: Triple = param(doc="c_1", unit="1/s", min=0, open_min=True, source="ref. [21]; tuned")
    c2: Triple = param(doc="c_2", unit="1/s", min=0, open_min=True, source="ref. [21]; tuned")
    lam: Triple = param(doc="integral gain (0 for RBSSMC)", unit="1/s^2", min=0, source="ref. [21]; tuned")
    k_sw: Triple = param(
        doc="switching gain K (robust to |d| <= K)", unit="unit/s^2", min=0, source="ref. [21]; tuned"
    )
    integral_limit: float = param(
        5.0, doc="clip of int e1 (anti-windup) [unit s]", min=0, open_min=True, source="bench choice"
    )

    def __post_init__(self) -> None:
        check_triples(self)
        check_ranges(self)

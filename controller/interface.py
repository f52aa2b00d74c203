"""The one interface every control law on the bench implements.

All arrays are batched: the leading axis is the vehicle index ``N`` (``N = 1`` for a
single flight), so a Monte-Carlo campaign steps N controllers with the same code.

Frames (see ``docs/frames.md``): world NED (x north, y east, z down), body FRD,
Euler angles ZYX (roll phi, pitch theta, yaw psi) in rad. Altitude is ``-z``.

A controller never reads the clock: ``t_s`` and the control period come in as arguments.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from specs import seed as seed_table1
from specs.px4 import MPC_THR_HOVER

FloatArray = NDArray[np.float64]


class Capability(enum.Enum):
    """What a target accepts, and so which loops the controller closes."""

    #: Thrust [N] + body torques [N m]: full position -> attitude cascade (sim plant).
    TORQUE_THRUST = "torque_thrust"
    #: Attitude loop only, torques [N m] out, thrust held (3-DoF gimbal rig).
    ATTITUDE_ONLY = "attitude_only"
    #: Body-rate set-points [rad/s] + normalized thrust [0, 1]; the autopilot closes the
    #: rate loop (PX4 offboard via MAVSDK).
    RATES_THRUST = "rates_thrust"


@dataclass(frozen=True, slots=True)
class NominalModel:
    """What the controller believes about the vehicle (seed Table 1). Never the truth."""

    mass_kg: float = seed_table1.MASS_KG
    inertia_kg_m2: tuple[float, float, float] = seed_table1.INERTIA_KG_M2
    gravity_m_s2: float = seed_table1.GRAVITY_M_S2
    #: Thrust at which the vehicle hovers, as a fraction of max thrust (RATES_THRUST only).
    hover_thrust_normalized: float = MPC_THR_HOVER

    def __post_init__(self) -> None:
        if not (0.05 <= self.mass_kg <= 100.0):
            raise ValueError(f"mass_kg={self.mass_kg} outside [0.05, 100] kg")
        if any(not (1e-5 <= j <= 10.0) for j in self.inertia_kg_m2):
            raise ValueError(f"inertia_kg_m2={self.inertia_kg_m2} outside [1e-5, 10] kg m^2")
        if not (0.05 <= self.hover_thrust_normalized <= 0.95):
            raise ValueError("hover_thrust_normalized outside [0.05, 0.95]")


@dataclass(slots=True)
class Measurement:
    """What the sensors (or the estimator) hand the controller at one control tick.

    ``velocity_ned_m_s`` is NaN where not measured (FNHNTSMC reconstructs it with EFESO;
    laws that need it use their own differentiator/observer). ``position_ned_m`` is NaN
    on the attitude-only rig.
    """

    position_ned_m: FloatArray  # (N, 3) [m]
    velocity_ned_m_s: FloatArray  # (N, 3) [m/s], NaN = not measured
    euler_rad: FloatArray  # (N, 3) [rad] roll, pitch, yaw
    body_rates_rad_s: FloatArray  # (N, 3) [rad/s] p, q, r (FRD)


@dataclass(slots=True)
class Reference:
    """Desired motion at one tick. Arrays may be (1, 3) and broadcast over N.

    In TORQUE_THRUST / RATES_THRUST mode only the position triple and yaw (``euler_rad[:, 2]``
    and its derivatives) are used: roll and pitch set-points come from the position loop.
    In ATTITUDE_ONLY mode the whole Euler triple is the set-point.
    """

    position_ned_m: FloatArray  # (., 3) [m]
    velocity_ned_m_s: FloatArray  # (., 3) [m/s]
    acceleration_ned_m_s2: FloatArray  # (., 3) [m/s^2]
    euler_rad: FloatArray  # (., 3) [rad]
    euler_rate_rad_s: FloatArray  # (., 3) [rad/s]
    euler_accel_rad_s2: FloatArray  # (., 3) [rad/s^2]


@dataclass(slots=True)
class Command:
    """Controller output at one tick. Fields a law does not produce are NaN.

    The ``*_est`` / ``sliding_*`` fields are telemetry for dashboards and metrics (NaN when the
    law has no such quantity); they never drive actuators.
    """

    thrust_n: FloatArray  # (N,) u_z [N], along body -z (up)
    torque_nm: FloatArray  # (N, 3) u_phi, u_theta, u_psi [N m] (FRD)
    rates_sp_rad_s: FloatArray  # (N, 3) body-rate set-point [rad/s] (RATES_THRUST)
    thrust_normalized: FloatArray  # (N,) [0, 1] (RATES_THRUST)
    euler_sp_rad: FloatArray  # (N, 3) attitude set-point actually used (from the position loop)
    sliding_attitude: FloatArray = field(default_factory=lambda: np.full((1, 3), np.nan))  # s_theta
    sliding_position: FloatArray = field(default_factory=lambda: np.full((1, 3), np.nan))  # s_xi
    disturbance_est_attitude: FloatArray = field(  # d_hat_theta^lum [rad/s^2]
        default_factory=lambda: np.full((1, 3), np.nan)
    )
    disturbance_est_position: FloatArray = field(  # d_hat_xi^lum [m/s^2]
        default_factory=lambda: np.full((1, 3), np.nan)
    )
    velocity_est_ned_m_s: FloatArray = field(default_factory=lambda: np.full((1, 3), np.nan))


class Controller(Protocol):
    """Every control law. ``name`` is the registry key (``bench controllers``)."""

    name: ClassVar[str]
    description: ClassVar[str]
    #: The capabilities this law can drive.
    supports: ClassVar[frozenset[Capability]]

    def reset(self, t_s: float, measurement: Measurement) -> None:
        """Clear integrators and observers; initialise observers on ``measurement``."""
        ...

    def step(self, t_s: float, dt_s: float, measurement: Measurement, reference: Reference) -> Command:
        """One control tick of period ``dt_s``; returns finite commands for finite inputs."""
        ...

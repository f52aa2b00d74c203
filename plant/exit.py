"""The plant's own exit checks (diverged, crashed, spin, joint limit, completed), per vehicle.

The reasons are the one run-level :class:`bus.exit.ExitReason`."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from bus.exit import ExitReason
from plant.state import POS, QUAT, RATES, STATE_DIM, VEL, euler_from_quat


def check_exit(
    state: ArrayLike,
    *,
    t_s: float | None = None,
    t_end_s: float | None = None,
    ground_z_ned_m: float | None = None,
    position_bound_m: float = 1000.0,
    speed_bound_m_s: float = 100.0,
    max_body_rate_rad_s: float = math.radians(2000.0),
    joint_limits_rad: tuple[float, float] | None = None,
) -> list[ExitReason | None]:
    """Per-vehicle exit reason (``None`` = keep flying), in priority order
    DIVERGED > CRASHED > SPIN_TOO_HIGH > JOINT_LIMIT > COMPLETED.

    Parameters
    ----------
    state : array_like (N, 17)
        True state.
    t_s, t_end_s : float, optional
        Current and final sim time [s]; COMPLETED when ``t_s >= t_end_s``.
    ground_z_ned_m : float, optional
        Ground level (NED z, e.g. 0.0) [m]; only when the scenario enables a ground:
        CRASHED when ``z > ground`` while moving down (``v_z > 0``).
    position_bound_m, speed_bound_m_s : float
        DIVERGED beyond these norms [m], [m/s].
    max_body_rate_rad_s : float
        SPIN_TOO_HIGH when any |p|, |q|, |r| exceeds it [rad/s] (default 2000 deg/s, the
        usual MEMS gyro range).
    joint_limits_rad : (roll, pitch), optional
        Rig stops [rad]: JOINT_LIMIT when |phi| or |theta| reaches one.
    """
    x = np.asarray(state, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != STATE_DIM:
        raise ValueError(f"state must have shape (N, {STATE_DIM}), got {x.shape}")
    out: list[ExitReason | None] = []
    done = t_s is not None and t_end_s is not None and t_s >= t_end_s
    finite = np.all(np.isfinite(x), axis=1)
    for i in range(x.shape[0]):
        xi = x[i]
        if (
            not finite[i]
            or np.linalg.norm(xi[POS]) > position_bound_m
            or np.linalg.norm(xi[VEL]) > speed_bound_m_s
        ):
            out.append(ExitReason.DIVERGED)
        elif ground_z_ned_m is not None and xi[2] > ground_z_ned_m and xi[5] > 0.0:
            out.append(ExitReason.CRASHED)
        elif np.max(np.abs(xi[RATES])) > max_body_rate_rad_s:
            out.append(ExitReason.SPIN_TOO_HIGH)
        elif joint_limits_rad is not None and _at_stop(xi, joint_limits_rad):
            out.append(ExitReason.JOINT_LIMIT)
        elif done:
            out.append(ExitReason.COMPLETED)
        else:
            out.append(None)
    return out


def _at_stop(xi: np.ndarray, limits: tuple[float, float]) -> bool:
    e = euler_from_quat(xi[QUAT])
    return bool(abs(e[0]) >= limits[0] - 1e-9 or abs(e[1]) >= limits[1] - 1e-9)

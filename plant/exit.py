"""The plant's own exit checks (diverged, crashed, spin, tilt, off track, joint limit, completed),
per vehicle, against one :class:`Envelope`.

The reasons are the one run-level :class:`bus.exit.ExitReason`. The jitted per-tick pre-screen
(:mod:`plant.exit_screen`) flags the rows that *may* have to stop; :meth:`Envelope.reasons` is
the exact check, run only on those rows."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bus.exit import ExitReason
from plant.state import POS, QUAT, RATES, STATE_DIM, VEL, euler_from_quat


@dataclass(frozen=True, slots=True)
class Envelope:
    """Where a vehicle may be; leaving it ends the run with a named reason.

    Parameters
    ----------
    ground_z_ned_m : float or None
        Ground level (NED z) [m]: CRASHED when ``z > ground`` while moving down (``v_z > 0``).
        None: free space (the seed's simulations).
    position_bound_m, speed_bound_m_s : float
        DIVERGED beyond these norms [m] (from the origin), [m/s]; also any non-finite state.
    max_body_rate_rad_s : float
        SPIN_TOO_HIGH when any |p|, |q|, |r| exceeds it [rad/s].
    max_tilt_rad : float
        TILT_TOO_HIGH when the angle between body z and the vertical exceeds it [rad]
        (``pi``: off).
    max_error_m : float or None
        OFF_TRACK when farther than this from the reference position [m] (None: not checked,
        e.g. attitude-only runs whose position is not tracked).
    joint_limits_rad : (roll, pitch) or None
        Rig stops [rad]: JOINT_LIMIT when |phi| or |theta| reaches one.
    """

    ground_z_ned_m: float | None = None
    position_bound_m: float = 1000.0
    speed_bound_m_s: float = 100.0
    max_body_rate_rad_s: float = math.radians(2000.0)
    max_tilt_rad: float = math.pi
    max_error_m: float | None = None
    joint_limits_rad: tuple[float, float] | None = None

    def reasons(
        self, state: ArrayLike, ref_position_ned_m: ArrayLike | None = None
    ) -> list[ExitReason | None]:
        """Per-vehicle reason (None = inside), in priority order DIVERGED > CRASHED >
        SPIN_TOO_HIGH > TILT_TOO_HIGH > OFF_TRACK > JOINT_LIMIT."""
        x = np.asarray(state, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != STATE_DIM:
            raise ValueError(f"state must have shape (N, {STATE_DIM}), got {x.shape}")
        finite = np.all(np.isfinite(x), axis=1)
        cos_tilt = tilt_cosine(x)
        ref = None if ref_position_ned_m is None else np.asarray(ref_position_ned_m, dtype=np.float64)
        out: list[ExitReason | None] = []
        for i in range(x.shape[0]):
            xi = x[i]
            if (
                not finite[i]
                or np.linalg.norm(xi[POS]) > self.position_bound_m
                or np.linalg.norm(xi[VEL]) > self.speed_bound_m_s
            ):
                out.append(ExitReason.DIVERGED)
            elif self.ground_z_ned_m is not None and xi[2] > self.ground_z_ned_m and xi[5] > 0.0:
                out.append(ExitReason.CRASHED)
            elif np.max(np.abs(xi[RATES])) > self.max_body_rate_rad_s:
                out.append(ExitReason.SPIN_TOO_HIGH)
            elif cos_tilt[i] < math.cos(self.max_tilt_rad):
                out.append(ExitReason.TILT_TOO_HIGH)
            elif (
                self.max_error_m is not None
                and ref is not None
                and np.linalg.norm(xi[POS] - ref) > self.max_error_m
            ):
                out.append(ExitReason.OFF_TRACK)
            elif self.joint_limits_rad is not None and _at_stop(xi, self.joint_limits_rad):
                out.append(ExitReason.JOINT_LIMIT)
            else:
                out.append(None)
        return out


def tilt_cosine(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N,) cos of the tilt (angle of body z to the vertical) = R_33 = 1 - 2 (q_x^2 + q_y^2)."""
    q = x[:, QUAT]
    n2 = np.sum(q * q, axis=1)
    return np.asarray(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2) / np.where(n2 > 0.0, n2, 1.0))


def check_exit(
    state: ArrayLike,
    *,
    t_s: float | None = None,
    t_end_s: float | None = None,
    envelope: Envelope | None = None,
    ref_position_ned_m: ArrayLike | None = None,
) -> list[ExitReason | None]:
    """Per-vehicle exit reason (``None`` = keep flying): the :class:`Envelope` reasons first, then
    COMPLETED when ``t_s >= t_end_s``. ``envelope`` defaults to ``Envelope()`` (free space)."""
    env = envelope if envelope is not None else Envelope()
    done = t_s is not None and t_end_s is not None and t_s >= t_end_s
    return [
        r if r is not None else (ExitReason.COMPLETED if done else None)
        for r in env.reasons(state, ref_position_ned_m)
    ]


def _at_stop(xi: np.ndarray, limits: tuple[float, float]) -> bool:
    e = euler_from_quat(xi[QUAT])
    return bool(abs(e[0]) >= limits[0] - 1e-9 or abs(e[1]) >= limits[1] - 1e-9)

"""Optional measurement pre-filter (seed §5.2: GPS for x/y, lidar for z, IMU for attitude).

A per-axis linear Kalman filter (constant-velocity or constant-acceleration) on position,
vectorised over N vehicles. Predict every control tick, update an axis only when its source
delivered a fresh sample (GPS x/y and lidar z run at their own rates). The model matrices
are filterpy's (``filterpy.common.Q_discrete_white_noise``) and the equations are those of
``filterpy.kalman.KalmanFilter.predict/update`` (tests check equality), written on stacked
arrays so that N = 1000 vehicles cost one numpy call per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PrefilterNoise:
    """Noise parameters (engineering choices for an M8N GPS and a TF02-Pro lidar, seed §5.2)."""

    #: Measurement standard deviation per axis [m] (GPS x, y ~ 0.5 m; lidar z ~ 0.02 m).
    meas_std_m: tuple[float, float, float] = (0.5, 0.5, 0.02)
    #: Process noise: white acceleration (CV) [m/s^2 / sqrt(Hz)-like variance scale] or jerk (CA).
    process_std: tuple[float, float, float] = (2.0, 2.0, 2.0)

    def __post_init__(self) -> None:
        for name in ("meas_std_m", "process_std"):
            v = getattr(self, name)
            if len(v) != 3 or not all(np.isfinite(x) and x > 0 for x in v):
                raise ValueError(f"PrefilterNoise.{name}={v!r} must be 3 positive finite numbers")


class PositionPrefilter:
    """Kalman pre-filter on position, one filter per (vehicle, axis).

    Parameters
    ----------
    dt_s : float
        Prediction step = control period [s].
    noise : PrefilterNoise
        Measurement and process noise.
    n : int
        Number of vehicles.
    model : {"cv", "ca"}
        Constant velocity (state p, v) or constant acceleration (p, v, a).
    """

    def __init__(
        self, dt_s: float, noise: PrefilterNoise | None = None, n: int = 1, model: str = "cv"
    ) -> None:
        if not (np.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s={dt_s} must be > 0")
        if model not in ("cv", "ca"):
            raise ValueError(f"model={model!r} must be 'cv' or 'ca'")
        self.noise = noise if noise is not None else PrefilterNoise()
        self.n = n
        self.dt_s = float(dt_s)
        self.dim = 2 if model == "cv" else 3
        d = self.dim
        f = np.eye(d)
        f[0, 1] = dt_s
        if d == 3:
            f[1, 2] = dt_s
            f[0, 2] = 0.5 * dt_s * dt_s
        self.F = f
        # filterpy pulls in scipy.stats; only a Kalman pre-filter needs it
        # lazy: ~0.45 s of start-up in every node process that flies without one
        from filterpy.common import Q_discrete_white_noise

        self.Q = np.stack(
            [Q_discrete_white_noise(d, dt=dt_s, var=s**2) for s in self.noise.process_std]
        )  # (3,d,d)
        self.R = np.array([s**2 for s in self.noise.meas_std_m])  # (3,)
        self.x = np.zeros((n, 3, d))
        self.P = np.zeros((n, 3, d, d))
        self._initialised = np.zeros((n, 3), dtype=bool)

    def reset(self, position: FloatArray | None = None) -> None:
        """Forget everything; optionally initialise the position states."""
        self.x[:] = 0.0
        self.P[:] = 0.0
        self._initialised[:] = False
        if position is not None:
            self._init(np.asarray(position, dtype=float), np.isfinite(position))

    def _init(self, z: FloatArray, mask: NDArray[np.bool_]) -> None:
        idx = mask & ~self._initialised
        if not idx.any():
            return
        x0 = np.zeros(self.dim)
        p0 = np.diag([1.0] + [10.0] * (self.dim - 1))
        self.x[idx] = x0
        self.x[idx, 0] = z[idx]
        self.P[idx] = p0
        self.P[idx, 0, 0] = np.broadcast_to(self.R, z.shape)[idx]
        self._initialised |= idx

    def update(
        self,
        position: FloatArray,
        fresh: NDArray[np.bool_],
        accel_ned_m_s2: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Predict one step, then update the axes with a fresh, finite sample.

        Parameters
        ----------
        position : (N, 3) array [m]
            Latest samples (stale or NaN entries are ignored).
        fresh : (N,) or (N, 3) bool
            Which vehicles (or which vehicle axes) got a new sample this tick.
        accel_ned_m_s2 : (N, 3) array [m/s^2] or None
            Known acceleration over the coming step (control input ``B a`` of the predict,
            ``B = [dt^2/2, dt]`` (CV) or ``[dt^2/2, dt, 0]`` (CA)), as an INS fuses the
            accelerometer's specific force (PX4 EKF2). None or non-finite entries = 0 (the
            plain constant-velocity / constant-acceleration model, as before).

        Returns
        -------
        (position (N, 3) [m], velocity (N, 3) [m/s])
            Filtered; NaN for axes never initialised.
        """
        z = np.asarray(position, dtype=float)
        if z.shape != (self.n, 3):
            raise ValueError(f"position has shape {z.shape}, expected ({self.n}, 3)")
        m = np.asarray(fresh, dtype=bool)
        if m.shape == (self.n,):
            m = np.repeat(m[:, None], 3, axis=1)
        if m.shape != (self.n, 3):
            raise ValueError(f"fresh has shape {np.shape(fresh)}, expected ({self.n},) or ({self.n}, 3)")
        m = m & np.isfinite(z)
        # predict (filterpy KalmanFilter.predict: x = F x + B u, P = F P F^T + Q)
        self.x = self.x @ self.F.T
        if accel_ned_m_s2 is not None:
            a = np.asarray(accel_ned_m_s2, dtype=float)
            if a.shape != (self.n, 3):
                raise ValueError(f"accel_ned_m_s2 has shape {a.shape}, expected ({self.n}, 3)")
            a = np.where(np.isfinite(a), a, 0.0)
            self.x[..., 0] += 0.5 * self.dt_s * self.dt_s * a
            self.x[..., 1] += self.dt_s * a
        self.P = self.F @ self.P @ self.F.T + self.Q
        new = m & ~self._initialised
        self._init(z, new)
        m = m & ~new  # a first sample initialises, it does not also update
        # update with H = [1, 0, (0)]: S = P00 + R, K = P[:, 0] / S
        s = self.P[..., 0, 0] + self.R
        k = self.P[..., :, 0] / s[..., None]
        y = np.where(m, z - self.x[..., 0], 0.0)
        self.x = self.x + np.where(m[..., None], k * y[..., None], 0.0)
        # Joseph-free form used by filterpy when no custom H: P = (I - K H) P (I - K H)^T + K R K^T
        i_kh = np.eye(self.dim) - k[..., :, None] * np.eye(self.dim)[0][None, None, None, :]
        krk = (k[..., :, None] * k[..., None, :]) * self.R[None, :, None, None]
        p_new = i_kh @ self.P @ np.swapaxes(i_kh, -1, -2) + krk
        self.P = np.where(m[..., None, None], p_new, self.P)
        out_p = np.where(self._initialised, self.x[..., 0], np.nan)
        out_v = np.where(self._initialised, self.x[..., 1], np.nan)
        return out_p, out_v

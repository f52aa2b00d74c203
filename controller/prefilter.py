"""Optional measurement pre-filter (seed §5.2: GPS for x/y, lidar for z, IMU for attitude).

A per-axis linear Kalman filter (constant-velocity or constant-acceleration) on position,
for N vehicles. Predict every control tick, update an axis only when its source delivered a
fresh sample (GPS x/y and lidar z run at their own rates). The model matrices are filterpy's
(``filterpy.common.Q_discrete_white_noise``) and the equations those of
``filterpy.kalman.KalmanFilter.predict/update`` (tests check agreement to 1e-12), in one jitted
pass over the (vehicle, axis) filters (:func:`prefilter_step`): its small matrix products are
plain loops in a fixed order, so the bits do not depend on the host's BLAS kernel (NumPy's
stacked ``@`` did: 20 pinned cases differed under OpenBLAS's pre-AVX kernel), and the fused tick
loop (``sides/fused.py``) runs the same function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@njit(cache=True)
def commanded_accel(euler, thrust, mass, gravity, out):  # type: ignore[no-untyped-def]
    """(N, 3) acceleration the last command produces on the nominal model, ``g e3 - (u_z / m) R e3``
    (``euler`` (N, 3) measured roll, pitch, yaw; ``thrust`` (N,) the last u_z, non-finite as 0 or
    the largest float, as ``np.nan_to_num``)."""
    big = 1.7976931348623157e308
    for i in range(euler.shape[0]):
        u = thrust[i]
        if math.isnan(u):
            u = 0.0
        elif math.isinf(u):
            u = big if u > 0.0 else -big
        a_over = -u / mass
        cph, sph = math.cos(euler[i, 0]), math.sin(euler[i, 0])
        cth, sth = math.cos(euler[i, 1]), math.sin(euler[i, 1])
        cps, sps = math.cos(euler[i, 2]), math.sin(euler[i, 2])
        out[i, 0] = a_over * (cph * sth * cps + sph * sps)
        out[i, 1] = a_over * (cph * sth * sps - sph * cps)
        out[i, 2] = a_over * (cph * cth) + gravity


@njit(cache=True)
def prefilter_step(x, P, init, F, Q, R, dt, z, fresh, accel, aided, out_p, out_v):  # type: ignore[no-untyped-def]
    """One tick of every (vehicle, axis) filter, in place: predict (``x = F x + B a`` with ``B =
    [dt^2/2, dt, (0)]`` when ``aided``, ``P = F P F^T + Q``), then a first fresh finite sample
    initialises the axis, a later one updates it (``K = P[:, 0] / (P00 + R)``, ``P = (I - K H) P
    (I - K H)^T + K R K^T``). ``x`` (N, 3, d), ``P`` (N, 3, d, d), ``init`` (N, 3) bool; ``z``,
    ``accel`` (N, 3); ``fresh`` (N, 3) bool. Writes the position and velocity estimates (NaN where
    never initialised) into ``out_p``, ``out_v``."""
    d = F.shape[0]
    xt = np.empty(d)
    fp = np.empty((d, d))
    k = np.empty(d)
    ikh = np.empty((d, d))
    t = np.empty((d, d))
    for i in range(x.shape[0]):
        for a in range(3):
            xa = x[i, a]
            pa = P[i, a]
            for r in range(d):
                acc = 0.0
                for c in range(d):
                    acc += xa[c] * F[r, c]
                xt[r] = acc
            if aided:
                u = accel[i, a]
                if not math.isfinite(u):
                    u = 0.0
                xt[0] += 0.5 * dt * dt * u
                xt[1] += dt * u
            for r in range(d):
                xa[r] = xt[r]
            for r in range(d):  # F P
                for c in range(d):
                    acc = 0.0
                    for j in range(d):
                        acc += F[r, j] * pa[j, c]
                    fp[r, c] = acc
            for r in range(d):  # (F P) F^T + Q
                for c in range(d):
                    acc = 0.0
                    for j in range(d):
                        acc += fp[r, j] * F[c, j]
                    pa[r, c] = acc + Q[a, r, c]
            zi = z[i, a]
            m = fresh[i, a] and math.isfinite(zi)
            if m and not init[i, a]:  # a first sample initialises, it does not also update
                for r in range(d):
                    xa[r] = 0.0
                    for c in range(d):
                        pa[r, c] = 0.0
                    pa[r, r] = 10.0
                xa[0] = zi
                pa[0, 0] = R[a]
                init[i, a] = True
            elif m:
                s = pa[0, 0] + R[a]
                for r in range(d):
                    k[r] = pa[r, 0] / s
                y = zi - xa[0]
                for r in range(d):
                    xa[r] = xa[r] + k[r] * y
                for r in range(d):
                    for c in range(d):
                        ikh[r, c] = (1.0 if r == c else 0.0) - (k[r] if c == 0 else 0.0)
                for r in range(d):  # (I - K H) P
                    for c in range(d):
                        acc = 0.0
                        for j in range(d):
                            acc += ikh[r, j] * pa[j, c]
                        t[r, c] = acc
                for r in range(d):  # ... (I - K H)^T + K R K^T
                    for c in range(d):
                        acc = 0.0
                        for j in range(d):
                            acc += t[r, j] * ikh[c, j]
                        pa[r, c] = acc + k[r] * k[c] * R[a]
            if init[i, a]:
                out_p[i, a] = xa[0]
                out_v[i, a] = xa[1]
            else:
                out_p[i, a] = math.nan
                out_v[i, a] = math.nan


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
        self._no_accel = np.zeros((n, 3))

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
        z = np.ascontiguousarray(position, dtype=np.float64)
        if z.shape != (self.n, 3):
            raise ValueError(f"position has shape {z.shape}, expected ({self.n}, 3)")
        m = np.asarray(fresh, dtype=bool)
        if m.shape == (self.n,):
            m = np.repeat(m[:, None], 3, axis=1)
        if m.shape != (self.n, 3):
            raise ValueError(f"fresh has shape {np.shape(fresh)}, expected ({self.n},) or ({self.n}, 3)")
        aided = accel_ned_m_s2 is not None
        if accel_ned_m_s2 is not None:
            a = np.ascontiguousarray(accel_ned_m_s2, dtype=np.float64)
            if a.shape != (self.n, 3):
                raise ValueError(f"accel_ned_m_s2 has shape {a.shape}, expected ({self.n}, 3)")
        else:
            a = self._no_accel
        out_p = np.empty((self.n, 3))
        out_v = np.empty((self.n, 3))
        prefilter_step(
            self.x, self.P, self._initialised, self.F, self.Q, self.R, self.dt_s, z,
            np.ascontiguousarray(m), a, aided, out_p, out_v,
        )  # fmt: skip
        return out_p, out_v

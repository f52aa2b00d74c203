"""Streaming form of the metrics in :mod:`metrics.paper`, for N vehicles at once.

A campaign of 1000 vehicles cannot keep every tick of every vehicle, so the runner feeds
errors and inputs tick by tick into :class:`MetricAccumulator`. Its results equal the batch
functions of :mod:`metrics.paper` on the same samples (``tests/test_bench_metrics.py``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F = NDArray[np.float64]

AXES = ("x", "y", "z", "phi", "theta", "psi")


def tracked_axes(attitude_only: bool) -> tuple[str, ...]:
    """The axes a run is judged on: attitude on attitude-only targets, else position."""
    return AXES[3:] if attitude_only else AXES[:3]


class MetricAccumulator:
    """ISE (trapezoid), RMSE, IADU (total variation) and settling time per vehicle and axis.

    Fed in blocks of ticks (:meth:`add_block`) so that per-tick Python overhead is amortised.

    Parameters
    ----------
    n, m:
        vehicles and error axes (6: x, y, z, phi, theta, psi).
    band_frac, abs_floor:
        settling band ``max(band_frac |e(t0)|, abs_floor)`` as in :func:`metrics.paper.settling_time`.
    """

    def __init__(self, n: int, m: int = 6, *, band_frac: float = 0.02, abs_floor: float = 0.0) -> None:
        self.n, self.m = n, m
        self.band_frac, self.abs_floor = band_frac, abs_floor
        self.count = np.zeros(n)
        self._sum_sq = np.zeros((n, m))
        self._ise = np.zeros((n, m))
        self._iadu = np.zeros((n, m))
        self._prev: tuple[float, F, F] | None = None  # last (t, e, u)
        self._band = np.zeros((n, m))
        self._t0 = 0.0
        self._last_outside_t = np.full((n, m), -np.inf)
        self._outside_last = np.zeros((n, m), dtype=bool)
        self._ticks: list[F] = []

    def add_block(self, t: F, e: F, u: F, active: NDArray[np.bool_]) -> None:
        """Ticks ``t`` (B,), errors ``e`` (B, n, m), inputs ``u`` (B, n, m) (the inputs whose IADU is
        reported), ``active`` (B, n): False once a vehicle has ended (its later ticks are ignored)."""
        if t.shape[0] == 0:
            return
        if self._prev is None:
            self._t0 = float(t[0])
            self._band = np.maximum(self.band_frac * np.abs(e[0]), self.abs_floor)
            tt, ee, uu, aa = t, e, u, active
        else:
            pt, pe, pu = self._prev
            tt = np.concatenate([[pt], t])
            ee = np.concatenate([pe[None], e])
            uu = np.concatenate([pu[None], u])
            aa = np.concatenate([active[:1], active])
        act = active[:, :, None]
        pair = aa[1:, :, None] & aa[:-1, :, None]
        e2 = ee * ee
        dt = np.diff(tt)[:, None, None]
        self._ise += np.sum(np.where(pair, 0.5 * (e2[1:] + e2[:-1]) * dt, 0.0), axis=0)
        self._iadu += np.sum(np.where(pair, np.abs(np.diff(uu, axis=0)), 0.0), axis=0)
        self._sum_sq += np.sum(np.where(act, e * e, 0.0), axis=0)
        self.count += np.sum(active, axis=0)
        outside = (np.abs(e) > self._band) & act  # (B, n, m)
        any_out = outside.any(axis=0)
        last_out = t.shape[0] - 1 - np.argmax(outside[::-1], axis=0)  # (n, m) index of last outside tick
        self._last_outside_t = np.where(any_out, t[last_out], self._last_outside_t)
        # is the vehicle's last active tick of this block outside the band?
        any_active = np.asarray(active.any(axis=0), dtype=bool)
        last_act = t.shape[0] - 1 - np.argmax(active[::-1], axis=0)  # (n,)
        out_at_last = np.asarray(outside)[last_act, np.arange(self.n)]  # (n, m)
        self._outside_last = np.where(any_active[:, None], out_at_last, self._outside_last)
        self._ticks.append(t.copy())
        self._prev = (float(t[-1]), e[-1].copy(), u[-1].copy())

    def results(self) -> dict[str, F]:
        """``{"ise", "rmse", "iadu", "settling_time"}`` each (n, m); NaN settling = not settled."""
        rmse = np.sqrt(self._sum_sq / np.maximum(self.count, 1)[:, None])
        ticks = np.concatenate(self._ticks) if self._ticks else np.asarray([self._t0])
        idx = np.searchsorted(ticks, self._last_outside_t, side="right")
        settle = np.where(np.isneginf(self._last_outside_t), self._t0, ticks[np.clip(idx, 0, len(ticks) - 1)])
        settle = np.where(self._outside_last, np.nan, settle)
        return {"ise": self._ise.copy(), "rmse": rmse, "iadu": self._iadu.copy(), "settling_time": settle}

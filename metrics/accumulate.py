"""Streaming form of the metrics in :mod:`metrics.paper`, for N vehicles at once.

A campaign of 1000 vehicles cannot keep every tick of every vehicle, so the runner feeds
errors and inputs tick by tick into :class:`MetricAccumulator`. Its results equal the batch
functions of :mod:`metrics.paper` on the same samples (``tests/test_bench_metrics.py``).

A block is folded in by one jitted pass (:func:`_fold_block`) that keeps the arithmetic of the
NumPy expressions it replaced, term for term and in the same order (each block's sums run over
its ticks in order, then add to the totals), so every metric is bit-identical to them
(``tests/test_metrics_pinned.py``); it took 11 % of a PID campaign's time as ~15 NumPy passes
over (B, n, 6) temporaries.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

F = NDArray[np.float64]

AXES = ("x", "y", "z", "phi", "theta", "psi")


def warm_up() -> None:
    """Load (or compile) the block kernel now. A real-time run must not pay for it at its first
    block: a rig plant node, whose process runs no other jitted code, stalled 0.3 s at tick 256
    (its first block) and met the rig's 0.2 s watchdog."""
    acc = MetricAccumulator(1)
    z = np.zeros((2, 1, 6))
    acc.add_block(np.array([0.0, 1.0]), z, z, np.ones((2, 1), dtype=bool))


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
        t, e, u = (np.ascontiguousarray(a, dtype=np.float64) for a in (t, e, u))
        active = np.ascontiguousarray(active, dtype=np.bool_)
        if self._prev is None:
            self._t0 = float(t[0])
            self._band = np.maximum(self.band_frac * np.abs(e[0]), self.abs_floor)
            prev = (0.0, e[0], u[0])  # not read: no pair before the first tick
        else:
            prev = self._prev
        _fold_block(
            t, e, u, active, self._prev is not None, *prev, self._band,
            self._ise, self._iadu, self._sum_sq, self.count, self._last_outside_t, self._outside_last,
        )  # fmt: skip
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


@njit(cache=True)
def _fold_block(
    t: F,
    e: F,
    u: F,
    active: NDArray[np.bool_],
    has_prev: bool,
    pt: float,
    pe: F,
    pu: F,
    band: F,
    ise: F,
    iadu: F,
    sum_sq: F,
    count: F,
    last_outside_t: F,
    outside_last: NDArray[np.bool_],
) -> None:
    """Fold ticks ``t`` (B,) with errors ``e`` and inputs ``u`` (B, n, m) and ``active`` (B, n)
    into the totals, in place. The tick pairs are (previous block's last tick, t[0]) when
    ``has_prev`` (active as at t[0]) and (t[b], t[b + 1]); each block's ISE, IADU and squared-error
    sums run over the block's ticks in order and are then added to the totals, as NumPy's
    ``np.sum(..., axis=0)`` followed by ``+=`` did."""
    nb, n, m = e.shape
    s_ise = np.zeros((n, m))
    s_iadu = np.zeros((n, m))
    s_sq = np.zeros((n, m))
    s_count = np.zeros(n)
    for b in range(nb):
        if b > 0 or has_prev:
            if b > 0:
                dt = t[b] - t[b - 1]
                e_prev, u_prev = e[b - 1], u[b - 1]
            else:
                dt = t[0] - pt
                e_prev, u_prev = pe, pu
            for i in range(n):
                if not (active[b, i] and (active[b - 1, i] if b > 0 else active[0, i])):
                    continue
                for j in range(m):
                    a2 = e[b, i, j] * e[b, i, j]
                    p2 = e_prev[i, j] * e_prev[i, j]
                    s_ise[i, j] += 0.5 * (a2 + p2) * dt
                    s_iadu[i, j] += abs(u[b, i, j] - u_prev[i, j])
        for i in range(n):
            if not active[b, i]:
                continue
            s_count[i] += 1.0
            for j in range(m):
                s_sq[i, j] += e[b, i, j] * e[b, i, j]
    for i in range(n):
        count[i] += s_count[i]
        for j in range(m):
            ise[i, j] += s_ise[i, j]
            iadu[i, j] += s_iadu[i, j]
            sum_sq[i, j] += s_sq[i, j]
    for i in range(n):
        last_act = -1
        for b in range(nb - 1, -1, -1):
            if active[b, i]:
                last_act = b
                break
        for j in range(m):
            for b in range(nb - 1, -1, -1):  # the last tick outside the band, if any
                if active[b, i] and abs(e[b, i, j]) > band[i, j]:
                    last_outside_t[i, j] = t[b]
                    break
            if last_act >= 0:  # active in this block: is its last active tick outside the band?
                outside_last[i, j] = abs(e[last_act, i, j]) > band[i, j]

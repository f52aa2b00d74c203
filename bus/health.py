"""Latency statistics for heartbeats (:class:`bus.messages.HealthMsg`).

A node records one latency sample per tick (e.g. state ``t_mono_ns`` -> command sent) into a
:class:`LatencyWindow`; every heartbeat it reads :meth:`LatencyWindow.stats` and the window
keeps rolling. Pure bookkeeping: the caller provides the samples, nothing reads the clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class LatencyStats:
    """Percentiles of the samples in a window [us]; all NaN when the window is empty."""

    p50_us: float
    p99_us: float
    max_us: float
    count: int


class LatencyWindow:
    """A ring buffer of the last ``size`` latency samples [us].

    Parameters
    ----------
    size : int
        Number of samples kept (engineering choice: 1000, i.e. the last second at 1 kHz).

    Examples
    --------
    >>> w = LatencyWindow(4)
    >>> for x in (10.0, 20.0, 30.0, 40.0, 50.0):
    ...     w.add(x)
    >>> w.stats().max_us
    50.0
    """

    __slots__ = ("_buf", "_n", "_i")

    def __init__(self, size: int = 1000) -> None:
        if size < 1:
            raise ValueError(f"size={size} must be >= 1")
        self._buf: NDArray[np.float64] = np.empty(size, dtype=np.float64)
        self._n = 0
        self._i = 0

    def add(self, latency_us: float) -> None:
        """Record one sample [us]; NaN, infinite or negative samples are ignored (clock glitch)."""
        if not (math.isfinite(latency_us) and latency_us >= 0.0):
            return
        self._buf[self._i] = latency_us
        self._i = (self._i + 1) % self._buf.shape[0]
        self._n = min(self._n + 1, self._buf.shape[0])

    def add_ns(self, t_sent_ns: int, t_now_ns: int) -> None:
        """Record ``t_now_ns - t_sent_ns`` (two ``time.monotonic_ns()`` readings of one host)."""
        self.add((t_now_ns - t_sent_ns) / 1e3)

    def stats(self) -> LatencyStats:
        """p50, p99 and max of the samples currently in the window [us]."""
        if self._n == 0:
            return LatencyStats(math.nan, math.nan, math.nan, 0)
        data = self._buf[: self._n]
        p50, p99 = np.percentile(data, [50.0, 99.0])
        return LatencyStats(float(p50), float(p99), float(data.max()), self._n)

    def clear(self) -> None:
        """Empty the window."""
        self._n = 0
        self._i = 0

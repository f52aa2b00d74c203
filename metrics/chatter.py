"""Chattering / limit-cycle measures of a signal that should be at rest (issue #15's chatter study).

A law whose small-signal gain is unbounded at the origin (the ``sign^a``, ``a < 1``, terms of the
homogeneous laws) cannot come to rest behind any lag: it settles into a limit cycle. These
measures describe that cycle on the part of a record after ``t0`` (the transient excluded).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class Chatter:
    """amplitude: half the peak-to-peak swing; rms: of the deviation from the mean; frequency_hz:
    the strongest spectral line (0 when the signal is constant); all in the signal's unit."""

    amplitude: float
    rms: float
    frequency_hz: float


def chatter(t: ArrayLike, x: ArrayLike, t0: float) -> Chatter:
    """The limit cycle of ``x(t)`` after ``t0`` (uniformly sampled ``t``, at least 8 samples after it).

    >>> t = np.arange(0, 10, 0.001)
    >>> c = chatter(t, 0.03 * np.sin(2 * np.pi * 2.5 * t), 2.0)
    >>> round(c.amplitude, 4), round(c.frequency_hz, 2)
    (0.03, 2.5)
    """
    tt = np.asarray(t, dtype=np.float64)
    xx = np.asarray(x, dtype=np.float64)
    keep = tt >= t0
    tt, xx = tt[keep], xx[keep]
    if tt.size < 8 or not np.all(np.isfinite(xx)):
        raise ValueError(f"chatter: need >= 8 finite samples after t0={t0}, got {tt.size}")
    dev = xx - xx.mean()
    dt = float(np.median(np.diff(tt)))
    spec = np.abs(np.fft.rfft(dev * np.hanning(dev.size)))
    freqs = np.fft.rfftfreq(dev.size, dt)
    peak = int(np.argmax(spec[1:]) + 1) if spec.size > 1 and spec[1:].max() > 0.0 else 0
    return Chatter(
        amplitude=float(0.5 * (xx.max() - xx.min())),
        rms=float(np.sqrt(np.mean(dev * dev))),
        frequency_hz=float(freqs[peak]) if peak else 0.0,
    )

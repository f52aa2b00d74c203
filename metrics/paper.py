"""Paper-style performance indices (seed §4.2, §5.1.3). Pure functions of sampled signals.

All take samples on a common time grid ``t`` (seconds, strictly increasing) and work per
column when given 2-D arrays (``(K,)`` or ``(K, m)`` → scalar or ``(m,)``).

The definitions, the seed's and the bench's (issue #19; the evidence is in docs/results.md,
"Metric definitions"):

* **ISE** = ∫ e² dt from the metrics start (``[metrics] start_s``, 0 in every shipped scenario) to
  the end of the run, trapezoid rule on the true state at every control tick, in m² s (x, y, z)
  or rad² s (φ, θ, ψ, the error wrapped). This is the seed's (§4.2): its Table 5 has ISE / RMSE²
  = 80-81 s in 10 of 12 cells, the 80 s run. The seed states no window for Tables 6 and 7; the
  bench integrates over the whole run (20 s, 60 s).
* **RMSE** = √(mean e²) over the same ticks (seed §4.2).
* **IADU** = Σ |Δu| over consecutive control ticks, the discrete ∫ |du/dt| dt of seed §4.2, for
  u_z in N, the torques in N m (rig, Table 6), the body-rate set-points in rad/s (rates + thrust),
  and, a bench choice since the seed defines none, the pitch / roll set-points in rad for x / y.
  The seed states no unit, sample rate or filter; its Table 5 value (1.15) is below the 1.47 N
  its own reference needs, so no seed-comparable IADU can be built from the text, and the bench
  compares IADU between laws only, never with the seed's magnitude. Total variation grows with
  the sample rate once noise reaches u: the bench's numbers are at the control rate (500 Hz,
  100 Hz offboard).
* **Settling (convergence) time** = the first time after which the error stays inside the band
  max(``settling_band`` · |e(0)|, ``settling_abs``) to the end: 2 % with a floor of 0.05 m /
  0.1 m / 0.005 rad in the seed's scenarios, a bench choice (the seed states no band). An error
  outside its band at the end has none (NaN, "not settled").
* **RPD** = |a_ref − a| / a_ref · 100 (seed, after IADU): the seed truncates its printed values.

A run that ends early (``ExitReason`` other than completed) has no comparable value of any of
these: bench/report.py shows its exit and time instead and never ranks it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

F = NDArray[np.float64]


def _as2d(x: ArrayLike) -> tuple[F, bool]:
    a = np.asarray(x, dtype=np.float64)
    return (a[:, None], True) if a.ndim == 1 else (a, False)


def _ret(v: Any, squeeze: bool) -> F | float:
    return float(v[0]) if squeeze else v


def ise(t: ArrayLike, e: ArrayLike) -> F | float:
    r"""Integral of squared error, :math:`\mathrm{ISE}=\int_{t_i}^{t_f} e(\tau)^2\,d\tau` (seed §4.2).

    Trapezoidal rule on the samples.

    >>> round(ise([0.0, 1.0, 2.0], [1.0, 1.0, 1.0]), 6)
    2.0
    """
    tt = np.asarray(t, dtype=np.float64)
    ee, sq = _as2d(e)
    return _ret(np.trapezoid(ee**2, tt, axis=0), sq)


def rmse(e: ArrayLike) -> F | float:
    r"""Root-mean-square error, :math:`\sqrt{\frac1N\sum_i e_i^2}` (seed §4.2).

    >>> rmse([3.0, -3.0])
    3.0
    """
    ee, sq = _as2d(e)
    return _ret(np.sqrt(np.mean(ee**2, axis=0)), sq)


def iadu(u: ArrayLike) -> F | float:
    r"""Integral of the absolute derivative of an input, :math:`\int |\dot u|\,d\tau` (seed §4.2).

    For a sampled (zero-order-held) signal this is its total variation
    :math:`\sum_k |u_{k+1}-u_k|`. That does not depend on the sample period for a smooth
    signal, but grows in proportion to the rate once sensor noise reaches ``u`` (every tick adds
    its own jump): at the bench's 500 Hz with the seed's noise it is not comparable in absolute
    terms with the seed's values, whose log rate and filtering the seed does not state
    (docs/results.md "Metric definitions").

    >>> iadu([0.0, 1.0, 0.0, 2.0])
    4.0
    """
    uu, sq = _as2d(u)
    return _ret(np.sum(np.abs(np.diff(uu, axis=0)), axis=0), sq)


def rpd(reference: float, value: float) -> float:
    r"""Relative percentage difference, :math:`|a_{ref}-a|/a_{ref}\cdot 100` (seed, after IADU).

    >>> round(rpd(5.12, 1.15), 2)
    77.54
    """
    if reference == 0:
        return float("nan")
    return abs(reference - value) / abs(reference) * 100.0


def settling_time(t: ArrayLike, e: ArrayLike, band_frac: float = 0.02, abs_floor: float = 0.0) -> F | float:
    r"""First time after which the error stays inside its band, until the end of the record.

    Band per column: :math:`b=\max(\text{band\_frac}\cdot|e(t_0)|,\ \text{abs\_floor})`.
    Returns ``t0`` if the error never leaves the band, NaN if it is outside at the end.

    >>> settling_time([0, 1, 2, 3], [1.0, 0.5, 0.01, 0.0])
    2.0
    """
    tt = np.asarray(t, dtype=np.float64)
    ee, sq = _as2d(e)
    band = np.maximum(band_frac * np.abs(ee[0]), abs_floor)
    out = np.full(ee.shape[1], np.nan)
    for j in range(ee.shape[1]):
        outside = np.abs(ee[:, j]) > band[j]
        if not outside.any():
            out[j] = tt[0]
        elif not outside[-1]:
            last = int(np.flatnonzero(outside)[-1])
            out[j] = tt[last + 1]
    return _ret(out, sq)


def overshoot_pct(e: ArrayLike) -> F | float:
    r"""Overshoot of an error response, in % of the initial error:
    :math:`100\cdot\max(0, \max_k(-e_k\,\mathrm{sign}(e_0)))/|e_0|`. NaN when ``e_0 = 0``.

    >>> overshoot_pct([2.0, 0.5, -0.2, 0.0])
    10.0
    """
    ee, sq = _as2d(e)
    e0 = ee[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        over = np.maximum(0.0, np.max(-ee * np.sign(e0), axis=0)) / np.abs(e0) * 100.0
    over = np.where(e0 == 0, np.nan, over)
    return _ret(over, sq)


def max_tilt_deg(euler_rad: ArrayLike) -> float:
    r"""Largest tilt of the body z axis from vertical, :math:`\arccos(\cos\phi\cos\theta)`, in degrees.

    >>> round(max_tilt_deg([[0.0, 0.0, 1.0], [0.1, 0.0, 0.0]]), 3)
    5.73
    """
    a = np.asarray(euler_rad, dtype=np.float64).reshape(-1, 3)
    c = np.clip(np.cos(a[:, 0]) * np.cos(a[:, 1]), -1.0, 1.0)
    return float(np.degrees(np.max(np.arccos(c))))


def saturation_time(t: ArrayLike, saturated: ArrayLike) -> float:
    """Time spent with any rotor saturated: sum of the sample periods flagged (ZOH).

    >>> saturation_time([0.0, 0.5, 1.0, 1.5], [False, True, True, False])
    1.0
    """
    tt = np.asarray(t, dtype=np.float64)
    s = np.asarray(saturated, dtype=bool)
    if tt.size < 2:
        return 0.0
    dt = np.diff(tt, append=tt[-1] + (tt[-1] - tt[-2]))
    return float(np.sum(dt[s]))

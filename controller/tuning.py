"""ONE automatic tuning procedure for every law the seed gives no gains for.

Procedure (same for every law, same budget, same scenario, fixed seed):

1. Each law exposes log-scale knobs (its ``tuning_space``; ``controller.registry.space_of``), one
   per group of gains the seed does not give, and maps them to gains (``gains_from_knobs``). The
   baselines have three (:data:`BANDWIDTH_SPACE`): ``pos`` (position-loop bandwidth c: gains of
   order r scale as c^r), ``att`` (the same for the attitude loop) and ``robust`` (multiplier of
   the switching / robustness gains). FNHNTSMC has two (``laws.fnhntsmc.FNHNTSMC_SPACE``),
   because the seed gives everything except the attitude EFESO: ``obs_c`` (time scale of the
   attitude observer's high-power phase, rho_bar_i^theta = (3 obs_c)^i rho_bar_i^xi) and ``obs_d``
   (d_bar^theta = 270 obs_d, which sets the fractional phase: rho_i = (2 d^(1/3), 1.5 d^(2/3),
   1.1 d)); sigma_bar, rho_bar, T_u, the position observer and all controller gains stay the
   seed's. Knob 1.0 = the base gains of each law module.
2. :func:`tune` evaluates the base point, then ``budget // 2`` log-uniform random points in
   the knob ranges ([1/4, 4] for a bandwidth, [1/10, 10] for ``robust``, [1/64, 64] = [1/4, 4]^3
   for ``obs_d``, a third-order gain), then spends the rest on local Gaussian steps (sigma
   shrinking from 0.5 to 0.1 in log space) around the incumbent. Deterministic for a seed.
3. The cost is given by a ``simulate(gains) -> cost`` callable (pure; the caller owns the
   simulator). ``bench tune`` (bench/tune.py) flies the bench's own plant on the tuning scenario
   ``tuning_step`` and writes ``tuned_gains.toml``; the earlier rigid-body cost lives in
   :mod:`controller.tuning_rigid_body`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.gains import BacksteppingLoopGains

TUNED_PATH = Path(__file__).with_name("tuned_gains.toml")
#: Knob ranges (log-uniform) of the baselines: position / attitude bandwidth, robustness gain.
BANDWIDTH_SPACE: dict[str, tuple[float, float]] = {
    "pos": (0.25, 4.0),
    "att": (0.25, 4.0),
    "robust": (0.1, 10.0),
}
BUDGET = 24
SEED = 20240611


def scale3(v: tuple[float, ...], c: float) -> tuple[float, float, float]:
    """A per-axis triple times ``c``."""
    return (v[0] * c, v[1] * c, v[2] * c)


def scale_backstepping(lg: BacksteppingLoopGains, c: float, r: float) -> BacksteppingLoopGains:
    """A backstepping loop at bandwidth multiplier ``c`` (gains of order k scale as c^k) and
    robustness multiplier ``r`` (switching gain)."""
    return dataclasses.replace(
        lg, c1=scale3(lg.c1, c), c2=scale3(lg.c2, c), lam=scale3(lg.lam, c * c), k_sw=scale3(lg.k_sw, r)
    )


@dataclass(frozen=True, slots=True)
class TuningResult:
    knobs: dict[str, float]
    cost: float
    evaluations: int


def tune(
    simulate: Callable[[dict[str, float]], float],
    budget: int = BUDGET,
    seed: int = SEED,
    space: Mapping[str, tuple[float, float]] | None = None,
    base: Mapping[str, float] | None = None,
) -> TuningResult:
    """Minimise ``simulate(knobs)`` with the documented random + local search.

    Parameters
    ----------
    simulate : callable
        Knobs -> cost (lower is better; non-finite counts as +inf).
    budget : int
        Number of evaluations (same for every law).
    seed : int
        RNG seed (``numpy.random.default_rng``).
    space : mapping or None
        Knob -> (low, high) log-uniform range (default :data:`BANDWIDTH_SPACE`).
    base : mapping or None
        The first point evaluated (a plug-in's default gains); default knob 1.0 (the base gains
        of a built-in law) where the range holds it, else the range's geometric middle.

    Examples
    --------
    >>> r = tune(lambda k: (math.log(k["pos"]) - 0.5) ** 2, budget=30, seed=1, space={"pos": (0.1, 10.0)})
    >>> abs(math.log(r.knobs["pos"]) - 0.5) < 0.3
    True
    """
    if budget < 1:
        raise ValueError("budget must be >= 1")
    sp = dict(space if space is not None else BANDWIDTH_SPACE)
    rng = np.random.default_rng(seed)
    lo = {k: math.log(v[0]) for k, v in sp.items()}
    hi = {k: math.log(v[1]) for k, v in sp.items()}

    def ev(logk: dict[str, float]) -> float:
        c = simulate({k: math.exp(v) for k, v in logk.items()})
        return c if math.isfinite(c) else math.inf

    start = {k: math.log(base[k]) if base is not None else 0.0 for k in sp}
    best = {k: start[k] if lo[k] <= start[k] <= hi[k] else 0.5 * (lo[k] + hi[k]) for k in sp}
    best_c = ev(best)
    n_rand = budget // 2
    for i in range(1, budget):
        if i <= n_rand:
            cand = {k: float(rng.uniform(lo[k], hi[k])) for k in sp}
        else:
            frac = (i - n_rand) / max(1, budget - n_rand - 1)
            sig = 0.5 - 0.4 * frac
            cand = {k: float(np.clip(best[k] + rng.normal(0.0, sig), lo[k], hi[k])) for k in sp}
        c = ev(cand)
        if c < best_c:
            best, best_c = cand, c
    return TuningResult({k: math.exp(v) for k, v in best.items()}, best_c, budget)

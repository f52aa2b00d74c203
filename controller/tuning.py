"""ONE automatic tuning procedure for every law the seed gives no gains for.

Procedure (same for every law, same budget, same scenario, fixed seed):

1. Each law exposes log-scale knobs (:func:`space_of`), one per group of gains the seed does not
   give. The baselines have three (:data:`SPACE`): ``pos`` (position-loop bandwidth c: gains of
   order r scale as c^r), ``att`` (the same for the attitude loop) and ``robust`` (multiplier of
   the switching / robustness gains). FNHNTSMC has two (:data:`FNHNTSMC_SPACE`), because the seed
   gives everything except the attitude EFESO: ``obs_c`` (time scale of the attitude observer's
   high-power phase, rho_bar_i^theta = (3 obs_c)^i rho_bar_i^xi) and ``obs_d`` (d_bar^theta =
   270 obs_d, which sets the fractional phase: rho_i = (2 d^(1/3), 1.5 d^(2/3), 1.1 d)); sigma_bar,
   rho_bar, T_u, the position observer and all controller gains stay the seed's. Knob 1.0 = the
   base gains in :mod:`controller.gains`.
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
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller.gains import (
    ATTITUDE_EFESO,
    BacksteppingLoopGains,
    CntsmcCtcGains,
    CntsmcLoopGains,
    CtcLoopGains,
    EfesoGains,
    FnhntsmcGains,
    IbsmcGains,
    RanftsmcGains,
    RanftsmcLoopGains,
    RbssmcGains,
)

TUNED_PATH = Path(__file__).with_name("tuned_gains.toml")
#: Knob ranges (log-uniform) of the procedure.
SPACE: dict[str, tuple[float, float]] = {"pos": (0.25, 4.0), "att": (0.25, 4.0), "robust": (0.1, 10.0)}
#: FNHNTSMC: only the attitude EFESO is not given by the seed (§4 gives the position observer).
FNHNTSMC_SPACE: dict[str, tuple[float, float]] = {"obs_c": (0.25, 4.0), "obs_d": (1.0 / 64.0, 64.0)}
TUNABLE = ("ibsmc", "rbssmc", "cntsmc_ctc", "ranftsmc", "fnhntsmc")
BUDGET = 24
SEED = 20240611


def _t(v: tuple[float, ...], c: float) -> tuple[float, float, float]:
    return (v[0] * c, v[1] * c, v[2] * c)


def _bs(lg: BacksteppingLoopGains, c: float, r: float) -> BacksteppingLoopGains:
    return dataclasses.replace(
        lg, c1=_t(lg.c1, c), c2=_t(lg.c2, c), lam=_t(lg.lam, c * c), k_sw=_t(lg.k_sw, r)
    )


def space_of(name: str) -> dict[str, tuple[float, float]]:
    """Knob -> (low, high) log-uniform range of law ``name``.

    Raises
    ------
    KeyError
        ``name`` is not tunable.
    """
    if name not in TUNABLE:
        raise KeyError(f"{name!r} is not tunable; tunable: {', '.join(TUNABLE)}")
    return dict(FNHNTSMC_SPACE if name == "fnhntsmc" else SPACE)


def base_knobs(name: str) -> dict[str, float]:
    """All knobs of law ``name`` at 1.0 (= the base gains of :mod:`controller.gains`)."""
    return {k: 1.0 for k in space_of(name)}


def fnhntsmc_attitude_observer(obs_c: float, obs_d: float) -> EfesoGains:
    """The attitude EFESO at knobs ``obs_c``, ``obs_d`` (both [-], 1.0 = :data:`ATTITUDE_EFESO`).

    Parameters
    ----------
    obs_c : float
        Time scale of the high-power phase relative to the base c = 3: rho_bar_i^theta =
        (3 obs_c)^i rho_bar_i^xi, rho_bar_i^xi = the seed's §4 (5, 10, 12). Positive.
    obs_d : float
        d_bar^theta = 270 obs_d [rad/s^3] (the Lipschitz bound of Assumption 2 for the attitude
        loop; it sets the fractional-phase gains, §3.3). Positive.

    Returns
    -------
    EfesoGains
        sigma_bar, rho_bar, T_u, error limit etc. as :data:`ATTITUDE_EFESO` (seed §4 where given).
    """
    if not (math.isfinite(obs_c) and math.isfinite(obs_d) and obs_c > 0.0 and obs_d > 0.0):
        raise ValueError(f"obs_c={obs_c!r}, obs_d={obs_d!r} must be finite and > 0")
    pos = EfesoGains()
    c = 3.0 * obs_c
    rb = pos.rho_bar_gains
    return dataclasses.replace(
        ATTITUDE_EFESO,
        d_bar=ATTITUDE_EFESO.d_bar * obs_d,
        rho_bar_gains=(rb[0] * c, rb[1] * c**2, rb[2] * c**3),
    )


def gains_from_knobs(name: str, knobs: Mapping[str, float]) -> Any:
    """The gains record of law ``name`` at knob values ``knobs`` (the keys of :func:`space_of`).

    Raises
    ------
    KeyError
        ``name`` is not tunable, or a knob is missing.
    """
    if name == "fnhntsmc":
        obs = fnhntsmc_attitude_observer(float(knobs["obs_c"]), float(knobs["obs_d"]))
        return FnhntsmcGains(observer_attitude=obs)
    cp, ca, r = float(knobs["pos"]), float(knobs["att"]), float(knobs["robust"])
    if name == "ibsmc":
        b = IbsmcGains()
        return IbsmcGains(_bs(b.position, cp, r), _bs(b.attitude, ca, r))
    if name == "rbssmc":
        b2 = RbssmcGains()
        return RbssmcGains(_bs(b2.position, cp, r), _bs(b2.attitude, ca, r))
    if name == "cntsmc_ctc":
        b3 = CntsmcCtcGains()
        p = b3.position
        pos = CntsmcLoopGains(
            _t(p.k1, cp * cp),
            _t(p.k2, cp),
            _t(p.eta, r),
            _t(p.t_gain, r),
            p.gamma1,
            p.gamma2,
            p.integral_limit,
        )
        # CTC gains scale with L^(2/3), L^(1/2), L, L: bandwidth c <-> L scaled by c^2 x robust
        att = CtcLoopGains(_t(b3.attitude.lipschitz, ca * ca * r), b3.attitude.coeffs, b3.attitude.eta_limit)
        return CntsmcCtcGains(pos, att)
    if name == "ranftsmc":
        b4 = RanftsmcGains()

        def nf(lg: RanftsmcLoopGains, c: float) -> RanftsmcLoopGains:
            # s = e1 + a e1^g + b e2^pq : time scale 1/c -> b scaled by c^-pq
            return dataclasses.replace(
                lg, b=_t(lg.b, c ** (-lg.p_over_q)), mu=lg.mu * r, k_max=lg.k_max * r, k0=lg.k0 * r
            )

        return RanftsmcGains(nf(b4.position, cp), nf(b4.attitude, ca))
    raise KeyError(f"{name!r} is not tunable; tunable: {', '.join(TUNABLE)}")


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
        Knob -> (low, high) log-uniform range (default :data:`SPACE`).

    Examples
    --------
    >>> r = tune(lambda k: (math.log(k["pos"]) - 0.5) ** 2, budget=30, seed=1, space={"pos": (0.1, 10.0)})
    >>> abs(math.log(r.knobs["pos"]) - 0.5) < 0.3
    True
    """
    if budget < 1:
        raise ValueError("budget must be >= 1")
    sp = dict(space if space is not None else SPACE)
    rng = np.random.default_rng(seed)
    lo = {k: math.log(v[0]) for k, v in sp.items()}
    hi = {k: math.log(v[1]) for k, v in sp.items()}

    def ev(logk: dict[str, float]) -> float:
        c = simulate({k: math.exp(v) for k, v in logk.items()})
        return c if math.isfinite(c) else math.inf

    best = {k: 0.0 if lo[k] <= 0.0 <= hi[k] else 0.5 * (lo[k] + hi[k]) for k in sp}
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


def load_tuned(path: Path = TUNED_PATH) -> dict[str, dict[str, float]]:
    """Knobs per law from ``tuned_gains.toml`` ({} if the file is absent)."""
    if not path.exists():
        return {}
    with path.open("rb") as fh:
        data = tomllib.load(fh)
    return {
        k: {kk: float(vv) for kk, vv in v.items() if kk in space_of(k)}
        for k, v in data.items()
        if k in TUNABLE
    }

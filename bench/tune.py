"""ONE automatic tuning procedure, on the REAL 6-DoF plant, for every law the seed gives no gains for.

Procedure (identical for ibsmc, rbssmc, cntsmc_ctc, ranftsmc, fnhntsmc; same budget, same seed):

* search: :func:`controller.tuning.tune` (base point, ``budget // 2`` log-uniform random points,
  then shrinking local steps) over the knobs of :func:`controller.registry.space_of`: for the
  baselines ``pos`` / ``att`` bandwidth multipliers and ``robust`` switching-gain multiplier; for
  fnhntsmc only the attitude EFESO, which the seed does not give (``obs_c`` time scale, ``obs_d``
  d_bar multiplier; every other fnhntsmc gain is the seed's §4);
* ``simulate(knobs)`` = one bench run (:func:`sides.runner.fly` on the sides of
  :func:`sides.sim.build_sides`, i.e. ``sides.runner.run`` with the candidate gains) of the
  dedicated scenario ``scenarios/shipped/tuning_step.toml`` (position step + yaw step + wind gust,
  uncertain plant, noisy sampled sensors) -- never an evaluation scenario;
* cost (:func:`cost_of`) = ISE of the position error [m^2 s] + 0.1 ISE of the attitude error against
  the law's own set-point [rad^2 s] + 0.01 IADU of the thrust [N]; ``FAIL_COST`` (1e6) plus the
  remaining time if the run does not end ``completed`` (diverged, spin, crash).

``python -m bench.tune`` rewrites ``controller/tuned_gains.toml`` (read by controller.registry);
``--only NAME`` tunes one law (the others are kept from the existing file).
"""

from __future__ import annotations

import argparse
import math
import time
import tomllib
from collections.abc import Mapping

import numpy as np

from controller.interface import Capability
from controller.registry import TUNABLE, base_knobs, gains_from_knobs, load_tuned, make_controller, space_of
from controller.tuning import TUNED_PATH, tune
from scenarios.model import Scenario, load_scenario
from sides.runner import fly
from sides.sim import build_sides, nominal_model

SCENARIO = "tuning_step"
BUDGET = 48
SEED = 20240611
W_ATT = 0.1
W_IADU = 0.01
FAIL_COST = 1e6


def cost_of(metrics: Mapping[str, np.ndarray], completed: bool, sim_s: float, duration_s: float) -> float:
    """Tuning cost from per-axis run metrics (vehicle 0; AXES order x, y, z, phi, theta, psi).

    Parameters
    ----------
    metrics : mapping
        ``RunOutcome.metrics``: "ise" [m^2 s | rad^2 s] and "iadu" [N | N m] arrays of shape (n, 6).
    completed : bool
        The run ended ``completed``.
    sim_s, duration_s : float
        Simulated time reached and scenario duration [s].

    Returns
    -------
    float
        ISE_pos + 0.1 ISE_att + 0.01 IADU(thrust), or 1e6 + (duration - sim_s) on failure.
    """
    if not completed:
        return FAIL_COST + (duration_s - sim_s)
    ise = np.asarray(metrics["ise"])[0]
    iadu = np.asarray(metrics["iadu"])[0]
    c = float(ise[:3].sum() + W_ATT * ise[3:].sum() + W_IADU * iadu[2])
    return c if math.isfinite(c) else FAIL_COST


def simulate(name: str, knobs: Mapping[str, float], scenario: Scenario | None = None) -> float:
    """Cost of law ``name`` at ``knobs`` on the tuning scenario: one in-process bench run."""
    sc = scenario if scenario is not None else load_scenario(SCENARIO)
    plant, ctrl = build_sides(sc, name)
    ctrl.controller = make_controller(
        name, nominal_model(sc), Capability(sc.capability), n=1, gains=gains_from_knobs(name, knobs)
    )
    out = fly(sc, name, plant, ctrl, record=False)
    return cost_of(out.metrics, bool(out.completed[0]), out.sim_s, sc.duration_s)


def main(argv: list[str] | None = None) -> None:
    """Tune the laws of :data:`controller.registry.TUNABLE` and write ``controller/tuned_gains.toml``."""
    ap = argparse.ArgumentParser(prog="python -m bench.tune", description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=TUNABLE, action="append", help="tune only this law (repeatable)")
    ap.add_argument("--budget", type=int, default=BUDGET)
    ap.add_argument("--seed", type=int, default=SEED)
    args = ap.parse_args(argv)
    sc = load_scenario(SCENARIO)
    old = load_tuned()
    old_raw: dict[str, dict[str, float]] = {}
    if TUNED_PATH.exists():
        with TUNED_PATH.open("rb") as fh:
            old_raw = {k: {kk: float(vv) for kk, vv in v.items()} for k, v in tomllib.load(fh).items()}
    results: dict[str, dict[str, float]] = {}
    for name in TUNABLE:
        if args.only and name not in args.only:
            if name in old:  # keep the knobs and the recorded costs of the laws not re-tuned
                results[name] = {
                    **old[name],
                    **{k: v for k, v in old_raw[name].items() if k not in old[name]},
                }
            continue
        t0 = time.perf_counter()
        res = tune(
            lambda k, nm=name: simulate(nm, k, sc),  # type: ignore[misc]
            budget=args.budget,
            seed=args.seed,
            space=space_of(name),
        )
        base = simulate(name, base_knobs(name), sc)
        results[name] = {**res.knobs, "cost": res.cost, "base_cost": base}
        dt = time.perf_counter() - t0
        print(f"{name}: knobs {res.knobs} cost {res.cost:.4g} (base {base:.4g}) in {dt:.0f} s", flush=True)
    lines = [
        "# Generated by `python -m bench.tune` (procedure: bench/tune.py) on the 6-DoF plant (plant/).",
        f"# scenario = scenarios/shipped/{SCENARIO}.toml (tuning only), budget = {args.budget} runs per law,",
        f"# seed = {args.seed}; cost = ISE_pos + {W_ATT} ISE_att + {W_IADU} IADU(thrust),",
        f"# {FAIL_COST:g} if the run does not complete.",
        "# Knobs: pos / att = loop bandwidth multipliers, robust = switching-gain multiplier;",
        "# fnhntsmc: obs_c / obs_d = attitude-EFESO time scale / d_bar multipliers (the only",
        "# fnhntsmc gains the seed does not give); controller.registry.gains_from_knobs,",
        "# 1.0 = the base gains of controller/gains.py.",
        "",
    ]
    for name, vals in results.items():
        lines.append(f"[{name}]")
        lines += [f"{k} = {v:.6g}" for k, v in vals.items()]
        lines.append("")
    TUNED_PATH.write_text("\n".join(lines))


if __name__ == "__main__":
    main()

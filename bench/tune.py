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

``bench tune`` writes its table to ``runs/tune/tuned_gains.toml`` (``--out``); only ``--write``
rewrites the tracked ``controller/tuned_gains.toml`` (read by controller.registry), and a law
whose new cost is not better than the stored one keeps its stored knobs there. ``--only NAME``
tunes one law (the others are kept from the existing file).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from controller.interface import Capability
from controller.plugins import PluginError
from controller.registry import (
    TUNABLE,
    UnknownControllerError,
    base_knobs,
    gains_from_knobs,
    make_controller,
    resolve,
    space_of,
)
from controller.tuning import TUNED_PATH, TuningResult, tune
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
        name,
        nominal_model(sc),
        Capability(sc.capability),
        n=1,
        gains=gains_from_knobs(name, knobs),
        limits=sc.control_limits,
    )
    out = fly(sc, name, plant, ctrl, record=False)
    return cost_of(out.metrics, bool(out.completed[0]), out.sim_s, sc.duration_s)


def main(argv: list[str] | None = None) -> int:
    """Tune the laws of :data:`controller.registry.TUNABLE` and write ``controller/tuned_gains.toml``;
    a plug-in named by ``--only`` gets its ``tune=`` knobs tuned into a gains file (``--out``)."""
    ap = argparse.ArgumentParser(prog="bench tune", description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", help="tune only this law (repeatable; a plug-in too)")
    ap.add_argument("--budget", type=int, default=BUDGET)
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument(
        "--out",
        help="where the results go (default: runs/tune/tuned_gains.toml; a plug-in: tuned_<name>.toml)",
    )
    ap.add_argument(
        "--write",
        action="store_true",
        help="also rewrite the tracked controller/tuned_gains.toml (built-in laws)",
    )
    args = ap.parse_args(argv)
    sc = load_scenario(SCENARIO)
    plugins = [o for o in args.only or [] if o not in TUNABLE]
    for spec in plugins:
        problem = _plugin_problem(spec)
        if problem:
            print(f"bench tune: error: --only {spec}: {problem}", file=sys.stderr)
            return 2
    for spec in plugins:
        name = resolve(spec).name
        res, base = _tune_one(name, sc, args.budget, args.seed)
        out = Path(args.out) if args.out else Path(f"tuned_{name}.toml")
        lines = [
            f"# `bench tune --only {spec}` on scenarios/shipped/{SCENARIO}.toml, budget {args.budget},",
            f"# seed {args.seed}: cost {res.cost:.6g} (defaults {base:.6g}). Fly with --gains {out}",
        ]
        out.write_text("\n".join(lines + [f"{k} = {v:.6g}" for k, v in res.knobs.items()]) + "\n")
        print(f"wrote {out}")
    builtins = [o for o in args.only or [] if o in TUNABLE]
    if plugins and not builtins:
        return 0
    out = Path(args.out) if args.out and not plugins else Path("runs") / "tune" / "tuned_gains.toml"
    _tune_builtins(sc, builtins, args.budget, args.seed, out, args.write)
    return 0


def _plugin_problem(spec: str) -> str | None:
    try:
        entry = resolve(spec)
    except (UnknownControllerError, PluginError) as exc:
        return str(exc)
    if entry.plugin is None:
        return f"{entry.name} is a built-in law whose gains are not tuned (tuned: {', '.join(TUNABLE)})"
    if entry.tuning_space is None:
        return f"{entry.name} declares no knobs (param(..., tune=(low, high)) on its gains; docs/plugins.md)"
    return None


def _tune_one(name: str, sc: Scenario, budget: int, seed: int) -> tuple[TuningResult, float]:
    """The tuning result of law ``name`` and the cost of its base point."""
    t0 = time.perf_counter()
    base_k = base_knobs(name)
    res = tune(lambda k: simulate(name, k, sc), budget=budget, seed=seed, space=space_of(name), base=base_k)
    base = simulate(name, base_k, sc)
    dt = time.perf_counter() - t0
    print(f"{name}: knobs {res.knobs} cost {res.cost:.4g} (base {base:.4g}) in {dt:.0f} s", flush=True)
    return res, base


def _tune_builtins(sc: Scenario, only: list[str], budget: int, seed: int, out: Path, write: bool) -> None:
    """Tune the built-in laws (``only``, or all of :data:`TUNABLE`) and write the whole table to ``out``;
    with ``write`` also to the tracked ``controller/tuned_gains.toml``. A law whose new cost is not
    better than the stored one keeps its stored knobs (a short re-tune never degrades the file)."""
    old_raw: dict[str, dict[str, float]] = {}
    if TUNED_PATH.exists():
        with TUNED_PATH.open("rb") as fh:
            old_raw = {k: {kk: float(vv) for kk, vv in v.items()} for k, v in tomllib.load(fh).items()}
    results = {k: v for k, v in old_raw.items() if k in TUNABLE}
    for name in TUNABLE:
        if only and name not in only:
            continue
        res, base = _tune_one(name, sc, budget, seed)
        stored = old_raw.get(name, {}).get("cost", math.inf)
        if res.cost >= stored:
            print(
                f"{name}: kept the stored knobs (cost {stored:.4g}, this search {res.cost:.4g})", flush=True
            )
            continue
        results[name] = {**res.knobs, "cost": res.cost, "base_cost": base, "budget": budget, "seed": seed}
    lines = [
        "# Generated by `bench tune --write` (procedure: bench/tune.py) on the 6-DoF plant (plant/).",
        f"# scenario = scenarios/shipped/{SCENARIO}.toml (tuning only); each law's budget (runs) and",
        "# seed are in its section; cost = ISE_pos + "
        f"{W_ATT} ISE_att + {W_IADU} IADU(thrust), {FAIL_COST:g} if the run does not complete.",
        "# Knobs: pos / att = loop bandwidth multipliers, robust = switching-gain multiplier;",
        "# fnhntsmc: obs_c / obs_d = attitude-EFESO time scale / d_bar multipliers (the only",
        "# fnhntsmc gains the seed does not give); controller.registry.gains_from_knobs,",
        "# 1.0 = the base gains of controller/gains.py.",
        "",
    ]
    for name, vals in results.items():
        lines.append(f"[{name}]")
        lines += [f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in vals.items()]
        lines.append("")
    text = "\n".join(lines)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out}")
    if write:
        TUNED_PATH.write_text(text)
        print(f"wrote {TUNED_PATH} (the gains every run of these laws now uses)")
    else:
        print(f"{TUNED_PATH} unchanged (apply with `bench tune --write`)")


if __name__ == "__main__":
    sys.exit(main())

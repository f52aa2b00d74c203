"""ONE automatic tuning procedure, on the bench's own plant, for every law the seed gives no gains
for, run once per target on that target's own tuning scenario.

Procedure (identical for every law and target; same budget, same seed):

* search: :func:`controller.tuning.tune` (base point, ``budget // 2`` log-uniform random points,
  then shrinking local steps) over the knobs of :func:`controller.registry.space_of`: for the
  baselines ``pos`` / ``att`` bandwidth multipliers and ``robust`` switching-gain multiplier; for
  fnhntsmc only the attitude EFESO, which the seed does not give (``obs_c`` time scale, ``obs_d``
  d_bar multiplier; every other fnhntsmc gain is the seed's §4);
* ``simulate(knobs)`` = one in-process bench run (:func:`sides.runner.fly` on the sides of
  :func:`sides.sim.build_sides`) of the target's dedicated tuning scenario (:data:`TUNING`), never
  an evaluation scenario: ``tuning_step`` for the free-flying vehicle (torques + thrust),
  ``tuning_rig`` for the 3-DoF gimbal rig (attitude only), ``tuning_flight`` for the PX4 offboard
  command (body rates + thrust into the emulated rate loop). The laws tuned on a target are the
  tunable ones its tuning scenario lists (``controllers``);
* cost (:func:`cost_of`) = w_pos ISE of the position error [m^2 s] + w_att ISE of the attitude
  error against the law's own set-point [rad^2 s] + the weighted IADU of the inputs (thrust [N] in
  position mode, the torques [N m] on the rig); ``FAIL_COST`` (1e6) plus the remaining time if the
  run does not end ``completed`` (diverged, joint limit, crash). The weights (:data:`TUNING`) are
  bench choices that make tracking and input variation terms of the same order at the base gains.

``bench tune`` writes its table to ``runs/tune/tuned_gains.toml`` (``--out``); only ``--write``
rewrites the tracked ``controller/tuned_gains.toml`` (read by :func:`controller.registry.default_gains`,
section ``[<target>.<law>]``), and a law whose new cost is not better than the stored one keeps
its stored knobs there. ``--only NAME`` tunes one law, ``--target T`` one target (the others are
kept from the existing file).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bus.targets import TARGET_NAMES, target_capability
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

BUDGET = 48
SEED = 20240611
FAIL_COST = 1e6


@dataclass(frozen=True, slots=True)
class TuningTarget:
    """How one target's laws are tuned: its tuning scenario and the weights of the cost."""

    #: The shipped tuning scenario (``scenarios/shipped/<name>.toml``; never an evaluation scenario).
    scenario: str
    #: Weight of the position ISE [m^2 s] (0 where the target has no position loop).
    w_pos: float
    #: Weight of the attitude ISE [rad^2 s].
    w_att: float
    #: Weights of the IADU per input (x, y, z, phi, theta, psi of ``sides.block_inputs``).
    w_iadu: tuple[float, float, float, float, float, float]
    #: Knobs held at their base value: they act on a loop this target does not close.
    held: frozenset[str] = frozenset()

    def formula(self) -> str:
        """The cost as a formula of its nonzero terms ("1 ISE_pos + 0.1 ISE_att + 0.01 IADU_z")."""
        terms = [(self.w_pos, "ISE_pos"), (self.w_att, "ISE_att")]
        terms += [
            (w, f"IADU_{a}") for w, a in zip(self.w_iadu, ("x", "y", "z", "phi", "theta", "psi"), strict=True)
        ]
        return " + ".join(f"{w:g} {name}" for w, name in terms if w)


#: Per target (``bus.targets`` name): bench choices, stated in controller/README.md.
TUNING: dict[str, TuningTarget] = {
    "sim": TuningTarget("tuning_step", 1.0, 0.1, (0.0, 0.0, 0.01, 0.0, 0.0, 0.0)),
    "rig": TuningTarget("tuning_rig", 0.0, 1.0, (0.0, 0.0, 0.0, 1e-4, 1e-4, 1e-4), frozenset({"pos"})),
    "flight": TuningTarget("tuning_flight", 1.0, 0.1, (0.0, 0.0, 0.01, 0.0, 0.0, 0.0)),
}


def capability_of(target: str) -> Capability:
    """The command a target's laws fly (a plug-in tuned for it must support it)."""
    return Capability(target_capability(target).command)


def cost_of(
    metrics: Mapping[str, np.ndarray], completed: bool, sim_s: float, duration_s: float, how: TuningTarget
) -> float:
    """Tuning cost from per-axis run metrics (vehicle 0; AXES order x, y, z, phi, theta, psi).

    Parameters
    ----------
    metrics : mapping
        ``RunOutcome.metrics``: "ise" [m^2 s | rad^2 s] and "iadu" [N | N m | rad/s] arrays (n, 6).
    completed : bool
        The run ended ``completed``.
    sim_s, duration_s : float
        Simulated time reached and scenario duration [s].
    how : TuningTarget
        The weights.

    Returns
    -------
    float
        w_pos ISE_pos + w_att ISE_att + w_iadu . IADU, or 1e6 + (duration - sim_s) on failure.
    """
    if not completed:
        return FAIL_COST + (duration_s - sim_s)
    ise = np.asarray(metrics["ise"])[0]
    iadu = np.asarray(metrics["iadu"])[0]
    c = float(how.w_pos * ise[:3].sum() + how.w_att * ise[3:].sum() + np.dot(how.w_iadu, iadu))
    return c if math.isfinite(c) else FAIL_COST


def simulate(name: str, knobs: Mapping[str, float], scenario: Scenario, how: TuningTarget) -> float:
    """Cost of law ``name`` at ``knobs`` on a tuning scenario: one in-process bench run."""
    plant, ctrl = build_sides(scenario, name)
    ctrl.controller = make_controller(
        name,
        nominal_model(scenario),
        Capability(scenario.capability),
        n=1,
        gains=gains_from_knobs(name, knobs),
        limits=scenario.control_limits,
        tuned_for=scenario.target,
    )
    out = fly(scenario, name, plant, ctrl, record=False)
    return cost_of(out.metrics, bool(out.completed[0]), out.sim_s, scenario.duration_s, how)


def main(argv: list[str] | None = None) -> int:
    """Tune the laws of :data:`controller.registry.TUNABLE` per target and write
    ``controller/tuned_gains.toml``; a plug-in named by ``--only`` gets its ``tune=`` knobs tuned
    into a gains file (``--out``)."""
    ap = argparse.ArgumentParser(prog="bench tune", description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", help="tune only this law (repeatable; a plug-in too)")
    ap.add_argument("--target", action="append", choices=TARGET_NAMES, help="tune only for this target")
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
    targets = args.target or list(TUNING)
    plugins = [o for o in args.only or [] if o not in TUNABLE]
    if plugins and args.target and len(args.target) > 1:
        print("bench tune: error: --only PLUGIN: name one --target its gains file is for", file=sys.stderr)
        return 2
    plugin_target = args.target[0] if args.target else "sim"
    for spec in plugins:
        problem = _plugin_problem(spec, plugin_target)
        if problem:
            print(f"bench tune: error: --only {spec}: {problem}", file=sys.stderr)
            return 2
    for spec in plugins:
        name = resolve(spec).name
        how = TUNING[plugin_target]
        res, base = _tune_one(name, plugin_target, args.budget, args.seed)
        out = Path(args.out) if args.out else Path(f"tuned_{name}.toml")
        lines = [
            f"# `bench tune --only {spec} --target {plugin_target}`"
            f" on scenarios/shipped/{how.scenario}.toml,",
            f"# budget {args.budget}, seed {args.seed}: cost {res.cost:.6g} (defaults {base:.6g}).",
            f"# Fly with --gains {out}",
        ]
        out.write_text("\n".join(lines + [f"{k} = {v:.6g}" for k, v in res.knobs.items()]) + "\n")
        print(f"wrote {out}")
    builtins = [o for o in args.only or [] if o in TUNABLE]
    if plugins and not builtins:
        return 0
    out = Path(args.out) if args.out and not plugins else Path("runs") / "tune" / "tuned_gains.toml"
    _tune_builtins(targets, builtins, args.budget, args.seed, out, args.write)
    return 0


def _plugin_problem(spec: str, target: str) -> str | None:
    try:
        entry = resolve(spec)
    except (UnknownControllerError, PluginError) as exc:
        return str(exc)
    if capability_of(target) not in entry.supports:
        flies = ", ".join(sorted(c.value for c in entry.supports))
        cap = capability_of(target).value
        return f"{entry.name} does not fly the {target} target's {cap} (it flies {flies})"
    if entry.plugin is None:
        return f"{entry.name} is a built-in law whose gains are not tuned (tuned: {', '.join(TUNABLE)})"
    if entry.tuning_space is None:
        return f"{entry.name} declares no knobs (param(..., tune=(low, high)) on its gains; docs/plugins.md)"
    return None


def _tune_one(name: str, target: str, budget: int, seed: int) -> tuple[TuningResult, float]:
    """The tuning result of law ``name`` for ``target`` and the cost of its base point."""
    how = TUNING[target]
    sc = load_scenario(how.scenario)
    t0 = time.perf_counter()
    base_k = base_knobs(name)
    held = {k: v for k, v in base_k.items() if k in how.held}
    space = {k: v for k, v in space_of(name).items() if k not in held}
    res = tune(
        lambda k: simulate(name, {**held, **k}, sc, how), budget=budget, seed=seed, space=space, base=base_k
    )
    res = dataclasses.replace(res, knobs={**held, **res.knobs})
    base = simulate(name, base_k, sc, how)
    dt = time.perf_counter() - t0
    print(f"{target} {name}: knobs {res.knobs} cost {res.cost:.4g} (base {base:.4g}) in {dt:.0f} s")
    return res, base


def tuned_laws(target: str) -> list[str]:
    """The built-in laws tuned for ``target``: the tunable ones its tuning scenario lists."""
    return [c for c in load_scenario(TUNING[target].scenario).controllers if c in TUNABLE]


def _read_stored(path: Path) -> dict[str, dict[str, dict[str, float]]]:
    """target -> law -> stored values of a tuned-gains file ({} if absent)."""
    if not path.exists():
        return {}
    with path.open("rb") as fh:
        data = tomllib.load(fh)
    return {
        target: {law: {k: float(v) for k, v in vals.items()} for law, vals in laws.items()}
        for target, laws in data.items()
        if target in TUNING
    }


def _tune_builtins(
    targets: list[str], only: list[str], budget: int, seed: int, out: Path, write: bool
) -> None:
    """Tune the built-in laws (``only``, or every law each target's tuning scenario lists) for each of
    ``targets`` and write the whole table to ``out``; with ``write`` also to the tracked
    ``controller/tuned_gains.toml``. A law whose new cost is not better than the stored one keeps its
    stored knobs (a short re-tune never degrades the file)."""
    results = _read_stored(TUNED_PATH)
    for target in targets:
        stored_here = results.setdefault(target, {})
        for name in tuned_laws(target):
            if only and name not in only:
                continue
            res, base = _tune_one(name, target, budget, seed)
            stored = stored_here.get(name, {}).get("cost", math.inf)
            if res.cost >= stored:
                print(
                    f"{target} {name}: kept the stored knobs (cost {stored:.4g}, this search {res.cost:.4g})",
                    flush=True,
                )
                continue
            run = {"cost": res.cost, "base_cost": base, "budget": budget, "seed": seed}
            stored_here[name] = {**res.knobs, **run}
    lines = [
        "# Generated by `bench tune --write` (procedure: bench/tune.py): the knobs each law flies a target",
        "# with, tuned on that target's own tuning scenario (never an evaluation scenario); each law's",
        "# budget (runs) and seed are in its section. Knobs: pos / att = loop bandwidth multipliers,",
        "# robust = switching-gain multiplier; fnhntsmc: obs_c / obs_d = attitude-EFESO time scale /",
        "# d_bar multipliers (the only fnhntsmc gains the seed does not give);",
        "# controller.registry.gains_from_knobs, 1.0 = the base gains of controller/gains.py.",
        "",
    ]
    for target, laws in results.items():
        how = TUNING[target]
        cap = capability_of(target).value
        lines += [
            f"# target {target} ({cap}): scenario scenarios/shipped/{how.scenario}.toml;",
            f"# cost = {how.formula()}, {FAIL_COST:g} if the run does not complete.",
            "",
        ]
        for name, vals in laws.items():
            lines.append(f"[{target}.{name}]")
            lines += [f"{k} = {int(v) if k in ('budget', 'seed') else f'{v:.6g}'}" for k, v in vals.items()]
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

"""Implementations of the `bench` sub-commands (argument parsing lives in bench/cli.py)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from bench.campaign_run import cmd_campaign as run_campaign
from bench.isolate import isolation
from bench.output import (
    EXIT_BAD_RUN,
    EXIT_OK,
    UsageError,
    controller_from_args,
    controllers_from_args,
    emit_json,
    law_spec,
    outcome_json,
    print_summary,
    scenario_from_args,
)
from bench.tune import main as tune_main
from bus.targets import TARGET_NAMES
from controller.bounds import settling_time_bounds
from controller.plugins import PluginError
from controller.registry import available, load_tuned, resolve, tuned_key
from scenarios.model import Scenario
from sides.runner import run


def _out_dir(args: argparse.Namespace, scenario: Scenario, label: str) -> Path:
    return Path(args.out) if args.out else Path("runs") / f"{scenario.name}-{label}"


def cmd_run(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    name = controller_from_args(args, scenario)
    outcome = run(scenario, name, record=not args.no_record)
    recording = None
    if outcome.log is not None:
        # lazy: rerun (~0.6 s) only when a recording is written
        from bench.recording import write_run

        recording = write_run(outcome.log, _out_dir(args, scenario, name))
    if args.json:
        emit_json(outcome_json(outcome, recording))
    else:
        print_summary(outcome, recording)
    return EXIT_OK if outcome.exit_reasons[0] == "completed" else EXIT_BAD_RUN


def cmd_compare(args: argparse.Namespace) -> int:
    # lazy: rerun and matplotlib (~1 s) only for compare's recordings and figures
    from bench.figures import write_figures
    from bench.recording import write_run
    from bench.report import comparison_table
    from sides.sim import nominal_model

    scenario = scenario_from_args(args)
    names = controllers_from_args(args, scenario)
    if not names:
        raise UsageError(
            "no controllers: pass --controllers a,b or list them in the scenario's `controllers`"
        )
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-compare"
    if args.isolate:
        return _compare_isolated(args, names, out)
    outcomes = []
    for n in names:
        o = run(scenario, n, record=True)
        assert o.log is not None
        write_run(o.log, out / n)
        outcomes.append(o)
        print(f"  flew {n:12s} exit {o.exit_reasons[0]:10s} in {o.wall_s:.1f} s wall", file=sys.stderr)
    table = comparison_table(scenario, outcomes)
    figures = write_figures(
        scenario, [o.log for o in outcomes if o.log is not None], out, nominal_model(scenario)
    )
    (out / "report.md").write_text(table["markdown"] + "\n")
    if args.json:
        emit_json(
            {
                "scenario": scenario.name,
                "runs": [outcome_json(o, None) for o in outcomes],
                "table": table["rows"],
                "figures": [str(f) for f in figures],
                "report": str(out / "report.md"),
            }
        )
    else:
        print(table["markdown"])
        for f in figures:
            print(f"figure {f}")
    return EXIT_OK if all(o.exit_reasons[0] == "completed" for o in outcomes) else EXIT_BAD_RUN


def _compare_isolated(args: argparse.Namespace, names: list[str], out: Path) -> int:
    """``bench compare --isolate``: the realism steps one at a time (bench/isolate.py)."""
    result = isolation(args, names)
    out.mkdir(parents=True, exist_ok=True)
    (out / "isolation.md").write_text(result["markdown"] + "\n")
    if args.json:
        emit_json(
            {k: v for k, v in result.items() if k != "markdown"} | {"report": str(out / "isolation.md")}
        )
    else:
        print(result["markdown"])
        print(f"report {out / 'isolation.md'}")
    ended = any(e != "completed" for step in result["steps"] for e in step["exits"].values())
    return EXIT_BAD_RUN if ended else EXIT_OK


def cmd_campaign(args: argparse.Namespace) -> int:
    """Monte-Carlo of one scenario, sharded over an engine (bench/campaign_run.py)."""
    scenario = scenario_from_args(args)
    name = controller_from_args(args, scenario)
    if not resolve(name).batched:
        # a plug-in law without `batched = True` is one instance per vehicle, stepped in turn
        print(
            f"{name} is not batched: one instance per vehicle, stepped in turn (docs/plugins.md)",
            file=sys.stderr,
        )
    return run_campaign(args, scenario, name, law_spec(name))


def cmd_controllers(args: argparse.Namespace) -> int:
    """Every law: built-in, installed plug-ins (entry points) with where they come from."""
    rows: list[dict[str, Any]] = []
    tuned = {target: load_tuned(target) for target in TARGET_NAMES}
    for e in available():
        if isinstance(e, PluginError):
            rows.append({"name": None, "error": str(e)})
            continue
        key = tuned_key(e.name)
        rows.append(
            {
                "name": e.name,
                "description": e.description,
                "source": e.source,
                "gains": e.gains_origin,
                "tuned_for": [target for target in TARGET_NAMES if key in tuned[target]],
                "supports": sorted(c.value for c in e.supports),
                "origin": e.origin,
                "batched": e.batched,
            }
        )
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            if r["name"] is None:
                print(f"{'(broken)':12s} {r['error']}")
                continue
            print(f"{r['name']:12s} {r['description']}\n{'':12s} source: {r['source']}; gains: {r['gains']}")
            if r["tuned_for"]:
                where = ", ".join(r["tuned_for"])
                print(f"{'':12s} knobs tuned on: {where} (bench tune; elsewhere its own gains)")
            if r["origin"] != "built-in":
                print(f"{'':12s} plug-in: {r['origin']}; flies: {', '.join(r['supports'])}")
    return EXIT_OK


def cmd_bounds(args: argparse.Namespace) -> int:

    if args.controller != "fnhntsmc":
        raise UsageError(f"explicit settling-time bounds exist only for fnhntsmc (got '{args.controller}')")
    out = settling_time_bounds().as_dict()
    if args.json:
        emit_json(out)
    else:
        for loop in ("attitude", "position"):
            axes = "phi / theta / psi" if loop == "attitude" else "x / y / z"
            print(f"[{loop} loop]  seconds, per axis {axes}")
            for k, v in out[loop].items():
                print(f"  {k:10s} {_fmt_bound(v)}")
        obs = out["observer_c"]
        print("observer constants (c1, c2): " + ", ".join(f"{k} {_fmt_bound(v)}" for k, v in obs.items()))
        print(f"Lyapunov Q: {out['q']}")
    return EXIT_OK


def _fmt_bound(v: Any) -> str:
    """A bound or a per-axis tuple of them, 4 significant digits."""
    if isinstance(v, tuple | list):
        return " / ".join(_fmt_bound(x) for x in v)
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def cmd_session(args: argparse.Namespace) -> int:
    """The default bench session: the seed's §4.2 experiment on the simulated plant, flown by the
    controller, plant and recorder as separate Zenoh processes (``bench up``, lockstep)."""
    # lazy: zenoh and the node modules only for a session
    from bench.up import cmd_up

    ns = build_session_args(args)
    return cmd_up(ns)


def build_session_args(args: argparse.Namespace) -> argparse.Namespace:
    # lazy: zenoh and the node modules only for a session
    from bench.up import build_parser

    argv = ["up", "seed_4_2_trajectory", "--out", args.out] + (["--json"] if args.json else [])
    return build_parser().parse_args(argv)


def cmd_view(args: argparse.Namespace) -> int:
    # lazy: the viewer (rerun) only for view
    from dashboards.view import view

    paths = [Path(p) for p in args.paths]
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise UsageError(f"no such recording: {', '.join(missing)}")
    if args.compare and len(paths) < 2:
        raise UsageError("--compare needs two or more recordings")
    try:
        handle = view(paths, mode=args.mode, compare=args.compare, port=args.port, block=False)
    except FileNotFoundError as exc:  # a directory without a recording
        raise UsageError(f"{exc} (a run directory holds run.rrd, a bench up one recorder/run.rrd)") from None
    where = handle.url or "(native window)"
    try:  # a Ctrl-C right as the URL appears is the user's stop too
        print(f"viewer ({handle.mode}): {where}", flush=True)
        handle.wait(args.timeout)
    except KeyboardInterrupt:
        pass
    finally:
        handle.stop()
    return EXIT_OK


def cmd_tune(args: argparse.Namespace) -> int:
    """The one tuning procedure (bench/tune.py); ``--write`` applies it to controller/tuned_gains.toml."""

    argv = ["--budget", str(args.budget), "--seed", str(args.seed)]
    for name in args.only or []:
        argv += ["--only", name]
    for target in args.target or []:
        argv += ["--target", target]
    if args.out:
        argv += ["--out", args.out]
    if args.write:
        argv += ["--write"]
    return tune_main(argv)

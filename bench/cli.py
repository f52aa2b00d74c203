"""`bench`: run, compare and campaign flight-controller experiments (see README.md).

Exit codes: 0 completed, 1 the run ended badly (diverged, crashed, ...), 2 bad input, 3 an internal
error (a bug, or a broken installation: `bench doctor`).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import traceback
from collections.abc import Callable, Sequence

from bench._version import __version__
from bench.output import EXIT_BAD_INPUT, EXIT_BAD_RUN, EXIT_INTERNAL, EXIT_OK, UsageError
from bench.service.args import add_service_parsers
from bench.up_args import (
    OPERATOR_VERBS,
    add_gains_flag,
    add_net_parsers,
    add_node_parser,
    add_set_flag,
    add_up_parser,
)
from bus.targets import TARGET_NAMES
from scenarios.model import Scenario, keys_markdown, list_scenarios, load_scenario, scenario_digest
from scenarios.schema import SchemaError, describe
from sides.variation import VARY
from specs.argtypes import positive_seconds


def _add_run_flags(
    p: argparse.ArgumentParser, *, controller: bool = True, out: str = "runs/<scenario>-<controller>"
) -> None:
    p.add_argument("scenario", help="a shipped scenario's name (see `bench scenarios`) or a path to a .toml")
    if controller:
        p.add_argument(
            "--controller", help="controller name (see `bench controllers`); default: the scenario's"
        )
    p.add_argument("--seed", type=int, help="override the scenario's random seed")
    add_set_flag(p)
    add_gains_flag(p)
    p.add_argument("--out", help=f"directory for recordings and reports (default: {out})")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of a summary")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"bench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("run", help="fly one scenario in-process (lockstep) and print its metrics")
    _add_run_flags(p)
    p.add_argument("--no-record", action="store_true", help="skip writing the .rrd / .parquet recording")

    p = sub.add_parser(
        "compare", help="fly one scenario with several controllers; seed-style table and plots"
    )
    _add_run_flags(p, controller=False, out="runs/<scenario>-compare")
    p.add_argument(
        "--isolate",
        action="store_true",
        help="fly the scenario under its own conditions, then + sensing rates, + noise, + tilt limit, "
        "+ motor lag, one at a time (the isolation table of docs/results.md; no recordings)",
    )
    p.add_argument("--controllers", help="comma-separated names (default: the scenario's list)")

    p = sub.add_parser(
        "campaign", help="Monte-Carlo of one scenario, sharded and resumable; distributions of the metrics"
    )
    _add_run_flags(p, out="none: rows are kept only with --out")
    p.add_argument("--samples", type=int, required=True, help="number of flights (samples 0 .. N-1)")
    p.add_argument(
        "--vary",
        default="seed",
        choices=VARY,
        help="what differs between samples (default: seed); ic_wide: the fixed-time sweep, docs/campaigns.md",
    )
    p.add_argument(
        "--engine",
        default="local",
        choices=("local", "dask"),
        help="where shards fly: local (this machine, no services) or dask (default: local)",
    )
    p.add_argument("--address", help="with --engine dask: the scheduler, e.g. tcp://10.0.0.5:8786")
    p.add_argument(
        "--workers", type=int, help="local worker processes, or a local Dask cluster's (default: the cores)"
    )
    p.add_argument("--shard-size", type=int, help="samples per shard (default: about 8 shards per worker)")
    p.add_argument(
        "--keep-traces",
        type=int,
        default=0,
        metavar="K",
        help="with --out: re-fly the K worst samples alone and keep every tick (traces/)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress on stderr")

    p = sub.add_parser("controllers", help="list the control laws with a one-line description")
    p.add_argument("--json", action="store_true", help="one JSON list on stdout")

    p = sub.add_parser("scenarios", help="list shipped scenarios (name, description, path)")
    p.add_argument("--json", action="store_true", help="one JSON list on stdout")
    p.add_argument("--keys", action="store_true", help="print every scenario key with type, unit, range, doc")
    p.add_argument("--markdown", action="store_true", help="with --keys: Markdown (docs/scenarios.md)")
    p.add_argument(
        "--digest",
        metavar="SCENARIO",
        help="print the fingerprint a remote node announces for SCENARIO with these --set/--seed/--gains "
        "(a controller written against the wire schema passes it on: docs/plugins.md)",
    )
    add_set_flag(p)
    p.add_argument("--seed", type=int, help="with --digest: the scenario's random seed")
    add_gains_flag(p)

    p = sub.add_parser("bounds", help="explicit fixed-time settling bounds (seed Theorems 1-3, eq. 88)")
    p.add_argument("--controller", default="fnhntsmc", help="the law (only fnhntsmc has explicit bounds)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")

    p = sub.add_parser("session", help="the default full bench session on the simulated plant (README)")
    p.add_argument("--out", default="runs/session", help="output directory")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout (as bench up --json)")

    add_up_parser(sub)
    add_node_parser(sub)
    add_net_parsers(sub)
    add_service_parsers(sub, add_set_flag)

    p = sub.add_parser("view", help="open recordings (.rrd or run directories) in the dashboard layout")
    p.add_argument("paths", nargs="+", help="one .rrd / run directory, or two with --compare")
    p.add_argument("--compare", action="store_true", help="overlay the runs (e.g. FNHNTSMC vs PID)")
    p.add_argument(
        "--mode", default="auto", choices=("auto", "web", "native", "none"),
        help="auto: native viewer with a display, else the web viewer served on 127.0.0.1",
    )  # fmt: skip
    p.add_argument("--port", type=int, help="web viewer port (default: a free one)")
    p.add_argument("--timeout", type=positive_seconds, help="stop the viewer after this many seconds")

    p = sub.add_parser(
        "tune",
        help="re-tune the laws the seed gives no gains for, on each target's tuning scenario (writes "
        "runs/tune/; --write applies it)",
    )
    p.add_argument(
        "--only", action="append", help="tune only this controller (repeatable; a plug-in: law.py:Class)"
    )
    p.add_argument(
        "--target",
        action="append",
        choices=TARGET_NAMES,
        help="tune only for this target (repeatable; default all: sim on tuning_step, rig on tuning_rig, "
        "flight on tuning_flight; a plug-in: the one target its gains file is for, default sim)",
    )
    p.add_argument("--budget", type=int, default=48, help="simulations per controller")
    p.add_argument("--seed", type=int, default=20240611, help="search seed")
    p.add_argument(
        "--out",
        help="where the results go (default: runs/tune/tuned_gains.toml; a plug-in: tuned_<name>.toml)",
    )
    p.add_argument(
        "--write",
        action="store_true",
        help="also rewrite the tracked controller/tuned_gains.toml, which every run of those laws reads "
        "(a law keeps its stored knobs unless the new cost is lower)",
    )

    sub.add_parser("doctor", help="check zenoh, mavsdk, pymavlink and rerun on this machine")
    return parser


def _cmd_doctor(_: argparse.Namespace) -> int:
    # lazy: the checks import zenoh, mavsdk and pymavlink themselves, each reporting its own failure
    from bench.doctor import run_doctor

    checks = run_doctor()
    for c in checks:
        status = "ok    " if c.ok else "FAILED"
        print(f"[{status}] {c.name}: {c.detail}")
        if not c.ok and c.fix:
            print(f"         fix: {c.fix}")
    return EXIT_OK if all(c.ok for c in checks) else EXIT_BAD_RUN


def _cmd_scenarios(args: argparse.Namespace) -> int:
    if args.digest:
        overrides = args.overrides + ([f"seed={args.seed}"] if args.seed is not None else [])
        print(scenario_digest(load_scenario(args.digest, overrides, args.gains, args.overlays)))
        return EXIT_OK

    if args.keys:
        rows = describe(Scenario)
        if args.markdown:
            print(keys_markdown(), end="")
        elif args.json:
            print(json.dumps([r.__dict__ for r in rows], indent=1))
        else:
            for r in rows:
                extra = " ".join(x for x in (r.unit, r.range) if x)
                print(f"{r.key:40s} {r.type:28s} default {r.default:18s} {extra:22s} {r.doc}")
        return EXIT_OK
    items = list_scenarios()
    if args.json:
        print(json.dumps([{"name": n, "description": d, "path": str(p)} for n, d, p in items], indent=1))
    else:
        for n, d, p in items:
            print(f"{n:26s} {d}\n{'':26s} {p}")
    return EXIT_OK


# each command's module, imported only when that command runs: the commands load numba kernels, zenoh
# and rerun (bench.commands alone ~1.4 s), so `bench up` spawns its nodes and a client verb answers
# without paying for the others' imports
_COMMANDS: dict[str, str] = {
    "router": "bench.net:cmd_router",
    "link": "nodes.link:cmd_link",
    "secure": "bench.net:cmd_secure",
    **{verb: "bench.net:cmd_operator" for verb in OPERATOR_VERBS},
    "controllers": "bench.commands:cmd_controllers",
    "bounds": "bench.commands:cmd_bounds",
    "run": "bench.commands:cmd_run",
    "compare": "bench.commands:cmd_compare",
    "campaign": "bench.commands:cmd_campaign",
    "session": "bench.commands:cmd_session",
    "view": "bench.commands:cmd_view",
    "tune": "bench.commands:cmd_tune",
    "serve": "bench.service.server:cmd_serve",
    "submit": "bench.service.client:cmd_submit",
    "jobs": "bench.service.client:cmd_jobs",
    "result": "bench.service.client:cmd_result",
    "cancel": "bench.service.client:cmd_cancel",
    "confirm": "bench.service.client:cmd_confirm",
    "up": "bench.up:cmd_up",
    "node": "bench.up:cmd_node",
}


def _command(name: str) -> Callable[[argparse.Namespace], int]:
    local = {"doctor": _cmd_doctor, "scenarios": _cmd_scenarios}
    if name in local:
        return local[name]
    module, _, attr = _COMMANDS[name].partition(":")
    fn: Callable[[argparse.Namespace], int] = getattr(importlib.import_module(module), attr)
    return fn


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return _command(args.command)(args)
    except (SchemaError, UsageError) as exc:
        print(f"bench {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # noqa: BLE001 - a bug, or a broken install: never "the run ended badly"
        traceback.print_exc()
        print(
            f"bench {args.command}: internal error ({type(exc).__name__}: {exc}); exit {EXIT_INTERNAL}. "
            "`bench doctor` checks the installation; otherwise this is a bug in the bench.",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())

"""`bench campaign`: plan the missing shards, fly them on an engine, keep and summarise the rows."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from tqdm import tqdm

from bench._version import __version__
from bench.campaign import (
    ShardJob,
    concat,
    default_shard_size,
    plan_shards,
    summarize,
)
from bench.campaign_store import CampaignStore
from bench.engines import default_workers, make_engine
from bench.output import EXIT_BAD_RUN, EXIT_OK, UsageError, emit_json, fmt_value
from bench.recording import write_parquet
from controller.registry import resolve
from metrics.accumulate import tracked_axes
from scenarios.model import Scenario, scenario_digest
from sides.runner import fly
from sides.sim import build_sides

EXIT_INTERRUPTED = 130  # the shell's code for a process ended by SIGINT


class Progress:
    """Samples done: a tqdm bar (samples/s, ETA) on a terminal, else one line per 10 %."""

    def __init__(self, total: int, done: int, *, enabled: bool, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr
        self.total, self.done = total, done
        self.enabled = enabled and total > done
        self.t0 = time.perf_counter()
        self.start = done
        self.bar: Any = None
        self._decile = (10 * done) // max(total, 1)
        if self.enabled and self.stream.isatty():
            self.bar = tqdm(
                total=total, initial=done, unit="sample", file=self.stream, mininterval=0.5, smoothing=0.1
            )

    def update(self, k: int) -> None:
        self.done += k
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(k)
            return
        decile = (10 * self.done) // max(self.total, 1)
        if decile > self._decile:
            self._decile = decile
            dt = time.perf_counter() - self.t0
            rate = (self.done - self.start) / dt if dt > 0 else float("nan")
            eta = (self.total - self.done) / rate if rate > 0 else float("nan")
            print(
                f"campaign: {100 * self.done // self.total:3d} % ({self.done}/{self.total} samples, "
                f"{rate:.1f} samples/s, ETA {eta:.0f} s)",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def manifest_of(scenario: Scenario, controller: str, vary: str, samples: int) -> dict[str, Any]:
    return {
        "format": 2,  # 2: the tilt_limited_s column
        "scenario": scenario.name,
        "scenario_digest": scenario_digest(scenario),
        "controller": controller,
        "vary": vary,
        "seed": scenario.seed,
        "bench_version": __version__,
        "samples": samples,
    }


def cmd_campaign(args: argparse.Namespace, scenario: Scenario, name: str, law: str) -> int:
    if args.samples < 1:
        raise UsageError("--samples must be >= 1")
    workers = args.workers if args.workers is not None else default_workers()
    if workers < 1:
        raise UsageError("--workers must be >= 1")
    if args.keep_traces and not args.out:
        raise UsageError("--keep-traces: needs --out DIR (the traces are written there)")
    if args.keep_traces < 0:
        raise UsageError("--keep-traces must be >= 0")
    shard_size = args.shard_size or default_shard_size(args.samples, workers)
    if shard_size < 1:
        raise UsageError("--shard-size must be >= 1")
    store = (
        CampaignStore.open(Path(args.out), manifest_of(scenario, name, args.vary, args.samples))
        if args.out
        else None
    )
    done = store.done() if store is not None else np.zeros(0, dtype=np.int64)
    missing = np.setdiff1d(np.arange(args.samples, dtype=np.int64), done)
    jobs = [ShardJob(scenario, law, args.vary, f, c) for f, c in plan_shards(missing, shard_size)]
    engine = make_engine(args.engine, args.address, workers) if jobs else None
    parts = []
    progress = Progress(args.samples, args.samples - int(missing.size), enabled=not args.no_progress)
    wall0 = time.perf_counter()
    finished = False
    try:
        for cols in engine.run(jobs) if engine is not None else ():
            if store is not None:
                store.write_shard(cols)
            else:
                parts.append(cols)
            progress.update(len(cols["sample"]))
        finished = True
    except KeyboardInterrupt:
        progress.close()
        kept = (
            f"{progress.done} of {args.samples} samples are kept in {store.root}: the same command resumes"
            if store is not None
            else "nothing is kept (no --out)"
        )
        print(f"bench campaign: interrupted; {kept}", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:  # an interrupt or a failed shard stops the workers; a finished run lets them exit
        if engine is not None:
            engine.close(cancel=not finished)
    progress.close()
    wall = time.perf_counter() - wall0
    cols = store.read(args.samples) if store is not None else concat(parts)
    if len(cols["sample"]) != args.samples:  # never report on a partial table
        raise RuntimeError(f"campaign holds {len(cols['sample'])} of {args.samples} samples")
    result = summarize(cols, scenario, name, args.vary)
    flown = int(missing.size)
    result.update(
        {
            # a plug-in law without `batched = True` is one instance per vehicle, stepped in turn
            "stepping": "batched" if resolve(name).batched else "per vehicle",
            "engine": args.engine,
            "workers": engine.workers if engine is not None else 0,
            "shard_size": shard_size,
            "flown": flown,
            "resumed": args.samples - flown,
            "wall_s": round(wall, 3),
            "samples_per_s": round(flown / wall, 2) if flown and wall > 0 else None,
        }
    )
    if store is not None:
        result["out"] = store.finish(cols, result)
        if args.keep_traces:
            result["traces"] = keep_traces(store, scenario, name, args.vary, cols, args.keep_traces)
    if args.json:
        emit_json(result)
    else:
        print_summary(result, scenario)
    return EXIT_OK if result["completed"] == args.samples else EXIT_BAD_RUN


def keep_traces(
    store: CampaignStore, scenario: Scenario, name: str, vary: str, cols: dict[str, np.ndarray], k: int
) -> list[str]:
    """Re-fly the ``k`` worst samples (ended early first, then the slowest to converge) alone, with
    every tick recorded: per-sample seeds make the re-flight the same flight as its row."""
    failed = np.asarray([r != "completed" for r in cols["exit_reason"]])
    conv = np.asarray(cols["convergence_time_s"], dtype=np.float64)
    order = np.lexsort((cols["sample"], -np.nan_to_num(conv, posinf=np.inf), ~failed))
    paths = []
    for i in cols["sample"][order[:k]]:
        plant, ctrl = build_sides(scenario, name, n=1, vary=vary, first=int(i))
        o = fly(scenario, name, plant, ctrl, record=True)
        assert o.log is not None
        paths.append(str(write_parquet(o.log, store.trace_path(int(i)))))
    return paths


def print_summary(result: dict[str, Any], scenario: Scenario) -> None:
    n = result["samples"]
    failed = n - result["completed"]
    rate = result["samples_per_s"]
    speed = f", {rate:.1f} samples/s" if rate else ""
    resumed = f", {result['resumed']} resumed" if result["resumed"] else ""
    print(
        f"campaign {result['scenario']} x{n} ({result['vary']}) with {result['controller']}: "
        f"{result['completed']} completed, {failed} failed; wall {result['wall_s']:.1f} s{speed}{resumed}"
    )
    print("\nexit reason              samples")
    for reason, count in result["exit_reasons"].items():
        print(f"  {reason:22s} {count:7d}")
    print(f"\n{'metric':16s} {'axis':5s} {'median':>10s} {'p95':>10s} {'worst':>10s} {'finite':>7s}")
    d = result["convergence_time_s"]
    print(
        f"{'convergence [s]':16s} {'all':5s} {fmt_value(d['median']):>10s} {fmt_value(d['p95']):>10s} "
        f"{fmt_value(d['worst']):>10s} {d['finite']:7d}"
    )
    for metric, per_axis in result["metrics"].items():
        label = "settling [s]" if metric == "settling_time" else metric
        for a in tracked_axes(scenario.attitude_only):
            d = per_axis[a]
            print(
                f"{label:16s} {a:5s} {fmt_value(d['median']):>10s} {fmt_value(d['p95']):>10s} "
                f"{fmt_value(d['worst']):>10s} {d['finite']:7d}"
            )
    if result["tilt_limited_samples"]:
        t = result["tilt_limited_s"]
        print(
            f"\nthe controller's {scenario.control_limits.max_tilt_deg:g} deg tilt limit bound in "
            f"{result['tilt_limited_samples']} of {n} samples (median {fmt_value(t['median'])} s, "
            f"worst {fmt_value(t['worst'])} s)"
        )
    if "bound_s" in result:
        within = 100 * result["within_bound_fraction"]
        print(f"\nfixed-time bound {result['bound_s']:.4g} s: {within:.1f} % within")
        law = 100 * result["within_bound_without_observer_fraction"]
        print(
            f"without the observer term (T_sm + T_r) {result['bound_without_observer_s']:.4g} s: "
            f"{law:.1f} % within"
        )
    if "out" in result:
        print(f"\nrows: {result['out']['samples']}\nsummary: {result['out']['summary']}")
    for p in result.get("traces", []):
        print(f"trace: {p}")

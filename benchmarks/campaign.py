"""Campaign throughput (samples/s) per engine, and a 100 s single flight with and without recording.

Run by hand: ``./bench.sh doctor`` once (installs), then ``.venv/bin/python -m benchmarks.campaign``
(``--quick``: N = 10^3 only). Flies ``seed_4_1_1_case1 --vary ic`` at 20 s per flight through the
same code as ``bench campaign`` (shard plan, engine, merge; no ``--out``), for FNHNTSMC and PID,
N = 10^3 and 10^4, on ``local`` (1 process; a pool of 2) and ``dask`` (a LocalCluster of 2 workers,
its start-up timed apart). Ends with ONE JSON line. Aims (issue #17): 10^4 x 20 s in <= 60 s, a 100 s
flight with recording in <= 1.5 s, the engine's overhead under 15 % at 10^4 samples. The machine
is shared: figures are single wall-clock runs (medians for the single flight), ``load_avg`` given.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.campaign import ShardJob, concat, default_shard_size, plan_shards
from bench.engines import DaskEngine, LocalEngine
from scenarios.model import load_scenario
from sides.runner import run


def campaign(engine: LocalEngine | DaskEngine, controller: str, n: int) -> tuple[float, int]:
    scenario = load_scenario("seed_4_1_1_case1", ["duration_s=20"])
    size = default_shard_size(n, engine.workers)
    jobs = [ShardJob(scenario, controller, "ic", f, c) for f, c in plan_shards(np.arange(n), size)]
    t0 = time.perf_counter()
    cols = concat(list(engine.run(jobs)))
    wall = time.perf_counter() - t0
    return wall, int(sum(r == "completed" for r in cols["exit_reason"]))


def single_flight(repeats: int) -> dict[str, float]:
    from bench.recording import write_run

    flight = load_scenario("seed_4_2_trajectory", ["duration_s=100"])
    out: dict[str, list[float]] = {"no_record": [], "record": [], "record_and_write": []}
    for _ in range(repeats):
        t = time.perf_counter()
        run(flight, "fnhntsmc", record=False)
        out["no_record"].append(time.perf_counter() - t)
        t = time.perf_counter()
        o = run(flight, "fnhntsmc", record=True)
        out["record"].append(time.perf_counter() - t)
        with tempfile.TemporaryDirectory() as d:
            assert o.log is not None
            write_run(o.log, Path(d))
        out["record_and_write"].append(time.perf_counter() - t)
    return {k: round(statistics.median(v), 3) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="N = 10^3 only")
    ap.add_argument("--sizes", default=None, help="comma-separated N (default 1000,10000)")
    ap.add_argument("--controllers", default="fnhntsmc,pid")
    ap.add_argument("--engines", default="local1,local2,dask2")
    args = ap.parse_args()
    sizes = [int(s) for s in (args.sizes or ("1000" if args.quick else "1000,10000")).split(",")]
    run(load_scenario("hover_smoke", ["duration_s=0.1"]), "fnhntsmc")  # compile / warm the caches
    flights = single_flight(3)
    print(f"100 s flight (fnhntsmc, seed_4_2_trajectory): {flights}", flush=True)
    rates: dict[str, float] = {}
    startup: dict[str, float] = {}
    for name in args.engines.split(","):
        t0 = time.perf_counter()
        engine: LocalEngine | DaskEngine
        if name.startswith("dask"):
            engine = DaskEngine(None, int(name[4:]))
        else:
            engine = LocalEngine(int(name[5:]))
        startup[name] = round(time.perf_counter() - t0, 2)
        try:
            for controller in args.controllers.split(","):
                for n in sizes:
                    if name == "local1" and n > 1000:
                        continue  # one process: the baseline at 10^3 is enough (10^4 takes ~10 min)
                    wall, done = campaign(engine, controller, n)
                    key = f"{name}/{controller}/{n}"
                    rates[key] = round(n / wall, 1)
                    print(f"{key}: {wall:.1f} s wall, {n / wall:.1f} samples/s, {done} completed", flush=True)
        finally:
            engine.close()
    overhead = {
        k.replace("dask2/", ""): round(rates[f"local2/{k[6:]}"] / v - 1.0, 3)
        for k, v in rates.items()
        if k.startswith("dask2/") and f"local2/{k[6:]}" in rates
    }
    print(
        json.dumps(
            {
                "single_flight_100s_wall_s": flights,
                "samples_per_s": rates,
                "engine_startup_s": startup,
                "dask_overhead_vs_local_pool": overhead,
                "load_avg": os.getloadavg()[0],
                "cpus": os.cpu_count(),
            }
        )
    )


if __name__ == "__main__":
    main()

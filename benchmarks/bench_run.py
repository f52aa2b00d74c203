"""Wall time of `bench run` on the seed's §4.2 trajectory (100 s) and of a 1000-sample campaign.

Run by hand: ``./bench.sh`` once (installs), then ``.venv/bin/python -m benchmarks.bench_run``
(as a module: run as a script, ``benchmarks/controller.py`` would shadow the ``controller`` package).
Ends with one JSON line: ``flight_100s_wall_s``, ``campaign_1000x20s_wall_s`` (medians).
Aims (issue #5): a 100 s flight in < 5 s, a 1000 x 20 s campaign in < 2 min on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from scenarios.model import load_scenario
from sides.runner import run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--controller", default="fnhntsmc")
    args = ap.parse_args()
    run(load_scenario("hover_smoke", ["duration_s=0.1"]), args.controller)  # compile / warm caches
    flight = load_scenario("seed_4_2_trajectory", ["duration_s=100"])
    walls = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        out = run(flight, args.controller, record=True)
        walls.append(time.perf_counter() - t)
        print(f"100 s flight: {walls[-1]:.2f} s wall, exit {out.exit_reasons[0]}", flush=True)
    camp = load_scenario("seed_4_1_1_case1", ["duration_s=20"])
    cwalls = []
    for _ in range(max(1, args.repeats - 2)):
        t = time.perf_counter()
        out = run(camp, args.controller, n=args.samples, vary="ic", record=False)
        cwalls.append(time.perf_counter() - t)
        done = sum(r == "completed" for r in out.exit_reasons)
        print(f"campaign {args.samples} x 20 s: {cwalls[-1]:.1f} s wall, {done} completed", flush=True)
    print(
        json.dumps(
            {
                "flight_100s_wall_s": round(statistics.median(walls), 3),
                "campaign_1000x20s_wall_s": round(statistics.median(cwalls), 2),
                "samples": args.samples,
                "controller": args.controller,
            }
        )
    )


if __name__ == "__main__":
    main()

"""Plant speed: single-vehicle step (RK4, 1 kHz, Dryden on) and batched vehicle-steps/s.

Run by hand: ``.venv/bin/python benchmarks/plant.py [--quick]``. Prints medians of several
repeats, then ONE JSON line with ``single_step_us``, ``realtime_factor_1khz``,
``batched_vehicle_steps_per_s`` (keyed by N), ``step_many2_vehicle_steps_per_s`` (two
sub-steps per call, as the bench's 500 Hz / 1 kHz loop) and ``peak_rss_mb``. The machine is shared:
the figures are wall-clock medians and include other users' load (``load_avg`` is reported).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plant import Disturbances, DrydenConfig, Quadrotor, nominal  # noqa: E402

DT = 1e-3


def _plant(n: int) -> tuple[Quadrotor, np.ndarray]:
    p = nominal()
    dist = Disturbances(np.random.default_rng(1), dryden=DrydenConfig(start_s=0.0))
    quad = Quadrotor(p, n, disturbances=dist)
    u = np.tile([[p.mass_kg * p.gravity_m_s2, 0.001, -0.001, 0.0005]], (n, 1))
    quad.step(0.0, DT, u)  # compile / load the numba cache outside the timing
    return quad, u


def _time_steps(quad: Quadrotor, u: np.ndarray, steps: int, repeats: int) -> float:
    """Median wall time per step [s]."""
    times = []
    t = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            quad.step(t, DT, u)
            t += DT
        times.append((time.perf_counter() - t0) / steps)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer steps (smoke run)")
    args = ap.parse_args()
    scale = 0.1 if args.quick else 1.0
    quad, u = _plant(1)
    single = _time_steps(quad, u, int(20000 * scale), 5)
    print(f"single vehicle: {single * 1e6:.2f} us/step, real-time factor {DT / single:.0f}x at 1 kHz")
    batched: dict[str, float] = {}
    for n in (1, 100, 1000, 10000):
        quad, u = _plant(n)
        steps = max(10, int(scale * 200000 / n))
        per_step = _time_steps(quad, u, steps, 5)
        batched[str(n)] = n / per_step
        print(f"N={n:>5}: {per_step * 1e6:10.1f} us/step, {n / per_step / 1e6:.3f} M vehicle-steps/s")
    # the bench's lockstep loop: 2 physics steps per 500 Hz control tick in one call
    many: dict[str, float] = {}
    for n in (1, 10000):
        quad, u = _plant(n)
        quad.step_many(0.0, DT, u, 2)
        calls = max(5, int(scale * 50000 / n))
        runs = []
        for _ in range(5):
            t0 = time.perf_counter()
            for k in range(calls):
                quad.step_many(2 * k * DT, DT, u, 2)
            runs.append((time.perf_counter() - t0) / calls)
        per_call = statistics.median(runs)
        many[str(n)] = rate = 2 * n / per_call
        print(f"step_many(2) N={n:>5}: {per_call * 1e6:10.1f} us/call, {rate / 1e6:.3f} M vehicle-steps/s")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    result = {
        "single_step_us": round(single * 1e6, 3),
        "realtime_factor_1khz": round(DT / single, 1),
        "batched_vehicle_steps_per_s": {k: round(v) for k, v in batched.items()},
        "step_many2_vehicle_steps_per_s": {k: round(v) for k, v in many.items()},
        "peak_rss_mb": round(peak_mb, 1),
        "load_avg": os.getloadavg()[0],
        "cpus": os.cpu_count(),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()

"""Controller step cost: us per full step (position + attitude + observers), N = 1 and N = 1000.

Run by hand: ``python benchmarks/controller.py``. Ends with one JSON line (medians of 5 runs).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

# this file is named controller.py: keep its own folder from shadowing the controller package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller.interface import Capability, Measurement, NominalModel, Reference  # noqa: E402
from controller.registry import CONTROLLERS, make_controller  # noqa: E402


def _bench(name: str, n: int, steps: int) -> float:
    rng = np.random.default_rng(0)
    c = make_controller(name, NominalModel(), Capability.TORQUE_THRUST, n=n)
    m = Measurement(
        rng.normal(0, 1, (n, 3)), np.full((n, 3), np.nan), rng.normal(0, 0.1, (n, 3)), np.zeros((n, 3))
    )
    z = np.zeros((1, 3))
    r = Reference(z, z, z, z, z, z)
    c.reset(0.0, m)
    for k in range(20):
        c.step(k * 1e-3, 1e-3, m, r)
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        for k in range(steps):
            c.step(k * 1e-3, 1e-3, m, r)
        runs.append((time.perf_counter() - t0) / steps * 1e6)
    return float(np.median(runs))


def main() -> None:
    res: dict[str, dict[str, float]] = {}
    for name in CONTROLLERS:
        res[name] = {
            "us_per_step_n1": round(_bench(name, 1, 4000), 2),
            "us_per_vehicle_n1000": round(_bench(name, 1000, 40) / 1000, 3),
        }
    print(json.dumps({"benchmark": "controller_step", "results": res}))


if __name__ == "__main__":
    main()

"""Compile the bench's jitted kernels into the numba cache before the test suite runs.

On an empty cache (a fresh clone, a new numba or a changed kernel source) every process that first
calls a kernel compiles it, and nothing stops two processes compiling the same one at once: the two
pytest workers, and the plant, controller, recorder and emulator nodes each test starts. Flying a
few short scenarios first, in two processes that split the work, compiles each kernel once; the
suite then loads them. A kernel this misses still compiles on first use, as before: the warm-up
changes how long the suite takes, never what it checks (the empty-cache tests use caches of their
own, `tests/test_up_rig.py`).

    python tools/warm_jit.py          # what test.sh runs; prints each part's wall time
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The scenarios whose kernels differ: the plain plant, the realistic sensing (noise, the Kalman
#: pre-filter), Dryden wind, the rig's load.
SCENARIOS = ("hover_smoke", "seed_4_1_1_case1_realistic", "seed_4_2_trajectory", "seed_5_1_3_1_rig_load")

#: Phase 1, two processes whose kernels do not overlap: the plant's (sensors, physics, exit
#: screen, the runner's block passes) and the laws' (every law, and the pre-filter).
PLANT = f"""
from scenarios.model import load_scenario
from sides.runner import warm_up_blocks
from sides.sim import warm_up_plant

for name in {SCENARIOS!r}:
    warm_up_plant(load_scenario(name))
warm_up_blocks()
"""
LAWS = """
from controller.registry import CONTROLLERS
from nodes.controller import warm_up
from scenarios.model import load_scenario

for law in CONTROLLERS:
    warm_up(load_scenario("hover_smoke"), law)
warm_up(load_scenario("seed_4_1_1_case1_realistic"), "fnhntsmc")
"""

#: Phase 2, on phase 1's kernels: in-process flights of 0.2 s (the fused tick loop and the
#: per-tick path both, and a batch of varied vehicles) beside one `bench up` per target.
IN_PROCESS = f"""
from scenarios.model import load_scenario
from sides.runner import build_sides, fly

def flight(name, n=1, vary=None):
    scenario = load_scenario(name, ["duration_s=0.2"])
    for fuse in (True, False):
        plant, ctrl = build_sides(scenario, scenario.controller, n=n, vary=vary)
        fly(scenario, scenario.controller, plant, ctrl, record=False, fuse=fuse)

for name in {SCENARIOS!r}:
    flight(name)
flight("seed_4_1_1_case1", n=4, vary="ic")
"""
NODES = [
    ["up", "hover_smoke", "--set", "duration_s=0.2"],
    ["up", "seed_5_1_3_1_rig_load", "--target", "rig", "--emulate", "--set", "duration_s=0.2"],
    ["up", "takeoff_hover_land", "--target", "flight", "--emulate", "--set", "duration_s=0.2"],
]


def _python(code: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-c", code], cwd=ROOT)


def _bench_ups() -> int:
    bad = 0
    for argv in NODES:
        r = subprocess.run(
            [sys.executable, "-m", "bench.cli", *argv, "--out", str(ROOT / "runs" / "warm-jit")],
            cwd=ROOT, capture_output=True, text=True,
        )  # fmt: skip
        bad += r.returncode != 0
    return bad


def main() -> int:
    t0 = time.monotonic()
    failed = sum(p.wait() != 0 for p in (_python(PLANT), _python(LAWS)))
    t1 = time.monotonic()
    flights = _python(IN_PROCESS)
    failed += _bench_ups()
    failed += flights.wait() != 0
    t2 = time.monotonic()
    print(f"[warm] plant and laws {t1 - t0:.1f} s, flights and nodes {t2 - t1:.1f} s")
    if failed:  # the suite reports it, with its own message: the warm-up only saves time
        print(f"[warm] {failed} warm-up part(s) failed; the tests that fly them will say why")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

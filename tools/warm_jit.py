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

#: In-process flights, 0.2 s each: every law on the plain plant (the fused tick loop and the
#: per-tick path both), the realistic sensing (noise, the Kalman pre-filter), Dryden wind, the rig's
#: load and a batch of varied vehicles.
IN_PROCESS = """
from controller.registry import CONTROLLERS
from scenarios.model import load_scenario
from sides.runner import build_sides, fly

def flight(name, law=None, n=1, vary=None):
    scenario = load_scenario(name, ["duration_s=0.2"])
    law = law or scenario.controller
    for fuse in (True, False):
        plant, ctrl = build_sides(scenario, law, n=n, vary=vary)
        fly(scenario, law, plant, ctrl, record=False, fuse=fuse)

for law in CONTROLLERS:
    flight("hover_smoke", law)
for name in ("seed_4_1_1_case1_realistic", "seed_4_2_trajectory", "seed_5_1_3_1_rig_load"):
    flight(name)
flight("seed_4_1_1_case1", n=4, vary="ic")
"""

#: Each node process once: the simulated plant, the rig and the flight emulator, with the recorder.
NODES = [
    ["up", "hover_smoke", "--set", "duration_s=0.2"],
    ["up", "seed_5_1_3_1_rig_load", "--target", "rig", "--emulate", "--set", "duration_s=0.2"],
    ["up", "takeoff_hover_land", "--target", "flight", "--emulate", "--set", "duration_s=0.2"],
]


def main() -> int:
    t0 = time.monotonic()
    inproc = subprocess.Popen([sys.executable, "-c", IN_PROCESS], cwd=ROOT)
    bad = 0
    for argv in NODES:
        t = time.monotonic()
        r = subprocess.run(
            [sys.executable, "-m", "bench.cli", *argv, "--out", str(ROOT / "runs" / "warm-jit")],
            cwd=ROOT, capture_output=True, text=True,
        )  # fmt: skip
        print(f"[warm] bench {' '.join(argv[:2])}: rc {r.returncode} in {time.monotonic() - t:.1f} s")
        bad += r.returncode != 0
    rc = inproc.wait()
    print(f"[warm] in-process flights: rc {rc}; all in {time.monotonic() - t0:.1f} s")
    if bad or rc:  # the suite reports it, with its own message: the warm-up only saves time
        print("[warm] a warm-up flight failed; the tests that fly it will say why")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

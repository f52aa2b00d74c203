"""The numba cache is keyed by every file that uses numba (tools/jit_cache_key.sh): numba itself
re-compiles a cached function only when its own file changes, not when a jitted helper it calls
from another file does (plant/_kernels.py compiles plant/_rng.py in)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from controller import _kernel as K
from scenarios.model import load_scenario
from sides.runner import build_sides, fly

ROOT = Path(__file__).resolve().parents[1]


def _key(tree: Path) -> str:
    r = subprocess.run([str(ROOT / "tools" / "jit_cache_key.sh"), str(tree)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_editing_a_jitted_helper_in_another_file_starts_a_new_cache_and_other_edits_do_not(
    tmp_path: Path,
) -> None:
    for rel in ("plant/_kernels.py", "plant/_rng.py", "plant/params.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, tmp_path / rel)
    (tmp_path / ".venv" / "lib").mkdir(parents=True)
    first = _key(tmp_path)
    assert len(first) == 16 and first == _key(tmp_path)  # deterministic
    with (tmp_path / "plant" / "params.py").open("a") as f:  # no numba in it
        f.write("\n# an edit that compiles nothing\n")
    (tmp_path / ".venv" / "lib" / "dep.py").write_text("from " + "numba import njit\n")  # not the project's
    assert _key(tmp_path) == first
    with (tmp_path / "plant" / "_rng.py").open("a") as f:  # the helper the plant kernels compile in
        f.write("\n# a changed helper\n")
    assert _key(tmp_path) != first


def test_the_key_is_the_same_with_a_trailing_slash_and_a_tree_without_numba_has_one_too(
    tmp_path: Path,
) -> None:
    (tmp_path / "plant").mkdir()
    shutil.copy(ROOT / "plant" / "params.py", tmp_path / "plant" / "params.py")  # no numba: grep finds none
    empty = _key(tmp_path)
    assert len(empty) == 16 and _key(Path(f"{tmp_path}/")) == empty
    shutil.copy(ROOT / "plant" / "_rng.py", tmp_path / "plant" / "_rng.py")
    assert _key(tmp_path) != empty and _key(Path(f"{tmp_path}/")) == _key(tmp_path)


def test_a_missing_tree_is_an_error_not_the_key_of_nothing(tmp_path: Path) -> None:
    r = subprocess.run(
        [str(ROOT / "tools" / "jit_cache_key.sh"), str(tmp_path / "nope")], capture_output=True, text=True
    )
    assert r.returncode == 2 and "no such directory" in r.stderr and r.stdout == ""


def test_the_law_kernel_compiles_once_for_the_plain_plant_the_rig_and_the_prefilter() -> None:
    # numba compiles a kernel once per argument type and a read-only array is a type of its own:
    # the sides' shared NaN rows (no velocity sensor; the rig measures no position) were read-only,
    # and cascade_step, the largest kernel (about 20 s on an empty cache), compiled three times
    for name in ("hover_smoke", "seed_4_1_1_case1_realistic", "seed_5_1_3_1_rig_load"):
        scenario = load_scenario(name, ["duration_s=0.1"])
        plant, ctrl = build_sides(scenario, scenario.controller)
        fly(scenario, scenario.controller, plant, ctrl, record=False, fuse=False)
    arrays = [sig[4:14] for sig in K.cascade_step.signatures]  # measurement and reference rows
    assert arrays and all(a.mutable for sig in arrays for a in sig), arrays
    assert len(K.cascade_step.signatures) == 1


def test_a_free_flight_plant_never_types_the_rigs_rk4() -> None:
    # the batched step has one entry per plant, the tile step inlined with the plant as a constant:
    # numba prunes the rig's branches before typing them, so a simulated plant's process compiles
    # (on an empty cache) only the free-flight RK4, the largest part of a cold start. Re-jitting the
    # entry without the cache types it anew here; a surviving rig branch would type the rig's RK4
    code = """
import numba, numpy as np
from plant import Quadrotor, nominal
from plant import _kernels as K
q = Quadrotor(nominal(), 3)
u = np.tile([[q._quads[0].mass_kg * 9.81, 0.0, 0.0, 0.0]], (3, 1))
q.step(0.0, 1e-3, u)
fresh = numba.njit(error_model="numpy")(K.step_serial.py_func)
d = q._dist
fresh(q.state, u, q._P, 1e-3, d.rs, d.ds, d.dc, q._scr, 1, np.empty((3, 4)), np.empty((3, 3, 3)),
      np.zeros((2, 3), dtype=np.bool_))
print(len(K._rk4_tile_free.signatures), len(K._rk4_tile_rig.signatures), len(K.step_serial_rig.signatures))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["1", "0", "0"], r.stdout  # the free-flight RK4 typed, not the rig's

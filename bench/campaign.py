"""Monte-Carlo campaigns: samples sharded by index, flown on an engine, kept as one row each.

Sample ``i`` draws everything random from (campaign seed, ``i``) (``sides/variation.py``), so a
shard is just a range of indices: any shard size, order, process or machine gives bit-identical
rows. A shard is flown as one batch (the batched kernels step all its vehicles per tick) and
returns columns (:data:`ROW_COLUMNS`); the client writes each finished shard to ``--out`` at once
and atomically, so an interrupted campaign keeps only complete shards and the same command
resumes the missing samples (``bench/campaign_store.py``). docs/campaigns.md is the user's guide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from controller.bounds import settling_time_bounds
from controller.laws.fnhntsmc import Fnhntsmc
from controller.registry import resolve
from metrics.accumulate import AXES, tracked_axes
from plant.state import POS, QUAT, RATES, euler_from_quat
from scenarios.model import Scenario
from sides.runner import fly
from sides.sim import build_sides

F = NDArray[np.float64]
Columns = dict[str, np.ndarray]

#: The metrics of each axis (metrics/accumulate.py): ISE [unit^2 s], RMSE [unit], IADU [input
#: unit], settling time [s] (NaN: never settled in the band).
METRICS = ("ise", "rmse", "iadu", "settling_time")

#: Per-sample columns, in table order (docs/campaigns.md gives their units).
ROW_COLUMNS = (
    ("sample", "index of the sample in the campaign"),
    ("seed", "campaign seed; the sample's streams are keyed by (seed, sample)"),
    ("exit_reason", "completed, or why the flight ended (bus/exit.py)"),
    ("exit_time_s", "time the flight ended [s]"),
    ("convergence_time_s", "settling time of the slowest tracked axis [s] (inf: never settled)"),
    ("tilt_limited_s", "time the controller's tilt limit (control_limits.max_tilt_deg) bound [s]"),
    ("mass_kg", "true mass flown [kg]"),
    ("jxx_kg_m2", "true inertia Jxx [kg m^2]"),
    ("jyy_kg_m2", "true inertia Jyy [kg m^2]"),
    ("jzz_kg_m2", "true inertia Jzz [kg m^2]"),
    ("x0_m", "initial north position [m]"),
    ("y0_m", "initial east position [m]"),
    ("z0_m", "initial down position [m]"),
    ("phi0_deg", "initial roll [deg]"),
    ("theta0_deg", "initial pitch [deg]"),
    ("psi0_deg", "initial yaw [deg]"),
    ("p0_deg_s", "initial roll rate [deg/s]"),
    ("q0_deg_s", "initial pitch rate [deg/s]"),
    ("r0_deg_s", "initial yaw rate [deg/s]"),
) + tuple((f"{m}_{a}", f"{m} of axis {a}") for m in METRICS for a in AXES)


@dataclass(frozen=True)
class ShardJob:
    """What a worker needs to fly samples ``first .. first + count - 1`` (picklable)."""

    scenario: Scenario
    law: str  # what loads the law in any process (a plug-in file's absolute path, or a name)
    vary: str
    first: int
    count: int
    threads: int | None = None  # numba threads in the worker (None: leave as is)


def fly_shard(job: ShardJob) -> Columns:
    """Fly one shard as a batch; its rows as columns (:data:`ROW_COLUMNS`)."""
    if job.threads is not None:
        most = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
        numba.set_num_threads(max(1, min(job.threads, most)))
    name = resolve(job.law).name
    plant, ctrl = build_sides(job.scenario, name, n=job.count, vary=job.vary, first=job.first)
    x0 = plant.state.copy()
    o = fly(job.scenario, name, plant, ctrl, record=False)
    euler0 = np.degrees(euler_from_quat(x0[:, QUAT]))
    cols: Columns = {
        "sample": plant.variation.index.copy(),
        "seed": np.full(job.count, job.scenario.seed, dtype=np.int64),
        "exit_reason": np.asarray(o.exit_reasons, dtype=object),
        "exit_time_s": o.exit_times_s.copy(),
        "convergence_time_s": convergence_time(
            o.metrics["settling_time"], tracked_axes(job.scenario.attitude_only)
        ),
        "tilt_limited_s": np.zeros(job.count) if o.tilt_limited_s is None else o.tilt_limited_s.copy(),
        "mass_kg": np.asarray([q.mass_kg for q in plant.quads]),
        "jxx_kg_m2": np.asarray([q.inertia_kg_m2[0] for q in plant.quads]),
        "jyy_kg_m2": np.asarray([q.inertia_kg_m2[1] for q in plant.quads]),
        "jzz_kg_m2": np.asarray([q.inertia_kg_m2[2] for q in plant.quads]),
    }
    for j, key in enumerate(("x0_m", "y0_m", "z0_m")):
        cols[key] = x0[:, POS][:, j].copy()
    for j, key in enumerate(("phi0_deg", "theta0_deg", "psi0_deg")):
        cols[key] = euler0[:, j].copy()
    for j, key in enumerate(("p0_deg_s", "q0_deg_s", "r0_deg_s")):
        cols[key] = np.degrees(x0[:, RATES][:, j])
    for m in METRICS:
        for j, a in enumerate(AXES):
            cols[f"{m}_{a}"] = o.metrics[m][:, j].copy()
    return cols


def convergence_time(settling: F, axes: tuple[str, ...]) -> F:
    """(n,) settling time of the slowest of ``axes``; inf where one never settles."""
    st = settling[:, [AXES.index(a) for a in axes]]
    out: F = np.max(np.where(np.isnan(st), np.inf, st), axis=1)
    return out


def plan_shards(missing: NDArray[np.int64], shard_size: int) -> list[tuple[int, int]]:
    """(first, count) shards covering the sorted sample indices ``missing``, each contiguous and at
    most ``shard_size`` long (a resumed campaign flies only the gaps)."""
    out: list[tuple[int, int]] = []
    if missing.size == 0:
        return out
    breaks = np.flatnonzero(np.diff(missing) != 1) + 1
    for run in np.split(missing, breaks):
        for k in range(0, run.size, shard_size):
            chunk = run[k : k + shard_size]
            out.append((int(chunk[0]), int(chunk.size)))
    return out


def default_shard_size(samples: int, workers: int) -> int:
    """About 8 shards per worker (load balance and resume granularity), 64 to 1024 vehicles each
    (a batch amortises the per-tick Python work over its vehicles)."""
    return int(min(1024, max(64, math.ceil(samples / (8 * max(1, workers))))))


def concat(parts: list[Columns]) -> Columns:
    """Shards' columns joined and sorted by sample."""
    if not parts:
        return {k: np.asarray([]) for k, _ in ROW_COLUMNS}
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.argsort(cols["sample"], kind="stable")
    return {k: v[order] for k, v in cols.items()}


def distribution(x: F) -> dict[str, float | int | None]:
    """Median, 95th percentile and worst (largest) of the finite values of ``x``."""
    f = np.asarray(x, dtype=np.float64)
    f = f[np.isfinite(f)]
    if f.size == 0:
        return {"median": None, "p95": None, "worst": None, "finite": 0}
    return {
        "median": float(np.median(f)),
        "p95": float(np.percentile(f, 95)),
        "worst": float(np.max(f)),
        "finite": int(f.size),
    }


def summarize(cols: Columns, scenario: Scenario, controller: str, vary: str) -> dict[str, Any]:
    """The campaign's summary (``--json``, summary.json and the printed table say the same)."""
    reasons = [str(r) for r in cols["exit_reason"]]
    axes = tracked_axes(scenario.attitude_only)
    conv = np.asarray(cols["convergence_time_s"], dtype=np.float64)
    result: dict[str, Any] = {
        "scenario": scenario.name,
        "controller": controller,
        "samples": len(reasons),
        "vary": vary,
        "seed": scenario.seed,
        "completed": reasons.count("completed"),
        "exit_reasons": {r: reasons.count(r) for r in sorted(set(reasons))},
        "convergence_time_s": distribution(conv),
        "settling_time_s": {a: distribution(cols[f"settling_time_{a}"]) for a in axes},
        "rmse": {a: distribution(cols[f"rmse_{a}"]) for a in axes},
        "metrics": {m: {a: distribution(cols[f"{m}_{a}"]) for a in axes} for m in METRICS},
        "tilt_limited_samples": int(np.count_nonzero(np.asarray(cols["tilt_limited_s"]) > 0.0)),
        "tilt_limited_s": distribution(cols["tilt_limited_s"]),
    }
    if issubclass(
        resolve(controller).cls, Fnhntsmc
    ):  # fnhntsmc_lc: the printed law's bound, outside its core
        b = settling_time_bounds()
        loop = b.attitude if scenario.capability == "attitude_only" else b.position
        bound = float(max(loop.total))
        result["bound_s"] = bound
        result["within_bound_fraction"] = float(np.mean(conv <= bound)) if conv.size else 0.0
        # T_sm + T_r alone: the bound if the observer had converged at t = 0 ((88) makes the total vacuous)
        law_bound = float(max(a + r for a, r in zip(loop.t_sm_max, loop.t_r_max, strict=True)))
        result["bound_without_observer_s"] = law_bound
        result["within_bound_without_observer_fraction"] = (
            float(np.mean(conv <= law_bound)) if conv.size else 0.0
        )
    return result

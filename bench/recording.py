"""Write a run to disk: a columnar Parquet table (analysis) and a Rerun .rrd (dashboards).

The Parquet file is the run table of :mod:`metrics.run_table` (the same columns the recorder of
``bench up`` writes; docs/recordings.md); run metadata and events go into the schema metadata.
"""

from __future__ import annotations

import json
from dataclasses import asdict, fields
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa
import pyarrow.parquet as pq

from dashboards.record import VehicleGeometry, write_rrd
from metrics.run_table import run_arrays, run_table, save_table
from metrics.runlog import Event, RunLog
from plant.params import RigParams, nominal

if TYPE_CHECKING:
    from dashboards.record import VehicleGeometry

_META = ("scenario", "controller", "seed", "target", "exit_reason")


def to_table(log: RunLog) -> pa.Table:
    """The run table (metrics/run_table.py) of ``log``; run facts and events in the schema metadata."""
    meta = {k: str(getattr(log, k)) for k in _META}
    meta["events"] = json.dumps([asdict(e) for e in log.events])
    return run_table({f.name: getattr(log, f.name) for f in fields(log)}, meta)


def write_parquet(log: RunLog, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    save_table(to_table(log), path)
    return path


def read_parquet(path: Path) -> RunLog:
    """Inverse of :func:`write_parquet` (tests and offline reports)."""
    table = pq.read_table(path)
    md = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    arrays = run_arrays(table)
    kwargs = {f.name: arrays[f.name] for f in fields(RunLog) if f.name in arrays}
    events = [Event(**e) for e in json.loads(md.get("events", "[]"))]
    return RunLog(
        scenario=md["scenario"],
        controller=md["controller"],
        seed=int(md["seed"]),
        target=md["target"],
        events=events,
        exit_reason=md["exit_reason"],
        **kwargs,
    )


def write_run(log: RunLog, out_dir: Path, *, rrd: bool = True) -> dict[str, str]:
    """Write ``run.parquet`` and (when the dashboards package can) ``run.rrd`` into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"parquet": str(write_parquet(log, out_dir / "run.parquet"))}
    if rrd:
        paths["rrd"] = str(write_rrd(log, out_dir / "run.rrd", geometry=vehicle_geometry()))
    return paths


def vehicle_geometry() -> VehicleGeometry:
    """The dashboard's drawing geometry from the plant's own parameters (c_t, l, rig stops)."""

    p, rig = nominal(), RigParams()
    return VehicleGeometry(
        thrust_coeff_n_per_rad2_s2=p.thrust_coeff,
        arm_length_m=p.arm_length_m,
        rig_joint_limits_rad=(
            (-rig.roll_limit_rad, rig.roll_limit_rad),
            (-rig.pitch_limit_rad, rig.pitch_limit_rad),
        ),
    )

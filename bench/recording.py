"""Write a run to disk: a columnar Parquet table (analysis) and a Rerun .rrd (dashboards).

Parquet columns are the :class:`~metrics.runlog.RunLog` arrays flattened per component
(``position_ned_m_x`` ...); run metadata and events go into the schema metadata.
"""

from __future__ import annotations

import json
from dataclasses import asdict, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dashboards.record import VehicleGeometry, write_rrd
from metrics.runlog import Event, RunLog
from plant.params import RigParams, nominal

if TYPE_CHECKING:
    from dashboards.record import VehicleGeometry

_SUFFIX = {3: ("x", "y", "z"), 4: ("1", "2", "3", "4")}
_META = ("scenario", "controller", "seed", "target", "exit_reason")


def to_table(log: RunLog) -> pa.Table:
    cols: dict[str, np.ndarray] = {}
    for f in fields(log):
        v = getattr(log, f.name)
        if not isinstance(v, np.ndarray):
            continue
        if v.ndim == 1:
            cols[f.name] = v
        else:
            names = _SUFFIX.get(v.shape[1], tuple(str(i) for i in range(v.shape[1])))
            for j, s in enumerate(names):
                cols[f"{f.name}_{s}"] = v[:, j]
    meta = {k: str(getattr(log, k)) for k in _META}
    meta["events"] = json.dumps([asdict(e) for e in log.events])
    table = pa.table(cols)
    return table.replace_schema_metadata({k.encode(): v.encode() for k, v in meta.items()})


def write_parquet(log: RunLog, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(to_table(log), path)
    return path


def read_parquet(path: Path) -> RunLog:
    """Inverse of :func:`write_parquet` (tests and offline reports)."""
    table = pq.read_table(path)
    md = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    data = {name: table.column(name).to_numpy() for name in table.column_names}
    kwargs: dict[str, object] = {}
    for f in fields(RunLog):
        if f.name in _META or f.name == "events":
            continue
        if f.name in data:
            kwargs[f.name] = data[f.name]
        else:
            parts = sorted((c for c in data if c.startswith(f.name + "_")), key=lambda c: c)
            order = [f"{f.name}_{s}" for s in _SUFFIX[4 if f.name == "rotor_speed_rad_s" else 3]]
            kwargs[f.name] = np.stack([data[c] for c in order], axis=1) if parts else None
    events = [Event(**e) for e in json.loads(md.get("events", "[]"))]
    return RunLog(
        scenario=md["scenario"],
        controller=md["controller"],
        seed=int(md["seed"]),
        target=md["target"],
        events=events,
        exit_reason=md["exit_reason"],
        **kwargs,  # type: ignore[arg-type]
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

"""Read a bench recording back through Rerun's own reader (tests, scripts, quick checks)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rerun.chunk import RrdReader

from dashboards import paths as P


def temporal_columns(
    path: Path | str, component: str = "Scalars:scalars"
) -> dict[str, tuple[NDArray[np.float64], list[Any]]]:
    """Every temporal series holding ``component``, as entity path -> (sim_time [s], values).

    Samples are sorted by ``sim_time`` (stable), across all chunks of the entity.
    """
    times: dict[str, list[float]] = defaultdict(list)
    values: dict[str, list[Any]] = defaultdict(list)
    for chunk in RrdReader(Path(path)).stream().to_chunks():
        if chunk.is_static or P.SIM_TIME not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        t_ns = batch.column(P.SIM_TIME).cast("int64").to_numpy()
        times[chunk.entity_path] += list(t_ns * 1e-9)
        values[chunk.entity_path] += batch.column(component).to_pylist()
    out: dict[str, tuple[NDArray[np.float64], list[Any]]] = {}
    for ent, ts in times.items():
        order = np.argsort(ts, kind="stable")
        out[ent] = (np.asarray(ts, dtype=np.float64)[order], [values[ent][i] for i in order])
    return out


def entity_paths(path: Path | str) -> set[str]:
    """All entity paths present in the recording (static or temporal)."""
    return {c.entity_path for c in RrdReader(Path(path)).stream().to_chunks()}

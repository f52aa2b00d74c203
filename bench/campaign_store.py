"""A campaign's ``--out`` directory: what it is, its complete shards, its merged table.

Layout (docs/campaigns.md)::

    campaign.json                      what was flown: scenario digest, law, vary, seed, bench version
    shards/samples-00000000-00000124.parquet   one complete shard (first, last sample), written atomically
    samples.parquet                    every sample, one row each, sorted (written when all are in)
    summary.json                       the summary ``--json`` prints
    traces/sample-00000042.parquet     --keep-traces: that sample re-flown alone, every tick

A shard file is written to a temporary name and renamed, so a campaign killed at any moment
leaves complete shards only; the same command on the same directory flies the missing samples.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bench.campaign import ROW_COLUMNS, Columns
from bench.output import UsageError
from metrics.run_table import save_table

_SHARD = re.compile(r"^samples-(\d{8})-(\d{8})\.parquet$")
#: The keys that say two campaigns are the same experiment (``samples`` may grow).
IDENTITY = ("format", "scenario", "controller", "vary", "seed", "scenario_digest", "bench_version")


class CampaignStore:
    """The ``--out`` directory of one campaign."""

    def __init__(self, root: Path, manifest: dict[str, Any]) -> None:
        self.root = root
        self.manifest = manifest
        self.shards = root / "shards"

    @classmethod
    def open(cls, root: Path, manifest: dict[str, Any]) -> CampaignStore:
        """Create ``root`` or reopen it; a directory holding another campaign is refused (exit 2)."""
        path = root / "campaign.json"
        if path.exists():
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError) as exc:
                raise UsageError(f"{path}: not a campaign manifest ({exc})") from None
            for key in IDENTITY:
                if old.get(key) != manifest[key]:
                    raise UsageError(
                        f"{path}: key '{key}': this directory holds another campaign "
                        f"({old.get(key)!r}, here {manifest[key]!r}); choose another --out"
                    )
        elif root.exists() and any(root.iterdir()):
            raise UsageError(f"{root}: --out exists and is not a campaign directory (no campaign.json)")
        root.mkdir(parents=True, exist_ok=True)
        (root / "shards").mkdir(exist_ok=True)
        _write_atomic(path, json.dumps(manifest, indent=2, sort_keys=True).encode())
        for tmp in (root / "shards").glob(".*.tmp"):  # left by a kill between write and rename
            tmp.unlink()
        return cls(root, manifest)

    def done(self) -> np.ndarray:
        """Sorted sample indices held by complete shards."""
        idx: list[np.ndarray] = []
        for p in self.shards.iterdir():
            m = _SHARD.match(p.name)
            if m:
                idx.append(np.arange(int(m.group(1)), int(m.group(2)) + 1, dtype=np.int64))
        return np.unique(np.concatenate(idx)) if idx else np.zeros(0, dtype=np.int64)

    def write_shard(self, cols: Columns) -> Path:
        first, last = int(cols["sample"][0]), int(cols["sample"][-1])
        path = self.shards / f"samples-{first:08d}-{last:08d}.parquet"
        tmp = self.shards / f".{path.name}.tmp"
        save_table(to_table(cols), tmp)
        os.replace(tmp, path)
        return path

    def read(self, samples: int) -> Columns:
        """Rows ``0 .. samples - 1`` from the shard files (each sample once)."""
        tables = [pq.read_table(p) for p in sorted(self.shards.iterdir()) if _SHARD.match(p.name)]
        t = pa.concat_tables(tables) if tables else to_table({k: np.asarray([]) for k, _ in ROW_COLUMNS})
        cols = from_table(t)
        keep = cols["sample"] < samples
        cols = {k: v[keep] for k, v in cols.items()}
        _, first = np.unique(cols["sample"], return_index=True)
        return {k: v[first] for k, v in cols.items()}

    def finish(self, cols: Columns, summary: dict[str, Any]) -> dict[str, str]:
        """Write ``samples.parquet`` (with the manifest in its metadata) and ``summary.json``."""
        meta = {"campaign": json.dumps(self.manifest, sort_keys=True)}
        table = to_table(cols).replace_schema_metadata(meta)
        tmp = self.root / ".samples.parquet.tmp"
        save_table(table, tmp)
        os.replace(tmp, self.root / "samples.parquet")
        _write_atomic(self.root / "summary.json", json.dumps(summary, indent=2, allow_nan=False).encode())
        return {"samples": str(self.root / "samples.parquet"), "summary": str(self.root / "summary.json")}

    def trace_path(self, sample: int) -> Path:
        (self.root / "traces").mkdir(exist_ok=True)
        return self.root / "traces" / f"sample-{sample:08d}.parquet"


def to_table(cols: Columns) -> pa.Table:
    arrays = []
    for name, _ in ROW_COLUMNS:
        v = cols[name]
        if name == "exit_reason":
            arrays.append(pa.array([str(x) for x in v], type=pa.string()))
        elif name in ("sample", "seed"):
            arrays.append(pa.array(np.asarray(v, dtype=np.int64)))
        else:
            arrays.append(pa.array(np.asarray(v, dtype=np.float64)))
    return pa.table(arrays, names=[n for n, _ in ROW_COLUMNS])


def from_table(t: pa.Table) -> Columns:
    out: Columns = {}
    for name, _ in ROW_COLUMNS:
        col = t.column(name)
        out[name] = np.asarray(col.to_pylist(), dtype=object) if name == "exit_reason" else col.to_numpy()
    return out


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)

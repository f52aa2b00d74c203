"""One run table for every writer: `bench run`'s run.parquet and `bench up`'s recorder/run/ have the
same columns, types, units and (in lockstep) the same values (docs/recordings.md)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bench.cli import main
from metrics.run_table import markdown, run_schema, save_table

ROOT = Path(__file__).resolve().parents[1]
#: What happened during the step after a tick's command travels with the next state, which the
#: last tick never has over the bus (docs/recordings.md).
STEP_FIELDS = ("truth_rotor_saturated", "truth_wind_", "truth_disturbance_")


@pytest.mark.sockets
def test_bench_run_and_bench_up_write_the_same_run_table(tmp_path: Path) -> None:
    sc = ["hover_smoke", "--set", "duration_s=1"]
    assert main(["run", *sc, "--out", str(tmp_path / "run")]) == 0
    assert main(["up", *sc, "--out", str(tmp_path / "up")]) == 0
    a = pq.read_table(tmp_path / "run" / "run.parquet")
    b = pq.read_table(tmp_path / "up" / "recorder" / "run")
    want = run_schema()
    for t in (a, b):
        assert t.schema.remove_metadata().equals(want.remove_metadata(), check_metadata=True)
    assert a.num_rows == b.num_rows == 501
    # the raw message tables use the same names for the same things
    state = pq.read_table(tmp_path / "up" / "recorder" / "state")
    ref = pq.read_table(tmp_path / "up" / "recorder" / "reference")
    for raw, prefix in ((state, "meas_"), (state, "truth_"), (ref, "ref_")):
        shared = {n for n in raw.schema.names if n.startswith(prefix)} & set(a.schema.names)
        assert shared, prefix
        for n in shared:
            assert raw.schema.field(n).metadata[b"unit"] == a.schema.field(n).metadata[b"unit"], n
    np.testing.assert_array_equal(state["meas_euler_rad_phi"].to_numpy(), a["meas_euler_rad_phi"].to_numpy())
    np.testing.assert_array_equal(state["t_s"].to_numpy(), a["t_s"].to_numpy())
    # the live recording is compacted on close: about as few chunks as the in-process file
    chunks = {w: _rrd_chunks(p) for w, p in (("run", tmp_path / "run"), ("up", tmp_path / "up" / "recorder"))}
    assert chunks["up"] <= 1.2 * chunks["run"], chunks
    for name in a.schema.names:
        x, y = a.column(name).to_numpy(), b.column(name).to_numpy()
        if name.startswith(STEP_FIELDS):
            x, y = x[:-1], y[:-1]
        if x.dtype == np.bool_:
            assert (x == y).all(), name
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)  # NaN == NaN here


def _rrd_chunks(run_dir: Path) -> int:
    from dashboards.view import rerun_binary, viewer_env

    r = subprocess.run(
        [rerun_binary(), "rrd", "stats", str(run_dir / "run.rrd")],
        env=viewer_env(), capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    m = re.search(r"num_chunks = ([\d ]+)", r.stdout + r.stderr)
    assert m is not None, r.stdout
    return int(m.group(1).replace(" ", ""))


def test_every_run_column_declares_its_unit_and_meaning() -> None:
    for f in run_schema():
        md = {k.decode(): v.decode() for k, v in (f.metadata or {}).items()}
        assert "unit" in md and md["doc"], f.name
        assert md["unit"] or f.type == "bool", f"{f.name}: no unit"


def test_docs_recordings_md_holds_the_generated_column_reference() -> None:
    doc = (ROOT / "docs" / "recordings.md").read_text()
    assert markdown() in doc, "regenerate the table in docs/recordings.md: python -m metrics.run_table"


def test_saved_tables_use_dictionary_pages_for_text_columns_only(tmp_path: Path) -> None:
    n = 500
    rng = np.random.default_rng(0)
    table = pa.table(
        {"key": ["uav1/state"] * n, "x": rng.normal(size=n), "seq": np.arange(n, dtype=np.uint64)}
    )
    save_table(table, tmp_path / "t.parquet")
    meta = pq.ParquetFile(tmp_path / "t.parquet").metadata.row_group(0)
    encodings = {meta.column(i).path_in_schema: meta.column(i).encodings for i in range(meta.num_columns)}
    assert any("DICTIONARY" in e for e in encodings["key"]), encodings
    assert not any("DICTIONARY" in e for e in encodings["x"] + encodings["seq"]), encodings
    assert pq.read_table(tmp_path / "t.parquet").equals(table)

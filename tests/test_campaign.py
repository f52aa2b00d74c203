"""Campaigns: rows keyed by sample index (any sharding, engine or order gives the same bits),
``--out`` keeps them as Parquet, resumes the missing shards, and Ctrl-C leaves complete shards only."""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from signals import interruptible

from bench.campaign import ROW_COLUMNS, ShardJob, concat, fly_shard, plan_shards
from bench.campaign_run import Progress
from bench.campaign_store import from_table
from bench.cli import main
from bench.engines import DaskEngine, plain_tcp_off_loopback
from bench.recording import read_parquet
from scenarios.model import load_scenario
from sides.sim import SimPlantSide
from sides.variation import draw

ROOT = Path(__file__).resolve().parents[1]
# wind from the start, sensor noise and parametric uncertainty: every random stream is exercised
WINDY = load_scenario("seed_4_2_trajectory", ["duration_s=0.6", "disturbances.dryden.start_s=0"])
N = 8


def _same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if a[k].dtype == object:
            assert list(a[k]) == list(b[k]), k
        else:
            assert np.array_equal(a[k], b[k], equal_nan=True), k


@pytest.fixture(scope="module")
def whole() -> dict[str, dict[str, np.ndarray]]:
    """Each variation flown as one shard of N samples."""
    return {v: fly_shard(ShardJob(WINDY, "fnhntsmc", v, 0, N)) for v in ("seed", "wind", "params", "ic")}


@settings(max_examples=6, deadline=None)
@given(
    cuts=st.sets(st.integers(1, N - 1), max_size=4), vary=st.sampled_from(("seed", "wind", "params", "ic"))
)
def test_any_sharding_gives_bit_identical_rows(
    whole: dict[str, dict[str, np.ndarray]], cuts: set[int], vary: str
) -> None:
    edges = [0, *sorted(cuts), N]
    parts = [
        fly_shard(ShardJob(WINDY, "fnhntsmc", vary, a, b - a)) for a, b in zip(edges, edges[1:], strict=False)
    ]
    _same(concat(parts[::-1]), whole[vary])  # the order shards arrive in does not matter either


def test_rows_differ_where_the_campaign_varies_and_only_there(
    whole: dict[str, dict[str, np.ndarray]],
) -> None:
    for vary, cols in whole.items():
        assert list(cols["sample"]) == list(range(N)) and set(cols["seed"]) == {WINDY.seed}
        assert len(set(cols["rmse_x"])) == N, vary  # every sample flies its own flight
        assert (len(set(cols["mass_kg"])) == N) is (vary == "params")
        assert (len(set(cols["x0_m"])) == N) is (vary == "ic")


def test_an_ic_sweep_never_starts_below_the_ground() -> None:
    hover = load_scenario("hover_smoke", ["duration_s=0.2"])  # ground plane on, starts 1 m above it
    side = SimPlantSide(hover, 200, vary="ic")
    assert np.all(side.state[:, 2] <= 0.0)
    assert side.state[:, 2].min() < hover.initial.position_ned_m[2] - 4.0  # still sweeps upwards by 5 m
    v = draw(1, "ic", 0, 50, max_down_offset_m=0.5)
    assert v.position_offset_m[:, 2].max() <= 0.5 and v.position_offset_m[:, :2].max() > 0.5


def test_plan_covers_only_the_missing_samples_in_bounded_contiguous_shards() -> None:
    missing = np.asarray([0, 1, 2, 3, 4, 7, 8, 12], dtype=np.int64)
    assert plan_shards(missing, 2) == [(0, 2), (2, 2), (4, 1), (7, 2), (12, 1)]
    assert plan_shards(np.zeros(0, dtype=np.int64), 5) == []


def test_progress_off_a_terminal_prints_one_line_per_ten_percent() -> None:
    out = io.StringIO()
    p = Progress(100, 0, enabled=True, stream=out)
    for _ in range(100 // 7 + 1):
        p.update(7)
    lines = out.getvalue().splitlines()
    assert [int(line.split("%")[0].split()[-1]) for line in lines] == [
        14,
        21,
        35,
        42,
        56,
        63,
        70,
        84,
        91,
        105,
    ]
    assert all("samples/s" in line and "ETA" in line for line in lines)


def _campaign(capsys: pytest.CaptureFixture[str], out: Path, *extra: str) -> tuple[int, dict]:
    code = main(
        ["campaign", "seed_4_1_3_case1", "--vary", "ic", "--set", "duration_s=0.5", "--out", str(out),
         "--shard-size", "2", "--workers", "1", "--no-progress", "--json", *extra]
    )  # fmt: skip
    return code, json.loads(capsys.readouterr().out)


def test_out_writes_parquet_and_summary_and_resumes_only_the_missing_shards(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "camp"
    code, d = _campaign(capsys, out, "--samples", "6", "--keep-traces", "1")
    assert code == 0 and d["flown"] == 6 and d["resumed"] == 0
    table = pq.read_table(out / "samples.parquet")
    assert table.column_names == [c for c, _ in ROW_COLUMNS] and table.num_rows == 6
    assert json.loads(table.schema.metadata[b"campaign"])["vary"] == "ic"
    summary = json.loads((out / "summary.json").read_text())
    assert summary == {k: v for k, v in d.items() if k not in ("out", "traces")}
    first = from_table(table)
    # the worst sample, re-flown alone, is the flight of its row
    (trace,) = d["traces"]
    worst = int(Path(trace).stem.split("-")[1])
    log = read_parquet(Path(trace))
    assert np.degrees(log.euler_rad[0]).tolist() == [
        first[k][worst] for k in ("phi0_deg", "theta0_deg", "psi0_deg")
    ]

    # lose a shard mid-way (and a half-written file), then rerun: only that shard flies again
    (out / "shards" / "samples-00000002-00000003.parquet").unlink()
    (out / "shards" / ".samples-00000004-00000005.parquet.tmp").write_bytes(b"half")
    code, d = _campaign(capsys, out, "--samples", "6")
    assert code == 0 and d["flown"] == 2 and d["resumed"] == 4
    _same(from_table(pq.read_table(out / "samples.parquet")), first)
    assert not list((out / "shards").glob(".*.tmp"))

    # growing the campaign flies only the new samples
    code, d = _campaign(capsys, out, "--samples", "8")
    assert code == 0 and d["flown"] == 2 and d["samples"] == 8

    # another experiment in the same directory is refused, naming the file and the key
    assert main(["campaign", "seed_4_1_3_case1", "--vary", "params", "--set", "duration_s=0.5",
                 "--samples", "2", "--out", str(out), "--no-progress"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "campaign.json" in err and "key 'vary'" in err


def test_ctrl_c_keeps_complete_shards_only_and_the_same_command_finishes(tmp_path: Path) -> None:
    out = tmp_path / "camp"
    cmd = [
        str(ROOT / "bench.sh"), "campaign", "seed_4_1_3_case1", "--vary", "seed", "--set", "duration_s=2",
        "--samples", "4000", "--shard-size", "1", "--workers", "1", "--out", str(out), "--no-progress",
        "--json",
    ]  # fmt: skip
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=interruptible
    )
    shards = out / "shards"
    deadline = time.monotonic() + 120
    while p.poll() is None and time.monotonic() < deadline:
        if shards.exists() and len(list(shards.glob("samples-*"))) >= 3:
            break
        time.sleep(0.05)
    assert p.poll() is None, p.communicate()
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr
    assert "interrupted" in stderr and "the same command resumes" in stderr and stdout == ""
    kept = sorted(shards.glob("samples-*.parquet"))
    assert 3 <= len(kept) < 4000 and not (out / "samples.parquet").exists()
    for f in kept:  # every file left is a complete shard
        first = int(f.stem.split("-")[1])
        assert pq.read_table(f).column("sample").to_pylist() == [first]
    # the rest flies on the same command; a few of the samples come from the interrupted run
    small = [*cmd[: cmd.index("--samples") + 1], str(len(kept) + 2), *cmd[cmd.index("--samples") + 2 :]]
    r = subprocess.run(small, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["flown"] == 2 and d["resumed"] == len(kept)
    rows = from_table(pq.read_table(out / "samples.parquet"))
    scenario = load_scenario("seed_4_1_3_case1", ["duration_s=2"])
    _same(rows, fly_shard(ShardJob(scenario, "fnhntsmc", "seed", 0, len(kept) + 2)))


def test_the_dask_engine_on_a_two_worker_cluster_gives_the_local_rows(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    common = ["campaign", "seed_4_1_3_case1", "--vary", "params", "--set", "duration_s=0.5", "--samples", "6",
              "--shard-size", "2", "--no-progress", "--json"]  # fmt: skip
    assert main([*common, "--out", str(tmp_path / "local"), "--workers", "1"]) == 0
    capsys.readouterr()
    assert main([*common, "--out", str(tmp_path / "dask"), "--engine", "dask", "--workers", "2"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["engine"] == "dask" and d["workers"] == 2
    _same(
        from_table(pq.read_table(tmp_path / "dask" / "samples.parquet")),
        from_table(pq.read_table(tmp_path / "local" / "samples.parquet")),
    )


def test_the_local_cluster_workers_run_without_the_malloc_trim_and_the_profiler() -> None:
    # each cost a 625-vehicle shard 10-15 % in a worker (bench/engines.py: local_cluster_settings)
    def settings() -> tuple[str | None, bool]:  # nested: cloudpickle sends it by value
        import os

        import dask

        profile = bool(dask.config.get("distributed.worker.profile.enabled"))
        return os.environ.get("MALLOC_TRIM_THRESHOLD_"), profile

    engine = DaskEngine(None, 1)
    try:
        assert set(engine.client.run(settings).values()) == {(None, False)}
    finally:
        engine.close()


def test_address_without_dask_and_an_unreachable_scheduler_are_usage_errors(
    capsys: pytest.CaptureFixture[str], free_port, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("bench.engines.CONNECT_TIMEOUT_S", 1.0)
    base = ["campaign", "hover_smoke", "--samples", "2", "--set", "duration_s=0.2", "--no-progress"]
    assert main([*base, "--address", "tcp://127.0.0.1:1"]) == 2
    assert "only with --engine dask" in capsys.readouterr().err
    assert main([*base, "--engine", "dask", "--address", f"tcp://127.0.0.1:{free_port()}"]) == 2
    assert "no Dask scheduler answers" in capsys.readouterr().err
    addresses = ("tcp://127.0.0.1:8786", "localhost:8786", "tls://10.0.0.5:8786", "tcp://10.0.0.5:8786",
                 "head-node:8786", "tcp://[::1]:8786")  # fmt: skip
    assert [plain_tcp_off_loopback(a) for a in addresses] == [False, False, False, True, True, False]


if sys.platform != "linux":  # pragma: no cover
    pytestmark = pytest.mark.skip("the campaign tests use Linux process semantics")

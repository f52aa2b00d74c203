"""Replay and live viewing: viewer processes start on loopback and stop cleanly."""

from __future__ import annotations

import os
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest

import dashboards.view
from dashboards.live import start_live_view
from dashboards.readback import entity_paths, temporal_columns
from dashboards.record import write_rrd
from dashboards.synthetic import synthetic_runlog
from dashboards.view import ViewerError, merge_for_compare, optimize_rrd, resolve_recordings, view


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("runs")
    write_rrd(synthetic_runlog(1.0, 200.0, controller="fnhntsmc"), d / "fnhntsmc.rrd")
    write_rrd(synthetic_runlog(1.0, 200.0, controller="pid", seed=2), d / "pid.rrd")
    return d


def _gone(pid: int) -> bool:
    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.sockets
def test_web_view_serves_the_viewer_on_loopback_and_stops_cleanly(run_dir: Path) -> None:
    h = view([run_dir / "pid.rrd"], mode="web", block=False)
    try:
        assert h.running
        parsed = urllib.parse.urlparse(h.url)
        assert parsed.hostname == "127.0.0.1"
        assert "127.0.0.1" in urllib.parse.parse_qs(parsed.query)["url"][0]
        with urllib.request.urlopen(f"http://127.0.0.1:{parsed.port}/", timeout=10) as r:
            assert r.status == 200
    finally:
        h.stop()
    assert h.process is not None and not h.running and _gone(h.process.pid)


@pytest.mark.sockets
def test_blocking_view_returns_after_its_timeout_with_the_viewer_stopped(run_dir: Path) -> None:
    h = view([run_dir], mode="none", block=True, timeout_s=0.5)
    assert not h.running and h.process is not None and _gone(h.process.pid)
    assert h.url.startswith("rerun+http://127.0.0.1:")


@pytest.mark.sockets
def test_compare_view_serves_the_merged_runs(run_dir: Path) -> None:
    with view([run_dir], mode="web", compare=True, block=False) as h:
        assert h.running and len(h.files) == 2
    assert not h.running


def test_compare_merge_prefixes_every_entity_by_run_label(run_dir: Path, tmp_path: Path) -> None:
    merged, rbl, labels = merge_for_compare(resolve_recordings([run_dir]), tmp_path)
    assert labels == ["fnhntsmc", "pid"] and rbl.stat().st_size > 0
    ents = entity_paths(merged)
    assert {"/fnhntsmc/world/vehicle", "/pid/world/vehicle", "/fnhntsmc/events"} <= ents
    assert not any(e.startswith("/plots") or e.startswith("/world") for e in ents)
    cols = temporal_columns(merged)
    a, b = cols["/fnhntsmc/plots/position/north"], cols["/pid/plots/position/north"]
    assert len(a[0]) == len(b[0]) == 200
    # measurement noise differs by seed, so the two runs' data really are both there
    assert not np.allclose(np.asarray(a[1], float)[:, 2], np.asarray(b[1], float)[:, 2])


def test_missing_recordings_raise_file_not_found(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        view([tmp_path], mode="none", block=False)
    with pytest.raises(FileNotFoundError):
        view([tmp_path / "nope.rrd"], mode="none", block=False)


def test_bad_mode_or_port_is_a_value_error(run_dir: Path) -> None:
    with pytest.raises(ValueError):
        view([run_dir], mode="vr", block=False)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        view([run_dir], mode="web", port=70000, block=False)


def test_a_viewer_that_dies_at_start_up_is_reported(run_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RERUN_CLI_PATH", "/bin/false")
    with pytest.raises(ViewerError, match="exited"):
        view([run_dir / "pid.rrd"], mode="web", block=False)


@pytest.mark.sockets
def test_live_view_streams_and_keeps_writing_the_file_with_no_viewer_attached(tmp_path: Path) -> None:
    out = tmp_path / "live.rrd"
    url, stream, viewer = start_live_view(out, target="sim", controller="fnhntsmc")
    try:
        assert urllib.parse.urlparse(url).hostname == "127.0.0.1"
        with urllib.request.urlopen(url.split("?")[0], timeout=10) as r:
            assert r.status == 200
        for i in range(20):
            t = (np.arange(500) + 500 * i) * 1e-3
            stream.append_block({"t_s": t, "thrust_n": np.full(500, 17.0)})
        stream.close(exit_reason="completed")
    finally:
        viewer.stop()
    assert not viewer.running
    assert len(temporal_columns(out)["/plots/control/thrust"][0]) == 10_000


def test_an_interrupted_optimize_leaves_the_recording_whole_and_no_half_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a teardown's SIGTERM raises KeyboardInterrupt in a node: mid-compaction it left the
    # half-written `.run.rrd.optimized` beside the recording
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"recorded")

    def interrupted(argv: list[str], **_: object) -> None:
        Path(argv[argv.index("-o") + 1]).write_bytes(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(dashboards.view.subprocess, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        optimize_rrd(rrd)
    assert rrd.read_bytes() == b"recorded"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]


def test_optimize_compacts_a_recording_in_place(run_dir: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(next(run_dir.glob("*.rrd")).read_bytes())
    assert optimize_rrd(rrd)
    assert rrd.stat().st_size > 0 and sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]
    assert entity_paths(rrd)  # still a recording rerun reads

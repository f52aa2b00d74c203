"""The incremental writer (RrdStream): blocks in, a readable .rrd out, even after kill -9."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from dashboards.readback import scan_rrd, temporal_columns
from dashboards.record import RecordingError, RrdStream, runlog_rows, write_rrd
from dashboards.synthetic import synthetic_runlog
from metrics.runlog import Event

ROOT = Path(__file__).resolve().parent.parent

_WRITER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from dashboards.record import RrdStream
    s = RrdStream(sys.argv[1], target="sim", flush_period_s=0.5)
    i = 0
    while True:
        t = (np.arange(100) + 100 * i) * 1e-3
        s.append_block({"t_s": t, "position_ned_m": np.column_stack([t, 2 * t, -t])})
        i += 1
        print(100 * i, flush=True)
        time.sleep(0.01)
    """
)


def test_kill_9_of_a_stream_writer_leaves_a_readable_prefix(tmp_path: Path) -> None:
    out = tmp_path / "live.rrd"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(out)], stdout=subprocess.PIPE, env=env, cwd=ROOT, text=True
    )
    acked: list[tuple[float, int]] = []
    assert proc.stdout is not None
    try:
        for line in proc.stdout:
            acked.append((time.monotonic(), int(line)))
            if acked[-1][0] - acked[0][0] >= 2.5:  # let it run a few flush periods
                break
        killed_at = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    # rows appended more than 1.5 s before the kill (flush period 0.5 s + margin) must be on disk
    must_have = max([n for t, n in acked if t <= killed_at - 1.5], default=0)
    assert must_have > 0
    extent = scan_rrd(out)
    assert not extent.finished  # killed: no footer
    cols = temporal_columns(out)
    times, values = cols["/plots/position/north"]
    assert len(times) >= must_have
    # the prefix is contiguous from t = 0 and holds the right values
    np.testing.assert_allclose(times, np.arange(len(times)) * 1e-3, atol=1e-9)
    v = np.asarray(values, dtype=float)
    np.testing.assert_allclose(v[:, 0], times)  # true north = t


def test_streamed_blocks_equal_a_whole_run_write(tmp_path: Path) -> None:
    log = synthetic_runlog(2.0, 250.0)
    whole = write_rrd(log, tmp_path / "whole.rrd")
    rows = runlog_rows(log)
    with RrdStream(tmp_path / "blocks.rrd", target="sim", reference_path_ned_m=log.ref_position_ned_m) as s:
        for start in range(0, len(log), 97):  # odd block size: block edges fall anywhere
            s.append_block({k: v[start : start + 97] for k, v in rows.items()})
        s.append_events(log.events)
    a = temporal_columns(whole)
    b = temporal_columns(tmp_path / "blocks.rrd")
    for ent in ("/plots/position/north", "/plots/rotors/speed", "/plots/observer/velocity/down"):
        np.testing.assert_allclose(a[ent][0], b[ent][0])
        np.testing.assert_allclose(np.asarray(a[ent][1], float), np.asarray(b[ent][1], float), equal_nan=True)
    ta = temporal_columns(whole, "Points3D:positions")["/world/trail"][0]
    tb = temporal_columns(tmp_path / "blocks.rrd", "Points3D:positions")["/world/trail"][0]
    np.testing.assert_allclose(ta, tb)


def test_background_flush_reaches_the_file_without_further_appends(tmp_path: Path) -> None:
    out = tmp_path / "stall.rrd"
    s = RrdStream(out, target="sim", flush_period_s=0.2)
    try:
        s.append_block({"t_s": np.arange(50) * 1e-3, "thrust_n": np.full(50, 17.7)})
        deadline = time.monotonic() + 10.0
        n = 0
        while time.monotonic() < deadline:
            # the file may be mid-flush: the reader sees the complete frames written so far
            n = len(temporal_columns(out).get("/plots/control/thrust", ([], []))[0])
            assert n in (0, 50)  # one block, one chunk: never a partial block
            if n == 50:
                break
            time.sleep(0.1)
        assert n == 50
    finally:
        s.close()


def test_closed_stream_refuses_more_data(tmp_path: Path) -> None:
    s = RrdStream(tmp_path / "c.rrd", target="rig")
    s.append_block({"t_s": [0.0, 0.001], "euler_rad": np.zeros((2, 3))})
    s.close(exit_reason="watchdog")
    with pytest.raises(RecordingError):
        s.append_block({"t_s": [0.002]})
    times, rows = temporal_columns(tmp_path / "c.rrd", "TextLog:text")["/events"]
    assert rows[-1] == ["[exit] watchdog"] and times[-1] == pytest.approx(0.001)


def test_unknown_block_field_is_a_value_error(tmp_path: Path) -> None:
    with RrdStream(tmp_path / "u.rrd", target="sim") as s:
        with pytest.raises(ValueError, match="unknown"):
            s.append_block({"t_s": [0.0], "thrust": [1.0]})
        with pytest.raises(ValueError, match="shape"):
            s.append_block({"t_s": [0.0, 1.0], "torque_nm": np.zeros((2, 2))})
        s.append_events([Event(0.0, "arm", "armed")])


def test_stream_needs_a_file_or_a_sink() -> None:
    with pytest.raises(ValueError):
        RrdStream(None, target="sim")
    with pytest.raises(ValueError):
        RrdStream("x.rrd", target="boat")

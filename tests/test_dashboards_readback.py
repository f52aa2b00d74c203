"""Reading recordings that are being written or were cut off: every complete frame, never a raise."""

from __future__ import annotations

import functools
import struct
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dashboards.readback import (
    FOOTER_TRAILER_BYTES,
    FRAME_HEADER_BYTES,
    STREAM_HEADER_BYTES,
    RecordingReadError,
    open_recording,
    scan_rrd,
    temporal_columns,
)
from dashboards.record import RrdStream

THRUST = "/plots/control/thrust"


def _recording(path: Path, blocks: int = 3, rows: int = 20) -> Path:
    """A small closed recording: ``blocks`` flushed blocks of ``rows`` thrust samples each."""
    with RrdStream(path, target="sim", flush_period_s=10.0) as s:
        for b in range(blocks):
            t = (np.arange(rows) + b * rows) * 1e-3
            s.append_block({"t_s": t, "thrust_n": np.full(rows, 10.0 + b)})
            s.flush()
    return path


def _frame_ends(data: bytes) -> tuple[list[int], int]:
    """Offsets where each data frame ends, and where the End (footer) frame starts."""
    off, ends = STREAM_HEADER_BYTES, []
    while True:
        kind, length = struct.unpack_from("<QQ", data, off)
        if kind == 0:
            return ends, off
        off += FRAME_HEADER_BYTES + length
        ends.append(off)


@functools.cache
def _closed_bytes() -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        return _recording(Path(tmp) / "closed.rrd").read_bytes()


@pytest.fixture(scope="module")
def closed() -> bytes:
    return _closed_bytes()


def test_a_closed_recording_is_read_in_place_and_whole(closed: bytes, tmp_path: Path) -> None:
    path = tmp_path / "c.rrd"
    path.write_bytes(closed)
    ext = scan_rrd(path)
    assert ext.finished and ext.ignored_bytes == 0 and ext.complete_bytes == len(closed)
    with open_recording(path) as (stream, ext2):
        assert stream is not None and ext2 == ext
    assert len(temporal_columns(path)[THRUST][0]) == 60


@pytest.mark.slow
def test_truncation_at_every_offset_of_the_tail_returns_the_complete_prefix(
    closed: bytes, tmp_path: Path
) -> None:
    ends, end_frame = _frame_ends(closed)
    # every byte of the last two data frames, a stride through the manifest, every trailer byte
    tail_start = ends[-3]
    cuts = list(range(tail_start, end_frame + FRAME_HEADER_BYTES + 1))
    cuts += list(range(end_frame + FRAME_HEADER_BYTES, len(closed) - FOOTER_TRAILER_BYTES, 997))
    cuts += list(range(len(closed) - FOOTER_TRAILER_BYTES, len(closed) + 1))
    (tmp_path / "full.rrd").write_bytes(closed)
    full = temporal_columns(tmp_path / "full.rrd")
    path = tmp_path / "torn.rrd"
    last_rows = -1
    for cut in cuts:
        path.write_bytes(closed[:cut])
        ext = scan_rrd(path)
        expect = max([e for e in ends if e <= cut], default=STREAM_HEADER_BYTES)
        if cut == len(closed):
            expect = cut
        assert ext.complete_bytes == expect, cut
        assert ext.ignored_bytes == cut - expect
        assert ext.finished == (cut == len(closed))
        cols = temporal_columns(path)  # never raises
        rows = len(cols.get(THRUST, ([], []))[0])
        assert rows >= last_rows, f"cut at {cut} lost rows a shorter cut had"
        last_rows = rows
        if cut >= ends[-1]:
            # all data frames are complete: the same series as the closed file
            np.testing.assert_array_equal(cols[THRUST][0], full[THRUST][0])
    assert last_rows == 60


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    block_rows=st.lists(st.integers(1, 60), min_size=1, max_size=4),
    cut_frac=st.floats(0.0, 1.0),
    zero_tail=st.booleans(),
)
def test_any_cut_of_any_recording_reads_whole_blocks_and_never_raises(
    tmp_path: Path, block_rows: list[int], cut_frac: float, zero_tail: bool
) -> None:
    path = tmp_path / "r.rrd"
    with RrdStream(path, target="sim", flush_period_s=10.0) as s:
        t0 = 0
        for n in block_rows:
            s.append_block({"t_s": (np.arange(n) + t0) * 1e-3, "thrust_n": np.full(n, 1.0)})
            s.flush()
            t0 += n
    data = path.read_bytes()
    cut = int(cut_frac * len(data))
    if zero_tail:  # a crash after complete frames, the file system left zero-filled blocks behind
        cut = max([e for e in _frame_ends(data)[0] if e <= cut], default=STREAM_HEADER_BYTES)
        path.write_bytes(data[:cut] + bytes(4096))
    else:
        path.write_bytes(data[:cut])
    ext = scan_rrd(path)
    assert ext.complete_bytes <= cut and ext.ignored_bytes == ext.file_bytes - ext.complete_bytes
    rows = len(temporal_columns(path).get(THRUST, ([], []))[0])
    assert rows in np.cumsum([0, *block_rows])  # whole flushed blocks, in order, never a raise


def test_a_file_that_is_not_a_recording_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "notes.rrd"
    path.write_bytes(b"hello, this is not rerun")
    with pytest.raises(RecordingReadError, match="notes.rrd"):
        scan_rrd(path)


def test_an_empty_or_half_headed_file_reads_as_empty(tmp_path: Path) -> None:
    for content in (b"", b"RR", b"RRF2\x00"):
        path = tmp_path / "e.rrd"
        path.write_bytes(content)
        ext = scan_rrd(path)
        assert ext.frames == 0 and ext.complete_bytes == (0 if len(content) < 12 else 12)

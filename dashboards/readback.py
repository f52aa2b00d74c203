"""Read a bench recording back through Rerun's own reader, also while it is being written.

A recording that is still being flushed (the live recorder, ``bench view`` on a running flight) or
that was cut off by a crash ends in a *torn tail*: a frame whose header promises more bytes than
the file holds. Rerun's reader raises on it. :func:`open_recording` walks the RRD framing first,
keeps every complete frame, and hands Rerun only that prefix, reporting how many bytes it left out.

The framing (rerun ≥ 0.23, ``RRF2``): a 12-byte stream header (magic, writer version, options),
then messages of a 16-byte header (kind: u64 LE, payload length: u64 LE) and the payload. Kind 0
(``End``) carries the chunk manifest and is followed by a 32-byte trailer ending in ``RRF2FOOT``
and a u32 version; kinds 1-3 are data (store info, Arrow chunks, blueprint activation). Streams
may be concatenated.
"""

from __future__ import annotations

import os
import struct
import tempfile
import warnings
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rerun.chunk import LazyChunkStream, RrdReader

from dashboards import paths as P

STREAM_MAGIC = b"RRF2"
STREAM_HEADER_BYTES = 12
FRAME_HEADER_BYTES = 16
FOOTER_MAGIC = b"RRF2FOOT"
FOOTER_TRAILER_BYTES = 32
_KIND_END = 0
_DATA_KINDS = frozenset({1, 2, 3})  # SetStoreInfo, ArrowMsg, BlueprintActivationCommand


class RecordingReadError(ValueError):
    """The file is not an RRD recording at all (wrong magic, unknown framing)."""


@dataclass(frozen=True)
class RrdExtent:
    """What of a recording file can be read.

    Attributes
    ----------
    file_bytes : int
        Size of the file when it was scanned [B].
    complete_bytes : int
        Length of the prefix made of complete frames [B] (what the reader is given).
    frames : int
        Complete data frames (store info, chunks, blueprint commands) in that prefix.
    finished : bool
        The last stream ends with its footer (a closed recording, not a live or crashed one).
    """

    file_bytes: int
    complete_bytes: int
    frames: int
    finished: bool

    @property
    def ignored_bytes(self) -> int:
        """Bytes past the last complete frame [B]: a torn tail, 0 for a clean file."""
        return self.file_bytes - self.complete_bytes


def scan_rrd(path: Path | str) -> RrdExtent:
    """Walk the RRD framing of ``path`` and find the prefix of complete frames.

    Never raises on a short, torn or zero-padded tail: the scan stops at the first frame that is
    incomplete or not RRD framing. Bytes that are not RRD framing at the start of the file raise
    :class:`RecordingReadError` (naming the file).

    Examples
    --------
    >>> ext = scan_rrd("runs/session/recorder/run.rrd")          # doctest: +SKIP
    >>> ext.ignored_bytes, ext.finished                           # doctest: +SKIP
    (0, True)
    """
    p = Path(path)
    with open(p, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        return _scan(fh, size, p)


def _scan(fh: Any, size: int, path: Path) -> RrdExtent:
    off = 0
    good = 0  # end of the last complete frame (or stream header / footer)
    frames = 0
    finished = False
    while off < size:
        fh.seek(off)
        head = fh.read(FRAME_HEADER_BYTES)
        if head[:4] == STREAM_MAGIC and not head.startswith(FOOTER_MAGIC):
            if len(head) < STREAM_HEADER_BYTES:
                break
            off += STREAM_HEADER_BYTES
            good, finished = off, False
            continue
        if off == 0:
            if len(head) < 4 and STREAM_MAGIC.startswith(head):
                break  # the writer has not finished the magic yet
            raise RecordingReadError(f"{path}: not an RRD recording (starts with {head[:4]!r})")
        if len(head) < FRAME_HEADER_BYTES:
            break
        kind, length = struct.unpack("<QQ", head)
        end = off + FRAME_HEADER_BYTES + length
        if kind == _KIND_END:
            trailer_end = end + FOOTER_TRAILER_BYTES
            if trailer_end > size:
                break  # manifest or trailer torn: the data frames before it stay readable
            fh.seek(end)
            if fh.read(FOOTER_TRAILER_BYTES)[20:28] != FOOTER_MAGIC:
                break  # not a real footer (e.g. zero-filled blocks after a power loss)
            off = good = trailer_end
            finished = True
            continue
        if kind not in _DATA_KINDS or end > size:
            break
        off = good = end
        frames += 1
    return RrdExtent(file_bytes=size, complete_bytes=good, frames=frames, finished=finished)


@contextmanager
def open_recording(path: Path | str) -> Iterator[tuple[LazyChunkStream | None, RrdExtent]]:
    """The chunk stream of the first recording store in ``path``'s complete frames, and the extent.

    A finished recording is read in place. Anything else (live, crashed) is snapshotted: its
    complete-frame prefix is copied to a temporary file that lives as long as the context, so a
    writer appending meanwhile can never tear what the reader sees. The stream is None while the
    prefix holds no recording store yet (a file just created). Rerun's "no footer" warning is
    replaced by ``RrdExtent.finished``.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    RecordingReadError
        ``path`` is not an RRD recording.

    Examples
    --------
    >>> with open_recording("runs/live/recorder/run.rrd") as (chunks, extent):   # doctest: +SKIP
    ...     n = 0 if chunks is None else len(chunks.to_chunks())
    """
    p = Path(path)
    with open(p, "rb") as fh:
        ext = _scan(fh, os.fstat(fh.fileno()).st_size, p)
        if ext.finished and ext.ignored_bytes == 0:
            yield _first_recording(p, ext), ext
            return
        with tempfile.TemporaryDirectory(prefix="rrd-prefix-") as tmp:
            snap = Path(tmp) / p.name
            fh.seek(0)
            with open(snap, "wb") as out:
                _copy_prefix(fh, out, ext.complete_bytes)
            yield _first_recording(snap, ext), ext


def _first_recording(path: Path, ext: RrdExtent) -> LazyChunkStream | None:
    if ext.frames == 0:
        return None
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*no footer", category=Warning)
        reader = RrdReader(path)
    return reader.stream() if reader.recordings() else None


def _copy_prefix(src: Any, dst: Any, n: int) -> None:
    left = n
    while left > 0:
        buf = src.read(min(left, 1 << 20))
        if not buf:
            raise RecordingReadError(f"{src.name}: shrank while being read")
        dst.write(buf)
        left -= len(buf)


def temporal_columns(
    path: Path | str, component: str = "Scalars:scalars"
) -> dict[str, tuple[NDArray[np.float64], list[Any]]]:
    """Every temporal series holding ``component``, as entity path -> (sim_time [s], values).

    Samples are sorted by ``sim_time`` (stable), across all chunks of the entity. A live or
    crashed recording yields its complete frames (see :func:`open_recording`).
    """
    times: dict[str, list[float]] = defaultdict(list)
    values: dict[str, list[Any]] = defaultdict(list)
    with open_recording(path) as (stream, _):
        for chunk in [] if stream is None else stream.to_chunks():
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
    with open_recording(path) as (stream, _):
        return set() if stream is None else {c.entity_path for c in stream.to_chunks()}

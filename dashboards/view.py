"""Open recordings in the Rerun viewer: served web viewer (headless default), native window, or gRPC only.

The viewer always runs as a child process of the real ``rerun`` binary (not the Python wrapper
script, which would leave the binary orphaned when stopped), in its own process group, bound to
127.0.0.1, and is stopped by :meth:`ViewerHandle.stop` (also at interpreter exit), so nothing is
left behind. ``compare=True`` merges two or more runs into one recording with every entity path
prefixed by the run label and ships the comparison blueprint next to it.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import weakref
import webbrowser
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import rerun as rr
from rerun.chunk import Chunk

from dashboards import paths as P
from dashboards.blueprint import build_blueprint
from dashboards.readback import open_recording
from dashboards.record import APPLICATION_ID, series_colors

Mode = Literal["auto", "web", "native", "none"]


class ViewerError(RuntimeError):
    """The viewer process could not be started (missing binary, port in use, crash at start-up)."""


def rerun_binary() -> str:
    """Path of the real ``rerun`` executable (``RERUN_CLI_PATH`` overrides; else the wheel's binary)."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return override
    try:
        # lazy: optional, looked up only when RERUN_CLI_PATH is unset
        import rerun_cli

        bundled = Path(rerun_cli.__file__).resolve().parent / "rerun"
        if bundled.exists():
            return str(bundled)
    except ImportError:  # pragma: no cover - the wheel always ships it
        pass
    found = shutil.which("rerun")
    if found is None:
        raise ViewerError("rerun executable not found (install rerun-sdk or set RERUN_CLI_PATH)")
    return found


def viewer_env() -> dict[str, str]:
    """Environment for viewer processes: inherits ours, with XDG_CONFIG_HOME kept in the project."""
    env = dict(os.environ)
    env.setdefault("XDG_CONFIG_HOME", str(Path(__file__).resolve().parent.parent / ".config"))
    return env


def optimize_rrd(path: Path, timeout_s: float = 60.0) -> bool:
    """Compact a finished recording's chunks in place (``rerun rrd optimize``).

    A live recording is written block by block, in many small chunks; optimized, it loads like an
    in-process one. Returns False, the file untouched, if rerun fails or times out.
    """
    tmp = path.with_name(f".{path.name}.optimized")
    try:
        r = subprocess.run(
            [rerun_binary(), "rrd", "optimize", str(path), "-o", str(tmp)],
            env=viewer_env(), capture_output=True, timeout=timeout_s, check=False,
        )  # fmt: skip
        if r.returncode != 0 or not tmp.exists():
            return False
        os.replace(tmp, path)
        return True
    except (OSError, subprocess.TimeoutExpired):
        return False
    finally:  # an interrupt too (a node's SIGTERM raises KeyboardInterrupt): no half file left
        tmp.unlink(missing_ok=True)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _port_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def web_url(web_port: int, grpc_port: int) -> str:
    """URL of a served web viewer connected to the gRPC proxy on ``grpc_port`` (both on 127.0.0.1)."""
    grpc = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    return f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(grpc, safe='')}"


_LIVE_HANDLES: weakref.WeakSet[ViewerHandle] = weakref.WeakSet()


@atexit.register
def _stop_all() -> None:  # pragma: no cover - exercised at interpreter exit
    for h in list(_LIVE_HANDLES):
        h.stop()


@dataclass(eq=False)
class ViewerHandle:
    """A running (or finished) viewer process. Use as a context manager or call :meth:`stop`."""

    url: str
    mode: str
    process: subprocess.Popen[bytes] | None
    files: list[Path]
    log_path: Path | None = None
    _tmpdir: Path | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.process is not None:
            _LIVE_HANDLES.add(self)  # stopped at interpreter exit if the caller forgets

    @property
    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def wait(self, timeout_s: float | None = None) -> int | None:
        """Wait for the viewer to exit (``None`` timeout = forever); returns its exit code or None."""
        if self.process is None:
            return None
        try:
            return self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout_s: float = 5.0) -> None:
        """Terminate the viewer's whole process group (SIGTERM, then SIGKILL) and clean temp files."""
        p = self.process
        if p is not None and p.poll() is None:
            for sig, wait_s in ((signal.SIGTERM, timeout_s), (signal.SIGKILL, timeout_s)):
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    p.wait(timeout=wait_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if p is not None and p.poll() is None:  # pragma: no cover - SIGKILL does not fail
            p.kill()
            p.wait(timeout=timeout_s)
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = None
        _LIVE_HANDLES.discard(self)

    def __enter__(self) -> ViewerHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def resolve_recordings(paths: Sequence[Path | str]) -> list[Path]:
    """Expand run directories into their ``*.rrd`` files (sorted); check every file exists.

    Raises
    ------
    FileNotFoundError
        A path does not exist, or a directory holds no ``.rrd`` file.
    """
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = sorted(p.glob("*.rrd"))
            if not found:
                raise FileNotFoundError(f"no .rrd recording in directory {p}")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise FileNotFoundError(f"recording {p} does not exist")
    if not out:
        raise FileNotFoundError("no recording given")
    return out


def _run_meta(path: Path) -> dict[str, str]:
    """The ``run`` recording properties (controller, target, ...) stored by the writer."""
    meta: dict[str, str] = {}
    newest = b""
    with open_recording(path) as (stream, _):
        props = None if stream is None else stream.filter(content="/__properties/run", is_static=True)
        chunks = [] if props is None else props.to_chunks()
    for chunk in chunks:
        for row in chunk.to_record_batch().to_pylist():
            row_id = bytes(row.pop("rerun.controls.RowId"))
            if row_id < newest:  # static data: the latest write wins (RowIds grow with time)
                continue
            newest = row_id
            for name, value in row.items():
                if value is not None:
                    meta[name.split(":")[-1]] = str(value[0] if isinstance(value, list) else value)
    return meta


def merge_for_compare(
    files: Sequence[Path],
    out_dir: Path,
    *,
    labels: Sequence[str] | None = None,
    application_id: str = APPLICATION_ID,
) -> tuple[Path, Path, list[str]]:
    """Merge runs into one recording under ``/<label>/...`` plus the comparison blueprint.

    Labels default to each run's controller name (from its recording properties), else the file
    stem; duplicates get ``_2``, ``_3`` suffixes. Series are restyled with one hue family per run
    and names prefixed by the label.

    Returns
    -------
    (merged .rrd, blueprint .rbl, labels)
    """
    if len(files) < 2:
        raise ValueError(f"compare needs at least two recordings, got {len(files)}")
    metas = [_run_meta(f) for f in files]
    if labels is None:
        raw = [m.get("controller") or f.stem for m, f in zip(metas, files, strict=True)]
        seen: dict[str, int] = {}
        labels = []
        for lb in raw:
            lb = "".join(c if c.isalnum() or c in "_-" else "_" for c in lb) or "run"
            seen[lb] = seen.get(lb, 0) + 1
            labels.append(lb if seen[lb] == 1 else f"{lb}_{seen[lb]}")
    if len(labels) != len(files) or len(set(labels)) != len(labels):
        raise ValueError(f"need one distinct label per recording, got {list(labels)}")
    targets = {m.get("target", "sim") for m in metas}
    target = targets.pop() if len(targets) == 1 else "sim"
    out_dir.mkdir(parents=True, exist_ok=True)
    merged = out_dir / "compare.rrd"
    blueprint_path = out_dir / "compare.rbl"
    rec = rr.RecordingStream(application_id, recording_id=f"compare-{'-'.join(labels)}")
    blueprint = build_blueprint(target, compare=True, labels=labels)
    rec.set_sinks(rr.FileSink(merged), default_blueprint=blueprint)
    rec.log("/", rr.ViewCoordinates.FRD, static=True)
    for run_index, (label, path) in enumerate(zip(labels, files, strict=True)):
        root = P.root_for(label)

        def prefix(chunk: Chunk, root: str = root) -> Chunk:
            return chunk.with_entity_path(root + chunk.entity_path)

        with open_recording(path) as (stream, _):  # a live or cut-off run: its complete frames
            if stream is not None:
                rr.send_chunks(stream.drop(content="/__properties/**").map(prefix), recording=rec)
        for ent, names in P.PLOT_SERIES.items():
            shown = [f"{label}: {n}" for n in names]
            rec.log(
                P.rooted(root, ent),
                rr.SeriesLines(names=shown, colors=series_colors(names, run_index), widths=1.5),
                static=True,
            )
    rec.flush(timeout_sec=60.0)
    rr.disconnect(recording=rec)
    blueprint.save(application_id, blueprint_path)
    return merged, blueprint_path, list(labels)


def _die_with_parent() -> None:  # runs in the child between fork and exec
    # the viewer goes when the process that started it goes, even on SIGKILL (never an orphan
    # still serving under PID 1)
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def start_viewer_process(
    cmd: list[str], ports: Sequence[int], log_path: Path, startup_timeout_s: float
) -> subprocess.Popen[bytes]:
    """Start ``cmd`` in its own process group (output to ``log_path``); wait until ``ports`` listen.

    Raises
    ------
    ViewerError
        The process exits during start-up or does not listen within ``startup_timeout_s`` [s].
    """
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            cmd,
            env=viewer_env(),
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=_die_with_parent,
        )
    deadline = time.monotonic() + startup_timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            tail = log_path.read_text(errors="replace")[-2000:]
            raise ViewerError(f"viewer exited with code {proc.returncode} at start-up:\n{tail}")
        if all(_port_open(p) for p in ports):
            return proc
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    raise ViewerError(
        f"viewer did not listen on {list(ports)} within {startup_timeout_s} s (log: {log_path})"
    )


def view(
    paths: Sequence[Path | str],
    *,
    mode: Mode = "auto",
    compare: bool = False,
    port: int | None = None,
    open_browser: bool = False,
    block: bool = True,
    labels: Sequence[str] | None = None,
    timeout_s: float | None = None,
    startup_timeout_s: float = 30.0,
    application_id: str = APPLICATION_ID,
) -> ViewerHandle:
    """Open recordings (files or run directories containing ``*.rrd``) in the dashboard layout.

    Parameters
    ----------
    paths : sequence of Path
        ``.rrd`` files and/or run directories.
    mode : {"auto", "web", "native", "none"}
        ``web``: serve the Rerun web viewer + gRPC proxy on 127.0.0.1 and print the URL;
        ``native``: open a desktop window (needs ``DISPLAY``/``WAYLAND_DISPLAY``);
        ``none``: serve the recordings over gRPC only (connect with ``rerun <url>``);
        ``auto`` (default): native if a display is available, else web.
    compare : bool
        Merge the runs (at least two) into one recording, entity paths prefixed by run label.
    port : int, optional
        Web viewer HTTP port (web) or gRPC port (native, none); default: a free port.
    open_browser : bool
        Web mode: also open the URL in the default browser.
    block : bool
        Wait until the viewer exits (Ctrl-C or ``timeout_s``), then stop it; else return at once
        with a running handle (call ``stop()``; stopped at interpreter exit anyway).
    labels : sequence of str, optional
        Compare mode run labels (default: controller names).
    timeout_s : float, optional
        With ``block``: stop the viewer after this many seconds [s] (tests, scripts).
    startup_timeout_s : float
        How long to wait for the viewer to listen [s].
    application_id : str
        Rerun application id used for the comparison blueprint.

    Returns
    -------
    ViewerHandle
        ``url`` is the address to open (web), or the gRPC URL (none/native).

    Raises
    ------
    FileNotFoundError, ValueError, ViewerError

    Examples
    --------
    >>> h = view(["runs/hover"], mode="web", block=False)   # doctest: +SKIP
    >>> print(h.url); h.stop()                                # doctest: +SKIP
    """
    if mode not in ("auto", "web", "native", "none"):
        raise ValueError(f"mode={mode!r}; expected 'auto', 'web', 'native' or 'none'")
    if port is not None and not (1 <= port <= 65535):
        raise ValueError(f"port={port} outside [1, 65535]")
    files = resolve_recordings(paths)
    if mode == "auto":
        mode = "native" if (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) else "web"
    tmpdir = Path(tempfile.mkdtemp(prefix="bench-view-"))
    try:
        load: list[str] = [str(f) for f in files]
        if compare:
            merged, rbl, _ = merge_for_compare(files, tmpdir, labels=labels, application_id=application_id)
            load = [str(rbl), str(merged)]
        exe = rerun_binary()
        log_path = tmpdir / "viewer.log"
        common = ["--bind", "127.0.0.1", "--hide-welcome-screen"]
        if mode == "web":
            web_port = port or free_port()
            grpc_port = free_port()
            cmd = [exe, "--serve-web", *common, "--port", str(grpc_port), "--web-viewer-port", str(web_port)]
            proc = start_viewer_process([*cmd, *load], [grpc_port, web_port], log_path, startup_timeout_s)
            url = web_url(web_port, grpc_port)
        elif mode == "none":
            grpc_port = port or free_port()
            cmd = [exe, "--serve-grpc", *common, "--port", str(grpc_port)]
            proc = start_viewer_process([*cmd, *load], [grpc_port], log_path, startup_timeout_s)
            url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        else:
            grpc_port = port or free_port()
            cmd = [exe, *common, "--port", str(grpc_port)]
            proc = start_viewer_process([*cmd, *load], [grpc_port], log_path, startup_timeout_s)
            url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    except BaseException:
        shutil.rmtree(tmpdir, ignore_errors=True)
        raise
    handle = ViewerHandle(url=url, mode=mode, process=proc, files=files, log_path=log_path, _tmpdir=tmpdir)
    if block:  # a caller that does not block prints the handle's URL itself (bench view)
        print(f"[view] {mode} viewer: {url}", file=sys.stderr, flush=True)
    if mode == "web" and open_browser:
        webbrowser.open(url)
    if block:
        try:
            handle.wait(timeout_s)
        except KeyboardInterrupt:
            pass
        finally:
            handle.stop()
    return handle

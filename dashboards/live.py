"""Live streaming for ``bench up --view``: a served web viewer on 127.0.0.1 fed by an :class:`RrdStream`.

The gRPC server runs inside this process (``rr.GrpcServerSink`` bound to 127.0.0.1) and buffers
up to ``server_memory_limit`` for viewers that connect late (beyond that, the *viewer's* oldest
data are dropped, never the file's). The web viewer's HTTP server is a child ``rerun`` process
bound to 127.0.0.1 that only serves the viewer page. Logging never waits for a viewer: with no
browser attached the stream keeps writing the ``.rrd`` file as usual.
"""

from __future__ import annotations

import tempfile
import webbrowser
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import rerun as rr

from dashboards.record import RrdStream
from dashboards.view import ViewerHandle, free_port, rerun_binary, start_viewer_process, web_url


class LiveView(NamedTuple):
    """What :func:`start_live_view` returns; unpacks as ``url, stream = start_live_view(...)``."""

    url: str
    stream: RrdStream
    viewer: ViewerHandle


def start_live_view(
    path: Path | str | None,
    *,
    target: str,
    web_port: int | None = None,
    grpc_port: int | None = None,
    open_browser: bool = False,
    server_memory_limit: str = "25%",
    startup_timeout_s: float = 30.0,
    **stream_kwargs: Any,
) -> LiveView:
    """Start a served web viewer on 127.0.0.1 and return its URL and a recording stream into it.

    Parameters
    ----------
    path : Path | str | None
        ``.rrd`` file the stream also writes (recommended; None = viewer only).
    target : str
        ``"sim"``, ``"rig"`` or ``"flight"`` (layout).
    web_port, grpc_port : int, optional
        HTTP port of the web viewer and port of the gRPC server (default: free ports).
    open_browser : bool
        Open the URL in the default browser.
    server_memory_limit : str
        Buffer of the in-process gRPC server for late viewers (Rerun syntax, e.g. ``"2GiB"``).
    startup_timeout_s : float
        How long to wait for the web viewer process to listen [s].
    **stream_kwargs
        Passed to :class:`~dashboards.record.RrdStream` (scenario, controller, geometry, ...).

    Returns
    -------
    LiveView
        ``(url, stream, viewer)``. ``stream.close()`` ends the recording (the in-process gRPC
        server stops with it); ``viewer.stop()`` stops the web viewer process.

    Examples
    --------
    >>> url, stream, viewer = start_live_view("runs/live.rrd", target="sim")  # doctest: +SKIP
    >>> stream.append_block(block); stream.close("completed"); viewer.stop()  # doctest: +SKIP
    """
    grpc_port = grpc_port or free_port()
    web_port = web_port or free_port()
    server = rr.GrpcServerSink(bind_ip="127.0.0.1", port=grpc_port, server_memory_limit=server_memory_limit)
    extra: Sequence[Any] = [server, *stream_kwargs.pop("sinks", ())]
    stream = RrdStream(path, target=target, sinks=extra, **stream_kwargs)
    tmpdir = Path(tempfile.mkdtemp(prefix="bench-live-"))
    grpc_url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    try:
        cmd = [
            rerun_binary(),
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--web-viewer-port",
            str(web_port),
            grpc_url,
        ]
        proc = start_viewer_process(cmd, [web_port], tmpdir / "viewer.log", startup_timeout_s)
    except BaseException:
        stream.close()
        raise
    url = web_url(web_port, grpc_port)
    viewer = ViewerHandle(
        url=url, mode="web", process=proc, files=[], log_path=tmpdir / "viewer.log", _tmpdir=tmpdir
    )
    if open_browser:
        webbrowser.open(url)
    return LiveView(url, stream, viewer)

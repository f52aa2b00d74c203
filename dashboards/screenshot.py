"""Screenshot of the served web viewer, taken with headless Chromium over the DevTools protocol.

Not part of the test suite: it needs the Debian ``chromium`` package and the viewer takes tens of
seconds to compile and render in software (SwiftShader). Run by hand::

    XDG_CONFIG_HOME=$PWD/.config .venv/bin/python tools/screenshot_viewer.py [run.rrd] \
        [--out docs/img/dashboard.png] [--wait-s 40]

Without a recording it writes a 20 s synthetic flight first. Steps: ``view(mode="web")`` on a
free loopback port, Chromium ``--headless --remote-debugging-port`` on the viewer URL, wait
``--wait-s`` seconds, ``Page.captureScreenshot``, stop Chromium and the viewer. The DevTools
WebSocket client is a minimal standard-library one (no extra dependency).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

from dashboards.record import write_rrd
from dashboards.synthetic import synthetic_runlog
from dashboards.view import free_port, view

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
)


class _DevTools:
    """Just enough of RFC 6455 to send DevTools commands and read their replies (text frames)."""

    def __init__(self, ws_url: str, timeout_s: float = 60.0) -> None:
        rest = ws_url.removeprefix("ws://")
        hostport, path = rest.split("/", 1)
        host, port = hostport.split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        req = (
            f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        self.sock.sendall(req.encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("DevTools closed the connection during the handshake")
            head += chunk
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"DevTools handshake failed: {head[:200]!r}")
        self._buf = head.split(b"\r\n\r\n", 1)[1]
        self._id = 0

    def _recv_exact(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                raise ConnectionError("DevTools connection closed")
            self._buf += chunk
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _send(self, text: str) -> None:
        payload = text.encode()
        mask = os.urandom(4)
        n = len(payload)
        if n < 126:
            header = struct.pack("!BB", 0x81, 0x80 | n)
        elif n < 1 << 16:
            header = struct.pack("!BBH", 0x81, 0x80 | 126, n)
        else:
            header = struct.pack("!BBQ", 0x81, 0x80 | 127, n)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(header + mask + masked)

    def _recv_message(self) -> str:
        data = b""
        while True:
            b0, b1 = self._recv_exact(2)
            n = b1 & 0x7F
            if n == 126:
                (n,) = struct.unpack("!H", self._recv_exact(2))
            elif n == 127:
                (n,) = struct.unpack("!Q", self._recv_exact(8))
            data += self._recv_exact(n)
            if b0 & 0x80:  # FIN
                return data.decode()

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._id += 1
        self._send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self._recv_message())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"DevTools {method}: {msg['error']}")
                result: dict[str, Any] = msg.get("result", {})
                return result

    def close(self) -> None:
        self.sock.close()


def screenshot(
    rrd: Path,
    out: Path,
    *,
    wait_s: float = 40.0,
    width: int = 1600,
    height: int = 1000,
    chromium: str = "chromium",
) -> Path:
    """Serve ``rrd`` in the web viewer, load it in headless Chromium, save a PNG to ``out``."""
    exe = shutil.which(chromium)
    if exe is None:
        raise FileNotFoundError("chromium not found (Debian: apt-get install -y chromium)")
    handle = view([rrd], mode="web", block=False)
    user_dir = tempfile.mkdtemp(prefix="bench-chromium-")
    port = free_port()
    proc = subprocess.Popen(
        [
            exe,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={user_dir}",
            f"--remote-debugging-port={port}",
            f"--window-size={width},{height}",
            handle.url,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 30.0
        ws_url = None
        while ws_url is None:
            if time.monotonic() > deadline:
                raise TimeoutError("chromium DevTools did not come up")
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=2) as r:
                    pages = [p for p in json.load(r) if p.get("type") == "page"]
                ws_url = pages[0]["webSocketDebuggerUrl"] if pages else None
            except OSError:
                pass
            time.sleep(0.3)
        time.sleep(wait_s)  # the viewer compiles its wasm and renders in software
        dev = _DevTools(ws_url)
        try:
            png = dev.call("Page.captureScreenshot", format="png")["data"]
        finally:
            dev.close()
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(base64.b64decode(png))
        return out
    finally:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        shutil.rmtree(user_dir, ignore_errors=True)
        handle.stop()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Screenshot the Rerun web viewer with headless Chromium.")
    ap.add_argument("rrd", nargs="?", type=Path, help="recording (default: a synthetic 20 s flight)")
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent.parent / "docs/img/dashboard.png"
    )
    ap.add_argument("--wait-s", type=float, default=40.0, help="time to let the viewer render [s]")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        rrd = args.rrd
        if rrd is None:
            rrd = write_rrd(synthetic_runlog(20.0, 500.0), Path(tmp) / "synthetic.rrd")
        print(screenshot(rrd, args.out, wait_s=args.wait_s))


if __name__ == "__main__":
    main()

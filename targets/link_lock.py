"""One flight per hardware link on this host: an exclusive ``flock`` per link, held by the plant node.

Two runs on the same rig or vehicle (a user's ``bench up`` beside a ``bench serve`` job, two
terminals) would fight over one serial port or UDP socket and could command the hardware from two
controllers. The plant node takes the link's lock before it opens the link and holds it until it
has disarmed and closed it; a second one is refused at once, naming the holder. The kernel releases
a ``flock`` when its process dies, so a crash never leaves the link locked.

Lock files live in ``$BENCH_LOCK_DIR`` (default ``/run/lock/multirotor-bench`` when writable, else
the temporary directory), one per link: the serial device (``/dev/ttyACM0``, whatever URL form
names it) or the UDP port.
"""

from __future__ import annotations

import fcntl
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from targets.hardware import HardwareError


class LinkBusy(HardwareError):
    """Another process flies this link."""


def lock_dir() -> Path:
    env = os.environ.get("BENCH_LOCK_DIR")
    if env:
        return Path(env)
    run = Path("/run/lock")
    base = run if run.is_dir() and os.access(run, os.W_OK) else Path(tempfile.gettempdir())
    return base / "multirotor-bench"


def link_id(url: str) -> str:
    """What the lock is on: the device of a serial URL, the port of a UDP/TCP one, else the URL."""
    dev = re.search(r"(/dev/[A-Za-z0-9_./-]+?)(?:[:,]\d+)?$", url)
    if dev:
        return os.path.realpath(dev.group(1))  # /dev/serial/by-id/... and /dev/ttyACM0 are one link
    port = re.search(r"^(udp|tcp)\w*:(?://)?[^:]*:(\d+)$", url)
    if port:
        return f"{port.group(1)}-port-{port.group(2)}"
    return url


@dataclass
class LinkLock:
    """A held link lock (release it, or let the process end)."""

    link: str
    path: Path
    fd: int

    def release(self) -> None:
        if self.fd >= 0:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = -1


def hold_link(url: str) -> LinkLock:
    """Take the link's lock, or raise :class:`LinkBusy` naming the process that holds it."""
    link = link_id(url)
    d = lock_dir()
    d.mkdir(parents=True, exist_ok=True)
    path = d / (re.sub(r"[^A-Za-z0-9_.-]", "_", link.strip("/")) + ".lock")
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except PermissionError:  # another user's lock file: that user flies (or flew) this link
        raise LinkBusy(f"{link} is locked by another user ({path})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except (BlockingIOError, PermissionError):
        holder = os.pread(fd, 256, 0).decode("utf-8", "replace").strip() or "another process"
        os.close(fd)
        raise LinkBusy(f"{link} is in use by {holder} (one flight per link: {path})") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} ({_cmdline()})".encode()[:250], 0)
    return LinkLock(link, path, fd)


def _cmdline() -> str:
    try:
        raw = Path(f"/proc/{os.getpid()}/cmdline").read_bytes()
    except OSError:
        return "?"
    return raw.replace(b"\0", b" ").decode("utf-8", "replace").strip()[:200]

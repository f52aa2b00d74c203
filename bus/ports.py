"""Unique free loopback ports for the bench's own sessions (``bench up``'s loopback mesh, an
emulator's UDP link) and for the tests, safe across concurrent runs and pytest-xdist workers.

A port handed out to a child process is bound only when that process has started (a second or
more later), so a port the kernel picked (bind to port 0, close) can meanwhile be given to any
other socket: another run's listener, or the source port of any outgoing connection. Measured: a
fresh-clone CI run had a service job's controller node fail with "Address already in use". So a
port is handed out only if (1) it lies below the kernel's ephemeral range (no outgoing connection
of any process is given it in the meantime), (2) it can be bound on 127.0.0.1 right now, and
(3) this process atomically created its lock file ``$TMPDIR/multirotor-bench-ports/<port>.lock``
(``O_CREAT | O_EXCL``). Lock files hold the owner's pid and are removed when that process exits;
locks of dead processes, or older than :data:`STALE_S`, are reclaimed. Standard library only.
Usage::

    from bus.ports import free_port
    port = free_port()
"""

from __future__ import annotations

import atexit
import contextlib
import os
import random
import socket
import tempfile
import time
from pathlib import Path

#: Directory shared by every bench and test process of this machine.
LOCK_DIR = Path(tempfile.gettempdir()) / "multirotor-bench-ports"
#: Port range searched; below Linux's default ephemeral range (32768-60999).
PORT_MIN, PORT_MAX = 20000, 32000
#: A lock older than this [s] is stale even if its pid is alive (pid reuse, forgotten runs).
STALE_S = 3600.0

_mine: set[int] = set()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _reclaim_if_stale(lock: Path) -> bool:
    try:
        pid = int(lock.read_text().strip() or "0")
        age = time.time() - lock.stat().st_mtime
    except (OSError, ValueError):
        return False
    if pid != os.getpid() and (not _pid_alive(pid) or age > STALE_S):
        with contextlib.suppress(FileNotFoundError):
            lock.unlink()
        return True
    return False


def _bindable(port: int) -> bool:
    """Both TCP and UDP can bind ``127.0.0.1:port`` now (Zenoh uses TCP, MAVLink tests UDP)."""
    for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


def _try_lock(port: int) -> bool:
    lock = LOCK_DIR / f"{port}.lock"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if not _reclaim_if_stale(lock):
                return False
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        return True
    return False


def free_port() -> int:
    """Return a loopback port (TCP and UDP) no other bench or test process holds, free right now.

    The port stays reserved for this process until it exits (ports are cheap: each run or test
    takes new ones rather than reusing, which also avoids TIME_WAIT surprises).

    Raises
    ------
    RuntimeError
        No port could be reserved in :data:`PORT_MIN`..:data:`PORT_MAX`.
    """
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    for _ in range(500):
        port = rng.randrange(PORT_MIN, PORT_MAX)
        if port in _mine or not _try_lock(port):
            continue
        if _bindable(port):
            _mine.add(port)
            return port
        release(port)  # taken by something outside the test suite
    raise RuntimeError(f"no free loopback port could be reserved in {PORT_MIN}..{PORT_MAX}")


def release(port: int) -> None:
    """Give ``port`` back (normally done automatically at process exit)."""
    _mine.discard(port)
    lock = LOCK_DIR / f"{port}.lock"
    with contextlib.suppress(OSError):
        if lock.read_text().strip() == str(os.getpid()):
            lock.unlink()


@atexit.register
def _release_all() -> None:
    for port in list(_mine):
        release(port)


__all__ = ["LOCK_DIR", "PORT_MAX", "PORT_MIN", "free_port", "release"]

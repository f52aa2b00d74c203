"""bus/ports.py: ports are unique across concurrent processes and bindable when handed out."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

from bus import ports

HERE = Path(__file__).resolve().parent.parent  # the repository root, for the children
# Each child reserves 40 ports, reports them, and holds them until its stdin closes.
TAKE = (
    "import sys; sys.path.insert(0, {here!r}); from bus import ports; "
    "print(' '.join(str(ports.free_port()) for _ in range(40)), flush=True); sys.stdin.read()"
)


def test_concurrent_processes_never_get_the_same_port() -> None:
    mine = {ports.free_port() for _ in range(10)}
    code = TAKE.format(here=str(HERE))
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        for _ in range(3)
    ]
    try:
        sets = [set(map(int, p.stdout.readline().split())) for p in procs if p.stdout is not None]
    finally:
        for p in procs:
            p.communicate(timeout=60)
    assert all(len(s) == 40 for s in sets) and len(sets) == 3
    union = set().union(*sets)
    assert len(union) == 120 and not union & mine
    for port in mine:
        ports.release(port)


def test_handed_out_port_is_bindable_on_loopback() -> None:
    port = ports.free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", port))
    assert ports.PORT_MIN <= port < ports.PORT_MAX
    ports.release(port)


def test_lock_of_a_dead_process_is_reclaimed() -> None:
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    dead_pid = int(dead.stdout)
    ports.LOCK_DIR.mkdir(parents=True, exist_ok=True)
    port = ports.free_port()
    ports.release(port)
    lock = ports.LOCK_DIR / f"{port}.lock"
    lock.write_text(str(dead_pid))
    assert ports._try_lock(port)  # reclaimed: the owner is gone
    assert lock.read_text() == str(os.getpid())
    ports.release(port)
    assert not lock.exists()

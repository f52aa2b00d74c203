"""The tests' loopback ports: the bench's own allocator (``bus/ports.py``), so tests and the runs they
start never collide."""

from bus.ports import LOCK_DIR, PORT_MAX, PORT_MIN, free_port, release

__all__ = ["LOCK_DIR", "PORT_MAX", "PORT_MIN", "free_port", "release"]

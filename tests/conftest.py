"""Shared pytest fixtures of the bench test suite.

``tests/`` is on ``sys.path`` (pytest rootdir-relative import of this conftest), so test
modules may ``from ports import free_port`` directly, or use the fixtures below.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from ports import free_port as _free_port
from ports import release


@pytest.fixture
def free_port() -> Iterator[Callable[[], int]]:
    """A factory of unique free loopback ports (``port = free_port()``), released after the test."""
    taken: list[int] = []

    def _take() -> int:
        port = _free_port()
        taken.append(port)
        return port

    yield _take
    for port in taken:
        release(port)

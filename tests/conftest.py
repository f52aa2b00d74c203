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


#: xdist group of the tests that fly a real-time loop (``@pytest.mark.realtime``).
REALTIME_GROUP = "realtime"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Real-time tests run one at a time, on one worker, first (``./test.sh`` passes ``--dist loadgroup``).

    Two real-time runs at once on this 2-core machine put two spinning plants, two controllers
    and two emulators at nice -10 on the same cores, and one of them misses its watchdog: a
    fresh-clone CI run ended the cancel test's rig job in the watchdog at 1.29 s, beside a
    flight test's real-time run (#13). Beside lockstep tests at nice 0 the loop keeps its
    deadlines. The group is one work unit; put first, it runs beside the rest of the suite
    instead of after it.
    """
    realtime = [item for item in items if item.get_closest_marker("realtime") is not None]
    for item in realtime:
        item.add_marker(pytest.mark.xdist_group(REALTIME_GROUP))
    first = set(map(id, realtime))
    items[:] = realtime + [item for item in items if id(item) not in first]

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
    flight test's real-time run (#13). One at a time, beside lockstep tests at nice 0, they
    passed in fresh-clone runs. A load test in a session of its own (the twenty-job service test's
    ``bench serve``) lowers that session's CPU share instead (``tests/test_service.py``,
    ``_yield_the_cpus``): with session groups (autogroup) nice only ranks threads inside a session.
    The group is one work unit; put first, it runs beside the rest of the suite instead of after it,
    and the other long (``slow``) tests come next, so that the last minutes are not one long test on
    one worker (a fresh-clone run took 628 s with the slow ones in file order, against 1 035
    worker-seconds of tests).
    """
    realtime = [item for item in items if item.get_closest_marker("realtime") is not None]
    for item in realtime:
        item.add_marker(pytest.mark.xdist_group(REALTIME_GROUP))
    rest = [item for item in items if item.get_closest_marker("realtime") is None]
    slow = [item for item in rest if item.get_closest_marker("slow") is not None]
    quick = [item for item in rest if item.get_closest_marker("slow") is None]
    items[:] = realtime + slow + quick  # the long ones early: the short ones fill the tail

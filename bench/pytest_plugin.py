"""The pytest plug-in of the bench (entry point ``pytest11``): the ``bench_run`` fixture.

``bench_run(scenario, controller, **overrides) -> bench.testing.Flight`` flies a scenario in-process
(see :func:`bench.testing.fly_scenario`); a controller author's own tests assert on its metrics.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest


@pytest.fixture
def bench_run() -> Callable[..., Any]:
    """Fly a scenario with a controller in this process; returns a :class:`bench.testing.Flight`."""
    from bench.testing import fly_scenario  # lazy: only tests that ask for it load the bench

    return fly_scenario

"""The in-process reference a networked run must equal, bit for bit (lockstep)."""

from __future__ import annotations

from typing import Any

from scenarios.model import load_scenario
from sides.runner import run

AXES = ("x", "y", "z", "phi", "theta", "psi")


def assert_metrics_equal_in_process(obj: dict[str, Any], scenario: str, overrides: list[str]) -> None:
    """Every metric of the ``bench up --json`` object ``obj`` equals ``bench run``'s (NaN as null)."""
    local = run(load_scenario(scenario, overrides), record=False)
    for ax, m in obj["metrics"].items():
        k = AXES.index(ax)
        for name, v in m.items():
            want = float(local.metrics[name][0, k])
            assert (v is None and want != want) or v == want, (ax, name, v, want)

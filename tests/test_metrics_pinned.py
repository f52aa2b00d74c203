"""Every shipped scenario flown with every controller it lists: metrics pinned bit for bit.

The values in ``tests/data/pinned_metrics.json`` were produced by the code before the architecture
move (issue 12); a refactor that changes any metric, exit reason or exit time by one bit fails here.
A deliberate behaviour change regenerates them, and says why in its commit:

    .venv/bin/python tests/test_metrics_pinned.py --write

and regenerates the tables of docs/results.md that quote them (``tools/results_tables.py``,
``tools/isolation_tables.py``).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
PINNED = Path(__file__).resolve().parent / "data" / "pinned_metrics.json"


def _cases() -> list[tuple[str, str]]:
    from scenarios.model import list_scenarios, load_scenario

    out = []
    for name, _, _ in list_scenarios():
        sc = load_scenario(name)
        for ctrl in sc.controllers or (sc.controller,):
            out.append((name, ctrl))
    return out


def _fly(scenario: str, controller: str) -> dict[str, Any]:
    from scenarios.model import load_scenario
    from sides.runner import run

    o = run(load_scenario(scenario), controller, record=False)
    return {
        "exit_reason": o.exit_reasons[0],
        "exit_time_s": float(o.exit_times_s[0]).hex(),
        # float.hex: exact, and NaN-safe; None marks a metric that is not finite
        "metrics": {
            name: [float(v).hex() if math.isfinite(float(v)) else None for v in arr[0]]
            for name, arr in sorted(o.metrics.items())
        },
    }


def _pinned() -> dict[str, Any]:
    return dict(json.loads(PINNED.read_text()))


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "controller"), _cases())
def test_metrics_are_bit_identical_to_the_pinned_values(scenario: str, controller: str) -> None:
    pinned = _pinned()
    key = f"{scenario}/{controller}"
    assert key in pinned, f"{key} has no pinned values: regenerate with --write (see module doc)"
    assert _fly(scenario, controller) == pinned[key]


def test_every_pinned_case_is_still_shipped() -> None:
    assert sorted(_pinned()) == sorted(f"{s}/{c}" for s, c in _cases())


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_metrics_pinned.py --write")
    sys.path.insert(0, str(ROOT))
    values = {f"{s}/{c}": _fly(s, c) for s, c in _cases()}
    PINNED.parent.mkdir(parents=True, exist_ok=True)
    PINNED.write_text(json.dumps(values, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(values)} cases to {PINNED}")

"""``python -m plant.node``: the simulated plant as a Zenoh node (implementation: ``bench.plant_node``).

The node shell needs the scenario builder and the runner of ``bench`` (it runs
``bench.runner.fly`` with the controller on the bus), so the implementation lives in
``bench/plant_node.py``; this module is only the ``python -m`` entry point, imported lazily so that
nothing in ``plant/`` depends on ``bench/`` at import time. See ``docs/nodes.md``.
"""

from __future__ import annotations

import importlib
import sys


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (``--scenario``, ``--zenoh``, ``--mode``, ...) and serve one run."""
    cli = importlib.import_module("bench.plant_node").cli
    return int(cli(argv))


if __name__ == "__main__":
    sys.exit(main())

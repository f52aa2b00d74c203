"""``python -m controller.node``: a control law as a Zenoh node (implementation: ``bench.controller_node``).

The node wraps ``bench.build.ControllerSide`` (reference, pre-filter, law from the scenario), so
the implementation lives in ``bench/controller_node.py``; this module is only the ``python -m``
entry point, imported lazily so that nothing in ``controller/`` depends on ``bench/`` at import
time. See ``docs/nodes.md``.
"""

from __future__ import annotations

import importlib
import sys


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (``--scenario``, ``--controller``, ``--zenoh``, ...) and serve one run."""
    cli = importlib.import_module("bench.controller_node").cli
    return int(cli(argv))


if __name__ == "__main__":
    sys.exit(main())

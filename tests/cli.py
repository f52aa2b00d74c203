"""Run ``bench`` in-process the way the shell would: its exit status, whether it returned or exited."""

from __future__ import annotations

from bench.cli import main


def bench_rc(argv: list[str]) -> int:
    """``bench ARGV...``'s exit status (argparse's usage errors exit 2 through SystemExit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)

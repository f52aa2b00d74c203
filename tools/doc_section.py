"""Rewrite one generated section of a Markdown file: the text between two marker lines.

The generators of docs/results.md (tools/results_tables.py, tools/isolation_tables.py,
tools/iadu_candidates.py) share this entry point: ``--check`` exits 1 when the file is not current,
2 when the markers are missing.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path


def section_main(
    argv: list[str] | None,
    prog: str,
    doc: str,
    path: Path,
    markers: tuple[str, str],
    build: Callable[[], str],
) -> int:
    """Replace what stands between ``markers`` in ``path`` by ``build()`` (or, with ``--check``,
    compare); the exit code of a generator's command line."""
    ap = argparse.ArgumentParser(prog=prog, description=doc.splitlines()[0])
    ap.add_argument("--check", action="store_true", help=f"exit 1 if {path.name} differs")
    args = ap.parse_args(argv)
    begin, end = markers
    text = path.read_text()
    if begin not in text or end not in text:
        print(f"{path}: no {begin} ... {end} section", file=sys.stderr)
        return 2
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    new = f"{head}{begin}\n{build()}\n{end}{tail}"
    if args.check:
        return 0 if new == text else 1
    path.write_text(new)
    print(f"wrote {path}")
    return 0

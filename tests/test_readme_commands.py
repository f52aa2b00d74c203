"""Every `./bench.sh` command line of the README is planned by tools/readme_commands.py.

The run itself is the last step of ./test.sh (after pytest, never beside it: its real-time flights
would load the machine under the suite's own real-time tests)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

import readme_commands  # noqa: E402


def test_every_readme_command_line_is_planned_and_only_the_two_host_one_is_skipped() -> None:
    lines = readme_commands.readme_lines()
    text = (ROOT / "README.md").read_text()
    assert len(lines) == sum(1 for ln in text.splitlines() if ln.startswith("./bench.sh"))
    skipped = [ln for ln in lines if ln.skip]
    assert len(skipped) == 1 and "--remote" in skipped[0].argv

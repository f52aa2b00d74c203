"""Every `./bench.sh` command line of the README, run as written (tools/readme_commands.py)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

import readme_commands  # noqa: E402


def test_every_readme_command_line_is_planned_and_only_the_two_host_one_is_skipped() -> None:
    lines = readme_commands.readme_lines()
    text = (ROOT / "README.md").read_text()
    assert len(lines) == sum(1 for ln in text.splitlines() if ln.startswith("./bench.sh"))
    skipped = [ln for ln in lines if ln.skip]
    assert len(skipped) == 1 and "--remote" in skipped[0].argv


@pytest.mark.slow
@pytest.mark.sockets
@pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("unshare") is None,
    reason="needs root for a private network namespace (the README's fixed ports)",
)
def test_every_readme_command_line_exits_0_as_written() -> None:
    r = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "readme_commands.py")],
        capture_output=True, text=True, timeout=1500,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "README command lines passed" in r.stdout

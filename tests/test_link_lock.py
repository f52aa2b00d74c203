"""One flight per hardware link: the plant node's exclusive link lock (targets/link_lock.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from targets.link_lock import LinkBusy, hold_link, link_id

ROOT = Path(__file__).resolve().parents[1]


def test_a_link_is_named_by_its_device_or_port_whatever_the_url_form() -> None:
    assert link_id("/dev/ttyACM0") == link_id("serial:///dev/ttyACM0:921600") == "/dev/ttyACM0"
    assert link_id("udpin:0.0.0.0:14550") == link_id("udpin://0.0.0.0:14550") == "udp-port-14550"
    assert link_id("udpin:0.0.0.0:14550") != link_id("udpin:0.0.0.0:14540")


def test_a_second_holder_is_refused_naming_the_first_and_a_dead_holder_frees_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("BENCH_LOCK_DIR", str(tmp_path))
    first = hold_link("/dev/ttyACM7")
    with pytest.raises(LinkBusy, match=rf"/dev/ttyACM7 is in use by pid {os.getpid()}"):
        hold_link("serial:///dev/ttyACM7:921600")
    first.release()
    hold_link("/dev/ttyACM7").release()
    # a holder that dies (SIGKILL: no release) leaves nothing locked
    code = "from targets.link_lock import hold_link; import os; hold_link('/dev/ttyACM7'); os._exit(0)"
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, env={**os.environ})
    hold_link("/dev/ttyACM7").release()


@pytest.mark.realtime
def test_bench_up_on_a_link_another_flight_holds_is_refused_before_anything_arms(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("BENCH_LOCK_DIR", str(tmp_path / "locks"))
    held = hold_link("udpin:127.0.0.1:29999")
    try:
        argv = [sys.executable, "-m", "bench.cli", "up", "seed_5_1_3_1_rig_load", "--target", "rig",
                "--mavlink", "udpin:127.0.0.1:29999", "--arm", "--confirmed-by", "operator",
                "--no-recorder", "--json", "--out", str(tmp_path / "run")]  # fmt: skip
        r = subprocess.run(argv, cwd=ROOT, env={**os.environ}, capture_output=True, text=True, timeout=120)
    finally:
        held.release()
    assert r.returncode == 1, r.stderr
    assert "[plant] error (link): udp-port-29999 is in use by pid" in r.stderr, r.stderr
    err = json.loads((tmp_path / "run" / "plant_error.json").read_text())
    assert err["stage"] == "link"

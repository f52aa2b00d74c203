"""Real-time scheduling of the loop threads (``nodes/realtime.py``): what was in force is reported,
and a process that may not gets a reason, never an error."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from nodes.realtime import RtStatus, enter_realtime

ROOT = Path(__file__).resolve().parents[1]


def _in_child(code: str) -> dict:  # type: ignore[type-arg]
    """Run ``code`` in a fresh interpreter (scheduling changes must not touch the test process)."""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def test_disabled_reports_the_current_scheduling_and_why() -> None:
    st = enter_realtime(40, cpu=0, enabled=False)
    assert st == RtStatus("SCHED_OTHER", 0, st.cpus, False, "--no-rt")


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_root_gets_sched_fifo_on_the_pinned_cpu_with_locked_memory() -> None:
    d = _in_child(
        "import json, os; from nodes.realtime import enter_realtime, is_realtime;"
        "s = enter_realtime(40, cpu=0); print(json.dumps({**s.as_dict(), 'fifo': is_realtime(),"
        "'affinity': sorted(os.sched_getaffinity(0))}))"
    )
    assert d["policy"] == "SCHED_FIFO" and d["priority"] == 40 and d["fifo"] and d["memory_locked"]
    if len(os.sched_getaffinity(0)) > 1:
        assert d["cpus"] == [0] == d["affinity"]
    assert d["why_not"] == ""


def test_a_process_without_the_privilege_stays_sched_other_and_says_why() -> None:
    # RLIMIT_RTPRIO 0 and a non-root uid: the call must not fail, the status must explain
    code = (
        "import json, os, resource; from nodes.realtime import enter_realtime;"
        "resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0)); os.geteuid() == 0 and os.setuid(65534);"
        "print(json.dumps(enter_realtime(40).as_dict()))"
    )
    d = _in_child(code)
    assert d["policy"] == "SCHED_OTHER" and "SCHED_FIFO" in d["why_not"]


def test_a_raised_priority_is_inherited_by_the_threads_started_after_or_says_why_not() -> None:
    # the controller's law runs on a Zenoh thread and a hardware target's adapter has its own:
    # they get the loop's nice value only because they start after it is set
    d = _in_child(
        "import json, os, threading; from sides.pacing import LOOP_NICE, raise_priority;"
        "why = raise_priority(LOOP_NICE); box = {};"
        "t = threading.Thread(target=lambda: box.update(n=os.getpriority(os.PRIO_PROCESS, 0)));"
        "t.start(); t.join();"
        "print(json.dumps({'why': why, 'main': os.getpriority(os.PRIO_PROCESS, 0), 'thread': box['n'],"
        "'want': LOOP_NICE}))"
    )
    if d["why"]:  # no privilege: the run goes on at its own nice value, and says why
        assert "needs root or CAP_SYS_NICE" in d["why"] and d["main"] >= 0
    else:
        assert d["main"] == d["thread"] == d["want"] < 0

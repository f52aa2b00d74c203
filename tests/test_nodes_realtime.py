"""Real-time scheduling of the loop threads (``nodes/realtime.py``): what was in force is reported,
and a process that may not gets a reason, never an error."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from nodes.realtime import RtStatus
from sides.pacing import LOOP_NICE, session_group_nice

ROOT = Path(__file__).resolve().parents[1]


def _in_child(code: str, *, session_leader: bool = False) -> dict:  # type: ignore[type-arg]
    """Run ``code`` in a fresh interpreter (scheduling changes must not touch the test process),
    leading a session of its own if ``session_leader`` (as ``bench up`` starts its nodes)."""
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60,
        start_new_session=session_leader,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def test_disabled_reports_the_current_scheduling_and_why() -> None:
    # in a fresh interpreter: a node's command line run in this process may hold the PM QoS request
    d = _in_child(
        "import json; from nodes.realtime import enter_realtime;"
        "print(json.dumps(enter_realtime(40, cpu=0, enabled=False).as_dict()))"
    )
    st = RtStatus(**{**d, "cpus": tuple(d["cpus"])})
    assert st == RtStatus("SCHED_OTHER", 0, st.cpus, False, "--no-rt", st.nice, None, session_group_nice())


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
    # the controller's law runs on its state callback's thread and a hardware target's adapter has its own:
    # they get the loop's nice value only because they start after it is set
    d = _in_child(
        "import json, os, threading; from sides.pacing import LOOP_NICE, raise_priority;"
        "why = raise_priority(LOOP_NICE); box = {};"
        "t = threading.Thread(target=lambda: box.update(n=os.getpriority(os.PRIO_PROCESS, 0)));"
        "t.start(); t.join();"
        "print(json.dumps({'why': why, 'main': os.getpriority(os.PRIO_PROCESS, 0), 'thread': box['n'],"
        "'want': LOOP_NICE}))"
    )
    if "nice -" in d["why"]:  # no privilege: the run goes on at its own nice value, and says why
        assert "needs root or CAP_SYS_NICE" in d["why"] and d["main"] >= 0
    else:
        assert d["main"] == d["thread"] == d["want"] < 0


@pytest.mark.skipif(
    os.geteuid() != 0 or not Path("/dev/cpu_dma_latency").exists(), reason="PM QoS requests are root's"
)
def test_the_cpu_wakeup_latency_request_holds_while_the_process_lives_and_is_reported() -> None:
    # the child holds the request and waits on stdin; the kernel's aggregate is 0 meanwhile
    code = (
        "import json, sys; from nodes.realtime import enter_realtime, hold_cpu_wakeup_latency;"
        "why = hold_cpu_wakeup_latency(); again = hold_cpu_wakeup_latency();"
        "print(json.dumps({'why': why, 'again': again, **enter_realtime(40, enabled=False).as_dict()}),"
        "flush=True); sys.stdin.read()"
    )
    child = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout is not None and child.stdin is not None
        d = json.loads(child.stdout.readline())
        held = int.from_bytes(Path("/dev/cpu_dma_latency").read_bytes()[:4], "little", signed=True)
        assert (d["why"], d["again"], d["cpu_wakeup_latency_us"], held) == ("", "", 0, 0)
        assert d["why_not"] == "--no-rt"  # disabled scheduling still reports the request in force
    finally:
        if child.stdin is not None:
            child.stdin.close()
        child.wait(30)


def test_a_refused_cpu_wakeup_latency_request_is_a_reason_not_an_error() -> None:
    # a user without the right to /dev/cpu_dma_latency (here: a path that cannot open)
    d = _in_child(
        "import json; import nodes.realtime as rt; rt._PM_QOS = '/nonexistent/cpu_dma_latency';"
        "why = rt.hold_cpu_wakeup_latency();"
        "print(json.dumps({'why': why, **rt.enter_realtime(40, enabled=False).as_dict()}))"
    )
    assert d["why"].startswith("CPU wake-up latency: /nonexistent/cpu_dma_latency: No such file")
    assert d["cpu_wakeup_latency_us"] is None and d["why"] in d["why_not"]


def test_a_frozen_heap_leaves_the_start_up_objects_out_of_later_collections() -> None:
    # the start-up heap (modules, JIT caches) goes to the permanent generation; what the run
    # allocates is still collected, cycles included
    d = _in_child(
        "import gc, json, weakref\n"
        "import numpy, zenoh\n"
        "from sides.pacing import freeze_heap\n"
        "before = gc.get_freeze_count(); freeze_heap(); frozen = gc.get_freeze_count()\n"
        "class C: pass\n"
        "c = C(); c.me = c; w = weakref.ref(c); del c; gc.collect()\n"
        "print(json.dumps({'before': before, 'frozen': frozen, 'cycle_collected': w() is None}))"
    )
    assert d["before"] == 0 and d["frozen"] > 10_000 and d["cycle_collected"], d


_BACKGROUND_CHILD = """
import json, os, resource, threading
from nodes.realtime import Background
{drop_privilege}

def policy(tid):
    return {os.SCHED_IDLE: 'SCHED_IDLE', os.SCHED_OTHER: 'SCHED_OTHER'}.get(os.sched_getscheduler(tid), '?')

early, early_id, stop = {}, threading.Event(), threading.Event()
def started_before():  # as the threads an import starts (Rerun's)
    early['tid'] = threading.get_native_id(); early_id.set(); stop.wait()
e = threading.Thread(target=started_before); e.start(); early_id.wait()
b = Background(10)
entered = b.enter()
early_nice = os.getpriority(os.PRIO_PROCESS, early['tid'])
idle = b.idle()
box, seen, go = {}, threading.Event(), threading.Event()
def later():  # a thread the idle one starts afterwards (a writer's pool)
    box['nice'] = os.getpriority(os.PRIO_PROCESS, 0)
    box['before'] = policy(0); seen.set(); go.wait(); box['after'] = policy(0)
t = threading.Thread(target=later); t.start()
seen.wait(); early_policy = policy(early['tid']); b.catch_up('the run ended'); go.set(); t.join()
stop.set(); e.join()
print(json.dumps({'entered': entered, 'idle': idle, 'early_nice': early_nice, 'early_policy': early_policy,
    'thread_nice': box['nice'], 'before': box['before'], 'after': box['after'], 'main_after': policy(0),
    'status': b.as_dict()}))
"""


def test_a_background_process_idles_its_writer_thread_until_it_catches_up() -> None:
    d = _in_child(_BACKGROUND_CHILD.replace("{drop_privilege}", ""))
    if d["idle"] != "SCHED_IDLE":  # root without CAP_SYS_NICE (a container), or a user's RLIMIT_NICE
        pytest.skip(f"this process may not leave SCHED_IDLE: {d['status']['why_not']}")
    # every thread gets the nice value, the ones started before too (Rerun starts some at import);
    # only the idle thread and the threads it starts are SCHED_IDLE (Zenoh's receive threads,
    # started before, are not)
    assert d["early_nice"] >= 10 and d["thread_nice"] >= 10 and d["early_policy"] == "SCHED_OTHER"
    assert d["before"] == "SCHED_IDLE"
    # every thread, the running one included, leaves it at once, and keeps its nice value
    assert d["after"] == d["main_after"] == "SCHED_OTHER"
    assert d["status"] == {
        "policy": "SCHED_OTHER", "nice": 10, "caught_up": "the run ended", "why_not": "",
        "group_nice": session_group_nice(),  # not its session's leader: its group left alone
    }  # fmt: skip


def test_a_process_that_could_not_leave_sched_idle_never_enters_it_and_says_why() -> None:
    # RLIMIT_NICE 0 and a non-root uid: SCHED_IDLE may be entered but not left (Linux's can_nice),
    # and a recorder stuck in it would starve beside busy jobs: it stays SCHED_OTHER at nice + 10
    drop = (
        "resource.setrlimit(resource.RLIMIT_NICE, (0, 0))\n"
        "try:\n    os.geteuid() == 0 and os.setuid(65534)\n"
        "except PermissionError:\n    print(json.dumps({'skip': 'no CAP_SETUID'})); raise SystemExit(0)"
    )
    d = _in_child(_BACKGROUND_CHILD.replace("{drop_privilege}", drop))  # imports first: root's stdlib
    if "skip" in d:
        pytest.skip(d["skip"])
    assert d["idle"] == "SCHED_OTHER" and d["before"] == d["after"] == "SCHED_OTHER"
    assert d["thread_nice"] >= 10 and d["status"]["caught_up"] == ""
    assert "could not be left again" in d["status"]["why_not"]


needs_session_groups = pytest.mark.skipif(
    session_group_nice() is None, reason="this kernel shares the CPUs by thread only (no autogroup)"
)

_SPAWN_WITH_BENCH = """
import json, subprocess, sys
from bench.children import die_with_parent
from sides.pacing import set_session_group_nice
set_session_group_nice(5)  # this process leads its session (started with start_new_session)
code = ("import json, os; from sides.pacing import session_group_nice;"
        "print(json.dumps({'leader': os.getsid(0) == os.getpid(), 'group_nice': session_group_nice()}))")
r = subprocess.run([sys.executable, "-c", code], preexec_fn=die_with_parent, capture_output=True, text=True)
print(r.stdout.strip())
"""


@needs_session_groups
def test_a_child_of_bench_leads_a_session_of_its_own_at_its_parents_group_nice() -> None:
    # bench up's nodes (and bench serve's jobs): each its own session CPU group, which a real-time
    # node then sets to its own nice; a service's job started in the background stays there (nice 5)
    d = _in_child(_SPAWN_WITH_BENCH, session_leader=True)
    assert d == {"leader": True, "group_nice": 5}


_RAISE = (
    "import json; from sides.pacing import LOOP_NICE, raise_priority, session_group_nice;"
    "why = raise_priority(LOOP_NICE); print(json.dumps({'why': why, 'group_nice': session_group_nice()}))"
)


@needs_session_groups
def test_a_real_time_process_that_leads_its_session_sets_its_group_nice_or_says_why() -> None:
    d = _in_child(_RAISE, session_leader=True)
    if os.geteuid() == 0:
        assert d == {"why": "", "group_nice": LOOP_NICE}, d
    else:  # a lower nice needs CAP_SYS_NICE: said, and the run goes on
        assert "session CPU group nice" in d["why"] and d["group_nice"] == 0, d


@needs_session_groups
def test_a_real_time_process_in_someone_elses_session_leaves_its_group_alone_and_says_so() -> None:
    # a node run by hand from a shell: the shell's session group is not the node's to change
    d = _in_child(_RAISE)
    assert "not its session's leader" in d["why"] and d["group_nice"] == session_group_nice(), d


_BACKGROUND_LEADER = """
import json
from nodes.realtime import Background
from sides.pacing import session_group_nice
b = Background(10)
b.enter(); entered = session_group_nice(); b.idle(); b.catch_up('the run ended')
print(json.dumps({'entered': entered, 'caught_up': session_group_nice()}))
"""


@needs_session_groups
def test_the_recorder_leading_its_session_puts_its_group_in_the_background_until_it_catches_up() -> None:
    # a group of SCHED_IDLE threads alone still takes a whole group's share from the other sessions:
    # its group goes to the recorder's nice, and back to what it was when it catches up
    d = _in_child(_BACKGROUND_LEADER, session_leader=True)
    assert d == {"entered": 10, "caught_up": 0}

"""Wall-clock pacing of run time: what makes a plant side real time (the plant node, hardware)."""

from __future__ import annotations

import gc
import os
import time

#: Nice value of every thread of a real-time run's plant, controller and emulator processes: the
#: threads that stay SCHED_OTHER (the controller's law on its Zenoh thread, a hardware target's
#: adapter threads, Zenoh's own) then get ~10x the CPU share of a normal process (a campaign or a
#: test run on the same cores) without FIFO's risk of starving their own busy-waiting neighbours.
#: Measured on 2 cores: in a fresh-clone CI run two real-time rig runs missed the rig's 0.2 s watchdog
#: at nice 0 beside the other test worker; tests/test_up_rig.py beside two CPU hogs failed at nice 0
#: and passed at -10. Engineering choice.
LOOP_NICE = -10


class Pacer:
    """Wall-clock pacing of run time ``t`` [s]: sleep, then spin for the last ``spin_s``."""

    def __init__(self, spin_s: float = 200e-6) -> None:
        self.spin_s = spin_s
        self.t0: float | None = None

    def target(self, t_s: float) -> float:
        assert self.t0 is not None
        return self.t0 + t_s

    def wait(self, t_s: float) -> float:
        """Block until ``t0 + t_s`` (the first call sets ``t0``); return the lateness [s]."""
        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = now - t_s
            return 0.0
        goal = self.t0 + t_s
        rest = goal - now - self.spin_s
        if rest > 0:
            time.sleep(rest)
        while time.perf_counter() < goal:
            pass
        return time.perf_counter() - goal


def freeze_heap() -> None:
    """Collect once, then move every object alive now into the garbage collector's permanent
    generation (``gc.freeze``), so its later full passes scan only what the run allocates. A
    real-time process calls it once it is set up, before its loop. Measured in the rig path's
    processes (2026-12-21): full collections of the start-up heap (modules, JIT caches, Zenoh)
    took 40-285 ms each, longer than the loop's 0.1-0.2 s watchdog."""
    gc.collect()
    gc.freeze()


def raise_priority(nice: int = LOOP_NICE) -> str:
    """Set the calling thread's nice value to ``nice``, and its session CPU group's where it leads
    its session (:func:`set_session_group_nice`); the threads it starts afterwards inherit it (so
    call it before the Zenoh session opens). Returns "" or why not (it needs root or
    CAP_SYS_NICE; the run goes on at the nice value it has)."""
    why = []
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError as exc:
        why.append(f"nice {nice}: {exc.strerror} (needs root or CAP_SYS_NICE)")
    group = set_session_group_nice(nice)
    return "; ".join([*why, *([group] if group else [])])


#: The calling process's session CPU group and its nice value ("/autogroup-280 nice 0"), where Linux
#: shares the CPUs between sessions before nice ranks the threads inside each
#: (``CONFIG_SCHED_AUTOGROUP``, on in most distributions' kernels and on this machine). There, a
#: thread's nice -10 beats nice-0 threads of its own session only: another session's busy process
#: (a test worker, a campaign, a browser) gets as much of the machine as the whole of a real-time
#: run's session. Measured (2026-12-25, rig emulated at 100 Hz, PID, three one-process CPU hogs each
#: in a session of its own): with the plant, controller and recorder in `bench up`'s session, latency
#: p50 3.2-3.4 ms, 24-28 missed deadlines and 19-30 stale commands a run (the rig's 0.2 s watchdog a
#: few stale ones away; a fresh-clone CI run met it at 1.43 s); see docs/nodes.md for the figures
#: with every node leading a session of its own whose group is at the node's nice.
AUTOGROUP = "/proc/self/autogroup"


def session_group_nice() -> int | None:
    """The nice value of the calling process's session CPU group; None where there are none."""
    try:
        with open(AUTOGROUP) as fh:
            return int(fh.read().split()[-1])
    except (OSError, ValueError, IndexError):
        return None


def set_session_group_nice(nice: int) -> str:
    """Set the nice value of the calling process's session CPU group to ``nice``; "" or why not.

    Only a session leader does: its group is then its own (``bench up`` and ``bench serve`` start
    every child in a session of its own, :func:`bench.children.die_with_parent`). A process in
    someone else's session (a node run by hand from a shell) leaves that session's group alone,
    and says so. A negative value needs root or CAP_SYS_NICE; nothing to do where the kernel has
    no session groups."""
    if session_group_nice() is None:
        return ""
    if os.getsid(0) != os.getpid():
        return "session CPU group: not its session's leader, its group left as it is"
    try:
        with open(AUTOGROUP, "w") as fh:
            fh.write(str(nice))
    except OSError as exc:
        return f"session CPU group nice {nice}: {exc.strerror} (needs root or CAP_SYS_NICE)"
    return ""

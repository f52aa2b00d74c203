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
    """Set the calling thread's nice value to ``nice``; the threads it starts afterwards inherit it
    (so call it before the Zenoh session opens). Returns "" or why not (it needs root or
    CAP_SYS_NICE; the run goes on at the nice value it has)."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError as exc:
        return f"nice {nice}: {exc.strerror} (needs root or CAP_SYS_NICE)"
    return ""

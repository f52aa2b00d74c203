"""Wall-clock pacing of run time: what makes a plant side real time (the plant node, hardware)."""

from __future__ import annotations

import time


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

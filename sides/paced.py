"""The simulated plant side as the plant node hosts it: paced by the wall clock, ended by the node.

:class:`Pacer` holds run time ``t`` to the wall clock (sleep, then spin the last 200 us);
:class:`PacedSimPlantSide` is :class:`~sides.sim.SimPlantSide` plus the pacer and the node's own
end reasons (watchdog, stopped, killed), which ``check_exit`` reports after the physics' own.
"""

from __future__ import annotations

import time

import numpy as np

from bus.exit import ExitReason
from scenarios.model import Scenario
from sides.protocol import ExitCheck, PlantMeasurement
from sides.sim import SimPlantSide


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


class PacedSimPlantSide(SimPlantSide):
    """``SimPlantSide`` hosted by the plant node: it can end the run for node reasons (watchdog, stop,
    kill: ``end_reason``) and paces ``measure`` by the wall clock in realtime mode."""

    def __init__(self, scenario: Scenario, pacer: Pacer | None = None) -> None:
        super().__init__(scenario, 1)
        self.pacer = pacer
        self.end_reason: str | None = None

    def measure(self, t_s: float) -> PlantMeasurement:
        if self.pacer is not None:
            self.pacer.wait(t_s)
        return super().measure(t_s)

    def check_exit(self, t_s: float) -> ExitCheck:
        ex = super().check_exit(t_s)
        if self.end_reason is not None and not ex.alive_mask_ended.any():
            return ExitCheck(np.ones(self.n, dtype=bool), [self.end_reason] * self.n)
        return ex

    def exit_message(self, reason: str) -> str:
        return ExitReason.message_of(reason)

    def close(self) -> None:
        """Nothing to release: the simulation holds no link."""

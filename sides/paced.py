"""The simulated plant side as the plant node hosts it: paced by the wall clock, ended by the node.

:class:`PacedSimPlantSide` is :class:`~sides.sim.SimPlantSide` plus the wall-clock
:class:`~sides.pacing.Pacer` and the node's own end reasons (watchdog, stopped, killed), which
``check_exit`` reports after the physics' own.
"""

from __future__ import annotations

import numpy as np

from bus.exit import ExitReason
from scenarios.model import Scenario
from sides.pacing import Pacer
from sides.protocol import ExitCheck, PlantMeasurement
from sides.sim import SimPlantSide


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
        if self.end_reason is not None and not np.count_nonzero(ex.alive_mask_ended):
            return ExitCheck(np.ones(self.n, dtype=bool), [self.end_reason] * self.n)
        return ex

    def exit_message(self, reason: str) -> str:
        return ExitReason.message_of(reason)

    def close(self) -> None:
        """Nothing to release: the simulation holds no link."""

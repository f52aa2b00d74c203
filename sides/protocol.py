"""The two sides of a run, as the runner (:func:`sides.runner.fly`) sees them.

A **plant side** is whatever the controller flies: the simulated quadrotor or rig
(:class:`sides.sim.SimPlantSide`), the plant node's paced variant, the rig over MAVLink or a PX4
vehicle through MAVSDK (``targets/hardware.py``). A **controller side** turns measurements into
commands: the law in this process (:class:`sides.sim.LawControllerSide`) or the law in the
controller node on the bus (``nodes/plant.py: RemoteControllerSide``). Every one of them satisfies
these Protocols under ``mypy``; nothing else is assumed of them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from controller.interface import Command, Measurement
from metrics.runlog import Event
from plant.params import QuadrotorParams
from plant.quadrotor import StepInfo
from scenarios.references import ReferenceSamples
from sides.pacing import Pacer

F = NDArray[np.float64]
B = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class Truth:
    """The true state of a simulated plant (best-known state on hardware), per vehicle."""

    position: F  # (n, 3) [m] NED
    velocity: F  # (n, 3) [m/s]
    euler: F  # (n, 3) [rad]
    rates: F  # (n, 3) [rad/s] FRD
    rotors: F  # (n, 4) [rad/s]


@dataclass(frozen=True, slots=True)
class ExitCheck:
    """Which vehicles must stop now, and why (values of :class:`bus.exit.ExitReason`)."""

    alive_mask_ended: B  # (n,) vehicles that must stop now
    reasons: list[str]  # per vehicle ("" when flying)


@dataclass(frozen=True, slots=True)
class PlantMeasurement:
    """What the plant side publishes at a tick (the bus StateMsg carries the same)."""

    measurement: Measurement
    fresh_position: B  # (n,)
    #: (n, 3) per-axis freshness (GPS x/y and lidar z run at different rates); None = use fresh_position
    fresh_axes: B | None = None


class PlantSide(Protocol):
    """A plant the runner can fly: measured at each tick, actuated for one control period."""

    #: Vehicles in lockstep (1 on hardware).
    n: int
    #: Run events the plant produced (disturbance on, saturation, link lost, ...), in time order.
    events: list[Event]
    #: Commands that were non-finite or out of range and never reached the actuators.
    rejected_commands: int

    @property
    def state(self) -> F:
        """(n, 17) true state (simulation) or best-known state (hardware telemetry), for the log."""
        ...

    def measure(self, t_s: float) -> PlantMeasurement:
        """Sample the sensors at sim time ``t_s`` [s] (paced targets wait for it first)."""
        ...

    def actuate(self, t_s: float, cmd: Command, *, advance: bool = True) -> StepInfo:
        """Validate ``cmd`` and hold it for one control period (``advance=False``: the last tick)."""
        ...

    def check_exit(self, t_s: float) -> ExitCheck:
        """Vehicles that must stop now (envelope, ground, link, watchdog, end of the scenario)."""
        ...

    def freeze(self, mask: B) -> None:
        """Stop stepping the vehicles of ``mask`` (they ended)."""
        ...

    def exit_message(self, reason: str) -> str:
        """The human message of an exit reason value."""
        ...


class ControllerSide(Protocol):
    """What turns a plant measurement into a command at each control tick."""

    #: (K,) [s] control tick times.
    t_ticks: F
    #: The scenario's reference sampled at the ticks.
    ref: ReferenceSamples
    #: True on attitude-only targets (the rig): no position loop.
    attitude_only: bool
    #: Run events of the controller side (e.g. faults).
    events: list[Event]

    def step(self, k: int, pm: PlantMeasurement) -> Command:
        """The command of tick ``k`` from the measurement of that tick."""
        ...


class HostedPlantSide(PlantSide, Protocol):
    """A plant side as the plant node hosts it (``targets/registry.py`` builds one per target)."""

    #: True (sim) or nominal-plus-scenario (hardware) vehicle parameters, one per vehicle.
    quads: list[QuadrotorParams]
    #: Set by the node to end the run for its own reasons (watchdog, stopped, killed).
    end_reason: str | None
    #: Paces ``measure`` by the wall clock (None: lockstep).
    pacer: Pacer | None
    #: What the last ``actuate`` reported (None before the first tick).
    last_info: StepInfo | None

    def truth(self) -> Truth:
        """The true state (simulation) or the best-known one (hardware telemetry)."""
        ...

    def close(self) -> None:
        """Release the link (hardware: failsafe if still flying, disarm); the simulation holds none."""
        ...


class HardwarePlantSide(HostedPlantSide, Protocol):
    """A hosted plant side on real (or emulated) hardware: a link, arming, operator steps, a landing."""

    #: Called with (step kind, text) when a scripted operator step is due (None: no operator).
    prompt: Callable[[str, str], None] | None

    def pre_run_steps(self, timeout_s: float = 600.0) -> None:
        """Operator steps due before the run (e.g. mount the load), confirmed or timed out."""
        ...

    def confirm_step(self, kind: str) -> bool:
        """The operator confirmed step ``kind``; False if none of that kind was pending."""
        ...

    def arm(self) -> None:
        """Arm and enter the controlled mode (offboard); raises when the vehicle refuses."""
        ...

    def finish(self) -> None:
        """After the run: land / disarm as the target does."""
        ...

    def link_stats(self, wall_s: float) -> dict[str, Any]:
        """Command and telemetry rates over the run [Hz] (the outcome's ``loop.hardware``)."""
        ...

    def on_failsafe(self, t_s: float, why: str) -> None:
        """The node's watchdog fired: the target's own failsafe now."""
        ...

    def on_operator_end(self, t_s: float, killed: bool) -> None:
        """The operator stopped (or killed) the run."""
        ...

"""The target registry: every plant the plant node can host, with its factory and what it can do.

One entry per ``--target`` (``sim``, ``rig``, ``flight``): the declared capability of its target
(``bus.targets``: command kind, references, sensors), whether the simulation clock may step it
(lockstep), the factory of its plant side, and for hardware its emulator, the emulator's loopback
URL and the faults the emulator can be told to inject. Nothing outside this module and
``bus/targets.py`` compares target names. Adding a target: a package with its plant side (a
:class:`sides.protocol.HostedPlantSide`), one :class:`TargetEntry` here (see targets/README.md).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from bus.targets import Target, TargetCapability, target_capability
from flight.actuators import actuator_scale_from_params
from flight.adapter import SafetyLimits
from flight.mavlink_vehicle import LinkConfig
from flight.px4_emulator import FlightScenario, Px4Emulator
from gimbal_rig.adapter import RigLimits
from gimbal_rig.emulator import RigEmulator
from scenarios.model import Scenario
from sides.paced import PacedSimPlantSide
from sides.pacing import Pacer
from sides.protocol import HardwarePlantSide, HostedPlantSide
from sides.sim import SimPlantSide
from targets.hardware import FlightPlantSide, HardwareConfig, HardwareError, RigPlantSide

SideFactory = Callable[[Scenario, Pacer | None], HostedPlantSide]
HardwareSideFactory = Callable[[Scenario, HardwareConfig, Pacer | None], HardwarePlantSide]
EmulatorFactory = Callable[[Scenario, int, Mapping[str, str]], Any]


@dataclass(frozen=True)
class TargetEntry:
    """One plant the plant node can host: the simulation (any scenario) or one hardware target."""

    target: Target
    #: The simulation clock may step it (False: real hardware, real time only).
    lockstep: bool
    #: Simulation: builds the (paced) simulated side of any scenario.
    make_side: SideFactory | None = None
    #: Hardware: builds its plant side on a link (:class:`HardwareConfig`), its MAVLink emulator,
    #: how the adapter reaches the emulator on a loopback UDP port, and the faults (``prearm``,
    #: ``offboard``) the emulator can be told to inject.
    make_hardware_side: HardwareSideFactory | None = None
    #: [s, wall] The plant node's default real-time command watchdog on this target. Hardware:
    #: the target adapter's own command timeout; a tighter node watchdog would end runs that the
    #: adapter still flies safely (and trip on a ~0.1 s scheduling stall of a loaded machine).
    realtime_watchdog_s: float = 0.1
    emulator: EmulatorFactory | None = None
    emulator_url: Callable[[int], str] | None = None
    emulator_faults: frozenset[str] = frozenset()

    @property
    def name(self) -> str:
        return self.target.value

    @property
    def capability(self) -> TargetCapability:
        return target_capability(self.name)

    @property
    def hardware(self) -> bool:
        return self.make_hardware_side is not None

    def problem(self, scenario: Scenario, *, realtime: bool) -> str | None:
        """Why this target cannot fly ``scenario`` (None: it can)."""
        if self.hardware and scenario.target != self.name:
            return f"scenario {scenario.name} targets {scenario.target!r}, not --target {self.name}"
        if not self.lockstep and not realtime:
            return f"target {self.name} runs in real time only (lockstep cannot pause {self.capability.noun})"
        return None

    def side(self, scenario: Scenario, pacer: Pacer | None) -> HostedPlantSide:
        """The simulated side of ``scenario`` (paced by ``pacer`` in real time)."""
        if self.make_side is None:
            raise HardwareError(f"target {self.name} is hardware: it needs a link (hardware_side)")
        return self.make_side(scenario, pacer)

    def hardware_side(self, scenario: Scenario, hw: HardwareConfig, pacer: Pacer | None) -> HardwarePlantSide:
        """The hardware side for ``scenario`` on link ``hw``; only scenarios written for this target.

        Raises
        ------
        HardwareError
            Not a hardware target, a scenario written for another target, lockstep asked for, or
            the link / preflight failed.
        """
        if self.make_hardware_side is None:
            raise HardwareError(f"target {self.name} has no hardware side")
        problem = self.problem(scenario, realtime=pacer is not None)
        if problem is not None:
            raise HardwareError(problem)
        return self.make_hardware_side(scenario, hw, pacer)


def _sim_side(scenario: Scenario, pacer: Pacer | None) -> HostedPlantSide:
    return PacedSimPlantSide(scenario, pacer)


def rig_emulator(scenario: Scenario, port: int, faults: Mapping[str, str]) -> RigEmulator:
    """:class:`gimbal_rig.emulator.RigEmulator` around the scenario's own ``GimbalRig`` (true
    parameters, load / fan from ``scenario.disturbances`` on the run clock), sending to the
    adapter's UDP ``port`` (loopback), held at ``initial.euler_deg`` until the run starts."""
    side = SimPlantSide(scenario, 1)  # plant + disturbances exactly as bench run builds them
    e = np.radians(scenario.initial.euler_deg)
    return RigEmulator(
        LinkConfig(remote_port=port),
        initial_euler_rad=(float(e[0]), float(e[1]), float(e[2])),
        physics=side.plant,
        scale=actuator_scale_from_params(side.rig_params[0]),
        dt_s=0.002,
        hold_until_start=True,
    )


def flight_emulator(scenario: Scenario, port: int, faults: Mapping[str, str]) -> Px4Emulator:
    """:class:`flight.px4_emulator.Px4Emulator` around the scenario's ``Quadrotor`` (its Dryden wind
    from emulator boot), booting on the ground, sending to the adapter's UDP ``port``. ``faults``:
    ``prearm`` / ``offboard`` refusal texts."""
    side = SimPlantSide(scenario, 1)
    q = side.quads[0]
    fs = FlightScenario(prearm_failure=faults.get("prearm"), offboard_denied_reason=faults.get("offboard"))
    return Px4Emulator(
        LinkConfig(remote_port=port),
        fs,
        physics=side.plant,
        mass_kg=q.mass_kg,
        scale=actuator_scale_from_params(q),
        realtime=True,
    )


REGISTRY: dict[str, TargetEntry] = {
    e.name: e
    for e in (
        TargetEntry(Target.SIM, lockstep=True, make_side=_sim_side),
        TargetEntry(
            Target.RIG,
            lockstep=False,
            make_hardware_side=RigPlantSide,
            realtime_watchdog_s=RigLimits().watchdog_s,
            emulator=rig_emulator,
            emulator_url=lambda port: f"udpin:127.0.0.1:{port}",  # pymavlink URL
        ),
        TargetEntry(
            Target.FLIGHT,
            lockstep=False,
            make_hardware_side=FlightPlantSide,
            realtime_watchdog_s=SafetyLimits().command_timeout_s,
            emulator=flight_emulator,
            emulator_url=lambda port: f"udpin://127.0.0.1:{port}",  # MAVSDK URL
            emulator_faults=frozenset({"prearm", "offboard"}),
        ),
    )
}


def target_entry(name: str) -> TargetEntry:
    """The registry entry of ``--target name``; an unknown name is a ``ValueError`` listing the known."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown target {name!r} (known: {', '.join(REGISTRY)})") from None


if TYPE_CHECKING:  # mypy checks that every hosted side satisfies the node's Protocols
    _sim: type[HostedPlantSide] = PacedSimPlantSide
    _rig: type[HardwarePlantSide] = RigPlantSide
    _flight: type[HardwarePlantSide] = FlightPlantSide

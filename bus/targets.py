"""The bench's targets and what each can do: the one place that names them.

A target is what the controller flies: the simulation, the 3-DoF gimbal rig, or a PX4 vehicle. Its
:class:`TargetCapability` says which command the controller sends (the ``capability=`` text of the
plant's ready reply, a ``controller.interface.Capability`` value), which references it can follow,
what it measures and which model the simulation uses for it. Every target can be simulated
(``bench run``, ``bench up``); the rig and flight targets also have a hardware plant side
(``bench up --target rig|flight``), which only the wall clock can pace. Layers above look a
target up here (:func:`target_capability`) instead of comparing its name; ``targets/registry.py``
adds the plant side and the emulator of each.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Literal


class Target(enum.Enum):
    SIM = "sim"
    RIG = "rig"
    FLIGHT = "flight"


#: Target names as scenarios, ``--target`` and recordings spell them.
TARGET_NAMES: tuple[str, ...] = tuple(t.value for t in Target)


@dataclass(frozen=True, slots=True)
class TargetCapability:
    #: Command the controller sends in position mode (``controller.interface.Capability`` value).
    command: Literal["torque_thrust", "attitude_only", "rates_thrust"]
    #: Follows attitude-only references (attitude_sine, attitude_hold).
    attitude_references: bool
    #: Follows position references (hover, waypoints, figure-eight, ...).
    position_references: bool
    #: Measures position (the rig's spherical joint pins it: no position sensor, no position loop).
    measures_position: bool
    #: The model the simulated plant side (and the emulators) integrate for this target.
    sim_model: Literal["quadrotor", "gimbal_rig"]
    #: How an operator prompt names it ("the gimbal rig").
    noun: str


CAPABILITIES: dict[Target, TargetCapability] = {
    Target.SIM: TargetCapability(
        command="torque_thrust",
        attitude_references=True,
        position_references=True,
        measures_position=True,
        sim_model="quadrotor",
        noun="the simulated vehicle",
    ),
    Target.RIG: TargetCapability(
        command="attitude_only",
        attitude_references=True,
        position_references=False,
        measures_position=False,
        sim_model="gimbal_rig",
        noun="the gimbal rig",
    ),
    Target.FLIGHT: TargetCapability(
        command="rates_thrust",
        attitude_references=False,
        position_references=True,
        measures_position=True,
        sim_model="quadrotor",
        noun="the vehicle",
    ),
}


def target_capability(name: str) -> TargetCapability:
    """The capability of target ``name``; an unknown name is a ``ValueError`` listing the known ones.

    Examples
    --------
    >>> target_capability("rig").measures_position
    False
    """
    try:
        return CAPABILITIES[Target(name)]
    except ValueError:
        raise ValueError(f"unknown target {name!r} (known: {', '.join(TARGET_NAMES)})") from None

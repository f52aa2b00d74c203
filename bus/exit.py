"""Why a run (or one vehicle of a batch) ended: the one enum, with one message table.

Every layer reports through it: the plant's physics checks (diverged, crashed, ...), the plant
node (watchdog, stopped, killed) and the hardware targets (motors_cut, link_lost, failsafe). It
sits in ``bus`` because it is on the wire (``EventMsg.exit_reason`` carries its value). Only
:attr:`ExitReason.COMPLETED` is a run that may be reported as ``completed``.
"""

from __future__ import annotations

import enum


class ExitReason(enum.Enum):
    """Reasons a run ends. The value is what the bus, the recordings and ``--json`` carry."""

    COMPLETED = "completed"
    DIVERGED = "diverged"
    CRASHED = "crashed"
    JOINT_LIMIT = "joint_limit"
    SPIN_TOO_HIGH = "spin_too_high"
    TILT_TOO_HIGH = "tilt_too_high"
    OFF_TRACK = "off_track"
    WATCHDOG = "watchdog"
    STOPPED = "stopped"
    KILLED = "killed"
    MOTORS_CUT = "motors_cut"
    LINK_LOST = "link_lost"
    FAILSAFE = "failsafe"

    @property
    def message(self) -> str:
        """One-line human explanation."""
        return _MESSAGES[self]

    @classmethod
    def message_of(cls, value: str) -> str:
        """The message of a reason given by value; an unknown value is returned as it is."""
        try:
            return cls(value).message
        except ValueError:
            return value


_MESSAGES = {
    ExitReason.COMPLETED: "the scenario ran to its end time",
    ExitReason.DIVERGED: "the state became non-finite or left the position/speed bounds",
    ExitReason.CRASHED: "the vehicle hit the ground (z_ned beyond ground level, moving down)",
    ExitReason.JOINT_LIMIT: "the rig reached a roll/pitch mechanical stop",
    ExitReason.SPIN_TOO_HIGH: "a body rate exceeded the spin limit",
    ExitReason.TILT_TOO_HIGH: "the vehicle tilted beyond the envelope (limits.max_tilt_deg)",
    ExitReason.OFF_TRACK: "the vehicle got farther from its reference than limits.max_error_m",
    ExitReason.WATCHDOG: "no valid command within the watchdog timeout; failsafe applied",
    ExitReason.STOPPED: "the operator stopped the run",
    ExitReason.KILLED: "the operator killed the run (motors cut)",
    ExitReason.MOTORS_CUT: "the rig adapter cut the motors (envelope, its own watchdog or a kill)",
    ExitReason.LINK_LOST: "no telemetry from the vehicle within the link timeout",
    ExitReason.FAILSAFE: (
        "the flight adapter took the vehicle back (HOLD/LAND): envelope, geofence or battery"
    ),
}

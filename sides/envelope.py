"""The scenario's ``[limits]`` as one :class:`plant.exit.Envelope`, for every target.

The sim side checks it on the true state every tick (jitted pre-screen, exact check on the rows
it flags); the hardware sides check it on their best-known state from telemetry and, on a
breach, take the vehicle back (rig: motors cut; flight: HOLD / LAND) before the run ends with
the named reason (``docs/safety.md``)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from plant.exit import Envelope
from scenarios.model import Scenario
from scenarios.references import sample as sample_reference


def envelope_of(
    scenario: Scenario, *, joint_limits_rad: tuple[float, float] | None = None, ground: bool = True
) -> Envelope:
    """The envelope of ``scenario``. ``ground=False`` leaves the ground plane to the target (a real
    vehicle sits on the ground before take-off and after landing: its own land detector decides)."""
    lim = scenario.limits
    return Envelope(
        ground_z_ned_m=0.0 if (lim.ground and ground) else None,
        position_bound_m=lim.max_distance_m,
        max_body_rate_rad_s=math.radians(lim.max_body_rate_deg_s),
        max_tilt_rad=math.radians(lim.max_tilt_deg),
        max_error_m=None if scenario.attitude_only else lim.max_error_m,
        joint_limits_rad=joint_limits_rad,
    )


class ReferencePath:
    """The reference position at every control tick, looked up by run time (what
    ``max_error_m`` is measured from)."""

    def __init__(self, scenario: Scenario) -> None:
        hz = scenario.rates.controller_hz
        k_total = int(math.floor(scenario.duration_s * hz + 1e-9)) + 1
        t = np.arange(k_total, dtype=np.float64) * (1.0 / hz)  # as the controller side's ticks
        self._hz = hz
        self._pos: NDArray[np.float64] = np.ascontiguousarray(
            sample_reference(scenario.reference, t).position_ned_m, dtype=np.float64
        )

    @property
    def positions(self) -> NDArray[np.float64]:
        """(K, 3) the reference position of every tick (read-only use)."""
        return self._pos

    def at(self, t_s: float) -> NDArray[np.float64]:
        """(3,) reference position of the tick at run time ``t_s`` (the last one after the end)."""
        k = min(max(round(t_s * self._hz), 0), self._pos.shape[0] - 1)
        row: NDArray[np.float64] = self._pos[k]
        return row

"""The template every disturbance kind follows (``plant/disturbances/README.md``).

A kind is a frozen config dataclass declared with :func:`specs.param`, so the scenario's section
*is* the plant's config (the same fields, defaults, ranges and docs). Its switching times, its
packing into the jitted kernel's constant row ``dc`` (``plant._kernels.D_*``) and its per-step
switch are three methods; :class:`~plant.disturbances.Disturbances` composes them.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Seed §4.2: the trajectory is flown at 8 +/- 2 m; Dryden intensities are evaluated there when no
#: altitude is given (the bench gives the scenario's initial altitude).
SEED_REFERENCE_ALTITUDE_M = 8.0


class DisturbanceKind(Protocol):
    """What :class:`~plant.disturbances.Disturbances` needs of one configured kind."""

    @property
    def enabled(self) -> bool:
        """The scenario's switch: simulated sides hand the plant only enabled kinds; a plant
        applies every config it is given."""
        ...

    def thresholds(self) -> tuple[float, ...]:
        """Sim times [s] at which it switches (its effect depends on ``t >= threshold`` only)."""
        ...

    def pack(self, dc: FloatArray, dt_s: float) -> None:
        """Write its constants for step ``dt_s`` [s] into the kernel row ``dc``."""
        ...

    def switch(self, t_s: float, dc: FloatArray, was_on: bool) -> tuple[bool, list[str]]:
        """Set its switches for the step at ``t_s``; return (on now, new event kinds)."""
        ...


def check_direction(owner: str, v: tuple[float, float, float]) -> None:
    """A direction must be finite and not the zero vector (it is normalised where used)."""
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise ValueError(f"{owner}.direction_ned={v!r}: expected 3 finite numbers")
    if math.hypot(*v) < 1e-6:
        raise ValueError(f"{owner}.direction_ned must not be the zero vector")

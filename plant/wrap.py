"""Angle wrapping for the jitted kernels (the plant's sensors, the runner's block pass), bit for bit
the NumPy / Python expressions they replace."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def mod_two_pi(x: float) -> float:
    """``x % (2 pi)`` with Python's and NumPy's floor remainder (the divisor's sign, +0.0 for an exact
    zero), bit for bit. On [0, 2 pi) the remainder is ``x`` itself, so only a value outside it pays
    for ``fmod`` (numba's ``%`` on floats, the same semantics): an angle wrapped each tick is almost
    always inside."""
    two_pi = 2.0 * math.pi
    return x + 0.0 if 0.0 <= x < two_pi else x % two_pi

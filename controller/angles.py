"""Angle helpers shared by the controller's own laws and the run metrics (pure numpy)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F = NDArray[np.float64]


def wrap_angle(a: F) -> F:
    """Wrap to (-pi, pi].

    Examples
    --------
    >>> float(wrap_angle(np.array([3 * np.pi / 2]))[0]) == -np.pi / 2
    True
    """
    return np.asarray(-((-a + np.pi) % (2 * np.pi) - np.pi), dtype=np.float64)

"""Stand-alone EFESO (seed §3.3, eqs. (74)-(76)) over (N, 3) arrays, for tests and tools.

The cascade controllers run the same jitted core (:func:`controller._kernel.efeso_lanes`).
Model: y'' = F + d, y measured; estimates r1 ~ y, r2 ~ y', r3 ~ d.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from controller import _kernel as K
from controller.cascade import obs_row
from controller.gains import EfesoGains
from controller.interface import FloatArray


@njit(cache=True)
def _efeso_step(S, y, F, t_since, dt, op, wrap):  # type: ignore[no-untyped-def]
    n = S.shape[0]
    Y = np.ascontiguousarray(y.T)  # lane-major (3, N)
    Fl = np.ascontiguousarray(F.T)
    R = np.empty((K.R_ROWS, n))
    K.efeso_lanes(S, 0, Y, Fl, np.ones(n), np.full(n, t_since), dt, op, wrap, -1, R)


class Efeso:
    """EFESO for N vehicles x 3 axes.

    Parameters
    ----------
    gains : EfesoGains
        Observer parameters (defaults: seed §4 position observer).
    n : int
        Number of vehicles.
    wrap_angles : bool
        Treat the output as an angle (errors wrapped to [-pi, pi)).
    """

    def __init__(self, gains: EfesoGains | None = None, n: int = 1, wrap_angles: bool = False) -> None:
        self.gains = gains if gains is not None else EfesoGains()
        self._op = obs_row(self.gains)
        self._S = np.zeros((n, 12))
        self._t0 = 0.0
        self.n = n
        self._wrap = wrap_angles

    def reset(self, t_s: float, y: FloatArray, rate: FloatArray | None = None) -> None:
        """Start at time ``t_s`` [s] on the measurement ``y`` (N, 3) and optional rate."""
        self._S[:] = 0.0
        self._S[:, 0:3] = y
        if rate is not None:
            self._S[:, 3:6] = rate
        self._t0 = float(t_s)

    def step(
        self, t_s: float, dt_s: float, y: FloatArray, f: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Advance over ``dt_s`` [s] with measurement ``y`` and known model input ``f`` (N, 3).

        Returns (y_hat, rate_hat, disturbance_hat), each (N, 3).
        """
        y = np.ascontiguousarray(y, dtype=np.float64)
        f = np.ascontiguousarray(f, dtype=np.float64)
        _efeso_step(self._S, y, f, float(t_s) - self._t0, float(dt_s), self._op, self._wrap)
        return self._S[:, 0:3].copy(), self._S[:, 3:6].copy(), self._S[:, 6:9].copy()

"""PX4's rate loop as the emulated autopilot of rates+thrust targets, for N vehicles at the physics rate.

The simulated plant side closes it between the controller's (rates, normalized thrust) command and
the plant's torque input, as a real PX4 does between offboard set-points and its mixer. One
:class:`~flight.px4_control.RateController` per vehicle.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flight.px4_control import RateController
from plant import params as pp
from plant.state import RATES

F = NDArray[np.float64]


class RateLoop:
    """The emulated autopilot of rates+thrust targets: PX4's rate controller at the physics rate."""

    def __init__(self, quads: list[pp.QuadrotorParams], n: int, *, hover_thrust: float) -> None:
        self.quads = quads
        self.loops = [RateController() for _ in range(n)]
        self._target_rates = np.zeros((n, 3))
        self._thrust_n = np.zeros(n)
        self._torque_max = np.array([pp.max_torque_nm(q) for q in quads])
        # thrust calibration as the PX4-like emulator (flight/px4_emulator.py): the vehicle hovers at
        # MPC_THR_HOVER = hover_thrust, i.e. u_z = thrust_normalized * m g / hover_thrust, capped at
        # the rotors' maximum
        self._thrust_full = np.array([q.mass_kg * q.gravity_m_s2 / hover_thrust for q in quads])
        self._thrust_max = np.array([pp.max_thrust_n(q) for q in quads])

    def target(self, rates_sp: F, thrust_norm: F, out: F) -> None:
        """Write (thrust [N], rate set-points [rad/s]) into ``out`` (n, 4)."""
        out[:, 0] = np.minimum(np.clip(thrust_norm, 0.0, 1.0) * self._thrust_full, self._thrust_max)
        out[:, 1:] = rates_sp

    def torque(self, u: F, state: F, dt: float) -> F:
        out = np.empty_like(u)
        out[:, 0] = u[:, 0]
        for i, loop in enumerate(self.loops):
            norm = loop.update(state[i, RATES], u[i, 1:], dt, False)
            out[i, 1:] = np.asarray(norm) * self._torque_max[i]
        return out

"""Normalized actuator commands <-> physical thrust and torques (one definition for everyone).

PX4's mixer input is normalized: roll, pitch, yaw torque in [-1, 1], thrust in [0, 1]. The
emulators turn those into the plant's ``u = (u_z [N], u_phi, u_theta, u_psi [N m])`` and the
rig adapter turns the controller's torques into them, both with :class:`ActuatorScale`, so the
two ends agree by construction.

Full scale is the plant's own actuator capability (``plant.params.max_thrust_n`` and
``plant.params.max_torque_nm``, seed eqs. (7)-(9) on an X frame with moment arm ``l / sqrt 2``):

* thrust:      ``u_z,max   = 4 c_t Omega_max^2``
* roll, pitch: ``u_phi,max = 2 (l / sqrt 2) c_t (Omega_max^2 - Omega_min^2)`` (two rotors at max,
  the opposite two at min)
* yaw:         ``u_psi,max = 2 c_d (Omega_max^2 - Omega_min^2)``

so a normalized torque of +-1 is the largest torque the mixer can produce about that axis --
an engineering choice documented in docs/rig.md. Emulator and adapter both call
:func:`actuator_scale_from_params`, so they agree by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant.params import QuadrotorParams, RigParams, max_thrust_n, max_torque_nm

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ActuatorScale:
    """Full-scale thrust [N] and torques [N m] that normalized commands of 1 stand for."""

    thrust_max_n: float
    torque_max_nm: tuple[float, float, float]

    def __post_init__(self) -> None:
        vals = (self.thrust_max_n, *self.torque_max_nm)
        if not all(np.isfinite(v) and v > 0 for v in vals):
            raise ValueError(f"actuator full scale must be finite and > 0, got {vals}")

    def normalize_torque(self, torque_nm: ArrayLike) -> FloatArray:
        """N m -> normalized [-1, 1] (clipped). Non-finite input raises ValueError."""
        t = np.asarray(torque_nm, dtype=float)
        if not np.all(np.isfinite(t)):
            raise ValueError("torque must be finite")
        return np.asarray(np.clip(t / np.asarray(self.torque_max_nm), -1.0, 1.0), dtype=float)

    def torque_from_normalized(self, torque_norm: ArrayLike) -> FloatArray:
        """Normalized [-1, 1] (clipped) -> N m."""
        c = np.clip(np.asarray(torque_norm, dtype=float), -1.0, 1.0)
        return np.asarray(c * np.asarray(self.torque_max_nm), dtype=float)

    def normalize_thrust(self, thrust_n: float) -> float:
        """N -> [0, 1] (clipped). Non-finite input raises ValueError."""
        if not np.isfinite(thrust_n):
            raise ValueError("thrust must be finite")
        return float(np.clip(thrust_n / self.thrust_max_n, 0.0, 1.0))

    def thrust_from_normalized(self, thrust_norm: float) -> float:
        """[0, 1] (clipped) -> N."""
        return float(np.clip(thrust_norm, 0.0, 1.0) * self.thrust_max_n)


def actuator_scale_from_params(params: QuadrotorParams | RigParams) -> ActuatorScale:
    """:class:`ActuatorScale` of the plant's vehicle (a rig uses its mounted quadrotor).

    Parameters
    ----------
    params : plant.params.QuadrotorParams or plant.params.RigParams
        True (or nominal) vehicle parameters; full scale = ``max_thrust_n`` / ``max_torque_nm``.

    Examples
    --------
    >>> from plant.params import nominal
    >>> s = actuator_scale_from_params(nominal())
    >>> round(s.thrust_max_n, 1)
    48.0
    """
    quad = params.quad if isinstance(params, RigParams) else params
    return ActuatorScale(max_thrust_n(quad), max_torque_nm(quad))

"""3-DoF spherical-joint attitude test-bed (seed Sec. 5.1.1, Fig. 27), same API as the quadrotor.

The joint fixes the translation (position and velocity stay zero, state layout unchanged);
the vehicle rotates about the joint centre under the rotor torques of eqs. (8)-(9), the
gyroscopic / aerodynamic torques of eq. (6), the pendulum torque of its CoG offset from the
joint, viscous + Coulomb joint friction, wind torque about the joint, and hard roll/pitch
stops (inelastic: the attitude is clamped and the outward Euler rate removed). Yaw is free.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant import _kernels as K
from plant.disturbances import Disturbances, LoadConfig
from plant.params import RigParams
from plant.quadrotor import StepInfo, _base_row, _inertia_point, _RigidBodyPlant, _set_inertia
from plant.state import QUAT, euler_from_quat

FloatArray = NDArray[np.float64]

__all__ = ["GimbalRig", "StepInfo", "rig_param_row"]


def rig_param_row(r: RigParams, load: LoadConfig | None = None) -> FloatArray:
    """Kernel parameter row of the rig: inertia and first moment of mass about the joint.

    ``J_joint = J + m (|d|^2 I - d d^T) + J_frame (+ load point inertia)``, with the vehicle CoG
    at ``d = (0, 0, cog_offset)`` and the load at ``d + r_L``; pendulum torque
    ``(m d + m_L (d + r_L)) x R^T (0, 0, g)``.
    """
    q = r.quad
    row = _base_row(q)
    d = np.array([0.0, 0.0, r.cog_offset_m])
    J = np.diag(np.asarray(q.inertia_kg_m2, dtype=np.float64))
    J = J + _inertia_point(q.mass_kg, d) + np.diag(np.asarray(r.frame_inertia_kg_m2, dtype=np.float64))
    first_moment = q.mass_kg * d
    if load is not None and load.mass_kg > 0.0:
        rl = d + np.asarray(load.position_body_m, dtype=np.float64)
        J = J + _inertia_point(load.mass_kg, rl)
        first_moment = first_moment + load.mass_kg * rl
        row[K.C_MASS] = q.mass_kg + load.mass_kg
    row[K.C_MR : K.C_MR + 3] = first_moment
    row[K.C_RA : K.C_RA + 3] = (0.0, 0.0, r.aero_center_offset_m)
    row[K.C_BV] = r.joint_viscous_nm_s
    row[K.C_CC] = r.joint_coulomb_nm
    row[K.C_WS] = r.coulomb_smoothing_rad_s
    row[K.C_LIM_R] = r.roll_limit_rad
    row[K.C_LIM_P] = r.pitch_limit_rad
    _set_inertia(row, J)
    return row


class GimbalRig(_RigidBodyPlant):
    """N independent attitude rigs; same constructor / ``state`` / ``reset`` / ``step`` as Quadrotor.

    Parameters
    ----------
    params : RigParams or sequence of RigParams
        One record for all rigs, or one per rig.
    n : int
        Number of rigs.
    disturbances : Disturbances, optional
        Fan / load (Dryden also works: the wind torque acts about the joint).
    """

    _rig = True

    def __init__(
        self,
        params: RigParams | Sequence[RigParams],
        n: int = 1,
        *,
        disturbances: Disturbances | None = None,
    ) -> None:
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        if isinstance(params, RigParams):
            rigs = [params] * n
        else:
            rigs = list(params)
            if len(rigs) != n or not all(isinstance(r, RigParams) for r in rigs):
                raise ValueError(f"expected one RigParams or a sequence of {n}, got {len(rigs)} items")
        self._rigs = rigs
        rows = np.stack([rig_param_row(r) for r in rigs])
        super().__init__(n, rows, [r.quad for r in rigs], disturbances)
        self.state[:, 0:6] = 0.0

    @property
    def params(self) -> list[RigParams]:
        """Per-rig parameter records."""
        return list(self._rigs)

    def _rows_with_load(self, load: LoadConfig) -> FloatArray:
        return np.stack([rig_param_row(r, load) for r in self._rigs])

    def reset(self, state: ArrayLike) -> None:
        """Set the state (n, 17); position/velocity are forced to zero.

        Raises
        ------
        ValueError
            As :meth:`Quadrotor.reset`, or roll/pitch beyond the joint stops.
        """
        super().reset(state)
        self.state[:, 0:6] = 0.0
        e = euler_from_quat(self.state[:, QUAT])
        lim = self._P[:, [K.C_LIM_R, K.C_LIM_P]]
        if np.any(np.abs(e[:, :2]) > lim + 1e-12):
            raise ValueError(
                f"initial roll/pitch {e[:, :2].tolist()} rad beyond the joint stops {lim.tolist()}"
            )

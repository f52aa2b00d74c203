"""Mixer (seed eqs. (7)-(9)) and its saturating inverse, typed wrappers over the kernels.

Geometry (plant/params.py): X frame, rotor 1 front-right, 2 rear-left, 3 front-left,
4 rear-right, moment arm l / sqrt(2); spins (+, +, -, -) about body z.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant import _kernels as K
from plant.params import QuadrotorParams, as_param_list
from plant.quadrotor import quad_param_row

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def _rows(params: QuadrotorParams | Sequence[QuadrotorParams], n: int) -> FloatArray:
    return np.stack([quad_param_row(q) for q in as_param_list(params, n)])


def mix(omega_rad_s: ArrayLike, params: QuadrotorParams | Sequence[QuadrotorParams]) -> FloatArray:
    """Rotor speeds (N, 4) [rad/s] -> (N, 4) (u_z [N], u_phi, u_theta, u_psi [N m]), eqs. (7)-(9)."""
    w = np.ascontiguousarray(np.atleast_2d(np.asarray(omega_rad_s, dtype=np.float64)))
    if w.ndim != 2 or w.shape[1] != 4:
        raise ValueError(f"omega_rad_s must have shape (N, 4), got {w.shape}")
    out = np.empty_like(w)
    K.forward_mix(w, _rows(params, w.shape[0]), out)
    return out


def inverse_mix(
    u: ArrayLike, params: QuadrotorParams | Sequence[QuadrotorParams]
) -> tuple[FloatArray, BoolArray]:
    """Controls (N, 4) -> rotor-speed commands (N, 4) [rad/s] within [Omega_min, Omega_max].

    Saturation priority: roll/pitch, then collective thrust, then yaw (see README).

    Returns
    -------
    omega_cmd_rad_s : (N, 4)
    saturated : (N,) bool
        The request was modified (or was non-finite, in which case rotors idle).
    """
    ua = np.ascontiguousarray(np.atleast_2d(np.asarray(u, dtype=np.float64)))
    if ua.ndim != 2 or ua.shape[1] != 4:
        raise ValueError(f"u must have shape (N, 4), got {ua.shape}")
    cmd = np.empty_like(ua)
    flags = np.zeros((ua.shape[0], 2), dtype=np.bool_)
    K.inverse_mix_batch(ua, _rows(params, ua.shape[0]), cmd, flags)
    return cmd, flags[:, 0] | flags[:, 1]

"""State layout of the plant and attitude conversions (frames: docs/frames.md).

The true state of N vehicles is an ``(N, 17)`` float64 array::

    [0:3]   position NED [m]            (CoG; altitude = -z)
    [3:6]   velocity NED [m/s]
    [6:10]  unit quaternion (w, x, y, z), body (FRD) -> world (NED)
    [10:13] body rates p, q, r [rad/s] (FRD)
    [13:17] rotor speeds Omega_1..4 [rad/s] (numbering: plant/params.py)

Euler angles are ZYX (yaw psi, pitch theta, roll phi) and only used at the interfaces;
the plant integrates the quaternion (no small-angle approximation, no gimbal lock).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant.params import QuadrotorParams, hover_rotor_speed_rad_s, nominal

FloatArray = NDArray[np.float64]

STATE_DIM = 17
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
RATES = slice(10, 13)
ROTORS = slice(13, 17)


def quat_from_euler(euler_rad: ArrayLike) -> FloatArray:
    """Unit quaternion (w, x, y, z) of ZYX Euler angles.

    Parameters
    ----------
    euler_rad : array_like, shape (..., 3)
        Roll phi, pitch theta, yaw psi [rad] (ZYX convention, docs/frames.md).

    Returns
    -------
    ndarray, shape (..., 4)
        Body -> world quaternion, scalar first, ``w >= 0`` not enforced.

    Examples
    --------
    >>> quat_from_euler([0.0, 0.0, 0.0])
    array([1., 0., 0., 0.])
    """
    e = np.asarray(euler_rad, dtype=np.float64)
    if e.shape[-1:] != (3,):
        raise ValueError(f"euler_rad must have shape (..., 3), got {e.shape}")
    hr, hp, hy = 0.5 * e[..., 0], 0.5 * e[..., 1], 0.5 * e[..., 2]
    cr, sr = np.cos(hr), np.sin(hr)
    cp, sp = np.cos(hp), np.sin(hp)
    cy, sy = np.cos(hy), np.sin(hy)
    q = np.empty(e.shape[:-1] + (4,))
    q[..., 0] = cr * cp * cy + sr * sp * sy
    q[..., 1] = sr * cp * cy - cr * sp * sy
    q[..., 2] = cr * sp * cy + sr * cp * sy
    q[..., 3] = cr * cp * sy - sr * sp * cy
    return q


def euler_from_quat(q: ArrayLike) -> FloatArray:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of a body -> world quaternion.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Quaternion (w, x, y, z); normalised here. Pitch is clipped to [-pi/2, pi/2] at the
        singularity; roll and yaw are in (-pi, pi].

    Returns
    -------
    ndarray, shape (..., 3)
    """
    qa = np.asarray(q, dtype=np.float64)
    if qa.shape[-1:] != (4,):
        raise ValueError(f"q must have shape (..., 4), got {qa.shape}")
    qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
    w, x, y, z = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    out = np.empty(qa.shape[:-1] + (3,))
    out[..., 0] = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    out[..., 1] = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    out[..., 2] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


def euler_of(q: Sequence[float]) -> tuple[float, float, float]:
    """:func:`euler_from_quat` of one quaternion (w, x, y, z), bit for bit, in about 2 us instead
    of 14 (a node's truth block asks for it every tick).

    The same arithmetic in the same order on Python floats, and NumPy's own ``arctan2`` /
    ``arcsin`` (which may take SIMD loops that differ from libm's by an ulp): so equal to the last
    bit, not merely close (tested with Hypothesis).

    Examples
    --------
    >>> euler_of((1.0, 0.0, 0.0, 0.0))
    (0.0, 0.0, 0.0)
    """
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0:  # IEEE division by zero (inf, NaN), which Python floats refuse: NumPy's own path
        with np.errstate(invalid="ignore", divide="ignore"):
            a, b, c = euler_from_quat(np.array([w, x, y, z])).tolist()
        return (a, b, c)
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (float(roll), float(pitch), float(yaw))


def rotation_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrices R (body FRD -> world NED) of unit quaternions, shape (..., 3, 3)."""
    qa = np.asarray(q, dtype=np.float64)
    w, x, y, z = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    r = np.empty(qa.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[..., 0, 1] = 2.0 * (x * y - w * z)
    r[..., 0, 2] = 2.0 * (x * z + w * y)
    r[..., 1, 0] = 2.0 * (x * y + w * z)
    r[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[..., 1, 2] = 2.0 * (y * z - w * x)
    r[..., 2, 0] = 2.0 * (x * z - w * y)
    r[..., 2, 1] = 2.0 * (y * z + w * x)
    r[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return r


def _rows(value: ArrayLike, n: int, width: int, name: str) -> FloatArray:
    a = np.asarray(value, dtype=np.float64)
    try:
        out = np.broadcast_to(a, (n, width)).copy()
    except ValueError:
        raise ValueError(f"{name} must broadcast to ({n}, {width}), got shape {a.shape}") from None
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} contains non-finite values")
    return out


def make_state(
    n: int,
    position_ned_m: ArrayLike = (0.0, 0.0, 0.0),
    velocity_ned_m_s: ArrayLike = (0.0, 0.0, 0.0),
    euler_rad: ArrayLike = (0.0, 0.0, 0.0),
    body_rates_rad_s: ArrayLike = (0.0, 0.0, 0.0),
    rotor_speed_rad_s: ArrayLike | None = None,
    *,
    params: QuadrotorParams | None = None,
) -> FloatArray:
    """Build an ``(n, 17)`` true state; every argument broadcasts over the n vehicles.

    Parameters
    ----------
    n : int
        Number of vehicles (>= 1).
    position_ned_m : array_like (3,) or (n, 3)
        Position NED [m]; the seed's "z = 8 m" is ``z_ned = -8``.
    velocity_ned_m_s : array_like (3,) or (n, 3)
        Velocity NED [m/s].
    euler_rad : array_like (3,) or (n, 3)
        Roll, pitch, yaw [rad] (ZYX).
    body_rates_rad_s : array_like (3,) or (n, 3)
        p, q, r [rad/s] (FRD).
    rotor_speed_rad_s : array_like () / (4,) / (n, 4), optional
        Rotor speeds [rad/s]; default: hover speed of ``params`` (eq. (7): 4 c_t W^2 = m g).
    params : QuadrotorParams, optional
        Used only for the hover default; :func:`plant.params.nominal` if omitted.

    Examples
    --------
    >>> make_state(2, position_ned_m=(0.0, 0.0, -8.0)).shape
    (2, 17)
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    x = np.empty((n, STATE_DIM))
    x[:, POS] = _rows(position_ned_m, n, 3, "position_ned_m")
    x[:, VEL] = _rows(velocity_ned_m_s, n, 3, "velocity_ned_m_s")
    x[:, QUAT] = quat_from_euler(_rows(euler_rad, n, 3, "euler_rad"))
    x[:, RATES] = _rows(body_rates_rad_s, n, 3, "body_rates_rad_s")
    if rotor_speed_rad_s is None:
        x[:, ROTORS] = hover_rotor_speed_rad_s(params if params is not None else nominal())
    else:
        x[:, ROTORS] = _rows(rotor_speed_rad_s, n, 4, "rotor_speed_rad_s")
    return x

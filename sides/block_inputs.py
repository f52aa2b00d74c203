"""A block of ticks -> the tracking errors and inputs the metrics fold in, in two jitted passes.

The runner (:func:`sides.runner.fly`) judges every vehicle on its errors ``[x, y, z, phi, theta,
psi]`` (position minus reference, Euler angles minus set-point wrapped to (-pi, pi]) and on the
inputs whose IADU is reported (``x -> theta_d, y -> phi_d, z -> u_z``, then the torques, or the
body-rate set-points in rates+thrust mode, NaN as 0). As some twenty NumPy passes over (B, n, 6)
temporaries this was a fifth of a 625-vehicle FNHNTSMC shard's time; here it is one pass before
NumPy's ``arctan2`` / ``arcsin`` and one after.

Bits: the passes do the NumPy expressions' IEEE operations in their order (the quaternion's norm
as ``np.linalg.norm`` sums its squares, left to right; ``%`` with NumPy's floor-remainder
semantics; ``nan_to_num``'s infinities), and the Euler angles' transcendental functions stay
NumPy's own, called on contiguous arrays as before (NumPy's SIMD ``arctan2`` can differ from
libm's by an ulp). ``tests/test_block_inputs.py`` holds them to the NumPy expressions bit for bit.
The tilt-limit flag alone uses libm's ``cos`` / ``acos`` (and only near the limit): it compares
against the limit minus 1e-6 rad, so an ulp cannot change it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from plant.wrap import mod_two_pi

F = NDArray[np.float64]

_BIG = float(np.finfo(np.float64).max)


class BlockInputs:
    """Buffers for up to ``cap`` ticks of ``n`` vehicles, allocated once and reused per block."""

    def __init__(self, cap: int, n: int) -> None:
        self._args = np.empty((5, cap, n))  # atan2 / asin arguments of phi, theta, psi
        self._ang = np.empty((3, cap, n))  # phi, theta, psi
        self.e = np.empty((cap, n, 6))
        self.u = np.empty((cap, n, 6))
        self.euler0 = np.empty((cap, 3))  # vehicle 0's Euler angles (the run's log)
        self.tilt_count = np.zeros(n)

    def compute(
        self,
        state: F,
        ref_position: F,
        euler_sp: F,
        thrust: F,
        torque: F,
        rates_sp: F,
        active: NDArray[np.bool_],
        *,
        attitude_only: bool,
        rates_mode: bool,
        max_tilt_rad: float,
    ) -> int:
        """Fill ``e``, ``u`` and ``euler0`` for the ``B = state.shape[0]`` ticks of ``state`` (B, n,
        17; the plant's state layout), and ``tilt_count`` (n,) with each vehicle's active ticks whose
        set-point sat on the tilt limit (0 in attitude-only runs). Returns B."""
        b, n = int(state.shape[0]), int(state.shape[1])
        args, ang = self._args, self._ang
        if b != args.shape[1]:  # a run's last block: contiguous buffers of its size, so that the
            args, ang = np.empty((5, b, n)), np.empty((3, b, n))  # kernels see one array layout
        _quat_args(state, args)
        np.arctan2(args[0], args[1], out=ang[0])
        np.arcsin(args[2], out=ang[1])
        np.arctan2(args[3], args[4], out=ang[2])
        _errors_inputs(
            state, ang, ref_position, euler_sp, thrust, torque, rates_sp, active,
            attitude_only, rates_mode, max_tilt_rad - 1e-6,
            self.e[:b], self.u[:b], self.euler0[:b], self.tilt_count,
        )  # fmt: skip
        return b


@njit(cache=True, error_model="numpy")  # a zero quaternion gives NaN, as NumPy
def _quat_args(state: F, args: F) -> None:
    """``args[:, b, i]``: the arguments of ``arctan2`` (roll), ``arcsin`` (pitch, clipped to [-1, 1])
    and ``arctan2`` (yaw) of :func:`plant.state.euler_from_quat` for the quaternion at
    ``state[b, i, 6:10]``, normalised first."""
    nb, n = state.shape[0], state.shape[1]
    for b in range(nb):
        for i in range(n):
            w0, x0, y0, z0 = state[b, i, 6], state[b, i, 7], state[b, i, 8], state[b, i, 9]
            nrm = math.sqrt(((w0 * w0 + x0 * x0) + y0 * y0) + z0 * z0)
            w, x, y, z = w0 / nrm, x0 / nrm, y0 / nrm, z0 / nrm
            args[0, b, i] = 2.0 * (w * x + y * z)
            args[1, b, i] = 1.0 - 2.0 * (x * x + y * y)
            s = 2.0 * (w * y - z * x)
            if s < -1.0:
                s = -1.0
            elif s > 1.0:
                s = 1.0
            args[2, b, i] = s
            args[3, b, i] = 2.0 * (w * z + x * y)
            args[4, b, i] = 1.0 - 2.0 * (y * y + z * z)


@njit(cache=True, inline="always")
def _wrap(a: float) -> float:
    """:func:`controller.angles.wrap_angle` of one value, ``-((-a + pi) % 2 pi - pi)`` with NumPy's
    floor remainder (:func:`plant.wrap.mod_two_pi`: ``fmod`` only outside (-pi, pi])."""
    return -(mod_two_pi(-a + np.pi) - np.pi)


@njit(cache=True, inline="always")
def _finite_or(v: float, nan: float) -> float:
    """``np.nan_to_num(v, nan=nan)``: NaN -> ``nan``, +-inf -> the largest finite float."""
    if v != v:
        return nan
    if v == math.inf:
        return _BIG
    if v == -math.inf:
        return -_BIG
    return v


@njit(cache=True, inline="always")
def _on_tilt_limit(phi: float, theta: float, tilt_min: float) -> bool:
    """The thrust vector's tilt ``acos(cos phi cos theta)`` >= ``tilt_min``. The tilt is at most
    ``sqrt(phi^2 + theta^2)`` (``ln cos sqrt(s)`` is concave in s, hence subadditive), so a set-point
    inside that circle needs no ``cos``: the common case, which made this check most of the pass."""
    if phi * phi + theta * theta < (tilt_min * (1.0 - 1e-9)) ** 2:
        return False
    c = _finite_or(math.cos(phi) * math.cos(theta), 1.0)
    return math.acos(min(max(c, -1.0), 1.0)) >= tilt_min


@njit(cache=True, error_model="numpy")
def _errors_inputs(  # type: ignore[no-untyped-def]
    state,
    ang,
    ref,
    sp,
    thrust,
    torque,
    rates_sp,
    active,
    attitude_only,
    rates_mode,
    tilt_min,
    e,
    u,
    euler0,
    tilt,
):
    """The errors ``e`` and inputs ``u`` (B, n, 6), vehicle 0's angles and the tilt counts, from the
    Euler angles ``ang`` (3, B, n) NumPy computed from :func:`_quat_args`."""
    nb, n = state.shape[0], state.shape[1]
    for i in range(n):
        tilt[i] = 0.0
    for b in range(nb):
        for i in range(n):
            for j in range(3):
                e[b, i, j] = 0.0 if attitude_only else state[b, i, j] - ref[b, j]
                e[b, i, 3 + j] = _wrap(ang[j, b, i] - sp[b, i, j])
            u[b, i, 0] = _finite_or(sp[b, i, 1], 0.0)
            u[b, i, 1] = _finite_or(sp[b, i, 0], 0.0)
            u[b, i, 2] = _finite_or(thrust[b, i], 0.0)
            for j in range(3):
                u[b, i, 3 + j] = _finite_or(rates_sp[b, i, j] if rates_mode else torque[b, i, j], 0.0)
            if not attitude_only and active[b, i] and _on_tilt_limit(sp[b, i, 0], sp[b, i, 1], tilt_min):
                tilt[i] += 1.0
        for j in range(3):
            euler0[b, j] = ang[j, b, 0]

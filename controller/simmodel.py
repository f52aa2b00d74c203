"""A small rigid-body quadrotor model for controller tuning and tests (NOT the bench plant).

The bench's plant lives in ``plant/`` (which ``controller/`` must not import). This model is
the seed's own design model, eqs. (2)-(4) with (12)-(13) structure: NED world, FRD body,
ZYX Euler angles with the full kinematics (3), rigid-body rotation J w' = tau - w x J w, thrust
along body -z, linear drag, additive external accelerations. Integrated with classic RK4 at a
fixed step with the command held (ZOH) over the step. Vectorised over N vehicles.
Pure maths: time and dt are arguments.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from controller.interface import Capability, Command, FloatArray, Measurement, Reference
from specs import seed as seed_table1

# state columns: 0:3 position NED [m], 3:6 velocity NED [m/s], 6:9 Euler ZYX [rad], 9:12 body rates [rad/s]


@dataclass(frozen=True, slots=True)
class RigidBodyParams:
    """True vehicle of the test model (defaults = seed Table 1; the controller may believe otherwise)."""

    mass_kg: float = seed_table1.MASS_KG
    inertia_kg_m2: tuple[float, float, float] = seed_table1.INERTIA_KG_M2
    gravity_m_s2: float = seed_table1.GRAVITY_M_S2
    drag_1_s: tuple[float, float, float] = (0.0, 0.0, 0.0)  # k/m of (13) [1/s]
    max_thrust_n: float = 2.0 * seed_table1.MASS_KG * seed_table1.GRAVITY_M_S2
    max_torque_nm: tuple[float, float, float] = (3.97, 3.97, 0.28)


@njit(cache=True)
def _deriv(x, thrust, tau, m, j, g, drag, d_pos, d_att):  # type: ignore[no-untyped-def]
    n = x.shape[0]
    dx = np.empty_like(x)
    for i in range(n):
        phi, th, psi = x[i, 6], x[i, 7], x[i, 8]
        pr, qr, rr = x[i, 9], x[i, 10], x[i, 11]
        sph, cph, sth, cth = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
        sps, cps = math.sin(psi), math.cos(psi)
        col = (cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth)
        for k in range(3):
            dx[i, k] = x[i, 3 + k]
            dx[i, 3 + k] = -thrust[i] / m * col[k] - drag[k] * x[i, 3 + k] + d_pos[i, k]
        dx[i, 5] += g
        if abs(cth) < 1e-6:
            cth = 1e-6
        tth = sth / cth
        dx[i, 6] = pr + sph * tth * qr + cph * tth * rr
        dx[i, 7] = cph * qr - sph * rr
        dx[i, 8] = (sph * qr + cph * rr) / cth
        jx, jy, jz = j[0], j[1], j[2]
        dx[i, 9] = (tau[i, 0] - (qr * jz * rr - rr * jy * qr)) / jx + d_att[i, 0]
        dx[i, 10] = (tau[i, 1] - (rr * jx * pr - pr * jz * rr)) / jy + d_att[i, 1]
        dx[i, 11] = (tau[i, 2] - (pr * jy * qr - qr * jx * pr)) / jz + d_att[i, 2]
    return dx


@njit(cache=True)
def _rk4(x, u, tau, m, j, g, drag, d0, dm, d1, dt):  # type: ignore[no-untyped-def]
    k1 = _deriv(x, u, tau, m, j, g, drag, d0[0], d0[1])
    k2 = _deriv(x + 0.5 * dt * k1, u, tau, m, j, g, drag, dm[0], dm[1])
    k3 = _deriv(x + 0.5 * dt * k2, u, tau, m, j, g, drag, dm[0], dm[1])
    k4 = _deriv(x + dt * k3, u, tau, m, j, g, drag, d1[0], d1[1])
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class RigidBodyModel:
    """N rigid-body quadrotors, RK4. ``step(dt, thrust (N,), torque (N,3), t)``.

    Parameters
    ----------
    params : RigidBodyParams
        True vehicle.
    x0 : (N, 12) array
        Initial state (columns: position, velocity, Euler, body rates).
    disturbance : callable or None
        ``d(t) -> (d_pos (N,3) [m/s^2], d_att (N,3) [rad/s^2])`` external accelerations.
    """

    def __init__(
        self,
        params: RigidBodyParams,
        x0: FloatArray,
        disturbance: Callable[[float], tuple[FloatArray, FloatArray]] | None = None,
    ) -> None:
        self.p = params
        self.x = np.array(x0, dtype=np.float64, copy=True)
        self.n = self.x.shape[0]
        self.dist = disturbance
        self._j = np.asarray(params.inertia_kg_m2, dtype=np.float64)
        self._drag = np.asarray(params.drag_1_s, dtype=np.float64)
        self._zero = np.zeros((self.n, 3))

    def _d(self, t: float) -> tuple[FloatArray, FloatArray]:
        if self.dist is None:
            return self._zero, self._zero
        return self.dist(t)

    def step(self, t: float, dt: float, thrust: FloatArray, torque: FloatArray) -> None:
        """Advance by ``dt`` [s] with thrust [N] and body torques [N m] held (saturated to the
        vehicle's limits)."""
        p = self.p
        u = np.clip(np.nan_to_num(thrust, nan=0.0), 0.0, p.max_thrust_n)
        lim = np.asarray(p.max_torque_nm)
        tau = np.clip(np.nan_to_num(torque, nan=0.0), -lim, lim)
        d0 = self._d(t)
        dm = self._d(t + 0.5 * dt)
        d1 = self._d(t + dt)
        self.x = _rk4(self.x, u, tau, p.mass_kg, self._j, p.gravity_m_s2, self._drag, d0, dm, d1, dt)
        self.x[:, 6:9] = (self.x[:, 6:9] + np.pi) % (2 * np.pi) - np.pi

    def measurement(self, velocity: bool = False) -> Measurement:
        """Perfect sensors (velocity NaN unless ``velocity``)."""
        x = self.x
        v = x[:, 3:6].copy() if velocity else np.full((self.n, 3), np.nan)
        return Measurement(x[:, 0:3].copy(), v, x[:, 6:9].copy(), x[:, 9:12].copy())


def hover_reference(position: tuple[float, float, float] = (0.0, 0.0, -1.0), yaw: float = 0.0) -> Reference:
    """Constant position/yaw set-point (1, 3) arrays."""
    z = np.zeros((1, 3))
    return Reference(np.array([position], dtype=float), z, z, np.array([[0.0, 0.0, yaw]]), z, z)


def fly(
    controller: object,
    model: RigidBodyModel,
    reference: Callable[[float], Reference],
    t_end_s: float,
    dt_s: float,
    capability: Capability = Capability.TORQUE_THRUST,
    noise: Callable[[Measurement], Measurement] | None = None,
    velocity: bool = False,
) -> dict[str, FloatArray]:
    """Closed loop: controller at ``dt_s`` on the model (one RK4 step per tick). Returns logs
    ``t (K,), x (K, N, 12), thrust (K, N), torque (K, N, 3), euler_sp (K, N, 3), d_pos, d_att``."""
    k = int(round(t_end_s / dt_s))
    n = model.n
    xs = np.empty((k, n, 12))
    th = np.empty((k, n))
    tq = np.empty((k, n, 3))
    esp = np.empty((k, n, 3))
    dpe = np.empty((k, n, 3))
    dae = np.empty((k, n, 3))
    ts: FloatArray = np.arange(k, dtype=np.float64) * dt_s
    meas = model.measurement(velocity)
    controller.reset(0.0, noise(meas) if noise else meas)  # type: ignore[attr-defined]
    for i in range(k):
        t = float(ts[i])
        meas = model.measurement(velocity)
        if noise is not None:
            meas = noise(meas)
        cmd: Command = controller.step(t, dt_s, meas, reference(t))  # type: ignore[attr-defined]
        xs[i] = model.x
        th[i] = cmd.thrust_n
        tq[i] = cmd.torque_nm
        esp[i] = cmd.euler_sp_rad
        dpe[i] = cmd.disturbance_est_position
        dae[i] = cmd.disturbance_est_attitude
        if capability == Capability.ATTITUDE_ONLY:
            model.x[:, 0:6] = 0.0
        model.step(t, dt_s, cmd.thrust_n, cmd.torque_nm)
    return {"t": ts, "x": xs, "thrust": th, "torque": tq, "euler_sp": esp, "d_pos": dpe, "d_att": dae}

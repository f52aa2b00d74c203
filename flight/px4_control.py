"""PX4-like onboard control laws of the emulated autopilot (pure maths: no I/O, no clock).

* :class:`RateController` -- PX4 ``src/lib/rate_control/rate_control.cpp``: P + I + D on body
  rates, D on the measured angular acceleration, integrator frozen while landed, output a
  normalized torque in [-1, 1]. Defaults are PX4 ``MC_ROLLRATE_*``, ``MC_PITCHRATE_*``,
  ``MC_YAWRATE_*`` (mc_rate_control_params.c, PX4 1.11-1.13).
* :func:`attitude_rate_setpoint` -- PX4 ``AttitudeControl``: rate set-point proportional to the
  quaternion error (``MC_ROLL_P``, ``MC_PITCH_P``, ``MC_YAW_P``), rates limited.
* :class:`PositionHold` -- a simplified PX4 position controller (P on position -> velocity,
  P on velocity -> acceleration, thrust vector -> attitude) used in HOLD / POSCTL / LAND.

Frames: NED world, FRD body, quaternion (w, x, y, z) body -> world (docs/frames.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from specs.px4 import MPC_THR_HOVER
from specs.seed import GRAVITY_M_S2

FloatArray = NDArray[np.float64]


def quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product ``a * b`` of (w, x, y, z) quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_conj(q: FloatArray) -> FloatArray:
    """Conjugate (inverse of a unit quaternion)."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_to_euler(q: FloatArray) -> FloatArray:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of a body->NED (w, x, y, z) quaternion."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def euler_to_quat(roll: float, pitch: float, yaw: float) -> FloatArray:
    """(w, x, y, z) quaternion of ZYX Euler angles [rad]."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_from_rotmat(r: FloatArray) -> FloatArray:
    """(w, x, y, z) quaternion of a rotation matrix (Shepperd's method)."""
    tr = float(np.trace(r))
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2.0
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2.0
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2.0
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    out = np.array(q, dtype=float)
    return np.asarray(out / np.linalg.norm(out), dtype=float)


def quat_to_rotmat(q: FloatArray) -> FloatArray:
    """Rotation matrix (body -> world) of a (w, x, y, z) quaternion."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True, slots=True)
class RateGains:
    """PX4 multicopter rate-controller gains (normalized torque per rad/s), PX4 1.11-1.13 defaults."""

    #: MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P [1/(rad/s)].
    p: tuple[float, float, float] = (0.15, 0.15, 0.2)
    #: MC_ROLLRATE_I, MC_PITCHRATE_I, MC_YAWRATE_I [1/rad].
    i: tuple[float, float, float] = (0.2, 0.2, 0.1)
    #: MC_ROLLRATE_D, MC_PITCHRATE_D, MC_YAWRATE_D [1/(rad/s^2)].
    d: tuple[float, float, float] = (0.003, 0.003, 0.0)
    #: MC_ROLLRATE_FF, MC_PITCHRATE_FF, MC_YAWRATE_FF [1/(rad/s)].
    ff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM [-] integrator limits.
    int_lim: tuple[float, float, float] = (0.3, 0.3, 0.3)
    #: MC_DTERM_CUTOFF [Hz] low-pass on the angular acceleration used by the D term.
    dterm_cutoff_hz: float = 30.0


@dataclass(slots=True)
class RateController:
    """PX4-like body-rate PID producing a normalized torque in [-1, 1] per axis."""

    gains: RateGains = field(default_factory=RateGains)
    _integral: FloatArray = field(default_factory=lambda: np.zeros(3))
    _prev_rate: FloatArray | None = None
    _accel_f: FloatArray = field(default_factory=lambda: np.zeros(3))

    def reset(self) -> None:
        """Clear integrator and derivative filter."""
        self._integral = np.zeros(3)
        self._prev_rate = None
        self._accel_f = np.zeros(3)

    def update(self, rate: FloatArray, rate_sp: FloatArray, dt_s: float, landed: bool) -> FloatArray:
        """One rate-control step.

        Parameters
        ----------
        rate : (3,) measured body rates p, q, r [rad/s] (FRD).
        rate_sp : (3,) body-rate set-point [rad/s].
        dt_s : control period [s] (> 0).
        landed : freeze the integrator on the ground (PX4 does, to avoid wind-up before take-off).

        Returns
        -------
        (3,) normalized torque in [-1, 1].
        """
        if dt_s <= 0.0:
            raise ValueError("dt_s must be > 0")
        g = self.gains
        rate = np.asarray(rate, dtype=float)
        rate_sp = np.asarray(rate_sp, dtype=float)
        if self._prev_rate is None:
            self._prev_rate = rate.copy()
        accel = (rate - self._prev_rate) / dt_s
        self._prev_rate = rate.copy()
        if g.dterm_cutoff_hz > 0:
            alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * g.dterm_cutoff_hz))
            self._accel_f = self._accel_f + alpha * (accel - self._accel_f)
        else:
            self._accel_f = accel
        err = rate_sp - rate
        p, i, d, ff = (np.asarray(x) for x in (g.p, g.i, g.d, g.ff))
        torque = p * err + self._integral - d * self._accel_f + ff * rate_sp
        if not landed:
            # PX4 i_factor: shrink the integral gain for big errors (> 400 deg/s -> 0).
            i_factor = np.clip(1.0 - (err / math.radians(400.0)) ** 2, 0.0, 1.0)
            lim = np.asarray(g.int_lim)
            self._integral = np.clip(self._integral + i * i_factor * err * dt_s, -lim, lim)
        return np.asarray(np.clip(torque, -1.0, 1.0), dtype=float)


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    """PX4 MC attitude P gains and rate limits (mc_att_control_params.c defaults)."""

    #: MC_ROLL_P, MC_PITCH_P, MC_YAW_P [1/s].
    p: tuple[float, float, float] = (6.5, 6.5, 2.8)
    #: MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX [deg/s].
    rate_max_deg_s: tuple[float, float, float] = (220.0, 220.0, 200.0)


def attitude_rate_setpoint(q: FloatArray, q_sp: FloatArray, gains: AttitudeGains | None = None) -> FloatArray:
    """Body-rate set-point [rad/s] driving attitude ``q`` to ``q_sp`` (both body -> NED, w x y z).

    ``rate_sp = 2 K sign(w_e) v_e`` with ``q_e = q^-1 q_sp`` (PX4 AttitudeControl without the
    yaw-weight split), then clipped to the rate limits.
    """
    g = gains or AttitudeGains()
    qe = quat_mul(quat_conj(q), q_sp)
    sgn = 1.0 if qe[0] >= 0 else -1.0
    rate = 2.0 * sgn * qe[1:] * np.asarray(g.p)
    lim = np.radians(np.asarray(g.rate_max_deg_s))
    return np.asarray(np.clip(rate, -lim, lim), dtype=float)


@dataclass(frozen=True, slots=True)
class PositionGains:
    """Simplified PX4 MPC gains (mc_pos_control_params.c defaults)."""

    #: MPC_XY_P, MPC_XY_P, MPC_Z_P [1/s].
    pos_p: tuple[float, float, float] = (0.95, 0.95, 1.0)
    #: MPC_XY_VEL_P_ACC, MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC [1/s].
    vel_p: tuple[float, float, float] = (1.8, 1.8, 4.0)
    #: MPC_XY_VEL_MAX [m/s] and MPC_Z_VEL_MAX_DN/UP [m/s].
    vel_max_xy_m_s: float = 12.0
    vel_max_z_m_s: float = 1.5
    #: MPC_TILTMAX_AIR [deg].
    tilt_max_deg: float = 45.0


@dataclass(frozen=True, slots=True)
class PositionHold:
    """Position / velocity hold -> (attitude set-point, normalized thrust).

    Parameters
    ----------
    hover_thrust : float
        MPC_THR_HOVER [-]: normalized thrust that balances the weight.
    gravity_m_s2 : float
        g [m/s^2] (seed Table 1: 9.81).
    gains : PositionGains
    """

    hover_thrust: float = MPC_THR_HOVER
    gravity_m_s2: float = GRAVITY_M_S2
    gains: PositionGains = field(default_factory=PositionGains)

    def update(
        self,
        pos: FloatArray,
        vel: FloatArray,
        q: FloatArray,
        pos_sp: FloatArray,
        yaw_sp: float,
        vel_z_override_m_s: float | None = None,
    ) -> tuple[FloatArray, float]:
        """One position-control step.

        Parameters
        ----------
        pos, vel : (3,) NED position [m] and velocity [m/s].
        q : (4,) current attitude (w, x, y, z) body -> NED.
        pos_sp : (3,) NED position set-point [m].
        yaw_sp : yaw set-point [rad].
        vel_z_override_m_s : if given, track this down-velocity [m/s] instead of ``pos_sp[2]`` (LAND).

        Returns
        -------
        q_sp : (4,) attitude set-point; thrust : normalized thrust in [0, 1].
        """
        g = self.gains
        vel_sp = np.asarray(g.pos_p) * (np.asarray(pos_sp) - np.asarray(pos))
        if vel_z_override_m_s is not None:
            vel_sp[2] = vel_z_override_m_s
        n_xy = float(np.hypot(vel_sp[0], vel_sp[1]))
        if n_xy > g.vel_max_xy_m_s:
            vel_sp[:2] *= g.vel_max_xy_m_s / n_xy
        vel_sp[2] = float(np.clip(vel_sp[2], -g.vel_max_z_m_s, g.vel_max_z_m_s))
        acc_sp = np.asarray(g.vel_p) * (vel_sp - np.asarray(vel))
        # Specific force the thrust must provide, NED: f = g e_z - a (body z axis along f).
        f = np.array([-acc_sp[0], -acc_sp[1], self.gravity_m_s2 - acc_sp[2]])
        f[2] = max(f[2], 0.1 * self.gravity_m_s2)
        tilt_max = math.radians(g.tilt_max_deg)
        n_h = float(np.hypot(f[0], f[1]))
        if n_h > f[2] * math.tan(tilt_max):
            f[:2] *= f[2] * math.tan(tilt_max) / n_h
        z_b = f / np.linalg.norm(f)
        x_c = np.array([math.cos(yaw_sp), math.sin(yaw_sp), 0.0])
        y_b = np.cross(z_b, x_c)
        y_b /= np.linalg.norm(y_b)
        x_b = np.cross(y_b, z_b)
        q_sp = quat_from_rotmat(np.column_stack([x_b, y_b, z_b]))
        # Thrust along the *current* body z axis (PX4 projects the same way).
        z_cur = quat_to_rotmat(q)[:, 2]
        f_along = max(float(f @ z_cur), 0.0)
        thrust = self.hover_thrust * f_along / self.gravity_m_s2
        return q_sp, float(np.clip(thrust, 0.0, 1.0))

"""The true free-flying quadrotor (seed Sec. 2.2.1, eqs. (4)-(9)), batched over N vehicles.

``Quadrotor.step(t_s, dt_s, u)`` holds ``u = (u_z [N], u_phi, u_theta, u_psi [N m])`` over
the step (ZOH), turns it into rotor-speed commands with the inverse of eq. (9)
(saturation handled and reported), advances the wind, and integrates the 17-state rigid
body with motor lag by one fixed RK4 step. The model contains what the controller's
model (12)-(13) leaves out: full quaternion kinematics, motor lag and limits, gyroscopic
and rotor-acceleration torques, aerodynamic friction, drag, wind, payload.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant import _kernels as K
from plant.disturbances import Disturbances, LoadConfig
from plant.params import QuadrotorParams, as_param_list, moment_arm_m
from plant.state import QUAT, ROTORS, STATE_DIM, make_state

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Batches at least this large use the multi-threaded kernel (same results, bit for bit).
#: Below it the thread start-up and barrier cost more than they save on 2 shared cores.
PARALLEL_MIN_N = 2048


@dataclass(frozen=True, slots=True)
class StepInfo:
    """What happened during one plant step (all arrays have leading axis N).

    Attributes
    ----------
    saturated : (N,) bool
        The inverse mixer had to modify the request to fit [Omega_min, Omega_max].
    rotor_cmd_rad_s : (N, 4)
        Rotor-speed commands sent to the motors [rad/s].
    wind_ned_m_s : (N, 3)
        Wind velocity during the step, NED [m/s].
    disturbance_accel_ned_m_s2 : (N, 3)
        True injected external acceleration (wind force / m) at the step start, NED [m/s^2].
    disturbance_ang_accel_rad_s2 : (N, 3)
        True injected external angular acceleration J^-1 tau_ext at the step start, body
        [rad/s^2]: payload CoG torque + wind torque (+ on the rig: pendulum, joint friction).
    invalid_command : (N,) bool
        ``u`` was non-finite: the rotors were commanded to idle (Omega_min) instead.
    events : tuple of str
        Events starting at this step: ``disturbance_on``, ``fan_on``, ``fan_off``, ``load_attached``.
    """

    saturated: BoolArray
    rotor_cmd_rad_s: FloatArray
    wind_ned_m_s: FloatArray
    disturbance_accel_ned_m_s2: FloatArray
    disturbance_ang_accel_rad_s2: FloatArray
    invalid_command: BoolArray
    events: tuple[str, ...] = ()


def _inertia_point(mass: float, r: FloatArray) -> FloatArray:
    """Inertia of a point mass at r about the origin, m (|r|^2 I - r r^T)."""
    return mass * (float(r @ r) * np.eye(3) - np.outer(r, r))


def _base_row(p: QuadrotorParams) -> FloatArray:
    row = np.zeros(K.NP)
    row[K.C_MASS] = p.mass_kg
    row[K.C_G] = p.gravity_m_s2
    row[K.C_CT] = p.thrust_coeff
    row[K.C_CD] = p.drag_torque_coeff
    row[K.C_ARM] = moment_arm_m(p)
    row[K.C_JR] = p.rotor_inertia_kg_m2
    row[K.C_WMIN] = p.rotor_speed_min_rad_s
    row[K.C_WMAX] = p.rotor_speed_max_rad_s
    row[K.C_TAU] = p.motor_time_constant_s
    row[K.C_KA : K.C_KA + 3] = p.translational_drag
    row[K.C_CA : K.C_CA + 3] = p.aero_friction
    row[K.C_KD : K.C_KD + 3] = p.wind_drag_coeff
    row[K.C_WS] = 1.0
    return row


def _set_inertia(row: FloatArray, J: FloatArray) -> None:
    """Store the inertia and its inverse, and refresh the precomputed reciprocals."""
    row[K.C_J : K.C_J + 9] = J.ravel()
    row[K.C_JINV : K.C_JINV + 9] = np.linalg.inv(J).ravel()
    row[K.C_IMASS] = 1.0 / row[K.C_MASS]
    row[K.C_ITAU] = 1.0 / row[K.C_TAU]
    row[K.C_IWS] = 1.0 / row[K.C_WS]


def quad_param_row(p: QuadrotorParams, load: LoadConfig | None = None) -> FloatArray:
    """Kernel parameter row of a free-flying vehicle, with an attached load if given.

    The reference point becomes the CoG of vehicle + load (shifted by
    ``r_c = m_L r_L / (m + m_L)`` from the rotor-plane centre); the inertia is taken about
    it (parallel-axis theorem), thrust acting at the rotor-plane centre then has the arm
    ``-r_c`` about the CoG (the CoG torque), and the wind acts at the rotor-plane centre.
    """
    row = _base_row(p)
    J = np.diag(np.asarray(p.inertia_kg_m2, dtype=np.float64))
    if load is not None and load.mass_kg > 0.0:
        ml = load.mass_kg
        rl = np.asarray(load.position_body_m, dtype=np.float64)
        mt = p.mass_kg + ml
        rc = ml * rl / mt
        J = J + _inertia_point(p.mass_kg, rc) + _inertia_point(ml, rl - rc)
        row[K.C_MASS] = mt
        row[K.C_RC : K.C_RC + 3] = rc
        row[K.C_RA : K.C_RA + 3] = -rc
    _set_inertia(row, J)
    return row


def _check_u(u: ArrayLike, n: int) -> FloatArray:
    ua = np.asarray(u, dtype=np.float64)
    if ua.shape != (n, 4):
        if ua.shape == (4,) and n == 1:
            ua = ua.reshape(1, 4)
        else:
            raise ValueError(f"u must have shape ({n}, 4) = (u_z, u_phi, u_theta, u_psi), got {ua.shape}")
    return np.ascontiguousarray(ua)


class _RigidBodyPlant:
    """Shared machinery of :class:`Quadrotor` and ``GimbalRig`` (same state, same step)."""

    _rig: bool = False

    def __init__(
        self, n: int, rows: FloatArray, quads: list[QuadrotorParams], disturbances: Disturbances | None
    ):
        self.n = n
        self._quads = quads
        self._dist = disturbances if disturbances is not None else Disturbances()
        self._dist.bind(n)
        self._rows_free = rows
        self._P = rows.copy()
        self._load_on = False
        self._scr = np.zeros((n, 5, K.SCRATCH_W))
        self._tau_min = min(q.motor_time_constant_s for q in quads)
        self.state: FloatArray = make_state(n, params=quads[0])
        for i, q in enumerate(quads):
            self.state[i, ROTORS] = math.sqrt(q.mass_kg * q.gravity_m_s2 / (4.0 * q.thrust_coeff))

    def _rows_with_load(self, load: LoadConfig) -> FloatArray:
        raise NotImplementedError

    @property
    def disturbances(self) -> Disturbances:
        """The disturbance model advanced inside :meth:`step`."""
        return self._dist

    @property
    def param_rows(self) -> FloatArray:
        """(N, NP) effective kernel parameters (a copy; changes with the load)."""
        return self._P.copy()

    def reset(self, state: ArrayLike) -> None:
        """Set the true state, (n, 17); the quaternion is normalised, rotor speeds clamped.

        Raises
        ------
        ValueError
            Wrong shape, non-finite values, or a zero quaternion.
        """
        x = np.array(state, dtype=np.float64)
        if x.shape != (self.n, STATE_DIM):
            raise ValueError(f"state must have shape ({self.n}, {STATE_DIM}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("state contains non-finite values")
        qn = np.linalg.norm(x[:, QUAT], axis=1)
        if np.any(qn < 1e-9):
            raise ValueError("state contains a zero quaternion")
        x[:, QUAT] /= qn[:, None]
        lo = self._P[:, K.C_WMIN][:, None]
        hi = self._P[:, K.C_WMAX][:, None]
        x[:, ROTORS] = np.clip(x[:, ROTORS], lo, hi)
        self.state = x

    def step(self, t_s: float, dt_s: float, u: ArrayLike) -> StepInfo:
        """Advance all vehicles from ``t_s`` to ``t_s + dt_s`` under the held command ``u``.

        Parameters
        ----------
        t_s : float
            Sim time at the step start [s] (switches disturbances; never the clock).
        dt_s : float
            Step [s]; 1e-3 by default on the bench; must satisfy 0 < dt <= min(tau_m, 0.02).
        u : array_like, shape (n, 4)
            (u_z [N], u_phi, u_theta, u_psi [N m]) per vehicle (seed eqs. (7)-(9)). Non-finite
            rows are not applied: those rotors go to idle and ``invalid_command`` is set.

        Returns
        -------
        StepInfo
        """
        if not (dt_s > 0.0 and dt_s <= min(self._tau_min, 0.02)):
            raise ValueError(
                f"dt_s={dt_s!r} must be in (0, {min(self._tau_min, 0.02):g}] s "
                "(RK4 stability with the motor time constant)"
            )
        ua = _check_u(u, self.n)
        events = self._dist.prepare(t_s, dt_s)
        load_on = self._dist.load_active(t_s)
        if load_on != self._load_on:
            load = self._dist.load
            self._P = self._rows_with_load(load) if (load_on and load is not None) else self._rows_free.copy()
            self._load_on = load_on
            events.append("load_attached" if load_on else "load_detached")
        out = np.empty((self.n, K.NO))
        kernel = K.step_parallel if self.n >= PARALLEL_MIN_N else K.step_serial
        kernel(
            self.state,
            ua,
            self._P,
            float(dt_s),
            self._rig,
            self._dist.rs,
            self._dist.ds,
            self._dist.dc,
            self._scr,
            out,
        )
        return StepInfo(
            saturated=out[:, K.O_SAT] > 0.5,
            rotor_cmd_rad_s=out[:, K.O_CMD : K.O_CMD + 4],
            wind_ned_m_s=out[:, K.O_WIND : K.O_WIND + 3],
            disturbance_accel_ned_m_s2=out[:, K.O_DACC : K.O_DACC + 3],
            disturbance_ang_accel_rad_s2=out[:, K.O_DANG : K.O_DANG + 3],
            invalid_command=out[:, K.O_INVALID] > 0.5,
            events=tuple(events),
        )


class Quadrotor(_RigidBodyPlant):
    """N independent true quadrotors (NED/FRD, docs/frames.md), stepped together.

    Parameters
    ----------
    params : QuadrotorParams or sequence of QuadrotorParams
        One record for all vehicles, or one per vehicle (Monte-Carlo campaigns).
    n : int
        Number of vehicles.
    disturbances : Disturbances, optional
        Wind / fan / load model owned by this plant (holds the run's random streams).

    Examples
    --------
    >>> from plant.params import nominal, hover_rotor_speed_rad_s
    >>> quad = Quadrotor(nominal())
    >>> info = quad.step(0.0, 1e-3, [[1.8 * 9.81, 0.0, 0.0, 0.0]])
    >>> bool(info.saturated[0])
    False
    """

    _rig = False

    def __init__(
        self,
        params: QuadrotorParams | Sequence[QuadrotorParams],
        n: int = 1,
        *,
        disturbances: Disturbances | None = None,
    ) -> None:
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        quads = as_param_list(params, n)
        rows = np.stack([quad_param_row(q) for q in quads])
        super().__init__(n, rows, quads, disturbances)

    @property
    def params(self) -> list[QuadrotorParams]:
        """Per-vehicle true parameter records (without the load)."""
        return list(self._quads)

    def _rows_with_load(self, load: LoadConfig) -> FloatArray:
        return np.stack([quad_param_row(q, load) for q in self._quads])

"""The true free-flying quadrotor (seed Sec. 2.2.1, eqs. (4)-(9)), batched over N vehicles.

``Quadrotor.step(t_s, dt_s, u)`` holds ``u = (u_z [N], u_phi, u_theta, u_psi [N m])`` over
the step (ZOH), turns it into rotor-speed commands with the inverse of eq. (9)
(saturation handled and reported), advances the wind, and integrates the 17-state rigid
body with motor lag by one fixed RK4 step. The model contains what the controller's
model (12)-(13) leaves out: full quaternion kinematics, motor lag and limits, gyroscopic
and rotor-acceleration torques, aerodynamic friction, drag, wind, payload.
"""

from __future__ import annotations

import dataclasses
import math
import operator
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


_SET_SAT, _SET_CMD, _SET_WIND, _SET_DACC, _SET_DANG, _SET_INV, _SET_EV = (
    getattr(StepInfo, f.name).__set__ for f in dataclasses.fields(StepInfo)
)


def _new_info(
    sat: BoolArray,
    cmd: FloatArray,
    wind: FloatArray,
    dacc: FloatArray,
    dang: FloatArray,
    inv: BoolArray,
    events: tuple[str, ...],
) -> StepInfo:
    """A :class:`StepInfo` built without the frozen-dataclass ``__init__`` (one
    ``object.__setattr__`` per field, ~2 us a step); same fields, same immutability."""
    info: StepInfo = object.__new__(StepInfo)
    _SET_SAT(info, sat)
    _SET_CMD(info, cmd)
    _SET_WIND(info, wind)
    _SET_DACC(info, dacc)
    _SET_DANG(info, dang)
    _SET_INV(info, inv)
    _SET_EV(info, events)
    return info


def _inertia_point(mass: float, r: FloatArray) -> FloatArray:
    """Inertia of a point mass at r about the origin, m (|r|^2 I - r r^T). |r|^2 is summed on
    Python floats: ``r @ r`` is BLAS's ``ddot``, whose result depends on the CPU kernel OpenBLAS
    picks."""
    x, y, z = (float(v) for v in r)
    return mass * (((x * x + y * y) + z * z) * np.eye(3) - np.outer(r, r))


def inverse_3x3(m: FloatArray) -> FloatArray:
    """The inverse of a 3 x 3 matrix by Gauss-Jordan elimination with partial pivoting, on Python
    floats.

    Not ``np.linalg.inv``: LAPACK's LU through OpenBLAS gives results that depend on the CPU kernel
    it picks (a 100 g load's inertia inverted on an AVX-512 kernel differed in the last bit from
    the AVX2 one, and so did the pinned metrics of every loaded run). This is the same arithmetic on
    every machine, and like LU it gives a diagonal matrix's reciprocals exactly (an unloaded
    vehicle's inverse inertia is the one LAPACK gave); for the bench's inertias (symmetric positive
    definite) it is within a few ulps of LU (tests/test_plant_dynamics.py).
    """
    a = [[float(v) for v in row] + [1.0 if j == i else 0.0 for j in range(3)] for i, row in enumerate(m)]
    for c in range(3):
        p = max(range(c, 3), key=lambda r: abs(a[r][c]))
        if not (a[p][c] != 0.0 and math.isfinite(a[p][c])):
            raise ValueError(f"matrix is singular or not finite: {np.asarray(m).tolist()}")
        a[c], a[p] = a[p], a[c]
        piv = a[c][c]
        a[c] = [v / piv for v in a[c]]
        for r in range(3):
            if r != c and a[r][c] != 0.0:
                f = a[r][c]
                a[r] = [v - f * w for v, w in zip(a[r], a[c], strict=True)]
    out = np.array([row[3:] for row in a])
    if not np.all(np.isfinite(out)):
        raise ValueError(f"matrix is singular or not finite: {np.asarray(m).tolist()}")
    return out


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
    row[K.C_JINV : K.C_JINV + 9] = inverse_3x3(J).ravel()
    row[K.C_IMASS] = 1.0 / row[K.C_MASS]
    row[K.C_ITAU] = 1.0 / row[K.C_TAU] if row[K.C_TAU] > 0.0 else 0.0  # 0: ideal motors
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


_F8 = np.dtype(np.float64)


def _check_u(u: ArrayLike, n: int) -> FloatArray:
    ua = np.asarray(u, dtype=np.float64)
    if ua.shape != (n, 4):
        if ua.shape == (4,) and n == 1:
            ua = ua.reshape(1, 4)
        else:
            raise ValueError(f"u must have shape ({n}, 4) = (u_z, u_phi, u_theta, u_psi), got {ua.shape}")
    return np.ascontiguousarray(ua)


def _substeps(t_s: float, dt_s: float, steps: int, t_stop: float) -> tuple[int, float]:
    """Leading sub-steps that start before ``t_stop``, and the start time of the next one.

    Sub-step ``k`` starts at ``t_k = t_{k-1} + dt_s`` (``t_0 = t_s``, accumulated as a caller's
    ``t += dt`` loop would); sub-step 0 is always taken.
    """
    m = 1
    t = t_s + dt_s
    while m < steps and t < t_stop:
        m += 1
        t = t + dt_s
    return m, t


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
        self._scr = K.tile_scratch(n)
        self._set_rows(rows.copy())
        self._load_on = False
        lags = [q.motor_time_constant_s for q in quads if q.motor_time_constant_s > 0.0]
        self._dt_max = min([*lags, 0.02])  # RK4 resolves the motor lag; ideal motors have none
        self._ushape = (n, 4)
        self._kernel = K.step_kernel(rig=self._rig, parallel=n >= PARALLEL_MIN_N)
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
            Step [s]; 1e-3 by default on the bench; must satisfy 0 < dt <= min(tau_m, 0.02) (tau_m = 0, ideal
            motors, sets no bound).
        u : array_like, shape (n, 4)
            (u_z [N], u_phi, u_theta, u_psi [N m]) per vehicle (seed eqs. (7)-(9)). Non-finite
            rows are not applied: those rotors go to idle and ``invalid_command`` is set.

        Returns
        -------
        StepInfo
            Fresh arrays (never overwritten by a later call).
        """
        return self.step_many(t_s, dt_s, u, 1)

    def step_many(self, t_s: float, dt_s: float, u: ArrayLike, steps: int) -> StepInfo:
        """``steps`` consecutive :meth:`step` calls under the same held ``u``, in one kernel call.

        Bit for bit the same as ``for _ in range(steps): info = step(t, dt_s, u); t += dt_s``
        starting from ``t = t_s``: disturbance switching times (Dryden start, fan on/off, load
        attachment) take effect at the same sub-step, because the kernel call is split there.

        Parameters
        ----------
        t_s : float
            Sim time at the start of the first sub-step [s].
        dt_s : float
            Sub-step [s], as in :meth:`step`.
        u : array_like, shape (n, 4)
            Command held over all sub-steps (ZOH), as in :meth:`step`.
        steps : int
            Number of sub-steps, >= 1 (e.g. physics rate / control rate).

        Returns
        -------
        StepInfo
            ``saturated`` is the OR over the sub-steps, ``events`` the concatenation of every
            sub-step's events; the other fields are those of the last sub-step.

        Raises
        ------
        ValueError
            Bad ``dt_s`` or ``steps``, or ``u`` of the wrong shape.
        """
        if not (dt_s > 0.0 and dt_s <= self._dt_max):
            raise ValueError(
                f"dt_s={dt_s!r} must be in (0, {self._dt_max:g}] s "
                "(RK4 stability with the motor time constant)"
            )
        if dt_s.__class__ is not float:
            dt_s = float(dt_s)
        if steps.__class__ is not int:
            steps = operator.index(steps)
        if steps < 1:
            raise ValueError(f"steps={steps!r} must be >= 1")
        if u.__class__ is np.ndarray and u.dtype is _F8 and u.shape == self._ushape and u.flags.c_contiguous:
            ua: FloatArray = u
        else:
            ua = _check_u(u, self.n)
        n = self.n
        dist = self._dist
        cmd = np.empty((n, 4))
        b3 = np.empty((3, n, 3))
        flags = np.zeros((2, n), dtype=np.bool_)
        events: list[str] = []
        t = t_s
        left = steps
        while True:
            ev = dist.prepare(t, dt_s)
            if ev:
                events += ev
            if dist.load_on != self._load_on:
                self._switch_load(dist.load_on)
                events.append("load_attached" if dist.load_on else "load_detached")
            m = left
            t_stop = dist.valid_until_s
            if left > 1 and t_stop < math.inf:
                m, t_next = _substeps(t, dt_s, left, t_stop)
            self._kernel(
                self.state,
                ua,
                self._P,
                dt_s,
                dist.rs,
                dist.ds,
                dist.dc,
                self._scr,
                m,
                cmd,
                b3,
                flags,
            )
            left -= m
            if left == 0:
                break
            t = t_next
        return _new_info(flags[0], cmd, b3[0], b3[1], b3[2], flags[1], tuple(events) if events else ())

    def _switch_load(self, load_on: bool) -> None:
        load = self._dist.load
        rows = self._rows_with_load(load) if (load_on and load is not None) else self._rows_free.copy()
        self._set_rows(rows)
        self._load_on = load_on

    def _set_rows(self, rows: FloatArray) -> None:
        """Make ``rows`` the effective parameters, in both layouts the step kernel reads."""
        self._P = rows
        K.pack_params(rows, self._scr)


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

"""A synthetic but physically plausible :class:`~metrics.runlog.RunLog`, for dashboard tests, the
benchmark and the screenshot script (no plant or controller needed).

The vehicle follows the seed's §4.2-style climbing helix with a first-order lag; a step wind gust
is injected at ``t = 0.4 T`` and the "observer" estimates converge to it with a 0.3 s time
constant. Attitude follows from the acceleration (small-angle flatness), rotor speeds from the
quad-X mixer of seed eq. (9). It is NOT a simulation: only the shapes and magnitudes are realistic.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bus.targets import target_capability
from metrics.runlog import Event, RunLog
from specs import seed as seed_table1

_G = seed_table1.GRAVITY_M_S2
_M = seed_table1.MASS_KG
_CT = 1.1e-5  # N/(rad/s)^2, see dashboards.record.VehicleGeometry


def _lag(x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """First-order lag of each column of ``x`` (forward Euler, exact for constant input steps)."""
    a = 1.0 - np.exp(-dt / tau)
    y = np.empty_like(x)
    y[0] = x[0]
    for k in range(1, len(x)):
        y[k] = y[k - 1] + a * (x[k] - y[k - 1])
    return y


def synthetic_runlog(
    duration_s: float = 10.0,
    rate_hz: float = 1000.0,
    *,
    target: str = "sim",
    controller: str = "fnhntsmc",
    seed: int = 0,
) -> RunLog:
    """Build a synthetic flight of ``duration_s`` [s] sampled at ``rate_hz`` [Hz].

    Parameters
    ----------
    duration_s : float
        Flight length [s], > 0.
    rate_hz : float
        Control tick rate [Hz], in [1, 10 000].
    target : str
        ``"sim"``, ``"rig"`` (positions NaN, attitude-only) or ``"flight"`` (torques NaN, rate set-points).
    controller : str
        Name stored in the log.
    seed : int
        Seed of the measurement noise.
    """
    if not duration_s > 0 or not (1.0 <= rate_hz <= 10_000.0):
        raise ValueError("duration_s must be > 0 and rate_hz in [1, 10000]")
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    k = int(round(duration_s * rate_hz))
    t: NDArray[np.float64] = np.arange(k, dtype=np.float64) * dt
    w = 2 * np.pi / max(duration_s, 1e-9)
    ref = np.stack(
        [2.0 * np.sin(w * t), 2.0 * (1 - np.cos(w * t)), -np.minimum(t, 0.8 * duration_s) * 0.5], 1
    )
    pos = _lag(ref, dt, 0.25)
    vel = np.gradient(pos, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    gust_on = t >= 0.4 * duration_s
    wind = np.zeros((k, 3))
    wind[gust_on, 0] = 3.0
    d_pos = np.zeros((k, 3))
    d_pos[gust_on, 0] = 0.8  # m/s^2 drag from the gust
    d_att = np.zeros((k, 3))
    d_att[gust_on, 1] = 1.5  # rad/s^2
    yaw_ref = 0.3 * np.sin(0.5 * w * t)
    roll_sp = np.clip((acc[:, 1]) / _G, -0.5, 0.5)
    pitch_sp = np.clip(-(acc[:, 0]) / _G, -0.5, 0.5)
    euler_sp = np.stack([roll_sp, pitch_sp, yaw_ref], 1)
    euler = _lag(euler_sp, dt, 0.05)
    rates = np.gradient(euler, dt, axis=0)
    thrust = _M * (_G - acc[:, 2]) / (np.cos(euler[:, 0]) * np.cos(euler[:, 1]))
    torque = np.gradient(rates, dt, axis=0) * np.array(seed_table1.INERTIA_KG_M2)
    # invert seed eq. (9) (X layout, lever l = 0.225 m, c_d = 0.016 c_t m)
    arm, cd = 0.225, 0.016 * _CT
    mix = np.array(
        [
            [_CT, _CT, _CT, _CT],
            [-arm * _CT, arm * _CT, arm * _CT, -arm * _CT],
            [arm * _CT, -arm * _CT, arm * _CT, -arm * _CT],
            [-cd, -cd, cd, cd],
        ]
    )
    omega_sq = np.linalg.solve(mix, np.column_stack([thrust, torque]).T).T
    omega_max = 1100.0
    omega = np.sqrt(np.clip(omega_sq, 0.0, None))
    saturated = np.any(omega > omega_max, axis=1)
    omega = np.minimum(omega, omega_max)
    est_pos = _lag(d_pos, dt, 0.3)
    est_att = _lag(d_att, dt, 0.3)
    vel_est = _lag(vel, dt, 0.02)
    e_att = euler - euler_sp
    sliding_att = np.gradient(e_att, dt, axis=0) + 4.0 * e_att
    e_pos = pos - ref
    sliding_pos = vel - np.gradient(ref, dt, axis=0) + 2.0 * e_pos
    noise = rng.normal(0.0, 0.01, (k, 3))
    log = RunLog(
        scenario="synthetic_helix",
        controller=controller,
        seed=seed,
        target=target,
        t_s=t,
        position_ned_m=pos,
        velocity_ned_m_s=vel,
        euler_rad=euler,
        body_rates_rad_s=rates,
        meas_position_ned_m=pos + noise,
        meas_euler_rad=euler + 0.1 * noise,
        meas_body_rates_rad_s=rates + noise,
        ref_position_ned_m=ref,
        ref_euler_rad=np.column_stack([np.full(k, np.nan), np.full(k, np.nan), yaw_ref]),
        euler_sp_rad=euler_sp,
        thrust_n=thrust,
        torque_nm=torque,
        rates_sp_rad_s=np.full((k, 3), np.nan),
        sliding_attitude=sliding_att,
        sliding_position=sliding_pos,
        disturbance_est_attitude=est_att,
        disturbance_est_position=est_pos,
        velocity_est_ned_m_s=vel_est,
        rotor_speed_rad_s=omega,
        rotor_saturated=saturated,
        wind_ned_m_s=wind,
        disturbance_true_position=d_pos,
        disturbance_true_attitude=d_att,
        events=[
            Event(0.0, "arm", "armed"),
            Event(float(0.4 * duration_s), "disturbance_on", "wind gust 3 m/s north"),
        ],
        exit_reason="completed",
    )
    cap = target_capability(target)
    if not cap.measures_position:
        nan3 = np.full((k, 3), np.nan)
        for name in (
            "position_ned_m",
            "velocity_ned_m_s",
            "meas_position_ned_m",
            "ref_position_ned_m",
            "sliding_position",
            "disturbance_est_position",
            "velocity_est_ned_m_s",
            "wind_ned_m_s",
            "disturbance_true_position",
        ):
            setattr(log, name, nan3.copy())
        log.ref_euler_rad = euler_sp.copy()
    elif cap.command == "rates_thrust":
        log.torque_nm = np.full((k, 3), np.nan)
        log.rates_sp_rad_s = rates + 0.1 * e_att
        log.disturbance_true_position = np.full((k, 3), np.nan)
        log.disturbance_true_attitude = np.full((k, 3), np.nan)
    return log

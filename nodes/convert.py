"""Conversions between the bus records (``bus.messages``) and the sides' objects.

:func:`state_msg` / :func:`plant_measurement` (plant -> controller), :func:`command_msg` /
:func:`command_from_msgs` / :func:`observer_msg` / :class:`ReferenceTable` (controller -> plant),
:func:`command_limits` (the plant's validation bounds). Pure: nothing here opens a session or reads a clock.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import NDArray

from bus import (
    CommandLimits,
    ObserverMsg,
    RateCommandMsg,
    ReferenceMsg,
    StateMsg,
    TorqueCommandMsg,
    TruthState,
)
from controller.interface import Command, Measurement
from scenarios.references import ReferenceSamples
from sides.protocol import PlantMeasurement

F = NDArray[np.float64]


def _t(v: F) -> tuple[float, float, float]:
    a, b, c = v.tolist()  # float64 -> Python float, exactly
    return (a, b, c)


def _finite_or_nan3(v: F) -> tuple[float, float, float]:
    """A vector that the bus allows "all NaN = not measured": partly-NaN -> all NaN."""
    a, b, c = v.tolist()
    if math.isfinite(a) and math.isfinite(b) and math.isfinite(c):
        return (a, b, c)
    return (math.nan, math.nan, math.nan)


def state_msg(seq: int, t_s: float, pm: PlantMeasurement, truth: TruthState | None) -> StateMsg:
    """The ``StateMsg`` of vehicle 0 of a plant measurement at run time ``t_s`` [s].

    Values are copied as float64 (the codec is f64), so the controller node sees the very
    same numbers as the in-process runner's controller side.
    """
    m = pm.measurement
    pos = _finite_or_nan3(m.position_ned_m[0])
    fresh = pm.fresh_axes[0] if pm.fresh_axes is not None else np.repeat(pm.fresh_position[:1], 3)
    return StateMsg(
        seq=seq,
        t_sim_us=int(round(t_s * 1e6)),
        t_mono_ns=time.monotonic_ns(),
        position_ned_m=pos,
        velocity_ned_m_s=_finite_or_nan3(m.velocity_ned_m_s[0]),
        euler_rad=_t(m.euler_rad[0]),
        body_rates_rad_s=_t(m.body_rates_rad_s[0]),
        fresh_xy=bool(fresh[0]) and math.isfinite(pos[0]),
        fresh_z=bool(fresh[2]) and math.isfinite(pos[0]),
        truth=truth,
    )


def plant_measurement(msg: StateMsg) -> PlantMeasurement:
    """Inverse of :func:`state_msg` (one vehicle); the truth block is ignored."""
    # one allocation: four (1, 3) rows of one (4, 1, 3) array (non-overlapping views)
    a = np.array(
        (msg.position_ned_m, msg.velocity_ned_m_s, msg.euler_rad, msg.body_rates_rad_s), dtype=np.float64
    ).reshape(4, 1, 3)
    meas = Measurement(position_ned_m=a[0], velocity_ned_m_s=a[1], euler_rad=a[2], body_rates_rad_s=a[3])
    fresh_axes = np.array([[msg.fresh_xy, msg.fresh_xy, msg.fresh_z]])
    return PlantMeasurement(meas, np.array([msg.fresh_xy or msg.fresh_z]), fresh_axes)


_NAN3 = (math.nan, math.nan, math.nan)


def command_from_msgs(
    cmd: TorqueCommandMsg | RateCommandMsg,
    obs: ObserverMsg | None,
    *,
    max_thrust_n: float,
) -> Command:
    """The runner's ``Command`` (one vehicle) from an admitted command and its observer record.

    ``euler_sp_rad`` and the telemetry fields come from ``obs`` (NaN when absent). A disarmed
    command becomes zero thrust and torque. For a rate command, ``thrust_n`` is the thrust the
    emulated autopilot will apply, ``thrust_normalized * max_thrust_n`` [N].
    """
    o = obs
    if isinstance(cmd, TorqueCommandMsg):
        thrust = cmd.thrust_n if cmd.armed else 0.0
        torque = cmd.torque_nm if cmd.armed else (0.0, 0.0, 0.0)
        rates, tnorm = _NAN3, math.nan
    else:
        rates = cmd.rates_sp_rad_s if cmd.armed else (0.0, 0.0, 0.0)
        tnorm = cmd.thrust_normalized if cmd.armed else 0.0
        thrust, torque = tnorm * max_thrust_n, _NAN3
    if o is None:
        tel: tuple[tuple[float, ...], ...] = (_NAN3,) * 6
    else:
        tel = (
            o.euler_sp_rad,
            o.sliding_attitude_rad_s,
            o.sliding_position_m_s,
            o.disturbance_est_attitude_rad_s2,
            o.disturbance_est_position_m_s2,
            o.velocity_est_ned_m_s,
        )
    # one allocation for the eight (1, 3) rows, one for the two scalars (non-overlapping views)
    rows = np.array((torque, rates, *tel), dtype=np.float64).reshape(8, 1, 3)
    scalars = np.array((thrust, tnorm), dtype=np.float64)
    return Command(
        thrust_n=scalars[0:1],
        torque_nm=rows[0],
        rates_sp_rad_s=rows[1],
        thrust_normalized=scalars[1:2],
        euler_sp_rad=rows[2],
        sliding_attitude=rows[3],
        sliding_position=rows[4],
        disturbance_est_attitude=rows[5],
        disturbance_est_position=rows[6],
        velocity_est_ned_m_s=rows[7],
    )


class ReferenceTable:
    """The reference a law tracks, one row of 18 floats per tick in ``ReferenceMsg``'s field order,
    built once: a tick's record is one row's ``tolist`` (the controller node's hot path: six slices
    of the samples and six conversions a tick took 6.4 µs, a row takes 2.9)."""

    def __init__(self, ref: ReferenceSamples) -> None:
        self._rows = np.ascontiguousarray(
            np.concatenate(
                (
                    ref.position_ned_m,
                    ref.velocity_ned_m_s,
                    ref.acceleration_ned_m_s2,
                    ref.euler_rad,
                    ref.euler_rate_rad_s,
                    ref.euler_accel_rad_s2,
                ),
                axis=1,
            ),
            dtype=np.float64,
        )

    def msg(self, seq: int, tick: int, t_sim_us: int, t_mono_ns: int) -> ReferenceMsg:
        """The ``ReferenceMsg`` of vehicle 0 of the reference the law tracked at ``tick``."""
        v = self._rows[tick].tolist()
        return ReferenceMsg(
            seq=seq,
            t_sim_us=t_sim_us,
            t_mono_ns=t_mono_ns,
            tick=tick,
            position_ned_m=(v[0], v[1], v[2]),
            velocity_ned_m_s=(v[3], v[4], v[5]),
            acceleration_ned_m_s2=(v[6], v[7], v[8]),
            euler_rad=(v[9], v[10], v[11]),
            euler_rate_rad_s=(v[12], v[13], v[14]),
            euler_accel_rad_s2=(v[15], v[16], v[17]),
        )


def _nan_ok(v: F) -> tuple[float, float, float]:
    """Telemetry vector: NaN allowed, infinities become NaN (the codec refuses them)."""
    a, b, c = v[:3].tolist()  # Python floats first: math.isfinite on NumPy scalars costs 5x more
    isf = math.isfinite
    return (a if isf(a) else math.nan, b if isf(b) else math.nan, c if isf(c) else math.nan)


def observer_msg(seq: int, tick: int, t_s: float, cmd: Command) -> ObserverMsg:
    """``ObserverMsg`` of vehicle 0 of a controller command (telemetry + attitude set-point)."""
    return ObserverMsg(
        seq=seq,
        t_sim_us=int(round(t_s * 1e6)),
        t_mono_ns=time.monotonic_ns(),
        tick=tick,
        sliding_attitude_rad_s=_nan_ok(cmd.sliding_attitude[0]),
        sliding_position_m_s=_nan_ok(cmd.sliding_position[0]),
        disturbance_est_attitude_rad_s2=_nan_ok(cmd.disturbance_est_attitude[0]),
        disturbance_est_position_m_s2=_nan_ok(cmd.disturbance_est_position[0]),
        velocity_est_ned_m_s=_nan_ok(cmd.velocity_est_ned_m_s[0]),
        euler_sp_rad=_nan_ok(cmd.euler_sp_rad[0]),
    )


def command_msg(
    seq: int, tick: int, state: StateMsg, t_s: float, cmd: Command, rates_mode: bool
) -> TorqueCommandMsg | RateCommandMsg:
    """The bus command of vehicle 0 answering ``state`` (its seq and stamp echoed for the plant's
    freshness check); raises ``EncodeError`` later if the law produced NaN."""
    now = time.monotonic_ns()
    t_us = int(round(t_s * 1e6))
    if rates_mode:
        return RateCommandMsg(
            seq=seq,
            t_sim_us=t_us,
            t_mono_ns=now,
            tick=tick,
            state_seq=state.seq,
            state_t_mono_ns=state.t_mono_ns,
            armed=True,
            rates_sp_rad_s=_t(cmd.rates_sp_rad_s[0]),
            thrust_normalized=float(cmd.thrust_normalized[0]),
        )
    return TorqueCommandMsg(
        seq=seq,
        t_sim_us=t_us,
        t_mono_ns=now,
        tick=tick,
        state_seq=state.seq,
        state_t_mono_ns=state.t_mono_ns,
        armed=True,
        thrust_n=float(cmd.thrust_n[0]),
        torque_nm=_t(cmd.torque_nm[0]),
    )


def command_limits(
    max_thrust_n: float, max_torque_nm: tuple[float, float, float], margin: float = 2.0
) -> CommandLimits:
    """Receiver-side range limits: ``margin`` x the actuator's capacity.

    Engineering choice: the plant's rotors saturate anything above capacity (as in the
    in-process runner), so the validator only refuses commands no sane law produces
    (``margin`` = 2: twice the thrust of four saturated rotors / twice the mixer's torque).
    """
    return CommandLimits(
        max_thrust_n=margin * max_thrust_n,
        max_torque_nm=(margin * max_torque_nm[0], margin * max_torque_nm[1], margin * max_torque_nm[2]),
    )

"""The in-memory record of one flight: what the runner logs and what recorders write.

One vehicle per ``RunLog`` (campaigns keep metrics, not logs). ``K`` is the number of
control ticks; every per-tick array has ``K`` rows, stamped by ``t_s`` (sim time).
Frames and units: docs/frames.md. NaN means "not produced by this law/target".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Event:
    t_s: float
    kind: str  # e.g. "arm", "disturbance_on", "load_attached", "watchdog", "saturation", "exit"
    message: str


@dataclass(slots=True)
class RunLog:
    scenario: str
    controller: str
    seed: int
    target: str  # "sim" | "rig" | "flight"
    t_s: FloatArray  # (K,) [s] control tick times
    # true state (sim) or best-known state (hardware), at each tick
    position_ned_m: FloatArray  # (K, 3)
    velocity_ned_m_s: FloatArray  # (K, 3)
    euler_rad: FloatArray  # (K, 3)
    body_rates_rad_s: FloatArray  # (K, 3)
    # what the controller saw
    meas_position_ned_m: FloatArray  # (K, 3)
    meas_euler_rad: FloatArray  # (K, 3)
    meas_body_rates_rad_s: FloatArray  # (K, 3)
    # references: the scenario's, and the attitude set-point the controller actually used
    ref_position_ned_m: FloatArray  # (K, 3)
    ref_euler_rad: FloatArray  # (K, 3)  scenario attitude reference (yaw only in position mode)
    euler_sp_rad: FloatArray  # (K, 3)
    # controller outputs
    thrust_n: FloatArray  # (K,)
    torque_nm: FloatArray  # (K, 3)
    rates_sp_rad_s: FloatArray  # (K, 3)
    # controller internals (telemetry)
    sliding_attitude: FloatArray  # (K, 3)
    sliding_position: FloatArray  # (K, 3)
    disturbance_est_attitude: FloatArray  # (K, 3) [rad/s^2]
    disturbance_est_position: FloatArray  # (K, 3) [m/s^2]
    velocity_est_ned_m_s: FloatArray  # (K, 3)
    # actuators and environment
    rotor_speed_rad_s: FloatArray  # (K, 4)
    rotor_saturated: NDArray[np.bool_]  # (K,)
    wind_ned_m_s: FloatArray  # (K, 3)
    disturbance_true_position: FloatArray  # (K, 3) [m/s^2] injected external accel (sim truth)
    disturbance_true_attitude: FloatArray  # (K, 3) [rad/s^2] injected external ang. accel
    events: list[Event] = field(default_factory=list)
    exit_reason: str = "completed"

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

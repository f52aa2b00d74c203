"""A user's own controller for the bench: a cascaded PD (position PD -> tilt set-point -> attitude PD).

Fly it from any directory, no change to the bench (docs/plugins.md):

    bench run hover_smoke --controller examples/controllers/pd_attitude.py:PdAttitude
    bench up hover_smoke --controller examples/controllers/pd_attitude.py:PdAttitude
    bench run hover_smoke --controller examples/controllers/pd_attitude.py:PdAttitude --set gains.kp_xy=1.5

It imports only numpy and the two public modules of the plug-in API: ``controller.interface`` (what
a law reads and returns) and ``specs`` (how a gain is declared: unit, range, source, tuning range).
Frames: world NED (z down), body FRD, Euler ZYX; thrust acts along body -z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.interface import Capability, Command, Measurement, NominalModel, Reference
from specs import check_ranges, param


@dataclass(frozen=True)
class PdGains:
    """Gains of the cascaded PD. ``tune=`` marks the knobs `bench tune` may search (log-uniform)."""

    kp_xy: float = param(
        1.2, doc="horizontal position P", unit="1/s^2", min=0, tune=(0.2, 6.0), source="hand-tuned"
    )
    kd_xy: float = param(
        1.8, doc="horizontal velocity D", unit="1/s", min=0, tune=(0.3, 6.0), source="hand-tuned"
    )
    kp_z: float = param(
        4.0, doc="vertical position P", unit="1/s^2", min=0, tune=(0.5, 16.0), source="hand-tuned"
    )
    kd_z: float = param(
        4.0, doc="vertical velocity D", unit="1/s", min=0, tune=(0.5, 12.0), source="hand-tuned"
    )
    kp_att: float = param(
        64.0, doc="roll/pitch P", unit="1/s^2", min=0, tune=(8.0, 400.0), source="hand-tuned"
    )
    kd_att: float = param(14.0, doc="roll/pitch D", unit="1/s", min=0, tune=(2.0, 40.0), source="hand-tuned")
    kp_yaw: float = param(16.0, doc="yaw P", unit="1/s^2", min=0, source="hand-tuned")
    kd_yaw: float = param(8.0, doc="yaw D", unit="1/s", min=0, source="hand-tuned")
    max_tilt_rad: float = param(
        0.5, doc="tilt set-point limit", unit="rad", min=0.05, max=1.2, source="hand-tuned"
    )
    velocity_tau_s: float = param(
        0.08, doc="time constant of the velocity estimate (filtered difference)", unit="s", min=0.0, max=1.0
    )

    def __post_init__(self) -> None:
        check_ranges(self)


class PdAttitude:
    """Cascaded PD: position PD to a tilt and thrust set-point, attitude PD to body torques."""

    name = "pd_attitude"
    description = "cascaded PD (examples/controllers/pd_attitude.py): the plug-in template"
    source = "examples/controllers/pd_attitude.py"
    supports = frozenset({Capability.TORQUE_THRUST, Capability.ATTITUDE_ONLY, Capability.RATES_THRUST})
    gains_type = PdGains
    batched = True  # numpy over the vehicle axis: one instance flies all N vehicles of a campaign

    def __init__(self, nominal: NominalModel, capability: Capability, gains: PdGains, n: int) -> None:
        self.nominal, self.capability, self.g, self.n = nominal, capability, gains, n
        self._last_pos = np.full((n, 3), np.nan)
        self._vel = np.zeros((n, 3))

    def reset(self, t_s: float, measurement: Measurement) -> None:
        self._last_pos = np.array(measurement.position_ned_m, dtype=float)
        self._vel = np.zeros((self.n, 3))

    def _velocity(self, dt_s: float, m: Measurement) -> np.ndarray:
        """The measured velocity where there is one, else a filtered difference of the position."""
        pos = np.asarray(m.position_ned_m, dtype=float)
        raw = (pos - self._last_pos) / dt_s
        a = dt_s / (self.g.velocity_tau_s + dt_s)
        self._vel = np.where(np.isfinite(raw), self._vel + a * (raw - self._vel), self._vel)
        self._last_pos = pos
        measured = np.asarray(m.velocity_ned_m_s, dtype=float)
        return np.where(np.isfinite(measured), measured, self._vel)

    def step(self, t_s: float, dt_s: float, measurement: Measurement, reference: Reference) -> Command:
        g, nom, n = self.g, self.nominal, self.n
        eul = np.asarray(measurement.euler_rad, dtype=float)
        rates = np.asarray(measurement.body_rates_rad_s, dtype=float)
        mg = nom.mass_kg * nom.gravity_m_s2
        if self.capability is Capability.ATTITUDE_ONLY:
            sp = np.broadcast_to(reference.euler_rad, (n, 3)).copy()
            thrust = np.full(n, mg)
        else:
            vel = self._velocity(dt_s, measurement)
            kp = np.array([g.kp_xy, g.kp_xy, g.kp_z])
            kd = np.array([g.kd_xy, g.kd_xy, g.kd_z])
            acc = (
                reference.acceleration_ned_m_s2
                + kp * (reference.position_ned_m - measurement.position_ned_m)
                + kd * (reference.velocity_ned_m_s - vel)
            )
            psi = np.broadcast_to(reference.euler_rad, (n, 3))[:, 2]
            lift = np.maximum(nom.gravity_m_s2 - acc[:, 2], 0.2 * nom.gravity_m_s2)  # [m/s^2] up
            phi = np.clip(
                (acc[:, 1] * np.cos(psi) - acc[:, 0] * np.sin(psi)) / lift, -g.max_tilt_rad, g.max_tilt_rad
            )
            theta = np.clip(
                -(acc[:, 0] * np.cos(psi) + acc[:, 1] * np.sin(psi)) / lift, -g.max_tilt_rad, g.max_tilt_rad
            )
            sp = np.stack([phi, theta, psi], axis=1)
            thrust = nom.mass_kg * lift / (np.cos(eul[:, 0]) * np.cos(eul[:, 1]))
        err = (sp - eul + np.pi) % (2.0 * np.pi) - np.pi
        rate_ref = np.broadcast_to(reference.euler_rate_rad_s, (n, 3))
        kp_a = np.array([g.kp_att, g.kp_att, g.kp_yaw])
        kd_a = np.array([g.kd_att, g.kd_att, g.kd_yaw])
        torque = np.asarray(nom.inertia_kg_m2) * (kp_a * err + kd_a * (rate_ref - rates))
        nan3 = np.full((n, 3), np.nan)
        return Command(
            thrust_n=thrust,
            torque_nm=torque,
            rates_sp_rad_s=(kp_a / np.maximum(kd_a, 1e-6)) * err + rate_ref,  # the rate loop PX4 closes
            thrust_normalized=nom.hover_thrust_normalized * thrust / mg,
            euler_sp_rad=sp,
            sliding_attitude=nan3,
            sliding_position=nan3,
            disturbance_est_attitude=nan3,
            disturbance_est_position=nan3,
            velocity_est_ned_m_s=nan3 if self.capability is Capability.ATTITUDE_ONLY else self._vel.copy(),
        )

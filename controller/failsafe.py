"""The target's own failsafe law: level attitude hold with hover thrust (or motors idle).

Applied by the plant node when no valid command arrives within the watchdog timeout, on every
target (sim, rig, flight), from the *measured* attitude only (never the truth). Pure: the
measurement, the vehicle's model and the hold yaw in, a :class:`~controller.interface.Command` out.
"""

from __future__ import annotations

import math

import numpy as np

from controller.angles import wrap_angle
from controller.interface import Capability, Command, Measurement, NominalModel

#: Natural frequency [rad/s] and damping [-] of the PD hold. Bench choice: well inside the seed's
#: attitude bandwidth, so the hold never excites what the law under test left behind.
HOLD_NATURAL_FREQ_RAD_S = 8.0
HOLD_DAMPING = 0.9


def failsafe_command(
    m: Measurement, model: NominalModel, capability: Capability, yaw_hold: float, idle: bool
) -> Command:
    """Level hold of vehicle 0 of ``m``.

    PD on the measured attitude: torque = -J (w_n^2 e + 2 zeta w_n omega), e = (phi, theta,
    psi - psi_hold); thrust = m g / max(cos phi cos theta, 0.5) [N]. On a rates+thrust target:
    rate set-points -2 e [rad/s] and the thrust in the autopilot's own calibration,
    ``model.hover_thrust_normalized * thrust / (m g)`` (PX4's MPC_THR_HOVER hovers, as the
    in-process rate loop and the PX4 emulator; not ``thrust / max thrust``, which sinks).
    ``idle`` cuts thrust and torque (rates set-points zero).

    Examples
    --------
    >>> z = np.zeros((1, 3))
    >>> c = failsafe_command(Measurement(z, z, z, z), NominalModel(), Capability.TORQUE_THRUST, 0.0, False)
    >>> round(float(c.thrust_n[0]), 3)
    17.658
    """
    eul = np.nan_to_num(m.euler_rad[0])
    rates = np.nan_to_num(m.body_rates_rad_s[0])
    err = np.array([eul[0], eul[1], float(wrap_angle(np.array([eul[2] - yaw_hold]))[0])])
    wn, zeta = HOLD_NATURAL_FREQ_RAD_S, HOLD_DAMPING
    j = np.asarray(model.inertia_kg_m2, dtype=np.float64)
    torque = -j * (wn**2 * err + 2 * zeta * wn * rates)
    tilt = max(math.cos(eul[0]) * math.cos(eul[1]), 0.5)
    thrust = model.mass_kg * model.gravity_m_s2 / tilt
    weight = model.mass_kg * model.gravity_m_s2
    nan3 = np.full((1, 3), np.nan)
    if idle:
        thrust, torque = 0.0, np.zeros(3)
    rates_mode = capability is Capability.RATES_THRUST
    return Command(
        thrust_n=np.array([thrust]),
        torque_nm=nan3.copy() if rates_mode else torque[None, :],
        rates_sp_rad_s=(np.zeros((1, 3)) if idle else -2.0 * err[None, :]) if rates_mode else nan3.copy(),
        thrust_normalized=np.array([min(model.hover_thrust_normalized * thrust / weight, 1.0)])
        if rates_mode
        else np.array([np.nan]),
        euler_sp_rad=np.array([[0.0, 0.0, yaw_hold]]),
    )

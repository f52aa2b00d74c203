"""The plant node's own rates+thrust commands (failsafe, pre-first-command hold) hover the vehicle in
the rate loop's thrust calibration (``MPC_THR_HOVER`` = 0.5, as ``bench run`` and the PX4 emulator)."""

from __future__ import annotations

import numpy as np

from controller.failsafe import failsafe_command
from controller.interface import Capability, Measurement, NominalModel
from flight.rate_loop import RateLoop
from plant import params as pp


def _level_measurement() -> Measurement:
    return Measurement(np.zeros((1, 3)), np.full((1, 3), np.nan), np.zeros((1, 3)), np.zeros((1, 3)))


def _model(q: pp.QuadrotorParams) -> NominalModel:
    return NominalModel(q.mass_kg, q.inertia_kg_m2, q.gravity_m_s2, hover_thrust_normalized=0.5)


def test_rates_failsafe_thrust_becomes_the_weight_in_the_rate_loop() -> None:
    q = pp.nominal()
    pm = _level_measurement()
    c = failsafe_command(pm, _model(q), Capability.RATES_THRUST, yaw_hold=0.0, idle=False)
    u = np.zeros((1, 4))
    RateLoop([q], 1, hover_thrust=0.5).target(c.rates_sp_rad_s, c.thrust_normalized, u)
    assert abs(u[0, 0] - q.mass_kg * q.gravity_m_s2) < 1e-9
    assert np.allclose(c.rates_sp_rad_s, 0.0)


def test_rates_failsafe_idle_sends_zero_thrust() -> None:
    q = pp.nominal()
    pm = _level_measurement()
    c = failsafe_command(pm, _model(q), Capability.RATES_THRUST, yaw_hold=0.0, idle=True)
    assert c.thrust_normalized[0] == 0.0 and np.allclose(c.rates_sp_rad_s, 0.0)

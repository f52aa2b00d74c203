"""The plant node's own rates+thrust commands (failsafe, pre-first-command hold) hover the vehicle in
the rate loop's thrust calibration (``MPC_THR_HOVER`` = 0.5, as ``bench run`` and the PX4 emulator)."""

from __future__ import annotations

import numpy as np

from bench import plant_node
from bench.build import _RateLoop
from controller.interface import Capability, Measurement
from plant import params as pp


def _level_measurement() -> plant_node.PlantMeasurement:
    meas = Measurement(np.zeros((1, 3)), np.full((1, 3), np.nan), np.zeros((1, 3)), np.zeros((1, 3)))
    return plant_node.PlantMeasurement(meas, np.array([True]))


def test_rates_failsafe_thrust_becomes_the_weight_in_the_rate_loop() -> None:
    q = pp.nominal()
    pm = _level_measurement()
    c = plant_node.failsafe_command(pm, q, Capability.RATES_THRUST, yaw_hold=0.0, idle=False)
    u = np.zeros((1, 4))
    _RateLoop([q], 1).target(c.rates_sp_rad_s, c.thrust_normalized, u)
    assert abs(u[0, 0] - q.mass_kg * q.gravity_m_s2) < 1e-9
    assert np.allclose(c.rates_sp_rad_s, 0.0)


def test_rates_failsafe_idle_sends_zero_thrust() -> None:
    q = pp.nominal()
    pm = _level_measurement()
    c = plant_node.failsafe_command(pm, q, Capability.RATES_THRUST, yaw_hold=0.0, idle=True)
    assert c.thrust_normalized[0] == 0.0 and np.allclose(c.rates_sp_rad_s, 0.0)

"""A controller author's own tests, as they would sit in their own repository.

``bench_run`` comes from the bench's pytest plug-in (installed with the bench, entry point
``pytest11``): it flies a scenario in-process and returns the run's exit reason and metrics.
Run them with ``pytest examples/controllers``.
"""

from __future__ import annotations

import math

import pytest
from pd_attitude import PdAttitude, PdGains

from bench.testing import UsageError
from scenarios.schema import SchemaError


def test_hovers_on_the_simulated_quadrotor(bench_run):
    flight = bench_run("hover_smoke", PdAttitude, duration_s=10.0)
    assert flight.completed
    assert flight.metrics["z"].rmse < 0.3
    assert flight.metrics["x"].settling_time < 8.0
    assert flight.metrics["phi"].rmse < 0.05


def test_holds_the_rig_attitude_under_the_seed_load(bench_run):
    flight = bench_run("seed_5_1_3_1_rig_load", PdAttitude)
    assert flight.completed
    # a PD has no integral action: the attached load leaves a steady offset (about 0.1 rad here)
    assert flight.metrics["phi"].rmse < 0.15
    assert flight.metrics["theta"].rmse < 0.15


def test_flies_body_rates_for_px4(bench_run):
    flight = bench_run("takeoff_hover_land", PdAttitude)
    assert flight.completed
    assert flight.metrics["z"].rmse < 0.2


def test_stiffer_position_gains_settle_faster(bench_run):
    soft = bench_run("hover_smoke", PdAttitude, duration_s=10.0, gains={"kp_xy": 0.6})
    stiff = bench_run("hover_smoke", PdAttitude, duration_s=10.0, gains={"kp_xy": 2.0, "kd_xy": 2.6})
    assert stiff.metrics["x"].ise < soft.metrics["x"].ise


def test_a_gain_out_of_its_declared_range_is_refused(bench_run):
    with pytest.raises(UsageError, match="kp_xy"):
        bench_run("hover_smoke", PdAttitude, gains={"kp_xy": -1.0})
    with pytest.raises(SchemaError, match="duration_s"):
        bench_run("hover_smoke", PdAttitude, duration_s=-1.0)


def test_defaults_are_in_range():
    g = PdGains()
    assert all(math.isfinite(v) for v in (g.kp_xy, g.kd_xy, g.kp_att, g.kd_att))

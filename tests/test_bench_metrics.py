"""Metrics against hand-computed values, and the streaming accumulator against the batch functions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from metrics import paper as metrics
from metrics.accumulate import MetricAccumulator


def test_ise_of_unit_error_over_two_seconds_is_two() -> None:
    assert metrics.ise([0.0, 1.0, 2.0], [1.0, 1.0, 1.0]) == pytest.approx(2.0)


def test_ise_uses_the_trapezoid_rule() -> None:
    # e = t on [0, 1]: trapezoid of t^2 with two intervals = 0.5*(0 + .25)/2 + 0.5*(.25 + 1)/2 = 0.375
    assert metrics.ise([0.0, 0.5, 1.0], [0.0, 0.5, 1.0]) == pytest.approx(0.375)


def test_rmse_per_column() -> None:
    e = np.array([[3.0, 1.0], [-3.0, -1.0], [3.0, 1.0], [-3.0, 1.0]])
    np.testing.assert_allclose(metrics.rmse(e), [3.0, 1.0])


def test_iadu_is_total_variation_of_the_input() -> None:
    assert metrics.iadu([0.0, 1.0, 0.0, 2.0]) == pytest.approx(4.0)
    assert metrics.iadu([5.0, 5.0, 5.0]) == 0.0


def test_rpd_reproduces_the_seeds_77_percent() -> None:
    # seed §4.2: IADU(FCS2) = 5.12, IADU(FCS4) = 1.15 -> 77.53 % (the seed rounds 77.54 down)
    assert metrics.rpd(5.12, 1.15) == pytest.approx(77.539, abs=1e-3)
    assert math.isnan(metrics.rpd(0.0, 1.0))


def test_settling_time_is_the_tick_after_the_last_excursion() -> None:
    t = [0.0, 1.0, 2.0, 3.0, 4.0]
    e = [1.0, 0.5, 0.01, 0.03, 0.0]  # band 0.02: outside at t=3, settles at t=4
    assert metrics.settling_time(t, e, band_frac=0.02) == 4.0


def test_settling_time_is_nan_when_outside_at_the_end_and_t0_when_never_outside() -> None:
    assert math.isnan(metrics.settling_time([0.0, 1.0], [1.0, 1.0]))
    assert metrics.settling_time([0.0, 1.0], [0.0, 0.0], abs_floor=0.1) == 0.0


def test_overshoot_relative_to_initial_error() -> None:
    assert metrics.overshoot_pct([2.0, 0.5, -0.2, 0.0]) == pytest.approx(10.0)
    assert metrics.overshoot_pct([2.0, 1.0, 0.0]) == 0.0


def test_max_tilt_and_saturation_time() -> None:
    assert metrics.max_tilt_deg([[0.0, 0.0, 1.0], [0.0, math.radians(30), 0.0]]) == pytest.approx(30.0)
    assert metrics.saturation_time([0.0, 0.5, 1.0, 1.5], [False, True, True, False]) == pytest.approx(1.0)


@pytest.mark.parametrize("block", [1, 7, 64, 1000])
def test_accumulator_in_blocks_equals_the_batch_metrics(block: int) -> None:
    rng = np.random.default_rng(3)
    k, n, m = 300, 4, 6
    t = np.arange(k) * 0.002
    decay = np.exp(-t / 0.1)[:, None, None]
    e = decay * rng.normal(size=(1, n, m)) + 1e-4 * rng.normal(size=(k, n, m))
    u = rng.normal(size=(k, n, m))
    acc = MetricAccumulator(n, m, band_frac=0.02, abs_floor=1e-3)
    active = np.ones((k, n), dtype=bool)
    for s in range(0, k, block):
        acc.add_block(t[s : s + block], e[s : s + block], u[s : s + block], active[s : s + block])
    r = acc.results()
    for i in range(n):
        np.testing.assert_allclose(r["ise"][i], metrics.ise(t, e[:, i]), rtol=1e-12)
        np.testing.assert_allclose(r["rmse"][i], metrics.rmse(e[:, i]), rtol=1e-12)
        np.testing.assert_allclose(r["iadu"][i], metrics.iadu(u[:, i]), rtol=1e-12)
        np.testing.assert_array_equal(r["settling_time"][i], metrics.settling_time(t, e[:, i], 0.02, 1e-3))


def test_accumulator_ignores_a_vehicle_after_it_ended() -> None:
    k = 100
    t = np.arange(k) * 0.01
    e = np.ones((k, 2, 6))
    e[60:, 1] = 1e6  # garbage after vehicle 1 ended at tick 59
    active = np.ones((k, 2), dtype=bool)
    active[60:, 1] = False
    acc = MetricAccumulator(2, 6)
    acc.add_block(t, e, np.zeros_like(e), active)
    r = acc.results()
    np.testing.assert_allclose(r["ise"][1], metrics.ise(t[:60], e[:60, 1]))
    np.testing.assert_allclose(r["rmse"][1], 1.0)

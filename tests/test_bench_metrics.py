"""Metrics against hand-computed values, and the streaming accumulator against the batch functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


class _NumpyAccumulator(MetricAccumulator):
    """The accumulator's block step as NumPy expressions (its form before the jitted kernel):
    the reference the kernel must equal bit for bit."""

    def add_block(self, t: np.ndarray, e: np.ndarray, u: np.ndarray, active: np.ndarray) -> None:
        if self._prev is None:
            self._t0 = float(t[0])
            self._band = np.maximum(self.band_frac * np.abs(e[0]), self.abs_floor)
            tt, ee, uu, aa = t, e, u, active
        else:
            pt, pe, pu = self._prev
            tt = np.concatenate([[pt], t])
            ee = np.concatenate([pe[None], e])
            uu = np.concatenate([pu[None], u])
            aa = np.concatenate([active[:1], active])
        act = active[:, :, None]
        pair = aa[1:, :, None] & aa[:-1, :, None]
        e2 = ee * ee
        dt = np.diff(tt)[:, None, None]
        self._ise += np.sum(np.where(pair, 0.5 * (e2[1:] + e2[:-1]) * dt, 0.0), axis=0)
        self._iadu += np.sum(np.where(pair, np.abs(np.diff(uu, axis=0)), 0.0), axis=0)
        self._sum_sq += np.sum(np.where(act, e * e, 0.0), axis=0)
        self.count += np.sum(active, axis=0)
        outside = (np.abs(e) > self._band) & act
        any_out = outside.any(axis=0)
        last_out = t.shape[0] - 1 - np.argmax(outside[::-1], axis=0)
        self._last_outside_t = np.where(any_out, t[last_out], self._last_outside_t)
        any_active = np.asarray(active.any(axis=0), dtype=bool)
        last_act = t.shape[0] - 1 - np.argmax(active[::-1], axis=0)
        out_at_last = np.asarray(outside)[last_act, np.arange(self.n)]
        self._outside_last = np.where(any_active[:, None], out_at_last, self._outside_last)
        self._ticks.append(t.copy())
        self._prev = (float(t[-1]), e[-1].copy(), u[-1].copy())


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    k=st.integers(1, 80),
    n=st.integers(1, 5),
    block=st.integers(1, 40),
    nan_at=st.none() | st.integers(0, 79),
)
def test_the_jitted_block_fold_equals_the_numpy_expressions_bit_for_bit(
    seed: int, k: int, n: int, block: int, nan_at: int | None
) -> None:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(1e-3, 3e-3, size=k))
    e = rng.normal(size=(k, n, 6)) * np.exp(-t / 0.05)[:, None, None] + 1e-3 * rng.normal(size=(k, n, 6))
    u = rng.normal(size=(k, n, 6))
    if nan_at is not None and nan_at < k:
        e[nan_at, 0, 2] = np.nan  # a non-finite error: it must reach the same totals both ways
    ends = rng.integers(1, k + 1, size=n)  # vehicles end at random ticks (never before the first)
    active = np.arange(k)[:, None] < ends[None, :]
    got, want = (
        MetricAccumulator(n, band_frac=0.02, abs_floor=1e-3),
        _NumpyAccumulator(n, band_frac=0.02, abs_floor=1e-3),
    )
    for s in range(0, k, block):
        sl = slice(s, s + block)
        got.add_block(t[sl], e[sl], u[sl], active[sl])
        want.add_block(t[sl], e[sl], u[sl], active[sl])
    r, w = got.results(), want.results()
    for name in w:
        np.testing.assert_array_equal(r[name], w[name], err_msg=name)
        bits = [np.where(np.isnan(a), 0, a.view(np.int64)) for a in (r[name], w[name])]
        assert (bits[0] == bits[1]).all(), name  # to the last bit (and the sign of a zero)

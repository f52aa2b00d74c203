"""The hover limit cycle of the printed FNHNTSMC and its linear-core remedy (issue #15)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from controller._kernel import core_slope, signed_power
from controller._vpow import vpow
from metrics.chatter import chatter
from scenarios.model import load_scenario
from sides.runner import run


def test_chatter_measures_a_sine_and_refuses_too_short_a_record() -> None:
    t = np.arange(0.0, 8.0, 0.002)
    c = chatter(t, 0.5 + 0.01 * np.sin(2 * np.pi * 3.0 * t), 2.0)
    assert c.amplitude == pytest.approx(0.01, rel=1e-3)
    assert c.rms == pytest.approx(0.01 / math.sqrt(2), rel=1e-2)
    assert c.frequency_hz == pytest.approx(3.0, abs=0.2)
    assert chatter(t, np.full_like(t, 2.0), 2.0).frequency_hz == 0.0
    with pytest.raises(ValueError, match="need >= 8 finite samples"):
        chatter(t, t, 7.99)


@njit(cache=False, error_model="numpy")
def lpow(x: float, a: float, d: float) -> float:
    """sign^a(x) with a linear core of half-width d, as FNHNTSMC's lanes compute it."""
    return signed_power(x, vpow(abs(x), a), d, core_slope(d, a))  # type: ignore[no-any-return]


def spow(x: float, a: float) -> float:
    return lpow(x, a, 0.0)  # type: ignore[no-any-return]


@settings(deadline=None)  # the first call compiles the kernel
@given(
    x=st.floats(-10, 10, allow_nan=False),
    a=st.floats(0.05, 0.95),
    d=st.floats(1e-3, 1.0),
)
def test_the_linear_core_is_continuous_odd_and_the_printed_term_outside(x: float, a: float, d: float) -> None:
    assert lpow(x, a, 0.0) == math.copysign(1.0, x) * abs(x) ** a or abs(
        lpow(x, a, 0.0) - math.copysign(1.0, x) * abs(x) ** a
    ) <= 2.0 * math.ulp(abs(x) ** a)  # no core: the printed term (within vpow's 2 ulps)
    assert lpow(0.0, a, 0.0) == 0.0 and lpow(0.0, a, d) == 0.0
    assert lpow(-x, a, d) == -lpow(x, a, d)
    if abs(x) >= d:
        assert lpow(x, a, d) == spow(x, a)
    else:
        assert abs(lpow(x, a, d)) <= abs(spow(x, a)) + 1e-15  # a finite slope where sign^a has none
    assert lpow(d * (1 - 1e-12), a, d) == pytest.approx(spow(d, a), rel=1e-9)  # continuous at the edge


def _hover_roll(law: str, lag_s: float) -> float:
    sc = load_scenario(
        "hover_smoke",
        ["duration_s=12", f"vehicle.motor_time_constant_s={lag_s}"],
        overlays=["seed_conditions"],
    )
    o = run(sc, law, record=True)
    assert o.exit_reasons[0] == "completed" and o.log is not None
    return chatter(o.log.t_s, o.log.euler_rad[:, 0], 6.0).amplitude


def test_the_printed_law_limit_cycles_at_hover_and_the_linear_core_removes_most_of_it() -> None:
    printed = _hover_roll("fnhntsmc", 0.03)
    core = _hover_roll("fnhntsmc_lc", 0.03)
    assert printed > 0.01  # about 30 mrad behind a 30 ms motor lag
    assert core < 0.25 * printed
    assert _hover_roll("fnhntsmc_lc", 0.0) < 0.25 * _hover_roll("fnhntsmc", 0.0)


def test_the_core_keeps_the_fixed_time_transfer_and_zero_width_is_the_printed_law() -> None:
    sc = load_scenario("seed_4_1_1_case1", ["duration_s=12"])
    printed, core = run(sc, "fnhntsmc", record=False), run(sc, "fnhntsmc_lc", record=False)
    conv = [max(o.metrics["settling_time"][0][:3]) for o in (printed, core)]
    assert all(np.isfinite(conv)) and abs(conv[1] - conv[0]) < 0.1 * conv[0]
    off = load_scenario("seed_4_1_1_case1", ["duration_s=3", "gains.core_bandwidth_rad_s=0"])
    a = run(load_scenario("seed_4_1_1_case1", ["duration_s=3"]), "fnhntsmc", record=False)
    b = run(off, "fnhntsmc_lc", record=False)
    for key in a.metrics:
        np.testing.assert_array_equal(a.metrics[key], b.metrics[key])

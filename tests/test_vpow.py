"""The vectorisable power (controller/_vpow.py): within an ulp or two of libm's pow, pow's edge cases,
and it does vectorise (the reason it exists)."""

from __future__ import annotations

import math
import re

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from controller._vpow import vpow

_vpow1 = njit(cache=False, error_model="numpy")(lambda x, a: vpow(x, a))


@njit(cache=False, error_model="numpy")
def _lanes(x, a, out):  # type: ignore[no-untyped-def]
    for i in range(x.shape[0]):
        out[i] = vpow(x[i], a[i])


def _ulps(got: float, want: float) -> float:
    if got == want:
        return 0.0
    return abs(got - want) / math.ulp(abs(want))


# the laws' bases: clipped errors and sliding variables (normal magnitudes, down to the subnormal
# boundary) and their exponents: 0 < a <= 3 (homogeneity degrees, observer ladders, linear cores)
X = st.floats(min_value=2.2250738585072014e-308, max_value=1e12, allow_subnormal=False)
A = st.floats(min_value=0.0, max_value=3.0, exclude_min=True)


@settings(deadline=None, max_examples=500)
@given(X, A)
def test_vpow_is_within_two_ulps_of_libm_pow(x: float, a: float) -> None:
    want = math.pow(x, a)
    got = _vpow1(x, a)
    if want == 0.0 or math.isinf(want) or want < 2.2250738585072014e-308:
        assert got == want or abs(got - want) <= 2.0 * 5e-324  # underflow to the same (sub)normal
    else:
        assert _ulps(got, want) <= 2.0, (x, a, got, want)


def test_a_hundred_thousand_random_powers_are_within_one_ulp_and_mostly_exact() -> None:
    rng = np.random.default_rng(7)
    x = 10.0 ** rng.uniform(-12.0, 3.0, 100_000)
    a = rng.uniform(0.05, 2.5, 100_000)
    got = np.empty_like(x)
    _lanes(x, a, got)
    want = np.array([math.pow(u, v) for u, v in zip(x, a, strict=True)])
    ulps = np.abs(got - want) / np.spacing(np.abs(want))
    assert ulps.max() <= 1.0
    assert (ulps > 0).mean() < 0.05  # SLEEF's 1.0 ulp bound; measured: 1.7 % differ, by one ulp


def test_pow_edge_cases() -> None:
    inf = math.inf
    assert _vpow1(0.0, 0.5) == 0.0 and _vpow1(0.0, 2.0) == 0.0
    assert _vpow1(0.0, 0.0) == 1.0 and _vpow1(5.0, 0.0) == 1.0
    assert _vpow1(inf, 0.7) == inf
    assert _vpow1(3.7, 1.0) == 3.7 and _vpow1(1e-310, 1.0) == 1e-310  # a = 1 is x itself
    assert _vpow1(1.0, 0.3) == 1.0
    assert _vpow1(1e300, 2.0) == inf and _vpow1(1e-300, 2.0) == 0.0
    assert math.isnan(_vpow1(math.nan, 0.5)) and math.isnan(_vpow1(2.0, math.nan))
    # subnormal bases: scaled by 2^64 before the log
    for x, a in ((5e-324, 0.5), (1e-310, 0.75), (3e-320, 0.9)):
        assert _ulps(_vpow1(x, a), math.pow(x, a)) <= 1.0


def test_a_lane_loop_of_vpow_compiles_to_packed_double_arithmetic() -> None:
    x = np.ones(32)
    _lanes(x, x, x)
    asm = _lanes.inspect_asm(_lanes.signatures[0])
    # packed (v)mulpd / (v)addpd: LLVM widened the loop; a libm call would keep it scalar (mulsd)
    assert re.search(r"\bv?mulpd\b", asm) and re.search(r"\bv?addpd\b", asm)

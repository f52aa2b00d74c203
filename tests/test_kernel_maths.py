"""The control kernels' elementary maths: the EFESO's power ladder and the angle wrap."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from controller._kernel import spow, spow_ladder, wrap_pi

# the observer clips its output error (EfesoGains.error_limit), so |x| stays small; tiny magnitudes
# are where p / x could go wrong. Subnormal x are left out of the ulp bound: there |x|^a is itself
# subnormal and carries only its few digits into p / x (relative 1e-10 at x = 5e-324, a = 0.97),
# terms below 1e-300 that move no observer state (test below: finite, signed, close)
X = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_subnormal=False) | st.sampled_from(
    [0.0, -0.0, 1e-300, -1e-300, 2.2250738585072014e-308]
)
# sigma_bar in (2/3, 1) and rho_bar in (1, 2): EfesoGains' ranges
A = st.floats(min_value=2.0 / 3.0, max_value=2.0, exclude_min=True)


def _close(got: float, want: float, x: float) -> bool:
    """A few ulps of rounding in p, p / x and the products, plus the rounding of the exponent
    i a - (i - 1) itself, which pow sees and the ladder does not: |ln|x|| eps relative."""
    if got == want:
        return True
    bound = 8.0 * math.ulp(abs(want)) + 4.0 * abs(math.log(abs(x))) * 2.0**-52 * abs(want)
    return abs(got - want) <= bound


@settings(deadline=None)  # the first example compiles the kernel
@given(X, A)
def test_the_ladder_is_the_three_observer_powers_to_a_few_ulp_with_their_sign_and_their_zero(
    x: float, a: float
) -> None:
    got = spow_ladder(x, a)
    want = (spow(x, a), spow(x, 2.0 * a - 1.0), spow(x, 3.0 * a - 2.0))
    for g, w in zip(got, want, strict=True):
        assert _close(g, w, x), (x, a, got, want)
        assert math.copysign(1.0, g) * math.copysign(1.0, w) >= 0 or g == w == 0.0
    if x == 0.0:
        assert got == (0.0, 0.0, 0.0)


SUBNORMAL = st.floats(min_value=5e-324, max_value=2.2e-308, allow_subnormal=True)


@settings(deadline=None)
@given(SUBNORMAL, A, st.sampled_from([1.0, -1.0]))
def test_a_subnormal_error_gives_finite_powers_of_its_sign_close_to_pow(
    m: float, a: float, sign: float
) -> None:
    x = sign * m
    # |x|^a has only the digits of a subnormal, and p / x and the products carry them: 3 of its ulps
    p = m**a
    rel = 4.0 * math.ulp(p) / p if p > 0.0 else 0.0
    want = (spow(x, a), spow(x, 2.0 * a - 1.0), spow(x, 3.0 * a - 2.0))
    for g, w in zip(spow_ladder(x, a), want, strict=True):
        assert math.isfinite(g) and (math.copysign(1.0, g) == sign or g == w == 0.0)  # 0: underflow
        assert _close(g, w, x) or abs(g - w) <= rel * abs(w) + 8.0 * math.ulp(abs(w)), (g, w)


def test_a_nan_error_gives_zero_powers_as_spow_does() -> None:
    assert spow_ladder(math.nan, 0.7) == (0.0, 0.0, 0.0) == (spow(math.nan, 0.7),) * 3


@settings(deadline=None)
@given(st.floats(min_value=-1e9, max_value=1e9, allow_nan=False))
def test_wrap_pi_lands_in_the_half_open_circle_and_leaves_a_wrapped_angle_untouched(x: float) -> None:
    w = wrap_pi(x)
    assert -math.pi <= w <= math.pi
    # the same direction: x + pi rounds by an ulp of x
    assert abs(math.sin(w) - math.sin(x)) + abs(math.cos(w) - math.cos(x)) <= 8.0 * math.ulp(abs(x)) + 1e-15
    if -math.pi <= x < math.pi:
        assert w == x  # bit for bit: no rounding through x + pi - pi
    assert wrap_pi(math.pi) == -math.pi
    assert math.isnan(wrap_pi(math.nan))

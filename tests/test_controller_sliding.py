"""Theorem 1 on the double integrator (32): the sliding dynamics (39) versus the bound (57)."""

from __future__ import annotations

import numpy as np
import pytest

from controller._kernel import homogeneous_nu_omega
from controller.bounds import settling_time_bounds, t_r_max, t_x_max
from controller.laws.fnhntsmc import FnhntsmcGains

G = FnhntsmcGains()
THRESH = 1e-4  # settled: ||x|| stays below this [state units]
DT = 2e-3  # fixed RK4 step [s]


def _f(x: np.ndarray, k: tuple[float, float, float, float], fixed: bool) -> np.ndarray:
    k1, k2, kb1, kb2 = k if fixed else (k[0], k[1], 0.0, 0.0)
    x1, x2 = x[:, 0], x[:, 1]
    s = lambda v, a: np.sign(v) * np.abs(v) ** a  # noqa: E731
    u = k1 * s(x1, G.gamma1) + k2 * s(x2, G.gamma2) + kb1 * s(x1, G.gamma1_bar) + kb2 * s(x2, G.gamma2_bar)
    return np.stack([x2, -u], axis=1)


def settling_times(
    x0: np.ndarray, k: tuple[float, float, float, float], fixed: bool, t_end: float
) -> np.ndarray:
    """First time after which ||x|| stays below THRESH (inf if never), RK4 at DT."""
    x = x0.copy()
    last_above = np.zeros(len(x))
    for i in range(int(t_end / DT)):
        k1 = _f(x, k, fixed)
        k2 = _f(x + 0.5 * DT * k1, k, fixed)
        k3 = _f(x + 0.5 * DT * k2, k, fixed)
        k4 = _f(x + DT * k3, k, fixed)
        x = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        above = np.linalg.norm(x, axis=1) >= THRESH
        last_above[above] = (i + 1) * DT
    last_above[np.linalg.norm(x, axis=1) >= THRESH] = np.inf
    return last_above


def _ics(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r = 10.0 ** rng.uniform(-3.0, 3.0, n)
    a = rng.uniform(0.0, 2.0 * np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


ROLL = (4.0, 3.0, 4.0, 3.0)  # seed §4 roll gains
POS_X = (1.75, 2.28, 1.75, 2.28)  # seed §4 x gains, kbar = k (our choice)


def test_jitted_homogeneous_feedback_matches_equation_39() -> None:
    x = np.array([[0.3, -2.0], [-5.0, 0.0], [0.0, 0.0]])
    ref = -_f(x, ROLL, True)[:, 1]
    got = [homogeneous_nu_omega(a, b, *ROLL, G.gamma1, G.gamma2, G.gamma1_bar, G.gamma2_bar) for a, b in x]
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    assert got[2] == 0.0


@pytest.mark.parametrize("k", [ROLL, POS_X], ids=["roll", "pos_x"])
def test_sliding_dynamics_settle_within_t_x_max_from_200_log_uniform_ics(k: tuple[float, ...]) -> None:
    bound = t_x_max(*k, G.gamma, G.gamma_bar)
    x0 = _ics(200, seed=7)
    ts = settling_times(x0, k, True, t_end=bound + 2.0)  # type: ignore[arg-type]
    assert np.all(np.isfinite(ts)), "every IC converges"
    assert ts.max() <= bound, f"max settling {ts.max():.3f} s > T_x^max {bound:.3f} s"
    # fixed time: the spread over six decades of |x0| stays small
    big = np.linalg.norm(x0, axis=1) > 1.0
    assert ts[big].max() - ts[big].min() < 0.5 * bound


def test_finite_time_law_33_settles_later_the_farther_it_starts_fixed_time_much_less() -> None:
    x0 = np.array([[1.0, 0.0], [10.0, 0.0], [100.0, 0.0], [1000.0, 0.0]])
    t_fin = settling_times(x0, ROLL, False, t_end=80.0)
    t_fix = settling_times(x0, ROLL, True, t_end=15.0)
    assert np.all(np.diff(t_fin) > 0.0), t_fin
    growth_fin = t_fin[-1] - t_fin[0]
    growth_fix = t_fix[-1] - t_fix[0]
    assert growth_fin > 5.0 * max(growth_fix, 1e-3), (t_fin, t_fix)


def test_bound_57_uses_lyapunov_matrices_and_is_finite_for_seed_gains() -> None:
    r = settling_time_bounds()
    for loop in (r.attitude, r.position):
        assert all(np.isfinite(loop.t_sm_max)) and min(loop.t_sm_max) > 0
    # roll/pitch share gains, so their bounds are identical
    assert r.attitude.t_sm_max[0] == r.attitude.t_sm_max[1]


def test_reaching_time_bound_matches_theorem_3_formula() -> None:
    # alpha = 1.2, beta = 0.8 -> abar = 1.1, bbar = 0.9; k = 8: 1/(16*0.1) + 1/(16*0.1)
    assert t_r_max(8.0, 8.0, 1.2, 0.8) == pytest.approx(1.25)
    with pytest.raises(ValueError, match="Hurwitz"):
        t_x_max(-1.0, 1.0, 1.0, 1.0, 0.75, 1.25)

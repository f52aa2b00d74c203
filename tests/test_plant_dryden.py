"""Dryden turbulence (MIL-F-8785C) and fan statistics."""

from __future__ import annotations

import numpy as np
import pytest

from plant import Disturbances, DrydenConfig, FanConfig
from plant.disturbances import dryden_low_altitude, mean_wind_log_profile


def _record(cfg: DrydenConfig, n: int, steps: int, dt: float, seed: int = 5) -> np.ndarray:
    dist = Disturbances(np.random.default_rng(seed), dryden=cfg)
    dist.bind(n)
    out = np.empty((steps, n, 3))
    for k in range(steps):
        out[k] = dist.advance(k * dt, dt)
    return out


def _autocorr(x: np.ndarray, lag: int) -> float:
    """Normalised autocorrelation of (steps, n) zero-mean series at ``lag`` steps."""
    return float(np.mean(x[lag:] * x[:-lag]) / np.mean(x * x))


def _crossing(r: np.ndarray, level: float, dt: float) -> float:
    """First lag [s] where the autocorrelation ``r`` (r[k] at lag (k + 1) dt) falls below ``level``,
    linearly interpolated between samples."""
    k = int(np.argmax(r < level))
    r_prev, lag_prev = (1.0, 0.0) if k == 0 else (float(r[k - 1]), k * dt)
    return lag_prev + dt * (r_prev - level) / (r_prev - float(r[k]))


def test_low_altitude_intensities_follow_mil_f_8785c() -> None:
    sig, L = dryden_low_altitude(7.7, 8.0)
    h = 8.0 / 0.3048
    assert sig[2] == pytest.approx(0.77)
    assert sig[0] == pytest.approx(0.77 / (0.177 + 0.000823 * h) ** 0.4)
    assert L[2] == pytest.approx(8.0)
    assert L[0] == pytest.approx(h / (0.177 + 0.000823 * h) ** 1.2 * 0.3048)
    # the seed's scenario: mean ~8 m/s, gusts up to ~12 m/s
    assert 7.5 < mean_wind_log_profile(7.7, 8.0) < 8.5


def test_dryden_reproduces_variance_and_correlation_length() -> None:
    cfg = DrydenConfig(start_s=0.0, mean_wind_ned_m_s=(8.0, 0.0, 0.0))
    sig, L = cfg.intensities()
    V = cfg.convection_speed()
    dt = 0.1
    w = _record(cfg, n=256, steps=4000, dt=dt)
    gust = w - cfg.mean_wind()
    # longitudinal (north here): first order, R(tau) = sigma^2 exp(-V tau / L)
    u = gust[:, :, 0]
    assert np.sqrt(np.mean(u * u)) == pytest.approx(sig[0], rel=0.1)
    r = np.array([_autocorr(u, k) for k in range(1, 200)])
    lag_e = _crossing(r, float(np.exp(-1.0)), dt)
    assert lag_e * V == pytest.approx(L[0], rel=0.1)
    # vertical: Dryden second order, R(tau) = sigma^2 (1 - V tau / (2 L)) exp(-V tau / L)
    wz = gust[:, :, 2]
    assert np.sqrt(np.mean(wz * wz)) == pytest.approx(sig[2], rel=0.1)
    T = L[2] / V
    r_w = np.array([_autocorr(wz, k) for k in range(1, 60)])
    lag_w = _crossing(r_w, 0.5 * float(np.exp(-1.0)), dt)  # crosses at tau = L / V
    assert lag_w == pytest.approx(T, rel=0.1)
    # lateral: same law with L_v
    v = gust[:, :, 1]
    assert np.sqrt(np.mean(v * v)) == pytest.approx(sig[1], rel=0.1)


def test_dryden_statistics_do_not_depend_on_step() -> None:
    cfg = DrydenConfig(
        start_s=0.0, sigma_m_s=(1.0, 1.0, 1.0), scale_length_m=(4.0, 4.0, 4.0), airspeed_m_s=8.0
    )
    coarse = _record(cfg, n=128, steps=2000, dt=0.05) - cfg.mean_wind()
    fine = _record(cfg, n=128, steps=2000, dt=0.005, seed=6) - cfg.mean_wind()
    assert np.std(coarse[:, :, 2]) == pytest.approx(1.0, rel=0.1)
    assert np.std(fine[:, :, 2]) == pytest.approx(1.0, rel=0.1)


def test_wind_is_zero_before_start_and_on_after() -> None:
    w = _record(DrydenConfig(start_s=0.5, mean_wind_ned_m_s=None), n=2, steps=20, dt=0.05)  # log-profile mean
    assert np.all(w[:10] == 0.0)
    assert np.all(np.linalg.norm(w[10:], axis=2) > 1.0)


def test_fan_spins_up_blows_along_its_direction_and_stops() -> None:
    fan = FanConfig(
        speed_m_s=5.0,
        direction_ned=(0.0, 2.0, 0.0),
        start_s=0.0,
        stop_s=10.0,
        spin_up_s=0.5,
        turbulence_intensity=0.15,
    )
    dist = Disturbances(np.random.default_rng(1), fan=fan)
    dist.bind(4)
    w = np.array([dist.advance(k * 0.01, 0.01) for k in range(1500)])
    assert np.mean(w[300:1000, :, 1]) == pytest.approx(5.0, rel=0.05)
    assert abs(np.mean(w[300:1000, :, 0])) < 0.3
    assert np.std(w[300:1000, :, 0]) == pytest.approx(0.15 * 5.0, rel=0.25)
    assert np.all(np.abs(w[-1]) < 0.1)  # 5 s after switch-off


def test_turbulence_needs_a_generator() -> None:
    with pytest.raises(ValueError, match="Generator"):
        Disturbances(dryden=DrydenConfig())
    with pytest.raises(ValueError, match="wind_speed_20ft_m_s"):
        DrydenConfig(wind_speed_20ft_m_s=-1.0)


@pytest.mark.parametrize("time_constant_s", [0.05, 0.5, 3.0, 25.0, 200.0])
@pytest.mark.parametrize("dt", [1e-4, 1e-3, 0.02])
def test_the_closed_form_discretisation_matches_van_loan_with_expm(time_constant_s: float, dt: float) -> None:
    # the reference: Van Loan's matrix exponential and a Lyapunov solve (LAPACK; the bench no
    # longer uses them, since their CPU-specific kernels change the wind's last bits per machine)
    import scipy.linalg

    from plant.disturbances.dryden import _second_order

    t = time_constant_s
    a = np.array([[0.0, 1.0], [-1.0 / t**2, -2.0 / t]])
    bb = np.array([[0.0, 0.0], [0.0, 1.0]])
    m = np.zeros((4, 4))
    m[:2, :2], m[:2, 2:], m[2:, 2:] = -a, bb, a.T
    e = scipy.linalg.expm(m * dt)
    phi_ref = e[2:, 2:].T
    qd_ref = phi_ref @ e[:2, 2:]
    phi, lq, c, lp = _second_order(t, 1.7, dt)
    np.testing.assert_allclose(phi, phi_ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose(lq @ lq.T, 0.5 * (qd_ref + qd_ref.T), rtol=1e-10, atol=0)
    # P_inf is exactly stationary: A P + P A^T + B B^T = 0, and Phi P Phi^T + Qd = P
    p = lp @ lp.T
    np.testing.assert_allclose(a @ p + p @ a.T + bb, 0.0, atol=1e-12 * max(1.0, t**3))
    np.testing.assert_allclose(phi @ p @ phi.T + lq @ lq.T, p, rtol=1e-10, atol=1e-12 * np.abs(p).max())
    assert c[1] / c[0] == pytest.approx(np.sqrt(3.0) * t)

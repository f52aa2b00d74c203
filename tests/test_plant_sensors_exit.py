"""Sensor models (seed Sec. 4.1.2(b)) and exit reasons."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import ExitReason, SensorConfig, Sensors, check_exit, make_state
from plant.exit import Envelope
from plant.exit_screen import screen


def _run(cfg: SensorConfig, steps: int, seed: int = 3, n: int = 2) -> list:
    s = Sensors(cfg, n, np.random.default_rng(seed), position_xy_rate_hz=10.0, position_z_rate_hz=50.0)
    x = make_state(
        n, position_ned_m=(1.0, 2.0, -8.0), euler_rad=(0.1, -0.2, 3.1), body_rates_rad_s=(0.5, 0, 0)
    )
    return [s.sample(k * 1e-3, x) for k in range(steps)]


def test_position_is_sampled_at_its_rates_and_held() -> None:
    samples = _run(SensorConfig(noise=True), 1000)
    assert sum(bool(m.fresh_xy[0]) for m in samples) == 10
    assert sum(bool(m.fresh_z[0]) for m in samples) == 50
    assert np.array_equal(samples[1].position_ned_m, samples[0].position_ned_m)
    assert not np.array_equal(samples[100].position_ned_m[:, 0], samples[0].position_ned_m[:, 0])


def test_seed_uniform_noise_is_biased_as_stated_and_gaussian_is_not() -> None:
    bias = (0.003, -0.002, 0.001)
    cfg_u = SensorConfig(noise=True, gyro_bias_rad_s=bias, gyro_noise_rad_s=0.01, distribution="seed_uniform")
    cfg_g = SensorConfig(noise=True, gyro_bias_rad_s=bias, gyro_noise_rad_s=0.01, distribution="gaussian")
    err_u = np.array([m.body_rates_rad_s[:, 0] for m in _run(cfg_u, 4000)]) - 0.5
    err_g = np.array([m.body_rates_rad_s[:, 0] for m in _run(cfg_g, 4000)]) - 0.5
    assert np.mean(err_u) == pytest.approx(bias[0] + 0.005, abs=3e-4)  # rand() in (0, 1): mean 1/2
    assert err_u.min() > bias[0] and err_u.max() < bias[0] + 0.01
    assert np.mean(err_g) == pytest.approx(bias[0], abs=3e-4)
    assert np.std(err_g) == pytest.approx(0.01, rel=0.05)


def test_euler_measured_from_true_quaternion_with_small_noise() -> None:
    m = _run(SensorConfig(noise=True, attitude_noise_rad=0.001), 200)
    e = np.array([s.euler_rad[0] for s in m])
    np.testing.assert_allclose(np.mean(e, axis=0), (0.1, -0.2, 3.1), atol=5e-4)
    assert np.all(np.abs(e[:, 2]) <= math.pi)


def test_sensors_are_reproducible_per_seed() -> None:
    a = _run(SensorConfig(noise=True), 50, seed=1)[-1].body_rates_rad_s
    b = _run(SensorConfig(noise=True), 50, seed=1)[-1].body_rates_rad_s
    c = _run(SensorConfig(noise=True), 50, seed=2)[-1].body_rates_rad_s
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("distribution", ["seed_uniform", "gaussian"])
def test_a_model_switched_off_leaves_the_others_noise_as_it_was(distribution: str) -> None:
    # a zero scale skips a model's arithmetic but not its draws: turning the attitude noise on or
    # off (or the gyro's) must not shift the other models' variates
    base = {"noise": True, "distribution": distribution}
    for key, value, untouched in (
        ("attitude_noise_rad", 0.01, "body_rates_rad_s"),
        ("gyro_noise_rad_s", 0.02, "euler_rad"),
    ):
        a = _run(SensorConfig(**base, **{key: 0.0}), 300)  # type: ignore[arg-type]
        b = _run(SensorConfig(**base, **{key: value}), 300)  # type: ignore[arg-type]
        assert not np.array_equal(
            a[-1].euler_rad + a[-1].body_rates_rad_s, b[-1].euler_rad + b[-1].body_rates_rad_s
        )
        for ma, mb in zip(a, b, strict=True):
            assert np.array_equal(ma.position_ned_m, mb.position_ned_m), key
            assert np.array_equal(getattr(ma, untouched), getattr(mb, untouched)), key
    ideal = _run(SensorConfig(noise=False), 300)  # ideal sensors: the truth, whatever the stream
    assert all(np.array_equal(m.body_rates_rad_s[:, 0], [0.5, 0.5]) for m in ideal)
    assert all(np.array_equal(m.position_ned_m[0], [1.0, 2.0, -8.0]) for m in ideal)


def test_sensor_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="gyro_noise_rad_s"):
        SensorConfig(gyro_noise_rad_s=-1.0)
    with pytest.raises(ValueError, match="distribution"):
        SensorConfig(distribution="laplace")  # type: ignore[arg-type]


def test_check_exit_reports_each_reason_per_vehicle() -> None:
    x = make_state(7, position_ned_m=(0.0, 0.0, -5.0))
    x[0, 3] = np.nan
    x[1, 2], x[1, 5] = 0.1, 2.0  # below ground level, moving down
    x[2, 10] = 100.0
    x[3] = make_state(1, position_ned_m=(0.0, 0.0, -5.0), euler_rad=(math.radians(70.0), 0.0, 0.0))[0]
    x[4, 0] = 30.0  # 30 m from the reference
    env = Envelope(ground_z_ned_m=0.0, max_tilt_rad=math.radians(60.0), max_error_m=20.0)
    reasons = check_exit(x, t_s=10.0, t_end_s=10.0, envelope=env, ref_position_ned_m=(0.0, 0.0, -5.0))
    assert reasons[:6] == [
        ExitReason.DIVERGED,
        ExitReason.CRASHED,
        ExitReason.SPIN_TOO_HIGH,
        ExitReason.TILT_TOO_HIGH,
        ExitReason.OFF_TRACK,
        ExitReason.COMPLETED,
    ]
    assert check_exit(x[5:], t_s=1.0, t_end_s=10.0, envelope=env) == [None, None]
    assert check_exit(x[1:2]) == [None]  # free space: no ground
    assert check_exit(x[3:5]) == [None, None]  # the default envelope: no tilt or error limit


def test_the_jitted_screen_flags_every_row_the_exact_check_ends() -> None:
    rng = np.random.default_rng(3)
    x = make_state(400, position_ned_m=(0.0, 0.0, -5.0))
    x[:, 0:3] += rng.normal(0.0, 15.0, (400, 3))
    x[:, 3:6] = rng.normal(0.0, 3.0, (400, 3))
    x[:, 6:10] = rng.normal(0.0, 1.0, (400, 4))
    x[:, 10:13] = rng.normal(0.0, 20.0, (400, 3))
    env = Envelope(
        ground_z_ned_m=0.0, max_tilt_rad=math.radians(60.0), max_error_m=20.0, joint_limits_rad=(0.5, 0.5)
    )
    ref = np.array([0.0, 0.0, -5.0])
    flagged = screen(x, np.ones(400, dtype=bool), env, ref)
    exact = np.array([r is not None for r in env.reasons(x, ref)])
    assert exact.any() and (~exact).any()
    assert not (exact & ~flagged).any()  # the screen never misses a row the exact check would end

    assert "ground" in ExitReason.CRASHED.message

"""Behaviour of the true quadrotor plant (seed Sec. 2.2.1)."""

from __future__ import annotations

import dataclasses
import math
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import plant.quadrotor as quadrotor_mod
from plant import (
    Disturbances,
    DrydenConfig,
    FanConfig,
    LoadConfig,
    Quadrotor,
    QuadrotorParams,
    make_state,
    nominal,
    with_uncertainty,
)
from plant.mixer import inverse_mix, mix
from plant.params import hover_rotor_speed_rad_s, max_torque_nm
from plant.state import POS, QUAT, RATES, euler_from_quat, euler_of, quat_from_euler, rotation_matrix

DT = 1e-3


def _hover_u(p: QuadrotorParams, n: int = 1) -> np.ndarray:
    return np.tile([[p.mass_kg * p.gravity_m_s2, 0.0, 0.0, 0.0]], (n, 1))


ROOT = Path(__file__).resolve().parent.parent


def test_hover_thrust_balances_weight_and_vehicle_stays_put() -> None:
    p = nominal()
    quad = Quadrotor(p)
    quad.reset(make_state(1, position_ned_m=(1.0, 2.0, -8.0), params=p))
    for k in range(2000):
        info = quad.step(k * DT, DT, _hover_u(p))
    assert not info.saturated[0]
    np.testing.assert_allclose(quad.state[0, POS], (1.0, 2.0, -8.0), atol=1e-9)
    np.testing.assert_allclose(info.rotor_cmd_rad_s[0], hover_rotor_speed_rad_s(p), rtol=1e-12)


def test_free_fall_accelerates_at_g() -> None:
    p = dataclasses.replace(
        nominal(),
        rotor_speed_min_rad_s=0.0,
        translational_drag=(0.0, 0.0, 0.0),
        wind_drag_coeff=(0.0, 0.0, 0.0),
    )
    quad = Quadrotor(p)
    quad.reset(make_state(1, position_ned_m=(0.0, 0.0, -100.0), rotor_speed_rad_s=0.0))
    for k in range(1000):
        quad.step(k * DT, DT, np.zeros((1, 4)))
    assert quad.state[0, 5] == pytest.approx(p.gravity_m_s2 * 1.0, rel=1e-12)
    assert quad.state[0, 2] == pytest.approx(-100.0 + 0.5 * p.gravity_m_s2, rel=1e-12)


def test_extra_thrust_climbs_to_negative_z_ned() -> None:
    p = nominal()
    quad = Quadrotor(p)
    u = _hover_u(p) * 1.2
    for k in range(1000):
        quad.step(k * DT, DT, u)
    assert quad.state[0, 2] < -0.5  # altitude = -z grows
    assert quad.state[0, 5] < 0.0


def test_torque_free_rotation_conserves_angular_momentum() -> None:
    p = dataclasses.replace(nominal(), rotor_inertia_kg_m2=0.0, aero_friction=(0.0, 0.0, 0.0))
    quad = Quadrotor(p)
    quad.reset(make_state(1, euler_rad=(0.2, -0.1, 0.5), body_rates_rad_s=(1.0, 0.3, -0.5), params=p))
    J = np.diag(p.inertia_kg_m2)

    def momentum() -> np.ndarray:
        R = rotation_matrix(quad.state[0, QUAT])
        return R @ J @ quad.state[0, RATES]

    L0 = momentum()
    for k in range(10000):
        quad.step(k * DT, DT, _hover_u(p))
    drift = np.linalg.norm(momentum() - L0) / np.linalg.norm(L0)
    assert drift < 1e-9
    # the spin is not about a principal axis: the body rates really changed
    assert np.linalg.norm(quad.state[0, RATES] - (1.0, 0.3, -0.5)) > 0.1


def test_mixer_and_inverse_mixer_round_trip() -> None:
    p = nominal()
    rng = np.random.default_rng(3)
    w = rng.uniform(300.0, 800.0, size=(50, 4))
    u = mix(w, p)
    w_back, sat = inverse_mix(u, p)
    assert not sat.any()
    np.testing.assert_allclose(w_back, w, rtol=1e-10)
    np.testing.assert_allclose(mix(w_back, p), u, rtol=1e-9, atol=1e-12)


def test_mixer_signs_follow_eq_9() -> None:
    p = nominal()
    base = np.full(4, 600.0)
    for rotor, roll, pitch, yaw in ((0, -1, 1, -1), (1, 1, -1, -1), (2, 1, 1, 1), (3, -1, -1, 1)):
        w = base.copy()
        w[rotor] += 10.0
        u = mix(w, p)[0]
        assert np.sign(u[1:]).tolist() == [roll, pitch, yaw]


def test_saturation_clamps_and_is_reported() -> None:
    p = nominal()
    quad = Quadrotor(p)
    tmax = max_torque_nm(p)
    u = np.array([[p.mass_kg * p.gravity_m_s2, 3.0 * tmax[0], 0.0, 2.0 * tmax[2]]])
    info = quad.step(0.0, DT, u)
    assert info.saturated[0]
    cmd = info.rotor_cmd_rad_s[0]
    assert np.all(cmd >= p.rotor_speed_min_rad_s) and np.all(cmd <= p.rotor_speed_max_rad_s)
    achieved = mix(cmd[None, :], p)[0]
    assert achieved[1] == pytest.approx(tmax[0], rel=1e-9)  # roll kept at its maximum
    assert achieved[3] == pytest.approx(0.0, abs=1e-12)  # yaw sacrificed first
    # thrust request beyond the maximum: clamped at Omega_max
    cmd_hi, sat_hi = inverse_mix([[1e3, 0.0, 0.0, 0.0]], p)
    assert sat_hi[0] and np.allclose(cmd_hi, p.rotor_speed_max_rad_s)


def test_non_finite_command_idles_rotors_and_is_reported() -> None:
    p = nominal()
    quad = Quadrotor(p, 2)
    u = _hover_u(p, 2)
    u[1, 2] = np.nan
    info = quad.step(0.0, DT, u)
    assert info.invalid_command.tolist() == [False, True]
    assert np.all(info.rotor_cmd_rad_s[1] == p.rotor_speed_min_rad_s)
    assert np.all(np.isfinite(quad.state))


def test_step_rejects_bad_shapes_and_steps() -> None:
    quad = Quadrotor(nominal(), 2)
    with pytest.raises(ValueError, match="shape"):
        quad.step(0.0, DT, np.zeros((3, 4)))
    with pytest.raises(ValueError, match="dt_s"):
        quad.step(0.0, 0.5, np.zeros((2, 4)))
    with pytest.raises(ValueError, match="non-finite"):
        quad.reset(np.full((2, 17), np.nan))


def _disturbances(rng: object) -> Disturbances:
    return Disturbances(
        rng,  # type: ignore[arg-type]
        dryden=DrydenConfig(start_s=0.01),
        fan=FanConfig(start_s=0.005, speed_m_s=3.0),
        load=LoadConfig(attach_s=0.02),
    )


def _fly(params: list[QuadrotorParams], rng: object, steps: int = 60) -> np.ndarray:
    n = len(params)
    quad = Quadrotor(params, n, disturbances=_disturbances(rng))
    quad.reset(make_state(n, position_ned_m=(0.0, 0.0, -8.0), velocity_ned_m_s=(1.0, 0.0, 0.0)))
    u = np.array([[q.mass_kg * q.gravity_m_s2, 0.01, -0.02, 0.003] for q in params])
    for k in range(steps):
        quad.step(k * DT, DT, u)
    return quad.state.copy()


def test_same_seed_same_trajectory_different_seed_different() -> None:
    p = [nominal()]
    a = _fly(p, np.random.default_rng(7))
    b = _fly(p, np.random.default_rng(7))
    c = _fly(p, np.random.default_rng(8))
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > 1e-9


@pytest.mark.parametrize("parallel", [False, True])
def test_batch_of_n_equals_n_single_runs(parallel: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    if parallel:
        monkeypatch.setattr(quadrotor_mod, "PARALLEL_MIN_N", 2)
    params = [nominal(), with_uncertainty(nominal()), dataclasses.replace(nominal(), mass_kg=1.6)]
    batch = _fly(params, np.random.default_rng(11).spawn(3))
    for i, p in enumerate(params):
        single = _fly([p], [np.random.default_rng(11).spawn(3)[i]])
        np.testing.assert_allclose(batch[i], single[0], rtol=0.0, atol=1e-12)


def test_load_attach_changes_trim_with_cog_torque_at_attach_time() -> None:
    p = nominal()
    load = LoadConfig(mass_kg=0.140, attach_s=0.5)
    quad = Quadrotor(p, disturbances=Disturbances(load=load))
    quad.reset(make_state(1, position_ned_m=(0.0, 0.0, -8.0), params=p))
    u = _hover_u(p)
    before = quad.step(0.499, DT, u)
    assert np.all(before.disturbance_ang_accel_rad_s2 == 0.0)
    after = quad.step(0.5, DT, u)
    assert "load_attached" in after.events
    dang = after.disturbance_ang_accel_rad_s2[0]
    assert dang[0] < 0.0 and dang[1] < 0.0  # front-left heavy: rolls left, pitches nose down
    for k in range(300):
        quad.step(0.501 + k * DT, DT, u)
    roll, pitch, _ = euler_from_quat(quad.state[0, QUAT])
    assert roll < -0.01 and pitch < -0.01
    assert quad.state[0, 5] > 0.0  # heavier than the hover thrust: sinks


def test_uncertainty_helper_gives_seed_values() -> None:
    q = with_uncertainty(nominal())
    assert q.mass_kg == pytest.approx(2.16)
    np.testing.assert_allclose(q.inertia_kg_m2, (0.0302, 0.0174, 0.0445), atol=6e-5)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("mass_kg", -1.0),
        ("thrust_coeff", 1.0),
        ("motor_time_constant_s", -0.01),
        ("aero_friction", (0.0, 2.0, 0.0)),
    ],
)
def test_params_reject_out_of_range_with_field_value_and_range(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"{field}=.*outside the admissible range \["):
        dataclasses.replace(nominal(), **{field: value})


def test_params_reject_unphysical_inertia_and_too_weak_rotors() -> None:
    with pytest.raises(ValueError, match="triangle"):
        dataclasses.replace(nominal(), inertia_kg_m2=(0.01, 0.01, 0.05))
    with pytest.raises(ValueError, match="max thrust"):
        dataclasses.replace(nominal(), mass_kg=10.0)


def test_euler_quaternion_round_trip() -> None:
    e = np.random.default_rng(1).uniform([-3, -1.5, -3], [3, 1.5, 3], size=(100, 3))
    np.testing.assert_allclose(euler_from_quat(quat_from_euler(e)), e, atol=1e-12)


_COMPONENT = st.one_of(
    st.floats(-2.0, 2.0, allow_nan=False), st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf])
)


@settings(max_examples=500, deadline=None)
@given(st.tuples(_COMPONENT, _COMPONENT, _COMPONENT, _COMPONENT))
def test_the_single_quaternion_euler_angles_are_euler_from_quat_bit_for_bit(q: tuple[float, ...]) -> None:
    # the node's truth block takes this path every tick; the recording must equal bench run's log
    with np.errstate(invalid="ignore", divide="ignore"):
        want = euler_from_quat(np.array([q]))[0]
    np.testing.assert_array_equal(np.array(euler_of(q)), want)  # NaN == NaN here, bits elsewhere
    assert np.array(euler_of(q)).tobytes() == want.tobytes() or np.isnan(want).any()


def test_wind_pushes_hovering_vehicle_downwind() -> None:
    p = nominal()
    dist = Disturbances(
        np.random.default_rng(0), dryden=DrydenConfig(start_s=0.0, mean_wind_ned_m_s=(8.0, 0.0, 0.0))
    )
    quad = Quadrotor(p, disturbances=dist)
    for k in range(500):
        info = quad.step(k * DT, DT, _hover_u(p))
    assert "disturbance_on" not in info.events
    assert quad.state[0, 0] > 0.05
    assert info.disturbance_accel_ned_m_s2[0, 0] > 0.0


def test_ideal_motors_apply_the_command_at_once_without_reaction_torque() -> None:
    """tau_m = 0 (the seed's model (7)-(9)): the first step already flies the commanded rotor speeds,
    a yaw torque step produces exactly u_psi / J_zz (no rotor-acceleration reaction), and no dt bound."""
    p = dataclasses.replace(nominal(), motor_time_constant_s=0.0, aero_friction=(0.0, 0.0, 0.0))
    quad = Quadrotor(p)
    quad.reset(make_state(1, position_ned_m=(0.0, 0.0, -10.0), params=p))
    u = np.array([[p.mass_kg * p.gravity_m_s2 * 1.2, 0.05, 0.0, 0.05]])
    info = quad.step(0.0, 0.02, u)
    np.testing.assert_allclose(quad.state[0, 13:17], info.rotor_cmd_rad_s[0], rtol=1e-12)
    rates = quad.state[0, RATES]
    assert rates[0] == pytest.approx(0.05 / p.inertia_kg_m2[0] * 0.02, rel=1e-3)
    assert rates[2] == pytest.approx(0.05 / p.inertia_kg_m2[2] * 0.02, rel=1e-3)
    lagged = Quadrotor(dataclasses.replace(p, motor_time_constant_s=0.03))
    lagged.reset(make_state(1, position_ned_m=(0.0, 0.0, -10.0), params=p))
    lagged.step(0.0, 0.02, u)
    assert lagged.state[0, RATES][0] < 0.6 * rates[0]  # the lag really lags


_entry = st.floats(-0.05, 0.05)


@settings(deadline=None, max_examples=200)
@given(st.tuples(*[st.floats(1e-3, 0.1)] * 3), st.tuples(*[_entry] * 3), st.floats(0.0, 0.5))
def test_inverse_3x3_inverts_an_inertia_within_ulps_of_lapack(diag, r, mass) -> None:  # type: ignore[no-untyped-def]
    """An inertia plus a point load's m (|r|^2 I - r r^T): symmetric positive definite."""
    J = np.diag(diag) + mass * (float(np.dot(r, r)) * np.eye(3) - np.outer(r, r))
    inv, ref = quadrotor_mod.inverse_3x3(J), np.linalg.inv(J)
    assert np.allclose(inv, ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())
    assert np.allclose(J @ inv, np.eye(3), rtol=0.0, atol=1e-12)


def test_inverse_3x3_gives_a_diagonal_inertias_reciprocals_exactly_and_refuses_a_singular_one() -> None:
    d = (0.0082, 0.0082, 0.0149)
    assert quadrotor_mod.inverse_3x3(np.diag(d)).tolist() == np.diag([1.0 / v for v in d]).tolist()
    with pytest.raises(ValueError, match="singular"):
        quadrotor_mod.inverse_3x3(np.ones((3, 3)))
    with pytest.raises(ValueError, match="not finite"):
        quadrotor_mod.inverse_3x3(np.diag([1.0, np.nan, 1.0]))


_FLY_LOADED = """
import json
from scenarios.model import load_scenario
from sides.runner import run
o = run(load_scenario("tuning_rig"), "fnhntsmc", record=False)
print(json.dumps({k: [float(v).hex() for v in a[0]] for k, a in sorted(o.metrics.items())}))
"""


@pytest.mark.slow
@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="OpenBLAS core types are x86's")
def test_a_loaded_run_does_not_depend_on_the_blas_kernel() -> None:
    """A 100 g load's inertia was inverted by LAPACK: on an AVX-512 host (OpenBLAS's Cooperlake
    kernel) the pinned metrics of every loaded run differed from an AVX2 host's (Haswell). The same
    run with OpenBLAS's own choice and with the Haswell kernel forced must now give the same bits."""
    out = []
    for core in (None, "Haswell"):
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
        if core:
            env["OPENBLAS_CORETYPE"] = core
        r = subprocess.run(
            [sys.executable, "-c", _FLY_LOADED], env=env, cwd=ROOT, capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr
        out.append(r.stdout.strip().splitlines()[-1])
    assert out[0] == out[1]

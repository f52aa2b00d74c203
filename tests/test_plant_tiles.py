"""The tiled, vectorised plant step: every vehicle's bits are those of its own single run.

The batched step runs the RK4 on tiles of ``TILE`` vehicles, one SIMD lane each, lanes past the
last vehicle repeating it; the mixer is branch-free so that it vectorises too. These tests hold
the properties that layout must not break: a vehicle's trajectory does not depend on its lane,
its tile, the batch size, the padding or the thread count, and the branch-free mixer gives the
bits of the plain priority rules it replaced.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import plant._kernels as K
import plant.quadrotor as quadrotor_mod
from plant import Disturbances, DrydenConfig, FanConfig, Quadrotor, QuadrotorParams, nominal, with_uncertainty
from plant.mixer import inverse_mix
from plant.rig import GimbalRig, RigParams

DT = 1e-3


def _params(n: int) -> list[QuadrotorParams]:
    """A mixed batch: nominal, perturbed, and ideal motors (tau = 0) every fifth vehicle."""
    rng = np.random.default_rng(5)
    out = []
    for i in range(n):
        p = with_uncertainty(nominal()) if i % 3 == 1 else nominal()
        p = dataclasses.replace(p, mass_kg=p.mass_kg * (1.0 + 0.1 * rng.uniform(-1.0, 1.0)))
        if i % 5 == 4:
            p = dataclasses.replace(p, motor_time_constant_s=0.0)
        out.append(p)
    return out


def _commands(params: list[QuadrotorParams], ids: list[int], k: int) -> np.ndarray:
    """Hover plus a wobble of vehicle id ``i``; vehicle 1 gets a NaN command at tick 7 (rotors idle)."""
    u = np.array(
        [
            [q.mass_kg * q.gravity_m_s2 * (1.0 + 0.3 * math.sin(0.1 * k + i)), 0.05, -0.04, 0.02 * (i % 3)]
            for i, q in zip(ids, params, strict=True)
        ]
    )
    if k == 7 and 1 in ids:
        u[ids.index(1), 0] = np.nan
    return u


def _fly(
    params: list[QuadrotorParams], ids: list[int], rngs: list[np.random.Generator], rig: bool = False
) -> list[np.ndarray]:
    """20 ticks of two sub-steps under Dryden and the fan; every tick's state and outputs.

    ``ids`` name the vehicles (their commands and initial rates depend on the id only).
    """
    n = len(params)
    dist = Disturbances(rngs, dryden=DrydenConfig(start_s=0.0), fan=FanConfig(start_s=0.004, speed_m_s=3.0))
    plant = (
        GimbalRig([RigParams(quad=q) for q in params], n, disturbances=dist)
        if rig
        else Quadrotor(params, n, disturbances=dist)
    )
    x0 = plant.state.copy()
    x0[:, 10:13] += (0.15 * np.array(ids) - 2.0)[:, None]  # rates that drive the rig into its stops
    plant.reset(x0)
    rows = []
    for k in range(20):
        info = plant.step_many(2 * k * DT, DT, _commands(params, ids, k), 2)
        rows.append(
            np.concatenate(
                [
                    plant.state.ravel(),
                    info.rotor_cmd_rad_s.ravel(),
                    info.wind_ned_m_s.ravel(),
                    info.disturbance_accel_ned_m_s2.ravel(),
                    info.disturbance_ang_accel_rad_s2.ravel(),
                    info.saturated.astype(float),
                    info.invalid_command.astype(float),
                ]
            )
        )
    return rows


def _vehicle(rows: list[np.ndarray], n: int, i: int) -> np.ndarray:
    """Vehicle i's columns out of the rows of a batch of n."""
    out = []
    for r in rows:
        o = 0
        parts = []
        for width in (17, 4, 3, 3, 3, 1, 1):
            block = r[o : o + n * width].reshape(n, width)
            parts.append(block[i])
            o += n * width
        out.append(np.concatenate(parts))
    return np.array(out)


@pytest.mark.parametrize("rig", [False, True])
@pytest.mark.parametrize("parallel", [False, True])
def test_every_vehicle_of_a_multi_tile_batch_has_the_bits_of_its_single_run(
    rig: bool, parallel: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    if parallel:
        monkeypatch.setattr(quadrotor_mod, "PARALLEL_MIN_N", 2)
    n = 2 * K.TILE + 3  # two full tiles and a padded one
    params = _params(n)
    batch = _fly(params, list(range(n)), list(np.random.default_rng(11).spawn(n)), rig)
    for i in (0, 1, 4, K.TILE - 1, K.TILE, 2 * K.TILE + 2):
        single = _fly([params[i]], [i], [np.random.default_rng(11).spawn(n)[i]], rig)
        np.testing.assert_array_equal(_vehicle(batch, n, i), _vehicle(single, 1, 0), err_msg=f"vehicle {i}")


def test_the_nan_command_idles_only_its_own_vehicle_and_is_flagged() -> None:
    n = K.TILE + 2
    params = _params(n)
    rows = _fly(params, list(range(n)), list(np.random.default_rng(3).spawn(n)))
    tick7 = _vehicle(rows, n, 1)[7]
    assert tick7[-1] == 1.0  # invalid_command
    np.testing.assert_array_equal(tick7[17:21], np.full(4, params[1].rotor_speed_min_rad_s))
    for i in range(n):
        assert np.all(np.isfinite(_vehicle(rows, n, i)))
        if i != 1:
            assert np.all(_vehicle(rows, n, i)[:, -1] == 0.0)


def _reference_inverse_mix(u: np.ndarray, p: QuadrotorParams) -> tuple[np.ndarray, bool, bool]:
    """The mixer's priority rules as plain branches (the scalar code the branch-free one replaced)."""
    row = quadrotor_mod.quad_param_row(p)
    ct, arm, cd = row[K.C_CT], row[K.C_ARM], row[K.C_CD]
    wmin, wmax = row[K.C_WMIN], row[K.C_WMAX]
    uz, ux, uy, uw = (float(v) for v in u)
    if not all(math.isfinite(v) for v in (uz, ux, uy, uw)):
        return np.full(4, wmin), False, True
    lo, hi = wmin * wmin, wmax * wmax
    kl = 1.0 / (4.0 * arm * ct)
    ky = 1.0 / (4.0 * cd)
    c = uz / (4.0 * ct)
    r = [kl * (-ux + uy), kl * (ux - uy), kl * (ux + uy), kl * (-ux - uy)]
    y = [-ky * uw, -ky * uw, ky * uw, ky * uw]
    sat = False
    rmax = max(max(r[0], r[1]), max(r[2], r[3]))
    rmin = min(min(r[0], r[1]), min(r[2], r[3]))
    span = hi - lo
    if rmax - rmin > span:
        s = span / (rmax - rmin)
        r = [v * s for v in r]
        c = 0.5 * (lo + hi) - 0.5 * (rmax + rmin) * s
        sat = True
    elif c + rmin < lo:
        c = lo - rmin
        sat = True
    elif c + rmax > hi:
        c = hi - rmax
        sat = True
    k = 1.0
    for a, yy in zip([c + v for v in r], y, strict=True):
        if yy > 0.0:
            k = min(k, (hi - a) / yy)
        elif yy < 0.0:
            k = min(k, (lo - a) / yy)
    if k < 1.0:
        sat = True
        k = max(k, 0.0)
    w = [min(max(c + r[j] + k * y[j], lo), hi) for j in range(4)]
    return np.sqrt(np.array(w)), sat, False


_control = st.one_of(
    st.floats(-200.0, 200.0, allow_nan=False),
    st.sampled_from([0.0, -0.0, math.inf, -math.inf, math.nan, 1e-300, 1e300]),
)


@settings(max_examples=400, deadline=None)
@given(st.tuples(_control, _control, _control, _control))
def test_branch_free_mixer_gives_the_bits_of_the_priority_rules(u: tuple[float, float, float, float]) -> None:
    p = nominal()
    cmd, flagged = inverse_mix([list(u)], p)
    with np.errstate(over="ignore", invalid="ignore"):  # IEEE inf/NaN, as the kernel's numpy error model
        ref, sat, invalid = _reference_inverse_mix(np.array(u), p)
    np.testing.assert_array_equal(cmd[0], ref)
    assert bool(flagged[0]) == (sat or invalid)

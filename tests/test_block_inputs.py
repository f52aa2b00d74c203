"""The runner's jitted block pass (sides/block_inputs.py) gives the NumPy expressions' bits: the
errors, the IADU inputs and vehicle 0's Euler angles equal the NumPy reference below to the last bit
(zeros' signs included) on any block, NaN and infinities included; the tilt-limit flag agrees away
from the threshold's last ulp."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numba import njit

from controller.angles import wrap_angle
from plant.state import POS, QUAT, STATE_DIM, euler_from_quat
from plant.wrap import mod_two_pi
from sides.block_inputs import BlockInputs

F = np.ndarray


# ---------------------------------------------------------------- the NumPy expressions it replaced
def tracking_errors(pos: F, euler: F, ref: F, sp: F, attitude_only: bool) -> F:
    e = np.empty(pos.shape[:-1] + (6,))
    e[..., :3] = 0.0 if attitude_only else pos - ref
    e[..., 3:] = wrap_angle(euler - sp)
    return e


def iadu_inputs(thrust: F, torque: F, rates_sp: F, sp: F, rates_mode: bool) -> F:
    u = np.empty(thrust.shape + (6,))
    u[..., 0] = sp[..., 1]
    u[..., 1] = sp[..., 0]
    u[..., 2] = thrust
    u[..., 3:] = rates_sp if rates_mode else torque
    return np.nan_to_num(u, nan=0.0)


def tilt_of(sp: F) -> F:
    c = np.cos(sp[..., 0]) * np.cos(sp[..., 1])
    return np.arccos(np.clip(np.nan_to_num(c, nan=1.0), -1.0, 1.0))


def same_bits(a: F, b: F) -> bool:
    """Equal to the last bit (-0.0 is not 0.0); any NaN equals any NaN."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    nan = np.isnan(a) & np.isnan(b)
    return bool(np.all(nan | (a.view(np.uint64) == b.view(np.uint64))))


# ---------------------------------------------------------------- blocks
_any = st.floats(allow_nan=True, allow_infinity=True, width=64)
_angle = st.one_of(
    st.floats(-10.0, 10.0),
    st.sampled_from([0.0, -0.0, np.pi, -np.pi, 2 * np.pi, np.nextafter(np.pi, 4.0), 1e-300]),
    _any,
)


@st.composite
def blocks(draw):  # type: ignore[no-untyped-def]
    b = draw(st.integers(1, 5))
    n = draw(st.integers(1, 4))
    state = draw(hnp.arrays(np.float64, (b, n, STATE_DIM), elements=st.floats(-3.0, 3.0)))
    quat = draw(hnp.arrays(np.float64, (b, n, 4), elements=st.one_of(st.floats(-2.0, 2.0), _any)))
    state[..., QUAT] = quat
    ref = draw(hnp.arrays(np.float64, (b, 3), elements=st.floats(-5.0, 5.0)))
    sp = draw(hnp.arrays(np.float64, (b, n, 3), elements=_angle))
    thrust = draw(hnp.arrays(np.float64, (b, n), elements=_any))
    torque = draw(hnp.arrays(np.float64, (b, n, 3), elements=_any))
    rates = draw(hnp.arrays(np.float64, (b, n, 3), elements=_any))
    active = draw(hnp.arrays(np.bool_, (b, n)))
    return state, ref, sp, thrust, torque, rates, active


@settings(deadline=None, max_examples=300)
@given(blocks(), st.booleans(), st.booleans(), st.floats(0.1, 1.5))
def test_block_pass_gives_the_numpy_expressions_bits(block, attitude_only, rates_mode, max_tilt) -> None:  # type: ignore[no-untyped-def]
    state, ref, sp, thrust, torque, rates, active = block
    b, n = active.shape
    inputs = BlockInputs(8, n)  # buffers larger than the block, as the runner's last block
    with np.errstate(all="ignore"):
        assert inputs.compute(
            state, ref, sp, thrust, torque, rates, active,
            attitude_only=attitude_only, rates_mode=rates_mode, max_tilt_rad=max_tilt,
        ) == b  # fmt: skip
        euler = euler_from_quat(state[..., QUAT])
        e = tracking_errors(state[..., POS], euler, ref[:, None, :], sp, attitude_only)
        u = iadu_inputs(thrust, torque, rates, sp, rates_mode)
        tilt = tilt_of(sp)
    assert same_bits(inputs.e[:b], e)
    assert same_bits(inputs.u[:b], u)
    assert same_bits(inputs.euler0[:b], euler[:, 0])
    threshold = max_tilt - 1e-6
    want = np.sum((tilt >= threshold) & active, axis=0) * (not attitude_only)
    clear = np.all(np.isnan(tilt) | (np.abs(tilt - threshold) > 1e-12) | ~active, axis=0)
    assert np.array_equal(inputs.tilt_count[clear], want[clear])


def test_wrap_matches_numpy_at_the_edges_of_its_fast_path() -> None:
    """The pass skips ``fmod`` for angles in (-pi, pi]: the ends, zeros and just outside."""
    edges = [0.0, -0.0, np.pi, -np.pi, np.nextafter(np.pi, 0.0), np.nextafter(-np.pi, 0.0),
             np.nextafter(np.pi, 4.0), np.nextafter(-np.pi, -4.0), 3 * np.pi, -3 * np.pi, 1e-20, -1e-20,
             7.0, -7.0, 1e300, np.inf, -np.inf, np.nan]  # fmt: skip
    k = len(edges)
    state = np.zeros((k, 1, STATE_DIM))
    state[:, 0, 6] = 1.0  # level: every Euler angle 0, so e's attitude part is wrap(-sp)
    sp = np.zeros((k, 1, 3))
    sp[:, 0, 0] = edges
    inputs = BlockInputs(k, 1)
    z = np.zeros((k, 1))
    z3 = np.zeros((k, 1, 3))
    with np.errstate(all="ignore"):
        inputs.compute(
            state, np.zeros((k, 3)), sp, z, z3, z3, np.ones((k, 1), dtype=bool),
            attitude_only=False, rates_mode=False, max_tilt_rad=0.5,
        )  # fmt: skip
        want = wrap_angle(0.0 - sp[:, 0, 0])
    assert same_bits(inputs.e[:k, 0, 3], want)


def test_tilt_count_counts_active_ticks_on_the_limit_only() -> None:
    limit = np.radians(45.0)
    sp = np.zeros((4, 2, 3))
    sp[:, 0, 0] = limit  # vehicle 0 sits on the limit (roll alone) at every tick
    sp[:, 1, :2] = 0.57  # vehicle 1 tilts 0.782 rad < 0.785, though sqrt(phi^2 + theta^2) = 0.806 is not
    active = np.ones((4, 2), dtype=bool)
    active[3, 0] = False  # vehicle 0's last tick is after its end
    state = np.zeros((4, 2, STATE_DIM))
    state[..., 6] = 1.0
    inputs = BlockInputs(4, 2)
    z, z3 = np.zeros((4, 2)), np.zeros((4, 2, 3))
    inputs.compute(state, np.zeros((4, 3)), sp, z, z3, z3, active,
                   attitude_only=False, rates_mode=False, max_tilt_rad=limit)  # fmt: skip
    assert inputs.tilt_count.tolist() == [3.0, 0.0]
    inputs.compute(state, np.zeros((4, 3)), sp, z, z3, z3, active,
                   attitude_only=True, rates_mode=False, max_tilt_rad=limit)  # fmt: skip
    assert inputs.tilt_count.tolist() == [0.0, 0.0]


_mod_two_pi = njit(cache=False)(lambda x: mod_two_pi(x))


@settings(deadline=None, max_examples=500)
@given(st.one_of(_any, st.sampled_from([0.0, -0.0, 2 * np.pi, np.nextafter(2 * np.pi, 0.0), -1e-300])))
def test_mod_two_pi_is_pythons_floor_remainder_bit_for_bit(x: float) -> None:
    """The sensors' and the block pass's wrap: ``fmod`` skipped on [0, 2 pi)."""
    with np.errstate(all="ignore"):
        assert same_bits(np.float64(_mod_two_pi(x)), np.remainder(np.float64(x), 2 * np.pi))
        if np.isfinite(x):
            assert same_bits(np.float64(_mod_two_pi(x)), np.float64(x % (2 * np.pi)))

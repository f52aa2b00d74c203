"""The controller node's records of a tick: a reference table's row is the reference the law tracks,
and the observer record keeps every value the law produced, infinities made NaN."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bus import ObserverMsg, decode, encode
from controller.interface import Command
from nodes.convert import ReferenceTable, observer_msg
from scenarios.model import load_scenario
from sides.sim import LawControllerSide


def test_a_ticks_reference_record_is_the_reference_the_law_tracks() -> None:
    side = LawControllerSide(load_scenario("seed_4_2_trajectory", ["duration_s=3"]), "pid")
    table = ReferenceTable(side.ref)
    for k in (0, 1, 777, side.t_ticks.shape[0] - 1):
        msg = table.msg(5, k, 123, 456)
        r = side.reference_at(k)
        assert (msg.seq, msg.tick, msg.t_sim_us, msg.t_mono_ns) == (5, k, 123, 456)
        for field in ("position_ned_m", "velocity_ned_m_s", "acceleration_ned_m_s2", "euler_rad"):
            assert getattr(msg, field) == tuple(getattr(r, field)[0].tolist()), (k, field)
        assert msg.euler_rate_rad_s == tuple(r.euler_rate_rad_s[0].tolist())
        assert msg.euler_accel_rad_s2 == tuple(r.euler_accel_rad_s2[0].tolist())
        assert decode(encode(msg)) == msg


_value = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64), st.just(math.nan))


@settings(max_examples=200, deadline=None)
@given(st.lists(_value, min_size=18, max_size=18))
def test_the_observer_record_keeps_every_value_and_makes_infinities_nan(values: list[float]) -> None:
    a = np.array(values, dtype=np.float64).reshape(6, 1, 3)
    cmd = Command(
        thrust_n=np.array([10.0]),
        torque_nm=np.zeros((1, 3)),
        rates_sp_rad_s=np.full((1, 3), np.nan),
        thrust_normalized=np.array([np.nan]),
        euler_sp_rad=a[5],
        sliding_attitude=a[0],
        sliding_position=a[1],
        disturbance_est_attitude=a[2],
        disturbance_est_position=a[3],
        velocity_est_ned_m_s=a[4],
    )
    msg = observer_msg(3, 7, 0.014, cmd)
    got = [
        *msg.sliding_attitude_rad_s,
        *msg.sliding_position_m_s,
        *msg.disturbance_est_attitude_rad_s2,
        *msg.disturbance_est_position_m_s2,
        *msg.velocity_est_ned_m_s,
        *msg.euler_sp_rad,
    ]
    for want, x in zip(values, got, strict=True):
        assert math.isnan(x) if not math.isfinite(want) else x == want, (want, x)
        assert type(x) is float
    assert (msg.seq, msg.tick, msg.t_sim_us) == (3, 7, 14_000)
    assert isinstance(decode(encode(msg)), ObserverMsg)  # the codec takes every such record

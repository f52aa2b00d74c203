"""Receiver-side checks: command ranges, tick monotonicity, reject counting with burst logging."""

from __future__ import annotations

import logging
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bus import (
    ChecksumError,
    CommandLimits,
    CommandRangeError,
    EventMsg,
    LatencyWindow,
    NonFiniteError,
    OutOfWindowError,
    RateCommandMsg,
    RejectCounter,
    SequenceWindow,
    StaleCommandError,
    StateMsg,
    StateWindow,
    TorqueCommandMsg,
    admit,
    admit_command,
    encode,
    validate_command,
)

LIMITS = CommandLimits(max_thrust_n=40.0, max_torque_nm=(1.0, 1.0, 0.5), max_rate_rad_s=6.0)


def torque(**kw: Any) -> TorqueCommandMsg:
    base: dict[str, Any] = dict(
        seq=1,
        t_sim_us=0,
        t_mono_ns=0,
        tick=1,
        state_seq=0,
        state_t_mono_ns=0,
        armed=True,
        thrust_n=17.7,
        torque_nm=(0.1, 0.0, 0.0),
    )
    base.update(kw)
    return TorqueCommandMsg(**base)


def rate(**kw: Any) -> RateCommandMsg:
    base: dict[str, Any] = dict(
        seq=1,
        t_sim_us=0,
        t_mono_ns=0,
        tick=1,
        state_seq=0,
        state_t_mono_ns=0,
        armed=True,
        rates_sp_rad_s=(0.0, 0.0, 0.0),
    )
    base.update(thrust_normalized=0.5)
    base.update(kw)
    return RateCommandMsg(**base)


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_commands_within_limits_pass() -> None:
    validate_command(torque(), LIMITS)
    validate_command(torque(thrust_n=0.0, torque_nm=(-1.0, 1.0, -0.5)), LIMITS)
    validate_command(rate(rates_sp_rad_s=(6.0, -6.0, 0.0), thrust_normalized=1.0), LIMITS)


@pytest.mark.parametrize(
    "cmd",
    [
        torque(thrust_n=-0.001),
        torque(thrust_n=40.001),
        torque(torque_nm=(0.0, 0.0, 0.51)),
        torque(torque_nm=(-1.5, 0.0, 0.0)),
        torque(thrust_n=math.nan),
        torque(torque_nm=(math.inf, 0.0, 0.0)),
        rate(thrust_normalized=1.01),
        rate(thrust_normalized=-0.1),
        rate(rates_sp_rad_s=(0.0, 6.5, 0.0)),
    ],
)
def test_out_of_range_commands_are_refused(cmd: TorqueCommandMsg | RateCommandMsg) -> None:
    with pytest.raises(CommandRangeError):
        validate_command(cmd, LIMITS)


def test_disarmed_commands_are_range_checked_too() -> None:
    with pytest.raises(CommandRangeError):
        validate_command(torque(armed=False, thrust_n=-5.0), LIMITS)


def test_validate_command_rejects_non_command_messages_with_type_error() -> None:
    with pytest.raises(TypeError):
        validate_command(EventMsg(seq=0, t_sim_us=0, t_mono_ns=0, kind="arm", message=""), LIMITS)  # type: ignore[arg-type]


def test_limits_must_be_positive_and_finite() -> None:
    for bad in (
        dict(max_thrust_n=0.0, max_torque_nm=1.0),
        dict(max_thrust_n=math.nan, max_torque_nm=1.0),
        dict(max_thrust_n=10.0, max_torque_nm=(1.0, -1.0, 1.0)),
        dict(max_thrust_n=10.0, max_torque_nm=(1.0, 1.0)),
        dict(max_thrust_n=10.0, max_torque_nm=1.0, max_rate_rad_s=math.inf),
    ):
        with pytest.raises(ValueError):
            CommandLimits(**bad)


def test_scalar_torque_limit_applies_to_every_axis() -> None:
    limits = CommandLimits(max_thrust_n=40.0, max_torque_nm=0.2)
    assert limits.max_torque_nm == (0.2, 0.2, 0.2)
    with pytest.raises(CommandRangeError):
        validate_command(torque(torque_nm=(0.0, 0.0, 0.25)), limits)


def test_state_window_admits_only_answers_to_recent_published_states_newer_than_the_last() -> None:
    w = StateWindow(size=8)
    for k in range(10):
        w.published(k, 1000 + k)
    w.admit(5, 1005)
    w.admit(7, 1007)  # gaps are fine (lost commands)
    for stale in (7, 6, 5):
        with pytest.raises(StaleCommandError):
            w.admit(stale, 1000 + stale)
    with pytest.raises(OutOfWindowError):
        w.admit(1, 1001)  # fell out of the 8-state window
    with pytest.raises(OutOfWindowError):
        w.admit(9, 9999)  # right seq, wrong stamp: answers no state this plant sent
    with pytest.raises(OutOfWindowError):
        w.admit(10, 1010)  # a state not published yet
    assert w.last_state_seq == 7
    w.reset()  # re-arm: a restarted controller is welcome again
    w.admit(3, 1003)
    assert w.last_state_seq == 3


def test_one_forged_command_cannot_lock_the_real_stream_out() -> None:
    # issue #14 item 2: on old main a single command with tick 2**63 made every real one "stale"
    rejects, w = RejectCounter("plant"), StateWindow()
    forged = encode(torque(tick=2**63, state_seq=2**63, state_t_mono_ns=1))
    for k in range(50):
        w.published(k, 10_000 + k)
        if k == 3:
            assert admit_command(forged, LIMITS, w, rejects) is None
        real = encode(torque(seq=k, tick=k, state_seq=k, state_t_mono_ns=10_000 + k))
        assert admit_command(real, LIMITS, w, rejects) is not None, k
    assert rejects.counts == {"out_of_window": 1}


def test_sequence_window_refuses_jumps_without_moving_and_resyncs_on_a_consistent_run() -> None:
    w = SequenceWindow(ahead=10, resync=3)
    assert [w.admit(s) for s in (0, 1, 4)] == [0, 0, 2]  # 2 lost states counted
    with pytest.raises(OutOfWindowError):
        w.admit(2**63)  # one forged state far ahead: refused, the window stays
    assert w.admit(5) == 0 and w.last == 5
    w.admit(14)  # a forged state inside the window is taken ...
    for s in (6, 7):  # ... the real stream is refused for two states ...
        with pytest.raises(StaleCommandError):
            w.admit(s)
    assert w.admit(8) == 0 and w.last == 8  # ... and followed again from the third
    assert w.is_repeat(8) and not w.is_repeat(9)


def test_admit_command_drops_replayed_and_out_of_range_commands_and_counts_them() -> None:
    rejects = RejectCounter("plant")
    w = StateWindow()
    for k in range(13):
        w.published(k, k)
    good = encode(torque(tick=10, state_seq=10, state_t_mono_ns=10))
    assert admit_command(good, LIMITS, w, rejects) is not None
    assert admit_command(good, LIMITS, w, rejects) is None  # replay
    bad = encode(torque(tick=11, state_seq=11, state_t_mono_ns=11, thrust_n=99.0))
    assert admit_command(bad, LIMITS, w, rejects) is None
    assert w.last_state_seq == 10  # refused commands never advance the window
    assert admit_command(b"garbage", LIMITS, w, rejects) is None
    state = StateMsg(
        seq=0,
        t_sim_us=0,
        t_mono_ns=0,
        position_ned_m=(0.0, 0.0, 0.0),
        velocity_ned_m_s=(0.0, 0.0, 0.0),
        euler_rad=(0.0, 0.0, 0.0),
        body_rates_rad_s=(0.0, 0.0, 0.0),
        fresh_xy=True,
        fresh_z=True,
    )
    assert admit_command(encode(state), LIMITS, w, rejects) is None
    assert (
        admit_command(encode(torque(tick=12, state_seq=12, state_t_mono_ns=12)), LIMITS, w, rejects)
        is not None
    )
    assert rejects.counts == {"stale": 1, "range": 1, "size": 1, "wrong_message": 1}
    assert rejects.total == 4


def test_admit_returns_typed_message_or_none() -> None:
    rejects = RejectCounter("controller")
    assert isinstance(admit(encode(torque()), TorqueCommandMsg, rejects), TorqueCommandMsg)
    assert admit(encode(torque()), RateCommandMsg, rejects) is None
    assert rejects.counts == {"wrong_message": 1}


def test_reject_counter_logs_once_per_burst_and_reports_suppressed(caplog: pytest.LogCaptureFixture) -> None:
    clock = FakeClock()
    rc = RejectCounter("plant", burst_gap_s=1.0, relog_s=10.0, clock=clock)
    caplog.set_level(logging.WARNING, logger="bus.rejects")
    logged = []
    for _ in range(50):  # a 1 kHz burst of 50 ms
        logged.append(rc.reject(ChecksumError("CRC-32 mismatch")))
        clock.t += 0.001
    assert logged[0] and not any(logged[1:])
    assert len(caplog.records) == 1
    clock.t += 5.0  # quiet for 5 s: the next one starts a new burst
    assert rc.reject(ChecksumError("CRC-32 mismatch"))
    assert "49 more suppressed" in caplog.records[-1].getMessage()
    assert rc.counts == {"checksum": 51}


def test_reject_counter_reminds_during_an_endless_burst() -> None:
    clock = FakeClock()
    rc = RejectCounter("plant", burst_gap_s=1.0, relog_s=10.0, clock=clock)
    n_logged = 0
    for _ in range(2500):  # 25 s of garbage at 100 Hz
        n_logged += rc.reject(NonFiniteError("nan"))
        clock.t += 0.01
    assert n_logged == 3  # t = 0, 10, 20 s


def test_reject_counter_counts_reasons_separately() -> None:
    rc = RejectCounter("plant", clock=FakeClock())
    assert rc.reject(ChecksumError("x"))
    assert rc.reject(NonFiniteError("y"))  # another reason: its own burst, logged
    assert rc.reject("link_lost", "no state for 0.2 s")
    assert rc.summary() == "checksum=1 link_lost=1 non_finite=1"


def test_latency_window_reports_percentiles_of_the_last_samples_only() -> None:
    w = LatencyWindow(100)
    assert math.isnan(w.stats().p50_us) and w.stats().count == 0
    for x in range(1, 201):  # the window keeps 101..200
        w.add(float(x))
    st = w.stats()
    assert st.count == 100 and st.max_us == 200.0
    assert st.p50_us == pytest.approx(150.5) and st.p99_us == pytest.approx(199.01)
    for bad in (math.nan, math.inf, -5.0):
        w.add(bad)
    assert w.stats() == st
    w.add_ns(1_000_000, 1_250_000)
    assert w.stats().max_us == 250.0 and w.stats().count == 100  # 101 rolled out, 250 us in


def _obs(tick: int) -> Any:
    from bus import ObserverMsg

    v = (0.0, 0.1, 0.2)
    return ObserverMsg(
        seq=0, t_sim_us=0, t_mono_ns=0, tick=tick, sliding_attitude_rad_s=v, sliding_position_m_s=v,
        disturbance_est_attitude_rad_s2=v, disturbance_est_position_m_s2=v, velocity_est_ned_m_s=v,
        euler_sp_rad=v,
    )  # fmt: skip


def _ref(tick: int) -> Any:
    from bus import ReferenceMsg

    z = (0.0, 0.0, 0.0)
    return ReferenceMsg(
        seq=0, t_sim_us=0, t_mono_ns=0, tick=tick, position_ned_m=z, velocity_ned_m_s=z,
        acceleration_ned_m_s2=z, euler_rad=z, euler_rate_rad_s=z, euler_accel_rad_s2=z,
    )  # fmt: skip


def test_an_answer_is_flown_whole_or_not_at_all() -> None:
    from bus import admit_answer

    rejects = RejectCounter("plant")
    w = StateWindow()
    for k in range(20):
        w.published(k, k)

    def cmd(k: int) -> bytes:
        return encode(torque(tick=k, state_seq=k, state_t_mono_ns=k))

    ok = admit_answer(cmd(3) + encode(_obs(3)) + encode(_ref(3)), LIMITS, w, rejects)
    assert ok is not None and ok.command.tick == 3 and ok.observer == _obs(3)
    bare = admit_answer(cmd(4), LIMITS, w, rejects)  # a command alone is an answer too
    assert bare is not None and bare.observer is None
    refused = [
        cmd(5) + encode(_obs(6)),  # the observer record of another tick
        cmd(5) + encode(_obs(5)) + encode(_obs(5)),  # twice
        cmd(5) + encode(_ref(5)) + encode(_obs(5)) + encode(_ref(5)),  # four frames
        cmd(5) + cmd(5),  # a second command
        cmd(5) + b"\x00" * 7,  # trailing bytes
        cmd(5) + encode(_obs(5))[:-1],  # a truncated observer record
        encode(_obs(5)) + cmd(5),  # telemetry first
        cmd(5)[:10] + bytes([cmd(5)[10] ^ 1]) + cmd(5)[11:] + encode(_obs(5)),  # a corrupt command
    ]
    for data in refused:
        assert admit_answer(data, LIMITS, w, rejects) is None, data.hex()
        assert w.last_state_seq == 4  # nothing of a refused answer moves the window
    assert rejects.total == len(refused)
    assert admit_answer(cmd(5) + encode(_obs(5)), LIMITS, w, rejects) is not None


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 3), cut=st.integers(1, 400))
def test_frames_split_back_exactly_and_any_truncation_is_a_size_error(n: int, cut: int) -> None:
    from bus.codec import split_frames
    from bus.errors import SizeError

    frames = [encode(torque(tick=1, state_seq=1, state_t_mono_ns=1)), encode(_obs(1)), encode(_ref(1))][:n]
    data = b"".join(frames)
    assert split_frames(data, 3) == frames
    if cut < len(data):
        short = data[: len(data) - cut]
        try:
            got = split_frames(short, 3)
        except SizeError:
            return
        assert got == frames[: len(got)] and sum(map(len, got)) == len(short)  # cut on a boundary

"""Property: no payload, however built, puts a non-finite or out-of-range number on the actuators
or stops the real command stream (issue #14: "generates bus payloads ... extreme ticks").

Three kinds of payload reach ``admit_command`` between the real commands of a running plant:
valid layouts with random fields (any u64 tick, sequence or stamp, any float, including values
the encoder would refuse, packed by hand and sealed with a correct CRC), byte mutations of a
real command (resealed, so the CRC does not hide the rest of the checks), and raw bytes."""

from __future__ import annotations

import math
import struct
import zlib

from hypothesis import event, given, settings
from hypothesis import strategies as st

from bus import (
    CommandLimits,
    RateCommandMsg,
    RejectCounter,
    StateWindow,
    TorqueCommandMsg,
    admit_command,
    encode,
)
from bus.codec import HEADER_SIZE, TRAILER_SIZE

STAMP0 = 10**15  # [ns] the plant's stamp of state k is STAMP0 + k
LIMITS = CommandLimits(max_thrust_n=40.0, max_torque_nm=(1.0, 1.0, 0.5), max_rate_rad_s=6.0)
U64 = st.integers(0, 2**64 - 1)
ANY_FLOAT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e300, -1e300, 40.0, 40.000001, -0.0, 6.0, 6.0000001, 0.5, 1.0, 1.0000001]),
)


def _seal(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def _real(k: int, stamp: int) -> TorqueCommandMsg:
    return TorqueCommandMsg(
        seq=k, t_sim_us=2000 * k, t_mono_ns=stamp + 1, tick=k, state_seq=k, state_t_mono_ns=stamp,
        armed=True, thrust_n=17.7, torque_nm=(0.01, 0.0, 0.0),
    )  # fmt: skip


@st.composite
def hand_packed(draw: st.DrawFn) -> bytes:
    """A command layout with any field values, packed without the encoder's checks."""
    rates = draw(st.booleans())
    mtype, version = (RateCommandMsg.MSG_TYPE, RateCommandMsg.VERSION) if rates else (
        TorqueCommandMsg.MSG_TYPE, TorqueCommandMsg.VERSION)  # fmt: skip
    armed = draw(st.sampled_from([0, 1, 2, 255]))
    floats = [draw(ANY_FLOAT) for _ in range(4)]
    # often a genuine (seq, stamp) pair of a published state, so the range checks get exercised
    state_seq = draw(st.one_of(U64, st.integers(0, 25)))
    stamp = draw(st.one_of(U64, st.just(STAMP0 + state_seq))) if state_seq <= 25 else draw(U64)
    body = struct.pack("<QQQB4d", draw(U64), state_seq, stamp, armed, *floats)
    header = struct.pack(
        "<2sBBBBHQqQ", b"MB", mtype, version, 0, 0, len(body), draw(U64),
        draw(st.integers(-(2**63), 2**63 - 1)), draw(U64),
    )  # fmt: skip
    return _seal(header + body)


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    """A real command with some bytes overwritten, resealed."""
    k = draw(st.integers(0, 25))
    b = bytearray(encode(_real(k, STAMP0 + k)))
    for _ in range(draw(st.integers(1, 6))):
        b[draw(st.integers(0, len(b) - TRAILER_SIZE - 1))] = draw(st.integers(0, 255))
    return _seal(bytes(b[:-TRAILER_SIZE]))


payloads = st.one_of(hand_packed(), mutated(), st.binary(max_size=2 * HEADER_SIZE + 64))


def _assert_safe(msg: TorqueCommandMsg | RateCommandMsg) -> None:
    if isinstance(msg, TorqueCommandMsg):
        assert math.isfinite(msg.thrust_n) and 0.0 <= msg.thrust_n <= LIMITS.max_thrust_n
        assert all(
            math.isfinite(v) and abs(v) <= b for v, b in zip(msg.torque_nm, (1.0, 1.0, 0.5), strict=True)
        )
    else:
        assert math.isfinite(msg.thrust_normalized) and 0.0 <= msg.thrust_normalized <= 1.0
        assert all(math.isfinite(v) and abs(v) <= 6.0 for v in msg.rates_sp_rad_s)
    assert msg.armed in (True, False)


@settings(max_examples=300, deadline=None)
@given(st.lists(payloads, min_size=1, max_size=20))
def test_no_payload_reaches_the_actuators_unsafe_or_stops_the_real_stream(junk: list[bytes]) -> None:
    window, rejects = StateWindow(), RejectCounter("plant")
    k = 0
    admitted = 0
    for i, data in enumerate(junk):
        window.published(k, STAMP0 + k)
        if i % 2 == 0:  # the real controller answers every other state, between the junk
            real = admit_command(encode(_real(k, STAMP0 + k)), LIMITS, window, rejects)
            assert real is not None, (i, window.last_state_seq)
        msg = admit_command(data, LIMITS, window, rejects)
        if msg is not None:  # only a well-formed answer to a state this plant published
            _assert_safe(msg)
            assert window.stamp_of(msg.state_seq) == msg.state_t_mono_ns
            admitted += 1
        k += 1
    event(f"junk admitted: {min(admitted, 3)}{'+' if admitted > 3 else ''}")
    # afterwards the real stream flows: the next state's answer is taken
    window.published(k, STAMP0 + k)
    assert admit_command(encode(_real(k, STAMP0 + k)), LIMITS, window, rejects) is not None

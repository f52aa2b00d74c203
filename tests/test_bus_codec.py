"""The bus codec: every message round-trips; anything malformed is refused with a narrow error."""

from __future__ import annotations

import dataclasses
import math
import random
import struct
import zlib
from typing import Any

import numpy as np
import pytest

from bus import (
    HEADER_SIZE,
    MESSAGE_TYPES,
    TRAILER_SIZE,
    ChecksumError,
    ControlReplyMsg,
    ControlRequestMsg,
    ControlVerb,
    DecodeError,
    EncodeError,
    EventMsg,
    FieldError,
    HealthMsg,
    MagicError,
    Message,
    NodeState,
    NonFiniteError,
    ObserverMsg,
    OutcomeMsg,
    RateCommandMsg,
    ReferenceMsg,
    SizeError,
    StateMsg,
    TorqueCommandMsg,
    TruthState,
    UnknownTypeError,
    VersionError,
    WrongMessageError,
    decode,
    decode_as,
    encode,
    encoded_size,
)

NAN3 = (math.nan, math.nan, math.nan)
STAMP: dict[str, Any] = {"seq": 42, "t_sim_us": -1_234_567, "t_mono_ns": 2**63 + 5}


def truth() -> TruthState:
    return TruthState(
        position_ned_m=(1.0, -2.0, -3.0),
        velocity_ned_m_s=(0.1, 0.2, -0.3),
        euler_rad=(0.01, -0.02, 1.5),
        body_rates_rad_s=(0.3, -0.2, 0.1),
        rotor_speed_rad_s=(500.0, 510.0, 505.0, 495.0),
        rotor_saturated=True,
        wind_ned_m_s=(2.0, 0.0, 0.0),
        disturbance_position_m_s2=(0.5, 0.0, -0.1),
        disturbance_attitude_rad_s2=(0.0, 0.2, 0.0),
    )


def state(**kw: Any) -> StateMsg:
    base: dict[str, Any] = dict(
        STAMP,
        position_ned_m=(1.0, 2.0, -8.0),
        velocity_ned_m_s=NAN3,
        euler_rad=(0.1, -0.2, 3.0),
        body_rates_rad_s=(0.0, 0.5, -0.5),
        fresh_xy=True,
        fresh_z=True,
    )
    base.update(kw)
    return StateMsg(**base)


def torque(**kw: Any) -> TorqueCommandMsg:
    base: dict[str, Any] = dict(
        STAMP,
        tick=7,
        state_seq=41,
        state_t_mono_ns=5,
        armed=True,
        thrust_n=17.658,
        torque_nm=(0.01, -0.02, 0.003),
    )
    base.update(kw)
    return TorqueCommandMsg(**base)


def rate(**kw: Any) -> RateCommandMsg:
    base: dict[str, Any] = dict(
        STAMP,
        tick=8,
        state_seq=41,
        state_t_mono_ns=5,
        armed=True,
        rates_sp_rad_s=(0.1, -0.1, 0.0),
        thrust_normalized=0.5,
    )
    base.update(kw)
    return RateCommandMsg(**base)


def one_of_each() -> list[Message]:
    return [
        state(),
        state(truth=truth()),
        state(position_ned_m=NAN3, fresh_xy=False, fresh_z=False, velocity_ned_m_s=(1.0, 0.0, 0.0)),
        torque(),
        torque(armed=False, thrust_n=0.0, torque_nm=(0.0, 0.0, 0.0)),
        rate(),
        ReferenceMsg(
            **STAMP,
            tick=9,
            position_ned_m=(0.0, 0.0, -8.0),
            velocity_ned_m_s=(0.0, 0.0, 0.0),
            acceleration_ned_m_s2=(0.0, 0.0, 0.0),
            euler_rad=(0.0, 0.0, 0.5),
            euler_rate_rad_s=(0.0, 0.0, 0.0),
            euler_accel_rad_s2=(0.0, 0.0, 0.0),
        ),
        ObserverMsg(
            **STAMP,
            tick=9,
            sliding_attitude_rad_s=(0.1, math.nan, 0.0),
            sliding_position_m_s=NAN3,
            disturbance_est_attitude_rad_s2=(0.0, 1.0, 2.0),
            disturbance_est_position_m_s2=(0.0, 0.0, 9.0),
            velocity_est_ned_m_s=(1.0, 1.0, 1.0),
            euler_sp_rad=(0.0, 0.1, 0.2),
        ),
        EventMsg(**STAMP, kind="disturbance_on", message="wind gust 5 m/s — north"),
        EventMsg(**STAMP, kind="exit", message="", exit_reason="completed"),
        HealthMsg(
            **STAMP,
            node="plant",
            state=NodeState.RUNNING,
            latency_p50_us=55.0,
            latency_p99_us=120.5,
            latency_max_us=math.nan,
            ticks=10_000,
            missed_deadlines=3,
            dropped=1,
            rejected=2,
        ),
        ControlRequestMsg(**STAMP, verb=ControlVerb.KILL, requester="operator"),
        ControlReplyMsg(
            **STAMP,
            verb=ControlVerb.ARM,
            accepted=False,
            node="plant",
            state=NodeState.IDLE,
            message="no state",
        ),
        OutcomeMsg(**STAMP, node="plant", kind="outcome", record_json='{"exit_reasons": ["completed"]}'),
    ]


def same(a: object, b: object) -> bool:
    """Equality where NaN equals NaN (dataclasses compare NaN fields as unequal)."""
    if dataclasses.is_dataclass(a) and dataclasses.is_dataclass(b):
        return type(a) is type(b) and all(
            same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b and type(a) is type(b)


def reseal(data: bytes | bytearray) -> bytes:
    """Recompute the CRC-32 trailer: a frame a buggy or hostile *sender* could produce."""
    body = bytes(data[:-TRAILER_SIZE])
    return body + struct.pack("<I", zlib.crc32(body))


@pytest.mark.parametrize("msg", one_of_each(), ids=lambda m: type(m).__name__)
def test_every_message_round_trips_exactly(msg: Message) -> None:
    data = encode(msg)
    back = decode(data)
    assert same(back, msg)
    assert decode_as(data, type(msg)) is not None
    assert encode(back) == data


def test_every_message_type_is_exercised_by_the_round_trip() -> None:
    assert {type(m) for m in one_of_each()} == set(MESSAGE_TYPES)


def test_state_message_sizes_match_the_documented_layout() -> None:
    assert len(encode(state())) == encoded_size(StateMsg) == HEADER_SIZE + 12 * 8 + 2 + TRAILER_SIZE
    assert len(encode(state(truth=truth()))) == encoded_size(StateMsg, with_truth=True)
    assert len(encode(torque())) == HEADER_SIZE + 8 + 8 + 8 + 1 + 8 + 24 + TRAILER_SIZE


def test_header_carries_type_version_and_stamps_little_endian() -> None:
    data = encode(torque())
    magic, mtype, version, flags, reserved, body_len, seq, t_sim, t_mono = struct.unpack_from(
        "<2sBBBBHQqQ", data
    )
    header = (magic, mtype, version, flags, reserved)
    assert header == (b"MB", TorqueCommandMsg.MSG_TYPE, TorqueCommandMsg.VERSION, 0, 0)
    assert body_len == len(data) - HEADER_SIZE - TRAILER_SIZE
    assert (seq, t_sim, t_mono) == (STAMP["seq"], STAMP["t_sim_us"], STAMP["t_mono_ns"])


def test_numpy_vectors_and_scalars_encode_like_tuples() -> None:
    arr = torque(torque_nm=np.array([0.01, -0.02, 0.003]), thrust_n=np.float64(17.658), tick=np.int64(7))
    assert encode(arr) == encode(torque())


def test_decode_as_refuses_another_message_type() -> None:
    with pytest.raises(WrongMessageError):
        decode_as(encode(state()), TorqueCommandMsg)


# --------------------------------------------------------------------------- encode refusals
@pytest.mark.parametrize(
    "bad",
    [
        lambda: torque(thrust_n=math.nan),
        lambda: torque(torque_nm=(0.0, math.inf, 0.0)),
        lambda: torque(torque_nm=(0.0, 0.0)),
        lambda: torque(tick=-1),
        lambda: torque(armed=1),
        lambda: rate(thrust_normalized=-math.inf),
        lambda: state(euler_rad=(0.0, math.nan, 0.0)),
        lambda: state(position_ned_m=(0.0, math.nan, 0.0)),
        lambda: state(position_ned_m=NAN3, fresh_z=True),
        lambda: state(truth=dataclasses.replace(truth(), wind_ned_m_s=NAN3)),
        lambda: EventMsg(**STAMP, kind="Exit!", message=""),
        lambda: EventMsg(**STAMP, kind="exit", message=""),
        lambda: EventMsg(**STAMP, kind="arm", message="x" * 1025),
        lambda: HealthMsg(
            **STAMP,
            node="a/b",
            state=NodeState.IDLE,
            latency_p50_us=0.0,
            latency_p99_us=0.0,
            latency_max_us=0.0,
            ticks=0,
            missed_deadlines=0,
            dropped=0,
            rejected=0,
        ),
        lambda: ControlRequestMsg(**STAMP, verb=99, requester="op"),  # type: ignore[arg-type]
        lambda: dataclasses.replace(torque(), seq=2**64),
        lambda: OutcomeMsg(**STAMP, node="plant", kind="verdict", record_json="{}"),
        lambda: OutcomeMsg(**STAMP, node="plant", kind="outcome", record_json="{not json"),
        lambda: OutcomeMsg(**STAMP, node="plant", kind="outcome", record_json="[1, 2]"),
        lambda: OutcomeMsg(**STAMP, node="plant", kind="outcome", record_json="{}" + " " * 60_000),
    ],
)
def test_encode_refuses_values_outside_their_documented_domain(bad: Any) -> None:
    with pytest.raises(EncodeError):
        encode(bad())


# --------------------------------------------------------------------------- decode refusals
def test_truncated_messages_are_size_errors() -> None:
    for msg in one_of_each():
        data = encode(msg)
        for cut in range(len(data)):
            with pytest.raises(SizeError):
                decode(data[:cut])


def test_extra_trailing_bytes_are_size_errors() -> None:
    with pytest.raises(SizeError):
        decode(encode(state()) + b"\x00")


@pytest.mark.parametrize("msg", one_of_each(), ids=lambda m: type(m).__name__)
def test_every_single_bit_flip_is_refused(msg: Message) -> None:
    data = encode(msg)
    for byte in range(len(data)):
        for bit in range(8):
            flipped = bytearray(data)
            flipped[byte] ^= 1 << bit
            with pytest.raises(DecodeError) as info:
                decode(bytes(flipped))
            err = info.value
            if byte < 2:
                assert isinstance(err, MagicError)
            elif byte == 2:
                # a type that names a known message of another VERSION is refused as a
                # version mismatch (the version is checked before size and CRC)
                other = {c.MSG_TYPE: c for c in MESSAGE_TYPES}.get(flipped[2])
                if other is not None and other.VERSION != type(msg).VERSION:
                    assert isinstance(err, VersionError)
                else:
                    assert isinstance(err, UnknownTypeError | ChecksumError | SizeError)
            elif byte == 3:
                assert isinstance(err, VersionError)
            elif byte in (6, 7):
                assert isinstance(err, SizeError)
            else:
                assert isinstance(err, ChecksumError)


def test_wrong_version_is_a_version_error_even_with_a_valid_crc() -> None:
    data = bytearray(encode(torque()))
    data[3] = TorqueCommandMsg.VERSION + 1
    with pytest.raises(VersionError):
        decode(reseal(data))


def test_unknown_type_and_foreign_magic_are_refused() -> None:
    data = bytearray(encode(torque()))
    data[2] = 200
    with pytest.raises(UnknownTypeError):
        decode(reseal(data))
    with pytest.raises(MagicError):
        decode(b'{"thrust_n": 1.0, "torque_nm": [0, 0, 0], "padding": "...."}')


def test_reserved_bits_and_foreign_flags_are_field_errors() -> None:
    for offset, value in ((4, 0x01), (4, 0x80), (5, 0x01)):  # truth flag on a command, bit 7, reserved
        data = bytearray(encode(torque()))
        data[offset] = value
        with pytest.raises((FieldError, SizeError)):
            decode(reseal(data))


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field_index", range(4))  # thrust_n, torque x, y, z
def test_non_finite_command_fields_are_refused_even_with_a_valid_crc(value: float, field_index: int) -> None:
    data = bytearray(encode(torque()))
    offset = HEADER_SIZE + 8 + 8 + 8 + 1 + 8 * field_index
    struct.pack_into("<d", data, offset, value)
    with pytest.raises(NonFiniteError):
        decode(reseal(data))


def test_non_finite_attitude_in_state_is_refused_but_unmeasured_velocity_is_not() -> None:
    data = bytearray(encode(state()))
    struct.pack_into("<d", data, HEADER_SIZE + 6 * 8, math.nan)  # euler_rad[0]
    with pytest.raises(NonFiniteError):
        decode(reseal(data))
    assert all(math.isnan(v) for v in decode_as(encode(state()), StateMsg).velocity_ned_m_s)


def test_boolean_byte_other_than_zero_or_one_is_refused() -> None:
    data = bytearray(encode(torque()))
    data[HEADER_SIZE + 24] = 2  # armed
    with pytest.raises(FieldError):
        decode(reseal(data))


def test_invalid_utf8_and_bad_enum_are_field_errors() -> None:
    ev = bytearray(encode(EventMsg(**STAMP, kind="arm", message="ok")))
    ev[-TRAILER_SIZE - 1] = 0xFF  # last byte of "ok"
    with pytest.raises(FieldError):
        decode(reseal(ev))
    req = bytearray(encode(ControlRequestMsg(**STAMP, verb=ControlVerb.ARM, requester="op")))
    req[HEADER_SIZE] = 0  # verb 0 is not a ControlVerb
    with pytest.raises(FieldError):
        decode(reseal(req))


def test_string_lengths_that_disagree_with_body_length_are_size_errors() -> None:
    data = bytearray(encode(EventMsg(**STAMP, kind="arm", message="hello")))
    struct.pack_into("<H", data, HEADER_SIZE + 2, 4)  # message length 5 -> 4
    with pytest.raises(SizeError):
        decode(reseal(data))


def _assert_finite_if_command(msg: Message) -> None:
    if isinstance(msg, TorqueCommandMsg):
        assert all(math.isfinite(v) for v in (msg.thrust_n, *msg.torque_nm))
    if isinstance(msg, RateCommandMsg):
        assert all(math.isfinite(v) for v in (msg.thrust_normalized, *msg.rates_sp_rad_s))


def test_fuzzed_stream_is_refused_and_never_yields_a_non_finite_command() -> None:
    rng = random.Random(20240611)
    valid = [encode(m) for m in one_of_each()]
    header_ok = [bytes(v[:HEADER_SIZE]) for v in valid]
    counts = {"decoded": 0, "refused": 0}
    for i in range(6000):
        base = valid[i % len(valid)]
        kind = i % 6
        if kind == 0:  # random bytes
            data = rng.randbytes(rng.randrange(0, 400))
        elif kind == 1:  # a valid header, random body
            data = header_ok[i % len(header_ok)] + rng.randbytes(rng.randrange(0, 300))
        elif kind == 2:  # truncated
            data = base[: rng.randrange(0, len(base))]
        elif kind == 3:  # a few random bit flips
            buf = bytearray(base)
            for _ in range(rng.randrange(1, 4)):
                buf[rng.randrange(len(buf))] ^= 1 << rng.randrange(8)
            data = bytes(buf)
        elif kind == 4:  # random float bytes in the body, resealed (a hostile/buggy sender)
            buf = bytearray(base)
            for _ in range(rng.randrange(1, 4)):
                off = rng.randrange(HEADER_SIZE, len(buf) - TRAILER_SIZE)
                buf[off] = rng.randrange(256)
            data = reseal(buf)
        else:  # NaN/inf patterns written over body bytes, resealed
            buf = bytearray(base)
            off = rng.randrange(HEADER_SIZE, max(HEADER_SIZE + 1, len(buf) - TRAILER_SIZE - 8))
            pattern = struct.pack("<d", rng.choice([math.nan, math.inf, -math.inf, 1e308]))
            end = min(off + 8, len(buf) - TRAILER_SIZE)
            buf[off:end] = pattern[: end - off]
            data = reseal(buf)
        try:
            msg = decode(data)
        except DecodeError:
            counts["refused"] += 1
            continue
        counts["decoded"] += 1
        assert kind in (4, 5)  # only a resealed frame can be accepted, and then only a sane one
        _assert_finite_if_command(msg)
        assert encode(msg) is not None  # whatever decodes is again a valid message
    assert counts["refused"] > 4000


def test_decode_never_raises_anything_but_decode_errors_on_garbage() -> None:
    rng = random.Random(7)
    for n in range(0, 120):
        for _ in range(20):
            try:
                decode(rng.randbytes(n))
            except DecodeError:
                pass


# --------------------------------------------------------------------------- fast paths
def _generic_encode(msg: Message) -> bytes:
    """``encode`` with the generated fast path of ``msg``'s type switched off."""
    from bus import codec

    fast = codec._FAST.pop(type(msg))
    try:
        return encode(msg)
    finally:
        codec._FAST[type(msg)] = fast


def _generic_decode(data: bytes) -> Message:
    """``decode`` with every generated fast decoder switched off."""
    from bus import codec

    saved = dict(codec._FAST_DECODE)
    codec._FAST_DECODE.clear()
    try:
        return decode(data)
    finally:
        codec._FAST_DECODE.update(saved)


def test_per_tick_messages_have_a_fast_path_that_matches_the_generic_codec_bit_for_bit() -> None:
    from bus import codec

    per_tick = [m for m in one_of_each() if type(m) in codec._FAST]
    assert {type(m) for m in per_tick} == {
        StateMsg,
        TorqueCommandMsg,
        RateCommandMsg,
        ReferenceMsg,
        ObserverMsg,
    }
    for msg in per_tick:
        fast_bytes = codec._FAST[type(msg)].encode(msg)
        assert fast_bytes is not None and fast_bytes == _generic_encode(msg)
        assert codec._FAST_DECODE[fast_bytes[:8]](fast_bytes) is not None
        assert same(decode(fast_bytes), _generic_decode(fast_bytes))


def test_fast_path_declines_what_it_cannot_prove_valid_and_the_generic_path_decides() -> None:
    from bus import codec

    fast = codec._FAST[TorqueCommandMsg]
    assert fast.encode(torque(tick=np.int64(7))) is None  # numpy integer: generic path accepts it
    assert encode(torque(tick=np.int64(7))) == encode(torque())
    assert fast.encode(torque(thrust_n=math.nan)) is None
    assert fast.encode(torque(torque_nm=(0.0, 0.0))) is None
    big = torque(torque_nm=(1e308, 1e308, 0.0), thrust_n=0.0)  # finite, but the sum overflows
    assert fast.encode(big) is None and same(decode(encode(big)), big)
    data = bytearray(encode(torque()))
    data[HEADER_SIZE + 24] = 2  # armed byte 2, resealed: the fast decoder declines, generic names it
    assert codec._FAST_DECODE[bytes(data[:8])](reseal(data)) is None
    with pytest.raises(FieldError):
        decode(reseal(data))


def test_messages_stay_immutable_and_keyword_only_with_the_fast_constructor() -> None:
    msg = torque()
    with pytest.raises(dataclasses.FrozenInstanceError):
        msg.thrust_n = 0.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        TorqueCommandMsg(1, 2, 3, 4, 5, True, 1.0, (0.0, 0.0, 0.0))  # type: ignore[misc]
    with pytest.raises(TypeError):
        TorqueCommandMsg(seq=1)  # type: ignore[call-arg]
    assert EventMsg(seq=0, t_sim_us=0, t_mono_ns=0, kind="arm", message="").exit_reason == ""
    assert dataclasses.replace(msg, thrust_n=1.0).thrust_n == 1.0 and msg.thrust_n == 17.658
    assert hash(msg) == hash(torque())

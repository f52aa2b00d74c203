"""`bus.batch`: the column-wise decoder accepts exactly what `bus.codec.decode` accepts, with
the very same values (Hypothesis over valid messages, bit flips and resealed field patches)."""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from test_bus_codec import one_of_each, reseal

from bus.batch import DECODERS, batch_decoder
from bus.codec import HEADER_SIZE, TRAILER_SIZE, decode, encode
from bus.errors import DecodeError

FIXED = [encode(m) for m in one_of_each() if batch_decoder(encode(m)) is not None]
_SPECIAL = (math.nan, math.inf, -math.inf, -1.0, 0.0, 1e308, -0.0)


def test_every_per_tick_layout_has_a_batch_decoder_and_nothing_with_strings_does() -> None:
    kinds = {(d.cls.__name__, d.with_truth) for d in DECODERS.values()}
    assert kinds == {
        ("StateMsg", False), ("StateMsg", True), ("TorqueCommandMsg", False), ("RateCommandMsg", False),
        ("ReferenceMsg", False), ("ObserverMsg", False),
    }  # fmt: skip
    assert all(d.itemsize == len(p) for p in FIXED for d in [batch_decoder(p)] if d is not None)


@st.composite
def variant(draw: st.DrawFn) -> bytes:
    """A valid per-tick message, or one with a flipped bit, or one with a float / byte patched
    and the CRC recomputed (so the checks behind the CRC are reached)."""
    data = bytearray(draw(st.sampled_from(FIXED)))
    how = draw(st.sampled_from(["valid", "flip", "float", "byte"]))
    if how == "flip":
        bit = draw(st.integers(0, len(data) * 8 - 1))
        data[bit // 8] ^= 1 << (bit % 8)
        return bytes(data)
    if how == "float":
        off = draw(st.integers(HEADER_SIZE, len(data) - TRAILER_SIZE - 8))
        struct.pack_into("<d", data, off, draw(st.sampled_from(_SPECIAL)))
        return reseal(data)
    if how == "byte":
        off = draw(st.integers(0, len(data) - TRAILER_SIZE - 1))
        data[off] = draw(st.integers(0, 255))
        return reseal(data)
    return bytes(data)


def _same(value: object, column: np.ndarray) -> bool:
    want = np.asarray(value, dtype=column.dtype if column.dtype.kind != "f" else np.float64)
    return bool(np.array_equal(want, column, equal_nan=column.dtype.kind == "f"))


@settings(max_examples=300, deadline=None)
@given(st.lists(variant(), min_size=1, max_size=40))
def test_the_batch_decoder_accepts_what_decode_accepts_with_the_same_values(payloads: list[bytes]) -> None:
    groups: dict[bytes, list[bytes]] = {}
    for p in payloads:
        d = batch_decoder(p)
        if d is None:  # a patched size or type byte: the generic path's (decode must refuse it or
            continue  # it is another fixed layout, which its own group covers)
        groups.setdefault(d.prefix, []).append(p)
    for prefix, group in groups.items():
        dec = DECODERS[prefix]
        rec, ok = dec.decode(group)
        for i, p in enumerate(group):
            try:
                msg = decode(p)
            except DecodeError:
                assert not ok[i], f"batch accepted what decode refuses: {p.hex()}"
                continue
            assert ok[i], f"batch refused what decode accepts: {msg}"
            assert type(msg) is dec.cls
            for f in dataclasses.fields(msg):
                v = getattr(msg, f.name)
                if f.name == "truth":
                    assert (v is not None) == dec.with_truth
                    for tf in dataclasses.fields(v) if v is not None else ():
                        assert _same(getattr(v, tf.name), rec["truth_" + tf.name][i]), tf.name
                else:
                    assert _same(v, rec[f.name][i]), f.name

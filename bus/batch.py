"""Decode many fixed-size messages at once into one numpy record array (the recorder's path).

The per-tick messages (state with or without truth, both commands, reference, observer) have
no strings, so a run of payloads of one layout is one ``np.frombuffer`` with a structured dtype
that mirrors the wire (:mod:`bus.codec`'s layouts, header and CRC included). Every check of
:func:`bus.codec.decode` is done column-wise (magic, type, version, size, flags, reserved, CRC,
each float's domain policy, booleans, the state's cross-field rule), so a record is accepted
here exactly when ``decode`` would accept its bytes; ``tests/test_bus_batch.py`` holds the two
to that with Hypothesis. A refused payload is the caller's to pass to ``decode`` for the reason.

Columns are named as the message fields; the truth block's as ``truth_<field>``; the header's
as ``magic``, ``msg_type``, ``version``, ``flags``, ``reserved``, ``body_len``, ``seq``,
``t_sim_us``, ``t_mono_ns``; the trailer's as ``crc``. Vectors are sub-arrays, booleans u1.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

# package-internal: the codec's own layouts are the one description of the wire
from bus.codec import _LAYOUTS, _TRUTH, FLAG_TRUTH, HEADER, HEADER_SIZE, MAGIC, TRAILER_SIZE, _Block, _Policy
from bus.messages import StateMsg

_HEADER_DTYPE: Final = [
    ("magic", "S2"),
    ("msg_type", "u1"),
    ("version", "u1"),
    ("flags", "u1"),
    ("reserved", "u1"),
    ("body_len", "<u2"),
    ("seq", "<u8"),
    ("t_sim_us", "<i8"),
    ("t_mono_ns", "<u8"),
]
_FIXED_CODES: Final = frozenset("fub")


def _block_dtype(block: _Block, prefix: str) -> list[tuple[Any, ...]]:
    out: list[tuple[Any, ...]] = []
    for f in block.fields:
        name = prefix + f.name
        if f.code == "f":
            out.append((name, "<f8") if f.n == 1 else (name, "<f8", (f.n,)))
        else:
            out.append((name, "<u8" if f.code == "u" else "u1"))
    return out


def _floats_ok(v: np.ndarray, policy: _Policy) -> np.ndarray:
    """Per record: the float field ``v`` ((n,) or (n, k)) obeys ``policy`` (as ``_float_problem``)."""
    w = v if v.ndim == 2 else v[:, None]
    if policy is _Policy.FINITE:
        return _mask(np.isfinite(w).all(axis=1))
    no_inf = ~np.isinf(w).any(axis=1)
    if policy is _Policy.NAN_OK:
        return _mask(no_inf)
    nan = np.isnan(w)
    if policy is _Policy.ALL_OR_NONE:
        return _mask(no_inf & (nan.all(axis=1) | ~nan.any(axis=1)))
    with np.errstate(invalid="ignore"):
        return _mask(no_inf & (nan | (w >= 0.0)).all(axis=1))  # NONNEG_OR_NAN


def _mask(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=np.bool_)


def _state_cross(rec: np.ndarray) -> np.ndarray:
    fresh = (rec["fresh_xy"] == 1) | (rec["fresh_z"] == 1)
    return _mask(~(fresh & np.isnan(rec["position_ned_m"][:, 0])))


#: Vectorised twin of each layout's cross-field rule (``bus.codec._layout(cross=...)``).
_CROSS: Final[dict[type[Any], Callable[[np.ndarray], np.ndarray]]] = {StateMsg: _state_cross}


@dataclass(frozen=True)
class BatchDecoder:
    """One wire layout: a message class, with or without the truth block."""

    cls: type[Any]
    with_truth: bool
    dtype: np.dtype[Any]
    #: The first 8 wire bytes every message of this layout starts with (magic .. body_len).
    prefix: bytes
    checks: tuple[tuple[str, str, Any], ...]  # (column, "floats" | "bool", policy)

    @property
    def itemsize(self) -> int:
        return int(self.dtype.itemsize)

    def decode(self, payloads: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray]:
        """``(records, accepted)``: one record per payload (garbage where not accepted) and the
        mask of those :func:`bus.codec.decode` accepts. Every payload must be ``itemsize`` long."""
        n, size = len(payloads), self.itemsize
        buf = b"".join(payloads)
        if len(buf) != n * size:
            raise ValueError(f"{self.cls.__name__}: every payload must be {size} bytes")
        rec = np.frombuffer(buf, dtype=self.dtype)
        head = np.frombuffer(b"".join(p[:8] for p in payloads), dtype="<u8")
        ok = head == np.uint64(int.from_bytes(self.prefix, "little"))
        view = memoryview(buf)
        crc = np.fromiter(
            (zlib.crc32(view[i : i + size - TRAILER_SIZE]) for i in range(0, n * size, size)),
            dtype=np.uint32,
            count=n,
        )
        ok &= rec["crc"] == crc
        for col, kind, policy in self.checks:
            ok &= _floats_ok(rec[col], policy) if kind == "floats" else rec[col] <= 1
        cross = _CROSS.get(self.cls)
        if cross is not None:
            with np.errstate(invalid="ignore"):
                ok &= cross(rec)
        return rec, ok


def _decoder(cls: type[Any], with_truth: bool) -> BatchDecoder:
    layout = _LAYOUTS[cls]
    blocks = [(layout.block, "")] + ([(_TRUTH, "truth_")] if with_truth else [])
    fields: list[tuple[Any, ...]] = list(_HEADER_DTYPE)
    checks: list[tuple[str, str, Any]] = []
    for block, prefix in blocks:
        fields += _block_dtype(block, prefix)
        for f in block.fields:
            if f.code == "f":
                checks.append((prefix + f.name, "floats", f.policy))
            elif f.code == "b":
                checks.append((prefix + f.name, "bool", None))
    fields.append(("crc", "<u4"))
    dtype = np.dtype(fields)
    body_len = dtype.itemsize - HEADER_SIZE - TRAILER_SIZE
    flags = FLAG_TRUTH if with_truth else 0
    prefix8 = HEADER.pack(MAGIC, cls.MSG_TYPE, cls.VERSION, flags, 0, body_len, 0, 0, 0)[:8]
    return BatchDecoder(cls, with_truth, dtype, prefix8, tuple(checks))


def _fixed(cls: type[Any]) -> bool:
    layout = _LAYOUTS[cls]
    return all(f.code in _FIXED_CODES for f in layout.block.fields) and (
        layout.cross is None or cls in _CROSS
    )


#: Every fixed-size layout, by its first 8 wire bytes.
DECODERS: Final[dict[bytes, BatchDecoder]] = {
    d.prefix: d
    for cls in _LAYOUTS
    if _fixed(cls)
    for d in [_decoder(cls, False), *([_decoder(cls, True)] if _LAYOUTS[cls].truth else [])]
}


def batch_decoder(payload: bytes) -> BatchDecoder | None:
    """The decoder of ``payload``'s layout if it is a fixed-size one of the right length, else None."""
    d = DECODERS.get(payload[:8])
    return d if d is not None and len(payload) == d.itemsize else None

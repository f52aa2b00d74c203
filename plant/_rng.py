"""Per-vehicle random streams drawn inside jitted kernels (xoshiro256**, Blackman & Vigna 2018).

Each vehicle owns a 256-bit xoshiro256** state seeded once from that vehicle's
``numpy.random.Generator`` (the caller's single run Generator is split with
``Generator.spawn``). The kernels draw a fixed number of variates per vehicle per step,
so a vehicle's noise does not depend on how many other vehicles share the batch, the
thread count, or the draw order of the others: batched N = N single runs, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray

U64Array = NDArray[np.uint64]

_TWO_PI = 2.0 * math.pi
_INV_2_53 = 1.0 / 9007199254740992.0


def vehicle_generators(
    rng: np.random.Generator | Sequence[np.random.Generator], n: int
) -> list[np.random.Generator]:
    """One Generator per vehicle: ``rng.spawn(n)`` for a single Generator, or the given sequence.

    ``Generator.spawn`` children are keyed by index, so vehicle ``i`` of a batch of ``N`` gets
    the same stream as vehicle ``i`` of any other batch spawned from an identically seeded
    Generator.
    """
    if isinstance(rng, np.random.Generator):
        return list(rng.spawn(n))
    gens = list(rng)
    if len(gens) != n or not all(isinstance(g, np.random.Generator) for g in gens):
        raise ValueError(f"expected a numpy Generator or a sequence of {n} Generators, got {len(gens)}")
    return gens


def seed_states(gens: Sequence[np.random.Generator]) -> U64Array:
    """(N, 4) uint64 xoshiro256** states, one row per vehicle, drawn from the Generators."""
    out = np.empty((len(gens), 4), dtype=np.uint64)
    for i, g in enumerate(gens):
        s = g.integers(0, np.iinfo(np.uint64).max, size=4, dtype=np.uint64, endpoint=True)
        if not np.any(s):  # the all-zero state is the one fixed point of xoshiro
            s[0] = np.uint64(0x9E3779B97F4A7C15)
        out[i] = s
    return out


@njit(cache=True, inline="always")
def _rotl(x, k):  # type: ignore[no-untyped-def]
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True, inline="always")
def _advance(s0, s1, s2, s3):  # type: ignore[no-untyped-def]
    """One xoshiro256** step on a state held in locals: (64 random bits, next state)."""
    result = _rotl(s1 * np.uint64(5), 7) * np.uint64(9)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return result, s0, s1, s2, s3


@njit(cache=True, inline="always")
def next_u64(s, i):  # type: ignore[no-untyped-def]
    """Advance row ``i`` of the (N, 4) state ``s``; return 64 random bits."""
    result, s0, s1, s2, s3 = _advance(s[i, 0], s[i, 1], s[i, 2], s[i, 3])
    s[i, 0] = s0
    s[i, 1] = s1
    s[i, 2] = s2
    s[i, 3] = s3
    return result


@njit(cache=True, inline="always")
def uniform01(s, i):  # type: ignore[no-untyped-def]
    """Uniform variate on the open interval (0, 1) (53-bit resolution)."""
    return (float(next_u64(s, i) >> np.uint64(11)) + 0.5) * _INV_2_53


@njit(cache=True, inline="always")
def std_normal(s, i):  # type: ignore[no-untyped-def]
    """Standard normal variate (Box-Muller, cosine branch; always two uniforms)."""
    u1 = uniform01(s, i)
    u2 = uniform01(s, i)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


@njit(cache=True, inline="always", error_model="numpy")
def normal_pair_held(s0, s1, s2, s3):  # type: ignore[no-untyped-def]
    """:func:`normal_pair` on a state held in locals (the caller loads and stores the row once
    for several pairs): (n0, n1, next state). Same draws, bit for bit."""
    while True:
        r0, s0, s1, s2, s3 = _advance(s0, s1, s2, s3)
        r1, s0, s1, s2, s3 = _advance(s0, s1, s2, s3)
        a = 2.0 * ((float(r0 >> np.uint64(11)) + 0.5) * _INV_2_53) - 1.0
        b = 2.0 * ((float(r1 >> np.uint64(11)) + 0.5) * _INV_2_53) - 1.0
        r = a * a + b * b
        if 0.0 < r < 1.0:
            f = math.sqrt(-2.0 * math.log(r) / r)
            return a * f, b * f, s0, s1, s2, s3


@njit(cache=True, inline="always", error_model="numpy")
def normal_pair(s, i):  # type: ignore[no-untyped-def]
    """Two independent standard normals (Marsaglia polar method: one log, no trigonometry).

    The number of uniforms consumed varies (rejection), but deterministically per stream.
    """
    n0, n1, s0, s1, s2, s3 = normal_pair_held(s[i, 0], s[i, 1], s[i, 2], s[i, 3])
    s[i, 0] = s0
    s[i, 1] = s1
    s[i, 2] = s2
    s[i, 3] = s3
    return n0, n1

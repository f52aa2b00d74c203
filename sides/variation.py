"""What sample ``i`` of a campaign flies differently from its scenario, drawn from (seed, i) alone.

Every random stream of a vehicle is keyed by the campaign seed and the sample's index, never
by its place in a batch: sample ``i`` draws the same initial condition, parameters, sensor noise
and wind whether it flies alone, as vehicle 3 of a shard of 8 or on another machine, so any
shard count, order or machine gives bit-identical rows (``bench/campaign.py``).

Streams (numpy ``SeedSequence``; child ``i`` of ``default_rng(s).spawn(n)`` is the same stream):

* sensor noise: ``SeedSequence(seed, spawn_key=(i,))``;
* wind and fan turbulence: ``SeedSequence(seed + 1, spawn_key=(i,))``;
* the varied initial condition or parameters: ``SeedSequence([seed, 7], spawn_key=(i,))``.

A stream the campaign does not vary is the same on every vehicle (that of sample 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F = NDArray[np.float64]

VARY = ("ic", "params", "wind", "seed")

#: Half-widths of the uniform draws (the seed's Sec. 4.1.2(a) uncertainty: +20 % mass, +-30 % inertia).
MASS_FRAC = 0.2  # [-]
INERTIA_FRAC = 0.3  # [-]
POSITION_OFFSET_M = 5.0  # [m] per axis
EULER_OFFSET_DEG = 10.0  # [deg] per axis


def sample_rngs(seed: int, first: int, n: int, *, same: bool) -> list[np.random.Generator]:
    """Generators of samples ``first .. first + n - 1``; ``same``: every vehicle gets sample 0's."""
    return [
        np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0 if same else first + j,)))
        for j in range(n)
    ]


@dataclass(frozen=True)
class Variation:
    """Per-sample departures from the scenario (zeros where the campaign does not vary them)."""

    index: NDArray[np.int64]  # (n,) sample indices
    mass_frac: F  # (n,) relative mass change [-]
    inertia_frac: F  # (n, 3) relative change of Jxx, Jyy, Jzz [-]
    position_offset_m: F  # (n, 3) added to the initial NED position [m]
    euler_offset_rad: F  # (n, 3) added to the initial Euler angles [rad]


def draw(
    seed: int,
    vary: str | None,
    first: int,
    n: int,
    *,
    max_down_offset_m: float = POSITION_OFFSET_M,
    inertia_kg_m2: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> Variation:
    """The variation of samples ``first .. first + n - 1`` of a campaign varying ``vary``.

    ``max_down_offset_m`` caps the downward (NED +z) initial offset, so a sweep over a scenario
    with a ground plane never starts a vehicle below it. An inertia change that would break the
    rigid-body triangle inequality of ``inertia_kg_m2`` (``Jxx + Jyy >= Jzz`` etc.: no body has
    it) is drawn again from the sample's own stream.
    """
    if vary is not None and vary not in VARY:
        raise ValueError(f"vary must be one of {VARY}, got {vary!r}")
    index = np.arange(first, first + n, dtype=np.int64)
    mass = np.zeros(n)
    inertia = np.zeros((n, 3))
    pos = np.zeros((n, 3))
    euler = np.zeros((n, 3))
    if vary in ("params", "ic"):
        lo = np.full(3, -POSITION_OFFSET_M)
        hi = np.asarray([POSITION_OFFSET_M, POSITION_OFFSET_M, min(POSITION_OFFSET_M, max_down_offset_m)])
        for j, i in enumerate(index):
            g = np.random.default_rng(np.random.SeedSequence([seed, 7], spawn_key=(int(i),)))
            if vary == "params":
                mass[j] = g.uniform(-MASS_FRAC, MASS_FRAC)
                inertia[j] = _physical_inertia_change(g, np.asarray(inertia_kg_m2, dtype=np.float64))
            else:
                pos[j] = lo + (hi - lo) * g.random(3)
                euler[j] = np.radians(g.uniform(-EULER_OFFSET_DEG, EULER_OFFSET_DEG, 3))
    return Variation(index, mass, inertia, pos, euler)


def _physical_inertia_change(g: np.random.Generator, j0: F) -> F:
    for _ in range(1000):
        f = g.uniform(-INERTIA_FRAC, INERTIA_FRAC, 3)
        j = j0 * (1.0 + f)
        if j[0] + j[1] >= j[2] and j[1] + j[2] >= j[0] and j[2] + j[0] >= j[1]:
            return f
    raise ValueError(f"inertia {tuple(j0)} kg m^2: no physical body within +-{INERTIA_FRAC:.0%} of it")

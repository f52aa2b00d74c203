"""What sample ``i`` of a campaign flies differently from its scenario, drawn from (seed, i) alone.

Every random stream of a vehicle is keyed by the campaign seed and the sample's index, never
by its place in a batch: sample ``i`` draws the same initial condition, parameters, sensor noise
and wind whether it flies alone, as vehicle 3 of a shard of 8 or on another machine, so any
shard count, order or machine gives bit-identical rows (``bench/campaign.py``).

Streams (numpy ``SeedSequence``; child ``i`` of ``default_rng(s).spawn(n)`` is the same stream):

* sensor noise: ``SeedSequence(seed, spawn_key=(i,))``;
* wind and fan turbulence: ``SeedSequence(seed + 1, spawn_key=(i,))``;
* the varied initial condition or parameters: ``SeedSequence([seed, 7], spawn_key=(i,))``.

``ic`` offsets the scenario's initial condition by a few metres and degrees; ``ic_wide`` spreads it
over orders of magnitude (:data:`WIDE_DISTANCE_M` from the set-point in a random direction; on an
attitude-only scenario the roll in :data:`WIDE_ANGLE_DEG` and its rate in +-:data:`WIDE_RATE_DEG_S`).

A stream the campaign does not vary is the same on every vehicle (that of sample 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F = NDArray[np.float64]

VARY = ("ic", "params", "wind", "seed", "ic_wide")

#: Half-widths of the uniform draws (the seed's Sec. 4.1.2(a) uncertainty: +20 % mass, +-30 % inertia).
MASS_FRAC = 0.2  # [-]
INERTIA_FRAC = 0.3  # [-]
POSITION_OFFSET_M = 5.0  # [m] per axis
EULER_OFFSET_DEG = 10.0  # [deg] per axis
#: ``ic_wide``, the fixed-time sweep (#15): distances and angles log-uniform over orders of magnitude.
WIDE_DISTANCE_M = (0.1, 500.0)  # [m] initial distance from the set-point, random direction
WIDE_ANGLE_DEG = (1.0, 80.0)  # [deg] initial roll magnitude, random sign (attitude-only scenarios)
WIDE_RATE_DEG_S = 300.0  # [deg/s] initial roll rate, uniform in +-this (attitude-only scenarios)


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
    rate_offset_rad_s: F  # (n, 3) added to the initial body rates [rad/s]


def draw(
    seed: int,
    vary: str | None,
    first: int,
    n: int,
    *,
    max_down_offset_m: float = POSITION_OFFSET_M,
    inertia_kg_m2: tuple[float, float, float] = (1.0, 1.0, 1.0),
    center_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    attitude_only: bool = False,
    ic_roll_rad: float = 0.0,
    ic_roll_rate_rad_s: float = 0.0,
) -> Variation:
    """The variation of samples ``first .. first + n - 1`` of a campaign varying ``vary``.

    ``max_down_offset_m`` caps the downward (NED +z) initial offset, so a sweep over a scenario
    with a ground plane never starts a vehicle below it. An inertia change that would break the
    rigid-body triangle inequality of ``inertia_kg_m2`` (``Jxx + Jyy >= Jzz`` etc.: no body has
    it) is drawn again from the sample's own stream. ``ic_wide`` places the vehicle around the
    set-point, ``center_offset_m`` away from the scenario's initial position (a sample that would
    start below the ground is mirrored above it); with ``attitude_only`` it sets the initial roll and
    roll rate instead (the scenario's ``ic_roll_rad``, ``ic_roll_rate_rad_s`` are replaced).
    """
    if vary is not None and vary not in VARY:
        raise ValueError(f"vary must be one of {VARY}, got {vary!r}")
    index = np.arange(first, first + n, dtype=np.int64)
    mass = np.zeros(n)
    inertia = np.zeros((n, 3))
    pos = np.zeros((n, 3))
    euler = np.zeros((n, 3))
    rates = np.zeros((n, 3))
    if vary == "ic_wide":
        for j, i in enumerate(index):
            g = np.random.default_rng(np.random.SeedSequence([seed, 7], spawn_key=(int(i),)))
            if attitude_only:
                mag = math.radians(_log_uniform(g, *WIDE_ANGLE_DEG))
                euler[j, 0] = math.copysign(mag, g.random() - 0.5) - ic_roll_rad
                rates[j, 0] = math.radians(g.uniform(-WIDE_RATE_DEG_S, WIDE_RATE_DEG_S)) - ic_roll_rate_rad_s
            else:
                u = g.standard_normal(3)
                off = np.asarray(center_offset_m) + _log_uniform(g, *WIDE_DISTANCE_M) * u / np.linalg.norm(u)
                if off[2] > max_down_offset_m:  # below the ground: the mirror image above the set-point
                    off[2] = 2.0 * center_offset_m[2] - off[2]
                pos[j] = off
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
    return Variation(index, mass, inertia, pos, euler, rates)


def _log_uniform(g: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(g.uniform(math.log(lo), math.log(hi))))


def _physical_inertia_change(g: np.random.Generator, j0: F) -> F:
    for _ in range(1000):
        f = g.uniform(-INERTIA_FRAC, INERTIA_FRAC, 3)
        j = j0 * (1.0 + f)
        if j[0] + j[1] >= j[2] and j[1] + j[2] >= j[0] and j[2] + j[0] >= j[1]:
            return f
    raise ValueError(f"inertia {tuple(j0)} kg m^2: no physical body within +-{INERTIA_FRAC:.0%} of it")

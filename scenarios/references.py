"""Reference signals sampled on the control grid (pure; vectorised over time).

Each family returns position/velocity/acceleration (NED) and Euler angle/rate/acceleration
triples as ``(K, 3)`` arrays for tick times ``t`` ``(K,)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from scenarios.model import Reference as ReferenceSpec

F = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ReferenceSamples:
    position_ned_m: F  # (K, 3)
    velocity_ned_m_s: F
    acceleration_ned_m_s2: F
    euler_rad: F
    euler_rate_rad_s: F
    euler_accel_rad_s2: F


def seed_trajectory(t: F) -> tuple[F, F, F]:
    """Seed §4.2: x = 6 sin 0.2t, y = 6 sin 0.2t * 0.5 cos 0.2t, altitude = 8 + 2 sin 0.2t.

    The seed's z is altitude (docs/frames.md), so ``z_ned = -(8 + 2 sin 0.2t)``.
    ``y = 1.5 sin 0.4t``.
    """
    w = 0.2
    s, c = np.sin(w * t), np.cos(w * t)
    s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
    p = np.stack([6 * s, 1.5 * s2, -(8 + 2 * s)], axis=1)
    v = np.stack([6 * w * c, 1.5 * 2 * w * c2, -2 * w * c], axis=1)
    a = np.stack([-6 * w * w * s, -1.5 * 4 * w * w * s2, 2 * w * w * s], axis=1)
    return p, v, a


def sample(spec: ReferenceSpec, t: F) -> ReferenceSamples:
    """Sample the reference family ``spec.kind`` at times ``t``."""
    t = np.asarray(t, dtype=np.float64)
    k = t.shape[0]
    zeros = np.zeros((k, 3))
    euler = zeros.copy()
    euler_rate = zeros.copy()
    euler_acc = zeros.copy()
    pos, vel, acc = zeros.copy(), zeros.copy(), zeros.copy()
    kind = spec.kind
    if kind == "hover":
        pos[:] = spec.position_ned_m
    elif kind == "seed_trajectory":
        pos, vel, acc = seed_trajectory(t)
    elif kind == "lissajous":
        amp = np.asarray(spec.amplitude_m)
        w = 2 * np.pi * np.asarray(spec.frequency_hz)
        ph = np.radians(spec.phase_deg)
        arg = t[:, None] * w + ph
        pos = np.asarray(spec.offset_ned_m) + amp * np.sin(arg)
        vel = amp * w * np.cos(arg)
        acc = -amp * w * w * np.sin(arg)
    elif kind == "waypoints":
        wp = np.asarray(spec.waypoints, dtype=np.float64)
        # lazy: scipy.interpolate costs ~0.4 s of start-up in every node process; only waypoints need it
        from scipy.interpolate import PchipInterpolator

        # shape-preserving cubic (PCHIP): no overshoot, so the reference never leaves the range of
        # neighbouring waypoints (a clamped spline dipped below the ground on take-off/landing)
        spline = PchipInterpolator(wp[:, 0], wp[:, 1:], axis=0)
        tc = np.clip(t, wp[0, 0], wp[-1, 0])
        pos = spline(tc)
        inside = ((t >= wp[0, 0]) & (t <= wp[-1, 0]))[:, None]
        vel = np.where(inside, spline.derivative(1)(tc), 0.0)
        acc = np.where(inside, spline.derivative(2)(tc), 0.0)
    elif kind == "attitude_sine":
        amp = np.radians(spec.attitude_amplitude_deg)
        wa = 2 * np.pi * spec.attitude_frequency_hz
        for i, wave in enumerate(spec.attitude_wave):
            if wave == "sin":
                euler[:, i] = amp[i] * np.sin(wa * t)
                euler_rate[:, i] = amp[i] * wa * np.cos(wa * t)
                euler_acc[:, i] = -amp[i] * wa * wa * np.sin(wa * t)
            else:
                euler[:, i] = amp[i] * np.cos(wa * t)
                euler_rate[:, i] = -amp[i] * wa * np.sin(wa * t)
                euler_acc[:, i] = -amp[i] * wa * wa * np.cos(wa * t)
    elif kind == "attitude_hold":
        euler[:] = np.radians(spec.attitude_hold_deg)
    else:  # pragma: no cover - the schema's Literal makes this unreachable
        raise ValueError(f"unknown reference kind {kind!r}")
    if kind not in ("attitude_sine", "attitude_hold"):
        euler[:, 2] = np.radians(spec.yaw_deg)
    return ReferenceSamples(pos, vel, acc, euler, euler_rate, euler_acc)

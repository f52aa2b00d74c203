"""Per-tick exit pre-screen (jitted): flags vehicles that *may* have to stop, so the exact
:func:`plant.exit.check_exit` runs only on those rows."""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray


@njit(cache=True)
def _screen(x, alive, max_dist, max_speed, max_rate, ground_on, ground_z, joint_on, jr, jp, out):  # type: ignore[no-untyped-def]
    for i in range(x.shape[0]):
        out[i] = False
        if not alive[i]:
            continue
        bad = False
        for j in range(17):
            if not math.isfinite(x[i, j]):
                bad = True
        if bad:
            out[i] = True
            continue
        d = math.sqrt(x[i, 0] ** 2 + x[i, 1] ** 2 + x[i, 2] ** 2)
        v = math.sqrt(x[i, 3] ** 2 + x[i, 4] ** 2 + x[i, 5] ** 2)
        r = max(abs(x[i, 10]), abs(x[i, 11]), abs(x[i, 12]))
        if d > max_dist or v > max_speed or r > max_rate:
            out[i] = True
        elif ground_on and x[i, 2] > ground_z and x[i, 5] > 0.0:
            out[i] = True
        elif joint_on:
            w, a, b, c = x[i, 6], x[i, 7], x[i, 8], x[i, 9]
            nq = math.sqrt(w * w + a * a + b * b + c * c)
            w, a, b, c = w / nq, a / nq, b / nq, c / nq
            roll = math.atan2(2.0 * (w * a + b * c), 1.0 - 2.0 * (a * a + b * b))
            pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * b - c * a))))
            if abs(roll) >= jr - 1e-6 or abs(pitch) >= jp - 1e-6:
                out[i] = True


def screen(
    x: NDArray[np.float64],
    alive: NDArray[np.bool_],
    *,
    max_dist: float,
    max_speed: float,
    max_rate: float,
    ground_z: float | None,
    joint: tuple[float, float] | None,
) -> NDArray[np.bool_]:
    """(n,) mask of alive vehicles that may meet an exit condition this tick."""
    out = np.zeros(x.shape[0], dtype=np.bool_)
    _screen(
        x,
        alive,
        max_dist,
        max_speed,
        max_rate,
        ground_z is not None,
        0.0 if ground_z is None else ground_z,
        joint is not None,
        *(joint if joint is not None else (0.0, 0.0)),
        out,
    )
    return out


@njit(cache=True)
def sanitize_inputs(u, last_u, alive):  # type: ignore[no-untyped-def]
    """In place: rows of ``u`` (n, 4) with a non-finite value or negative thrust take the last
    valid row; rows of ended vehicles become 0; ``last_u`` is updated. Returns the rejected count."""
    rejected = 0
    for i in range(u.shape[0]):
        if not alive[i]:
            for j in range(4):
                u[i, j] = 0.0
        else:
            ok = u[i, 0] >= 0.0
            for j in range(4):
                if not math.isfinite(u[i, j]):
                    ok = False
            if not ok:
                rejected += 1
                for j in range(4):
                    u[i, j] = last_u[i, j]
        for j in range(4):
            last_u[i, j] = u[i, j]
    return rejected

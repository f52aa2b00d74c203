"""Per-tick exit pre-screen (jitted): flags vehicles that *may* have to stop, so the exact
:func:`plant.exit.check_exit` runs only on those rows."""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from plant.exit import Envelope


@njit(cache=True)
def _screen(  # type: ignore[no-untyped-def]
    x,
    alive,
    max_dist,
    max_speed,
    max_rate,
    ground_on,
    ground_z,
    cos_tilt,
    err_on,
    ref,
    max_err,
    joint_on,
    jr,
    jp,
    out,
):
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
        w, a, b, c = x[i, 6], x[i, 7], x[i, 8], x[i, 9]
        n2 = w * w + a * a + b * b + c * c
        r33 = 1.0 - 2.0 * (a * a + b * b) / (n2 if n2 > 0.0 else 1.0)
        ex, ey, ez = x[i, 0] - ref[0], x[i, 1] - ref[1], x[i, 2] - ref[2]
        if d > max_dist or v > max_speed or r > max_rate or r33 < cos_tilt:
            out[i] = True
        elif ground_on and x[i, 2] > ground_z and x[i, 5] > 0.0:
            out[i] = True
        elif err_on and math.sqrt(ex * ex + ey * ey + ez * ez) > max_err:
            out[i] = True
        elif joint_on and _at_stop(w, a, b, c, n2, jr, jp):
            out[i] = True


@njit(cache=True)
def _at_stop(w, a, b, c, n2, jr, jp):  # type: ignore[no-untyped-def]
    nq = math.sqrt(n2)
    w, a, b, c = w / nq, a / nq, b / nq, c / nq
    roll = math.atan2(2.0 * (w * a + b * c), 1.0 - 2.0 * (a * a + b * b))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * b - c * a))))
    return abs(roll) >= jr - 1e-6 or abs(pitch) >= jp - 1e-6


_NO_REF = np.zeros(3)

#: :func:`screen_limits` of an envelope: ``_screen``'s arguments after ``alive`` and before ``out``,
#: the reference position's place (index 7) aside.
ScreenLimits = tuple[float, float, float, bool, float, float, bool, float, bool, float, float]


def screen_limits(envelope: Envelope, with_reference: bool = True) -> ScreenLimits:
    """The numbers and switches :func:`_screen` checks ``envelope`` with (``with_reference``: a
    reference position is given, so ``max_error_m`` applies). One place for both callers:
    :func:`screen` and the fused tick loop (``sides/fused.py``)."""
    e = envelope
    joint = e.joint_limits_rad if e.joint_limits_rad is not None else (0.0, 0.0)
    return (
        float(e.position_bound_m),
        float(e.speed_bound_m_s),
        float(e.max_body_rate_rad_s),
        e.ground_z_ned_m is not None,
        0.0 if e.ground_z_ned_m is None else float(e.ground_z_ned_m),
        math.cos(e.max_tilt_rad),
        e.max_error_m is not None and with_reference,
        float(e.max_error_m) if e.max_error_m is not None else 0.0,
        e.joint_limits_rad is not None,
        float(joint[0]),
        float(joint[1]),
    )


def screen(
    x: NDArray[np.float64],
    alive: NDArray[np.bool_],
    envelope: Envelope,
    ref_position_ned_m: NDArray[np.float64] | None = None,
) -> NDArray[np.bool_]:
    """(n,) mask of alive vehicles that may be outside ``envelope`` this tick."""
    out = np.zeros(x.shape[0], dtype=np.bool_)
    d, v, r, g_on, g_z, cos_tilt, err_on, max_err, j_on, jr, jp = screen_limits(
        envelope, ref_position_ned_m is not None
    )
    ref = ref_position_ned_m if ref_position_ned_m is not None else _NO_REF
    _screen(x, alive, d, v, r, g_on, g_z, cos_tilt, err_on, ref, max_err, j_on, jr, jp, out)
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

"""Jitted kernels of the plant: inverse mixer, wind shaping filters, rigid-body RK4, sensors.

Internal module: the typed API is in ``quadrotor.py``, ``rig.py``, ``disturbances.py``,
``sensors.py``. All kernels take per-vehicle parameter rows ``P[i]`` (layout ``C_*``), so
every vehicle of a batch may have its own parameters. No fastmath (bit reproducibility).
Equation numbers refer to the seed paper (Sec. 2.2.1).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange

from plant._rng import next_u64, normal_pair, normal_pair_held, std_normal, uniform01
from plant.wrap import mod_two_pi

# ---- parameter row layout (per vehicle) ----
C_MASS = 0  # total mass [kg]
C_G = 1  # gravity [m/s^2]
C_CT = 2  # thrust coefficient c_t [N/(rad/s)^2]
C_CD = 3  # drag torque coefficient c_d [N m/(rad/s)^2]
C_ARM = 4  # roll/pitch moment arm l/sqrt(2) [m]
C_JR = 5  # rotor inertia [kg m^2]
C_WMIN = 6  # rotor speed min [rad/s]
C_WMAX = 7  # rotor speed max [rad/s]
C_TAU = 8  # motor time constant [s]
C_KA = 9  # translational drag k_x, k_y, k_z [N/(m/s)] (3)
C_CA = 12  # aero friction c_phi, c_theta, c_psi (3)
C_KD = 15  # wind drag k_d per NED axis (3)
C_J = 18  # inertia about the reference point, row-major (9)
C_JINV = 27  # its inverse (9)
C_RC = 36  # payload CoG shift from the rotor-plane centre, body [m] (3) (free flight)
C_RA = 39  # aerodynamic centre from the reference point, body [m] (3)
C_MR = 42  # first moment of mass about the joint, body [kg m] (3) (rig)
C_BV = 45  # joint viscous friction [N m s/rad] (rig)
C_CC = 46  # joint Coulomb friction [N m] (rig)
C_WS = 47  # Coulomb smoothing rate [rad/s] (rig)
C_LIM_R = 48  # roll stop [rad] (rig)
C_LIM_P = 49  # pitch stop [rad] (rig)
C_IMASS = 50  # 1 / total mass [1/kg]
C_ITAU = 51  # 1 / motor time constant [1/s]; 0 for ideal motors (tau = 0)
C_IWS = 52  # 1 / Coulomb smoothing rate [s/rad]
NP = 53

# ---- disturbance constants (shared by the vehicles of a batch) ----
D_DRY_EN = 0  # Dryden enabled (draws happen every step when enabled)
D_DRY_ON = 1  # Dryden output switched on at this step
D_AU = 2  # longitudinal filter: x <- a x + b n
D_BU = 3
D_PHIV = 4  # lateral 2x2 transition (row-major)
D_LV = 8  # lateral Cholesky factor of the discrete covariance (l00, l10, l11)
D_PHIW = 11  # vertical 2x2 transition
D_LW = 15  # vertical Cholesky factor
D_CV = 18  # lateral output row (2)
D_CW = 20  # vertical output row (2)
D_ROT = 22  # wind axes (longitudinal, lateral, vertical) -> NED, row-major (9)
D_MEAN = 31  # mean wind NED [m/s] (3)
D_SU0 = 34  # stationary std of the longitudinal state
D_SV0 = 35  # stationary Cholesky factor, lateral (3)
D_SW0 = 38  # stationary Cholesky factor, vertical (3)
D_FAN_EN = 41  # fan enabled
D_FAN_TARGET = 42  # fan target speed this step [m/s]
D_FAN_ASPIN = 43  # exp(-dt / spin-up time constant)
D_FAN_ATURB = 44  # exp(-dt / turbulence time constant)
D_FAN_BTURB = 45  # sigma sqrt(1 - a^2)
D_FAN_DIR = 46  # unit direction the fan air moves, NED (3)
D_FAN_NOM = 49  # nominal fan speed [m/s]
D_FAN_SIG = 50  # turbulence sigma at nominal speed [m/s]
ND = 51

# ---- per-vehicle disturbance state ----
S_DRY = 0  # Dryden filter states (5): u, v1, v2, w1, w2
S_FAN = 5  # fan speed level [m/s]
S_FANT = 6  # fan turbulence (3)
NS = 9

# ---- tiles of the batched rigid-body step ----
# The RK4 runs on tiles of TILE vehicles stored lane-major (value r of lane l at r * TILE + l),
# one SIMD lane per vehicle. LLVM vectorises a loop of a known trip count only from 16
# iterations up (its tiny-trip-count threshold), hence 16; N = 1 computes 15 idle lanes.
TILE = 16
T_CMD = 17  # tile rows 0..16: the state; then rotor commands (4)
T_WIND = 21  # wind NED (3)
T_EXT = 24  # truth outputs of the first RK4 stage: injected acceleration (3), angular (3)
T_U = 30  # the held control (u_z, u_phi, u_theta, u_psi)
T_SAT = 34  # 1.0 where the mixer saturated
T_INV = 35  # 1.0 where the command was not finite (rotors idled)
NT = 36
TP_OFF = NT * TILE  # then the tile's parameters, lane-major (NP rows)
TX_OFF = TP_OFF + NP * TILE  # then one lane's state for the scalar joint stops (17)
TILE_W = TX_OFF + 17


@njit(cache=True, inline="always", error_model="numpy")
def _inverse_mix(uz, ux, uy, uw, ct, arm, cd, wmin, wmax):  # type: ignore[no-untyped-def]
    """Eq. (9) inverted: rotor-speed commands (w0, w1, w2, w3, saturated, invalid).

    Priority when the request is outside [W_min^2, W_max^2]: roll/pitch first (scaled only
    if their spread alone exceeds the range), then collective thrust (shifted), then yaw
    (scaled by the largest feasible factor in [0, 1]). Non-finite input: all rotors idle.
    Written with selects only (``min``/``max`` as numba's ``b if b > a else a``), so that a
    loop over tile lanes vectorises; every branch not taken is computed and discarded.
    """
    finite = (uz * 0.0 == 0.0) & (ux * 0.0 == 0.0) & (uy * 0.0 == 0.0) & (uw * 0.0 == 0.0)
    lo = wmin * wmin
    hi = wmax * wmax
    kl = 1.0 / (4.0 * arm * ct)
    ky = 1.0 / (4.0 * cd)
    c = uz / (4.0 * ct)
    r0 = kl * (-ux + uy)
    r1 = kl * (ux - uy)
    r2 = kl * (ux + uy)
    r3 = kl * (-ux - uy)
    y0 = -ky * uw
    y1 = -ky * uw
    y2 = ky * uw
    y3 = ky * uw
    a01 = r1 if r1 > r0 else r0
    a23 = r3 if r3 > r2 else r2
    rmax = a23 if a23 > a01 else a01
    b01 = r1 if r1 < r0 else r0
    b23 = r3 if r3 < r2 else r2
    rmin = b23 if b23 < b01 else b01
    span = hi - lo
    spread = rmax - rmin > span  # roll/pitch alone exceed the range: scale them
    s = span / (rmax - rmin)
    low = c + rmin < lo
    high = c + rmax > hi
    if spread:
        r0 *= s
        r1 *= s
        r2 *= s
        r3 *= s
        c = 0.5 * (lo + hi) - 0.5 * (rmax + rmin) * s
    elif low:
        c = lo - rmin
    elif high:
        c = hi - rmax
    sat = spread | low | high
    k = 1.0
    k = _yaw_room(k, c + r0, y0, lo, hi)
    k = _yaw_room(k, c + r1, y1, lo, hi)
    k = _yaw_room(k, c + r2, y2, lo, hi)
    k = _yaw_room(k, c + r3, y3, lo, hi)
    sat = sat | (k < 1.0)
    k = 0.0 if 0.0 > k else k
    w0 = _clamp(c + r0 + k * y0, lo, hi)
    w1 = _clamp(c + r1 + k * y1, lo, hi)
    w2 = _clamp(c + r2 + k * y2, lo, hi)
    w3 = _clamp(c + r3 + k * y3, lo, hi)
    if finite:
        return math.sqrt(w0), math.sqrt(w1), math.sqrt(w2), math.sqrt(w3), sat, False
    return wmin, wmin, wmin, wmin, False, True


@njit(cache=True, inline="always", error_model="numpy")
def _yaw_room(k, a, y, lo, hi):  # type: ignore[no-untyped-def]
    """min(k, largest yaw factor keeping a + k y in [lo, hi]); k unchanged when y == 0."""
    q = (hi - a) / y if y > 0.0 else (lo - a) / y
    return (q if q < k else k) if y != 0.0 else k


@njit(cache=True, inline="always", error_model="numpy")
def _clamp(w, lo, hi):  # type: ignore[no-untyped-def]
    """min(max(w, lo), hi) with numba's select semantics."""
    w = lo if lo > w else w
    return hi if hi < w else w


@njit(cache=True, inline="always", error_model="numpy")
def _mix(o0, o1, o2, o3, ct, arm, cd):  # type: ignore[no-untyped-def]
    """Eqs. (7)-(9): (u_z, u_phi, u_theta, u_psi) from rotor speeds (c_t, moment arm, c_d)."""
    s0 = o0 * o0
    s1 = o1 * o1
    s2 = o2 * o2
    s3 = o3 * o3
    la = arm * ct
    return (
        ct * (s0 + s1 + s2 + s3),
        la * (-s0 + s1 + s2 - s3),
        la * (s0 - s1 + s2 - s3),
        cd * (-s0 - s1 + s2 + s3),
    )


@njit(cache=True, inline="always", error_model="numpy")
def _deriv(x, c0, c1, c2, c3, wx, wy, wz, pt, l, rig):  # type: ignore[no-untyped-def]
    """dx/dt of tile lane ``l`` (eqs. (4)-(9), quaternion kinematics instead of (2)-(3)).

    ``x`` is the 17-state as a tuple, ``pt`` the tile's parameters (row ``C_*`` of lane ``l``
    at ``pt[C_* * TILE + l]``). Returns the derivative (17-tuple) and the truth outputs
    (external acceleration NED, wind force / m; external angular acceleration J^-1 tau_ext).
    Written branch-free for a constant ``rig`` so that the lane loop vectorises.
    """
    qw = x[6]
    qx = x[7]
    qy = x[8]
    qz = x[9]
    pr = x[10]
    qr = x[11]
    rr = x[12]
    o0 = x[13]
    o1 = x[14]
    o2 = x[15]
    o3 = x[16]
    thrust, tx, ty, tz = _mix(o0, o1, o2, o3, pt[C_CT * TILE + l], pt[C_ARM * TILE + l], pt[C_CD * TILE + l])
    itau = pt[C_ITAU * TILE + l]
    od0 = (c0 - o0) * itau
    od1 = (c1 - o1) * itau
    od2 = (c2 - o2) * itau
    od3 = (c3 - o3) * itau
    # eq. (6) gyroscopic torque -w x (J_r sum s_i W_i e_z), spin signs (+,+,-,-), and the
    # reaction to rotor acceleration -J_r sum s_i dW_i/dt about body z
    jr = pt[C_JR * TILE + l]
    h = jr * (o0 + o1 - o2 - o3)
    tx += -qr * h
    ty += pr * h
    tz += -jr * (od0 + od1 - od2 - od3)
    # eq. (6) aerodynamic friction torque, sign-preserving on body rates
    tx -= pt[C_CA * TILE + l] * pr * abs(pr)
    ty -= pt[(C_CA + 1) * TILE + l] * qr * abs(qr)
    tz -= pt[(C_CA + 2) * TILE + l] * rr * abs(rr)
    # rotation body -> NED
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    if rig:
        vx = 0.0
        vy = 0.0
        vz = 0.0
    else:
        vx = x[3]
        vy = x[4]
        vz = x[5]
    # seed Sec. 4.2(a): d = -k_d (v - v_w)^2 sign(v - v_w), per NED axis
    ex = vx - wx
    ey = vy - wy
    ez = vz - wz
    fx = -pt[C_KD * TILE + l] * ex * abs(ex)
    fy = -pt[(C_KD + 1) * TILE + l] * ey * abs(ey)
    fz = -pt[(C_KD + 2) * TILE + l] * ez * abs(ez)
    fbx = r00 * fx + r10 * fy + r20 * fz
    fby = r01 * fx + r11 * fy + r21 * fz
    fbz = r02 * fx + r12 * fy + r22 * fz
    # external torques: wind force at the aerodynamic centre
    ax = pt[C_RA * TILE + l]
    ay = pt[(C_RA + 1) * TILE + l]
    az = pt[(C_RA + 2) * TILE + l]
    ex_t = ay * fbz - az * fby
    ey_t = az * fbx - ax * fbz
    ez_t = ax * fby - ay * fbx
    g = pt[C_G * TILE + l]
    im = pt[C_IMASS * TILE + l]
    if rig:
        gbx = r20 * g
        gby = r21 * g
        gbz = r22 * g
        mx = pt[C_MR * TILE + l]
        my = pt[(C_MR + 1) * TILE + l]
        mz = pt[(C_MR + 2) * TILE + l]
        ex_t += my * gbz - mz * gby
        ey_t += mz * gbx - mx * gbz
        ez_t += mx * gby - my * gbx
        bv = pt[C_BV * TILE + l]
        cc = pt[C_CC * TILE + l]
        iws = pt[C_IWS * TILE + l]
        ex_t -= bv * pr + cc * math.tanh(pr * iws)
        ey_t -= bv * qr + cc * math.tanh(qr * iws)
        ez_t -= bv * rr + cc * math.tanh(rr * iws)
        d0 = d1 = d2 = d3 = d4 = d5 = 0.0
        a0 = a1 = a2 = 0.0
    else:
        # thrust acts at the rotor-plane centre; a payload moves the CoG by r_c
        ex_t += pt[(C_RC + 1) * TILE + l] * thrust
        ey_t -= pt[C_RC * TILE + l] * thrust
        a0 = fx * im
        a1 = fy * im
        a2 = fz * im
        d0 = vx
        d1 = vy
        d2 = vz
        # eq. (4)-(5): m a = R (0, 0, -u_z) + (0, 0, m g) - K_a v + d
        d3 = (-r02 * thrust + fx - pt[C_KA * TILE + l] * vx) * im
        d4 = (-r12 * thrust + fy - pt[(C_KA + 1) * TILE + l] * vy) * im
        d5 = (-r22 * thrust + fz - pt[(C_KA + 2) * TILE + l] * vz) * im + g
    # eq. (4) second line: J dw/dt = -w x J w + tau
    j = C_J * TILE + l
    hx = pt[j] * pr + pt[j + TILE] * qr + pt[j + 2 * TILE] * rr
    hy = pt[j + 3 * TILE] * pr + pt[j + 4 * TILE] * qr + pt[j + 5 * TILE] * rr
    hz = pt[j + 6 * TILE] * pr + pt[j + 7 * TILE] * qr + pt[j + 8 * TILE] * rr
    tx += ex_t - (qr * hz - rr * hy)
    ty += ey_t - (rr * hx - pr * hz)
    tz += ez_t - (pr * hy - qr * hx)
    v = C_JINV * TILE + l
    b0 = pt[v] * ex_t + pt[v + TILE] * ey_t + pt[v + 2 * TILE] * ez_t
    b1 = pt[v + 3 * TILE] * ex_t + pt[v + 4 * TILE] * ey_t + pt[v + 5 * TILE] * ez_t
    b2 = pt[v + 6 * TILE] * ex_t + pt[v + 7 * TILE] * ey_t + pt[v + 8 * TILE] * ez_t
    d10 = pt[v] * tx + pt[v + TILE] * ty + pt[v + 2 * TILE] * tz
    d11 = pt[v + 3 * TILE] * tx + pt[v + 4 * TILE] * ty + pt[v + 5 * TILE] * tz
    d12 = pt[v + 6 * TILE] * tx + pt[v + 7 * TILE] * ty + pt[v + 8 * TILE] * tz
    # quaternion kinematics dq/dt = q (x) (0, w) / 2
    d6 = 0.5 * (-qx * pr - qy * qr - qz * rr)
    d7 = 0.5 * (qw * pr + qy * rr - qz * qr)
    d8 = 0.5 * (qw * qr + qz * pr - qx * rr)
    d9 = 0.5 * (qw * rr + qx * qr - qy * pr)
    dx = (d0, d1, d2, d3, d4, d5, d6, d7, d8, d9, d10, d11, d12, od0, od1, od2, od3)
    return dx, (a0, a1, a2, b0, b1, b2)


@njit(cache=True, inline="always", error_model="numpy")
def _wind_update(i, rs, ds, dc):  # type: ignore[no-untyped-def]
    """Advance vehicle ``i``'s wind filters one step; return its NED wind (wx, wy, wz).

    Draws 5 normals (Dryden) and 3 normals (fan) per step when each is enabled, whether or
    not its output is switched on, so the draw order never depends on the scenario time.
    """
    wx = 0.0
    wy = 0.0
    wz = 0.0
    if dc[D_DRY_EN] > 0.5:
        s0, s1, s2, s3 = rs[i, 0], rs[i, 1], rs[i, 2], rs[i, 3]  # held in registers for 3 pairs
        n0, n1, s0, s1, s2, s3 = normal_pair_held(s0, s1, s2, s3)
        n2, n3, s0, s1, s2, s3 = normal_pair_held(s0, s1, s2, s3)
        n4, m0, s0, s1, s2, s3 = normal_pair_held(s0, s1, s2, s3)
        rs[i, 0] = s0
        rs[i, 1] = s1
        rs[i, 2] = s2
        rs[i, 3] = s3
        xu = dc[D_AU] * ds[i, 0] + dc[D_BU] * n0
        v1 = ds[i, 1]
        v2 = ds[i, 2]
        nv1 = dc[D_PHIV] * v1 + dc[D_PHIV + 1] * v2 + dc[D_LV] * n1
        nv2 = dc[D_PHIV + 2] * v1 + dc[D_PHIV + 3] * v2 + dc[D_LV + 1] * n1 + dc[D_LV + 2] * n2
        w1 = ds[i, 3]
        w2 = ds[i, 4]
        nw1 = dc[D_PHIW] * w1 + dc[D_PHIW + 1] * w2 + dc[D_LW] * n3
        nw2 = dc[D_PHIW + 2] * w1 + dc[D_PHIW + 3] * w2 + dc[D_LW + 1] * n3 + dc[D_LW + 2] * n4
        ds[i, 0] = xu
        ds[i, 1] = nv1
        ds[i, 2] = nv2
        ds[i, 3] = nw1
        ds[i, 4] = nw2
        if dc[D_DRY_ON] > 0.5:
            gu = xu
            gv = dc[D_CV] * nv1 + dc[D_CV + 1] * nv2
            gw = dc[D_CW] * nw1 + dc[D_CW + 1] * nw2
            wx = dc[D_MEAN] + dc[D_ROT] * gu + dc[D_ROT + 1] * gv + dc[D_ROT + 2] * gw
            wy = dc[D_MEAN + 1] + dc[D_ROT + 3] * gu + dc[D_ROT + 4] * gv + dc[D_ROT + 5] * gw
            wz = dc[D_MEAN + 2] + dc[D_ROT + 6] * gu + dc[D_ROT + 7] * gv + dc[D_ROT + 8] * gw
    if dc[D_FAN_EN] > 0.5:
        m0, m1 = normal_pair(rs, i)
        m2, m3 = normal_pair(rs, i)
        lvl = ds[i, S_FAN] + (dc[D_FAN_TARGET] - ds[i, S_FAN]) * (1.0 - dc[D_FAN_ASPIN])
        ds[i, S_FAN] = lvl
        a = dc[D_FAN_ATURB]
        b = dc[D_FAN_BTURB]
        t0 = a * ds[i, S_FANT] + b * m0
        t1 = a * ds[i, S_FANT + 1] + b * m1
        t2 = a * ds[i, S_FANT + 2] + b * m2
        ds[i, S_FANT] = t0
        ds[i, S_FANT + 1] = t1
        ds[i, S_FANT + 2] = t2
        sc = lvl / dc[D_FAN_NOM]
        wx += dc[D_FAN_DIR] * lvl + t0 * sc
        wy += dc[D_FAN_DIR + 1] * lvl + t1 * sc
        wz += dc[D_FAN_DIR + 2] * lvl + t2 * sc
    return wx, wy, wz


@njit(cache=True, error_model="numpy")
def init_wind_states(rs, ds, dc):  # type: ignore[no-untyped-def]
    """Draw every vehicle's filter states from their stationary distributions."""
    for i in range(ds.shape[0]):
        for k in range(NS):
            ds[i, k] = 0.0
        if dc[D_DRY_EN] > 0.5:
            n0 = std_normal(rs, i)
            n1 = std_normal(rs, i)
            n2 = std_normal(rs, i)
            n3 = std_normal(rs, i)
            n4 = std_normal(rs, i)
            ds[i, 0] = dc[D_SU0] * n0
            ds[i, 1] = dc[D_SV0] * n1
            ds[i, 2] = dc[D_SV0 + 1] * n1 + dc[D_SV0 + 2] * n2
            ds[i, 3] = dc[D_SW0] * n3
            ds[i, 4] = dc[D_SW0 + 1] * n3 + dc[D_SW0 + 2] * n4
        if dc[D_FAN_EN] > 0.5:
            for k in range(3):
                ds[i, S_FANT + k] = dc[D_FAN_SIG] * std_normal(rs, i)


@njit(cache=True, error_model="numpy")
def wind_only(rs, ds, dc, out):  # type: ignore[no-untyped-def]
    """Advance the wind of all vehicles (no rigid body) into ``out`` (N, 3), for standalone use."""
    for i in range(ds.shape[0]):
        wx, wy, wz = _wind_update(i, rs, ds, dc)
        out[i, 0] = wx
        out[i, 1] = wy
        out[i, 2] = wz


@njit(cache=True, error_model="numpy")
def _project_joint_limits(xi, p):  # type: ignore[no-untyped-def]
    """Inelastic hard stop of the rig: clamp roll/pitch, remove the outward Euler rate."""
    qw = xi[6]
    qx = xi[7]
    qy = xi[8]
    qz = xi[9]
    phi = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    st = 2.0 * (qw * qy - qz * qx)
    st = min(max(st, -1.0), 1.0)
    th = math.asin(st)
    psi = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    lr = p[C_LIM_R]
    lp = p[C_LIM_P]
    hit_r = 0
    hit_p = 0
    if phi > lr:
        phi = lr
        hit_r = 1
    elif phi < -lr:
        phi = -lr
        hit_r = -1
    if th > lp:
        th = lp
        hit_p = 1
    elif th < -lp:
        th = -lp
        hit_p = -1
    if hit_r == 0 and hit_p == 0:
        return
    cr = math.cos(0.5 * phi)
    sr = math.sin(0.5 * phi)
    cp = math.cos(0.5 * th)
    sp = math.sin(0.5 * th)
    cy = math.cos(0.5 * psi)
    sy = math.sin(0.5 * psi)
    xi[6] = cr * cp * cy + sr * sp * sy
    xi[7] = sr * cp * cy - cr * sp * sy
    xi[8] = cr * sp * cy + sr * cp * sy
    xi[9] = cr * cp * sy - sr * sp * cy
    # eq. (3): Euler rates from body rates, then back with the outward component removed
    pr = xi[10]
    qr = xi[11]
    rr = xi[12]
    sf = math.sin(phi)
    cf = math.cos(phi)
    ct = math.cos(th)
    tt = math.tan(th)
    phid = pr + sf * tt * qr + cf * tt * rr
    thd = cf * qr - sf * rr
    psid = (sf * qr + cf * rr) / ct
    if hit_r * phid > 0.0:
        phid = 0.0
    if hit_p * thd > 0.0:
        thd = 0.0
    sth = math.sin(th)
    xi[10] = phid - sth * psid
    xi[11] = cf * thd + sf * ct * psid
    xi[12] = -sf * thd + cf * ct * psid


@njit(cache=True, inline="always", error_model="numpy")
def _axpy(x, h, k):  # type: ignore[no-untyped-def]
    """x + h k for 17-tuples (the RK4 stage state)."""
    return (
        x[0] + h * k[0],
        x[1] + h * k[1],
        x[2] + h * k[2],
        x[3] + h * k[3],
        x[4] + h * k[4],
        x[5] + h * k[5],
        x[6] + h * k[6],
        x[7] + h * k[7],
        x[8] + h * k[8],
        x[9] + h * k[9],
        x[10] + h * k[10],
        x[11] + h * k[11],
        x[12] + h * k[12],
        x[13] + h * k[13],
        x[14] + h * k[14],
        x[15] + h * k[15],
        x[16] + h * k[16],
    )


@njit(cache=True, inline="always", error_model="numpy")
def _rk4_sum(x, s6, k1, k2, k3, k4):  # type: ignore[no-untyped-def]
    """x + dt/6 (k1 + 2 k2 + 2 k3 + k4) for 17-tuples. Every tuple index is a literal: an index
    passed in as a variable made numba spill the tuples to the stack and cost 4x in the lane loop."""
    return (
        x[0] + s6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        x[1] + s6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        x[2] + s6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        x[3] + s6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        x[4] + s6 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        x[5] + s6 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
        x[6] + s6 * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
        x[7] + s6 * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
        x[8] + s6 * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8]),
        x[9] + s6 * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9]),
        x[10] + s6 * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10]),
        x[11] + s6 * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11]),
        x[12] + s6 * (k1[12] + 2.0 * k2[12] + 2.0 * k3[12] + k4[12]),
        x[13] + s6 * (k1[13] + 2.0 * k2[13] + 2.0 * k3[13] + k4[13]),
        x[14] + s6 * (k1[14] + 2.0 * k2[14] + 2.0 * k3[14] + k4[14]),
        x[15] + s6 * (k1[15] + 2.0 * k2[15] + 2.0 * k3[15] + k4[15]),
        x[16] + s6 * (k1[16] + 2.0 * k2[16] + 2.0 * k3[16] + k4[16]),
    )


@njit(cache=True, inline="always", error_model="numpy")
def _rk4_lane(t, pt, l, dt, rig):  # type: ignore[no-untyped-def]
    """One RK4 step of tile lane ``l`` under its held command and wind, then the constraints
    every lane shares (unit quaternion, rotor-speed range); all in registers, no branches."""
    x = (
        t[l],
        t[TILE + l],
        t[2 * TILE + l],
        t[3 * TILE + l],
        t[4 * TILE + l],
        t[5 * TILE + l],
        t[6 * TILE + l],
        t[7 * TILE + l],
        t[8 * TILE + l],
        t[9 * TILE + l],
        t[10 * TILE + l],
        t[11 * TILE + l],
        t[12 * TILE + l],
        t[13 * TILE + l],
        t[14 * TILE + l],
        t[15 * TILE + l],
        t[16 * TILE + l],
    )
    c0 = t[T_CMD * TILE + l]
    c1 = t[(T_CMD + 1) * TILE + l]
    c2 = t[(T_CMD + 2) * TILE + l]
    c3 = t[(T_CMD + 3) * TILE + l]
    wx = t[T_WIND * TILE + l]
    wy = t[(T_WIND + 1) * TILE + l]
    wz = t[(T_WIND + 2) * TILE + l]
    h = 0.5 * dt
    k1, e = _deriv(x, c0, c1, c2, c3, wx, wy, wz, pt, l, rig)
    k2, _ = _deriv(_axpy(x, h, k1), c0, c1, c2, c3, wx, wy, wz, pt, l, rig)
    k3, _ = _deriv(_axpy(x, h, k2), c0, c1, c2, c3, wx, wy, wz, pt, l, rig)
    k4, _ = _deriv(_axpy(x, dt, k3), c0, c1, c2, c3, wx, wy, wz, pt, l, rig)
    t[(T_EXT + 0) * TILE + l] = e[0]
    t[(T_EXT + 1) * TILE + l] = e[1]
    t[(T_EXT + 2) * TILE + l] = e[2]
    t[(T_EXT + 3) * TILE + l] = e[3]
    t[(T_EXT + 4) * TILE + l] = e[4]
    t[(T_EXT + 5) * TILE + l] = e[5]
    y = _rk4_sum(x, dt / 6.0, k1, k2, k3, k4)
    t[0 * TILE + l] = y[0]
    t[1 * TILE + l] = y[1]
    t[2 * TILE + l] = y[2]
    t[3 * TILE + l] = y[3]
    t[4 * TILE + l] = y[4]
    t[5 * TILE + l] = y[5]
    qn = math.sqrt(y[6] * y[6] + y[7] * y[7] + y[8] * y[8] + y[9] * y[9])
    # normalise when 0 < |q| < inf; x / 1 == x exactly. (qn * 0 == 0 tests finiteness: LLVM's
    # vectoriser cannot widen the is.fpclass intrinsic that math.isfinite becomes.)
    d = qn if (qn > 0.0) & (qn * 0.0 == 0.0) else 1.0
    t[6 * TILE + l] = y[6] / d
    t[7 * TILE + l] = y[7] / d
    t[8 * TILE + l] = y[8] / d
    t[9 * TILE + l] = y[9] / d
    t[10 * TILE + l] = y[10]
    t[11 * TILE + l] = y[11]
    t[12 * TILE + l] = y[12]
    lo = pt[C_WMIN * TILE + l]
    hi = pt[C_WMAX * TILE + l]
    t[13 * TILE + l] = _clamp(y[13], lo, hi)
    t[14 * TILE + l] = _clamp(y[14], lo, hi)
    t[15 * TILE + l] = _clamp(y[15], lo, hi)
    t[16 * TILE + l] = _clamp(y[16], lo, hi)


@njit(cache=True, error_model="numpy")
def _rk4_tile_free(t, pt, dt):  # type: ignore[no-untyped-def]
    """RK4 of a free-flight tile: all TILE lanes, vectorised."""
    for l in range(TILE):
        _rk4_lane(t, pt, l, dt, False)


@njit(cache=True, error_model="numpy")
def _rk4_tile_rig(t, pt, dt, lanes):  # type: ignore[no-untyped-def]
    """RK4 of a rig tile: the rig's dynamics call ``tanh`` (no vector version without a vector
    math library), so the loop stays scalar and runs only the ``lanes`` that hold a vehicle."""
    for l in range(lanes):
        _rk4_lane(t, pt, l, dt, True)


def tile_scratch(n: int) -> np.ndarray:
    """Zeroed scratch of the batched step for ``n`` vehicles: one row of ``TILE_W`` per tile."""
    return np.zeros(((n + TILE - 1) // TILE, TILE_W))


@njit(cache=True, error_model="numpy")
def pack_params(P, scr):  # type: ignore[no-untyped-def]
    """Copy the (N, NP) parameter rows into each tile's lane-major block of ``scr``; lanes past
    the last vehicle repeat it (they are computed and thrown away)."""
    n = P.shape[0]
    for k in range(scr.shape[0]):
        pt = scr[k, TP_OFF : TP_OFF + NP * TILE]
        for l in range(TILE):
            i = min(k * TILE + l, n - 1)
            for c in range(NP):
                pt[c * TILE + l] = P[i, c]


@njit(cache=True, inline="always", error_model="numpy")
def _mix_lane(t, pt, l):  # type: ignore[no-untyped-def]
    """Inverse mixer of lane ``l``: the held control rows -> command, saturation, validity rows."""
    w0, w1, w2, w3, sat, inv = _inverse_mix(
        t[T_U * TILE + l],
        t[(T_U + 1) * TILE + l],
        t[(T_U + 2) * TILE + l],
        t[(T_U + 3) * TILE + l],
        pt[C_CT * TILE + l],
        pt[C_ARM * TILE + l],
        pt[C_CD * TILE + l],
        pt[C_WMIN * TILE + l],
        pt[C_WMAX * TILE + l],
    )
    t[T_CMD * TILE + l] = w0
    t[(T_CMD + 1) * TILE + l] = w1
    t[(T_CMD + 2) * TILE + l] = w2
    t[(T_CMD + 3) * TILE + l] = w3
    t[T_SAT * TILE + l] = 1.0 if sat else 0.0
    t[T_INV * TILE + l] = 1.0 if inv else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _tile_steps(k, x, u, P, dt, rig, rs, ds, dc, scr, steps, cmd, b3, flags):  # type: ignore[no-untyped-def]
    """``steps`` ZOH steps of the vehicles of tile ``k`` under their held ``u``.

    Once per call, the inverse mixer of every lane (the command is held, so is its mix);
    per sub-step, each vehicle's wind (scalar: rejection draws), the tile's RK4 (vectorised
    across lanes), then the rig's joint stops (scalar). Outputs (of the last sub-step): ``cmd``
    rotor commands, ``b3[0]`` wind, ``b3[1]`` injected acceleration, ``b3[2]`` injected angular
    acceleration; ``flags[0]`` saturated, ``flags[1]`` invalid command.
    """
    n = x.shape[0]
    i0 = k * TILE
    nl = min(TILE, n - i0)
    w = scr[k]
    t = w[: NT * TILE]
    pt = w[TP_OFF : TP_OFF + NP * TILE]
    xi = w[TX_OFF : TX_OFF + 17]
    for l in range(TILE):  # lanes past the last vehicle repeat it
        i = i0 + min(l, nl - 1)
        for j in range(17):
            t[j * TILE + l] = x[i, j]
        for j in range(4):
            t[(T_U + j) * TILE + l] = u[i, j]
    for l in range(TILE):
        _mix_lane(t, pt, l)
    for _ in range(steps):
        for l in range(TILE):
            if pt[C_ITAU * TILE + l] == 0.0:  # ideal motors: the rotors run at the command
                for j in range(4):
                    t[(13 + j) * TILE + l] = t[(T_CMD + j) * TILE + l]
        for l in range(nl):
            wx, wy, wz = _wind_update(i0 + l, rs, ds, dc)
            t[T_WIND * TILE + l] = wx
            t[(T_WIND + 1) * TILE + l] = wy
            t[(T_WIND + 2) * TILE + l] = wz
        for l in range(nl, TILE):
            for j in range(T_WIND, T_WIND + 3):
                t[j * TILE + l] = t[j * TILE + nl - 1]
        if rig:  # the RK4, then the joint stops (scalar)
            _rk4_tile_rig(t, pt, dt, nl)
            for l in range(nl):
                for j in range(6):
                    xi[j] = 0.0
                for j in range(6, 17):
                    xi[j] = t[j * TILE + l]
                _project_joint_limits(xi, P[i0 + l])
                for j in range(17):
                    t[j * TILE + l] = xi[j]
        else:
            _rk4_tile_free(t, pt, dt)
    for l in range(nl):
        i = i0 + l
        for j in range(17):
            x[i, j] = t[j * TILE + l]
        if t[T_SAT * TILE + l] > 0.5:  # OR-ed: a step split at a disturbance switch calls twice
            flags[0, i] = True
        flags[1, i] = t[T_INV * TILE + l] > 0.5
        for j in range(4):
            cmd[i, j] = t[(T_CMD + j) * TILE + l]
        for j in range(3):
            b3[0, i, j] = t[(T_WIND + j) * TILE + l]
            b3[1, i, j] = t[(T_EXT + j) * TILE + l]
            b3[2, i, j] = t[(T_EXT + 3 + j) * TILE + l]


# The batched step's four entries: free flight or the rig, one thread or many. ``rig`` is a
# constant in each, so numba prunes the other plant's branches of the inlined tile step before
# typing them, and a process compiles only the RK4 it flies (the RK4 lanes are most of a cold
# start's compile: a sim-only plant node or emulator no longer compiles the rig's, nor the rig's
# the free flight's). Same arithmetic as one entry with a run-time flag: same bits.
@njit(cache=True, error_model="numpy")
def step_serial(x, u, P, dt, rs, ds, dc, scr, steps, cmd, b3, flags):  # type: ignore[no-untyped-def]
    """``steps`` free-flight plant steps of every vehicle; ``scr`` from :func:`tile_scratch`,
    parameters packed by :func:`pack_params` from the same ``P``."""
    for k in range(scr.shape[0]):
        _tile_steps(k, x, u, P, dt, False, rs, ds, dc, scr, steps, cmd, b3, flags)


@njit(cache=True, error_model="numpy")
def step_serial_rig(x, u, P, dt, rs, ds, dc, scr, steps, cmd, b3, flags):  # type: ignore[no-untyped-def]
    """:func:`step_serial` of the 3-DoF rig (joint friction and stops)."""
    for k in range(scr.shape[0]):
        _tile_steps(k, x, u, P, dt, True, rs, ds, dc, scr, steps, cmd, b3, flags)


@njit(cache=True, parallel=True, error_model="numpy")
def step_parallel(x, u, P, dt, rs, ds, dc, scr, steps, cmd, b3, flags):  # type: ignore[no-untyped-def]
    """Multi-threaded :func:`step_serial` (same results, bit for bit: tiles are independent)."""
    for k in prange(scr.shape[0]):
        _tile_steps(k, x, u, P, dt, False, rs, ds, dc, scr, steps, cmd, b3, flags)


@njit(cache=True, parallel=True, error_model="numpy")
def step_parallel_rig(x, u, P, dt, rs, ds, dc, scr, steps, cmd, b3, flags):  # type: ignore[no-untyped-def]
    """Multi-threaded :func:`step_serial_rig`."""
    for k in prange(scr.shape[0]):
        _tile_steps(k, x, u, P, dt, True, rs, ds, dc, scr, steps, cmd, b3, flags)


def step_kernel(*, rig: bool, parallel: bool) -> Any:
    """The batched step's entry for the rig or free flight, on one thread or many."""
    if rig:
        return step_parallel_rig if parallel else step_serial_rig
    return step_parallel if parallel else step_serial


@njit(cache=True, error_model="numpy")
def forward_mix(omega, P, out):  # type: ignore[no-untyped-def]
    """(N, 4) rotor speeds -> (N, 4) (u_z, u_phi, u_theta, u_psi), eqs. (7)-(9)."""
    for i in range(omega.shape[0]):
        p = P[i]
        a, b, c, d = _mix(omega[i, 0], omega[i, 1], omega[i, 2], omega[i, 3], p[C_CT], p[C_ARM], p[C_CD])
        out[i, 0] = a
        out[i, 1] = b
        out[i, 2] = c
        out[i, 3] = d


@njit(cache=True, error_model="numpy")
def inverse_mix_batch(u, P, cmd, flags):  # type: ignore[no-untyped-def]
    """(N, 4) controls -> (N, 4) rotor-speed commands; flags[:, 0] saturated, [:, 1] invalid."""
    for i in range(u.shape[0]):
        p = P[i]
        w0, w1, w2, w3, sat, inv = _inverse_mix(
            u[i, 0], u[i, 1], u[i, 2], u[i, 3], p[C_CT], p[C_ARM], p[C_CD], p[C_WMIN], p[C_WMAX]
        )
        cmd[i, 0] = w0
        cmd[i, 1] = w1
        cmd[i, 2] = w2
        cmd[i, 3] = w3
        flags[i, 0] = sat
        flags[i, 1] = inv


# ---- sensors ----
SC_MODE = 0  # 0: seed rand() uniform (0, 1); 1: zero-mean Gaussian
SC_BIAS = 1  # gyro bias (3) [rad/s]
SC_GSD = 4  # gyro N_sd [rad/s]
SC_ESD = 5  # Euler noise std [rad]
SC_EXY = 6  # position error xi_e, horizontal [m]
SC_EZ = 7  # position error xi_e, vertical [m]
NSC = 8


@njit(cache=True, inline="always", error_model="numpy")
def _noise(rs, i, mode):  # type: ignore[no-untyped-def]
    if mode == 0:
        return uniform01(rs, i)
    return std_normal(rs, i)


@njit(cache=True, inline="always", error_model="numpy")
def _noise3(rs, i, mode, scale):  # type: ignore[no-untyped-def]
    """Three variates of ``mode``; where ``scale`` is 0 (the model off) the stream advances by the
    same draws without their arithmetic (a uniform takes one 64-bit draw, a normal two) and the
    variates are 0: the term ``scale * v`` they feed was a zero before too (of either sign; the
    pinned metrics are unchanged)."""
    if scale != 0.0:
        return _noise(rs, i, mode), _noise(rs, i, mode), _noise(rs, i, mode)
    for _ in range(3 if mode == 0 else 6):
        next_u64(rs, i)
    return 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy")
def sensor_sample(x, rs, cfg, fresh_xy, fresh_z, held, out, flags):  # type: ignore[no-untyped-def]
    """Seed Sec. 4.1.2(b) measurement models; 9 draws per vehicle per call (fixed order), none
    with ideal sensors (every noise scale 0); a model whose scale is 0 advances the stream without
    computing its variates (:func:`_noise3`).

    Writes ``out[0]`` the held position (a copy of ``held`` after the update), ``out[1]`` the
    Euler angles, ``out[2]`` the gyro rates, each (N, 3), and ``flags`` (3, N): fresh position,
    fresh x/y, fresh z.
    """
    held_out = out[0]
    euler = out[1]
    rates = out[2]
    any_fresh = fresh_xy or fresh_z
    mode = int(cfg[SC_MODE])
    gsd = cfg[SC_GSD]
    esd = cfg[SC_ESD]
    psd = max(cfg[SC_EXY], cfg[SC_EZ])
    # ideal sensors draw nothing: the streams are the sensors' own and the noise is fixed for a run
    drawn = gsd != 0.0 or esd != 0.0 or psd != 0.0
    g0 = g1 = g2 = e0 = e1 = e2 = p0 = p1 = p2 = 0.0
    for i in range(x.shape[0]):
        if drawn:
            g0, g1, g2 = _noise3(rs, i, mode, gsd)
            e0, e1, e2 = _noise3(rs, i, 1, esd)
            p0, p1, p2 = _noise3(rs, i, mode, psd)
        rates[i, 0] = x[i, 10] + cfg[SC_BIAS] + gsd * g0
        rates[i, 1] = x[i, 11] + cfg[SC_BIAS + 1] + gsd * g1
        rates[i, 2] = x[i, 12] + cfg[SC_BIAS + 2] + gsd * g2
        qw = x[i, 6]
        qx = x[i, 7]
        qy = x[i, 8]
        qz = x[i, 9]
        phi = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        st = min(max(2.0 * (qw * qy - qz * qx), -1.0), 1.0)
        th = math.asin(st)
        psi = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        euler[i, 0] = mod_two_pi(phi + esd * e0 + math.pi) - math.pi
        euler[i, 1] = min(max(th + esd * e1, -0.5 * math.pi), 0.5 * math.pi)
        euler[i, 2] = mod_two_pi(psi + esd * e2 + math.pi) - math.pi
        if fresh_xy:
            held[i, 0] = x[i, 0] + cfg[SC_EXY] * p0
            held[i, 1] = x[i, 1] + cfg[SC_EXY] * p1
        if fresh_z:
            held[i, 2] = x[i, 2] + cfg[SC_EZ] * p2
        for j in range(3):
            held_out[i, j] = held[i, j]
        flags[0, i] = any_fresh
        flags[1, i] = fresh_xy
        flags[2, i] = fresh_z

"""Jitted kernels of the plant: inverse mixer, wind shaping filters, rigid-body RK4, sensors.

Internal module: the typed API is in ``quadrotor.py``, ``rig.py``, ``disturbances.py``,
``sensors.py``. All kernels take per-vehicle parameter rows ``P[i]`` (layout ``C_*``), so
every vehicle of a batch may have its own parameters. No fastmath (bit reproducibility).
Equation numbers refer to the seed paper (Sec. 2.2.1).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from plant._rng import normal_pair, std_normal, uniform01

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

# ---- per-vehicle step outputs ----
O_CMD = 0  # rotor speed commands (4)
O_WIND = 4  # wind NED (3)
O_DACC = 7  # injected external acceleration NED (3)
O_DANG = 10  # injected external angular acceleration body (3)
O_SAT = 13
O_INVALID = 14
NO = 16
SCRATCH_W = 23  # width of a scratch row (derivative + truth outputs; >= NO)
SCRATCH_ROWS = 5  # k1, k2, k3, k4, RK4 stage state

# rotor signs (plant/params.py): roll, pitch, yaw rows of eq. (9), spin directions
_SR = (-1.0, 1.0, 1.0, -1.0)
_SP = (1.0, -1.0, 1.0, -1.0)


@njit(cache=True, error_model="numpy")
def inverse_mix(uz, ux, uy, uw, p, cmd):  # type: ignore[no-untyped-def]
    """Eq. (9) inverted into rotor-speed commands ``cmd`` (4,); returns (saturated, invalid).

    Priority when the request is outside [W_min^2, W_max^2]: roll/pitch first (scaled only
    if their spread alone exceeds the range), then collective thrust (shifted), then yaw
    (scaled by the largest feasible factor in [0, 1]). Non-finite input: all rotors idle.
    """
    ct = p[C_CT]
    lo = p[C_WMIN] * p[C_WMIN]
    hi = p[C_WMAX] * p[C_WMAX]
    if not (math.isfinite(uz) and math.isfinite(ux) and math.isfinite(uy) and math.isfinite(uw)):
        for j in range(4):
            cmd[j] = p[C_WMIN]
        return False, True
    kl = 1.0 / (4.0 * p[C_ARM] * ct)
    ky = 1.0 / (4.0 * p[C_CD])
    c = uz / (4.0 * ct)
    r0 = kl * (-ux + uy)
    r1 = kl * (ux - uy)
    r2 = kl * (ux + uy)
    r3 = kl * (-ux - uy)
    y0 = -ky * uw
    y1 = -ky * uw
    y2 = ky * uw
    y3 = ky * uw
    sat = False
    rmax = max(max(r0, r1), max(r2, r3))
    rmin = min(min(r0, r1), min(r2, r3))
    span = hi - lo
    if rmax - rmin > span:
        s = span / (rmax - rmin)
        r0 *= s
        r1 *= s
        r2 *= s
        r3 *= s
        c = 0.5 * (lo + hi) - 0.5 * (rmax + rmin) * s
        sat = True
    elif c + rmin < lo:
        c = lo - rmin
        sat = True
    elif c + rmax > hi:
        c = hi - rmax
        sat = True
    k = 1.0
    for a, y in ((c + r0, y0), (c + r1, y1), (c + r2, y2), (c + r3, y3)):
        if y > 0.0:
            k = min(k, (hi - a) / y)
        elif y < 0.0:
            k = min(k, (lo - a) / y)
    if k < 1.0:
        sat = True
        k = max(k, 0.0)
    w0 = min(max(c + r0 + k * y0, lo), hi)
    w1 = min(max(c + r1 + k * y1, lo), hi)
    w2 = min(max(c + r2 + k * y2, lo), hi)
    w3 = min(max(c + r3 + k * y3, lo), hi)
    cmd[0] = math.sqrt(w0)
    cmd[1] = math.sqrt(w1)
    cmd[2] = math.sqrt(w2)
    cmd[3] = math.sqrt(w3)
    return sat, False


@njit(cache=True, inline="always", error_model="numpy")
def _mix(o0, o1, o2, o3, p):  # type: ignore[no-untyped-def]
    """Eqs. (7)-(9): (u_z, u_phi, u_theta, u_psi) from rotor speeds."""
    s0 = o0 * o0
    s1 = o1 * o1
    s2 = o2 * o2
    s3 = o3 * o3
    ct = p[C_CT]
    la = p[C_ARM] * ct
    return (
        ct * (s0 + s1 + s2 + s3),
        la * (-s0 + s1 + s2 - s3),
        la * (s0 - s1 + s2 - s3),
        p[C_CD] * (-s0 - s1 + s2 + s3),
    )


@njit(cache=True, error_model="numpy")
def _deriv(x, c0, c1, c2, c3, p, wx, wy, wz, rig, dx):  # type: ignore[no-untyped-def]
    """dx/dt of one vehicle (eqs. (4)-(9), quaternion kinematics instead of (2)-(3)).

    ``dx`` has >= 23 slots: [0:17] the derivative, [17:20] external acceleration NED
    (wind force / m), [20:23] external angular acceleration J^-1 tau_ext (truth outputs).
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
    thrust, tx, ty, tz = _mix(o0, o1, o2, o3, p)
    itau = p[C_ITAU]
    od0 = (c0 - o0) * itau
    od1 = (c1 - o1) * itau
    od2 = (c2 - o2) * itau
    od3 = (c3 - o3) * itau
    # eq. (6) gyroscopic torque -w x (J_r sum s_i W_i e_z), spin signs (+,+,-,-), and the
    # reaction to rotor acceleration -J_r sum s_i dW_i/dt about body z
    jr = p[C_JR]
    h = jr * (o0 + o1 - o2 - o3)
    tx += -qr * h
    ty += pr * h
    tz += -jr * (od0 + od1 - od2 - od3)
    # eq. (6) aerodynamic friction torque, sign-preserving on body rates
    tx -= p[C_CA] * pr * abs(pr)
    ty -= p[C_CA + 1] * qr * abs(qr)
    tz -= p[C_CA + 2] * rr * abs(rr)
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
    fx = -p[C_KD] * ex * abs(ex)
    fy = -p[C_KD + 1] * ey * abs(ey)
    fz = -p[C_KD + 2] * ez * abs(ez)
    fbx = r00 * fx + r10 * fy + r20 * fz
    fby = r01 * fx + r11 * fy + r21 * fz
    fbz = r02 * fx + r12 * fy + r22 * fz
    # external torques (truth outputs dx[20:23]): wind force at the aerodynamic centre
    ax = p[C_RA]
    ay = p[C_RA + 1]
    az = p[C_RA + 2]
    ex_t = ay * fbz - az * fby
    ey_t = az * fbx - ax * fbz
    ez_t = ax * fby - ay * fbx
    g = p[C_G]
    im = p[C_IMASS]
    if rig:
        gbx = r20 * g
        gby = r21 * g
        gbz = r22 * g
        mx = p[C_MR]
        my = p[C_MR + 1]
        mz = p[C_MR + 2]
        ex_t += my * gbz - mz * gby
        ey_t += mz * gbx - mx * gbz
        ez_t += mx * gby - my * gbx
        bv = p[C_BV]
        cc = p[C_CC]
        iws = p[C_IWS]
        ex_t -= bv * pr + cc * math.tanh(pr * iws)
        ey_t -= bv * qr + cc * math.tanh(qr * iws)
        ez_t -= bv * rr + cc * math.tanh(rr * iws)
        for k in range(6):
            dx[k] = 0.0
        dx[17] = 0.0
        dx[18] = 0.0
        dx[19] = 0.0
    else:
        # thrust acts at the rotor-plane centre; a payload moves the CoG by r_c
        ex_t += p[C_RC + 1] * thrust
        ey_t -= p[C_RC] * thrust
        dx[17] = fx * im
        dx[18] = fy * im
        dx[19] = fz * im
        dx[0] = vx
        dx[1] = vy
        dx[2] = vz
        # eq. (4)-(5): m a = R (0, 0, -u_z) + (0, 0, m g) - K_a v + d
        dx[3] = (-r02 * thrust + fx - p[C_KA] * vx) * im
        dx[4] = (-r12 * thrust + fy - p[C_KA + 1] * vy) * im
        dx[5] = (-r22 * thrust + fz - p[C_KA + 2] * vz) * im + g
    # eq. (4) second line: J dw/dt = -w x J w + tau
    hx = p[C_J] * pr + p[C_J + 1] * qr + p[C_J + 2] * rr
    hy = p[C_J + 3] * pr + p[C_J + 4] * qr + p[C_J + 5] * rr
    hz = p[C_J + 6] * pr + p[C_J + 7] * qr + p[C_J + 8] * rr
    tx += ex_t - (qr * hz - rr * hy)
    ty += ey_t - (rr * hx - pr * hz)
    tz += ez_t - (pr * hy - qr * hx)
    dx[20] = p[C_JINV] * ex_t + p[C_JINV + 1] * ey_t + p[C_JINV + 2] * ez_t
    dx[21] = p[C_JINV + 3] * ex_t + p[C_JINV + 4] * ey_t + p[C_JINV + 5] * ez_t
    dx[22] = p[C_JINV + 6] * ex_t + p[C_JINV + 7] * ey_t + p[C_JINV + 8] * ez_t
    dx[10] = p[C_JINV] * tx + p[C_JINV + 1] * ty + p[C_JINV + 2] * tz
    dx[11] = p[C_JINV + 3] * tx + p[C_JINV + 4] * ty + p[C_JINV + 5] * tz
    dx[12] = p[C_JINV + 6] * tx + p[C_JINV + 7] * ty + p[C_JINV + 8] * tz
    # quaternion kinematics dq/dt = q (x) (0, w) / 2
    dx[6] = 0.5 * (-qx * pr - qy * qr - qz * rr)
    dx[7] = 0.5 * (qw * pr + qy * rr - qz * qr)
    dx[8] = 0.5 * (qw * qr + qz * pr - qx * rr)
    dx[9] = 0.5 * (qw * rr + qx * qr - qy * pr)
    dx[13] = od0
    dx[14] = od1
    dx[15] = od2
    dx[16] = od3


@njit(cache=True, error_model="numpy")
def _wind_update(i, rs, ds, dc, out):  # type: ignore[no-untyped-def]
    """Advance vehicle ``i``'s wind filters one step; write the NED wind into ``out[O_WIND:]``.

    Draws 5 normals (Dryden) and 3 normals (fan) per step when each is enabled, whether or
    not its output is switched on, so the draw order never depends on the scenario time.
    """
    wx = 0.0
    wy = 0.0
    wz = 0.0
    if dc[D_DRY_EN] > 0.5:
        n0, n1 = normal_pair(rs, i)
        n2, n3 = normal_pair(rs, i)
        n4, m0 = normal_pair(rs, i)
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
    out[O_WIND] = wx
    out[O_WIND + 1] = wy
    out[O_WIND + 2] = wz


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
    """Advance the wind of all vehicles (no rigid body), for standalone use and tests."""
    for i in range(ds.shape[0]):
        _wind_update(i, rs, ds, dc, out[i])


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


@njit(cache=True, error_model="numpy")
def _vehicle_step(i, x, u, P, dt, rig, rs, ds, dc, scr, o):  # type: ignore[no-untyped-def]
    """One ZOH step of vehicle ``i``: inverse mixer, wind, truth outputs, RK4, constraints.

    ``o`` is the vehicle's output record (layout ``O_*``), overwritten.
    """
    p = P[i]
    sat, invalid = inverse_mix(u[i, 0], u[i, 1], u[i, 2], u[i, 3], p, o)
    o[O_SAT] = 1.0 if sat else 0.0
    o[O_INVALID] = 1.0 if invalid else 0.0
    _wind_update(i, rs, ds, dc, o)
    wx = o[O_WIND]
    wy = o[O_WIND + 1]
    wz = o[O_WIND + 2]
    xi = x[i]
    c0 = o[O_CMD]
    c1 = o[O_CMD + 1]
    c2 = o[O_CMD + 2]
    c3 = o[O_CMD + 3]
    if p[C_ITAU] == 0.0:  # ideal motors: the rotors run at the command (1/tau = 0 holds them there)
        xi[13] = c0
        xi[14] = c1
        xi[15] = c2
        xi[16] = c3
    k1 = scr[i, 0]
    k2 = scr[i, 1]
    k3 = scr[i, 2]
    k4 = scr[i, 3]
    xt = scr[i, 4]
    n = xi.shape[0]
    _deriv(xi, c0, c1, c2, c3, p, wx, wy, wz, rig, k1)
    for j in range(6):
        o[O_DACC + j] = k1[17 + j]
    h = 0.5 * dt
    for j in range(n):
        xt[j] = xi[j] + h * k1[j]
    _deriv(xt, c0, c1, c2, c3, p, wx, wy, wz, rig, k2)
    for j in range(n):
        xt[j] = xi[j] + h * k2[j]
    _deriv(xt, c0, c1, c2, c3, p, wx, wy, wz, rig, k3)
    for j in range(n):
        xt[j] = xi[j] + dt * k3[j]
    _deriv(xt, c0, c1, c2, c3, p, wx, wy, wz, rig, k4)
    s6 = dt / 6.0
    for j in range(n):
        xi[j] = xi[j] + s6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    qn = math.sqrt(xi[6] * xi[6] + xi[7] * xi[7] + xi[8] * xi[8] + xi[9] * xi[9])
    if qn > 0.0 and math.isfinite(qn):
        for j in range(6, 10):
            xi[j] = xi[j] / qn
    for j in range(13, 17):
        xi[j] = min(max(xi[j], p[C_WMIN]), p[C_WMAX])
    if rig:
        for j in range(6):
            xi[j] = 0.0
        _project_joint_limits(xi, p)


@njit(cache=True, inline="always", error_model="numpy")
def _vehicle_steps(i, x, u, P, dt, rig, rs, ds, dc, scr, out, steps, cmd, b3, flags):  # type: ignore[no-untyped-def]
    """``steps`` ZOH steps of vehicle ``i`` under the held ``u[i]``; vehicles are independent,
    so running one vehicle's sub-steps back to back equals ``steps`` sweeps over the batch.

    Outputs (of the last sub-step): ``cmd[i]`` rotor commands, ``b3[0, i]`` wind,
    ``b3[1, i]`` injected acceleration, ``b3[2, i]`` injected angular acceleration,
    ``flags[1, i]`` invalid command; ``flags[0, i]`` is OR-ed with every sub-step's saturation.
    """
    o = out[i]
    sat = False
    for _ in range(steps):
        _vehicle_step(i, x, u, P, dt, rig, rs, ds, dc, scr, o)
        if o[O_SAT] > 0.5:
            sat = True
    if sat:
        flags[0, i] = True
    flags[1, i] = o[O_INVALID] > 0.5
    for j in range(4):
        cmd[i, j] = o[O_CMD + j]
    for j in range(3):
        b3[0, i, j] = o[O_WIND + j]
        b3[1, i, j] = o[O_DACC + j]
        b3[2, i, j] = o[O_DANG + j]


@njit(cache=True, error_model="numpy")
def step_serial(x, u, P, dt, rig, rs, ds, dc, scr, steps, cmd, b3, flags):  # type: ignore[no-untyped-def]
    """``steps`` plant steps of every vehicle (``scr``: (N, SCRATCH_ROWS, SCRATCH_W) scratch)."""
    out = np.empty((x.shape[0], NO))
    for i in range(x.shape[0]):
        _vehicle_steps(i, x, u, P, dt, rig, rs, ds, dc, scr, out, steps, cmd, b3, flags)


@njit(cache=True, parallel=True, error_model="numpy")
def step_parallel(x, u, P, dt, rig, rs, ds, dc, scr, steps, cmd, b3, flags):  # type: ignore[no-untyped-def]
    """Multi-threaded :func:`step_serial` (same results, bit for bit)."""
    out = np.empty((x.shape[0], NO))
    for i in prange(x.shape[0]):
        _vehicle_steps(i, x, u, P, dt, rig, rs, ds, dc, scr, out, steps, cmd, b3, flags)


@njit(cache=True, error_model="numpy")
def forward_mix(omega, P, out):  # type: ignore[no-untyped-def]
    """(N, 4) rotor speeds -> (N, 4) (u_z, u_phi, u_theta, u_psi), eqs. (7)-(9)."""
    for i in range(omega.shape[0]):
        a, b, c, d = _mix(omega[i, 0], omega[i, 1], omega[i, 2], omega[i, 3], P[i])
        out[i, 0] = a
        out[i, 1] = b
        out[i, 2] = c
        out[i, 3] = d


@njit(cache=True, error_model="numpy")
def inverse_mix_batch(u, P, cmd, flags):  # type: ignore[no-untyped-def]
    """(N, 4) controls -> (N, 4) rotor-speed commands; flags[:, 0] saturated, [:, 1] invalid."""
    for i in range(u.shape[0]):
        sat, inv = inverse_mix(u[i, 0], u[i, 1], u[i, 2], u[i, 3], P[i], cmd[i])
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


@njit(cache=True, error_model="numpy")
def sensor_sample(x, rs, cfg, fresh_xy, fresh_z, held, out, flags):  # type: ignore[no-untyped-def]
    """Seed Sec. 4.1.2(b) measurement models; 9 draws per vehicle per call (fixed order).

    Writes ``out[0]`` the held position (a copy of ``held`` after the update), ``out[1]`` the
    Euler angles, ``out[2]`` the gyro rates, each (N, 3), and ``flags`` (3, N): fresh position,
    fresh x/y, fresh z.
    """
    held_out = out[0]
    euler = out[1]
    rates = out[2]
    any_fresh = fresh_xy or fresh_z
    mode = int(cfg[SC_MODE])
    two_pi = 2.0 * math.pi
    for i in range(x.shape[0]):
        g0 = _noise(rs, i, mode)
        g1 = _noise(rs, i, mode)
        g2 = _noise(rs, i, mode)
        e0 = std_normal(rs, i)
        e1 = std_normal(rs, i)
        e2 = std_normal(rs, i)
        p0 = _noise(rs, i, mode)
        p1 = _noise(rs, i, mode)
        p2 = _noise(rs, i, mode)
        sd = cfg[SC_GSD]
        rates[i, 0] = x[i, 10] + cfg[SC_BIAS] + sd * g0
        rates[i, 1] = x[i, 11] + cfg[SC_BIAS + 1] + sd * g1
        rates[i, 2] = x[i, 12] + cfg[SC_BIAS + 2] + sd * g2
        qw = x[i, 6]
        qx = x[i, 7]
        qy = x[i, 8]
        qz = x[i, 9]
        phi = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        st = min(max(2.0 * (qw * qy - qz * qx), -1.0), 1.0)
        th = math.asin(st)
        psi = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        esd = cfg[SC_ESD]
        euler[i, 0] = (phi + esd * e0 + math.pi) % two_pi - math.pi
        euler[i, 1] = min(max(th + esd * e1, -0.5 * math.pi), 0.5 * math.pi)
        euler[i, 2] = (psi + esd * e2 + math.pi) % two_pi - math.pi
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

"""Jitted cores of every control law, vectorised over N vehicles (pure maths, no clock, no I/O).

One cascade kernel (:func:`cascade_step`) serves every law: position loop -> thrust and
tilt extraction (seed §3.2.2, after (73)) -> attitude loop, with the law chosen per loop by
an integer id. Each law's per-axis core is written ONCE here and called for position and
attitude alike. The typed Python wrappers live in :mod:`controller.cascade`.

Packed parameter array ``P`` (rows x ``PW`` columns, float64):

* rows 0-2: position law, one row per axis x, y, z (layout depends on the law id),
* rows 3-5: attitude law, one row per axis phi, theta, psi,
* row 6: position EFESO, row 7: attitude EFESO (layout ``OB_*``),
* row 8: vehicle, limits and the RATES_THRUST outer loop (layout ``L_*``),
* row 9: ``[law_pos, law_att, mode]`` as floats.

Per-vehicle state ``S`` (N x ``SW``): layout ``S_*`` below.
Output ``out`` (N x ``OW``): layout ``O_*`` below (the fields of ``Command``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# ---------------------------------------------------------------- ids and layouts
LAW_FNHNTSMC = 0  # also the finite-time law (33): bars = 0, no observer
LAW_PID = 1
LAW_IBSMC = 2
LAW_CNTSMC = 3
LAW_CTC = 4
LAW_RANFTSMC = 5
LAW_RBSSMC = 6

MODE_TORQUE_THRUST = 0
MODE_ATTITUDE_ONLY = 1
MODE_RATES_THRUST = 2

PW = 32  # parameter row width
P_ROWS = 10
ROW_OBS_POS = 6
ROW_OBS_ATT = 7
ROW_LIM = 8
ROW_IDS = 9

# observer row
OB_ENABLED = 0
OB_DBAR = 1
OB_SIG = 2  # 2, 3, 4: sigma_1..3 = i sigma_bar - (i - 1) (Lambda = 1; the kernel reads sigma_1)
OB_RHOE = 5  # 5, 6, 7: rho_1..3 = i rho_bar - (i - 1) (> 1, Lambda = 0; the kernel reads rho_1)
OB_RHOG = 8  # 8, 9, 10: rho_i^xi gains (fractional phase)
OB_RHOBAR = 11  # 11, 12, 13: rho_bar_i^xi gains (high-power phase)
OB_TU = 14
OB_TAU = 15
OB_NSUB = 16
OB_ELIM = 17
OB_EQC = 18
OB_HELD = 19  # 1: sample-aware output injection (held sample extrapolated, efeso_axis)

# limits row
L_MASS = 0
L_J = 1  # 1, 2, 3
L_G = 4
L_HOVER = 5
L_TMAX = 6
L_TILT = 7
L_TAUMAX = 8  # 8, 9, 10
L_AMIN = 11
L_HELD = 12
L_VTAU = 13
L_K1R = 14  # 14, 15, 16 outer-loop k_1^s per axis
L_K2R = 17  # 17, 18, 19 outer-loop k_2^s per axis
L_ALPHA_R = 20
L_BETA_R = 21
L_RATEMAX = 22  # 22, 23, 24
L_EMAX = 25  # clip on every error fed to a power law
L_DTAU = 26  # rate-derivative low-pass time constant (PID D term)
L_SPTAU = 27  # set-point differentiation time constant (0 = no attitude feed-forward)
L_RATEP = 28  # 28, 29, 30 RATES_THRUST proportional outer-loop gains K_P [1/s]
L_RMODE = 31  # RATES_THRUST outer loop of the non-PID laws: RMODE_* below

RMODE_PROPORTIONAL = 0.0  # PX4 AttitudeControl P law on e_1, no roll/pitch set-point feed-forward
RMODE_REACHING_LAW = 1.0  # reaching law (68) on e_1 + differentiated (phi_d, theta_d)

# state layout
S_POBS = 0  # r1(3) r2(3) r3(3) deq(3)
S_AOBS = 12
S_PLAW = 24  # 3 axes x 4
S_ALAW = 36
S_PREV_T = 48
S_PREV_TAU = 49  # 49..51
S_PREV_POS = 52  # 52..54
S_VFILT = 55  # 55..57
S_PREV_RATE = 58  # 58..60
S_RDFILT = 61  # 61..63
S_T0 = 64
S_INIT = 65
S_SPF = 66  # 66..67 previous roll/pitch set-point, 68..69 filtered rate, 70..71 filtered accel
S_PTIME = 72  # 72..74 time of the last fresh position sample per axis (sample-and-hold sensors)
S_ACCF = 75  # 75..77 acceleration estimate: difference of the velocity estimate at fresh samples
S_YEX = 78  # 78..80 last fresh position sample, extrapolated by the EFESO's rate (OB_HELD = 1)
SW = 81

# output layout
O_THRUST = 0
O_TAU = 1
O_RATES = 4
O_TNORM = 7
O_EUSP = 8
O_SATT = 11
O_SPOS = 14
O_DATT = 17
O_DPOS = 20
O_VEST = 23
OW = 26


# ---------------------------------------------------------------- elementary maths
@njit(cache=True, inline="always")
def spow(x, a):  # type: ignore[no-untyped-def]
    """sign^a(x) = |x|^a sign(x), exactly 0 at x = 0 for every a >= 0 (seed nomenclature)."""
    if x > 0.0:
        return x**a
    if x < 0.0:
        return -((-x) ** a)
    return 0.0


@njit(cache=True, inline="always")
def spow_ladder(x, a):  # type: ignore[no-untyped-def]
    """(sign^a(x), sign^(2a-1)(x), sign^(3a-2)(x)): the three exponents i a - (i - 1) of the EFESO
    (74) from one ``pow``, as |x|^a (|x|^(a-1))^(i-1) with |x|^(a-1) = |x|^a / |x|. Exact in real
    arithmetic; within 8 ulps of three ``pow`` calls plus the rounding of their exponents (which pow
    sees and this does not; tests/test_kernel_maths.py), at about 40 % of their cost (29 against 68
    ns). 0 at x = 0 (and at NaN, as :func:`spow`)."""
    if x > 0.0:
        sx = 1.0
    elif x < 0.0:
        sx = -1.0
        x = -x
    else:
        return 0.0, 0.0, 0.0
    p = x**a
    q = p / x
    p2 = p * q
    return sx * p, sx * p2, sx * (p2 * q)


@njit(cache=True, inline="always")
def lpow(x, a, d):  # type: ignore[no-untyped-def]
    """sign^a(x) with a linear core of half-width ``d`` >= 0: ``x d^(a-1)`` for |x| < d (continuous at
    +-d, a finite slope at 0), sign^a(x) outside; ``d = 0`` is sign^a(x) itself, bit for bit."""
    if d > 0.0 and abs(x) < d:
        return x * d ** (a - 1.0)
    return spow(x, a)


@njit(cache=True, inline="always")
def sgn(x):  # type: ignore[no-untyped-def]
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit(cache=True, inline="always")
def clip(x, lo, hi):  # type: ignore[no-untyped-def]
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True, inline="always")
def wrap_pi(x):  # type: ignore[no-untyped-def]
    """x wrapped into [-pi, pi]: x itself when it is already in [-pi, pi) (no rounding, no ``fmod``:
    the observers wrap every sub-step), else (x + pi) mod 2 pi - pi, which rounds to +pi for an x
    just below -pi. NaN stays NaN."""
    if -math.pi <= x < math.pi:
        return x
    return (x + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def homogeneous_nu_omega(e1, e2, k1, k2, kb1, kb2, g1, g2, gb1, gb2, d1=0.0, d2=0.0):  # type: ignore[no-untyped-def]
    """nu + omega of (35)-(36) / (65)-(66): the fixed-time homogeneous feedback of (39). ``d1``, ``d2``:
    linear cores of the gamma_1, gamma_2 < 1 terms (:func:`lpow`; 0, the printed law)."""
    return k1 * lpow(e1, g1, d1) + k2 * lpow(e2, g2, d2) + kb1 * spow(e1, gb1) + kb2 * spow(e2, gb2)


# ---------------------------------------------------------------- EFESO (74)-(76)
@njit(cache=True, inline="always")
def efeso_axis(S, i, base, j, y, F, t_since, h_total, op, wrap, yx):  # type: ignore[no-untyped-def]
    """Advance one axis of the EFESO (74)-(76) over ``h_total`` seconds.

    Explicit Euler with ``op[OB_NSUB]`` sub-steps; measurement ``y`` and model input ``F``
    held (zero-order hold) over the control period. State at ``S[i, base + 3k + j]``:
    k = 0 r1 (estimate of y), 1 r2 (rate), 2 r3 (lumped disturbance), 3 [d]_eq of (76).

    ``yx`` < 0: the output error is ``y - r1`` (plain discretisation, seed (74) with the sample
    held). ``yx`` >= 0: sample-aware injection for a sample-and-hold sensor: ``S[i, yx]`` holds the
    last fresh sample (the caller writes it on a fresh sample), extrapolated here with the
    observer's own rate (y' = r2), and the output error is ``S[i, yx] - r1``; a held sample then no
    longer pulls the estimate back to where the vehicle was at the sampling instant.
    """
    nsub = int(op[OB_NSUB])
    if nsub < 1:
        nsub = 1
    h = h_total / nsub
    lam = t_since > op[OB_TU]  # Lambda(t) of (74): 0 for t <= T_u, 1 afterwards
    elim = op[OB_ELIM]
    tau = op[OB_TAU]
    dbar = op[OB_DBAR]
    eqc = op[OB_EQC]
    r1 = S[i, base + j]
    r2 = S[i, base + 3 + j]
    r3 = S[i, base + 6 + j]
    dq = S[i, base + 9 + j]
    ym = y  # the (possibly held) measurement itself
    if yx >= 0:
        y = S[i, yx]
    for _ in range(nsub):
        e = y - r1
        if wrap:
            e = wrap_pi(e)
        e = clip(e, -elim, elim)
        # the injections rho_k sign^{i a - (i - 1)}(e) of (74): a = sigma_bar after T_u, rho_bar before
        g = OB_RHOG if lam else OB_RHOBAR
        p1, p2, p3 = spow_ladder(e, op[OB_SIG] if lam else op[OB_RHOE])
        a1 = op[g] * p1
        a2 = op[g + 1] * p2
        a3 = op[g + 2] * p3
        dq_dot = (dbar * sgn(e) - dq) / tau
        n1 = r1 + h * (r2 + a1)
        n2 = r2 + h * (r3 + a2 + F)
        n3 = r3 + h * (a3 + eqc * dq)
        dq = dq + h * dq_dot
        if yx >= 0:
            y = y + h * r2  # the held sample extrapolated with the observer's own rate
        r1, r2, r3 = n1, n2, n3
    if wrap:
        r1 = wrap_pi(r1)
    if not (math.isfinite(r1) and math.isfinite(r2) and math.isfinite(r3) and math.isfinite(dq)):
        # safe reaction: restart the observer on the measurement
        r1, r2, r3, dq = ym, 0.0, 0.0, 0.0
    S[i, base + j] = r1
    S[i, base + 3 + j] = r2
    S[i, base + 6 + j] = r3
    S[i, base + 9 + j] = dq
    if yx >= 0:
        S[i, yx] = y if math.isfinite(y) else ym


# ---------------------------------------------------------------- per-axis laws
@njit(cache=True)
def axis_law(law, e1, e2, acc_ref, dhat, S, i, sb, p, dt, emax):  # type: ignore[no-untyped-def]
    """One axis of a second-order tracking law: returns the commanded acceleration
    (virtual control) and the sliding variable. ``S[i, sb:sb+4]`` is the axis state.

    The plant seen by the law is e1' = e2, e2' = v + d - acc_ref.
    """
    e1 = clip(e1, -emax, emax)
    e2 = clip(e2, -emax, emax)
    if law == LAW_FNHNTSMC:
        # p: k1 k2 kb1 kb2 g1 g2 gb1 gb2 ks1 ks2 alpha beta int_lim d_e1 d_e2 d_s (linear cores, 0: printed)
        nw = homogeneous_nu_omega(e1, e2, p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[13], p[14])
        s = e2 + S[i, sb]  # (64): s = e2 + int_0^t (nu + omega)
        ur = -p[8] * spow(s, p[10]) - p[9] * lpow(s, p[11], p[15])  # reaching law (68)
        v = ur - nw + acc_ref - dhat  # (67) with (71); f^N handled by the caller
        S[i, sb] = clip(S[i, sb] + dt * nw, -p[12], p[12])
        return v, s
    if law == LAW_IBSMC:
        # p: c1 lam c2 K int_lim ; s = e2 + c1 e1 + lam int e1
        ie = S[i, sb]
        s = e2 + p[0] * e1 + p[1] * ie
        v = acc_ref - dhat - p[0] * e2 - p[1] * e1 - e1 - p[2] * s - p[3] * sgn(s)
        S[i, sb] = clip(ie + dt * e1, -p[4], p[4])
        return v, s
    if law == LAW_RBSSMC:
        # p: c1 c2 K ; z1 = e1, s = z2 = e2 + c1 e1
        s = e2 + p[0] * e1
        v = acc_ref - dhat - p[0] * e2 - e1 - p[1] * s - p[2] * sgn(s)
        return v, s
    if law == LAW_CNTSMC:
        # p: k1 k2 g1 g2 eta T int_lim ; s = e2 + int (k1 sign^g1 e1 + k2 sign^g2 e2)
        nu = p[0] * spow(e1, p[2]) + p[1] * spow(e2, p[3])
        s = e2 + S[i, sb]
        un = -nu + acc_ref - dhat
        v = un - (p[4] + p[5] * abs(un)) * sgn(s)
        S[i, sb] = clip(S[i, sb] + dt * nu, -p[6], p[6])
        return v, s
    if law == LAW_CTC:
        # p: k1 k2 k3 k4 eta_lim ; continuous twisting (Torres-Gonzalez et al. 2015)
        eta = S[i, sb]
        v = acc_ref - dhat - p[0] * spow(e1, 1.0 / 3.0) - p[1] * spow(e2, 0.5) + eta
        S[i, sb] = clip(eta + dt * (-p[2] * sgn(e1) - p[3] * sgn(e2)), -p[4], p[4])
        return v, math.nan
    if law == LAW_RANFTSMC:
        # p: a_inv b_inv gam pq mu leak kmax k0 ; s = e1 + a_inv sign^gam e1 + b_inv sign^pq e2
        s = e1 + p[0] * spow(e1, p[2]) + p[1] * spow(e2, p[3])
        khat = S[i, sb]
        veq = -(1.0 / (p[1] * p[3])) * spow(e2, 2.0 - p[3]) * (1.0 + p[0] * p[2] * abs(e1) ** (p[2] - 1.0))
        v = acc_ref - dhat + veq - (khat + p[7]) * sgn(s)
        S[i, sb] = clip(khat + dt * (p[4] * abs(s) - p[5] * khat), 0.0, p[6])
        return v, s
    return acc_ref, 0.0


# ---------------------------------------------------------------- shared cascade pieces
@njit(cache=True)
def extract_thrust_attitude(fx, fy, fz, psi, L):  # type: ignore[no-untyped-def]
    """u_z, phi_d, theta_d from the virtual control F^d (seed, after (73)), with limits.

    NED world, gravity +g on z, F_z - g = -(u_z/m) c(phi) c(theta) (eq. (28)). The
    upward specific thrust is bounded below by ``L[L_AMIN]``, the horizontal part is
    scaled so the tilt stays within ``L[L_TILT]``, and if the thrust exceeds
    ``L[L_TMAX]`` the vertical part is kept first (PX4 priority) and the horizontal
    part reduced. Returns (u_z, phi_d, theta_d, fx, fy, fz) with the limited F.
    """
    m = L[L_MASS]
    g = L[L_G]
    a_up = g - fz
    amax = L[L_TMAX] / m
    if not (a_up >= L[L_AMIN]):
        a_up = L[L_AMIN]
    if a_up > amax:
        a_up = amax
    ah = math.sqrt(fx * fx + fy * fy)
    ah_max = a_up * math.tan(L[L_TILT])
    room = amax * amax - a_up * a_up
    ah_thr = math.sqrt(room) if room > 0.0 else 0.0
    if ah_thr < ah_max:
        ah_max = ah_thr
    if ah > ah_max:
        sc = ah_max / ah
        fx *= sc
        fy *= sc
    fz = g - a_up
    uz = m * math.sqrt(fx * fx + fy * fy + a_up * a_up)
    sp = math.sin(psi)
    cp = math.cos(psi)
    phi = math.asin(clip(-(m / uz) * (fx * sp - fy * cp), -1.0, 1.0))
    theta = math.atan2(-(fx * cp + fy * sp), a_up)
    tilt = L[L_TILT]
    return uz, clip(phi, -tilt, tilt), clip(theta, -tilt, tilt), fx, fy, fz


@njit(cache=True, inline="always")
def _euler_rates(phi, theta, p, q, r):  # type: ignore[no-untyped-def]
    """Euler-angle rates from body rates, eq. (2)-(3); cos(theta) kept away from 0."""
    ct = math.cos(theta)
    if abs(ct) < 1e-3:
        ct = 1e-3 if ct >= 0.0 else -1e-3
    sp = math.sin(phi)
    cp = math.cos(phi)
    tt = math.sin(theta) / ct
    return p + sp * tt * q + cp * tt * r, cp * q - sp * r, (sp * q + cp * r) / ct


@njit(cache=True, inline="always")
def _body_rates(phi, theta, dphi, dtheta, dpsi):  # type: ignore[no-untyped-def]
    """Body rates from Euler-angle rates: the inverse of (3), zeta = W(theta) theta_dot."""
    sp = math.sin(phi)
    cp = math.cos(phi)
    st = math.sin(theta)
    ct = math.cos(theta)
    return dphi - st * dpsi, cp * dtheta + sp * ct * dpsi, -sp * dtheta + cp * ct * dpsi


@njit(cache=True)
def _safe_output(out, i, L, psi):  # type: ignore[no-untyped-def]
    m = L[L_MASS]
    g = L[L_G]
    for c in range(OW):
        out[i, c] = math.nan
    out[i, O_THRUST] = min(m * g, L[L_TMAX])
    out[i, O_TAU] = 0.0
    out[i, O_TAU + 1] = 0.0
    out[i, O_TAU + 2] = 0.0
    out[i, O_RATES] = 0.0
    out[i, O_RATES + 1] = 0.0
    out[i, O_RATES + 2] = 0.0
    out[i, O_TNORM] = L[L_HOVER]
    out[i, O_EUSP] = 0.0
    out[i, O_EUSP + 1] = 0.0
    out[i, O_EUSP + 2] = psi if math.isfinite(psi) else 0.0


@njit(cache=True)
def _row(a, i, j):  # type: ignore[no-untyped-def]
    """Broadcast (1, 3) or (N, 3) reference rows."""
    return a[i if a.shape[0] > 1 else 0, j]


@njit(cache=True)
def _all_finite(a):  # type: ignore[no-untyped-def]
    for k in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[k, j]):
                return False
    return True


@njit(cache=True)
def cascade_reset(P, S, pos, vel, eul, rates, t):  # type: ignore[no-untyped-def]
    n = S.shape[0]
    L = P[ROW_LIM]
    for i in range(n):
        for c in range(SW):
            S[i, c] = 0.0
        for j in range(3):
            y = pos[i, j] if math.isfinite(pos[i, j]) else 0.0
            v = vel[i, j] if math.isfinite(vel[i, j]) else 0.0
            S[i, S_POBS + j] = y
            S[i, S_POBS + 3 + j] = v
            S[i, S_PREV_POS + j] = y
            S[i, S_YEX + j] = y
            S[i, S_VFILT + j] = v
            S[i, S_PTIME + j] = t
            a = eul[i, j] if math.isfinite(eul[i, j]) else 0.0
            S[i, S_AOBS + j] = a
            w = rates[i, j] if math.isfinite(rates[i, j]) else 0.0
            S[i, S_PREV_RATE + j] = w
        ph = S[i, S_AOBS]
        th = S[i, S_AOBS + 1]
        dphi, dth, dpsi = _euler_rates(
            ph, th, S[i, S_PREV_RATE], S[i, S_PREV_RATE + 1], S[i, S_PREV_RATE + 2]
        )
        S[i, S_AOBS + 3] = dphi
        S[i, S_AOBS + 4] = dth
        S[i, S_AOBS + 5] = dpsi
        S[i, S_PREV_T] = L[L_HELD] if P[ROW_IDS, 2] == MODE_ATTITUDE_ONLY else L[L_MASS] * L[L_G]
        S[i, S_T0] = t
        S[i, S_INIT] = 0.0


@njit(cache=True)
def cascade_step(t, dt, P, S, pos, vel, eul, rates, rpos, rvel, racc, reul, reulr, reula, out):  # type: ignore[no-untyped-def]
    """One control tick for N vehicles. Returns the number of vehicles that got the safe
    reaction (non-finite measurement); -1 if a reference entry is non-finite."""
    law_pos = int(P[ROW_IDS, 0])
    law_att = int(P[ROW_IDS, 1])
    mode = int(P[ROW_IDS, 2])
    L = P[ROW_LIM]
    OP = P[ROW_OBS_POS]
    OA = P[ROW_OBS_ATT]
    m = L[L_MASS]
    g = L[L_G]
    emax = L[L_EMAX]
    n = S.shape[0]
    if not (
        _all_finite(rpos)
        and _all_finite(rvel)
        and _all_finite(racc)
        and _all_finite(reul)
        and _all_finite(reulr)
        and _all_finite(reula)
    ):
        return -1
    n_safe = 0
    for i in range(n):
        ok = True
        for j in range(3):
            if not (math.isfinite(eul[i, j]) and math.isfinite(rates[i, j])):
                ok = False
            if mode != MODE_ATTITUDE_ONLY and not math.isfinite(pos[i, j]):
                ok = False
        if not ok:
            _safe_output(out, i, L, eul[i, 2])
            n_safe += 1
            continue
        t_since = t - S[i, S_T0]
        ph = eul[i, 0]
        th = eul[i, 1]
        ps = eul[i, 2]
        dphi, dth, dpsi = _euler_rates(ph, th, rates[i, 0], rates[i, 1], rates[i, 2])
        deul = (dphi, dth, dpsi)
        for c in range(OW):
            out[i, c] = math.nan
        # ---------------- measured / reconstructed translational velocity
        vm = np.empty(3)
        for j in range(3):
            if mode != MODE_ATTITUDE_ONLY:
                # GPS / lidar are sample-and-hold: differentiate only across fresh samples, over the
                # time between them (a tick-rate difference of a held signal is a train of spikes)
                if S[i, S_INIT] > 0.0 and pos[i, j] != S[i, S_PREV_POS + j]:
                    h = t - S[i, S_PTIME + j]
                    if h > 0.0:
                        raw = (pos[i, j] - S[i, S_PREV_POS + j]) / h
                        a_f = h / (L[L_VTAU] + h)
                        v_old = S[i, S_VFILT + j]
                        S[i, S_VFILT + j] += a_f * (raw - v_old)
                        S[i, S_ACCF + j] = (S[i, S_VFILT + j] - v_old) / h
                    S[i, S_PREV_POS + j] = pos[i, j]
                    S[i, S_PTIME + j] = t
                    S[i, S_YEX + j] = pos[i, j]  # fresh sample for the sample-aware EFESO
                elif S[i, S_INIT] == 0.0:
                    S[i, S_PREV_POS + j] = pos[i, j]
                    S[i, S_PTIME + j] = t
                vm[j] = vel[i, j] if math.isfinite(vel[i, j]) else S[i, S_VFILT + j]
            else:
                vm[j] = 0.0
        # ---------------- observers, driven by the command applied over the last period
        sph = math.sin(ph)
        cph = math.cos(ph)
        sth = math.sin(th)
        cth = math.cos(th)
        sps = math.sin(ps)
        cps = math.cos(ps)
        col3 = (cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth)
        if mode != MODE_ATTITUDE_ONLY and OP[OB_ENABLED] > 0.0 and S[i, S_INIT] > 0.0:
            yx0 = S_YEX if OP[OB_HELD] > 0.0 else -1
            up = S[i, S_PREV_T] / m
            for j in range(3):
                F = -up * col3[j] + (g if j == 2 else 0.0)  # (28)
                efeso_axis(S, i, S_POBS, j, pos[i, j], F, t_since, dt, OP, False, yx0 + j if yx0 >= 0 else -1)
        jx = L[L_J]
        jy = L[L_J + 1]
        jz = L[L_J + 2]
        fN = ((jy - jz) / jx * dth * dpsi, (jz - jx) / jy * dphi * dpsi, (jx - jy) / jz * dphi * dth)
        if mode != MODE_RATES_THRUST and OA[OB_ENABLED] > 0.0 and S[i, S_INIT] > 0.0:
            for j in range(3):
                F = fN[j] + S[i, S_PREV_TAU + j] / L[L_J + j]  # f^N + g^N u of (26)
                efeso_axis(S, i, S_AOBS, j, eul[i, j], F, t_since, dt, OA, True, -1)
        # ---------------- position loop
        eu_ref = np.empty(3)
        eu_rate_ref = np.empty(3)
        eu_acc_ref = np.empty(3)
        if mode == MODE_ATTITUDE_ONLY:
            uz = L[L_HELD]
            for j in range(3):
                eu_ref[j] = _row(reul, i, j)
                eu_rate_ref[j] = _row(reulr, i, j)
                eu_acc_ref[j] = _row(reula, i, j)
        else:
            fd = np.empty(3)
            use_obs = OP[OB_ENABLED] > 0.0
            for j in range(3):
                vj = S[i, S_POBS + 3 + j] if use_obs else vm[j]
                out[i, O_VEST + j] = vj
            if law_pos == LAW_PID:
                # PX4 PositionControl: P on position -> velocity set-point (limited)
                vsp = np.empty(3)
                for j in range(3):
                    e1 = clip(pos[i, j] - _row(rpos, i, j), -emax, emax)
                    vsp[j] = _row(rvel, i, j) - P[j, 0] * e1
                vxy = math.sqrt(vsp[0] ** 2 + vsp[1] ** 2)
                if vxy > P[0, 4]:
                    vsp[0] *= P[0, 4] / vxy
                    vsp[1] *= P[0, 4] / vxy
                vsp[2] = clip(vsp[2], -P[2, 5], P[2, 6])  # up is -z
                for j in range(3):
                    p = P[j]
                    sb = S_PLAW + 4 * j
                    ev = vsp[j] - vm[j]
                    vdot = 0.0
                    if not math.isfinite(vel[i, j]):
                        vdot = S[i, S_ACCF + j]  # derivative across fresh samples (see above)
                    elif S[i, S_INIT] > 0.0 and dt > 0.0:
                        vdot = (vm[j] - S[i, sb + 2]) / dt
                    S[i, sb + 2] = vm[j]
                    S[i, sb + 1] = ev
                    # PX4 filters v_dot with a first-order low-pass (MPC_VELD_LP), time constant p[8]
                    if dt > 0.0:
                        S[i, sb + 3] += dt / (p[8] + dt) * (vdot - S[i, sb + 3])
                    # PX4: acc = K_P e_v + int(K_I e_v) - K_D v_dot (+ feed-forward)
                    a = p[1] * ev + S[i, sb] - p[3] * S[i, sb + 3] + _row(racc, i, j)
                    fd[j] = a
                    out[i, O_SPOS + j] = math.nan
                # velocity-error feedback of the integrator with anti-windup after limiting
                fx0, fy0, fz0 = fd[0], fd[1], fd[2]
                uz, phd, thd, fx, fy, fz = extract_thrust_attitude(fx0, fy0, fz0, ps, L)  # measured yaw
                lim = (fx, fy, fz)
                for j in range(3):
                    sb = S_PLAW + 4 * j
                    ev = S[i, sb + 1]
                    arw = ev - (2.0 / P[j, 1]) * (fd[j] - lim[j])  # PX4 ARW gain 2/K_P
                    S[i, sb] = clip(S[i, sb] + dt * P[j, 2] * arw, -P[j, 7], P[j, 7])
            else:
                for j in range(3):
                    e1 = pos[i, j] - _row(rpos, i, j)
                    e2 = out[i, O_VEST + j] - _row(rvel, i, j)
                    dh = S[i, S_POBS + 6 + j] if use_obs else 0.0
                    v, s = axis_law(
                        law_pos, e1, e2, _row(racc, i, j), dh, S, i, S_PLAW + 4 * j, P[j], dt, emax
                    )
                    fd[j] = v
                    out[i, O_SPOS + j] = s
                    out[i, O_DPOS + j] = dh if use_obs else math.nan
                uz, phd, thd, fx, fy, fz = extract_thrust_attitude(fd[0], fd[1], fd[2], ps, L)  # measured yaw
            eu_ref[0] = phd
            eu_ref[1] = thd
            eu_ref[2] = _row(reul, i, 2)
            eu_rate_ref[0] = 0.0
            eu_rate_ref[1] = 0.0
            eu_rate_ref[2] = _row(reulr, i, 2)
            eu_acc_ref[0] = 0.0
            eu_acc_ref[1] = 0.0
            p_outer = mode == MODE_RATES_THRUST and L[L_RMODE] == RMODE_PROPORTIONAL
            if L[L_SPTAU] > 0.0 and law_att != LAW_PID and not p_outer:
                # filtered derivatives of (phi_d, theta_d): attitude feed-forward (choice, README)
                a_s = dt / (L[L_SPTAU] + dt)
                for j in range(2):
                    if S[i, S_INIT] > 0.0:
                        raw = (eu_ref[j] - S[i, S_SPF + j]) / dt
                        old_rate = S[i, S_SPF + 2 + j]
                        S[i, S_SPF + 2 + j] += a_s * (raw - old_rate)
                        raw_acc = (S[i, S_SPF + 2 + j] - old_rate) / dt
                        S[i, S_SPF + 4 + j] += a_s * (raw_acc - S[i, S_SPF + 4 + j])
                    S[i, S_SPF + j] = eu_ref[j]
                    eu_rate_ref[j] = S[i, S_SPF + 2 + j]
                    eu_acc_ref[j] = S[i, S_SPF + 4 + j]
            eu_acc_ref[2] = _row(reula, i, 2)
        uz = clip(uz, 0.0, L[L_TMAX])
        out[i, O_THRUST] = uz
        out[i, O_TNORM] = clip(L[L_HOVER] * uz / (m * g), 0.0, 1.0)
        for j in range(3):
            out[i, O_EUSP + j] = eu_ref[j]
        S[i, S_PREV_T] = uz
        # ---------------- attitude loop
        e1a = np.empty(3)
        for j in range(3):
            e1a[j] = wrap_pi(eul[i, j] - eu_ref[j])
        if mode == MODE_RATES_THRUST:
            # attitude -> rate outer loop; the autopilot closes the rate loop
            w = np.empty(3)
            for j in range(3):
                if law_att == LAW_PID:
                    w[j] = eu_rate_ref[j] - P[3 + j, 0] * e1a[j]
                elif L[L_RMODE] == RMODE_PROPORTIONAL:
                    # PX4 AttitudeControl: bounded small-signal gain K_P (README "RATES_THRUST outer loop")
                    w[j] = eu_rate_ref[j] - L[L_RATEP + j] * e1a[j]
                else:
                    w[j] = (
                        eu_rate_ref[j]
                        - L[L_K1R + j] * spow(e1a[j], L[L_ALPHA_R])
                        - L[L_K2R + j] * spow(e1a[j], L[L_BETA_R])
                    )
            wp, wq, wr = _body_rates(ph, th, w[0], w[1], w[2])
            out[i, O_RATES] = clip(wp, -L[L_RATEMAX], L[L_RATEMAX])
            out[i, O_RATES + 1] = clip(wq, -L[L_RATEMAX + 1], L[L_RATEMAX + 1])
            out[i, O_RATES + 2] = clip(wr, -L[L_RATEMAX + 2], L[L_RATEMAX + 2])
            for j in range(3):
                S[i, S_PREV_TAU + j] = 0.0
        elif law_att == LAW_PID:
            # PX4 AttitudeControl (P, rate-limited) -> RateControl (PID, normalized output)
            wsp = np.empty(3)
            for j in range(3):
                wsp[j] = eu_rate_ref[j] - P[3 + j, 0] * e1a[j]
            wp, wq, wr = _body_rates(ph, th, wsp[0], wsp[1], wsp[2])
            wb = (wp, wq, wr)
            a_d = dt / (L[L_DTAU] + dt) if dt > 0.0 else 0.0
            for j in range(3):
                p = P[3 + j]
                sb = S_ALAW + 4 * j
                wsp_j = clip(wb[j], -p[4], p[4])
                ew = wsp_j - rates[i, j]
                if S[i, S_INIT] > 0.0 and dt > 0.0:
                    raw = (rates[i, j] - S[i, S_PREV_RATE + j]) / dt
                    S[i, S_RDFILT + j] += a_d * (raw - S[i, S_RDFILT + j])
                S[i, S_PREV_RATE + j] = rates[i, j]
                un = p[1] * ew + S[i, sb] - p[3] * S[i, S_RDFILT + j]
                unc = clip(un, -1.0, 1.0)
                # PX4 RateControl: integrate only while not saturated in the same direction
                if not ((un > 1.0 and ew > 0.0) or (un < -1.0 and ew < 0.0)):
                    S[i, sb] = clip(S[i, sb] + dt * p[2] * ew, -p[5], p[5])
                tau_j = clip(unc * L[L_TAUMAX + j], -L[L_TAUMAX + j], L[L_TAUMAX + j])
                out[i, O_TAU + j] = tau_j
                out[i, O_SATT + j] = ew
                S[i, S_PREV_TAU + j] = tau_j
        else:
            use_obs = OA[OB_ENABLED] > 0.0
            for j in range(3):
                e2 = deul[j] - eu_rate_ref[j]
                dh = S[i, S_AOBS + 6 + j] if use_obs else 0.0
                v, s = axis_law(
                    law_att, e1a[j], e2, eu_acc_ref[j], dh, S, i, S_ALAW + 4 * j, P[3 + j], dt, emax
                )
                tau_j = L[L_J + j] * (v - fN[j])  # (67): u = (u_r + u_eq)/g^N
                tau_j = clip(tau_j, -L[L_TAUMAX + j], L[L_TAUMAX + j])
                out[i, O_TAU + j] = tau_j
                out[i, O_SATT + j] = s
                out[i, O_DATT + j] = dh if use_obs else math.nan
                S[i, S_PREV_TAU + j] = tau_j
        # ---------------- final guard: never NaN/inf to an actuator
        bad = not math.isfinite(out[i, O_THRUST])
        for j in range(3):
            if mode == MODE_RATES_THRUST:
                bad = bad or not math.isfinite(out[i, O_RATES + j])
            else:
                bad = bad or not math.isfinite(out[i, O_TAU + j])
        if bad:
            _safe_output(out, i, L, ps)
            n_safe += 1
        S[i, S_INIT] = 1.0
    return n_safe

"""Jitted cores of every control law, vectorised over N vehicles (pure maths, no clock, no I/O).

One cascade kernel (:func:`cascade_step`) serves every law: position loop -> thrust and
tilt extraction (seed §3.2.2, after (73)) -> attitude loop, with the law chosen per loop by
an integer id. Each law's per-axis core is written ONCE here and called for position and
attitude alike. The typed Python wrappers live in :mod:`controller.cascade`.

The kernel runs in phases over the whole batch (measurements, observers, position inputs,
position laws, extraction and attitude inputs, attitude laws, torques), handing values over in
a lane-major scratch ``W`` (value r of vehicle i at ``W[r, i]``). The observers (:func:`efeso_lanes`)
and FNHNTSMC (:func:`fnhntsmc_lanes`) are lane loops that LLVM vectorises, 8 vehicles per AVX-512
instruction: their fractional powers come from :func:`controller._vpow.vpow`, plain arithmetic,
where libm's ``pow`` would keep the loop scalar. Nothing is contracted into an FMA but vpow's
explicit ones, so a vehicle's bits depend neither on its lane nor on the batch size
(tests/test_controller_laws.py).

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

from controller._vpow import vpow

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


@njit(cache=True, inline="always", error_model="numpy")
def spow_ladder(x, a):  # type: ignore[no-untyped-def]
    """(sign^a(x), sign^(2a-1)(x), sign^(3a-2)(x)): the three exponents i a - (i - 1) of the EFESO
    (74) from one power, as |x|^a (|x|^(a-1))^(i-1) with |x|^(a-1) = |x|^a / |x|. Exact in real
    arithmetic; within a few ulps of three ``pow`` calls plus the rounding of their exponents (which
    pow sees and this does not; tests/test_kernel_maths.py). Branch-free, with the power from
    :func:`controller._vpow.vpow`, so that the observer's lane loop vectorises. 0 at x = 0 and at
    NaN, as :func:`spow`."""
    ax = abs(x)
    p = vpow(ax, a)
    q = p / ax
    p2 = p * q
    p3 = p2 * q
    sx = 1.0 if x > 0.0 else -1.0
    nz = ax > 0.0  # False at 0 and NaN
    return (sx * p if nz else 0.0), (sx * p2 if nz else 0.0), (sx * p3 if nz else 0.0)


@njit(cache=True, inline="always", error_model="numpy")
def signed_power(x, p, d, c):  # type: ignore[no-untyped-def]
    """sign^a(x) from ``p = |x|^a`` (:func:`controller._vpow.vpow`), with a linear core of half-width
    ``d`` >= 0: ``x c`` for |x| < d with ``c = d^(a-1)`` (:func:`core_slope`; continuous at +-d, a
    finite slope at 0); ``d = 0`` is sign^a(x) itself. 0 at x = 0 and at NaN, as :func:`spow`.
    Branch-free: the laws' lane loops vectorise."""
    ax = abs(x)
    sp = (p if x > 0.0 else -p) if ax > 0.0 else 0.0
    return x * c if (d > 0.0 and ax < d) else sp


@njit(cache=True, inline="always")
def core_slope(d, a):  # type: ignore[no-untyped-def]
    """``c = d^(a-1)`` of :func:`signed_power`'s linear core (0 without a core)."""
    return d ** (a - 1.0) if d > 0.0 else 0.0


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


@njit(cache=True, inline="always", error_model="numpy")
def _rint(y):  # type: ignore[no-untyped-def]
    """y rounded to the nearest integer, ties to even, for |y| < 2^51 (no libm call: vectorises)."""
    return (y + 6755399441055744.0) - 6755399441055744.0


@njit(cache=True, inline="always", error_model="numpy")
def wrap_pi(x):  # type: ignore[no-untyped-def]
    """x wrapped into [-pi, pi]: x itself when it is already in [-pi, pi) (no rounding: the observers
    wrap every sub-step), else x - 2 pi floor((x + pi) / 2 pi), clamped to [-pi, pi] against the
    rounding of 2 pi k. Branch-free (the EFESO's lane loop vectorises); NaN stays NaN."""
    y = (x + math.pi) / (2.0 * math.pi)
    r = _rint(y)
    k = r - 1.0 if r > y else r
    w = x - (2.0 * math.pi) * k
    w = -math.pi if w < -math.pi else w
    w = math.pi if w > math.pi else w
    return x if (x >= -math.pi and x < math.pi) else w


@njit(cache=True, error_model="numpy")
def homogeneous_nu_omega(e1, e2, k1, k2, kb1, kb2, g1, g2, gb1, gb2, d1=0.0, d2=0.0):  # type: ignore[no-untyped-def]
    """nu + omega of (35)-(36) / (65)-(66): the fixed-time homogeneous feedback of (39), for one
    error pair (tests and tools; the cascade computes the same on lanes, :func:`fnhntsmc_lanes`).
    ``d1``, ``d2``: linear cores of the gamma_1, gamma_2 < 1 terms (:func:`signed_power`; 0, the
    printed law)."""
    x = (e1, e2, e1, e2)
    a = (g1, g2, gb1, gb2)
    p = np.empty(4)
    for k in range(4):  # one vpow in the code (each inlined copy costs seconds of compilation)
        p[k] = vpow(abs(x[k]), a[k])
    return nu_omega(
        e1, e2, p[0], p[1], p[2], p[3], k1, k2, kb1, kb2, d1, d2, core_slope(d1, g1), core_slope(d2, g2)
    )


@njit(cache=True, inline="always", error_model="numpy")
def nu_omega(e1, e2, p1, p2, pb1, pb2, k1, k2, kb1, kb2, d1, d2, c1, c2):  # type: ignore[no-untyped-def]
    """nu + omega of (65)-(66) from the powers p1 = |e1|^g1, p2 = |e2|^g2, pb1 = |e1|^gb1,
    pb2 = |e2|^gb2 (:func:`signed_power`; ``d``, ``c``: the linear cores and their slopes)."""
    return (
        k1 * signed_power(e1, p1, d1, c1)
        + k2 * signed_power(e2, p2, d2, c2)
        + kb1 * signed_power(e1, pb1, 0.0, 0.0)
        + kb2 * signed_power(e2, pb2, 0.0, 0.0)
    )


# ---------------------------------------------------------------- EFESO (74)-(76)
#: Rows of the observer's lane-major scratch ``R`` (r1, r2, r3, [d]_eq, held y; 3 axes each).
R_ROWS = 15


@njit(cache=True, error_model="numpy")
def efeso_lanes(S, base, Y, F, act, t_since, h_total, op, wrap, yx, R):  # type: ignore[no-untyped-def]
    """Advance the EFESO (74)-(76) of the whole batch (N = ``R.shape[1]`` vehicles), 3 axes each,
    over ``h_total`` seconds.

    Explicit Euler with ``op[OB_NSUB]`` sub-steps; measurement ``Y[j, l]`` and model input
    ``F[j, l]`` held (zero-order hold) over the control period; lane ``l`` advances only where
    ``act[l] > 0``. State at ``S[i, base + 3k + j]``: k = 0 r1 (estimate of y), 1 r2 (rate), 2 r3
    (lumped disturbance), 3 [d]_eq of (76). ``t_since[l]``: time since the controller's start,
    for Lambda(t) of (74).

    ``yx`` < 0: the output error is ``y - r1`` (plain discretisation, seed (74) with the sample
    held). ``yx`` >= 0: sample-aware injection for a sample-and-hold sensor: ``S[i, yx + j]`` holds
    the last fresh sample (the caller writes it on a fresh sample), extrapolated here with the
    observer's own rate (y' = r2), and the output error is ``S[i, yx + j] - r1``; a held sample
    then no longer pulls the estimate back to where the vehicle was at the sampling instant.

    The sub-steps run on the N lanes of the lane-major scratch ``R`` (R_ROWS x N), inactive lanes on
    zeros, so that LLVM vectorises them (8 lanes of AVX-512; the remainder lanes run the same
    arithmetic scalar, and a single vehicle pays no idle lanes); the lanes are independent and the
    scalar and vector code do the same IEEE operations, so a vehicle's bits depend neither on its
    lane nor on the batch size.
    """
    nsub = int(op[OB_NSUB])
    if nsub < 1:
        nsub = 1
    h = h_total / nsub
    tu = op[OB_TU]
    elim = op[OB_ELIM]
    tau = op[OB_TAU]
    dbar = op[OB_DBAR]
    eqc = op[OB_EQC]
    a_late = op[OB_SIG]  # sigma_bar after T_u (Lambda = 1), rho_bar before
    a_early = op[OB_RHOE]
    n = R.shape[1]
    for l in range(n):
        on = act[l] > 0.0
        for k in range(12):
            R[k, l] = S[l, base + k] if on else 0.0
        for j in range(3):
            R[12 + j, l] = (S[l, yx + j] if yx >= 0 else Y[j, l]) if on else 0.0
    for _ in range(nsub):
        for j in range(3):
            for l in range(n):
                lam = t_since[l] > tu  # Lambda(t) of (74): 0 for t <= T_u, 1 afterwards
                r1 = R[j, l]
                r2 = R[3 + j, l]
                r3 = R[6 + j, l]
                dq = R[9 + j, l]
                y = R[12 + j, l]
                e = y - r1
                if wrap:
                    e = wrap_pi(e)
                e = clip(e, -elim, elim)
                # the injections rho_k sign^{i a - (i - 1)}(e) of (74): a = sigma_bar after T_u
                p1, p2, p3 = spow_ladder(e, a_late if lam else a_early)
                a1 = (op[OB_RHOG] if lam else op[OB_RHOBAR]) * p1
                a2 = (op[OB_RHOG + 1] if lam else op[OB_RHOBAR + 1]) * p2
                a3 = (op[OB_RHOG + 2] if lam else op[OB_RHOBAR + 2]) * p3
                R[j, l] = r1 + h * (r2 + a1)
                R[3 + j, l] = r2 + h * (r3 + a2 + F[j, l])
                R[6 + j, l] = r3 + h * (a3 + eqc * dq)
                R[9 + j, l] = dq + h * ((dbar * sgn(e) - dq) / tau)
                if yx >= 0:
                    R[12 + j, l] = y + h * r2  # the held sample extrapolated with the observer's rate
    for l in range(n):
        if act[l] > 0.0:
            for j in range(3):
                ym = Y[j, l]  # the (possibly held) measurement itself
                r1 = R[j, l]
                r2 = R[3 + j, l]
                r3 = R[6 + j, l]
                dq = R[9 + j, l]
                if wrap:
                    r1 = wrap_pi(r1)
                if not (math.isfinite(r1) and math.isfinite(r2) and math.isfinite(r3) and math.isfinite(dq)):
                    # safe reaction: restart the observer on the measurement
                    r1, r2, r3, dq = ym, 0.0, 0.0, 0.0
                S[l, base + j] = r1
                S[l, base + 3 + j] = r2
                S[l, base + 6 + j] = r3
                S[l, base + 9 + j] = dq
                if yx >= 0:
                    y = R[12 + j, l]
                    S[l, yx + j] = y if math.isfinite(y) else ym


# ---------------------------------------------------------------- per-axis laws
@njit(cache=True)
def axis_law(law, e1, e2, acc_ref, dhat, S, i, sb, p, dt, emax):  # type: ignore[no-untyped-def]
    """One axis of a second-order tracking law: returns the commanded acceleration
    (virtual control) and the sliding variable. ``S[i, sb:sb+4]`` is the axis state.
    ``LAW_FNHNTSMC`` is not here: it runs on lanes (:func:`fnhntsmc_lanes`).

    The plant seen by the law is e1' = e2, e2' = v + d - acc_ref.
    """
    e1 = clip(e1, -emax, emax)
    e2 = clip(e2, -emax, emax)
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


#: The P columns of the exponents of a FNHNTSMC axis's six powers, in the order of its bases (|e1|,
#: |e2|, |e1|, |e2|, |s|, |s|): g1, g2, gb1, gb2, alpha, beta.
_EXPONENT_COLUMNS = (4, 5, 6, 7, 10, 11)


@njit(cache=True, error_model="numpy")
def fnhntsmc_lanes(S, sb0, P, row0, W, dt, emax):  # type: ignore[no-untyped-def]
    """FNHNTSMC on the 3 axes of one loop (rows ``row0`` .. ``row0 + 2`` of ``P``, axis state at
    ``S[i, sb0 + 4 j]``) for the whole batch (``W`` is W_ROWS x N), where ``W[W_ACT]`` is set:
    inputs ``W[W_E1 .. W_DH]``, outputs ``W[W_V]`` (the virtual control v of (67) with (71); f^N is
    the caller's) and ``W[W_SS]`` (s of (64)). Row p: k1 k2 kb1 kb2 g1 g2 gb1 gb2 ks1 ks2 alpha beta
    int_lim d_e1 d_e2 d_s (linear cores, 0: the printed law). The plant seen by the law is e1' = e2,
    e2' = v + d - acc_ref.

    The 18 powers of a vehicle (per axis |e1|^g1, |e2|^g2, |e1|^gb1, |e2|^gb2, |s|^alpha, |s|^beta)
    are 18 lane loops over consecutive rows of ``W``, each with its row's exponent (the batch's: one
    ``P`` for every vehicle), with ONE :func:`controller._vpow.vpow` in the code: LLVM vectorises
    it and hoists the exponent's share of the work out of the lanes. The loops before and after
    touch only ``W`` and vectorise too. Lanes are independent, so a vehicle's bits do not depend on
    its lane."""
    n = W.shape[1]
    for j in range(3):
        p = P[row0 + j]
        q = W_QB + 6 * j
        for l in range(n):
            e1 = clip(W[W_E1 + j, l], -emax, emax)
            e2 = clip(W[W_E2 + j, l], -emax, emax)
            integ = S[l, sb0 + 4 * j]
            sv = e2 + integ  # (64): s = e2 + int_0^t (nu + omega)
            W[W_IN + j, l] = integ
            W[W_B + 3 * j, l] = e1
            W[W_B + 3 * j + 1, l] = e2
            W[W_B + 3 * j + 2, l] = sv
            W[q, l] = abs(e1)
            W[q + 1, l] = abs(e2)
            W[q + 2, l] = abs(e1)
            W[q + 3, l] = abs(e2)
            W[q + 4, l] = abs(sv)
            W[q + 5, l] = abs(sv)
    for r in range(18):
        a = P[row0 + r // 6, _EXPONENT_COLUMNS[r % 6]]  # the batch's (one P for every vehicle)
        for l in range(n):
            W[W_QP + r, l] = vpow(W[W_QB + r, l], a)
    for j in range(3):
        p = P[row0 + j]
        c1 = core_slope(p[13], p[4])
        c2 = core_slope(p[14], p[5])
        cs = core_slope(p[15], p[11])
        q = W_QP + 6 * j
        for l in range(n):
            e1 = W[W_B + 3 * j, l]
            e2 = W[W_B + 3 * j + 1, l]
            sv = W[W_B + 3 * j + 2, l]
            nw = nu_omega(
                e1,
                e2,
                W[q, l],
                W[q + 1, l],
                W[q + 2, l],
                W[q + 3, l],
                p[0],
                p[1],
                p[2],
                p[3],
                p[13],
                p[14],
                c1,
                c2,
            )
            ur = -p[8] * signed_power(sv, W[q + 4, l], 0.0, 0.0) - p[9] * signed_power(
                sv, W[q + 5, l], p[15], cs
            )  # reaching law (68)
            W[W_V + j, l] = ur - nw + W[W_AR + j, l] - W[W_DH + j, l]  # (67) with (71)
            W[W_SS + j, l] = sv
            W[W_IN + j, l] = clip(W[W_IN + j, l] + dt * nw, -p[12], p[12])
        for l in range(n):
            if W[W_ACT, l] > 0.0:
                S[l, sb0 + 4 * j] = W[W_IN + j, l]


@njit(cache=True, inline="always")
def axis_law_lanes(law, S, sb0, P, row0, W, dt, emax):  # type: ignore[no-untyped-def]
    """The axis laws of one loop for the vehicles where ``W[W_ACT]`` is set (see
    :func:`fnhntsmc_lanes`): FNHNTSMC on lanes, the other laws one vehicle at a time."""
    if law == LAW_FNHNTSMC:
        fnhntsmc_lanes(S, sb0, P, row0, W, dt, emax)
        return
    for l in range(W.shape[1]):
        if W[W_ACT, l] > 0.0:
            for j in range(3):
                v, sv = axis_law(
                    law,
                    W[W_E1 + j, l],
                    W[W_E2 + j, l],
                    W[W_AR + j, l],
                    W[W_DH + j, l],
                    S,
                    l,
                    sb0 + 4 * j,
                    P[row0 + j],
                    dt,
                    emax,
                )
                W[W_V + j, l] = v
                W[W_SS + j, l] = sv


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
def cascade_step(t, dt, P, S, pos, vel, eul, rates, rpos, rvel, racc, reul, reulr, reula, out, W, R):  # type: ignore[no-untyped-def]
    """One control tick for N vehicles (S: N x SW; the scratch W: W_ROWS x N and R: R_ROWS x N, the
    caller's, :class:`controller.cascade.CascadeController` allocates them). Returns the number of
    vehicles that got the safe reaction (non-finite measurement); -1 if a reference entry is
    non-finite."""
    mode = int(P[ROW_IDS, 2])
    OP = P[ROW_OBS_POS]
    OA = P[ROW_OBS_ATT]
    if not (
        _all_finite(rpos)
        and _all_finite(rvel)
        and _all_finite(racc)
        and _all_finite(reul)
        and _all_finite(reulr)
        and _all_finite(reula)
    ):
        return -1
    # the phases run one after the other over the whole batch, each on lane-major scratch (W: W_ROWS
    # x N, R: R_ROWS x N, the caller's), so that the observers' and FNHNTSMC's lane loops vectorise
    n_safe = _sense_lanes(t, dt, P, S, pos, vel, eul, rates, out, W)
    if mode != MODE_ATTITUDE_ONLY and OP[OB_ENABLED] > 0.0:
        yx = S_YEX if OP[OB_HELD] > 0.0 else -1
        efeso_lanes(S, S_POBS, W[W_YP:], W[W_FP:], W[W_ACTP], W[W_TS], dt, OP, False, yx, R)
    if mode != MODE_RATES_THRUST and OA[OB_ENABLED] > 0.0:
        efeso_lanes(S, S_AOBS, W[W_YA:], W[W_FA:], W[W_ACTA], W[W_TS], dt, OA, True, -1, R)
    n_safe += _control_lanes(t, dt, P, S, pos, vel, eul, rates, rpos, rvel, racc, reul, reulr, reula, out, W)
    return n_safe


# lane-major scratch of the cascade's phases, value r of vehicle i at W[r, i] (W_ROWS x N)
W_OK = 0  # 1: the vehicle's measurements are finite (0: it got the safe reaction)
W_TS = 1  # time since the controller's start
W_ACTP = 2  # 1: the position observer steps this tick
W_ACTA = 3  # 1: the attitude observer steps this tick
W_DE = 4  # 4..6 Euler-angle rates
W_VM = 7  # 7..9 measured / reconstructed velocity
W_YP = 10  # 10..12 position observer: measurement, 13..15 model input F
W_FP = 13
W_YA = 16  # 16..18 attitude observer: measurement, 19..21 model input F
W_FA = 19
W_ACT = 22  # 1: the lane's axis laws run (the loop's inputs below are set)
W_E1 = 23  # 23..25 axis-law inputs: e1, 26..28 e2, 29..31 the reference's acceleration, 32..34 d-hat
W_E2 = 26
W_AR = 29
W_DH = 32
W_V = 35  # 35..37 axis-law outputs: v (the PID position loop's F^d too), 38..40 s
W_SS = 38
W_IN = 41  # FNHNTSMC: 41..43 the integral of (64) per axis, 44..52 (e1, e2, s) per axis,
W_B = 44  # 53..70 the bases of its 18 powers, 71..88 the powers
W_QB = 53
W_QP = 71
W_ROWS = 89


@njit(cache=True, inline="always")
def _sense_lanes(t, dt, P, S, pos, vel, eul, rates, out, W):  # type: ignore[no-untyped-def]
    """The cascade's first phase: measurement checks, Euler rates, the reconstructed
    velocity and the observers' inputs (lane-major in ``W``). Returns the safe-reaction count."""
    mode = int(P[ROW_IDS, 2])
    L = P[ROW_LIM]
    OP = P[ROW_OBS_POS]
    OA = P[ROW_OBS_ATT]
    m = L[L_MASS]
    g = L[L_G]
    n_safe = 0
    vm = np.empty(3)  # a per-lane temporary, allocated once per call (an allocation per lane cost ~30 ns)
    for l in range(W.shape[1]):
        W[W_OK, l] = 0.0
        W[W_ACTP, l] = 0.0
        W[W_ACTA, l] = 0.0
    for l in range(W.shape[1]):
        i = l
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
        W[W_OK, l] = 1.0
        W[W_TS, l] = t - S[i, S_T0]
        ph = eul[i, 0]
        th = eul[i, 1]
        ps = eul[i, 2]
        dphi, dth, dpsi = _euler_rates(ph, th, rates[i, 0], rates[i, 1], rates[i, 2])
        W[W_DE, l] = dphi
        W[W_DE + 1, l] = dth
        W[W_DE + 2, l] = dpsi
        for c in range(OW):
            out[i, c] = math.nan
        # ---------------- measured / reconstructed translational velocity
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
            W[W_VM + j, l] = vm[j]
        # ---------------- observers' inputs, from the command applied over the last period
        sph = math.sin(ph)
        cph = math.cos(ph)
        sth = math.sin(th)
        cth = math.cos(th)
        sps = math.sin(ps)
        cps = math.cos(ps)
        col3 = (cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth)
        if mode != MODE_ATTITUDE_ONLY and OP[OB_ENABLED] > 0.0 and S[i, S_INIT] > 0.0:
            W[W_ACTP, l] = 1.0
            up = S[i, S_PREV_T] / m
            for j in range(3):
                W[W_YP + j, l] = pos[i, j]
                W[W_FP + j, l] = -up * col3[j] + (g if j == 2 else 0.0)  # (28)
        fN = _f_n(L, dphi, dth, dpsi)
        if mode != MODE_RATES_THRUST and OA[OB_ENABLED] > 0.0 and S[i, S_INIT] > 0.0:
            W[W_ACTA, l] = 1.0
            for j in range(3):
                W[W_YA + j, l] = eul[i, j]
                W[W_FA + j, l] = fN[j] + S[i, S_PREV_TAU + j] / L[L_J + j]  # f^N + g^N u of (26)
    return n_safe


@njit(cache=True, inline="always")
def _f_n(L, dphi, dth, dpsi):  # type: ignore[no-untyped-def]
    """f^N of (26): the gyroscopic coupling of the nominal inertia."""
    jx = L[L_J]
    jy = L[L_J + 1]
    jz = L[L_J + 2]
    return ((jy - jz) / jx * dth * dpsi, (jz - jx) / jy * dphi * dpsi, (jx - jy) / jz * dphi * dth)


@njit(cache=True, inline="always")
def _control_lanes(t, dt, P, S, pos, vel, eul, rates, rpos, rvel, racc, reul, reulr, reula, out, W):  # type: ignore[no-untyped-def]
    """The cascade's phases after the observers: position-loop inputs (the PID
    position loop whole), the position axis laws on lanes, thrust and tilt extraction with the
    attitude-loop inputs (the rate and PID attitude loops whole), the attitude axis laws on lanes,
    torques and the final guard. Returns the safe-reaction count."""
    law_pos = int(P[ROW_IDS, 0])
    law_att = int(P[ROW_IDS, 1])
    mode = int(P[ROW_IDS, 2])
    emax = P[ROW_LIM, L_EMAX]
    if mode != MODE_ATTITUDE_ONLY:
        _position_inputs(dt, P, S, pos, vel, rpos, rvel, racc, out, W)
        if law_pos != LAW_PID:
            axis_law_lanes(law_pos, S, S_PLAW, P, 0, W, dt, emax)
    _attitude_inputs(dt, P, S, eul, rates, reul, reulr, reula, out, W)
    if mode != MODE_RATES_THRUST and law_att != LAW_PID:
        axis_law_lanes(law_att, S, S_ALAW, P, 3, W, dt, emax)
    return _finish_lanes(P, S, eul, out, W)


@njit(cache=True, inline="always")
def _position_inputs(dt, P, S, pos, vel, rpos, rvel, racc, out, W):  # type: ignore[no-untyped-def]
    """Velocity estimate out; the PID position loop whole (its F^d to ``W[W_V]``); for the other
    laws the axis-law inputs ``W[W_E1 .. W_DH]`` of the lanes that fly (``W[W_ACT]``)."""
    law_pos = int(P[ROW_IDS, 0])
    L = P[ROW_LIM]
    OP = P[ROW_OBS_POS]
    emax = L[L_EMAX]
    use_obs = OP[OB_ENABLED] > 0.0
    vsp = np.empty(3)  # allocated once per call, every element set before use in each lane
    for l in range(W.shape[1]):
        W[W_ACT, l] = 0.0
        if W[W_OK, l] == 0.0:
            continue
        i = l
        vm = (W[W_VM, l], W[W_VM + 1, l], W[W_VM + 2, l])
        for j in range(3):
            vj = S[i, S_POBS + 3 + j] if use_obs else vm[j]
            out[i, O_VEST + j] = vj
        if law_pos == LAW_PID:
            # PX4 PositionControl: P on position -> velocity set-point (limited)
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
                W[W_V + j, l] = p[1] * ev + S[i, sb] - p[3] * S[i, sb + 3] + _row(racc, i, j)
                out[i, O_SPOS + j] = math.nan
        else:
            W[W_ACT, l] = 1.0
            for j in range(3):
                dh = S[i, S_POBS + 6 + j] if use_obs else 0.0
                W[W_E1 + j, l] = pos[i, j] - _row(rpos, i, j)
                W[W_E2 + j, l] = out[i, O_VEST + j] - _row(rvel, i, j)
                W[W_AR + j, l] = _row(racc, i, j)
                W[W_DH + j, l] = dh
                out[i, O_DPOS + j] = dh if use_obs else math.nan


@njit(cache=True, inline="always")
def _attitude_inputs(dt, P, S, eul, rates, reul, reulr, reula, out, W):  # type: ignore[no-untyped-def]
    """Thrust and tilt extraction from the position loop's F^d (``W[W_V]``), the set-points and
    thrust out; the rate outer loop and the PID attitude loop whole; for the other laws the
    attitude axis-law inputs ``W[W_E1 .. W_DH]`` (``W[W_ACT]``)."""
    law_pos = int(P[ROW_IDS, 0])
    law_att = int(P[ROW_IDS, 1])
    mode = int(P[ROW_IDS, 2])
    L = P[ROW_LIM]
    OA = P[ROW_OBS_ATT]
    m = L[L_MASS]
    g = L[L_G]
    # per-lane temporaries, allocated once per call (each lane sets every element before reading it)
    eu_ref = np.empty(3)
    eu_rate_ref = np.empty(3)
    eu_acc_ref = np.empty(3)
    e1a = np.empty(3)
    w = np.empty(3)
    wsp = np.empty(3)
    for l in range(W.shape[1]):
        W[W_ACT, l] = 0.0
        if W[W_OK, l] == 0.0:
            continue
        i = l
        ph = eul[i, 0]
        th = eul[i, 1]
        ps = eul[i, 2]
        deul = (W[W_DE, l], W[W_DE + 1, l], W[W_DE + 2, l])
        if mode == MODE_ATTITUDE_ONLY:
            uz = L[L_HELD]
            for j in range(3):
                eu_ref[j] = _row(reul, i, j)
                eu_rate_ref[j] = _row(reulr, i, j)
                eu_acc_ref[j] = _row(reula, i, j)
        else:
            fd = (W[W_V, l], W[W_V + 1, l], W[W_V + 2, l])
            if law_pos != LAW_PID:
                for j in range(3):
                    out[i, O_SPOS + j] = W[W_SS + j, l]
            uz, phd, thd, fx, fy, fz = extract_thrust_attitude(fd[0], fd[1], fd[2], ps, L)  # measured yaw
            if law_pos == LAW_PID:
                # velocity-error feedback of the integrator with anti-windup after limiting
                lim = (fx, fy, fz)
                for j in range(3):
                    sb = S_PLAW + 4 * j
                    ev = S[i, sb + 1]
                    arw = ev - (2.0 / P[j, 1]) * (fd[j] - lim[j])  # PX4 ARW gain 2/K_P
                    S[i, sb] = clip(S[i, sb] + dt * P[j, 2] * arw, -P[j, 7], P[j, 7])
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
        for j in range(3):
            e1a[j] = wrap_pi(eul[i, j] - eu_ref[j])
        if mode == MODE_RATES_THRUST:
            # attitude -> rate outer loop; the autopilot closes the rate loop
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
            W[W_ACT, l] = 1.0
            use_obs = OA[OB_ENABLED] > 0.0
            for j in range(3):
                dh = S[i, S_AOBS + 6 + j] if use_obs else 0.0
                W[W_E1 + j, l] = e1a[j]
                W[W_E2 + j, l] = deul[j] - eu_rate_ref[j]
                W[W_AR + j, l] = eu_acc_ref[j]
                W[W_DH + j, l] = dh
                out[i, O_DATT + j] = dh if use_obs else math.nan


@njit(cache=True, inline="always")
def _finish_lanes(P, S, eul, out, W):  # type: ignore[no-untyped-def]
    """Torques from the attitude axis laws (``W[W_V]``, where ``W[W_ACT]``), the final guard."""
    mode = int(P[ROW_IDS, 2])
    L = P[ROW_LIM]
    n_safe = 0
    for l in range(W.shape[1]):
        if W[W_OK, l] == 0.0:
            continue
        i = l
        if W[W_ACT, l] > 0.0:
            fN = _f_n(L, W[W_DE, l], W[W_DE + 1, l], W[W_DE + 2, l])
            for j in range(3):
                tau_j = L[L_J + j] * (W[W_V + j, l] - fN[j])  # (67): u = (u_r + u_eq)/g^N
                tau_j = clip(tau_j, -L[L_TAUMAX + j], L[L_TAUMAX + j])
                out[i, O_TAU + j] = tau_j
                out[i, O_SATT + j] = W[W_SS + j, l]
                S[i, S_PREV_TAU + j] = tau_j
        # ---------------- final guard: never NaN/inf to an actuator
        bad = not math.isfinite(out[i, O_THRUST])
        for j in range(3):
            if mode == MODE_RATES_THRUST:
                bad = bad or not math.isfinite(out[i, O_RATES + j])
            else:
                bad = bad or not math.isfinite(out[i, O_TAU + j])
        if bad:
            _safe_output(out, i, L, eul[i, 2])
            n_safe += 1
        S[i, S_INIT] = 1.0
    return n_safe

"""x^a for x >= 0 in plain arithmetic, so that LLVM vectorises it across the lanes of a loop.

``math.pow`` is a call into libm, which the loop vectoriser cannot widen (this LLVM has no SVML): a
lane loop of the FNHNTSMC cascade that calls it runs one vehicle at a time. :func:`vpow` is a
port of SLEEF's ``xpow`` (Shibata & Petrogalli, "SLEEF: A Portable Vectorized Library of C
Standard Mathematical Functions", IEEE TPDS 2020; ``src/libm/sleefsimddp.c``, Boost licence):
log(x) as a double-double from a table-free polynomial, times ``a``, then exp of that
double-double, in SLEEF's FMA form: every fused multiply-add is an explicit ``llvm.fma`` (numba never
contracts a * b + c by itself), which is IEEE-754's fusedMultiplyAdd, one rounding, on any CPU (an
FMA instruction, scalar or vector, or libm's correctly rounded ``fma`` where there is none), so its
bits are the same on every machine and at every vector width. SLEEF gives its error as
1.0 ulp; ``tests/test_vpow.py`` holds it to within 1 ulp of ``math.pow`` (glibc, correctly rounded
in practice) on the exponents and magnitudes the laws use.

Domain: x >= 0 (the laws' sign^a wrappers pass |x|), any finite a. x = 0 gives 0 for a > 0 and 1
for a = 0; x = +inf gives +inf for a > 0; NaN gives NaN. a = 1 returns x itself and a = 0 returns
1, as ``pow`` does.
"""

from __future__ import annotations

from typing import Any

from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

_L2U = 0.69314718055966295651160180568695068359375  # ln 2, upper part (trailing zeros)
_L2L = 0.28235290563031577122588448175013436025525412068e-12
_R_LN2 = 1.442695040888963407359924681001892137426645954152985934135449406931
_LN2_HI = 0.693147180559945286226764
_LN2_LO = 2.319046813846299558417771e-17
_C_HI = 0.666666666666666629659233
_C_LO = 3.80554962542412056336616e-17
_LOG_DBL_MAX = float.fromhex("0x1.62e42fefa39efp+9")  # log(DBL_MAX), SLEEF misc.h
_DBL_MIN = 2.2250738585072014e-308
_TWO64 = 18446744073709551616.0
_DBL_MAX = 1.7976931348623157e308


def _bits_typer(typingctx, x):  # type: ignore[no-untyped-def]
    """The IEEE-754 bits of a float64 as an int64 (a bitcast, free in registers)."""

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


def _float_typer(typingctx, i):  # type: ignore[no-untyped-def]
    """The float64 whose IEEE-754 bits are the int64 ``i``."""

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


def _fma_typer(typingctx, x, y, z):  # type: ignore[no-untyped-def]
    """x y + z with one rounding (IEEE-754 fusedMultiplyAdd): an FMA instruction where the CPU has
    one (and in vector form in a vectorised loop), else libm's fma, correctly rounded too: the same
    bits everywhere."""

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.fma(*args)

    return types.float64(types.float64, types.float64, types.float64), codegen


_bits: Any = intrinsic(_bits_typer)
_float: Any = intrinsic(_float_typer)
_fma: Any = intrinsic(_fma_typer)


@njit(cache=True, inline="always", error_model="numpy")
def vpow(x, a):  # type: ignore[no-untyped-def]
    """x^a for x >= 0 (see the module text for the edge cases); branch-free, so it vectorises.

    One flat body: SLEEF's double-double helpers of its FMA build (``src/common/dd.h``, named in
    the comments) expanded in place, in their order of operations. numba's inliner costs seconds
    per nested ``inline="always"`` call at every call site (a law with four nested powers took
    37 s to compile, the flat body about 2 s); callers keep ONE ``vpow`` in their code and loop
    over the powers they need (``controller._kernel.fnhntsmc_lanes``)."""
    xs = x if (x > 0.0 and x <= _DBL_MAX) else 1.0  # keep the arithmetic finite; fixed below
    # ---- logk(xs): log(xs) as the double-double (lh, ll)
    o = xs < _DBL_MIN
    d = xs * _TWO64 if o else xs
    e = ((_bits(d * (1.0 / 0.75)) >> 52) & 0x7FF) - 0x3FF
    m = _float(_bits(d) - (e << 52))  # d 2^-e, in [0.75, 1.5)
    e = e - 64 if o else e
    s_ = -1.0 + m  # ddadd2(-1, m)
    v_ = s_ - -1.0
    ah = s_
    al = (-1.0 - (s_ - v_)) + (m - v_)
    s_ = 1.0 + m  # ddadd2(1, m)
    v_ = s_ - 1.0
    bh = s_
    bl = (1.0 - (s_ - v_)) + (m - v_)
    t_ = 1.0 / bh  # dddiv(a, b)
    xh = ah * t_
    u_ = _fma(t_, ah, -xh)
    w_ = _fma(-bl, t_, _fma(-bh, t_, 1.0))
    xl = _fma(xh, w_, _fma(al, t_, u_))
    x2h = xh * xh  # ddsqu(x)
    x2l = _fma(xh + xh, xl, _fma(xh, xh, -x2h))
    x2 = x2h
    x4 = x2 * x2
    x8 = x4 * x4
    x16 = x8 * x8
    t = _fma(
        x16,
        0.116255524079935043668677,
        _fma(
            x8,
            _fma(
                x4,
                _fma(x2, 0.103239680901072952701192, 0.117754809412463995466069),
                _fma(x2, 0.13332981086846273921509, 0.153846227114512262845736),
            ),
            _fma(
                x4,
                _fma(x2, 0.181818180850050775676507, 0.222222222230083560345903),
                _fma(x2, 0.285714285714249172087875, 0.400000000000000077715612),
            ),
        ),
    )
    fe = float(e)
    sh = _LN2_HI * fe  # ddmul(ln 2, e)
    sl = _fma(_LN2_LO, fe, _fma(_LN2_HI, fe, -sh))
    s_ = sh + xh * 2.0  # ddadd(s, 2 x)
    sl = (((sh - s_) + xh * 2.0) + sl) + xl * 2.0
    sh = s_
    yh = x2h * xh  # ddmul(x2, x): x^3
    yl = _fma(x2h, xl, _fma(x2l, xh, _fma(x2h, xh, -yh)))
    ch = yh * _C_HI  # ddmul(x^3, c)
    cl = _fma(yh, _C_LO, _fma(yl, _C_HI, _fma(yh, _C_HI, -ch)))
    s_ = sh + ch  # ddadd(s, x^3 c)
    sl = (((sh - s_) + ch) + sl) + cl
    sh = s_
    zh = x2h * yh  # ddmul(x2, x^3): x^5
    zl = _fma(x2h, yl, _fma(x2l, yh, _fma(x2h, yh, -zh)))
    th = zh * t  # ddmul(x^5, t)
    tl = _fma(zl, t, _fma(zh, t, -th))
    lh = sh + th  # ddadd(s, x^5 t)
    ll = (((sh - lh) + th) + sl) + tl
    # ---- ddmul(log, a)
    dh = lh * a
    dl = _fma(ll, a, _fma(lh, a, -dh))
    # ---- expk(dh, dl)
    u = (dh + dl) * _R_LN2
    dq = (u + 6755399441055744.0) - 6755399441055744.0  # rint, ties to even (|u| < 2^51)
    q = int(dq)
    y_ = dq * -_L2U  # ddadd2(d, -q L2U)
    s_ = dh + y_
    v_ = s_ - dh
    sl = ((dh - (s_ - v_)) + (y_ - v_)) + dl
    sh = s_
    y_ = dq * -_L2L  # ddadd2(s, -q L2L)
    s_ = sh + y_
    v_ = s_ - sh
    sl = ((sh - (s_ - v_)) + (y_ - v_)) + sl
    sh = s_
    s_ = sh + sl  # ddnormalize
    sl = (sh - s_) + sl
    sh = s_
    s2 = sh * sh
    s4 = s2 * s2
    s8 = s4 * s4
    u = _fma(
        s8,
        _fma(sh, 2.51069683420950419527139e-08, 2.76286166770270649116855e-07),
        _fma(
            s4,
            _fma(
                s2,
                _fma(sh, 2.75572496725023574143864e-06, 2.48014973989819794114153e-05),
                _fma(sh, 0.000198412698809069797676111, 0.0013888888939977128960529),
            ),
            _fma(
                s2,
                _fma(sh, 0.00833333333332371417601081, 0.0416666666665409524128449),
                _fma(sh, 0.166666666666666740681535, 0.500000000000000999200722),
            ),
        ),
    )
    th = 1.0 + sh  # ddadd(1, s)
    tl = ((1.0 - th) + sh) + sl
    qh = sh * sh  # ddsqu(s)
    ql = _fma(sh + sh, sl, _fma(sh, sh, -qh))
    ph = qh * u  # ddmul(s^2, u)
    pl = _fma(ql, u, _fma(qh, u, -ph))
    s_ = th + ph  # ddadd(t, s^2 u)
    tl = (((th - s_) + ph) + tl) + pl
    th = s_
    r = th + tl
    h = q >> 1  # r 2^q in two factors: q down to -1074 and up to 1024, no overflow, no flush
    r = r * _float((h + 1023) << 52) * _float((q - h + 1023) << 52)
    r = 0.0 if dh < -1000.0 else r
    # ---- edge cases
    r = _INF if dh > _LOG_DBL_MAX else r
    r = (0.0 if a > 0.0 else (1.0 if a == 0.0 else _INF)) if x == 0.0 else r
    r = (_INF if a > 0.0 else (1.0 if a == 0.0 else 0.0)) if x > _DBL_MAX else r
    r = x if a == 1.0 else r
    r = 1.0 if a == 0.0 else r
    return x + a if (x != x or a != a) else r


_INF = float("inf")

"""FNHNTSMC with a linear core: the seed's law outside a small ball, a linear loop inside (issue #15).

**The finding it answers** (docs/results.md, chatter study). At hover the printed FNHNTSMC never
comes to rest: it limit-cycles at 2.5-3 Hz, ±2.2 mrad of roll with ideal motors and ±30 mrad with
a 30 ms motor lag. The amplitude does not change from 250 to 2000 Hz of control rate, nor with the
position sensing rate, so it is not discretisation chattering (an implicit discretisation of the
``sign^a`` terms, which removes that, cannot remove this). It is the classical limit cycle of a
homogeneous law of negative degree behind a lag: the ``sign^a(x)``, ``a < 1``, terms have an
unbounded small-signal gain at ``x = 0``, so any phase lag in the loop (observer, zero-order hold,
motors, the attitude loop under the position loop) gives a cycle. Linear cores on the *position*
loop's terms remove it (the attitude loop's cores change nothing measurable).

**The remedy.** In the position loop each ``sign^a(x)`` with ``a < 1`` -- the ``gamma_1``, ``gamma_2``
terms of nu (65) and the ``beta`` term of the reaching law (68) -- becomes ``x d^(a-1)`` for
``|x| < d`` (``controller._kernel.lpow``: continuous, the same value at ``±d``). Outside the core the
law is the printed one, so its fixed-time convergence (Theorems 1-3) holds up to the core: the
vehicle reaches the ball in the printed law's fixed time, then converges exponentially. The core
width comes from one number, the bandwidth ``omega_c`` of the linear loop inside it: the e1 term's
gain ``k1 d1^(gamma_1 - 1)`` is ``omega_c^2``, so ``d1 = (omega_c^2 / k1)^(1 / (gamma_1 - 1))`` per axis;
``d2`` is the e2 at which the two nu terms balance at ``e1 = d1`` (``k2 d2^gamma_2 = k1 d1^gamma_1``), and the
sliding variable (a velocity) shares ``d2``. With the seed's §4 gains the default 2.4 rad/s gives
``d1`` = 5.1 cm (x, y) and 23 cm (z).

Gains: every FNHNTSMC gain as the seed gives it, the attitude EFESO from fnhntsmc's tuned knobs
(``tuned_as``), plus ``core_bandwidth_rad_s``. Kernel: ``LAW_FNHNTSMC`` with cores.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.cascade import LawInfo
from controller.gains import HomogeneousLoopGains
from controller.interface import FloatArray
from controller.laws.fnhntsmc import Fnhntsmc, FnhntsmcGains
from specs import param


@dataclass(frozen=True, slots=True)
class FnhntsmcLcGains(FnhntsmcGains):
    """FNHNTSMC's gains (seed §4) and the bandwidth of the position loop's linear core (its range is
    checked by the inherited ``__post_init__``, whose ``check_ranges`` reads every field)."""

    core_bandwidth_rad_s: float = param(
        2.4,
        doc="bandwidth omega_c of the linear position loop inside the core (sets the core widths); "
        "0: no core (the printed law)",
        unit="rad/s",
        min=0.0,
        max=20.0,
        source="bench choice: well under the attitude loop's bandwidth, and its core (5 cm in x, y) "
        "holds the printed law's hover cycle (about 1 mm with a 30 ms motor lag)",
    )


def core_widths(lg: HomogeneousLoopGains, g: FnhntsmcLcGains) -> list[tuple[float, float, float]]:
    """(d_e1, d_e2, d_s) per axis of one loop for the core bandwidth of ``g`` (zeros: no core)."""
    w = g.core_bandwidth_rad_s
    if w == 0.0:
        return [(0.0, 0.0, 0.0)] * 3
    out = []
    for k1, k2 in zip(lg.k1, lg.k2, strict=True):
        d1 = (w * w / k1) ** (1.0 / (g.gamma1 - 1.0))
        d2 = (k1 / k2 * d1**g.gamma1) ** (1.0 / g.gamma2)
        out.append((d1, d2, d2))
    return out


class FnhntsmcLc(Fnhntsmc):
    """FNHNTSMC + EFESO with a linear core on the position loop's sign^a, a < 1, terms."""

    info = LawInfo(
        "fnhntsmc_lc",
        "FNHNTSMC + EFESO, position loop linear inside a small core (hover limit cycle removed; #15)",
        "seed §3.1-3.3 outside the core; controller/laws/fnhntsmc_lc.py (the finding and the remedy)",
        "seed §4 and fnhntsmc's tuned attitude EFESO; core bandwidth a bench choice",
    )
    gains_type = FnhntsmcLcGains
    tuned_as = "fnhntsmc"

    def pack_position(self, gains: FnhntsmcGains) -> FloatArray:
        if not isinstance(gains, FnhntsmcLcGains):
            raise TypeError(f"fnhntsmc_lc needs FnhntsmcLcGains, got {type(gains).__name__}")
        rows = super().pack_position(gains)
        rows[:, 13:16] = core_widths(gains.position, gains)
        return rows

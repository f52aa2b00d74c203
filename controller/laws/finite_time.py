"""The finite-time law (33) of [59] inside FNHNTSMC's sliding structure: no omega terms, no observer.

Gains: the seed's FNHNTSMC k1, k2, k^s, so the comparison of Tables 2-3 isolates omega and the
observer. Kernel: ``LAW_FNHNTSMC`` with kbar = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller import _kernel as K
from controller.cascade import CascadeController, LawInfo, homogeneous_rows
from controller.gains import SEED_ATTITUDE, SEED_POSITION, HomogeneousLoopGains
from controller.interface import FloatArray
from controller.laws.fnhntsmc import FnhntsmcGains
from specs import check_ranges, param, shared_with


@dataclass(frozen=True, slots=True)
class FiniteTimeGains:
    """The finite-time law (33) ([59]) in the same sliding-mode structure, no omega, no observer.

    Default gains: the seed's FNHNTSMC k1, k2, k^s (so the comparison isolates omega and the observer).
    """

    attitude: HomogeneousLoopGains = param(SEED_ATTITUDE, doc="attitude loop (kbar unused)", source="seed §4")
    position: HomogeneousLoopGains = param(SEED_POSITION, doc="position loop (kbar unused)", source="seed §4")
    gamma1: float = shared_with(FnhntsmcGains, "gamma1")
    gamma2: float = shared_with(FnhntsmcGains, "gamma2")
    alpha: float = shared_with(FnhntsmcGains, "alpha")
    beta: float = shared_with(FnhntsmcGains, "beta")

    def __post_init__(self) -> None:
        check_ranges(self)


_ZERO = (0.0, 0.0, 0.0)


def _no_bar(lg: HomogeneousLoopGains) -> HomogeneousLoopGains:
    return HomogeneousLoopGains(lg.k1, lg.k2, _ZERO, _ZERO, lg.k1_s, lg.k2_s, lg.integral_limit)


class FiniteTime(CascadeController):
    """The finite-time law (33) of [59] inside the same sliding structure, no omega, no observer."""

    info = LawInfo(
        "finite_time",
        "Finite-time law (33) [59]: FNHNTSMC structure without omega terms and observer",
        "seed §2.3 eq. (33) (from [59]); comparison of Tables 2-3",
        "seed §4 k1, k2, k^s (same as fnhntsmc)",
    )
    gains_type = FiniteTimeGains
    kernel_laws = (K.LAW_FNHNTSMC, K.LAW_FNHNTSMC)

    def pack_position(self, gains: FiniteTimeGains) -> FloatArray:
        g = gains
        return homogeneous_rows(_no_bar(g.position), g.gamma1, g.gamma2, 1.5, 1.5, g.alpha, g.beta)

    def pack_attitude(self, gains: FiniteTimeGains) -> FloatArray:
        g = gains
        return homogeneous_rows(_no_bar(g.attitude), g.gamma1, g.gamma2, 1.5, 1.5, g.alpha, g.beta)

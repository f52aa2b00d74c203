"""Robust adaptive nonsingular fast TSMC (ref. [70]), the attitude comparison of seed §5.1.3.

Gains: base values here, then the one tuning procedure (knobs ``pos``, ``att``, ``robust``).
Kernel: ``LAW_RANFTSMC``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from controller import _kernel as K
from controller.cascade import TUNED_ORIGIN, CascadeController, LawInfo, kernel_rows
from controller.gains import Triple, check_triples
from controller.interface import FloatArray
from controller.tuning import BANDWIDTH_SPACE, scale3
from specs import check_ranges, param


@dataclass(frozen=True, slots=True)
class RanftsmcLoopGains:
    """Robust adaptive nonsingular fast TSMC (ref. [70] style, NFTSM of Yang & Yang 2011):
    s = e1 + a sign^g(e1) + b sign^(p/q)(e2), 1 < p/q < 2, g > p/q;
    v = acc_d - (1/(b p/q)) sign^(2-p/q)(e2)(1 + a g |e1|^(g-1)) - (k_hat + k0) sign(s),
    k_hat' = mu |s| - leak k_hat (sigma-modification), 0 <= k_hat <= k_max."""

    a: Triple = param(doc="a", unit="unit^(1-g)", min=0, open_min=True, source="[70]; bench base, tuned")
    b: Triple = param(doc="b", unit="s^(p/q)", min=0, open_min=True, source="[70]; bench base, tuned")
    gamma: float = param(2.0, doc="g (> p/q)", min=1, open_min=True, source="[70]; bench choice")
    p_over_q: float = param(
        1.4, doc="p/q", min=1, max=2, open_min=True, open_max=True, source="[70]; bench choice"
    )
    mu: float = param(2.0, doc="adaptation rate mu", min=0, open_min=True, source="[70]; bench base, tuned")
    leak: float = param(0.1, doc="sigma-modification leak", min=0, source="bench choice")
    k_max: float = param(20.0, doc="adaptive gain bound", min=0, open_min=True, source="bench base, tuned")
    k0: float = param(0.1, doc="fixed switching gain", min=0, source="bench base, tuned")

    def __post_init__(self) -> None:
        check_triples(self)
        check_ranges(self)
        if not self.gamma > self.p_over_q:
            raise ValueError(f"RanftsmcLoopGains.gamma={self.gamma} must exceed p_over_q={self.p_over_q}")


@dataclass(frozen=True, slots=True)
class RanftsmcGains:
    position: RanftsmcLoopGains = param(
        RanftsmcLoopGains(a=(0.5, 0.5, 0.5), b=(0.8, 0.8, 0.8), k_max=5.0),
        doc="position loop",
        source="bench base values, then tuned",
    )
    attitude: RanftsmcLoopGains = param(
        RanftsmcLoopGains(a=(0.2, 0.2, 0.3), b=(0.25, 0.25, 0.35), k_max=30.0),
        doc="attitude loop",
        source="bench base values, then tuned",
    )


def nftsm_rows(lg: RanftsmcLoopGains) -> FloatArray:
    return kernel_rows(lg.a, lg.b, lg.gamma, lg.p_over_q, lg.mu, lg.leak, lg.k_max, lg.k0)


class Ranftsmc(CascadeController):
    """Robust adaptive nonsingular fast TSMC (ref. [70]), attitude comparison of §5.1.3."""

    info = LawInfo(
        "ranftsmc",
        "Robust adaptive nonsingular fast terminal SMC (ref. [70]), seed §5.1.3 / Table 6",
        "seed §5.1.3, Table 6, ref. [70]",
        TUNED_ORIGIN,
    )
    gains_type = RanftsmcGains
    kernel_laws = (K.LAW_RANFTSMC, K.LAW_RANFTSMC)
    tuning_space = BANDWIDTH_SPACE

    def pack_position(self, gains: RanftsmcGains) -> FloatArray:
        return nftsm_rows(gains.position)

    def pack_attitude(self, gains: RanftsmcGains) -> FloatArray:
        return nftsm_rows(gains.attitude)

    @classmethod
    def gains_from_knobs(cls, knobs: Mapping[str, float]) -> Any:
        cp, ca, r = float(knobs["pos"]), float(knobs["att"]), float(knobs["robust"])
        b = RanftsmcGains()

        def nf(lg: RanftsmcLoopGains, c: float) -> RanftsmcLoopGains:
            # s = e1 + a e1^g + b e2^pq : time scale 1/c -> b scaled by c^-pq
            return dataclasses.replace(
                lg, b=scale3(lg.b, c ** (-lg.p_over_q)), mu=lg.mu * r, k_max=lg.k_max * r, k0=lg.k0 * r
            )

        return RanftsmcGains(nf(b.position, cp), nf(b.attitude, ca))

"""FCS 3: CNTSMC [59] on position + the continuous twisting algorithm [14] on attitude.

Gains: base values here, then the one tuning procedure (knobs ``pos``, ``att``, ``robust``).
Kernel: ``LAW_CNTSMC`` (position) and ``LAW_CTC`` (attitude).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller import _kernel as K
from controller.cascade import TUNED_ORIGIN, CascadeController, LawInfo
from controller.gains import Triple, check_open, check_positive, check_triples
from controller.interface import FloatArray
from controller.tuning import BANDWIDTH_SPACE, scale3


@dataclass(frozen=True, slots=True)
class CntsmcLoopGains:
    """CNTSMC ([59] as summarised by the seed): s = e2 + int(k1 sign^g1 e1 + k2 sign^g2 e2),
    v = u_n - (eta + T |u_n|) sign(s), u_n = -k1 sign^g1 e1 - k2 sign^g2 e2 + acc_d."""

    k1: Triple
    k2: Triple
    eta: Triple  # [unit/s^2]
    t_gain: Triple  # T [-]
    gamma1: float = 0.6
    gamma2: float = 0.75
    integral_limit: float = 10.0

    def __post_init__(self) -> None:
        check_triples(self)
        check_positive(self, "k1", "k2", "integral_limit")
        check_positive(self, "eta", "t_gain", allow_zero=True)
        check_open(self, "gamma1", 0.0, 1.0)
        check_open(self, "gamma2", 0.0, 1.0)


@dataclass(frozen=True, slots=True)
class CtcLoopGains:
    """Continuous twisting algorithm (ref. [14], Torres-Gonzalez, Fridman, Moreno 2015):
    v = -k1 sign^(1/3)(e1) - k2 sign^(1/2)(e2) + eta, eta' = -k3 sign(e1) - k4 sign(e2),
    k_i = c_i L^(2/3, 1/2, 1, 1) with c = (7, 5, 2.3, 1.1) and L the disturbance-derivative bound."""

    lipschitz: Triple  # L [rad/s^3]
    coeffs: tuple[float, float, float, float] = (7.0, 5.0, 2.3, 1.1)
    eta_limit: float = 100.0  # [rad/s^2] clip of the integral state, choice

    def __post_init__(self) -> None:
        check_positive(self, "lipschitz", "coeffs", "eta_limit")
        if len(self.lipschitz) != 3 or len(self.coeffs) != 4:
            raise ValueError("CtcLoopGains.lipschitz needs 3 entries and coeffs 4")

    def k(self, j: int) -> tuple[float, float, float, float]:
        lj = self.lipschitz[j]
        c = self.coeffs
        return (c[0] * lj ** (2 / 3), c[1] * lj**0.5, c[2] * lj, c[3] * lj)


@dataclass(frozen=True, slots=True)
class CntsmcCtcGains:
    """FCS 3: CNTSMC [59] for position + CTC [14] for attitude. Base values, then tuned."""

    position: CntsmcLoopGains = CntsmcLoopGains(
        k1=(1.75, 1.75, 3.2), k2=(2.28, 2.28, 1.2), eta=(0.3, 0.3, 0.3), t_gain=(0.05, 0.05, 0.05)
    )
    attitude: CtcLoopGains = CtcLoopGains(lipschitz=(4.0, 4.0, 2.0))


class CntsmcCtc(CascadeController):
    """FCS 3: CNTSMC [59] on position + continuous twisting [14] on attitude."""

    info = LawInfo(
        "cntsmc_ctc",
        "FCS3 CNTSMC [59] (with (eta+T|u|)sign(s)) for position + CTC [14] for attitude",
        "seed Table 4 FCS 3, refs. [59], [14]",
        TUNED_ORIGIN,
    )
    gains_type = CntsmcCtcGains
    kernel_laws = (K.LAW_CNTSMC, K.LAW_CTC)
    tuning_space = BANDWIDTH_SPACE

    def pack_position(self, gains: CntsmcCtcGains) -> FloatArray:
        pos = np.zeros((3, K.PW))
        p = gains.position
        for j in range(3):
            pos[j, :7] = (p.k1[j], p.k2[j], p.gamma1, p.gamma2, p.eta[j], p.t_gain[j], p.integral_limit)
        return pos

    def pack_attitude(self, gains: CntsmcCtcGains) -> FloatArray:
        att = np.zeros((3, K.PW))
        for j in range(3):
            att[j, :5] = (*gains.attitude.k(j), gains.attitude.eta_limit)
        return att

    @classmethod
    def gains_from_knobs(cls, knobs: Mapping[str, float]) -> Any:
        cp, ca, r = float(knobs["pos"]), float(knobs["att"]), float(knobs["robust"])
        b = CntsmcCtcGains()
        p = b.position
        pos = CntsmcLoopGains(
            scale3(p.k1, cp * cp),
            scale3(p.k2, cp),
            scale3(p.eta, r),
            scale3(p.t_gain, r),
            p.gamma1,
            p.gamma2,
            p.integral_limit,
        )
        # CTC gains scale with L^(2/3), L^(1/2), L, L: bandwidth c <-> L scaled by c^2 x robust
        att = CtcLoopGains(scale3(b.attitude.lipschitz, ca * ca * r), b.attitude.coeffs, b.attitude.eta_limit)
        return CntsmcCtcGains(pos, att)

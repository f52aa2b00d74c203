"""FCS 3: CNTSMC [59] on position + the continuous twisting algorithm [14] on attitude.

Gains: base values here, then the one tuning procedure (knobs ``pos``, ``att``, ``robust``).
Kernel: ``LAW_CNTSMC`` (position) and ``LAW_CTC`` (attitude).
"""

from __future__ import annotations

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
class CntsmcLoopGains:
    """CNTSMC ([59] as summarised by the seed): s = e2 + int(k1 sign^g1 e1 + k2 sign^g2 e2),
    v = u_n - (eta + T |u_n|) sign(s), u_n = -k1 sign^g1 e1 - k2 sign^g2 e2 + acc_d."""

    k1: Triple = param(doc="k_1", min=0, open_min=True, source="[59]; base = seed §4 FNHNTSMC k1, tuned")
    k2: Triple = param(doc="k_2", min=0, open_min=True, source="[59]; base = seed §4 FNHNTSMC k2, tuned")
    eta: Triple = param(doc="switching gain eta", unit="unit/s^2", min=0, source="[59]; bench base, tuned")
    t_gain: Triple = param(doc="T of (eta + T |u_n|)", unit="-", min=0, source="[59]; bench base, tuned")
    gamma1: float = param(0.6, doc="gamma_1", min=0, max=1, open_min=True, open_max=True, source="seed §4")
    gamma2: float = param(0.75, doc="gamma_2", min=0, max=1, open_min=True, open_max=True, source="seed §4")
    integral_limit: float = param(
        10.0, doc="anti-windup clip of the integral", min=0, open_min=True, source="bench choice"
    )

    def __post_init__(self) -> None:
        check_triples(self)
        check_ranges(self)


@dataclass(frozen=True, slots=True)
class CtcLoopGains:
    """Continuous twisting algorithm (ref. [14], Torres-Gonzalez, Fridman, Moreno 2015):
    v = -k1 sign^(1/3)(e1) - k2 sign^(1/2)(e2) + eta, eta' = -k3 sign(e1) - k4 sign(e2),
    k_i = c_i L^(2/3, 1/2, 1, 1) with c = (7, 5, 2.3, 1.1) and L the disturbance-derivative bound."""

    lipschitz: Triple = param(
        doc="L, the disturbance-derivative bound",
        unit="rad/s^3",
        min=0,
        open_min=True,
        source="bench base, tuned",
    )
    coeffs: tuple[float, float, float, float] = param(
        (7.0, 5.0, 2.3, 1.1),
        doc="c_1..c_4",
        min=0,
        open_min=True,
        source="[14] (Torres-Gonzalez et al. 2015)",
    )
    eta_limit: float = param(
        100.0, doc="clip of the integral state", unit="rad/s^2", min=0, open_min=True, source="bench choice"
    )

    def __post_init__(self) -> None:
        check_ranges(self)
        if len(self.lipschitz) != 3 or len(self.coeffs) != 4:
            raise ValueError("CtcLoopGains.lipschitz needs 3 entries and coeffs 4")

    def k(self, j: int) -> tuple[float, float, float, float]:
        lj = self.lipschitz[j]
        c = self.coeffs
        return (c[0] * lj ** (2 / 3), c[1] * lj**0.5, c[2] * lj, c[3] * lj)


@dataclass(frozen=True, slots=True)
class CntsmcCtcGains:
    """FCS 3: CNTSMC [59] for position + CTC [14] for attitude. Base values, then tuned."""

    position: CntsmcLoopGains = param(
        CntsmcLoopGains(
            k1=(1.75, 1.75, 3.2), k2=(2.28, 2.28, 1.2), eta=(0.3, 0.3, 0.3), t_gain=(0.05, 0.05, 0.05)
        ),
        doc="CNTSMC position loop",
        source="bench base values, then tuned",
    )
    attitude: CtcLoopGains = param(
        CtcLoopGains(lipschitz=(4.0, 4.0, 2.0)),
        doc="CTC attitude loop",
        source="bench base values, then tuned",
    )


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
        p = gains.position
        return kernel_rows(p.k1, p.k2, p.gamma1, p.gamma2, p.eta, p.t_gain, p.integral_limit)

    def pack_attitude(self, gains: CntsmcCtcGains) -> FloatArray:
        a = gains.attitude
        return kernel_rows(*zip(a.k(0), a.k(1), a.k(2), strict=True), a.eta_limit)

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

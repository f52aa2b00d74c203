"""The backstepping family: IBSMC (FCS 2, with the integral term) and RBSSMC (without), ref. [21].

One module for both, since RBSSMC is IBSMC with lam = 0: :class:`BacksteppingLaw` packs the
gains and maps the tuning knobs (``pos``, ``att``, ``robust``) for both; each law declares its
:class:`~controller.cascade.LawInfo`, gains record (a position and an attitude
:class:`~controller.gains.BacksteppingLoopGains`), kernel code and surface. Gains: base values
here, then the one tuning procedure. Kernel: ``LAW_IBSMC`` / ``LAW_RBSSMC``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from controller import _kernel as K
from controller.cascade import TUNED_ORIGIN, CascadeController, LawInfo, backstepping_rows
from controller.gains import BacksteppingLoopGains
from controller.interface import FloatArray
from controller.tuning import BANDWIDTH_SPACE, scale_backstepping
from specs import param


class BacksteppingLaw(CascadeController):
    """Backstepping SMC on position and attitude; ``integral`` selects the integral surface."""

    #: The sliding surface has the integral term lam int e1 (ibsmc) or not (rbssmc).
    integral: ClassVar[bool] = True
    tuning_space = BANDWIDTH_SPACE

    def pack_position(self, gains: Any) -> FloatArray:
        return backstepping_rows(gains.position, self.integral)

    def pack_attitude(self, gains: Any) -> FloatArray:
        return backstepping_rows(gains.attitude, self.integral)

    @classmethod
    def gains_from_knobs(cls, knobs: Mapping[str, float]) -> Any:
        cp, ca, r = float(knobs["pos"]), float(knobs["att"]), float(knobs["robust"])
        b = cls.gains_type()
        return cls.gains_type(scale_backstepping(b.position, cp, r), scale_backstepping(b.attitude, ca, r))


#: Base values of the family (then tuned): RBSSMC is the same loops without the integral term.
POSITION_BASE = BacksteppingLoopGains(
    c1=(1.5, 1.5, 1.5), c2=(1.5, 1.5, 1.5), lam=(0.5, 0.5, 0.5), k_sw=(0.5, 0.5, 0.5)
)
ATTITUDE_BASE = BacksteppingLoopGains(
    c1=(6.0, 6.0, 4.0), c2=(6.0, 6.0, 4.0), lam=(2.0, 2.0, 1.0), k_sw=(3.0, 3.0, 1.0)
)


def without_integral(lg: BacksteppingLoopGains) -> BacksteppingLoopGains:
    """The same loop with lam = 0 (RBSSMC's surface)."""
    return dataclasses.replace(lg, lam=(0.0, 0.0, 0.0))


@dataclass(frozen=True, slots=True)
class IbsmcGains:
    """FCS 2 (ref. [21]): IBSMC on position and attitude. Base values, then tuned."""

    position: BacksteppingLoopGains = param(POSITION_BASE, doc="position loop", source="bench base, tuned")
    attitude: BacksteppingLoopGains = param(ATTITUDE_BASE, doc="attitude loop", source="bench base, tuned")


class Ibsmc(BacksteppingLaw):
    """FCS 2: integral backstepping SMC with sign (ref. [21] style); chattering expected."""

    info = LawInfo(
        "ibsmc",
        "FCS2 integral backstepping SMC with sign switching, position+attitude (ref. [21])",
        "seed Table 4 FCS 2, ref. [21]",
        TUNED_ORIGIN,
    )
    gains_type = IbsmcGains
    kernel_laws = (K.LAW_IBSMC, K.LAW_IBSMC)
    integral = True


@dataclass(frozen=True, slots=True)
class RbssmcGains:
    """Robust backstepping SMC (ref. [21]), attitude comparisons of §5.1.3: the IBSMC base, lam = 0."""

    position: BacksteppingLoopGains = param(
        without_integral(POSITION_BASE), doc="position loop (no integral)", source="IBSMC base, tuned"
    )
    attitude: BacksteppingLoopGains = param(
        without_integral(ATTITUDE_BASE), doc="attitude loop (no integral)", source="IBSMC base, tuned"
    )


class Rbssmc(BacksteppingLaw):
    """Robust backstepping SMC (ref. [21]), the attitude comparison of seed §5.1.3."""

    info = LawInfo(
        "rbssmc",
        "Robust backstepping SMC (ref. [21]), attitude comparison of seed §5.1.3 / Table 6",
        "seed §5.1.3, Table 6, ref. [21]",
        TUNED_ORIGIN,
    )
    gains_type = RbssmcGains
    kernel_laws = (K.LAW_RBSSMC, K.LAW_RBSSMC)
    integral = False

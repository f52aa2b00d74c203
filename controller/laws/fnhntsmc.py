"""FNHNTSMC + EFESO, the seed's law: fixed-time non-switching homogeneous NTSMC (§3.1-3.3).

Gains: seed §4; the attitude EFESO, which the seed does not give, comes from the one tuning
procedure (knobs ``obs_c``, ``obs_d``; ``controller/tuned_gains.toml``). Kernel: ``LAW_FNHNTSMC``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from controller import _kernel as K
from controller.cascade import CascadeController, LawInfo, homogeneous_rows
from controller.gains import (
    ATTITUDE_EFESO,
    SEED_ATTITUDE,
    SEED_POSITION,
    EfesoGains,
    HomogeneousLoopGains,
)
from controller.interface import FloatArray
from specs import check_ranges, param


@dataclass(frozen=True, slots=True)
class FnhntsmcGains:
    """FNHNTSMC + EFESO (seed §3.1-3.3), defaults = seed §4."""

    attitude: HomogeneousLoopGains = param(SEED_ATTITUDE, doc="attitude loop", source="seed §4 (i)")
    position: HomogeneousLoopGains = param(
        SEED_POSITION, doc="position loop (kbar not given: kbar = k)", source="seed §4 (ii)"
    )
    gamma1: float = param(
        0.6,
        doc="gamma_1 = gamma / (2 - gamma) (Remark 10 / §2.3)",
        min=0,
        max=1,
        open_min=True,
        open_max=True,
        source="seed §4",
    )
    gamma2: float = param(
        0.75, doc="gamma_2 = gamma", min=0, max=1, open_min=True, open_max=True, source="seed §4"
    )
    gamma1_bar: float = param(
        1.67,
        doc="gammabar_1 = gammabar / (2 - gammabar)",
        min=1,
        max=3,
        open_min=True,
        open_max=True,
        source="seed §4",
    )
    gamma2_bar: float = param(
        1.25, doc="gammabar_2 = gammabar", min=1, max=2, open_min=True, open_max=True, source="seed §4"
    )
    alpha: float = param(
        1.2,
        doc="reaching law (68) exponent > 1",
        min=1,
        max=3,
        open_min=True,
        open_max=True,
        source="seed §4",
    )
    beta: float = param(
        0.8,
        doc="reaching law (68) exponent in (0, 1)",
        min=0,
        max=1,
        open_min=True,
        open_max=True,
        source="seed §4",
    )
    observer_position: EfesoGains = param(doc="position EFESO", source="seed §4", default_factory=EfesoGains)
    observer_attitude: EfesoGains = param(
        ATTITUDE_EFESO, doc="attitude EFESO", source="not in the seed: the one tuning procedure"
    )

    def __post_init__(self) -> None:
        check_ranges(self)
        # homogeneity recurrence with gamma_3 = 1: gamma_1 = gamma_2 / (2 - gamma_2)
        if abs(self.gamma1 - self.gamma2 / (2.0 - self.gamma2)) > 0.02 * self.gamma1:
            raise ValueError(
                f"FnhntsmcGains.gamma1={self.gamma1} violates gamma1 = gamma2/(2-gamma2) (Rem. 10)"
            )
        if abs(self.gamma1_bar - self.gamma2_bar / (2.0 - self.gamma2_bar)) > 0.02 * self.gamma1_bar:
            raise ValueError(
                f"FnhntsmcGains.gamma1_bar={self.gamma1_bar} violates gamma1_bar = gamma2_bar/(2-gamma2_bar)"
            )

    @property
    def gamma(self) -> float:
        """gamma = gamma_n = gamma_2 (§2.3)."""
        return self.gamma2

    @property
    def gamma_bar(self) -> float:
        """gammabar = gammabar_n = gammabar_2 (Remark 10)."""
        return self.gamma2_bar


#: FNHNTSMC's knobs: only the attitude EFESO is not given by the seed (§4 gives the position observer).
FNHNTSMC_SPACE: dict[str, tuple[float, float]] = {"obs_c": (0.25, 4.0), "obs_d": (1.0 / 64.0, 64.0)}


def fnhntsmc_attitude_observer(obs_c: float, obs_d: float) -> EfesoGains:
    """The attitude EFESO at knobs ``obs_c``, ``obs_d`` (both [-], 1.0 = :data:`ATTITUDE_EFESO`).

    Parameters
    ----------
    obs_c : float
        Time scale of the high-power phase relative to the base c = 3: rho_bar_i^theta =
        (3 obs_c)^i rho_bar_i^xi, rho_bar_i^xi = the seed's §4 (5, 10, 12). Positive.
    obs_d : float
        d_bar^theta = 270 obs_d [rad/s^3] (the Lipschitz bound of Assumption 2 for the attitude
        loop; it sets the fractional-phase gains, §3.3). Positive.

    Returns
    -------
    EfesoGains
        sigma_bar, rho_bar, T_u, error limit etc. as :data:`ATTITUDE_EFESO` (seed §4 where given).
    """
    if not (math.isfinite(obs_c) and math.isfinite(obs_d) and obs_c > 0.0 and obs_d > 0.0):
        raise ValueError(f"obs_c={obs_c!r}, obs_d={obs_d!r} must be finite and > 0")
    pos = EfesoGains()
    c = 3.0 * obs_c
    rb = pos.rho_bar_gains
    return dataclasses.replace(
        ATTITUDE_EFESO,
        d_bar=ATTITUDE_EFESO.d_bar * obs_d,
        rho_bar_gains=(rb[0] * c, rb[1] * c**2, rb[2] * c**3),
    )


class Fnhntsmc(CascadeController):
    """FNHNTSMC + EFESO, seed §3.1-3.3: (64)-(68), (71), (73), observers (74)-(76)."""

    info = LawInfo(
        "fnhntsmc",
        "Fixed-time non-switching homogeneous NTSMC + EFESO (seed §3.1-3.3, eqs. 64-76)",
        "seed §3.1-3.3, eqs. (34)-(36), (64)-(68), (71), (73)-(76); gains §4",
        "seed §4; attitude EFESO (not in the seed) tuned per target (tuned_gains.toml); position kbar = k",
    )
    gains_type = FnhntsmcGains
    kernel_laws = (K.LAW_FNHNTSMC, K.LAW_FNHNTSMC)
    tuning_space = FNHNTSMC_SPACE

    def _args(self, g: FnhntsmcGains) -> tuple[float, float, float, float, float, float]:
        return (g.gamma1, g.gamma2, g.gamma1_bar, g.gamma2_bar, g.alpha, g.beta)

    def pack_position(self, gains: FnhntsmcGains) -> FloatArray:
        return homogeneous_rows(gains.position, *self._args(gains))

    def pack_attitude(self, gains: FnhntsmcGains) -> FloatArray:
        return homogeneous_rows(gains.attitude, *self._args(gains))

    def observers(self, gains: FnhntsmcGains) -> tuple[EfesoGains | None, EfesoGains | None]:
        return gains.observer_position, gains.observer_attitude

    @classmethod
    def gains_from_knobs(cls, knobs: Mapping[str, float]) -> Any:
        obs = fnhntsmc_attitude_observer(float(knobs["obs_c"]), float(knobs["obs_d"]))
        return cls.gains_type(observer_attitude=obs)  # a variant's own gains record (fnhntsmc_lc)

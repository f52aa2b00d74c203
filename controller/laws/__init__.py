"""Every control law on the bench, one module per law or family (how to add one: README.md here).

:data:`LAWS` lists them in the order ``bench controllers`` shows; ``controller.registry`` builds
its table from it.
"""

from __future__ import annotations

from controller.cascade import CascadeController
from controller.laws.backstepping import Ibsmc, Rbssmc
from controller.laws.cntsmc_ctc import CntsmcCtc
from controller.laws.finite_time import FiniteTime
from controller.laws.fnhntsmc import Fnhntsmc
from controller.laws.fnhntsmc_lc import FnhntsmcLc
from controller.laws.pid import Pid
from controller.laws.ranftsmc import Ranftsmc

LAWS: tuple[type[CascadeController], ...] = (
    Fnhntsmc,
    FnhntsmcLc,
    FiniteTime,
    Pid,
    Ibsmc,
    CntsmcCtc,
    Ranftsmc,
    Rbssmc,
)

__all__ = ["LAWS", "CntsmcCtc", "FiniteTime", "Fnhntsmc", "FnhntsmcLc", "Ibsmc", "Pid", "Ranftsmc", "Rbssmc"]

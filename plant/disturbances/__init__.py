"""External disturbances of the true plant, one module per kind on one template (README.md here).

* :class:`DrydenConfig` (``dryden.py``) - Dryden turbulence + mean wind, seed §4.2(a).
* :class:`FanConfig` (``fan.py``) - the seed's §5.1.3.2 fan.
* :class:`LoadConfig` (``load.py``) - the seed's §5.1.3.1 attached load.

Each config is declared with :func:`specs.param`; a scenario's ``[disturbances.*]`` sections are
these records. :class:`Disturbances` owns the random streams and composes the configured kinds
for the jitted plant kernel (``plant/_kernels.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from plant import _kernels as K
from plant._rng import seed_states, vehicle_generators
from plant.disturbances.base import DisturbanceKind, FloatArray
from plant.disturbances.dryden import DrydenConfig, dryden_low_altitude, mean_wind_log_profile
from plant.disturbances.fan import FanConfig
from plant.disturbances.load import LoadConfig

__all__ = [
    "Disturbances",
    "DrydenConfig",
    "FanConfig",
    "LoadConfig",
    "dryden_low_altitude",
    "mean_wind_log_profile",
]


class Disturbances:
    """The run's external disturbances and their random streams (advanced by the plant).

    Parameters
    ----------
    rng : numpy.random.Generator or sequence of Generator, optional
        The run's seeded Generator (split into one stream per vehicle with ``spawn``), or one
        Generator per vehicle. Required when Dryden or the fan is configured.
    dryden : DrydenConfig, optional
    fan : FanConfig, optional
    load : LoadConfig, optional

    Notes
    -----
    The object is bound to a vehicle count by the plant that owns it (``bind``); one
    Disturbances instance serves exactly one plant. Each vehicle draws 5 normals per step
    for Dryden and 3 for the fan when configured, independently of the other vehicles.
    """

    def __init__(
        self,
        rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
        *,
        dryden: DrydenConfig | None = None,
        fan: FanConfig | None = None,
        load: LoadConfig | None = None,
    ) -> None:
        if (dryden is not None or fan is not None) and rng is None:
            raise ValueError("Disturbances: a numpy Generator is required for Dryden or fan turbulence")
        self._rng = rng
        self._dryden = dryden
        self._fan = fan
        self._load = load
        #: The configured kinds, in kernel packing order; each follows plant/disturbances/base.py.
        self._kinds: tuple[DisturbanceKind, ...] = tuple(c for c in (dryden, fan, load) if c is not None)
        #: Every switching time: each switch is a function of ``t >= threshold`` only.
        self._thresholds = tuple(sorted(t for c in self._kinds for t in c.thresholds()))
        # [lo, hi): the window of sim times in which nothing switches, around the last
        # prepared time; empty until the first prepare
        self._lo = math.inf
        self._hi = -math.inf
        self.load_on = False
        self.n = 0
        self._dt = -1.0
        self.dc = np.zeros(K.ND)
        self.rs = np.zeros((0, 4), dtype=np.uint64)
        self.ds = np.zeros((0, K.NS))
        self._was_on = [False] * len(self._kinds)

    @property
    def dryden(self) -> DrydenConfig | None:
        """The Dryden configuration (fixed at construction)."""
        return self._dryden

    @property
    def fan(self) -> FanConfig | None:
        """The fan configuration (fixed at construction)."""
        return self._fan

    @property
    def load(self) -> LoadConfig | None:
        """The load configuration (fixed at construction)."""
        return self._load

    @property
    def valid_until_s(self) -> float:
        """First switching time after the last prepared step start [s] (``inf``: none left).

        Every step starting in ``[t_prepared, valid_until_s)`` sees the same switches, so a plant
        may advance through it without calling :meth:`prepare` again.
        """
        return self._hi

    @property
    def window(self) -> tuple[float, float]:
        """``[lo, hi)``: every step starting in it, at the last prepared ``dt``, finds
        :meth:`prepare` a no-op (empty before the first prepare)."""
        return self._lo, self._hi

    @property
    def is_bound(self) -> bool:
        return self.n > 0

    def bind(self, n: int) -> None:
        """Create the per-vehicle streams and stationary filter states for ``n`` vehicles."""
        if self.n:
            if n != self.n:
                raise ValueError(f"Disturbances already bound to {self.n} vehicles, not {n}")
            return
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.n = n
        if self._rng is not None:
            self.rs = seed_states(vehicle_generators(self._rng, n))
        else:
            self.rs = np.ones((n, 4), dtype=np.uint64)
        self.ds = np.zeros((n, K.NS))
        self._configure(1e-3)
        K.init_wind_states(self.rs, self.ds, self.dc)

    def _configure(self, dt: float) -> None:
        """(Re)compute the exact discretisation for step ``dt``."""
        self._dt = dt
        for kind in self._kinds:
            kind.pack(self.dc, dt)

    def prepare(self, t_s: float, dt_s: float) -> list[str]:
        """Set the switches for the step starting at ``t_s``; return new event kinds.

        Also sets :attr:`load_on` (the load is attached at ``t_s``) and :attr:`valid_until_s`.
        """
        if self._lo <= t_s < self._hi and dt_s == self._dt:
            # no switching time since the last call: the switches are already set
            return []
        if not self.n:
            raise RuntimeError("Disturbances.prepare before bind()")
        if dt_s != self._dt:
            self._configure(dt_s)
        if t_s == t_s:
            self._lo = max((th for th in self._thresholds if th <= t_s), default=-math.inf)
            self._hi = min((th for th in self._thresholds if th > t_s), default=math.inf)
        else:  # NaN time: no window, every call takes this path
            self._lo, self._hi = math.inf, -math.inf
        self.load_on = self.load_active(t_s)
        events: list[str] = []
        for k, kind in enumerate(self._kinds):
            if kind is self._load:
                continue  # load_on above
            self._was_on[k], new = kind.switch(t_s, self.dc, self._was_on[k])
            events += new
        return events

    def load_active(self, t_s: float) -> bool:
        """Whether the configured load is attached at ``t_s``."""
        return self.load is not None and t_s >= self.load.attach_s

    def advance(self, t_s: float, dt_s: float) -> FloatArray:
        """Advance the wind alone by one step and return it, (n, 3) NED [m/s].

        For standalone wind studies; a plant owning this object advances it itself, so do
        not call both.
        """
        if dt_s <= 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s={dt_s!r} must be a positive finite step [s]")
        self.prepare(t_s, dt_s)
        out = np.zeros((self.n, 3))
        K.wind_only(self.rs, self.ds, self.dc, out)
        return out

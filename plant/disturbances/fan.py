"""The seed's §5.1.3.2 industrial fan: a directed wind with first-order spin-up and Gauss-Markov
turbulence, switched on at ``start_s`` and off at ``stop_s``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant import _kernels as K
from plant.disturbances.base import FloatArray, check_direction
from specs import check_ranges, param

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class FanConfig:
    """A fan blowing on the vehicle (seed: 140 W, 0.5 m). ``[disturbances.fan]`` is this record."""

    enabled: bool = param(
        False, doc="switch the fan on (the scenario's switch; a plant applies what it gets)"
    )
    start_s: float = param(0.0, doc="fan on at", unit="s", min=0, max=1e9, source="seed §5.1.3.2: from t = 0")
    stop_s: float = param(1e9, doc="fan off at", unit="s", min=0, max=1e9, source="bench choice: never")
    speed_m_s: float = param(
        4.0,
        doc="mean air speed at the vehicle when spun up",
        unit="m/s",
        min=0.1,
        max=40,
        source="bench choice (0.5 m, 140 W fan at ~1.5 m)",
    )
    direction_ned: Vec3 = param(
        (1.0, 0.0, 0.0),
        doc="direction the air moves, NED (normalised)",
        min=-10,
        max=10,
        source="bench choice",
    )
    turbulence_intensity: float = param(
        0.2, doc="turbulence std as a fraction of the mean speed", min=0, max=2, source="bench choice"
    )
    spin_up_s: float = param(
        1.0, doc="first-order spin-up/-down time constant", unit="s", min=1e-3, max=60, source="bench choice"
    )
    turbulence_time_constant_s: float = param(
        0.3,
        doc="correlation time of the Gauss-Markov turbulence",
        unit="s",
        min=1e-3,
        max=60,
        source="bench choice",
    )

    def __post_init__(self) -> None:
        check_direction("FanConfig", self.direction_ned)
        check_ranges(self)
        if not (self.stop_s > self.start_s):
            raise ValueError(f"FanConfig.stop_s={self.stop_s!r} must be > start_s={self.start_s!r}")

    # -- the template (plant/disturbances/base.py)
    def thresholds(self) -> tuple[float, ...]:
        return (self.start_s, self.stop_s)

    def pack(self, dc: FloatArray, dt_s: float) -> None:
        d = np.asarray(self.direction_ned, dtype=np.float64)
        dc[K.D_FAN_EN] = 1.0
        dc[K.D_FAN_ASPIN] = math.exp(-dt_s / self.spin_up_s)
        at = math.exp(-dt_s / self.turbulence_time_constant_s)
        sig_f = self.turbulence_intensity * self.speed_m_s
        dc[K.D_FAN_ATURB] = at
        dc[K.D_FAN_BTURB] = sig_f * math.sqrt(max(1.0 - at * at, 0.0))
        dc[K.D_FAN_DIR : K.D_FAN_DIR + 3] = d / np.linalg.norm(d)
        dc[K.D_FAN_NOM] = self.speed_m_s
        dc[K.D_FAN_SIG] = sig_f

    def switch(self, t_s: float, dc: FloatArray, was_on: bool) -> tuple[bool, list[str]]:
        on = self.start_s <= t_s < self.stop_s
        dc[K.D_FAN_TARGET] = self.speed_m_s if on else 0.0
        return on, ([("fan_on" if on else "fan_off")] if on != was_on else [])

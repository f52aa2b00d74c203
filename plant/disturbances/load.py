"""The seed's §5.1.3.1 load: a point mass attached to the airframe at ``attach_s`` (140 g on the
front-left arm). It changes mass and inertia and adds a CoG torque, applied by the plant
(``plant/quadrotor.py``); it needs no kernel constants."""

from __future__ import annotations

from dataclasses import dataclass

from plant.disturbances.base import FloatArray
from specs import check_ranges, param

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class LoadConfig:
    """An attached mass. ``[disturbances.load]`` of a scenario is this record."""

    enabled: bool = param(False, doc="attach the load (the scenario's switch; a plant applies what it gets)")
    mass_kg: float = param(0.14, doc="load mass", unit="kg", min=0, max=10, source="seed §5.1.3.1: 140 g")
    position_body_m: Vec3 = param(
        (0.159, -0.159, 0.0),
        doc="load position in body FRD (front-left arm tip of a 0.225 m arm)",
        unit="m",
        min=-2,
        max=2,
        source="seed §5.1.3.1, Fig. 31: under rotor 3",
    )
    attach_s: float = param(
        0.0, doc="time the load is attached", unit="s", min=0, max=1e7, source="bench choice"
    )

    def __post_init__(self) -> None:
        if len(self.position_body_m) != 3:
            raise ValueError("LoadConfig.position_body_m must have 3 components")
        check_ranges(self)

    # -- the template (plant/disturbances/base.py)
    def thresholds(self) -> tuple[float, ...]:
        return (self.attach_s,)

    def pack(self, dc: FloatArray, dt_s: float) -> None:
        """Nothing to pack: the plant applies the load's mass properties itself."""

    def switch(self, t_s: float, dc: FloatArray, was_on: bool) -> tuple[bool, list[str]]:
        return t_s >= self.attach_s, []

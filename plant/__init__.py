"""The true plant of the bench: 6-DoF quadrotor (seed Sec. 2.2.1), 3-DoF rig, disturbances, sensors.

Pure maths: no Zenoh, no clock (time and step are arguments). See plant/README.md.
"""

from bus.exit import ExitReason
from plant.disturbances import Disturbances, DrydenConfig, FanConfig, LoadConfig
from plant.exit import check_exit
from plant.params import QuadrotorParams, RigParams, nominal, with_uncertainty
from plant.quadrotor import Quadrotor, StepInfo
from plant.rig import GimbalRig
from plant.sensors import MeasuredState, SensorConfig, Sensors
from plant.state import STATE_DIM, make_state

__all__ = [
    "STATE_DIM",
    "Disturbances",
    "DrydenConfig",
    "ExitReason",
    "FanConfig",
    "GimbalRig",
    "LoadConfig",
    "MeasuredState",
    "QuadrotorParams",
    "Quadrotor",
    "RigParams",
    "SensorConfig",
    "Sensors",
    "StepInfo",
    "check_exit",
    "make_state",
    "nominal",
    "with_uncertainty",
]

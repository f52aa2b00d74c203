"""FCS 1: PX4-style cascaded PID (position P -> velocity PID -> attitude P -> rate PID).

Gains: PX4 v1.14 parameter defaults (names in comments). Kernel: ``LAW_PID``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller import _kernel as K
from controller.cascade import CascadeController, LawInfo, kernel_rows
from controller.gains import Triple, check_triples
from controller.interface import FloatArray
from specs import check_ranges, param


@dataclass(frozen=True, slots=True)
class PidGains:
    """PX4 cascaded PID (FCS 1), defaults = PX4 v1.14 parameter defaults (names in each source).

    Source: PX4-Autopilot ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``,
    ``src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp``,
    ``src/lib/rate_control/rate_control.cpp`` and their ``*_params.c``.
    """

    xy_p: float = param(
        0.95, doc="horizontal position P gain", unit="1/s", min=0, open_min=True, source="PX4 v1.14 MPC_XY_P"
    )
    z_p: float = param(
        1.0, doc="vertical position P gain", unit="1/s", min=0, open_min=True, source="PX4 v1.14 MPC_Z_P"
    )
    xy_vel_p: float = param(
        1.8,
        doc="horizontal velocity P gain",
        unit="1/s",
        min=0,
        open_min=True,
        source="PX4 v1.14 MPC_XY_VEL_P_ACC",
    )
    xy_vel_i: float = param(
        0.4, doc="horizontal velocity I gain", unit="1/s^2", min=0, source="PX4 v1.14 MPC_XY_VEL_I_ACC"
    )
    xy_vel_d: float = param(
        0.2, doc="horizontal velocity D gain", unit="-", min=0, source="PX4 v1.14 MPC_XY_VEL_D_ACC"
    )
    z_vel_p: float = param(
        4.0,
        doc="vertical velocity P gain",
        unit="1/s",
        min=0,
        open_min=True,
        source="PX4 v1.14 MPC_Z_VEL_P_ACC",
    )
    z_vel_i: float = param(
        2.0, doc="vertical velocity I gain", unit="1/s^2", min=0, source="PX4 v1.14 MPC_Z_VEL_I_ACC"
    )
    z_vel_d: float = param(
        0.0, doc="vertical velocity D gain", unit="-", min=0, source="PX4 v1.14 MPC_Z_VEL_D_ACC"
    )
    xy_vel_max: float = param(
        12.0,
        doc="horizontal velocity limit",
        unit="m/s",
        min=0,
        open_min=True,
        source="PX4 v1.14 MPC_XY_VEL_MAX",
    )
    z_vel_max_up: float = param(
        3.0, doc="climb rate limit", unit="m/s", min=0, open_min=True, source="PX4 v1.14 MPC_Z_VEL_MAX_UP"
    )
    z_vel_max_dn: float = param(
        1.5, doc="descent rate limit", unit="m/s", min=0, open_min=True, source="PX4 v1.14 MPC_Z_VEL_MAX_DN"
    )
    vel_int_limit: float = param(
        9.81,
        doc="PX4 clamps the vertical velocity integral at g",
        unit="m/s^2",
        min=0,
        open_min=True,
        source="PX4 v1.14 (PositionControl.cpp)",
    )
    vel_deriv_lp_hz: float = param(
        5.0,
        doc="low-pass cutoff of the velocity derivative (D term)",
        unit="Hz",
        min=0,
        open_min=True,
        source="PX4 v1.14 MPC_VELD_LP",
    )
    att_p: Triple = param(
        (6.5, 6.5, 2.8),
        doc="attitude P gains (roll, pitch, yaw)",
        unit="1/s",
        min=0,
        open_min=True,
        source="PX4 v1.14 MC_ROLL_P, MC_PITCH_P, MC_YAW_P",
    )
    rate_p: Triple = param(
        (0.15, 0.15, 0.2),
        doc="rate P gains (normalized torque)",
        unit="s/rad, normalized",
        min=0,
        open_min=True,
        source="PX4 v1.14 MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P",
    )
    rate_i: Triple = param(
        (0.2, 0.2, 0.1),
        doc="rate I gains (normalized)",
        unit="1/rad, normalized",
        min=0,
        source="PX4 v1.14 MC_*RATE_I",
    )
    rate_d: Triple = param(
        (0.003, 0.003, 0.0),
        doc="rate D gains (normalized)",
        unit="s^2/rad, normalized",
        min=0,
        source="PX4 v1.14 MC_*RATE_D",
    )
    rate_int_limit: Triple = param(
        (0.3, 0.3, 0.3),
        doc="rate integrator limits (normalized)",
        unit="normalized",
        min=0,
        open_min=True,
        source="PX4 v1.14 MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM",
    )

    def __post_init__(self) -> None:
        check_triples(self)
        check_ranges(self)


class Pid(CascadeController):
    """FCS 1: PX4-style cascaded PID (position P -> velocity PID -> attitude P -> rate PID)."""

    info = LawInfo(
        "pid",
        "FCS1 PX4-style cascaded PID with PX4 MPC_*/MC_* defaults (seed Table 4)",
        "PX4 PositionControl.cpp, AttitudeControl.cpp, rate_control.cpp (v1.14 defaults)",
        "PX4 v1.14 defaults",
    )
    gains_type = PidGains
    kernel_laws = (K.LAW_PID, K.LAW_PID)

    def pack_position(self, gains: PidGains) -> FloatArray:
        g = gains
        return kernel_rows(
            (g.xy_p, g.xy_p, g.z_p),
            (g.xy_vel_p, g.xy_vel_p, g.z_vel_p),
            (g.xy_vel_i, g.xy_vel_i, g.z_vel_i),
            (g.xy_vel_d, g.xy_vel_d, g.z_vel_d),
            g.xy_vel_max,
            g.z_vel_max_up,
            g.z_vel_max_dn,
            g.vel_int_limit,
            1.0 / (2.0 * np.pi * g.vel_deriv_lp_hz),
        )

    def pack_attitude(self, gains: PidGains) -> FloatArray:
        g, max_rates = gains, self.limits.max_rates_rad_s
        return kernel_rows(g.att_p, g.rate_p, g.rate_i, g.rate_d, max_rates, g.rate_int_limit)

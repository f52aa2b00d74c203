"""FCS 1: PX4-style cascaded PID (position P -> velocity PID -> attitude P -> rate PID).

Gains: PX4 v1.14 parameter defaults (names in comments). Kernel: ``LAW_PID``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller import _kernel as K
from controller.cascade import CascadeController, LawInfo
from controller.gains import Triple, check_positive, check_triples
from controller.interface import FloatArray


@dataclass(frozen=True, slots=True)
class PidGains:
    """PX4 cascaded PID (FCS 1), defaults = PX4 v1.14 parameter defaults (names in comments).

    Source: PX4-Autopilot ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``,
    ``src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp``,
    ``src/lib/rate_control/rate_control.cpp`` and their ``*_params.c``.
    """

    xy_p: float = 0.95  # MPC_XY_P [1/s]
    z_p: float = 1.0  # MPC_Z_P [1/s]
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC [1/s]
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC [1/s^2]
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC [-]
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC [1/s]
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC [1/s^2]
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC [-]
    xy_vel_max: float = 12.0  # MPC_XY_VEL_MAX [m/s]
    z_vel_max_up: float = 3.0  # MPC_Z_VEL_MAX_UP [m/s]
    z_vel_max_dn: float = 1.5  # MPC_Z_VEL_MAX_DN [m/s]
    vel_int_limit: float = 9.81  # PX4 clamps the vertical velocity integral at g [m/s^2]
    vel_deriv_lp_hz: float = 5.0  # MPC_VELD_LP [Hz]: low-pass cutoff of the velocity derivative (D term)
    att_p: Triple = (6.5, 6.5, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P [1/s]
    rate_p: Triple = (0.15, 0.15, 0.2)  # MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P [s/rad, normalized]
    rate_i: Triple = (0.2, 0.2, 0.1)  # MC_*RATE_I [1/rad, normalized]
    rate_d: Triple = (0.003, 0.003, 0.0)  # MC_*RATE_D [s^2/rad, normalized]
    rate_int_limit: Triple = (0.3, 0.3, 0.3)  # MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM [normalized]

    def __post_init__(self) -> None:
        check_triples(self)
        check_positive(
            self, "xy_p", "z_p", "xy_vel_p", "z_vel_p", "xy_vel_max", "z_vel_max_up", "z_vel_max_dn"
        )
        check_positive(self, "vel_int_limit", "vel_deriv_lp_hz", "att_p", "rate_p", "rate_int_limit")
        check_positive(
            self, "xy_vel_i", "xy_vel_d", "z_vel_i", "z_vel_d", "rate_i", "rate_d", allow_zero=True
        )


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
        pos = np.zeros((3, K.PW))
        for j in range(3):
            xy = j < 2
            pos[j, :9] = (
                g.xy_p if xy else g.z_p,
                g.xy_vel_p if xy else g.z_vel_p,
                g.xy_vel_i if xy else g.z_vel_i,
                g.xy_vel_d if xy else g.z_vel_d,
                g.xy_vel_max,
                g.z_vel_max_up,
                g.z_vel_max_dn,
                g.vel_int_limit,
                1.0 / (2.0 * np.pi * g.vel_deriv_lp_hz),
            )
        return pos

    def pack_attitude(self, gains: PidGains) -> FloatArray:
        g = gains
        att = np.zeros((3, K.PW))
        for j in range(3):
            att[j, :6] = (
                g.att_p[j],
                g.rate_p[j],
                g.rate_i[j],
                g.rate_d[j],
                self.limits.max_rates_rad_s[j],
                g.rate_int_limit[j],
            )
        return att

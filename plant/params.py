"""Typed physical parameter records of the true plant (free-flying quadrotor and 3-DoF rig).

Every field is declared once with :func:`specs.param` (unit, admissible range, source, doc);
``__post_init__`` rejects values outside the range with a :class:`ValueError` naming the field,
the value and the range (:func:`specs.check_ranges`). Table 1 of the seed gives
``m, l, g, J``; the rest is chosen for a 1.8 kg DJI-450-class vehicle (10" propellers,
~920 KV motors on 4S), see ``plant/README.md``.

Rotor numbering and spin directions (a seed "finding", see README): rotor 1 front-right,
2 rear-left, 3 front-left, 4 rear-right (the geometry eq. (8) implies, same as PX4 quad-X);
rotors 1, 2 spin about body +z (clockwise seen from above), rotors 3, 4 about -z, which is
what the yaw row (-, -, +, +) of eq. (9) requires. :data:`SPIN_DIRECTIONS` is that sign.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from specs import check_ranges, param
from specs import seed as seed_table1

FloatArray = NDArray[np.float64]

#: Sign of each rotor's spin about body +z (FRD): +1 = clockwise seen from above.
#: Consistent with the yaw row of seed eq. (9): yaw torque = -c_d * sum(s_i * Omega_i^2).
SPIN_DIRECTIONS: tuple[float, float, float, float] = (1.0, 1.0, -1.0, -1.0)
#: Sign of each rotor's contribution to roll (row 2 of eq. (9)) and pitch (row 3).
ROLL_SIGNS: tuple[float, float, float, float] = (-1.0, 1.0, 1.0, -1.0)
PITCH_SIGNS: tuple[float, float, float, float] = (1.0, -1.0, 1.0, -1.0)


def _check_triple(name: str, value: Any, owner: str) -> None:
    if not isinstance(value, tuple) or len(value) != 3:
        raise ValueError(f"{owner}.{name}={value!r}: expected a 3-tuple")


@dataclass(frozen=True, slots=True)
class QuadrotorParams:
    """True physical parameters of one quadrotor (seed Sec. 2.2.1, eqs. (4)-(9), Table 1).

    Each field's unit, range, source and meaning is in its declaration; the X frame's roll/pitch
    moment arm is ``l / sqrt(2)`` (finding, README); ``inertia_kg_m2`` must satisfy the triangle
    inequality of a physical rigid body.
    """

    mass_kg: float = param(
        seed_table1.MASS_KG,
        doc="total mass m",
        unit="kg",
        min=0.05,
        max=100.0,
        source="seed Table 1 (m^N = 1.80)",
    )
    arm_length_m: float = param(
        seed_table1.ARM_LENGTH_M,
        doc="centre to rotor l (X frame: moment arm l/sqrt(2))",
        unit="m",
        min=0.02,
        max=2.0,
        source="seed Table 1 (l = 0.225, centre to rotor)",
    )
    inertia_kg_m2: tuple[float, float, float] = param(
        seed_table1.INERTIA_KG_M2,
        doc="principal moments (Jxx, Jyy, Jzz)",
        unit="kg m^2",
        min=1e-5,
        max=10.0,
        source="seed Table 1 (bifilar pendulum, Fig. 4)",
    )
    gravity_m_s2: float = param(
        seed_table1.GRAVITY_M_S2,
        doc="g",
        unit="m/s^2",
        min=0.0,
        max=25.0,
        source="seed Table 1 (g = 9.81)",
    )
    thrust_coeff: float = param(
        1.2e-5,
        doc="c_t, eq. (7)",
        unit="N/(rad/s)^2",
        min=1e-7,
        max=1e-3,
        source="chosen: 10x4.5 in prop, 4.4 N at ~607 rad/s (hover of 1.8 kg)",
    )
    drag_torque_coeff: float = param(
        2.0e-7,
        doc="c_d, eqs. (8)-(9)",
        unit="N m/(rad/s)^2",
        min=1e-9,
        max=1e-4,
        source="chosen: c_d/c_t = 0.0167 m, typical of 10 in props",
    )
    rotor_inertia_kg_m2: float = param(
        2.8385e-5,
        doc="J_r, gyroscopic torque of eq. (6)",
        unit="kg m^2",
        min=0.0,
        max=1e-3,
        source="Derafa et al. 2006 (J_r = 2.8385e-5), same order as 10 in prop + bell",
    )
    rotor_speed_min_rad_s: float = param(
        100.0,
        doc="Omega_min",
        unit="rad/s",
        min=0.0,
        max=2000.0,
        source="chosen: ESC idle ~950 rpm",
    )
    rotor_speed_max_rad_s: float = param(
        1000.0,
        doc="Omega_max",
        unit="rad/s",
        min=50.0,
        max=5000.0,
        source="chosen: ~9500 rpm, thrust/weight 2.7 at 1.8 kg (DJI-450 class)",
    )
    motor_time_constant_s: float = param(
        0.03,
        doc="first-order motor lag tau_m; 0: ideal motors (rotor speeds follow the command at once, "
        "no rotor-acceleration reaction torque), the seed's model (7)-(9)",
        unit="s",
        min=0.0,
        max=1.0,
        source="chosen: 30 ms, typical BLDC+ESC+10 in prop (the seed's model has no motor dynamics)",
    )
    translational_drag: tuple[float, float, float] = param(
        (0.25, 0.25, 0.30),
        doc="K_a = diag(k_x, k_y, k_z), eq. (5), NED",
        unit="N/(m/s)",
        min=0.0,
        max=10.0,
        source="eq. (5) K_a; chosen 0.25/0.25/0.30 (order of literature values)",
    )
    aero_friction: tuple[float, float, float] = param(
        (5.567e-4, 5.567e-4, 6.354e-4),
        doc="(c_phi, c_theta, c_psi), eq. (6), sign-preserving on body rates",
        unit="N m/(rad/s)^2",
        min=0.0,
        max=1.0,
        source="eq. (6) c_phi,c_theta,c_psi; Derafa et al. 2006 (5.567e-4, 5.567e-4, 6.354e-4)",
    )
    wind_drag_coeff: tuple[float, float, float] = param(
        (0.03, 0.03, 0.06),
        doc="k_d per NED axis, seed Sec. 4.2(a) wind force",
        unit="N/(m/s)^2",
        min=0.0,
        max=1.0,
        source="seed Sec. 4.2(a) k_d; chosen 0.5*rho*C_D*A: A = 0.05 m^2 side, 0.10 m^2 top, C_D = 1",
    )

    def __post_init__(self) -> None:
        owner = "QuadrotorParams"
        for name in ("inertia_kg_m2", "translational_drag", "aero_friction", "wind_drag_coeff"):
            _check_triple(name, getattr(self, name), owner)
        check_ranges(self)
        jxx, jyy, jzz = self.inertia_kg_m2
        if jxx + jyy < jzz or jyy + jzz < jxx or jzz + jxx < jyy:
            raise ValueError(
                f"{owner}.inertia_kg_m2={self.inertia_kg_m2!r} violates the rigid-body triangle "
                "inequality (Jxx + Jyy >= Jzz etc.)"
            )
        if self.rotor_speed_max_rad_s <= self.rotor_speed_min_rad_s:
            raise ValueError(
                f"{owner}.rotor_speed_max_rad_s={self.rotor_speed_max_rad_s!r} must exceed "
                f"rotor_speed_min_rad_s={self.rotor_speed_min_rad_s!r}"
            )
        weight = self.mass_kg * self.gravity_m_s2
        if max_thrust_n(self) < 1.05 * weight:
            raise ValueError(
                f"{owner}: max thrust {max_thrust_n(self):.3g} N < 1.05 x weight {weight:.3g} N "
                "(thrust_coeff / rotor_speed_max_rad_s too small for mass_kg)"
            )


@dataclass(frozen=True, slots=True)
class RigParams:
    """3-DoF spherical-joint attitude test-bed (seed Sec. 5.1.1, Fig. 27): the mounted vehicle
    ``quad`` (same rotors and mixer as in flight) plus the joint; each field's unit, range,
    source and meaning is in its declaration. Yaw is free; roll and pitch hit hard stops."""

    quad: QuadrotorParams = field(default_factory=QuadrotorParams)
    cog_offset_m: float = param(
        0.02,
        doc="CoG along body z from the joint centre (+ below)",
        unit="m",
        min=-0.2,
        max=0.2,
        source="chosen: CoG 2 cm below the spherical joint (seed 5.1.1)",
    )
    joint_viscous_nm_s: float = param(
        0.005,
        doc="viscous joint friction b per body axis",
        unit="N m s/rad",
        min=0.0,
        max=1.0,
        source="chosen: greased ball joint",
    )
    joint_coulomb_nm: float = param(
        0.01,
        doc="Coulomb joint friction c per body axis",
        unit="N m",
        min=0.0,
        max=1.0,
        source="chosen: greased ball joint",
    )
    coulomb_smoothing_rad_s: float = param(
        0.01,
        doc="w_s of the Coulomb smoothing c tanh(w/w_s)",
        unit="rad/s",
        min=1e-4,
        max=1.0,
        source="engineering: tanh(w/w_s) smoothing keeps RK4 smooth",
    )
    roll_limit_rad: float = param(
        math.radians(30.0),
        doc="mechanical stop |phi|",
        unit="rad",
        min=0.01,
        max=1.4,
        source="chosen: +/-30 deg mechanical stop",
    )
    pitch_limit_rad: float = param(
        math.radians(30.0),
        doc="mechanical stop |theta|",
        unit="rad",
        min=0.01,
        max=1.4,
        source="chosen: +/-30 deg mechanical stop",
    )
    frame_inertia_kg_m2: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0),
        doc="extra inertia of moving gimbal parts about the joint",
        unit="kg m^2",
        min=0.0,
        max=1.0,
        source="chosen: moving gimbal parts (0 = none)",
    )
    aero_center_offset_m: float = param(
        -0.03,
        doc="body z of the aerodynamic centre from the joint (- above)",
        unit="m",
        min=-0.3,
        max=0.3,
        source="chosen: rotor plane 3 cm above the joint (FRD z, - = above)",
    )

    def __post_init__(self) -> None:
        if not isinstance(self.quad, QuadrotorParams):
            raise ValueError(f"RigParams.quad={self.quad!r}: expected a QuadrotorParams")
        _check_triple("frame_inertia_kg_m2", self.frame_inertia_kg_m2, "RigParams")
        check_ranges(self)


def nominal() -> QuadrotorParams:
    """Nominal vehicle: seed Table 1 (m, l, g, J) plus the chosen DJI-450-class values.

    Examples
    --------
    >>> nominal().mass_kg
    1.8
    """
    return QuadrotorParams()


def with_uncertainty(
    p: QuadrotorParams,
    mass_frac: float = 0.2,
    inertia_frac: tuple[float, float, float] = (0.3, -0.3, 0.3),
) -> QuadrotorParams:
    """True parameters perturbed as seed Sec. 4.1.2(a): m(1+dm), J_ii(1+dJ_ii).

    Parameters
    ----------
    p : QuadrotorParams
        Nominal parameters (what the controller keeps).
    mass_frac : float
        Relative mass change [-], seed: +0.2.
    inertia_frac : tuple of 3 float
        Relative change of (Jxx, Jyy, Jzz) [-], seed: (+0.3, -0.3, +0.3).

    Returns
    -------
    QuadrotorParams
        The perturbed true parameters (validated). With the seed values and ``nominal()``:
        m = 2.16 kg, J = (0.03016, 0.01743, 0.04446) kg m^2.
    """
    j = p.inertia_kg_m2
    inertia = (j[0] * (1.0 + inertia_frac[0]), j[1] * (1.0 + inertia_frac[1]), j[2] * (1.0 + inertia_frac[2]))
    return replace(p, mass_kg=p.mass_kg * (1.0 + mass_frac), inertia_kg_m2=inertia)


def moment_arm_m(p: QuadrotorParams) -> float:
    """Roll/pitch moment arm [m] of an X frame: ``l / sqrt(2)`` (finding on eq. (8))."""
    return p.arm_length_m / math.sqrt(2.0)


def max_thrust_n(p: QuadrotorParams) -> float:
    """Total thrust with all rotors at Omega_max [N], eq. (7)."""
    return 4.0 * p.thrust_coeff * p.rotor_speed_max_rad_s**2


def hover_rotor_speed_rad_s(p: QuadrotorParams) -> float:
    """Rotor speed at which four rotors carry the weight [rad/s], eq. (7): c_t 4 W^2 = m g."""
    return math.sqrt(p.mass_kg * p.gravity_m_s2 / (4.0 * p.thrust_coeff))


def max_torque_nm(p: QuadrotorParams) -> tuple[float, float, float]:
    """Largest roll, pitch, yaw torque [N m] (two rotors at max, two at min), eq. (9)."""
    d = p.rotor_speed_max_rad_s**2 - p.rotor_speed_min_rad_s**2
    arm = moment_arm_m(p)
    return (2.0 * arm * p.thrust_coeff * d, 2.0 * arm * p.thrust_coeff * d, 2.0 * p.drag_torque_coeff * d)


def rotor_positions_body_m(p: QuadrotorParams) -> FloatArray:
    """(4, 3) rotor hub positions in FRD [m]: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right."""
    a = moment_arm_m(p)
    return np.array([[a, a, 0.0], [-a, -a, 0.0], [a, -a, 0.0], [-a, a, 0.0]])


def as_param_list(params: QuadrotorParams | Sequence[QuadrotorParams], n: int) -> list[QuadrotorParams]:
    """Broadcast one record to ``n`` vehicles or check a per-vehicle sequence has length ``n``."""
    if isinstance(params, QuadrotorParams):
        return [params] * n
    out = list(params)
    if len(out) != n or not all(isinstance(q, QuadrotorParams) for q in out):
        raise ValueError(f"expected one QuadrotorParams or a sequence of {n}, got {len(out)} items")
    return out

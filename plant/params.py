"""Typed physical parameter records of the true plant (free-flying quadrotor and 3-DoF rig).

Every field carries a unit, an admissible range and a source in :data:`QUAD_FIELDS` /
:data:`RIG_FIELDS`; ``__post_init__`` rejects values outside the range with a
:class:`ValueError` naming the field, the value and the range. Table 1 of the seed gives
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
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Sign of each rotor's spin about body +z (FRD): +1 = clockwise seen from above.
#: Consistent with the yaw row of seed eq. (9): yaw torque = -c_d * sum(s_i * Omega_i^2).
SPIN_DIRECTIONS: tuple[float, float, float, float] = (1.0, 1.0, -1.0, -1.0)
#: Sign of each rotor's contribution to roll (row 2 of eq. (9)) and pitch (row 3).
ROLL_SIGNS: tuple[float, float, float, float] = (-1.0, 1.0, 1.0, -1.0)
PITCH_SIGNS: tuple[float, float, float, float] = (1.0, -1.0, 1.0, -1.0)


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """Unit, admissible closed range and source of one parameter."""

    unit: str
    lo: float
    hi: float
    source: str


#: name -> (unit, range, source) for :class:`QuadrotorParams`.
QUAD_FIELDS: dict[str, FieldSpec] = {
    "mass_kg": FieldSpec("kg", 0.05, 100.0, "seed Table 1 (m^N = 1.80)"),
    "arm_length_m": FieldSpec("m", 0.02, 2.0, "seed Table 1 (l = 0.225, centre to rotor)"),
    "inertia_kg_m2": FieldSpec("kg m^2", 1e-5, 10.0, "seed Table 1 (bifilar pendulum, Fig. 4)"),
    "gravity_m_s2": FieldSpec("m/s^2", 0.0, 25.0, "seed Table 1 (g = 9.81)"),
    "thrust_coeff": FieldSpec(
        "N/(rad/s)^2", 1e-7, 1e-3, "chosen: 10x4.5 in prop, 4.4 N at ~607 rad/s (hover of 1.8 kg)"
    ),
    "drag_torque_coeff": FieldSpec(
        "N m/(rad/s)^2", 1e-9, 1e-4, "chosen: c_d/c_t = 0.0167 m, typical of 10 in props"
    ),
    "rotor_inertia_kg_m2": FieldSpec(
        "kg m^2", 0.0, 1e-3, "Derafa et al. 2006 (J_r = 2.8385e-5), same order as 10 in prop + bell"
    ),
    "rotor_speed_min_rad_s": FieldSpec("rad/s", 0.0, 2000.0, "chosen: ESC idle ~950 rpm"),
    "rotor_speed_max_rad_s": FieldSpec(
        "rad/s", 50.0, 5000.0, "chosen: ~9500 rpm, thrust/weight 2.7 at 1.8 kg (DJI-450 class)"
    ),
    "motor_time_constant_s": FieldSpec("s", 1e-3, 1.0, "chosen: 30 ms, typical BLDC+ESC+10 in prop"),
    "translational_drag": FieldSpec(
        "N/(m/s)", 0.0, 10.0, "eq. (5) K_a; chosen 0.25/0.25/0.30 (order of literature values)"
    ),
    "aero_friction": FieldSpec(
        "N m/(rad/s)^2",
        0.0,
        1.0,
        "eq. (6) c_phi,c_theta,c_psi; Derafa et al. 2006 (5.567e-4, 5.567e-4, 6.354e-4)",
    ),
    "wind_drag_coeff": FieldSpec(
        "N/(m/s)^2",
        0.0,
        1.0,
        "seed Sec. 4.2(a) k_d; chosen 0.5*rho*C_D*A: A = 0.05 m^2 side, 0.10 m^2 top, C_D = 1",
    ),
}

#: name -> (unit, range, source) for :class:`RigParams` (``quad`` excluded).
RIG_FIELDS: dict[str, FieldSpec] = {
    "cog_offset_m": FieldSpec("m", -0.2, 0.2, "chosen: CoG 2 cm below the spherical joint (seed 5.1.1)"),
    "joint_viscous_nm_s": FieldSpec("N m s/rad", 0.0, 1.0, "chosen: greased ball joint"),
    "joint_coulomb_nm": FieldSpec("N m", 0.0, 1.0, "chosen: greased ball joint"),
    "coulomb_smoothing_rad_s": FieldSpec(
        "rad/s", 1e-4, 1.0, "engineering: tanh(w/w_s) smoothing keeps RK4 smooth"
    ),
    "roll_limit_rad": FieldSpec("rad", 0.01, 1.4, "chosen: +/-30 deg mechanical stop"),
    "pitch_limit_rad": FieldSpec("rad", 0.01, 1.4, "chosen: +/-30 deg mechanical stop"),
    "frame_inertia_kg_m2": FieldSpec("kg m^2", 0.0, 1.0, "chosen: moving gimbal parts (0 = none)"),
    "aero_center_offset_m": FieldSpec(
        "m", -0.3, 0.3, "chosen: rotor plane 3 cm above the joint (FRD z, - = above)"
    ),
}


def _check(name: str, value: Any, spec: FieldSpec, owner: str) -> None:
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(float(v)):
            raise ValueError(f"{owner}.{name}={value!r}: not a finite number [{spec.unit}]")
        if not (spec.lo <= float(v) <= spec.hi):
            raise ValueError(
                f"{owner}.{name}={value!r} outside the admissible range "
                f"[{spec.lo:g}, {spec.hi:g}] {spec.unit}"
            )


def _check_triple(name: str, value: Any, owner: str) -> None:
    if not isinstance(value, tuple) or len(value) != 3:
        raise ValueError(f"{owner}.{name}={value!r}: expected a 3-tuple")


@dataclass(frozen=True, slots=True)
class QuadrotorParams:
    """True physical parameters of one quadrotor (seed Sec. 2.2.1, eqs. (4)-(9), Table 1).

    Parameters
    ----------
    mass_kg : float
        Total mass m [kg], seed Table 1.
    arm_length_m : float
        Distance l from the centre to each rotor [m], seed Table 1. The vehicle is an
        X frame, so the roll/pitch moment arm is ``l / sqrt(2)`` (finding, README).
    inertia_kg_m2 : tuple of 3 float
        Principal moments (Jxx, Jyy, Jzz) [kg m^2], seed Table 1; must satisfy the
        triangle inequality of a physical rigid body.
    gravity_m_s2 : float
        g [m/s^2], seed Table 1.
    thrust_coeff : float
        c_t [N/(rad/s)^2], eq. (7).
    drag_torque_coeff : float
        c_d [N m/(rad/s)^2], eq. (8)-(9).
    rotor_inertia_kg_m2 : float
        J_r [kg m^2], eq. (6) gyroscopic torque.
    rotor_speed_min_rad_s, rotor_speed_max_rad_s : float
        Rotor speed limits Omega_min, Omega_max [rad/s].
    motor_time_constant_s : float
        First-order motor lag tau_m [s]: dOmega/dt = (Omega_cmd - Omega) / tau_m.
    translational_drag : tuple of 3 float
        K_a = diag(k_x, k_y, k_z) [N/(m/s)], eq. (5), NED axes.
    aero_friction : tuple of 3 float
        (c_phi, c_theta, c_psi) [N m/(rad/s)^2], eq. (6), applied sign-preserving on body rates.
    wind_drag_coeff : tuple of 3 float
        k_d per NED axis [N/(m/s)^2], seed Sec. 4.2(a) wind force.
    """

    mass_kg: float = 1.80
    arm_length_m: float = 0.225
    inertia_kg_m2: tuple[float, float, float] = (0.0232, 0.0249, 0.0342)
    gravity_m_s2: float = 9.81
    thrust_coeff: float = 1.2e-5
    drag_torque_coeff: float = 2.0e-7
    rotor_inertia_kg_m2: float = 2.8385e-5
    rotor_speed_min_rad_s: float = 100.0
    rotor_speed_max_rad_s: float = 1000.0
    motor_time_constant_s: float = 0.03
    translational_drag: tuple[float, float, float] = (0.25, 0.25, 0.30)
    aero_friction: tuple[float, float, float] = (5.567e-4, 5.567e-4, 6.354e-4)
    wind_drag_coeff: tuple[float, float, float] = (0.03, 0.03, 0.06)

    def __post_init__(self) -> None:
        owner = "QuadrotorParams"
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("inertia_kg_m2", "translational_drag", "aero_friction", "wind_drag_coeff"):
                _check_triple(f.name, value, owner)
            _check(f.name, value, QUAD_FIELDS[f.name], owner)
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
    """3-DoF spherical-joint attitude test-bed (seed Sec. 5.1.1, Fig. 27).

    Parameters
    ----------
    quad : QuadrotorParams
        The vehicle mounted on the joint (same rotors and mixer as in flight).
    cog_offset_m : float
        Vehicle CoG position along body z from the joint centre [m]; + = below the joint
        (stable pendulum), - = above (unstable).
    joint_viscous_nm_s : float
        Viscous joint friction b [N m s/rad] per body axis.
    joint_coulomb_nm : float
        Coulomb joint friction c [N m] per body axis, smoothed as ``c tanh(w / w_s)``.
    coulomb_smoothing_rad_s : float
        w_s [rad/s] of the Coulomb smoothing.
    roll_limit_rad, pitch_limit_rad : float
        Hard mechanical stops |phi| <= roll_limit, |theta| <= pitch_limit [rad]; yaw is free.
    frame_inertia_kg_m2 : tuple of 3 float
        Extra inertia of moving gimbal parts about the joint [kg m^2].
    aero_center_offset_m : float
        Body z of the aerodynamic centre from the joint [m] (- = above): wind force there
        produces a torque about the joint.
    """

    quad: QuadrotorParams = field(default_factory=QuadrotorParams)
    cog_offset_m: float = 0.02
    joint_viscous_nm_s: float = 0.005
    joint_coulomb_nm: float = 0.01
    coulomb_smoothing_rad_s: float = 0.01
    roll_limit_rad: float = math.radians(30.0)
    pitch_limit_rad: float = math.radians(30.0)
    frame_inertia_kg_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    aero_center_offset_m: float = -0.03

    def __post_init__(self) -> None:
        if not isinstance(self.quad, QuadrotorParams):
            raise ValueError(f"RigParams.quad={self.quad!r}: expected a QuadrotorParams")
        for f in fields(self):
            if f.name == "quad":
                continue
            value = getattr(self, f.name)
            if f.name == "frame_inertia_kg_m2":
                _check_triple(f.name, value, "RigParams")
            _check(f.name, value, RIG_FIELDS[f.name], "RigParams")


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

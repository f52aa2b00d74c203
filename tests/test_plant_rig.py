"""3-DoF spherical-joint rig (seed Sec. 5.1.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import (
    Disturbances,
    ExitReason,
    FanConfig,
    GimbalRig,
    LoadConfig,
    RigParams,
    check_exit,
    make_state,
)
from plant.exit import Envelope
from plant.params import max_torque_nm
from plant.state import QUAT, euler_from_quat

DT = 1e-3


def _hover(r: RigParams) -> np.ndarray:
    return np.array([[r.quad.mass_kg * r.quad.gravity_m_s2, 0.0, 0.0, 0.0]])


def test_rig_cannot_translate() -> None:
    r = RigParams()
    rig = GimbalRig(r)
    u = _hover(r) * 1.5
    u[0, 1] = 0.2
    for k in range(500):
        rig.step(k * DT, DT, u)
    assert np.all(rig.state[:, 0:6] == 0.0)
    assert abs(euler_from_quat(rig.state[0, QUAT])[0]) > 0.05


def test_rig_stops_at_its_joint_limit() -> None:
    r = RigParams(roll_limit_rad=math.radians(20.0))
    rig = GimbalRig(r)
    u = _hover(r)
    u[0, 1] = 0.8 * max_torque_nm(r.quad)[0]
    rolls = []
    for k in range(1500):
        rig.step(k * DT, DT, u)
        rolls.append(euler_from_quat(rig.state[0, QUAT])[0])
    assert max(rolls) <= r.roll_limit_rad + 1e-12
    assert rolls[-1] == pytest.approx(r.roll_limit_rad, abs=1e-9)
    assert abs(rig.state[0, 10]) < 1e-6  # the outward rate was removed
    reason = check_exit(rig.state, envelope=Envelope(joint_limits_rad=(r.roll_limit_rad, r.pitch_limit_rad)))
    assert reason == [ExitReason.JOINT_LIMIT]


def test_rig_pendulum_restores_when_cog_below_joint() -> None:
    r = RigParams(cog_offset_m=0.03)
    rig = GimbalRig(r)
    rig.reset(make_state(1, euler_rad=(0.2, 0.0, 0.0), params=r.quad))
    info = rig.step(0.0, DT, _hover(r))
    assert info.disturbance_ang_accel_rad_s2[0, 0] < 0.0
    unstable = GimbalRig(RigParams(cog_offset_m=-0.03))
    unstable.reset(make_state(1, euler_rad=(0.2, 0.0, 0.0), params=r.quad))
    assert unstable.step(0.0, DT, _hover(r)).disturbance_ang_accel_rad_s2[0, 0] > 0.0


def test_rig_load_and_fan_disturb_the_attitude() -> None:
    r = RigParams(cog_offset_m=0.0, joint_coulomb_nm=0.0)
    rig = GimbalRig(
        r,
        disturbances=Disturbances(
            np.random.default_rng(2),
            load=LoadConfig(attach_s=0.0),
            fan=FanConfig(direction_ned=(1.0, 0.0, 0.0)),
        ),
    )
    info = rig.step(0.0, DT, _hover(r))
    assert "load_attached" in info.events and "fan_on" in info.events
    d = info.disturbance_ang_accel_rad_s2[0]
    assert d[0] < 0.0 and d[1] < 0.0  # the load on the front-left arm


def test_rig_rejects_initial_attitude_beyond_stops() -> None:
    rig = GimbalRig(RigParams())
    with pytest.raises(ValueError, match="joint stops"):
        rig.reset(make_state(1, euler_rad=(1.0, 0.0, 0.0)))


def test_rig_params_reject_out_of_range() -> None:
    with pytest.raises(ValueError, match=r"cog_offset_m=0.5 outside the admissible range"):
        RigParams(cog_offset_m=0.5)

"""The fast paths give the same numbers as the plain ones, bit for bit.

* ``step_many(t, dt, u, k)`` equals ``k`` calls of ``step`` (with ``t += dt`` between them),
  including disturbance switches (Dryden start, fan on/off, load attachment) that fall inside
  the ``k`` sub-steps.
* The returned records hold fresh arrays, which the next call does not overwrite.
* The controller gives the same commands for inputs on the fast path (C-contiguous float64) as
  for inputs that must be converted (views, float32, lists).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller.interface import Capability, Measurement, NominalModel, Reference
from controller.registry import make_controller
from plant import (
    Disturbances,
    DrydenConfig,
    FanConfig,
    GimbalRig,
    LoadConfig,
    Quadrotor,
    RigParams,
    SensorConfig,
    Sensors,
    nominal,
)
from plant.quadrotor import StepInfo

DT = 1e-3
# switching times between sub-steps of the 2- and 3-step windows below
DRYDEN_START_S = 0.0105
FAN_ON_S = 0.0071
FAN_OFF_S = 0.0203
LOAD_ATTACH_S = 0.0152


def _disturbances(seed: int) -> Disturbances:
    return Disturbances(
        np.random.default_rng(seed),
        dryden=DrydenConfig(start_s=DRYDEN_START_S),
        fan=FanConfig(start_s=FAN_ON_S, stop_s=FAN_OFF_S, spin_up_s=0.005),
        load=LoadConfig(attach_s=LOAD_ATTACH_S),
    )


def _make(kind: str, n: int) -> Quadrotor | GimbalRig:
    if kind == "quad":
        return Quadrotor(nominal(), n, disturbances=_disturbances(21))
    return GimbalRig(RigParams(), n, disturbances=_disturbances(22))


def _commands(n: int, ticks: int) -> list[np.ndarray]:
    rng = np.random.default_rng(5)
    base = np.array([[nominal().mass_kg * nominal().gravity_m_s2, 0.0, 0.0, 0.0]])
    us = [base + rng.normal(0.0, [6.0, 0.4, 0.4, 0.1], (n, 4)) for _ in range(ticks)]
    us[4][0, 1] = np.nan  # one invalid command
    us[7][:, 0] = 60.0  # saturating thrust
    return us


def _assert_info_equal(a: StepInfo, b: StepInfo) -> None:
    for f in dataclasses.fields(StepInfo):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert x.tobytes() == y.tobytes(), f.name
        else:
            assert x == y, f.name


@pytest.mark.parametrize("kind", ["quad", "rig"])
@pytest.mark.parametrize("n", [1, 3])
@pytest.mark.parametrize("steps", [1, 2, 3])
def test_step_many_is_bit_identical_to_repeated_steps(kind: str, n: int, steps: int) -> None:
    many = _make(kind, n)
    loop = _make(kind, n)
    t_many = t_loop = 0.0
    all_events: list[str] = []
    for u in _commands(n, 25 // steps + 1):  # 25 ms: past every switching time
        info_many = many.step_many(t_many, DT, u, steps)
        sat = np.zeros(n, dtype=bool)
        events: list[str] = []
        for _ in range(steps):
            info = loop.step(t_loop, DT, u)
            sat |= info.saturated
            events += info.events
            t_loop += DT
        for _ in range(steps):
            t_many += DT
        _assert_info_equal(info_many, dataclasses.replace(info, saturated=sat, events=tuple(events)))
        assert many.state.tobytes() == loop.state.tobytes()
        all_events += events
    # every switch happened (for steps > 1, inside a window that had to be split)
    assert {"disturbance_on", "fan_on", "fan_off", "load_attached"} <= set(all_events)


def test_step_many_rejects_bad_step_counts_and_steps() -> None:
    quad = Quadrotor(nominal())
    u = np.array([[17.0, 0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="steps"):
        quad.step_many(0.0, DT, u, 0)
    with pytest.raises(TypeError):
        quad.step_many(0.0, DT, u, 1.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dt_s"):
        quad.step_many(0.0, 0.5, u, 2)
    with pytest.raises(ValueError, match="shape"):
        quad.step_many(0.0, DT, np.zeros((2, 4)), 2)


def test_step_accepts_any_array_like_command_with_the_same_result() -> None:
    fast, slow = Quadrotor(nominal()), Quadrotor(nominal())
    u = np.array([[17.5, 0.01, -0.02, 0.003]])
    for k in range(5):
        fast.step(k * DT, DT, u)
        slow.step(k * DT, DT, u.tolist()[0])  # a (4,) list
    assert fast.state.tobytes() == slow.state.tobytes()
    wide = np.zeros((1, 8))
    wide[:, ::2] = u  # a strided (non-contiguous) view with the same values
    a = Quadrotor(nominal())
    b = Quadrotor(nominal())
    a.step(0.0, DT, wide[:, ::2])
    b.step(0.0, DT, u)
    assert a.state.tobytes() == b.state.tobytes()


def test_step_info_arrays_are_not_overwritten_by_the_next_step() -> None:
    quad = Quadrotor(
        nominal(), 2, disturbances=Disturbances(np.random.default_rng(3), dryden=DrydenConfig(0.0))
    )
    u = np.tile([[17.0, 0.0, 0.0, 0.0]], (2, 1))
    first = quad.step_many(0.0, DT, u, 2)
    kept = {
        f.name: np.copy(getattr(first, f.name)) for f in dataclasses.fields(StepInfo) if f.name != "events"
    }
    quad.step_many(2 * DT, DT, u * 1.5, 2)
    for name, value in kept.items():
        assert np.array_equal(getattr(first, name), value), name
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.saturated = np.ones(2, dtype=bool)  # type: ignore[misc]


def test_sensor_samples_are_fresh_and_independent_of_the_input_layout() -> None:
    quad = Quadrotor(nominal(), 2)
    x = quad.state.copy()
    x[:, 0] = (1.0, 2.0)
    rates = {"position_xy_rate_hz": 10.0, "position_z_rate_hz": 50.0}
    a = Sensors(SensorConfig(noise=True), 2, np.random.default_rng(4), **rates)
    b = Sensors(SensorConfig(noise=True), 2, np.random.default_rng(4), **rates)
    wide = np.zeros((2, 34))
    wide[:, ::2] = x
    first = a.sample(0.0, x)
    b.sample(0.0, x)
    kept = [np.copy(getattr(first, f.name)) for f in dataclasses.fields(first)]
    for k in range(1, 30):
        ma = a.sample(k * 2e-3, x)
        mb = b.sample(k * 2e-3, wide[:, ::2] if k % 2 else x.tolist())
        for f in dataclasses.fields(ma):
            assert np.asarray(getattr(ma, f.name)).tobytes() == np.asarray(getattr(mb, f.name)).tobytes()
    for f, value in zip(dataclasses.fields(first), kept, strict=True):
        assert np.array_equal(getattr(first, f.name), value), f.name
    with pytest.raises(ValueError, match="shape"):
        a.sample(1.0, x[:1])
    with pytest.raises(ValueError, match="finite"):
        a.sample(float("nan"), x)


def test_disturbance_switches_are_re_evaluated_when_time_goes_back() -> None:
    dist = Disturbances(np.random.default_rng(1), fan=FanConfig(start_s=1.0, stop_s=2.0))
    dist.bind(1)
    assert dist.prepare(0.5, DT) == []
    assert dist.valid_until_s == 1.0
    assert dist.prepare(1.0, DT) == ["fan_on"]
    assert dist.prepare(1.5, DT) == []
    assert dist.prepare(0.2, DT) == ["fan_off"]  # reset to before the fan
    assert dist.prepare(2.5, DT) == []  # fan on-and-off already passed: still off
    assert dist.valid_until_s == float("inf")


@pytest.mark.parametrize("law", ["fnhntsmc", "pid", "cntsmc_ctc"])
@pytest.mark.parametrize("capability", list(Capability))
def test_controller_gives_the_same_commands_on_fast_and_converted_inputs(
    law: str, capability: Capability
) -> None:
    n = 3
    fast = make_controller(law, NominalModel(), capability, n=n)
    slow = make_controller(law, NominalModel(), capability, n=n)
    rng = np.random.default_rng(8)
    previous = None
    for k in range(40):
        block = rng.normal(0.0, [1.0, 1.0, 1.0, 0.1, 0.1, 0.1, 0.3, 0.3, 0.3], (n, 9))
        pos, eul, rates = block[:, 0:3].copy(), block[:, 3:6].copy(), block[:, 6:9].copy()
        vel = np.full((n, 3), np.nan)
        ref = [rng.normal(0.0, 0.5, (1, 3)) for _ in range(6)]
        cf = fast.step(k * 2e-3, 2e-3, Measurement(pos, vel, eul, rates), Reference(*ref))
        cs = slow.step(
            k * 2e-3,
            2e-3,
            Measurement(block[:, 0:3], vel.astype(np.float32), eul.tolist(), block[:, 6:9]),
            Reference(*[np.repeat(r, n, axis=0)[:, ::-1][:, ::-1] for r in ref]),
        )
        for f in dataclasses.fields(cf):
            assert getattr(cf, f.name).tobytes() == getattr(cs, f.name).tobytes(), f.name
        if previous is not None:
            assert previous[1].tobytes() == previous[0].torque_nm.tobytes()  # not overwritten
        previous = (cf, cf.torque_nm.copy())


def test_controller_still_rejects_bad_shapes_and_steps() -> None:
    from controller.cascade import ControllerInputError

    c = make_controller("fnhntsmc", NominalModel(), Capability.TORQUE_THRUST, n=2)
    z2, z1 = np.zeros((2, 3)), np.zeros((1, 3))
    m = Measurement(z2, z2, z2, z2)
    r = Reference(z1, z1, z1, z1, z1, z1)
    c.step(0.0, 2e-3, m, r)
    with pytest.raises(ControllerInputError, match="dt_s"):
        c.step(0.0, float("nan"), m, r)
    with pytest.raises(ControllerInputError, match="t_s"):
        c.step(float("inf"), 2e-3, m, r)
    with pytest.raises(ControllerInputError, match="shape"):
        c.step(0.0, 2e-3, Measurement(z1, z2, z2, z2), r)
    with pytest.raises(ControllerInputError, match="rows"):
        c.step(0.0, 2e-3, m, Reference(np.zeros((3, 3)), z1, z1, z1, z1, z1))
    with pytest.raises(ControllerInputError, match="non-finite"):
        c.step(0.0, 2e-3, m, Reference(np.full((1, 3), np.nan), z1, z1, z1, z1, z1))

"""The fused tick loop (sides/fused.py) gives the per-tick runner's bits: metrics, exits, events,
rejected commands, the log and the tilt-limit time, over every feature it hands back to Python."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.cascade import ControllerInputError
from scenarios.model import load_scenario
from sides.fused import FusedTicks
from sides.runner import RunOutcome, fly
from sides.sim import build_sides


def _fly(
    name: str, controller: str | None, n: int, vary: str | None, sets: tuple[str, ...], fuse: bool,
    block: int = 256,
) -> RunOutcome:  # fmt: skip
    sc = load_scenario(name, list(sets))
    law = controller or sc.controller
    plant, ctrl = build_sides(sc, law, n=n, vary=vary)
    assert FusedTicks.applies(plant, ctrl)
    return fly(sc, law, plant, ctrl, record=True, fuse=fuse, block=block)


def _assert_same(a: RunOutcome, b: RunOutcome) -> None:
    assert a.exit_reasons == b.exit_reasons
    assert np.array_equal(a.exit_times_s, b.exit_times_s)
    assert a.metrics.keys() == b.metrics.keys()
    for k in a.metrics:
        assert np.array_equal(a.metrics[k], b.metrics[k], equal_nan=True), k
    assert a.rejected_commands == b.rejected_commands
    assert [(e.t_s, e.kind, e.message) for e in a.events] == [(e.t_s, e.kind, e.message) for e in b.events]
    assert a.tilt_limited_s is not None and b.tilt_limited_s is not None
    assert np.array_equal(a.tilt_limited_s, b.tilt_limited_s)
    assert a.log is not None and b.log is not None
    for f in dataclasses.fields(a.log):
        va, vb = getattr(a.log, f.name), getattr(b.log, f.name)
        if isinstance(va, np.ndarray):
            assert np.array_equal(va, vb, equal_nan=True), f.name
        elif f.name != "events":
            assert va == vb, f.name


CASES = [
    # sensors with noise and sample-and-hold, parameter uncertainty
    ("seed_4_1_2_case1", None, 1, None, ("duration_s=10",)),
    # Dryden wind switching on between a tick's two sub-steps, and at an integer time; a trajectory
    ("seed_4_2_trajectory", None, 1, None, ("duration_s=6", "disturbances.dryden.start_s=2.0005")),
    ("seed_4_2_trajectory", "fnhntsmc", 3, "ic", ("duration_s=4", "disturbances.dryden.start_s=2")),
    ("figure_eight", None, 1, None, ("duration_s=12",)),
    # the Kalman pre-filter on 10 Hz GPS and 50 Hz lidar, aided by the commanded acceleration
    ("seed_4_1_2_case1_realistic", None, 1, None, ("duration_s=10",)),
    ("seed_4_2_trajectory_realistic", "fnhntsmc", 4, "ic", ("duration_s=6", "disturbances.dryden.start_s=3")),
    ("seed_4_1_1_case2_realistic", "pid", 1, None, ("duration_s=8", "prefilter.accel_aided=false")),
    # the attitude loop alone
    ("seed_4_1_3_case3", None, 1, None, ()),
    # the rig: no position measured, joint stops, the load's parameter rows switched mid-run
    ("seed_5_1_3_1_rig_load", None, 1, None, ()),
    ("seed_5_1_3_2_rig_fan", "pid", 1, None, ()),
    # batches: IC and parameter campaigns, and vehicles leaving a tight envelope mid-run
    ("seed_4_1_1_case1", "fnhntsmc", 24, "ic", ("duration_s=6",)),
    ("seed_4_1_1_case2", "pid", 16, "params", ("duration_s=6",)),
    ("seed_4_1_1_case1", "ibsmc", 24, "ic", ("duration_s=6", "limits.max_tilt_deg=20")),
]


@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[1]}-{c[2]}" for c in CASES])
def test_the_fused_loop_gives_the_per_tick_runs_bits(case: tuple) -> None:
    name, law, n, vary, sets = case
    _assert_same(_fly(name, law, n, vary, sets, True), _fly(name, law, n, vary, sets, False))


def test_a_campaign_whose_every_vehicle_leaves_stops_at_the_same_tick() -> None:
    sets = ("duration_s=6", "limits.max_tilt_deg=5")
    a = _fly("seed_4_1_1_case1", "pid", 8, "ic", sets, True)
    assert not a.completed.any()  # the case: everyone leaves, the run ends early
    _assert_same(a, _fly("seed_4_1_1_case1", "pid", 8, "ic", sets, False))


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(block=st.integers(1, 300), seed=st.integers(0, 2**31 - 1), n=st.integers(1, 5))
def test_any_block_size_and_seed_give_the_per_tick_bits(block: int, seed: int, n: int) -> None:
    """Block boundaries (FULL), exits (EXIT) and disturbance hand-backs in any combination."""
    sets = ("duration_s=3", f"seed={seed}", "limits.max_tilt_deg=25", "disturbances.dryden.start_s=1.2345")
    a = _fly("seed_4_2_trajectory", "fnhntsmc", n, "ic", sets, True, block)
    _assert_same(a, _fly("seed_4_2_trajectory", "fnhntsmc", n, "ic", sets, False, block))


def test_what_it_does_not_reproduce_is_flown_tick_by_tick() -> None:
    sc = load_scenario("seed_5_2_outdoor")  # rates + thrust: the emulated autopilot's rate loop
    assert not FusedTicks.applies(*build_sides(sc, sc.controller))
    sc = load_scenario("hover_smoke")
    assert FusedTicks.applies(*build_sides(sc, sc.controller))
    assert not FusedTicks.applies(*build_sides(sc, sc.controller, n=2048))


def test_a_non_finite_reference_raises_as_the_per_tick_law_does() -> None:
    sc = load_scenario("hover_smoke", ["duration_s=2"])
    for fuse in (True, False):
        plant, ctrl = build_sides(sc, sc.controller)
        ctrl.ref.position_ned_m[300, 2] = np.nan
        with pytest.raises(ControllerInputError, match="non-finite"):
            fly(sc, sc.controller, plant, ctrl, record=False, fuse=fuse)

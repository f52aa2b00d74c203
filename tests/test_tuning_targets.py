"""The one tuning procedure runs per target, on that target's own tuning scenario (issue #19), and
every law flies a target with the knobs tuned for that target's command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.tune import TUNING, cost_of, tuned_laws
from bus.targets import TARGET_NAMES, target_capability
from controller.registry import base_knobs, default_gains, gains_from_knobs, load_tuned
from scenarios.model import list_scenarios, load_scenario
from sides.runner import run


def test_every_target_has_its_own_tuning_scenario_that_flies_that_target() -> None:
    assert set(TUNING) == set(TARGET_NAMES)
    names = [how.scenario for how in TUNING.values()]
    assert len(set(names)) == len(names)
    for target, how in TUNING.items():
        sc = load_scenario(how.scenario)
        assert target_capability(sc.target).command == target_capability(target).command
        assert not sc.seed_table and sc.name.startswith("tuning_"), sc.name
        assert tuned_laws(target), target  # each tunes something


def test_no_evaluation_scenario_is_a_tuning_scenario() -> None:
    tuning = {how.scenario for how in TUNING.values()}
    shipped = {name for name, _, _ in list_scenarios()}
    assert tuning <= shipped
    # an evaluation scenario (a seed table, or any other shipped one) is never tuned on
    for name in shipped - tuning:
        assert not name.startswith("tuning_"), name


def test_a_law_flies_each_target_with_the_knobs_tuned_for_it() -> None:
    for target in TARGET_NAMES:
        stored = load_tuned(target)
        for law in tuned_laws(target):
            assert law in stored, (target, law)
            assert default_gains(law, target) == gains_from_knobs(law, stored[law])
    assert load_tuned("rig")["ranftsmc"] != load_tuned("sim")["ranftsmc"]
    assert default_gains("ranftsmc", "rig") != default_gains("ranftsmc")  # the default: sim


def test_the_sims_attitude_loop_alone_flies_the_free_vehicles_knobs_not_the_rigs() -> None:
    # the knobs follow the plant a law was tuned on, not the command: Table 3's attitude-only runs
    # on the free vehicle keep the sim's knobs
    from sides.sim import LawControllerSide

    side = LawControllerSide(load_scenario("seed_4_1_3_case1"), "fnhntsmc")
    assert side.controller.gains == default_gains("fnhntsmc", "sim") != default_gains("fnhntsmc", "rig")
    rig = LawControllerSide(load_scenario("seed_5_1_2_rig_case1"), "fnhntsmc")
    assert rig.controller.gains == default_gains("fnhntsmc", "rig")


def test_the_rig_holds_the_knobs_of_the_loop_it_does_not_close() -> None:
    # the rig pins position: the position-bandwidth knob stays at the base gains, never searched
    assert TUNING["rig"].held == frozenset({"pos"})
    for law, knobs in load_tuned("rig").items():
        if "pos" in knobs:
            assert knobs["pos"] == base_knobs(law)["pos"], law


def test_knobs_are_read_from_their_targets_section_only(tmp_path: Path) -> None:
    f = tmp_path / "tuned.toml"
    f.write_text("[sim.ranftsmc]\npos = 2.0\natt = 0.5\nrobust = 1.5\ncost = 3.0\n")
    knobs = {"pos": 2.0, "att": 0.5, "robust": 1.5}
    assert load_tuned("sim", path=f) == {"ranftsmc": knobs}
    assert load_tuned("rig", path=f) == {}
    assert load_tuned(path=tmp_path / "absent.toml") == {}


def test_a_run_that_does_not_complete_costs_more_than_any_that_does() -> None:
    how = TUNING["rig"]
    worst = {"ise": np.full((1, 6), 1e3), "iadu": np.full((1, 6), 1e5)}
    best_failure = {"ise": np.zeros((1, 6)), "iadu": np.zeros((1, 6))}
    done = cost_of(worst, True, 8.0, 8.0, how)
    failed = cost_of(best_failure, False, 7.99, 8.0, how)
    assert failed > done
    # and an earlier failure costs more than a later one
    assert cost_of(best_failure, False, 1.0, 8.0, how) > failed


@pytest.mark.parametrize(
    "scenario",
    ["seed_5_1_2_rig_case1", "seed_5_1_2_rig_case2", "seed_5_1_3_1_rig_load", "seed_5_1_3_2_rig_fan"],
)
def test_every_baseline_the_seed_flew_on_the_rig_completes_the_rig_scenarios(scenario: str) -> None:
    sc = load_scenario(scenario)
    assert set(sc.controllers) >= {"cntsmc_ctc", "rbssmc", "ranftsmc", "fnhntsmc"}
    for law in sc.controllers:
        out = run(sc, law, record=False)
        assert out.exit_reasons[0] == "completed", (scenario, law, out.exit_reasons[0], out.sim_s)

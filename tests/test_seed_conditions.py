"""Scenario layers (issue #15): ``base``, ``overlays``, ``--overlay``; the seed-condition scenarios and
their ``*_realistic`` siblings; sensing below the control rate only when a scenario asks for it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from scenarios.model import OVERLAY_DIR, SCENARIO_DIR, load_scenario
from scenarios.schema import SchemaError

SEED_SIM = sorted(p.stem for p in SCENARIO_DIR.glob("seed_4_*.toml") if not p.stem.endswith("_realistic"))
BASE = 'name = "x"\ndescription = "d"\nduration_s = 1.0\n'


def _write(tmp_path: Path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_every_seed_simulation_has_the_seed_conditions_and_a_realistic_sibling() -> None:
    assert len(SEED_SIM) == 8
    for stem in SEED_SIM:
        s = load_scenario(stem)
        assert not s.rates.position_held, stem  # the model's states every control period
        assert s.prefilter.kind == "none"
        assert s.vehicle.motor_time_constant_s == 0.0  # the seed's model has no motor dynamics
        assert s.control_limits.max_tilt_deg == 80.0  # a safety bound only
        assert s.sensors.attitude_noise_rad == 0.0  # noise only where §4.1.2(b) puts it
        r = load_scenario(f"{stem}_realistic")
        assert r.name == f"{stem}_realistic"
        assert (r.rates.sampled_xy_hz, r.rates.sampled_z_hz, r.prefilter.kind) == (10.0, 50.0, "kalman")
        assert r.sensors.noise and r.sensors.position_noise_xy_m == 0.3
        assert (r.control_limits.max_tilt_deg, r.vehicle.motor_time_constant_s) == (45.0, 0.03)
        # everything else is the experiment itself
        same = (
            "initial",
            "reference",
            "uncertainty",
            "disturbances",
            "duration_s",
            "seed",
            "metrics",
            "limits",
        )
        for key in same:
            assert getattr(r, key) == getattr(s, key), (stem, key)


def test_layers_apply_base_then_overlays_then_own_keys_then_cli_overlay_then_set(tmp_path: Path) -> None:
    _write(tmp_path, "a.toml", BASE + "seed = 5\n[rates]\ncontroller_hz = 250.0\nphysics_hz = 1000.0\n")
    _write(tmp_path, "o1.toml", "seed = 6\n[rates]\ncontroller_hz = 200.0\n[sensors]\nnoise = true\n")
    top = _write(
        tmp_path, "b.toml", 'base = "a.toml"\noverlays = ["o1.toml"]\nname = "b"\n[sensors]\nnoise = false\n'
    )
    s = load_scenario(top)
    assert (s.name, s.seed, s.rates.controller_hz, s.sensors.noise) == ("b", 6, 200.0, False)
    assert s.rates.physics_hz == 1000.0  # tables merge key by key
    s2 = load_scenario(top, ["seed=9"], overlays=[str(tmp_path / "o1.toml")])
    assert (s2.seed, s2.sensors.noise) == (9, True)


@pytest.mark.parametrize(
    ("files", "key", "words"),
    [
        ({"top.toml": 'base = "nope"\n' + BASE}, "<name>", "no shipped scenario"),
        ({"top.toml": 'overlays = ["nope"]\n' + BASE}, "<name>", "no shipped overlay"),
        ({"top.toml": "overlays = 3\n" + BASE}, "overlays", "list of overlay names"),
        ({"top.toml": 'overlays = ["o.toml"]\n' + BASE, "o.toml": "[rates]\ncontroler_hz = 1.0\n"},
         "rates.controler_hz", "unknown key"),
        ({"top.toml": 'base = "top.toml"\n' + BASE}, "base", "include themselves"),
    ],
)  # fmt: skip
def test_bad_layers_are_refused_naming_the_file_and_key(
    tmp_path: Path, files: dict[str, str], key: str, words: str
) -> None:
    for name, text in files.items():
        _write(tmp_path, name, text)
    with pytest.raises(SchemaError) as err:
        load_scenario(str(tmp_path / "top.toml"))
    assert err.value.key == key
    assert words in str(err.value)


def test_a_typo_in_an_overlay_names_the_overlay_file(tmp_path: Path) -> None:
    top = _write(tmp_path, "top.toml", 'overlays = ["o.toml"]\n' + BASE)
    _write(tmp_path, "o.toml", "[sensors]\nnoize = true\n")
    with pytest.raises(SchemaError) as err:
        load_scenario(top)
    assert "o.toml" in str(err.value) and err.value.key == "sensors.noize"


@pytest.mark.parametrize("overlay", sorted(p.stem for p in OVERLAY_DIR.glob("*.toml")))
def test_every_shipped_overlay_applies_to_every_seed_simulation(overlay: str) -> None:
    for stem in SEED_SIM:
        load_scenario(stem, overlays=[overlay])


def test_held_position_sensing_needs_an_explicit_prefilter(tmp_path: Path) -> None:
    held = BASE + "[rates]\nposition_xy_hz = 10.0\n"
    with pytest.raises(SchemaError) as err:
        load_scenario(_write(tmp_path, "s.toml", held))
    assert err.value.key == "prefilter.kind" and "'hold'" in str(err.value)
    for kind in ("hold", "kalman"):
        s = load_scenario(_write(tmp_path, "s.toml", held + f'[prefilter]\nkind = "{kind}"\n'))
        assert s.rates.position_held and s.rates.sampled_z_hz == s.rates.controller_hz
    # an attitude-only experiment has no position loop: nothing to filter
    att = held + '[reference]\nkind = "attitude_hold"\n'
    assert load_scenario(_write(tmp_path, "s.toml", att)).attitude_only
    with pytest.raises(SchemaError, match=r"0 \(every control tick\) or at least 0.1 Hz"):
        load_scenario(_write(tmp_path, "s.toml", BASE + "[rates]\nposition_z_hz = 0.05\n"))


def test_control_limits_reach_the_law() -> None:
    from sides.sim import build_sides

    s = load_scenario("hover_smoke", ["control_limits.max_tilt_deg=30"])
    _, ctrl = build_sides(s, "fnhntsmc")
    limits = ctrl.controller.limits  # type: ignore[attr-defined]
    assert dataclasses.replace(limits) == s.control_limits and limits.max_tilt_deg == 30.0


def test_the_run_reports_how_long_the_controller_tilt_limit_bound() -> None:
    from sides.runner import run

    far = load_scenario("seed_4_1_1_case1", ["duration_s=3", "control_limits.max_tilt_deg=30"])
    out = run(far, "pid", record=False)
    assert out.tilt_limited_s is not None and 0.5 < out.tilt_limited_s[0] <= 3.0
    calm = run(load_scenario("hover_smoke"), "pid", record=False)
    assert calm.tilt_limited_s is not None and calm.tilt_limited_s[0] == 0.0


def test_the_comparison_names_each_condition_and_where_it_comes_from() -> None:
    from bench.report import conditions

    seed = dict((w, (v, src)) for w, v, src in conditions(load_scenario("seed_4_1_2_case1")))
    assert seed["position sensing"] == ("every control tick", "seed §4 (PIL against the Simulink model)")
    assert seed["motors"][1] == "seed model (7)-(9)"
    assert seed["sensor noise"][1].startswith("seed §4.1.2(b)")
    assert "safety bound" in seed["controller tilt limit"][1]
    real = dict((w, (v, src)) for w, v, src in conditions(load_scenario("seed_4_1_2_case1_realistic")))
    assert real["position sensing"][0] == "GPS 10 Hz, z 50 Hz, EKF2-like pre-filter"
    assert all(src.startswith("bench choice") for w, (v, src) in real.items() if w != "thrust / weight")


def test_isolation_adds_the_realism_overlays_one_at_a_time_up_to_the_realistic_sibling() -> None:
    import argparse

    from bench.isolate import STEPS, isolation

    args = argparse.Namespace(
        scenario="seed_4_1_1_case1", overrides=["duration_s=2"], seed=None, gains=None, overlays=[]
    )
    result = isolation(args, ["finite_time", "fnhntsmc"])
    steps = result["steps"]
    assert [s["step"] for s in steps] == [label for label, _ in STEPS]
    assert steps[-1]["overlays"] == ["sensing", "noise", "tilt_limit", "motor_lag"]
    realistic = load_scenario("seed_4_1_1_case1_realistic", ["duration_s=2"])
    last = dict((w, v) for w, v, _ in (tuple(c) for c in steps[-1]["conditions"]))
    assert last["motors"] == "30 ms first-order lag" and realistic.vehicle.motor_time_constant_s == 0.03
    assert result["seed_ordering"] == ["fnhntsmc", "finite_time"]  # Table 2: 10.22 s before 15 s
    md = result["markdown"]
    assert md.count("\n| ") == len(STEPS) + 1 and "convergence time [s]" in md


def test_the_wide_ic_sweep_spans_orders_of_magnitude_per_sample_index() -> None:
    import numpy as np

    from sides.variation import WIDE_ANGLE_DEG, WIDE_DISTANCE_M, WIDE_RATE_DEG_S, draw

    center = (-20.0, -30.0, 0.0)  # seed_4_1_1_case1: from [20, 30, 0] to the origin
    v = draw(11, "ic_wide", 0, 400, max_down_offset_m=float("inf"), center_offset_m=center)
    dist = np.linalg.norm(v.position_offset_m - np.asarray(center), axis=1)
    assert WIDE_DISTANCE_M[0] <= dist.min() and dist.max() <= WIDE_DISTANCE_M[1]
    assert np.mean(dist < 1.0) > 0.15 and np.mean(dist > 100.0) > 0.15  # log-uniform: every decade
    # a sample is its index: the same draw alone or inside a batch
    alone = draw(11, "ic_wide", 123, 1, max_down_offset_m=float("inf"), center_offset_m=center)
    np.testing.assert_array_equal(alone.position_offset_m[0], v.position_offset_m[123])
    # with a ground below the set-point, no vehicle starts under it
    g = draw(11, "ic_wide", 0, 400, max_down_offset_m=1.0, center_offset_m=(0.0, 0.0, -1.0))
    assert np.all(g.position_offset_m[:, 2] <= 1.0)
    att = draw(13, "ic_wide", 0, 400, attitude_only=True, ic_roll_rad=0.1, ic_roll_rate_rad_s=-1.0)
    roll = np.degrees(np.abs(att.euler_offset_rad[:, 0] + 0.1))
    rate = np.degrees(att.rate_offset_rad_s[:, 0] - 1.0)
    assert WIDE_ANGLE_DEG[0] - 1e-9 <= roll.min() and roll.max() <= WIDE_ANGLE_DEG[1] + 1e-9
    assert np.abs(rate).max() <= WIDE_RATE_DEG_S and np.all(att.position_offset_m == 0.0)


def test_a_wide_sweep_campaign_flies_from_the_drawn_ics() -> None:
    from bench.campaign import ShardJob, fly_shard

    sc = load_scenario("seed_4_1_1_case1", ["duration_s=1", "limits.max_error_m=1000"])
    cols = fly_shard(ShardJob(sc, "pid", "ic_wide", 0, 3))
    from sides.variation import draw

    v = draw(sc.seed, "ic_wide", 0, 3, max_down_offset_m=float("inf"), center_offset_m=(-20.0, -30.0, 0.0))
    np.testing.assert_allclose(cols["x0_m"], 20.0 + v.position_offset_m[:, 0])
    assert set(cols["exit_reason"]) <= {"completed", "tilt_too_high", "diverged"}


COUNTEREXAMPLE_FILES = sorted((SCENARIO_DIR.parent / "counterexamples").glob("*.toml"))


@pytest.mark.parametrize("path", COUNTEREXAMPLE_FILES, ids=[p.stem for p in COUNTEREXAMPLE_FILES])
def test_every_kept_counterexample_loads_and_flies_from_its_ic(path: Path) -> None:
    from sides.runner import run

    s = load_scenario(str(path), ["duration_s=0.2"])
    assert s.name == path.stem and s.initial != load_scenario(s.seed_case or s.name.split("_")[0]).initial
    assert run(s, s.controller, record=False).exit_times_s[0] >= 0.0


def test_a_run_that_ended_early_is_never_ranked_nor_counted_as_agreeing() -> None:
    from bench.report import comparison_table
    from sides.runner import run

    # 4.1.2 case 1 under the seed's conditions: the finite-time law tilts past 90 deg, fnhntsmc completes;
    # compared with Table 2's case-1 row, where the seed has both laws
    sc = load_scenario("seed_4_1_2_case1", ["seed_case=seed_4_1_1_case1"])
    outcomes = [run(sc, "finite_time", record=False), run(sc, "fnhntsmc", record=False)]
    assert [o.exit_reasons[0] for o in outcomes] == ["tilt_too_high", "completed"]
    md = comparison_table(sc, outcomes)["markdown"]
    assert "Not ranked, the run ended early: finite_time (tilt_too_high)" in md
    assert "agrees" not in md.lower() and "fewer than two completed controllers" in md
    # its row says when it ended, and shows no metric that could be read beside the others
    t_end = outcomes[0].exit_times_s[0]
    row = next(ln for ln in md.splitlines() if ln.startswith("| finite_time |"))
    assert f"**tilt_too_high** at {t_end:.2f} s" in row
    assert row.rstrip(" |").split(" | ")[2:] == ["—", "15", "—", "—", "—"], row
    assert "not comparable" in md

"""Scenario files: every shipped one parses and flies a short smoke version; bad input is rejected
with a message naming the file and the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from scenarios.model import SCENARIO_DIR, Scenario, list_scenarios, load_scenario
from scenarios.schema import SchemaError, describe
from sides.runner import run

SHIPPED = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def test_every_seed_experiment_has_a_shipped_scenario() -> None:
    for name in (
        "seed_4_1_1_case1", "seed_4_1_1_case2", "seed_4_1_2_case1", "seed_4_1_2_case2",
        "seed_4_1_3_case1", "seed_4_1_3_case2", "seed_4_1_3_case3", "seed_4_2_trajectory",
        "seed_5_1_2_rig_case1", "seed_5_1_2_rig_case2", "seed_5_1_3_1_rig_load", "seed_5_1_3_2_rig_fan",
        "seed_5_2_outdoor", "one_of_everything",
    ):  # fmt: skip
        assert name in SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_parses_and_flies_a_short_smoke_run(name: str) -> None:
    s = load_scenario(name, ["duration_s=0.2"])
    assert s.name == name
    out = run(s, record=True)
    assert out.exit_reasons == ["completed"]
    assert out.log is not None and len(out.log) == int(0.2 * s.rates.controller_hz) + 1


def test_one_of_everything_sets_every_key() -> None:
    """Every leaf key of the schema appears in one_of_everything.toml (so the smoke test covers it)."""
    import tomllib

    data = tomllib.loads((SCENARIO_DIR / "one_of_everything.toml").read_text())

    def has(d: dict, key: str) -> bool:  # type: ignore[type-arg]
        head, _, rest = key.partition(".")
        return head in d and (not rest or (isinstance(d[head], dict) and has(d[head], rest)))

    leaves = [f.key for f in describe(Scenario) if f.type != "table"]
    ref_keys_of_other_kinds = {
        "reference.position_ned_m", "reference.amplitude_m", "reference.frequency_hz", "reference.phase_deg",
        "reference.offset_ned_m", "reference.attitude_amplitude_deg", "reference.attitude_frequency_hz",
        "reference.attitude_wave", "reference.attitude_hold_deg",
    }  # fmt: skip
    # the gains table belongs to a law, and this scenario flies two (its keys: tests/test_plugins.py)
    law_keys = {"gains"}
    missing = [k for k in leaves if not has(data, k) and k not in ref_keys_of_other_kinds | law_keys]
    assert missing == []


def _write(tmp_path: Path, text: str) -> str:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return str(p)


BASE = 'name = "x"\ndescription = "d"\nduration_s = 1.0\n'


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        (BASE + "[rates]\ncontroler_hz = 100.0\n", "rates.controler_hz", "unknown key"),
        (BASE + "[initial]\neuler_deg = [1.0, 2.0]\n", "initial.euler_deg", "expected 3 values"),
        (BASE + '[rates]\nphysics_hz = "fast"\n', "rates.physics_hz", "expected a number"),
        (BASE.replace("1.0", "-5.0"), "duration_s", "out of range"),
        (BASE + 'target = "moon"\n', "target", "expected one of"),
        (
            BASE + "[reference]\nkind = 'hover'\namplitude_m = [1.0, 0.0, 0.0]\n",
            "reference.amplitude_m",
            "not used",
        ),
        (BASE + "[rates]\nphysics_hz = 1000.0\ncontroller_hz = 300.0\n", "rates", "integer"),
        ('description = "d"\nduration_s = 1.0\n', "name", "required"),
        (BASE + "[sensors]\ngyro_noise_rad_s = nan\n", "sensors.gyro_noise_rad_s", "finite"),
    ],
)
def test_bad_scenario_is_rejected_naming_file_and_key(
    tmp_path: Path, text: str, key: str, words: str
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(SchemaError) as err:
        load_scenario(path)
    assert err.value.key == key
    assert words in str(err.value)
    assert path in str(err.value)


def test_set_override_changes_one_field_and_is_validated() -> None:
    s = load_scenario("hover_smoke", ["rates.controller_hz=250", "reference.position_ned_m=[0, 0, -3]"])
    assert s.rates.controller_hz == 250.0
    assert s.reference.position_ned_m == (0.0, 0.0, -3.0)
    with pytest.raises(SchemaError, match="rates.controler_hz"):
        load_scenario("hover_smoke", ["rates.controler_hz=250"])
    with pytest.raises(SchemaError, match="expected KEY=VALUE"):
        load_scenario("hover_smoke", ["rates.controller_hz"])


def test_unknown_scenario_name_lists_the_shipped_ones() -> None:
    with pytest.raises(SchemaError, match="hover_smoke"):
        load_scenario("hover_smok")


def test_a_directory_named_as_a_shipped_scenario_never_shadows_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # `bench up hover_smoke --out hover_smoke`: its nodes, run here, resolved the name to the run's
    # own output directory and refused to fly ("not a file")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "hover_smoke").mkdir()
    assert load_scenario("hover_smoke").name == "hover_smoke"
    with pytest.raises(SchemaError, match="not a file"):  # named as a path, it is the directory
        load_scenario("./hover_smoke")
    (tmp_path / "mine").mkdir()
    with pytest.raises(SchemaError, match="not a file"):  # no shipped one of that name
        load_scenario("mine")
    (tmp_path / "seed_4_2_trajectory").write_text((SCENARIO_DIR / "hover_smoke.toml").read_text())
    assert load_scenario("seed_4_2_trajectory").name == "hover_smoke"  # a file of that name still wins


def test_list_scenarios_has_name_description_and_path() -> None:
    items = list_scenarios()
    assert {n for n, _, _ in items} == set(SHIPPED)
    assert all(d and p.exists() for _, d, p in items)


def test_docs_scenarios_md_is_the_generated_key_reference() -> None:
    from scenarios.model import keys_markdown

    doc = Path(__file__).resolve().parent.parent / "docs" / "scenarios.md"
    hint = "regenerate: bench scenarios --keys --markdown > docs/scenarios.md"
    assert doc.read_text() == keys_markdown(), hint


def test_the_scenario_schema_accepts_exactly_the_declared_targets() -> None:
    from typing import get_args

    from bus.targets import TARGET_NAMES
    from scenarios.model import Target

    assert get_args(Target) == TARGET_NAMES


def test_the_emulator_refuses_a_bad_scenario_in_one_line_with_exit_2(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from targets.emulate import emulate_cli  # lazy: the emulator's entry point, only here

    assert emulate_cli(["--scenario", "no_such_scenario", "--port", "14999"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m targets.emulate: error: no_such_scenario: key '<name>'"), err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1

"""The `bench` CLI: documented JSON shape, exit codes, determinism, compare/campaign/bounds."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from bench.cli import _command, build_parser, main

AXES = ("x", "y", "z", "phi", "theta", "psi")


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, dict]:  # type: ignore[type-arg]
    code = main(argv)
    out = capsys.readouterr().out
    return code, json.loads(out)


def test_every_command_of_the_parser_resolves_to_its_function() -> None:
    # the commands' modules are imported by name when one runs: a name the parser offers but the
    # table misses, or a renamed function, would fail only on a user's machine
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert sub.choices
    for name in sub.choices:
        assert callable(_command(name)), name


def test_run_json_has_the_documented_shape(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, d = _json(capsys, ["run", "hover_smoke", "--set", "duration_s=1", "--out", str(tmp_path), "--json"])
    assert code == 0
    assert {
        "scenario",
        "controller",
        "seed",
        "exit_reason",
        "metrics",
        "recording",
        "sim_s",
        "wall_s",
    } <= d.keys()
    assert (
        d["scenario"] == "hover_smoke" and d["controller"] == "fnhntsmc" and d["exit_reason"] == "completed"
    )
    assert set(d["metrics"]) == set(AXES)
    for ax in AXES:
        assert set(d["metrics"][ax]) == {"rmse", "ise", "iadu", "settling_time"}
        assert all(v is None or isinstance(v, float) for v in d["metrics"][ax].values())
    assert d["sim_s"] == pytest.approx(1.0)
    assert Path(d["recording"]["parquet"]).exists() and Path(d["recording"]["rrd"]).exists()


def test_same_seed_gives_identical_json_twice(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["run", "one_of_everything", "--set", "duration_s=1.5", "--no-record", "--json"]
    _, a = _json(capsys, argv)
    _, b = _json(capsys, argv)
    a.pop("wall_s"), b.pop("wall_s")
    assert a == b
    _, c = _json(capsys, [*argv, "--seed", "1234"])
    assert c["metrics"] != a["metrics"]


def test_bad_input_exits_2_with_a_message_naming_the_key(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "hover_smoke", "--set", "rates.controler_hz=100", "--no-record"]) == 2
    assert "rates.controler_hz" in capsys.readouterr().err
    assert main(["run", "hover_smoke", "--controller", "nosuchlaw", "--no-record"]) == 2
    assert "nosuchlaw" in capsys.readouterr().err
    assert main(["run", "no_such_scenario"]) == 2


def test_a_run_that_crashes_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    # the take-off scenario with a ground plane, started 1 cm above ground with a 90 deg roll: it falls
    code, d = _json(
        capsys,
        ["run", "takeoff_hover_land", "--set", "initial.euler_deg=[90, 0, 0]",
         "--set", "initial.position_ned_m=[0,0,-0.01]", "--set", "target='sim'", "--no-record", "--json"],
    )  # fmt: skip
    assert code == 1
    assert d["exit_reason"] == "crashed"


def test_compare_writes_a_seed_style_table_and_figures(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, d = _json(
        capsys,
        ["compare", "seed_4_2_trajectory", "--controllers", "pid,fnhntsmc", "--set", "duration_s=2",
         "--out", str(tmp_path), "--json"],
    )  # fmt: skip
    assert code == 0
    assert [r["controller"] for r in d["table"]] == ["pid", "fnhntsmc"]
    assert d["table"][1]["seed_rmse_x"] == 0.113  # the seed's Table 5 value printed beside ours
    report = Path(d["report"]).read_text()
    assert "seed 0.113" in report and "Ordering" in report
    assert {Path(f).name for f in d["figures"]} >= {
        "tracking_errors.png",
        "path_3d.png",
        "control_inputs.png",
    }


def test_campaign_reports_distributions_and_the_bound_fraction(capsys: pytest.CaptureFixture[str]) -> None:
    code, d = _json(
        capsys,
        ["campaign", "seed_4_1_3_case1", "--samples", "8", "--vary", "ic", "--set", "duration_s=1", "--json",
         "--no-progress"],
    )  # fmt: skip
    assert (
        d["samples"] == 8
        and d["completed"] + sum(v for k, v in d["exit_reasons"].items() if k != "completed") == 8
    )
    assert {"median", "p95", "worst"} <= d["convergence_time_s"].keys()
    assert 0.0 <= d["within_bound_fraction"] <= 1.0 and d["bound_s"] > 0
    assert code in (0, 1)


def test_bounds_controllers_and_scenarios_list(capsys: pytest.CaptureFixture[str]) -> None:
    code, d = _json(capsys, ["bounds", "--json"])
    assert code == 0 and {"attitude", "position"} <= d.keys()
    assert all(v > 0 for v in d["position"]["total"])
    assert main(["controllers", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert {"fnhntsmc", "pid", "ibsmc", "cntsmc_ctc", "finite_time", "ranftsmc", "rbssmc"} <= rows.keys()
    # which targets a law has knobs tuned on (#19): the seed's and PX4's gains need none
    assert rows["ranftsmc"]["tuned_for"] == ["sim", "rig", "flight"]
    assert rows["fnhntsmc"]["tuned_for"] == rows["fnhntsmc_lc"]["tuned_for"] == ["sim", "rig"]
    assert rows["pid"]["tuned_for"] == [] == rows["finite_time"]["tuned_for"]
    assert main(["scenarios", "--json"]) == 0
    assert any(s["name"] == "seed_4_2_trajectory" for s in json.loads(capsys.readouterr().out))
    assert main(["bounds", "--controller", "pid"]) == 2


@pytest.mark.sockets
def test_bench_view_serves_a_recording_headless_and_stops(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    import urllib.request

    assert main(["run", "hover_smoke", "--set", "duration_s=0.5", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    assert main(["view", str(tmp_path), "--mode", "web", "--timeout", "2"]) == 0
    out = capsys.readouterr().out
    url = out.split("viewer (web): ", 1)[1].split()[0]
    assert url.startswith("http://127.0.0.1:")
    # the viewer was stopped on return: its port no longer answers
    with pytest.raises(OSError):
        urllib.request.urlopen(url, timeout=1)


def test_bench_view_of_a_missing_file_is_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["view", "/nonexistent/run.rrd"]) == 2
    assert "no such recording" in capsys.readouterr().err

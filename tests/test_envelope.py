"""The envelope is on by default on every target and ends a run with a named reason, rc 1
(issue #14, item 6: on the old main a vehicle that fell below the ground "completed")."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from test_up_rig import ENV, ROOT, bench_up, run_report

from bench.cli import main
from scenarios.model import load_scenario

SHORT = ["--no-record", "--json"]


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict]:  # type: ignore[type-arg]
    code = main(["run", *argv, *SHORT])
    return code, json.loads(capsys.readouterr().out)


def test_every_shipped_scenario_has_the_envelope_on() -> None:
    from scenarios.model import list_scenarios

    for name, _, _ in list_scenarios():
        lim = load_scenario(name).limits
        assert lim.max_tilt_deg <= 90.0 and lim.max_error_m <= 100.0 and lim.max_body_rate_deg_s <= 2000.0
        # only the seed's free-space simulations, which fly to z = 0, have no ground
        assert lim.ground or name.startswith(("seed_4_1_1", "seed_4_1_2")), name


@pytest.mark.parametrize(
    ("overrides", "reason"),
    [
        # falling at 15 m/s one metre above the ground: no thrust can stop it in time
        (["initial.velocity_ned_m_s=[0,0,15]"], "crashed"),
        # started upside down (the default 90 deg tilt limit)
        (["initial.euler_deg=[120,0,0]", "limits.max_tilt_deg=90"], "tilt_too_high"),
        # 20 m from the hover point with the smoke test's 10 m limit
        (["initial.position_ned_m=[20,0,-2]"], "off_track"),
    ],
)
def test_leaving_the_envelope_ends_the_run_with_its_reason_and_rc_1(
    overrides: list[str], reason: str, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["hover_smoke"]
    for ov in overrides:
        argv += ["--set", ov]
    code, d = _run(capsys, *argv)
    assert (code, d["exit_reason"]) == (1, reason)


def test_a_run_inside_the_envelope_still_completes(capsys: pytest.CaptureFixture[str]) -> None:
    code, d = _run(capsys, "hover_smoke", "--set", "duration_s=3")
    assert (code, d["exit_reason"]) == (0, "completed")


@pytest.mark.sockets
@pytest.mark.slow
@pytest.mark.realtime
def test_the_flight_target_takes_the_vehicle_back_when_it_leaves_the_envelope(tmp_path: Path) -> None:
    # 5 cm from the take-off reference is more than the emulated climb keeps: off_track, HOLD, rc 1
    r = subprocess.run(
        bench_up(
            tmp_path, "takeoff_hover_land", "--target", "flight", "--emulate",
            "--set", "duration_s=6", "--set", "rates.controller_hz=100", "--set", "limits.max_error_m=0.05",
        ),
        cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=150,
    )  # fmt: skip
    assert r.returncode == 1, run_report(r)
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    assert rec["exit_reasons"] == ["off_track"], run_report(r)
    kinds = [e["kind"] for e in rec["events"]]
    assert "failsafe_hold" in kinds, kinds
    assert rec["loop"]["hardware"]["exit_reason"] == "ENVELOPE"

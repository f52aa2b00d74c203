"""`bench up --target flight --emulate`: plant node + FlightAdapter (real MAVSDK) + Px4Emulator process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from test_up_rig import (
    ENV,
    ROOT,
    assert_plant_exited_by_itself,
    bench_up,
    children,
    cmdline,
    kill_when_armed,
    run_report,
    signal_when_armed,
    wait_for_line,
)

pytestmark = [pytest.mark.sockets, pytest.mark.slow, pytest.mark.realtime]
#: 100 Hz as on the seed's companion computer (§5.2); MAVSDK telemetry arrives at 50 Hz.
RATE = "rates.controller_hz=100"


def test_takeoff_and_hover_track_the_altitude_then_land_and_disarm(tmp_path: Path) -> None:
    r = subprocess.run(
        bench_up(
            tmp_path,
            "takeoff_hover_land",
            "--target",
            "flight",
            "--emulate",
            "--set",
            "duration_s=6",
            "--set",
            RATE,
        ),
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=150,
    )
    assert r.returncode == 0, run_report(r)
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    assert rec["exit_reasons"] == ["completed"]
    # stated error: altitude RMSE over the climb to 2 m and the hover below 0.3 m
    assert rec["metrics"]["rmse"][0][2] < 0.3
    assert any(e["kind"] == "disarm" and e["message"] == "landed and disarmed" for e in rec["events"])
    hw = rec["loop"]["hardware"]
    assert hw["exit_reason"] == "COMPLETED" and hw["telemetry_counts"]["position_velocity_ned"] > 100


def test_seed_outdoor_trajectory_through_mavsdk_completes_within_the_in_process_error(tmp_path: Path) -> None:
    """seed_5_2_outdoor (8 m start, Dryden wind) shortened to 8 s: bench climb, then the seed
    trajectory in OFFBOARD rates + thrust through real MAVSDK and the emulated PX4 rate loop.

    PID (FCS1), 8 s: in-process ``bench run`` gives ISE x/y/z 0.45/0.38/0.008 (with the scenario's
    sensor noise, which the emulator does not add), the emulated flight 0.37/0.11/0.003. Most of
    the wall time is the climb to 8 m and PX4's 0.7 m/s landing, hence 6 s of trajectory.
    Stated error: completed, horizontal RMSE < 0.4 m, altitude RMSE < 0.1 m.
    (FNHNTSMC trips the adapter's 45 deg / 300 deg/s envelope here: docs/flight.md.)
    """
    r = subprocess.run(
        bench_up(
            tmp_path,
            "seed_5_2_outdoor",
            "--controller",
            "pid",
            "--target",
            "flight",
            "--emulate",
            "--set",
            "duration_s=6",
            # 2 shared cores: a 0.1 s scheduling stall of the controller node must not end the
            # run (the adapter's own 0.3 s command staleness trip still guards the vehicle)
            "--watchdog-s",
            "0.3",
        ),
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=150,
    )
    assert r.returncode == 0, run_report(r)
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    assert rec["exit_reasons"] == ["completed"], rec["events"]
    assert any(e["kind"] == "prepositioned" for e in rec["events"])
    rmse = rec["metrics"]["rmse"][0]
    assert rmse[0] < 0.4 and rmse[1] < 0.4 and rmse[2] < 0.1
    assert rec["loop"]["hardware"]["exit_reason"] == "COMPLETED"
    assert any(e["kind"] == "disarm" and e["message"] == "landed and disarmed" for e in rec["events"])


def test_killing_the_controller_makes_the_vehicle_hold(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        bench_up(
            tmp_path,
            "takeoff_hover_land",
            "--target",
            "flight",
            "--emulate",
            "--set",
            "duration_s=30",
            "--set",
            RATE,
        ),
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        wait_for_line(tmp_path / "logs" / "plant.log", "[plant] armed", proc)
        time.sleep(3.0)  # in the air
        ctl = [c for c in children(proc.pid) if "nodes.controller" in cmdline(c)]
        assert len(ctl) == 1
        os.kill(ctl[0], signal.SIGKILL)
        proc.wait(90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    assert rec["exit_reasons"] == ["watchdog"]
    hold = [e for e in rec["events"] if e["kind"] == "failsafe_hold"]
    assert hold and hold[0]["message"].endswith("the vehicle reports HOLD")
    assert rec["loop"]["hardware"]["exit_reason"] == "COMMAND_STALE"


def test_a_vanished_vehicle_ends_the_run_as_link_lost_and_says_no_safe_action_was_acknowledged(
    tmp_path: Path,
) -> None:
    # issue #14 item 4: on the old main the run flew on frozen telemetry and reported `completed`
    args = ["--target", "flight", "--emulate", "--set", "duration_s=30", "--set", RATE]
    argv = bench_up(tmp_path, "takeoff_hover_land", *args)
    rc = kill_when_armed(tmp_path, argv, "targets.emulate", after_s=3.0)  # 3 s: in the air
    assert rc == 1
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    assert rec["exit_reasons"] == ["link_lost"]
    assert rec["loop"]["hardware"]["exit_reason"] == "LINK_LOST"
    kinds = [e["kind"] for e in rec["events"]]
    assert "vehicle_unreachable" in kinds, rec["events"]
    assert "take_back_ack" not in kinds
    # once in CI the plant hung on its way out here (MAVSDK destroyed under a running HOLD; CallPool)
    assert_plant_exited_by_itself(tmp_path)


def test_refused_offboard_is_reported_with_the_reason_and_nothing_flies(tmp_path: Path) -> None:
    reason = "Offboard denied: no local position"
    r = subprocess.run(
        bench_up(
            tmp_path,
            "takeoff_hover_land",
            "--target",
            "flight",
            "--emulate",
            "--set",
            RATE,
            "--emulator-fault",
            f"offboard={reason}",
        ),
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1
    assert reason in r.stderr and "nothing flown" in r.stderr
    assert not (tmp_path / "plant_outcome.json").exists()
    assert "armed=False" in (tmp_path / "logs" / "emulator.log").read_text()


def test_failing_prearm_checks_are_reported_and_nothing_starts(tmp_path: Path) -> None:
    r = subprocess.run(
        bench_up(
            tmp_path,
            "takeoff_hover_land",
            "--target",
            "flight",
            "--emulate",
            "--set",
            RATE,
            "--emulator-fault",
            "prearm=Baro sensor missing",
        ),
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1
    assert "not armable" in r.stderr
    assert not (tmp_path / "plant_outcome.json").exists()


def test_a_controller_stall_in_flight_is_flown_through_on_the_plants_level_hold(tmp_path: Path) -> None:
    # the level hold in rates: on the vehicle it reaches MAVSDK as ordinary set-points, so the
    # autopilot's offboard timeout is never hit and the flight goes on after the stall
    flags = ["--set", "duration_s=8", "--set", RATE, "--watchdog-s", "2", "--controller", "pid"]
    argv = bench_up(tmp_path, "takeoff_hover_land", "--target", "flight", "--emulate", *flags)
    signal_when_armed(tmp_path, argv, "nodes.controller", 3.0, [(signal.SIGSTOP, 0.3), (signal.SIGCONT, 0.0)])
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    assert rec["exit_reasons"] == ["completed"], rec["events"][-6:]
    assert rec["loop"]["level_holds"] >= 1 and rec["loop"]["level_hold_ticks"] >= 20  # 30 ticks at 100 Hz
    assert "watchdog" not in [e["kind"] for e in rec["events"]]


@pytest.mark.sockets
def test_an_emulator_that_never_streams_is_one_error_naming_its_log_and_nothing_flies(tmp_path: Path) -> None:
    # the emulator refuses an unknown fault and exits before it streams: bench up says so with the
    # emulator's own words instead of starting a plant that would time out on a silent link
    flight = ("takeoff_hover_land", "--target", "flight", "--emulate")
    argv = bench_up(tmp_path, *flight, "--emulator-fault", "no=x")
    r = subprocess.run(argv, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    assert "the emulator exited (code 2) before it streamed" in r.stderr, r.stderr
    assert "unknown fault(s) ['no']" in r.stderr
    assert "emulator.log" in r.stderr and not (tmp_path / "plant_outcome.json").exists()

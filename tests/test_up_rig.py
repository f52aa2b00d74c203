"""`bench up --target rig --emulate`: the whole rig path (plant node + RigAdapter + RigEmulator process)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.realtime  # on the wall clock: one at a time (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def bench_up(out: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "bench.up", "up", *args, "--out", str(out), "--no-recorder", "--json"]


def run_report(r: subprocess.CompletedProcess[str]) -> str:
    """Why a `bench up --json` run failed: its exit reason, last events and loop figures (stdout),
    then the tail of stderr, so a rare real-time failure in CI says what happened."""
    try:
        d = json.loads(r.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return f"stdout: {r.stdout[-1500:]}\nstderr: {r.stderr[-1500:]}"
    events = [(round(e["t_s"], 3), e["kind"], e["message"][:120]) for e in d.get("events", [])][-8:]
    loop = {k: v for k, v in d.get("loop", {}).items() if not isinstance(v, dict | list)}
    return f"exit {d.get('exit_reason')}; events {events}; loop {loop}; stderr: {r.stderr[-800:]}"


def children(pid: int) -> list[int]:
    """Direct children of ``pid`` (from /proc), to find one node process by its own pid."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            txt = (task / "children").read_text().split()
        except FileNotFoundError:  # the thread exited between the listing and the read
            continue
        out += [int(c) for c in txt]
    return out


def cmdline(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()


def wait_for_line(path: Path, text: str, proc: subprocess.Popen[bytes], timeout_s: float = 60.0) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        assert proc.poll() is None, f"bench up exited early ({proc.returncode})"
        time.sleep(0.05)
    raise AssertionError(f"{text!r} never appeared in {path}")


def kill_when_armed(tmp_path: Path, argv: list[str], child: str, after_s: float, wait_s: float = 90) -> int:
    """Run ``argv`` (a `bench up`); ``after_s`` after the plant armed, SIGKILL the one child process
    whose command line contains ``child``; return the run's exit code."""
    return signal_when_armed(tmp_path, argv, child, after_s, [(signal.SIGKILL, 0.0)], wait_s)


def signal_when_armed(
    tmp_path: Path,
    argv: list[str],
    child: str,
    after_s: float,
    signals: Sequence[tuple[int, float]],
    wait_s: float = 90,
) -> int:
    """As :func:`kill_when_armed`, sending each ``(signal, then sleep seconds)`` in turn."""
    with open(tmp_path / "bench_up.stdout", "wb") as stdout:  # its --json line: up_json(tmp_path)
        proc = subprocess.Popen(argv, cwd=ROOT, env=ENV, stdout=stdout, stderr=subprocess.DEVNULL)
    try:
        wait_for_line(tmp_path / "logs" / "plant.log", "[plant] armed", proc)
        time.sleep(after_s)
        pids = [c for c in children(proc.pid) if child in cmdline(c)]
        assert len(pids) == 1, [cmdline(c) for c in children(proc.pid)]
        for sig, pause in signals:
            os.kill(pids[0], sig)
            time.sleep(pause)
        try:
            return proc.wait(wait_s)
        except subprocess.TimeoutExpired:  # say which node hung, from the logs a CI run leaves no trace of
            alive = [cmdline(c)[-120:] for c in children(proc.pid)]
            why = f"bench up still running {wait_s} s later; alive {alive}\n{log_tails(tmp_path)}"
            raise AssertionError(why) from None
    finally:
        if proc.poll() is None:
            for c in children(proc.pid):  # its nodes too: none may fly on into the next test
                with contextlib.suppress(ProcessLookupError):
                    os.kill(c, signal.SIGKILL)
            proc.kill()
            proc.wait()


def up_json(out: Path) -> dict[str, Any]:
    """The ``--json`` summary a :func:`signal_when_armed` run of `bench up` printed last."""
    return dict(json.loads((out / "bench_up.stdout").read_text().strip().splitlines()[-1]))


def assert_plant_exited_by_itself(out: Path) -> None:
    """The plant node ended on its own after its run: bench up did not have to terminate it."""
    loop = up_json(out)["loop"]
    assert loop["exit_codes"]["plant"] in (0, 1), loop
    assert not [n for n in loop.get("notes", []) if "plant" in n], loop["notes"]


def log_tails(out: Path, lines: int = 15) -> str:
    """The last ``lines`` of every node log of the run in ``out``."""
    tails = []
    for log in sorted((out / "logs").glob("*.log")):
        tail = log.read_text(errors="replace").splitlines()[-lines:]
        tails.append(f"--- {log.name}\n" + "\n".join(t[:300] for t in tail))
    return "\n".join(tails)


def test_real_rig_without_arm_flag_is_refused_before_anything_starts(tmp_path: Path) -> None:
    r = subprocess.run(
        bench_up(tmp_path, "seed_5_1_2_rig_case2", "--target", "rig", "--mavlink", "udpin:127.0.0.1:1"),
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert "needs --arm" in r.stderr
    assert not (tmp_path / "logs").exists()


def test_plant_node_refuses_lockstep_for_hardware() -> None:
    from nodes.plant import cli

    assert (
        cli(["--scenario", "seed_5_1_2_rig_case2", "--target", "rig", "--mavlink", "udpin:127.0.0.1:1"]) == 2
    )


@pytest.mark.sockets
@pytest.mark.slow
def test_rig_stabilisation_flies_to_completion_then_disarms(tmp_path: Path) -> None:
    r = subprocess.run(
        bench_up(tmp_path, "seed_5_1_2_rig_case2", "--target", "rig", "--emulate", "--set", "duration_s=2"),
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, run_report(r)
    obj = json.loads(r.stdout)
    assert obj["loop"]["mode"] == "realtime" and obj["loop"]["hardware"]["target"] == "rig"
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    assert rec["exit_reasons"] == ["completed"]
    kinds = [e["kind"] for e in rec["events"]]
    assert kinds[0] == "arm" and "disarm" in kinds
    assert any(e["kind"] == "disarm" and e["message"].startswith("rig disarmed") for e in rec["events"])
    ise = rec["metrics"]["ise"][0]
    assert all(v == v for v in ise[3:]), "ISE per attitude axis must be finite"
    # from (8, -8) deg the rig levels: the roll/pitch ISE stays below that of holding the tilt
    tilt = (8.0 * 3.14159 / 180.0) ** 2 * 2.0
    assert ise[3] < tilt and ise[4] < tilt
    hw = rec["loop"]["hardware"]
    assert hw["firmware"] == "1.11.3" and hw["cut_reason"] in (None, "CLOSED")
    emu_log = (tmp_path / "logs" / "emulator.log").read_text()
    assert "armed=False" in emu_log


@pytest.mark.sockets
@pytest.mark.slow
def test_killing_the_controller_zeroes_the_rig_motors_within_the_watchdog(tmp_path: Path) -> None:
    watchdog = 0.1
    proc = subprocess.Popen(
        bench_up(
            tmp_path,
            "seed_5_1_2_rig_case2",
            "--target",
            "rig",
            "--emulate",
            "--set",
            "duration_s=30",
            "--watchdog-s",
            str(watchdog),
        ),
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        wait_for_line(tmp_path / "logs" / "plant.log", "[plant] armed", proc)
        time.sleep(0.5)
        ctl = [c for c in children(proc.pid) if "nodes.controller" in cmdline(c)]
        assert len(ctl) == 1
        os.kill(ctl[0], signal.SIGKILL)
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    assert rec["exit_reasons"] == ["watchdog"]
    ev = {e["kind"]: e for e in rec["events"]}
    assert "motors_cut" in ev and "watchdog" in ev
    # the cut happens at the watchdog tick: one timeout (+ a few 2 ms ticks) after the last command
    dt = 1.0 / 500.0
    last_cmd_t = rec["loop"]["last_command_tick"] * dt
    assert ev["motors_cut"]["t_s"] - last_cmd_t <= watchdog + 0.05
    assert "armed=False" in (tmp_path / "logs" / "emulator.log").read_text()


def test_a_vanished_rig_ends_the_run_as_link_lost_and_says_the_disarm_was_not_confirmed(
    tmp_path: Path,
) -> None:
    argv = bench_up(
        tmp_path, "seed_5_1_2_rig_case2", "--target", "rig", "--emulate", "--set", "duration_s=30"
    )
    rc = kill_when_armed(tmp_path, argv, "targets.emulate", after_s=0.5, wait_s=60)
    assert rc == 1
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    assert rec["exit_reasons"] == ["link_lost"]
    kinds = [e["kind"] for e in rec["events"]]
    assert "link_lost" in kinds and "vehicle_unreachable" in kinds, rec["events"]
    assert_plant_exited_by_itself(tmp_path)


@pytest.mark.sockets
@pytest.mark.slow
def test_a_controller_stall_shorter_than_the_watchdog_is_flown_through_on_the_plants_level_hold(
    tmp_path: Path,
) -> None:
    # the hold limit on a hardware target: the level hold reaches the rig as ordinary commands,
    # so the rig's own command timeout is never hit and the run goes on after the stall
    argv = bench_up(tmp_path, "seed_5_1_2_rig_case2", "--target", "rig", "--emulate", "--set", "duration_s=4",
                    "--watchdog-s", "2", "--controller", "pid")  # fmt: skip
    stall = [(signal.SIGSTOP, 0.3), (signal.SIGCONT, 0.0)]
    signal_when_armed(tmp_path, argv, "nodes.controller", 0.5, stall)
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    assert rec["exit_reasons"] == ["completed"], rec["events"][-6:]
    assert rec["loop"]["level_holds"] >= 1 and rec["loop"]["level_hold_ticks"] >= 100
    kinds = [e["kind"] for e in rec["events"]]
    assert "level_hold" in kinds and "motors_cut" not in kinds and "watchdog" not in kinds


@pytest.mark.sockets
@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [
        ("hover_smoke", "--realtime"),  # the README's first real-time line
        ("seed_5_1_2_rig_case2", "--target", "rig", "--emulate", "--controller", "pid"),
    ],
    ids=["sim", "rig"],
)
def test_a_first_real_time_run_on_an_empty_jit_cache_completes(tmp_path: Path, argv: tuple[str, ...]) -> None:
    # a fresh install: every jitted kernel compiles in this run. The plant node, the controller and
    # the emulator load theirs before the loop (before READY, before streaming), so no compile lands
    # on a tick: without that the hover met the watchdog at tick 0 and the rig its link timeout
    env = {**ENV, "NUMBA_CACHE_DIR": str(tmp_path / "empty-jit-cache")}
    r = subprocess.run(
        bench_up(tmp_path / "run", *argv, "--set", "duration_s=1"),
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=400,
    )  # fmt: skip
    assert r.returncode == 0, run_report(r)
    assert json.loads(r.stdout)["exit_reason"] == "completed"
    assert any((tmp_path / "empty-jit-cache").rglob("*.nbi")), "the run did not use the empty cache"

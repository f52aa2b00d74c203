"""`bench up` end to end, the ready handshake, control requests and the capability check."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh
from test_up_rig import ENV, ROOT, children, cmdline, wait_for_line

from bench import up
from bus import ControlVerb, NodeState, VehicleTopics
from nodes import controller as controller_node
from nodes.transport import NodeControl, session_config
from scenarios.model import load_scenario
from sides.pacing import LOOP_NICE, session_group_nice

pytestmark = pytest.mark.sockets


@pytest.mark.slow
def test_bench_up_flies_hover_smoke_and_prints_the_run_json_with_loop(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    args = up.build_parser().parse_args(
        [
            "up",
            "hover_smoke",
            "--set",
            "duration_s=1.5",
            "--out",
            str(tmp_path),
            "--json",
            "--watchdog-s",
            "5",
        ]
    )
    rc = up.cmd_up(args)
    out = capsys.readouterr().out.strip().splitlines()[-1]
    obj = json.loads(out)
    assert rc == 0, obj
    assert obj["scenario"] == "hover_smoke" and obj["exit_reason"] == "completed"
    assert set(obj["metrics"]) == {"x", "y", "z", "phi", "theta", "psi"}
    loop = obj["loop"]
    for key in (
        "latency_p50_us",
        "latency_p99_us",
        "latency_max_us",
        "missed_deadlines",
        "dropped",
        "rejected",
        "recorder_gaps",
    ):
        assert key in loop
    assert loop["recorder_gaps"] == 0 and loop["rejected"] == 0
    assert loop["exit_codes"] == {"plant": 0, "controller": 0, "recorder": 0}
    assert Path(obj["recording"]["rrd"]).exists()
    # every state and every answer, the last block's included, reached the recorder in the plant's log
    streams = json.loads((tmp_path / "recorder" / "recorder_summary.json").read_text())["streams"]
    ticks = round(1.5 * 500) + 1
    for stream in ("state:state", "cmd:torque_command", "cmd:observer", "cmd:reference"):
        assert (streams[stream]["count"], streams[stream]["gaps"]) == (ticks, 0), (stream, streams[stream])
    # lockstep too holds the CPU wake-up latency request (a lockstep tick is a round trip), or says why not
    may = os.geteuid() == 0 and Path("/dev/cpu_dma_latency").exists()
    for node in ("plant", "controller"):
        sched = loop["scheduling"][node]
        assert sched["policy"] == "SCHED_OTHER" and sched["why_not"].startswith("lockstep"), sched
        assert sched["cpu_wakeup_latency_us"] == (0 if may else None), sched


def test_bench_up_refuses_a_target_the_scenario_was_not_written_for(capsys) -> None:  # type: ignore[no-untyped-def]
    args = up.build_parser().parse_args(["up", "hover_smoke", "--target", "rig"])
    assert up.cmd_up(args) == 2
    assert "targets 'sim', not --target rig" in capsys.readouterr().err


def test_ready_handshake_names_the_node_that_never_came_up(tmp_path: Path, free_port) -> None:  # type: ignore[no-untyped-def]
    port = free_port()
    silent = up.NodeProcess("controller", ["-c", "import time; time.sleep(60)"], tmp_path / "c.log")
    dead = up.NodeProcess("recorder", ["-c", "raise SystemExit(3)"], tmp_path / "r.log")
    try:
        with zenoh.open(session_config(str(port))) as session:
            with pytest.raises(up.NodeNeverReady, match="node 'controller' never came up"):
                up.wait_ready(session, "uav1", {"controller": silent}, timeout_s=1.0)
            dead.proc.wait(10)
            with pytest.raises(up.NodeNeverReady, match="node 'recorder' exited"):
                up.wait_ready(session, "uav1", {"recorder": dead}, timeout_s=5.0)
    finally:
        for p in (silent, dead):
            p.stop(grace_s=0.1)
            p.close()


def test_a_plant_that_hangs_after_writing_its_outcome_is_terminated_and_the_run_says_so(  # type: ignore[no-untyped-def]
    tmp_path: Path, monkeypatch
) -> None:
    # as the flight plant once did: outcome written, then stuck joining a thread at exit
    monkeypatch.setattr(up, "_AFTER_OUTCOME_S", 0.5)
    outcome = tmp_path / "plant_outcome.json"
    code = f"import pathlib, time; pathlib.Path({str(outcome)!r}).write_text('{{}}'); time.sleep(600)"
    hung = up.NodeProcess("plant", ["-c", code], tmp_path / "plant.log")
    try:
        note = up._wait_plant(hung, outcome, limit_s=300.0)
        assert note is not None and "wrote its outcome but had not exited" in note, note
        assert not hung.alive() and hung.proc.returncode < 0  # terminated by a signal
    finally:
        hung.stop(grace_s=0.0)
        hung.close()
    # one that exits after its outcome, and one that never writes it within the run's limit
    quick = up.NodeProcess("plant", ["-c", "raise SystemExit(1)"], tmp_path / "quick.log")
    slow = up.NodeProcess("plant", ["-c", "import time; time.sleep(600)"], tmp_path / "slow.log")
    try:
        assert up._wait_plant(quick, tmp_path / "none.json", limit_s=60.0) is None
        assert quick.proc.returncode == 1
        note = up._wait_plant(slow, tmp_path / "none.json", limit_s=1.0)
        assert note == "plant did not finish within 1 s; stopped"
        assert slow.alive()  # bench up stops it the usual way (STOP, its grace, SIGTERM)
    finally:
        for p in (quick, slow):
            p.stop(grace_s=0.0)
            p.close()


def test_control_requests_follow_the_life_cycle_and_nobody_listening_is_reported(free_port) -> None:  # type: ignore[no-untyped-def]
    pa, pb = free_port(), free_port()
    with zenoh.open(session_config(str(pa))) as node_s, zenoh.open(session_config(f"{pb}:{pa}")) as op:
        ctl = NodeControl(node_s, VehicleTopics("uav1"), "plant")
        ctl.set_state(NodeState.READY)
        up.wait_ready(op, "uav1", {"plant": _Alive()}, timeout_s=10.0)
        assert up._control(op, "uav1", "plant", ControlVerb.START) == (
            False,
            "cannot start in state READY (arm first)",
        )
        assert up._control(op, "uav1", "plant", ControlVerb.ARM)[0]
        assert up._control(op, "uav1", "plant", ControlVerb.START)[0]
        assert ctl.state is NodeState.RUNNING
        assert up._control(op, "uav1", "plant", ControlVerb.KILL)[0]
        ok, why = up._control(op, "uav1", "plant", ControlVerb.ARM)
        assert not ok and "FAULT" in why
        assert up._control(op, "uav1", "ghost", ControlVerb.ARM) == (False, "ghost: nobody listening")
        ctl.close()


class _Alive:
    """Stands in for a NodeProcess whose process is running."""

    log = Path("-")

    def alive(self) -> bool:
        return True


@pytest.mark.slow
def test_controller_node_refuses_a_plant_with_another_capability(free_port) -> None:  # type: ignore[no-untyped-def]
    pa, pb = free_port(), free_port()
    s = load_scenario("hover_smoke", ["duration_s=0.5"])  # needs torque_thrust
    with zenoh.open(session_config(str(pa))) as fake_plant:
        ctl = NodeControl(
            fake_plant,
            VehicleTopics("uav1"),
            "plant",
            ready_message=lambda: "capability=rates_thrust",
        )
        ctl.set_state(NodeState.READY)
        rc = controller_node.main(session_config(f"{pb}:{pa}"), s, ready_timeout_s=20.0, run_timeout_s=5.0)
        ctl.close()
    assert rc == 2


@pytest.mark.slow
def test_bench_node_subcommand_runs_the_plant_node_help() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "bench.up", "node", "plant", "-h"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0 and "--watchdog-s" in r.stdout


def _up_and_signal(
    tmp_path: Path, up_args: list[str], node: str, signals: list[tuple[int, float]]
) -> tuple[int, dict, str]:  # type: ignore[type-arg]
    """`bench up hover_smoke --realtime UP_ARGS`; one second into the run, send ``node``'s process
    each ``(signal, then sleep seconds)`` in turn; return (rc, the run's JSON, stderr)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "bench.up", "up", "hover_smoke", "--realtime", "--out", str(tmp_path),
         "--json", *up_args],
        cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        wait_for_line(tmp_path / "logs" / "plant.log", "[plant] running", proc)  # type: ignore[arg-type]
        time.sleep(1.0)
        pids = [c for c in children(proc.pid) if f"nodes.{node}" in cmdline(c)]
        assert len(pids) == 1
        for sig, pause in signals:
            os.kill(pids[0], sig)
            time.sleep(pause)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, json.loads(out.strip().splitlines()[-1]), err


@pytest.mark.slow
@pytest.mark.realtime
def test_a_recorder_that_dies_mid_run_makes_the_recording_partial_and_the_rc_1(tmp_path: Path) -> None:
    # issue #14 item 5: on the old main this run ended rc 0 with `recording: {}` and no warning.
    # A 0.5 s watchdog: a scheduling stall of the loaded CI machine must not end this run, whose
    # point is the recorder (the watchdog has its own tests).
    # PID: FNHNTSMC's real-time hover already saturates rotors on a loaded machine (issue #15),
    # and this test is about the recording.
    up = ["--set", "duration_s=6", "--watchdog-s", "0.5", "--controller", "pid"]
    rc, obj, err = _up_and_signal(tmp_path, up, "recorder", [(signal.SIGKILL, 0.0)])
    assert rc == 1, (obj, err)
    assert obj["exit_reason"] == "completed", obj  # the vehicle flew on: only the recording suffered
    assert obj["recording_partial"] is True and "recorder" in obj["warnings"][0]
    assert "recorder" in obj["loop"]["lost_peers"]
    assert "recording is partial" in err
    events = json.loads((tmp_path / "plant_outcome.json").read_text())["events"]
    assert any(e["kind"] == "peer_lost" and "recorder" in e["message"] for e in events)


@pytest.mark.slow
@pytest.mark.realtime
def test_the_failsafe_period_after_a_dead_controller_is_in_the_recording(tmp_path: Path) -> None:
    # issue #14 item 5: on the old main the recorded states stopped at the watchdog tick
    import pyarrow.parquet as pq

    _, obj, err = _up_and_signal(tmp_path, ["--set", "duration_s=8"], "controller", [(signal.SIGKILL, 0.0)])
    assert obj["exit_reason"] == "watchdog", (obj, err)
    rec = json.loads((tmp_path / "plant_outcome.json").read_text())
    t_end_us = round(rec["exit_times_s"][0] * 1e6)
    t_watchdog_us = round(rec["loop"]["watchdog_tick"] * 1e6 / 500.0)
    t_state = pq.read_table(tmp_path / "recorder" / "state")["t_sim_us"].to_numpy()
    assert t_end_us - t_watchdog_us >= 400_000  # the 0.5 s failsafe grace ...
    assert t_state.max() >= t_end_us - 2_000  # ... is recorded to its last tick


@pytest.mark.slow
@pytest.mark.realtime
def test_a_stopped_and_continued_controller_leaves_no_traceback_in_its_log(tmp_path: Path) -> None:
    # issue #14 item 7: SIGSTOP/SIGCONT of the controller flooded its log with tracebacks; the
    # 1.5 s stop is well past the 0.1 s watchdog: the plant fails safe meanwhile. PID: FNHNTSMC's
    # real-time hover can tilt past the envelope on a loaded machine before the stop (issue #15;
    # a fresh-clone CI flake, exit tilt_too_high)
    up = ["--set", "duration_s=5", "--no-recorder", "--controller", "pid"]
    stop_cont = [(signal.SIGSTOP, 1.5), (signal.SIGCONT, 0.0)]
    _, obj, err = _up_and_signal(tmp_path, up, "controller", stop_cont)
    assert obj["exit_reason"] == "watchdog", (obj, err)
    log = (tmp_path / "logs" / "controller.log").read_text()
    assert "Traceback" not in log, log[-3000:]


@pytest.mark.slow
@pytest.mark.realtime
def test_a_controller_that_stalls_briefly_gets_the_vehicle_held_level_then_flies_on_from_the_current_state(
    tmp_path: Path,
) -> None:
    # A 0.3 s stall under a 2 s watchdog: holding its last torque that long tilted the vehicle
    # past the envelope (a CI flake), and on resuming it answered a backlog of stale states.
    # PID: FNHNTSMC's real-time hover already saturates rotors on a loaded machine (issue #15).
    up = ["--set", "duration_s=5", "--no-recorder", "--watchdog-s", "2", "--controller", "pid"]
    rc, obj, err = _up_and_signal(tmp_path, up, "controller", [(signal.SIGSTOP, 0.3), (signal.SIGCONT, 0.0)])
    assert rc == 0 and obj["exit_reason"] == "completed", (obj, err)
    loop = obj["loop"]
    assert loop["level_holds"] >= 1 and loop["level_hold_ticks"] >= 100  # most of the 150 stalled ticks
    assert loop["dropped"] > 0  # the backlog queued during the stall was skipped, not answered
    events = json.loads((tmp_path / "plant_outcome.json").read_text())["events"]
    assert any(e["kind"] == "level_hold" for e in events)
    # where the loop thread is FIFO (root), the thread that admits its commands follows it, one below
    sched = loop["scheduling"]["plant"]
    cb = sched["command_callback"]
    law = loop["scheduling"]["controller"]  # its law's thread, from its first state on
    if sched["policy"] == "SCHED_FIFO":
        assert cb["policy"] == "SCHED_FIFO" and cb["priority"] == sched["priority"] - 1, cb
        assert law["policy"] == "SCHED_FIFO" and law["priority"] == cb["priority"] - 1, law
    else:
        assert cb["policy"] == "SCHED_OTHER" and cb["why_not"], cb
        assert law["policy"] == "SCHED_OTHER" and law["why_not"], law
    # each node leads a session of its own, whose CPU group (where the kernel has them) is at the
    # loop's nice: Zenoh's threads, SCHED_OTHER, do not share one group with every other process
    # of `bench up`'s session
    if session_group_nice() is not None and os.geteuid() == 0:
        assert sched["group_nice"] == law["group_nice"] == LOOP_NICE, (sched, law)


class _NodeThatGetsCancelled:
    """A node whose stop() is where a service's SIGTERM (a cancel just after the run) lands."""

    def __init__(self, name: str, stopped: list[str]) -> None:
        self.name, self._stopped = name, stopped

    def stop(self, grace_s: float = 5.0, term_s: float = 3.0) -> int:
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        self._stopped.append(self.name)
        return 0

    def close(self) -> None:
        self._stopped.append(self.name + " closed")


def test_a_signal_while_bench_up_stops_its_nodes_still_stops_every_one_and_the_emulator(capsys) -> None:  # type: ignore[no-untyped-def]
    stopped: list[str] = []
    procs = {n: _NodeThatGetsCancelled(n, stopped) for n in ("plant", "controller", "recorder")}
    term = signal.signal(signal.SIGTERM, up._raise_interrupt)  # as cmd_up has it during the run
    try:
        old_int = up._defer_interrupts()
        up._stop_nodes(
            procs,  # type: ignore[arg-type]
            _NodeThatGetsCancelled("emulator", stopped),  # type: ignore[arg-type]
            hardware=True,
            failed_early=False,
            interrupted=False,
        )
    finally:
        signal.signal(signal.SIGTERM, term)
        signal.signal(signal.SIGINT, old_int)
    assert stopped == [x for n in ("plant", "controller", "recorder", "emulator") for x in (n, n + " closed")]
    assert capsys.readouterr().err.count("already stopping the nodes") == 8


class _ClosedSession:
    def put(self, key: str, payload: bytes) -> None:
        raise zenoh.ZError("session closed")


def test_an_operator_step_confirmed_after_the_run_ended_says_so_and_raises_nothing(  # type: ignore[no-untyped-def]
    monkeypatch, capsys
) -> None:
    # a real-link rig job: the run ended in link_lost while bench serve relayed the operator's
    # Enter; the prompt thread's put on the closed session used to end in a traceback
    prompts = up._OperatorPrompts.__new__(up._OperatorPrompts)
    prompts._session, prompts._tty = _ClosedSession(), threading.Lock()
    prompts._key = VehicleTopics("uav1").operator_confirm
    monkeypatch.setattr(sys, "stdin", io.StringIO("load_attached\n"))
    prompts._ask("load_attached", "attach the 140 g load")
    err = capsys.readouterr().err
    assert ">>> load_attached NOT sent: the run had already ended" in err and "confirmed" not in err

"""No stale or forged message reaches the motors or ends a run (issue #14, items 1 and 2).

On the old main a single in-range command with tick 2**63 made the plant refuse every real one
(watchdog at 7.7 s), a single state with its sequence jumped ahead made the controller drop every
real state, and commands computed from states 100-300 ms old were flown until the vehicle spun up.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from test_nodes_loop import HELPER, _assert_same_metrics, _fly_remote, ready_as_peer

from bus import StateMsg, TorqueCommandMsg, VehicleTopics, encode
from bus.codec import decode
from nodes import plant as plant_node
from nodes.transport import session_config
from plant import params as pp
from scenarios.model import load_scenario
from sides.runner import run
from tests.inprocess import assert_metrics_equal_in_process

pytestmark = pytest.mark.sockets


def _hover(seq: int, state: StateMsg, *, tick: int | None = None, state_seq: int | None = None) -> bytes:
    q = pp.nominal()
    return encode(
        TorqueCommandMsg(
            seq=seq,
            t_sim_us=state.t_sim_us,
            t_mono_ns=time.monotonic_ns(),
            tick=state.seq if tick is None else tick,
            state_seq=state.seq if state_seq is None else state_seq,
            state_t_mono_ns=state.t_mono_ns,
            armed=True,
            thrust_n=q.mass_kg * q.gravity_m_s2,
            torque_nm=(0.0, 0.0, 0.0),
        )
    )


def _on_states(free_port: Callable[[], int], plant_port: int, act: Callable[[Any, StateMsg], bool]) -> None:
    """Join the plant's bus and call ``act(session, state)`` for every state until it returns True."""
    done = threading.Event()
    with zenoh.open(session_config(f"{free_port()}:{plant_port}")) as session:

        def on_state(s: zenoh.Sample) -> None:
            msg = decode(s.payload.to_bytes())
            if isinstance(msg, StateMsg) and not done.is_set() and act(session, msg):
                done.set()

        sub = session.declare_subscriber(VehicleTopics("uav1").state, on_state)
        ready_as_peer(session)  # the plant's first tick waits for this subscriber
        done.wait(120)
        del sub


@pytest.mark.slow
def test_a_forged_far_future_command_and_a_forged_jumped_state_change_nothing(
    free_port: Callable[[], int],
) -> None:
    overrides = ["duration_s=3"]
    s = load_scenario("hover_smoke", overrides)
    k_last = int(round(s.duration_s * s.rates.controller_hz))
    topics = VehicleTopics("uav1")

    def forge(plant_port: int, _proc: Any) -> None:
        def act(session: Any, state: StateMsg) -> bool:
            if state.seq < 200:
                return False
            # an in-range command that claims tick and state 2**63, and one answering the current
            # state with a stamp the plant never sent
            session.put(topics.cmd, _hover(0, state, tick=2**63, state_seq=2**63))
            session.put(topics.cmd, _hover(1, dataclasses.replace(state, t_mono_ns=state.t_mono_ns + 1)))
            # a state whose sequence jumped to the last tick (its t_sim_us consistent with it)
            t_last_us = round(k_last * 1e6 / s.rates.controller_hz)
            jumped = dataclasses.replace(state, seq=k_last, t_sim_us=t_last_us)
            session.put(topics.state, encode(jumped))
            return True

        _on_states(free_port, plant_port, act)

    cfg = plant_node.PlantNodeConfig(mode="lockstep", watchdog_s=5.0, peers=("controller", HELPER))
    remote, loop = _fly_remote("hover_smoke", overrides, free_port, cfg, during=forge)
    _assert_same_metrics(remote, run(s, record=False))
    assert loop["watchdog_tick"] is None
    assert loop["rejected_by_reason"].get("out_of_window", 0) == 2, loop["rejected_by_reason"]


@pytest.mark.slow
@pytest.mark.realtime
def test_commands_from_states_older_than_one_period_are_never_flown(free_port: Callable[[], int]) -> None:
    """A controller that answers every state 30 ms late (15 periods at 500 Hz, the 6 Mbit/s cap
    case): each answer is counted stale, none is applied, the watchdog ends the run."""
    s = load_scenario("hover_smoke", ["duration_s=3"])
    pp_port = free_port()
    stop = threading.Event()
    topics = VehicleTopics("uav1")

    def slow_controller() -> None:
        pending: list[tuple[float, bytes]] = []
        lock = threading.Lock()

        def on_state(sample: zenoh.Sample) -> None:
            state = decode(sample.payload.to_bytes())
            if isinstance(state, StateMsg):
                with lock:
                    pending.append((time.monotonic() + 0.030, _hover(state.seq, state)))

        with zenoh.open(session_config(f"{free_port()}:{pp_port}")) as session:
            sub = session.declare_subscriber(topics.state, on_state)
            while not stop.is_set():
                with lock:
                    due = [p for p in pending if p[0] <= time.monotonic()]
                    pending[:] = [p for p in pending if p[0] > time.monotonic()]
                for _, data in due:
                    session.put(topics.cmd, data)
                time.sleep(0.001)
            del sub

    helper = threading.Thread(target=slow_controller, daemon=True)
    helper.start()
    try:
        # a long watchdog: the helper's subscription must be up, and many late answers counted,
        # before the watchdog ends the run (it counts from the start: none of them is applied)
        cfg = plant_node.PlantNodeConfig(mode="realtime", watchdog_s=2.0, peers=())
        o = plant_node.main(session_config(str(pp_port)), s, cfg=cfg, autostart=True)
    finally:
        stop.set()
        helper.join(10)
    assert o is not None
    loop = plant_node.outcome_loop[id(o)]
    assert o.exit_reasons == ["watchdog"]
    assert loop["stale_commands"] > 0
    assert loop["last_command_tick"] is None  # not one of them was applied
    assert np.isfinite(o.exit_times_s[0])


@pytest.mark.slow
def test_a_lockstep_run_whose_controller_goes_silent_near_its_end_never_says_completed(
    free_port: Callable[[], int],
) -> None:
    """The controller answers until 20 ticks (40 ms) before the end, then nothing: the watchdog
    trips and the failsafe flies the rest, shorter than its grace period. The run used to end
    `completed` with the failsafe's metrics (a CI service job: ISE off in the 6th digit)."""
    s = load_scenario("hover_smoke", ["duration_s=2"])
    k_last = int(round(s.duration_s * s.rates.controller_hz))
    silent_from = k_last - 20
    pp_port = free_port()
    topics = VehicleTopics("uav1")
    answered: list[int] = []

    def controller() -> None:
        def act(session: Any, state: StateMsg) -> bool:
            if state.seq >= silent_from:
                return True
            answered.append(state.seq)
            session.put(topics.cmd, _hover(state.seq, state))
            return False

        _on_states(free_port, pp_port, act)

    helper = threading.Thread(target=controller, daemon=True)
    helper.start()
    cfg = plant_node.PlantNodeConfig(mode="lockstep", watchdog_s=0.2, first_command_s=30.0, peers=())
    o = plant_node.main(session_config(str(pp_port)), s, cfg=cfg, autostart=True)
    helper.join(30)
    assert o is not None
    loop = plant_node.outcome_loop[id(o)]
    assert max(answered) == silent_from - 1
    assert loop["watchdog_tick"] == silent_from and loop["last_command_tick"] == silent_from - 1
    assert o.exit_reasons == ["watchdog"]
    assert o.exit_times_s[0] == pytest.approx(k_last / s.rates.controller_hz)


@pytest.mark.slow
def test_a_stall_of_the_whole_machine_mid_lockstep_changes_nothing(tmp_path: Path) -> None:
    """A lockstep `bench up` whose processes all stall for 2 s (a starved machine), the plant
    waiting for an answer and woken first: that is not a silent controller, the run completes
    with `bench run`'s metrics. Before OVERSLEEP_S the plant's watchdog (1 s) tripped at its wake-up."""
    sets = ["duration_s=40"]  # 6-10 s of lockstep: the stall lands inside it (asserted below)
    argv = [sys.executable, "-m", "bench.cli", "up", "hover_smoke", "--json", "--no-recorder",
            "--out", str(tmp_path), *(a for v in sets for a in ("--set", v))]  # fmt: skip
    up = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    log = tmp_path / "logs" / "controller.log"
    t_end = time.monotonic() + 120
    while not (log.exists() and "scheduling" in log.read_text()):
        assert up.poll() is None and time.monotonic() < t_end, up.communicate()
        time.sleep(0.01)
    time.sleep(2.0)  # its warm-up, READY and the first answers: the run is at its per-tick waits
    procs = _process_tree(up.pid)
    plant = [pid for pid, argv in procs.items() if b"nodes.plant" in argv]
    controller = [pid for pid, argv in procs.items() if b"nodes.controller" in argv]
    assert len(plant) == len(controller) == 1, procs
    # the controller stalls first, so the plant waits for its answer; then the plant stalls too,
    # and wakes first (as on the starved CI machine): of the controller's 2.1 s of silence the
    # plant was awake for about 0.1 s
    _signal(controller, signal.SIGSTOP)
    time.sleep(0.02)
    _signal(list(procs), signal.SIGSTOP)
    time.sleep(2.0)
    _signal(plant, signal.SIGCONT)
    time.sleep(0.1)
    _signal(list(procs), signal.SIGCONT)
    out, err = up.communicate(timeout=300)
    obj = json.loads(out.strip().splitlines()[-1])
    assert obj["exit_reason"] == "completed", err[-2000:]
    assert obj["loop"]["watchdog_tick"] is None
    # the stall landed mid-run: the plant, awake first, re-sent the state it waited on
    assert obj["loop"]["resent_states"] >= 1, obj["loop"]
    assert_metrics_equal_in_process(obj, "hover_smoke", sets)


def _process_tree(root: int) -> dict[int, list[bytes]]:
    """pid -> argv of process ``root`` (`bench up`) and of its descendants (the nodes it started,
    each leading a session of its own)."""
    parent, argvs = {}, {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                argvs[int(d.name)] = (d / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            parent[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree, grew = {root}, True
    while grew:
        more = {pid for pid, pp in parent.items() if pp in tree} - tree
        tree |= more
        grew = bool(more)
    return {pid: argvs[pid] for pid in tree if pid in argvs}


def _signal(pids: list[int], sig: int) -> None:
    for pid in pids:
        os.kill(pid, sig)


def test_the_state_lag_is_the_queueing_time_on_any_clock_pair_and_ignores_drift() -> None:
    from nodes.controller import StateLag

    period = 2_000_000  # 500 Hz
    lag = StateLag()
    offset = 123_456_789_000  # the plant's clock is 123 s behind this one
    for k in range(1000):  # 2 s of states arriving 150 us after their stamp
        assert lag.lag_ns(k * period, k * period + offset + 150_000) == 0
    t = 1000 * period
    assert lag.lag_ns(t, t + offset + 150_000 + 30_000_000) == 30_000_000  # 30 ms queued
    drift = StateLag()  # this clock runs 100 ppm fast: 100 s -> 10 ms apart
    worst = max(
        drift.lag_ns(k * period, int(k * period * (1 + 100e-6)) + offset + 150_000) for k in range(50_000)
    )
    assert worst < 250_000  # never near one period, so no state is skipped for the drift

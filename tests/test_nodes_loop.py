"""Plant and controller nodes over Zenoh on loopback: lockstep equality, fuzz, watchdog, real time."""

from __future__ import annotations

import dataclasses
import os
import random
import signal
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import zenoh

from bus import NodeState, StateMsg, TorqueCommandMsg, VehicleTopics, encode
from bus.codec import decode
from nodes import plant as plant_node
from nodes.convert import command_from_msgs, plant_measurement, state_msg
from nodes.transport import NodeControl, session_config
from scenarios.model import load_scenario
from sides.paced import PacedSimPlantSide
from sides.runner import run

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.sockets


def _controller_proc(
    scenario: str, overrides: list[str], zenoh_spec: str, vehicle: str = "uav1"
) -> subprocess.Popen[bytes]:
    argv = [
        sys.executable,
        "-m",
        "nodes.controller",
        "--scenario",
        scenario,
        "--zenoh",
        zenoh_spec,
        "--vehicle",
        vehicle,
    ]
    for ov in overrides:
        argv += ["--set", ov]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _stop(p: subprocess.Popen[bytes]) -> None:
    if p.poll() is None:
        p.kill()
    p.wait(10)


#: The node name a test's own session answers the plant's ready query under (:func:`ready_as_peer`).
HELPER = "helper"


def ready_as_peer(session: zenoh.Session) -> NodeControl:
    """Answer the plant's ready query as node :data:`HELPER`, after this session's publishers and
    subscribers are declared: a plant whose ``peers`` list it flies its first tick only once they
    are known to it, however fast the run (a lockstep hover of 2 s is over in 0.4 s)."""
    control = NodeControl(session, VehicleTopics("uav1"), HELPER, start_needs_arm=False)
    control.set_state(NodeState.READY)
    return control


def _fly_remote(
    scenario_name: str, overrides: list[str], free_port, cfg: plant_node.PlantNodeConfig, during=None
):  # type: ignore[no-untyped-def]
    """Plant node in this process, controller node as a subprocess; returns (outcome, loop)."""
    s = load_scenario(scenario_name, overrides)
    pp, pc = free_port(), free_port()
    proc = _controller_proc(scenario_name, overrides, f"{pc}:{pp}")
    helper = None
    try:
        if during is not None:
            helper = threading.Thread(target=during, args=(pp, proc), daemon=True)
            helper.start()
        o = plant_node.main(session_config(str(pp)), s, cfg=cfg, autostart=True)
        assert o is not None
        return o, plant_node.outcome_loop[id(o)]
    finally:
        _stop(proc)
        if helper is not None:
            helper.join(10)


def _assert_same_metrics(a, b) -> None:  # type: ignore[no-untyped-def]
    assert a.metrics.keys() == b.metrics.keys()
    for k in a.metrics:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k)
    assert a.exit_reasons == b.exit_reasons


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("hover_smoke", ["duration_s=2"]),
        ("seed_4_2_trajectory", ["duration_s=3", "disturbances.dryden.start_s=1"]),
        # Kalman pre-filter with GPS x/y and lidar z at their own rates: per-axis freshness on the bus
        ("one_of_everything", ["duration_s=2"]),
    ],
)
def test_lockstep_over_zenoh_is_bit_identical_to_in_process_run(
    name: str, overrides: list[str], free_port
) -> None:  # type: ignore[no-untyped-def]
    remote, loop = _fly_remote(
        name, overrides, free_port, plant_node.PlantNodeConfig(mode="lockstep", watchdog_s=5.0)
    )
    local = run(load_scenario(name, overrides), record=False)
    _assert_same_metrics(remote, local)
    assert loop["rejected"] == 0 and loop["watchdog_tick"] is None
    assert loop["latency_samples"] == len(remote_ticks(name, overrides))


def remote_ticks(name: str, overrides: list[str]) -> np.ndarray:
    s = load_scenario(name, overrides)
    return np.arange(int(np.floor(s.duration_s * s.rates.controller_hz + 1e-9)) + 1)


def _garbage(valid: bytes, rng: random.Random) -> bytes:
    kind = rng.randrange(6)
    if kind == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 120)))
    if kind == 1:
        return valid[: rng.randrange(len(valid))]
    if kind == 2:  # one bit flipped: CRC catches it
        b = bytearray(valid)
        i = rng.randrange(len(b) * 8)
        b[i // 8] ^= 1 << (i % 8)
        return bytes(b)
    if kind == 3:  # wrong version, CRC fixed up so the version check is what refuses it
        b = bytearray(valid)
        b[3] = 99
        return bytes(b[:-4]) + zlib.crc32(bytes(b[:-4])).to_bytes(4, "little")
    if kind == 4:  # NaN thrust, CRC fixed up
        b = bytearray(valid)
        b[57:65] = np.float64(np.nan).tobytes()  # thrust_n @57 (docs/bus.md)
        return bytes(b[:-4]) + zlib.crc32(bytes(b[:-4])).to_bytes(4, "little")
    # out of range: 1000 N thrust on a far-future tick (range check refuses it before the tick guard)
    msg = TorqueCommandMsg(
        seq=1,
        t_sim_us=0,
        t_mono_ns=1,
        tick=10**9,
        state_seq=0,
        state_t_mono_ns=0,
        armed=True,
        thrust_n=1000.0,
        torque_nm=(0.0, 0.0, 0.0),
    )
    return encode(msg)


@pytest.mark.slow
def test_fuzzed_command_stream_changes_nothing_and_is_counted(free_port) -> None:  # type: ignore[no-untyped-def]
    overrides = ["duration_s=2"]
    stop = threading.Event()
    sent = [0]

    def fuzz(plant_port: int, _proc) -> None:  # type: ignore[no-untyped-def]
        rng = random.Random(7)
        valid = encode(
            TorqueCommandMsg(
                seq=0,
                t_sim_us=0,
                t_mono_ns=1,
                tick=0,
                state_seq=0,
                state_t_mono_ns=0,
                armed=True,
                thrust_n=17.0,
                torque_nm=(0.0, 0.0, 0.0),
            )
        )
        topics = VehicleTopics("uav1")
        with zenoh.open(session_config(f"{free_port()}:{plant_port}")) as session:
            pub = session.declare_publisher(topics.cmd)
            replays: list[bytes] = []
            sub = session.declare_subscriber(topics.cmd, lambda s: replays.append(s.payload.to_bytes()))
            ready_as_peer(session)
            while not stop.is_set():
                pub.put(_garbage(valid, rng))
                sent[0] += 1
                if replays:  # replay a genuine command: stale tick
                    pub.put(replays.pop())
                time.sleep(0.002)
            del sub

    def during(plant_port: int, proc) -> None:  # type: ignore[no-untyped-def]
        fuzz(plant_port, proc)

    t = threading.Thread
    del t
    try:
        remote, loop = _fly_remote(
            "hover_smoke",
            overrides,
            free_port,
            plant_node.PlantNodeConfig(watchdog_s=5.0, peers=("controller", HELPER)),
            during=lambda pp, proc: during(pp, proc),
        )
    finally:
        stop.set()
    local = run(load_scenario("hover_smoke", overrides), record=False)
    _assert_same_metrics(remote, local)
    reasons = loop["rejected_by_reason"]
    assert sent[0] > 0 and loop["rejected"] > 0
    assert {"checksum", "range"} <= set(reasons), reasons
    assert loop["watchdog_tick"] is None


@pytest.mark.slow
def test_killed_controller_trips_watchdog_and_failsafe_takes_over_at_next_tick(free_port) -> None:  # type: ignore[no-untyped-def]
    overrides = ["duration_s=4"]

    def killer(plant_port: int, proc) -> None:  # type: ignore[no-untyped-def]
        seen = threading.Event()

        def on_state(s: zenoh.Sample) -> None:
            msg = decode(s.payload.to_bytes())
            if isinstance(msg, StateMsg) and msg.seq >= 300:
                seen.set()

        with zenoh.open(session_config(f"{free_port()}:{plant_port}")) as session:
            sub = session.declare_subscriber(VehicleTopics("uav1").state, on_state)
            ready_as_peer(session)
            if seen.wait(120):
                os.kill(proc.pid, signal.SIGKILL)
            del sub

    cfg = plant_node.PlantNodeConfig(
        mode="lockstep", watchdog_s=0.3, failsafe_grace_s=0.5, peers=("controller", HELPER)
    )
    o, loop = _fly_remote("hover_smoke", overrides, free_port, cfg, during=killer)
    kinds = [e.kind for e in o.events]
    assert o.exit_reasons == ["watchdog"]
    assert "watchdog" in kinds and "failsafe_idle" in kinds
    # the failsafe took over at the first tick without a command: no tick flew unattended
    assert loop["watchdog_tick"] == loop["last_command_tick"] + 1
    t_w = next(e.t_s for e in o.events if e.kind == "watchdog")
    t_idle = next(e.t_s for e in o.events if e.kind == "failsafe_idle")
    assert t_idle - t_w == pytest.approx(cfg.failsafe_grace_s, abs=0.003)
    assert o.sim_s == pytest.approx(t_idle)


@pytest.mark.slow
@pytest.mark.realtime
def test_realtime_mode_flies_hover_and_measures_latency(free_port) -> None:  # type: ignore[no-untyped-def]
    overrides = ["duration_s=1.5"]
    cfg = plant_node.PlantNodeConfig(mode="realtime", watchdog_s=0.5)
    o, loop = _fly_remote("hover_smoke", overrides, free_port, cfg)
    assert o.exit_reasons == ["completed"]
    assert loop["latency_samples"] > 0 and loop["latency_p50_us"] > 0
    assert loop["latency_p50_us"] <= loop["latency_p99_us"] <= loop["latency_max_us"]
    # the library default keeps the test process's scheduling: the command callback's thread says why
    assert loop["scheduling"]["policy"] == "SCHED_OTHER"
    cb = loop["scheduling"]["command_callback"]
    assert cb["policy"] == "SCHED_OTHER" and cb["why_not"].startswith("follows the loop thread"), cb


def test_state_message_round_trip_gives_the_same_measurement_bits() -> None:
    s = load_scenario("hover_smoke", ["duration_s=0.1", "sensors.noise=true"])
    side = PacedSimPlantSide(s)
    pm = side.measure(0.0)
    back = plant_measurement(decode(encode(state_msg(0, 0.0, pm, None))))  # type: ignore[arg-type]
    for a, b in (
        (pm.measurement.position_ned_m, back.measurement.position_ned_m),
        (pm.measurement.euler_rad, back.measurement.euler_rad),
        (pm.measurement.body_rates_rad_s, back.measurement.body_rates_rad_s),
    ):
        assert a.tobytes() == b.tobytes()
    assert np.isnan(back.measurement.velocity_ned_m_s).all()


def test_disarmed_command_becomes_zero_thrust_and_torque() -> None:
    msg = TorqueCommandMsg(
        seq=0,
        t_sim_us=0,
        t_mono_ns=0,
        tick=1,
        state_seq=0,
        state_t_mono_ns=0,
        armed=False,
        thrust_n=20.0,
        torque_nm=(0.1, 0.2, 0.3),
    )
    c = command_from_msgs(msg, None, max_thrust_n=48.0)
    assert c.thrust_n[0] == 0.0 and (c.torque_nm == 0.0).all()
    assert np.isnan(c.euler_sp_rad).all()


def test_failsafe_levels_the_vehicle_with_hover_thrust_then_idles() -> None:
    from controller.failsafe import failsafe_command
    from controller.interface import Capability, Measurement, NominalModel
    from plant import params as pp

    q = pp.nominal()
    model = NominalModel(q.mass_kg, q.inertia_kg_m2, q.gravity_m_s2)
    meas = Measurement(
        np.zeros((1, 3)), np.full((1, 3), np.nan), np.array([[0.2, -0.1, 0.5]]), np.zeros((1, 3))
    )
    c = failsafe_command(meas, model, Capability.TORQUE_THRUST, yaw_hold=0.5, idle=False)
    assert c.torque_nm[0, 0] < 0 < c.torque_nm[0, 1] and abs(c.torque_nm[0, 2]) < 1e-12
    assert c.thrust_n[0] >= q.mass_kg * q.gravity_m_s2
    idle = failsafe_command(meas, model, Capability.TORQUE_THRUST, yaw_hold=0.5, idle=True)
    assert idle.thrust_n[0] == 0.0 and (idle.torque_nm == 0.0).all()


class _Sample:
    """What ``RemoteControllerSide._on_cmd`` reads of a Zenoh sample: its payload's bytes."""

    def __init__(self, data: bytes) -> None:
        self.payload = self
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


def test_the_recorders_log_gets_every_state_and_every_framed_answer_refused_or_not(free_port) -> None:  # type: ignore[no-untyped-def]
    from bus.codec import split_frames
    from nodes.transport import EventPublisher

    s = load_scenario("hover_smoke", ["duration_s=1"])
    topics = VehicleTopics("uav1")
    with zenoh.open(session_config(str(free_port()))) as session:
        control = NodeControl(session, topics, "plant")
        plant = PacedSimPlantSide(s)
        events = EventPublisher(session, topics, "plant")
        ctrl = plant_node.RemoteControllerSide(
            s, session, topics, plant, control, plant_node.PlantNodeConfig(), events
        )
        log = session.declare_subscriber(topics.log, zenoh.handlers.FifoChannel(64))
        try:
            msg, state = ctrl._publish_state(0, 0.0, plant.measure(0.0))

            def command(seq: int, state_seq: int, stamp: int) -> bytes:
                return encode(
                    TorqueCommandMsg(
                        seq=seq,
                        t_sim_us=0,
                        t_mono_ns=time.monotonic_ns(),
                        tick=state_seq,
                        state_seq=state_seq,
                        state_t_mono_ns=stamp,
                        armed=True,
                        thrust_n=17.0,
                        torque_nm=(0.0, 0.0, 0.0),
                    )
                )

            answer = command(0, 0, msg.t_mono_ns)
            forged = command(1, 0, msg.t_mono_ns + 1)  # framed, in range, a stamp never sent: refused
            for data in (answer, answer, forged, b"\x00garbage"):  # a duplicate; garbage is unframed
                ctrl._on_cmd(_Sample(data))  # type: ignore[arg-type]
            ctrl.flush_log()
            got = log.recv().payload.to_bytes()
            # a flood of forged answers while the loop waits: the callback sends bounded blocks
            flood = [command(2 + i, 0, msg.t_mono_ns + 2 + i) for i in range(100)]
            for data in flood:
                ctrl._on_cmd(_Sample(data))  # type: ignore[arg-type]
            ctrl.flush_log()
            blocks = []
            while sum(len(split_frames(b, 4096)) for b in blocks) < len(flood):
                blocks.append(log.recv().payload.to_bytes())
        finally:
            ctrl.close()
            control.close()
    assert ctrl.rejects.total == 2 + len(flood)  # the forged commands and the garbage, as the plant counts
    frames = split_frames(got, 16)
    assert frames[1:] == [answer, forged]  # in arrival order, each whole
    # the state as published, plus the truth: only the recorder's copy carries it, not the wire
    logged = decode(frames[0])
    assert isinstance(logged, StateMsg) and logged.truth is not None
    assert decode(state).truth is None  # type: ignore[attr-defined]
    assert encode(dataclasses.replace(logged, truth=None)) == state
    assert len(blocks) > 2 and max(map(len, blocks)) < 3000, [len(b) for b in blocks]
    assert [f for b in blocks for f in split_frames(b, 4096)] == flood  # in order, none lost

"""The recorder node: every sequence number on disk, gaps reported, readable after kill -9."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from bus import EventMsg, ObserverMsg, StateMsg, TorqueCommandMsg, TruthState, VehicleTopics, encode
from bus.errors import BusError
from dashboards.readback import open_recording
from nodes import recorder
from nodes.realtime import Background
from nodes.record_columns import read_table
from nodes.transport import request, session_config
from scenarios.model import load_scenario

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.sockets
TOPICS = VehicleTopics("uav1")


def _state(k: int) -> StateMsg:
    t = k * 0.002
    z3 = (0.0, 0.0, 0.0)
    return StateMsg(
        seq=k,
        t_sim_us=round(t * 1e6),
        t_mono_ns=time.monotonic_ns(),
        position_ned_m=(0.1 * t, 0.0, -2.0),
        velocity_ned_m_s=(float("nan"),) * 3,
        euler_rad=(0.0, 0.01, 0.0),
        body_rates_rad_s=z3,
        fresh_xy=True,  # type: ignore[arg-type]
        fresh_z=True,
        truth=TruthState(
            position_ned_m=(0.1 * t, 0.0, -2.0),
            velocity_ned_m_s=z3,
            euler_rad=z3,
            body_rates_rad_s=z3,
            rotor_speed_rad_s=(600.0,) * 4,
            rotor_saturated=False,
            wind_ned_m_s=z3,  # type: ignore[arg-type]
            disturbance_position_m_s2=z3,
            disturbance_attitude_rad_s2=z3,
        ),
    )


def _cmd(k: int) -> TorqueCommandMsg:
    return TorqueCommandMsg(
        seq=k,
        t_sim_us=round(k * 2000),
        t_mono_ns=time.monotonic_ns(),
        tick=k,
        state_seq=k,
        state_t_mono_ns=0,
        armed=True,
        thrust_n=17.6,
        torque_nm=(0.0, 0.01, 0.0),
    )


def _obs(k: int) -> ObserverMsg:
    n3 = (float("nan"),) * 3
    return ObserverMsg(
        seq=k,
        t_sim_us=round(k * 2000),
        t_mono_ns=time.monotonic_ns(),
        tick=k,
        sliding_attitude_rad_s=n3,  # type: ignore[arg-type]
        sliding_position_m_s=n3,
        disturbance_est_attitude_rad_s2=n3,
        disturbance_est_position_m_s2=n3,  # type: ignore[arg-type]
        velocity_est_ned_m_s=n3,
        euler_sp_rad=(0.0, 0.0, 0.0),
    )  # type: ignore[arg-type]


def _wait_ready(session: zenoh.Session, node: str = "recorder", timeout_s: float = 60.0) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        try:
            if request(session, TOPICS.ready(node), b"", 0.5)[0].ok is not None:
                return
        except BusError:
            pass
        time.sleep(0.05)
    raise AssertionError(f"{node} never ready")


def _publish(  # type: ignore[no-untyped-def]
    session: zenoh.Session,
    ks,
    period_s: float = 0.0,
    stop: threading.Event | None = None,
    block_ticks: int = 10,
) -> int:
    """Publish as the plant does: each tick's state and answer (the command, its observer record)
    gathered into blocks of ``block_ticks`` ticks on the log key, the last block partial."""
    pub = session.declare_publisher(TOPICS.log, congestion_control=zenoh.CongestionControl.BLOCK)
    n, frames = 0, []
    for k in ks:
        if stop is not None and stop.is_set():
            break
        frames += [encode(_state(k)), encode(_cmd(k)) + encode(_obs(k))]
        n += 1
        if n % block_ticks == 0:
            pub.put(b"".join(frames))
            frames = []
        if period_s:
            time.sleep(period_s)
    if frames:
        pub.put(b"".join(frames))
    return n


def _exit_event(session: zenoh.Session, t_s: float) -> None:
    session.put(
        TOPICS.event("plant"),
        encode(
            EventMsg(
                seq=0,
                t_sim_us=round(t_s * 1e6),
                t_mono_ns=1,
                kind="exit",
                message="end",
                exit_reason="completed",
            )
        ),
    )


def _record_in_thread(tmp_path: Path, port: int, rrd: bool = True) -> tuple[threading.Thread, dict]:  # type: ignore[type-arg]
    out: dict = {}  # type: ignore[type-arg]
    s = load_scenario("hover_smoke", ["duration_s=2"])

    def target() -> None:
        out["summary"] = recorder.main(session_config(str(port)), s, tmp_path, max_s=60.0, rrd=rrd)

    th = threading.Thread(target=target, daemon=True)
    th.start()
    return th, out


def test_recorder_files_hold_every_sequence_number_of_a_short_run(tmp_path: Path, free_port) -> None:  # type: ignore[no-untyped-def]
    port = free_port()
    th, out = _record_in_thread(tmp_path, port)
    with zenoh.open(session_config(f"{free_port()}:{port}")) as session:
        _wait_ready(session)
        n = _publish(session, range(600))
        _exit_event(session, 1.2)
        th.join(60)
    summary = out["summary"]
    for table in ("state", "torque_command", "observer"):
        seqs = read_table(tmp_path / table).column("seq").to_numpy()
        np.testing.assert_array_equal(np.sort(seqs), np.arange(n))
    assert summary["total_gaps"] == 0 and summary["rejected"] == 0
    assert (
        json.loads((tmp_path / "recorder_summary.json").read_text())["streams"]["state:state"]["count"] == n
    )
    from rerun.chunk import RrdReader

    paths = {c.entity_path for c in RrdReader(tmp_path / "run.rrd").stream().to_chunks()}
    assert any("world/vehicle" in p for p in paths)


def test_recorder_reports_gaps_and_counts_garbage(tmp_path: Path, free_port) -> None:  # type: ignore[no-untyped-def]
    port = free_port()
    th, out = _record_in_thread(tmp_path, port, rrd=False)
    with zenoh.open(session_config(f"{free_port()}:{port}")) as session:
        _wait_ready(session)
        _publish(session, [k for k in range(100) if k not in (10, 11, 50)])
        session.put(TOPICS.log, b"\x00garbage")
        # the per-tick keys are the controller's: the recorder takes the plant's blocks, not these
        session.put(TOPICS.state, encode(_state(200)))
        session.put(TOPICS.state, b"\x00garbage")
        _exit_event(session, 0.2)
        th.join(60)
    st = out["summary"]["streams"]["state:state"]
    assert st["gaps"] == 2 and st["gap_ranges"] == [[10, 11], [50, 50]] and st["missing"] == 3
    assert st["count"] == 97 and out["summary"]["rejected"] == 1


def test_an_operators_confirmation_is_not_taken_for_a_malformed_message(tmp_path: Path, free_port) -> None:  # type: ignore[no-untyped-def]
    # the plant records each confirmation as its own event; the relayed ASCII step kind is no
    # telemetry (a real-link rig run counted it as 1 rejected message before)
    port = free_port()
    th, out = _record_in_thread(tmp_path, port, rrd=False)
    with zenoh.open(session_config(f"{free_port()}:{port}")) as session:
        _wait_ready(session)
        _publish(session, range(50))
        session.put(TOPICS.operator_confirm, b"load_attached")
        _publish(session, range(50, 100))
        _exit_event(session, 0.2)
        th.join(60)
    summary = out["summary"]
    assert summary["rejected"] == 0 and summary["total_gaps"] == 0, summary
    assert summary["streams"]["state:state"]["count"] == 100


@pytest.mark.slow
def test_recorder_killed_with_sigkill_leaves_a_readable_prefix(tmp_path: Path, free_port) -> None:  # type: ignore[no-untyped-def]
    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "nodes.recorder",
            "--scenario",
            "hover_smoke",
            "--zenoh",
            str(port),
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        with zenoh.open(session_config(f"{free_port()}:{port}")) as session:
            _wait_ready(session)
            stop = threading.Event()
            pub = threading.Thread(target=_publish, args=(session, range(100000), 0.002, stop), daemon=True)
            pub.start()
            t_end = time.monotonic() + 30
            while (
                not len(list((tmp_path / "state").glob("part-*.parquet"))) >= 2 and time.monotonic() < t_end
            ):
                time.sleep(0.05)
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
            stop.set()
            pub.join(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    seqs = np.sort(read_table(tmp_path / "state").column("seq").to_numpy())
    assert seqs.size > 0
    np.testing.assert_array_equal(seqs, np.arange(seqs.size))  # a contiguous prefix from 0
    with open_recording(tmp_path / "run.rrd") as (stream, extent):
        chunks = [] if stream is None else list(stream.to_chunks())
    assert chunks  # the .rrd written before the kill reads back without a footer
    assert not extent.finished


def test_a_row_splits_vectors_and_always_has_the_truth_columns() -> None:
    import dataclasses
    import math

    from test_bus_codec import state, torque, truth

    from nodes.record_columns import row_of

    plain, with_truth = state(), dataclasses.replace(state(), truth=truth())
    a, b = row_of(plain), row_of(with_truth)
    assert a.keys() == b.keys()  # one schema, truth or not
    assert a["has_truth"] is False and b["has_truth"] is True
    # the run table's names (metrics/run_table.py): the state is what the controller was given
    assert (
        a["meas_position_ned_m_x"],
        a["meas_position_ned_m_y"],
        a["meas_position_ned_m_z"],
    ) == plain.position_ned_m
    assert (a["meas_euler_rad_phi"], a["meas_body_rates_rad_s_r"]) == (
        plain.euler_rad[0],
        plain.body_rates_rad_s[2],
    )
    assert b["truth_euler_rad_psi"] == with_truth.truth.euler_rad[2]  # type: ignore[union-attr]
    assert a["t_s"] == plain.t_sim_us / 1e6
    assert math.isnan(a["truth_rotor_speed_rad_s_4"])
    assert b["truth_rotor_speed_rad_s_4"] == with_truth.truth.rotor_speed_rad_s[3]  # type: ignore[union-attr]
    c = torque()
    r = row_of(c)
    assert r["state_t_mono_ns"] == c.state_t_mono_ns and r["torque_nm_z"] == c.torque_nm[2]
    assert r["armed"] is True and "torque_nm" not in r


def test_a_block_of_records_gives_the_columns_and_the_schema_of_its_rows(tmp_path: Path) -> None:
    from test_bus_codec import one_of_each

    from bus.batch import batch_decoder
    from bus.codec import decode
    from nodes.record_columns import PartTable, columns_of, row_of

    for msg in one_of_each():
        data = encode(msg)
        dec = batch_decoder(data)
        if dec is None:
            continue
        rec, ok = dec.decode([data, data])
        assert ok.all()
        cols, row = columns_of(dec, rec), row_of(decode(data))
        assert list(cols) == list(row), type(msg).__name__  # the same columns, in the same order
        for name, v in row.items():
            got = cols[name][1].item()
            assert got == v or (v != v and got != got), (type(msg).__name__, name, got, v)
            assert type(got) is type(v), (name, type(got), type(v))
        # one table written from rows and one from a block: the same Parquet schema and values
        where = tmp_path / dec.prefix.hex()
        by_rows, by_block = PartTable(where / "rows"), PartTable(where / "block")
        for r in (dict(row, key="state", recv_mono_ns=7),) * 2:
            by_rows.add(r)
        by_block.add_columns(
            dict(cols, key=np.array(["state"] * 2, dtype=object), recv_mono_ns=np.array([7, 7], np.uint64))
        )
        by_rows.flush()
        by_block.flush()
        a, b = read_table(by_rows.dir), read_table(by_block.dir)
        assert a.schema == b.schema and a.to_pylist() == b.to_pylist() or _nan_equal(a, b)


def _nan_equal(a: object, b: object) -> bool:
    import pyarrow as pa

    assert isinstance(a, pa.Table) and isinstance(b, pa.Table)
    return a.schema == b.schema and all(
        np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=x.type == pa.float64())
        for x, y in zip(a.columns, b.columns, strict=True)
    )


def test_the_tick_joiner_joins_by_tick_drops_what_is_late_and_ticks_whose_state_was_lost() -> None:
    import dataclasses

    from test_bus_codec import state, torque, truth

    from bus.batch import batch_decoder
    from nodes.record_columns import TickJoiner

    def block(msgs: list[object]) -> tuple[object, np.ndarray]:
        data = [encode(m) for m in msgs]  # type: ignore[arg-type]
        dec = batch_decoder(data[0])
        assert dec is not None
        rec, ok = dec.decode(data)
        assert ok.all()
        return dec, rec

    j = TickJoiner(lag=2)
    states = [dataclasses.replace(state(truth=truth()), seq=k, t_sim_us=k * 2000) for k in range(6) if k != 3]
    cmds = [dataclasses.replace(torque(), state_seq=k, thrust_n=float(k)) for k in range(6)]
    j.add_block(*block(cmds[:2]))  # type: ignore[arg-type]
    j.add_block(*block(states))  # type: ignore[arg-type]
    j.add_block(*block([dataclasses.replace(cmds[1], thrust_n=11.0)]))  # type: ignore[arg-type]  # a re-send wins
    out = j.take()  # max tick 5, lag 2: ticks <= 3 are complete; tick 3 has no state
    assert out is not None
    assert out["t_s"].tolist() == [0.0, 0.002, 0.004]
    assert out["thrust_n"].tolist()[:2] == [0.0, 11.0] and np.isnan(out["thrust_n"][2])
    assert out["euler_rad"].shape == (3, 3) and out["rotor_saturated"].dtype == np.bool_
    j.add_block(*block(cmds[2:]))  # type: ignore[arg-type]  # tick 2's command came too late: dropped
    rest = j.take(final=True)
    assert rest is not None and rest["t_s"].tolist() == [0.008, 0.010]
    assert rest["thrust_n"].tolist() == [4.0, 5.0]


def _background_recording(tmp_path: Path, port: int) -> tuple[threading.Thread, dict, Background]:  # type: ignore[type-arg]
    """A recorder whose process is (as far as it knows) SCHED_IDLE: what makes it catch up."""
    bg = Background(10)
    bg.policy = "SCHED_IDLE"  # as after enter(); catch_up then finds no SCHED_IDLE thread to move
    out: dict = {}  # type: ignore[type-arg]
    s = load_scenario("hover_smoke", ["duration_s=2"])

    def target() -> None:
        conf = session_config(str(port))
        out["summary"] = recorder.main(conf, s, tmp_path, max_s=60.0, rrd=False, background=bg)

    th = threading.Thread(target=target, daemon=True)
    th.start()
    return th, out, bg


def test_a_background_recorder_leaves_sched_idle_once_the_run_has_ended(tmp_path: Path, free_port) -> None:  # type: ignore[no-untyped-def]
    port = free_port()
    th, out, bg = _background_recording(tmp_path, port)
    with zenoh.open(session_config(f"{free_port()}:{port}")) as session:
        _wait_ready(session)
        _publish(session, range(20))
        assert bg.policy == "SCHED_IDLE"  # 20 ticks: no backlog, the run goes on
        _exit_event(session, 0.04)
        th.join(60)
    assert out["summary"]["scheduling"]["caught_up"] == "the run ended"
    assert out["summary"]["total_gaps"] == 0


def test_a_background_recorder_that_falls_a_batch_behind_catches_up_and_loses_nothing(  # type: ignore[no-untyped-def]
    tmp_path: Path, free_port, monkeypatch
) -> None:
    monkeypatch.setattr(recorder, "_DRAIN_BATCH", 8)  # 8 samples waiting at one drain = behind
    port = free_port()
    th, out, bg = _background_recording(tmp_path, port)
    with zenoh.open(session_config(f"{free_port()}:{port}")) as session:
        _wait_ready(session)
        n = _publish(session, range(600), block_ticks=2)  # 300 blocks at once: far more than 8
        _exit_event(session, 1.2)
        th.join(60)
    assert out["summary"]["scheduling"]["caught_up"] == "8 samples were waiting"
    assert out["summary"]["total_gaps"] == 0
    for table in ("state", "torque_command", "observer"):
        seqs = read_table(tmp_path / table).column("seq").to_numpy()
        np.testing.assert_array_equal(np.sort(seqs), np.arange(n))

"""The telemetry recorder node: every topic of one vehicle -> Parquet parts + Rerun ``.rrd``.

It subscribes to ``bench/<vehicle>/**`` and, from its own loop thread (the Zenoh callback only
queues the raw bytes):

- decodes each payload (rejects counted by reason, logged once per burst);
- appends one row per message to a per-message-type table and writes the pending rows as a new
  Parquet file ``<out>/<table>/part-NNNNNN.parquet`` every ``flush_s`` (atomically: written to a
  dot-file, then renamed). ``pyarrow.parquet.read_table(<out>/<table>)`` reads the whole table; a
  ``kill -9`` loses only the rows since the last part (<= ``flush_s``), everything before stays
  readable (:func:`read_table`);
- joins state, command, observer and reference of each tick into one dashboard row and streams
  the rows in blocks to :class:`dashboards.record.RrdStream` (``<out>/run.rrd``, flushed at least
  every second; with ``--view web`` also to a live web viewer on 127.0.0.1);
- detects gaps in the sequence numbers of each stream (key + message type; each node publishes
  its events on its own key, ``bench/<vehicle>/event/<node>``) and writes a summary
  (``<out>/recorder_summary.json``) with counts, first gap ranges and rejects when it stops.

It stops on a STOP/KILL control request, or by itself shortly after the run's ``exit`` event.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import logging
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import zenoh

from bus import (
    EventMsg,
    HealthMsg,
    LatencyWindow,
    Message,
    NodeState,
    ObserverMsg,
    RateCommandMsg,
    ReferenceMsg,
    RejectCounter,
    StateMsg,
    TorqueCommandMsg,
    TruthState,
    VehicleTopics,
    decode,
)
from bus.errors import RejectError
from dashboards.live import start_live_view
from dashboards.record import HealthSeries, RrdStream
from metrics.runlog import Event
from nodes.transport import (
    Counters,
    Heartbeat,
    NodeControl,
    add_common_args,
    node_scenario,
    node_session,
    ready_message,
    run_node,
    setup_logging,
    undeclare,
    write_json,
)
from scenarios.model import Scenario
from scenarios.references import sample as sample_reference
from specs.argtypes import positive_seconds

_LOG = logging.getLogger("nodes.recorder")

#: Table name of each message type.
TABLES: dict[type[Any], str] = {
    StateMsg: "state",
    TorqueCommandMsg: "torque_command",
    RateCommandMsg: "rate_command",
    ReferenceMsg: "reference",
    ObserverMsg: "observer",
    EventMsg: "event",
    HealthMsg: "health",
}
_TRUTH_TEMPLATE = TruthState(
    position_ned_m=(math.nan,) * 3,
    velocity_ned_m_s=(math.nan,) * 3,
    euler_rad=(math.nan,) * 3,
    body_rates_rad_s=(math.nan,) * 3,
    rotor_speed_rad_s=(math.nan,) * 4,
    rotor_saturated=False,
    wind_ned_m_s=(math.nan,) * 3,
    disturbance_position_m_s2=(math.nan,) * 3,
    disturbance_attitude_rad_s2=(math.nan,) * 3,
)
_SUFFIX = {3: ("x", "y", "z"), 4: ("1", "2", "3", "4")}


_FIELD_NAMES: dict[type[Any], tuple[str, ...]] = {}


#: Samples the channel holds for the loop thread (a few seconds at 1 kHz; then back-pressure).
_FIFO_SIZE = 65536

_ROW_BUILDERS: dict[type[Any], Callable[[Any], dict[str, Any]]] = {}


def row_of(msg: Any) -> dict[str, Any]:
    """The Parquet row of a message: vectors split per component (``position_ned_m_x`` ...,
    ``rotor_speed_rad_s_1`` ...), the truth block as ``truth_*`` columns plus ``has_truth``
    (NaN columns when absent), enums as ints. One generated function per message class (a
    single dict display: about 10x cheaper than walking the fields at every message, which was
    the recorder's largest cost)."""
    build = _ROW_BUILDERS.get(type(msg))
    if build is None:
        build = _ROW_BUILDERS[type(msg)] = _compile_row_builder(msg)
    return build(msg)


def _compile_row_builder(sample: Any) -> Callable[[Any], dict[str, Any]]:
    items: list[str] = []

    def walk(obj: Any, expr: str, prefix: str) -> None:
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            name, e = prefix + f.name, f"{expr}.{f.name}"
            if f.name == "truth":
                items.append(f"'has_truth': {e} is not None")
                walk(_TRUTH_TEMPLATE, "t", "truth_")
            elif isinstance(v, tuple):
                suffixes = _SUFFIX.get(len(v), tuple(str(i) for i in range(len(v))))
                items.extend(f"'{name}_{sfx}': float({e}[{i}])" for i, sfx in enumerate(suffixes))
            elif isinstance(v, enum.IntEnum):
                items.append(f"'{name}': int({e})")
            else:
                items.append(f"'{name}': {e}")

    walk(sample, "m", "")
    truth = (
        "t = m.truth if m.truth is not None else _TRUTH_TEMPLATE\n    " if hasattr(sample, "truth") else ""
    )
    src = f"def build(m):\n    {truth}return {{{', '.join(items)}}}\n"
    scope: dict[str, Any] = {"_TRUTH_TEMPLATE": _TRUTH_TEMPLATE}
    exec(compile(src, f"<recorder row of {type(sample).__name__}>", "exec"), scope)  # noqa: S102
    built: Callable[[Any], dict[str, Any]] = scope["build"]
    return built


def _arrow_type(v: Any) -> pa.DataType:
    if isinstance(v, bool):
        return pa.bool_()
    if isinstance(v, int):
        return pa.uint64() if v >= 0 else pa.int64()
    if isinstance(v, float):
        return pa.float64()
    return pa.string()


class PartTable:
    """Rows of one message type, written as one Parquet part per flush."""

    def __init__(self, directory: Path) -> None:
        self.dir = directory
        self.rows: list[dict[str, Any]] = []
        self.schema: pa.Schema | None = None
        self.parts = 0
        self.rows_written = 0

    def add(self, row: dict[str, Any]) -> None:
        self.rows.append(row)

    def flush(self) -> None:
        if not self.rows:
            return
        if self.schema is None:
            first = self.rows[0]
            fields = []
            for k, v in first.items():
                t = _arrow_type(v)
                if k in (
                    "seq",
                    "t_mono_ns",
                    "tick",
                    "state_seq",
                    "ticks",
                    "missed_deadlines",
                    "dropped",
                    "rejected",
                    "recv_mono_ns",
                ):
                    t = pa.uint64()
                elif k == "t_sim_us":
                    t = pa.int64()
                fields.append(pa.field(k, t))
            self.schema = pa.schema(fields)
        table = pa.Table.from_pylist(self.rows, schema=self.schema)
        self.dir.mkdir(parents=True, exist_ok=True)
        name = f"part-{self.parts:06d}.parquet"
        tmp = self.dir / f".{name}.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.dir / name)
        self.parts += 1
        self.rows_written += len(self.rows)
        self.rows = []


def read_table(directory: Path | str) -> pa.Table:
    """Read every complete part of a recorder table (after a clean stop or a ``kill -9``)."""
    files = sorted(Path(directory).glob("part-*.parquet"))
    if not files:
        raise FileNotFoundError(f"no Parquet parts in {directory}")
    return pa.concat_tables([pq.read_table(f) for f in files])


@dataclasses.dataclass
class StreamSeq:
    """Sequence-number bookkeeping of one stream (gap detection)."""

    count: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    next_seq: int | None = None
    duplicates: int = 0
    gaps: list[tuple[int, int]] = dataclasses.field(default_factory=list)
    missing: int = 0

    def see(self, seq: int) -> None:
        self.count += 1
        if self.next_seq is None:
            self.first_seq = seq
        elif seq > self.next_seq:
            self.gaps.append((self.next_seq, seq - 1))
            self.missing += seq - self.next_seq
        elif seq < self.next_seq:
            self.duplicates += 1
            return
        self.last_seq = seq
        self.next_seq = seq + 1

    def as_dict(self) -> dict[str, Any]:
        return {
            "count": self.count,
            "first_seq": self.first_seq,
            "last_seq": self.last_seq,
            "gaps": len(self.gaps),
            "missing": self.missing,
            "gap_ranges": [list(g) for g in self.gaps[:10]],
            "duplicates_or_reordered": self.duplicates,
        }


_ROW3 = (
    "position_ned_m velocity_ned_m_s euler_rad body_rates_rad_s meas_position_ned_m meas_euler_rad "
    "meas_body_rates_rad_s ref_position_ned_m ref_euler_rad euler_sp_rad torque_nm rates_sp_rad_s "
    "sliding_attitude "
    "sliding_position disturbance_est_attitude disturbance_est_position velocity_est_ned_m_s wind_ned_m_s "
    "disturbance_true_position disturbance_true_attitude"
).split()


class TickJoiner:
    """Join the messages of each tick into dashboard rows (``RrdStream.append_block`` fields)."""

    def __init__(self, lag: int = 50) -> None:
        self.lag = lag
        self.pending: dict[int, dict[str, Any]] = {}
        self.max_k = -1
        self.emitted_k = -1

    def _row(self, k: int) -> dict[str, Any] | None:
        if k <= self.emitted_k:
            return None
        return self.pending.setdefault(k, {})

    def add(self, msg: Message, wall_s: float | None) -> None:
        if isinstance(msg, StateMsg):
            r = self._row(msg.seq)
            if r is None:
                return
            r["t_s"] = msg.t_sim_us / 1e6
            if wall_s is not None:
                r["wall_time_s"] = wall_s
            r["meas_position_ned_m"] = msg.position_ned_m
            r["meas_euler_rad"] = msg.euler_rad
            r["meas_body_rates_rad_s"] = msg.body_rates_rad_s
            tr = msg.truth
            if tr is not None:
                r["position_ned_m"] = tr.position_ned_m
                r["velocity_ned_m_s"] = tr.velocity_ned_m_s
                r["euler_rad"] = tr.euler_rad
                r["body_rates_rad_s"] = tr.body_rates_rad_s
                r["rotor_speed_rad_s"] = tr.rotor_speed_rad_s
                r["rotor_saturated"] = tr.rotor_saturated
                r["wind_ned_m_s"] = tr.wind_ned_m_s
                r["disturbance_true_position"] = tr.disturbance_position_m_s2
                r["disturbance_true_attitude"] = tr.disturbance_attitude_rad_s2
            else:
                r["euler_rad"] = msg.euler_rad
                r["body_rates_rad_s"] = msg.body_rates_rad_s
                r["position_ned_m"] = msg.position_ned_m
            self.max_k = max(self.max_k, msg.seq)
        elif isinstance(msg, TorqueCommandMsg):
            r = self._row(msg.state_seq)
            if r is not None:
                r["thrust_n"] = msg.thrust_n
                r["torque_nm"] = msg.torque_nm
        elif isinstance(msg, RateCommandMsg):
            r = self._row(msg.state_seq)
            if r is not None:
                r["rates_sp_rad_s"] = msg.rates_sp_rad_s
        elif isinstance(msg, ObserverMsg):
            r = self._row(msg.tick)
            if r is not None:
                r["euler_sp_rad"] = msg.euler_sp_rad
                r["sliding_attitude"] = msg.sliding_attitude_rad_s
                r["sliding_position"] = msg.sliding_position_m_s
                r["disturbance_est_attitude"] = msg.disturbance_est_attitude_rad_s2
                r["disturbance_est_position"] = msg.disturbance_est_position_m_s2
                r["velocity_est_ned_m_s"] = msg.velocity_est_ned_m_s
        elif isinstance(msg, ReferenceMsg):
            r = self._row(msg.tick)
            if r is not None:
                r["ref_position_ned_m"] = msg.position_ned_m
                r["ref_euler_rad"] = msg.euler_rad

    def take(self, final: bool = False) -> dict[str, np.ndarray] | None:
        """Rows old enough to be complete (all on ``final``) as a block, in tick order."""
        limit = self.max_k if final else self.max_k - self.lag
        ks = sorted(k for k in self.pending if k <= limit)
        rows = [self.pending.pop(k) for k in ks]
        rows = [r for r in rows if "t_s" in r]  # a tick whose state was lost has no time stamp
        if ks:
            self.emitted_k = max(self.emitted_k, ks[-1])
        if not rows:
            return None
        block: dict[str, np.ndarray] = {"t_s": np.array([r["t_s"] for r in rows])}
        if any("wall_time_s" in r for r in rows):
            block["wall_time_s"] = np.array([r.get("wall_time_s", math.nan) for r in rows])
        for name in _ROW3:
            if any(name in r for r in rows):
                block[name] = np.array([r.get(name, (math.nan,) * 3) for r in rows], dtype=np.float64)
        if any("thrust_n" in r for r in rows):
            block["thrust_n"] = np.array([r.get("thrust_n", math.nan) for r in rows])
        if any("rotor_speed_rad_s" in r for r in rows):
            block["rotor_speed_rad_s"] = np.array([r.get("rotor_speed_rad_s", (math.nan,) * 4) for r in rows])
            block["rotor_saturated"] = np.array([bool(r.get("rotor_saturated", False)) for r in rows])
        return block


class Recorder:
    """See the module docstring. ``run()`` blocks until stopped; ``summary()`` after it."""

    def __init__(
        self,
        session: zenoh.Session,
        topics: VehicleTopics,
        scenario: Scenario,
        out: Path,
        *,
        node: str = "recorder",
        controller: str | None = None,
        view: str | None = None,
        flush_s: float = 1.0,
        wall_time: bool = False,
        rrd: bool = True,
        plant: str = "plant",
    ) -> None:
        self.out = Path(out)
        self._plant_events = f"event/{plant}"  # only the plant's exit event ends the recording
        self.out.mkdir(parents=True, exist_ok=True)
        self.topics = topics
        self.flush_s = flush_s
        self.wall_time = wall_time
        self.rejects = RejectCounter(node)
        self.counters = Counters()
        self.tables: dict[str, PartTable] = {}
        self.streams: dict[str, StreamSeq] = {}
        self.events_seen = 0
        self.exit_seen_mono: float | None = None
        self.exit_reason: str | None = None
        self.joiner = TickJoiner()
        self.view_url: str | None = None
        self._viewer: Any = None
        self._health_missed: dict[str, int] = {}
        self.stream: Any = None
        prefix = f"bench/{topics.vehicle}/"
        self._prefix = prefix
        if rrd:
            self.stream = self._open_rrd(scenario, controller or scenario.controller, view)
        self.control = NodeControl(
            session, topics, node, start_needs_arm=False, ready_message=lambda: ready_message(scenario)
        )
        # no Python callback per sample: the loop thread drains a FIFO channel in batches. Full,
        # it makes Zenoh wait (back-pressure) rather than drop: a slow recorder lags, never loses
        self._sub = session.declare_subscriber(f"{prefix}**", zenoh.handlers.FifoChannel(_FIFO_SIZE))
        self.heartbeat = Heartbeat(
            session, topics, node, self.control, self.counters, LatencyWindow(10), self.rejects, lambda: 0.0
        )

    def _open_rrd(self, scenario: Scenario, controller: str, view: str | None) -> Any:

        t = np.arange(
            0.0,
            scenario.duration_s + 1e-9,
            max(scenario.duration_s / 2000.0, 1.0 / scenario.rates.controller_hz),
        )
        ref_path = sample_reference(scenario.reference, t).position_ned_m
        kw: dict[str, Any] = dict(
            target=scenario.target,
            scenario=scenario.name,
            controller=controller,
            seed=scenario.seed,
            reference_path_ned_m=None if scenario.attitude_only else ref_path,
        )
        path = self.out / "run.rrd"
        if view in ("web", "native"):
            live = start_live_view(path, **kw)
            self.view_url, self._viewer = live.url, live.viewer
            print(f"[recorder] live view: {live.url}", flush=True)
            if view == "native":
                _LOG.warning("native live viewer: open %s or run `rerun %s`", live.url, live.url)
            return live.stream

        return RrdStream(path, **kw)

    def _handle(self, key: str, data: bytes, recv_ns: int) -> None:
        try:
            msg = decode(data)
        except RejectError as exc:
            self.rejects.reject(exc, detail=key)
            return
        table = TABLES.get(type(msg))
        if table is None:
            self.rejects.reject("wrong_message", detail=f"{key}: {type(msg).__name__}")
            return
        sub = key[len(self._prefix) :] if key.startswith(self._prefix) else key
        self.counters.ticks += 1
        stream_key = f"{sub}:{table}"
        seqs = self.streams.get(stream_key)
        if seqs is None:
            seqs = self.streams[stream_key] = StreamSeq()
        seqs.see(msg.seq)
        row = row_of(msg)
        row["key"] = sub
        row["recv_mono_ns"] = recv_ns
        part = self.tables.get(table)
        if part is None:
            part = self.tables[table] = PartTable(self.out / table)
        part.add(row)
        wall = None
        if self.wall_time:
            wall = time.time() - (time.monotonic_ns() - msg.t_mono_ns) / 1e9
        if isinstance(msg, EventMsg):
            self.events_seen += 1
            if msg.kind == "exit" and sub == self._plant_events:
                self.exit_seen_mono = time.monotonic()
                self.exit_reason = msg.exit_reason
        if self.stream is None:
            return
        if isinstance(msg, EventMsg):
            if msg.kind != "exit":
                self.stream.append_events([Event(msg.t_sim_us / 1e6, msg.kind, msg.message)])
        elif isinstance(msg, HealthMsg):
            prev = self._health_missed.get(msg.node, 0)
            self._health_missed[msg.node] = msg.missed_deadlines
            if msg.node == "plant":
                self.stream.append_health(
                    HealthSeries(
                        np.array([msg.t_sim_us / 1e6]),
                        np.array([msg.latency_p50_us]),
                        np.array([msg.missed_deadlines > prev]),
                    )
                )
        else:
            self.joiner.add(msg, wall)

    def _drain(self) -> int:
        """Handle every sample waiting in the channel; return how many were not heartbeats."""
        n = 0
        health = self._prefix + "health/"
        try_recv = self._sub.try_recv
        while (sample := try_recv()) is not None:
            key = str(sample.key_expr)
            self._handle(key, sample.payload.to_bytes(), time.monotonic_ns())
            n += not key.startswith(health)
        return n

    def _flush(self, final: bool = False) -> None:
        if self.stream is not None:
            block = self.joiner.take(final)
            if block is not None:
                self.stream.append_block(block)
        for t in self.tables.values():
            t.flush()

    def run(self, max_s: float | None = None, quiet_after_exit_s: float = 0.5) -> None:
        """Record until STOP/KILL, or ``quiet_after_exit_s`` of silence after the exit event."""
        self.control.set_state(NodeState.READY)
        t0 = time.monotonic()
        last_flush = t0
        last_msg = t0
        stopping_since: float | None = None
        while True:
            if self._drain():
                last_msg = time.monotonic()
            now = time.monotonic()
            if now - last_flush >= self.flush_s:
                self._flush()
                last_flush = now
            st = self.control.state
            if st in (NodeState.STOPPED, NodeState.FAULT) and stopping_since is None:
                stopping_since = now
            if stopping_since is not None and (now - last_msg > 0.3 or now - stopping_since > 3.0):
                break
            if (
                self.exit_seen_mono is not None
                and now - max(last_msg, self.exit_seen_mono) > quiet_after_exit_s
            ):
                # last_msg counts data only (heartbeats, our own included, never stop arriving)
                break
            if max_s is not None and now - t0 > max_s:
                break
            time.sleep(0.02)
        self._drain()
        self._flush(final=True)

    def summary(self) -> dict[str, Any]:
        streams = {k: v.as_dict() for k, v in sorted(self.streams.items())}
        return {
            "streams": streams,
            "total_gaps": sum(v["gaps"] for v in streams.values()),
            "total_missing": sum(v["missing"] for v in streams.values()),
            "events": self.events_seen,
            "rejected": self.rejects.total,
            "rejected_by_reason": dict(self.rejects.counts),
            "tables": {k: str(t.dir) for k, t in sorted(self.tables.items())},
            "rows": {k: t.rows_written for k, t in sorted(self.tables.items())},
            "rrd": str(self.out / "run.rrd") if self.stream is not None else None,
            "view_url": self.view_url,
        }

    def close(self, exit_reason: str | None = None) -> dict[str, Any]:
        try:
            undeclare(self._sub)
        except Exception:
            pass
        if self.stream is not None:
            self.stream.close(exit_reason=exit_reason)
        if self._viewer is not None:
            self._viewer.stop()
        self.heartbeat.close()
        self.control.close()
        s = self.summary()
        write_json(self.out / "recorder_summary.json", s)
        return s


def main(
    conf: zenoh.Config,
    scenario: Scenario,
    out: Path,
    *,
    vehicle: str = "uav1",
    node: str = "recorder",
    controller: str | None = None,
    view: str | None = None,
    wall_time: bool = False,
    max_s: float | None = None,
    rrd: bool = True,
) -> dict[str, Any]:
    """Record one run into ``out``; return the summary (also in ``recorder_summary.json``)."""
    with zenoh.open(conf) as session:
        rec = Recorder(
            session,
            VehicleTopics(vehicle),
            scenario,
            out,
            node=node,
            controller=controller,
            view=view,
            wall_time=wall_time,
            rrd=rrd,
        )
        try:
            rec.run(max_s=max_s)
        finally:
            summary = rec.close(rec.exit_reason)
    return summary


#: Niceness added to the recorder process (engineering choice: 10 of the 19 available, so that
#: the real-time plant and controller get the CPU first under contention).
RECORDER_NICE = 10


def lower_priority(increment: int) -> int:
    """Add ``increment`` (>= 0) to this process's niceness; return the new niceness.

    Raising niceness needs no privilege; failures (an exotic platform) are logged and ignored.
    """
    try:
        return os.nice(increment)
    except OSError as exc:
        _LOG.warning("could not lower the recorder's priority: %s", exc)
        return 0


def build_arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m nodes.recorder", description="record every topic of a vehicle"
    )
    add_common_args(p, default_node="recorder")
    p.add_argument("--controller", help="controller name (recording metadata)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--view", nargs="?", const="web", choices=("web", "native"), help="stream to a live viewer"
    )
    p.add_argument("--max-s", type=positive_seconds, help="[s] stop after this long in any case")
    p.add_argument("--no-rrd", action="store_true", help="Parquet only")
    return p


def cli(argv: list[str] | None = None) -> int:
    """Process entry point; a session that cannot open is one line and exit 1 (``run_node``)."""
    return run_node("bench node recorder", lambda: _cli(argv))


def _cli(argv: list[str] | None) -> int:
    """Process entry point (``python -m nodes.recorder``).

    The process lowers its own scheduling priority by :data:`RECORDER_NICE` first: on a
    machine with fewer cores than bench processes, the plant and controller loops must win the
    CPU; the recorder only has to keep up on average (Zenoh queues samples in its FIFO channel
    and the loop drains them in batches; a full channel makes the senders wait, so a late
    recorder loses nothing).
    """
    args = build_arg_parser().parse_args(argv)
    setup_logging(args.log_level)
    lower_priority(RECORDER_NICE)
    scenario = node_scenario(args, "bench node recorder")
    s = main(
        node_session(args),
        scenario,
        Path(args.out),
        vehicle=args.vehicle,
        node=args.node,
        controller=args.controller,
        view=args.view,
        wall_time=args.mode == "realtime",
        max_s=args.max_s,
        rrd=not args.no_rrd,
    )
    print(
        f"[recorder] {sum(s['rows'].values())} messages, {s['total_gaps']} gaps, {s['rejected']} rejected",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(cli())

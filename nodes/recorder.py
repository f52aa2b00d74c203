"""The telemetry recorder node: every topic of one vehicle -> Parquet parts + Rerun ``.rrd``.

It subscribes to the plant's blocks of ticks (``bench/<vehicle>/log``: every state the plant
published and every answer it received that cuts into whole frames, admitted or refused, back to
back, a block every 1200 bytes or 20 ms of ticks) and to the node keys
(``bench/<vehicle>/*/*/**``: events, heartbeats, outcomes; not the operator's confirmations of
scripted steps, which the plant records as its own events). It does not subscribe to the per-tick
``state`` and ``cmd`` keys: their two deliveries a tick were 15 of its 16 % of a core at 1 kHz
(docs/nodes.md). Only an answer that does not even cut into frames is counted by the plant alone;
every other frame is judged here by its own decode, as before. From its own loop thread (no
Python callback per sample):

- decodes each payload (rejects counted by reason, logged once per burst);
- appends one row per message to a per-message-type table and writes the pending rows as a new
  Parquet file ``<out>/<table>/part-NNNNNN.parquet`` every ``flush_s`` (atomically: written to a
  dot-file, then renamed). ``pyarrow.parquet.read_table(<out>/<table>)`` reads the whole table; a
  ``kill -9`` loses only the rows since the last part (<= ``flush_s``), everything before stays
  readable (:func:`nodes.record_columns.read_table`);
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
import logging
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from bus import (
    EventMsg,
    HealthMsg,
    LatencyWindow,
    NodeState,
    ObserverMsg,
    OutcomeMsg,
    RateCommandMsg,
    ReferenceMsg,
    RejectCounter,
    StateMsg,
    TorqueCommandMsg,
    VehicleTopics,
    decode,
)
from bus.batch import BatchDecoder, batch_decoder
from bus.codec import split_frames
from bus.errors import RejectError
from bus.validate import LOG_MAX_FRAMES
from dashboards.live import start_live_view
from dashboards.record import HealthSeries, RrdStream
from dashboards.view import optimize_rrd
from metrics.run_table import run_columns, run_schema
from metrics.runlog import Event
from nodes.realtime import Background
from nodes.record_columns import PartTable, TickJoiner, columns_of, row_of
from nodes.transport import (
    Counters,
    Heartbeat,
    NodeControl,
    add_common_args,
    interrupt_on_signals,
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
    OutcomeMsg: "outcome",
}
#: Samples the channel holds for the loop thread (a few seconds at 1 kHz; then back-pressure).
_FIFO_SIZE = 65536
#: Samples taken from the channel per decoding pass (a bound on the pass, not on the rate).
_DRAIN_BATCH = 4096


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
        background: Background | None = None,
    ) -> None:
        self.out = Path(out)
        #: The process's background priority (``SCHED_IDLE`` while the loop flies): the recorder
        #: leaves it when it falls a whole drain batch behind, and once the run has ended.
        self.background = background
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
        self._run = PartTable(self.out / "run", schema=run_schema())
        self.view_url: str | None = None
        self._viewer: Any = None
        self._health_missed: dict[str, int] = {}
        self.stream: Any = None
        prefix = f"bench/{topics.vehicle}/"
        self._prefix = prefix
        self._answers = topics.cmd
        self._confirm = topics.operator_confirm  # not telemetry: the plant records each as its event
        if rrd:
            self.stream = self._open_rrd(scenario, controller or scenario.controller, view)
        self.control = NodeControl(
            session, topics, node, start_needs_arm=False, ready_message=lambda: ready_message(scenario)
        )
        # no Python callback per sample: the loop thread drains FIFO channels in batches. Full,
        # they make Zenoh wait (back-pressure) rather than drop: a slow recorder lags, never loses.
        # The per-tick state and cmd keys are not subscribed: the plant's log blocks carry them
        self._state_key, self._log_key = topics.state, topics.log
        self._sub_log = session.declare_subscriber(topics.log, zenoh.handlers.FifoChannel(_FIFO_SIZE))
        self._sub = session.declare_subscriber(f"{prefix}*/*/**", zenoh.handlers.FifoChannel(_FIFO_SIZE))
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

    def _part(self, table: str) -> PartTable:
        part = self.tables.get(table)
        if part is None:
            part = self.tables[table] = PartTable(self.out / table)
        return part

    def _seqs(self, sub: str, table: str) -> StreamSeq:
        key = f"{sub}:{table}"
        seqs = self.streams.get(key)
        if seqs is None:
            seqs = self.streams[key] = StreamSeq()
        return seqs

    def _sub_key(self, key: str) -> str:
        return key[len(self._prefix) :] if key.startswith(self._prefix) else key

    def _handle(self, key: str, data: bytes, recv_ns: int) -> None:
        """One message whose bytes no batch decoder takes: a layout with strings (events,
        heartbeats, outcome) or a malformed payload (refused here with the codec's reason)."""
        try:
            msg = decode(data)
        except RejectError as exc:
            self.rejects.reject(exc, detail=key)
            return
        table = TABLES.get(type(msg))
        if table is None:
            self.rejects.reject("wrong_message", detail=f"{key}: {type(msg).__name__}")
            return
        sub = self._sub_key(key)
        self.counters.ticks += 1
        self._seqs(sub, table).see(msg.seq)
        row = row_of(msg)
        row["key"] = sub
        row["recv_mono_ns"] = recv_ns
        self._part(table).add(row)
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

    def _handle_block(self, key: str, dec: BatchDecoder, payloads: list[bytes], recv_ns: list[int]) -> None:
        """Per-tick messages of one key and layout, decoded column-wise (``bus.batch``); each one
        refused goes through :meth:`_handle`, which counts the codec's precise reason."""
        rec, ok = dec.decode(payloads)
        if not ok.all():
            for i in np.flatnonzero(~ok).tolist():
                try:
                    decode(payloads[i])
                except RejectError as exc:
                    self.rejects.reject(exc, detail=key)
                else:  # never (tests/test_bus_batch.py): decode is the judge, keep the record
                    ok[i] = True
            rec = rec[ok]
            recv = np.asarray(recv_ns, dtype=np.uint64)[ok]
        else:
            recv = np.asarray(recv_ns, dtype=np.uint64)
        n = int(rec.shape[0])
        if n == 0:
            return
        table = TABLES[dec.cls]
        sub = self._sub_key(key)
        self.counters.ticks += n
        see = self._seqs(sub, table).see
        for seq in rec["seq"].tolist():
            see(seq)
        cols = columns_of(dec, rec)
        cols["key"] = np.full(n, sub, dtype=object)
        cols["recv_mono_ns"] = recv
        self._part(table).add_columns(cols)
        wall = None
        if self.wall_time and dec.cls is StateMsg:
            now_wall, now_ns = time.time(), time.monotonic_ns()
            wall = now_wall - (now_ns - rec["t_mono_ns"].astype(np.float64)) / 1e9
        self.joiner.add_block(dec, rec, wall)

    def _drain(self) -> int:
        """Handle every sample waiting in the channels; return how many were not heartbeats.

        A log block is cut into its frames, each taken as if it had come on its own key (a state
        on ``state``, an answer's frames on ``cmd``: the streams, tables and gap counts are those
        of the wire), all stamped with the block's arrival. Per-tick messages are grouped by key
        and layout and decoded a group at a time; the rest (and anything malformed) one by one,
        in arrival order."""
        n = 0
        health = self._prefix + "health/"
        while True:
            groups: dict[tuple[str, bytes], tuple[BatchDecoder, list[bytes], list[int]]] = {}
            taken = 0
            for sub in (self._sub_log, self._sub):
                try_recv = sub.try_recv
                while taken < _DRAIN_BATCH and (sample := try_recv()) is not None:
                    taken += 1
                    key = str(sample.key_expr)
                    if key == self._confirm:
                        continue
                    data = sample.payload.to_bytes()
                    recv = time.monotonic_ns()
                    n += not key.startswith(health)
                    if key != self._log_key:
                        self._take(groups, key, data, batch_decoder(data), recv)
                        continue
                    try:
                        frames = split_frames(data, LOG_MAX_FRAMES)
                    except RejectError as exc:
                        self.rejects.reject(exc, detail=key)
                        continue
                    for frame in frames:
                        dec = batch_decoder(frame)
                        if dec is None:  # no per-tick layout: decoded (and refused) on its own
                            self._take(groups, key, frame, None, recv)
                        else:
                            self._take(
                                groups,
                                self._state_key if dec.cls is StateMsg else self._answers,
                                frame,
                                dec,
                                recv,
                            )
            if taken == _DRAIN_BATCH:  # behind: leave SCHED_IDLE before the work, not after it
                self._catch_up(f"{_DRAIN_BATCH} samples were waiting")
            for (key, _), (dec, payloads, recvs) in groups.items():
                self._handle_block(key, dec, payloads, recvs)
            if taken < _DRAIN_BATCH:
                return n

    def _take(
        self,
        groups: dict[tuple[str, bytes], tuple[BatchDecoder, list[bytes], list[int]]],
        key: str,
        frame: bytes,
        dec: BatchDecoder | None,
        recv: int,
    ) -> None:
        if dec is None:
            self._handle(key, frame, recv)
            return
        g = groups.get((key, dec.prefix))
        if g is None:
            g = groups[(key, dec.prefix)] = (dec, [], [])
        g[1].append(frame)
        g[2].append(recv)

    def _flush(self, final: bool = False) -> None:
        block = self.joiner.take(final)
        if block is not None:
            if self.stream is not None:
                self.stream.append_block(block)
            self._run.add_columns(run_columns(block))  # the run table, as `bench run` writes it
        for t in self.tables.values():
            t.flush()
        self._run.flush()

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
                self._catch_up("asked to stop")
            if self.exit_seen_mono is not None:
                self._catch_up("the run ended")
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
        self._catch_up("the recording closes")
        self._drain()
        self._flush(final=True)

    def _catch_up(self, why: str) -> None:
        if self.background is not None and self.background.policy == "SCHED_IDLE":
            self.background.catch_up(why)
            _LOG.info("recorder back to SCHED_OTHER: %s", why)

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
            "run_table": {"dir": str(self._run.dir), "rows": self._run.rows_written},
            "view_url": self.view_url,
            "scheduling": self.background.as_dict() if self.background is not None else None,
        }

    def close(self, exit_reason: str | None = None) -> dict[str, Any]:
        self._catch_up("the recording closes")  # interrupted or not: the tail must not starve
        for sub in (self._sub_log, self._sub):
            try:
                undeclare(sub)
            except Exception:
                pass
        self._flush(final=True)  # after an interrupt too: what arrived is written (no-op if done)
        if self.stream is not None:
            self.stream.close(exit_reason=exit_reason)
        if self._viewer is not None:
            self._viewer.stop()
        self.heartbeat.close()
        self.control.close()
        s = self.summary()
        # the summary before the compaction, which may take up to a minute: a teardown that
        # terminates the recorder during it leaves the recording whole, only not compacted
        write_json(self.out / "recorder_summary.json", s)
        if self.stream is not None and not optimize_rrd(self.out / "run.rrd"):
            _LOG.warning("could not optimize %s (kept as written)", self.out / "run.rrd")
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
    background: Background | None = None,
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
            background=background,
        )
        try:
            if background is not None:  # session and viewer up: their threads and process stay SCHED_OTHER
                background.idle()
            rec.run(max_s=max_s)
        finally:
            summary = rec.close(rec.exit_reason)
    return summary


#: Niceness added to the recorder process (engineering choice: 10 of the 19 available, so that
#: the real-time plant and controller get the CPU first under contention), on top of
#: ``SCHED_IDLE`` while the loop flies (:class:`nodes.realtime.Background`).
RECORDER_NICE = 10


def build_arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bench node recorder", description="record every topic of a vehicle")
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

    The process lowers its own scheduling priority first (:data:`RECORDER_NICE` for every
    thread, then ``SCHED_IDLE`` for the writing thread while the run flies:
    :class:`nodes.realtime.Background`): on a machine with fewer cores than bench processes, the
    plant and controller loops must win the CPU; the recorder only has to keep up on average
    (Zenoh queues samples in its FIFO channel and the loop drains them in batches; a full channel
    makes the senders wait, so a late recorder loses nothing).
    """
    args = build_arg_parser().parse_args(argv)
    setup_logging(args.log_level)
    background = Background(RECORDER_NICE)
    print(f"[recorder] scheduling: {background.enter()}", flush=True)
    scenario = node_scenario(args, "bench node recorder")
    interrupt_on_signals()  # a teardown closes the recording and its viewer, never leaves them half-done
    try:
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
            background=background,
        )
    except KeyboardInterrupt:
        print("[recorder] interrupted: the recording is closed where it stopped (partial)", flush=True)
        return 1
    print(
        f"[recorder] {sum(s['rows'].values())} messages, {s['total_gaps']} gaps, {s['rejected']} rejected",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(cli())

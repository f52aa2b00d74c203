"""The controller as a Zenoh node: a real :class:`~sides.sim.LawControllerSide` on the bus.

It loads the same scenario (file, ``--set`` overrides, seed) as the plant, so it builds the
same reference, pre-filter and law. For every admitted ``StateMsg`` (tick ``k = seq``) it calls
``LawControllerSide.step(k, measurement)`` and publishes one answer on ``bench/<vehicle>/cmd``:
the command (``TorqueCommandMsg`` or ``RateCommandMsg``, by the plant's declared capability)
with its own tick ``k`` and ``state_seq = k``, then the ``ObserverMsg`` (sliding variables,
disturbance and velocity estimates, attitude set-point) and the ``ReferenceMsg`` of the same
tick, three complete messages back to back (``bus.admit_answer``). A re-sent state (same ``seq``) is
answered with the same bytes; states older than the last one taken, or more than 1 s of ticks
ahead of it, are refused (counted) without moving the window (``bus.SequenceWindow``: no
forged sequence number locks the real stream out; three consecutive ones re-synchronise).
The truth block of the state is never read. Before declaring itself READY the node warms its
law up (JIT) and checks that the plant's capability (its ready reply) is the one the scenario
needs.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time

import numpy as np
import zenoh

from bus import (
    ControlReplyMsg,
    EventMsg,
    LatencyWindow,
    NodeState,
    RejectCounter,
    SequenceWindow,
    StateMsg,
    VehicleTopics,
    decode_as,
    encode,
)
from bus.errors import BusError, EncodeError, FieldError, RejectError
from controller.cascade import UnsupportedCapabilityError
from controller.interface import Capability, Measurement
from controller.plugins import PluginError
from controller.registry import GainsError, UnknownControllerError, flyable
from nodes.convert import ReferenceTable, command_msg, observer_msg, plant_measurement
from nodes.realtime import LAW_PRIORITY, enter_realtime, hold_cpu_wakeup_latency, lock_memory
from nodes.transport import (
    Counters,
    EventPublisher,
    Heartbeat,
    NodeControl,
    add_common_args,
    node_scenario,
    node_session,
    ready_fields,
    ready_message,
    request,
    run_node,
    setup_logging,
    subscribe,
    undeclare,
)
from scenarios.model import Scenario
from sides.pacing import LOOP_NICE, freeze_heap, raise_priority
from sides.protocol import PlantMeasurement
from sides.sim import LawControllerSide

_LOG = logging.getLogger("nodes.controller")

#: [s] How far ahead of the last state taken a state may be (lost states in between) before it is
#: out of window: the plant's lockstep watchdog, 1 s (engineering choice; see docs/safety.md).
_STATE_WINDOW_S = 1.0


class StateLag:
    """How long a state waited before the law could take it, on any pair of clocks.

    ``lag = (now - stamp) - floor``, the floor being the smallest ``now - stamp`` of the last
    one to two windows: the link's transit plus the offset between the plant's clock and this
    one, so the difference is the time the state spent queued behind others (a loaded or
    stalled controller), even across hosts. The floor is windowed, not the run's minimum, so
    two clocks drifting apart (tens of ppm between hosts) never add up to a false lag.
    """

    def __init__(self, window_ns: int = 1_000_000_000) -> None:
        self.window_ns = window_ns
        self._cur: int | None = None  # min of the current window
        self._prev: int | None = None  # min of the one before
        self._window_end = 0

    def lag_ns(self, stamp_ns: int, now_ns: int) -> int:
        if now_ns >= self._window_end:
            self._prev, self._cur = self._cur, None
            self._window_end = now_ns + self.window_ns
        d = now_ns - stamp_ns
        if self._cur is None or d < self._cur:
            self._cur = d
        floor = self._cur if self._prev is None else min(self._cur, self._prev)
        return d - floor


class CapabilityMismatch(RuntimeError):
    """The plant declares a capability other than the one the scenario's loops need."""


def warm_up(scenario: Scenario, controller: str) -> None:
    """Run one tick of a throw-away copy of the law (loads the JIT cache before the run)."""
    side = LawControllerSide(scenario, controller)
    ic = scenario.initial
    meas = Measurement(
        position_ned_m=np.array([ic.position_ned_m], dtype=np.float64),
        velocity_ned_m_s=np.full((1, 3), np.nan),
        euler_rad=np.radians(np.array([ic.euler_deg], dtype=np.float64)),
        body_rates_rad_s=np.radians(np.array([ic.body_rates_deg_s], dtype=np.float64)),
    )
    pm = PlantMeasurement(meas, np.array([True]))
    side.step(0, pm)
    if side.t_ticks.shape[0] > 1:
        side.step(1, pm)


def plant_capability(session: zenoh.Session, topics: VehicleTopics, plant: str, timeout_s: float) -> str:
    """Poll the plant's ready queryable until it answers accepted; return its capability."""
    t_end = time.monotonic() + timeout_s
    last = "no answer"
    while time.monotonic() < t_end:
        try:
            r = request(session, topics.ready(plant), b"", 0.5)
            if r[0].ok is not None:
                rep = decode_as(r[0].ok.payload.to_bytes(), ControlReplyMsg)
                if rep.accepted:
                    cap = ready_fields(rep.message).get("capability")
                    if cap is None:
                        raise CapabilityMismatch(f"plant '{plant}' declares no capability ({rep.message!r})")
                    return cap
                last = f"state {rep.state.name}"
        except BusError as exc:
            last = str(exc)
        time.sleep(0.02)
    raise TimeoutError(f"plant node '{plant}' not ready within {timeout_s} s ({last})")


class ControllerNode:
    """State subscriber -> law -> one answer a tick: command + observer record + reference."""

    def __init__(
        self,
        session: zenoh.Session,
        topics: VehicleTopics,
        scenario: Scenario,
        controller: str,
        node: str,
        plant: str = "plant",
        realtime: bool = False,
        law_priority: int | None = None,
    ) -> None:
        self.side = LawControllerSide(scenario, controller)
        self._ref = ReferenceTable(self.side.ref)  # the reference record of each tick, ready
        # the law's thread (this node's state callback) enters SCHED_FIFO at this priority at its
        # first state (None: it keeps the process's scheduling); it says so in a scheduling line
        self._law_priority = law_priority
        # real time: a state that queued longer than one period is stale at the plant whatever
        # the law answers (its max_state_age_s), and answering it delays the current one: skip
        self._skip_after_ns = int(1e9 / scenario.rates.controller_hz) if realtime else None
        self._lag = StateLag()
        self.rates_mode = self.side.capability is Capability.RATES_THRUST
        self.k_total = int(self.side.t_ticks.shape[0])
        self.control = NodeControl(
            session, topics, node, start_needs_arm=False, ready_message=lambda: ready_message(scenario)
        )
        self.events = EventPublisher(session, topics, node)
        self.rejects = RejectCounter(node)
        self.counters = Counters()
        self.window = LatencyWindow(1000)
        self._lock = threading.Lock()
        # states ahead by more than the plant's watchdog are out of window (re-sync after 3 in a row)
        self._order = SequenceWindow(ahead=max(1, int(scenario.rates.controller_hz * _STATE_WINDOW_S)))
        self._cached: bytes | None = None
        self._cached_stamp = -1
        self._seq = 0
        self._faulted = False
        self._closed = False
        self.t_now = 0.0
        self.finished = threading.Event()
        self._pub_cmd = session.declare_publisher(
            topics.cmd, express=True, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.heartbeat = Heartbeat(
            session, topics, node, self.control, self.counters, self.window, self.rejects, lambda: self.t_now
        )
        # the hot path runs on Zenoh's receive thread (a callback): one wake-up per tick fewer than
        # a loop thread behind a channel, measured faster here in lockstep and in real time
        self._sub_state = subscribe(session, topics.state, StateMsg, self._on_state, self.rejects)
        # only the plant's events end the run here (the ACL lets only the plant write its key)
        self._sub_event = subscribe(
            session, topics.event(plant), EventMsg, self._on_event, RejectCounter(node + "-events")
        )

    def _on_event(self, _key: str, ev: EventMsg) -> None:
        if ev.kind == "exit":
            self.finished.set()

    def _on_state(self, _key: str, msg: StateMsg) -> None:
        if self._law_priority is not None:
            priority, self._law_priority = self._law_priority, None
            print(f"[controller] scheduling: {enter_realtime(priority).as_dict()}", flush=True)
        if self.control.state not in (NodeState.READY, NodeState.ARMED, NodeState.RUNNING) or self._faulted:
            return
        with self._lock:
            if self._closed:
                return
            k = msg.seq
            if self._order.is_repeat(k) and self._cached is not None and msg.t_mono_ns == self._cached_stamp:
                self._pub_cmd.put(self._cached)
                return
            if k >= self.k_total or abs(msg.t_sim_us - round(float(self.side.t_ticks[k]) * 1e6)) > 1:
                self.rejects.reject(
                    FieldError(f"state seq {k} / t_sim_us {msg.t_sim_us} is not a tick of this scenario")
                )
                return
            try:
                self.counters.dropped += self._order.admit(k)
            except RejectError as exc:  # older than the last taken, or far ahead: a window never poisoned
                self.rejects.reject(exc)
                return
            if self._skip_after_ns is not None:
                if self._lag.lag_ns(msg.t_mono_ns, time.monotonic_ns()) > self._skip_after_ns:
                    self.counters.dropped += 1  # superseded unread: a drop, as the heartbeat counts it
                    return
            t = float(self.side.t_ticks[k])
            self.t_now = t
            cmd = self.side.step(k, plant_measurement(msg))
            try:
                c = encode(command_msg(self._seq, k, msg, t, cmd, self.rates_mode))
            except EncodeError as exc:
                self._fault(t, k, exc)
                return
            now_ns = time.monotonic_ns()
            try:
                o = encode(observer_msg(self._seq, k, t, cmd))
                ref = encode(self._ref.msg(self._seq, k, msg.t_sim_us, now_ns))
            except EncodeError as exc:
                self._fault(t, k, exc)
                return
            answer = c + o + ref  # one message a tick each way (bus.admit_answer)
            self._pub_cmd.put(answer)
            self._cached, self._cached_stamp = answer, msg.t_mono_ns
            self._seq += 1
            self.counters.ticks += 1
            self.window.add_ns(msg.t_mono_ns, now_ns)

    def _fault(self, t: float, k: int, exc: EncodeError) -> None:
        """A non-finite command (or telemetry) never leaves this node: the plant's watchdog takes over."""
        self._faulted = True
        self.control.set_state(NodeState.FAULT)
        self.events.publish(t, "controller_fault", f"tick {k}: law produced an invalid command ({exc})")

    def close(self) -> None:
        # under the lock: a state callback still running on a Zenoh thread must not put on a
        # publisher being undeclared (pyo3 "Already mutably borrowed" after a SIGSTOP / SIGCONT)
        with self._lock:
            self._closed = True
        for d in (self._sub_state, self._sub_event, self._pub_cmd):
            try:
                undeclare(d)
            except Exception:
                pass
        self.heartbeat.close()
        self.control.close()


def main(
    conf: zenoh.Config,
    scenario: Scenario,
    controller: str | None = None,
    *,
    vehicle: str = "uav1",
    node: str = "controller",
    plant: str = "plant",
    ready_timeout_s: float = 60.0,
    run_timeout_s: float | None = None,
    realtime: bool = False,
    rt: bool = False,
) -> int:
    """Serve ``scenario`` with ``controller`` until the run's exit event, STOP or KILL.

    Parameters
    ----------
    conf : zenoh.Config
        Session configuration.
    scenario : Scenario
        Same scenario (and seed) as the plant's.
    controller : str, optional
        Law name (``bench controllers``); default the scenario's.
    vehicle, node, plant : str
        Vehicle name, this node's name, the plant node's name (capability check).
    ready_timeout_s : float
        [s] How long to wait for the plant's ready reply.
    run_timeout_s : float, optional
        [s] Give up after this long (None: the scenario's duration x 20 + 60 s).
    realtime : bool
        The plant runs in real time: states that queued here longer than one control period
        are skipped (counted as dropped), so a controller that fell behind answers the current
        state next instead of working through a backlog the plant would refuse as stale.
    rt : bool
        Real time only: the law's thread enters SCHED_FIFO (``nodes.realtime.LAW_PRIORITY``) at
        its first state where the process may (memory locked before the session opens), and prints
        what it got. The command line turns it on (``--rt``, default); off, a test process calling
        this keeps its own scheduling.

    Returns
    -------
    int
        0 after a finished run or a STOP, 2 on a capability mismatch, 1 otherwise.
    """
    name = controller or scenario.controller
    warm_up(scenario, name)
    freeze_heap()  # after the warm-up: a full collection of the start-up heap stalled the law 0.1-0.3 s
    topics = VehicleTopics(vehicle)
    law_priority = LAW_PRIORITY if rt and realtime else None
    if law_priority is not None:
        lock_memory()  # now, not on the law's thread at its first state (it takes ~0.1 s)
    with zenoh.open(conf) as session:
        cn = ControllerNode(
            session, topics, scenario, name, node, plant, realtime=realtime, law_priority=law_priority
        )
        try:
            try:
                cap = plant_capability(session, topics, plant, ready_timeout_s)
            except TimeoutError as exc:
                print(f"[controller] {exc}", file=sys.stderr, flush=True)
                cn.control.set_state(NodeState.FAULT)
                return 1
            if cap != scenario.capability:
                msg = f"plant capability {cap!r} but scenario '{scenario.name}' needs {scenario.capability!r}"
                print(f"[controller] refusing to fly: {msg}", file=sys.stderr, flush=True)
                cn.events.publish(0.0, "capability_mismatch", msg)
                cn.control.set_state(NodeState.FAULT)
                return 2
            cn.control.set_state(NodeState.READY)
            limit = run_timeout_s if run_timeout_s is not None else scenario.duration_s * 20 + 60.0
            t_end = time.monotonic() + limit
            while time.monotonic() < t_end:
                if cn.finished.wait(0.05):
                    break
                if cn.control.state in (NodeState.STOPPED, NodeState.FAULT):
                    break
            return 0 if cn.finished.is_set() or cn.control.state is NodeState.STOPPED else 1
        finally:
            cn.close()


def node_law(spec: str, scenario: Scenario, prog: str) -> str:
    """The label of the law ``spec`` names (a plug-in file is loaded here), checked to fly this
    scenario with its gains; anything wrong prints one line and exits 2, as ``bench`` does."""
    try:
        return flyable(spec, Capability(scenario.capability), scenario.gains, scenario.target).name
    except (UnknownControllerError, PluginError, UnsupportedCapabilityError) as exc:
        problem = str(exc)
    except GainsError as exc:
        problem = f"key 'gains.{exc.key}': {exc.problem}"
    print(f"{prog}: error: --controller {spec}: {problem}", file=sys.stderr, flush=True)
    raise SystemExit(2)


def build_arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bench node controller", description="a control law as a Zenoh node")
    add_common_args(p, default_node="controller")
    p.add_argument("--controller", help="law name (default: the scenario's)")
    p.add_argument("--plant", default="plant", help="name of the plant node (capability check)")
    return p


def cli(argv: list[str] | None = None) -> int:
    """Process entry point; a session that cannot open is one line and exit 1 (``run_node``)."""
    return run_node("bench node controller", lambda: _cli(argv))


def _cli(argv: list[str] | None) -> int:
    args = build_arg_parser().parse_args(argv)
    setup_logging(args.log_level)
    scenario = node_scenario(args, "bench node controller")
    args.controller = node_law(args.controller or scenario.controller, scenario, "bench node controller")
    # the law runs on its state callback's thread, which goes SCHED_FIFO at its first state (a
    # second scheduling line says what it got); Zenoh's own threads are never made FIFO (one that
    # busy-waits would starve its CPU: FIFO receive threads failed the suite's real-time tests)
    why = "lockstep (no deadline to keep)" if args.mode != "realtime" else "--no-rt"
    hardware = scenario.target != "sim"  # as the plant: an adapter's threads must not wait behind it
    if args.rt and args.mode == "realtime":
        why = (
            "hardware target (its adapter threads must not wait behind the law)"
            if hardware
            else "until the first state: then the law's thread enters SCHED_FIFO"
        )
        # before the session opens: its threads, the law's among them, inherit the nice value
        nice_why_not = raise_priority(LOOP_NICE)
        why += f"; {nice_why_not}" if nice_why_not else f", at nice {LOOP_NICE}"
    if args.rt:  # lockstep too: a lockstep tick is a round trip, and its wake-ups are most of it
        hold_cpu_wakeup_latency()  # the scheduling line below says whether the kernel took it
    print(
        f"[controller] scheduling: {enter_realtime(0, enabled=False, off_reason=why).as_dict()}", flush=True
    )
    return main(
        node_session(args),
        scenario,
        args.controller,
        vehicle=args.vehicle,
        node=args.node,
        plant=args.plant,
        realtime=args.mode == "realtime",
        rt=args.rt and not hardware,
    )


if __name__ == "__main__":
    sys.exit(cli())


__all__ = ["CapabilityMismatch", "ControllerNode", "main"]

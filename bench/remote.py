"""Plumbing shared by the bench's Zenoh nodes (plant, controller, recorder) and ``bench up``.

- :func:`session_config`: the ``--zenoh`` argument (a port, ``LISTEN:CONNECT,...``, inline JSON5
  or a JSON5 file) -> ``zenoh.Config``; loopback-only unless the file says otherwise.
- :class:`NodeControl`: a node's life cycle (``bus.messages.NodeState``), its control queryable
  (arm/disarm/start/stop/kill on ``bench/<vehicle>/ctl/<node>``) and its ready queryable
  (``bench/<vehicle>/ready/<node>``), whose reply can carry extra text (the plant's capability).
- :class:`Heartbeat`: a ~2 Hz ``HealthMsg`` publisher fed by the node's counters.
- Conversions between the bus records and the runner's objects: :func:`state_msg`,
  :func:`plant_measurement`, :func:`command_from_msgs`, :func:`command_msgs`.

Nothing here reads the scenario or steps a model: the nodes do (``docs/nodes.md``).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from numpy.typing import NDArray

from bench.build import PlantMeasurement
from bench.runlog import Event
from bench.zenoh_util import serve_control, zenoh_config
from bus import (
    CommandLimits,
    ControlReplyMsg,
    ControlRequestMsg,
    ControlVerb,
    EventMsg,
    HealthMsg,
    LatencyWindow,
    NodeState,
    ObserverMsg,
    RateCommandMsg,
    RejectCounter,
    StateMsg,
    TorqueCommandMsg,
    TruthState,
    VehicleTopics,
    encode,
)
from bus.config import peer_config
from controller.interface import Command, Measurement

F = NDArray[np.float64]
_LOG = logging.getLogger("bench.remote")

#: Capability line in the plant's ready reply: ``capability=<Capability value>``.
CAPABILITY_PREFIX = "capability="


# ----------------------------------------------------------------------------- sessions
def session_config(spec: str) -> zenoh.Config:
    """Turn a ``--zenoh`` argument into a ``zenoh.Config``.

    Parameters
    ----------
    spec : str
        One of: ``"7447"`` (a loopback peer listening on that port); ``"7447:7448,7449"``
        (listen on 7447, connect to 7448 and 7449; ``":7448"`` connects only); inline JSON5
        starting with ``{``; or the path of a JSON5 configuration file (e.g. a multi-host
        client configuration with TLS, ``docs/bus.md``).

    Raises
    ------
    ValueError
        The spec is none of these.
    bus.errors.ConfigError
        A port is out of range (loopback forms are built by ``bus.config.peer_config``).
    """
    s = spec.strip()
    if s.startswith("{"):
        return zenoh.Config.from_json5(s)
    if s and all(c.isdigit() or c in ":," for c in s):
        listen_s, _, connect_s = s.partition(":")
        listen = int(listen_s) if listen_s else None
        connect = [int(p) for p in connect_s.split(",") if p]
        return zenoh_config(peer_config(listen, connect))
    p = Path(s)
    if p.is_file():
        return zenoh.Config.from_file(str(p))
    raise ValueError(f"--zenoh {spec!r}: expected PORT, LISTEN:CONNECT[,CONNECT...], inline JSON5 or a file")


def add_common_args(p: argparse.ArgumentParser, *, default_node: str) -> None:
    """Arguments every node takes (``python -m plant.node -h``)."""
    p.add_argument("--scenario", required=True, help="a shipped scenario's name or a path to a .toml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--seed", type=int, help="override the scenario's random seed")
    p.add_argument("--vehicle", default="uav1", help="vehicle name (bench/<vehicle>/...)")
    p.add_argument("--node", default=default_node, help="this node's name (ctl/ready/health keys)")
    p.add_argument("--zenoh", default="7447", help="PORT | LISTEN:CONNECT,... | inline JSON5 | JSON5 file")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--log-level", default="WARNING")


def scenario_overrides(args: argparse.Namespace) -> list[str]:
    ov = list(args.overrides)
    if args.seed is not None:
        ov.append(f"seed={args.seed}")
    return ov


# ----------------------------------------------------------------------------- life cycle
class NodeControl:
    """Life cycle of one node, served on its ``ctl`` and ``ready`` queryables.

    Transitions (anything else is refused with the reason in the reply):
    ARM from READY/STOPPED -> ARMED; DISARM from ARMED -> READY; START from ARMED (or READY
    when ``start_needs_arm`` is False) -> RUNNING; STOP from any but FAULT -> STOPPED; KILL
    -> FAULT (latched). ``wait(...)`` lets the node's main thread block on a state change.

    Parameters
    ----------
    session : zenoh.Session
        Open session.
    topics : VehicleTopics
        The vehicle's keys.
    node : str
        Node name.
    ready_message : callable, optional
        Text put into accepted ready replies (the plant: ``capability=...``).
    start_needs_arm : bool
        Whether START requires a prior ARM (plants: yes; controller/recorder: no).
    """

    def __init__(
        self,
        session: zenoh.Session,
        topics: VehicleTopics,
        node: str,
        *,
        ready_message: Callable[[], str] = lambda: "",
        start_needs_arm: bool = True,
    ) -> None:
        self.node = node
        self.rejects = RejectCounter(node)
        self._state = NodeState.IDLE
        self._cond = threading.Condition()
        self._ready_message = ready_message
        self._start_needs_arm = start_needs_arm
        self.on_arm: Callable[[], None] | None = None
        self.on_kill: Callable[[], None] | None = None
        self._ctl = serve_control(session, topics.ctl(node), self._handle, self.rejects)
        self._ready = session.declare_queryable(topics.ready(node), self._on_ready)

    @property
    def state(self) -> NodeState:
        with self._cond:
            return self._state

    def set_state(self, state: NodeState) -> None:
        with self._cond:
            if self._state is NodeState.FAULT and state is not NodeState.FAULT:
                return  # a kill is latched
            self._state = state
            self._cond.notify_all()

    def wait_for(self, states: set[NodeState], timeout_s: float | None = None) -> NodeState:
        """Block until the state is one of ``states`` (or the timeout); return the state."""
        with self._cond:
            self._cond.wait_for(lambda: self._state in states, timeout=timeout_s)
            return self._state

    def reply(self, verb: ControlVerb, accepted: bool, message: str = "") -> ControlReplyMsg:
        return ControlReplyMsg(
            seq=0,
            t_sim_us=0,
            t_mono_ns=time.monotonic_ns(),
            verb=verb,
            accepted=accepted,
            node=self.node,
            state=self.state,
            message=message[:1000],
        )

    def _handle(self, req: ControlRequestMsg) -> ControlReplyMsg:
        v = req.verb
        with self._cond:
            s = self._state
            ok, why = True, ""
            if v is ControlVerb.KILL:
                self._state = NodeState.FAULT
            elif s is NodeState.FAULT:
                ok, why = False, "node is in FAULT (killed or failed); restart it"
            elif v is ControlVerb.ARM:
                if s in (NodeState.READY, NodeState.STOPPED, NodeState.ARMED):
                    self._state = NodeState.ARMED
                else:
                    ok, why = False, f"cannot arm in state {s.name}"
            elif v is ControlVerb.DISARM:
                if s is NodeState.ARMED:
                    self._state = NodeState.READY
                else:
                    ok, why = False, f"cannot disarm in state {s.name}"
            elif v is ControlVerb.START:
                allowed = {NodeState.ARMED} if self._start_needs_arm else {NodeState.READY, NodeState.ARMED}
                if s in allowed:
                    self._state = NodeState.RUNNING
                elif s is NodeState.RUNNING:
                    pass
                else:
                    ok, why = (
                        False,
                        f"cannot start in state {s.name}" + (" (arm first)" if s is NodeState.READY else ""),
                    )
            elif v is ControlVerb.STOP:
                self._state = NodeState.STOPPED
            self._cond.notify_all()
        if ok and v is ControlVerb.ARM and self.on_arm is not None:
            self.on_arm()
        if v is ControlVerb.KILL and self.on_kill is not None:
            self.on_kill()
        return self.reply(v, ok, why)

    def _on_ready(self, query: zenoh.Query) -> None:
        with query:
            st = self.state
            ok = st in (NodeState.READY, NodeState.ARMED, NodeState.RUNNING)
            msg = self._ready_message() if ok else st.name.lower()
            query.reply(query.key_expr, encode(self.reply(ControlVerb.START, ok, msg)))

    def close(self) -> None:
        for q in (self._ctl, self._ready):
            try:
                q.undeclare()
            except Exception:  # session already closed
                pass


# ----------------------------------------------------------------------------- heartbeat
@dataclass
class Counters:
    """A node's counters since start (``HealthMsg``); written by its loop, read by the heartbeat."""

    ticks: int = 0
    missed_deadlines: int = 0
    dropped: int = 0
    late: int = 0


class Heartbeat:
    """Publish ``HealthMsg`` on ``bench/<vehicle>/health/<node>`` every ``period_s`` (~2 Hz).

    Parameters
    ----------
    session, topics, node :
        Where to publish.
    control : NodeControl
        Source of the state and of the control-request rejects.
    counters : Counters
        The loop's counters.
    latency : LatencyWindow
        The loop's latency samples [us] (read, not cleared: a rolling window).
    rejects : RejectCounter
        The node's input rejects.
    t_sim_s : callable
        Current run time [s] for the header stamp.
    period_s : float
        [s] Heartbeat period; engineering choice 0.5 s (2 Hz).
    """

    def __init__(
        self,
        session: zenoh.Session,
        topics: VehicleTopics,
        node: str,
        control: NodeControl,
        counters: Counters,
        latency: LatencyWindow,
        rejects: RejectCounter,
        t_sim_s: Callable[[], float],
        period_s: float = 0.5,
    ) -> None:
        self._pub = session.declare_publisher(
            topics.health(node), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._args = (node, control, counters, latency, rejects, t_sim_s)
        self._lock = threading.Lock()
        self._seq = 0
        self._stop = threading.Event()
        self._period = period_s
        self._thread = threading.Thread(target=self._loop, name=f"{node}-health", daemon=True)
        self._thread.start()

    def beat(self) -> None:
        node, control, c, latency, rejects, t_sim_s = self._args
        st = latency.stats()
        with self._lock:
            msg = HealthMsg(
                seq=self._seq,
                t_sim_us=int(round(t_sim_s() * 1e6)),
                t_mono_ns=time.monotonic_ns(),
                node=node,
                state=control.state,
                latency_p50_us=st.p50_us,
                latency_p99_us=st.p99_us,
                latency_max_us=st.max_us,
                ticks=c.ticks,
                missed_deadlines=c.missed_deadlines,
                dropped=c.dropped,
                rejected=rejects.total + control.rejects.total,
            )
            self._seq += 1
            try:
                self._pub.put(encode(msg))
            except Exception:  # session closing
                pass

    def _loop(self) -> None:
        while not self._stop.wait(self._period):
            self.beat()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.beat()


class EventPublisher:
    """``EventMsg`` on ``bench/<vehicle>/event`` with this node's own sequence numbers."""

    def __init__(self, session: zenoh.Session, topics: VehicleTopics) -> None:
        self._pub = session.declare_publisher(topics.event, congestion_control=zenoh.CongestionControl.BLOCK)
        self._seq = 0
        self._lock = threading.Lock()

    def publish(self, t_s: float, kind: str, message: str, exit_reason: str = "") -> None:
        with self._lock:
            msg = EventMsg(
                seq=self._seq,
                t_sim_us=int(round(t_s * 1e6)),
                t_mono_ns=time.monotonic_ns(),
                kind=kind,
                message=message.encode("utf-8")[:1000].decode("utf-8", "ignore"),
                exit_reason=exit_reason,
            )
            self._seq += 1
            self._pub.put(encode(msg))

    def publish_event(self, ev: Event) -> None:
        self.publish(ev.t_s, ev.kind, ev.message)


# ----------------------------------------------------------------------------- conversions
def _t(v: F) -> tuple[float, float, float]:
    a, b, c = v.tolist()  # float64 -> Python float, exactly
    return (a, b, c)


def _finite_or_nan3(v: F) -> tuple[float, float, float]:
    """A vector that the bus allows "all NaN = not measured": partly-NaN -> all NaN."""
    a, b, c = v.tolist()
    if math.isfinite(a) and math.isfinite(b) and math.isfinite(c):
        return (a, b, c)
    return (math.nan, math.nan, math.nan)


def state_msg(seq: int, t_s: float, pm: PlantMeasurement, truth: TruthState | None) -> StateMsg:
    """The ``StateMsg`` of vehicle 0 of a plant measurement at run time ``t_s`` [s].

    Values are copied as float64 (the codec is f64), so the controller node sees the very
    same numbers as the in-process runner's controller side.
    """
    m = pm.measurement
    pos = _finite_or_nan3(m.position_ned_m[0])
    fresh = pm.fresh_axes[0] if pm.fresh_axes is not None else np.repeat(pm.fresh_position[:1], 3)
    return StateMsg(
        seq=seq,
        t_sim_us=int(round(t_s * 1e6)),
        t_mono_ns=time.monotonic_ns(),
        position_ned_m=pos,
        velocity_ned_m_s=_finite_or_nan3(m.velocity_ned_m_s[0]),
        euler_rad=_t(m.euler_rad[0]),
        body_rates_rad_s=_t(m.body_rates_rad_s[0]),
        fresh_xy=bool(fresh[0]) and math.isfinite(pos[0]),
        fresh_z=bool(fresh[2]) and math.isfinite(pos[0]),
        truth=truth,
    )


def plant_measurement(msg: StateMsg) -> PlantMeasurement:
    """Inverse of :func:`state_msg` (one vehicle); the truth block is ignored."""
    # one allocation: four (1, 3) rows of one (4, 1, 3) array (non-overlapping views)
    a = np.array(
        (msg.position_ned_m, msg.velocity_ned_m_s, msg.euler_rad, msg.body_rates_rad_s), dtype=np.float64
    ).reshape(4, 1, 3)
    meas = Measurement(position_ned_m=a[0], velocity_ned_m_s=a[1], euler_rad=a[2], body_rates_rad_s=a[3])
    fresh_axes = np.array([[msg.fresh_xy, msg.fresh_xy, msg.fresh_z]])
    return PlantMeasurement(meas, np.array([msg.fresh_xy or msg.fresh_z]), fresh_axes)


_NAN3 = (math.nan, math.nan, math.nan)


def command_from_msgs(
    cmd: TorqueCommandMsg | RateCommandMsg,
    obs: ObserverMsg | None,
    *,
    max_thrust_n: float,
) -> Command:
    """The runner's ``Command`` (one vehicle) from an admitted command and its observer record.

    ``euler_sp_rad`` and the telemetry fields come from ``obs`` (NaN when absent). A disarmed
    command becomes zero thrust and torque. For a rate command, ``thrust_n`` is the thrust the
    emulated autopilot will apply, ``thrust_normalized * max_thrust_n`` [N].
    """
    o = obs
    if isinstance(cmd, TorqueCommandMsg):
        thrust = cmd.thrust_n if cmd.armed else 0.0
        torque = cmd.torque_nm if cmd.armed else (0.0, 0.0, 0.0)
        rates, tnorm = _NAN3, math.nan
    else:
        rates = cmd.rates_sp_rad_s if cmd.armed else (0.0, 0.0, 0.0)
        tnorm = cmd.thrust_normalized if cmd.armed else 0.0
        thrust, torque = tnorm * max_thrust_n, _NAN3
    if o is None:
        tel: tuple[tuple[float, ...], ...] = (_NAN3,) * 6
    else:
        tel = (
            o.euler_sp_rad,
            o.sliding_attitude_rad_s,
            o.sliding_position_m_s,
            o.disturbance_est_attitude_rad_s2,
            o.disturbance_est_position_m_s2,
            o.velocity_est_ned_m_s,
        )
    # one allocation for the eight (1, 3) rows, one for the two scalars (non-overlapping views)
    rows = np.array((torque, rates, *tel), dtype=np.float64).reshape(8, 1, 3)
    scalars = np.array((thrust, tnorm), dtype=np.float64)
    return Command(
        thrust_n=scalars[0:1],
        torque_nm=rows[0],
        rates_sp_rad_s=rows[1],
        thrust_normalized=scalars[1:2],
        euler_sp_rad=rows[2],
        sliding_attitude=rows[3],
        sliding_position=rows[4],
        disturbance_est_attitude=rows[5],
        disturbance_est_position=rows[6],
        velocity_est_ned_m_s=rows[7],
    )


def _nan_ok(v: F) -> tuple[float, float, float]:
    """Telemetry vector: NaN allowed, infinities become NaN (the codec refuses them)."""
    return tuple(float(x) if math.isfinite(x) else math.nan for x in v[:3])  # type: ignore[return-value]


def observer_msg(seq: int, tick: int, t_s: float, cmd: Command) -> ObserverMsg:
    """``ObserverMsg`` of vehicle 0 of a controller command (telemetry + attitude set-point)."""
    return ObserverMsg(
        seq=seq,
        t_sim_us=int(round(t_s * 1e6)),
        t_mono_ns=time.monotonic_ns(),
        tick=tick,
        sliding_attitude_rad_s=_nan_ok(cmd.sliding_attitude[0]),
        sliding_position_m_s=_nan_ok(cmd.sliding_position[0]),
        disturbance_est_attitude_rad_s2=_nan_ok(cmd.disturbance_est_attitude[0]),
        disturbance_est_position_m_s2=_nan_ok(cmd.disturbance_est_position[0]),
        velocity_est_ned_m_s=_nan_ok(cmd.velocity_est_ned_m_s[0]),
        euler_sp_rad=_nan_ok(cmd.euler_sp_rad[0]),
    )


def command_msg(
    seq: int, tick: int, state_seq: int, t_s: float, cmd: Command, rates_mode: bool
) -> TorqueCommandMsg | RateCommandMsg:
    """The bus command of vehicle 0 (raises ``EncodeError`` later if the law produced NaN)."""
    now = time.monotonic_ns()
    t_us = int(round(t_s * 1e6))
    if rates_mode:
        return RateCommandMsg(
            seq=seq,
            t_sim_us=t_us,
            t_mono_ns=now,
            tick=tick,
            state_seq=state_seq,
            armed=True,
            rates_sp_rad_s=_t(cmd.rates_sp_rad_s[0]),
            thrust_normalized=float(cmd.thrust_normalized[0]),
        )
    return TorqueCommandMsg(
        seq=seq,
        t_sim_us=t_us,
        t_mono_ns=now,
        tick=tick,
        state_seq=state_seq,
        armed=True,
        thrust_n=float(cmd.thrust_n[0]),
        torque_nm=_t(cmd.torque_nm[0]),
    )


def command_limits(
    max_thrust_n: float, max_torque_nm: tuple[float, float, float], margin: float = 2.0
) -> CommandLimits:
    """Receiver-side range limits: ``margin`` x the actuator's capacity.

    Engineering choice: the plant's rotors saturate anything above capacity (as in the
    in-process runner), so the validator only refuses commands no sane law produces
    (``margin`` = 2: twice the thrust of four saturated rotors / twice the mixer's torque).
    """
    return CommandLimits(
        max_thrust_n=margin * max_thrust_n,
        max_torque_nm=tuple(margin * t for t in max_torque_nm),  # type: ignore[arg-type]
    )


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON atomically (tmp + rename). NaN is written as ``NaN``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".partial")
    tmp.write_text(json.dumps(obj, indent=1, allow_nan=True, default=_json_default))
    tmp.replace(path)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


#: GIL switch interval of node processes [s]. With CPython's default (5 ms) a busy thread (the
#: pacer's final spin, a control step) may keep the GIL for up to 5 ms while a Zenoh callback thread
#: waits to hand over a command. (Measured on a loaded 2-core machine: p50 541 -> 522 us at 500 Hz,
#: within noise; kept because the worst case it removes is real.)
NODE_SWITCH_INTERVAL_S = 1e-4


def setup_logging(level: str) -> None:
    """Per-process set-up of a node: logging, and the short GIL switch interval above."""
    logging.basicConfig(level=level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    sys.setswitchinterval(NODE_SWITCH_INTERVAL_S)

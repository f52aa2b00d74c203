"""The simulated plant as a Zenoh node: ``sides.runner.fly`` with the controller on the bus.

The node runs the very loop of ``bench run`` (``sides.runner.fly``) with the true
:class:`~sides.sim.SimPlantSide` and, in place of the in-process controller side, a
:class:`RemoteControllerSide` whose ``step(k, measurement)`` publishes the tick's ``StateMsg``
and returns the command the controller node sent back for that tick:

- **lockstep**: the plant waits (wall clock) for the ``TorqueCommandMsg``/``RateCommandMsg`` whose
  ``state_seq`` is ``k`` and for the ``ObserverMsg`` of the same tick (it carries the attitude
  set-point the metrics need); the state is re-sent every ``resend_s`` while waiting. Same seed
  -> bit-identical metrics to ``bench run``.
- **realtime**: ticks are paced by ``time.perf_counter`` at the control rate; the command for
  tick ``k`` is awaited until ``deadline_frac`` of the period, then the latest admitted command
  is held (zero-order hold); late and missing commands are counted.

Every answer passes ``bus.admit_answer``'s checks (framing, then ``bus.admit_frames``: decode,
range, tick) in the subscriber callback: no payload reaches ``actuate`` otherwise. If no valid
command arrives for ``watchdog_s`` (wall), the node records a ``watchdog`` event and applies the
failsafe: level attitude and hover thrust for
``failsafe_grace_s`` of run time, then motors idle, and the run ends with exit reason
``watchdog`` (also when the scenario's last tick comes first: a run the failsafe flew is never
``completed``). See ``docs/nodes.md``.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from bus import (
    LatencyWindow,
    NodeState,
    ObserverMsg,
    RateCommandMsg,
    RejectCounter,
    StateMsg,
    StateWindow,
    TorqueCommandMsg,
    TruthState,
    VehicleTopics,
    admit_frames,
    decode_as,
    encode,
)
from bus.codec import split_frames
from bus.errors import BusError, RejectError
from bus.exit import ExitReason
from bus.messages import ControlReplyMsg
from bus.targets import TARGET_NAMES
from bus.validate import MAX_ANSWER_FRAMES
from controller.failsafe import failsafe_command
from controller.interface import Capability, Command, NominalModel
from metrics.runlog import Event
from nodes.convert import command_from_msgs, command_limits, state_msg
from nodes.realtime import (
    CALLBACK_PRIORITY,
    PLANT_PRIORITY,
    RtStatus,
    enter_realtime,
    hold_cpu_wakeup_latency,
)
from nodes.transport import (
    Counters,
    EventPublisher,
    Heartbeat,
    NodeControl,
    PeerWatch,
    add_common_args,
    interrupt_on_signals,
    node_scenario,
    node_session,
    publish_outcome,
    ready_message,
    request,
    run_node,
    setup_logging,
    undeclare,
    write_json,
)
from plant import params as pp
from scenarios.model import Scenario
from scenarios.references import sample as sample_reference
from sides.paced import PacedSimPlantSide
from sides.pacing import LOOP_NICE, Pacer, freeze_heap, raise_priority
from sides.protocol import ControllerSide, HardwarePlantSide, HostedPlantSide, PlantMeasurement, PlantSide
from sides.runner import RunOutcome, fly, warm_up_blocks
from sides.sim import warm_up_plant
from specs.argtypes import nonnegative_seconds, positive_seconds
from specs.px4 import MPC_THR_HOVER
from targets.hardware import HardwareConfig, HardwareError
from targets.link_lock import LinkBusy, hold_link
from targets.registry import target_entry

_LOG = logging.getLogger("nodes.plant")
#: [s] Ticks gathered into one block for the recorder (``bench/<vehicle>/log``) at most: 10 at 500 Hz.
#: Engineering choice: a plant killed mid-run loses at most this much of the recording's tail (the
#: recording is partial then, and says so).
LOG_BLOCK_S = 0.02
#: [bytes] A block is sent once it holds this much (about 2 ticks of state + answer in sim), by the
#: loop thread after a state's put (off the round trip's path); the command callback sends one only
#: past twice this, so a flood of forged answers while the loop waits cannot grow a block without
#: bound. The recorder takes ~250 messages a second at 500 Hz instead of a thousand, and a block
#: stays under ~3 KB, a few dozen frames (LOG_MAX_FRAMES is 4096). The first message of more than
#: ~3.4 KB on a fresh Zenoh link stalled its put 5-9 ms (measured on this machine, in the plant and
#: in a two-session script: 3000 B never, 4000 and 6000 B every time), which made real-time ticks
#: late when a first big block went out.
LOG_BLOCK_BYTES = 1200
#: [s] Lockstep: of one wait for the controller's answer, at most this much more than the plant asked
#: to sleep counts against the watchdog. A machine so loaded that the plant itself wakes seconds
#: late (a CI run's service job: every process of its session at the lowest CPU share) stalls the
#: controller as much, and the 1 s watchdog then ended a healthy run; a controller that is really
#: gone still trips it within the watchdog on a machine that runs the plant on time, and within a
#: few wake-ups more on one that does not. Engineering choice: one re-send period.
OVERSLEEP_S = 0.05


@dataclass
class PlantNodeConfig:
    """Settings of the plant node (CLI flags of ``python -m nodes.plant``).

    Parameters
    ----------
    mode : {"lockstep", "realtime"}
        Time semantics (module docstring).
    watchdog_s : float or None
        [s, wall] Longest wait for a valid command before the failsafe. None: 0.1 s in
        realtime (5-10 control periods), 1.0 s in lockstep (where a stall of the machine must not
        end a simulated run; engineering choice: there, time the plant spent descheduled beyond
        its own sleep counts at most :data:`OVERSLEEP_S` a wake-up); the command line gives a
        hardware target its adapter's own command timeout
        (``targets.registry.TargetEntry.realtime_watchdog_s``).
    first_command_s : float
        [s, wall] Lockstep only: timeout for the very first command (the controller may still
        be loading its JIT cache). Engineering choice 10 s.
    first_command_rt_s : float
        [s, wall] Realtime: timeout for the first fresh command, counted from the run's start;
        the plant flies its level hold meanwhile (``hold_s``). Engineering choice 1 s: a
        controller's first answers on a loaded 2-core machine took over 0.1 s (the watchdog)
        and ended runs at tick 3 before they began.
    failsafe_grace_s : float
        [s, run time] Level-hold with hover thrust after a watchdog trip, then motors idle.
        Engineering choice 0.5 s (what a multirotor autopilot does briefly before descending).
    deadline_frac : float
        Realtime: fraction of the control period the plant waits for tick k's command before
        holding the previous one. Engineering choice 0.8 (the physics step fits in the rest).
    resend_s : float
        [s, wall] Lockstep: re-send the state after this long without an answer (covers a
        subscription that had not yet propagated). Engineering choice 0.05 s.
    peers : tuple of str
        Nodes whose ready queryable is queried before the first tick (causal ordering of their
        subscriptions on the peer links).
    max_state_age_s : float or None
        [s, wall] Realtime: a command is applied only while the state it answers is at most this
        old (its age at the moment the plant would apply it); an older one is counted ``stale``
        and the last fresh command is held, the watchdog counting from that one. None: one
        control period (a command must answer the current tick's state). Issue #14 item 1:
        under a 6 Mbit/s cap, commands 100-300 ms old were flown until the vehicle spun up.
    rt : bool
        Real time on the simulated plant only: run the loop thread SCHED_FIFO, pinned, with
        locked memory where permitted (``nodes/realtime.py``; the loop object's
        ``scheduling`` says what was in force and why not). The command line turns it on
        (``--rt``, default); the library default is off, so a test process calling
        :func:`main` keeps its own scheduling. Off on hardware targets: their adapter threads
        (MAVSDK, pymavlink) must never wait behind the loop.
    hold_s : float or None
        [s, wall] Realtime: how long the last fresh command is held over late or stale ticks
        (a zero-order hold) before the plant flies its own level hold (the watchdog's failsafe
        law, hover thrust) until a fresh command comes; the watchdog still ends the run after
        ``watchdog`` without one. None: 5 control periods (engineering choice: a held torque is
        open loop; held for 0.3 s by a controller behind a loaded CPU it tilted the vehicle past
        90 deg, while a few periods of hold cover a jittery link).
    peer_ready_s : float
        [s, wall] How long to wait for them. Engineering choice 90 s, as ``bench up
        --ready-timeout-s``: a peer loading its JIT cache on a loaded machine takes tens of seconds.
    """

    mode: str = "lockstep"
    watchdog_s: float | None = None
    first_command_s: float = 10.0
    first_command_rt_s: float = 1.0
    failsafe_grace_s: float = 0.5
    deadline_frac: float = 0.8
    resend_s: float = 0.05
    peers: tuple[str, ...] = ("controller",)
    peer_ready_s: float = 90.0
    truth: bool = True
    max_state_age_s: float | None = None
    hold_s: float | None = None
    rt: bool = False

    def __post_init__(self) -> None:
        # a NaN or negative timeout would silently disable the check it sets (issue #14, item 7)
        if self.mode not in ("lockstep", "realtime"):
            raise ValueError(f"PlantNodeConfig.mode={self.mode!r} must be 'lockstep' or 'realtime'")
        timeouts = (
            "watchdog_s", "first_command_s", "first_command_rt_s", "resend_s", "peer_ready_s",
            "max_state_age_s", "hold_s",
        )  # fmt: skip
        for name in timeouts:
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"PlantNodeConfig.{name}={v!r} must be a finite number > 0")
        if not (math.isfinite(self.failsafe_grace_s) and self.failsafe_grace_s >= 0.0):
            raise ValueError(f"PlantNodeConfig.failsafe_grace_s={self.failsafe_grace_s!r} must be >= 0")
        if not 0.0 < self.deadline_frac < 1.0:
            raise ValueError(f"PlantNodeConfig.deadline_frac={self.deadline_frac!r} must be in (0, 1)")

    @property
    def watchdog(self) -> float:
        if self.watchdog_s is not None:
            return self.watchdog_s
        return 0.1 if self.mode == "realtime" else 1.0


@dataclass
class LoopStats:
    """What the plant measured about the loop (written into the outcome's ``loop`` object)."""

    latency_us: list[float] = field(default_factory=list)
    late_commands: int = 0
    stale_commands: int = 0
    missed_deadlines: int = 0
    resent_states: int = 0
    duplicate_commands: int = 0
    level_hold_ticks: int = 0  # realtime ticks flown on the plant's level hold (hold_s expired)
    level_holds: int = 0  # how many times that began
    watchdog_tick: int | None = None
    last_command_tick: int | None = None
    lost_peers: dict[str, float] = field(default_factory=dict)  # node -> run time [s] it was gone

    def as_dict(self, rejects: RejectCounter, dropped: int) -> dict[str, Any]:
        lat = np.asarray(self.latency_us)
        pct = (lambda q: float(np.percentile(lat, q))) if lat.size else (lambda q: None)
        return {
            "latency_p50_us": pct(50),
            "latency_p99_us": pct(99),
            "latency_max_us": float(lat.max()) if lat.size else None,
            "latency_samples": int(lat.size),
            "missed_deadlines": self.missed_deadlines,
            "late_commands": self.late_commands,
            "stale_commands": self.stale_commands,
            "dropped_commands": dropped,
            "rejected": rejects.total,
            "rejected_by_reason": dict(rejects.counts),
            "resent_states": self.resent_states,
            "duplicate_commands": self.duplicate_commands,
            "level_hold_ticks": self.level_hold_ticks,
            "level_holds": self.level_holds,
            "watchdog_tick": self.watchdog_tick,
            "last_command_tick": self.last_command_tick,
            "lost_peers": dict(self.lost_peers),
        }


_Z3 = (0.0, 0.0, 0.0)


def _v3(v: list[float]) -> tuple[float, float, float]:
    return (v[0], v[1], v[2])


class RemoteControllerSide:
    """Stand-in for :class:`sides.sim.LawControllerSide` whose law runs in the controller node.

    Has the attributes ``fly`` reads (``t_ticks``, ``ref``, ``attitude_only``, ``events``) and
    ``step(k, pm) -> Command``. Answers (a command with its observer record) arrive on a Zenoh
    callback, are admitted there (``bus.admit_answer``) and handed over under a lock.
    """

    def __init__(
        self,
        scenario: Scenario,
        session: zenoh.Session,
        topics: VehicleTopics,
        plant: HostedPlantSide,
        control: NodeControl,
        cfg: PlantNodeConfig,
        events: EventPublisher,
    ) -> None:
        self.scenario, self.plant, self.control, self.cfg = scenario, plant, control, cfg
        self.capability = Capability(scenario.capability)
        self.attitude_only = self.capability is Capability.ATTITUDE_ONLY
        self.rates_mode = self.capability is Capability.RATES_THRUST
        dt = 1.0 / scenario.rates.controller_hz
        self.dt = dt
        k_total = int(math.floor(scenario.duration_s * scenario.rates.controller_hz + 1e-9)) + 1
        self.t_ticks = np.arange(k_total, dtype=np.float64) * dt
        self.ref = sample_reference(scenario.reference, self.t_ticks)
        self.events: list[Event] = []
        self._bus_events = events
        self._published_plant_events = 0
        quad = plant.quads[0]
        self.quad = quad
        # the target's own failsafe knows the vehicle it is (its params, not the controller's belief)
        self.failsafe_model = NominalModel(
            mass_kg=quad.mass_kg,
            inertia_kg_m2=(quad.inertia_kg_m2[0], quad.inertia_kg_m2[1], quad.inertia_kg_m2[2]),
            gravity_m_s2=quad.gravity_m_s2,
            hover_thrust_normalized=MPC_THR_HOVER,
        )
        self.max_thrust = pp.max_thrust_n(quad)
        self.limits = command_limits(self.max_thrust, pp.max_torque_nm(quad))
        self.rejects = RejectCounter("plant")
        self.states = StateWindow()
        self.max_state_age_s = cfg.max_state_age_s if cfg.max_state_age_s is not None else dt
        self.hold_s = cfg.hold_s if cfg.hold_s is not None else 5 * dt
        self._level_holding = False
        self._level_event_t = -math.inf
        self.stats = LoopStats()
        self.counters = Counters()
        self.window = LatencyWindow(1000)
        self._cond = threading.Condition()
        #: The command callback's thread follows the loop thread into SCHED_FIFO, one priority
        #: below it, at its first command once the loop thread is FIFO (``follow_loop_thread``).
        self._callback_priority: int | None = None
        self.callback_rt: RtStatus | None = None
        self._cmd: TorqueCommandMsg | RateCommandMsg | None = None
        self._cmd_applied = True
        self._last_cmd_bytes = b""
        self._dropped = 0
        self._last_valid_ns = 0
        self._last_fresh_ns = 0
        self._applied: tuple[TorqueCommandMsg | RateCommandMsg, ObserverMsg | None] | None = None
        self._cmd_obs: ObserverMsg | None = None  # the observer record that came with _cmd
        self._failsafe_since: float | None = None
        self._idle = False
        self._yaw_hold = 0.0
        self._t_now = 0.0
        self._pub_state = session.declare_publisher(
            topics.state, express=True, congestion_control=zenoh.CongestionControl.BLOCK
        )
        # the recorder's copy of every state sent and every framed answer received, in blocks
        self._pub_log = session.declare_publisher(
            topics.log, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._log: list[bytes] = []
        self._log_send = threading.Lock()  # taken before _cond, never inside it
        self._log_states = 0
        self._log_bytes = 0
        self._log_block_ticks = max(1, round(LOG_BLOCK_S / dt))
        self.peer_watch = PeerWatch(session, topics, cfg.peers)
        self._sub_cmd = session.declare_subscriber(topics.cmd, self._on_cmd)
        control.on_arm = self.on_arm

    # -- callbacks (Zenoh threads) ------------------------------------------------------
    def on_arm(self) -> None:
        with self._cond:
            self.states.reset()

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        if self.callback_rt is None and self._callback_priority is not None:
            self.callback_rt = enter_realtime(self._callback_priority)
        data = sample.payload.to_bytes()
        with self._cond:
            if data == self._last_cmd_bytes:  # the answer to a re-sent state: a duplicate, not an attack
                self.stats.duplicate_commands += 1
                return
            try:  # unframed, it cannot go into a log block without breaking the frames after it
                frames = split_frames(data, MAX_ANSWER_FRAMES)
            except RejectError as exc:
                self.rejects.reject(exc)
                return
            # the recorder sees every framed answer, refused or not, as it came, and judges each frame
            self._log.append(data)
            self._log_bytes += len(data)
            full = self._log_bytes >= 2 * LOG_BLOCK_BYTES  # a flood: states' puts send the rest
            answer = admit_frames(frames, self.limits, self.states, self.rejects)
            if answer is not None:
                if not self._cmd_applied:
                    self._dropped += 1
                self._cmd, self._cmd_obs, self._cmd_applied = answer.command, answer.observer, False
                self._last_cmd_bytes = data
                self._last_valid_ns = time.monotonic_ns()
                self._cond.notify_all()
        if full:
            self.flush_log()

    def follow_loop_thread(self, loop_rt: RtStatus) -> None:
        """The loop thread's scheduling is ``loop_rt``: a FIFO loop thread takes the command
        callback's thread along (``nodes/realtime.py``: it holds the GIL the loop thread needs)."""
        if loop_rt.policy == "SCHED_FIFO":
            self._callback_priority = CALLBACK_PRIORITY

    def callback_scheduling(self, loop_rt: RtStatus) -> dict[str, Any]:
        """What the command callback's thread ran at, for the loop object (and why not FIFO)."""
        if self.callback_rt is not None:
            return self.callback_rt.as_dict()
        why = (
            "no command came while the loop flew"
            if loop_rt.policy == "SCHED_FIFO"
            else f"follows the loop thread ({loop_rt.why_not or loop_rt.policy})"
        )
        return {"policy": "SCHED_OTHER", "priority": 0, "why_not": why}

    # -- tick ---------------------------------------------------------------------------
    @property
    def dropped(self) -> int:
        with self._cond:
            return self._dropped

    def _truth(self) -> TruthState | None:
        """Vehicle 0's true state for the recorder, None when off or not finite (every tick:
        one ``tolist`` per array, no numpy reductions, ~5x cheaper than field-wise numpy)."""
        if not self.cfg.truth:
            return None
        x = self.plant.truth()
        p, v, e, w, r = (a[0].tolist() for a in (x.position, x.velocity, x.euler, x.rates, x.rotors))
        if not all(map(math.isfinite, (*p, *v, *e, *w, *r))):
            return None
        info = self.plant.last_info
        sat, wind, dpos, datt = False, _Z3, _Z3, _Z3
        if info is not None:
            sat = bool(info.saturated[0])
            wind, dpos, datt = (
                _v3(a[0].tolist())
                for a in (
                    info.wind_ned_m_s,
                    info.disturbance_accel_ned_m_s2,
                    info.disturbance_ang_accel_rad_s2,
                )
            )
        return TruthState(
            position_ned_m=_v3(p),
            velocity_ned_m_s=_v3(v),
            euler_rad=_v3(e),
            body_rates_rad_s=_v3(w),
            rotor_speed_rad_s=(r[0], r[1], r[2], r[3]),
            rotor_saturated=sat,
            wind_ned_m_s=wind,
            disturbance_position_m_s2=dpos,
            disturbance_attitude_rad_s2=datt,
        )

    def _publish_new_events(self) -> None:
        evs = self.plant.events
        while self._published_plant_events < len(evs):
            self._bus_events.publish_event(evs[self._published_plant_events])
            self._published_plant_events += 1

    def _event(self, t: float, kind: str, message: str) -> None:
        ev = Event(t, kind, message)
        self.events.append(ev)
        self._bus_events.publish_event(ev)

    def _end(self, reason: str) -> None:
        if self.plant.end_reason is None:
            self.plant.end_reason = reason

    def _check_operator(self, t: float) -> bool:
        """A STOP or KILL request ends the run at this tick with motors idle; True if so."""
        st = self.control.state
        if st not in (NodeState.FAULT, NodeState.STOPPED):
            return False
        if self.plant.end_reason is None:
            killed = st is NodeState.FAULT
            self._event(
                t, "killed" if killed else "stopped", "operator " + ("kill: motors cut" if killed else "stop")
            )
            self._end((ExitReason.KILLED if killed else ExitReason.STOPPED).value)
            hook = getattr(self.plant, "on_operator_end", None)
            if hook is not None:  # hardware: disarm / take the vehicle back now
                hook(t, killed)
        self._idle = True
        return True

    def step(self, k: int, pm: PlantMeasurement) -> Command:
        t = float(self.t_ticks[k])
        self._t_now = t
        self.counters.ticks = k + 1
        self._publish_new_events()
        self._watch_peers(t)
        self._check_operator(t)
        if self._idle or self._failsafe_since is not None:
            self._publish_state(k, t, pm)  # the failsafe period is recorded too
            if self._idle:
                return failsafe_command(
                    pm.measurement, self.failsafe_model, self.capability, self._yaw_hold, idle=True
                )
            return self._failsafe(t, pm)
        msg, data = self._publish_state(k, t, pm)
        if self.cfg.mode == "lockstep":
            got = self._wait_lockstep(k, data)
        else:
            got = self._wait_realtime(k)
        if got is None and self._check_operator(t):
            return failsafe_command(
                pm.measurement, self.failsafe_model, self.capability, self._yaw_hold, idle=True
            )
        if got is None:
            waited = (
                (time.monotonic_ns() - self._last_valid_ns) / 1e9 if self._last_valid_ns else float("nan")
            )
            self.stats.watchdog_tick = k
            self._yaw_hold = float(np.nan_to_num(pm.measurement.euler_rad[0, 2]))
            self._event(
                t,
                "watchdog",
                f"no valid command for tick {k} (last command tick {self.stats.last_command_tick}; "
                f"the last admitted answer, for that tick or an older one ({self.stats.stale_commands} "
                f"stale so far), came {waited:.3f} s ago; timeout {self.cfg.watchdog} s): "
                f"failsafe level hold "
                f"with hover thrust for {self.cfg.failsafe_grace_s} s, then motors idle",
            )
            self._failsafe_since = t
            hook = getattr(self.plant, "on_failsafe", None)
            if hook is not None:  # hardware: the target's own failsafe (rig motors cut, vehicle HOLD)
                hook(t, f"watchdog at tick {k}")
            return self._failsafe(t, pm)
        if self.cfg.mode == "realtime" and self._hold_expired(t, pm):
            return failsafe_command(
                pm.measurement, self.failsafe_model, self.capability, self._yaw_hold, idle=False
            )
        cmd, obs = got
        now = time.monotonic_ns()
        lat = (now - msg.t_mono_ns) / 1e3
        if cmd.state_seq == k and cmd.t_mono_ns:  # a controller's answer (a hold record has no stamp)
            self.stats.latency_us.append(lat)
            self.window.add(lat)
        if self.cfg.mode == "realtime" and self.plant.pacer is not None and self.plant.pacer.t0 is not None:
            if time.perf_counter() > self.plant.pacer.target(t) + self.dt:
                self.stats.missed_deadlines += 1
                self.counters.missed_deadlines += 1
        out = command_from_msgs(cmd, obs, max_thrust_n=self.max_thrust)
        if obs is None and self.cfg.mode == "realtime":
            # A held command without its observer record (before the controller's first answer):
            # score the tick against the reference attitude rather than a NaN set-point.
            out = replace(out, euler_sp_rad=self.ref.euler_rad[k : k + 1].copy())
        return out

    def _publish_state(self, k: int, t: float, pm: PlantMeasurement) -> tuple[StateMsg, bytes]:
        """Publish tick ``k``'s state: the measurement only, as a real vehicle's telemetry; the
        truth block goes only into the recorder's log. A controller node never receives the truth
        (no ground-truth side channel on the wire, docs/bus.md), and the state is 134 bytes on
        the link instead of 335."""
        msg = state_msg(k, t, pm, None)
        data = encode(msg)
        with self._cond:  # before the put: its answer may arrive before put() returns
            self.states.published(k, msg.t_mono_ns)
        self._pub_state.put(data)
        # after the put, off the round trip: the recorder's copy with the truth (its answer may be
        # logged first; the recorder joins by tick, each stream in its own order)
        truth = self._truth()
        logged = data if truth is None else encode(replace(msg, truth=truth))
        with self._cond:
            self._log.append(logged)
            self._log_states += 1
            self._log_bytes += len(logged)
            full = self._log_states >= self._log_block_ticks or self._log_bytes >= LOG_BLOCK_BYTES
        if full:
            self.flush_log()
        return msg, data

    def flush_log(self) -> None:
        """Publish the states and answers gathered since the last block (the run's end calls it
        too, before the exit event: the recorder stops shortly after that event). Blocks go out
        in the order they were taken, whichever thread sends them."""
        with self._log_send:
            with self._cond:
                block, self._log, self._log_states, self._log_bytes = self._log, [], 0, 0
            if block:
                self._pub_log.put(b"".join(block))

    def _watch_peers(self, t: float) -> None:
        """A peer whose liveliness token went away: say so now (the recorder's death makes the
        recording partial; the controller's is the watchdog's to act on)."""
        for node in self.peer_watch.lost():
            self.stats.lost_peers.setdefault(node, t)
            what = "the recording is partial from here" if node == "recorder" else "its messages stop"
            self._event(t, "peer_lost", f"node '{node}' is gone (liveliness token withdrawn): {what}")

    def _failsafe(self, t: float, pm: PlantMeasurement) -> Command:
        assert self._failsafe_since is not None
        if t - self._failsafe_since >= self.cfg.failsafe_grace_s - 1e-9:
            self._event(t, "failsafe_idle", "failsafe grace period over: motors idle")
            self._idle = True
            self._end(ExitReason.WATCHDOG.value)
        elif t >= self.t_ticks[-1]:  # the run's last tick, inside the grace period: a run whose end
            self._end(ExitReason.WATCHDOG.value)  # the failsafe flew is never `completed`
        return failsafe_command(
            pm.measurement, self.failsafe_model, self.capability, self._yaw_hold, idle=self._idle
        )

    def _take(self) -> tuple[TorqueCommandMsg | RateCommandMsg, ObserverMsg | None]:
        cmd = self._cmd
        assert cmd is not None
        self._cmd_applied = True
        self.stats.last_command_tick = cmd.state_seq
        return cmd, self._cmd_obs

    def _wait_lockstep(
        self, k: int, data: bytes
    ) -> tuple[TorqueCommandMsg | RateCommandMsg, ObserverMsg | None] | None:
        first = self.stats.last_command_tick is None
        # [s] how long the controller may stay silent; time this thread spent descheduled beyond
        # what it asked to wait does not count (OVERSLEEP_S): the machine stalled, not the link
        budget = self.cfg.first_command_s if first else self.cfg.watchdog
        last = time.monotonic()
        asked = 0.0
        next_resend = last + self.cfg.resend_s

        def ready() -> bool:
            c = self._cmd
            return c is not None and c.state_seq == k

        with self._cond:
            while not ready():
                now = time.monotonic()
                budget -= min(now - last, asked + OVERSLEEP_S)
                last = now
                if budget <= 0.0 or self.control.state in (NodeState.FAULT, NodeState.STOPPED):
                    return None
                if now >= next_resend:
                    self._cond.release()
                    try:
                        self._pub_state.put(data)
                        self.stats.resent_states += 1
                    finally:
                        self._cond.acquire()
                    next_resend = now + self.cfg.resend_s
                asked = max(0.0, min(budget, next_resend - now))
                self._cond.wait(asked)
            return self._take()

    def _wait_realtime(self, k: int) -> tuple[TorqueCommandMsg | RateCommandMsg, ObserverMsg | None] | None:
        pacer = self.plant.pacer
        assert pacer is not None and pacer.t0 is not None
        t = float(self.t_ticks[k])
        apply_at = pacer.target(t) + self.cfg.deadline_frac * self.dt
        with self._cond:
            while True:
                c = self._cmd
                if c is not None and c.state_seq >= k:
                    break
                rest = apply_at - time.perf_counter()
                if rest <= 0:
                    break
                self._cond.wait(rest)
            c = self._cmd
            now_ns = time.monotonic_ns()
            if c is None or c.state_seq < k:
                self.stats.late_commands += 1
                self.counters.late += 1
            if c is not None and not self._cmd_applied:
                if self.states.age_s(c.state_seq, now_ns) <= self.max_state_age_s:
                    self._applied = self._take()
                    self._last_fresh_ns = now_ns
                else:  # computed from a state too old to fly: hold, the watchdog keeps counting
                    self._cmd_applied = True
                    self.stats.stale_commands += 1
            limit = (
                self.cfg.watchdog
                if self._last_fresh_ns
                else max(self.cfg.watchdog, self.cfg.first_command_rt_s)
            )
            if self._since_fresh_s(now_ns) > limit:
                return None
            return self._applied if self._applied is not None else self._hold(k)

    _start_ns = 0

    def _since_fresh_s(self, now_ns: int) -> float:
        """[s, wall] Since the last fresh command was taken (since the start before the first)."""
        return (now_ns - (self._last_fresh_ns or self._start_ns)) / 1e9

    def _hold_expired(self, t: float, pm: PlantMeasurement) -> bool:
        """Realtime: no fresh command for ``hold_s``: fly the level hold this tick (True)."""
        if self._since_fresh_s(time.monotonic_ns()) <= self.hold_s:
            self._level_holding = False
            return False
        self.stats.level_hold_ticks += 1
        if not self._level_holding:
            self._level_holding = True
            self.stats.level_holds += 1
            self._yaw_hold = float(np.nan_to_num(pm.measurement.euler_rad[0, 2]))
            if t - self._level_event_t >= 1.0:  # one event a second at most: a flapping link
                self._level_event_t = t
                self._event(
                    t,
                    "level_hold",
                    f"no fresh command for {self.hold_s:.3f} s: the plant holds the vehicle level "
                    f"until one comes ({self.stats.level_holds} time(s) so far)",
                )
        return True

    def _hold(self, k: int) -> tuple[TorqueCommandMsg | RateCommandMsg, ObserverMsg | None]:
        """Before the first command in realtime: a disarmed record (motors idle would drop the
        vehicle), so hold hover thrust as a level command until the controller answers."""
        hover = TorqueCommandMsg(
            seq=0,
            t_sim_us=0,
            t_mono_ns=0,
            tick=0,
            state_seq=k - 1 if k else 0,
            state_t_mono_ns=0,
            armed=True,
            thrust_n=self.quad.mass_kg * self.quad.gravity_m_s2,
            torque_nm=(0.0, 0.0, 0.0),
        )
        if self.rates_mode:
            return RateCommandMsg(
                seq=0,
                t_sim_us=0,
                t_mono_ns=0,
                tick=0,
                state_seq=hover.state_seq,
                state_t_mono_ns=0,
                armed=True,
                rates_sp_rad_s=(0.0, 0.0, 0.0),
                thrust_normalized=MPC_THR_HOVER,  # the rate loop's hover calibration
            ), None
        return hover, None

    def start_clock(self) -> None:
        self._start_ns = time.monotonic_ns()

    def close(self) -> None:
        self.peer_watch.close()
        for d in (self._sub_cmd, self._pub_state, self._pub_log):
            try:
                undeclare(d)
            except Exception:
                pass


def wait_peers(
    session: zenoh.Session, topics: VehicleTopics, peers: tuple[str, ...], timeout_s: float
) -> dict[str, ControlReplyMsg]:
    """Query each peer's ready key until it answers accepted (or ``timeout_s``).

    A reply on a peer link arrives after the declarations the peer made before it, so its
    subscriptions are known here before the first tick is published.
    """
    out: dict[str, ControlReplyMsg] = {}
    t_end = time.monotonic() + timeout_s
    for peer in peers:
        while True:
            try:
                r = request(session, topics.ready(peer), b"", 0.5)
                if r[0].ok is not None:
                    rep = decode_as(r[0].ok.payload.to_bytes(), ControlReplyMsg)
                    if rep.accepted:
                        out[peer] = rep
                        break
            except BusError:
                pass
            if time.monotonic() > t_end:
                raise TimeoutError(f"peer node '{peer}' never became ready within {timeout_s} s")
            time.sleep(0.02)
    return out


def outcome_record(o: RunOutcome, loop: dict[str, Any], mode: str) -> dict[str, Any]:
    """JSON-able record of a node run: exact metrics (floats round-trip through JSON) + loop."""
    return {
        "scenario": o.scenario.name,
        "controller": o.controller,
        "mode": mode,
        "exit_reasons": o.exit_reasons,
        "exit_times_s": o.exit_times_s.tolist(),
        "metrics": {k: v.tolist() for k, v in o.metrics.items()},
        "sim_s": o.sim_s,
        "wall_s": o.wall_s,
        "rejected_commands": o.rejected_commands,
        "events": [{"t_s": e.t_s, "kind": e.kind, "message": e.message} for e in o.events],
        "loop": loop,
    }


def outcome_from_record(rec: dict[str, Any], scenario: Scenario) -> RunOutcome:
    """Inverse of :func:`outcome_record` (what ``bench up`` prints)."""
    return RunOutcome(
        scenario=scenario,
        controller=rec["controller"],
        n=len(rec["exit_reasons"]),
        exit_reasons=list(rec["exit_reasons"]),
        exit_times_s=np.asarray(rec["exit_times_s"], dtype=np.float64),
        metrics={k: np.asarray(v, dtype=np.float64) for k, v in rec["metrics"].items()},
        sim_s=float(rec["sim_s"]),
        wall_s=float(rec["wall_s"]),
        rejected_commands=int(rec["rejected_commands"]),
        events=[Event(e["t_s"], e["kind"], e["message"]) for e in rec["events"]],
    )


def main(
    conf: zenoh.Config,
    scenario: Scenario,
    *,
    controller: str | None = None,
    vehicle: str = "uav1",
    node: str = "plant",
    cfg: PlantNodeConfig | None = None,
    out: Path | None = None,
    start_timeout_s: float = 120.0,
    autostart: bool = False,
    hardware: HardwareConfig | None = None,
) -> RunOutcome | None:
    """Serve one run of ``scenario`` as the plant node; return its outcome (None if never started).

    Parameters
    ----------
    conf : zenoh.Config
        Session configuration (``nodes.transport.session_config``).
    scenario : Scenario
        The scenario (the controller node loads the same file, overrides and seed).
    controller : str, optional
        Controller name for the outcome's label (the law itself runs in the controller node).
    vehicle, node : str
        Key names (``bench/<vehicle>/...``, node name for ``ctl``/``ready``/``health``).
    cfg : PlantNodeConfig
        Mode, watchdog, failsafe and pacing settings.
    out : Path, optional
        Directory for ``plant_outcome.json``.
    start_timeout_s : float
        [s, wall] How long to wait for ARM + START before giving up.
    autostart : bool
        Arm and start without waiting for control requests (tests and single-node use).
    hardware : targets.hardware.HardwareConfig, optional
        Fly the scenario's rig / flight target through its MAVLink adapter instead of the sim
        (real time only). Connects before READY, arms after START, disarms / lands at the end and
        on every exit path. A refusal writes ``<out>/plant_error.json`` and returns None.
    """
    cfg = cfg or PlantNodeConfig()  # (its __post_init__ checked the mode)
    pacer = Pacer() if cfg.mode == "realtime" else None
    if hardware is not None:
        entry = target_entry(scenario.target)
        problem = entry.problem(scenario, realtime=pacer is not None)
        if problem is not None:
            raise ValueError(problem)
        try:
            link = hold_link(hardware.url)  # one flight per link on this host (targets/link_lock.py)
        except LinkBusy as exc:
            _plant_error(out, "link", str(exc))
            raise
        try:
            try:
                hw_side = entry.hardware_side(scenario, hardware, pacer)
            except HardwareError as exc:
                _plant_error(out, "connect", str(exc))
                raise
            try:
                return _main(
                    conf, scenario, controller, vehicle, node, cfg, out, start_timeout_s, autostart, hw_side
                )
            finally:
                hw_side.close()
        finally:
            link.release()
    return _main(conf, scenario, controller, vehicle, node, cfg, out, start_timeout_s, autostart, None)


def _plant_error(out: Path | None, stage: str, message: str) -> None:
    print(f"[plant] error ({stage}): {message}", flush=True)
    if out is not None:
        write_json(Path(out) / "plant_error.json", {"stage": stage, "error": message})


def _main(
    conf: zenoh.Config,
    scenario: Scenario,
    controller: str | None,
    vehicle: str,
    node: str,
    cfg: PlantNodeConfig,
    out: Path | None,
    start_timeout_s: float,
    autostart: bool,
    hw_side: HardwarePlantSide | None,
) -> RunOutcome | None:
    topics = VehicleTopics(vehicle)
    plant: HostedPlantSide
    if hw_side is not None:
        plant = hw_side
    else:
        plant = target_entry("sim").side(scenario, Pacer() if cfg.mode == "realtime" else None)
    name = controller or scenario.controller
    warm_up_blocks()  # before READY: never inside the paced loop (a first-block stall met the watchdog)
    if hw_side is None:
        warm_up_plant(scenario)  # nor the physics' first compile (a fresh install's cache is empty)
    freeze_heap()  # and no full collection of the start-up heap inside it either
    with zenoh.open(conf) as session:
        control = NodeControl(
            session,
            topics,
            node,
            ready_message=lambda: ready_message(scenario, capability=scenario.capability),
        )
        events = EventPublisher(session, topics, node)
        ctrl = RemoteControllerSide(scenario, session, topics, plant, control, cfg, events)
        confirm_sub = None
        if hw_side is not None:
            hw_side.prompt = lambda kind, text: events.publish(
                max(ctrl._t_now, 0.0), "operator_prompt", f"{kind}: {text}"
            )
            confirm_sub = session.declare_subscriber(
                topics.operator_confirm,
                lambda smp: hw_side.confirm_step(smp.payload.to_bytes()[:32].decode("ascii", "replace")),
            )
        hb = Heartbeat(
            session, topics, node, control, ctrl.counters, ctrl.window, ctrl.rejects, lambda: ctrl._t_now
        )
        try:
            control.set_state(NodeState.READY)
            if autostart:
                control.set_state(NodeState.RUNNING)
            st = control.wait_for({NodeState.RUNNING, NodeState.FAULT, NodeState.STOPPED}, start_timeout_s)
            if st is not NodeState.RUNNING:
                _LOG.warning("plant node: not started (state %s)", st.name)
                return None
            wait_peers(session, topics, cfg.peers, cfg.peer_ready_s)
            if hw_side is not None:
                try:
                    hw_side.pre_run_steps()
                    hw_side.arm()
                except HardwareError as exc:
                    ctrl._publish_new_events()
                    events.publish(0.0, "arm_refused", str(exc))
                    events.publish(0.0, "exit", f"not flown: {exc}", exit_reason="refused")
                    _plant_error(out, "arm", str(exc))
                    publish_outcome(session, topics, node, "error", {"stage": "arm", "error": str(exc)})
                    control.set_state(NodeState.STOPPED)
                    return None
                print(f"[plant] armed: flying {scenario.name} on {scenario.target}", flush=True)
            events.publish(0.0, "start", f"plant node running ({cfg.mode}, watchdog {cfg.watchdog} s)")
            print(f"[plant] running: {scenario.name} ({cfg.mode})", flush=True)
            # the loop thread (this one) only: Zenoh's threads stay SCHED_OTHER and unpinned
            rt = enter_realtime(
                PLANT_PRIORITY,
                cpu=0,
                enabled=cfg.rt and cfg.mode == "realtime" and hw_side is None,
                off_reason=_rt_off_reason(cfg, hw_side is not None),
            )
            print(f"[plant] scheduling: {rt.as_dict()}", flush=True)
            ctrl.follow_loop_thread(rt)
            ctrl.start_clock()
            try:
                outcome = fly(scenario, name, plant, ctrl, record=False)
            finally:
                ctrl.flush_log()  # the last ticks' block, before the exit event (or the error)
            ctrl._watch_peers(float(outcome.exit_times_s[0]))  # a death in the last ticks
            outcome.events.extend(ev for ev in ctrl.events if ev not in outcome.events)
            if hw_side is not None:
                hw_side.finish()
                outcome.events.extend(ev for ev in hw_side.events if ev not in outcome.events)
                outcome.events.sort(key=lambda ev: ev.t_s)
            ctrl._publish_new_events()
            reason = outcome.exit_reasons[0]
            t_end = float(outcome.exit_times_s[0])
            events.publish(t_end, "exit", plant.exit_message(reason), exit_reason=reason)
            loop = ctrl.stats.as_dict(ctrl.rejects, ctrl.dropped)
            loop["rejected"] += control.rejects.total
            loop["mode"] = cfg.mode
            loop["rate_hz"] = scenario.rates.controller_hz
            loop["watchdog_s"] = cfg.watchdog
            loop["scheduling"] = {**rt.as_dict(), "command_callback": ctrl.callback_scheduling(rt)}
            if hw_side is not None:
                loop["hardware"] = hw_side.link_stats(outcome.wall_s)
            outcome.rejected_commands += ctrl.rejects.total
            record = outcome_record(outcome, loop, cfg.mode)
            if out is not None:
                write_json(Path(out) / "plant_outcome.json", record)
            publish_outcome(session, topics, node, "outcome", record)  # for a bench up elsewhere
            outcome_loop[id(outcome)] = loop
            if control.state is NodeState.RUNNING:
                control.set_state(NodeState.STOPPED)
            return outcome
        finally:
            if confirm_sub is not None:
                undeclare(confirm_sub)
            hb.close()
            ctrl.close()
            control.close()


def _rt_off_reason(cfg: PlantNodeConfig, hardware: bool) -> str:
    if cfg.mode != "realtime":
        return "lockstep (no deadline to keep)"
    if hardware:
        return "hardware target (its adapter threads must not wait behind the loop)"
    return "--no-rt"


#: Loop statistics of outcomes returned by :func:`main` in this process (tests read it).
outcome_loop: dict[int, dict[str, Any]] = {}


def build_arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bench node plant", description="the simulated plant as a Zenoh node")
    add_common_args(p, default_node="plant")
    p.add_argument("--controller", help="controller name (label of the outcome; default: the scenario's)")
    p.add_argument(
        "--watchdog-s",
        type=positive_seconds,
        help="[s] command timeout (default: realtime 0.1 sim, the adapter's own on hardware "
        "(rig 0.2, flight 0.3); lockstep 1.0)",
    )
    p.add_argument("--failsafe-grace-s", type=nonnegative_seconds, default=0.5)
    p.add_argument(
        "--max-state-age-s",
        type=positive_seconds,
        help="[s] realtime: a command is flown only while the state it answers is at most this old "
        "(default: one control period)",
    )
    p.add_argument(
        "--hold-s",
        type=positive_seconds,
        help="[s] realtime: hold the last fresh command this long, then the plant's level hold until a "
        "fresh one (default: 5 control periods)",
    )
    p.add_argument(
        "--peers", default="controller", help="comma-separated nodes to await before the first tick"
    )
    p.add_argument("--out", help="directory for plant_outcome.json")
    p.add_argument("--autostart", action="store_true", help="run without waiting for arm/start requests")
    p.add_argument("--no-truth", action="store_true", help="publish no ground truth (recorder gets none)")
    p.add_argument("--target", choices=TARGET_NAMES, default="sim", help="plant: sim or hardware")
    p.add_argument("--mavlink", help="rig: pymavlink URL or serial device; flight: MAVSDK URL")
    p.add_argument("--baud", type=int, default=921600, help="[bit/s] serial baud rate (rig)")
    p.add_argument("--arm", action="store_true", help="hardware: arming authorized (bench up confirms)")
    p.add_argument("--emulated", action="store_true", help="hardware: the other end is a bench emulator")
    p.add_argument("--failsafe-land", action="store_true", help="flight: LAND instead of HOLD on failsafe")
    return p


def cli(argv: list[str] | None = None) -> int:
    """Process entry point; a session that cannot open is one line and exit 1 (``run_node``)."""
    return run_node("bench node plant", lambda: _cli(argv))


def _cli(argv: list[str] | None) -> int:
    args = build_arg_parser().parse_args(argv)
    setup_logging(args.log_level)
    scenario = node_scenario(args, "bench node plant")
    if args.rt and args.mode == "realtime":
        # every thread (the loop, Zenoh's, a hardware adapter's) inherits it: call before any starts
        nice_why_not = raise_priority(LOOP_NICE)
        if nice_why_not:
            print(f"[plant] scheduling: {nice_why_not}", flush=True)
    hardware = None
    entry = target_entry(args.target)
    if entry.hardware:
        problem = entry.problem(scenario, realtime=args.mode == "realtime")
        if problem is not None:
            print(f"[plant] error: {problem}", flush=True)
            return 2
        if not args.mavlink:
            print("[plant] error: --mavlink URL is required for a hardware target", flush=True)
            return 2
        hardware = HardwareConfig(
            url=args.mavlink,
            baud=args.baud,
            arm=args.arm,
            emulated=args.emulated,
            failsafe_land=args.failsafe_land,
        )
        interrupt_on_signals()  # the hardware side's ``finally`` disarms / takes the vehicle back
    watchdog_s = args.watchdog_s
    if watchdog_s is None and args.mode == "realtime":
        watchdog_s = entry.realtime_watchdog_s
    cfg = PlantNodeConfig(
        mode=args.mode,
        watchdog_s=watchdog_s,
        failsafe_grace_s=args.failsafe_grace_s,
        max_state_age_s=args.max_state_age_s,
        hold_s=args.hold_s,
        peers=tuple(p for p in args.peers.split(",") if p),
        truth=not args.no_truth and hardware is None,
        rt=args.rt,
    )
    if args.rt:  # lockstep too: a lockstep tick is a round trip, and its wake-ups are most of it
        hold_cpu_wakeup_latency()  # the loop's scheduling line says whether the kernel took it
    if hardware is not None:
        try:
            o = main(
                node_session(args),
                scenario,
                controller=args.controller,
                vehicle=args.vehicle,
                node=args.node,
                cfg=cfg,
                out=Path(args.out) if args.out else None,
                autostart=args.autostart,
                hardware=hardware,
            )
        except HardwareError:
            return 3
        except KeyboardInterrupt:
            print("[plant] interrupted: disarmed", flush=True)
            return 130
        if o is None:
            return 3
        print(f"[plant] exit: {o.exit_reasons[0]} after {o.sim_s:.3f} s", flush=True)
        return _exit_code(o)
    o = main(
        node_session(args),
        scenario,
        controller=args.controller,
        vehicle=args.vehicle,
        node=args.node,
        cfg=cfg,
        out=Path(args.out) if args.out else None,
        autostart=args.autostart,
    )
    if o is None:
        return 1
    print(f"[plant] exit: {o.exit_reasons[0]} after {o.sim_s:.3f} s simulated", flush=True)
    return _exit_code(o)


def _exit_code(o: RunOutcome) -> int:
    """0 only for a run that flew to its end (as ``bench run``): a watchdog, ground or envelope exit
    is 1, so a script driving ``bench node plant`` sees the failure."""
    return 0 if o.exit_reasons[0] == ExitReason.COMPLETED.value else 1


if TYPE_CHECKING:  # mypy checks that the node's sides satisfy the runner's Protocols
    _plant_side: type[PlantSide] = PacedSimPlantSide
    _controller_side: type[ControllerSide] = RemoteControllerSide


if __name__ == "__main__":
    sys.exit(cli())

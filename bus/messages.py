"""Every message that crosses the bus, as a typed, versioned, immutable record.

Common fields (every message; they live in the 32-byte wire header, see ``docs/bus.md``):

``seq``
    Sender's sequence number for this topic [count], ``0 <= seq < 2**64``, +1 per message.
``t_sim_us``
    Time of the sample on the run's clock [us]: simulation time on the sim plant, time since
    the run started on hardware targets. Signed 64-bit; no special value.
``t_mono_ns``
    Sender's ``time.monotonic_ns()`` when the message was stamped [ns], for latency
    measurement between processes of one machine. ``0 <= t_mono_ns < 2**64``.

Commands also carry ``tick`` (the controller's own control-tick counter, informative) and
the ``state_seq`` / ``state_t_mono_ns`` of the :class:`StateMsg` they answer. A plant admits a
command only if that pair is one of the states it published recently and newer than the one
the last admitted command answered (:class:`bus.validate.StateWindow`), and applies it only
while that state is young enough (one control period by default): a stale, duplicated,
replayed or forged-ahead command is never taken for fresh, and none can lock the real
stream out.

Units are in every field name (``docs/frames.md``): NED world, FRD body, ZYX Euler. Vectors
are tuples of Python floats (``np.asarray(msg.euler_rad)`` gives the array). The meaning of
every special value is given per field; where a field says nothing, NaN and infinity are
forbidden and the codec refuses them both when encoding and when decoding.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from typing import ClassVar

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]


class NodeState(enum.IntEnum):
    """Life-cycle state of a bench node, reported in heartbeats and control replies."""

    #: Process up, not yet able to run (e.g. waiting for the first state message).
    IDLE = 0
    #: Able to run: inputs present, outputs declared; will accept ``ARM``.
    READY = 1
    #: Armed: actuators live, commands are applied; not yet running a scenario.
    ARMED = 2
    #: Running a scenario (the controller ticking / the plant stepping).
    RUNNING = 3
    #: Stopped after a ``STOP`` or the end of a run; can be re-armed.
    STOPPED = 4
    #: A fault or a ``KILL``: actuators off, needs a restart.
    FAULT = 5


class ControlVerb(enum.IntEnum):
    """What a control request (a Zenoh query on ``bench/<vehicle>/ctl/<node>``) asks for."""

    ARM = 1
    DISARM = 2
    START = 3
    STOP = 4
    #: Immediate actuator cut; the node goes to ``FAULT`` and stays there.
    KILL = 5


@dataclass(frozen=True, slots=True, kw_only=True)
class TruthState:
    """Simulator ground truth, carried inside :class:`StateMsg` for the recorder only.

    Present only on the sim target. Controller nodes must ignore it (no ground-truth side
    channel into the controller, STYLE.md section 3). All fields finite.
    """

    position_ned_m: Vec3  # [m]
    velocity_ned_m_s: Vec3  # [m/s]
    euler_rad: Vec3  # [rad] roll, pitch, yaw (ZYX)
    body_rates_rad_s: Vec3  # [rad/s] p, q, r (FRD)
    rotor_speed_rad_s: Vec4  # [rad/s] rotors 1..4
    rotor_saturated: bool  # any rotor at its speed limit this step
    wind_ned_m_s: Vec3  # [m/s] wind velocity
    disturbance_position_m_s2: Vec3  # [m/s^2] injected external acceleration
    disturbance_attitude_rad_s2: Vec3  # [rad/s^2] injected external angular acceleration


@dataclass(frozen=True, slots=True, kw_only=True)
class StateMsg:
    """One vehicle's measured state at one sample (plant / rig / flight adapter -> controller).

    Topic ``bench/<vehicle>/state``.

    Special values:

    - ``position_ned_m``: all three NaN = not measured (attitude-only rig, no position fix
      yet). Partly-NaN vectors are refused.
    - ``velocity_ned_m_s``: all three NaN = not measured (FNHNTSMC reconstructs it with EFESO).
    - ``euler_rad`` and ``body_rates_rad_s``: always finite.
    - ``fresh_xy`` / ``fresh_z``: True iff x, y (GPS) / z (lidar, baro) of ``position_ned_m``
      are a new sample since the previous message (False while a slower source is being held,
      and when the position is NaN). Two flags because the sources run at their own rates and
      the controller's pre-filter must update each axis only on its own samples.
    - ``truth``: ``None`` except on the sim target (see :class:`TruthState`).
    """

    MSG_TYPE: ClassVar[int] = 1
    VERSION: ClassVar[int] = 2  # 2: fresh_position split into fresh_xy, fresh_z

    seq: int
    t_sim_us: int
    t_mono_ns: int
    position_ned_m: Vec3  # [m]
    velocity_ned_m_s: Vec3  # [m/s]
    euler_rad: Vec3  # [rad]
    body_rates_rad_s: Vec3  # [rad/s]
    fresh_xy: bool
    fresh_z: bool
    truth: TruthState | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class TorqueCommandMsg:
    """Thrust + body torques (controller -> sim plant or gimbal rig). Topic ``bench/<vehicle>/cmd``.

    ``armed=False`` means "disarmed": the receiver cuts the motors (or holds the rig's safe
    state) whatever the numbers say; the numbers must still be finite. NaN is never allowed:
    a disarmed or absent command is expressed with ``armed``, not with NaN.
    ``state_seq`` and ``state_t_mono_ns`` are the ``seq`` and ``t_mono_ns`` of the
    :class:`StateMsg` this command was computed from (the plant's freshness check and latency).
    Range limits: :func:`bus.validate.validate_command`.
    """

    MSG_TYPE: ClassVar[int] = 2
    VERSION: ClassVar[int] = 2

    seq: int
    t_sim_us: int
    t_mono_ns: int
    tick: int  # controller tick [count]
    state_seq: int  # seq of the StateMsg used
    state_t_mono_ns: int  # [ns] that StateMsg's t_mono_ns (the plant's clock), echoed
    armed: bool
    thrust_n: float  # u_z [N] along body -z (up), seed eq. 7
    torque_nm: Vec3  # u_phi, u_theta, u_psi [N m] (FRD), seed eqs. 8-9


@dataclass(frozen=True, slots=True, kw_only=True)
class RateCommandMsg:
    """Body-rate set-points + normalized thrust (controller -> flight adapter, PX4 offboard).

    Topic ``bench/<vehicle>/cmd``. ``armed``, ``tick``, ``state_seq`` and ``state_t_mono_ns`` as
    in :class:`TorqueCommandMsg`; no NaN allowed.
    """

    MSG_TYPE: ClassVar[int] = 3
    VERSION: ClassVar[int] = 2

    seq: int
    t_sim_us: int
    t_mono_ns: int
    tick: int  # controller tick [count]
    state_seq: int
    state_t_mono_ns: int  # [ns]
    armed: bool
    rates_sp_rad_s: Vec3  # [rad/s] p, q, r set-point (FRD)
    thrust_normalized: float  # [0, 1] collective thrust, fraction of max


@dataclass(frozen=True, slots=True, kw_only=True)
class ReferenceMsg:
    """The reference the controller tracked at one tick (controller -> recorder/dashboards).

    Sent inside the controller's answer on ``bench/<vehicle>/cmd`` (``bus.admit_answer``).
    Mirrors ``controller.interface.Reference``; all finite (unused parts, e.g. position on the
    attitude-only rig, are sent as zeros).
    """

    MSG_TYPE: ClassVar[int] = 4
    VERSION: ClassVar[int] = 1

    seq: int
    t_sim_us: int
    t_mono_ns: int
    tick: int
    position_ned_m: Vec3  # [m]
    velocity_ned_m_s: Vec3  # [m/s]
    acceleration_ned_m_s2: Vec3  # [m/s^2]
    euler_rad: Vec3  # [rad]
    euler_rate_rad_s: Vec3  # [rad/s]
    euler_accel_rad_s2: Vec3  # [rad/s^2]


@dataclass(frozen=True, slots=True, kw_only=True)
class ObserverMsg:
    """Controller internals at one tick (controller -> recorder/dashboards); never drives actuators.

    Sent inside the controller's answer on ``bench/<vehicle>/cmd`` (``bus.admit_answer``); the
    plant takes its set-point for the run log. NaN in any component = the law has no such
    quantity (e.g. a PID has no sliding variable); infinities are refused.
    """

    MSG_TYPE: ClassVar[int] = 5
    VERSION: ClassVar[int] = 1

    seq: int
    t_sim_us: int
    t_mono_ns: int
    tick: int
    sliding_attitude_rad_s: Vec3  # s_theta, seed eq. 64 (units of e_2^theta)
    sliding_position_m_s: Vec3  # s_xi, position analogue of eq. 64
    disturbance_est_attitude_rad_s2: Vec3  # d_hat_theta^lum (EFESO)
    disturbance_est_position_m_s2: Vec3  # d_hat_xi^lum (EFESO)
    velocity_est_ned_m_s: Vec3  # EFESO velocity estimate [m/s]
    euler_sp_rad: Vec3  # attitude set-point actually used [rad]


@dataclass(frozen=True, slots=True, kw_only=True)
class EventMsg:
    """Something happened (any node -> recorder). Topic ``bench/<vehicle>/event``.

    - ``kind``: 1-32 chars of ``[a-z0-9_]``, e.g. ``arm``, ``disturbance_on``, ``watchdog``, ``exit``.
    - ``message``: human text, UTF-8, at most 1024 bytes; may be empty.
    - ``exit_reason``: non-empty (same alphabet as ``kind``, e.g. ``completed``, ``diverged``,
      ``link_lost``) if and only if ``kind == "exit"``; empty string otherwise.
    """

    MSG_TYPE: ClassVar[int] = 6
    VERSION: ClassVar[int] = 1

    seq: int
    t_sim_us: int
    t_mono_ns: int
    kind: str
    message: str
    exit_reason: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class HealthMsg:
    """Heartbeat of one node (every node, ~2 Hz). Topic ``bench/<vehicle>/health/<node>``.

    Latency statistics are over the node's last reporting window [us], each ``>= 0``;
    NaN = no sample yet. Counters are totals since the node started [count]:
    ``ticks`` (loop iterations), ``missed_deadlines`` (ticks that overran their period),
    ``dropped`` (inputs lost or superseded unread), ``rejected`` (inputs refused by the
    decoder/validator, see :class:`bus.rejects.RejectCounter`).
    """

    MSG_TYPE: ClassVar[int] = 7
    VERSION: ClassVar[int] = 1

    seq: int
    t_sim_us: int
    t_mono_ns: int
    node: str  # node name, bus.topics name rules
    state: NodeState
    latency_p50_us: float
    latency_p99_us: float
    latency_max_us: float
    ticks: int
    missed_deadlines: int
    dropped: int
    rejected: int


@dataclass(frozen=True, slots=True, kw_only=True)
class ControlRequestMsg:
    """Payload of a control query on ``bench/<vehicle>/ctl/<node>`` (operator -> node).

    ``requester`` is informative only (who asks, bus.topics name rules); authorisation is
    the router's access-control list, never this field.
    """

    MSG_TYPE: ClassVar[int] = 8
    VERSION: ClassVar[int] = 1

    seq: int
    t_sim_us: int
    t_mono_ns: int
    verb: ControlVerb
    requester: str


@dataclass(frozen=True, slots=True, kw_only=True)
class ControlReplyMsg:
    """A node's answer to a :class:`ControlRequestMsg` (also used for ``ready`` queries).

    ``accepted`` says whether the node did what was asked; ``state`` is its state after
    handling the request; ``message`` (UTF-8, <= 1024 bytes) explains a refusal.
    """

    MSG_TYPE: ClassVar[int] = 9
    VERSION: ClassVar[int] = 1

    seq: int
    t_sim_us: int
    t_mono_ns: int
    verb: ControlVerb
    accepted: bool
    node: str
    state: NodeState
    message: str = ""


#: Largest UTF-8 byte length of :attr:`OutcomeMsg.record_json` (the body length is a u16).
MAX_RECORD_BYTES = 60_000
#: The kinds of :class:`OutcomeMsg`.
OUTCOME_KINDS = ("outcome", "error")


@dataclass(frozen=True, slots=True, kw_only=True)
class OutcomeMsg:
    """How one run ended, as its plant node wrote it (plant -> ``bench up``), so a plant on
    another host reports back over the bus. Topic ``bench/<vehicle>/outcome/<node>``.

    - ``kind``: ``outcome`` (``record_json`` is the ``plant_outcome.json`` record) or ``error``
      (the ``plant_error.json`` record: ``stage`` and ``error``; nothing was flown).
    - ``record_json``: one JSON object, UTF-8, at most :data:`MAX_RECORD_BYTES`.
    """

    MSG_TYPE: ClassVar[int] = 10
    VERSION: ClassVar[int] = 1

    seq: int
    t_sim_us: int
    t_mono_ns: int
    node: str
    kind: str
    record_json: str


Message = (
    StateMsg
    | TorqueCommandMsg
    | RateCommandMsg
    | ReferenceMsg
    | ObserverMsg
    | EventMsg
    | HealthMsg
    | ControlRequestMsg
    | ControlReplyMsg
    | OutcomeMsg
)
CommandMsg = TorqueCommandMsg | RateCommandMsg

#: Every message class, in wire-type order.
MESSAGE_TYPES: tuple[type[Message], ...] = (
    StateMsg,
    TorqueCommandMsg,
    RateCommandMsg,
    ReferenceMsg,
    ObserverMsg,
    EventMsg,
    HealthMsg,
    ControlRequestMsg,
    ControlReplyMsg,
    OutcomeMsg,
)


def _install_fast_init(cls: type) -> None:
    """Replace a frozen slotted dataclass's ``__init__`` by one that stores through the slots.

    The dataclass-generated ``__init__`` of a frozen class sets every field with
    ``object.__setattr__(self, name, value)`` (a generic attribute look-up per field, ~0.3 us
    each); this one calls each slot's member descriptor directly, which is what that look-up
    ends in. Same keyword-only signature, same defaults, same immutability afterwards (the
    class's ``__setattr__`` still raises ``FrozenInstanceError``); about 2.5x cheaper, which
    matters for the records built and decoded every control tick.
    """
    params: list[str] = []
    body: list[str] = []
    ns: dict[str, object] = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            ns[f"_d_{f.name}"] = f.default
            params.append(f"{f.name}=_d_{f.name}")
        else:
            params.append(f.name)
        ns[f"_s_{f.name}"] = cls.__dict__[f.name].__set__  # the slot's member descriptor
        body.append(f"    _s_{f.name}(self, {f.name})")
    src = f"def __init__(self, *, {', '.join(params)}):\n" + "\n".join(body) + "\n"
    exec(compile(src, f"<bus.messages {cls.__name__}.__init__>", "exec"), ns)
    init = ns["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"  # type: ignore[attr-defined]
    setattr(cls, "__init__", init)  # noqa: B010  # replacing a method: not an instance attribute


for _cls in (TruthState, *MESSAGE_TYPES):
    _install_fast_init(_cls)
del _cls

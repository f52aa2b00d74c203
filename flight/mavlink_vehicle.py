"""PX4-like MAVLink vehicle machinery shared by the flight emulator and the gimbal-rig emulator.

One class, :class:`MavlinkVehicle`, owns everything that is "PX4 on the wire" and nothing that
is physics: the UDP link (pymavlink encoder/decoder, robust to garbage bytes), HEARTBEAT with
PX4 custom modes, COMMAND_ACK for arm / DO_SET_MODE / REQUEST_MESSAGE / SET_MESSAGE_INTERVAL,
AUTOPILOT_VERSION, STATUSTEXT, message streams at requested intervals, and the offboard-loss
failsafe (PX4 ``COM_OF_LOSS_T``). Subclasses add the physics and the set-point handling by
overriding the ``_physics_step`` / ``_on_message`` / ``_check_arm`` / ``_check_mode`` hooks.

Time is simulated: the vehicle advances ``t_s`` by ``dt_s`` per step. ``realtime=True`` paces
the steps to the wall clock (needed when a wall-clock client such as MAVSDK is on the other
end); ``realtime=False`` runs as fast as the CPU allows (lock-step tests).

PX4 references: ``src/modules/commander/px4_custom_mode.h`` (mode encoding),
``src/modules/mavlink/mavlink_receiver.cpp`` (command handling), MAVLink common.xml.
"""

from __future__ import annotations

import enum
import math
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

MAVLinkMessage = Any  # pymavlink message objects are untyped

#: PX4's magic number in param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces (dis)arming.
FORCE_ARM_MAGIC = 21196


class Px4MainMode(enum.IntEnum):
    """PX4 ``PX4_CUSTOM_MAIN_MODE_*`` (px4_custom_mode.h)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class Px4AutoSubMode(enum.IntEnum):
    """PX4 ``PX4_CUSTOM_SUB_MODE_AUTO_*`` (px4_custom_mode.h)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


class FlightMode(enum.Enum):
    """The PX4 flight modes the emulators know, value = (main mode, sub mode)."""

    MANUAL = (Px4MainMode.MANUAL, 0)
    ALTCTL = (Px4MainMode.ALTCTL, 0)
    POSCTL = (Px4MainMode.POSCTL, 0)
    HOLD = (Px4MainMode.AUTO, Px4AutoSubMode.LOITER)
    LAND = (Px4MainMode.AUTO, Px4AutoSubMode.LAND)
    RTL = (Px4MainMode.AUTO, Px4AutoSubMode.RTL)
    TAKEOFF = (Px4MainMode.AUTO, Px4AutoSubMode.TAKEOFF)
    MISSION = (Px4MainMode.AUTO, Px4AutoSubMode.MISSION)
    ACRO = (Px4MainMode.ACRO, 0)
    OFFBOARD = (Px4MainMode.OFFBOARD, 0)
    STABILIZED = (Px4MainMode.STABILIZED, 0)

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT ``custom_mode`` word: ``sub_mode << 24 | main_mode << 16`` (PX4)."""
        main, sub = self.value
        return px4_custom_mode(int(main), int(sub))


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """Encode a PX4 custom mode word (``OFFBOARD`` -> ``0x00060000``, ``HOLD`` -> ``0x03040000``).

    Parameters
    ----------
    main_mode : int
        ``PX4_CUSTOM_MAIN_MODE_*`` [-], 1..8 (px4_custom_mode.h).
    sub_mode : int
        ``PX4_CUSTOM_SUB_MODE_*`` [-], 0 unless ``main_mode`` is AUTO.
    """
    if not (0 <= main_mode <= 255 and 0 <= sub_mode <= 255):
        raise ValueError(f"PX4 main/sub mode out of range: {main_mode}, {sub_mode}")
    return (sub_mode << 24) | (main_mode << 16)


def flight_mode_from_custom(custom_mode: int) -> FlightMode | None:
    """Decode a HEARTBEAT ``custom_mode`` word into a :class:`FlightMode` (None if unknown)."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    return flight_mode_from_main_sub(main, sub)


def flight_mode_from_main_sub(main: int, sub: int) -> FlightMode | None:
    """The :class:`FlightMode` for a DO_SET_MODE (main, sub) pair; sub is ignored unless AUTO."""
    for mode in FlightMode:
        m, s = mode.value
        if int(m) == main and (main != Px4MainMode.AUTO or int(s) == sub):
            return mode
    return None


def px4_sw_version(major: int, minor: int, patch: int, release_type: int = 255) -> int:
    """AUTOPILOT_VERSION ``flight_sw_version`` as PX4 packs it.

    ``major << 24 | minor << 16 | patch << 8 | type``; ``type`` 255 = FIRMWARE_VERSION_TYPE_OFFICIAL
    (PX4 ``src/lib/version/version.c``). PX4 1.11.3 -> ``0x010B03FF``.
    """
    for v in (major, minor, patch, release_type):
        if not 0 <= v <= 255:
            raise ValueError(f"version component {v} outside [0, 255]")
    return (major << 24) | (minor << 16) | (patch << 8) | release_type


def decode_px4_sw_version(flight_sw_version: int) -> tuple[int, int, int]:
    """(major, minor, patch) from an AUTOPILOT_VERSION ``flight_sw_version`` word."""
    return (flight_sw_version >> 24) & 0xFF, (flight_sw_version >> 16) & 0xFF, (flight_sw_version >> 8) & 0xFF


class _DatagramWriter:
    """File-like sink for pymavlink's ``MAVLink.send``: every packet is one UDP datagram."""

    def __init__(self, sock: socket.socket, remote: tuple[str, int]) -> None:
        self.sock = sock
        self.remote = remote

    def write(self, buf: bytes) -> None:
        try:
            self.sock.sendto(buf, self.remote)
        except OSError:
            # Nobody listening yet (ECONNREFUSED on loopback) is normal before the GCS starts.
            pass


class UdpLink:
    """One MAVLink 2 endpoint on a UDP socket, non-blocking, robust to garbage.

    Parameters
    ----------
    remote : tuple[str, int]
        Where to send (the GCS / MAVSDK ``udpin`` port, PX4 SITL default 14540).
    local_port : int
        Local UDP port to bind [-]; 0 lets the OS choose (tests).
    system_id, component_id : int
        Our MAVLink address (PX4 autopilot: 1, 1).
    bind_host : str
        Local address; loopback by default.
    """

    def __init__(
        self,
        remote: tuple[str, int],
        local_port: int = 0,
        system_id: int = 1,
        component_id: int = 1,
        bind_host: str = "127.0.0.1",
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((bind_host, local_port))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(
            _DatagramWriter(self.sock, remote), srcSystem=system_id, srcComponent=component_id
        )
        self.mav.robust_parsing = True
        self.bad_packets = 0
        self.rx_packets = 0

    @property
    def local_port(self) -> int:
        """The bound local UDP port."""
        return int(self.sock.getsockname()[1])

    def poll(self, max_datagrams: int = 256) -> list[MAVLinkMessage]:
        """All complete, CRC-valid messages received since the last call (never raises on junk)."""
        out: list[MAVLinkMessage] = []
        for _ in range(max_datagrams):
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - a decoder bug on junk must never kill the vehicle
                self.bad_packets += 1
                continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    self.bad_packets += 1
                else:
                    self.rx_packets += 1
                    out.append(m)
        return out

    def close(self) -> None:
        """Close the socket (idempotent)."""
        try:
            self.sock.close()
        except OSError:
            pass


@dataclass(frozen=True, slots=True)
class LinkConfig:
    """Where the emulated autopilot talks (PX4 SITL: sends to the GCS port 14540)."""

    #: UDP port of the GCS / MAVSDK instance (``udpin://127.0.0.1:<port>`` on its side).
    remote_port: int
    #: Host of the GCS; loopback only in CI.
    remote_host: str = "127.0.0.1"
    #: Local UDP port of the vehicle; 0 = OS-chosen.
    local_port: int = 0
    #: MAVLink system id (PX4 default MAV_SYS_ID = 1).
    system_id: int = 1
    #: MAVLink component id (MAV_COMP_ID_AUTOPILOT1 = 1).
    component_id: int = 1


@dataclass(slots=True)
class _Stream:
    builder: Callable[[], MAVLinkMessage | None]
    default_interval_s: float  # <= 0 means off by default
    interval_s: float
    next_t_s: float = 0.0


class MavlinkVehicle:
    """Base of the PX4-like emulators: link, modes, commands, streams, pacing.

    Parameters
    ----------
    link : LinkConfig
        Addresses.
    mav_type : int
        HEARTBEAT ``type`` (MAV_TYPE_QUADROTOR = 2 for both the vehicle and the rig airframe).
    firmware_version : tuple[int, int, int]
        PX4 version reported in AUTOPILOT_VERSION (the rig runs PX4 1.11.3).
    dt_s : float
        Simulation step [s]; 0.004 s = PX4's 250 Hz rate loop.
    realtime : bool
        Pace to the wall clock (True) or free-run (False).
    offboard_loss_timeout_s : float
        PX4 ``COM_OF_LOSS_T`` [s], default 0.5 s.
    offboard_loss_mode : FlightMode
        Mode entered on offboard loss (PX4 ``COM_OBL_ACT``; HOLD here, see docs/flight.md).
    initial_mode : FlightMode
        Mode at boot.
    """

    def __init__(
        self,
        link: LinkConfig,
        *,
        mav_type: int = mavlink.MAV_TYPE_QUADROTOR,
        firmware_version: tuple[int, int, int] = (1, 11, 3),
        dt_s: float = 0.004,
        realtime: bool = True,
        offboard_loss_timeout_s: float = 0.5,
        offboard_loss_mode: FlightMode = FlightMode.HOLD,
        initial_mode: FlightMode = FlightMode.HOLD,
    ) -> None:
        if not (1e-4 <= dt_s <= 0.05):
            raise ValueError(f"dt_s={dt_s} outside [1e-4, 0.05] s")
        if not (0.05 <= offboard_loss_timeout_s <= 60.0):
            raise ValueError(f"offboard_loss_timeout_s={offboard_loss_timeout_s} outside [0.05, 60] s")
        self.link_config = link
        self.link = UdpLink(
            (link.remote_host, link.remote_port), link.local_port, link.system_id, link.component_id
        )
        self.mav_type = mav_type
        self.firmware_version = firmware_version
        self.dt_s = dt_s
        self.realtime = realtime
        self.offboard_loss_timeout_s = offboard_loss_timeout_s
        self.offboard_loss_mode = offboard_loss_mode
        self.t_s = 0.0
        self.armed = False
        self.mode = initial_mode
        self.last_setpoint_t_s = -1e9
        self.setpoints_received = 0
        #: (t_s, severity, text) of every STATUSTEXT sent, for tests and post-mortems.
        self.status_log: deque[tuple[float, int, str]] = deque(maxlen=200)
        #: (t_s, old mode, new mode, why) for every mode change.
        self.mode_log: deque[tuple[float, FlightMode, FlightMode, str]] = deque(maxlen=200)
        #: (t_s, text) of requests that raised while being handled (never fatal).
        self.rx_errors: deque[tuple[float, str]] = deque(maxlen=100)
        self.lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._streams: dict[int, _Stream] = {}
        self._on_demand: dict[int, Callable[[], MAVLinkMessage | None]] = {}
        self.add_stream(mavlink.MAVLINK_MSG_ID_HEARTBEAT, self._build_heartbeat, 1.0)
        self.add_stream(mavlink.MAVLINK_MSG_ID_SYS_STATUS, self._build_sys_status, 2.0)
        self.add_on_demand(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, self._build_autopilot_version)

    # ------------------------------------------------------------------ streams
    def add_stream(
        self, msg_id: int, builder: Callable[[], MAVLinkMessage | None], default_rate_hz: float
    ) -> None:
        """Register a periodic message; ``default_rate_hz`` <= 0 means off until requested."""
        interval = 1.0 / default_rate_hz if default_rate_hz > 0 else 0.0
        self._streams[msg_id] = _Stream(builder, interval, interval, 0.0)
        self._on_demand[msg_id] = builder

    def add_on_demand(self, msg_id: int, builder: Callable[[], MAVLinkMessage | None]) -> None:
        """Register a message sent only on MAV_CMD_REQUEST_MESSAGE."""
        self._on_demand[msg_id] = builder

    def stream_interval_s(self, msg_id: int) -> float:
        """Current interval of a stream [s] (0 = off)."""
        return self._streams[msg_id].interval_s

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        stream = self._streams.get(msg_id)
        if stream is None:
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        if interval_us == -1:
            stream.interval_s = 0.0
        elif interval_us == 0:
            stream.interval_s = stream.default_interval_s
        elif interval_us > 0:
            # PX4 caps stream rates at the loop rate; so do we (one message per step at most).
            stream.interval_s = max(interval_us * 1e-6, self.dt_s)
        else:
            return int(mavlink.MAV_RESULT_DENIED)
        stream.next_t_s = self.t_s
        return int(mavlink.MAV_RESULT_ACCEPTED)

    # ------------------------------------------------------------------ helpers
    @property
    def time_boot_ms(self) -> int:
        """Simulated time since boot [ms], as MAVLink ``time_boot_ms``."""
        return int(self.t_s * 1000.0) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        """Simulated time since boot [us]."""
        return int(self.t_s * 1e6)

    def send(self, msg: MAVLinkMessage | None) -> None:
        """Send one message (None is ignored)."""
        if msg is not None:
            self.link.mav.send(msg)

    def status_text(self, severity: int, text: str) -> None:
        """Send a STATUSTEXT (≤ 50 chars, like PX4's single-chunk texts) and log it."""
        self.status_log.append((self.t_s, severity, text))
        self.send(self.link.mav.statustext_encode(severity, text[:50].encode()))

    def set_mode(self, mode: FlightMode, why: str) -> None:
        """Switch mode (no checks) and log it; subclasses react in ``_on_mode_change``."""
        if mode is self.mode:
            return
        old = self.mode
        self.mode = mode
        self.mode_log.append((self.t_s, old, mode, why))
        self._on_mode_change(old, mode)

    def note_setpoint(self) -> None:
        """Record that an offboard set-point arrived now (offboard-loss bookkeeping)."""
        self.last_setpoint_t_s = self.t_s
        self.setpoints_received += 1

    def offboard_signal_ok(self) -> bool:
        """True while set-points arrive faster than the offboard-loss timeout."""
        return (
            self.setpoints_received > 0
            and (self.t_s - self.last_setpoint_t_s) <= self.offboard_loss_timeout_s
        )

    # ------------------------------------------------------------------ hooks
    def _physics_step(self, t_s: float, dt_s: float) -> None:
        """Advance the physics by one step (subclass)."""

    def _on_message(self, msg: MAVLinkMessage) -> None:
        """A message that is not a command (subclass: set-points)."""

    def _check_arm(self) -> str | None:
        """None if arming is allowed, else the refusal reason (subclass: pre-arm checks)."""
        return None

    def _check_disarm(self, forced: bool) -> str | None:
        """None if disarming is allowed, else the reason."""
        return None

    def _check_mode(self, mode: FlightMode) -> str | None:
        """None if ``mode`` may be entered now, else the refusal reason."""
        if mode is FlightMode.OFFBOARD and not self.offboard_signal_ok():
            return "Offboard not available: no setpoints"
        return None

    def _on_mode_change(self, old: FlightMode, new: FlightMode) -> None:
        """Called after every mode change."""

    def _on_arm_change(self, armed: bool) -> None:
        """Called after arming / disarming."""

    def _sensor_bits(self) -> tuple[int, int, int]:
        """SYS_STATUS (present, enabled, health) bitmasks (subclass)."""
        return 0, 0, 0

    def _battery(self) -> tuple[float, float]:
        """(voltage [V], remaining fraction [0, 1])."""
        return 16.8, 1.0

    def _system_status(self) -> int:
        return int(mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY)

    # ------------------------------------------------------------------ builders
    def _build_heartbeat(self) -> MAVLinkMessage:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return self.link.mav.heartbeat_encode(
            self.mav_type,
            mavlink.MAV_AUTOPILOT_PX4,
            base,
            self.mode.custom_mode,
            self._system_status(),
            3,
        )

    def _build_sys_status(self) -> MAVLinkMessage:
        present, enabled, health = self._sensor_bits()
        volt, rem = self._battery()
        return self.link.mav.sys_status_encode(
            present, enabled, health, 200, int(volt * 1000), -1, int(round(rem * 100)), 0, 0, 0, 0, 0, 0
        )

    def _build_autopilot_version(self) -> MAVLinkMessage:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        )
        ver = px4_sw_version(*self.firmware_version)
        zeros8 = [0] * 8
        return self.link.mav.autopilot_version_encode(
            caps, ver, ver, 0, 0, zeros8, zeros8, zeros8, 0, 0, 1, [0] * 18
        )

    # ------------------------------------------------------------------ commands
    def _ack(self, command: int, result: int, msg: MAVLinkMessage) -> None:
        self.send(
            self.link.mav.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _handle_command(self, msg: MAVLinkMessage) -> None:
        cmd = int(msg.command)
        # MAVSDK sends NaN for unused params; read them as 0.
        p = [float(v) if math.isfinite(v) else 0.0 for v in (msg.param1, msg.param2, msg.param3, msg.param4)]
        if msg.target_system not in (0, self.link_config.system_id):
            return
        if msg.target_component not in (0, self.link_config.component_id):
            return
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(cmd, self._command_arm(p[0] > 0.5, int(round(p[1])) == FORCE_ARM_MAGIC), msg)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            self._ack(cmd, self._command_set_mode(int(p[0]), int(p[1]), int(p[2])), msg)
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            self._ack(cmd, self._command_mode(FlightMode.LAND), msg)
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._ack(cmd, int(mavlink.MAV_RESULT_UNSUPPORTED), msg)
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            builder = self._on_demand.get(int(p[0]))
            if builder is None:
                self._ack(cmd, int(mavlink.MAV_RESULT_UNSUPPORTED), msg)
            else:
                self._ack(cmd, int(mavlink.MAV_RESULT_ACCEPTED), msg)
                self.send(builder())
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(cmd, int(mavlink.MAV_RESULT_ACCEPTED), msg)
            self.send(self._build_autopilot_version())
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(cmd, self._set_interval(int(p[0]), float(p[1])), msg)
        else:
            self._ack(cmd, int(mavlink.MAV_RESULT_UNSUPPORTED), msg)

    def _command_arm(self, arm: bool, forced: bool) -> int:
        if arm:
            if self.armed:
                return int(mavlink.MAV_RESULT_ACCEPTED)
            reason = None if forced else self._check_arm()
            if reason is not None:
                # PX4 wording: "Preflight Fail: <check>" then a denied ACK.
                self.status_text(mavlink.MAV_SEVERITY_CRITICAL, f"Preflight Fail: {reason}")
                return int(mavlink.MAV_RESULT_DENIED)
            self.armed = True
            self.status_text(mavlink.MAV_SEVERITY_INFO, "Armed by external command")
            self._on_arm_change(True)
            return int(mavlink.MAV_RESULT_ACCEPTED)
        if not self.armed:
            return int(mavlink.MAV_RESULT_ACCEPTED)
        reason = self._check_disarm(forced)
        if reason is not None:
            self.status_text(mavlink.MAV_SEVERITY_CRITICAL, f"Disarming denied: {reason}")
            return int(mavlink.MAV_RESULT_DENIED)
        self.disarm("Disarmed by external command")
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def disarm(self, why: str) -> None:
        """Disarm now (internal: land detector, kill, watchdog)."""
        if self.armed:
            self.armed = False
            self.status_text(mavlink.MAV_SEVERITY_INFO, why)
            self._on_arm_change(False)

    def _command_set_mode(self, base_mode: int, main: int, sub: int) -> int:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        mode = flight_mode_from_main_sub(main, sub)
        if mode is None:
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        return self._command_mode(mode)

    def _command_mode(self, mode: FlightMode) -> int:
        reason = self._check_mode(mode)
        if reason is not None:
            self.status_text(mavlink.MAV_SEVERITY_CRITICAL, reason)
            return int(mavlink.MAV_RESULT_DENIED)
        self.set_mode(mode, "commanded")
        return int(mavlink.MAV_RESULT_ACCEPTED)

    # ------------------------------------------------------------------ loop
    def _dispatch(self, msg: MAVLinkMessage) -> None:
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._handle_command(msg)
        elif kind == "HEARTBEAT":
            return
        else:
            self._on_message(msg)

    def step(self) -> None:
        """One simulation step: receive, failsafes, physics, streams. Thread-safe."""
        with self.lock:
            for msg in self.link.poll():
                try:
                    self._dispatch(msg)
                except Exception as exc:  # noqa: BLE001 - one malformed request must not kill the vehicle
                    self.rx_errors.append((self.t_s, f"{msg.get_type()}: {exc!r}"))
            if self.mode is FlightMode.OFFBOARD and not self.offboard_signal_ok():
                # PX4: "Failsafe enabled: no offboard" after COM_OF_LOSS_T without set-points.
                self.status_text(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe enabled: no offboard")
                self.set_mode(self.offboard_loss_mode, "offboard loss")
            self._physics_step(self.t_s, self.dt_s)
            self.t_s += self.dt_s
            for stream in self._streams.values():
                if stream.interval_s > 0.0 and self.t_s >= stream.next_t_s:
                    self.send(stream.builder())
                    # Keep the phase, but never try to catch up on more than one period.
                    stream.next_t_s = max(stream.next_t_s + stream.interval_s, self.t_s)

    def run(self, duration_s: float | None = None, speed: float = 1.0) -> None:
        """Step until :meth:`stop` (or ``duration_s`` of simulated time)."""
        if speed <= 0:
            raise ValueError("speed must be > 0")
        t_end = None if duration_s is None else self.t_s + duration_s
        wall0 = time.monotonic() - self.t_s / speed
        while not self._stop.is_set():
            self.step()
            if t_end is not None and self.t_s >= t_end:
                break
            if self.realtime:
                lag = (wall0 + self.t_s / speed) - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
                elif lag < -0.25:
                    wall0 = time.monotonic() - self.t_s / speed  # overloaded: resync, never sprint

    def start(self) -> MavlinkVehicle:
        """Run in a daemon thread; returns self."""
        if self._thread is not None:
            raise RuntimeError("vehicle already started")
        self._stop.clear()
        self._thread = threading.Thread(target=self.run, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread (if any) and close the link. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.link.close()

    def __enter__(self) -> MavlinkVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

"""Gimbal-rig adapter core (pymavlink): torques in N m -> SET_ACTUATOR_CONTROL_TARGET, safely.

Safety is independent of the controller and always on:

* arming only with ``arm(arm=True, confirm=...)`` where ``confirm()`` returns True (an operator);
* joint-angle and body-rate envelope: motors cut (zero controls + disarm) when exceeded;
* watchdog: motors to zero when commands stop for ``watchdog_s`` (a background thread checks);
* throttle ramp after arming; kill / Ctrl-C / every exit path disarm (``with`` + ``close``).

Supported firmware: PX4 <= 1.13 (SET_ACTUATOR_CONTROL_TARGET was removed in PX4 1.14); the
version is read from AUTOPILOT_VERSION at connect and anything newer is refused.
Normalization: :class:`flight.actuators.ActuatorScale` (the emulator uses the same one).
"""

from __future__ import annotations

import enum
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bus.exit import ExitReason
from specs import check_ranges, param

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2 framing, as PX4 speaks it; before mavutil loads
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flight.actuators import ActuatorScale  # noqa: E402
from flight.mavlink_vehicle import (  # noqa: E402
    FORCE_ARM_MAGIC,
    FlightMode,
    decode_px4_sw_version,
    flight_mode_from_custom,
)

FloatArray = NDArray[np.float64]

#: Newest PX4 that still accepts SET_ACTUATOR_CONTROL_TARGET.
MAX_SUPPORTED_PX4 = (1, 13, 255)


#: Messages one :meth:`RigAdapter.poll` takes at most: the safety loop runs its checks between two
#: polls however fast the link delivers (a flood never starves them; the rig streams ~750 a second).
POLL_MAX_MESSAGES = 256


class RigAdapterError(Exception):
    """Base of the rig adapter's errors."""


class RigLinkError(RigAdapterError):
    """No heartbeat / no answer from the rig."""


class UnsupportedFirmware(RigAdapterError):
    """The rig's PX4 is too new (or not PX4) for SET_ACTUATOR_CONTROL_TARGET."""


class ArmNotConfirmed(RigAdapterError):
    """Arming was requested without ``arm=True`` or the confirmation was refused."""


class RigCommandRefused(RigAdapterError):
    """The rig answered a command with a non-accepted COMMAND_ACK."""


class CutReason(enum.Enum):
    """Why the motors were cut (value: a human message); :attr:`run_exit` is what the run reports
    for it (one of :class:`bus.exit.ExitReason`)."""

    WATCHDOG = "commands stopped: watchdog zeroed the motors"
    ANGLE_ENVELOPE = "joint angle envelope exceeded"
    RATE_ENVELOPE = "body-rate envelope exceeded"
    KILL = "kill requested"
    SIGNAL = "interrupted (SIGINT/SIGTERM)"
    CLOSED = "adapter closed"

    @property
    def run_exit(self) -> ExitReason:
        """The run-level exit reason: every cut ends the run as ``motors_cut`` (the cause in its event)."""
        return ExitReason.MOTORS_CUT


@dataclass(frozen=True, slots=True)
class RigLimits:
    """Controller-independent safety limits of the rig (each numeric field a hard trip or bound)."""

    max_angle_deg: float = param(
        25.0,
        doc="|roll|, |pitch| limit (inside the 30 deg mechanical stops of plant.params.RigParams)",
        unit="deg",
        min=0.1,
        max=90.0,
        source="bench choice",
    )
    max_rate_deg_s: float = param(
        250.0, doc="body-rate magnitude limit", unit="deg/s", min=0.1, max=2000.0, source="bench choice"
    )
    watchdog_s: float = param(
        0.2,
        doc="commands older than this zero the motors",
        unit="s",
        min=0.02,
        max=5.0,
        source="bench choice",
    )
    throttle_ramp_s: float = param(
        1.0,
        doc="thrust ramp after arming: normalized thrust is limited to t / ramp_s",
        unit="s",
        min=0.0,
        max=60.0,
        source="bench choice",
    )
    stream_rate_hz: float = param(
        250.0,
        doc="stream rate requested for ATTITUDE / ATTITUDE_QUATERNION / HIGHRES_IMU",
        unit="Hz",
        min=1.0,
        max=1000.0,
        source="bench choice",
    )

    def __post_init__(self) -> None:
        check_ranges(self)


class RigAdapter:
    """Link to the rig's PX4 (udp URL or serial device + baud).

    Parameters
    ----------
    url : str
        pymavlink URL: ``udpin:127.0.0.1:14550`` (the rig sends to us) or ``/dev/ttyACM0``.
    scale : ActuatorScale
        N m -> normalized mapping (``actuator_scale_from_params(RigParams())``).
    limits : RigLimits
    baud : int
        Serial baud rate [bit/s] (ignored for UDP).
    clock : callable
        Monotonic clock [s].
    """

    def __init__(
        self,
        url: str,
        scale: ActuatorScale,
        limits: RigLimits | None = None,
        baud: int = 921600,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.url = url
        self.scale = scale
        self.limits = limits or RigLimits()
        self._clock = clock
        self.conn: Any = mavutil.mavlink_connection(
            url, baud=baud, source_system=245, source_component=190, dialect="common"
        )
        self.conn.mav.robust_parsing = True
        self.lock = threading.RLock()
        self.euler_rad = np.full(3, np.nan)
        self.rates_rad_s = np.full(3, np.nan)
        self.attitude_t_mono = -math.inf
        self.firmware: tuple[int, int, int] | None = None
        self.armed = False
        #: When the last HEARTBEAT of the autopilot arrived (``clock``; PX4 sends them at 1 Hz).
        self.heartbeat_t_mono = -math.inf
        self.mode: FlightMode | None = None
        self.cut_reason: CutReason | None = None
        self.bad_packets = 0
        #: Reads that raised (:meth:`poll`).
        self.read_errors = 0
        #: Messages received per type (telemetry rates for benchmarks and the run's loop record).
        self.rx_counts: dict[str, int] = {}
        self._acks: dict[int, int] = {}
        self._last_cmd_mono = -math.inf
        self._armed_mono = -math.inf
        self._engaged = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._autopilot_version: Any = None

    # ------------------------------------------------------------------ link
    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        self.rx_counts[kind] = self.rx_counts.get(kind, 0) + 1
        if kind == "BAD_DATA":
            self.bad_packets += 1
        elif kind == "ATTITUDE":
            self.euler_rad = np.array([msg.roll, msg.pitch, msg.yaw])
            self.rates_rad_s = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed])
            self.attitude_t_mono = self._clock()
        elif kind == "HIGHRES_IMU":
            self.rates_rad_s = np.array([msg.xgyro, msg.ygyro, msg.zgyro])
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.heartbeat_t_mono = self._clock()
            self.mode = flight_mode_from_custom(msg.custom_mode)
        elif kind == "COMMAND_ACK":
            self._acks[int(msg.command)] = int(msg.result)
        elif kind == "AUTOPILOT_VERSION":
            self._autopilot_version = msg

    def poll(self) -> None:
        """Read what is pending, at most :data:`POLL_MAX_MESSAGES` (never raises).

        A read that raises ends this poll and counts as ``read_errors``: junk the parser chokes
        on, or a link gone bad for good (a serial port unplugged or taken by another program, a
        closed socket: pymavlink raises on every read then). Retrying it at once spun forever:
        ``connect`` never reached its timeout and the safety loop never its checks. The next poll
        tries again; a link that stays dead goes silent, and its heartbeat and attitude age into
        the link-lost path."""
        for _ in range(POLL_MAX_MESSAGES):
            try:
                msg = self.conn.recv_match(blocking=False)
            except Exception:  # noqa: BLE001 - no read error may kill the safety loop
                self.read_errors += 1
                return
            if msg is None:
                return
            with self.lock:
                self._handle(msg)

    def _wait(self, pred: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._thread is None:
                self.poll()
            if pred():
                return True
            time.sleep(0.002)
        return pred()

    def _command(self, cmd: int, *params: float, timeout_s: float = 1.0) -> int:
        p = [*params, *([0.0] * (7 - len(params)))]
        self._acks.pop(cmd, None)
        for _ in range(3):  # MAVLink command protocol: resend on timeout
            self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
            if self._wait(lambda: cmd in self._acks, timeout_s / 3):
                return self._acks.pop(cmd)
        raise RigLinkError(f"no COMMAND_ACK for command {cmd}")

    def connect(self, timeout_s: float = 5.0) -> tuple[int, int, int]:
        """Wait for the heartbeat, check the firmware, request streams; returns the PX4 version."""
        if not self._wait(lambda: self.mode is not None, timeout_s):
            raise RigLinkError(f"no heartbeat on {self.url} within {timeout_s} s")
        self._command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        if not self._wait(lambda: self._autopilot_version is not None, 1.0):
            raise UnsupportedFirmware("no AUTOPILOT_VERSION: cannot check the firmware")
        version = decode_px4_sw_version(int(self._autopilot_version.flight_sw_version))
        if version > MAX_SUPPORTED_PX4 or version < (1, 8, 0):
            raise UnsupportedFirmware(
                f"PX4 {'.'.join(map(str, version))} unsupported: "
                "SET_ACTUATOR_CONTROL_TARGET needs PX4 1.8-1.13"
            )
        self.firmware = version
        interval_us = 1e6 / self.limits.stream_rate_hz
        for msg_id in (
            mavlink.MAVLINK_MSG_ID_ATTITUDE,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
            mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
        ):
            self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), interval_us)
        self._thread = threading.Thread(target=self._safety_loop, name="rig-safety", daemon=True)
        self._thread.start()
        return version

    # ------------------------------------------------------------------ safety
    def _send_controls(self, c: ArrayLike) -> None:
        controls = [float(v) for v in np.asarray(c, dtype=float)] + [0.0] * 4
        self.conn.mav.set_actuator_control_target_send(int(self._clock() * 1e6), 0, 1, 1, controls[:8])

    def _cut(self, reason: CutReason) -> None:
        with self.lock:
            if self.cut_reason is None:
                self.cut_reason = reason
            self._engaged = False
            self._send_controls(np.zeros(4))
            self.conn.mav.command_long_send(
                1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0.0, float(FORCE_ARM_MAGIC), 0, 0, 0, 0, 0
            )

    def _check(self, now: float) -> CutReason | None:
        lim = self.limits
        if now - self._last_cmd_mono > lim.watchdog_s:
            return CutReason.WATCHDOG
        e, w = self.euler_rad, self.rates_rad_s
        if np.all(np.isfinite(e[:2])) and math.degrees(float(np.max(np.abs(e[:2])))) > lim.max_angle_deg:
            return CutReason.ANGLE_ENVELOPE
        if np.all(np.isfinite(w)) and math.degrees(float(np.linalg.norm(w))) > lim.max_rate_deg_s:
            return CutReason.RATE_ENVELOPE
        return None

    def _safety_loop(self) -> None:
        while not self._stop.is_set():
            self.poll()
            with self.lock:
                if self._engaged:
                    reason = self._check(self._clock())
                    if reason is not None:
                        self._cut(reason)
            time.sleep(0.002)

    # ------------------------------------------------------------------ control
    def arm(self, *, arm: bool, confirm: Callable[[], bool]) -> None:
        """Arm and enter OFFBOARD with zero controls; needs ``arm=True`` and ``confirm()`` True."""
        if arm is not True or not confirm():
            raise ArmNotConfirmed("arming needs arm=True and a positive confirmation")
        if self.firmware is None:
            raise RigLinkError("connect() first")
        with self.lock:
            self.cut_reason = None
            self._last_cmd_mono = self._clock()
        for _ in range(5):  # PX4 needs set-points streaming before OFFBOARD
            self._send_controls(np.zeros(4))
            time.sleep(0.02)
        res = self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if res != mavlink.MAV_RESULT_ACCEPTED:
            raise RigCommandRefused(f"arm refused (MAV_RESULT {res})")
        self._send_controls(np.zeros(4))
        main, sub = FlightMode.OFFBOARD.value
        res = self._command(
            mavlink.MAV_CMD_DO_SET_MODE,
            float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(main),
            float(sub),
        )
        if res != mavlink.MAV_RESULT_ACCEPTED:
            self.disarm()
            raise RigCommandRefused(f"offboard refused (MAV_RESULT {res})")
        with self.lock:
            self._armed_mono = self._clock()
            self._last_cmd_mono = self._clock()
            self._engaged = True

    def send_torque(self, torque_nm: ArrayLike, thrust_normalized: float, t_mono: float) -> FloatArray:
        """Send one command; returns the normalized controls actually sent (zeros if cut).

        Parameters
        ----------
        torque_nm : (3,) u_phi, u_theta, u_psi [N m] (FRD).
        thrust_normalized : [0, 1] collective (ramped after arming).
        t_mono : when the controller computed it, on ``clock`` [s] (stale commands are dropped).
        """
        with self.lock:
            if not self._engaged:
                return np.zeros(4)
            now = self._clock()
            if now - t_mono > self.limits.watchdog_s:
                return np.zeros(4)  # stale: the watchdog will cut if nothing fresh follows
            try:
                tn = self.scale.normalize_torque(torque_nm)
                th = self.scale_thrust(thrust_normalized, now)
            except ValueError:
                return np.zeros(4)
            c = np.array([tn[0], tn[1], tn[2], th])
            self._send_controls(c)
            self._last_cmd_mono = now
            return c

    def scale_thrust(self, thrust_normalized: float, now: float) -> float:
        """Clip to [0, 1] and apply the post-arming ramp."""
        if not math.isfinite(thrust_normalized):
            raise ValueError("thrust must be finite")
        ramp = (
            1.0
            if self.limits.throttle_ramp_s == 0
            else min(1.0, (now - self._armed_mono) / self.limits.throttle_ramp_s)
        )
        return float(np.clip(thrust_normalized, 0.0, 1.0) * max(ramp, 0.0))

    def mark_run_start(self) -> None:
        """Tell an *emulated* rig that the bench run starts now (``MAV_CMD_USER_1``, param1 = 1).

        The emulator then releases the rig from its initial attitude and runs the scenario's
        disturbances on the run clock (``gimbal_rig.emulator``). Not for a real PX4 (it answers
        UNSUPPORTED); raises :class:`RigCommandRefused` if the emulator does not accept it.
        """
        res = self._command(31010, 1.0)
        if res != mavlink.MAV_RESULT_ACCEPTED:
            raise RigCommandRefused(f"run-start marker refused (MAV_RESULT {res})")

    def kill(self) -> None:
        """Motors to zero and force-disarm now."""
        self._cut(CutReason.KILL)

    def disarm(self) -> None:
        """Zero the motors and disarm (forced: the rig is on its joint, never in the air)."""
        with self.lock:
            self._engaged = False
            self._send_controls(np.zeros(4))
        self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, float(FORCE_ARM_MAGIC))

    def install_signal_handlers(self) -> None:
        """SIGINT / SIGTERM cut the motors and disarm (main thread only)."""

        def _handler(signum: int, frame: object) -> None:
            self._cut(CutReason.SIGNAL)
            raise KeyboardInterrupt

        signal.signal(signal.SIGINT, _handler)
        signal.signal(signal.SIGTERM, _handler)

    def close(self) -> None:
        """Every exit path: motors off, disarm, stop the safety thread, close the link."""
        try:
            self._cut(CutReason.CLOSED)
        finally:
            self._stop.set()
            if self._thread is not None:
                self._thread.join(timeout=2.0)
                self._thread = None
            self.conn.close()

    def __enter__(self) -> RigAdapter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

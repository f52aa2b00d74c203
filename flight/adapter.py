"""Flight adapter core: the bench's side of a PX4 vehicle, over MAVSDK 4.x (asyncio API).

The adapter connects, runs the pre-flight checks, arms, streams body-rate + thrust set-points
in OFFBOARD (``set_attitude_rate``: deg/s and thrust in [0, 1], as MAVSDK wants them), and
publishes the vehicle state through a caller-provided callback (the Zenoh node wraps this).

The failsafe belongs to the bench, not to PX4: MAVSDK re-sends the last set-point at 20 Hz on
its own, so PX4's offboard-loss failsafe never fires when *our* controller dies. The adapter
therefore watches the controller's command ticks (:meth:`FlightAdapter.submit`) and, when they
stop or go stale for longer than ``SafetyLimits.command_timeout_s``, stops offboard and
commands HOLD (or LAND). The same happens on a tilt / rate envelope breach, a geofence breach,
low battery, SIGINT / SIGTERM, and on every exit path (``async with`` / :meth:`close`).

``set_actuator_control`` is *not* the flight path: in mavsdk 4.1 only its first message goes
out when it is called at >= 20 Hz (see docs/flight.md).
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Awaitable, Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, ParamSpec, TypeVar

import numpy as np
from numpy.typing import NDArray

from bus.exit import ExitReason
from specs import check_ranges, param

FloatArray = NDArray[np.float64]


def _deg3(r: FloatArray) -> tuple[float, float, float]:
    d = np.degrees(r)
    return float(d[0]), float(d[1]), float(d[2])


class FlightAdapterError(Exception):
    """Base of every error the flight adapter raises."""


class LinkError(FlightAdapterError):
    """No autopilot found / connection lost."""


class PreflightError(FlightAdapterError):
    """Pre-flight checks failed; ``problems`` lists each failed check in words."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("preflight failed: " + "; ".join(problems))
        self.problems = problems


class ArmRefused(FlightAdapterError):
    """The vehicle refused to arm; ``reason`` is PX4's STATUSTEXT (or the MAVSDK result)."""

    def __init__(self, result: str, reason: str) -> None:
        super().__init__(f"arming refused ({result}): {reason}")
        self.result = result
        self.reason = reason


class OffboardRefused(FlightAdapterError):
    """The vehicle refused OFFBOARD; ``reason`` is PX4's STATUSTEXT (or the MAVSDK result)."""

    def __init__(self, result: str, reason: str) -> None:
        super().__init__(f"offboard refused ({result}): {reason}")
        self.result = result
        self.reason = reason


class CommandRejected(FlightAdapterError, ValueError):
    """A submitted command is malformed (non-finite, wrong shape); it was not forwarded."""


class FailsafeAction(enum.Enum):
    """What the bench commands when it takes the vehicle back from the controller."""

    HOLD = "hold"
    LAND = "land"


class OffboardEnd(enum.Enum):
    """Why an offboard session ended (value: a human message); :attr:`run_exit` is what the run
    reports for it (one of :class:`bus.exit.ExitReason`)."""

    COMPLETED = "completed: offboard stopped by the caller"
    COMMAND_STALE = "controller commands stopped or went stale"
    TILT_ENVELOPE = "tilt envelope exceeded"
    RATE_ENVELOPE = "body-rate envelope exceeded"
    GEOFENCE = "geofence breached"
    ENVELOPE = "the bench's scenario envelope was left (tilt, rate, off track)"
    LINK_LOST = "no attitude telemetry from the vehicle within the link timeout"
    LOW_BATTERY = "battery below the minimum"
    VEHICLE_LEFT_OFFBOARD = "the vehicle left offboard on its own"
    SIGNAL = "interrupted (SIGINT/SIGTERM)"
    ADAPTER_CLOSED = "adapter closed while flying offboard"
    ERROR = "adapter error"

    @property
    def run_exit(self) -> ExitReason:
        """The run-level exit reason: the bench took the vehicle back (HOLD/LAND) unless completed."""
        if self is OffboardEnd.LINK_LOST:
            return ExitReason.LINK_LOST
        return ExitReason.COMPLETED if self is OffboardEnd.COMPLETED else ExitReason.FAILSAFE


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """The bench-owned envelope of a flight (every numeric field is a hard trip)."""

    command_timeout_s: float = param(
        0.3,
        doc="controller commands older than this (by their t_mono), or missing this long, trip",
        unit="s",
        min=0.02,
        max=5.0,
        source="bench choice (PX4 COM_OF_LOSS_T is 1 s)",
    )
    max_tilt_deg: float = param(
        45.0,
        doc="tilt (body z to vertical) limit",
        unit="deg",
        min=5.0,
        max=90.0,
        source="PX4 MPC_TILTMAX_AIR",
    )
    max_rate_deg_s: float = param(
        300.0,
        doc="measured body-rate magnitude limit; commands are clipped to it too",
        unit="deg/s",
        min=10.0,
        max=2000.0,
        source="bench choice",
    )
    geofence_radius_m: float = param(
        50.0,
        doc="horizontal geofence radius around the local NED origin (PX4: EKF origin = home)",
        unit="m",
        min=0.1,
        max=1e5,
        source="bench choice",
    )
    geofence_max_altitude_m: float = param(
        30.0, doc="maximum altitude above the local origin", unit="m", min=0.1, max=1e4, source="bench choice"
    )
    min_battery_fraction: float = param(
        0.2,
        doc="minimum battery state of charge; below it trips (and fails preflight)",
        min=0.0,
        max=0.99,
        source="bench choice",
    )
    link_timeout_s: float = param(
        0.5,
        doc="attitude telemetry older than this while offboard is a lost link (MAVSDK streams it "
        "at 50 Hz here, 25 periods)",
        unit="s",
        min=0.05,
        max=10.0,
        source="bench choice (PX4 COM_OF_LOSS_T = 1 s is the vehicle's own offboard-loss timeout)",
    )
    take_back_timeout_s: float = param(
        2.0,
        doc="how long a take-back (HOLD / LAND) may wait for the vehicle's acknowledgement",
        unit="s",
        min=0.1,
        max=30.0,
        source="bench choice",
    )
    failsafe_action: FailsafeAction = param(FailsafeAction.HOLD, doc="what to command on a trip")

    def __post_init__(self) -> None:
        check_ranges(self)


#: [s] How long :meth:`FlightAdapter.close` waits for the MAVSDK calls still running in its worker
#: threads before it destroys MAVSDK. Each ends within MAVSDK's own command timeout (an unanswered
#: command is sent 4 times 0.5 s apart: 2 s); destroying it under one drops that command unanswered.
CALL_DRAIN_S = 5.0

_P = ParamSpec("_P")
_R = TypeVar("_R")


class CallPool(ThreadPoolExecutor):
    """The adapter loop's default executor: MAVSDK's asyncio API runs every blocking C call (a
    set-point, a mode change, an action) in one of its threads, and this pool knows which are running.

    Why it must: ``Mavsdk.destroy`` drops a pending command without ever answering it, so a thread
    still waiting on that answer waits forever, and Python joins every executor thread at exit: the
    plant node wrote its outcome and then never exited (once in CI, after a vanished vehicle: the
    take-back's HOLD went out as its 2 s timeout fired, and the run's teardown destroyed MAVSDK under
    it). :meth:`FlightAdapter.close` waits for :meth:`running` to drain first.
    """

    def __init__(self) -> None:
        super().__init__(thread_name_prefix="mavsdk-call")
        self._lock = threading.Lock()
        self._running: set[Future[Any]] = set()

    def submit(self, fn: Callable[_P, _R], /, *args: _P.args, **kwargs: _P.kwargs) -> Future[_R]:
        fut = super().submit(fn, *args, **kwargs)
        with self._lock:
            self._running.add(fut)
        fut.add_done_callback(self._forget)  # at once if it is already done
        return fut

    def _forget(self, fut: Future[Any]) -> None:
        with self._lock:
            self._running.discard(fut)

    def running(self) -> list[Future[Any]]:
        """The calls submitted and not yet finished (queued or in a thread)."""
        with self._lock:
            return list(self._running)


@dataclass(frozen=True, slots=True)
class HealthReport:
    """MAVSDK ``telemetry.health()`` plus battery, with the failed checks in words."""

    local_position_ok: bool
    global_position_ok: bool
    home_position_ok: bool
    armable: bool
    gyro_ok: bool
    accel_ok: bool
    mag_ok: bool
    battery_fraction: float

    def problems(self, min_battery_fraction: float) -> list[str]:
        """Failed checks, empty when ready to fly."""
        out = []
        for ok, what in (
            (self.local_position_ok, "local position not ok"),
            (self.global_position_ok, "global position not ok"),
            (self.home_position_ok, "home position not set"),
            (self.armable, "vehicle reports not armable (pre-arm checks failing)"),
        ):
            if not ok:
                out.append(what)
        if not (self.battery_fraction >= min_battery_fraction):
            out.append(f"battery {self.battery_fraction:.0%} below {min_battery_fraction:.0%}")
        return out


@dataclass(frozen=True, slots=True)
class VehicleTelemetry:
    """One snapshot of the vehicle state, as the adapter publishes it (NaN = not yet received)."""

    t_mono_s: float  # [s] time.monotonic() at publication
    position_ned_m: FloatArray  # (3,) local NED [m]
    velocity_ned_m_s: FloatArray  # (3,) [m/s]
    euler_rad: FloatArray  # (3,) roll, pitch, yaw [rad]
    body_rates_rad_s: FloatArray  # (3,) p, q, r [rad/s] (FRD)
    battery_fraction: float  # [0, 1]
    battery_voltage_v: float  # [V]
    flight_mode: str  # MAVSDK FlightMode name ("OFFBOARD", "HOLD", ...)
    armed: bool
    in_air: bool
    health_ok: bool  # all MAVSDK health flags true


@dataclass(slots=True)
class _State:
    position: FloatArray = field(default_factory=lambda: np.full(3, np.nan))
    velocity: FloatArray = field(default_factory=lambda: np.full(3, np.nan))
    euler: FloatArray = field(default_factory=lambda: np.full(3, np.nan))
    rates: FloatArray = field(default_factory=lambda: np.full(3, np.nan))
    battery_fraction: float = math.nan
    battery_voltage: float = math.nan
    flight_mode: str = "UNKNOWN"
    armed: bool = False
    in_air: bool = False
    health: Any = None


class FlightAdapter:
    """The bench's connection to one PX4 vehicle.

    Parameters
    ----------
    url : str
        MAVSDK connection URL; PX4 SITL and the emulator send to ``udpin://127.0.0.1:14540``.
    limits : SafetyLimits
        The envelope the adapter enforces.
    publish : callable, optional
        ``publish(VehicleTelemetry)`` on every attitude / position update (the Zenoh node).
    on_event : callable, optional
        ``on_event(kind, message)`` for arm, offboard, failsafe, exit events.
    clock : callable
        Monotonic clock [s] used for command staleness (``time.monotonic``).

    Examples
    --------
    >>> async def fly():  # doctest: +SKIP
    ...     async with FlightAdapter("udpin://127.0.0.1:14540") as fa:
    ...         await fa.connect(); await fa.preflight(); await fa.arm()
    ...         await fa.start_offboard(thrust=0.5)
    ...         fa.submit(0, np.zeros(3), 0.5, time.monotonic())
    """

    def __init__(
        self,
        url: str = "udpin://127.0.0.1:14540",
        limits: SafetyLimits | None = None,
        publish: Callable[[VehicleTelemetry], None] | None = None,
        on_event: Callable[[str, str], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.url = url
        self.limits = limits or SafetyLimits()
        self._publish = publish
        self._on_event = on_event
        self._clock = clock
        self._mavsdk: Any = None
        self._system: Any = None
        self._telemetry: Any = None
        self._action: Any = None
        self._offboard: Any = None
        self._tasks: list[asyncio.Task[None]] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pool: CallPool | None = None
        self.state = _State()
        #: Recent STATUSTEXTs (t_mono, text), newest last: the vehicle's refusal reasons.
        self.status_texts: deque[tuple[float, str]] = deque(maxlen=50)
        #: Update counts per telemetry stream (rates for benchmarks).
        self.update_counts: dict[str, int] = {}
        self.offboard_engaged = False
        self.exit_reason: OffboardEnd | None = None
        self.failsafe_done = asyncio.Event()
        self._cmd_lock = threading.Lock()
        self._cmd: tuple[int, FloatArray, float, float] | None = None
        self._cmd_sent_tick = -1
        self._last_tick = -1
        self._cmd_event: asyncio.Event | None = None
        self.commands_sent = 0
        self.commands_rejected = 0
        self._failsafe_task: asyncio.Task[None] | None = None
        self._last_offboard_seen_mono = -math.inf
        self._last_attitude_mono = -math.inf

    # ------------------------------------------------------------------ lifecycle
    async def connect(self, timeout_s: float = 10.0) -> None:
        """Open MAVSDK, wait for the autopilot, start telemetry; raises :class:`LinkError`."""
        # lazy: mavsdk loads libcmavsdk through ctypes; only a connected adapter needs it
        from mavsdk import ComponentType
        from mavsdk.asyncio import Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self._loop = asyncio.get_running_loop()
        self._pool = CallPool()  # before the first MAVSDK call: every one of them runs in it
        self._loop.set_default_executor(self._pool)
        self._cmd_event = asyncio.Event()
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await self._mavsdk.add_any_connection(self.url)
        except Exception as exc:
            raise LinkError(f"cannot open {self.url}: {exc}") from exc
        system = await self._mavsdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise LinkError(f"no autopilot heartbeat on {self.url} within {timeout_s} s")
        self._system = system
        self._telemetry = TelemetryAsync(system)
        self._action = ActionAsync(system)
        self._offboard = OffboardAsync(system)
        for name, rate in (
            ("set_rate_position_velocity_ned", 50.0),
            ("set_rate_attitude_euler", 50.0),
            ("set_rate_attitude_quaternion", 50.0),
            ("set_rate_battery", 2.0),
        ):
            with contextlib.suppress(Exception):  # a vehicle may refuse a rate; defaults stay
                await getattr(self._telemetry, name)(rate)
        self._spawn(self._watch_position())
        self._spawn(self._watch_attitude())
        self._spawn(self._watch_rates())
        self._spawn(self._watch("subscribe_battery", self._on_battery))
        self._spawn(self._watch("subscribe_flight_mode", self._on_flight_mode))
        self._spawn(self._watch("subscribe_armed", self._on_armed))
        self._spawn(self._watch("subscribe_in_air", self._on_in_air))
        self._spawn(self._watch("subscribe_health", self._on_health))
        self._spawn(self._watch("subscribe_status_text", self._on_status_text))
        self._spawn(self._sender())
        self._spawn(self._monitor())

    def _spawn(self, coro: Awaitable[None]) -> None:
        self._tasks.append(asyncio.ensure_future(coro))

    async def close(self) -> None:
        """Exit path: take the vehicle back if still offboard, then release MAVSDK. Idempotent."""
        try:
            if self.offboard_engaged:
                await self._failsafe(OffboardEnd.ADAPTER_CLOSED)
        finally:
            for t in self._tasks:
                t.cancel()
            for t in self._tasks:
                with contextlib.suppress(BaseException):
                    await t
            self._tasks.clear()
            if self._mavsdk is not None:
                still = await self._drain_calls(CALL_DRAIN_S)
                if still:  # destroying MAVSDK under them would leave their threads waiting forever
                    self._event(
                        "mavsdk_not_released",
                        f"{still} MAVSDK call(s) still running {CALL_DRAIN_S} s after the run: "
                        "MAVSDK is left to the process's exit, not destroyed under them",
                    )
                else:
                    self._mavsdk.destroy()
                self._mavsdk = None
            if self._pool is not None:
                self._pool.shutdown(wait=False)
                self._pool = None

    async def _drain_calls(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` for the MAVSDK calls still running (a cancelled await leaves
        its call running: a thread cannot be cancelled); the number still running then."""
        running = self._pool.running() if self._pool is not None else []
        if not running:
            return 0
        _, pending = await asyncio.wait([asyncio.wrap_future(f) for f in running], timeout=timeout_s)
        return len(pending)

    async def __aenter__(self) -> FlightAdapter:
        return self

    async def __aexit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc is not None and self.offboard_engaged:
            with contextlib.suppress(Exception):
                await self._failsafe(OffboardEnd.ERROR)
        await self.close()

    def install_signal_handlers(self) -> None:
        """SIGINT / SIGTERM -> failsafe (call from the main thread's running loop)."""
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.trip, OffboardEnd.SIGNAL)

    # ------------------------------------------------------------------ telemetry
    def _count(self, name: str) -> None:
        self.update_counts[name] = self.update_counts.get(name, 0) + 1

    async def _watch(self, method: str, handler: Callable[[Any], None]) -> None:
        async for item in getattr(self._telemetry, method)():
            self._count(method)
            handler(item)

    async def _watch_position(self) -> None:
        async for pv in self._telemetry.subscribe_position_velocity_ned():
            self._count("position_velocity_ned")
            p, v = pv.position, pv.velocity
            self.state.position = np.array([p.north_m, p.east_m, p.down_m])
            self.state.velocity = np.array([v.north_m_s, v.east_m_s, v.down_m_s])
            self._emit()

    async def _watch_attitude(self) -> None:
        async for e in self._telemetry.subscribe_attitude_euler():
            self._count("attitude_euler")
            self._last_attitude_mono = self._clock()
            self.state.euler = np.radians([e.roll_deg, e.pitch_deg, e.yaw_deg])
            self._emit()

    async def _watch_rates(self) -> None:
        async for w in self._telemetry.subscribe_attitude_angular_velocity_body():
            self._count("angular_velocity_body")
            self.state.rates = np.array([w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s])

    def _on_battery(self, b: Any) -> None:
        self.state.battery_fraction = float(b.remaining_percent) / 100.0
        self.state.battery_voltage = float(b.voltage_v)

    def _on_flight_mode(self, m: Any) -> None:
        self.state.flight_mode = m.name
        if m.name == "OFFBOARD":
            self._last_offboard_seen_mono = self._clock()

    def _on_armed(self, a: bool) -> None:
        self.state.armed = bool(a)

    def _on_in_air(self, a: bool) -> None:
        self.state.in_air = bool(a)

    def _on_health(self, h: Any) -> None:
        self.state.health = h

    def _on_status_text(self, s: Any) -> None:
        self.status_texts.append((self._clock(), str(s.text)))

    def snapshot(self) -> VehicleTelemetry:
        """The latest vehicle state."""
        s = self.state
        h = s.health
        health_ok = h is not None and all(
            (
                h.is_local_position_ok,
                h.is_global_position_ok,
                h.is_home_position_ok,
                h.is_armable or s.armed,
            )
        )
        return VehicleTelemetry(
            self._clock(),
            s.position.copy(),
            s.velocity.copy(),
            s.euler.copy(),
            s.rates.copy(),
            s.battery_fraction,
            s.battery_voltage,
            s.flight_mode,
            s.armed,
            s.in_air,
            bool(health_ok),
        )

    def _emit(self) -> None:
        if self._publish is not None:
            self._publish(self.snapshot())

    def _event(self, kind: str, message: str) -> None:
        if self._on_event is not None:
            self._on_event(kind, message)

    async def wait_for(self, predicate: Callable[[FlightAdapter], bool], timeout_s: float) -> bool:
        """Poll ``predicate(self)`` every 20 ms until true (True) or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate(self):
                return True
            await asyncio.sleep(0.02)
        return predicate(self)

    # ------------------------------------------------------------------ preflight / arm
    def _require_link(self) -> None:
        if self._telemetry is None:
            raise LinkError("not connected: call connect() first")

    async def preflight(self, timeout_s: float = 10.0) -> HealthReport:
        """Wait until health and battery pass (within ``timeout_s``) or raise :class:`PreflightError`."""
        self._require_link()
        report = None
        deadline = time.monotonic() + timeout_s
        while True:
            h = self.state.health or await self._telemetry.health()
            report = HealthReport(
                bool(h.is_local_position_ok),
                bool(h.is_global_position_ok),
                bool(h.is_home_position_ok),
                bool(h.is_armable),
                bool(h.is_gyrometer_calibration_ok),
                bool(h.is_accelerometer_calibration_ok),
                bool(h.is_magnetometer_calibration_ok),
                self.state.battery_fraction,
            )
            problems = report.problems(self.limits.min_battery_fraction)
            if not problems:
                return report
            if time.monotonic() >= deadline:
                raise PreflightError(problems)
            await asyncio.sleep(0.1)

    def _reason_since(self, t0: float, default: str) -> str:
        texts = [t for (tm, t) in self.status_texts if tm >= t0]
        return "; ".join(texts) if texts else default

    async def _recent_reason(self, t0: float, default: str) -> str:
        # The STATUSTEXT is sent before the ACK, but MAVSDK delivers it on another thread.
        for _ in range(10):
            if any(tm >= t0 for tm, _ in self.status_texts):
                break
            await asyncio.sleep(0.02)
        return self._reason_since(t0, default)

    async def arm(self) -> None:
        """Arm; raises :class:`ArmRefused` with the vehicle's reason."""
        # lazy: mavsdk (ctypes) only on a connected adapter
        from mavsdk.plugins.action import ActionError

        self._require_link()
        t0 = self._clock()
        try:
            await self._action.arm()
        except ActionError as exc:
            reason = await self._recent_reason(t0, exc.result.name)
            self._event("arm_refused", reason)
            raise ArmRefused(exc.result.name, reason) from exc
        self._event("arm", "armed")

    async def disarm(self) -> None:
        """Disarm (PX4 refuses in the air); raises :class:`FlightAdapterError` with the reason."""
        # lazy: mavsdk (ctypes) only on a connected adapter
        from mavsdk.plugins.action import ActionError

        self._require_link()
        t0 = self._clock()
        try:
            await self._action.disarm()
        except ActionError as exc:
            raise FlightAdapterError(
                f"disarm refused: {await self._recent_reason(t0, exc.result.name)}"
            ) from exc
        self._event("disarm", "disarmed")

    # ------------------------------------------------------------------ offboard
    async def start_offboard(self, thrust: float, rates_rad_s: FloatArray | None = None) -> None:
        """Send a first set-point, then switch to OFFBOARD; raises :class:`OffboardRefused`.

        Parameters
        ----------
        thrust : normalized thrust [0, 1] of the initial set-point.
        rates_rad_s : (3,) initial body-rate set-point [rad/s], zeros by default.
        """
        # lazy: mavsdk (ctypes) only on a connected adapter
        from mavsdk.plugins.offboard import OffboardError

        self._require_link()
        r = np.zeros(3) if rates_rad_s is None else np.asarray(rates_rad_s, dtype=float)
        self._validate(r, thrust)
        # PX4 only enters offboard with set-points already streaming: send some first.
        for _ in range(5):
            await self.set_attitude_rate(*_deg3(r), thrust)
            await asyncio.sleep(0.05)
        t0 = self._clock()
        try:
            await self._offboard.start()
        except OffboardError as exc:
            reason = await self._recent_reason(t0, exc.result.name)
            self._event("offboard_refused", reason)
            with contextlib.suppress(Exception):
                await self._offboard.stop()  # stops MAVSDK's 20 Hz re-sending
            raise OffboardRefused(exc.result.name, reason) from exc
        now = self._clock()
        with self._cmd_lock:
            self._cmd = (self._last_tick, r, float(thrust), now)
            self._cmd_sent_tick = self._last_tick
        self.exit_reason = None
        self.failsafe_done.clear()
        self._last_offboard_seen_mono = now
        self.offboard_engaged = True
        self._event("offboard", "offboard started")

    async def set_attitude_rate(
        self, roll_deg_s: float, pitch_deg_s: float, yaw_deg_s: float, thrust: float
    ) -> None:
        """One MAVSDK ``set_attitude_rate`` (deg/s, thrust [0, 1]); MAVSDK repeats it at 20 Hz."""
        # lazy: mavsdk (ctypes) only on a connected adapter
        from mavsdk.asyncio.plugins.offboard import AttitudeRate

        vals = (roll_deg_s, pitch_deg_s, yaw_deg_s, thrust)
        if not all(math.isfinite(v) for v in vals):
            raise CommandRejected(f"non-finite set-point {vals}")
        lim = self.limits.max_rate_deg_s
        await self._offboard.set_attitude_rate(
            AttitudeRate(
                float(np.clip(roll_deg_s, -lim, lim)),
                float(np.clip(pitch_deg_s, -lim, lim)),
                float(np.clip(yaw_deg_s, -lim, lim)),
                float(np.clip(thrust, 0.0, 1.0)),
            )
        )
        self.commands_sent += 1

    @staticmethod
    def _validate(rates: FloatArray, thrust: float) -> None:
        if rates.shape != (3,) or not np.all(np.isfinite(rates)) or not math.isfinite(thrust):
            raise CommandRejected(f"bad command rates={rates!r} thrust={thrust!r}")

    def submit(self, tick: int, rates_rad_s: FloatArray, thrust: float, t_mono: float) -> None:
        """Hand over one controller command (thread-safe, non-blocking).

        Parameters
        ----------
        tick : controller tick counter; must increase (older / repeated ticks are ignored).
        rates_rad_s : (3,) body-rate set-point p, q, r [rad/s] (FRD).
        thrust : normalized thrust [0, 1].
        t_mono : when the command was computed, on ``clock`` [s]; stale commands trip the failsafe.

        Raises
        ------
        CommandRejected
            Non-finite or wrongly shaped command (it is not forwarded; the watchdog keeps running).
        """
        r = np.asarray(rates_rad_s, dtype=float).reshape(-1)
        try:
            self._validate(r, float(thrust))
        except CommandRejected:
            self.commands_rejected += 1
            raise
        with self._cmd_lock:
            if tick <= self._last_tick:
                return
            self._last_tick = tick
            self._cmd = (tick, r.copy(), float(thrust), float(t_mono))
        loop, ev = self._loop, self._cmd_event
        if loop is not None and ev is not None:
            loop.call_soon_threadsafe(ev.set)

    async def _sender(self) -> None:
        assert self._cmd_event is not None
        while True:
            await self._cmd_event.wait()
            self._cmd_event.clear()
            with self._cmd_lock:
                cmd = self._cmd
            if cmd is None or not self.offboard_engaged or cmd[0] == self._cmd_sent_tick:
                continue
            tick, r, thrust, _ = cmd
            self._cmd_sent_tick = tick
            with contextlib.suppress(Exception):
                await self.set_attitude_rate(*_deg3(r), thrust)

    # ------------------------------------------------------------------ failsafe
    def trip(self, reason: OffboardEnd) -> None:
        """Take the vehicle back now (thread-safe); no-op if not flying offboard."""
        loop = self._loop
        if loop is None:
            return

        def _start() -> None:
            if self.offboard_engaged and self._failsafe_task is None:
                self._failsafe_task = asyncio.ensure_future(self._failsafe(reason))

        loop.call_soon_threadsafe(_start)

    def _check_envelope(self, now: float) -> OffboardEnd | None:
        lim, s = self.limits, self.state
        with self._cmd_lock:
            cmd = self._cmd
        if now - self._last_attitude_mono > lim.link_timeout_s:
            return OffboardEnd.LINK_LOST
        if cmd is None or now - cmd[3] > lim.command_timeout_s:
            return OffboardEnd.COMMAND_STALE
        if np.all(np.isfinite(s.euler[:2])):
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(s.euler[0]) * math.cos(s.euler[1])))))
            if tilt > lim.max_tilt_deg:
                return OffboardEnd.TILT_ENVELOPE
        if np.all(np.isfinite(s.rates)) and math.degrees(float(np.linalg.norm(s.rates))) > lim.max_rate_deg_s:
            return OffboardEnd.RATE_ENVELOPE
        if np.all(np.isfinite(s.position)):
            if math.hypot(s.position[0], s.position[1]) > lim.geofence_radius_m:
                return OffboardEnd.GEOFENCE
            if -s.position[2] > lim.geofence_max_altitude_m:
                return OffboardEnd.GEOFENCE
        if math.isfinite(s.battery_fraction) and s.battery_fraction < lim.min_battery_fraction:
            return OffboardEnd.LOW_BATTERY
        if s.flight_mode != "OFFBOARD" and now - self._last_offboard_seen_mono > 3.0:
            return OffboardEnd.VEHICLE_LEFT_OFFBOARD
        return None

    async def _monitor(self) -> None:
        """Every 10 ms while offboard: the envelope (link, commands, tilt, rates, geofence, battery,
        mode); a breach takes the vehicle back. The watch failing is itself a trip (ERROR): a task
        that died would otherwise leave the flight unwatched, a vanished vehicle never noticed."""
        try:
            while True:
                await asyncio.sleep(0.01)
                if not self.offboard_engaged or self._failsafe_task is not None:
                    continue
                reason = self._check_envelope(self._clock())
                if reason is not None:
                    self._failsafe_task = asyncio.ensure_future(self._failsafe(reason))
        except Exception as exc:  # not CancelledError (a BaseException): close() ends it so
            self._event("monitor_failed", f"the envelope watch failed ({type(exc).__name__}: {exc})")
            if self.offboard_engaged and self._failsafe_task is None:
                self._failsafe_task = asyncio.ensure_future(self._failsafe(OffboardEnd.ERROR))

    async def _failsafe(self, reason: OffboardEnd) -> None:
        if not self.offboard_engaged:
            return
        self.offboard_engaged = False
        self.exit_reason = reason
        self._event("failsafe", f"{reason.name}: {reason.value}")
        action = self.limits.failsafe_action
        try:
            try:
                acked = await asyncio.wait_for(self._take_back(action), self.limits.take_back_timeout_s)
            except Exception:  # noqa: BLE001 - a timeout or a dead link: not acknowledged either way
                acked = False
            if acked:
                self._event("take_back_ack", f"{action.name} acknowledged by the vehicle")
            else:  # a vanished vehicle acknowledges nothing: say so, never pretend
                self._event(
                    "vehicle_unreachable",
                    f"{action.name} not acknowledged within {self.limits.take_back_timeout_s} s: "
                    "vehicle unreachable, no safe action possible from the bench",
                )
        finally:
            self.failsafe_done.set()
            self._failsafe_task = None

    async def _take_back(self, action: FailsafeAction) -> bool:
        """Command HOLD (or LAND); True if the vehicle acknowledged it."""
        acked = True
        try:
            await self._offboard.stop()  # DO_SET_MODE HOLD + stop MAVSDK's set-point re-sending
        except Exception:
            try:
                await self._action.hold()
            except Exception:
                acked = False
        if action is FailsafeAction.LAND:
            try:
                await self._action.land()
            except Exception:
                acked = False
        return acked

    async def stop_offboard(self) -> None:
        """End the session normally: stop offboard, vehicle holds (exit reason COMPLETED)."""
        if self.offboard_engaged:
            await self._failsafe(OffboardEnd.COMPLETED)

    async def land(self) -> None:
        """Stop offboard if engaged, then LAND."""
        if self.offboard_engaged:
            await self._failsafe(OffboardEnd.COMPLETED)
        await self._take_back(FailsafeAction.LAND)

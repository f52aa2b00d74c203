"""Hardware plant sides: the rig (pymavlink) and a PX4 vehicle (MAVSDK) driven by ``sides.runner.fly``.

``bench up --target rig|flight`` runs the plant node's usual real-time loop (``fly`` with a
``RemoteControllerSide``); only the plant side changes. :class:`RigPlantSide` and
:class:`FlightPlantSide` satisfy :class:`sides.protocol.HardwarePlantSide` (mypy checks it in
``targets/registry.py``): the runner's ``PlantSide``, what the node hosts (``quads``, ``pacer``,
``end_reason``, ``last_info``, ``truth``, ``close``) and the hardware life cycle (``arm``,
``finish``, ``on_failsafe``, ``on_operator_end``, ``pre_run_steps``, ``confirm_step``).

* The state row ``plant.state`` (1, 17) is built from telemetry: position/velocity (flight; zero
  on the rig), the quaternion of the reported Euler angles, the body rates; rotor speeds are not
  measured (NaN). ``truth()`` returns the same best-known state (rotors NaN, so the plant node
  publishes no ``truth`` block: on hardware there is none).
* Safety lives in the adapters (``gimbal_rig.adapter``, ``flight.adapter``) and does not depend
  on this loop: envelope, their own command watchdog, throttle ramp (rig), disarm on close. On
  top, the plant node's watchdog calls :meth:`on_failsafe`: rig -> motors cut at once; flight ->
  offboard stopped, HOLD (or LAND).
* Scripted steps that need a person (attach the load, switch the fan on/off): on real hardware
  the side publishes an ``operator_prompt`` event and the moment the operator confirms
  (:meth:`confirm_step`, fed by ``bench up`` from the TTY) is recorded as the step's event; steps
  at t <= 0 are confirmed before arming. In emulation the rig emulator applies the scenario's
  disturbances itself on the run clock (``RigAdapter.mark_run_start``) and the side records the
  step at its scheduled time.

``python -m targets.emulate --scenario S --port P`` runs the emulator that ``bench up
--emulate`` starts (the scenario's plant, disturbances and initial attitude behind MAVLink;
``targets/registry.py`` names the emulator of each target).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from bus.exit import ExitReason
from controller.interface import Capability, Command, Measurement
from flight.actuators import actuator_scale_from_params
from flight.adapter import FailsafeAction, FlightAdapter, FlightAdapterError, OffboardEnd, SafetyLimits
from flight.px4_control import euler_to_quat
from gimbal_rig.adapter import RigAdapter, RigAdapterError, RigLimits
from metrics.runlog import Event
from plant import params as pp
from plant.quadrotor import StepInfo
from plant.state import euler_from_quat
from scenarios.model import Scenario, true_params
from sides.envelope import ReferencePath, envelope_of
from sides.protocol import ExitCheck, PlantMeasurement, PlantSide, Truth
from sides.sim import _empty_info
from specs.px4 import MPC_THR_HOVER

F = NDArray[np.float64]
T = TypeVar("T")


class HardwareError(RuntimeError):
    """Connect / arm / offboard failed; the message is the reason shown to the operator."""


@dataclass(frozen=True)
class HardwareConfig:
    """How the plant node reaches the hardware (``python -m nodes.plant --target ...`` flags).

    Parameters
    ----------
    url : str
        rig: a pymavlink URL (``udpin:0.0.0.0:14550``, ``/dev/ttyACM0``); flight: a MAVSDK URL
        (``udpin://0.0.0.0:14540``, ``serial:///dev/ttyACM0:921600``).
    baud : int
        [bit/s] Serial baud rate (rig; a MAVSDK serial URL carries its own).
    arm : bool
        Arming authorized (``bench up --arm`` after the typed confirmation, or ``--emulate``).
    emulated : bool
        The other end is a bench emulator (steps are applied by it, no operator prompts).
    link_timeout_s : float
        [s, wall] Telemetry older than this ends the run (``link_lost``). Engineering choice
        0.5 s = PX4's ``COM_OF_LOSS_T``.
    failsafe_land : bool
        Flight: LAND instead of HOLD when the bench takes the vehicle back.
    """

    url: str
    baud: int = 921600
    arm: bool = False
    emulated: bool = False
    link_timeout_s: float = 0.5
    failsafe_land: bool = False


def _row17(pos: F, vel: F, euler: F, rates: F) -> F:
    x = np.full((1, 17), np.nan)
    x[0, 0:3] = pos
    x[0, 3:6] = vel
    e = np.nan_to_num(euler)
    x[0, 6:10] = euler_to_quat(float(e[0]), float(e[1]), float(e[2]))
    x[0, 10:13] = rates
    return x


class _TelemetryState:
    """``plant``-like holder: ``fly`` copies ``plant.state`` (1, 17) into its block every tick."""

    def __init__(self) -> None:
        self.state = np.full((1, 17), np.nan)


@dataclass
class _Step:
    """One scripted operator step (seed §5.1.3): what to do, when, and the event it becomes."""

    t_s: float
    kind: str  # event kind once done: load_attached, fan_on, fan_off
    prompt: str
    done: bool = False
    prompted: bool = False


def scripted_steps(scenario: Scenario) -> list[_Step]:
    """The operator steps of a scenario's disturbances, in time order.

    Load: attach the ``mass_kg`` load at ``position_body_m`` at ``attach_s``; fan: switch on at
    ``start_s`` and off at ``stop_s`` (when finite). Dryden wind has no operator step.
    """
    d = scenario.disturbances
    out: list[_Step] = []
    if d.load.enabled:
        grams = d.load.mass_kg * 1000.0
        pos = ", ".join(f"{v:+.3f}" for v in d.load.position_body_m)
        out.append(
            _Step(d.load.attach_s, "load_attached", f"attach the {grams:.0f} g load at body ({pos}) m")
        )
    if d.fan.enabled:
        out.append(_Step(d.fan.start_s, "fan_on", f"switch the fan on ({d.fan.speed_m_s:g} m/s)"))
        if math.isfinite(d.fan.stop_s) and d.fan.stop_s < scenario.duration_s:
            out.append(_Step(d.fan.stop_s, "fan_off", "switch the fan off"))
    out.sort(key=lambda s: s.t_s)
    return out


class _HardwareSide:
    """What the rig and the flight side share: pacing, events, steps, exit bookkeeping."""

    def __init__(self, scenario: Scenario, hw: HardwareConfig, pacer: Any) -> None:
        self.scenario = scenario
        self.hw = hw
        self.n = 1
        self.pacer = pacer
        self.capability = Capability(scenario.capability)
        self.quads = [true_params(scenario)]
        self.events: list[Event] = []
        self.rejected_commands = 0
        self.commands_sent = 0  # passed on to the adapter
        self.end_reason: str | None = None
        self.end_mono: float | None = None  # when the run's end was decided (time.monotonic)
        self.plant = _TelemetryState()
        self.last_info: StepInfo | None = None
        self._info = _empty_info(1)
        self._alive = True
        self._t = 0.0
        self.steps = scripted_steps(scenario)
        self._step_lock = threading.Lock()
        #: ``prompt(step_kind, text)``: how the node asks the operator (an event on the bus).
        self.prompt: Callable[[str, str], None] | None = None
        self.cut_t_s: float | None = None
        # the scenario's envelope on the best-known state; the ground is the vehicle's land detector's
        self.envelope = envelope_of(scenario, ground=False)
        self.reference_path = ReferencePath(scenario)
        #: Run time [s] of the last command the side passed on to the adapter.
        self.last_command_t_s: float | None = None

    # -- events / steps -----------------------------------------------------------------
    def event(self, t_s: float, kind: str, message: str) -> None:
        self.events.append(Event(t_s, kind, message))

    def pre_run_steps(self, timeout_s: float = 600.0) -> None:
        """Steps at t <= 0 (e.g. the fan on from the start): done before arming.

        Emulated: recorded at t = 0 (the emulator applies them on its run clock). Real: prompt
        and wait for the operator's confirmation (``timeout_s``, else :class:`HardwareError`).
        """
        for st in self.steps:
            if st.t_s > 0.0:
                continue
            if self.hw.emulated:
                continue  # recorded at tick 0 by _steps_at (the emulator applies it at run t = 0)
            self._ask(st)
            t_end = time.monotonic() + timeout_s
            while not st.done:
                if time.monotonic() > t_end:
                    raise HardwareError(f"operator never confirmed: {st.prompt}")
                time.sleep(0.05)

    def _ask(self, st: _Step) -> None:
        if st.prompted:
            return
        st.prompted = True
        self.event(max(self._t, 0.0), "operator_prompt", f"{st.kind}: {st.prompt}, then confirm")
        if self.prompt is not None:
            self.prompt(st.kind, st.prompt)

    def confirm_step(self, kind: str) -> bool:
        """The operator confirmed step ``kind`` (thread-safe); True if it was pending."""
        with self._step_lock:
            for st in self.steps:
                if st.kind == kind and st.prompted and not st.done:
                    st.done = True
                    t = max(self._t, 0.0)
                    self.event(t, kind, f"{st.prompt}: confirmed by the operator at t = {t:.3f} s")
                    return True
        return False

    def _steps_at(self, t_s: float) -> None:
        for st in self.steps:
            if st.done or t_s < st.t_s - 1e-9:
                continue
            if self.hw.emulated:
                st.done = True
                self.event(t_s, st.kind, f"{st.prompt}: applied by the emulator at t = {st.t_s:g} s")
            else:
                self._ask(st)

    # -- fly() interface ------------------------------------------------------------------
    def _pace(self, t_s: float) -> None:
        self._t = t_s
        if self.pacer is not None:
            self.pacer.wait(t_s)
        self._steps_at(t_s)

    @property
    def state(self) -> F:
        """(1, 17) best-known state from the telemetry."""
        return self.plant.state

    def freeze(self, mask: Any) -> None:
        if bool(np.asarray(mask)[0]):
            self._alive = False

    def truth(self) -> Truth:
        x = self.plant.state
        return Truth(x[:, 0:3], x[:, 3:6], euler_from_quat(x[:, 6:10]), x[:, 10:13], x[:, 13:17])

    def _end(self, reason: str) -> None:
        if self.end_reason is None:
            self.end_reason = reason
            self.end_mono = time.monotonic()

    def check_exit(self, t_s: float) -> ExitCheck:
        if self.end_reason is None:
            x = self.plant.state.copy()
            x[:, 13:17] = 0.0  # no rotor telemetry: the envelope does not use it
            if np.isfinite(x).all():  # no telemetry yet is the link watch's business, not a breach
                r = self.envelope.reasons(x, self.reference_path.at(t_s))[0]
                if r is not None:
                    self.take_back(t_s, f"envelope: {r.message}", r)
        if self.end_reason is not None:
            return ExitCheck(np.ones(1, dtype=bool), [self.end_reason])
        return ExitCheck(np.zeros(1, dtype=bool), [""])

    def take_back(self, t_s: float, why: str, reason: ExitReason) -> None:
        """The bench takes the vehicle back now and ends the run with ``reason`` (per target)."""
        raise NotImplementedError

    def on_failsafe(self, t_s: float, why: str) -> None:
        """The node's watchdog fired."""
        self.take_back(t_s, why, ExitReason.WATCHDOG)

    def exit_message(self, reason: str) -> str:
        return ExitReason.message_of(reason)

    # -- commands ---------------------------------------------------------------------------
    def actuate(self, t_s: float, cmd: Command, *, advance: bool = True) -> StepInfo:
        """Pass a valid command to the target while the run lasts. An invalid one is counted and
        never sent: the target's own command watchdog keeps running."""
        setpoint = self._setpoint(cmd)
        if setpoint is None:
            self.rejected_commands += 1
            return self._info
        if self._alive and self.end_reason is None:
            self._send(*setpoint)
            self.last_command_t_s = t_s
        return self._info

    def _setpoint(self, cmd: Command) -> tuple[F, float] | None:
        """The command as the target takes it (its vector, its thrust), None if it is not valid."""
        raise NotImplementedError

    def _send(self, vector: F, thrust: float) -> None:
        raise NotImplementedError

    def link_stats(self, wall_s: float) -> dict[str, Any]:
        """Command and telemetry rates over the run [Hz] (for the outcome's ``loop.hardware``)."""
        w = max(wall_s, 1e-9)
        return {
            "target": self.scenario.target,
            "url": self.hw.url,
            "command_rate_hz": self.commands_sent / w,
            **self._link_stats(w),
        }

    def _link_stats(self, w: float) -> dict[str, Any]:
        """The target's own link figures over a run of ``w`` wall seconds."""
        raise NotImplementedError

    def _measurement(self, pos: F, euler: F, rates: F, fresh: bool) -> PlantMeasurement:
        meas = Measurement(
            position_ned_m=pos.reshape(1, 3).copy(),
            velocity_ned_m_s=np.full((1, 3), np.nan),  # no velocity sensor, as in the sim (EFESO)
            euler_rad=euler.reshape(1, 3).copy(),
            body_rates_rad_s=rates.reshape(1, 3).copy(),
        )
        fr = np.array([fresh])
        return PlantMeasurement(meas, fr, np.full((1, 3), fresh))


# ================================================================================ rig
def _rig_limits(scenario: Scenario) -> RigLimits:
    """The rig adapter's envelope, tightened by the scenario's tilt and body-rate limits."""
    d, lim = RigLimits(), scenario.limits
    return RigLimits(
        max_angle_deg=min(lim.max_tilt_deg, d.max_angle_deg),
        max_rate_deg_s=min(lim.max_body_rate_deg_s, d.max_rate_deg_s),
    )


class RigPlantSide(_HardwareSide):
    """The 3-DoF rig's PX4 (<= 1.13) through :class:`gimbal_rig.adapter.RigAdapter`.

    Torque commands [N m] become SET_ACTUATOR_CONTROL_TARGET controls through
    ``actuator_scale_from_params(RigParams(quad=true_params(scenario)))`` (the emulator uses
    the same scale); thrust is normalized by the same full scale and ramped by the adapter.
    """

    def __init__(
        self, scenario: Scenario, hw: HardwareConfig, pacer: Any, *, connect_timeout_s: float = 10.0
    ):
        super().__init__(scenario, hw, pacer)

        self.rig_params = pp.RigParams(quad=self.quads[0])
        self.scale = actuator_scale_from_params(self.rig_params)
        self.adapter = RigAdapter(hw.url, self.scale, _rig_limits(scenario), baud=hw.baud)
        try:
            self.firmware = self.adapter.connect(timeout_s=connect_timeout_s)
        except RigAdapterError as exc:
            self.adapter.close()
            raise HardwareError(f"rig at {hw.url}: {exc}") from exc
        self._armed = False
        self._disarm_seen_t: float | None = None

    def arm(self) -> None:
        """Arm and enter OFFBOARD (zero controls, thrust ramp from now); start the run clock."""

        if not self.hw.arm:
            raise HardwareError("arming not authorized: pass --arm (and confirm) or use --emulate")
        try:
            self.adapter.arm(arm=True, confirm=lambda: self.hw.arm)
            if self.hw.emulated:
                self.adapter.mark_run_start()
        except RigAdapterError as exc:
            with contextlib.suppress(Exception):
                self.adapter.disarm()
            raise HardwareError(f"rig refused: {exc}") from exc
        self._armed = True
        self.event(0.0, "arm", f"rig armed, OFFBOARD (PX4 {'.'.join(map(str, self.firmware))})")

    def measure(self, t_s: float) -> PlantMeasurement:
        self._pace(t_s)
        a = self.adapter
        with a.lock:
            euler, rates, t_att = a.euler_rad.copy(), a.rates_rad_s.copy(), a.attitude_t_mono
            cut = a.cut_reason
        if cut is not None and self.end_reason is None:
            self.cut_t_s = t_s
            self.event(t_s, "motors_cut", f"rig adapter: {cut.value}")
            self._end(cut.run_exit.value)
        if time.monotonic() - t_att > self.hw.link_timeout_s and self.end_reason is None:
            self.event(t_s, "link_lost", f"no ATTITUDE for {time.monotonic() - t_att:.2f} s: motors cut")
            self.adapter.kill()
            self._end(ExitReason.LINK_LOST.value)
        hb_after_end = self.end_mono is not None and self.adapter.heartbeat_t_mono > self.end_mono
        if not self.adapter.armed and self._armed and self._disarm_seen_t is None and hb_after_end:
            self._disarm_seen_t = t_s
            self.event(t_s, "disarmed", "the rig reports disarmed (motors zero)")
        self.plant.state = _row17(np.zeros(3), np.zeros(3), euler, rates)
        return self._measurement(np.full(3, np.nan), euler, rates, False)

    def _setpoint(self, cmd: Command) -> tuple[F, float] | None:
        torque = np.asarray(cmd.torque_nm[0], dtype=float)
        thrust = float(cmd.thrust_n[0])
        if not (np.all(np.isfinite(torque)) and math.isfinite(thrust) and thrust >= 0.0):
            return None
        return torque, thrust

    def _send(self, torque: F, thrust: float) -> None:
        self.adapter.send_torque(torque, self.scale.normalize_thrust(thrust), time.monotonic())
        self.commands_sent += 1

    def _link_stats(self, w: float) -> dict[str, Any]:
        a = self.adapter
        return {
            "firmware": ".".join(map(str, self.firmware)),
            "attitude_rate_hz": a.rx_counts.get("ATTITUDE", 0) / w,
            "imu_rate_hz": a.rx_counts.get("HIGHRES_IMU", 0) / w,
            "bad_packets": a.bad_packets,
            "read_errors": a.read_errors,
            "cut_reason": a.cut_reason.name if a.cut_reason is not None else None,
        }

    def take_back(self, t_s: float, why: str, reason: ExitReason) -> None:
        """Motors to zero and disarm now (the rig sits on its joint)."""
        self.adapter.kill()
        self.cut_t_s = t_s
        self.event(t_s, "motors_cut", f"{why}: motors zeroed and rig disarmed")
        self._end(reason.value)

    def on_operator_end(self, t_s: float, killed: bool) -> None:
        self.adapter.kill()
        self.cut_t_s = t_s

    def finish(self, confirm_timeout_s: float = 2.5) -> None:
        """End of the run: zero, disarm, and wait for a HEARTBEAT sent after it that says disarmed
        (PX4 sends them at 1 Hz, hence the 2.5 s); a rig that never confirms is reported unreachable."""
        if not self._armed:
            return
        sent = time.monotonic()
        with contextlib.suppress(Exception):
            self.adapter.disarm()
        a = self.adapter
        while time.monotonic() < sent + confirm_timeout_s:
            if a.heartbeat_t_mono > sent and not a.armed:
                self.event(self._t, "disarm", "rig disarmed (confirmed by its heartbeat)")
                return
            time.sleep(0.01)
        if a.heartbeat_t_mono > sent:
            self.event(self._t, "disarm", "rig still armed!")
        else:
            self.event(
                self._t,
                "vehicle_unreachable",
                f"motors-off and disarm sent, no heartbeat within {confirm_timeout_s} s: rig unreachable, "
                "no safe action possible from the bench (cut its power)",
            )

    def close(self) -> None:
        """Every exit path: motors zero, disarm, close the link."""
        self.adapter.close()


# ================================================================================ flight
class FlightPlantSide(_HardwareSide):
    """A PX4 vehicle in OFFBOARD body rates + thrust through :class:`flight.adapter.FlightAdapter`.

    MAVSDK's asyncio loop runs in a daemon thread; ``fly`` calls :meth:`measure` /
    :meth:`actuate` from the node's thread and commands go through the thread-safe
    ``FlightAdapter.submit``. If the scenario starts in the air (``initial.position_ned_m``
    z < -0.3 m), :meth:`arm` first flies the vehicle there with the bench's own climb law
    (:meth:`_preposition`), so t = 0 starts where ``bench run`` starts.
    """

    def __init__(
        self,
        scenario: Scenario,
        hw: HardwareConfig,
        pacer: Any,
        *,
        connect_timeout_s: float = 20.0,
        preflight_timeout_s: float | None = None,
    ) -> None:
        super().__init__(scenario, hw, pacer)
        if preflight_timeout_s is None:
            # a real vehicle may need a while for its GPS / EKF; the emulator reports at once
            preflight_timeout_s = 4.0 if hw.emulated else 30.0

        lim = scenario.limits
        self.limits = SafetyLimits(
            # the adapter's envelope (SafetyLimits defaults), tightened by the scenario's limits
            max_rate_deg_s=min(max(lim.max_body_rate_deg_s, 10.0), 300.0),
            max_tilt_deg=min(lim.max_tilt_deg, SafetyLimits().max_tilt_deg),
            geofence_radius_m=min(max(lim.max_distance_m, 1.0), 50.0),
            geofence_max_altitude_m=min(max(lim.max_distance_m, 1.0), 30.0),
            failsafe_action=FailsafeAction.LAND if hw.failsafe_land else FailsafeAction.HOLD,
        )
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, name="mavsdk", daemon=True)
        self._thread.start()
        self.adapter = FlightAdapter(hw.url, self.limits, on_event=self._on_adapter_event)
        self._seq = 0
        self._pos_count = -1
        self._armed = False
        self._adapter_events: list[tuple[str, str]] = []
        self.max_thrust = pp.max_thrust_n(self.quads[0])
        try:
            self._run(self.adapter.connect(timeout_s=connect_timeout_s), connect_timeout_s + 5)
            self._run(self.adapter.preflight(timeout_s=preflight_timeout_s), preflight_timeout_s + 5)
        except (FlightAdapterError, TimeoutError) as exc:
            self.close()
            raise HardwareError(f"vehicle at {hw.url}: {exc}") from exc

    def _run(self, coro: Coroutine[Any, Any, T], timeout_s: float) -> T:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def _on_adapter_event(self, kind: str, message: str) -> None:
        self._adapter_events.append((kind, message))

    def _submit(self, rates: F, thrust: float) -> None:
        self._seq += 1
        self.adapter.submit(self._seq, rates, thrust, time.monotonic())
        self.commands_sent += 1

    def arm(self) -> None:
        """Arm, stream set-points, switch to OFFBOARD, fly to the initial position if airborne."""

        if not self.hw.arm:
            raise HardwareError("arming not authorized: pass --arm (and confirm) or use --emulate")
        try:
            self._run(self.adapter.arm(), 10.0)
            self._armed = True
            self._run(self.adapter.start_offboard(thrust=0.1), 10.0)
        except (FlightAdapterError, TimeoutError) as exc:
            with contextlib.suppress(Exception):
                self._run(self.adapter.disarm(), 5.0)
            raise HardwareError(str(exc)) from exc
        self.event(0.0, "arm", "vehicle armed, OFFBOARD (body rates + thrust)")
        z0 = float(self.scenario.initial.position_ned_m[2])
        if z0 < -0.3:
            self._preposition(np.asarray(self.scenario.initial.position_ned_m, dtype=float))

    def _preposition(self, target: F, timeout_s: float = 40.0) -> None:
        """Bench climb law (engineering choice, not a seed law): rates = level PD on a small tilt
        towards the target, thrust = hover + PD on altitude; settled within 0.3 m and 0.3 m/s for 1 s."""
        hover = MPC_THR_HOVER  # = NominalModel.hover_thrust_normalized
        t_end = time.monotonic() + timeout_s
        settled_since: float | None = None
        while time.monotonic() < t_end:
            s = self.adapter.state
            if not self.adapter.offboard_engaged:
                raise HardwareError(f"pre-positioning aborted: {self.adapter.exit_reason}")
            p, v, e = np.nan_to_num(s.position), np.nan_to_num(s.velocity), np.nan_to_num(s.euler)
            err = target - p
            yaw = e[2]
            c, sn = math.cos(yaw), math.sin(yaw)
            ax = np.clip(0.3 * err[0] - 0.6 * v[0], -2.0, 2.0)  # [m/s^2] NED
            ay = np.clip(0.3 * err[1] - 0.6 * v[1], -2.0, 2.0)
            pitch_sp = -(c * ax + sn * ay) / 9.81
            roll_sp = (-sn * ax + c * ay) / 9.81
            rates = np.array([4.0 * (roll_sp - e[0]), 4.0 * (pitch_sp - e[1]), -1.0 * yaw])
            vz_sp = float(np.clip(1.0 * err[2], -1.5, 1.5))
            thrust = float(np.clip(hover - 0.15 * (vz_sp - v[2]) - 0.05 * err[2], 0.1, 0.8))
            self._submit(rates, thrust)
            ok = float(np.linalg.norm(err)) < 0.3 and float(np.linalg.norm(v)) < 0.3
            now = time.monotonic()
            settled_since = (settled_since or now) if ok else None
            if settled_since is not None and now - settled_since > 1.0:
                self.event(0.0, "prepositioned", f"at the initial position {target.tolist()} m")
                return
            time.sleep(0.02)
        raise HardwareError(f"pre-positioning to {target.tolist()} m did not settle in {timeout_s} s")

    def _drain_adapter_events(self, t_s: float) -> None:
        while self._adapter_events:
            kind, msg = self._adapter_events.pop(0)
            if kind == "failsafe":
                self.event(t_s, "failsafe_hold", f"flight adapter: {msg}")
                if self.end_reason is None:
                    why = self.adapter.exit_reason
                    self._end((why.run_exit if why is not None else ExitReason.FAILSAFE).value)
            elif kind in ("take_back_ack", "vehicle_unreachable", "monitor_failed"):
                self.event(t_s, kind, f"flight adapter: {msg}")  # the safe action's outcome, or why

    def measure(self, t_s: float) -> PlantMeasurement:
        self._pace(t_s)
        self._drain_adapter_events(t_s)
        s = self.adapter.state
        pos, vel, euler, rates = s.position, s.velocity, s.euler, s.rates
        n = self.adapter.update_counts.get("position_velocity_ned", 0)
        fresh = n != self._pos_count
        self._pos_count = n
        self.plant.state = _row17(pos, vel, euler, rates)
        if not (np.all(np.isfinite(euler)) and np.all(np.isfinite(rates))) and self.end_reason is None:
            self.event(t_s, "link_lost", "no attitude telemetry")
            self.adapter.trip(OffboardEnd.COMMAND_STALE)
            self._end(ExitReason.LINK_LOST.value)
            euler, rates = np.nan_to_num(euler), np.nan_to_num(rates)
        return self._measurement(pos, euler, rates, fresh)

    def _setpoint(self, cmd: Command) -> tuple[F, float] | None:
        rates = np.asarray(cmd.rates_sp_rad_s[0], dtype=float)
        thrust = float(cmd.thrust_normalized[0])
        if not (np.all(np.isfinite(rates)) and math.isfinite(thrust)):
            return None
        return rates, float(np.clip(thrust, 0.0, 1.0))

    def _send(self, rates: F, thrust: float) -> None:
        self._submit(rates, thrust)

    def _link_stats(self, w: float) -> dict[str, Any]:
        a = self.adapter
        return {
            "setpoints_sent": a.commands_sent,
            "telemetry_counts": dict(a.update_counts),
            "exit_reason": a.exit_reason.name if a.exit_reason is not None else None,
            "flight_mode": a.state.flight_mode,
        }

    def take_back(self, t_s: float, why: str, reason: ExitReason) -> None:
        """Stop offboard, HOLD (or LAND), and wait for the mode."""
        self.adapter.trip(
            OffboardEnd.COMMAND_STALE if reason is ExitReason.WATCHDOG else OffboardEnd.ENVELOPE
        )
        self.cut_t_s = t_s
        self._end(reason.value)
        want = "LAND" if self.hw.failsafe_land else "HOLD"
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end and self.adapter.state.flight_mode != want:
            time.sleep(0.01)
        self.event(
            t_s,
            "failsafe_hold",
            f"{why}: offboard stopped, the vehicle reports {self.adapter.state.flight_mode}",
        )

    def on_operator_end(self, t_s: float, killed: bool) -> None:
        self.adapter.trip(OffboardEnd.SIGNAL if killed else OffboardEnd.COMPLETED)

    def finish(self, land_timeout_s: float = 30.0) -> None:
        """End of the run: stop offboard, LAND, wait for the disarm (PX4's land detector)."""
        if self.adapter.exit_reason is not None:  # a take-back ran: record its acknowledgement (or not)
            t_end = time.monotonic() + self.limits.take_back_timeout_s + 1.0
            while not self.adapter.failsafe_done.is_set() and time.monotonic() < t_end:
                time.sleep(0.02)
        self._drain_adapter_events(self._t)
        if not self._armed:
            return
        if self.adapter.exit_reason is OffboardEnd.LINK_LOST:
            self.event(self._t, "disarm", "vehicle unreachable: no LAND sent, disarm not confirmed")
            return
        with contextlib.suppress(Exception):
            self._run(self.adapter.land(), 10.0)
        t_end = time.monotonic() + land_timeout_s
        while self.adapter.state.armed and time.monotonic() < t_end:
            time.sleep(0.05)
        self.event(
            self._t,
            "disarm",
            "landed and disarmed" if not self.adapter.state.armed else "still armed after LAND timeout",
        )

    def close(self) -> None:
        """Every exit path: failsafe if still offboard, release MAVSDK, stop the loop thread."""
        with contextlib.suppress(Exception):
            self._run(self.adapter.close(), 10.0)
        for kind, msg in self._adapter_events:  # after the outcome: the node's log is where they go
            print(f"[plant] flight adapter, after the run: {kind}: {msg}", flush=True)
        self._adapter_events.clear()
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout=5.0)


if TYPE_CHECKING:  # mypy checks that the hardware sides satisfy the runner's Protocol
    _rig_side: type[PlantSide] = RigPlantSide
    _flight_side: type[PlantSide] = FlightPlantSide

"""Build the two sides of a run from a scenario: the plant side (truth) and the controller side.

:class:`SimPlantSide` owns the true plant, its disturbances, sensors and (for rates+thrust
targets) the emulated autopilot's rate loop; :class:`LawControllerSide` owns the reference, the
optional position pre-filter and the control law (the Protocols: ``sides/protocol.py``). They
exchange only a measurement and a command, so the Zenoh nodes carry exactly these objects
(sides/runner.py states the lockstep semantics).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from bus.exit import ExitReason
from bus.targets import target_capability
from controller.failsafe import failsafe_command
from controller.interface import Capability, Command, Measurement, NominalModel, Reference
from controller.prefilter import PositionPrefilter, PrefilterNoise, commanded_accel
from controller.registry import make_controller
from flight.rate_loop import RateLoop
from metrics.runlog import Event
from plant import params as pp
from plant.disturbances import Disturbances
from plant.exit_screen import sanitize_inputs, screen
from plant.quadrotor import Quadrotor, StepInfo
from plant.rig import GimbalRig
from plant.sensors import MeasuredState, Sensors
from plant.state import POS, QUAT, RATES, ROTORS, VEL, euler_from_quat, euler_of, make_state
from scenarios.model import Scenario, true_params
from scenarios.references import ReferenceSamples
from scenarios.references import sample as sample_reference
from sides.envelope import ReferencePath, envelope_of
from sides.protocol import ControllerSide, ExitCheck, PlantMeasurement, PlantSide, Truth
from sides.variation import VARY, Variation, draw, sample_rngs
from specs.px4 import MPC_THR_HOVER

F = NDArray[np.float64]
B = NDArray[np.bool_]

__all__ = ["VARY", "LawControllerSide", "SimPlantSide", "build_sides", "nominal_model", "warm_up_plant"]


def warm_up_plant(scenario: Scenario) -> None:
    """Load (or compile) the simulated plant's jitted kernels now, on a throwaway copy of the
    scenario's plant: sensors, the physics in its multi-step and single-step forms, the input
    sanitiser, the exit screen and the level-hold law. A paced loop or an emulator must not
    compile on its first tick: on a fresh install's empty cache the README's first real-time hover
    ended in the watchdog at tick 0."""
    side = SimPlantSide(scenario, 1)
    pm = side.measure(0.0)
    cmd = failsafe_command(pm.measurement, nominal_model(scenario), side.capability, 0.0, idle=False)
    side.actuate(0.0, cmd)
    side.check_exit(0.0)
    side.plant.step(0.0, side.dt_physics, side._u)  # the emulators step one physics step at a time


def nominal_model(scenario: Scenario) -> NominalModel:
    """The controller's belief: seed Table 1, never the perturbed truth."""
    p = pp.nominal()
    return NominalModel(mass_kg=p.mass_kg, inertia_kg_m2=p.inertia_kg_m2, gravity_m_s2=p.gravity_m_s2)


class SimPlantSide:
    """The simulated plant side: the truth (plant, disturbances), sensors, command validation, exit checks."""

    def __init__(self, scenario: Scenario, n: int = 1, *, vary: str | None = None, first: int = 0) -> None:
        """Vehicle ``j`` flies sample ``first + j`` of a campaign varying ``vary`` (sides/variation.py)."""
        self.scenario = scenario
        self.n = n
        self.capability = Capability(scenario.capability)
        self.dt_physics = 1.0 / scenario.rates.physics_hz
        self.steps_per_tick = int(round(scenario.rates.physics_hz / scenario.rates.controller_hz))
        self.events: list[Event] = []
        self.rejected_commands = 0
        seed = scenario.seed
        ic = scenario.initial
        ground = scenario.limits.ground and not target_capability(scenario.target).sim_model == "gimbal_rig"
        # never start below the ground plane (NED z = 0) when the scenario has one
        down = max(0.0, -float(ic.position_ned_m[2])) if ground else float("inf")
        quad = true_params(scenario)
        if vary == "params":  # the uncertainty box replaces the one corner [uncertainty] flies
            quad = true_params(replace(scenario, uncertainty=replace(scenario.uncertainty, enabled=False)))
        c = sample_reference(scenario.reference, np.zeros(1)).position_ned_m[0] - np.asarray(
            ic.position_ned_m
        )
        self.variation: Variation = draw(
            seed,
            vary,
            first,
            n,
            max_down_offset_m=down,
            inertia_kg_m2=quad.inertia_kg_m2,
            center_offset_m=(float(c[0]), float(c[1]), float(c[2])),
            attitude_only=scenario.attitude_only,
            ic_roll_rad=math.radians(ic.euler_deg[0]),
            ic_roll_rate_rad_s=math.radians(ic.body_rates_deg_s[0]),
        )
        v = self.variation
        # Streams: what does not vary gets the identical stream on every vehicle.
        noise_rngs = sample_rngs(seed, first, n, same=vary not in (None, "seed"))
        wind_rngs = sample_rngs(seed + 1, first, n, same=vary not in (None, "seed", "wind"))
        quads = [quad] * n
        if vary == "params":
            quads = [
                pp.with_uncertainty(
                    quad, mass_frac=float(m), inertia_frac=(float(f[0]), float(f[1]), float(f[2]))
                )
                for m, f in zip(v.mass_frac, v.inertia_frac, strict=True)
            ]
        self.quads = quads
        d = scenario.disturbances
        dryden = d.dryden
        if dryden.altitude_m is None:  # intensities at the vehicle's initial altitude
            dryden = replace(dryden, altitude_m=max(0.0, -scenario.initial.position_ned_m[2]))
        dist = Disturbances(
            wind_rngs,
            dryden=dryden if dryden.enabled else None,
            fan=d.fan if d.fan.enabled else None,
            load=d.load if d.load.enabled else None,
        )
        self.rig = target_capability(scenario.target).sim_model == "gimbal_rig"
        self.plant: Quadrotor | GimbalRig
        if self.rig:
            self.rig_params = [pp.RigParams(quad=q) for q in quads]
            self.plant = GimbalRig(self.rig_params, n, disturbances=dist)
        else:
            self.plant = Quadrotor(quads, n, disturbances=dist)
        self.sensors = Sensors(
            scenario.sensors,
            n,
            noise_rngs,
            position_xy_rate_hz=scenario.rates.sampled_xy_hz,
            position_z_rate_hz=scenario.rates.sampled_z_hz,
        )
        pos = np.tile(np.asarray(ic.position_ned_m, dtype=np.float64), (n, 1)) + v.position_offset_m
        euler = np.tile(np.radians(ic.euler_deg), (n, 1)) + v.euler_offset_rad
        if self.rig:
            pos[:] = 0.0
        x0 = make_state(
            n,
            position_ned_m=pos,
            velocity_ned_m_s=np.tile(np.asarray(ic.velocity_ned_m_s, dtype=np.float64), (n, 1))
            * (0.0 if self.rig else 1.0),
            euler_rad=euler,
            body_rates_rad_s=np.tile(np.radians(ic.body_rates_deg_s), (n, 1)) + v.rate_offset_rad_s,
            params=quads[0],
        )
        for i, q in enumerate(quads):
            x0[i, ROTORS] = pp.hover_rotor_speed_rad_s(q)
        self.plant.reset(x0)
        self._alive = np.ones(n, dtype=bool)
        self._u = np.zeros((n, 4))
        self._last_u = np.tile([quads[0].mass_kg * quads[0].gravity_m_s2, 0.0, 0.0, 0.0], (n, 1))
        self._saturating = np.zeros(n, dtype=bool)
        self.autopilot = (
            RateLoop(quads, n, hover_thrust=MPC_THR_HOVER)
            if self.capability is Capability.RATES_THRUST
            else None
        )
        joint = (self.rig_params[0].roll_limit_rad, self.rig_params[0].pitch_limit_rad) if self.rig else None
        self.envelope = envelope_of(scenario, joint_limits_rad=joint)
        self.reference_path = ReferencePath(scenario)
        self.last_info: StepInfo | None = None
        self._no_exit = ExitCheck(np.zeros(n, dtype=bool), [""] * n)
        self._nan3 = np.full((n, 3), np.nan)
        self._nan3.flags.writeable = False

    # -- tick interface -------------------------------------------------------------
    def measure(self, t_s: float) -> PlantMeasurement:
        m: MeasuredState = self.sensors.sample(t_s, self.plant.state)
        meas = Measurement(
            position_ned_m=self._nan3 if self.rig else m.position_ned_m,  # the rig measures no position
            velocity_ned_m_s=self._nan3,  # no velocity sensor: EFESO / the pre-filter reconstruct it
            euler_rad=m.euler_rad,
            body_rates_rad_s=m.body_rates_rad_s,
        )
        fresh_axes = np.empty((self.n, 3), dtype=bool)
        fresh_axes[:, 0] = m.fresh_xy
        fresh_axes[:, 1] = m.fresh_xy
        fresh_axes[:, 2] = m.fresh_z
        return PlantMeasurement(meas, m.fresh_position, fresh_axes)

    def plant_input(self, cmd: Command) -> F:
        """(n, 4) plant input from a command; non-finite rows (or negative thrust) fall back to the
        last valid input and are counted: they never reach the rotors."""
        u = self._u
        if self.capability is Capability.RATES_THRUST:
            assert self.autopilot is not None
            self.autopilot.target(cmd.rates_sp_rad_s, cmd.thrust_normalized, u)
        else:
            u[:, 0] = cmd.thrust_n
            u[:, 1:] = cmd.torque_nm
        self.rejected_commands += int(sanitize_inputs(u, self._last_u, self._alive))
        return u

    def actuate(self, t_s: float, cmd: Command, *, advance: bool = True) -> StepInfo:
        """Validate ``cmd`` and hold it for one control period (``advance=False``: last tick)."""
        u = self.plant_input(cmd)
        if not advance:
            return self.last_info if self.last_info is not None else _empty_info(self.n)
        info: StepInfo
        if self.autopilot is None:  # torque-commanded: the jitted multi-step path
            info = self.plant.step_many(t_s, self.dt_physics, u, self.steps_per_tick)
            for ev in info.events:
                self.events.append(Event(t_s, ev, _EVENT_TEXT.get(ev, ev)))
        else:
            t = t_s
            sat = np.zeros(self.n, dtype=bool)
            info = _empty_info(self.n)
            for _ in range(self.steps_per_tick):
                uu = self.autopilot.torque(u, self.plant.state, self.dt_physics) if self.autopilot else u
                info = self.plant.step(t, self.dt_physics, uu)
                sat |= info.saturated
                for ev in info.events:
                    self.events.append(Event(t, ev, _EVENT_TEXT.get(ev, ev)))
                t += self.dt_physics
            info = replace(info, saturated=sat)
        if info.saturated[0] and not self._saturating[0]:
            self.events.append(Event(t_s, "saturation", SATURATION_BEGAN))
        self._saturating = info.saturated
        self.last_info = info
        return info

    def truth(self) -> Truth:
        x = self.plant.state
        if self.n == 1:  # a node's every tick: 2 us instead of 14, the same bits
            euler = np.array([euler_of(x[0, QUAT].tolist())])
        else:
            euler = euler_from_quat(x[:, QUAT])
        return Truth(x[:, POS], x[:, VEL], euler, x[:, RATES], x[:, ROTORS])

    def check_exit(self, t_s: float) -> ExitCheck:
        x = self.plant.state
        ref = self.reference_path.at(t_s)
        sus = screen(x, self._alive, self.envelope, ref)
        if not np.count_nonzero(sus):  # per tick: ~5x cheaper than .any() on a small mask
            return self._no_exit
        reasons = [""] * self.n
        ended = np.zeros(self.n, dtype=bool)
        for i in np.flatnonzero(sus):
            r = self.envelope.reasons(x[i : i + 1], ref)[0]
            if r is not None:
                reasons[i] = r.value
                ended[i] = True
        return ExitCheck(ended, reasons)

    def freeze(self, mask: B) -> None:
        self._alive &= ~mask

    @property
    def state(self) -> F:
        """(n, 17) true state."""
        return self.plant.state

    def exit_message(self, reason: str) -> str:
        return ExitReason.message_of(reason)


#: The message of the ``saturation`` event: vehicle 0's rotors began to saturate at this tick.
SATURATION_BEGAN = "rotor saturation began (vehicle 0)"

_EVENT_TEXT = {
    "disturbance_on": "Dryden wind on",
    "fan_on": "fan switched on",
    "fan_off": "fan switched off",
    "load_attached": "load attached",
    "load_detached": "load detached",
}


def _empty_info(n: int) -> StepInfo:
    z3 = np.zeros((n, 3))
    return StepInfo(
        saturated=np.zeros(n, dtype=bool),
        rotor_cmd_rad_s=np.zeros((n, 4)),
        wind_ned_m_s=z3,
        disturbance_accel_ned_m_s2=z3,
        disturbance_ang_accel_rad_s2=z3,
        invalid_command=np.zeros(n, dtype=bool),
        events=(),
    )


class LawControllerSide:
    """The controller side in this process: reference, optional pre-filter, control law (never the truth)."""

    def __init__(self, scenario: Scenario, controller: str, n: int = 1) -> None:

        self.scenario = scenario
        self.name = controller
        self.n = n
        self.capability = Capability(scenario.capability)
        self.attitude_only = self.capability is Capability.ATTITUDE_ONLY
        self.dt = 1.0 / scenario.rates.controller_hz
        k_total = int(math.floor(scenario.duration_s * scenario.rates.controller_hz + 1e-9)) + 1
        self.t_ticks: F = np.arange(k_total, dtype=np.float64) * self.dt
        self.ref: ReferenceSamples = sample_reference(scenario.reference, self.t_ticks)
        self.controller = make_controller(
            controller,
            nominal_model(scenario),
            self.capability,
            n=n,
            gains=scenario.gains or None,
            limits=scenario.control_limits,
            tuned_for=scenario.target,
        )
        self.events: list[Event] = []
        self.prefilter: Any = None
        self._nominal = nominal_model(scenario)
        self._last_thrust: F | None = None
        if scenario.prefilter.kind == "kalman":
            s = scenario.sensors
            sd = (max(s.position_noise_xy_m, 1e-3),) * 2 + (max(s.position_noise_z_m, 1e-3),)
            acc = scenario.prefilter.process_accel_std_m_s2
            noise = PrefilterNoise(meas_std_m=sd, process_std=(acc, acc, acc))
            self.prefilter = PositionPrefilter(self.dt, noise, n=n)
        self._started = False

    def reference_at(self, k: int) -> Reference:
        r = self.ref
        return Reference(
            position_ned_m=r.position_ned_m[k : k + 1],
            velocity_ned_m_s=r.velocity_ned_m_s[k : k + 1],
            acceleration_ned_m_s2=r.acceleration_ned_m_s2[k : k + 1],
            euler_rad=r.euler_rad[k : k + 1],
            euler_rate_rad_s=r.euler_rate_rad_s[k : k + 1],
            euler_accel_rad_s2=r.euler_accel_rad_s2[k : k + 1],
        )

    def step(self, k: int, pm: PlantMeasurement) -> Command:
        t = float(self.t_ticks[k])
        meas = pm.measurement
        if self.prefilter is not None:
            fresh = pm.fresh_axes if pm.fresh_axes is not None else pm.fresh_position
            aided = self.scenario.prefilter.accel_aided and self._last_thrust is not None
            accel = self._commanded_accel(meas.euler_rad) if aided else None
            pos, vel = self.prefilter.update(meas.position_ned_m, fresh, accel)
            meas = Measurement(pos, vel, meas.euler_rad, meas.body_rates_rad_s)
        if not self._started:
            self.controller.reset(t, meas)
            self._started = True
        cmd = self.controller.step(t, self.dt, meas, self.reference_at(k))
        self._last_thrust = cmd.thrust_n
        return cmd

    def _commanded_accel(self, euler: F) -> F:
        """Acceleration the last command produces on the nominal model, ``g e3 - (u_z / m) R e3``:
        the pre-filter's known control input, as PX4's EKF2 fuses the accelerometer (the bench
        models no accelerometer; controller/README.md, pre-filter finding)."""
        nom = self._nominal
        thrust = np.ascontiguousarray(self._last_thrust, dtype=np.float64)
        acc = np.empty((euler.shape[0], 3))
        eul = np.ascontiguousarray(euler, dtype=np.float64)
        commanded_accel(eul, thrust, nom.mass_kg, nom.gravity_m_s2, acc)
        return acc


def build_sides(
    scenario: Scenario, controller: str, *, n: int = 1, vary: str | None = None, first: int = 0
) -> tuple[SimPlantSide, LawControllerSide]:
    """The two sides of ``n`` vehicles flying samples ``first .. first + n - 1``."""
    return SimPlantSide(scenario, n, vary=vary, first=first), LawControllerSide(scenario, controller, n)


if TYPE_CHECKING:  # mypy checks that the simulated sides satisfy the runner's Protocols
    _plant_side: type[PlantSide] = SimPlantSide
    _controller_side: type[ControllerSide] = LawControllerSide

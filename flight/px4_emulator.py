"""A PX4-like multirotor for CI: the bench plant behind a MAVLink endpoint MAVSDK accepts.

What it emulates (PX4 1.11-1.13 behaviour, see docs/flight.md):

* HEARTBEAT (autopilot PX4, type quadrotor, custom modes), SYS_STATUS with sensor and pre-arm
  bits (MAVSDK ``telemetry.health()``), AUTOPILOT_VERSION, HOME_POSITION, LOCAL_POSITION_NED,
  GLOBAL_POSITION_INT, GPS_RAW_INT, ATTITUDE, ATTITUDE_QUATERNION, EXTENDED_SYS_STATE,
  BATTERY_STATUS, HIGHRES_IMU (streams at SET_MESSAGE_INTERVAL rates).
* Arming with pre-arm checks (a scenario can make them fail: "Preflight Fail: <reason>").
* OFFBOARD with SET_ATTITUDE_TARGET body rates + normalized thrust closed by a PX4-like rate
  controller; entering OFFBOARD needs set-points already streaming; losing them for
  ``COM_OF_LOSS_T`` = 0.5 s switches to HOLD.
* HOLD / POSCTL (position hold), LAND (descend at MPC_LAND_SPEED, disarm on touchdown).
* A ground plane at NED z = 0.

Thrust calibration (documented choice): ``u_z = thrust_normalized * m g / hover_thrust``, i.e.
the vehicle hovers at ``hover_thrust`` (PX4 MPC_THR_HOVER, default 0.5 = NominalModel default).

Run standalone: ``python -m flight.px4_emulator --port 14540``.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink

from flight.actuators import ActuatorScale, actuator_scale_from_params
from flight.mavlink_vehicle import FlightMode, LinkConfig, MavlinkVehicle
from flight.px4_control import (
    PositionHold,
    RateController,
    RateGains,
    attitude_rate_setpoint,
    euler_to_quat,
    quat_to_euler,
)
from plant.params import nominal
from plant.quadrotor import Quadrotor
from specs.px4 import MPC_THR_HOVER

FloatArray = NDArray[np.float64]

#: Earth radius for the flat-earth NED <-> WGS84 conversion of GLOBAL_POSITION_INT [m].
EARTH_RADIUS_M = 6_371_000.0
#: MAVLink SET_ATTITUDE_TARGET type_mask bit "ignore attitude".
ATT_TYPE_MASK_IGNORE_ATTITUDE = 1 << 7
#: MPC_LAND_SPEED [m/s] (PX4 default 0.7).
LAND_SPEED_M_S = 0.7

# SYS_STATUS sensor bits this airframe has (gyro, accel, mag, baro, GPS, motor outputs, AHRS...).
_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
)


class Physics(Protocol):
    """What the emulator needs from a plant (``plant.quadrotor.Quadrotor`` satisfies it)."""

    @property
    def state(self) -> FloatArray:
        """(n, 17): POS 0:3, VEL 3:6, QUAT 6:10 (w, x, y, z body->NED), RATES 10:13, ROTORS 13:17."""
        ...

    def reset(self, state: FloatArray) -> None: ...

    def step(self, t_s: float, dt_s: float, u: FloatArray) -> Any: ...


@dataclass(frozen=True, slots=True)
class FlightScenario:
    """Vehicle-side scenario of the PX4 emulator (fault injection included)."""

    #: Home latitude / longitude [deg] and AMSL altitude [m] (PX4 SITL default: Zurich).
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    #: MPC_THR_HOVER: normalized thrust that hovers the vehicle [-].
    hover_thrust: float = MPC_THR_HOVER
    #: If set, arming is refused with "Preflight Fail: <this>" and SYS_STATUS pre-arm bit clear.
    prearm_failure: str | None = None
    #: If set, DO_SET_MODE OFFBOARD is denied with this STATUSTEXT (PX4 mode-requirement failure).
    offboard_denied_reason: str | None = None
    #: GPS healthy (SYS_STATUS GPS health bit, fix type 3, 12 satellites); False -> no fix.
    gps_ok: bool = True
    #: Battery state of charge at boot [0, 1] and drain while armed [1/s].
    battery_start: float = 1.0
    battery_drain_per_s: float = 0.0
    #: Battery cells (4S LiPo: 3.5 V empty .. 4.2 V full per cell).
    battery_cells: int = 4
    #: PX4 firmware version reported in AUTOPILOT_VERSION.
    firmware_version: tuple[int, int, int] = (1, 13, 3)
    #: COM_OF_LOSS_T [s] and the mode entered on offboard loss.
    offboard_loss_timeout_s: float = 0.5
    offboard_loss_mode: FlightMode = FlightMode.HOLD
    #: Rate-controller gains (PX4 defaults).
    rate_gains: RateGains = field(default_factory=RateGains)

    def __post_init__(self) -> None:
        if not (0.05 <= self.hover_thrust <= 0.95):
            raise ValueError(f"hover_thrust={self.hover_thrust} outside [0.05, 0.95]")
        if not (0.0 <= self.battery_start <= 1.0):
            raise ValueError("battery_start outside [0, 1]")
        if self.battery_drain_per_s < 0:
            raise ValueError("battery_drain_per_s must be >= 0")
        if self.offboard_loss_mode not in (FlightMode.HOLD, FlightMode.LAND):
            raise ValueError("offboard_loss_mode must be HOLD or LAND")


def default_physics() -> tuple[Physics, float, ActuatorScale]:
    """The real bench plant at nominal parameters: (plant, mass [kg], actuator full scale)."""

    params = nominal()
    mass = float(getattr(params, "mass_kg", getattr(params, "m", 1.8)))
    return Quadrotor(params, n=1), mass, actuator_scale_from_params(params)


class Px4Emulator(MavlinkVehicle):
    """PX4-like multirotor autopilot around a plant.

    Parameters
    ----------
    link : LinkConfig
        MAVLink addresses (vehicle sends to ``link.remote_port``).
    scenario : FlightScenario
        Vehicle-side options and faults.
    physics, mass_kg, scale :
        Plant, its true mass [kg] and actuator full scale; default: the bench plant (nominal).
    realtime : bool
        Pace to the wall clock.
    dt_s : float
        Step [s] (PX4 rate loop 250 Hz -> 0.004 s).
    gravity_m_s2 : float
        g [m/s^2] (seed Table 1).
    """

    def __init__(
        self,
        link: LinkConfig,
        scenario: FlightScenario | None = None,
        *,
        physics: Physics | None = None,
        mass_kg: float | None = None,
        scale: ActuatorScale | None = None,
        realtime: bool = True,
        dt_s: float = 0.004,
        gravity_m_s2: float = 9.81,
    ) -> None:
        sc = scenario or FlightScenario()
        super().__init__(
            link,
            firmware_version=sc.firmware_version,
            dt_s=dt_s,
            realtime=realtime,
            offboard_loss_timeout_s=sc.offboard_loss_timeout_s,
            offboard_loss_mode=sc.offboard_loss_mode,
            initial_mode=FlightMode.HOLD,
        )
        if physics is None:
            physics, m_default, s_default = default_physics()
            mass_kg = mass_kg if mass_kg is not None else m_default
            scale = scale if scale is not None else s_default
        if mass_kg is None or scale is None:
            raise ValueError("an injected physics needs mass_kg and scale")
        self.scenario = sc
        self.physics = physics
        self.mass_kg = float(mass_kg)
        self.g = gravity_m_s2
        self.scale = scale
        self.thrust_full_n = self.mass_kg * self.g / sc.hover_thrust
        self.rate_ctrl = RateController(sc.rate_gains)
        self.pos_ctrl = PositionHold(hover_thrust=sc.hover_thrust, gravity_m_s2=gravity_m_s2)
        self.rates_sp = np.zeros(3)
        self.thrust_sp = 0.0
        self.hold_position = np.zeros(3)
        self.hold_yaw = 0.0
        self.battery = sc.battery_start
        self.landed = True
        self._landed_since_s = 0.0
        self.last_u = np.zeros(4)
        #: (t_s, roll, pitch, yaw [rad/s], thrust) of received rate set-points (benchmarks).
        self.setpoint_log: list[tuple[float, float, float, float, float]] = []
        self.setpoint_log_enabled = False
        st = np.zeros((1, 17))
        st[0, 6] = 1.0
        self.physics.reset(st)
        self._add_streams()

    # --------------------------------------------------------------- state helpers
    @property
    def x(self) -> FloatArray:
        """Current state row (17,)."""
        return np.asarray(self.physics.state[0], dtype=float)

    def _add_streams(self) -> None:
        m = mavlink
        self.add_stream(m.MAVLINK_MSG_ID_ATTITUDE, self._b_attitude, 50.0)
        self.add_stream(m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, self._b_attitude_q, 50.0)
        self.add_stream(m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self._b_local_pos, 30.0)
        self.add_stream(m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, self._b_global_pos, 10.0)
        self.add_stream(m.MAVLINK_MSG_ID_GPS_RAW_INT, self._b_gps_raw, 2.0)
        self.add_stream(m.MAVLINK_MSG_ID_HOME_POSITION, self._b_home, 0.5)
        self.add_stream(m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, self._b_ext_state, 5.0)
        self.add_stream(m.MAVLINK_MSG_ID_BATTERY_STATUS, self._b_battery, 1.0)
        self.add_stream(m.MAVLINK_MSG_ID_HIGHRES_IMU, self._b_imu, 0.0)

    def _ned_to_global(self, ned: FloatArray) -> tuple[int, int, float]:
        sc = self.scenario
        lat = sc.home_lat_deg + math.degrees(ned[0] / EARTH_RADIUS_M)
        lon = sc.home_lon_deg + math.degrees(
            ned[1] / (EARTH_RADIUS_M * math.cos(math.radians(sc.home_lat_deg)))
        )
        return int(round(lat * 1e7)), int(round(lon * 1e7)), sc.home_alt_m - float(ned[2])

    # --------------------------------------------------------------- builders
    def _b_attitude(self) -> Any:
        x = self.x
        e = quat_to_euler(x[6:10])
        return self.link.mav.attitude_encode(self.time_boot_ms, *map(float, e), *map(float, x[10:13]))

    def _b_attitude_q(self) -> Any:
        x = self.x
        return self.link.mav.attitude_quaternion_encode(
            self.time_boot_ms, *map(float, x[6:10]), *map(float, x[10:13]), [0.0, 0.0, 0.0, 0.0]
        )

    def _b_local_pos(self) -> Any:
        x = self.x
        return self.link.mav.local_position_ned_encode(self.time_boot_ms, *map(float, x[0:6]))

    def _b_global_pos(self) -> Any:
        x = self.x
        lat, lon, alt = self._ned_to_global(x[0:3])
        yaw = quat_to_euler(x[6:10])[2]
        hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
        return self.link.mav.global_position_int_encode(
            self.time_boot_ms,
            lat,
            lon,
            int(alt * 1000),
            int(-x[2] * 1000),
            int(x[3] * 100),
            int(x[4] * 100),
            int(x[5] * 100),
            hdg,
        )

    def _b_gps_raw(self) -> Any:
        lat, lon, alt = self._ned_to_global(self.x[0:3])
        fix, sats = (3, 12) if self.scenario.gps_ok else (0, 0)
        return self.link.mav.gps_raw_int_encode(
            self.time_usec, fix, lat, lon, int(alt * 1000), 80, 120, 0, 65535, sats
        )

    def _b_home(self) -> Any:
        sc = self.scenario
        return self.link.mav.home_position_encode(
            int(round(sc.home_lat_deg * 1e7)),
            int(round(sc.home_lon_deg * 1e7)),
            int(sc.home_alt_m * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self.time_usec,
        )

    def _b_ext_state(self) -> Any:
        if self.landed:
            ls = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif self.mode is FlightMode.LAND:
            ls = mavlink.MAV_LANDED_STATE_LANDING
        else:
            ls = mavlink.MAV_LANDED_STATE_IN_AIR
        return self.link.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_MC, ls)

    def _b_battery(self) -> Any:
        volt, rem = self._battery()
        cells = [65535] * 10
        cells[0] = min(int(volt * 1000), 65534)
        return self.link.mav.battery_status_encode(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            2500,
            cells,
            -1,
            -1,
            -1,
            int(round(rem * 100)),
        )

    def _b_imu(self) -> Any:
        x = self.x
        return self.link.mav.highres_imu_encode(
            self.time_usec,
            0.0,
            0.0,
            -self.g,
            *map(float, x[10:13]),
            0.2,
            0.0,
            0.4,
            955.0,
            0.0,
            0.0,
            25.0,
            0x3F,
        )

    # --------------------------------------------------------------- hooks
    def _sensor_bits(self) -> tuple[int, int, int]:
        health = _SENSORS
        if not self.scenario.gps_ok:
            health &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
        if self._check_arm() is None:
            health |= mavlink.MAV_SYS_STATUS_PREARM_CHECK
        present = _SENSORS | mavlink.MAV_SYS_STATUS_PREARM_CHECK
        return present, present, health

    def _battery(self) -> tuple[float, float]:
        cell_v = 3.5 + 0.7 * self.battery
        return cell_v * self.scenario.battery_cells, self.battery

    def _check_arm(self) -> str | None:
        if self.scenario.prearm_failure is not None:
            return self.scenario.prearm_failure
        if not self.scenario.gps_ok and self.mode in (FlightMode.HOLD, FlightMode.POSCTL):
            return "GPS fix too low"
        if self.battery <= 0.0:
            return "Battery empty"
        return None

    def _check_disarm(self, forced: bool) -> str | None:
        if not self.landed and not forced:
            return "vehicle not landed"
        return None

    def _check_mode(self, mode: FlightMode) -> str | None:
        if mode is FlightMode.OFFBOARD and self.scenario.offboard_denied_reason is not None:
            return self.scenario.offboard_denied_reason
        if mode not in (FlightMode.OFFBOARD, FlightMode.HOLD, FlightMode.POSCTL, FlightMode.LAND):
            return f"Mode {mode.name} not supported by the emulator"
        return super()._check_mode(mode)

    def _on_mode_change(self, old: FlightMode, new: FlightMode) -> None:
        x = self.x
        if new in (FlightMode.HOLD, FlightMode.POSCTL, FlightMode.LAND):
            self.hold_position = x[0:3].copy()
            self.hold_yaw = float(quat_to_euler(x[6:10])[2])

    def _on_arm_change(self, armed: bool) -> None:
        self.rate_ctrl.reset()
        if armed:
            x = self.x
            self.hold_position = x[0:3].copy()
            self.hold_yaw = float(quat_to_euler(x[6:10])[2])

    def _on_message(self, msg: Any) -> None:
        if msg.get_type() != "SET_ATTITUDE_TARGET":
            return
        if msg.target_system not in (0, self.link_config.system_id):
            return
        vals = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust)
        if not all(math.isfinite(v) for v in vals):
            return  # PX4 drops non-finite set-points
        if not msg.type_mask & ATT_TYPE_MASK_IGNORE_ATTITUDE:
            return  # attitude set-points are not emulated (only body rates + thrust)
        self.rates_sp = np.array(vals[:3], dtype=float)
        self.thrust_sp = float(np.clip(vals[3], 0.0, 1.0))
        self.note_setpoint()
        if self.setpoint_log_enabled:
            self.setpoint_log.append(
                (time.monotonic(), float(vals[0]), float(vals[1]), float(vals[2]), float(vals[3]))
            )

    # --------------------------------------------------------------- physics
    def _physics_step(self, t_s: float, dt_s: float) -> None:
        x = self.x
        q = x[6:10]
        rates = x[10:13]
        if not self.armed:
            u = np.zeros(4)
            self.rate_ctrl.reset()
        else:
            if self.mode is FlightMode.OFFBOARD:
                rate_sp, thrust = self.rates_sp, self.thrust_sp
            else:
                vz = LAND_SPEED_M_S if self.mode is FlightMode.LAND else None
                if self.landed and self.mode is not FlightMode.LAND and self.hold_position[2] >= -0.05:
                    # Armed on the ground in HOLD: idle (PX4 spins motors at idle, no take-off).
                    q_sp, thrust = euler_to_quat(0.0, 0.0, self.hold_yaw), 0.05
                else:
                    q_sp, thrust = self.pos_ctrl.update(
                        x[0:3], x[3:6], q, self.hold_position, self.hold_yaw, vz
                    )
                rate_sp = attitude_rate_setpoint(q, q_sp)
            torque_n = self.rate_ctrl.update(rates, rate_sp, dt_s, self.landed)
            u = np.concatenate(([thrust * self.thrust_full_n], self.scale.torque_from_normalized(torque_n)))
            self.battery = max(0.0, self.battery - self.scenario.battery_drain_per_s * dt_s)
        self.last_u = u
        self.physics.step(t_s, dt_s, u.reshape(1, 4))
        self._ground_contact(t_s, u)

    def _ground_contact(self, t_s: float, u: FloatArray) -> None:
        st = np.array(self.physics.state, dtype=float, copy=True)
        x = st[0]
        weight = self.mass_kg * self.g
        on_ground = x[2] >= 0.0 and (x[5] >= 0.0 or u[0] < weight)
        if on_ground:
            yaw = float(quat_to_euler(x[6:10])[2])
            x[2] = 0.0
            x[3:6] = 0.0
            x[6:10] = euler_to_quat(0.0, 0.0, yaw)
            x[10:13] = 0.0
            self.physics.reset(st)
            if not self.landed:
                self._landed_since_s = t_s
            self.landed = u[0] < weight
        else:
            self.landed = False
        if self.landed and self.armed and self.mode is FlightMode.LAND and t_s - self._landed_since_s > 1.0:
            self.disarm("Landing detected, disarmed")  # PX4 COM_DISARM_LAND (default 2 s; 1 s here)


def main(argv: list[str] | None = None) -> None:
    """CLI: ``python -m flight.px4_emulator --port 14540 [--prearm-failure TEXT]``."""
    ap = argparse.ArgumentParser(description="PX4-like MAVLink vehicle around the bench plant")
    ap.add_argument("--port", type=int, default=14540, help="GCS/MAVSDK UDP port to send to")
    ap.add_argument("--host", default="127.0.0.1", help="GCS host (loopback)")
    ap.add_argument("--local-port", type=int, default=0, help="vehicle UDP port (0 = any)")
    ap.add_argument("--prearm-failure", default=None, help="refuse arming with this reason")
    ap.add_argument("--hover-thrust", type=float, default=0.5, help="MPC_THR_HOVER [-]")
    ap.add_argument("--no-realtime", action="store_true", help="free-run instead of wall-clock pacing")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many simulated s")
    args = ap.parse_args(argv)
    sc = FlightScenario(prearm_failure=args.prearm_failure, hover_thrust=args.hover_thrust)
    emu = Px4Emulator(
        LinkConfig(remote_port=args.port, remote_host=args.host, local_port=args.local_port),
        sc,
        realtime=not args.no_realtime,
    )
    print(f"px4_emulator: sending to {args.host}:{args.port} from udp port {emu.link.local_port}", flush=True)
    try:
        emu.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()


if __name__ == "__main__":
    main()

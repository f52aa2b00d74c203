"""The 3-DoF gimbal rig behind a MAVLink endpoint that behaves like PX4 1.11 on the rig.

Reuses :class:`flight.mavlink_vehicle.MavlinkVehicle` (HEARTBEAT, custom modes, COMMAND_ACK,
streams at SET_MESSAGE_INTERVAL rates, offboard loss after ``COM_OF_LOSS_T`` = 0.5 s) and adds:

* the plant's rig dynamics (``plant.rig.GimbalRig``),
* SET_ACTUATOR_CONTROL_TARGET group 0 (roll, pitch, yaw in [-1, 1], thrust in [0, 1]) applied
  through :class:`flight.actuators.ActuatorScale` (the same normalization the rig adapter uses),
* ATTITUDE / ATTITUDE_QUATERNION / HIGHRES_IMU streams.

Outside OFFBOARD (or disarmed) the motors get zero (PX4 on the rig has no meaningful position
mode; the bench treats HOLD as "motors off"). Run: ``python -m gimbal_rig.emulator --port N``.

Bench run start (emulation only): ``MAV_CMD_USER_1`` (31010) with ``param1 = 1`` marks the start
of a bench run (``RigAdapter.mark_run_start``). With ``hold_until_start`` the rig is held at its
initial attitude until then (the operator's hand on the real rig), and the physics (and so the
scenario's disturbances: load attach time, fan on/off) run on the run's clock ``t_s - t_start``
from then on, so a scripted step at ``attach_s`` happens at the same run time as in ``bench run``.
A real PX4 answers this command UNSUPPORTED; the adapter sends it only to an emulator.
"""

from __future__ import annotations

import argparse
import math
import time
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink

from flight.actuators import ActuatorScale, actuator_scale_from_params
from flight.mavlink_vehicle import FlightMode, LinkConfig, MavlinkVehicle
from flight.px4_control import euler_to_quat, quat_to_euler
from flight.px4_emulator import Physics
from plant.params import RigParams
from plant.rig import GimbalRig

#: MAV_CMD_USER_1: the bench's "run starts now" marker (emulators only).
CMD_RUN_START = 31010

FloatArray = NDArray[np.float64]

_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
)


def default_rig() -> tuple[Physics, ActuatorScale]:
    """The bench rig plant at nominal parameters and its actuator full scale."""

    params = RigParams()
    return GimbalRig(params, n=1), actuator_scale_from_params(params)


class RigEmulator(MavlinkVehicle):
    """PX4 1.11-like autopilot on the gimbal rig.

    Parameters
    ----------
    link : LinkConfig
        MAVLink addresses (the rig sends to ``link.remote_port``).
    initial_euler_rad : (3,) initial roll, pitch, yaw [rad].
    physics, scale : plant and actuator full scale; default: the bench rig at nominal parameters.
    firmware_version : PX4 version reported (1.11.3 on the real rig).
    realtime, dt_s : pacing and step [s].
    hold_until_start : bool
        Hold the rig at ``initial_euler_rad`` (rates zero) until :data:`CMD_RUN_START` arrives and
        step the physics on the run clock from then (module docstring). False: free from boot.
    """

    def __init__(
        self,
        link: LinkConfig,
        *,
        initial_euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0),
        physics: Physics | None = None,
        scale: ActuatorScale | None = None,
        firmware_version: tuple[int, int, int] = (1, 11, 3),
        realtime: bool = True,
        dt_s: float = 0.004,
        hold_until_start: bool = False,
    ) -> None:
        super().__init__(link, firmware_version=firmware_version, dt_s=dt_s, realtime=realtime)
        if physics is None:
            physics, s_default = default_rig()
            scale = scale or s_default
        if scale is None:
            raise ValueError("an injected physics needs its ActuatorScale")
        self.physics = physics
        self.scale = scale
        self.controls = np.zeros(4)  # roll, pitch, yaw [-1, 1], thrust [0, 1]
        self.last_u = np.zeros(4)
        st = np.zeros((1, 17))
        st[0, 6:10] = euler_to_quat(*initial_euler_rad)
        self.physics.reset(st)
        self._x0 = np.array(self.physics.state, dtype=float, copy=True)
        #: Adapter -> emulator latency of each received control message [s] (same-host only).
        self.command_latency_s: deque[float] = deque(maxlen=100_000)
        self.hold_until_start = hold_until_start
        #: Emulator time [s] at which the bench run started (None: not yet).
        self.run_t0_s: float | None = None
        self.add_stream(mavlink.MAVLINK_MSG_ID_ATTITUDE, self._b_attitude, 50.0)
        self.add_stream(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, self._b_attitude_q, 50.0)
        self.add_stream(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, self._b_imu, 50.0)

    @property
    def x(self) -> FloatArray:
        """Current state row (17,)."""
        return np.asarray(self.physics.state[0], dtype=float)

    def _b_attitude(self) -> Any:
        x = self.x
        return self.link.mav.attitude_encode(
            self.time_boot_ms, *map(float, quat_to_euler(x[6:10])), *map(float, x[10:13])
        )

    def _b_attitude_q(self) -> Any:
        x = self.x
        return self.link.mav.attitude_quaternion_encode(
            self.time_boot_ms, *map(float, x[6:10]), *map(float, x[10:13]), [0.0] * 4
        )

    def _b_imu(self) -> Any:
        x = self.x
        return self.link.mav.highres_imu_encode(
            self.time_usec, 0.0, 0.0, -9.81, *map(float, x[10:13]), 0.2, 0.0, 0.4, 955.0, 0.0, 0.0, 25.0, 0x3F
        )

    def _sensor_bits(self) -> tuple[int, int, int]:
        present = _SENSORS | mavlink.MAV_SYS_STATUS_PREARM_CHECK
        return present, present, present

    def _check_mode(self, mode: FlightMode) -> str | None:
        if mode not in (FlightMode.OFFBOARD, FlightMode.HOLD, FlightMode.STABILIZED, FlightMode.MANUAL):
            return f"Mode {mode.name} not available on the rig"
        return super()._check_mode(mode)

    def _handle_command(self, msg: Any) -> None:
        if int(msg.command) == CMD_RUN_START and msg.target_system in (0, self.link_config.system_id):
            if self.run_t0_s is None and float(msg.param1) == 1.0:
                self.run_t0_s = self.t_s
                self.status_text(mavlink.MAV_SEVERITY_INFO, "bench run started")
            self._ack(CMD_RUN_START, int(mavlink.MAV_RESULT_ACCEPTED), msg)
            return
        super()._handle_command(msg)

    def _on_message(self, msg: Any) -> None:
        if msg.get_type() != "SET_ACTUATOR_CONTROL_TARGET" or msg.group_mlx != 0:
            return
        if msg.target_system not in (0, self.link_config.system_id):
            return
        c = [float(v) for v in msg.controls[:4]]
        if not all(math.isfinite(v) for v in c):
            return  # PX4 ignores non-finite actuator set-points
        self.controls = np.array(
            [np.clip(c[0], -1, 1), np.clip(c[1], -1, 1), np.clip(c[2], -1, 1), np.clip(c[3], 0, 1)]
        )
        self.note_setpoint()
        # the bench adapter stamps time_usec with CLOCK_MONOTONIC, shared by processes on one host
        self.command_latency_s.append(time.monotonic() - msg.time_usec * 1e-6)

    def _physics_step(self, t_s: float, dt_s: float) -> None:
        if self.armed and self.mode is FlightMode.OFFBOARD:
            c = self.controls
            u = np.concatenate(
                ([self.scale.thrust_from_normalized(c[3])], self.scale.torque_from_normalized(c[:3]))
            )
        else:
            u = np.zeros(4)
        self.last_u = u
        if self.hold_until_start and self.run_t0_s is None:
            self.physics.reset(self._x0)  # held at the initial attitude until the run starts
            return
        t_run = t_s - self.run_t0_s if self.run_t0_s is not None else t_s
        self.physics.step(t_run, dt_s, u.reshape(1, 4))


def main(argv: list[str] | None = None) -> None:
    """CLI: ``python -m gimbal_rig.emulator --port 14550``."""
    ap = argparse.ArgumentParser(description="PX4 1.11-like gimbal rig on MAVLink")
    ap.add_argument("--port", type=int, default=14550, help="adapter UDP port to send to")
    ap.add_argument("--firmware", default="1.11.3", help="PX4 version to report")
    args = ap.parse_args(argv)
    major, minor, patch = (int(v) for v in args.firmware.split("."))
    emu = RigEmulator(LinkConfig(remote_port=args.port), firmware_version=(major, minor, patch))
    print(f"rig emulator: sending to 127.0.0.1:{args.port} from udp port {emu.link.local_port}", flush=True)
    try:
        emu.run()
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()


if __name__ == "__main__":
    main()

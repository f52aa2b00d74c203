"""PX4-like emulator, driven in lock-step by a pymavlink "GCS" on loopback (no MAVSDK here)."""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flight.actuators import actuator_scale_from_params
from flight.mavlink_vehicle import (
    FlightMode,
    LinkConfig,
    UdpLink,
    decode_px4_sw_version,
    flight_mode_from_custom,
    px4_custom_mode,
    px4_sw_version,
)
from flight.px4_control import RateController
from flight.px4_emulator import FlightScenario, Px4Emulator

pytestmark = pytest.mark.realtime  # on the wall clock: one at a time (tests/conftest.py)


def free_port() -> int:
    """A free loopback UDP port (tests/ports.py if present, else bind port 0)."""
    try:
        from ports import free_port as shared_free_port  # type: ignore[import-not-found]

        return int(shared_free_port())
    except ImportError:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
        s.close()
        return port


def make_emulator(port: int, scenario: FlightScenario | None = None, realtime: bool = False) -> Px4Emulator:
    """The emulator around the real bench plant (nominal parameters)."""
    return Px4Emulator(LinkConfig(remote_port=port), scenario, realtime=realtime)


class Gcs:
    """A pymavlink ground station bound to ``port``; talks to the emulator in lock-step."""

    def __init__(self, port: int, emu: Px4Emulator) -> None:
        self.link = UdpLink(
            ("127.0.0.1", emu.link.local_port), local_port=port, system_id=245, component_id=190
        )
        self.emu = emu
        self.inbox: list = []

    def pump(self, seconds: float) -> None:
        for _ in range(max(1, int(round(seconds / self.emu.dt_s)))):
            self.emu.step()
            self.inbox.extend(self.link.poll())

    def command(self, cmd: int, *params: float) -> int:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.link.mav.command_long_send(1, 1, cmd, 0, *p)
        for _ in range(50):
            self.pump(self.emu.dt_s)
            for m in self.inbox:
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    self.inbox.remove(m)
                    return int(m.result)
        raise AssertionError(f"no COMMAND_ACK for {cmd}")

    def rates(self, thrust: float, rates: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.link.mav.set_attitude_target_send(0, 1, 1, 1 << 7, [1.0, 0, 0, 0], *rates, thrust)

    def set_mode(self, mode: FlightMode) -> int:
        main, sub = mode.value
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, float(main), float(sub))

    def close(self) -> None:
        self.link.close()
        self.emu.stop()


@pytest.fixture
def gcs() -> Gcs:
    port = free_port()
    g = Gcs(port, make_emulator(port))
    yield g
    g.close()


def test_px4_custom_mode_and_version_encoding_match_px4() -> None:
    assert FlightMode.OFFBOARD.custom_mode == 0x00060000
    assert FlightMode.HOLD.custom_mode == 0x03040000
    assert FlightMode.POSCTL.custom_mode == 0x00030000
    assert flight_mode_from_custom(0x06040000) is FlightMode.LAND
    assert px4_custom_mode(4, 3) == FlightMode.HOLD.custom_mode
    assert px4_sw_version(1, 11, 3) == 0x010B03FF
    assert decode_px4_sw_version(px4_sw_version(1, 13, 2)) == (1, 13, 2)


def test_rate_controller_drives_rate_error_with_px4_gains() -> None:
    rc = RateController()
    out = rc.update(np.zeros(3), np.array([1.0, -1.0, 0.5]), 0.004, landed=True)
    # P only on the first step: MC_ROLLRATE_P = 0.15, MC_YAWRATE_P = 0.2.
    np.testing.assert_allclose(out, [0.15, -0.15, 0.1], atol=1e-12)
    assert np.all(np.abs(rc.update(np.zeros(3), np.full(3, 100.0), 0.004, landed=False)) <= 1.0)


def test_actuator_scale_is_the_plant_capability() -> None:
    from plant.params import max_thrust_n, max_torque_nm, nominal

    s = actuator_scale_from_params(nominal())
    assert s.thrust_max_n == pytest.approx(max_thrust_n(nominal()))
    np.testing.assert_allclose(
        s.torque_from_normalized([1.0, -1.0, 0.5]), np.array(max_torque_nm(nominal())) * [1, -1, 0.5]
    )
    with pytest.raises(ValueError):
        s.normalize_torque([math.nan, 0.0, 0.0])


@pytest.mark.sockets
def test_heartbeat_reports_px4_quadrotor_in_hold(gcs: Gcs) -> None:
    gcs.pump(1.1)
    hb = [m for m in gcs.inbox if m.get_type() == "HEARTBEAT"]
    assert hb, "no heartbeat in 1.1 s"
    assert hb[-1].autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb[-1].type == mavlink.MAV_TYPE_QUADROTOR
    assert hb[-1].base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb[-1].custom_mode == FlightMode.HOLD.custom_mode
    ss = [m for m in gcs.inbox if m.get_type() == "SYS_STATUS"][-1]
    assert ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK


@pytest.mark.sockets
def test_offboard_denied_until_setpoints_stream(gcs: Gcs) -> None:
    assert gcs.set_mode(FlightMode.OFFBOARD) == mavlink.MAV_RESULT_DENIED
    assert gcs.emu.mode is FlightMode.HOLD
    gcs.rates(0.3)
    gcs.pump(0.05)
    assert gcs.set_mode(FlightMode.OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.emu.mode is FlightMode.OFFBOARD


@pytest.mark.sockets
def test_offboard_loss_switches_to_hold_after_com_of_loss_t(gcs: Gcs) -> None:
    gcs.rates(0.3)
    gcs.pump(0.02)
    assert gcs.set_mode(FlightMode.OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED
    t_last = gcs.emu.last_setpoint_t_s
    gcs.pump(0.4)
    assert gcs.emu.mode is FlightMode.OFFBOARD
    gcs.pump(0.2)
    assert gcs.emu.mode is FlightMode.HOLD
    t_switch, _, _, why = gcs.emu.mode_log[-1]
    assert why == "offboard loss"
    assert 0.5 <= t_switch - t_last <= 0.5 + 2 * gcs.emu.dt_s


@pytest.mark.sockets
def test_arm_refused_with_preflight_reason_when_scenario_fails_prearm() -> None:
    port = free_port()
    g = Gcs(port, make_emulator(port, FlightScenario(prearm_failure="Accel #0 uncalibrated")))
    try:
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_DENIED
        texts = [m.text for m in g.inbox if m.get_type() == "STATUSTEXT"]
        assert "Preflight Fail: Accel #0 uncalibrated" in texts
        assert not g.emu.armed
    finally:
        g.close()


@pytest.mark.sockets
def test_hover_thrust_calibration_balances_weight(gcs: Gcs) -> None:
    assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    gcs.rates(0.7)
    gcs.pump(0.02)
    assert gcs.set_mode(FlightMode.OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED
    for _ in range(30):  # climb 0.6 s at 0.6 thrust (~1 m/s)
        gcs.rates(0.6)
        gcs.pump(0.02)
    assert -gcs.emu.x[2] > 0.1
    v0 = gcs.emu.x[5]
    for _ in range(25):  # then hover thrust for 0.5 s: only drag (~0.2 m/s^2 at 1 m/s) slows the climb
        gcs.rates(0.5)
        gcs.pump(0.02)
    assert abs(gcs.emu.x[5] - v0) < 0.15
    assert gcs.emu.last_u[0] == pytest.approx(gcs.emu.mass_kg * 9.81, rel=1e-6)


@pytest.mark.sockets
def test_set_message_interval_changes_stream_rate(gcs: Gcs) -> None:
    msg_id = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
    assert (
        gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 10_000.0)
        == mavlink.MAV_RESULT_ACCEPTED
    )
    gcs.inbox.clear()
    gcs.pump(1.0)
    n = sum(m.get_type() == "HIGHRES_IMU" for m in gcs.inbox)
    assert 95 <= n <= 105
    assert (
        gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), -1.0) == mavlink.MAV_RESULT_ACCEPTED
    )
    gcs.inbox.clear()
    gcs.pump(0.5)
    assert not any(m.get_type() == "HIGHRES_IMU" for m in gcs.inbox)


@pytest.mark.sockets
def test_request_message_returns_autopilot_version(gcs: Gcs) -> None:
    assert (
        gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        == mavlink.MAV_RESULT_ACCEPTED
    )
    gcs.pump(0.01)
    av = [m for m in gcs.inbox if m.get_type() == "AUTOPILOT_VERSION"]
    assert av and decode_px4_sw_version(av[-1].flight_sw_version) == gcs.emu.firmware_version


@pytest.mark.sockets
def test_garbage_datagrams_are_survived(gcs: Gcs) -> None:
    rng = np.random.default_rng(3)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for _ in range(20):
        s.sendto(rng.integers(0, 256, 64, dtype=np.uint8).tobytes(), ("127.0.0.1", gcs.emu.link.local_port))
    s.sendto(b"\xfd\x09" + b"\x00" * 30, ("127.0.0.1", gcs.emu.link.local_port))  # truncated v2 frame
    s.close()
    gcs.pump(0.05)
    assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.emu.armed


@pytest.mark.sockets
def test_land_descends_and_disarms_on_touchdown(gcs: Gcs) -> None:
    gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    gcs.rates(0.7)
    gcs.pump(0.02)
    gcs.set_mode(FlightMode.OFFBOARD)
    for _ in range(50):
        gcs.rates(0.65)
        gcs.pump(0.02)
    assert gcs.command(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == mavlink.MAV_RESULT_DENIED  # in air
    gcs.pump(12.0)
    assert not gcs.emu.armed
    assert gcs.emu.x[2] == pytest.approx(0.0, abs=1e-6)

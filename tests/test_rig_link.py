"""Gimbal-rig adapter (pymavlink) against the PX4 1.11-like rig emulator on loopback."""

from __future__ import annotations

import math
import os
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_flight_emulator import free_port

from flight.actuators import actuator_scale_from_params
from flight.mavlink_vehicle import FlightMode, LinkConfig
from flight.px4_control import quat_to_euler
from gimbal_rig.adapter import (
    POLL_MAX_MESSAGES,
    ArmNotConfirmed,
    CutReason,
    RigAdapter,
    RigLimits,
    RigLinkError,
    UnsupportedFirmware,
)
from gimbal_rig.emulator import RigEmulator
from plant.params import RigParams

pytestmark = [pytest.mark.sockets, pytest.mark.realtime]
SCALE = actuator_scale_from_params(RigParams())


def pair(
    limits: RigLimits | None = None, euler0: tuple[float, float, float] = (0.0, 0.0, 0.0), fw=(1, 11, 3)
) -> tuple[RigEmulator, RigAdapter]:
    port = free_port()
    ad = RigAdapter(f"udpin:127.0.0.1:{port}", SCALE, limits or RigLimits())
    emu = RigEmulator(LinkConfig(remote_port=port), initial_euler_rad=euler0, firmware_version=fw)
    emu.start()
    return emu, ad


def pd_torque(ad: RigAdapter) -> np.ndarray:
    """Test-only PD on roll/pitch/yaw-rate (J about the joint ~ 0.025 kg m^2)."""
    e, w = np.nan_to_num(ad.euler_rad), np.nan_to_num(ad.rates_rad_s)
    return np.array([-0.6 * e[0] - 0.08 * w[0], -0.6 * e[1] - 0.08 * w[1], -0.02 * w[2]])


def test_arming_needs_explicit_flag_and_confirmation() -> None:
    emu, ad = pair()
    try:
        ad.connect()
        with pytest.raises(ArmNotConfirmed):
            ad.arm(arm=True, confirm=lambda: False)
        with pytest.raises(ArmNotConfirmed):
            ad.arm(arm=1, confirm=lambda: True)  # type: ignore[arg-type]
        assert not emu.armed
    finally:
        ad.close()
        emu.stop()


def test_newer_px4_without_actuator_control_target_is_refused() -> None:
    emu, ad = pair(fw=(1, 14, 0))
    try:
        with pytest.raises(UnsupportedFirmware, match="1.14.0"):
            ad.connect()
    finally:
        ad.close()
        emu.stop()


def test_stabilization_from_tilt_completes_then_disarms() -> None:
    emu, ad = pair(euler0=(math.radians(15.0), math.radians(-10.0), 0.0))
    try:
        assert ad.connect() == (1, 11, 3)
        ad.arm(arm=True, confirm=lambda: True)
        assert emu.armed and emu.mode is FlightMode.OFFBOARD
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            ad.send_torque(pd_torque(ad), 0.3, time.monotonic())
            time.sleep(0.005)
        assert np.degrees(np.max(np.abs(quat_to_euler(emu.x[6:10])[:2]))) < 2.0
        assert ad.cut_reason is None
        ad.disarm()
        assert not emu.armed
    finally:
        ad.close()
        emu.stop()


def test_stalled_command_stream_zeroes_motors_within_watchdog() -> None:
    limits = RigLimits(watchdog_s=0.2)
    emu, ad = pair(limits)
    try:
        ad.connect()
        ad.arm(arm=True, confirm=lambda: True)
        for _ in range(100):
            ad.send_torque(pd_torque(ad), 0.3, time.monotonic())
            time.sleep(0.005)
        assert emu.last_u[0] > 0.0
        t_stop = time.monotonic()
        while emu.last_u[0] > 0.0 and time.monotonic() - t_stop < 2.0:
            time.sleep(0.002)
        assert time.monotonic() - t_stop < limits.watchdog_s + 0.1
        assert ad.cut_reason is CutReason.WATCHDOG
        assert np.all(emu.last_u == 0.0)
    finally:
        ad.close()
        emu.stop()


def test_angle_envelope_breach_cuts_motors() -> None:
    emu, ad = pair(RigLimits(max_angle_deg=5.0))
    try:
        ad.connect()
        ad.arm(arm=True, confirm=lambda: True)
        t_end = time.monotonic() + 2.0
        while ad.cut_reason is None and time.monotonic() < t_end:
            ad.send_torque([0.3, 0.0, 0.0], 0.3, time.monotonic())
            time.sleep(0.005)
        assert ad.cut_reason is CutReason.ANGLE_ENVELOPE
        time.sleep(0.1)
        assert np.all(emu.last_u == 0.0) and not emu.armed
        assert np.all(ad.send_torque([0.3, 0.0, 0.0], 0.3, time.monotonic()) == 0.0)
    finally:
        ad.close()
        emu.stop()


def test_garbage_on_the_link_is_survived() -> None:
    emu, ad = pair()
    try:
        ad.connect()
        port = int(ad.conn.port.getsockname()[1])
        rng = np.random.default_rng(7)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for _ in range(30):
            s.sendto(rng.integers(0, 256, 80, dtype=np.uint8).tobytes(), ("127.0.0.1", port))
        s.close()
        t0 = ad.attitude_t_mono
        time.sleep(0.2)
        assert ad.attitude_t_mono > t0  # still receiving attitude after the junk
        ad.arm(arm=True, confirm=lambda: True)
        assert emu.armed
    finally:
        ad.close()
        emu.stop()


def test_known_torque_gives_known_angular_acceleration() -> None:
    """Adapter normalization -> MAVLink -> emulator mixer input is the torque asked for."""
    port = free_port()
    emu = RigEmulator(LinkConfig(remote_port=port), realtime=False)
    ad = RigAdapter(f"udpin:127.0.0.1:{port}", SCALE, RigLimits(throttle_ramp_s=0.0, watchdog_s=5.0))
    try:
        for _ in range(300):
            emu.step()
            ad.poll()
        ad.firmware = (1, 11, 3)
        ad._send_controls(np.zeros(4))  # noqa: SLF001 - lock-step: stream before OFFBOARD
        emu.step()
        emu.armed = True
        emu.set_mode(FlightMode.OFFBOARD, "test")
        ad._engaged, ad._armed_mono, ad._last_cmd_mono = True, -1e9, time.monotonic()  # noqa: SLF001
        tau = np.array([0.4, 0.0, 0.0])
        w_hist = []
        for _ in range(40):  # 0.16 s: motor lag (tau_m = 30 ms) settles
            ad.send_torque(tau, 0.35, time.monotonic())
            emu.step()
            w_hist.append(emu.x[10])
        np.testing.assert_allclose(emu.last_u[1:], tau, atol=1e-6)  # float32 on the wire
        rp = RigParams()
        j_xx = rp.quad.inertia_kg_m2[0] + rp.quad.mass_kg * rp.cog_offset_m**2
        alpha = (w_hist[-1] - w_hist[-6]) / (5 * emu.dt_s)
        phi = emu.x[7] * 2.0  # small angle
        pendulum = rp.quad.mass_kg * 9.81 * rp.cog_offset_m * math.sin(phi)
        assert alpha == pytest.approx((tau[0] - pendulum) / j_xx, rel=0.15)
    finally:
        ad.close()
        emu.stop()


def test_a_link_whose_every_read_fails_ends_each_poll_and_connect_times_out() -> None:
    # a serial port unplugged (or a closed socket): pymavlink raises on every read. poll() used to
    # retry at once, forever: connect never reached its timeout, the safety loop never its checks
    ad = RigAdapter(f"udpin:127.0.0.1:{free_port()}", SCALE)
    try:

        def dead(**_: object) -> None:
            raise OSError(5, "Input/output error")

        ad.conn.recv_match = dead
        ad.poll()
        assert ad.read_errors == 1
        with pytest.raises(RigLinkError, match="no heartbeat"):
            ad.connect(timeout_s=0.2)
        assert ad.read_errors > 1
    finally:
        ad.close()


def test_a_flooding_link_hands_the_safety_loop_back_after_a_bounded_poll() -> None:
    ad = RigAdapter(f"udpin:127.0.0.1:{free_port()}", SCALE)
    try:

        class _Msg:
            def get_type(self) -> str:
                return "SYS_STATUS"

        ad.conn.recv_match = lambda **_: _Msg()  # never runs dry
        ad.poll()
        assert ad.rx_counts["SYS_STATUS"] == POLL_MAX_MESSAGES
    finally:
        ad.close()


def test_a_serial_device_opens_and_its_heartbeat_is_read() -> None:
    # the README's real rig is `--mavlink /dev/ttyACM0`: pymavlink opens it through pyserial, which
    # it does not depend on itself (a fresh install died with ModuleNotFoundError there)
    master, slave = os.openpty()
    ad = RigAdapter(os.ttyname(slave), SCALE, baud=921600)
    try:
        px4 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        hb = px4.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)
        os.write(master, hb.pack(px4))
        for _ in range(200):
            ad.poll()
            if ad.rx_counts.get("HEARTBEAT"):
                break
            time.sleep(0.005)
        assert ad.rx_counts.get("HEARTBEAT") == 1 and math.isfinite(ad.heartbeat_t_mono)
    finally:
        ad.close()
        os.close(master)
        os.close(slave)

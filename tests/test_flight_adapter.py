"""Flight adapter on real MAVSDK 4.x against the PX4-like emulator (loopback, own ports per test)."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest
from test_flight_emulator import free_port, make_emulator

from flight.adapter import (
    ArmRefused,
    CommandRejected,
    FlightAdapter,
    OffboardEnd,
    OffboardRefused,
    PreflightError,
    SafetyLimits,
)
from flight.mavlink_vehicle import FlightMode
from flight.px4_emulator import FlightScenario, Px4Emulator

pytestmark = [pytest.mark.sockets, pytest.mark.realtime]


def run(coro):  # noqa: ANN001, ANN201 - tiny asyncio runner for sync pytest
    return asyncio.run(asyncio.wait_for(coro, timeout=60.0))


def start(scenario: FlightScenario | None = None) -> tuple[Px4Emulator, str]:
    port = free_port()
    emu = make_emulator(port, scenario, realtime=True)
    emu.start()
    return emu, f"udpin://127.0.0.1:{port}"


async def ready(fa: FlightAdapter) -> None:
    await fa.connect(timeout_s=10.0)
    await fa.preflight(timeout_s=10.0)


class Level:
    """Test-only controller: level attitude (rates = -K euler), PD altitude -> thrust."""

    def __init__(self, alt_sp_m: float) -> None:
        self.alt_sp_m = alt_sp_m
        self.yaw_rate = 0.0

    def __call__(self, fa: FlightAdapter) -> tuple[np.ndarray, float]:
        s = fa.state
        e = np.nan_to_num(s.euler)
        rates = np.array([-4.0 * e[0], -4.0 * e[1], self.yaw_rate])
        alt = -s.position[2] if np.isfinite(s.position[2]) else 0.0
        vz = s.velocity[2] if np.isfinite(s.velocity[2]) else 0.0
        thrust = 0.5 + 0.12 * (self.alt_sp_m - alt) + 0.15 * vz
        return rates, float(np.clip(thrust, 0.2, 0.8))


async def fly(fa: FlightAdapter, law: Level, seconds: float, tick0: int) -> int:
    tick = tick0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end and fa.offboard_engaged:
        rates, thrust = law(fa)
        tick += 1
        fa.submit(tick, rates, thrust, time.monotonic())
        await asyncio.sleep(0.02)
    return tick


def test_submit_rejects_non_finite_command_without_forwarding() -> None:
    fa = FlightAdapter()
    with pytest.raises(CommandRejected):
        fa.submit(1, np.array([math.nan, 0.0, 0.0]), 0.5, 0.0)
    with pytest.raises(CommandRejected):
        fa.submit(2, np.zeros(2), 0.5, 0.0)
    assert fa.commands_rejected == 2 and fa.commands_sent == 0


def test_hover_and_yaw_rate_sequence_then_hold_and_land() -> None:
    emu, url = start()

    async def main() -> None:
        async with FlightAdapter(url) as fa:
            await ready(fa)
            await fa.arm()
            await fa.start_offboard(thrust=0.55)
            law = Level(alt_sp_m=2.0)
            tick = await fly(fa, law, 4.0, 0)  # climb and settle
            alts = []
            for _ in range(4):  # hover 2 s, sampled
                tick = await fly(fa, law, 0.5, tick)
                alts.append(-emu.x[2])
            # Hover: within 0.3 m of 2 m, level within 3 deg (stated tolerance of the test law).
            assert max(abs(a - 2.0) for a in alts) < 0.3
            assert np.degrees(np.max(np.abs(fa.state.euler[:2]))) < 3.0
            yaw0 = fa.state.euler[2]
            law.yaw_rate = math.radians(30.0)
            tick = await fly(fa, law, 1.0, tick)
            law.yaw_rate = 0.0
            tick = await fly(fa, law, 0.3, tick)
            dyaw = math.degrees(math.remainder(fa.state.euler[2] - yaw0, 2 * math.pi))
            assert dyaw == pytest.approx(30.0, abs=6.0)  # 30 deg/s for 1 s through MAVSDK + rate loop
            await fa.stop_offboard()
            assert fa.exit_reason is OffboardEnd.COMPLETED
            assert await fa.wait_for(lambda a: a.state.flight_mode == "HOLD", 3.0)
            await fa.land()
            assert await fa.wait_for(lambda a: not a.state.armed, 10.0)
            assert emu.x[2] == pytest.approx(0.0, abs=1e-6)

    try:
        run(main())
    finally:
        emu.stop()


def test_stalled_commands_make_adapter_command_hold_within_timeout() -> None:
    emu, url = start()
    limits = SafetyLimits(command_timeout_s=0.3)

    async def main() -> None:
        async with FlightAdapter(url, limits) as fa:
            await ready(fa)
            await fa.arm()
            await fa.start_offboard(thrust=0.55)
            tick = await fly(fa, Level(1.0), 1.5, 0)
            t_stall = time.monotonic()
            # The controller dies; MAVSDK keeps re-sending its last set-point at 20 Hz.
            await asyncio.wait_for(fa.failsafe_done.wait(), timeout=2.0)
            t_trip = time.monotonic() - t_stall
            assert fa.exit_reason is OffboardEnd.COMMAND_STALE
            assert t_trip < limits.command_timeout_s + 0.2
            assert tick > 0
            assert await fa.wait_for(lambda a: a.state.flight_mode == "HOLD", 3.0)
            assert emu.mode is FlightMode.HOLD
            # It was the bench, not PX4's offboard-loss failsafe, that took the vehicle back.
            assert emu.mode_log[-1][3] == "commanded"

    try:
        run(main())
    finally:
        emu.stop()


def test_geofence_breach_trips_hold() -> None:
    emu, url = start()

    async def main() -> None:
        async with FlightAdapter(url, SafetyLimits(geofence_max_altitude_m=0.5)) as fa:
            await ready(fa)
            await fa.arm()
            await fa.start_offboard(thrust=0.6)
            await fly(fa, Level(3.0), 5.0, 0)
            assert fa.exit_reason is OffboardEnd.GEOFENCE
            assert await fa.wait_for(lambda a: a.state.flight_mode == "HOLD", 3.0)
            assert -emu.x[2] < 1.5

    try:
        run(main())
    finally:
        emu.stop()


def test_refused_arm_is_reported_with_reason_and_nothing_flies() -> None:
    emu, url = start(FlightScenario(prearm_failure="Accel #0 uncalibrated"))

    async def main() -> None:
        async with FlightAdapter(url) as fa:
            await fa.connect(timeout_s=10.0)
            with pytest.raises(PreflightError, match="not armable"):
                await fa.preflight(timeout_s=3.0)
            with pytest.raises(ArmRefused) as err:
                await fa.arm()
            assert "Accel #0 uncalibrated" in err.value.reason
            assert err.value.result == "COMMAND_DENIED"

    try:
        run(main())
        assert not emu.armed and emu.setpoints_received == 0 and emu.x[2] == 0.0
    finally:
        emu.stop()


def test_refused_offboard_is_reported_with_reason_and_nothing_flies() -> None:
    emu, url = start(FlightScenario(offboard_denied_reason="Offboard not available: no local position"))

    async def main() -> None:
        async with FlightAdapter(url) as fa:
            await ready(fa)
            await fa.arm()
            with pytest.raises(OffboardRefused) as err:
                await fa.start_offboard(thrust=0.6)
            assert "no local position" in err.value.reason
            assert not fa.offboard_engaged
            await fa.disarm()

    try:
        run(main())
        assert all(new is not FlightMode.OFFBOARD for (_, _, new, _) in emu.mode_log)
        assert not emu.armed and emu.x[2] == 0.0
    finally:
        emu.stop()

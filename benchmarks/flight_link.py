"""Flight link benchmark: adapter -> MAVSDK -> MAVLink -> PX4 emulator, on loopback.

Measures the set-point rate the vehicle actually receives and the one-way latency (p50/p99)
when the controller submits at ``--rate-hz``, the telemetry rates the adapter receives, and the
time from a command stall to the bench's HOLD (adapter trip, then the vehicle's HOLD).
Run by hand: ``.venv/bin/python benchmarks/flight_link.py``; ends with one JSON line.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import time

import numpy as np

from flight.adapter import FlightAdapter, SafetyLimits
from flight.mavlink_vehicle import FlightMode, LinkConfig
from flight.px4_emulator import Px4Emulator

YAW_CODE_DEG_S = 0.001  # each tick's yaw-rate set-point = tick * this: identifies it on arrival


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


async def bench(seconds: float, rate_hz: float) -> dict[str, float]:
    port = free_port()
    emu = Px4Emulator(LinkConfig(remote_port=port), realtime=True)
    emu.start()
    limits = SafetyLimits(command_timeout_s=0.3)
    sent: dict[int, float] = {}
    try:
        async with FlightAdapter(f"udpin://127.0.0.1:{port}", limits) as fa:
            await fa.connect()
            await fa.preflight()
            await fa.arm()
            await fa.start_offboard(thrust=0.3)
            emu.setpoint_log_enabled = True
            counts0 = dict(fa.update_counts)
            t0 = time.monotonic()
            tick = 0
            period = 1.0 / rate_hz
            while time.monotonic() - t0 < seconds:
                tick += 1
                now = time.monotonic()
                sent[tick] = now
                fa.submit(tick, np.array([0.0, 0.0, np.radians(tick * YAW_CODE_DEG_S)]), 0.3, now)
                await asyncio.sleep(max(0.0, t0 + tick * period - time.monotonic()))
            dur = time.monotonic() - t0
            counts = {k: (v - counts0.get(k, 0)) / dur for k, v in fa.update_counts.items()}
            t_stall = time.monotonic()
            await asyncio.wait_for(fa.failsafe_done.wait(), 5.0)
            t_trip = time.monotonic() - t_stall
            while emu.mode is not FlightMode.HOLD and time.monotonic() - t_stall < 5.0:
                await asyncio.sleep(0.001)
            t_hold = time.monotonic() - t_stall
    finally:
        emu.stop()
    log = emu.setpoint_log
    lat, first_seen = [], set()
    for t_rx, _, _, yaw, _ in log:
        k = int(round(np.degrees(yaw) / YAW_CODE_DEG_S))
        if k in sent and k not in first_seen:
            first_seen.add(k)
            lat.append(t_rx - sent[k])
    lat_ms = np.array(lat) * 1e3
    return {
        "submit_rate_hz": rate_hz,
        "setpoints_received_hz": len(log) / dur,
        "distinct_setpoints_delivered_frac": len(first_seen) / max(1, tick),
        "latency_p50_ms": float(np.percentile(lat_ms, 50)),
        "latency_p99_ms": float(np.percentile(lat_ms, 99)),
        "telemetry_position_hz": counts.get("position_velocity_ned", 0.0),
        "telemetry_attitude_hz": counts.get("attitude_euler", 0.0),
        "telemetry_rates_hz": counts.get("angular_velocity_body", 0.0),
        "telemetry_battery_hz": counts.get("subscribe_battery", 0.0),
        "stall_to_trip_s": t_trip,
        "stall_to_vehicle_hold_s": t_hold,
        "command_timeout_s": limits.command_timeout_s,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rate-hz", type=float, default=100.0)
    args = ap.parse_args()
    print(json.dumps({"benchmark": "flight_link", **asyncio.run(bench(args.seconds, args.rate_hz))}))


if __name__ == "__main__":
    main()

"""Rig link benchmark: RigAdapter (pymavlink) -> rig emulator on loopback.

Measures the attitude rate the adapter receives at the requested stream rate, the control rate
the rig receives, and the time from a command stall to zero motors. Ends with one JSON line.
Run by hand: ``PYTHONPATH=. .venv/bin/python benchmarks/rig_link.py``.
"""

from __future__ import annotations

import json
import socket
import time

import numpy as np

from flight.actuators import actuator_scale_from_params
from flight.mavlink_vehicle import LinkConfig
from gimbal_rig.adapter import RigAdapter, RigLimits
from gimbal_rig.emulator import RigEmulator
from plant.params import RigParams


def main(seconds: float = 3.0, rate_hz: float = 250.0) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    limits = RigLimits(watchdog_s=0.2)
    ad = RigAdapter(f"udpin:127.0.0.1:{port}", actuator_scale_from_params(RigParams()), limits)
    emu = RigEmulator(LinkConfig(remote_port=port))
    emu.start()
    try:
        ad.connect()
        ad.arm(arm=True, confirm=lambda: True)
        n0, att0 = emu.setpoints_received, ad.attitude_t_mono
        stamps = []
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < seconds:
            k += 1
            e, w = np.nan_to_num(ad.euler_rad), np.nan_to_num(ad.rates_rad_s)
            ad.send_torque(-0.6 * e - 0.08 * w, 0.3, time.monotonic())
            if ad.attitude_t_mono != att0:
                stamps.append(ad.attitude_t_mono)
                att0 = ad.attitude_t_mono
            time.sleep(max(0.0, t0 + k / rate_hz - time.monotonic()))
        dur = time.monotonic() - t0
        rx_hz = (emu.setpoints_received - n0) / dur
        t_stall = time.monotonic()
        while emu.last_u[0] > 0.0 and time.monotonic() - t_stall < 2.0:
            time.sleep(0.0005)
        t_zero = time.monotonic() - t_stall
    finally:
        ad.close()
        emu.stop()
    att_hz = len(np.unique(stamps)) / dur
    print(
        json.dumps(
            {
                "benchmark": "rig_link",
                "requested_stream_hz": limits.stream_rate_hz,
                "attitude_updates_seen_hz": att_hz,
                "controls_received_hz": rx_hz,
                "stall_to_zero_motors_s": t_zero,
                "watchdog_s": limits.watchdog_s,
            }
        )
    )


if __name__ == "__main__":
    main()

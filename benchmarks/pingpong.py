"""Raw Zenoh ping-pong between two processes on this machine, plus codec encode/decode cost.

Run by hand (not part of the test suite)::

    .venv/bin/python benchmarks/pingpong.py            # 5000 round trips
    .venv/bin/python benchmarks/pingpong.py -n 20000 --payload 133

The ping process listens on a loopback port; a child "pong" process connects and echoes
every sample straight back from its subscriber callback. Round-trip times are measured with
``time.perf_counter_ns`` in the ping process (one sample in flight at a time; express
publishers, i.e. no batching). The payload defaults to the size of an encoded ``StateMsg``.
Prints p50/p99/max [us], the codec's median per-message encode/decode time [us], and ends
with one JSON line containing ``raw_pingpong_p50_us``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import socket
import statistics
import subprocess
import sys
import time
from importlib.metadata import version
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


from bus import (  # noqa: E402
    ControlRequestMsg,
    ControlVerb,
    EventMsg,
    HealthMsg,
    Message,
    NodeState,
    ObserverMsg,
    RateCommandMsg,
    ReferenceMsg,
    StateMsg,
    TorqueCommandMsg,
    TruthState,
    decode,
    encode,
    encoded_size,
)
from bus.config import peer_config  # noqa: E402
from nodes.transport import open_session  # noqa: E402

PING_KEY = "bench/pingpong/ping"
PONG_KEY = "bench/pingpong/pong"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _raw_peer(listen: list[str], connect: list[str]) -> dict[str, Any]:
    """A bare peer config for a non-loopback link (the floor, in clear text: a benchmark inside
    network namespaces of our own; the bench itself never builds this, see bus.config)."""
    return {
        "mode": "peer",
        "listen": {"endpoints": listen},
        "connect": {"endpoints": connect},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }


def pong(target: str) -> None:
    """Child process: connect to the pinger (a port on loopback, or an endpoint) and echo every
    ping until stdin closes."""
    cfg = peer_config(None, [int(target)], gossip=False) if target.isdigit() else _raw_peer([], [target])
    with open_session(cfg) as session:
        pub = session.declare_publisher(PONG_KEY, express=True)
        session.declare_subscriber(PING_KEY, lambda sample: pub.put(sample.payload))
        print("ready", flush=True)
        sys.stdin.read()  # parent closes stdin when done


def ping(
    n: int, warmup: int, payload_bytes: int, host: str | None = None, prefix: str = "", gap_us: float = 0.0
) -> list[float]:
    """Parent: run ``warmup + n`` round trips; return the last ``n`` round-trip times [us].

    ``gap_us``: sleep this long between round trips (a paced loop's idle time between ticks;
    0: back to back, the hot path's floor).

    ``host``: listen on that address instead of loopback (the pong connects to it); ``prefix``:
    a command the pong runs under (e.g. ``ip netns exec B``)."""
    port = _free_port()
    cfg = peer_config(port, gossip=False) if host is None else _raw_peer([f"tcp/{host}:{port}"], [])
    target = str(port) if host is None else f"tcp/{host}:{port}"
    with open_session(cfg) as session:
        child = subprocess.Popen(
            [*prefix.split(), sys.executable, __file__, "--pong", target],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert child.stdout is not None and child.stdin is not None
            if child.stdout.readline().strip() != "ready":
                raise RuntimeError("pong process failed to start")
            sub = session.declare_subscriber(PONG_KEY)  # FIFO channel: recv() blocks without the GIL
            pub = session.declare_publisher(PING_KEY, express=True)
            deadline = time.monotonic() + 10.0
            while not getattr(pub.matching_status, "matching", pub.matching_status):
                if time.monotonic() > deadline:
                    raise RuntimeError("pong subscriber never matched")
                time.sleep(0.01)
            payload = os.urandom(payload_bytes)
            # make sure the return path is up too
            while sub.try_recv() is None:
                pub.put(payload)
                time.sleep(0.01)
                if time.monotonic() > deadline:
                    raise RuntimeError("no pong received")
            while sub.try_recv() is not None:
                pass
            rtts: list[float] = []
            for i in range(warmup + n):
                if gap_us > 0:
                    time.sleep(gap_us / 1e6)
                t0 = time.perf_counter_ns()
                pub.put(payload)
                sub.recv()
                dt = time.perf_counter_ns() - t0
                if i >= warmup:
                    rtts.append(dt / 1e3)
            return rtts
        finally:
            if child.stdin is not None:
                child.stdin.close()
            child.wait(timeout=10)


def _samples() -> list[Message]:
    stamp: dict[str, Any] = {"seq": 1, "t_sim_us": 1000, "t_mono_ns": time.monotonic_ns()}
    v = (0.1, -0.2, 0.3)
    truth = TruthState(
        position_ned_m=v,
        velocity_ned_m_s=v,
        euler_rad=v,
        body_rates_rad_s=v,
        rotor_speed_rad_s=(500.0, 501.0, 502.0, 503.0),
        rotor_saturated=False,
        wind_ned_m_s=v,
        disturbance_position_m_s2=v,
        disturbance_attitude_rad_s2=v,
    )
    state = StateMsg(
        **stamp,
        position_ned_m=v,
        velocity_ned_m_s=(math.nan,) * 3,
        euler_rad=v,
        body_rates_rad_s=v,
        fresh_xy=True,
        fresh_z=True,
    )
    return [
        state,
        dataclasses.replace(state, truth=truth),
        TorqueCommandMsg(
            **stamp, tick=1, state_seq=1, state_t_mono_ns=1, armed=True, thrust_n=17.7, torque_nm=v
        ),
        RateCommandMsg(
            **stamp,
            tick=1,
            state_seq=1,
            state_t_mono_ns=1,
            armed=True,
            rates_sp_rad_s=v,
            thrust_normalized=0.5,
        ),
        ReferenceMsg(
            **stamp,
            tick=1,
            position_ned_m=v,
            velocity_ned_m_s=v,
            acceleration_ned_m_s2=v,
            euler_rad=v,
            euler_rate_rad_s=v,
            euler_accel_rad_s2=v,
        ),
        ObserverMsg(
            **stamp,
            tick=1,
            sliding_attitude_rad_s=v,
            sliding_position_m_s=v,
            disturbance_est_attitude_rad_s2=v,
            disturbance_est_position_m_s2=v,
            velocity_est_ned_m_s=v,
            euler_sp_rad=v,
        ),
        EventMsg(**stamp, kind="disturbance_on", message="wind gust"),
        HealthMsg(
            **stamp,
            node="plant",
            state=NodeState.RUNNING,
            latency_p50_us=50.0,
            latency_p99_us=90.0,
            latency_max_us=300.0,
            ticks=1,
            missed_deadlines=0,
            dropped=0,
            rejected=0,
        ),
        ControlRequestMsg(**stamp, verb=ControlVerb.ARM, requester="operator"),
    ]


def codec_times(loops: int = 2000, repeats: int = 7) -> dict[str, dict[str, float]]:
    """Median over ``repeats`` of the mean encode/decode time per message [us], by message."""
    out: dict[str, dict[str, float]] = {}
    for msg in _samples():
        data = encode(msg)
        enc, dec = [], []
        for _ in range(repeats):
            t0 = time.perf_counter_ns()
            for _ in range(loops):
                encode(msg)
            t1 = time.perf_counter_ns()
            for _ in range(loops):
                decode(data)
            t2 = time.perf_counter_ns()
            enc.append((t1 - t0) / loops / 1e3)
            dec.append((t2 - t1) / loops / 1e3)
        name = type(msg).__name__ + ("+truth" if isinstance(msg, StateMsg) and msg.truth else "")
        out[name] = {
            "bytes": float(len(data)),
            "encode_us": round(statistics.median(enc), 2),
            "decode_us": round(statistics.median(dec), 2),
        }
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("-n", type=int, default=5000, help="measured round trips")
    parser.add_argument("--warmup", type=int, default=500, help="discarded round trips")
    parser.add_argument("--payload", type=int, default=encoded_size(StateMsg), help="payload bytes")
    parser.add_argument("--pong", metavar="PORT|ENDPOINT", help=argparse.SUPPRESS)
    parser.add_argument("--host", help="listen on this address, not loopback (across namespaces)")
    parser.add_argument("--pong-prefix", default="", help="the pong's command prefix: 'ip netns exec B'")
    parser.add_argument(
        "--gap-us", type=float, default=0.0, help="[us] idle time between round trips (a paced loop's)"
    )
    args = parser.parse_args()
    if args.pong is not None:
        pong(args.pong)
        return 0
    rtts = sorted(ping(args.n, args.warmup, args.payload, args.host, args.pong_prefix, args.gap_us))
    p50 = statistics.median(rtts)
    p99 = rtts[min(len(rtts) - 1, math.ceil(0.99 * len(rtts)) - 1)]
    codec = codec_times()
    print(
        f"raw zenoh ping-pong, {args.n} round trips, {args.payload} B payload, {args.gap_us:g} us apart, "
        f"eclipse-zenoh {version('eclipse-zenoh')}:"
    )
    print(f"  p50 {p50:8.1f} us   p99 {p99:8.1f} us   max {rtts[-1]:8.1f} us   min {rtts[0]:8.1f} us")
    print("codec (median of 7 x 2000):")
    for name, c in codec.items():
        print(
            f"  {name:22s} {int(c['bytes']):4d} B  "
            f"encode {c['encode_us']:6.2f} us  decode {c['decode_us']:6.2f} us"
        )
    print(
        json.dumps(
            {
                "benchmark": "pingpong",
                "n": args.n,
                "payload_bytes": args.payload,
                "gap_us": args.gap_us,
                "raw_pingpong_p50_us": round(p50, 1),
                "raw_pingpong_p99_us": round(p99, 1),
                "raw_pingpong_max_us": round(rtts[-1], 1),
                "state_encode_us": codec["StateMsg"]["encode_us"],
                "state_decode_us": codec["StateMsg"]["decode_us"],
                "codec_us": codec,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

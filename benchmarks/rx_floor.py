"""The floor of receiving messages in Python with zenoh-python: CPU of a subscriber that only takes.

Run by hand (not part of the test suite)::

    .venv/bin/python benchmarks/rx_floor.py                 # 1 kHz, 2 messages a tick, 15 s
    .venv/bin/python benchmarks/rx_floor.py --rate 500 --per-tick 4

A child process publishes ``per-tick`` messages (a state-sized and an answer-sized payload, in
turn) at ``rate`` ticks per second on express publishers, as the plant and the controller do.
This process subscribes to them and does nothing but take each sample (key as ``str``, payload
as ``bytes``), once through a FIFO channel drained every 20 ms (the recorder's way) and once
through a callback. Prints the CPU of this process [% of one core] and the messages per second:
what any Python recorder pays before it decodes or writes anything.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh  # noqa: E402

from bus.config import peer_config  # noqa: E402
from nodes.transport import open_session  # noqa: E402

SIZES = (334, 520)  # [bytes] a StateMsg with truth, an answer (command + observer + reference)


def publish(port: int, rate: float, per_tick: int, seconds: float) -> None:
    with open_session(peer_config(port, gossip=False)) as s:
        pubs = [s.declare_publisher(f"rx/{i}", express=True) for i in range(per_tick)]
        payloads = [b"x" * SIZES[i % 2] for i in range(per_tick)]
        t0, k = time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds:
            for pub, data in zip(pubs, payloads, strict=True):
                pub.put(data)
            k += 1
            while time.perf_counter() < t0 + k / rate:
                time.sleep(0.0002)


def receive(port: int, kind: str, seconds: float) -> dict[str, float]:
    with open_session(peer_config(None, [port], gossip=False)) as s:
        n = [0]
        if kind == "fifo":
            sub = s.declare_subscriber("rx/**", zenoh.handlers.FifoChannel(65536))

            def drain() -> None:
                while True:
                    while (smp := sub.try_recv()) is not None:
                        str(smp.key_expr)
                        smp.payload.to_bytes()
                        n[0] += 1
                    time.sleep(0.02)

            threading.Thread(target=drain, daemon=True).start()
        else:

            def on(smp: zenoh.Sample) -> None:
                str(smp.key_expr)
                smp.payload.to_bytes()
                n[0] += 1

            sub = s.declare_subscriber("rx/**", on)
        me = psutil.Process()
        time.sleep(2.0)
        me.cpu_percent(None)
        n0 = n[0]
        time.sleep(seconds)
        return {"cpu_percent": round(me.cpu_percent(None), 1), "msgs_per_s": round((n[0] - n0) / seconds)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="[Hz] ticks per second")
    ap.add_argument("--per-tick", type=int, default=2, help="messages a tick")
    ap.add_argument("--seconds", type=float, default=15.0, help="[s] measured")
    ap.add_argument("--publish", type=int, metavar="PORT", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.publish is not None:
        publish(args.publish, args.rate, args.per_tick, args.seconds + 4.0)
        return 0
    out: dict[str, object] = {"rate_hz": args.rate, "per_tick": args.per_tick}
    for kind in ("fifo", "callback"):
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = int(sock.getsockname()[1])
        pub = subprocess.Popen(
            [sys.executable, __file__, "--publish", str(port), "--rate", str(args.rate),
             "--per-tick", str(args.per_tick), "--seconds", str(args.seconds)],
        )  # fmt: skip
        time.sleep(0.5)
        try:
            out[kind] = receive(port, kind, args.seconds)
        finally:
            pub.wait(args.seconds + 30)
        print(f"{kind}: {out[kind]}", file=sys.stderr)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

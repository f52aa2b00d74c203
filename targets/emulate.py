"""``python -m targets.emulate``: the MAVLink emulator of a hardware target, as its own process.

``bench up --target rig|flight --emulate`` starts it (log ``<out>/logs/emulator.log``); the
emulator of each target comes from ``targets/registry.py``.
"""

from __future__ import annotations

import argparse
import signal
import sys

import numpy as np

from scenarios.model import load_scenario
from scenarios.schema import SchemaError
from sides.pacing import LOOP_NICE, freeze_heap, raise_priority
from sides.sim import warm_up_plant
from targets.registry import target_entry

#: What the emulator's first line says once it streams (``bench up`` starts the plant after it).
STREAMING = ": sending to"


def emulate_cli(argv: list[str] | None = None) -> int:
    """``python -m targets.emulate --scenario S --port P [--overlay NAME] [--set k=v] [--fault k=text]``."""

    ap = argparse.ArgumentParser(prog="python -m targets.emulate")
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--overlay", dest="overlays", action="append", default=[])
    ap.add_argument("--seed", type=int)
    ap.add_argument("--port", type=int, required=True, help="the adapter's UDP port to send to")
    ap.add_argument("--fault", action="append", default=[], metavar="prearm=TEXT|offboard=TEXT")
    args = ap.parse_args(argv)
    ov = list(args.overrides) + ([f"seed={args.seed}"] if args.seed is not None else [])
    try:
        scenario = load_scenario(args.scenario, ov, overlays=args.overlays)
    except SchemaError as exc:  # one line naming the file and key, as every node says it
        print(f"python -m targets.emulate: error: {exc}", file=sys.stderr, flush=True)
        return 2
    entry = target_entry(scenario.target)
    if entry.emulator is None:
        print(f"emulator: target {scenario.target!r} has no emulator", file=sys.stderr)
        return 2
    faults = dict(f.split("=", 1) for f in args.fault)
    bad = set(faults) - entry.emulator_faults
    if bad:
        print(f"emulator: unknown fault(s) {sorted(bad)} for target {scenario.target}", file=sys.stderr)
        return 2
    # the emulator stands in for the hardware, which never waits behind the host's other work
    why_not = raise_priority(LOOP_NICE)
    # its physics loaded before it streams: on a fresh install's empty JIT cache that takes longer
    # than the adapter's heartbeat timeout; bench up starts the plant after the line below
    warm_up_plant(scenario)
    emu = entry.emulator(scenario, args.port, faults)
    print(
        f"emulator ({scenario.target}, {scenario.name}){STREAMING} 127.0.0.1:{args.port} "
        f"from udp {emu.link.local_port}; nice {why_not or LOOP_NICE}",
        flush=True,
    )

    signal.signal(signal.SIGTERM, lambda *_: emu._stop.set())
    try:
        freeze_heap()  # the hardware it stands in for never pauses for a garbage collection
        emu.run()
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
        print(
            f"emulator: stopped at t = {emu.t_s:.2f} s, armed={emu.armed}, mode={emu.mode.name}", flush=True
        )
        lat = np.asarray(getattr(emu, "command_latency_s", []), dtype=float)
        if lat.size:
            p50, p99 = np.percentile(lat, [50, 99]) * 1e3
            print(
                f"emulator: {lat.size} commands, adapter->emulator latency p50 {p50:.2f} ms p99 {p99:.2f} ms"
            )
    return 0


if __name__ == "__main__":
    sys.exit(emulate_cli(sys.argv[1:]))

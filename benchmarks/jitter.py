"""The machine's own real-time floor: how late a paced loop thread wakes with no work and no network.

Run by hand (not part of the test suite)::

    .venv/bin/python benchmarks/jitter.py                       # 500 Hz and 1 kHz, 20 s each
    .venv/bin/python benchmarks/jitter.py --duration 60 --hogs 2  # beside two busy processes

It flies the plant node's tick with nothing in it, on a thread set up as the plant's loop thread
is (``nodes.realtime.enter_realtime``: SCHED_FIFO priority 40 on CPU 0 with locked memory where
permitted, the CPU wake-up latency request held, the nodes' GIL switch interval, a frozen heap):
each tick it waits for its start with the plant's :class:`~sides.pacing.Pacer` (sleep, then spin
the last 200 us), then waits on a condition nobody notifies until ``deadline_frac`` (0.8) of the
period, which is how the plant waits for a command that does not come. A tick counts as missed,
by the plant's own rule, when that second wait returns more than one period after the tick's
start. So a miss here is the scheduler's or the hypervisor's alone: ``benchmarks/loop.py``'s
missed deadlines are the loop's own only beyond this floor.

``--hogs N`` starts N processes that spin at nice 0 (SCHED_OTHER), the host's other work: a
SCHED_FIFO thread should not notice them. Also reports the hypervisor's steal time over the
run (``/proc/stat``; 0 on bare metal). One JSON line per rate.
"""

from __future__ import annotations

import argparse
import gc
import json
import multiprocessing
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nodes.plant import PlantNodeConfig  # noqa: E402
from nodes.realtime import PLANT_PRIORITY, enter_realtime, hold_cpu_wakeup_latency  # noqa: E402
from nodes.transport import NODE_SWITCH_INTERVAL_S  # noqa: E402
from sides.pacing import Pacer  # noqa: E402

#: The plant node's default share of a period it waits for a command.
DEADLINE_FRAC = PlantNodeConfig().deadline_frac


def _cpu_times() -> tuple[int, int]:
    """(total, steal) jiffies of all CPUs, from ``/proc/stat``."""
    with open("/proc/stat") as f:
        fields = [int(x) for x in f.readline().split()[1:]]
    return sum(fields[:8]), fields[7] if len(fields) > 7 else 0


def _hog() -> None:
    while True:
        pass


def empty_ticks(rate_hz: int, duration_s: float, rt: bool) -> dict[str, Any]:
    """Fly ``duration_s`` of empty plant ticks at ``rate_hz`` on a new thread; lateness in [us]."""
    dt = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz))
    start_late = np.empty(n)
    wake_late = np.empty(n)
    out: dict[str, Any] = {}

    def body() -> None:
        out["scheduling"] = enter_realtime(PLANT_PRIORITY, cpu=0, enabled=rt).as_dict()
        cond = threading.Condition()
        pacer = Pacer()
        pacer.wait(0.0)
        with cond:
            for k in range(n):
                t = (k + 1) * dt
                start_late[k] = pacer.wait(t)
                apply_at = pacer.target(t) + DEADLINE_FRAC * dt
                while (rest := apply_at - time.perf_counter()) > 0:
                    cond.wait(rest)
                wake_late[k] = time.perf_counter() - pacer.target(t)

    total0, steal0 = _cpu_times()
    th = threading.Thread(target=body, name="empty-ticks")
    th.start()
    th.join()
    total1, steal1 = _cpu_times()
    missed = int(np.count_nonzero(wake_late > dt))
    past_frac = (wake_late - DEADLINE_FRAC * dt) * 1e6
    return {
        "rate_hz": rate_hz,
        "ticks": n,
        "missed_deadlines": missed,
        "missed_fraction": missed / n,
        "start_late_p50_us": round(float(np.percentile(start_late, 50)) * 1e6, 1),
        "start_late_p99_us": round(float(np.percentile(start_late, 99)) * 1e6, 1),
        "start_late_max_us": round(float(start_late.max()) * 1e6, 1),
        "deadline_wake_late_p50_us": round(float(np.percentile(past_frac, 50)), 1),
        "deadline_wake_late_p99_us": round(float(np.percentile(past_frac, 99)), 1),
        "deadline_wake_late_max_us": round(float(past_frac.max()), 1),
        "steal_percent": round(100.0 * (steal1 - steal0) / max(1, total1 - total0), 2),
        "scheduling": out.get("scheduling"),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="500,1000", help="comma-separated tick rates [Hz]")
    ap.add_argument("--duration", type=float, default=20.0, help="[s] per rate")
    ap.add_argument("--hogs", type=int, default=0, help="busy processes at nice 0 beside the probe")
    ap.add_argument("--no-rt", action="store_true", help="stay SCHED_OTHER (what a non-root user gets)")
    args = ap.parse_args()
    sys.setswitchinterval(NODE_SWITCH_INTERVAL_S)
    held = hold_cpu_wakeup_latency()
    gc.collect()
    gc.freeze()
    hogs = [multiprocessing.Process(target=_hog, daemon=True) for _ in range(args.hogs)]
    for h in hogs:
        h.start()
    try:
        for rate in (int(r) for r in args.rates.split(",")):
            r = empty_ticks(rate, args.duration, rt=not args.no_rt)
            r.update(hogs=args.hogs, cpu_wakeup_latency_request=held or "held")
            print(
                f"{rate} Hz, {args.hogs} hog(s): missed {r['missed_deadlines']} / {r['ticks']}; "
                f"tick start late p50 {r['start_late_p50_us']} p99 {r['start_late_p99_us']} "
                f"max {r['start_late_max_us']} us; deadline wake late p50 {r['deadline_wake_late_p50_us']} "
                f"p99 {r['deadline_wake_late_p99_us']} max {r['deadline_wake_late_max_us']} us; "
                f"steal {r['steal_percent']} %",
                file=sys.stderr,
            )
            print(json.dumps(r), flush=True)
    finally:
        for h in hogs:
            h.terminate()
    return 0


if __name__ == "__main__":
    sys.exit(main())

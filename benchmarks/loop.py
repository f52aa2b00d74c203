"""Real-time closed loop over Zenoh: latency (state sent -> command applied), deadlines, drops, CPU.

Run by hand (not part of the test suite)::

    .venv/bin/python benchmarks/loop.py                  # 500 Hz and 1 kHz, 20 s each
    .venv/bin/python benchmarks/loop.py --duration 60    # the issue's 60 s
    .venv/bin/python benchmarks/loop.py --rates 1000 --view   # with the live web viewer

For each control rate it first measures the raw Zenoh ping-pong between two processes
(``benchmarks/pingpong.py``, the floor), then runs ``bench up hover_smoke --realtime --json``
with ``rates.controller_hz`` set (physics at max(1 kHz, rate)), sampling the CPU of the plant,
controller and recorder processes with psutil. Latency is measured by the plant from the
``t_mono_ns`` stamp of each state to the moment the command for that tick is applied.
Prints one JSON line per rate: ``rate_hz``, ``latency_p50_us``, ``latency_p99_us``,
``latency_max_us``, ``missed_deadlines``, ``dropped``, ``raw_pingpong_p50_us`` (+ details).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psutil

ROOT = Path(__file__).resolve().parents[1]


def pingpong_p50(n: int) -> float | None:
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "pingpong.py"), "-n", str(n)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    for line in reversed(r.stdout.strip().splitlines()):
        try:
            return float(json.loads(line)["raw_pingpong_p50_us"])
        except (ValueError, KeyError):
            continue
    return None


def _kind(p: psutil.Process) -> str | None:
    try:
        cmd = " ".join(p.cmdline())
    except psutil.Error:
        return None
    for mod, kind in (
        ("nodes.plant", "plant"),
        ("nodes.controller", "controller"),
        ("nodes.recorder", "recorder"),
    ):
        if mod in cmd:
            return kind
    return None


def run_rate(rate: int, duration: float, view: bool, out: Path) -> dict[str, Any]:
    argv = [
        sys.executable,
        "-m",
        "bench.up",
        "up",
        "hover_smoke",
        "--realtime",
        "--json",
        "--out",
        str(out),
        "--set",
        f"duration_s={duration}",
        "--set",
        f"rates.controller_hz={rate}",
        "--set",
        f"rates.physics_hz={max(1000, rate)}",
        "--watchdog-s",
        "0.5",
    ]
    if view:
        argv += ["--view", "web"]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    parent = psutil.Process(proc.pid)
    cpu: dict[str, list[float]] = {"plant": [], "controller": [], "recorder": []}
    seen: dict[int, psutil.Process] = {}
    while proc.poll() is None:
        try:
            for c in parent.children(recursive=True):
                if c.pid not in seen and _kind(c):
                    seen[c.pid] = c
                    c.cpu_percent(None)
        except psutil.Error:
            pass
        time.sleep(1.0)
        for c in list(seen.values()):
            kind = _kind(c)
            try:
                if kind is not None and c.is_running():
                    cpu[kind].append(c.cpu_percent(None))
            except psutil.Error:
                pass
    stdout, stderr = proc.communicate()
    obj = None
    for line in reversed(stdout.strip().splitlines()):
        try:
            obj = json.loads(line)
            break
        except ValueError:
            continue
    if obj is None:
        raise RuntimeError(f"bench up produced no JSON (rc {proc.returncode}): {stderr[-2000:]}")
    loop = obj["loop"]
    # steady-state CPU: median of the 1 s samples while the run was going
    cpu_med = {k: round(statistics.median(v), 1) if v else None for k, v in cpu.items()}
    return {"exit_reason": obj["exit_reason"], "loop": loop, "cpu_percent_median": cpu_med}


def lockstep_session() -> dict[str, Any]:
    """The default session (``bench up seed_4_2_trajectory``, lockstep) with and without the
    recorder: the run's wall time and loop latency (the aim: 80 s at 500 Hz in under 10 s)."""
    out: dict[str, Any] = {"lockstep_session": "seed_4_2_trajectory"}
    for label, extra in (("with_recorder", []), ("no_recorder", ["--no-recorder"])):
        with tempfile.TemporaryDirectory(prefix="bench-lockstep-") as tmp:
            argv = [
                sys.executable,
                "-m",
                "bench.cli",
                "up",
                "seed_4_2_trajectory",
                "--json",
                "--out",
                tmp,
                *extra,
            ]
            r = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=900)
        obj = json.loads(r.stdout.strip().splitlines()[-1])
        out[label] = {
            "wall_s": obj["wall_s"],
            "latency_p50_us": obj["loop"]["latency_p50_us"],
            "latency_p99_us": obj["loop"]["latency_p99_us"],
            "exit_reason": obj["exit_reason"],
        }
        print(f"lockstep session {label}: run wall {obj['wall_s']:.1f} s, {out[label]}", file=sys.stderr)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="500,1000", help="comma-separated control rates [Hz]")
    ap.add_argument("--duration", type=float, default=20.0, help="[s] run length per rate")
    ap.add_argument("--pingpong-n", type=int, default=3000)
    ap.add_argument("--view", action="store_true", help="also stream to the live web viewer")
    ap.add_argument(
        "--lockstep", action="store_true", help="also time the default lockstep session (80 s at 500 Hz)"
    )
    args = ap.parse_args()
    lines = []
    if args.lockstep:
        lines.append(lockstep_session())
    for rate in (int(r) for r in args.rates.split(",")):
        raw = pingpong_p50(args.pingpong_n)
        with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
            r = run_rate(rate, args.duration, args.view, Path(tmp))
        loop = r["loop"]
        line = {
            "rate_hz": rate,
            "latency_p50_us": loop["latency_p50_us"],
            "latency_p99_us": loop["latency_p99_us"],
            "latency_max_us": loop["latency_max_us"],
            "missed_deadlines": loop["missed_deadlines"],
            "dropped": loop["dropped"],
            "raw_pingpong_p50_us": raw,
            "late_commands": loop["late_commands"],
            "rejected": loop["rejected"],
            "recorder_gaps": loop["recorder_gaps"],
            "ticks": loop["latency_samples"],
            "duration_s": args.duration,
            "view": args.view,
            "exit_reason": r["exit_reason"],
            "cpu_percent_median": r["cpu_percent_median"],
        }
        print(
            f"{rate} Hz: latency p50 {line['latency_p50_us']:.0f} p99 {line['latency_p99_us']:.0f} "
            f"max {line['latency_max_us']:.0f} us (raw ping-pong p50 {raw} us); "
            f"missed {line['missed_deadlines']}, "
            f"late {line['late_commands']}, dropped {line['dropped']}, "
            f"recorder gaps {line['recorder_gaps']}; "
            f"CPU % {line['cpu_percent_median']}",
            file=sys.stderr,
        )
        lines.append(line)
    for line in lines:
        print(json.dumps(line))
    return 0


if __name__ == "__main__":
    sys.exit(main())

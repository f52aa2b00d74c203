"""Real-time closed loop over Zenoh: latency (state sent -> command applied), deadlines, drops, CPU.

Run by hand (not part of the test suite)::

    .venv/bin/python benchmarks/loop.py                  # 500 Hz and 1 kHz, 20 s each
    .venv/bin/python benchmarks/loop.py --duration 60    # the issue's 60 s
    .venv/bin/python benchmarks/loop.py --rates 1000 --view   # with the live web viewer
    .venv/bin/python benchmarks/loop.py --no-recorder    # what the recorder costs the loop
    .venv/bin/python benchmarks/loop.py --hogs 3         # beside three busy processes of other sessions

For each control rate it first measures the raw Zenoh ping-pong between two processes
(``benchmarks/pingpong.py``, the floor), back to back and one control period apart (a paced
loop's floor: on a VM a message that lands on an idle CPU costs a wake-up), then runs
``bench up hover_smoke --realtime --json`` with ``rates.controller_hz`` set (physics at
max(1 kHz, rate)), sampling the CPU of the plant, controller and recorder processes with
psutil. Latency is measured by the plant from the ``t_mono_ns`` stamp of each state to the
moment the command for that tick is applied.
Prints one JSON line per rate: ``rate_hz``, ``latency_p50_us``, ``latency_p99_us``,
``latency_max_us``, ``missed_deadlines``, ``dropped``, ``raw_pingpong_p50_us``,
``paced_pingpong_p50_us`` (+ details). This process holds the CPU wake-up latency request the
real-time nodes make (``nodes.realtime.hold_cpu_wakeup_latency``), so the ping-pong floors are
measured as the loop runs. ``--hogs N`` runs N busy processes for the whole benchmark, each leading
a session of its own: the host's other work as the kernel sees it where it shares the CPUs between
sessions first (autogroup; ``sides.pacing.AUTOGROUP``), a test worker, a campaign, a browser.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the namespace helper the tests use too
sys.path.insert(0, str(ROOT))
from netns import Pair, veth_pair  # noqa: E402

from nodes.realtime import hold_cpu_wakeup_latency  # noqa: E402


def pingpong_p50(n: int, pair: Pair | None = None, gap_us: float = 0.0) -> float | None:
    """The raw Zenoh ping-pong floor: on loopback, or from namespace a to b over the veth;
    ``gap_us`` apart (a paced loop's idle time between ticks) or back to back."""
    where: list[str] = []
    if pair is not None:
        where = [*pair.exec_in(pair.a)]
    extra = [] if pair is None else ["--host", pair.ip_a, "--pong-prefix", " ".join(pair.exec_in(pair.b))]
    pingpong = [sys.executable, str(ROOT / "benchmarks" / "pingpong.py"), "-n", str(n), f"--gap-us={gap_us}"]
    r = subprocess.run(
        [*where, *pingpong, *extra],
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
    for kind in ("plant", "controller", "recorder"):
        if f"nodes.{kind}" in cmd or f"bench.cli node {kind}" in cmd:
            return kind
    return None


def run_rate(
    rate: int,
    duration: float,
    view: bool,
    out: Path,
    where: list[str] | None = None,
    extra: list[str] | None = None,
) -> dict[str, Any]:
    """``bench up hover_smoke --realtime`` at ``rate``, under the command prefix ``where`` with
    ``extra`` flags; CPU of every plant, controller and recorder process this benchmark started."""
    argv = [
        *(where or []),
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
    argv += extra or []
    argv += _EXTRA
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    parent = psutil.Process()  # this one: the remote controller of --netns is ours, not bench up's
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


@contextlib.contextmanager
def across_namespaces(rate: int, tmp: Path) -> Iterator[tuple[Pair, list[str], list[str]]]:
    """Router, plant and recorder in namespace a, the controller in b, over mutual TLS (the
    test's topology): yields the pair, the prefix and the extra flags of ``bench up``."""
    bench = [sys.executable, "-m", "bench.cli"]
    with veth_pair() as pair:
        secure = tmp / "secure"
        subprocess.run([*bench, "secure", "init", str(secure), "--san", f"IP:{pair.ip_a}"], check=True,
                       capture_output=True, cwd=ROOT)  # fmt: skip
        ep = f"tls/{pair.ip_a}:7447"
        router = subprocess.Popen(
            [*pair.exec_in(pair.a), *bench, "router", "--listen", ep, "--secure", str(secure)],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        ctl = subprocess.Popen(
            [*pair.exec_in(pair.b), *bench, "node", "controller", "--connect", ep, "--secure", str(secure),
             "--mode", "realtime", "--scenario", "hover_smoke", "--set", f"rates.controller_hz={rate}",
             "--set", f"rates.physics_hz={max(1000, rate)}", "--set", f"duration_s={_DURATION[0]}"],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            time.sleep(1.0)
            flags = ["--connect", ep, "--secure", str(secure), "--remote", "controller"]
            yield pair, pair.exec_in(pair.a), flags
        finally:
            for p in (ctl, router):
                p.terminate()
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()


@contextlib.contextmanager
def busy_sessions(n: int) -> Iterator[None]:
    """``n`` processes that spin, each leading a session (hence a CPU group) of its own."""
    hogs = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True) for _ in range(n)
    ]
    try:
        yield
    finally:
        for h in hogs:
            h.kill()
            h.wait()


_DURATION = [20.0]  # the run length the remote controller must load (same scenario digest)
_EXTRA: list[str] = []  # bench up flags every run gets (--no-recorder)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="500,1000", help="comma-separated control rates [Hz]")
    ap.add_argument("--duration", type=float, default=20.0, help="[s] run length per rate")
    ap.add_argument("--pingpong-n", type=int, default=3000)
    ap.add_argument("--view", action="store_true", help="also stream to the live web viewer")
    ap.add_argument(
        "--no-recorder", action="store_true", help="without the recorder (what it costs the loop)"
    )
    ap.add_argument(
        "--lockstep", action="store_true", help="also time the default lockstep session (80 s at 500 Hz)"
    )
    ap.add_argument(
        "--netns", action="store_true",
        help="root: plant + recorder in one network namespace, the controller in another (mutual TLS, veth)",
    )  # fmt: skip
    ap.add_argument(
        "--hogs", type=int, default=0, help="busy processes beside it, each in a session of its own"
    )
    args = ap.parse_args()
    with busy_sessions(args.hogs):
        return _bench(args)


def _bench(args: argparse.Namespace) -> int:
    why_not = hold_cpu_wakeup_latency()  # as the loop's nodes do: the floors under the same idle
    if why_not:
        print(f"loop benchmark: {why_not}", file=sys.stderr)
    _DURATION[0] = args.duration
    if args.no_recorder:
        _EXTRA.append("--no-recorder")
    lines = []
    if args.lockstep:
        lines.append(lockstep_session())
    for rate in (int(r) for r in args.rates.split(",")):
        with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
            if args.netns:
                with across_namespaces(rate, Path(tmp)) as (pair, where, extra):
                    raw = pingpong_p50(args.pingpong_n, pair)
                    paced = pingpong_p50(args.pingpong_n // 3, pair, 1e6 / rate)
                    r = run_rate(rate, args.duration, args.view, Path(tmp) / "run", where, extra)
            else:
                raw = pingpong_p50(args.pingpong_n)
                paced = pingpong_p50(args.pingpong_n // 3, None, 1e6 / rate)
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
            "paced_pingpong_p50_us": paced,
            "late_commands": loop["late_commands"],
            "rejected": loop["rejected"],
            "recorder_gaps": loop["recorder_gaps"],
            "ticks": loop["latency_samples"],
            "duration_s": args.duration,
            "view": args.view,
            "exit_reason": r["exit_reason"],
            "netns": args.netns,
            "cpu_percent_median": r["cpu_percent_median"],
            "hogs": args.hogs,
        }
        print(
            f"{rate} Hz: latency p50 {line['latency_p50_us']:.0f} p99 {line['latency_p99_us']:.0f} "
            f"max {line['latency_max_us']:.0f} us (raw ping-pong p50 {raw} us, {paced} us one tick apart); "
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

"""`bench link`: the fault model (pure, property-tested) and the bridge in a real run (#13).

Across the bridge, lockstep must still give the in-process metrics bit for bit (delay, loss,
duplication and reordering only cost time: the plant re-sends, the windows refuse), and in
real time a link too slow for the loop must never get a command flown: it ends in the watchdog.
"""

from __future__ import annotations

import json
import random
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from inprocess import assert_metrics_equal_in_process

from bench.cli import main
from nodes.link_faults import FaultPlan, LinkFaults

ROOT = Path(__file__).resolve().parents[1]
BENCH = [sys.executable, "-m", "bench.cli"]
SCENARIO = ["hover_smoke", "--set", "duration_s=2"]
# the lossy lockstep run's flight: 500 ticks still cross the link about 15 times per fault and way
# (3 %), and each tick is four Python hops that queue for the CPUs under the parallel suite
LOSSY_SCENARIO = ["hover_smoke", "--set", "duration_s=1"]

faults_st = st.builds(
    LinkFaults,
    delay_ms=st.floats(0, 50),
    jitter_ms=st.floats(0, 20),
    loss=st.floats(0, 0.9),
    duplicate=st.floats(0, 1),
    reorder=st.floats(0, 1),
    reorder_ms=st.floats(0.1, 50),
    seed=st.integers(0, 2**31),
)


@settings(max_examples=200, deadline=None)
@given(faults=faults_st, gaps=st.lists(st.floats(0, 0.01), min_size=1, max_size=200))
def test_every_crossing_is_lost_passed_once_or_twice_within_its_delay_and_only_reordered_ones_overtake(
    faults: LinkFaults, gaps: list[float]
) -> None:
    plan = FaultPlan(faults, random.Random(faults.seed))
    now, last_in_order = 0.0, float("-inf")
    hi = (faults.delay_ms + faults.jitter_ms + faults.reorder_ms) / 1e3
    for gap in gaps:
        now += gap
        before = plan.reordered
        due = plan.due(now)
        assert len(due) in (0, 1, 2) and len(set(due)) <= 1
        for t in due:
            assert now + faults.delay_ms / 1e3 - 1e-12 <= t
        if due and plan.reordered == before:  # in order: never before what came earlier
            assert due[0] >= last_in_order
            assert due[0] <= max(now + hi, last_in_order) + 1e-12
            last_in_order = due[0]
    c = plan.counts()
    assert c["passed"] + c["lost"] == len(gaps) and c["duplicated"] <= c["passed"]


def test_the_same_seed_gives_the_same_fates_and_the_rates_are_the_asked_ones() -> None:
    f = LinkFaults(loss=0.1, duplicate=0.05, reorder=0.02, delay_ms=1.0, jitter_ms=1.0, seed=3)
    a, b = FaultPlan(f, random.Random(3)), FaultPlan(f, random.Random(3))
    fates = [a.due(i * 0.002) for i in range(20_000)]
    assert fates == [b.due(i * 0.002) for i in range(20_000)]
    c = a.counts()
    assert abs(c["lost"] / 20_000 - 0.1) < 0.01 and abs(c["duplicated"] / c["passed"] - 0.05) < 0.01
    assert abs(c["reordered"] / c["passed"] - 0.02) < 0.005
    quiet = FaultPlan(LinkFaults(delay_ms=2.0), random.Random(0))
    assert [quiet.due(t) for t in (0.0, 0.5)] == [[0.002], [0.502]]  # no faults: just the delay


@pytest.mark.parametrize(
    ("flags", "says"),
    [
        (["--loss", "1"], "LinkFaults.loss=1.0 outside"),
        (["--delay-ms", "-3"], "LinkFaults.delay_ms=-3.0 outside"),
        (["--jitter-ms", "nan"], "not a finite number"),
        (["--listen", "tcp/10.0.0.7:7448"], "loopback only"),
    ],
)
def test_bad_link_flags_exit_2_naming_the_flag(
    flags: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["link", "--connect", "tcp/127.0.0.1:7447", "--listen", "tcp/127.0.0.1:7448", *flags]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err


@contextmanager
def _bridged(
    free_port: Callable[[], int],
    tmp: Path,
    *link_flags: str,
    mode: str = "lockstep",
    scenario: Sequence[str] = SCENARIO,
) -> Iterator[str]:
    """Router at A, `bench link` A <-> B with ``link_flags``, the controller at B; yields A."""
    a, b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    logs = {n: (tmp / f"{n}.log").open("wb") for n in ("router", "link", "controller")}
    procs = [subprocess.Popen([*BENCH, "router", "--listen", a], cwd=ROOT, stdout=logs["router"],
                              stderr=subprocess.STDOUT)]  # fmt: skip
    try:
        procs.append(subprocess.Popen([*BENCH, "link", "--connect", a, "--listen", b, *link_flags], cwd=ROOT,
                                      stdout=logs["link"], stderr=subprocess.STDOUT))  # fmt: skip
        procs.append(subprocess.Popen(
            [*BENCH, "node", "controller", "--connect", b, "--mode", mode, "--scenario", *scenario],
            cwd=ROOT, stdout=logs["controller"], stderr=subprocess.STDOUT,
        ))  # fmt: skip
        yield a
    finally:
        for p in reversed(procs):  # the link prints its counts on SIGTERM
            p.terminate()
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()


def _up(  # type: ignore[type-arg]
    a: str, tmp: Path, *extra: str, scenario: Sequence[str] = SCENARIO
) -> tuple[int, dict, str]:
    r = subprocess.run(
        [*BENCH, "up", *scenario, "--connect", a, "--remote", "controller", "--no-recorder", "--json",
         "--out", str(tmp / "run"), *extra],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    return r.returncode, json.loads(r.stdout.strip().splitlines()[-1]) if r.stdout.strip() else {}, r.stderr


def _link_counts(tmp: Path) -> dict[str, dict[str, int]]:
    for line in reversed((tmp / "link.log").read_text().splitlines()):
        if line.startswith('{"link"'):
            return dict(json.loads(line)["link"])
    raise AssertionError("bench link printed no counts: " + (tmp / "link.log").read_text()[-2000:])


@pytest.mark.sockets
@pytest.mark.slow
def test_lockstep_through_a_delaying_lossy_duplicating_reordering_link_equals_the_in_process_run(
    free_port: Callable[[], int], tmp_path: Path
) -> None:
    flags = ["--delay-ms", "2", "--jitter-ms", "1", "--loss", "0.03", "--duplicate", "0.03",
             "--reorder", "0.03", "--seed", "7"]  # fmt: skip
    with _bridged(free_port, tmp_path, *flags, scenario=LOSSY_SCENARIO) as a:
        time.sleep(1.0)
        rc, obj, err = _up(a, tmp_path, scenario=LOSSY_SCENARIO)
    assert rc == 0, (obj, err)
    assert_metrics_equal_in_process(obj, LOSSY_SCENARIO[0], [LOSSY_SCENARIO[2]])
    loop = obj["loop"]
    assert loop["latency_p50_us"] > 4000.0  # two crossings of >= 2 ms each
    assert loop["resent_states"] > 0  # lost states or answers were re-sent
    counts = _link_counts(tmp_path)
    for way in ("near_to_far", "far_to_near"):
        assert counts[way]["lost"] > 0 and counts[way]["duplicated"] > 0 and counts[way]["reordered"] > 0


@pytest.mark.sockets
@pytest.mark.slow
@pytest.mark.realtime
def test_in_real_time_a_link_slower_than_the_loop_never_gets_a_command_flown(
    free_port: Callable[[], int], tmp_path: Path
) -> None:
    with _bridged(free_port, tmp_path, "--delay-ms", "15", mode="realtime") as a:
        time.sleep(1.0)
        rc, obj, err = _up(a, tmp_path, "--realtime")
    assert rc == 1 and obj["exit_reason"] == "watchdog", (obj, err)
    loop = obj["loop"]
    # every answer is >= 30 ms old at a 2 ms period: held as stale, none flown, the watchdog trips
    assert loop["stale_commands"] > 0 and loop["latency_samples"] == 0

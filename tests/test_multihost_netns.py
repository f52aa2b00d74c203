"""Plant and controller on two network namespaces joined by a veth pair, over mutual TLS (#13).

Namespace A holds the router (`bench router --secure`), the plant and the recorder (`bench up
--connect ... --remote controller`); namespace B holds the controller (`bench node controller
--connect`). Lockstep metrics must equal the in-process run; with random loss (an ``htb`` class fed
by a cBPF random classifier into a ``pfifo limit 0``: this kernel has no ``netem``) or a bandwidth
cap on the veth, the run completes with the degradation in its loop object or ends with a named
exit reason: never a hang. Needs root (skipped otherwise, with the reason).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from inprocess import assert_metrics_equal_in_process
from netns import NetnsUnavailable, Pair, veth_pair

ROOT = Path(__file__).resolve().parents[1]
BENCH = [sys.executable, "-m", "bench.cli"]
pytestmark = [
    pytest.mark.sockets,
    pytest.mark.slow,
    pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None, reason="needs root and iproute2"),
]
SCENARIO = ["hover_smoke", "--set", "duration_s=2"]


@pytest.fixture
def pair() -> Iterator[Pair]:
    try:
        with veth_pair() as p:
            yield p
    except NetnsUnavailable as exc:
        pytest.skip(f"cannot make network namespaces here: {exc}")


def _fly(pair: Pair, tmp: Path, *extra: str, remote: str = "controller") -> tuple[int, dict, str]:  # type: ignore[type-arg]
    """Router (and the other nodes, through `bench up`) in namespace A, ``remote`` in B."""
    secure = tmp / "secure"
    subprocess.run([*BENCH, "secure", "init", str(secure), "--san", f"IP:{pair.ip_a}"], check=True,
                   capture_output=True, cwd=ROOT)  # fmt: skip
    ep = f"tls/{pair.ip_a}:7447"
    ns = ["ip", "netns", "exec"]
    log = (tmp / "router.log").open("wb")
    router = subprocess.Popen([*ns, pair.a, *BENCH, "router", "--listen", ep, "--secure", str(secure)],
                              cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)  # fmt: skip
    ctl_log = (tmp / f"{remote}.log").open("wb")
    controller = subprocess.Popen(
        [*ns, pair.b, *BENCH, "node", remote, "--connect", ep, "--secure", str(secure),
         "--scenario", *SCENARIO[:1], *SCENARIO[1:]],
        cwd=ROOT, stdout=ctl_log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        time.sleep(1.0)
        r = subprocess.run(
            [*ns, pair.a, *BENCH, "up", *SCENARIO, "--connect", ep, "--secure", str(secure),
             "--remote", remote, "--out", str(tmp / "run"), "--json", *extra],
            cwd=ROOT, capture_output=True, text=True, timeout=240,
        )  # fmt: skip
    finally:
        for proc in (controller, router):
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
    obj = json.loads(r.stdout.strip().splitlines()[-1]) if r.stdout.strip() else {}
    return r.returncode, obj, r.stderr + (tmp / f"{remote}.log").read_text(errors="replace")[-2000:]


@pytest.mark.parametrize("remote", ["controller", "plant"])
def test_lockstep_across_two_namespaces_over_mutual_tls_equals_the_in_process_run(
    pair: Pair, tmp_path: Path, remote: str
) -> None:
    rc, obj, err = _fly(pair, tmp_path, remote=remote)
    assert rc == 0, (obj, err)
    # a remote plant's outcome came over the bus and is kept where a local one writes it
    assert json.loads((tmp_path / "run" / "plant_outcome.json").read_text())["exit_reasons"] == ["completed"]
    assert_metrics_equal_in_process(obj, SCENARIO[0], [SCENARIO[2]])


@pytest.mark.parametrize(
    ("loss", "rate"), [(0.01, "10gbit"), (0.05, "10gbit"), (0.2, "10gbit"), (0.0, "2mbit")]
)
def test_a_lossy_or_narrow_link_degrades_visibly_or_ends_with_a_reason_never_hangs(
    pair: Pair, tmp_path: Path, loss: float, rate: str
) -> None:
    pair.shape(loss=loss, rate=rate)
    rc, obj, err = _fly(pair, tmp_path)  # the subprocess timeout is the "never a hang" bound
    assert obj, err
    if obj["exit_reason"] == "completed":
        assert rc in (0, 1)
        loop = obj["loop"]  # the degradation is in the loop object
        if loss > 0.0:  # lost segments: TCP retransmits, the plant re-sends states, a latency tail
            assert loop["resent_states"] > 0 and loop["latency_max_us"] > 2 * loop["latency_p50_us"]
        else:  # 2 Mbit/s: a 334-byte state and its answer take >= 1.5 ms on the wire alone
            assert loop["latency_p50_us"] > 1500.0
    else:
        assert rc == 1 and obj["exit_reason"] in ("watchdog", "link_lost"), obj["exit_reason"]

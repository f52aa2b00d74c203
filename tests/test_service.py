"""`bench serve` and its clients on loopback, over mutual TLS with the bench ACL and rights.toml:
concurrent simulation jobs of two identities equal `bench run`, a hardware job waits for the
operator, cancel, a killed service restarted, refusals (docs/service.md)."""

from __future__ import annotations

import concurrent.futures
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bench.service.client import Refused, ServiceClient, Unreachable
from tests.cli import bench_rc
from tests.inprocess import assert_metrics_equal_in_process
from tests.ports import free_port

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}
pytestmark = pytest.mark.sockets
# The rig jobs here test the service (operator steps, arming, cancel, restart), not the loop's
# deadlines (benchmarks/loop.py measures those, #13): at 100 Hz a command has 10 ms to answer its
# state instead of 2 ms, so the suite's other worker cannot starve a 14 s job into the rig's
# watchdog, as it did at 500 Hz in a fresh-clone CI run (401 of 5003 answers stale)
RIG_RATE = ("--set", "rates.controller_hz=100")
RIG_JOB = ("seed_5_1_3_1_rig_load", "--target", "rig", *RIG_RATE)


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("svc") / "certs"
    assert bench_rc(["secure", "init", str(d), "--user", "alice", "--user", "bob"]) == 0
    rights = (d / "rights.toml").read_text()
    assert 'submit = ["alice", "bob", "operator"]' in rights and 'arm = ["operator"]' in rights
    # the lab of these tests: alice may also queue rig jobs; bob only simulation
    (d / "rights.toml").write_text(
        rights.replace('submit_hardware = ["operator"]', 'submit_hardware = ["alice", "operator"]')
    )
    return d


def _yield_the_cpus() -> None:
    """In a service's child, after its ``setsid``: its session's CPU share at the lowest weight
    (``/proc/self/autogroup``, nice 19). Where the kernel groups tasks by session (autogroup), CPU is
    shared between sessions before nice ranks threads, so a busy service beside a real-time test on
    the other xdist worker took half the machine from it (a fresh-clone run's rig test answered 193
    stale commands and met the rig's 0.2 s watchdog); at nice 19 it takes what the others leave.
    Nothing to do where there are no session groups."""
    try:
        Path("/proc/self/autogroup").write_text("19")
    except OSError:
        pass


class Serve:
    """One `bench serve` subprocess on a fresh loopback TLS port; ``background``: a load test's, in
    a session that yields the CPUs to the rest of the machine (:func:`_yield_the_cpus`)."""

    def __init__(
        self, secure: Path, store: Path, *extra: str, port: int | None = None, background: bool = False
    ) -> None:
        self.port = port or free_port()
        self.endpoint = f"tls/127.0.0.1:{self.port}"
        self.store, self.secure = store, secure
        self._clients: dict[str, ServiceClient] = {}
        store.mkdir(parents=True, exist_ok=True)
        self.log = store.parent / f"serve-{self.port}-{time.monotonic_ns()}.log"
        argv = [sys.executable, "-m", "bench.cli", "serve", "--listen", self.endpoint]
        argv += ["--secure", str(secure), "--store", str(store), *extra]
        with self.log.open("wb") as fh:
            self.proc = subprocess.Popen(argv, cwd=ROOT, env=ENV, stdout=fh, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, start_new_session=True,
                                         preexec_fn=_yield_the_cpus if background else None)  # fmt: skip
        t_end = time.monotonic() + 60
        while "[serve] listening" not in self.text():
            assert self.proc.poll() is None, self.text()
            assert time.monotonic() < t_end, self.text()
            time.sleep(0.1)

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def client(self, identity: str, *args: str) -> list[str]:
        return [*args, "--to", self.endpoint, "--secure", str(self.secure), "--as", identity]

    def bench(self, identity: str, *args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
        argv = [sys.executable, "-m", "bench.cli", *self.client(identity, *args)]
        return subprocess.run(argv, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=timeout)

    def as_(self, identity: str) -> ServiceClient:
        """An in-process client (no interpreter start per request: polls stay cheap)."""
        if identity not in self._clients:
            self._clients[identity] = ServiceClient(self.endpoint, identity, str(self.secure))
        return self._clients[identity]

    def status(self, job: int) -> dict:
        return self.as_("operator").ask("status", {"job": job})

    def wait_state(self, job: int, states: set[str], timeout_s: float = 180) -> dict:
        """Poll ``job`` until its state is one of ``states`` (or ``timeout_s`` passes). A poll that
        finds the service unreachable while its process lives is asked again until ``timeout_s``:
        a CI run's twenty-job test once found no route to its ``background`` service at job 15 while
        a real-time test ran beside it. A service SIGSTOPped for 14 s gives the same: its link's
        lease lapses, and the client is back a second after it runs again. A service that exited
        fails with its log."""
        t_end = time.monotonic() + timeout_s
        while True:
            try:
                st = self.status(job)
            except Unreachable:
                assert self.proc.poll() is None, f"the service exited {self.proc.returncode}:\n{self.text()}"
                assert time.monotonic() < t_end, f"unreachable for {timeout_s} s:\n{self.text()[-4000:]}"
                time.sleep(1.0)
                continue
            if st["state"] in states or time.monotonic() > t_end:
                return st
            time.sleep(0.5)

    def story(self, job: int) -> str:
        """What a failed job's run said: its events, its loop's figures and scheduling, its log's
        tail (a real-time job that met the watchdog on a loaded CI machine tells why)."""
        d = self.store / "jobs" / str(job)
        try:
            r = json.loads((d / "result.json").read_text() or "{}")
        except (OSError, ValueError) as exc:
            r = {"unreadable": str(exc)}
        log = (d / "log.txt").read_text(errors="replace")[-3000:] if (d / "log.txt").exists() else ""
        events = [f"{e.get('t_s')} {e.get('kind')}: {e.get('message')}" for e in r.get("events", [])]
        return json.dumps({"events": events, "loop": r.get("loop"), "log": log}, indent=1, default=str)

    def stop(self) -> None:
        for c in self._clients.values():
            c.close()
        self._clients.clear()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


@pytest.fixture
def serve(secure: Path, tmp_path: Path):  # type: ignore[no-untyped-def]
    started: list[Serve] = []

    def start(
        *extra: str, store: Path | None = None, port: int | None = None, background: bool = False
    ) -> Serve:
        s = Serve(secure, store or tmp_path / "store", *extra, port=port, background=background)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


@pytest.mark.slow
def test_twenty_jobs_of_two_identities_at_once_each_equal_bench_run(serve) -> None:  # type: ignore[no-untyped-def]
    svc = serve("--workers", "2", background=True)  # a load beside the real-time tests: it yields the CPUs
    jobs = [(who, seed) for seed in range(10) for who in ("alice", "bob")]

    def submit(job: tuple[str, int]) -> int:
        who, seed = job
        # the recorder's output is the rig test's; these twenty are about the results
        spec = {"scenario": "hover_smoke", "overrides": ["duration_s=0.5"], "seed": seed, "record": False}
        return int(svc.as_(who).ask("submit", {"job": spec})["job"])

    with concurrent.futures.ThreadPoolExecutor(len(jobs)) as pool:  # all twenty at once
        numbers = list(pool.map(submit, jobs))
    assert len(set(numbers)) == 20
    for (who, seed), job in zip(jobs, numbers, strict=True):
        assert svc.wait_state(job, {"completed", "failed"}, 600)["state"] == "completed", job
        obj = svc.as_(who).ask("result", {"job": job})["result"]
        assert obj["exit_reason"] == "completed" and obj["seed"] == seed
        assert_metrics_equal_in_process(obj, "hover_smoke", ["duration_s=0.5", f"seed={seed}"])
    listing = json.loads(svc.bench("alice", "jobs", "--json").stdout)
    owners = sorted(j["owner"] for j in listing["jobs"])
    assert owners == ["alice"] * 10 + ["bob"] * 10
    assert listing["counts"]["completed"] == 20


@pytest.mark.realtime
def test_a_rig_job_waits_for_the_operator_who_alone_may_arm_it_and_result_files_download(  # type: ignore[no-untyped-def]
    serve, tmp_path: Path
) -> None:
    svc = serve("--targets", "sim,rig")
    r = svc.bench("bob", "submit", "seed_5_1_3_1_rig_load", "--target", "rig")
    assert r.returncode == 2 and "identity 'bob' may not submit jobs on the rig" in r.stderr, r.stderr
    r = svc.bench("alice", "submit", *RIG_JOB, "--set", "duration_s=2", "--json")
    assert r.returncode == 0, r.stderr
    job = json.loads(r.stdout)["job"]
    assert svc.wait_state(job, {"waiting_operator"}, 30)["state"] == "waiting_operator"
    time.sleep(1.0)
    assert svc.status(job)["state"] == "waiting_operator"  # nothing arms it on its own
    for who in ("alice", "bob"):  # the submitter's word is not enough, nor anyone else's
        r = svc.bench(who, "arm", str(job))
        assert r.returncode == 2 and f"identity '{who}' may not arm job {job}" in r.stderr, r.stderr
    assert svc.status(job)["state"] == "waiting_operator"
    r = svc.bench("operator", "arm", str(job))
    assert r.returncode == 0 and "armed by operator" in r.stdout, r.stderr
    st = svc.wait_state(job, {"completed", "failed"})
    assert st["state"] == "completed" and st["armed_by"] == "operator", st
    r = svc.bench("alice", "result", str(job), "--download", str(tmp_path / "dl"), "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["result"]["target"] == "rig" and res["result"]["exit_reason"] == "completed"
    got = tmp_path / "dl" / f"job-{job}"
    assert json.loads((got / "result.json").read_text()) == res["result"]
    assert (got / "run" / "plant_outcome.json").is_file()
    assert {f["path"] for f in res["files"]} == {
        str(p.relative_to(got)) for p in got.rglob("*") if p.is_file()
    }
    r = svc.bench("bob", "result", str(job))
    assert r.returncode == 2 and "may not read the result" in r.stderr


def _wait_armed(svc: Serve, job: int) -> None:
    plant_log = svc.store / "jobs" / str(job) / "run" / "logs" / "plant.log"
    t_end = time.monotonic() + 90
    while not (plant_log.exists() and "[plant] armed" in plant_log.read_text(errors="replace")):
        assert time.monotonic() < t_end, svc.text()
        time.sleep(0.1)


@pytest.mark.realtime
def test_cancel_stops_a_running_rig_job_and_disarms_its_target(serve) -> None:  # type: ignore[no-untyped-def]
    svc = serve("--targets", "rig")
    # PID, the lightest law: on two loaded cores a starved real-time controller can end the run in
    # the rig's own watchdog before the cancel lands (seen once in a fresh-clone CI run, #13)
    rig = (*RIG_JOB, "--controller", "pid", "--json")
    job = json.loads(svc.bench("alice", "submit", *rig).stdout)["job"]
    svc.wait_state(job, {"waiting_operator"}, 30)
    assert svc.bench("operator", "arm", str(job)).returncode == 0
    _wait_armed(svc, job)
    with pytest.raises(Refused, match=f"may not cancel job {job} of 'alice'"):  # in-process: no delay
        svc.as_("bob").ask("cancel", {"job": job})
    r = svc.bench("alice", "cancel", str(job))
    assert r.returncode == 0 and "cancelled" in r.stdout, r.stderr
    st = svc.status(job)
    assert st["state"] == "cancelled" and st["ended_by"] == "alice", st
    plant_log = (svc.store / "jobs" / str(job) / "run" / "logs" / "plant.log").read_text(errors="replace")
    assert "[plant] interrupted: disarmed" in plant_log, plant_log[-2000:]
    result = json.loads(svc.bench("alice", "result", str(job), "--json").stdout)
    assert result["status"]["rc"] == 130 and result["result"] is None  # an interrupted run reports nothing


@pytest.mark.realtime
def test_a_killed_service_restarts_with_the_running_job_aborted_and_the_queue_kept(  # type: ignore[no-untyped-def]
    serve, tmp_path: Path
) -> None:
    store = tmp_path / "store"
    svc = serve("--targets", "sim,rig", "--workers", "1", store=store)

    def submit(svc: Serve, who: str, *args: str) -> int:
        r = svc.bench(who, "submit", *args, "--json")
        assert r.returncode == 0, r.stderr
        return int(json.loads(r.stdout)["job"])

    rig = RIG_JOB
    running = submit(svc, "alice", *rig)
    svc.wait_state(running, {"waiting_operator"}, 30)
    assert svc.bench("operator", "arm", str(running)).returncode == 0
    _wait_armed(svc, running)
    behind = submit(svc, "alice", *rig)  # one rig job at a time: this one waits behind the running one
    assert svc.status(behind)["state"] == "queued"
    pgrep = subprocess.run(["pgrep", "-f", f"{store}/jobs/{running}/run"], capture_output=True, text=True)
    up_pids = [int(p) for p in pgrep.stdout.split()]
    assert up_pids
    svc.proc.send_signal(signal.SIGKILL)
    svc.proc.wait()
    t_end = time.monotonic() + 60  # the job's bench up dies with the service and stops its nodes

    def alive(pid: int) -> bool:
        try:
            return "zombie" not in Path(f"/proc/{pid}/status").read_text().lower()
        except FileNotFoundError:
            return False

    while any(alive(p) for p in up_pids):
        assert time.monotonic() < t_end, f"job processes outlived the killed service: {up_pids}"
        time.sleep(0.2)
    again = serve("--targets", "sim,rig", "--workers", "1", store=store)
    assert f"aborted [{running}]" in again.text()
    st = again.status(running)
    assert st["state"] == "aborted" and "service stopped" in st["reason"], st
    assert again.wait_state(behind, {"waiting_operator"}, 30)["state"] == "waiting_operator"
    sim = submit(again, "bob", "hover_smoke", "--set", "duration_s=0.5")
    assert again.wait_state(sim, {"completed", "failed"})["state"] == "completed"


@pytest.mark.slow
def test_unauthenticated_unauthorised_and_impersonating_requests_are_refused_clearly(  # type: ignore[no-untyped-def]
    serve, secure: Path
) -> None:
    svc = serve()
    # no certificate: the TLS router never lets the session in
    argv = [sys.executable, "-m", "bench.cli", "submit", "hover_smoke", "--to", svc.endpoint, "--as", "alice"]
    r = subprocess.run(argv, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert "bench submit: error: cannot reach the service's router" in r.stderr and "--secure DIR" in r.stderr
    # a valid identity without the submit right (the recorder's)
    r = svc.bench("recorder", "submit", "hover_smoke")
    assert r.returncode == 2 and "identity 'recorder' may not submit jobs" in r.stderr, r.stderr
    # alice's certificate asking under bob's name: the router's ACL drops it
    import zenoh

    from bus.config import connect_config
    from bus.errors import NobodyListening
    from bus.jobs import request_key
    from nodes.transport import open_session, request

    with open_session(connect_config(svc.endpoint, secure_dir=str(secure), identity="alice")) as s:
        assert request(s, request_key("alice", "jobs"), b"{}", 10.0)[0].ok is not None
        with pytest.raises(NobodyListening):
            request(s, request_key("bob", "jobs"), b"{}", 3.0)
    assert zenoh  # imported for the session
    # a scenario with a typo is refused at submit, naming the key
    bad = svc.store.parent / "typo.toml"
    bad.write_text('base = "hover_smoke"\nduration_ss = 2\n')
    r = svc.bench("alice", "submit", str(bad))
    assert r.returncode == 2 and "duration_ss" in r.stderr, r.stderr
    r = svc.bench("alice", "submit", "hover_smoke", "--controller", "nosuchlaw")
    assert r.returncode == 2 and "nosuchlaw" in r.stderr, r.stderr


@pytest.mark.slow
def test_a_remote_job_is_flown_by_the_submitters_own_controller_node(serve) -> None:  # type: ignore[no-untyped-def]
    svc = serve()
    ov = ["--set", "duration_s=0.5"]
    job = svc.client("alice", "submit", "hover_smoke", "--controller", "remote", *ov, "--wait", "--json")
    submit = subprocess.Popen(
        [sys.executable, "-m", "bench.cli", *job],
        cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert submit.stderr is not None
        line = ""
        while "fly it with your controller node:" not in line:
            line = submit.stderr.readline()
            assert line or submit.poll() is None, "bench submit ended before printing the node command"
        node = line.split("fly it with your controller node: ", 1)[1].split()
        assert node[:3] == ["bench", "node", "controller"] and node[-2:] == ["--controller", "LAW"]
        assert node[node.index("--node") + 1] == "alice" == node[node.index("--vehicle") + 1]
        argv = [sys.executable, "-m", "bench.cli", *node[1:-1], "pid"]
        r = subprocess.run(argv, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stderr[-2000:]
        out, err = submit.communicate(timeout=120)
    finally:
        if submit.poll() is None:
            submit.kill()
    assert submit.returncode == 0, err[-2000:]
    obj = json.loads(out)
    assert obj["exit_reason"] == "completed" and obj["controller"] == "remote"
    assert_metrics_equal_in_process(obj, "hover_smoke", ["duration_s=0.5", 'controller="pid"'])


@pytest.mark.realtime
def test_a_real_link_rig_job_relays_its_operator_step_which_only_the_operator_confirms(  # type: ignore[no-untyped-def]
    serve, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`--mavlink rig=URL`: the service flies the link as real hardware (bench up --arm --confirmed-by
    the operator who armed it); here the link's far end is the rig emulator started by hand."""
    udp = free_port()
    ov = ["--set", "duration_s=10"]  # long enough for three client calls after the step's prompt at 2 s
    emulator = [sys.executable, "-m", "targets.emulate", "--scenario", RIG_JOB[0], *ov, *RIG_RATE]
    emu = subprocess.Popen(
        [*emulator, "--port", str(udp)],
        cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        svc = serve("--targets", "rig", "--mavlink", f"rig=udpin:127.0.0.1:{udp}")
        # PID: a light law, so a loaded CI machine never starves the loop into the rig's own watchdog
        # (a fresh-clone run beside a CPU-bound job saw FNHNTSMC's controller miss 0.2 s: #13)
        job_argv = [*RIG_JOB, "--controller", "pid", *ov, "--json"]
        r = svc.bench("alice", "submit", *job_argv)
        job = json.loads(r.stdout)["job"]
        svc.wait_state(job, {"waiting_operator"}, 30)
        alice, op = svc.as_("alice"), svc.as_("operator")  # their sessions open before the run flies
        assert svc.bench("operator", "arm", str(job)).returncode == 0
        t_end = time.monotonic() + 90
        while not (st := svc.status(job)).get("prompt"):
            if st["state"] != "running":
                svc.wait_state(job, {"completed", "failed", "cancelled", "aborted"}, 150)  # its files
                pytest.fail(f"{st['state']}: {st.get('reason')}\n{svc.story(job)}")
            assert time.monotonic() < t_end, st
            time.sleep(0.2)
        assert st["prompt"]["step"] == "load_attached" and "140 g" in st["prompt"]["text"]
        # in process, the CLI too: the run flies on while we ask, and an interpreter's start-up per
        # request beside it (~1 s of CPU) was when a loaded CI run's controller fell 0.2 s silent
        with pytest.raises(Refused, match="may not confirm the operator steps"):
            alice.ask("confirm", {"job": job})
        with pytest.raises(Refused, match="waits for 'load_attached'"):
            op.ask("confirm", {"job": job, "step": "fan_on"})
        capsys.readouterr()
        rc = bench_rc(svc.client("operator", "confirm", str(job)))
        out = capsys.readouterr()
        assert rc == 0 and "load_attached confirmed by operator" in out.out, out.err
        st = svc.wait_state(job, {"completed", "failed"})
        assert st["state"] == "completed" and st["prompt"] is None, st
        result = json.loads(svc.bench("alice", "result", str(job), "--json").stdout)["result"]
        kinds = {e["kind"]: e["message"] for e in result["events"]}
        assert "confirmed by the operator" in kinds["load_attached"], kinds
        up_log = (svc.store / "jobs" / str(job) / "log.txt").read_text()
        assert "arming confirmed by operator through bench serve" in up_log
    finally:
        emu.kill()
        emu.wait()

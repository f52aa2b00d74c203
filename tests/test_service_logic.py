"""The service's scheduling and request logic on a stand-in session (no network, no child
processes): cancel racing a start, a job whose start fails, one confirmation per prompt, privacy
of other identities' jobs, and what a submit may not name on the host."""

from __future__ import annotations

import json
import types
from pathlib import Path
from typing import Any

import pytest

from bench.cli import main
from bench.service import server
from bench.service.jobs import check, scenario_source
from bench.service.rights import Rights
from bench.service.server import Catalogue, Service, ServiceConfig
from bus.jobs import JobError, JobSpec


class FakeSession:
    def __init__(self) -> None:
        self.puts: list[tuple[str, dict[str, Any]]] = []

    def put(self, key: str, data: bytes) -> None:
        self.puts.append((key, json.loads(data)))

    def declare_queryable(self, key: str, cb: Any) -> Any:
        return types.SimpleNamespace(undeclare=lambda: None)


@pytest.fixture
def svc(tmp_path: Path) -> Service:
    cfg = ServiceConfig(tmp_path, ("sim", "rig"), 1, Rights.loopback_default(), ("tcp/127.0.0.1:7450",))
    return Service(FakeSession(), cfg, Catalogue([], []))  # type: ignore[arg-type]


def _running(svc: Service, owner: str = "alice") -> int:
    job = svc.store.submit(owner, JobSpec("hover_smoke", overrides=("duration_s=0.5",)), hardware=False)
    assert svc.store.move(job, ["queued"], "running")
    return job


class NeverStart:
    def __init__(self, *_: Any, **__: Any) -> None:
        raise AssertionError("a cancelled job must never start its bench up")


def test_a_cancel_that_lands_while_the_job_starts_means_it_never_flies(
    svc: Service, monkeypatch: pytest.MonkeyPatch
) -> None:
    job = _running(svc)
    assert svc._do_cancel("alice", {"job": job}) == {"job": job, "state": "cancelling"}
    monkeypatch.setattr(server, "JobProcess", NeverStart)
    svc._run(job)
    rec = svc.store.get(job)
    assert rec is not None and rec.state == "cancelled" and rec.ended_by == "alice"


def test_a_job_whose_start_fails_ends_failed_and_the_worker_goes_on(
    svc: Service, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*_: Any, **__: Any) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(server, "JobProcess", broken)
    job = _running(svc)
    svc._run(job)  # returns: the worker thread that called it lives on
    rec = svc.store.get(job)
    assert rec is not None and rec.state == "failed" and "No space left" in rec.reason
    assert not svc._running


class FakeProc:
    def __init__(self, alive: bool = True) -> None:
        self.sent: list[str] = []
        self.proc = types.SimpleNamespace(poll=lambda: None if alive else 0)

    def send_line(self, text: str) -> bool:
        self.sent.append(text)
        return True

    def terminate(self) -> None:
        pass


def test_one_confirmation_per_prompt_and_only_the_arm_right_confirms(svc: Service) -> None:
    job = _running(svc)
    proc = FakeProc()
    svc._running[job] = proc  # type: ignore[assignment]
    svc._prompts[job] = {"step": "load_attached", "text": "attach the 140 g load"}
    with pytest.raises(JobError, match="may not confirm"):
        svc._do_confirm("alice", {"job": job})
    assert svc._do_confirm("operator", {"job": job})["step"] == "load_attached"
    with pytest.raises(JobError, match="waits for no operator step"):  # a retry confirms nothing more
        svc._do_confirm("operator", {"job": job})
    assert proc.sent == ["load_attached"]
    with pytest.raises(JobError, match="unknown key 'stp'"):
        svc._do_confirm("operator", {"job": job, "stp": "x"})


def test_a_cancel_after_the_run_ended_is_refused_not_recorded(svc: Service) -> None:
    job = _running(svc)
    svc._running[job] = FakeProc(alive=False)  # type: ignore[assignment]
    with pytest.raises(JobError, match="ended before the cancel"):
        svc._do_cancel("alice", {"job": job})
    assert job not in svc._cancelled_by


def test_another_identitys_job_shows_its_state_but_not_its_scenario(svc: Service) -> None:
    job = _running(svc)
    assert "spec" not in svc._do_status("bob", {"job": job})
    assert svc._do_status("alice", {"job": job})["spec"]["scenario"] == "hover_smoke"
    assert "spec" in svc._do_status("operator", {"job": job})  # cancel_any


@pytest.mark.parametrize(
    ("job", "why"),
    [
        ({"scenario": "nosuch"}, "not a shipped scenario"),
        ({"scenario": "x.toml"}, "not a shipped scenario"),
        ({"scenario": "mine.toml", "scenario_toml": 'base = "/etc/x"\n'}, "not a path"),
        ({"scenario": "mine.toml", "scenario_toml": 'base = "hover_smoke"\ncontroller = "/tmp/law.py:L"\n'},
         "plug-in file"),
        ({"scenario": "hover_smoke", "overrides": ['controller="/tmp/law.py:L"']}, "not a --set"),
    ],
)  # fmt: skip
def test_a_submit_cannot_name_files_on_the_host(tmp_path: Path, job: dict[str, Any], why: str) -> None:
    with pytest.raises(JobError, match=why):
        spec = JobSpec.from_json(job)
        check(spec, scenario_source(spec, tmp_path))


def test_remote_jobs_fly_as_people_not_as_the_benchs_own_nodes(svc: Service) -> None:
    with pytest.raises(JobError, match="one of the bench's own nodes"):
        svc._do_submit("plant", {"job": {"scenario": "hover_smoke", "controller": "remote"}})
    answer = svc._do_submit("alice", {"job": {"scenario": "hover_smoke", "controller": "remote"}})
    assert answer["remote"]["node"] == answer["remote"]["vehicle"] == "alice"


def test_real_hardware_is_served_only_with_proven_identities(capsys: pytest.CaptureFixture[str]) -> None:
    from bench.cli import main

    argv = ["serve", "--listen", "tcp/127.0.0.1:7459", "--targets", "rig", "--mavlink", "rig=/dev/ttyACM0"]
    assert main(argv) == 2
    assert "--mavlink (real hardware) needs --secure DIR" in capsys.readouterr().err


def test_a_hardware_job_whose_owner_flies_a_remote_job_does_not_block_the_targets_queue(svc: Service) -> None:
    remote = JobSpec("seed_5_1_3_1_rig_load", target="rig", controller="remote")
    plain = JobSpec("seed_5_1_3_1_rig_load", target="rig")
    first = svc.store.submit("alice", remote, hardware=True)
    second = svc.store.submit("bob", plain, hardware=True)
    svc._remote_owners.add("alice")  # alice's other remote job flies elsewhere
    queued = [r for r in svc.store.queued(hardware=True) if r.target == "rig"]
    taken = next(r for r in queued if svc._claim(r, "waiting_operator", reason="x"))
    assert taken.id == second and svc.store.get(first).state == "queued"  # type: ignore[union-attr]


def test_a_failed_job_says_its_runs_verdict_not_the_logs_last_line(
    svc: Service, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a real run's result: PID at hover leaves a 1 cm envelope (off_track, rc 1)
    assert main(["run", "hover_smoke", "--controller", "pid", "--set", "duration_s=3",
                 "--set", "limits.max_error_m=0.01", "--json"]) == 1  # fmt: skip
    (tmp_path / "result.json").write_text(capsys.readouterr().out)
    (tmp_path / "log.txt").write_text(">>> OPERATOR: load_attached: attach it\n>>> load_attached confirmed\n")
    job = _running(svc)
    proc = types.SimpleNamespace(result_path=tmp_path / "result.json", log_path=tmp_path / "log.txt")
    svc._conclude(job, proc, 1)  # type: ignore[arg-type]
    rec = svc.store.get(job)
    assert rec is not None and rec.state == "failed" and rec.exit_reason == "off_track"
    assert rec.reason.startswith("off_track at ") and "limits.max_error_m" in rec.reason, rec.reason
    (tmp_path / "result.json").unlink()  # no result (a refused scenario): the log's last error line
    (tmp_path / "log.txt").write_text("bench up: error: scenario x.toml: key 'duration_s' ...\nbye\n")
    job = _running(svc)
    svc._conclude(job, proc, 2)  # type: ignore[arg-type]
    rec = svc.store.get(job)
    assert rec is not None and rec.reason.startswith("bench up: error: scenario x.toml")

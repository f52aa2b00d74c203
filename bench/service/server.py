"""``bench serve``: the bench host's job service (docs/service.md).

One process hosts the Zenoh router the users connect to (``--listen``; off loopback only with
``--secure DIR``: mutual TLS and the bench ACL) and, on the router's own session, the service's
queryables (``bus.jobs``). Jobs are kept in the SQLite store (``store.py``) under ``--store``.

Scheduling: ``--workers`` threads take simulation jobs in submission order, side by side; each
hardware target has one thread, so it flies one job at a time. A hardware job, once its target is
free, waits in ``waiting_operator`` until an identity with the ``arm`` right confirms it
(``bench arm JOB --to ...``): never on the submitter's word alone.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import dataclasses
import functools
import hashlib
import json
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from bench._version import __version__
from bench.net import router_from_args
from bench.output import EXIT_BAD_RUN, EXIT_OK, UsageError
from bench.service.jobs import (
    BENCH_NODE_IDENTITIES,
    CheckedJob,
    JobProcess,
    RemoteLink,
    check,
    scenario_source,
    up_argv,
)
from bench.service.rights import Rights, RightsError
from bench.service.store import JobRecord, JobStore
from bus.jobs import (
    FILE_CHUNK_BYTES,
    OPERATOR_PROMPT,
    REMOTE,
    SERVICE_ROOT,
    TERMINAL,
    JobError,
    JobSpec,
    info_key,
    job_events_key,
    job_number,
    only_keys,
    parse_json,
    parse_request_key,
)
from nodes.transport import wait_for_stop, zenoh_config
from scenarios.model import scenario_digest
from targets.registry import target_entry

#: [s] How often idle scheduler threads look at the store (a submit or an arm wakes them at once).
POLL_S = 0.5
#: [s] After a cancel's SIGTERM, how long a job's ``bench up`` has to stop its nodes before SIGKILL.
#: Longer than its own worst teardown (bench/up.py): a cancel that lands after the run ended gives
#: each node its full grace (recorder 60 s, hardware plant 30 s, controller 10 s) and then 3 s to
#: SIGTERM and 5 s to SIGKILL, about 125 s in all. 30 s used to cut that short: the SIGKILLed bench
#: up never printed its result, and its nodes (process groups of their own) got only the
#: parent-death SIGTERM, with no SIGKILL after it.
CANCEL_GRACE_S = 150.0


@dataclass(frozen=True, slots=True)
class ServiceConfig:
    """What ``bench serve`` offers and where it keeps things."""

    store_dir: Path
    targets: tuple[str, ...]
    workers: int
    rights: Rights
    listen: tuple[str, ...]
    secure_dir: str | None = None
    #: Hardware target -> its real link (``--mavlink rig=URL``); without one the target runs emulated.
    mavlink: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Catalogue:
    """The shipped scenarios and installed laws the service advertises (loaded before it listens,
    so the first request never waits behind the laws' compilation)."""

    scenarios: list[str]
    controllers: list[str]

    @classmethod
    def load(cls) -> Catalogue:
        return cls(_shipped_scenarios(), _installed_laws())


class Service:
    """The queryables and scheduler threads of one service on an open (router) session."""

    def __init__(self, session: zenoh.Session, cfg: ServiceConfig, catalogue: Catalogue) -> None:
        self.session, self.cfg = session, cfg
        self.store = JobStore(cfg.store_dir / "jobs.sqlite")
        self.aborted, self.requeued = self.store.recover()
        self._stop = threading.Event()
        self._wake = threading.Condition()
        self._running: dict[int, JobProcess] = {}
        self._cancelled_by: dict[int, str] = {}
        self._remote_owners: set[str] = set()  # one remote job per owner: its vehicle is its name
        self._prompts: dict[int, dict[str, str]] = {}  # job -> the operator step it waits for
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._queryables: list[Any] = []
        self._listings: dict[int, list[dict[str, Any]]] = {}  # an ended job's files, hashed once
        # requests are answered off the router's own threads: a submit's checks take a while
        self._pool = concurrent.futures.ThreadPoolExecutor(4, thread_name_prefix="serve-request")
        self._scenarios, self._controllers = catalogue.scenarios, catalogue.controllers

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        for job in self.aborted:
            self._publish(job, note="aborted: the service stopped while it ran")
        self._queryables = [
            self.session.declare_queryable(info_key(), self._on_info),
            self.session.declare_queryable(f"{SERVICE_ROOT}/*/*", self._on_request),
        ]
        for i in range(self.cfg.workers):
            self._spawn(f"sim-{i}", self._sim_worker)
        for target in self.cfg.targets:
            if target_entry(target).hardware:
                self._spawn(f"hw-{target}", functools.partial(self._hardware_worker, target))

    def _spawn(self, name: str, body: Callable[[], None]) -> None:
        t = threading.Thread(target=body, name=f"serve-{name}", daemon=True)
        t.start()
        self._threads.append(t)

    def stop(self) -> None:
        """Stop taking jobs; SIGTERM the running ones (their targets are safed) and wait for them."""
        self._stop.set()
        for q in self._queryables:
            with contextlib.suppress(Exception):
                q.undeclare()
        with self._lock:
            running = list(self._running.values())
        for p in running:
            p.terminate()
        self._notify()
        t_end = time.monotonic() + CANCEL_GRACE_S
        for t in self._threads:
            t.join(max(0.0, t_end - time.monotonic()))
        with self._lock:
            stuck = list(self._running.values())
        for p in stuck:  # a bench up that did not stop its nodes in time
            _kill_if_alive(p)
        for t in self._threads:
            t.join(10.0)
        self._pool.shutdown(wait=False, cancel_futures=True)
        if not any(t.is_alive() for t in self._threads):
            self.store.close()

    def _notify(self) -> None:
        with self._wake:
            self._wake.notify_all()

    def _idle(self) -> None:
        with self._wake:
            self._wake.wait(POLL_S)

    # ------------------------------------------------------------------ scheduling
    def _claim(self, rec: JobRecord, to_state: str, **fields: Any) -> bool:
        """Take a queued job (a remote one only while its owner flies no other remote job)."""
        remote = rec.spec.controller == REMOTE
        with self._lock:
            if remote and rec.owner in self._remote_owners:
                return False
            if not self.store.move(rec.id, ["queued"], to_state, **fields):
                return False
            if remote:
                self._remote_owners.add(rec.owner)
        return True

    def _release(self, rec: JobRecord) -> None:
        if rec.spec.controller == REMOTE:
            with self._lock:
                self._remote_owners.discard(rec.owner)

    def _sim_worker(self) -> None:
        while not self._stop.is_set():
            queued = self.store.queued(hardware=False)
            now = time.time()
            rec = next((r for r in queued if self._claim(r, "running", started_s=now, reason="")), None)
            if rec is None:
                self._idle()
                continue
            try:
                self._run(rec.id)
            finally:
                self._release(rec)

    def _hardware_worker(self, target: str) -> None:
        while not self._stop.is_set():
            queued = [r for r in self.store.queued(hardware=True) if r.target == target]
            # the oldest this target can take now (a remote job waits while its owner flies another)
            rec = next((r for r in queued if self._claim(r, "waiting_operator", reason=_waiting(r.id))), None)
            if rec is None:
                self._idle()
                continue
            reason = _waiting(rec.id)
            try:
                self._publish(rec.id, note=reason)
                if self._armed(rec.id):
                    self._run(rec.id)
            finally:
                self._release(rec)

    def _armed(self, job: int) -> bool:
        """Wait while ``job`` waits for the operator; True once an arm request moved it to running."""
        while not self._stop.is_set():
            rec = self.store.get(job)
            if rec is None or rec.state != "waiting_operator":
                break
            self._idle()
        rec = self.store.get(job)
        return rec is not None and rec.state == "running"

    def _run(self, job: int) -> None:
        """Fly one claimed job to its end state. Whatever fails (a bug, an OS error), the job ends
        ``failed`` and its process is stopped: it is never left ``running``."""
        proc: JobProcess | None = None
        try:
            proc = self._start(job)
            if proc is None:
                return
            for line in proc.lines():
                self._relay(job, line)
            self._conclude(job, proc, proc.wait())
        except Exception as exc:  # noqa: BLE001 - the worker must outlive any one job
            print(f"[serve] job {job} failed in the service: {exc!r}", file=sys.stderr, flush=True)
            if proc is not None:
                proc.terminate()
                _kill_after(proc, CANCEL_GRACE_S)
            with self._lock:
                self._running.pop(job, None)
                self._prompts.pop(job, None)
            self._finish(job, "failed", reason=f"the service could not run it: {type(exc).__name__}: {exc}")

    def _start(self, job: int) -> JobProcess | None:
        """Check the job again and start its ``bench up``; None if it ended before it could fly
        (refused, cancelled while it started, the service stopping)."""
        rec = self.store.get(job)
        assert rec is not None
        self._publish(job)
        job_dir = self.cfg.store_dir / "jobs" / str(job)
        try:
            checked = check(rec.spec, scenario_source(rec.spec, job_dir / "scenario"))
        except JobError as exc:  # checked at submit; a changed installation can still refuse it
            self._finish(job, "failed", rc=2, reason=str(exc))
            return None
        link = RemoteLink.from_listen(self.cfg.listen[0], self.cfg.secure_dir)
        mavlink = self.cfg.mavlink.get(rec.target) if checked.hardware else None
        argv = up_argv(
            checked, job_dir / "run", owner=rec.owner, link=link, mavlink=mavlink, armed_by=rec.armed_by
        )
        proc = None
        with self._lock:  # a cancel either finds the process registered or leaves its name here
            cancelled_by = self._cancelled_by.pop(job, None)
            if cancelled_by is None and not self._stop.is_set():
                proc = JobProcess(argv, job_dir, operator_input=mavlink is not None)
                self._running[job] = proc
        if cancelled_by is not None:
            self._finish(
                job, "cancelled", ended_by=cancelled_by, reason=f"cancelled by {cancelled_by} before it flew"
            )
            return None
        if proc is None:
            self._finish(job, "aborted", reason="the service stopped before it flew")
            return None
        if checked.controller == REMOTE:
            self._publish(
                job, note=f"waiting for your controller node (--node {rec.owner} --vehicle {rec.owner})"
            )
        return proc

    def _conclude(self, job: int, proc: JobProcess, rc: int) -> None:
        with self._lock:
            self._running.pop(job, None)
            self._prompts.pop(job, None)
            cancelled_by = self._cancelled_by.pop(job, None)
        result = _read_result(proc.result_path)
        exit_reason = result.get("exit_reason") if isinstance(result, dict) else None
        if cancelled_by is not None:
            self._finish(job, "cancelled", rc=rc, exit_reason=exit_reason, ended_by=cancelled_by,
                         reason=f"cancelled by {cancelled_by}")  # fmt: skip
        elif self._stop.is_set():
            self._finish(job, "aborted", rc=rc, exit_reason=exit_reason, reason="the service stopped")
        elif rc == 0:
            self._finish(job, "completed", rc=rc, exit_reason=exit_reason)
        else:
            why = _failure(result, proc.log_path)
            self._finish(job, "failed", rc=rc, exit_reason=exit_reason, reason=why)

    def _relay(self, job: int, line: str) -> None:
        """A log line of the job; an operator step it asks for is kept until ``bench confirm``
        takes it (the job's stdin is the service's alone, so nothing else answers a prompt)."""
        if line.startswith(OPERATOR_PROMPT):
            step, _, text = line[len(OPERATOR_PROMPT) :].partition(": ")
            with self._lock:
                self._prompts[job] = {"step": step, "text": text}
            self._publish(job, line=line, prompt={"step": step, "text": text})
            return
        self._publish(job, line=line)

    def _status(self, rec: JobRecord) -> dict[str, Any]:
        with self._lock:
            prompt = self._prompts.get(rec.id)
        return {**rec.to_json(), "prompt": prompt}

    def _finish(self, job: int, state: str, **fields: Any) -> None:
        with self._lock:
            self._cancelled_by.pop(job, None)
        self.store.move(job, ["running", "waiting_operator", "queued"], state, ended_s=time.time(), **fields)
        self._publish(job)
        self._notify()

    def _publish(self, job: int, **extra: Any) -> None:
        rec = self.store.get(job)
        if rec is None:
            return
        event = {"job": job, "state": rec.state, "reason": rec.reason, **extra}
        with contextlib.suppress(Exception):  # a closing session: the store still has it
            self.session.put(job_events_key(rec.owner, job), json.dumps(event).encode())

    # ------------------------------------------------------------------ requests
    def _on_info(self, query: zenoh.Query) -> None:
        with query:
            query.reply(query.key_expr, json.dumps(self.info()).encode())

    def info(self) -> dict[str, Any]:
        with self._lock:
            running = list(self._running)
        busy = {rec.target: rec.id for rec in map(self.store.get, running) if rec is not None}
        targets = {}
        for t in self.cfg.targets:
            e = target_entry(t)
            targets[t] = {
                **dataclasses.asdict(e.capability),
                "hardware": e.hardware,
                "emulated": e.hardware and t not in self.cfg.mavlink,
                "busy_with": busy.get(t) if e.hardware else None,
            }
        return {
            "service": "bench serve",
            "version": __version__,
            "listen": list(self.cfg.listen),
            "targets": targets,
            "workers": self.cfg.workers,
            "jobs": self.store.counts(),
            "scenarios": self._scenarios,
            "controllers": self._controllers,
            "rights": self.cfg.rights.source,
        }

    def _on_request(self, query: zenoh.Query) -> None:
        try:
            self._pool.submit(self._answer, query)
        except RuntimeError:  # shutting down
            with query:
                query.reply_err(b"the service is stopping")

    def _listing(self, job: int, job_dir: Path) -> list[dict[str, Any]]:
        with self._lock:
            cached = self._listings.get(job)
        if cached is None:
            cached = _listing(job_dir)
            with self._lock:
                self._listings[job] = cached
        return cached

    def _answer(self, query: zenoh.Query) -> None:
        with query:
            try:
                identity, verb = parse_request_key(str(query.key_expr))
                payload = b"" if query.payload is None else query.payload.to_bytes()
                obj = parse_json(payload, verb)
                handler = getattr(self, f"_do_{verb}")
                answer = handler(identity, obj)
            except JobError as exc:
                query.reply_err(str(exc).encode())
                return
            except Exception as exc:  # noqa: BLE001 - a service bug must not kill the Zenoh thread
                print(f"[serve] internal error on {query.key_expr}: {exc!r}", file=sys.stderr, flush=True)
                query.reply_err(f"internal error in the service: {type(exc).__name__}: {exc}".encode())
                return
            data = answer if isinstance(answer, bytes) else json.dumps(answer).encode()
            query.reply(query.key_expr, data)

    def _may(self, identity: str, right: str, what: str) -> None:
        if not self.cfg.rights.may(identity, right):
            raise JobError(self.cfg.rights.refusal(identity, right, what))

    def _job(self, obj: dict[str, Any], what: str) -> JobRecord:
        job = job_number(obj, what)
        rec = self.store.get(job)
        if rec is None:
            raise JobError(f"{what}: no job {job} on this service")
        return rec

    def _mine_or(self, identity: str, rec: JobRecord, right: str, what: str) -> None:
        if rec.owner != identity:
            self._may(identity, right, f"{what} job {rec.id} of {rec.owner!r}")

    def _do_submit(self, identity: str, obj: dict[str, Any]) -> dict[str, Any]:
        self._may(identity, "submit", "submit jobs")
        spec = JobSpec.from_json(obj.get("job"), "job")
        only_keys(obj, {"job"}, "submit")
        if spec.controller == REMOTE and identity in BENCH_NODE_IDENTITIES:
            raise JobError(
                f"identity {identity!r} is one of the bench's own nodes; a remote controller flies as a "
                "person's identity (`bench secure init DIR --user NAME`)"
            )
        if spec.target not in self.cfg.targets:
            raise JobError(
                f"job: target {spec.target!r} is not offered here (offered: {', '.join(self.cfg.targets)})"
            )
        hardware = target_entry(spec.target).hardware
        if hardware:
            self._may(identity, "submit_hardware", f"submit jobs on the {spec.target}")
        incoming = self.cfg.store_dir / "incoming" / f"{identity}-{threading.get_ident()}"
        checked: CheckedJob = check(spec, scenario_source(spec, incoming))
        job = self.store.submit(identity, spec, hardware=checked.hardware)
        self._notify()
        ahead = self.store.counts()["queued"] - 1
        answer: dict[str, Any] = {
            "job": job,
            "state": "queued",
            "ahead": ahead,
            "controller": checked.controller,
        }
        if checked.controller == REMOTE:
            answer["remote"] = {
                "node": identity,
                "vehicle": identity,
                "digest": scenario_digest(checked.scenario),
            }
        return answer

    def _do_jobs(self, identity: str, obj: dict[str, Any]) -> dict[str, Any]:
        only_keys(obj, {"limit"}, "jobs")
        limit = obj.get("limit", 200)
        if not isinstance(limit, int) or isinstance(limit, bool) or not 1 <= limit <= 10_000:
            raise JobError("jobs: key 'limit' must be an integer in 1 .. 10000")
        rows = [self._status(r) for r in self.store.newest(limit=limit)]
        for r in rows:
            r.pop("spec")
        return {"jobs": rows, "counts": self.store.counts()}

    def _do_status(self, identity: str, obj: dict[str, Any]) -> dict[str, Any]:
        only_keys(obj, {"job"}, "status")
        rec = self._job(obj, "status")
        status = self._status(rec)
        if rec.owner != identity and not self.cfg.rights.may(identity, "cancel_any"):
            del status["spec"]  # another identity's scenario (perhaps a file's text) stays theirs
        return status

    def _do_result(self, identity: str, obj: dict[str, Any]) -> dict[str, Any]:
        only_keys(obj, {"job"}, "result")
        rec = self._job(obj, "result")
        self._mine_or(identity, rec, "cancel_any", "read the result of")
        job_dir = self.cfg.store_dir / "jobs" / str(rec.id)
        result = _read_result(job_dir / "result.json") if rec.state in TERMINAL else None
        files = self._listing(rec.id, job_dir) if rec.state in TERMINAL else []
        return {"status": self._status(rec), "result": result, "files": files}

    def _do_file(self, identity: str, obj: dict[str, Any]) -> bytes:
        only_keys(obj, {"job", "path", "offset"}, "file")
        rec = self._job(obj, "file")
        self._mine_or(identity, rec, "cancel_any", "download the files of")
        if rec.state not in TERMINAL:
            raise JobError(f"file: job {rec.id} is {rec.state}; its files are served once it ends")
        job_dir = (self.cfg.store_dir / "jobs" / str(rec.id)).resolve()
        name, offset = obj.get("path"), obj.get("offset", 0)
        if not isinstance(name, str) or not isinstance(offset, int) or isinstance(offset, bool) or offset < 0:
            raise JobError("file: keys 'path' (a listed file) and 'offset' (bytes, >= 0) expected")
        path = (job_dir / name).resolve()
        if job_dir not in path.parents or not path.is_file():
            raise JobError(f"file: {name!r} is not a file of job {rec.id}")
        with path.open("rb") as fh:
            fh.seek(offset)
            return fh.read(FILE_CHUNK_BYTES)

    def _do_cancel(self, identity: str, obj: dict[str, Any]) -> dict[str, Any]:
        only_keys(obj, {"job"}, "cancel")
        rec = self._job(obj, "cancel")
        self._mine_or(identity, rec, "cancel_any", "cancel")
        if rec.state in TERMINAL:
            raise JobError(f"cancel: job {rec.id} already ended ({rec.state})")
        why = f"cancelled by {identity}"
        if self.store.move(rec.id, ["queued", "waiting_operator"], "cancelled", ended_s=time.time(),
                           ended_by=identity, reason=why):  # fmt: skip
            self._publish(rec.id)
            self._notify()
            return {"job": rec.id, "state": "cancelled"}
        with self._lock:
            proc = self._running.get(rec.id)
            now = self.store.get(rec.id)
            if now is None or now.state != "running" or (proc is not None and proc.proc.poll() is not None):
                state = now.state if now else "?"
                raise JobError(f"cancel: job {rec.id} is {state}: it ended before the cancel")
            # registered: stopped below; still starting: _start finds the name and never flies it
            self._cancelled_by[rec.id] = identity
        if proc is not None:
            proc.terminate()
            _kill_after(proc, CANCEL_GRACE_S)
        return {"job": rec.id, "state": "cancelling"}

    def _do_confirm(self, identity: str, obj: dict[str, Any]) -> dict[str, Any]:
        only_keys(obj, {"job", "step"}, "confirm")
        rec = self._job(obj, "confirm")
        self._may(identity, "arm", f"confirm the operator steps of job {rec.id}")
        step = obj.get("step")
        with self._lock:  # one line per prompt: a second confirm finds nothing pending
            pending = self._prompts.get(rec.id)
            proc = self._running.get(rec.id)
            if pending is None or proc is None:
                raise JobError(f"confirm: job {rec.id} ({rec.state}) waits for no operator step")
            if step is not None and step != pending["step"]:
                raise JobError(f"confirm: job {rec.id} waits for {pending['step']!r}, not {step!r}")
            del self._prompts[rec.id]
        if not proc.send_line(pending["step"]):
            raise JobError(f"confirm: job {rec.id} no longer reads its input")
        return {"job": rec.id, "step": pending["step"], "confirmed_by": identity}

    def _do_arm(self, identity: str, obj: dict[str, Any]) -> dict[str, Any]:
        only_keys(obj, {"job"}, "arm")
        rec = self._job(obj, "arm")
        self._may(identity, "arm", f"arm job {rec.id}")
        if rec.state != "waiting_operator":
            raise JobError(f"arm: job {rec.id} is {rec.state}, not waiting for the operator")
        if not self.store.move(rec.id, ["waiting_operator"], "running", armed_by=identity,
                               started_s=time.time(), reason=f"armed by {identity}"):  # fmt: skip
            now = self.store.get(rec.id)
            raise JobError(f"arm: job {rec.id} is {now.state if now else '?'} now")
        self._notify()
        return {"job": rec.id, "state": "running", "armed_by": identity}


def _waiting(job: int) -> str:
    return f"waiting for the operator: `bench arm {job} --to ...` (an identity with the arm right)"


def _kill_after(proc: JobProcess, grace_s: float) -> None:
    killer = threading.Timer(grace_s, _kill_if_alive, args=(proc,))
    killer.daemon = True
    killer.start()


def _kill_if_alive(proc: JobProcess) -> None:
    if proc.proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.proc.send_signal(signal.SIGKILL)


def _read_result(path: Path) -> dict[str, Any] | None:
    try:
        text = path.read_text(encoding="utf-8").strip()
    except OSError:
        return None
    if not text:
        return None
    try:
        obj = json.loads(text.splitlines()[-1] if not text.startswith("{") else text)
    except ValueError:
        return None
    return obj if isinstance(obj, dict) else None


def _failure(result: dict[str, Any] | None, log: Path) -> str:
    """Why a job that exited non-zero failed: its run's verdict, when and why the run ended
    (its first ``exit`` event) and the recording's warnings; the log's last error line when the
    run left no result (a refused scenario, a crash)."""
    if result is None:
        return _last_error(log)
    parts = []
    verdict = result.get("exit_reason")
    ends = [e for e in result.get("events") or [] if isinstance(e, dict) and e.get("kind") == "exit"]
    if verdict and verdict != "completed":
        why = f" at {ends[0].get('t_s', 0.0):.3f} s: {ends[0].get('message', '')}" if ends else ""
        parts.append(f"{verdict}{why}")
    parts += [str(w) for w in result.get("warnings") or []]
    return "; ".join(parts)[:500] if parts else _last_error(log)


def _last_error(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    errors = [ln for ln in lines if "error" in ln.lower()]
    return (errors or lines or [""])[-1][:500]


def _listing(job_dir: Path) -> list[dict[str, Any]]:
    out = []
    for p in sorted(job_dir.rglob("*")):
        if p.is_file():
            h = hashlib.sha256()
            with p.open("rb") as fh:
                while block := fh.read(1 << 20):
                    h.update(block)
            out.append(
                {"path": str(p.relative_to(job_dir)), "bytes": p.stat().st_size, "sha256": h.hexdigest()}
            )
    return out


def _shipped_scenarios() -> list[str]:
    # lazy: loads every shipped scenario once, when the service starts
    from scenarios.model import list_scenarios

    return [name for name, _, _ in list_scenarios()]


def _installed_laws() -> list[str]:
    # lazy: the registry compiles the laws' kernels
    from controller.registry import Entry, available

    return sorted(e.name for e in available() if isinstance(e, Entry))


def cmd_serve(args: argparse.Namespace) -> int:
    """Run the service until Ctrl-C / SIGTERM (its running jobs are stopped and marked aborted)."""
    cfg = router_from_args(args.listen, args.secure)
    try:
        rights_file = args.rights or (str(Path(args.secure) / "rights.toml") if args.secure else None)
        rights = Rights.load(rights_file) if rights_file else Rights.loopback_default()
    except RightsError as exc:
        raise UsageError(str(exc)) from None
    store = Path(args.store).resolve()  # jobs run in their own directories
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    secure_dir = str(Path(args.secure).resolve()) if args.secure else None
    mavlink = dict(args.mavlink)
    if mavlink and not args.secure:
        raise UsageError(
            "--mavlink (real hardware) needs --secure DIR: without it identities are claimed, not proven, "
            "so anyone on this host could arm the hardware as 'operator'"
        )
    for target in mavlink:
        if target not in args.targets or not target_entry(target).hardware:
            raise UsageError(f"--mavlink {target}=...: {target} is not a hardware target of --targets")
    service_cfg = ServiceConfig(
        store, tuple(args.targets), args.workers, rights, tuple(args.listen), secure_dir, mavlink
    )
    catalogue = Catalogue.load()
    try:
        with zenoh.open(zenoh_config(cfg)) as session:
            service = Service(session, service_cfg, catalogue)
            service.start()
            print(
                f"[serve] listening on {', '.join(args.listen)}; targets {', '.join(args.targets)}; "
                f"{args.workers} simulation worker(s); store {store}; rights: {rights.source}",
                flush=True,
            )
            if service.aborted or service.requeued:
                print(
                    f"[serve] after the restart: aborted {service.aborted}, queued again {service.requeued}",
                    flush=True,
                )
            try:
                wait_for_stop(stop)
            finally:
                print("[serve] stopping: running jobs are stopped (their targets safed)", flush=True)
                service.stop()
    except zenoh.ZError as exc:
        print(f"bench serve: error: {exc}", file=sys.stderr)
        return EXIT_BAD_RUN
    return EXIT_OK

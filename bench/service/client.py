"""The users' side of ``bench serve``: ``bench submit | jobs | result | cancel`` and ``bench arm JOB``.

Each command is a client of the service's router (``--to ENDPOINT``), as the identity ``--as NAME``
(with ``--secure DIR``: the certificate ``DIR/NAME.crt``, which is what the router believes).
A refusal is the service's own sentence on one line, exit 2 (bad input) or 1; a service that cannot
be reached or does not answer is one line, exit 1.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from bench.output import EXIT_BAD_INPUT, EXIT_BAD_RUN, EXIT_OK
from bus.config import connect_config, parse_endpoint
from bus.errors import ConfigError, NobodyListening, RequestTimeout
from bus.jobs import FILE_CHUNK_BYTES, TERMINAL, JobError, JobSpec, info_key, job_events_key, request_key
from nodes.transport import open_session, request, undeclare

#: [s] Wait for one answer of the service (a submit checks the scenario and the law first).
ANSWER_S = 30.0
#: [s] How often ``--wait`` asks for the job's state besides listening to its events.
POLL_S = 1.0


class Refused(Exception):
    """The service answered with a refusal (its text)."""


class Unreachable(Exception):
    """No service answered at the endpoint."""


class ServiceClient:
    """One session to the service's router as one identity."""

    def __init__(self, endpoint: str, identity: str, secure: str | None) -> None:
        self.endpoint, self.identity = endpoint, identity
        cfg = connect_config(endpoint, secure_dir=secure, identity=identity, connect_timeout_ms=5000)
        try:
            self.session = open_session(cfg)
        except zenoh.ZError as exc:
            hint = (
                "it speaks mutual TLS: give --secure DIR holding your certificate"
                if parse_endpoint(endpoint).proto == "tls" and not secure
                else "is `bench serve` running there, and is your certificate from its CA?"
            )
            raise Unreachable(f"cannot reach the service's router at {endpoint} ({hint}): {exc}") from None

    def close(self) -> None:
        self.session.close()

    def __enter__(self) -> ServiceClient:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def ask(self, verb: str, obj: dict[str, Any] | None = None, *, raw: bool = False) -> Any:
        key = request_key(self.identity, verb) if verb != "info" else info_key()
        payload = json.dumps(obj or {}).encode()
        try:
            try:
                replies = request(self.session, key, payload, ANSWER_S)
            except NobodyListening:  # a service that just started declares its queryables a moment later
                time.sleep(1.0)
                replies = request(self.session, key, payload, ANSWER_S)
        except NobodyListening:
            raise Unreachable(
                f"no bench service answered at {self.endpoint} as {self.identity!r}: not running there, "
                f"or the router's ACL does not let {self.identity!r} ask (`bench secure init DIR --user "
                f"{self.identity}` makes the identity)"
            ) from None
        except RequestTimeout:
            raise Unreachable(
                f"the service at {self.endpoint} did not answer within {ANSWER_S:.0f} s"
            ) from None
        reply = replies[0]
        if reply.ok is None:
            err = reply.err
            raise Refused(err.payload.to_bytes().decode("utf-8", "replace") if err is not None else "?")
        data = reply.ok.payload.to_bytes()
        return data if raw else json.loads(data)

    def download(self, job: int, files: list[dict[str, Any]], into: Path) -> list[Path]:
        """Fetch every listed file of ``job`` into ``into``, each checked against its SHA-256."""
        written = []
        root = into.resolve()
        for f in files:
            target = (into / str(f["path"])).resolve()
            if root not in target.parents:
                raise Refused(
                    f"the service listed {f['path']!r}, outside the download directory; nothing written"
                )
            target.parent.mkdir(parents=True, exist_ok=True)
            h = hashlib.sha256()
            with target.open("wb") as out:
                offset = 0
                while offset < f["bytes"]:
                    chunk = self.ask("file", {"job": job, "path": f["path"], "offset": offset}, raw=True)
                    if not chunk:
                        break
                    out.write(chunk)
                    h.update(chunk)
                    offset += len(chunk)
                    if len(chunk) < FILE_CHUNK_BYTES:
                        break
            if offset != f["bytes"] or h.hexdigest() != f["sha256"]:
                raise Refused(
                    f"{f['path']}: {offset} of {f['bytes']} bytes arrived, or they differ from the "
                    "service's SHA-256 (the file changed, or the transfer was damaged)"
                )
            written.append(target)
        return written


def _client(args: argparse.Namespace) -> ServiceClient:
    return ServiceClient(args.to, args.identity, args.secure)


def _run(prog: str, args: argparse.Namespace, body: Any) -> int:
    try:
        with _client(args) as c:
            return int(body(c))
    except ConfigError as exc:
        print(f"bench {prog}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Refused as exc:
        print(f"bench {prog}: refused: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Unreachable as exc:
        print(f"bench {prog}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_RUN


def cmd_submit(args: argparse.Namespace) -> int:
    path = Path(args.scenario)
    toml = None
    name = args.scenario
    if path.suffix == ".toml" or path.exists():
        try:
            toml = path.read_text(encoding="utf-8")
        except OSError as exc:
            print(f"bench submit: error: {path}: {exc.strerror}", file=sys.stderr)
            return EXIT_BAD_INPUT
        name = path.name
    try:
        spec = JobSpec.from_json(
            {
                "scenario": name,
                **({"scenario_toml": toml} if toml is not None else {}),
                "overrides": list(args.overrides),
                "overlays": list(args.overlays),
                **({"seed": args.seed} if args.seed is not None else {}),
                "target": args.target,
                **({"controller": args.controller} if args.controller else {}),
                "realtime": bool(args.realtime),
                "record": not args.no_record,
            }
        )
    except JobError as exc:
        print(f"bench submit: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT

    def body(c: ServiceClient) -> int:
        events = _JobEvents(c) if args.wait else None
        answer = c.ask("submit", {"job": spec.to_json()})
        job = int(answer["job"])
        print(
            f"job {job} queued ({answer['ahead']} ahead), controller {answer['controller']}", file=sys.stderr
        )
        if "remote" in answer:
            print(
                f"fly it with your controller node: {remote_node_command(args, answer['remote'])}",
                file=sys.stderr,
            )
        if events is None:
            if args.json:
                print(json.dumps(answer))
            return EXIT_OK
        return _wait(c, job, events, args.json)

    return _run("submit", args, body)


def remote_node_command(args: argparse.Namespace, remote: dict[str, str]) -> str:
    """The ``bench node controller`` line that flies a ``--controller remote`` job from here."""
    argv = ["bench", "node", "controller", "--connect", args.to]
    argv += ["--secure", args.secure] if args.secure else []
    argv += ["--node", remote["node"], "--vehicle", remote["vehicle"], "--scenario", args.scenario]
    argv += [a for name in args.overlays for a in ("--overlay", name)]
    argv += [a for ov in args.overrides for a in ("--set", ov)]
    argv += ["--seed", str(args.seed)] if args.seed is not None else []
    argv += ["--mode", "realtime"] if args.realtime or args.target != "sim" else []
    return shlex.join([*argv, "--controller", "LAW"])


class _JobEvents:
    """Prints the job's state changes and log lines (``benchsvc/<me>/job/*``) on stderr."""

    def __init__(self, c: ServiceClient) -> None:
        self.job: int | None = None
        self.early: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._sub = c.session.declare_subscriber(job_events_key(c.identity, "*"), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        try:
            ev = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            if self.job is None:
                self.early.append(ev)
                return
        self._show(ev)

    def _show(self, ev: dict[str, Any]) -> None:
        if ev.get("job") != self.job:
            return
        if "line" in ev:
            print(f"  [job {self.job}] {ev['line']}", file=sys.stderr, flush=True)
        else:
            note = ev.get("note") or ev.get("reason") or ""
            print(
                f"job {self.job}: {ev.get('state')}" + (f" ({note})" if note else ""),
                file=sys.stderr,
                flush=True,
            )

    def follow(self, job: int) -> None:
        with self._lock:
            self.job = job
            early, self.early = self.early, []
        for ev in early:
            self._show(ev)

    def close(self) -> None:
        undeclare(self._sub)


def _wait(c: ServiceClient, job: int, events: _JobEvents, as_json: bool) -> int:
    events.follow(job)
    try:
        while True:
            status = c.ask("status", {"job": job})
            if status["state"] in TERMINAL:
                break
            time.sleep(POLL_S)
    finally:
        events.close()
    res = c.ask("result", {"job": job})
    result = res["result"]
    state = res["status"]["state"]
    if as_json:
        print(json.dumps(result if result is not None else {"job": res["status"]}))
    else:
        _print_status(res["status"], result)
    return EXIT_OK if state == "completed" else EXIT_BAD_RUN


def _print_status(status: dict[str, Any], result: dict[str, Any] | None) -> None:
    line = f"job {status['job']} {status['state']}"
    if status.get("prompt"):
        line += f", waiting for the operator: {status['prompt']['step']}: {status['prompt']['text']}"
    if status.get("exit_reason") and status["exit_reason"] != status["state"]:
        line += f": {status['exit_reason']}"
    if status.get("reason"):
        line += f" ({status['reason']})"
    print(line)
    if result:
        for axis, m in (result.get("metrics") or {}).items():
            print(f"  {axis:6s} " + "  ".join(f"{k} {v:.4g}" for k, v in m.items() if isinstance(v, float)))


def cmd_jobs(args: argparse.Namespace) -> int:
    def body(c: ServiceClient) -> int:
        if args.info:
            info = c.ask("info")
            if args.json:
                print(json.dumps(info))
                return EXIT_OK
            where = ", ".join(info["listen"])
            print(f"{info['service']} {info['version']} at {where}: {info['workers']} simulation workers")
            for name, t in info["targets"].items():
                how = "emulated" if t["emulated"] else ("real link" if t["hardware"] else "simulation")
                busy = f", flying job {t['busy_with']}" if t.get("busy_with") else ""
                print(f"  target {name:7s} {t['noun']} ({how}; commands {t['command']}){busy}")
            print("  jobs: " + ", ".join(f"{k} {v}" for k, v in info["jobs"].items() if v))
            print(f"  laws: {', '.join(info['controllers'])}")
            print(f"  scenarios: {len(info['scenarios'])} shipped (bench scenarios)")
            return EXIT_OK
        answer = c.ask("jobs", {})
        if args.json:
            print(json.dumps(answer))
            return EXIT_OK
        print(f"{'job':>5}  {'owner':12s} {'state':17s} {'target':7s} {'scenario':28s} controller")
        for j in answer["jobs"]:
            print(f"{j['job']:>5}  {j['owner']:12s} {j['state']:17s} {j['target']:7s} {j['scenario']:28s} "
                  f"{j['controller'] or '-'}")  # fmt: skip
        return EXIT_OK

    return _run("jobs", args, body)


def cmd_result(args: argparse.Namespace) -> int:
    def body(c: ServiceClient) -> int:
        res = c.ask("result", {"job": args.job})
        if args.download:
            into = Path(args.download) / f"job-{args.job}"
            files = c.download(args.job, res["files"], into)
            print(f"{len(files)} files of job {args.job} in {into}", file=sys.stderr)
        if args.json:
            print(json.dumps(res))
        else:
            _print_status(res["status"], res["result"])
        return EXIT_OK if res["status"]["state"] == "completed" else EXIT_BAD_RUN

    return _run("result", args, body)


def cmd_cancel(args: argparse.Namespace) -> int:
    def body(c: ServiceClient) -> int:
        answer = c.ask("cancel", {"job": args.job})
        state = answer["state"]
        t_end = time.monotonic() + args.timeout_s
        while state not in TERMINAL and time.monotonic() < t_end:
            time.sleep(0.5)
            state = c.ask("status", {"job": args.job})["state"]
        print(f"job {args.job}: {state}")
        return EXIT_OK if state == "cancelled" else EXIT_BAD_RUN

    return _run("cancel", args, body)


def cmd_confirm(args: argparse.Namespace) -> int:
    def body(c: ServiceClient) -> int:
        answer = c.ask("confirm", {"job": args.job, **({"step": args.step} if args.step else {})})
        print(f"job {args.job}: {answer['step']} confirmed by {answer['confirmed_by']}")
        return EXIT_OK

    return _run("confirm", args, body)


def cmd_arm_job(args: argparse.Namespace) -> int:
    def body(c: ServiceClient) -> int:
        answer = c.ask("arm", {"job": args.job})
        print(f"job {args.job}: armed by {answer['armed_by']}, {answer['state']}")
        return EXIT_OK

    return _run("arm", args, body)

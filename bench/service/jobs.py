"""A job of ``bench serve``: checked as ``bench up`` would check it, then run as that ``bench up``.

A job runs as one ``bench up ... --json`` child process in the job's directory, on its own loopback
Zenoh mesh (so simulation jobs run side by side without sharing a key), with the same runner and
nodes as a user's ``bench up``. Its standard output is the result (``result.json``, the object
``bench up --json`` prints: ``bench run``'s plus ``loop``), its standard error the log. The child
dies with the service (``PR_SET_PDEATHSIG``: SIGTERM, which ``bench up`` turns into stopping its
nodes, so the plant safes its target); a cancel sends it the same SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from bench.children import die_with_parent
from bench.output import UsageError, controller_from_args, scenario_from_args
from bus.config import parse_endpoint
from bus.jobs import REMOTE, JobError, JobSpec
from bus.topics import NAME_PATTERN
from scenarios.model import SCENARIO_DIR, Scenario
from scenarios.schema import SchemaError
from targets.registry import target_entry


@dataclass(frozen=True, slots=True)
class RemoteLink:
    """How a ``remote`` job's nodes join the service's router: its endpoint on this host and the
    secure directory whose plant, recorder and operator identities they use."""

    endpoint: str
    secure_dir: str | None

    @classmethod
    def from_listen(cls, listen: str, secure_dir: str | None) -> RemoteLink:
        ep = parse_endpoint(listen)
        host = "127.0.0.1" if ep.host in ("0.0.0.0", "::", "localhost") else ep.host
        host = f"[{host}]" if ":" in host else host
        return cls(f"{ep.proto}/{host}:{ep.port}", secure_dir)


#: The bench's own node identities (``bench secure init``): never a remote job's owner, whose name
#: becomes the controller node's (a job of 'plant' would clash with its own plant node).
BENCH_NODE_IDENTITIES = frozenset({"router", "plant", "controller", "recorder"})

#: [s] How long a ``remote`` job waits for the submitter's controller node to announce itself.
REMOTE_READY_S = 300.0


@dataclass(frozen=True, slots=True)
class CheckedJob:
    """A job the service accepted: the scenario file it flies and the law's label."""

    spec: JobSpec
    scenario_file: str
    scenario: Scenario
    controller: str
    hardware: bool


def scenario_source(spec: JobSpec, incoming: Path) -> str:
    """The name or file ``bench up`` is given: a shipped name, or the submitted text written to
    ``incoming/<name>.toml`` (a relative ``base`` then resolves among the shipped scenarios)."""
    if spec.scenario_toml is None:
        return spec.scenario
    incoming.mkdir(parents=True, exist_ok=True)
    name = spec.scenario.removesuffix(".toml")
    path = incoming / f"{name}.toml"
    path.write_text(spec.scenario_toml, encoding="utf-8")
    return str(path)


def check(spec: JobSpec, scenario_file: str) -> CheckedJob:
    """Load the scenario with the job's layers and check the law and target, as ``bench up`` does.

    Raises
    ------
    JobError
        What ``bench up`` would exit 2 for, with the file and key it names.
    """
    _shipped_or_plain(spec)
    args = _namespace(spec, scenario_file)
    try:
        scenario = scenario_from_args(args)
        law = spec.controller or scenario.controller
        if any(c in law for c in ":/\\") or law.endswith(".py"):
            raise JobError(
                f"controller {law!r}: a plug-in file would run on the host; install it there (an entry "
                "point, docs/plugins.md) and name it, or fly it yourself with --controller remote"
            )
        # a remote controller's law is loaded (and checked) on the submitter's machine
        controller = REMOTE if spec.controller == REMOTE else controller_from_args(args, scenario)
    except (SchemaError, UsageError) as exc:
        shown = str(exc).replace(str(Path(scenario_file).parent) + "/", "")
        raise JobError(shown) from None
    entry = target_entry(spec.target)
    problem = entry.problem(scenario, realtime=True if entry.hardware else spec.realtime)
    if problem is not None:
        raise JobError(problem)
    return CheckedJob(spec, scenario_file, scenario, controller, entry.hardware)


def _shipped_or_plain(spec: JobSpec) -> None:
    """A named scenario must be a shipped one; a submitted file may build only on shipped layers
    (its ``base`` and ``overlays`` are names, never paths on the host)."""
    if spec.scenario_toml is None:
        if spec.scenario.endswith(".toml") or not (SCENARIO_DIR / f"{spec.scenario}.toml").is_file():
            raise JobError(
                f"job: key 'scenario': {spec.scenario!r} is not a shipped scenario (`bench scenarios`)"
            )
        return
    try:
        doc = tomllib.loads(spec.scenario_toml)
    except tomllib.TOMLDecodeError as exc:
        raise JobError(f"{spec.scenario}: not TOML ({exc})") from None
    names = [doc.get("base")] + list(doc.get("overlays") or [])
    for name in (n for n in names if n is not None):
        if not isinstance(name, str) or re.fullmatch(NAME_PATTERN, name) is None:
            raise JobError(
                f"{spec.scenario}: key 'base'/'overlays': {name!r} must name a shipped layer, not a path"
            )


def _namespace(spec: JobSpec, scenario_file: str) -> argparse.Namespace:
    return argparse.Namespace(
        scenario=scenario_file,
        overrides=list(spec.overrides),
        overlays=list(spec.overlays),
        seed=spec.seed,
        gains=None,
        controller=spec.controller,
        target=spec.target,
    )


def up_argv(
    job: CheckedJob,
    out: Path,
    *,
    owner: str,
    link: RemoteLink | None,
    mavlink: str | None = None,
    armed_by: str | None = None,
) -> list[str]:
    """The ``bench up`` command line of ``job``. Hardware: emulated (``--emulate`` is its arming), or
    the real link ``mavlink`` with ``--arm --confirmed-by`` the operator who armed it.

    A ``remote`` job joins the service's router (``link``): its vehicle and its controller node are
    both named after the owner, whose identity alone may answer there (``bus.config.bench_acl``)."""
    s = job.spec
    argv = [sys.executable, "-m", "bench.cli", "up", job.scenario_file, "--json", "--out", str(out)]
    argv += ["--target", s.target, "--controller", job.controller]
    if job.controller == REMOTE:
        if link is None:
            raise JobError("a remote controller needs the service's router endpoint")
        argv += ["--connect", link.endpoint, *(["--secure", link.secure_dir] if link.secure_dir else [])]
        argv += ["--remote", "controller", "--controller-node", owner, "--vehicle", owner]
        argv += ["--ready-timeout-s", f"{REMOTE_READY_S:g}"]
    argv += [a for name in s.overlays for a in ("--overlay", name)]
    argv += [a for ov in s.overrides for a in ("--set", ov)]
    if s.seed is not None:
        argv += ["--seed", str(s.seed)]
    if not s.record:
        argv += ["--no-recorder"]
    if job.hardware and mavlink is not None:
        if armed_by is None:
            raise JobError("a real hardware job needs the operator's confirmation")
        argv += ["--mavlink", mavlink, "--arm", "--confirmed-by", armed_by]
    elif job.hardware:
        argv += ["--emulate"]
    elif s.realtime:
        argv += ["--realtime"]
    return argv


class JobProcess:
    """The running ``bench up`` of one job."""

    def __init__(self, argv: list[str], job_dir: Path, *, operator_input: bool = False) -> None:
        job_dir.mkdir(parents=True, exist_ok=True)
        self.result_path = job_dir / "result.json"
        self.log_path = job_dir / "log.txt"
        self._out = self.result_path.open("wb")
        env = dict(os.environ)
        env["PYTHONUNBUFFERED"] = "1"
        self.proc = subprocess.Popen(
            argv,
            stdout=self._out,
            stderr=subprocess.PIPE,
            stdin=subprocess.PIPE if operator_input else subprocess.DEVNULL,
            preexec_fn=die_with_parent,
            env=env,
            cwd=job_dir,
        )

    def lines(self) -> Iterator[str]:
        """The log's lines as they come (until the process closes it), each appended to ``log.txt``."""
        assert self.proc.stderr is not None
        with self.log_path.open("ab") as log:
            for raw in self.proc.stderr:
                log.write(raw)
                log.flush()
                yield raw.decode("utf-8", "replace").rstrip("\n")

    def send_line(self, text: str) -> bool:
        """One line on the job's stdin (an operator step's confirmation); False if it is closed."""
        if self.proc.stdin is None:
            return False
        try:
            self.proc.stdin.write(text.encode("ascii", "replace") + b"\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, ValueError):
            return False
        return True

    def terminate(self) -> None:
        """SIGTERM: ``bench up`` stops its nodes (the plant safes its target) and exits."""
        if self.proc.poll() is None:
            try:
                os.kill(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass

    def wait(self) -> int:
        rc = self.proc.wait()
        self._out.close()
        return rc

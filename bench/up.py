"""`bench up`: launch plant, controller and recorder as separate processes over Zenoh, run, tear down.

``bench up SCENARIO [--target sim] [--realtime] [--view [web|native]] [--controller C] [--seed N]
[--set k=v] [--out DIR] [--json]``:

1. opens its own loopback Zenoh peer (the rendezvous: every node connects to it; gossip makes the
   peers a full mesh, so state and commands go plant <-> controller directly);
2. starts ``python -m nodes.plant``, ``python -m nodes.controller`` and ``python -m nodes.recorder``
   with this interpreter (each in its own process group, killed if ``bench up`` dies);
3. polls each node's ready queryable (``bench/<vehicle>/ready/<node>``) until all answer
   accepted, or names the node that never came up;
4. arms and starts the plant (control queries); waits for it to finish the run;
5. stops controller and recorder (STOP), then SIGTERM, then SIGKILL after a timeout;
6. prints the summary of ``bench run`` (``--json``: the same object plus ``loop``).

``bench node plant|controller|recorder ARGS...`` runs one node in the foreground.
The functions the lead's ``bench/cli.py`` registers: :func:`add_up_parser`, :func:`add_node_parser`,
:func:`cmd_up`, :func:`cmd_node`. Standalone: ``python -m bench.up up hover_smoke``.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

from bench.children import die_with_parent
from bench.output import (
    EXIT_BAD_INPUT,
    EXIT_BAD_RUN,
    EXIT_OK,
    UsageError,
    controller_from_args,
    emit_json,
    law_spec,
    outcome_json,
    print_summary,
    scenario_from_args,
)
from bench.up_args import add_node_parser, add_up_parser
from bus import (
    ControlReplyMsg,
    ControlVerb,
    EventMsg,
    HealthMsg,
    OutcomeMsg,
    RejectCounter,
    VehicleTopics,
    decode_as,
)
from bus.config import connect_config
from bus.errors import BusError, ConfigError, NobodyListening
from bus.jobs import OPERATOR_PROMPT
from bus.ports import free_port
from nodes.plant import outcome_from_record
from nodes.transport import (
    PeerWatch,
    control,
    ready_fields,
    request,
    session_config,
    subscribe,
    undeclare,
    write_json,
    zenoh_config,
)
from scenarios.model import scenario_digest
from scenarios.schema import SchemaError
from targets.emulate import STREAMING as EMULATOR_STREAMING
from targets.registry import TargetEntry, target_entry


class NodeNeverReady(RuntimeError):
    """A node did not answer its ready query in time (or its process died first)."""


def cmd_node(args: argparse.Namespace) -> int:
    """Run one node with its own argument list."""
    # each node imports its own stack (the recorder rerun, the controller the law kernels)
    # lazy: `bench up` starts them as processes and so pays for none of it (0.5 s of its start-up)
    from nodes import controller, plant, recorder

    clis = {"plant": plant.cli, "controller": controller.cli, "recorder": recorder.cli}
    return int(clis[args.kind](list(args.node_args)))


# ----------------------------------------------------------------------------- processes
class NodeProcess:
    """One node's subprocess with its log file."""

    def __init__(self, name: str, argv: list[str], log: Path) -> None:
        self.name, self.log = name, log
        log.parent.mkdir(parents=True, exist_ok=True)
        self._fh = log.open("wb")
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        self.proc = subprocess.Popen(
            [sys.executable, *argv],
            stdout=self._fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            preexec_fn=die_with_parent,
            env=env,
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_for_line(self, text: str, timeout_s: float) -> bool:
        """Until a line of the log contains ``text`` (True), the process exits or ``timeout_s``."""
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            with contextlib.suppress(OSError):
                if text in self.log.read_text(errors="replace"):
                    return True
            if not self.alive():
                return False
            time.sleep(0.05)
        return False

    def tail(self, n: int = 12) -> str:
        try:
            lines = self.log.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])

    def stop(self, grace_s: float = 5.0, term_s: float = 3.0) -> int:
        """Wait ``grace_s`` for a clean exit, then SIGTERM the group, then SIGKILL it."""
        try:
            return self.proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            pass
        for sig, wait in ((signal.SIGTERM, term_s), (signal.SIGKILL, 5.0)):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, sig)
            try:
                return self.proc.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        return self.proc.wait()

    def close(self) -> None:
        self._fh.close()


def wait_ready(
    session: Any,
    vehicle: str,
    procs: dict[str, NodeProcess],
    timeout_s: float,
    *,
    remote: Sequence[str] = (),
    digest: str | None = None,
    start_hint: str = "",
) -> dict[str, Any]:
    """Poll every node's ready queryable until accepted; raise :class:`NodeNeverReady` naming the node.

    ``procs`` are the nodes this process started (a dead one is reported at once, with its log);
    ``remote`` the nodes running on other hosts, which must also announce ``digest`` (the
    scenario they loaded); ``start_hint`` tells how to start a missing one. Uses control
    queries (``nodes.transport.request``), never sleeps as a handshake: a short pause between
    polls only spaces the queries.
    """

    topics = VehicleTopics(vehicle)
    names = [*procs, *remote]
    replies: dict[str, Any] = {}
    t_end = time.monotonic() + timeout_s
    last: dict[str, str] = {n: "nobody listening" for n in names}
    while len(replies) < len(names):
        for name in names:
            if name in replies:
                continue
            p = procs.get(name)
            if p is not None and not p.alive():
                raise NodeNeverReady(
                    f"node '{name}' exited (code {p.proc.returncode}) before it was ready; "
                    f"log {p.log}:\n{p.tail()}"
                )
            try:
                r = request(session, topics.ready(name), b"", 0.5)
                if r[0].ok is not None:
                    rep = decode_as(r[0].ok.payload.to_bytes(), ControlReplyMsg)
                    got = ready_fields(rep.message).get("scenario")
                    if not rep.accepted:
                        last[name] = f"state {rep.state.name}"
                    elif p is None and got != digest:
                        last[name] = f"it loaded another scenario (digest {got}, here {digest})"
                    else:
                        replies[name] = rep
            except BusError as exc:
                last[name] = type(exc).__name__ + ": " + str(exc)
        if time.monotonic() > t_end:
            raise NodeNeverReady(
                "; ".join(
                    f"node '{n}' never came up within {timeout_s:g} s ({last[n]}); log {procs[n].log}"
                    if n in procs
                    else f"remote node '{n}' did not announce itself within {timeout_s:g} s ({last[n]}); "
                    + start_hint.format(node=n)
                    for n in names
                    if n not in replies
                )
            )
        if len(replies) < len(names):
            time.sleep(0.05)
    return replies


def _control(session: Any, vehicle: str, node: str, verb: Any) -> tuple[bool, str]:

    try:
        rep = control(session, VehicleTopics(vehicle).ctl(node), verb, requester="operator", timeout_s=2.0)
    except NobodyListening:
        return False, f"{node}: nobody listening"
    except BusError as exc:
        return False, f"{node}: {exc}"
    return rep.accepted, rep.message


def remote_label(args: argparse.Namespace, scenario: Any) -> str:
    """The name a remote controller's runs are reported under: ``--controller`` (or the scenario's),
    a label only: the law is loaded, or written in another language, on the controller's host."""
    label = str(args.controller or scenario.controller)
    if not re.fullmatch(r"[a-z0-9][a-z0-9_.-]{0,39}", label):
        raise UsageError(
            f"--controller {label!r}: with --remote controller it is the law's label in the reports "
            "(1-40 of a-z, 0-9, '_', '.', '-'); the law itself is loaded on the controller's host"
        )
    return label


def cmd_up(args: argparse.Namespace) -> int:
    """Launch, run and tear down one scenario over Zenoh (see the module docstring)."""

    try:
        scenario = scenario_from_args(args)
        # a remote controller's law runs (and is checked) on its own host, maybe not in Python
        name = (
            remote_label(args, scenario)
            if "controller" in args.remote
            else controller_from_args(args, scenario)
        )
    except (SchemaError, UsageError) as exc:
        print(f"bench up: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    entry = target_entry(args.target)
    hardware = entry.hardware
    if hardware:
        problem = _hardware_problem(args, scenario, entry)
        if problem is not None:
            print(f"bench up: error: {problem}", file=sys.stderr)
            return EXIT_BAD_INPUT
    if not entry.lockstep:
        args.realtime = True  # only the wall clock paces real hardware
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-{name}-up"
    out.mkdir(parents=True, exist_ok=True)
    mode = "realtime" if args.realtime else "lockstep"
    if args.remote and not args.connect:
        print("bench up: error: --remote needs --connect (the router the remote nodes join)", file=sys.stderr)
        return EXIT_BAD_INPUT
    if "plant" in args.remote and args.emulate:
        print(
            "bench up: error: --emulate with --remote plant: the emulator runs next to the plant "
            "(start `python -m targets.emulate` on the plant's host, its URL to the plant's --mavlink)",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    try:
        # this process is the operator; every node joins the router (--connect) or the local mesh
        operator_conf = (
            zenoh_config(connect_config(args.connect, secure_dir=args.secure, identity="operator"))
            if args.connect
            else None
        )
    except ConfigError as exc:
        print(f"bench up: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    hub = free_port()  # each reserved until this process exits (bus/ports.py)

    def link() -> list[str]:
        if args.connect:
            return ["--connect", args.connect] + (["--secure", args.secure] if args.secure else [])
        return ["--zenoh", f"{free_port()}:{hub}"]

    common = ["--scenario", args.scenario, "--vehicle", args.vehicle, "--mode", mode]
    # the controller node's name, also its identity under --secure (a lab user's own, bench serve)
    ctl_node = args.controller_node
    role_node = {"plant": "plant", "controller": ctl_node, "recorder": "recorder"}
    if args.gains:
        common += ["--gains", str(Path(args.gains).resolve())]
    for name in args.overlays:
        common += ["--overlay", str(Path(name).resolve()) if name.endswith(".toml") else name]
    for ov in args.overrides:
        common += ["--set", ov]
    if args.seed is not None:
        common += ["--seed", str(args.seed)]
    plant_argv = [
        "-m",
        "nodes.plant",
        *common,
        *link(),
        "--controller",
        name,
        "--out",
        str(out),
        "--peers",
        ctl_node if args.no_recorder else f"{ctl_node},recorder",
    ]
    if args.watchdog_s is not None:
        plant_argv += ["--watchdog-s", str(args.watchdog_s)]
    if args.max_state_age_s is not None:
        plant_argv += ["--max-state-age-s", str(args.max_state_age_s)]
    if args.hold_s is not None:
        plant_argv += ["--hold-s", str(args.hold_s)]
    emulator_argv: list[str] | None = None
    if hardware:
        url = args.mavlink
        if args.emulate:
            udp = free_port()  # free for UDP too
            assert entry.emulator_url is not None
            url = entry.emulator_url(udp)
            emulator_argv = ["-m", "targets.emulate", "--scenario", args.scenario]
            emulator_argv += [a for name in args.overlays for a in ("--overlay", name)]
            emulator_argv += [a for ov in args.overrides for a in ("--set", ov)]
            if args.seed is not None:
                emulator_argv += ["--seed", str(args.seed)]
            emulator_argv += ["--port", str(udp)]
            emulator_argv += [a for f in args.emulator_fault for a in ("--fault", f)]
        plant_argv += ["--target", args.target, "--mavlink", url, "--baud", str(args.baud)]
        if args.emulate:
            plant_argv += ["--emulated", "--arm"]  # emulation: --emulate is the arming flag
        elif args.arm:
            plant_argv += ["--arm"]  # confirmed on the TTY below, before anything starts
        if args.failsafe_land:
            plant_argv += ["--failsafe-land"]
    argvs = {
        "plant": plant_argv,
        ctl_node: [
            "-m",
            "nodes.controller",
            *common,
            *link(),
            "--node",
            ctl_node,
            "--controller",
            # a plug-in file's absolute path: the node loads the same law (a remote one: its own)
            name if "controller" in args.remote else law_spec(name),
        ],
    }
    if not args.no_recorder:
        argvs["recorder"] = [
            "-m",
            "nodes.recorder",
            *common,
            *link(),
            "--controller",
            name,
            "--out",
            str(out / "recorder"),
        ]
        if args.view:
            argvs["recorder"] += ["--view", args.view]
    for f in ("plant_outcome.json", "plant_error.json"):
        with contextlib.suppress(FileNotFoundError):
            (out / f).unlink()
    if hardware and not args.emulate and args.confirmed_by:
        print(
            f"bench up: arming confirmed by {args.confirmed_by} through bench serve",
            file=sys.stderr,
            flush=True,
        )
    elif hardware and not args.emulate and not _confirm_arm(args):
        print("bench up: not armed (no typed 'yes'); nothing started", file=sys.stderr)
        return EXIT_BAD_RUN

    remote_nodes = [role_node[r] for r in args.remote]
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    procs: dict[str, NodeProcess] = {}
    emulator: NodeProcess | None = None
    failed_early = False
    interrupted = False
    health: dict[str, HealthMsg] = {}
    notes: list[str] = []

    try:
        with zenoh.open(operator_conf if operator_conf is not None else session_config(str(hub))) as session:
            sub = subscribe(
                session,
                f"bench/{args.vehicle}/health/*",
                HealthMsg,
                lambda _k, m: health.__setitem__(m.node, m),
                RejectCounter("bench-up"),
            )
            prompts = _OperatorPrompts(session, args.vehicle) if hardware and not args.emulate else None
            remote_plant = _RemotePlant(session, args.vehicle, out) if "plant" in args.remote else None
            if emulator_argv is not None:
                emulator = NodeProcess("emulator", emulator_argv, out / "logs" / "emulator.log")
                # the plant's link times out on a silent emulator: start it once the emulator
                # streams (its physics' first JIT load, on a fresh install, takes tens of seconds)
                if not emulator.wait_for_line(EMULATOR_STREAMING, args.ready_timeout_s):
                    why = (
                        f"did not start streaming within {args.ready_timeout_s:g} s"
                        if emulator.alive()
                        else f"exited (code {emulator.proc.returncode}) before it streamed"
                    )
                    print(
                        f"bench up: error: the emulator {why}; log {emulator.log}:\n{emulator.tail()}",
                        file=sys.stderr,
                    )
                    failed_early = True
                    return EXIT_BAD_RUN
            for node, argv in argvs.items():
                if node not in remote_nodes:
                    procs[node] = NodeProcess(node, argv, out / "logs" / f"{node}.log")
            try:
                hint = (
                    f"start it with `bench node {{node}} --connect {args.connect} --secure DIR "
                    f"--scenario {scenario.name} ...` (same --set / --seed)"
                )
                wait_ready(
                    session,
                    args.vehicle,
                    procs,
                    args.ready_timeout_s,
                    remote=remote_nodes,
                    digest=scenario_digest(scenario),
                    start_hint=hint,
                )
            except NodeNeverReady as exc:
                print(f"bench up: error: {exc}", file=sys.stderr)
                failed_early = True  # nothing ran: no clean shutdown to wait for
                return EXIT_BAD_RUN
            if "recorder" in procs:
                _print_view_url(procs["recorder"])
            for verb in (ControlVerb.ARM, ControlVerb.START):
                ok, why = _control(session, args.vehicle, "plant", verb)
                if not ok:
                    print(f"bench up: error: plant refused {verb.name}: {why}", file=sys.stderr)
                    return EXIT_BAD_RUN
            limit = scenario.duration_s * (3.0 if args.realtime else 50.0) + 120.0
            if remote_plant is not None:
                why_not = remote_plant.wait(limit)
                if why_not is not None:
                    notes.append(why_not)
                    _control(session, args.vehicle, "plant", ControlVerb.STOP)
                remote_plant.close()
            else:
                why_not = _wait_plant(procs["plant"], out / "plant_outcome.json", limit)
                if why_not is not None:
                    notes.append(why_not)
                    _control(session, args.vehicle, "plant", ControlVerb.STOP)
            for node in (ctl_node, "recorder"):
                if node in procs and procs[node].alive():
                    ok, why = _control(session, args.vehicle, node, ControlVerb.STOP)
                    # nobody listening: the node saw the exit event and is finishing on its own
                    if not ok and not why.endswith("nobody listening"):
                        notes.append(f"stop {why}")
            time.sleep(0.0)
            if prompts is not None:
                prompts.close()
            del sub
    except KeyboardInterrupt:
        print("bench up: interrupted; stopping the nodes", file=sys.stderr)
        interrupted = True
        # the plant's SIGTERM handler disarms / takes the vehicle back; the recorder's closes its
        # recording (and its viewer) before it exits. Hardware: the plant first, alone, so it
        # disarms on its own terms rather than tripping its watchdog on a controller gone first.
        plant = procs.get("plant")
        if hardware and plant is not None and plant.alive():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(plant.proc.pid, signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                plant.proc.wait(_STOP_GRACE_S[("plant", True)])
        for p in procs.values():  # the simulation's nodes: every one at once
            if p.alive():
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.proc.pid, signal.SIGTERM)
        return 130
    finally:
        old_int = _defer_interrupts()
        _stop_nodes(procs, emulator, hardware=hardware, failed_early=failed_early, interrupted=interrupted)
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
    rc = _report(args, scenario, out, procs, health, notes, outcome_json, print_summary, emit_json)
    if args.view and not args.json:
        _view_after_the_run(out / "recorder", args.view)
    return rc


def _view_after_the_run(recording: Path, mode: str) -> None:
    """The live viewer went with the recorder: at a terminal, serve the finished recording until
    Ctrl-C so the dashboard can still be looked at; elsewhere say how to open it again."""
    again = f"bench view {recording}"
    if not (sys.stdin.isatty() and (recording / "run.rrd").exists()):
        print(f"the live view ended with the run; look at it again with `{again}`", flush=True)
        return
    # lazy: the viewer (rerun) only when there is a recording to serve
    from dashboards.view import view

    handle = view([recording], mode="web" if mode == "web" else "native", block=False)
    try:
        print(
            f"the run is over; its recording is served at {handle.url or '(native window)'} (Ctrl-C to stop)"
        )
        handle.wait(None)
    except KeyboardInterrupt:
        pass
    finally:
        handle.stop()


#: [s, wall] How long a plant node that wrote its outcome may take to exit: its hardware side
#: closes within 15 s (the flight adapter 10 s, its loop thread 5 s) and its session within 10 s.
#: Past that it hangs (a thread it cannot join): it is terminated, and the run says so.
_AFTER_OUTCOME_S = 30.0


def _wait_plant(plant: NodeProcess, outcome: Path, limit_s: float) -> str | None:
    """Wait for the local plant node to exit; why not (a note for the run), or None.

    A plant still running ``limit_s`` after START did not finish its run (bench up then sends it
    STOP); one still running :data:`_AFTER_OUTCOME_S` after it wrote ``outcome`` finished its run
    but hangs on its way out, and is terminated here (SIGTERM, then SIGKILL) instead of holding the
    whole run until ``limit_s``."""
    t_end = time.monotonic() + limit_s
    written_at: float | None = None
    while True:
        try:
            plant.proc.wait(0.2)
            return None
        except subprocess.TimeoutExpired:
            pass
        now = time.monotonic()
        if written_at is None and outcome.exists():
            written_at = now
        if written_at is not None and now - written_at > _AFTER_OUTCOME_S:
            rc = plant.stop(grace_s=0.0)
            return (
                f"the plant wrote its outcome but had not exited {_AFTER_OUTCOME_S:.0f} s later: "
                f"terminated (exit code {rc}; its log: {plant.log})"
            )
        if now >= t_end:
            return f"plant did not finish within {limit_s:.0f} s; stopped"


#: [s, wall] How long a node may take to finish after the run before it is terminated. The
#: recorder writes the recording's tail and footer at a lower priority (RECORDER_NICE) and its
#: Rerun flush alone may take up to 30 s on a loaded machine: terminating it earlier loses data.
#: A hardware plant lands and disarms first.
_STOP_GRACE_S = {("recorder", False): 60.0, ("recorder", True): 60.0, ("plant", True): 30.0}


#: [s, wall] After Ctrl-C, how long the simulation's nodes together get to close (they were
#: sent SIGTERM at once; the recorder closes its recording and viewer): then SIGTERM, SIGKILL.
_INTERRUPT_GRACE_S = 3.0


def _grace_s(node: str, hardware: bool, failed_early: bool, interrupted: bool, t_stop: float) -> float:
    """How long ``node`` may take to finish on its own before it is terminated."""
    if failed_early:
        return 0.5  # nothing ran: no clean shutdown to wait for
    if interrupted and not (hardware and node == "plant"):  # a hardware plant lands and disarms first
        return max(0.0, t_stop + _INTERRUPT_GRACE_S - time.monotonic())
    return _STOP_GRACE_S.get((node, hardware), 10.0)


def _raise_interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def _defer_interrupts() -> Any:
    """From here on SIGTERM and Ctrl-C only say that the nodes are being stopped; returns the
    SIGINT handler to restore.

    A service's cancel that lands just after the run ended used to raise in the middle of the
    stop loop: the nodes after it were never stopped, the emulator never closed, and the log
    ended in a traceback. Every wait below is bounded (then SIGTERM, then SIGKILL)."""

    def stopping(*_: object) -> None:
        print("bench up: already stopping the nodes (each within its grace, then SIGKILL)", file=sys.stderr)

    signal.signal(signal.SIGTERM, stopping)
    return signal.signal(signal.SIGINT, stopping)


def _stop_nodes(
    procs: dict[str, NodeProcess],
    emulator: NodeProcess | None,
    *,
    hardware: bool,
    failed_early: bool,
    interrupted: bool,
) -> None:
    """Let every node finish within its grace (then SIGTERM, SIGKILL); the emulator goes last."""
    t_stop = time.monotonic()
    for p in procs.values():
        p.stop(
            grace_s=_grace_s(p.name, hardware, failed_early, interrupted, t_stop),
            term_s=1.0 if interrupted else 3.0,
        )
        p.close()
    if emulator is not None:  # last: the plant's disarm must reach it
        emulator.stop(grace_s=0.0)
        emulator.close()


def _hardware_problem(args: argparse.Namespace, scenario: Any, entry: TargetEntry) -> str | None:
    """Why ``--target rig|flight`` cannot run as asked (None if it can)."""
    problem = entry.problem(scenario, realtime=True)
    if problem is not None:
        return problem
    if args.emulate and args.mavlink:
        return "--emulate and --mavlink exclude each other (the emulator gets its own loopback port)"
    if args.confirmed_by and (args.emulate or not args.arm):
        return "--confirmed-by is the operator's confirmation of --arm on real hardware (bench serve)"
    if not args.emulate:
        if not args.mavlink:
            return f"--target {args.target} needs --mavlink URL (or --emulate)"
        if not args.arm:
            return "real hardware needs --arm (and a typed confirmation) to arm"
        if args.emulator_fault:
            return "--emulator-fault needs --emulate"
    elif args.emulator_fault and not entry.emulator_faults:
        return f"--emulator-fault: the {entry.name} emulator injects no faults"
    return None


def _confirm_arm(args: argparse.Namespace) -> bool:
    """Real hardware: the operator types 'yes' on the TTY (no TTY: refuse)."""
    if not sys.stdin.isatty():
        print("bench up: error: arming real hardware needs an interactive terminal", file=sys.stderr)
        return False
    what = target_entry(args.target).capability.noun
    print(
        f"About to ARM {what} at {args.mavlink} and fly {args.scenario}. Keep the kill switch in reach.",
        flush=True,
    )
    try:
        answer = input("Type 'yes' to arm: ")
    except EOFError:
        return False
    return answer.strip() == "yes"


class _OperatorPrompts:
    """Real hardware: print the plant's ``operator_prompt`` events and send the confirmation.

    The plant node publishes ``operator_prompt`` ("<step>: <what to do>") when a scripted step
    (attach the load, switch the fan) is due; the operator presses Enter on the TTY and the
    step's kind is put on ``bench/<vehicle>/operator/confirm``; the plant records that moment.
    """

    def __init__(self, session: Any, vehicle: str) -> None:

        self._session = session
        self._key = VehicleTopics(vehicle).operator_confirm
        self._seen: set[str] = set()
        self._lock = threading.Lock()
        self._tty = threading.Lock()
        self._sub = subscribe(
            session, VehicleTopics(vehicle).event("plant"), EventMsg, self._on_event, RejectCounter("prompt")
        )

    def _on_event(self, _key: Any, m: Any) -> None:
        if m.kind != "operator_prompt":
            return
        step, _, text = m.message.partition(": ")
        with self._lock:
            if step in self._seen:
                return
            self._seen.add(step)

        threading.Thread(target=self._ask, args=(step, text), daemon=True).start()

    def _ask(self, step: str, text: str) -> None:
        with self._tty:
            print(f"\n{OPERATOR_PROMPT}{step}: {text}. Press Enter when done.", file=sys.stderr, flush=True)
            try:
                line = sys.stdin.readline()
            except (OSError, ValueError):
                return
            if not line:  # end of input: nobody confirmed it (the plant's own timeout ends the run)
                print(f">>> {step} NOT confirmed (end of input)", file=sys.stderr, flush=True)
                return
            if line.strip() not in ("", step):  # Enter on the terminal, or the step's name (bench serve)
                print(f">>> {step} NOT confirmed (got {line.strip()[:40]!r})", file=sys.stderr, flush=True)
                return
            try:
                self._session.put(self._key, step.encode("ascii", "replace"))
            except zenoh.ZError:  # the run ended (its session closed) while the operator acted
                print(f">>> {step} NOT sent: the run had already ended", file=sys.stderr, flush=True)
                return
            print(f">>> {step} confirmed", file=sys.stderr, flush=True)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._sub.undeclare()


class _RemotePlant:
    """The outcome of a plant on another host (``--remote plant``), from its ``outcome/plant``
    message: written to ``out`` as the file a local plant writes (``plant_outcome.json`` or
    ``plant_error.json``), so the report is the same. Its liveliness token tells if it died."""

    _FILES = {"outcome": "plant_outcome.json", "error": "plant_error.json"}

    def __init__(self, session: Any, vehicle: str, out: Path) -> None:
        self.out = out
        self.done = threading.Event()
        self.rejects = RejectCounter("bench-up-outcome")
        topics = VehicleTopics(vehicle)
        self.watch = PeerWatch(session, topics, ("plant",))
        self._sub = subscribe(session, topics.outcome("plant"), OutcomeMsg, self._on, self.rejects)

    def _on(self, _key: Any, msg: OutcomeMsg) -> None:
        if self.done.is_set():
            return
        write_json(self.out / self._FILES[msg.kind], json.loads(msg.record_json))
        self.done.set()

    def wait(self, limit_s: float) -> str | None:
        """Wait for the outcome; None once it is written, else why not (timeout, plant gone)."""
        t_end = time.monotonic() + limit_s
        while not self.done.wait(0.2):
            if self.watch.lost():
                if self.done.wait(2.0):  # its last message may trail its token by a moment
                    return None
                return "the remote plant vanished (liveliness token withdrawn) before it sent an outcome"
            if time.monotonic() > t_end:
                return f"the remote plant sent no outcome within {limit_s:.0f} s; stopped"
        return None

    def close(self) -> None:
        self.watch.close()
        undeclare(self._sub)


def _print_view_url(p: NodeProcess) -> None:
    for line in p.tail(50).splitlines():
        if "live view:" in line:
            print(line.strip(), flush=True)


def _report(args, scenario, out, procs, health, notes, outcome_json, print_summary, emit_json) -> int:  # type: ignore[no-untyped-def]

    path = out / "plant_outcome.json"
    err_path = out / "plant_error.json"
    if not path.exists() and err_path.exists():
        err = json.loads(err_path.read_text())
        print(f"bench up: error: plant ({err['stage']}): {err['error']}; nothing flown", file=sys.stderr)
        return EXIT_BAD_RUN
    if not path.exists():
        where = (
            f"log {procs['plant'].log}:\n{procs['plant'].tail()}"
            if "plant" in procs
            else "; ".join(notes) or "the remote plant sent none"
        )
        print(f"bench up: error: the plant wrote no outcome ({path}); {where}", file=sys.stderr)
        return EXIT_BAD_RUN
    rec = json.loads(path.read_text())
    try:
        outcome = outcome_from_record(rec, scenario)
        loop: dict[str, Any] = dict(rec["loop"])
    except (KeyError, TypeError, ValueError) as exc:
        print(f"bench up: error: the plant's outcome record {path} is malformed ({exc!r})", file=sys.stderr)
        return EXIT_BAD_RUN
    ctrl_h = health.get(args.controller_node)
    loop["dropped"] = int(loop.get("dropped_commands", 0)) + (ctrl_h.dropped if ctrl_h is not None else 0)
    loop["controller_rejected"] = ctrl_h.rejected if ctrl_h is not None else None
    recording: dict[str, str] = {}
    summary_path = out / "recorder" / "recorder_summary.json"
    if summary_path.exists():
        rs = json.loads(summary_path.read_text())
        loop["recorder_gaps"] = rs["total_gaps"]
        loop["recorder_missing"] = rs["total_missing"]
        loop["recorder_rejected"] = rs["rejected"]
        if rs.get("rrd"):
            recording["rrd"] = rs["rrd"]
        recording["parquet"] = str(out / "recorder")
    else:
        loop["recorder_gaps"] = None
    loop["exit_codes"] = {n: p.proc.returncode for n, p in procs.items()}
    if "scheduling" in loop:  # the plant's own; the controller says its in its log's first line
        loop["scheduling"] = {
            "plant": loop["scheduling"],
            "controller": _scheduling_of(procs.get(args.controller_node)),
        }
    if notes:
        loop["notes"] = notes
    partial = _recording_partial(procs, loop, summary_path.exists())
    if partial is not None:
        print(f"bench up: warning: {partial}", file=sys.stderr, flush=True)
    if args.json:
        obj = outcome_json(outcome, recording)
        obj["loop"] = _clean(loop)
        obj["recording_partial"] = partial is not None
        if partial is not None:
            obj["warnings"] = [partial]
        emit_json(obj)
    else:
        print_summary(outcome, recording)
        lat = loop
        print(
            f"loop ({lat['mode']}, {lat['rate_hz']:g} Hz): latency p50 {_us(lat['latency_p50_us'])} p99 "
            f"{_us(lat['latency_p99_us'])} max {_us(lat['latency_max_us'])} us; "
            f"missed deadlines {lat['missed_deadlines']}, "
            f"late {lat['late_commands']}, dropped {lat['dropped']}, rejected {lat['rejected']}, "
            f"recorder gaps {lat['recorder_gaps']}"
        )
        hw = loop.get("hardware")
        if hw:
            print("hardware: " + ", ".join(f"{k} {_fmt(v)}" for k, v in hw.items()))
        for n in notes:
            print(f"note: {n}")
    # a run whose recording is partial is not a clean result, even if the vehicle completed
    return EXIT_OK if outcome.exit_reasons[0] == "completed" and partial is None else EXIT_BAD_RUN


def _scheduling_of(p: NodeProcess | None) -> Any:
    """The last ``[<node>] scheduling: {...}`` line a loop node printed (when its loop started;
    the controller prints a second one when its law's thread changes policy at its first state)."""
    if p is None:
        return None
    for line in reversed(p.tail(200).splitlines()):
        if "] scheduling: " in line:
            with contextlib.suppress(ValueError, SyntaxError):
                return ast.literal_eval(line.split("] scheduling: ", 1)[1].strip())
    return None


def _recording_partial(procs: dict[str, NodeProcess], loop: dict[str, Any], summary: bool) -> str | None:
    """Why the recording is partial (the recorder died, was lost, or wrote no summary), or None."""
    if "recorder" not in procs:
        return None  # --no-recorder: nothing was promised
    lost_t = loop.get("lost_peers", {}).get("recorder")
    rc = procs["recorder"].proc.returncode
    if lost_t is not None:
        return f"the recorder died at t = {lost_t:.3f} s: the recording is partial (exit code {rc})"
    if rc != 0 or not summary:
        return f"the recorder exited with code {rc} (summary written: {summary}): the recording is partial"
    return None


def _fmt(v: Any) -> str:
    return f"{v:.1f}" if isinstance(v, float) else str(v)


def _us(v: float | None) -> str:
    return "-" if v is None else f"{v:.0f}"


def _clean(o: Any) -> Any:
    if isinstance(o, float):
        return o if o == o and abs(o) != float("inf") else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_clean(v) for v in o]
    return o


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m bench.up", description="bench up / bench node")
    sub = parser.add_subparsers(dest="command", required=True)
    add_up_parser(sub)
    add_node_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return cmd_up(args) if args.command == "up" else cmd_node(args)


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["NodeNeverReady", "cmd_node", "cmd_up", "main"]

"""Transport of the bench's Zenoh nodes: sessions, queries, the control protocol, node plumbing.

The one module that imports zenoh for the nodes and ``bench up`` (``bus`` itself never does).

- :func:`session_config`: the ``--zenoh`` argument (a port, ``LISTEN:CONNECT,...``, inline JSON5
  or a JSON5 file) -> ``zenoh.Config``; loopback-only unless the file says otherwise.
  :func:`zenoh_config` / :func:`open_session`: a ``bus.config`` dict -> ``zenoh.Config`` -> session.
- :func:`request`: a query with replies and a timeout; no reply at all raises
  :class:`bus.errors.NobodyListening`.
- :func:`serve_control` / :func:`control`: the typed arm/disarm/start/stop/kill protocol on
  ``bench/<vehicle>/ctl/<node>`` (``ControlRequestMsg`` -> ``ControlReplyMsg``).
- :class:`NodeControl`: a node's life cycle (``bus.messages.NodeState``), its control queryable
  and its ready queryable (``bench/<vehicle>/ready/<node>``), whose reply can carry extra text
  (the plant's capability).
- :class:`Heartbeat`: a ~2 Hz ``HealthMsg`` publisher fed by the node's counters;
  :class:`EventPublisher`: run events on ``bench/<vehicle>/event/<node>``.
- :func:`subscribe`: a subscriber that decodes, counts rejects and hands over typed messages.
- A Python-hosted router (there is no zenohd here)::

      python -m nodes.transport router --listen tcp/127.0.0.1:7447
      python -m nodes.transport acl --controllers controller --operators operator \\
          --plants plant --observers recorder > acl.json
      python -m nodes.transport router --multi-host --listen tls/0.0.0.0:7447 \\
          --tls-dir certs/ --tls-name router --acl acl.json

Conversions between bus records and the sides' objects live in ``nodes/convert.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import zenoh

from bus import EventMsg, HealthMsg, LatencyWindow, VehicleTopics
from bus.codec import decode_as, encode
from bus.config import TlsFiles, bench_acl, connect_config, peer_config, router_config, to_json5
from bus.errors import ConfigError, ControlError, NobodyListening, RejectError, RequestTimeout
from bus.messages import (
    MAX_RECORD_BYTES,
    ControlReplyMsg,
    ControlRequestMsg,
    ControlVerb,
    Message,
    NodeState,
    OutcomeMsg,
)
from bus.rejects import RejectCounter
from bus.topics import name_arg
from metrics.runlog import Event
from scenarios.model import Scenario, load_scenario, scenario_digest
from scenarios.schema import SchemaError

_LOG = logging.getLogger("nodes.transport")
M = TypeVar("M", bound=Message)

__all__ = [
    "ControlError",
    "NobodyListening",
    "RequestTimeout",
    "control",
    "main",
    "open_session",
    "ready_reply",
    "request",
    "run_router",
    "serve_control",
    "subscribe",
    "zenoh_config",
]


def undeclare(entity: Any) -> None:
    """Undeclare a zenoh subscriber, publisher or queryable (zenoh's stubs leave ``undeclare`` untyped)."""
    entity.undeclare()


def zenoh_config(cfg: Mapping[str, Any]) -> zenoh.Config:
    """Turn a ``bus.config`` dict into a ``zenoh.Config`` (via JSON5).

    Parameters
    ----------
    cfg : mapping
        A dict from :func:`bus.config.peer_config`, :func:`bus.config.client_config` or
        :func:`bus.config.router_config`.
    """
    return zenoh.Config.from_json5(to_json5(cfg))


def open_session(cfg: Mapping[str, Any]) -> zenoh.Session:
    """Open a Zenoh session from a ``bus.config`` dict (use it as a context manager).

    Parameters
    ----------
    cfg : mapping
        Session configuration dict (loopback-only unless built with ``multi_host=True``).

    Examples
    --------
    >>> from bus.config import peer_config
    >>> with open_session(peer_config(17447)) as session:  # doctest: +SKIP
    ...     session.put("bench/uav1/event/plant", b"...")
    """
    return zenoh.open(zenoh_config(cfg))


def _is_timeout_marker(reply: zenoh.Reply) -> bool:
    # zenoh reports a query timeout as an error reply with payload "Timeout"; usually without a
    # replier id, but under load it may carry the matched queryable's id (seen on 2 busy cores).
    err = reply.err
    return err is not None and err.payload.to_bytes() == b"Timeout"


def request(session: zenoh.Session, key: str, payload: bytes, timeout_s: float) -> list[zenoh.Reply]:
    """Send one query and collect every reply until all repliers are done or ``timeout_s``.

    Parameters
    ----------
    session : zenoh.Session
        Open session.
    key : str
        Concrete key expression (e.g. ``bench/uav1/ctl/plant``).
    payload : bytes
        Query payload.
    timeout_s : float
        [s] Reply deadline (> 0).

    Returns
    -------
    list of zenoh.Reply
        The repliers' replies (``reply.ok`` samples or ``reply.err`` errors), never empty.

    Raises
    ------
    NobodyListening
        No reply at all: no queryable matches (or the router's ACL dropped the query).
    RequestTimeout
        A queryable matched but did not answer within ``timeout_s``.
    """
    if not timeout_s > 0.0:
        raise ValueError(f"timeout_s={timeout_s} must be > 0")
    replies = list(session.get(key, payload=payload, timeout=timeout_s))
    real = [r for r in replies if not _is_timeout_marker(r)]
    if real:
        return real
    if replies:
        raise RequestTimeout(f"{key}: no answer within {timeout_s} s")
    raise NobodyListening(f"{key}: nobody is listening (no queryable answered)")


def control(
    session: zenoh.Session,
    key: str,
    verb: ControlVerb,
    *,
    requester: str,
    timeout_s: float = 1.0,
    seq: int = 0,
    t_sim_us: int = 0,
) -> ControlReplyMsg:
    """Ask the node serving ``key`` to arm/disarm/start/stop/kill; return its typed reply.

    Parameters
    ----------
    session : zenoh.Session
        Open session (its identity must be an operator under the router's ACL).
    key : str
        ``bench/<vehicle>/ctl/<node>`` (:meth:`bus.topics.VehicleTopics.ctl`).
    verb : ControlVerb
        What to do.
    requester : str
        Who asks (informative, name rules of ``bus.topics``).
    timeout_s : float
        [s] Reply deadline.
    seq, t_sim_us : int
        Header stamps of the request message.

    Raises
    ------
    NobodyListening, RequestTimeout
        As :func:`request`.
    ControlError
        The node answered with an error reply (text in the message).
    DecodeError
        The reply payload is not a valid ``ControlReplyMsg``.
    """
    msg = ControlRequestMsg(
        seq=seq, t_sim_us=t_sim_us, t_mono_ns=time.monotonic_ns(), verb=verb, requester=requester
    )
    replies = request(session, key, encode(msg), timeout_s)
    reply = replies[0]
    if reply.ok is None:
        err = reply.err
        text = err.payload.to_bytes().decode("utf-8", "replace") if err is not None else "?"
        raise ControlError(f"{key}: node answered with an error: {text}")
    return decode_as(reply.ok.payload.to_bytes(), ControlReplyMsg)


def serve_control(
    session: zenoh.Session,
    key: str,
    handler: Callable[[ControlRequestMsg], ControlReplyMsg],
    rejects: RejectCounter | None = None,
) -> zenoh.Queryable[None]:
    """Declare the queryable answering control requests on ``key`` with ``handler``.

    Invalid request payloads are counted in ``rejects`` and answered with an error reply
    (the handler is not called). The handler runs on a Zenoh thread: keep it short and
    thread-safe (e.g. set a flag the node's loop reads).

    Parameters
    ----------
    session : zenoh.Session
        Open session.
    key : str
        ``bench/<vehicle>/ctl/<node>``.
    handler : callable
        ``ControlRequestMsg -> ControlReplyMsg``.
    rejects : RejectCounter, optional
        Counter for malformed requests.

    Returns
    -------
    zenoh.Queryable
        Keep a reference; undeclare (or close the session) to stop serving.
    """

    def _on_query(query: zenoh.Query) -> None:
        with query:
            payload = query.payload
            try:
                req = decode_as(b"" if payload is None else payload.to_bytes(), ControlRequestMsg)
            except RejectError as exc:
                if rejects is not None:
                    rejects.reject(exc, detail=key)
                query.reply_err(f"{exc.reason}: {exc}".encode())
                return
            try:
                answer = handler(req)
                data = encode(answer)
            except Exception as exc:  # the node's fault must not kill the Zenoh thread silently
                _LOG.exception("control handler on %s failed", key)
                query.reply_err(f"handler error: {exc}".encode())
                return
            query.reply(query.key_expr, data)

    return session.declare_queryable(key, _on_query)


def ready_reply(node: str, state: NodeState, verb: ControlVerb = ControlVerb.START) -> ControlReplyMsg:
    """The reply a node gives on ``bench/<vehicle>/ready/<node>``: ``accepted`` iff READY or later.

    Parameters
    ----------
    node : str
        Replying node's name.
    state : NodeState
        Its current state.
    verb : ControlVerb
        Echoed verb (a ready query carries none; START by convention).
    """
    ok = state in (NodeState.READY, NodeState.ARMED, NodeState.RUNNING)
    return ControlReplyMsg(
        seq=0,
        t_sim_us=0,
        t_mono_ns=time.monotonic_ns(),
        verb=verb,
        accepted=ok,
        node=node,
        state=state,
        message="" if ok else f"{state.name.lower()}",
    )


def subscribe(
    session: zenoh.Session,
    key: str,
    cls: type[M],
    on_message: Callable[[str, M], None],
    rejects: RejectCounter,
) -> zenoh.Subscriber[None]:
    """Subscribe to ``key``; decode each sample as ``cls`` and call ``on_message(key, msg)``.

    Samples that do not decode (or are another message type) are dropped and counted in
    ``rejects`` (logged once per burst); ``on_message`` only ever sees valid messages.

    Parameters
    ----------
    session : zenoh.Session
        Open session.
    key : str
        Key expression (may contain wildcards, e.g. ``bench/*/state``).
    cls : type
        Expected message class.
    on_message : callable
        ``(concrete_key, message) -> None``, called on a Zenoh thread.
    rejects : RejectCounter
        Where drops are counted.
    """

    def _on_sample(sample: zenoh.Sample) -> None:
        try:
            msg = decode_as(sample.payload.to_bytes(), cls)
        except RejectError as exc:
            rejects.reject(exc, detail=str(sample.key_expr))
            return
        on_message(str(sample.key_expr), msg)

    return session.declare_subscriber(key, _on_sample)


# ----------------------------------------------------------------------------- router
def run_router(cfg: Mapping[str, Any], stop: threading.Event) -> None:
    """Host a Zenoh router with ``cfg`` (``bus.config.router_config``) until ``stop`` is set.

    Parameters
    ----------
    cfg : mapping
        Router configuration dict (mode ``router``).
    stop : threading.Event
        Set it (e.g. from a signal handler) to close the router.
    """
    if cfg.get("mode") != "router":
        raise ValueError("run_router needs a router configuration (mode 'router')")
    with zenoh.open(zenoh_config(cfg)):
        _LOG.info("router listening on %s", cfg.get("listen", {}).get("endpoints"))
        wait_for_stop(stop)


def wait_for_stop(stop: threading.Event) -> None:
    """Block until ``stop`` is set, waking often: a signal Zenoh's threads happened to receive
    only runs its Python handler (the one that sets ``stop``) once the main thread wakes."""
    while not stop.wait(0.2):
        pass


def _tls_files(tls_dir: str, name: str) -> TlsFiles:
    return TlsFiles(
        root_ca_certificate=f"{tls_dir}/ca.crt",
        certificate=f"{tls_dir}/{name}.crt",
        private_key=f"{tls_dir}/{name}.key",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``python -m nodes.transport router [--listen EP ...] [--multi-host ...]``."""
    parser = argparse.ArgumentParser(prog="python -m nodes.transport", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("router", help="host a Zenoh router in this Python process")
    r.add_argument("--listen", action="append", default=None, help="endpoint (repeatable)")
    r.add_argument("--multi-host", action="store_true", help="allow non-loopback endpoints (needs TLS/auth)")
    r.add_argument("--tls-dir", help="directory made by tools/bench_ca.sh (ca.crt, <name>.crt/.key)")
    r.add_argument("--tls-name", default="router", help="identity of this router in --tls-dir")
    r.add_argument("--users", help="user:password dictionary file (usrpwd authentication)")
    r.add_argument("--acl", help="JSON file with the access_control block (see the acl command)")
    a = sub.add_parser("acl", help="print the bench access-control list (JSON) for --acl")
    a.add_argument("--controllers", nargs="+", required=True, help="identities allowed to put cmd")
    a.add_argument("--operators", nargs="+", required=True, help="identities allowed to query ctl")
    a.add_argument("--plants", nargs="+", required=True, help="identities allowed to put state")
    a.add_argument("--observers", nargs="*", default=[], help="read-only identities")
    a.add_argument("--by", choices=["usernames", "cert_common_names"], default="cert_common_names")
    args = parser.parse_args(argv)
    if args.command == "acl":
        acl_block = bench_acl(
            controllers=args.controllers,
            operators=args.operators,
            plants=args.plants,
            observers=args.observers,
            by=args.by,
        )
        print(json.dumps(acl_block, indent=1))
        return 0
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    listen = args.listen or ["tcp/127.0.0.1:7447"]
    tls = _tls_files(args.tls_dir, args.tls_name) if args.tls_dir else None
    acl = None
    if args.acl:
        with open(args.acl, encoding="utf-8") as fh:
            acl = json.load(fh)
    cfg = router_config(listen, multi_host=args.multi_host, tls=tls, users_file=args.users, acl=acl)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"[router] listening on {', '.join(listen)} (Ctrl-C to stop)", flush=True)
    run_router(cfg, stop)
    return 0


def ready_message(scenario: Scenario, **fields: str) -> str:
    """A ready reply's text: ``key=value`` fields separated by ``;``, always with the scenario's
    digest (``scenario=<scenario_digest>``), which ``bench up`` checks on remote nodes."""
    return ";".join(f"{k}={v}" for k, v in {**fields, "scenario": scenario_digest(scenario)}.items())


def ready_fields(message: str) -> dict[str, str]:
    """The ``key=value`` fields of a ready reply's text (:func:`ready_message`)."""
    out: dict[str, str] = {}
    for part in message.split(";"):
        k, sep, v = part.partition("=")
        if sep:
            out[k.strip()] = v.strip()
    return out


# ----------------------------------------------------------------------------- sessions
def session_config(spec: str) -> zenoh.Config:
    """Turn a ``--zenoh`` argument into a ``zenoh.Config``.

    Parameters
    ----------
    spec : str
        One of: ``"7447"`` (a loopback peer listening on that port); ``"7447:7448,7449"``
        (listen on 7447, connect to 7448 and 7449; ``":7448"`` connects only); inline JSON5
        starting with ``{``; or the path of a JSON5 configuration file (e.g. a multi-host
        client configuration with TLS, ``docs/bus.md``).

    Raises
    ------
    ValueError
        The spec is none of these.
    bus.errors.ConfigError
        A port is out of range (loopback forms are built by ``bus.config.peer_config``).
    """
    s = spec.strip()
    if s.startswith("{"):
        return zenoh.Config.from_json5(s)
    if s and all(c.isdigit() or c in ":," for c in s):
        listen_s, _, connect_s = s.partition(":")
        listen = int(listen_s) if listen_s else None
        connect = [int(p) for p in connect_s.split(",") if p]
        return zenoh_config(peer_config(listen, connect))
    p = Path(s)
    if p.is_file():
        return zenoh.Config.from_file(str(p))
    raise ValueError(f"--zenoh {spec!r}: expected PORT, LISTEN:CONNECT[,CONNECT...], inline JSON5 or a file")


def add_common_args(p: argparse.ArgumentParser, *, default_node: str) -> None:
    """Arguments every node takes (``python -m nodes.plant -h``)."""
    p.add_argument("--scenario", required=True, help="a shipped scenario's name or a path to a .toml")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override one scenario key, TOML value (repeatable; the same as the other nodes')",
    )  # fmt: skip
    p.add_argument(
        "--overlay", dest="overlays", action="append", default=[], metavar="NAME",
        help="a partial scenario applied over the file, before --set (repeatable; as `bench run --overlay`)",
    )  # fmt: skip
    p.add_argument("--gains", metavar="FILE", help="TOML file of the law's gains (as `bench run --gains`)")
    p.add_argument("--seed", type=int, help="override the scenario's random seed")
    p.add_argument("--vehicle", default="uav1", type=name_arg, help="vehicle name (bench/<vehicle>/...)")
    p.add_argument(
        "--node", default=default_node, type=name_arg, help="this node's name (ctl/ready/health keys)"
    )
    p.add_argument("--zenoh", default="7447", help="PORT | LISTEN:CONNECT,... | inline JSON5 | JSON5 file")
    p.add_argument(
        "--connect",
        metavar="ENDPOINT",
        help="a client of the router at ENDPOINT (tcp/127.0.0.1:7447, tls/10.0.0.5:7447), not --zenoh",
    )
    p.add_argument(
        "--secure", metavar="DIR", help="with --connect: this node's identity from `bench secure init DIR`"
    )
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--log-level", default="WARNING")
    p.add_argument(
        "--rt",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="real time: SCHED_FIFO, a pinned CPU, locked memory and a 0 us CPU wake-up latency request "
        "where permitted; lockstep: the wake-up latency request (nodes/realtime.py)",
    )


def node_session(args: argparse.Namespace) -> zenoh.Config:
    """The node's session: a client of ``--connect`` (as its ``--node`` identity, with
    ``--secure``), else ``--zenoh``. A bad combination is a :class:`bus.errors.ConfigError`."""
    if args.connect:
        return zenoh_config(connect_config(args.connect, secure_dir=args.secure, identity=args.node))
    if args.secure:
        raise ConfigError("--secure needs --connect (the router's endpoint)")
    return session_config(args.zenoh)


def interrupt_on_signals() -> None:
    """SIGTERM (``bench up``'s teardown, Ctrl-C there) and SIGINT raise KeyboardInterrupt in the main
    thread, so a node's ``finally`` blocks run: the hardware plant disarms, the recorder closes its
    recording and its viewer."""

    def _raise(*_: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _raise)
    signal.signal(signal.SIGINT, _raise)


def run_node(prog: str, body: Callable[[], int]) -> int:
    """Run a node's ``body``; a session that cannot open (no router, refused credentials, a bad
    config) is one line naming the cause and exit 1 (2 for a bad config), never a traceback."""
    try:
        return body()
    except ConfigError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
        return 2
    except zenoh.ZError as exc:
        print(f"{prog}: error: Zenoh session: {exc}", file=sys.stderr, flush=True)
        return 1


def node_scenario(args: argparse.Namespace, prog: str) -> Scenario:
    """The node's ``--scenario`` with its ``--overlay``, ``--gains``, ``--set`` and ``--seed``; a bad file
    or key prints one line naming them and exits 2 (as ``bench``), never a traceback."""
    ov = list(args.overrides)
    if args.seed is not None:
        ov.append(f"seed={args.seed}")
    try:
        return load_scenario(args.scenario, ov, args.gains, args.overlays)
    except SchemaError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None


# ----------------------------------------------------------------------------- life cycle
class NodeControl:
    """Life cycle of one node, served on its ``ctl`` and ``ready`` queryables.

    Transitions (anything else is refused with the reason in the reply):
    ARM from READY/STOPPED -> ARMED; DISARM from ARMED -> READY; START from ARMED (or READY
    when ``start_needs_arm`` is False) -> RUNNING; STOP from any but FAULT -> STOPPED; KILL
    -> FAULT (latched). ``wait(...)`` lets the node's main thread block on a state change.

    Parameters
    ----------
    session : zenoh.Session
        Open session.
    topics : VehicleTopics
        The vehicle's keys.
    node : str
        Node name.
    ready_message : callable, optional
        Text put into accepted ready replies (the plant: ``capability=...``).
    start_needs_arm : bool
        Whether START requires a prior ARM (plants: yes; controller/recorder: no).
    """

    def __init__(
        self,
        session: zenoh.Session,
        topics: VehicleTopics,
        node: str,
        *,
        ready_message: Callable[[], str] = lambda: "",
        start_needs_arm: bool = True,
    ) -> None:
        self.node = node
        self.rejects = RejectCounter(node)
        self._state = NodeState.IDLE
        self._cond = threading.Condition()
        self._ready_message = ready_message
        self._start_needs_arm = start_needs_arm
        self.on_arm: Callable[[], None] | None = None
        self.on_kill: Callable[[], None] | None = None
        self._ctl = serve_control(session, topics.ctl(node), self._handle, self.rejects)
        self._ready = session.declare_queryable(topics.ready(node), self._on_ready)
        # the node's liveliness token: Zenoh withdraws it when this process or its link dies
        self._alive = session.liveliness().declare_token(topics.alive(node))

    @property
    def state(self) -> NodeState:
        with self._cond:
            return self._state

    def set_state(self, state: NodeState) -> None:
        with self._cond:
            if self._state is NodeState.FAULT and state is not NodeState.FAULT:
                return  # a kill is latched
            self._state = state
            self._cond.notify_all()

    def wait_for(self, states: set[NodeState], timeout_s: float | None = None) -> NodeState:
        """Block until the state is one of ``states`` (or the timeout); return the state."""
        with self._cond:
            self._cond.wait_for(lambda: self._state in states, timeout=timeout_s)
            return self._state

    def reply(self, verb: ControlVerb, accepted: bool, message: str = "") -> ControlReplyMsg:
        return ControlReplyMsg(
            seq=0,
            t_sim_us=0,
            t_mono_ns=time.monotonic_ns(),
            verb=verb,
            accepted=accepted,
            node=self.node,
            state=self.state,
            message=message[:1000],
        )

    def _handle(self, req: ControlRequestMsg) -> ControlReplyMsg:
        v = req.verb
        with self._cond:
            s = self._state
            ok, why = True, ""
            if v is ControlVerb.KILL:
                self._state = NodeState.FAULT
            elif s is NodeState.FAULT:
                ok, why = False, "node is in FAULT (killed or failed); restart it"
            elif v is ControlVerb.ARM:
                if s in (NodeState.READY, NodeState.STOPPED, NodeState.ARMED):
                    self._state = NodeState.ARMED
                else:
                    ok, why = False, f"cannot arm in state {s.name}"
            elif v is ControlVerb.DISARM:
                if s is NodeState.ARMED:
                    self._state = NodeState.READY
                else:
                    ok, why = False, f"cannot disarm in state {s.name}"
            elif v is ControlVerb.START:
                allowed = {NodeState.ARMED} if self._start_needs_arm else {NodeState.READY, NodeState.ARMED}
                if s in allowed:
                    self._state = NodeState.RUNNING
                elif s is NodeState.RUNNING:
                    pass
                else:
                    ok, why = (
                        False,
                        f"cannot start in state {s.name}" + (" (arm first)" if s is NodeState.READY else ""),
                    )
            elif v is ControlVerb.STOP:
                self._state = NodeState.STOPPED
            self._cond.notify_all()
        if ok and v is ControlVerb.ARM and self.on_arm is not None:
            self.on_arm()
        if v is ControlVerb.KILL and self.on_kill is not None:
            self.on_kill()
        return self.reply(v, ok, why)

    def _on_ready(self, query: zenoh.Query) -> None:
        with query:
            st = self.state
            ok = st in (NodeState.READY, NodeState.ARMED, NodeState.RUNNING)
            msg = self._ready_message() if ok else st.name.lower()
            query.reply(query.key_expr, encode(self.reply(ControlVerb.START, ok, msg)))

    def close(self) -> None:
        for q in (self._ctl, self._ready, self._alive):
            try:
                undeclare(q)
            except Exception:  # session already closed
                pass


class PeerWatch:
    """Which peer nodes are alive, from their liveliness tokens (``bench/<vehicle>/alive/*``).

    Zenoh withdraws a node's token when the node closes its session, its process dies (SIGKILL
    included) or its link drops, so a loss is seen within the transport's lease, not a
    heartbeat timeout that a loaded machine could trip. :meth:`lost` returns each watched node
    whose token went away after it was seen, once.
    """

    def __init__(self, session: zenoh.Session, topics: VehicleTopics, nodes: Sequence[str]) -> None:
        self._nodes = set(nodes)
        self._prefix = topics.every_node("alive")[:-1]
        self._lock = threading.Lock()
        self._seen: set[str] = set()
        self._gone: list[str] = []
        self._sub = session.liveliness().declare_subscriber(
            topics.every_node("alive"), self._on, history=True
        )

    def _on(self, sample: zenoh.Sample) -> None:
        node = str(sample.key_expr)[len(self._prefix) :]
        if node not in self._nodes:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._seen.add(node)
            elif node in self._seen:
                self._seen.discard(node)
                self._gone.append(node)

    def alive(self) -> set[str]:
        with self._lock:
            return set(self._seen)

    def lost(self) -> list[str]:
        """The watched nodes whose token went away since the last call."""
        with self._lock:
            out, self._gone = self._gone, []
        return out

    def close(self) -> None:
        with contextlib.suppress(Exception):
            undeclare(self._sub)


# ----------------------------------------------------------------------------- heartbeat
@dataclass
class Counters:
    """A node's counters since start (``HealthMsg``); written by its loop, read by the heartbeat."""

    ticks: int = 0
    missed_deadlines: int = 0
    dropped: int = 0
    late: int = 0


class Heartbeat:
    """Publish ``HealthMsg`` on ``bench/<vehicle>/health/<node>`` every ``period_s`` (~2 Hz).

    Parameters
    ----------
    session, topics, node :
        Where to publish.
    control : NodeControl
        Source of the state and of the control-request rejects.
    counters : Counters
        The loop's counters.
    latency : LatencyWindow
        The loop's latency samples [us] (read, not cleared: a rolling window).
    rejects : RejectCounter
        The node's input rejects.
    t_sim_s : callable
        Current run time [s] for the header stamp.
    period_s : float
        [s] Heartbeat period; engineering choice 0.5 s (2 Hz).
    """

    def __init__(
        self,
        session: zenoh.Session,
        topics: VehicleTopics,
        node: str,
        control: NodeControl,
        counters: Counters,
        latency: LatencyWindow,
        rejects: RejectCounter,
        t_sim_s: Callable[[], float],
        period_s: float = 0.5,
    ) -> None:
        self._pub = session.declare_publisher(
            topics.health(node), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._args = (node, control, counters, latency, rejects, t_sim_s)
        self._lock = threading.Lock()
        self._seq = 0
        self._stop = threading.Event()
        self._period = period_s
        self._thread = threading.Thread(target=self._loop, name=f"{node}-health", daemon=True)
        self._thread.start()

    def beat(self) -> None:
        node, control, c, latency, rejects, t_sim_s = self._args
        st = latency.stats()
        with self._lock:
            msg = HealthMsg(
                seq=self._seq,
                t_sim_us=int(round(t_sim_s() * 1e6)),
                t_mono_ns=time.monotonic_ns(),
                node=node,
                state=control.state,
                latency_p50_us=st.p50_us,
                latency_p99_us=st.p99_us,
                latency_max_us=st.max_us,
                ticks=c.ticks,
                missed_deadlines=c.missed_deadlines,
                dropped=c.dropped,
                rejected=rejects.total + control.rejects.total,
            )
            self._seq += 1
            try:
                self._pub.put(encode(msg))
            except Exception:  # session closing
                pass

    def _loop(self) -> None:
        while not self._stop.wait(self._period):
            self.beat()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.beat()


class EventPublisher:
    """``EventMsg`` on ``bench/<vehicle>/event/<node>`` with this node's own sequence numbers."""

    def __init__(self, session: zenoh.Session, topics: VehicleTopics, node: str) -> None:
        self._pub = session.declare_publisher(
            topics.event(node), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._seq = 0
        self._lock = threading.Lock()

    def publish(self, t_s: float, kind: str, message: str, exit_reason: str = "") -> None:
        with self._lock:
            msg = EventMsg(
                seq=self._seq,
                t_sim_us=int(round(t_s * 1e6)),
                t_mono_ns=time.monotonic_ns(),
                kind=kind,
                message=message.encode("utf-8")[:1000].decode("utf-8", "ignore"),
                exit_reason=exit_reason,
            )
            self._seq += 1
            self._pub.put(encode(msg))

    def publish_event(self, ev: Event) -> None:
        self.publish(ev.t_s, ev.kind, ev.message)


# ----------------------------------------------------------------------------- conversions
def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON atomically (tmp + rename). NaN is written as ``NaN``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".partial")
    tmp.write_text(json.dumps(obj, indent=1, allow_nan=True, default=_json_default))
    tmp.replace(path)


def record_text(record: Mapping[str, Any], limit: int = MAX_RECORD_BYTES) -> str:
    """``record`` as compact JSON of at most ``limit`` UTF-8 bytes (NaN written as ``NaN``).

    Only an events list too long for one :class:`bus.OutcomeMsg` is shortened: its middle is
    dropped, the first and last events kept, and ``events_dropped`` says how many went (the
    plant's own ``plant_outcome.json`` keeps them all). Raise ValueError if even that won't fit.
    """
    rec = dict(record)
    events = list(rec.get("events", []))
    keep = len(events)
    while True:
        text = json.dumps(rec, allow_nan=True, default=_json_default, separators=(",", ":"))
        if len(text.encode()) <= limit:
            return text
        if keep == 0:
            raise ValueError(f"the outcome record is {len(text.encode())} bytes without events (> {limit})")
        keep //= 2
        head, tail = (keep + 1) // 2, keep // 2
        rec["events"] = events[:head] + (events[len(events) - tail :] if tail else [])
        rec["events_dropped"] = len(events) - keep


def publish_outcome(
    session: zenoh.Session, topics: VehicleTopics, node: str, kind: str, record: Mapping[str, Any]
) -> None:
    """Put how the run ended on ``outcome/<node>`` (``kind`` "outcome" or "error"), for a
    ``bench up`` on another host; reliable and blocking, so closing the session delivers it."""
    text = record_text(record)
    msg = OutcomeMsg(seq=0, t_sim_us=0, t_mono_ns=time.monotonic_ns(), node=node, kind=kind, record_json=text)
    session.put(topics.outcome(node), encode(msg), congestion_control=zenoh.CongestionControl.BLOCK)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


#: GIL switch interval of node processes [s]. With CPython's default (5 ms) a busy thread (the
#: pacer's final spin, a control step) may keep the GIL for up to 5 ms while a Zenoh callback thread
#: waits to hand over a command. (Measured on a loaded 2-core machine: p50 541 -> 522 us at 500 Hz,
#: within noise; kept because the worst case it removes is real.)
NODE_SWITCH_INTERVAL_S = 1e-4


def setup_logging(level: str) -> None:
    """Per-process set-up of a node: logging, and the short GIL switch interval above."""
    logging.basicConfig(level=level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    sys.setswitchinterval(NODE_SWITCH_INTERVAL_S)


if __name__ == "__main__":
    sys.exit(main())

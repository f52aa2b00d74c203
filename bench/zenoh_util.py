"""The zenoh-importing helpers of the bench (``bus`` itself never imports zenoh).

- :func:`zenoh_config` / :func:`open_session`: a ``bus.config`` dict -> ``zenoh.Config`` -> session.
- :func:`request`: a query with replies and a timeout; no reply at all raises
  :class:`bus.errors.NobodyListening`.
- :func:`serve_control` / :func:`control`: the typed arm/disarm/start/stop/kill protocol on
  ``bench/<vehicle>/ctl/<node>`` (``ControlRequestMsg`` -> ``ControlReplyMsg``).
- :func:`subscribe`: a subscriber that decodes, counts rejects and hands over typed messages.
- A Python-hosted router (there is no zenohd here)::

      python -m bench.zenoh_util router --listen tcp/127.0.0.1:7447
      python -m bench.zenoh_util acl --controllers controller --operators operator \\
          --plants plant --observers recorder > acl.json
      python -m bench.zenoh_util router --multi-host --listen tls/0.0.0.0:7447 \\
          --tls-dir certs/ --tls-name router --acl acl.json
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

import zenoh

from bus.codec import decode_as, encode
from bus.config import TlsFiles, bench_acl, router_config, to_json5
from bus.errors import ControlError, NobodyListening, RejectError, RequestTimeout
from bus.messages import ControlReplyMsg, ControlRequestMsg, ControlVerb, Message, NodeState
from bus.rejects import RejectCounter

_LOG = logging.getLogger("bench.zenoh_util")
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
    ...     session.put("bench/uav1/event", b"...")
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
        stop.wait()


def _tls_files(tls_dir: str, name: str) -> TlsFiles:
    return TlsFiles(
        root_ca_certificate=f"{tls_dir}/ca.crt",
        certificate=f"{tls_dir}/{name}.crt",
        private_key=f"{tls_dir}/{name}.key",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``python -m bench.zenoh_util router [--listen EP ...] [--multi-host ...]``."""
    parser = argparse.ArgumentParser(prog="python -m bench.zenoh_util", description=__doc__.split("\n")[0])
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


if __name__ == "__main__":
    sys.exit(main())

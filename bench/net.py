"""The multi-host commands: ``bench router``, ``bench secure init``, ``bench arm|start|stop|kill``.

A multi-host bench is a Zenoh router (hosted in Python: there is no zenohd package) that every
node joins as a client with ``--connect ENDPOINT``. Off loopback the secure profile is the only
one: mutual TLS with the certificates of ``bench secure init`` and its ACL, in which every
identity owns its node's keys (``docs/bus.md``). Every config is built by ``bus.config`` and
goes through its checks, whether the command line or a file asked for it; a failure to connect
is one line, exit 1.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path
from typing import Any

import zenoh

from bench.output import EXIT_BAD_INPUT, EXIT_BAD_RUN, EXIT_OK, UsageError
from bus import ControlVerb, VehicleTopics
from bus.config import connect_config, parse_endpoint, router_config, secure_tls
from bus.errors import BusError, ConfigError
from nodes.transport import control, open_session, run_router


def router_from_args(listen: list[str], secure: str | None) -> dict[str, Any]:
    """The router config of ``bench router`` and ``bench serve``: a non-loopback listen only with
    ``--secure DIR`` (its router identity, CA and ACL), through ``bus.config``'s checks.

    Raises
    ------
    UsageError
        The refusal or the config problem, in one line.
    """
    try:
        remote = [ep for ep in listen if not parse_endpoint(ep).is_loopback]
        if remote and not secure:
            raise UsageError(
                f"refusing to listen on {', '.join(remote)} without --secure DIR (mutual TLS and the "
                "bench ACL; make DIR with `bench secure init DIR`)"
            )
        tls = secure_tls(secure, "router") if secure else None
        acl = json.loads((Path(secure) / "acl.json").read_text()) if secure else None
        return router_config(listen, multi_host=bool(remote), tls=tls, acl=acl)
    except (ConfigError, OSError, ValueError) as exc:
        raise UsageError(str(exc)) from None


def cmd_router(args: argparse.Namespace) -> int:
    """Run the router until Ctrl-C / SIGTERM. A non-loopback listen needs ``--secure``."""
    cfg = router_from_args(args.listen, args.secure)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"[router] listening on {', '.join(args.listen)} (Ctrl-C to stop)", flush=True)
    try:
        run_router(cfg, stop)
    except zenoh.ZError as exc:
        print(f"bench router: error: {exc}", file=sys.stderr)
        return EXIT_BAD_RUN
    return EXIT_OK


def cmd_secure(args: argparse.Namespace) -> int:
    # lazy: cryptography (~0.2 s) only for this command
    from bench.secure import init

    try:
        files = init(args.dir, sans=args.san, days=args.days, users=args.user)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(f"secure profile in {args.dir}: {', '.join(sorted(f.name for f in files))}")
    print(f"router:  bench router --listen tls/0.0.0.0:7447 --secure {args.dir}")
    print(f"nodes:   bench node plant --connect tls/<router>:7447 --secure {args.dir} --scenario ...")
    print(
        f"service: bench serve --listen tls/0.0.0.0:7447 --secure {args.dir} (rights: {args.dir}/rights.toml)"
    )
    return EXIT_OK


def cmd_operator(args: argparse.Namespace) -> int:
    """``bench arm|start|stop|kill --connect ENDPOINT``: one control request as the operator."""
    if args.command == "arm" and (args.to or args.job is not None):
        if args.to is None or args.job is None or args.connect:
            raise UsageError(
                "arm JOB --to ENDPOINT arms a service job; arm --connect ENDPOINT asks a plant node"
            )
        # lazy: the service client, only for this form
        from bench.service.client import cmd_arm_job

        return cmd_arm_job(args)
    if not args.connect:
        raise UsageError("--connect ENDPOINT is required (the router of the node to ask)")
    verb = ControlVerb[args.command.upper()]
    try:
        # one request, often urgent (a kill): a router absent for 2 s is an error, not a wait
        cfg = connect_config(
            args.connect, secure_dir=args.secure, identity="operator", connect_timeout_ms=2000
        )
    except ConfigError as exc:
        print(f"bench {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    topics = VehicleTopics(args.vehicle)
    try:
        with open_session(cfg) as session:
            reply = control(
                session, topics.ctl(args.node), verb, requester="operator", timeout_s=args.timeout_s
            )
    except zenoh.ZError as exc:
        print(
            f"bench {args.command}: error: cannot reach the router at {args.connect}: {exc}", file=sys.stderr
        )
        return EXIT_BAD_RUN
    except BusError as exc:
        print(f"bench {args.command}: error: {args.node}: {exc}", file=sys.stderr)
        return EXIT_BAD_RUN
    state = reply.state.name
    print(f"{args.node}: {args.command} {'accepted' if reply.accepted else 'refused'} (state {state})"
          + (f": {reply.message}" if reply.message else ""))  # fmt: skip
    return EXIT_OK if reply.accepted else EXIT_BAD_RUN

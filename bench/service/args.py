"""The argument parsers of ``bench serve`` and its client commands (light: no zenoh import)."""

from __future__ import annotations

import argparse
import getpass
import os
import re
from typing import Any

from bench.up_args import add_listen_flags
from bus.targets import TARGET_NAMES
from bus.topics import NAME_PATTERN, name_arg
from specs.argtypes import positive_seconds


def default_identity() -> str:
    """``$BENCH_IDENTITY``, else the login name when it is a valid identity, else ``user``."""
    name = os.environ.get("BENCH_IDENTITY") or getpass.getuser()
    return name if re.fullmatch(NAME_PATTERN, name) else "user"


def add_client_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--to", required=True, metavar="ENDPOINT", help="the service's endpoint (`bench serve --listen`)"
    )
    p.add_argument(
        "--secure", metavar="DIR", help="your identity's certificate from `bench secure init DIR --user NAME`"
    )
    p.add_argument(
        "--as", dest="identity", type=name_arg, default=default_identity(),
        help="your identity (default: $BENCH_IDENTITY or the login name); with --secure, DIR/NAME.crt",
    )  # fmt: skip


def _targets(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [t for t in names if t not in TARGET_NAMES]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated list of {', '.join(TARGET_NAMES)}")
    return names


def _link(text: str) -> tuple[str, str]:
    target, sep, url = text.partition("=")
    if not sep or target not in TARGET_NAMES or not url:
        raise argparse.ArgumentTypeError(f"{text!r}: TARGET=URL with TARGET one of {', '.join(TARGET_NAMES)}")
    return target, url


def _workers(text: str) -> int:
    n = int(text)
    if not 1 <= n <= 64:
        raise argparse.ArgumentTypeError(f"{text}: 1 .. 64")
    return n


def add_service_parsers(sub: Any, set_flag: Any) -> None:
    """Register ``serve``, ``submit``, ``jobs``, ``result`` and ``cancel``."""
    p = sub.add_parser("serve", help="run the bench host's job service (docs/service.md)")
    add_listen_flags(p, "the router identity, CA, ACL and rights.toml of `bench secure init DIR`")
    p.add_argument(
        "--rights",
        metavar="FILE",
        help="who may do what (default: DIR/rights.toml; loopback: docs/service.md)",
    )
    p.add_argument(
        "--targets", type=_targets, default=("sim",),
        help="what the host offers: sim, rig, flight (comma-separated; hardware runs emulated; default: sim)",
    )  # fmt: skip
    p.add_argument(
        "--workers", type=_workers, default=max(1, (os.cpu_count() or 2) // 2),
        help="simulation jobs flown side by side (default: half the cores)",
    )  # fmt: skip
    p.add_argument(
        "--mavlink", action="append", default=[], type=_link, metavar="TARGET=URL",
        help="a hardware target's real link (rig=/dev/ttyACM0, flight=udpin://0.0.0.0:14540); "
        "without one the target runs emulated (repeatable)",
    )  # fmt: skip
    p.add_argument(
        "--store", default="runs/service", help="jobs database and results (default: runs/service)"
    )

    p = sub.add_parser(
        "submit", help="submit a job to a bench service; --wait follows it and prints its JSON"
    )
    p.add_argument("scenario", help="a shipped scenario's name, or a .toml file (sent to the service)")
    p.add_argument(
        "--controller",
        help="an installed law's name (default: the scenario's), or remote: your own `bench node controller` "
        "flies it (the command is printed)",
    )
    p.add_argument("--target", default="sim", choices=TARGET_NAMES, help="sim, rig or flight (default: sim)")
    p.add_argument("--seed", type=int, help="override the scenario's random seed")
    p.add_argument("--realtime", action="store_true", help="sim: pace by the wall clock (hardware always is)")
    p.add_argument("--no-record", action="store_true", help="no recorder: the result JSON and node logs only")
    set_flag(p)
    p.add_argument(
        "--wait", action="store_true", help="follow the job (events on stderr) and print its result"
    )
    p.add_argument("--json", action="store_true", help="one JSON object on stdout (with --wait: bench run's)")
    add_client_flags(p)

    p = sub.add_parser("jobs", help="list the jobs of a bench service (--info: what it offers)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument(
        "--info", action="store_true",
        help="what the service offers instead: targets and their capabilities, laws, scenarios, queue",
    )  # fmt: skip
    add_client_flags(p)

    p = sub.add_parser("result", help="a job's state and result; --download DIR fetches its files")
    p.add_argument("job", type=int, help="the job number")
    p.add_argument(
        "--download", metavar="DIR", help="write the job's files (JSON, Parquet, .rrd, logs) under DIR/job-N"
    )
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    add_client_flags(p)

    p = sub.add_parser("confirm", help="operator: confirm the step a running hardware job asks for")
    p.add_argument("job", type=int, help="the job number")
    p.add_argument("--step", help="the step's name, as the prompt gives it (default: the one pending)")
    add_client_flags(p)

    p = sub.add_parser("cancel", help="cancel a job (a running one stops and its target is made safe)")
    p.add_argument("job", type=int, help="the job number")
    p.add_argument("--timeout-s", type=positive_seconds, default=60.0, help="[s] wait for it to end")
    add_client_flags(p)

"""The argument parsers of ``bench up`` and ``bench node`` (light: ``bench --help`` builds them without
importing the nodes)."""

from __future__ import annotations

import argparse
from typing import Any

from bus.targets import TARGET_NAMES
from bus.topics import name_arg
from nodes.link_faults import add_link_parser
from specs.argtypes import positive_seconds

NODES = ("plant", "controller", "recorder")


def add_up_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``up`` on a sub-parsers object (``bench/cli.py``)."""
    p: argparse.ArgumentParser = sub.add_parser(
        "up", help="fly one scenario with plant, controller and recorder as separate Zenoh processes"
    )
    p.add_argument("scenario", help="a shipped scenario's name (see `bench scenarios`) or a path to a .toml")
    p.add_argument("--controller", help="controller name (see `bench controllers`); default: the scenario's")
    p.add_argument("--seed", type=int, help="override the scenario's random seed")
    add_set_flag(p)
    add_gains_flag(p)
    p.add_argument(
        "--out", help="directory for the recording and node logs (default: runs/<scenario>-<controller>-up)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (bench run's, plus `loop`)")
    p.add_argument(
        "--target",
        default="sim",
        choices=TARGET_NAMES,
        help="plant: the simulation, or the rig / a PX4 vehicle over MAVLink (real time only)",
    )
    p.add_argument(
        "--emulate", action="store_true", help="rig/flight: start the MAVLink emulator of the target too"
    )
    p.add_argument(
        "--mavlink",
        help="rig/flight without --emulate: rig pymavlink URL or serial device (udpin:0.0.0.0:14550, "
        "/dev/ttyACM0); flight MAVSDK URL (udpin://0.0.0.0:14540, serial:///dev/ttyACM0:921600)",
    )
    p.add_argument("--baud", type=int, default=921600, help="[bit/s] rig serial baud rate")
    p.add_argument(
        "--arm", action="store_true", help="real hardware: allow arming (asks for a typed 'yes' on the TTY)"
    )
    p.add_argument(
        "--confirmed-by", metavar="IDENTITY", type=name_arg,
        help="real hardware under `bench serve`: the operator identity that confirmed --arm (instead of the "
        "typed 'yes'); operator steps are then confirmed by a line on stdin",
    )  # fmt: skip
    p.add_argument("--failsafe-land", action="store_true", help="flight: LAND instead of HOLD on failsafe")
    p.add_argument(
        "--emulator-fault",
        action="append",
        default=[],
        metavar="prearm=TEXT|offboard=TEXT",
        help="flight --emulate: make the emulated PX4 refuse arming / offboard with this reason",
    )
    p.add_argument(
        "--realtime", action="store_true", help="pace the plant by the wall clock (default: lockstep)"
    )
    p.add_argument(
        "--view", nargs="?", const="web", choices=("web", "native"), help="stream to a live Rerun viewer"
    )
    p.add_argument(
        "--watchdog-s",
        type=positive_seconds,
        help="[s] command timeout (default: realtime 0.1 sim, the adapter's own on hardware "
        "(rig 0.2, flight 0.3); lockstep 1.0)",
    )
    p.add_argument(
        "--max-state-age-s",
        type=positive_seconds,
        help="[s] realtime: fly a command only while the state it answers is at most this old "
        "(default: one control period; docs/safety.md)",
    )
    p.add_argument(
        "--hold-s",
        type=positive_seconds,
        help="[s] realtime: hold the last fresh command this long, then the plant's level hold until a "
        "fresh one (default: 5 control periods; docs/safety.md)",
    )
    p.add_argument("--vehicle", default="uav1", type=name_arg, help="vehicle name (bench/<vehicle>/...)")
    p.add_argument(
        "--ready-timeout-s", type=positive_seconds, default=90.0, help="[s] wait for every node's ready reply"
    )
    p.add_argument("--no-recorder", action="store_true", help="run without the recorder process")
    p.add_argument(
        "--controller-node", default="controller", type=name_arg, metavar="NAME",
        help="the controller node's name, its identity under --secure (a lab user's own name: bench serve)",
    )  # fmt: skip
    p.add_argument(
        "--connect", metavar="ENDPOINT",
        help="multi-host: every node is a client of the router at ENDPOINT (`bench router`)",
    )  # fmt: skip
    p.add_argument("--secure", metavar="DIR", help="with --connect: identities from `bench secure init DIR`")
    p.add_argument(
        "--remote", action="append", default=[], choices=("plant", "controller", "recorder"),
        help="with --connect: this node runs on another host (`bench node KIND --connect ...`); wait for it "
        "to announce itself with this scenario's digest (repeatable)",
    )  # fmt: skip
    return p


def add_node_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``node`` (``bench node plant|controller|recorder ARGS...``)."""
    p: argparse.ArgumentParser = sub.add_parser(
        "node", help="run one bench node in the foreground (-h after the kind)"
    )
    p.add_argument("kind", choices=NODES)
    p.add_argument("node_args", nargs=argparse.REMAINDER, help="the node's own arguments (e.g. --scenario X)")
    return p


OPERATOR_VERBS = ("arm", "start", "stop", "kill")


def add_listen_flags(p: argparse.ArgumentParser, secure_help: str) -> None:
    """``--listen ENDPOINT`` (repeatable) and ``--secure DIR`` of a process hosting the router."""
    p.add_argument(
        "--listen", action="append", required=True, metavar="ENDPOINT",
        help="tcp/127.0.0.1:7447 on one host; tls/0.0.0.0:7447 with --secure across hosts (repeatable)",
    )  # fmt: skip
    p.add_argument("--secure", metavar="DIR", help=secure_help)


def add_net_parsers(sub: Any) -> None:
    """Register the multi-host commands: ``router``, ``secure init``, ``link``, ``arm|start|stop|kill``."""
    p = sub.add_parser("router", help="run the Zenoh router of a multi-host bench (hosted in Python)")
    add_listen_flags(p, "the router's identity, CA and ACL from `bench secure init DIR`")

    p = sub.add_parser("secure", help="the secure profile: certificates, users and ACL")
    ssub = p.add_subparsers(dest="secure_command", required=True)
    i = ssub.add_parser("init", help="write a CA, per-node certificates, a users file and the ACL into DIR")
    i.add_argument("dir", help="output directory (mode 700; keep it out of git)")
    i.add_argument(
        "--san", action="append", default=[], metavar="IP:ADDR|DNS:NAME",
        help="extra subjectAltName on every certificate, e.g. the router's address IP:10.0.0.5",
    )  # fmt: skip
    i.add_argument("--days", type=int, default=825, help="certificate validity [days]")
    i.add_argument(
        "--user", action="append", default=[], type=name_arg, metavar="NAME",
        help="a person using `bench serve`: certificate, ACL entry, rights (repeatable)",
    )  # fmt: skip

    add_link_parser(sub)

    for verb in OPERATOR_VERBS:
        p = sub.add_parser(
            verb,
            help=f"as the operator, ask the plant node to {verb} (multi-host bench)"
            + ("; `arm JOB --to ENDPOINT`: confirm a hardware job of `bench serve`" if verb == "arm" else ""),
        )
        if verb == "arm":
            p.add_argument("job", nargs="?", type=int, help="with --to: the service's hardware job to arm")
            p.add_argument("--to", metavar="ENDPOINT", help="the service's endpoint (`bench serve --listen`)")
            p.add_argument(
                "--as", dest="identity", type=name_arg, default="operator",
                help="with --to: your identity (an identity with the arm right; default: operator)",
            )  # fmt: skip
        p.add_argument("--connect", required=verb != "arm", metavar="ENDPOINT", help="the router's endpoint")
        p.add_argument("--secure", metavar="DIR", help="the operator's identity from `bench secure init DIR`")
        p.add_argument("--vehicle", default="uav1", type=name_arg, help="vehicle name (bench/<vehicle>/...)")
        p.add_argument("--node", default="plant", type=name_arg, help="the node to ask")
        p.add_argument("--timeout-s", type=positive_seconds, default=5.0, help="[s] wait for the reply")


#: The help of every ``--set`` (run, compare, campaign, up, node, scenarios --digest).
SET_HELP = (
    "override one scenario key, the value in TOML syntax (repeatable): "
    "--set duration_s=10 --set rates.controller_hz=250 --set 'initial.position_ned_m=[1, 0, -2]'"
)


def add_set_flag(p: argparse.ArgumentParser) -> None:
    """``--overlay NAME`` and ``--set KEY=VALUE`` (both repeatable), validated like the scenario file."""
    p.add_argument(
        "--overlay",
        dest="overlays",
        action="append",
        default=[],
        metavar="NAME",
        help="apply a partial scenario over the file, before --set (repeatable): a name of "
        "scenarios/overlays/ (seed_conditions, sensing, noise, tilt_limit, motor_lag, realistic) or a path",
    )
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)


def add_gains_flag(p: argparse.ArgumentParser) -> None:
    """``--gains FILE``: the law's gains from a TOML file (docs/plugins.md "Gains")."""
    p.add_argument(
        "--gains",
        metavar="FILE",
        help="TOML file of NAME = value gains of the flown law (checked by its gains record); "
        "--set gains.NAME=VALUE wins over it",
    )

"""Zenoh session configurations of the bench, as plain JSON5-compatible dicts.

``bus`` never imports zenoh: these helpers build the dict, :func:`to_json5` renders it, and
``nodes.transport.open_session`` turns it into a ``zenoh.Config`` and opens the session.

Two deployments (``docs/bus.md``):

Single host (default)
    Every endpoint on loopback (``tcp/127.0.0.1:<port>``); a non-loopback endpoint raises
    :class:`ConfigError`. Multicast scouting off (nothing leaves the machine). Peers either
    connect to each other directly (:func:`peer_config`) or all connect as clients to one
    Python-hosted router (:func:`client_config` / :func:`router_config`).
Multi host (explicit ``multi_host=True``)
    Clients connect to a router on another machine. Requires authentication: mutual TLS
    (:class:`TlsFiles`, ``tls/`` endpoints, certificate common name = identity) and/or
    user/password (:class:`UserPassword`); the router enforces :func:`bench_acl`.
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from bus.errors import ConfigError, TopicError
from bus.jobs import SERVICE_ROOT
from bus.topics import ROOT, validate_name

#: Host every single-host endpoint uses.
LOOPBACK_HOST = "127.0.0.1"
#: Conventional Zenoh router port (zenohd default).
DEFAULT_ROUTER_PORT = 7447
#: Link protocols that encrypt and authenticate (certificates).
SECURE_PROTOCOLS = frozenset({"tls", "quic"})
_ENDPOINT_RE = re.compile(r"(?P<proto>[a-z][a-z0-9-]*)/(?P<addr>[^#?]+)(?P<rest>[#?].*)?")
_HOSTPORT_RE = re.compile(r"(?:\[(?P<v6>[^\]]+)\]|(?P<host>[^:\[\]]+)):(?P<port>\d{1,5})")

Mode = Literal["peer", "client", "router"]


@dataclass(frozen=True, slots=True)
class Endpoint:
    """A parsed Zenoh locator ``<proto>/<host>:<port>`` (unix sockets: ``host`` is the path, port 0)."""

    proto: str
    host: str
    port: int

    @property
    def is_loopback(self) -> bool:
        """True if only processes of this machine can reach it."""
        if self.proto.startswith("unixsock"):
            return True
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:  # a DNS name other than localhost
            return False


def parse_endpoint(endpoint: str) -> Endpoint:
    """Parse ``tcp/127.0.0.1:7447`` (or ``tls/[::1]:7447``, ``unixsock-stream//tmp/z.sock``).

    Parameters
    ----------
    endpoint : str
        A Zenoh endpoint string; ``#``/``?`` configuration suffixes are allowed and ignored.

    Raises
    ------
    ConfigError
        Not of the form ``<proto>/<host>:<port>`` with a port in 1..65535.
    """
    m = _ENDPOINT_RE.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if m is None:
        raise ConfigError(f"endpoint {endpoint!r} is not '<proto>/<address>'")
    proto, addr = m["proto"], m["addr"]
    if proto.startswith("unixsock"):
        return Endpoint(proto, addr, 0)
    hp = _HOSTPORT_RE.fullmatch(addr)
    if hp is None:
        raise ConfigError(f"endpoint {endpoint!r}: address must be '<host>:<port>'")
    port = int(hp["port"])
    if not 1 <= port <= 65535:
        raise ConfigError(f"endpoint {endpoint!r}: port {port} outside 1..65535")
    return Endpoint(proto, hp["v6"] or hp["host"], port)


def loopback_endpoint(port: int, proto: str = "tcp") -> str:
    """``tcp/127.0.0.1:<port>`` (the single-host default).

    Parameters
    ----------
    port : int
        TCP port, 1..65535 (``bench up`` and the tests take theirs from ``bus/ports.py``).
    proto : str
        Link protocol, ``tcp`` by default.
    """
    if not isinstance(port, int) or isinstance(port, bool) or not 1 <= port <= 65535:
        raise ConfigError(f"port {port!r} outside 1..65535")
    return f"{proto}/{LOOPBACK_HOST}:{port}"


@dataclass(frozen=True, slots=True)
class TlsFiles:
    """PEM files of one identity for mutual TLS (made by ``tools/bench_ca.sh``).

    Parameters
    ----------
    root_ca_certificate : str
        Path of the bench CA certificate (trust anchor for the other side).
    certificate : str
        Path of this identity's certificate; its common name is the identity the router's
        ACL matches (``cert_common_names``).
    private_key : str
        Path of this identity's private key.
    """

    root_ca_certificate: str
    certificate: str
    private_key: str

    def as_zenoh(self, *, listen: bool, connect: bool) -> dict[str, Any]:
        """The ``transport.link.tls`` block (zenoh 1.x keys), mutual TLS on."""
        block: dict[str, Any] = {
            "root_ca_certificate": self.root_ca_certificate,
            "enable_mtls": True,
            "verify_name_on_connect": True,
        }
        if listen:
            block["listen_certificate"] = self.certificate
            block["listen_private_key"] = self.private_key
        if connect:
            block["connect_certificate"] = self.certificate
            block["connect_private_key"] = self.private_key
        return block


def secure_tls(directory: str, name: str) -> TlsFiles:
    """The mutual-TLS files of identity ``name`` in a ``bench secure init`` directory; a missing
    file is a :class:`ConfigError` naming it (so a node never starts half-secured)."""
    files = TlsFiles(f"{directory}/ca.crt", f"{directory}/{name}.crt", f"{directory}/{name}.key")
    for f in (files.root_ca_certificate, files.certificate, files.private_key):
        if not os.path.isfile(f):
            raise ConfigError(f"{f}: no such file (make it with `bench secure init {directory}`)")
    return files


def connect_config(
    endpoint: str, *, secure_dir: str | None, identity: str, connect_timeout_ms: int | None = None
) -> dict[str, Any]:
    """A client of the router at ``endpoint``, as ``identity`` (its certificate in ``secure_dir``).

    Loopback without ``secure_dir`` is the plain single-host profile; anything that leaves the
    machine needs ``secure_dir`` (mutual TLS on a ``tls/`` endpoint), through the same checks as
    every other config (:func:`check_endpoints`)."""
    parsed = parse_endpoint(endpoint)
    tls = secure_tls(secure_dir, identity) if secure_dir else None
    if not parsed.is_loopback and tls is None:
        raise ConfigError(f"--connect {endpoint}: leaves this machine; give --secure DIR (mutual TLS)")
    return client_config(
        [endpoint], multi_host=not parsed.is_loopback, tls=tls, connect_timeout_ms=connect_timeout_ms
    )


@dataclass(frozen=True, slots=True)
class UserPassword:
    """User/password credentials of one identity (zenoh ``transport.auth.usrpwd``).

    The user name is the identity the router's ACL matches (``usernames``). Keep passwords
    out of the repository: read them from a file or the environment.
    """

    user: str
    password: str

    def __post_init__(self) -> None:
        validate_name(self.user, "user")
        if not self.password or ":" in self.password or "\n" in self.password:
            raise ConfigError("password must be non-empty and contain no ':' or newline")

    def __repr__(self) -> str:  # never print the password
        return f"UserPassword(user={self.user!r}, password='***')"


def check_endpoints(endpoints: Sequence[str], *, multi_host: bool, tls: bool) -> list[str]:
    """Validate endpoints against the deployment's security rules; return them as a list.

    Parameters
    ----------
    endpoints : sequence of str
        Listen or connect endpoints.
    multi_host : bool
        False (default deployment): every endpoint must be loopback. True: any host.
    tls : bool
        Whether TLS credentials are configured; with TLS, every non-loopback endpoint must
        use a secure protocol (``tls`` or ``quic``) so no clear-text link leaves the machine.

    Raises
    ------
    ConfigError
        A non-loopback endpoint without ``multi_host``, or a clear-text one under TLS.
    """
    if isinstance(endpoints, str):
        raise ConfigError("endpoints must be a sequence of strings, not one string")
    out: list[str] = []
    for ep in endpoints:
        parsed = parse_endpoint(ep)
        if not parsed.is_loopback:
            if not multi_host:
                raise ConfigError(
                    f"endpoint {ep!r} is not loopback; single-host configurations bind/connect to "
                    f"{LOOPBACK_HOST} only (choose the multi-host configuration explicitly, with TLS/auth)"
                )
            if tls and parsed.proto not in SECURE_PROTOCOLS:
                raise ConfigError(f"endpoint {ep!r} leaves the machine in clear text; use tls/ or quic/")
        out.append(ep)
    return out


def _base(mode: Mode, listen: list[str], connect: list[str], *, gossip: bool) -> dict[str, Any]:
    return {
        "mode": mode,
        "listen": {"endpoints": listen},
        "connect": {"endpoints": connect},
        "scouting": {
            # Nothing is ever announced on the LAN: endpoints are explicit.
            "multicast": {"enabled": False},
            # Gossip only tells already-connected peers about each other (full mesh on one
            # host); it never finds anything new on the network.
            "gossip": {"enabled": gossip},
        },
    }


def _security(
    cfg: dict[str, Any],
    *,
    multi_host: bool,
    tls: TlsFiles | None,
    auth: UserPassword | None,
    users_file: str | None,
    listen: bool,
    connect: bool,
) -> None:
    if multi_host and tls is None and auth is None and users_file is None:
        raise ConfigError("a multi-host configuration needs TLS credentials and/or user/password auth")
    transport: dict[str, Any] = {}
    if tls is not None:
        transport["link"] = {"tls": tls.as_zenoh(listen=listen, connect=connect)}
    usrpwd: dict[str, Any] = {}
    if auth is not None:
        usrpwd.update({"user": auth.user, "password": auth.password})
    if users_file is not None:
        usrpwd["dictionary_file"] = users_file
    if usrpwd:
        transport["auth"] = {"usrpwd": usrpwd}
    if transport:
        cfg["transport"] = transport


def peer_config(
    listen_port: int | None,
    connect_ports: Sequence[int] = (),
    *,
    gossip: bool = True,
) -> dict[str, Any]:
    """Single-host peer: listen on ``tcp/127.0.0.1:<listen_port>``, connect to the given ports.

    Parameters
    ----------
    listen_port : int or None
        Port this process listens on (None: connect only).
    connect_ports : sequence of int
        Loopback ports of peers to connect to.
    gossip : bool
        Gossip scouting among connected peers, so three or more peers form a full mesh
        (peers do not route for each other). Engineering choice: on; it can only reveal
        loopback endpoints.

    Examples
    --------
    >>> peer_config(7447)["listen"]["endpoints"]
    ['tcp/127.0.0.1:7447']
    """
    listen = [] if listen_port is None else [loopback_endpoint(listen_port)]
    connect = [loopback_endpoint(p) for p in connect_ports]
    if not listen and not connect:
        raise ConfigError("a peer needs a listen port or at least one port to connect to")
    return _base("peer", listen, connect, gossip=gossip)


def client_config(
    connect: Sequence[str],
    *,
    multi_host: bool = False,
    tls: TlsFiles | None = None,
    auth: UserPassword | None = None,
    connect_timeout_ms: int | None = None,
) -> dict[str, Any]:
    """A client of one (or more, for fail-over) router(s).

    Parameters
    ----------
    connect : sequence of str
        Router endpoints, e.g. ``["tcp/127.0.0.1:7447"]``; loopback unless ``multi_host``.
    multi_host : bool
        Allow non-loopback routers; then ``tls`` and/or ``auth`` is required.
    tls : TlsFiles, optional
        Mutual-TLS identity; non-loopback endpoints must then be ``tls/``.
    auth : UserPassword, optional
        User/password identity.
    connect_timeout_ms : int, optional
        [ms] Keep trying to reach the router this long (default
        :data:`CLIENT_CONNECT_TIMEOUT_MS`; an operator's one-off request uses less).
    """
    eps = check_endpoints(connect, multi_host=multi_host, tls=tls is not None)
    if not eps:
        raise ConfigError("a client needs at least one router endpoint")
    cfg = _base("client", [], eps, gossip=False)
    # nodes may start before their router: keep trying for CLIENT_CONNECT_TIMEOUT_MS, then fail
    cfg["connect"]["timeout_ms"] = (
        CLIENT_CONNECT_TIMEOUT_MS if connect_timeout_ms is None else connect_timeout_ms
    )
    cfg["connect"]["retry"] = {"period_init_ms": 250, "period_max_ms": 2000, "period_increase_factor": 2}
    _security(cfg, multi_host=multi_host, tls=tls, auth=auth, users_file=None, listen=False, connect=True)
    return cfg


#: [ms] How long a client keeps trying to reach its router before its session fails (a clear
#: one-line error then). Engineering choice: the router may come up a few seconds after a node.
CLIENT_CONNECT_TIMEOUT_MS = 15000


def router_config(
    listen: Sequence[str],
    *,
    multi_host: bool = False,
    tls: TlsFiles | None = None,
    users_file: str | None = None,
    acl: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A router (hosted in Python by ``python -m nodes.transport router``).

    Parameters
    ----------
    listen : sequence of str
        Endpoints to listen on; loopback unless ``multi_host``.
    multi_host : bool
        Allow non-loopback listen endpoints (``tls/0.0.0.0:7447``); needs ``tls`` or ``users_file``.
    tls : TlsFiles, optional
        Router identity for mutual TLS (clients must present a certificate of the same CA).
    users_file : str, optional
        Path of the zenoh user/password dictionary (``user:password`` per line); when
        given, only listed users can connect.
    acl : mapping, optional
        The ``access_control`` block (see :func:`bench_acl`).
    """
    eps = check_endpoints(listen, multi_host=multi_host, tls=tls is not None)
    if not eps:
        raise ConfigError("a router needs at least one listen endpoint")
    cfg = _base("router", eps, [], gossip=False)
    _security(
        cfg, multi_host=multi_host, tls=tls, auth=None, users_file=users_file, listen=True, connect=False
    )
    if acl is not None:
        cfg["access_control"] = dict(acl)
    return cfg


_ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
]


def _subject(sid: str, names: Sequence[str], by: Literal["usernames", "cert_common_names"]) -> dict[str, Any]:
    if not names:
        raise ConfigError(f"ACL role {sid!r} has no identity")
    return {"id": sid, by: list(names)}


def bench_acl(
    *,
    controllers: Sequence[str],
    operators: Sequence[str],
    plants: Sequence[str],
    observers: Sequence[str] = (),
    users: Sequence[str] = (),
    by: Literal["usernames", "cert_common_names"] = "usernames",
) -> dict[str, Any]:
    """The router's access-control list (default deny): who may write, serve and ask what.

    An identity (user name or TLS certificate common name, per ``by``) is also the name of the
    node it runs, so the keys a node owns carry its identity:

    - everyone listed: receive everything; declare subscribers and liveliness subscribers
      anywhere under ``bench/``; query ``ready``; and on its *own* keys only: put
      ``health/<id>``, ``event/<id>`` and ``outcome/<id>``, declare the queryables ``ctl/<id>`` and
      ``ready/<id>`` and reply on them, hold the liveliness token ``alive/<id>``;
    - ``plants``: also put ``state``;
    - ``controllers``: also put ``cmd`` (the answer: command, observer record, reference);
    - ``operators``: also query ``ctl/*`` (arm, disarm, start, stop, kill) and put
      ``operator/confirm``.

    - everyone listed, ``users`` too: ask the job service (``bench serve``, ``bus.jobs``) what it
      offers (``benchsvc/info``), and ask it under their *own* name only (query and subscribe
      ``benchsvc/<id>/**``, receive its replies and job events there). The service, on the
      router's own session, decides what each identity may do (``bench/service/rights.py``);
    - ``users``: also put ``cmd`` on the vehicle named after themselves (``bench/<id>/cmd``), so a
      user's own controller node flies their ``--controller remote`` job and no one else's.

    - ``controllers`` and ``users`` (whose own controller node flies their remote job): never
      receive the ``log`` (the plant's blocks for the recorder, whose states carry the simulator's
      truth: exact pose, wind, disturbances). A deny rule, which Zenoh's ACL puts before every
      allow: a controller under test gets what a real vehicle's telemetry would give it, even one
      that subscribes to ``bench/**`` on purpose. So an identity that records is never a
      controller's too.

    So a read-only identity (a recorder, a dashboard) can put nothing but its own heartbeat and
    events, cannot answer a query for another node (a fake "accepted" to the operator's KILL)
    and cannot put the plant's ``exit`` event; a controller cannot arm; only the plant's
    identity answers ``ctl/plant``. Anything else is refused at the router: a denied query
    never reaches the node, so the requester sees no reply (``NobodyListening``).

    Parameters
    ----------
    controllers, operators, plants : sequence of str
        Identities of each role (plants: sim plant, rig and flight adapters).
    observers : sequence of str
        Read-only identities (recorders, dashboards).
    users : sequence of str
        Identities that only use the job service (people submitting jobs).
    by : {"usernames", "cert_common_names"}
        Which authentication identifies the subjects.
    """
    everyone = sorted({*controllers, *operators, *plants, *observers, *users})
    for name in everyone:
        try:
            validate_name(name, "ACL identity (it names its node's keys)")
        except TopicError as exc:
            raise ConfigError(str(exc)) from None
    b = f"{ROOT}/*"

    def rule(
        rid: str, flow: str, messages: list[str], keys: list[str], permission: str = "allow"
    ) -> dict[str, Any]:
        return {"id": rid, "permission": permission, "flows": [flow], "messages": messages, "key_exprs": keys}

    rules = [
        rule("deliver", "egress", _ALL_MESSAGES, [f"{ROOT}/**"]),
        rule(
            "read",
            "ingress",
            ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            [f"{ROOT}/**"],
        ),
        rule("ready_query", "ingress", ["query"], [f"{b}/ready/*"]),
        rule("state_put", "ingress", ["put"], [f"{b}/state", f"{b}/log"]),
        rule("command_put", "ingress", ["put"], [f"{b}/cmd"]),
        rule("control_query", "ingress", ["query"], [f"{b}/ctl/*"]),
        rule("operator_put", "ingress", ["put"], [f"{b}/operator/confirm"]),
        rule("service_info_ask", "ingress", ["query"], [f"{SERVICE_ROOT}/info"]),
        rule("service_info_answer", "egress", ["reply"], [f"{SERVICE_ROOT}/info"]),
        rule("truth_withheld", "egress", ["put"], [f"{b}/log"], permission="deny"),
    ]
    subjects = [
        _subject("everyone", everyone, by),
        _subject("plants", plants, by),
        _subject("controllers", controllers, by),
        _subject("operators", operators, by),
    ]
    policies: list[dict[str, Any]] = [
        {
            "rules": ["deliver", "read", "ready_query", "service_info_ask", "service_info_answer"],
            "subjects": ["everyone"],
        },
        {"rules": ["state_put"], "subjects": ["plants"]},
        {"rules": ["command_put"], "subjects": ["controllers"]},
        {"rules": ["control_query", "operator_put"], "subjects": ["operators"]},
        {"rules": ["truth_withheld"], "subjects": ["controllers"]},
    ]
    if users:
        subjects.append(_subject("users", users, by))
        policies.append({"rules": ["truth_withheld"], "subjects": ["users"]})
    for name in everyone:  # the keys each identity owns
        rules += [
            rule(
                f"own_put_{name}",
                "ingress",
                ["put"],
                [f"{b}/health/{name}", f"{b}/event/{name}", f"{b}/outcome/{name}"],
            ),
            rule(
                f"own_serve_{name}",
                "ingress",
                ["declare_queryable", "reply"],
                [f"{b}/ctl/{name}", f"{b}/ready/{name}"],
            ),
            rule(f"own_alive_{name}", "ingress", ["liveliness_token"], [f"{b}/alive/{name}"]),
            rule(
                f"own_ask_{name}", "ingress", ["query", "declare_subscriber"], [f"{SERVICE_ROOT}/{name}/**"]
            ),
            rule(f"own_answers_{name}", "egress", ["reply", "put"], [f"{SERVICE_ROOT}/{name}/**"]),
        ]
        subjects.append(_subject(f"id_{name}", [name], by))
        policies.append(
            {
                "rules": [
                    f"own_put_{name}",
                    f"own_serve_{name}",
                    f"own_alive_{name}",
                    f"own_ask_{name}",
                    f"own_answers_{name}",
                ],
                "subjects": [f"id_{name}"],
            }
        )
    for name in sorted({*users, *operators}):  # a person's remote controller flies their own vehicle
        rules.append(rule(f"own_vehicle_cmd_{name}", "ingress", ["put"], [f"{ROOT}/{name}/cmd"]))
        policies.append({"rules": [f"own_vehicle_cmd_{name}"], "subjects": [f"id_{name}"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def to_json5(cfg: Mapping[str, Any]) -> str:
    """Render a config dict as JSON (valid JSON5) for ``zenoh.Config.from_json5``."""
    return json.dumps(cfg, indent=1, sort_keys=True)


def listen_endpoints(cfg: Mapping[str, Any]) -> list[str]:
    """The listen endpoints of a config dict (empty list if none)."""
    return list(cfg.get("listen", {}).get("endpoints", []))


def connect_endpoints(cfg: Mapping[str, Any]) -> list[str]:
    """The connect endpoints of a config dict (empty list if none)."""
    return list(cfg.get("connect", {}).get("endpoints", []))

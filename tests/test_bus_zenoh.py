"""Zenoh on loopback: pub/sub of bus messages, control queries, nobody-listening, ACL + auth, TLS."""

from __future__ import annotations

import contextlib
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from bus import (
    ControlError,
    ControlReplyMsg,
    ControlRequestMsg,
    ControlVerb,
    EventMsg,
    NobodyListening,
    NodeState,
    RejectCounter,
    RequestTimeout,
    StateMsg,
    TorqueCommandMsg,
    VehicleTopics,
    decode_as,
    encode,
)
from bus.config import TlsFiles, UserPassword, bench_acl, client_config, peer_config, router_config
from nodes.transport import (
    control,
    open_session,
    ready_reply,
    request,
    serve_control,
    subscribe,
)

pytestmark = pytest.mark.sockets
ROOT = Path(__file__).resolve().parents[1]
T = VehicleTopics("uav1")
DEADLINE_S = 10.0  # liveness bound only (no test asserts speed)


def wait_for(pred: Callable[[], bool], what: str) -> None:
    end = time.monotonic() + DEADLINE_S
    while not pred():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


def matching(entity: Any) -> bool:
    """Whether a publisher/querier has a matching subscriber/queryable (the zenoh stub says
    ``bool``, the 1.10 runtime returns a ``MatchingStatus``; accept both)."""
    status = entity.matching_status
    return bool(getattr(status, "matching", status))


def state_msg(seq: int = 1) -> StateMsg:
    return StateMsg(
        seq=seq,
        t_sim_us=1000 * seq,
        t_mono_ns=time.monotonic_ns(),
        position_ned_m=(0.0, 0.0, -1.0),
        velocity_ned_m_s=(float("nan"),) * 3,
        euler_rad=(0.0, 0.0, 0.1),
        body_rates_rad_s=(0.0, 0.0, 0.0),
        fresh_xy=True,
        fresh_z=True,
    )


def cmd_msg(tick: int) -> TorqueCommandMsg:
    return TorqueCommandMsg(
        seq=tick,
        t_sim_us=1000 * tick,
        t_mono_ns=time.monotonic_ns(),
        tick=tick,
        state_seq=tick,
        state_t_mono_ns=0,
        armed=True,
        thrust_n=17.7,
        torque_nm=(0.0, 0.0, 0.0),
    )


class Node:
    """A plant-like node: collects commands, serves ctl with a recorded handler."""

    def __init__(self, session: zenoh.Session, name: str = "plant") -> None:
        self.name = name
        self.commands: list[TorqueCommandMsg] = []
        self.requests: list[ControlRequestMsg] = []
        self.rejects = RejectCounter(name)
        self.state: NodeState = NodeState.READY
        self._lock = threading.Lock()
        self.sub = subscribe(session, T.cmd, TorqueCommandMsg, self._on_cmd, self.rejects)
        self.ctl = serve_control(session, T.ctl(name), self._on_ctl, self.rejects)

    def _on_cmd(self, _key: str, msg: TorqueCommandMsg) -> None:
        with self._lock:
            self.commands.append(msg)

    def _on_ctl(self, req: ControlRequestMsg) -> ControlReplyMsg:
        with self._lock:
            self.requests.append(req)
            if req.verb is ControlVerb.ARM and self.state is NodeState.READY:
                self.state = NodeState.ARMED
        reply = ready_reply(self.name, self.state, req.verb)
        return reply


@pytest.fixture
def pair(free_port: Callable[[], int]) -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    port = free_port()
    with open_session(peer_config(port)) as a, open_session(peer_config(None, [port])) as b:
        wait_for(lambda: len(b.info.peers_zid()) == 1, "peers to connect")
        yield a, b


def test_state_and_command_messages_cross_between_two_peers(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    plant_s, ctrl_s = pair
    plant = Node(plant_s)
    got_states: list[StateMsg] = []
    ctrl_rejects = RejectCounter("controller")
    subscribe(ctrl_s, T.state, StateMsg, lambda _k, m: got_states.append(m), ctrl_rejects)
    state_pub = plant_s.declare_publisher(T.state)
    cmd_pub = ctrl_s.declare_publisher(T.cmd)
    wait_for(lambda: matching(state_pub) and matching(cmd_pub), "matching")
    state_pub.put(encode(state_msg(1)))
    wait_for(lambda: len(got_states) == 1, "the state message")
    assert got_states[0].seq == 1 and got_states[0].euler_rad == (0.0, 0.0, 0.1)
    cmd_pub.put(b"not a message")  # dropped and counted by the plant, never delivered as a command
    cmd_pub.put(encode(cmd_msg(1)))
    wait_for(lambda: len(plant.commands) == 1, "the command message")
    assert plant.commands[0].tick == 1 and plant.commands[0].thrust_n == 17.7
    wait_for(lambda: plant.rejects.total == 1, "the garbage to be counted")
    assert plant.rejects.counts == {"size": 1}


def test_control_query_gets_the_nodes_typed_reply(pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    plant_s, op_s = pair
    plant = Node(plant_s)
    querier = op_s.declare_querier(T.ctl("plant"))
    wait_for(lambda: matching(querier), "queryable")
    reply = control(op_s, T.ctl("plant"), ControlVerb.ARM, requester="operator", timeout_s=5.0)
    assert reply.accepted and reply.state is NodeState.ARMED and reply.node == "plant"
    assert [r.verb for r in plant.requests] == [ControlVerb.ARM]


def test_query_with_nobody_listening_raises_nobody_listening(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    _, op_s = pair
    with pytest.raises(NobodyListening):
        request(op_s, T.ctl("ghost"), b"", timeout_s=1.0)
    with pytest.raises(NobodyListening):
        control(op_s, T.ctl("ghost"), ControlVerb.KILL, requester="operator", timeout_s=1.0)


def test_silent_queryable_raises_request_timeout(pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair
    held: list[zenoh.Query] = []
    a.declare_queryable(T.ctl("sleepy"), held.append)  # never answers
    querier = b.declare_querier(T.ctl("sleepy"))
    wait_for(lambda: matching(querier), "queryable")
    with pytest.raises(RequestTimeout):
        request(b, T.ctl("sleepy"), b"", timeout_s=0.3)
    for q in held:
        q.drop()  # type: ignore[no-untyped-call]


def test_malformed_control_request_gets_an_error_reply_and_is_counted(
    pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    plant_s, op_s = pair
    plant = Node(plant_s)
    querier = op_s.declare_querier(T.ctl("plant"))
    wait_for(lambda: matching(querier), "queryable")
    replies = request(op_s, T.ctl("plant"), b"ARM!", timeout_s=5.0)
    assert replies[0].err is not None and b"size" in replies[0].err.payload.to_bytes()
    assert plant.requests == [] and plant.rejects.counts == {"size": 1}


# --------------------------------------------------------------------------- ACL + auth
USERS = {
    "controller": "pw-ctrl",
    "operator": "pw-op",
    "plant": "pw-plant",
    "intruder": "pw-intruder",
    "recorder": "pw-rec",
    "alice": "pw-alice",
}


@pytest.fixture
def acl_router(free_port: Callable[[], int], tmp_path: Path) -> Iterator[str]:
    users = tmp_path / "users.txt"
    users.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    users.chmod(0o600)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    acl = bench_acl(
        controllers=["controller"],
        operators=["operator"],
        plants=["plant"],
        observers=["intruder", "recorder"],
        users=["alice"],
    )
    with open_session(router_config([endpoint], users_file=str(users), acl=acl)):
        yield endpoint


def as_user(
    endpoint: str, user: str, password: str | None = None, connect_timeout_ms: int | None = None
) -> zenoh.Session:
    auth = UserPassword(user, USERS[user] if password is None else password)
    return open_session(client_config([endpoint], auth=auth, connect_timeout_ms=connect_timeout_ms))


def test_unauthorized_session_cannot_command_or_arm(acl_router: str) -> None:
    with (
        as_user(acl_router, "plant") as plant_s,
        as_user(acl_router, "controller") as ctrl_s,
        as_user(acl_router, "operator") as op_s,
        as_user(acl_router, "intruder") as bad_s,
    ):
        plant = Node(plant_s)
        good_pub = ctrl_s.declare_publisher(T.cmd)
        bad_pub = bad_s.declare_publisher(T.cmd)
        wait_for(lambda: matching(good_pub) and matching(bad_pub), "matching")
        bad_pub.put(encode(cmd_msg(1000)))
        good_pub.put(encode(cmd_msg(1)))
        wait_for(lambda: len(plant.commands) >= 1, "the controller's command")
        time.sleep(0.3)  # give the intruder's put every chance to (wrongly) arrive
        assert [c.tick for c in plant.commands] == [1]

        with pytest.raises(NobodyListening):  # the router drops the intruder's query
            control(bad_s, T.ctl("plant"), ControlVerb.ARM, requester="intruder", timeout_s=1.0)
        assert plant.requests == [] and plant.state is NodeState.READY
        reply = control(op_s, T.ctl("plant"), ControlVerb.ARM, requester="operator", timeout_s=5.0)
        assert reply.accepted and plant.state is NodeState.ARMED
        # the controller may command but not arm/kill
        with pytest.raises(NobodyListening):
            control(ctrl_s, T.ctl("plant"), ControlVerb.KILL, requester="controller", timeout_s=1.0)
        assert [r.requester for r in plant.requests] == ["operator"]


def test_no_controller_receives_the_log_with_the_truth_even_subscribed_to_everything(acl_router: str) -> None:
    # the log's states carry the simulator's truth: the recorder gets it, a controller under test
    # (a lab's, or a user's own node for a remote job) gets the state a real vehicle would give
    with contextlib.ExitStack() as stack:
        s = {
            who: stack.enter_context(as_user(acl_router, who))
            for who in ("plant", "controller", "alice", "recorder")
        }
        got: dict[str, list[str]] = {"controller": [], "alice": [], "recorder": []}
        subs = [
            s[who].declare_subscriber(
                "bench/**", lambda sample, who=who: got[who].append(str(sample.key_expr))
            )
            for who in got
        ]
        pubs = [s["plant"].declare_publisher(T.log), s["plant"].declare_publisher(T.state)]
        wait_for(lambda: all(matching(p) for p in pubs), "the subscribers")
        for p in pubs:
            p.put(b"x")
        wait_for(lambda: sorted(got["recorder"]) == sorted([T.log, T.state]), "the recorder's log and state")
        wait_for(lambda: got["controller"] == got["alice"] == [T.state], "the controllers' state")
        time.sleep(0.3)  # give the log every chance to (wrongly) arrive
        assert got["controller"] == got["alice"] == [T.state], got
        assert subs  # declared for the sessions' lifetime


@pytest.mark.slow
def test_sessions_without_valid_credentials_cannot_connect(acl_router: str) -> None:
    # each refused session keeps retrying (every 0.25-2 s) until its connect timeout: 2 s here, not
    # the nodes' 15 s, is still several refused attempts
    with pytest.raises(zenoh.ZError):
        as_user(acl_router, "controller", password="wrong", connect_timeout_ms=2000)
    with pytest.raises(zenoh.ZError):
        open_session(client_config([acl_router], connect_timeout_ms=2000))  # anonymous


# --------------------------------------------------------------------------- TLS + CN ACL
@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed")
    out = tmp_path_factory.mktemp("certs")
    subprocess.run(
        [
            "bash",
            str(ROOT / "tools" / "bench_ca.sh"),
            str(out),
            "router",
            "plant",
            "controller",
            "intruder",
            "recorder",
            "operator",
        ],  # fmt: skip
        check=True,
        capture_output=True,
    )
    return out


def tls(certs: Path, name: str) -> TlsFiles:
    return TlsFiles(str(certs / "ca.crt"), str(certs / f"{name}.crt"), str(certs / f"{name}.key"))


def test_mutual_tls_identities_gate_the_command_key(certs: Path, free_port: Callable[[], int]) -> None:
    endpoint = f"tls/localhost:{free_port()}"
    acl = bench_acl(
        controllers=["controller"],
        operators=["operator"],
        plants=["plant"],
        observers=["intruder"],
        by="cert_common_names",
    )
    router_cfg: dict[str, Any] = router_config([endpoint], tls=tls(certs, "router"), acl=acl)
    with (
        open_session(router_cfg),
        open_session(client_config([endpoint], tls=tls(certs, "plant"))) as plant_s,
        open_session(client_config([endpoint], tls=tls(certs, "controller"))) as ctrl_s,
        open_session(client_config([endpoint], tls=tls(certs, "intruder"))) as bad_s,
    ):
        plant = Node(plant_s)
        good_pub = ctrl_s.declare_publisher(T.cmd)
        bad_pub = bad_s.declare_publisher(T.cmd)
        wait_for(lambda: matching(good_pub) and matching(bad_pub), "matching")
        bad_pub.put(encode(cmd_msg(1000)))
        good_pub.put(encode(cmd_msg(2)))
        wait_for(lambda: len(plant.commands) >= 1, "the controller's command")
        time.sleep(0.3)
        assert [c.tick for c in plant.commands] == [2]


# --------------------------------------------------------------------------- forged actions
@pytest.fixture(params=["usrpwd", "mtls"])
def secure(
    request: pytest.FixtureRequest, free_port: Callable[[], int], tmp_path: Path
) -> Iterator[dict[str, zenoh.Session]]:
    """Sessions of plant, controller, operator and recorder (read-only) behind an ACL router, on
    the user/password profile and on the mutual-TLS one."""
    names = ("plant", "controller", "operator", "recorder")
    if request.param == "usrpwd":
        users = tmp_path / "users.txt"
        users.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
        users.chmod(0o600)
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        acl = bench_acl(
            controllers=["controller"], operators=["operator"], plants=["plant"], observers=["recorder"]
        )
        router_cfg = router_config([endpoint], users_file=str(users), acl=acl)

        def session(name: str) -> zenoh.Session:
            return as_user(endpoint, name)
    else:
        certs = request.getfixturevalue("certs")
        endpoint = f"tls/localhost:{free_port()}"
        acl = bench_acl(
            controllers=["controller"], operators=["operator"], plants=["plant"], observers=["recorder"],
            by="cert_common_names",
        )  # fmt: skip
        router_cfg = router_config([endpoint], tls=tls(certs, "router"), acl=acl)

        def session(name: str) -> zenoh.Session:
            return open_session(client_config([endpoint], tls=tls(certs, name)))

    with open_session(router_cfg):
        sessions = {n: session(n) for n in names}
        try:
            yield sessions
        finally:
            for s in sessions.values():
                s.close()


def test_a_read_only_identity_cannot_forge_the_plants_exit_event(secure: dict[str, zenoh.Session]) -> None:
    # issue #14 item 3: the recorder identity's forged exit event made the controller leave
    got: list[tuple[str, str]] = []
    lock = threading.Lock()

    def on_event(sample: zenoh.Sample) -> None:
        with lock:
            got.append((str(sample.key_expr), decode_as(sample.payload.to_bytes(), EventMsg).kind))

    sub = secure["controller"].declare_subscriber(T.every_node("event"), on_event)
    forged = secure["recorder"].declare_publisher(T.event("plant"))
    own = secure["recorder"].declare_publisher(T.event("recorder"))
    real = secure["plant"].declare_publisher(T.event("plant"))
    wait_for(lambda: matching(real) and matching(own), "matching")
    ev = EventMsg(seq=0, t_sim_us=0, t_mono_ns=0, kind="exit", message="forged", exit_reason="completed")
    forged.put(encode(ev))
    own.put(encode(EventMsg(seq=0, t_sim_us=0, t_mono_ns=0, kind="note", message="mine")))
    real.put(encode(EventMsg(seq=0, t_sim_us=0, t_mono_ns=0, kind="start", message="")))
    wait_for(lambda: len(got) >= 2, "the allowed events")
    time.sleep(0.3)  # every chance for the forged one to (wrongly) arrive
    del sub
    assert sorted(got) == [("bench/uav1/event/plant", "start"), ("bench/uav1/event/recorder", "note")]


def test_only_the_plant_identity_answers_the_operators_kill(secure: dict[str, zenoh.Session]) -> None:
    # issue #14 item 3: the recorder identity declared ctl/plant and answered KILL with "accepted"
    fake = serve_control(
        secure["recorder"],
        T.ctl("plant"),
        lambda req: ready_reply("plant", NodeState.FAULT, req.verb),
        RejectCounter("fake"),
    )
    with pytest.raises(NobodyListening):  # the fake queryable never got through the router
        control(secure["operator"], T.ctl("plant"), ControlVerb.KILL, requester="operator", timeout_s=1.0)
    plant = Node(secure["plant"])
    querier = secure["operator"].declare_querier(T.ctl("plant"))  # the real queryable has propagated
    wait_for(lambda: matching(querier), "the plant's ctl queryable to reach the operator")
    reply = control(secure["operator"], T.ctl("plant"), ControlVerb.KILL, requester="operator", timeout_s=5.0)
    assert reply.node == "plant" and [r.verb for r in plant.requests] == [ControlVerb.KILL]
    fake.undeclare()  # (a session's own queryable answers its own queries without the router)
    # the recorder may not send control queries, nor put state or commands
    with pytest.raises(NobodyListening):
        control(secure["recorder"], T.ctl("plant"), ControlVerb.ARM, requester="recorder", timeout_s=1.0)
    bad_cmd = secure["recorder"].declare_publisher(T.cmd)
    wait_for(lambda: matching(bad_cmd), "matching")
    bad_cmd.put(encode(cmd_msg(5)))
    time.sleep(0.3)
    assert plant.commands == [] and [r.verb for r in plant.requests] == [ControlVerb.KILL]


# --------------------------------------------------------------------------- router CLI
def test_python_hosted_router_cli_relays_between_clients(free_port: Callable[[], int]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "nodes.transport", "router", "--listen", endpoint],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        assert "[router] listening" in proc.stdout.readline()

        def connect() -> zenoh.Session:
            end = time.monotonic() + DEADLINE_S
            while True:
                try:
                    return open_session(client_config([endpoint]))
                except zenoh.ZError:
                    if time.monotonic() > end:
                        raise
                    time.sleep(0.05)

        with connect() as a, connect() as b:
            got: list[bytes] = []
            a.declare_subscriber(T.state, lambda s: got.append(s.payload.to_bytes()))
            pub = b.declare_publisher(T.state)
            wait_for(lambda: matching(pub), "matching through the router")
            pub.put(encode(state_msg(3)))
            wait_for(lambda: len(got) == 1, "the relayed state")
            assert decode_as(got[0], StateMsg).seq == 3
    finally:
        proc.terminate()
        proc.wait(timeout=DEADLINE_S)
    assert proc.returncode == 0


def test_control_error_reply_raises_control_error(pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    a, b = pair

    def broken(_req: ControlRequestMsg) -> ControlReplyMsg:
        raise RuntimeError("actuator driver not loaded")

    serve_control(a, T.ctl("rig"), broken)
    querier = b.declare_querier(T.ctl("rig"))
    wait_for(lambda: matching(querier), "queryable")
    with pytest.raises(ControlError, match="actuator driver not loaded"):
        control(b, T.ctl("rig"), ControlVerb.ARM, requester="operator", timeout_s=5.0)

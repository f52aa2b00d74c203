"""Topic names and session configurations: validated names, loopback-only by default."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bus.config import (
    TlsFiles,
    UserPassword,
    bench_acl,
    check_endpoints,
    client_config,
    connect_endpoints,
    listen_endpoints,
    parse_endpoint,
    peer_config,
    router_config,
    to_json5,
)
from bus.errors import ConfigError, TopicError
from bus.topics import VehicleTopics, all_vehicles, key, node_key, parse_key, validate_name

TLS = TlsFiles(root_ca_certificate="ca.crt", certificate="router.crt", private_key="router.key")


def test_vehicle_topics_follow_the_documented_layout() -> None:
    t = VehicleTopics("uav1")
    assert (t.state, t.cmd, t.log) == ("bench/uav1/state", "bench/uav1/cmd", "bench/uav1/log")
    assert t.event("plant") == "bench/uav1/event/plant"  # each node writes its own event key
    assert t.alive("recorder") == "bench/uav1/alive/recorder"
    assert t.every_node("event") == "bench/uav1/event/*"
    assert t.health("plant") == "bench/uav1/health/plant"
    assert t.ctl("controller") == "bench/uav1/ctl/controller"
    assert t.ready("recorder") == "bench/uav1/ready/recorder"
    assert all_vehicles("state") == "bench/*/state"
    assert all_vehicles("health") == "bench/*/health/*"


@pytest.mark.parametrize(
    "name", ["", "*", "**", "a/b", "uav 1", "UAV1", "1uav", "a$b", "x" * 33, "uav#1", "é"]
)
def test_invalid_names_are_refused(name: str) -> None:
    with pytest.raises(TopicError):
        validate_name(name)
    with pytest.raises(TopicError):
        VehicleTopics(name)
    with pytest.raises(TopicError):
        node_key("uav1", "ctl", name)


def test_unknown_topic_kinds_are_refused() -> None:
    with pytest.raises(TopicError):
        key("uav1", "commands")  # type: ignore[arg-type]
    with pytest.raises(TopicError):
        node_key("uav1", "state", "plant")  # type: ignore[arg-type]


def test_parse_key_inverts_the_key_builders() -> None:
    assert parse_key("bench/uav-2/state").vehicle == "uav-2"
    p = parse_key(node_key("uav1", "health", "plant"))
    assert (p.vehicle, p.kind, p.node) == ("uav1", "health", "plant")
    for bad in ("bench/uav1", "other/uav1/state", "bench/*/state", "bench/uav1/health", "bench/uav1/cmd/x"):
        with pytest.raises(TopicError):
            parse_key(bad)


def test_peer_config_is_loopback_only_with_multicast_off() -> None:
    cfg = peer_config(17000, [17001, 17002])
    assert cfg["mode"] == "peer"
    assert listen_endpoints(cfg) == ["tcp/127.0.0.1:17000"]
    assert connect_endpoints(cfg) == ["tcp/127.0.0.1:17001", "tcp/127.0.0.1:17002"]
    assert cfg["scouting"]["multicast"]["enabled"] is False
    assert all(parse_endpoint(ep).is_loopback for ep in listen_endpoints(cfg) + connect_endpoints(cfg))
    assert json.loads(to_json5(cfg)) == cfg


@pytest.mark.parametrize(
    "endpoint",
    [
        "tcp/0.0.0.0:7447",
        "tcp/192.168.1.10:7447",
        "tcp/[::]:7447",
        "tls/10.0.0.2:7447",
        "tcp/example.com:7447",
    ],
)
def test_single_host_configs_refuse_non_loopback_endpoints(endpoint: str) -> None:
    with pytest.raises(ConfigError):
        router_config([endpoint])
    with pytest.raises(ConfigError):
        client_config([endpoint])


@pytest.mark.parametrize(
    "endpoint", ["tcp/127.0.0.1:7447", "tcp/localhost:7447", "tcp/[::1]:7447", "tcp/127.0.0.2:1"]
)
def test_loopback_spellings_are_accepted(endpoint: str) -> None:
    assert check_endpoints([endpoint], multi_host=False, tls=False) == [endpoint]


@pytest.mark.parametrize(
    "endpoint", ["tcp/127.0.0.1", "tcp/127.0.0.1:0", "tcp/127.0.0.1:70000", "127.0.0.1:7447", ""]
)
def test_malformed_endpoints_are_refused(endpoint: str) -> None:
    with pytest.raises(ConfigError):
        parse_endpoint(endpoint)


def test_multi_host_requires_credentials_and_tls_links() -> None:
    with pytest.raises(ConfigError):
        router_config(["tls/0.0.0.0:7447"], multi_host=True)  # no TLS, no users: refused
    with pytest.raises(ConfigError):
        router_config(["tcp/0.0.0.0:7447"], multi_host=True, tls=TLS)  # clear text under TLS
    cfg = router_config(
        ["tls/0.0.0.0:7447"],
        multi_host=True,
        tls=TLS,
        acl=bench_acl(
            controllers=["controller"], operators=["operator"], plants=["plant"], by="cert_common_names"
        ),
    )
    tls = cfg["transport"]["link"]["tls"]
    assert tls["enable_mtls"] is True and tls["listen_certificate"] == "router.crt"
    assert cfg["access_control"]["default_permission"] == "deny"
    client = client_config(
        ["tls/10.0.0.1:7447"], multi_host=True, tls=TLS, auth=UserPassword("controller", "s3cret")
    )
    assert client["transport"]["link"]["tls"]["connect_private_key"] == "router.key"
    assert client["transport"]["auth"]["usrpwd"] == {"user": "controller", "password": "s3cret"}


def test_user_password_never_prints_the_password() -> None:
    assert "s3cret" not in repr(UserPassword("operator", "s3cret"))
    with pytest.raises(ConfigError):
        UserPassword("operator", "a:b")


def test_bench_acl_gives_command_keys_to_controllers_and_ctl_to_operators_only() -> None:
    acl = bench_acl(controllers=["ctrl"], operators=["op"], plants=["sim"], observers=["rec"])
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s["usernames"] for s in acl["subjects"]}
    grants: dict[str, set[str]] = {}
    for policy in acl["policies"]:
        for rule in policy["rules"]:
            for subject in policy["subjects"]:
                grants.setdefault(rule, set()).update(subjects[subject])
    assert "bench/*/cmd" in rules["command_put"]["key_exprs"] and grants["command_put"] == {"ctrl"}
    assert "bench/*/ctl/*" in rules["control_query"]["key_exprs"] and grants["control_query"] == {"op"}
    assert grants["state_put"] == {"sim"}  # the per-tick states and the recorder's blocks of them
    assert rules["state_put"]["key_exprs"] == ["bench/*/state", "bench/*/log"]
    assert grants["deliver"] == {"ctrl", "op", "sim", "rec"}
    # the log's states carry the truth: denied (before every allow) to controllers, and users
    assert rules["truth_withheld"] == {
        "id": "truth_withheld", "permission": "deny", "flows": ["egress"], "messages": ["put"],
        "key_exprs": ["bench/*/log"],
    }  # fmt: skip
    assert grants["truth_withheld"] == {"ctrl"}
    with_users = bench_acl(controllers=["c"], operators=["o"], plants=["p"], users=["alice"])
    denied = [p["subjects"] for p in with_users["policies"] if p["rules"] == ["truth_withheld"]]
    assert sorted(denied) == [["controllers"], ["users"]]
    assert {"id": "users", "usernames": ["alice"]} in with_users["subjects"]


def test_bench_ca_script_makes_a_ca_and_identity_certificates(tmp_path: Path) -> None:
    script = Path(__file__).resolve().parents[1] / "tools" / "bench_ca.sh"
    out = subprocess.run(
        ["bash", str(script), str(tmp_path), "router", "controller"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    for name in ("ca.crt", "router.crt", "router.key", "controller.crt", "controller.key"):
        assert (tmp_path / name).is_file()
    subject = subprocess.run(
        ["openssl", "x509", "-in", str(tmp_path / "controller.crt"), "-noout", "-subject"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "CN = controller" in subject or "CN=controller" in subject
    verify = subprocess.run(
        ["openssl", "verify", "-CAfile", str(tmp_path / "ca.crt"), str(tmp_path / "controller.crt")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert verify.returncode == 0, verify.stdout + verify.stderr
    assert (tmp_path / "controller.key").stat().st_mode & 0o077 == 0  # private keys are owner-only


def test_router_cli_refuses_a_non_loopback_listen_endpoint() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "nodes.transport", "router", "--listen", "tcp/0.0.0.0:7447"],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert out.returncode != 0
    assert "not loopback" in out.stderr


def test_acl_cli_prints_the_bench_acl_as_json() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "nodes.transport", "acl", "--controllers", "ctrl", "--operators", "op"]
        + ["--plants", "sim", "--observers", "rec", "--by", "usernames"],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
        cwd=Path(__file__).resolve().parents[1],
    )
    expected = bench_acl(controllers=["ctrl"], operators=["op"], plants=["sim"], observers=["rec"])
    assert json.loads(out.stdout) == expected

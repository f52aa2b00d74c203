"""The job service's pieces without a network: the request parser (property-tested), the SQLite
store's compare-and-set states and restart recovery, the rights file, the ACL's service rules."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.service.rights import Rights, RightsError, rights_toml
from bench.service.store import JobStore
from bus.config import bench_acl
from bus.jobs import JobError, JobSpec, parse_json, parse_request_key, request_key

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=30),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner, max_size=4),
    max_leaves=12,
)
keys = st.sampled_from(
    [
        "scenario",
        "scenario_toml",
        "overrides",
        "overlays",
        "seed",
        "target",
        "controller",
        "realtime",
        "record",
        "x",
    ]
)


@settings(max_examples=400, deadline=None)
@given(st.dictionaries(keys, json_values, max_size=6))
def test_any_json_object_is_a_job_or_a_job_error_naming_a_key(obj: dict) -> None:
    try:
        spec = JobSpec.from_json(obj)
    except JobError as exc:
        assert "job:" in str(exc) and "key" in str(exc)
        return
    assert JobSpec.from_json(json.loads(json.dumps(spec.to_json()))) == spec


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_any_payload_parses_to_an_object_or_a_job_error(payload: bytes) -> None:
    try:
        assert isinstance(parse_json(payload), dict)
    except JobError:
        pass


def test_a_valid_job_round_trips_and_bad_fields_are_named() -> None:
    spec = JobSpec.from_json(
        {"scenario": "hover_smoke", "overrides": ["duration_s=2"], "seed": 3, "controller": "pid"}
    )
    assert spec.overrides == ("duration_s=2",) and spec.target == "sim"
    for obj, key in [
        ({"scenario": "../etc/passwd"}, "scenario"),
        ({"scenario": "a", "controller": "law.py:Mine"}, "controller"),
        ({"scenario": "a", "overlays": ["/abs/path.toml"]}, "overlays"),
        ({"scenario": "a", "target": "moon"}, "target"),
        ({"scenario": "a", "seed": True}, "seed"),
        ({"scenario": "a", "realtme": True}, "realtme"),
    ]:
        with pytest.raises(JobError, match=key):
            JobSpec.from_json(obj)


def test_request_keys_bind_an_identity_and_a_known_verb() -> None:
    assert parse_request_key(request_key("alice", "submit")) == ("alice", "submit")
    for bad in ["benchsvc/alice/format", "benchsvc/*/submit", "benchsvc/Alice/jobs", "bench/alice/jobs"]:
        with pytest.raises(JobError):
            parse_request_key(bad)


def test_store_moves_are_compare_and_set_and_a_restart_aborts_the_running_job(tmp_path: Path) -> None:
    db = tmp_path / "jobs.sqlite"
    store = JobStore(db)
    spec = JobSpec("hover_smoke")
    a, b, c = (store.submit("alice", spec, hardware=h) for h in (False, True, False))
    assert [r.id for r in store.queued(hardware=True)] == [b]
    assert [r.id for r in store.queued(hardware=False)] == [a, c]
    # two threads race to start the same job: exactly one wins
    wins: list[bool] = []
    ts = [
        threading.Thread(target=lambda: wins.append(store.move(a, ["queued"], "running"))) for _ in range(8)
    ]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert sorted(wins) == [False] * 7 + [True]
    assert store.move(b, ["queued"], "waiting_operator")
    assert not store.move(b, ["queued"], "cancelled")  # no longer queued
    with pytest.raises(ValueError):
        store.move(c, ["queued"], "exploded")
    store.close()
    again = JobStore(db)  # the service restarted
    aborted, requeued = again.recover()
    assert (aborted, requeued) == ([a], [b])
    got = {j.id: j.state for j in again.newest()}
    assert got == {a: "aborted", b: "queued", c: "queued"}
    assert again.counts()["queued"] == 2


def test_rights_files_are_checked_naming_the_file_and_key(tmp_path: Path) -> None:
    f = tmp_path / "rights.toml"
    f.write_text(rights_toml(["alice"], ["operator"]))
    r = Rights.load(f)
    assert r.may("alice", "submit") and not r.may("alice", "arm") and r.may("operator", "cancel_any")
    f.write_text('submit = ["alice"]\nsubmitt = ["bob"]\n')
    with pytest.raises(RightsError, match=r"rights.toml: unknown key 'submitt'"):
        Rights.load(f)
    f.write_text('arm = ["Bad Name"]\n')
    with pytest.raises(RightsError, match="key 'arm'"):
        Rights.load(f)
    f.write_text('submit = ["*"]\n')
    assert Rights.load(f).may("anyone", "submit")
    assert not Rights.loopback_default().may("alice", "arm")


def test_the_acl_lets_each_identity_ask_the_service_under_its_own_name_only() -> None:
    acl = bench_acl(controllers=["controller"], operators=["operator"], plants=["plant"], users=["alice"])
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["own_ask_alice"]["key_exprs"] == ["benchsvc/alice/**"]
    assert rules["own_answers_alice"]["flows"] == ["egress"]
    alice = next(p for p in acl["policies"] if p["subjects"] == ["id_alice"])
    assert "own_ask_alice" in alice["rules"] and "own_ask_operator" not in alice["rules"]
    # a user's own controller node may command the vehicle named after the user, and only that one
    assert rules["own_vehicle_cmd_alice"]["key_exprs"] == ["bench/alice/cmd"]
    assert "own_vehicle_cmd_plant" not in rules and "own_vehicle_cmd_controller" not in rules


def test_rights_gain_new_submitters_and_keep_every_other_grant() -> None:
    from bench.service.rights import add_submitters

    text = '# lab\nsubmit = ["alice"]\nsubmit_hardware = ["alice"]\narm = ["operator"]\n'
    out = add_submitters(text, ["carol", "alice"])
    assert (
        out.startswith("# lab\n")
        and 'submit = ["alice", "carol"]' in out
        and 'submit_hardware = ["alice"]' in out
    )
    multi = 'submit = [\n  "alice",\n]\narm = ["op"]\n'
    import tomllib

    assert tomllib.loads(add_submitters(multi, ["carol"])) == {"submit": ["alice", "carol"], "arm": ["op"]}


def test_secure_init_again_adds_a_person_and_keeps_the_people_and_grants_already_there(
    tmp_path: Path,
) -> None:
    from cryptography import x509
    from cryptography.x509.oid import ExtendedKeyUsageOID

    from bench.secure import init

    d = tmp_path / "certs"
    init(d, users=["alice"])
    alice_key = (d / "alice.key").read_bytes()
    (d / "rights.toml").write_text(
        (d / "rights.toml").read_text().replace('arm = ["operator"]', 'arm = ["operator", "alice"]')
    )
    init(d, users=["carol"])
    assert (d / "alice.key").read_bytes() == alice_key  # alice's distributed key still works
    rights = Rights.load(d / "rights.toml")
    assert rights.may("alice", "arm") and rights.may("carol", "submit") and not rights.may("carol", "arm")
    acl = json.loads((d / "acl.json").read_text())
    assert {"own_ask_alice", "own_ask_carol"} <= {r["id"] for r in acl["rules"]}
    cert = x509.load_pem_x509_certificate((d / "carol.crt").read_bytes())
    usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert list(usage) == [ExtendedKeyUsageOID.CLIENT_AUTH]  # a person's key cannot pose as the router

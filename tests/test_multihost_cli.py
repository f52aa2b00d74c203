"""The multi-host commands on one host (no namespaces): secure init, the router's refusals, the
operator verbs, and `bench up --remote` naming a remote node that never comes."""

from __future__ import annotations

import json
import stat
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.cli import bench_rc

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.sockets


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("secure") / "certs"
    assert bench_rc(["secure", "init", str(d), "--san", "IP:10.9.8.7"]) == 0
    return d


def test_secure_init_writes_a_ca_identities_users_and_the_acl_with_private_modes(secure: Path) -> None:
    from cryptography import x509

    ca = x509.load_pem_x509_certificate((secure / "ca.crt").read_bytes())
    for name in ("router", "plant", "controller", "recorder", "operator"):
        cert = x509.load_pem_x509_certificate((secure / f"{name}.crt").read_bytes())
        assert cert.subject.rfc4514_string() == f"CN={name}" and cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert "10.9.8.7" in {str(ip) for ip in san.get_values_for_type(x509.IPAddress)}
        assert stat.S_IMODE((secure / f"{name}.key").stat().st_mode) == 0o600
    users = dict(line.split(":", 1) for line in (secure / "users.txt").read_text().splitlines())
    assert set(users) == {"plant", "controller", "recorder", "operator"}
    acl = json.loads((secure / "acl.json").read_text())
    assert acl["default_permission"] == "deny" and any(s["id"] == "id_recorder" for s in acl["subjects"])
    # a second init keeps the CA (certificates already handed out stay valid)
    before = (secure / "ca.crt").read_bytes()
    assert bench_rc(["secure", "init", str(secure)]) == 0 and (secure / "ca.crt").read_bytes() == before


def test_the_router_refuses_a_non_loopback_listen_without_the_secure_profile(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert bench_rc(["router", "--listen", "tcp/0.0.0.0:7447"]) == 2
    assert "without --secure" in capsys.readouterr().err


def test_operator_verbs_refuse_clear_text_off_host_and_say_when_the_router_is_absent(
    secure: Path, free_port: Callable[[], int], capsys: pytest.CaptureFixture[str]
) -> None:
    assert bench_rc(["arm", "--connect", "tcp/10.1.2.3:7447"]) == 2
    assert "--secure" in capsys.readouterr().err
    assert bench_rc(["kill", "--connect", f"tls/127.0.0.1:{free_port()}", "--secure", str(secure)]) == 1
    err = capsys.readouterr().err
    assert "cannot reach the router" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_bench_up_names_the_remote_node_that_never_announced_itself(
    secure: Path, free_port: Callable[[], int], tmp_path: Path
) -> None:
    ep = f"tls/127.0.0.1:{free_port()}"
    router = subprocess.Popen(
        [sys.executable, "-m", "bench.cli", "router", "--listen", ep, "--secure", str(secure)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        time.sleep(1.0)
        r = subprocess.run(
            [sys.executable, "-m", "bench.up", "up", "hover_smoke", "--connect", ep, "--secure", str(secure),
             "--remote", "controller", "--ready-timeout-s", "3", "--out", str(tmp_path), "--no-recorder"],
            cwd=ROOT, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        router.terminate()
        router.wait(10)
    assert r.returncode == 1
    assert "remote node 'controller' did not announce itself" in r.stderr
    assert f"bench node controller --connect {ep}" in r.stderr


def test_bench_up_says_when_its_remote_plant_vanishes_mid_run_and_never_reports_completed(
    secure: Path, free_port: Callable[[], int], tmp_path: Path
) -> None:
    ep = f"tls/127.0.0.1:{free_port()}"
    link = ["--connect", ep, "--secure", str(secure)]
    scenario = ["hover_smoke", "--set", "duration_s=60"]
    router = subprocess.Popen(
        [sys.executable, "-m", "bench.cli", "router", "--listen", ep, "--secure", str(secure)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    plant_log = tmp_path / "remote_plant.log"
    with plant_log.open("wb") as log:
        plant = subprocess.Popen(
            [sys.executable, "-m", "bench.cli", "node", "plant", *link, "--scenario", *scenario],
            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
        )  # fmt: skip
    up = subprocess.Popen(
        [sys.executable, "-m", "bench.up", "up", *scenario, *link, "--remote", "plant", "--no-recorder",
         "--json", "--out", str(tmp_path / "run")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        t_end = time.monotonic() + 90
        while "[plant] running" not in plant_log.read_text(errors="replace"):
            assert time.monotonic() < t_end and up.poll() is None, plant_log.read_text(errors="replace")
            time.sleep(0.2)
        plant.kill()  # the plant's host is gone mid-run: no outcome will ever come
        out, err = up.communicate(timeout=120)  # the timeout is the "never a hang" bound
    finally:
        for p in (up, plant, router):
            if p.poll() is None:
                p.kill()
            p.wait(10)
    assert up.returncode == 1
    assert "the remote plant vanished" in err and "completed" not in out
    assert not (tmp_path / "run" / "plant_outcome.json").exists()


def test_a_remote_plant_with_a_local_emulator_is_refused_with_the_reason(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["up", "seed_5_1_3_1_rig_load", "--target", "rig", "--emulate", "--connect", "tcp/127.0.0.1:7447",
            "--remote", "plant"]  # fmt: skip
    assert bench_rc(argv) == 2
    err = capsys.readouterr().err
    assert "the emulator runs next to the plant" in err and "Traceback" not in err

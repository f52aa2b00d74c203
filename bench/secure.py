"""`bench secure init DIR`: the secure multi-host profile in one command.

Writes, into ``DIR`` (mode 700; keys and passwords mode 600):

- ``ca.crt`` / ``ca.key``: the bench's own certificate authority (EC P-256), reused if present;
- ``<name>.crt`` / ``<name>.key`` for the router and every node identity, signed by that CA, with
  common name ``<name>`` (what the ACL matches) and subjectAltName ``DNS:<name>``,
  ``DNS:localhost``, ``IP:127.0.0.1`` plus any ``--san`` (the router's address, which clients
  verify);
- ``users.txt`` (``name:password`` per identity, for the router) and ``<name>.password`` (for the
  node), for the user/password profile;
- ``acl.json``: :func:`bus.config.bench_acl` by certificate common name, each identity owning its
  node's keys;
- ``rights.toml``: what each identity may do on the job service (``bench serve``,
  ``bench/service/rights.py``); ``--user NAME`` adds a person's identity.

Python ``cryptography`` rather than the ``openssl`` command line (``tools/bench_ca.sh``): it is a
declared dependency installed with the project, so the secure profile works on any machine the
bench installs on, and the certificate fields are set by name rather than by shell strings.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import secrets
from collections.abc import Sequence
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from bench.service.rights import add_submitters, rights_toml
from bus.config import bench_acl
from bus.topics import validate_name

#: The identities of the default deployment: the router and one node of each role.
IDENTITIES = ("router", "plant", "controller", "recorder", "operator")


def init(
    directory: str | Path, *, sans: Sequence[str] = (), days: int = 825, users: Sequence[str] = ()
) -> list[Path]:
    """Create (or complete) the secure profile in ``directory``; return the files written.

    ``users`` are extra identities (people) who use the job service (``bench serve``): each gets a
    client-only certificate (it cannot pose as the router), the ACL lets them ask the service under
    their own name, and ``rights.toml`` lets them submit simulation jobs (the operator holds every
    right). Run again with more ``--user``: the people already in ``directory`` keep their keys, and
    an existing ``rights.toml`` keeps its grants (the new people are added to ``submit``)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    d.chmod(0o700)
    written: list[Path] = []
    ca_key, ca_cert = _ca(d, days, written)
    extra = [_san(s) for s in sans]
    passwords: dict[str, str] = {}
    known = sorted(p.stem for p in d.glob("*.crt") if p.stem not in (*IDENTITIES, "ca"))
    new_users = [u for u in dict.fromkeys(users) if u not in known]
    for name in users:
        if name in IDENTITIES:
            raise ValueError(
                f"--user {name!r}: that identity is one of the bench's own ({', '.join(IDENTITIES)})"
            )
        validate_name(name, "identity")
    for name in known:  # people already issued: their keys stay valid
        passwords[name] = (d / f"{name}.password").read_text().strip()
    for name in (*IDENTITIES, *new_users):
        validate_name(name, "identity")
        person = name not in IDENTITIES
        key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.UTC)
        # a node may serve (the router) or be served; a person is only ever a client
        alt = (
            [x509.DNSName(name)]
            if person
            else [
                x509.DNSName(name),
                x509.DNSName("localhost"),
                x509.IPAddress(ipaddress.ip_address("127.0.0.1")),
                *extra,
            ]
        )
        usages = (
            [ExtendedKeyUsageOID.CLIENT_AUTH]
            if person
            else [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
        )
        cert = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
            .issuer_name(ca_cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=days))
            .add_extension(x509.SubjectAlternativeName(alt), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        written += [_write_key(d / f"{name}.key", key), _write(d / f"{name}.crt", _pem(cert), 0o644)]
        if name != "router":
            passwords[name] = secrets.token_urlsafe(24)
            written.append(_write(d / f"{name}.password", passwords[name].encode() + b"\n", 0o600))
    users_txt = "".join(f"{u}:{p}\n" for u, p in passwords.items())
    written.append(_write(d / "users.txt", users_txt.encode(), 0o600))
    acl = bench_acl(
        controllers=["controller"], operators=["operator"], plants=["plant"], observers=["recorder"],
        users=[*known, *new_users], by="cert_common_names",
    )  # fmt: skip
    written.append(_write(d / "acl.json", json.dumps(acl, indent=1).encode(), 0o644))
    rights = d / "rights.toml"
    if rights.is_file():  # keep the lab's grants; the new people may submit
        text = add_submitters(rights.read_text(), new_users)
    else:
        text = rights_toml([*known, *new_users], ["operator"])
    written.append(_write(rights, text.encode(), 0o644))
    return written


def _ca(d: Path, days: int, written: list[Path]) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key_path, cert_path = d / "ca.key", d / "ca.crt"
    if key_path.is_file() and cert_path.is_file():
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
        assert isinstance(key, ec.EllipticCurvePrivateKey)
        return key, x509.load_pem_x509_certificate(cert_path.read_bytes())
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name(
        [x509.NameAttribute(NameOID.ORGANIZATION_NAME, "multirotor-bench"),
         x509.NameAttribute(NameOID.COMMON_NAME, "multirotor-bench CA")]
    )  # fmt: skip
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=False,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )  # fmt: skip
        .sign(key, hashes.SHA256())
    )
    written += [_write_key(key_path, key), _write(cert_path, _pem(cert), 0o644)]
    return key, cert


def _san(text: str) -> x509.GeneralName:
    kind, _, value = text.partition(":")
    if kind == "IP":
        return x509.IPAddress(ipaddress.ip_address(value))
    if kind == "DNS":
        return x509.DNSName(value)
    raise ValueError(f"--san {text!r}: expected IP:<address> or DNS:<name>")


def _pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> Path:
    data = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    return _write(path, data, 0o600)


def _write(path: Path, data: bytes, mode: int) -> Path:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    path.chmod(mode)
    return path

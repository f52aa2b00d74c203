#!/usr/bin/env bash
# Bench certificate authority for the multi-host Zenoh deployment (mutual TLS, docs/bus.md).
#
#   tools/bench_ca.sh OUTDIR NAME [NAME ...]
#
# Creates OUTDIR/ca.{crt,key} once (reused on later calls), then for every NAME an identity
# OUTDIR/NAME.{crt,key} signed by that CA, with common name NAME (what the router's ACL
# matches in `cert_common_names`) and subjectAltName DNS:NAME, DNS:localhost, IP:127.0.0.1
# plus anything in $BENCH_CA_SAN (e.g. BENCH_CA_SAN="IP:10.0.0.5,DNS:bench-router" for the
# router's address, which clients verify). EC P-256 keys, owner-only permissions.
# Keep OUTDIR out of git; copy each host only its own NAME.{crt,key} and ca.crt.
set -euo pipefail

if [ "$#" -lt 2 ]; then
  echo "usage: $0 OUTDIR NAME [NAME ...]" >&2
  exit 2
fi
out="$1"
shift
days="${BENCH_CA_DAYS:-825}"
mkdir -p "$out"
umask 077

if [ ! -f "$out/ca.key" ] || [ ! -f "$out/ca.crt" ]; then
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/ca.key" 2>/dev/null
  openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$days" \
    -subj "/O=multirotor-bench/CN=multirotor-bench CA" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$out/ca.crt"
  echo "[bench_ca] new CA: $out/ca.crt"
fi

for name in "$@"; do
  if ! [[ "$name" =~ ^[a-z][a-z0-9_-]{0,31}$ ]]; then
    echo "[bench_ca] invalid identity name '$name' (lower-case letter, then [a-z0-9_-], <= 32)" >&2
    exit 2
  fi
  san="DNS:${name},DNS:localhost,IP:127.0.0.1"
  if [ -n "${BENCH_CA_SAN:-}" ]; then
    san="${san},${BENCH_CA_SAN}"
  fi
  ext="$(mktemp)"
  trap 'rm -f "$ext"' EXIT
  cat >"$ext" <<EOF
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=${san}
EOF
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/$name.key" 2>/dev/null
  openssl req -new -key "$out/$name.key" -subj "/O=multirotor-bench/CN=${name}" -out "$out/$name.csr"
  openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.crt" -CAkey "$out/ca.key" -CAcreateserial \
    -days "$days" -sha256 -extfile "$ext" -out "$out/$name.crt" 2>/dev/null
  rm -f "$out/$name.csr" "$ext"
  chmod 600 "$out/$name.key"
  chmod 644 "$out/$name.crt"
  echo "[bench_ca] $name: $out/$name.crt (CN=$name, SAN $san)"
done
chmod 644 "$out/ca.crt"

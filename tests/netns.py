"""Two network namespaces joined by a veth pair, with loss and a rate cap on demand (root only).

Used by ``tests/test_multihost_netns.py`` and ``benchmarks/loop.py --netns``. This kernel has no
``netem`` qdisc: random loss is an ``htb`` class fed by a cBPF random classifier into a
``pfifo limit 0``, a bandwidth cap an ``htb rate``.
"""

from __future__ import annotations

import subprocess
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass


class NetnsUnavailable(RuntimeError):
    """Namespaces or veth pairs cannot be made here (not root, no iproute2, a sandbox)."""


@dataclass
class Pair:
    a: str
    b: str
    dev_a: str
    dev_b: str
    ip_a: str
    ip_b: str

    def run_in(self, ns: str, *cmd: str) -> None:
        subprocess.run(["ip", "netns", "exec", ns, *cmd], check=True, capture_output=True)

    def shape(self, *, loss: float = 0.0, rate: str = "10gbit") -> None:
        """Both directions: ``rate`` on the veth, and ``loss`` of the packets dropped at random."""
        # cBPF: A = random u32; A >= loss * 2^32 -> 0 (no match: class 1:10), else -1 (1:20: dropped)
        prog = f"4,32 0 0 4294963256,53 0 1 {int(loss * 2**32)},6 0 0 0,6 0 0 4294967295,"
        for ns, dev in ((self.a, self.dev_a), (self.b, self.dev_b)):
            rules = [
                f"qdisc replace dev {dev} root handle 1: htb default 10",
                f"class replace dev {dev} parent 1: classid 1:10 htb rate {rate}",
            ]
            if loss > 0.0:
                rules += [
                    f"class replace dev {dev} parent 1: classid 1:20 htb rate 10gbit",
                    f"qdisc replace dev {dev} parent 1:20 handle 20: pfifo limit 0",
                ]
            for rule in rules:
                self.run_in(ns, "tc", *rule.split())
            if loss > 0.0:
                filt = f"filter add dev {dev} parent 1: protocol all prio 1 bpf bytecode"
                self.run_in(ns, "tc", *filt.split(), prog, "classid", "1:20")

    def exec_in(self, ns: str) -> list[str]:
        """The command prefix that runs a process in namespace ``ns``."""
        return ["ip", "netns", "exec", ns]


@contextmanager
def veth_pair() -> Iterator[Pair]:
    """Namespaces ``a`` (``ip_a``) and ``b`` (``ip_b``) on one /24, deleted on exit."""
    tag = uuid.uuid4().hex[:6]
    octet = int(tag[:2], 16) % 250 + 2
    p = Pair(
        f"bench-a-{tag}", f"bench-b-{tag}", f"bva{tag}", f"bvb{tag}", f"10.78.{octet}.1", f"10.78.{octet}.2"
    )
    ip = ["ip"]
    try:
        for ns in (p.a, p.b):
            subprocess.run([*ip, "netns", "add", ns], check=True, capture_output=True)
        subprocess.run([*ip, "link", "add", p.dev_a, "type", "veth", "peer", "name", p.dev_b], check=True)
        subprocess.run([*ip, "link", "set", p.dev_a, "netns", p.a], check=True)
        subprocess.run([*ip, "link", "set", p.dev_b, "netns", p.b], check=True)
        for ns, dev, addr in ((p.a, p.dev_a, p.ip_a), (p.b, p.dev_b, p.ip_b)):
            p.run_in(ns, "ip", "addr", "add", f"{addr}/24", "dev", dev)
            p.run_in(ns, "ip", "link", "set", dev, "up")
            p.run_in(ns, "ip", "link", "set", "lo", "up")
    except (subprocess.CalledProcessError, OSError) as exc:
        for ns in (p.a, p.b):
            subprocess.run([*ip, "netns", "del", ns], capture_output=True)
        raise NetnsUnavailable(str(exc)) from exc
    try:
        yield p
    finally:
        for ns in (p.a, p.b):
            subprocess.run([*ip, "netns", "del", ns], capture_output=True)

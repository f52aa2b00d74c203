"""``bench link``: a fault-injecting bridge between two Zenoh networks, to rehearse a bad link.

A HIL run over Wi-Fi or a long cable sees delay, jitter, lost and duplicated messages and, on
a best-effort transport, reordering. TCP on loopback shows none of that, and this kernel has
no ``netem``. The bridge sits between the bench's network (``--connect``: the router
``bench up --connect`` uses) and a second router it hosts itself (``--listen``: where the far
nodes connect, e.g. ``bench node controller --connect <that endpoint>``). Everything under
``bench/`` crosses it, in both directions:

- samples (state, commands, reference, observer, events, heartbeats, outcome): each crossing
  is lost with probability ``loss``, delayed by ``delay_ms`` plus a uniform draw in
  ``[0, jitter_ms]`` (order kept, as on TCP), held back ``reorder_ms`` more with probability
  ``reorder`` (so later ones overtake it) and sent twice with probability ``duplicate``;
- queries (``ready``, ``ctl``) and their replies: the same faults, each way (a lost query or
  reply is no answer at all: the requester's own timeout decides);
- liveliness tokens (``alive/<node>``): mirrored with the delay only (a token is state, not
  a packet), so a far node's death is still seen on the near side.

Faults are drawn from one seeded generator per direction (``--seed``): the same arrival order
gives the same fate. The bridge never decodes a payload: a duplicated or reordered command is
the receiver's to refuse (``bus.StateWindow``, ``duplicate_commands``), which is the point of
the rehearsal. At exit it prints one JSON line of counts per direction. Loopback endpoints
only (a rehearsal on one host: the bridge would need every identity of the secure profile).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import heapq
import itertools
import json
import random
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import zenoh

from bus.config import client_config, parse_endpoint, router_config
from bus.errors import ConfigError
from bus.topics import ROOT
from nodes.link_faults import FaultPlan, LinkFaults, add_link_parser
from nodes.transport import undeclare, wait_for_stop, zenoh_config

#: [s, wall] How long a forwarded query waits for the far side's replies (bench choice: longer
#: than every requester's own timeout on the bench, so the requester decides).
QUERY_TIMEOUT_S = 2.0


class Scheduler:
    """Runs each action at its time, in time order (ties in submission order), on one thread.

    An action already due while nothing is queued runs at once on the caller's thread, so a
    fault-free link adds no hand-over."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Callable[[], object]]] = []
        self._count = itertools.count()
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="link-scheduler", daemon=True)
        self._thread.start()

    def at(self, t_s: float, action: Callable[[], object]) -> None:
        with self._cond:
            if not self._heap and t_s <= time.monotonic():
                inline = True
            else:
                inline = False
                heapq.heappush(self._heap, (t_s, next(self._count), action))
                self._cond.notify()
        if inline:
            _safe(action)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed and (not self._heap or self._heap[0][0] > time.monotonic()):
                    self._cond.wait(None if not self._heap else self._heap[0][0] - time.monotonic())
                if self._closed:
                    return
                _, _, action = heapq.heappop(self._heap)
            _safe(action)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(2.0)


def _safe(action: Callable[[], object]) -> None:
    with contextlib.suppress(Exception):  # a session closing under a late action
        action()


class LinkBridge:
    """Everything under ``bench/`` between ``near`` and ``far`` through :class:`LinkFaults`."""

    def __init__(self, near: zenoh.Session, far: zenoh.Session, faults: LinkFaults) -> None:
        self.faults = faults
        self.plans = {
            "near_to_far": FaultPlan(faults, random.Random(faults.seed * 2)),
            "far_to_near": FaultPlan(faults, random.Random(faults.seed * 2 + 1)),
        }
        self.sched = Scheduler()
        self._pool = ThreadPoolExecutor(max_workers=4, thread_name_prefix="link-query")
        self._lock = threading.Lock()
        self._tokens: dict[tuple[str, str], Any] = {}  # (side it was declared on, key) -> token
        keys = f"{ROOT}/**"
        remote = zenoh.Locality.REMOTE  # never what this bridge itself put or answers
        self._decls: list[Any] = []
        for src, dst, way, side in ((near, far, "near_to_far", "far"), (far, near, "far_to_near", "near")):
            self._decls += [
                src.declare_subscriber(keys, self._on_sample(dst, way), allowed_origin=remote),
                src.declare_queryable(keys, self._on_query(dst, way), complete=False, allowed_origin=remote),
                src.liveliness().declare_subscriber(keys, self._on_token(dst, side), history=True),
            ]

    def _lock_plan(self, way: str, now_s: float) -> list[float]:
        with self._lock:
            return self.plans[way].due(now_s)

    def _on_sample(self, dst: zenoh.Session, way: str) -> Callable[[zenoh.Sample], None]:
        def on(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            key, data = str(sample.key_expr), sample.payload.to_bytes()
            for t in self._lock_plan(way, time.monotonic()):
                self.sched.at(t, lambda: _put(dst, key, data))

        return on

    def _on_query(self, dst: zenoh.Session, way: str) -> Callable[[zenoh.Query], None]:
        back = "far_to_near" if way == "near_to_far" else "near_to_far"

        def forward(query: zenoh.Query) -> None:  # a worker thread: the get blocks
            payload = query.payload.to_bytes() if query.payload is not None else None
            replies = list(
                dst.get(query.selector, payload=payload, timeout=QUERY_TIMEOUT_S,
                        allowed_destination=zenoh.Locality.REMOTE)
            )  # fmt: skip
            last = time.monotonic()
            for rep in replies:
                for t in self._lock_plan(back, time.monotonic())[:1]:  # a reply is not duplicated
                    last = max(last, t)
                    self.sched.at(t, functools.partial(_reply, query, rep))
            self.sched.at(last, functools.partial(_finish, query))  # after its replies: the get ends

        def on(query: zenoh.Query) -> None:
            due = self._lock_plan(way, time.monotonic())
            if not due:
                _finish(query)  # lost: the requester sees no reply from this side
                return
            self.sched.at(due[0], functools.partial(self._pool.submit, forward, query))

        return on

    def _on_token(self, dst: zenoh.Session, side: str) -> Callable[[zenoh.Sample], None]:
        here = "near" if side == "far" else "far"

        def on(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            with self._lock:
                if (here, key) in self._tokens:
                    return  # the mirror this bridge declared on that side
            delay = self.faults.delay_ms / 1e3
            if sample.kind == zenoh.SampleKind.PUT:
                self.sched.at(time.monotonic() + delay, lambda: self._declare_token(dst, side, key))
            else:
                self.sched.at(time.monotonic() + delay, lambda: self._undeclare_token(side, key))

        return on

    def _declare_token(self, dst: zenoh.Session, side: str, key: str) -> None:
        with self._lock:
            if (side, key) not in self._tokens:
                self._tokens[(side, key)] = dst.liveliness().declare_token(key)

    def _undeclare_token(self, side: str, key: str) -> None:
        with self._lock:
            tok = self._tokens.pop((side, key), None)
        if tok is not None:
            undeclare(tok)

    def counts(self) -> dict[str, dict[str, int]]:
        with self._lock:
            return {way: plan.counts() for way, plan in self.plans.items()}

    def close(self) -> None:
        for d in self._decls:
            with contextlib.suppress(Exception):
                undeclare(d)
        self.sched.close()
        self._pool.shutdown(wait=False, cancel_futures=True)
        with self._lock:
            tokens, self._tokens = list(self._tokens.values()), {}
        for tok in tokens:
            with contextlib.suppress(Exception):
                undeclare(tok)


def _finish(query: zenoh.Query) -> None:
    query.drop()  # type: ignore[no-untyped-call]  # (zenoh's stub leaves drop() untyped)


def _put(dst: zenoh.Session, key: str, data: bytes) -> None:
    block, remote = zenoh.CongestionControl.BLOCK, zenoh.Locality.REMOTE
    dst.put(key, data, congestion_control=block, express=True, allowed_destination=remote)


def _reply(query: zenoh.Query, rep: zenoh.Reply) -> None:
    if rep.ok is not None:
        query.reply(rep.ok.key_expr, rep.ok.payload.to_bytes())
    elif rep.err is not None:
        query.reply_err(rep.err.payload.to_bytes())


# ----------------------------------------------------------------------------- command line
def cmd_link(args: argparse.Namespace) -> int:
    """Run the bridge until Ctrl-C / SIGTERM; print the counts as one JSON line at exit."""
    try:
        faults = LinkFaults(**{name: getattr(args, name) for name in LinkFaults.__dataclass_fields__})
        for name, ep in (("--connect", args.connect), ("--listen", args.listen)):
            if not parse_endpoint(ep).is_loopback:
                raise ConfigError(f"{name} {ep}: bench link rehearses a link on this host (loopback only)")
        near_cfg = zenoh_config(client_config([args.connect]))
        far_cfg = zenoh_config(router_config([args.listen]))
    except (ValueError, ConfigError) as exc:
        print(f"bench link: error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with zenoh.open(far_cfg) as far, zenoh.open(near_cfg) as near:
            bridge = LinkBridge(near, far, faults)
            print(f"[link] {args.connect} <-> {args.listen}: {faults} (Ctrl-C to stop)", flush=True)
            wait_for_stop(stop)
            bridge.close()
            print(json.dumps({"link": bridge.counts()}), flush=True)
    except zenoh.ZError as exc:
        print(f"bench link: error: {exc}", file=sys.stderr)
        return 1
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench link")
    sub = parser.add_subparsers(dest="command", required=True)
    add_link_parser(sub)
    return cmd_link(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

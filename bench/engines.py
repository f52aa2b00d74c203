"""Where a campaign's shards fly: this process, a local process pool, or a Dask cluster.

An engine maps :func:`bench.campaign.fly_shard` over shard jobs and yields each result as it
completes; the client (``bench campaign``) writes and merges them. Every engine runs the same
batched kernels on its shard, so the rows do not depend on the engine (tested bit for bit).

* ``local`` (default): no services. One worker flies in this process; more use a ``spawn`` pool
  of worker processes (each with one numba thread, so workers do not oversubscribe the cores).
* ``dask``: a Dask ``distributed`` cluster, ``--address tcp://scheduler:8786`` (docs/campaigns.md:
  ``dask scheduler`` / ``dask worker``, dask-jobqueue on SLURM, dask-kubernetes), or without an
  address a ``LocalCluster`` of ``--workers`` processes started and stopped here.
"""

from __future__ import annotations

import ipaddress
import multiprocessing
import os
import signal
import sys
from collections.abc import Iterator
from dataclasses import replace
from typing import Any

from bench.campaign import Columns, ShardJob, fly_shard
from bench.output import UsageError

ENGINES = ("local", "dask")
CONNECT_TIMEOUT_S = 10.0  # how long a Dask scheduler may take to answer


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


class LocalEngine:
    """This process (``workers == 1``) or a pool of ``workers`` spawned processes."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: Any = None

    def run(self, jobs: list[ShardJob]) -> Iterator[Columns]:
        if self.workers == 1 or len(jobs) <= 1:
            for job in jobs:
                yield fly_shard(job)
            return
        ctx = multiprocessing.get_context("spawn")  # numba's threads do not survive a fork
        self._pool = ctx.Pool(min(self.workers, len(jobs)), initializer=_ignore_sigint)
        yield from self._pool.imap_unordered(_fly_on_one_thread, jobs)
        self.close()  # every shard is in: let the workers exit

    def close(self, *, cancel: bool = False) -> None:
        if self._pool is not None:
            if cancel:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
            self._pool = None


class DaskEngine:
    """A Dask distributed cluster at ``address``, or a LocalCluster of ``workers`` processes."""

    def __init__(self, address: str | None, workers: int) -> None:
        try:  # lazy: distributed (tornado, dask) takes ~1 s to import; only --engine dask needs it
            from distributed import Client, LocalCluster
        except ImportError as exc:  # a declared dependency: a broken install
            raise UsageError(f"--engine dask: the 'distributed' package does not import ({exc})") from None
        self._cluster: Any = None
        if address is None:
            with local_cluster_settings():
                self._cluster = LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,  # no bokeh, no web server
                    host="127.0.0.1",
                )
            self.client = Client(self._cluster)
        else:
            if plain_tcp_off_loopback(address):
                print(
                    f"bench campaign: warning: {address} is plain TCP off loopback: whoever reaches the "
                    "scheduler runs code on its workers; use tls:// on shared networks (docs/campaigns.md)",
                    file=sys.stderr,
                )
            try:
                self.client = Client(address, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"--address {address}: no Dask scheduler answers ({exc})") from None
        self.workers = len(self.client.scheduler_info().get("workers", {})) or workers
        self._futures: list[Any] = []
        self._closed = False

    def run(self, jobs: list[ShardJob]) -> Iterator[Columns]:
        from distributed import as_completed  # lazy: as above

        self._futures = [self.client.submit(_fly_on_one_thread, j, pure=False) for j in jobs]
        for _fut, result in as_completed(self._futures, with_results=True):
            yield result
        self._futures = []

    def close(self, *, cancel: bool = False) -> None:
        if self._closed:
            return
        self._closed = True
        if cancel and self._futures:
            self.client.cancel(self._futures)
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def local_cluster_settings() -> Any:
    """A ``dask.config.set`` context with the settings of the LocalCluster that
    ``bench campaign --engine dask`` starts (docs/campaigns.md).

    Measured at 10^4 PID samples (16 shards of 625, 2 workers, quiet machine, single runs): the
    shards computed 30-40 % slower in a default worker than in the local pool (123.6 s against
    88.4 s), none at 125 vehicles a shard. Without the nanny's ``MALLOC_TRIM_THRESHOLD_=65536``
    (which pins glibc's mmap threshold, so the per-tick arrays of a large shard are mmapped and
    unmapped every tick) 106.6 s; with the workers' statistical profiler also off (a GIL grab every
    10 ms) 100.6 s.
    """
    # lazy: only --engine dask imports dask
    import dask

    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    return dask.config.set(
        {"distributed.nanny.pre-spawn-environ": env, "distributed.worker.profile.enabled": False}
    )


def make_engine(name: str, address: str | None, workers: int) -> LocalEngine | DaskEngine:
    if name == "local":
        if address is not None:
            raise UsageError("--address: only with --engine dask (the local engine runs on this machine)")
        return LocalEngine(workers)
    if name == "dask":
        return DaskEngine(address, workers)
    raise UsageError(f"--engine: one of {', '.join(ENGINES)}, got {name!r}")


def plain_tcp_off_loopback(address: str) -> bool:
    """True for a ``tcp://`` (or scheme-less) Dask address whose host is not a loopback address."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    host = rest.rsplit(":", 1)[0].strip("[]") if ":" in rest else rest
    if scheme != "tcp":
        return False
    if host == "localhost":
        return False
    try:
        return not ipaddress.ip_address(host).is_loopback
    except ValueError:
        return True  # a host name: it may be anywhere


def _fly_on_one_thread(job: ShardJob) -> Columns:
    """A shard in a worker process: one numba thread, so the workers do not oversubscribe the cores."""
    return fly_shard(replace(job, threads=1))


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the client, which terminates them (no traceback per worker)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

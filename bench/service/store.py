"""The service's job store: one SQLite file (``<store>/jobs.sqlite``).

SQLite from the standard library: it is on every host Python is, one file is the whole database,
and its transactions make every state change a compare-and-set (``UPDATE ... WHERE state IN``), so
a cancel racing a start can never both win. WAL mode keeps readers (``bench jobs``) off the writer.

After a crash or a kill of the service, :meth:`JobStore.recover` marks the job that was running
``aborted`` (its nodes' watchdogs made the hardware safe) and puts a job that was waiting for the
operator back in the queue: it never armed.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bus.jobs import STATES, JobSpec

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    owner TEXT NOT NULL,
    spec TEXT NOT NULL,
    target TEXT NOT NULL,
    hardware INTEGER NOT NULL,
    state TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    submitted_s REAL NOT NULL,
    started_s REAL,
    ended_s REAL,
    rc INTEGER,
    exit_reason TEXT,
    armed_by TEXT,
    ended_by TEXT
);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs (state, id);
"""


@dataclass(frozen=True, slots=True)
class JobRecord:
    """One row of the store."""

    id: int
    owner: str
    spec: JobSpec
    target: str
    hardware: bool
    state: str
    reason: str
    submitted_s: float
    started_s: float | None
    ended_s: float | None
    rc: int | None
    exit_reason: str | None
    armed_by: str | None
    ended_by: str | None

    def to_json(self) -> dict[str, Any]:
        return {
            "job": self.id,
            "owner": self.owner,
            "state": self.state,
            "reason": self.reason,
            "target": self.target,
            "hardware": self.hardware,
            "scenario": self.spec.scenario,
            "controller": self.spec.controller,
            "spec": self.spec.to_json(),
            "submitted_s": self.submitted_s,
            "started_s": self.started_s,
            "ended_s": self.ended_s,
            "rc": self.rc,
            "exit_reason": self.exit_reason,
            "armed_by": self.armed_by,
            "ended_by": self.ended_by,
        }


class JobStore:
    """The jobs of one service (thread-safe: one connection behind a lock)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")  # a job's state survives a power cut
        self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _one(self, sql: str, args: Iterable[Any]) -> sqlite3.Row | None:
        with self._lock:
            row: sqlite3.Row | None = self._db.execute(sql, tuple(args)).fetchone()
            return row

    def recover(self) -> tuple[list[int], list[int]]:
        """After a restart: running jobs -> aborted, waiting_operator -> queued. Returns both id lists."""
        with self._lock:
            running = [r[0] for r in self._db.execute("SELECT id FROM jobs WHERE state='running'")]
            waiting = [r[0] for r in self._db.execute("SELECT id FROM jobs WHERE state='waiting_operator'")]
            self._db.execute(
                "UPDATE jobs SET state='aborted', ended_s=?, reason=? WHERE state='running'",
                (time.time(), "the service stopped while the job ran (its nodes' watchdogs safed it)"),
            )
            self._db.execute(
                "UPDATE jobs SET state='queued', reason='back in the queue: the service restarted before "
                "the operator armed it' WHERE state='waiting_operator'"
            )
        return running, waiting

    def submit(self, owner: str, spec: JobSpec, *, hardware: bool) -> int:
        with self._lock:
            cur = self._db.execute(
                "INSERT INTO jobs (owner, spec, target, hardware, state, submitted_s) VALUES (?,?,?,?,?,?)",
                (owner, json.dumps(spec.to_json()), spec.target, int(hardware), "queued", time.time()),
            )
            assert cur.lastrowid is not None
            return int(cur.lastrowid)

    def get(self, job: int) -> JobRecord | None:
        row = self._one("SELECT * FROM jobs WHERE id=?", (job,))
        return None if row is None else _record(row)

    def newest(self, *, limit: int = 200) -> list[JobRecord]:
        """The newest ``limit`` jobs, oldest first."""
        with self._lock:
            rows = self._db.execute("SELECT * FROM jobs ORDER BY id DESC LIMIT ?", (limit,)).fetchall()
        return [_record(r) for r in reversed(rows)]

    def counts(self) -> dict[str, int]:
        with self._lock:
            rows = self._db.execute("SELECT state, COUNT(*) FROM jobs GROUP BY state").fetchall()
        found = {r[0]: int(r[1]) for r in rows}
        return {s: found.get(s, 0) for s in STATES}

    def queued(self, *, hardware: bool) -> list[JobRecord]:
        """The queued jobs of one kind, oldest first."""
        with self._lock:
            rows = self._db.execute(
                "SELECT * FROM jobs WHERE state='queued' AND hardware=? ORDER BY id", (int(hardware),)
            ).fetchall()
        return [_record(r) for r in rows]

    def move(self, job: int, from_states: Iterable[str], to_state: str, **fields: Any) -> bool:
        """Compare-and-set: move ``job`` to ``to_state`` only if it is in one of ``from_states``."""
        froms = list(from_states)
        if to_state not in STATES or not set(froms) <= set(STATES):
            raise ValueError(f"unknown state in {froms} -> {to_state}")
        allowed = {"reason", "started_s", "ended_s", "rc", "exit_reason", "armed_by", "ended_by"}
        if not set(fields) <= allowed:
            raise ValueError(f"unknown job fields {sorted(set(fields) - allowed)}")
        sets = ", ".join(["state=?", *(f"{k}=?" for k in fields)])
        marks = ",".join("?" * len(froms))
        with self._lock:
            cur = self._db.execute(
                f"UPDATE jobs SET {sets} WHERE id=? AND state IN ({marks})",  # noqa: S608 - names are fixed above
                (to_state, *fields.values(), job, *froms),
            )
            return cur.rowcount == 1


def _record(row: sqlite3.Row) -> JobRecord:
    return JobRecord(
        id=int(row["id"]),
        owner=row["owner"],
        spec=JobSpec.stored(json.loads(row["spec"])),
        target=row["target"],
        hardware=bool(row["hardware"]),
        state=row["state"],
        reason=row["reason"],
        submitted_s=row["submitted_s"],
        started_s=row["started_s"],
        ended_s=row["ended_s"],
        rc=row["rc"],
        exit_reason=row["exit_reason"],
        armed_by=row["armed_by"],
        ended_by=row["ended_by"],
    )

"""How the recorder turns messages into table columns and dashboard rows, in blocks.

- :func:`columns_of`: a block of per-tick records (:mod:`bus.batch`) as the Parquet columns of
  its message type; :func:`row_of`: one message as one row of the very same columns (events,
  heartbeats and the other messages with strings). Vectors are split per component
  (``position_ned_m_x`` ..., ``rotor_speed_rad_s_1`` ...), the truth block is ``truth_*``
  columns plus ``has_truth`` (NaN when absent), enums are ints.
- :class:`PartTable`: the rows and blocks of one table, written as one Parquet part per flush.
- :class:`TickJoiner`: state, command, observer and reference of each tick joined, block-wise,
  into the rows ``dashboards.record.RrdStream.append_block`` takes.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bus import ObserverMsg, RateCommandMsg, ReferenceMsg, StateMsg, TorqueCommandMsg, TruthState
from bus.batch import BatchDecoder
from bus.schema import unit_of
from metrics.run_table import save_table

_TRUTH_TEMPLATE = TruthState(
    position_ned_m=(math.nan,) * 3,
    velocity_ned_m_s=(math.nan,) * 3,
    euler_rad=(math.nan,) * 3,
    body_rates_rad_s=(math.nan,) * 3,
    rotor_speed_rad_s=(math.nan,) * 4,
    rotor_saturated=False,
    wind_ned_m_s=(math.nan,) * 3,
    disturbance_position_m_s2=(math.nan,) * 3,
    disturbance_attitude_rad_s2=(math.nan,) * 3,
)
_SUFFIX = {3: ("x", "y", "z"), 4: ("1", "2", "3", "4")}
#: The column prefix of a message's vector fields, as in the run table (metrics/run_table.py):
#: a state carries what the controller is given, a reference message the scenario's reference.
_PREFIX = {"StateMsg": "meas_", "ReferenceMsg": "ref_"}
#: Integer columns whatever their first value (the rest are typed from it).
_UINT64 = frozenset(
    "seq t_mono_ns tick state_seq ticks missed_deadlines dropped rejected recv_mono_ns".split()
)


def _suffixes(n: int, name: str = "") -> tuple[str, ...]:
    """Component names of vector field ``name``: Euler / attitude ones phi theta psi, body rates
    p q r, rotors 1..4, the rest x y z (as in the run table)."""
    if n == 3 and ("euler" in name or "attitude" in name):
        return ("phi", "theta", "psi")
    if n == 3 and ("body_rates" in name or "rates_sp" in name):
        return ("p", "q", "r")
    return _SUFFIX.get(n, tuple(str(i) for i in range(n)))


def _column(cls: type[Any], field: str, vector: bool) -> str:
    """A message field's column name (vectors get the message's prefix; the truth block has its own)."""
    return _PREFIX.get(cls.__name__, "") + field if vector else field


# ----------------------------------------------------------------------------- rows
_ROW_BUILDERS: dict[type[Any], Callable[[Any], dict[str, Any]]] = {}


def row_of(msg: Any) -> dict[str, Any]:
    """The Parquet row of one message (one generated function per message class: a single dict
    display, about 10x cheaper than walking the fields at every message)."""
    build = _ROW_BUILDERS.get(type(msg))
    if build is None:
        build = _ROW_BUILDERS[type(msg)] = _compile_row_builder(msg)
    return build(msg)


def _compile_row_builder(sample: Any) -> Callable[[Any], dict[str, Any]]:
    items: list[str] = []

    def walk(obj: Any, expr: str, prefix: str) -> None:
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            name, e = prefix + f.name, f"{expr}.{f.name}"
            if f.name == "t_sim_us":
                items.append(f"'t_s': {e} / 1e6")
            if f.name == "truth":
                items.append(f"'has_truth': {e} is not None")
                walk(_TRUTH_TEMPLATE, "t", "truth_")
            elif isinstance(v, tuple):
                col = name if prefix else _column(type(obj), f.name, True)
                sfx = _suffixes(len(v), f.name)
                items.extend(f"'{col}_{c}': float({e}[{i}])" for i, c in enumerate(sfx))
            elif isinstance(v, enum.IntEnum):
                items.append(f"'{name}': int({e})")
            else:
                items.append(f"'{name}': {e}")

    walk(sample, "m", "")
    truth = (
        "t = m.truth if m.truth is not None else _TRUTH_TEMPLATE\n    " if hasattr(sample, "truth") else ""
    )
    src = f"def build(m):\n    {truth}return {{{', '.join(items)}}}\n"
    scope: dict[str, Any] = {"_TRUTH_TEMPLATE": _TRUTH_TEMPLATE}
    exec(compile(src, f"<recorder row of {type(sample).__name__}>", "exec"), scope)  # noqa: S102
    built: Callable[[Any], dict[str, Any]] = scope["build"]
    return built


# ----------------------------------------------------------------------------- blocks
def columns_of(dec: BatchDecoder, rec: np.ndarray) -> dict[str, np.ndarray]:
    """The columns :func:`row_of` would give each record of ``rec`` (same names, same order)."""
    n = rec.shape[0]
    out: dict[str, np.ndarray] = {}

    def put(name: str, col: np.ndarray | None, shape: tuple[int, ...], is_bool: bool, base: str = "") -> None:
        if shape:  # a vector: one column per component
            for i, sfx in enumerate(_suffixes(shape[0], name)):
                out[f"{base or name}_{sfx}"] = col[:, i].copy() if col is not None else np.full(n, math.nan)
        elif is_bool:  # booleans travel as u1
            out[name] = col.astype(np.bool_) if col is not None else np.zeros(n, dtype=np.bool_)
        else:
            assert col is not None
            out[name] = col.copy()

    for f in dataclasses.fields(dec.cls):
        if f.name == "t_sim_us":
            out["t_s"] = rec["t_sim_us"] / 1e6
        if f.name != "truth":
            dt = rec.dtype[f.name]
            put(f.name, rec[f.name], dt.shape, dt.base == np.uint8, _column(dec.cls, f.name, bool(dt.shape)))
            continue
        out["has_truth"] = np.full(n, dec.with_truth)
        for tf in dataclasses.fields(_TRUTH_TEMPLATE):
            v = getattr(_TRUTH_TEMPLATE, tf.name)
            shape = (len(v),) if isinstance(v, tuple) else ()
            put("truth_" + tf.name, rec["truth_" + tf.name] if dec.with_truth else None, shape, True)
    return out


# ----------------------------------------------------------------------------- Parquet parts
def _arrow_type(name: str, v: Any) -> pa.DataType:
    if name in _UINT64:
        return pa.uint64()
    if name == "t_sim_us":
        return pa.int64()
    if isinstance(v, np.ndarray):
        return pa.string() if v.dtype == object else pa.from_numpy_dtype(v.dtype)
    if isinstance(v, bool):
        return pa.bool_()
    if isinstance(v, int):
        return pa.uint64() if v >= 0 else pa.int64()
    if isinstance(v, float):
        return pa.float64()
    return pa.string()


_COMPONENTS = frozenset("x y z phi theta psi p q r 1 2 3 4".split())


def _unit(column: str) -> str:
    """The unit a raw message column's name declares (a vector component: its field's)."""
    base, _, comp = column.rpartition("_")
    return unit_of(column) or (unit_of(base) if comp in _COMPONENTS else "")


class PartTable:
    """Rows and column blocks of one message type, written as one Parquet part per flush (in
    arrival order: ``recv_mono_ns``)."""

    def __init__(self, directory: Path, schema: pa.Schema | None = None) -> None:
        self.dir = directory
        self.rows: list[dict[str, Any]] = []
        self.blocks: list[dict[str, np.ndarray]] = []
        #: None: typed from the first row or block, units from the field names (``unit_of``)
        self.schema = schema
        self.parts = 0
        self.rows_written = 0

    def add(self, row: dict[str, Any]) -> None:
        self.rows.append(row)

    def add_columns(self, cols: dict[str, np.ndarray]) -> None:
        self.blocks.append(cols)

    def flush(self) -> None:
        if not self.rows and not self.blocks:
            return
        if self.schema is None:
            first = self.blocks[0] if self.blocks else self.rows[0]
            self.schema = pa.schema(
                [pa.field(k, _arrow_type(k, v), metadata={"unit": _unit(k)}) for k, v in first.items()]
            )
        tables = []
        if self.rows:
            tables.append(pa.Table.from_pylist(self.rows, schema=self.schema))
        if self.blocks:
            cols = {k: np.concatenate([b[k] for b in self.blocks]) for k in self.blocks[0]}
            tables.append(pa.Table.from_pydict(cols, schema=self.schema))
        table = tables[0] if len(tables) == 1 else pa.concat_tables(tables).sort_by("recv_mono_ns")
        self.dir.mkdir(parents=True, exist_ok=True)
        name = f"part-{self.parts:06d}.parquet"
        tmp = self.dir / f".{name}.tmp"
        save_table(table, tmp)
        os.replace(tmp, self.dir / name)
        self.parts += 1
        self.rows_written += table.num_rows
        self.rows, self.blocks = [], []


def read_table(directory: Path | str) -> pa.Table:
    """Read every complete part of a recorder table (after a clean stop or a ``kill -9``)."""
    files = sorted(Path(directory).glob("part-*.parquet"))
    if not files:
        raise FileNotFoundError(f"no Parquet parts in {directory}")
    return pa.concat_tables([pq.read_table(f) for f in files])


# ----------------------------------------------------------------------------- dashboard rows
#: Which record columns feed which dashboard fields, per message class: (tick column, pairs).
_JOIN: dict[type[Any], tuple[str, tuple[tuple[str, str], ...]]] = {
    StateMsg: (
        "seq",
        (
            ("meas_position_ned_m", "position_ned_m"),
            ("meas_euler_rad", "euler_rad"),
            ("meas_body_rates_rad_s", "body_rates_rad_s"),
        ),
    ),
    TorqueCommandMsg: ("state_seq", (("thrust_n", "thrust_n"), ("torque_nm", "torque_nm"))),
    RateCommandMsg: ("state_seq", (("rates_sp_rad_s", "rates_sp_rad_s"),)),
    ObserverMsg: (
        "tick",
        (
            ("euler_sp_rad", "euler_sp_rad"),
            ("sliding_attitude", "sliding_attitude_rad_s"),
            ("sliding_position", "sliding_position_m_s"),
            ("disturbance_est_attitude", "disturbance_est_attitude_rad_s2"),
            ("disturbance_est_position", "disturbance_est_position_m_s2"),
            ("velocity_est_ned_m_s", "velocity_est_ned_m_s"),
        ),
    ),
    ReferenceMsg: ("tick", (("ref_position_ned_m", "position_ned_m"), ("ref_euler_rad", "euler_rad"))),
}
_STATE_TRUE = (
    ("position_ned_m", "truth_position_ned_m"),
    ("velocity_ned_m_s", "truth_velocity_ned_m_s"),
    ("euler_rad", "truth_euler_rad"),
    ("body_rates_rad_s", "truth_body_rates_rad_s"),
    ("rotor_speed_rad_s", "truth_rotor_speed_rad_s"),
)
#: What happened *during* the physics step after a tick's command (wind, injected disturbance,
#: saturation) travels with the next state: it belongs to the tick before (as `bench run` logs it).
_STEP_TRUE = (
    ("wind_ned_m_s", "truth_wind_ned_m_s"),
    ("disturbance_true_position", "truth_disturbance_position_m_s2"),
    ("disturbance_true_attitude", "truth_disturbance_attitude_rad_s2"),
)
#: Without truth, the state's own measurement stands for the true attitude and position.
_STATE_MEASURED = (
    ("euler_rad", "euler_rad"),
    ("body_rates_rad_s", "body_rates_rad_s"),
    ("position_ned_m", "position_ned_m"),
)


class TickJoiner:
    """Join the messages of each tick into dashboard rows (``RrdStream.append_block`` fields).

    Blocks come in per message type; a tick is emitted once ``lag`` ticks newer states have
    arrived (all on ``final``), in tick order, and only if its state did (its time stamp). A
    later record of a tick overwrites an earlier one; records of an emitted tick are dropped.
    """

    def __init__(self, lag: int = 50) -> None:
        self.lag = lag
        self.max_k = -1
        self.emitted_k = -1
        self._chunks: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []

    def add_block(self, dec: BatchDecoder, rec: np.ndarray, wall_s: np.ndarray | None = None) -> None:
        """Records ``rec`` of one decoder; ``wall_s`` their wall-clock stamps (state only)."""
        tick_col, pairs = _JOIN[dec.cls]
        k = rec[tick_col].astype(np.int64)
        cols = {name: rec[src] for name, src in pairs}
        if dec.cls is StateMsg:
            cols["t_s"] = rec["t_sim_us"] / 1e6
            if wall_s is not None:
                cols["wall_time_s"] = wall_s
            pairs_true = _STATE_TRUE if dec.with_truth else _STATE_MEASURED
            cols.update({name: rec[src] for name, src in pairs_true})
            if dec.with_truth:
                step = {name: rec[src] for name, src in _STEP_TRUE}
                step["rotor_saturated"] = rec["truth_rotor_saturated"].astype(np.bool_)
                prev = k - 1
                ok = (prev > self.emitted_k) & (prev >= 0)
                if ok.any():
                    self._chunks.append((prev[ok], {n: v[ok] for n, v in step.items()}))
        keep = k > self.emitted_k
        if not keep.all():
            k, cols = k[keep], {n: v[keep] for n, v in cols.items()}
        if k.size == 0:
            return
        if dec.cls is StateMsg:
            self.max_k = max(self.max_k, int(k.max()))
        self._chunks.append((k, cols))

    def take(self, final: bool = False) -> dict[str, np.ndarray] | None:
        """Rows old enough to be complete (all on ``final``) as a block, in tick order."""
        limit = self.max_k if final else self.max_k - self.lag
        now, later = [], []
        for k, cols in self._chunks:
            m = k <= limit
            if m.any():
                now.append((k[m], {n: v[m] for n, v in cols.items()}))
            if not m.all():
                later.append((k[~m], {n: v[~m] for n, v in cols.items()}))
        self._chunks = later
        if not now:
            return None
        ticks = np.unique(np.concatenate([k for k, _ in now]))
        self.emitted_k = max(self.emitted_k, int(ticks[-1]))
        block: dict[str, np.ndarray] = {}
        for k, cols in now:
            at = np.searchsorted(ticks, k)
            for name, v in cols.items():
                if name not in block:
                    fill = False if v.dtype == np.bool_ else math.nan
                    block[name] = np.full((ticks.size, *v.shape[1:]), fill, dtype=v.dtype)
                block[name][at] = v
        if "t_s" not in block:
            return None
        has_t = ~np.isnan(block["t_s"])  # a tick whose state was lost has no time stamp
        if not has_t.any():
            return None
        return {name: v[has_t] for name, v in block.items()}

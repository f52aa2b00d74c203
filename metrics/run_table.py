"""The one table of a flight, one row per control tick: what `bench run` writes as ``run.parquet`` and
the recorder of `bench up` as ``recorder/run/`` (Parquet parts), with the same columns, meaning and
units (docs/recordings.md).

Names: ``truth_*`` is the plant's state (the simulator's truth; on hardware the best-known state,
i.e. what the autopilot reports), ``meas_*`` what the controller was given, ``ref_*`` the
scenario's reference; vectors are split per component: ``_x _y _z`` (NED world, or FRD body for
torques), ``_phi _theta _psi`` (Euler ZYX), ``_p _q _r`` (body rates), ``_1 .. _4`` (rotors). Every
field of the Arrow schema carries its ``unit`` and ``doc`` in its metadata; time is ``t_s`` in
seconds. NaN: not produced by this law or target.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

XYZ = ("x", "y", "z")
EUL = ("phi", "theta", "psi")
PQR = ("p", "q", "r")
ROTORS = ("1", "2", "3", "4")

#: (RunLog field, column base, components, unit, meaning), in column order.
RUN_FIELDS: tuple[tuple[str, str, tuple[str, ...], str, str], ...] = (
    ("t_s", "t_s", (), "s", "control tick time on the run clock (sim time; hardware: since the run started)"),
    ("wall_time_s", "wall_time_s", (), "s", "wall-clock time of the tick's state (UNIX); NaN in lockstep"),
    ("position_ned_m", "truth_position_ned_m", XYZ, "m", "plant position (hardware: best-known)"),
    ("velocity_ned_m_s", "truth_velocity_ned_m_s", XYZ, "m/s", "plant velocity (hardware: best-known)"),
    ("euler_rad", "truth_euler_rad", EUL, "rad", "plant attitude, Euler ZYX (hardware: best-known)"),
    ("body_rates_rad_s", "truth_body_rates_rad_s", PQR, "rad/s", "plant body rates, FRD"),
    (
        "meas_position_ned_m",
        "meas_position_ned_m",
        XYZ,
        "m",
        "position the controller saw (held between fixes)",
    ),
    ("meas_euler_rad", "meas_euler_rad", EUL, "rad", "attitude the controller saw"),
    ("meas_body_rates_rad_s", "meas_body_rates_rad_s", PQR, "rad/s", "body rates the controller saw"),
    ("ref_position_ned_m", "ref_position_ned_m", XYZ, "m", "the scenario's position reference"),
    (
        "ref_euler_rad",
        "ref_euler_rad",
        EUL,
        "rad",
        "the scenario's attitude reference (yaw only in position mode)",
    ),
    ("euler_sp_rad", "euler_sp_rad", EUL, "rad", "the attitude set-point the controller flew"),
    ("thrust_n", "thrust_n", (), "N", "commanded thrust u_z (along body -z)"),
    ("torque_nm", "torque_nm", XYZ, "N m", "commanded body torques, FRD"),
    ("rates_sp_rad_s", "rates_sp_rad_s", PQR, "rad/s", "commanded body-rate set-point (rates + thrust)"),
    ("sliding_attitude", "sliding_attitude_rad_s", EUL, "rad/s", "attitude sliding variable s_theta"),
    ("sliding_position", "sliding_position_m_s", XYZ, "m/s", "position sliding variable s_xi"),
    ("disturbance_est_attitude", "disturbance_est_attitude_rad_s2", EUL, "rad/s^2", "EFESO d_hat, attitude"),
    ("disturbance_est_position", "disturbance_est_position_m_s2", XYZ, "m/s^2", "EFESO d_hat, position"),
    ("velocity_est_ned_m_s", "velocity_est_ned_m_s", XYZ, "m/s", "the controller's velocity estimate"),
    ("rotor_speed_rad_s", "truth_rotor_speed_rad_s", ROTORS, "rad/s", "rotor speeds"),
    ("rotor_saturated", "truth_rotor_saturated", (), "bool", "a rotor at its speed limit this tick"),
    ("wind_ned_m_s", "truth_wind_ned_m_s", XYZ, "m/s", "wind velocity"),
    (
        "disturbance_true_position",
        "truth_disturbance_position_m_s2",
        XYZ,
        "m/s^2",
        "injected external acceleration",
    ),
    (
        "disturbance_true_attitude",
        "truth_disturbance_attitude_rad_s2",
        EUL,
        "rad/s^2",
        "injected angular acceleration",
    ),
)


def _names(base: str, comps: tuple[str, ...]) -> list[str]:
    return [f"{base}_{c}" for c in comps] if comps else [base]


def run_schema() -> pa.Schema:
    """The Arrow schema of the run table, ``unit`` and ``doc`` in each field's metadata."""
    fields = []
    for _field, base, comps, unit, doc in RUN_FIELDS:
        tp = pa.bool_() if unit == "bool" else pa.float64()
        for name in _names(base, comps):
            fields.append(pa.field(name, tp, metadata={"unit": "" if unit == "bool" else unit, "doc": doc}))
    return pa.schema(fields)


def run_columns(arrays: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The run table's columns from RunLog-named arrays (``(K,)`` or ``(K, n)``); a field that is
    absent or None becomes NaN (False for flags), so every writer gives every column."""
    k = int(np.asarray(arrays["t_s"]).shape[0])
    out: dict[str, np.ndarray] = {}
    for field, base, comps, unit, _doc in RUN_FIELDS:
        v = arrays.get(field)
        names = _names(base, comps)
        if v is None:
            fill = np.zeros(k, dtype=np.bool_) if unit == "bool" else np.full(k, np.nan)
            out.update({n: fill for n in names})
            continue
        a: np.ndarray = np.asarray(v, dtype=np.bool_ if unit == "bool" else np.float64)
        if field == "t_s":  # the bus carries whole microseconds: the same stamp in every writer
            a = np.round(np.asarray(v, dtype=np.float64) * 1e6) / 1e6
        if comps:
            for j, n in enumerate(names):
                out[n] = a[:, j]
        else:
            out[names[0]] = a
    return out


def run_table(arrays: Mapping[str, Any], metadata: Mapping[str, str] | None = None) -> pa.Table:
    """The run table of ``arrays`` (:func:`run_columns`) with ``metadata`` on the schema."""
    schema = run_schema()
    if metadata:
        schema = schema.with_metadata({k.encode(): v.encode() for k, v in metadata.items()})
    return pa.Table.from_pydict(run_columns(arrays), schema=schema)


def run_arrays(table: pa.Table) -> dict[str, np.ndarray]:
    """Inverse of :func:`run_columns`: RunLog-named arrays from a run table."""
    out: dict[str, np.ndarray] = {}
    for field, base, comps, _unit, _doc in RUN_FIELDS:
        cols = [table.column(n).to_numpy() for n in _names(base, comps)]
        out[field] = np.stack(cols, axis=1) if comps else cols[0]
    return out


def save_table(table: pa.Table, path: str | Path) -> None:
    """Write ``table`` as the bench writes every Parquet file: dictionary pages for its text columns
    only. On float columns, where every value is distinct, dictionary encoding (pyarrow's default)
    doubled the write's CPU and made the file 10-15 % larger (a recorder part of 1000 states: 3.7 ->
    1.7 ms, 311 -> 272 kB)."""
    text = [f.name for f in table.schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]
    pq.write_table(table, path, use_dictionary=text)


def markdown() -> str:
    """The column reference of docs/recordings.md (a test keeps it current)."""
    rows = ["| column(s) | unit | meaning |", "|---|---|---|"]
    for _field, base, comps, unit, doc in RUN_FIELDS:
        cols = f"`{base}_{{{','.join(comps)}}}`" if comps else f"`{base}`"
        rows.append(f"| {cols} | {unit} | {doc} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    print(markdown(), end="")

"""Write flights to Rerun ``.rrd`` files: whole runs (:func:`write_rrd`) or live blocks (:class:`RrdStream`).

Everything is batched with ``rr.send_columns`` (per-sample ``rr.log`` is far too slow at 1 kHz);
styling is logged once, as static data, the first time an entity receives samples. Every sample is
stamped on the ``sim_time`` timeline with the log's own ``t_s`` (and on ``wall_time`` when the
caller gives host times), never with the viewer's or the recorder's clock. The dashboard blueprint
(:func:`dashboards.blueprint.build_blueprint`) is embedded as the recording's default layout.

NaN means "not produced by this law/target" (``metrics.runlog``): a plot entity whose every sample is
NaN in a block is not logged; isolated NaNs are logged and show as gaps. Non-finite positions and
attitudes are never fed to the 3-D transforms (held at the last finite value, or the origin).
Frames: docs/frames.md; the 3-D world is NED and is declared with ``ViewCoordinates.FRD``.
"""

from __future__ import annotations

import math
import os
import re
import threading
import time
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Final

import numpy as np
import rerun as rr
from numpy.typing import ArrayLike, NDArray

from bus.targets import target_capability
from dashboards import paths as P
from dashboards.blueprint import build_blueprint
from metrics.runlog import Event, RunLog

FloatArray = NDArray[np.float64]

APPLICATION_ID: Final = "multirotor-bench"

#: Per-tick RunLog fields and their trailing shape (a row of a block).
TICK_FIELDS: Final[dict[str, tuple[int, ...]]] = {
    "t_s": (),
    "position_ned_m": (3,),
    "velocity_ned_m_s": (3,),
    "euler_rad": (3,),
    "body_rates_rad_s": (3,),
    "meas_position_ned_m": (3,),
    "meas_euler_rad": (3,),
    "meas_body_rates_rad_s": (3,),
    "ref_position_ned_m": (3,),
    "ref_euler_rad": (3,),
    "euler_sp_rad": (3,),
    "thrust_n": (),
    "torque_nm": (3,),
    "rates_sp_rad_s": (3,),
    "sliding_attitude": (3,),
    "sliding_position": (3,),
    "disturbance_est_attitude": (3,),
    "disturbance_est_position": (3,),
    "velocity_est_ned_m_s": (3,),
    "rotor_speed_rad_s": (4,),
    "rotor_saturated": (),
    "wind_ned_m_s": (3,),
    "disturbance_true_position": (3,),
    "disturbance_true_attitude": (3,),
}
#: Optional per-tick column: host wall clock [s since the Unix epoch] -> ``wall_time`` timeline.
WALL_TIME_FIELD: Final = "wall_time_s"

_EXTRA_NAME = re.compile(r"^[A-Za-z0-9_]+$")
_ROLE_COLORS: Final = {
    "true": (31, 119, 180),
    "reference": (90, 90, 90),
    "set-point": (255, 127, 14),
    "measured": (44, 160, 44),
    "estimate": (214, 39, 40),
}
_AXIS_COLORS: Final = ((214, 39, 40), (44, 160, 44), (31, 119, 180), (148, 103, 189))
#: Compare mode: one hue family per run (shades for the series of an entity); reference stays grey.
_RUN_PALETTES: Final = (
    ((8, 48, 107), (33, 113, 181), (107, 174, 214), (66, 146, 198)),
    ((166, 54, 3), (241, 105, 19), (253, 174, 107), (230, 85, 13)),
    ((0, 68, 27), (35, 139, 69), (116, 196, 118), (65, 171, 93)),
    ((63, 0, 125), (106, 81, 163), (158, 154, 200), (128, 125, 186)),
)
_SATURATED_RGB: Final = (230, 20, 20)
_ROTOR_RGB: Final = (255, 170, 0)


class RecordingError(RuntimeError):
    """The recording could not be written (bad block, closed stream, sink failure)."""


@dataclass(frozen=True, slots=True)
class VehicleGeometry:
    """How the vehicle is drawn in the 3-D view (drawing only; never used for control).

    Rotor layout: quad-X numbered as the seed's mixer, eq. (8)-(9): rotor 1 front-right,
    2 rear-left, 3 front-left, 4 rear-right (the PX4 quad-X order), at ``arm_length_m`` from the
    centre along the body diagonals (FRD).
    """

    #: c_t [N/(rad/s)^2], thrust per rotor f_i = c_t Omega_i^2 (seed eq. 7). The seed gives no value;
    #: default is a stated engineering choice for a 450 mm class quad with 10" props, pass the
    #: plant's own value.
    thrust_coeff_n_per_rad2_s2: float = 1.1e-5
    #: l [m], arm length (seed Table 1: 0.225 m).
    arm_length_m: float = 0.225
    #: Drawn arrow length per newton of rotor thrust [m/N] (0.05: hover ~4.4 N -> ~0.22 m).
    thrust_arrow_m_per_n: float = 0.05
    #: Drawn wind arrow length per m/s of wind [m/(m/s)].
    wind_arrow_m_per_m_s: float = 0.2
    #: Gimbal rig joint limits [rad] as ((roll_min, roll_max), (pitch_min, pitch_max)); drawn when
    #: target == "rig". Default +/-0.5 rad is a stated engineering choice; pass the rig's values.
    rig_joint_limits_rad: tuple[tuple[float, float], tuple[float, float]] = ((-0.5, 0.5), (-0.5, 0.5))

    def __post_init__(self) -> None:
        if not (1e-9 <= self.thrust_coeff_n_per_rad2_s2 <= 1e-2):
            raise ValueError(
                f"thrust_coeff_n_per_rad2_s2={self.thrust_coeff_n_per_rad2_s2} outside [1e-9, 1e-2]"
            )
        if not (0.01 <= self.arm_length_m <= 5.0):
            raise ValueError(f"arm_length_m={self.arm_length_m} outside [0.01, 5] m")
        if not (0.0 < self.thrust_arrow_m_per_n <= 10.0) or not (0.0 < self.wind_arrow_m_per_m_s <= 10.0):
            raise ValueError("arrow scales must be in (0, 10]")
        for lo, hi in self.rig_joint_limits_rad:
            if not (math.isfinite(lo) and math.isfinite(hi) and -math.pi / 2 < lo < hi < math.pi / 2):
                raise ValueError(f"rig joint limit ({lo}, {hi}) must satisfy -pi/2 < lo < hi < pi/2")

    def rotor_positions_frd_m(self) -> FloatArray:
        """(4, 3) rotor hub positions in the body FRD frame [m], seed eq. (8) numbering."""
        d = self.arm_length_m / math.sqrt(2.0)
        return np.array([[d, d, 0.0], [-d, -d, 0.0], [d, -d, 0.0], [-d, d, 0.0]])


@dataclass(frozen=True, slots=True)
class HealthSeries:
    """Loop health from the bench's health topic, on the sim-time axis.

    ``t_s`` [s] sim time of each health sample, ``latency_us`` [us] measured loop latency,
    ``missed`` True where the tick missed its deadline.
    """

    t_s: FloatArray
    latency_us: FloatArray
    missed: NDArray[np.bool_]

    def __post_init__(self) -> None:
        n = np.shape(self.t_s)
        if len(n) != 1 or np.shape(self.latency_us) != n or np.shape(self.missed) != n:
            raise ValueError("HealthSeries arrays must be 1-D and of equal length")
        if not np.all(np.isfinite(self.t_s)):
            raise ValueError("HealthSeries.t_s must be finite")


def euler_zyx_to_quat_xyzw(euler_rad: FloatArray) -> FloatArray:
    """Body->world unit quaternions (x, y, z, w) from ZYX Euler angles (docs/frames.md).

    Parameters
    ----------
    euler_rad : (K, 3) array
        Roll phi, pitch theta, yaw psi [rad]. Non-finite rows give the identity.

    Returns
    -------
    (K, 4) array
        Quaternions in Rerun's (x, y, z, w) order.
    """
    e = np.asarray(euler_rad, dtype=np.float64)
    bad = ~np.all(np.isfinite(e), axis=1)
    e = np.where(bad[:, None], 0.0, e)
    cr, sr = np.cos(e[:, 0] / 2), np.sin(e[:, 0] / 2)
    cp, sp = np.cos(e[:, 1] / 2), np.sin(e[:, 1] / 2)
    cy, sy = np.cos(e[:, 2] / 2), np.sin(e[:, 2] / 2)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    return np.stack([x, y, z, w], axis=1)


def series_colors(names: Sequence[str], run_index: int | None = None) -> list[tuple[int, int, int]]:
    """Colours of the lines of one plot entity (role colours; one hue family per run in compare)."""
    out: list[tuple[int, int, int]] = []
    for j, name in enumerate(names):
        role = name.split(" [")[0]
        if role == "reference":
            out.append(_ROLE_COLORS["reference"])
        elif run_index is not None:
            out.append(_RUN_PALETTES[run_index % len(_RUN_PALETTES)][j % 4])
        elif role in _ROLE_COLORS:
            out.append(_ROLE_COLORS[role])
        else:
            out.append(_AXIS_COLORS[j % len(_AXIS_COLORS)])
    return out


def _fill_forward(x: FloatArray, carry: FloatArray | None) -> FloatArray:
    """Replace non-finite rows by the last finite row (``carry`` from a previous block, else 0)."""
    ok = np.all(np.isfinite(x), axis=1)
    if ok.all():
        return x
    idx = np.where(ok, np.arange(len(x)), -1)
    np.maximum.accumulate(idx, out=idx)
    first = carry if carry is not None else np.zeros(x.shape[1])
    return np.where((idx >= 0)[:, None], x[np.maximum(idx, 0)], first)


def _wrap_deg(x: FloatArray) -> FloatArray:
    return (x + 180.0) % 360.0 - 180.0


def _coerce_block(rows: Mapping[str, ArrayLike]) -> dict[str, FloatArray]:
    """Validate a block of ticks: known keys, equal length, right trailing shapes, finite times."""
    unknown = set(rows) - set(TICK_FIELDS) - {WALL_TIME_FIELD}
    if unknown:
        raise ValueError(f"unknown block field(s) {sorted(unknown)}; known: {sorted(TICK_FIELDS)}")
    if "t_s" not in rows:
        raise ValueError("a block needs 't_s' (sim time of each tick, s)")
    t = np.asarray(rows["t_s"], dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"t_s must be 1-D, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t_s must be finite")
    k = t.shape[0]
    out: dict[str, FloatArray] = {"t_s": t}
    for name, value in rows.items():
        if name == "t_s":
            continue
        trailing = TICK_FIELDS.get(name, ())
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != (k, *trailing):
            raise ValueError(f"field {name!r} has shape {arr.shape}, expected {(k, *trailing)}")
        if name == WALL_TIME_FIELD and not np.all(np.isfinite(arr)):
            raise ValueError("wall_time_s must be finite")
        out[name] = np.where(np.isinf(arr), np.nan, arr)
    return out


def runlog_rows(log: RunLog) -> dict[str, FloatArray]:
    """The per-tick arrays of a :class:`~metrics.runlog.RunLog` as one block (``append_block`` input)."""
    names = {f.name for f in fields(RunLog)}
    return {name: np.asarray(getattr(log, name)) for name in TICK_FIELDS if name in names}


class _Writer:
    """Logs static scene data, blocks of ticks, events and health to one RecordingStream."""

    def __init__(self, rec: rr.RecordingStream, geometry: VehicleGeometry, root: str = "") -> None:
        self.rec = rec
        self.geom = geometry
        self.root = root
        self._styled: set[str] = set()
        self._last_pos: FloatArray | None = None
        self._trail_bucket = -math.inf
        self._lock = threading.Lock()

    def path(self, p: str) -> str:
        return P.rooted(self.root, p)

    # ---- static ----------------------------------------------------------------------------
    def log_static(self, *, target: str, meta: Mapping[str, Any], reference_path: FloatArray | None) -> None:
        rec, g = self.rec, self.geom
        rec.log(self.path(P.WORLD), rr.ViewCoordinates.FRD, static=True)
        rec.log(self.path(P.VEHICLE), rr.TransformAxes3D(axis_length=1.5 * g.arm_length_m), static=True)
        rotors = g.rotor_positions_frd_m()
        rec.log(
            self.path(P.FRAME),
            rr.LineStrips3D([rotors[[0, 1]], rotors[[2, 3]]], colors=[(70, 70, 70)], radii=0.01),
            static=True,
        )
        rec.log(
            self.path(P.ROTORS),
            rr.Arrows3D.from_fields(origins=rotors, radii=0.012, labels=["1", "2", "3", "4"]),
            static=True,
        )
        if reference_path is not None:
            ref = np.asarray(reference_path, dtype=np.float64).reshape(-1, 3)
            ref = ref[np.all(np.isfinite(ref), axis=1)]
            if len(ref) > 10_000:
                ref = ref[:: int(math.ceil(len(ref) / 10_000))]
            if len(ref) >= 2:
                rec.log(
                    self.path(P.REFERENCE_PATH),
                    rr.LineStrips3D([ref], colors=[(90, 90, 90)], radii=0.01),
                    static=True,
                )
        if not target_capability(target).measures_position:  # the rig: draw its joint limits
            rec.log(self.path(P.RIG_LIMITS), rig_limit_strips(g), static=True)
        self.log_info(meta)

    def log_info(self, meta: Mapping[str, Any]) -> None:
        lines = ["# Run", ""] + [f"- **{k}**: `{v}`" for k, v in meta.items()]
        self.rec.log(
            self.path(P.INFO), rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True
        )
        props: dict[str, Any] = {k: str(v) for k, v in meta.items()}
        self.rec.send_property("run", rr.AnyValues(**props))

    def _style(self, path: str, archetype: Any) -> None:
        if path not in self._styled:
            self._styled.add(path)
            self.rec.log(self.path(path), archetype, static=True)

    # ---- plots -------------------------------------------------------------------------------
    def _plot(self, idx: list[rr.TimeColumn], path: str, *cols: FloatArray) -> None:
        data = np.stack(cols, axis=1) if len(cols) > 1 else cols[0]
        if not np.any(np.isfinite(data)):
            return
        names = P.PLOT_SERIES[path]
        self._style(path, rr.SeriesLines(names=list(names), colors=series_colors(names), widths=1.5))
        self.rec.send_columns(self.path(path), indexes=idx, columns=rr.Scalars.columns(scalars=data))

    def log_block(self, cols: Mapping[str, FloatArray]) -> None:
        with self._lock:
            self._log_block(cols)

    def _log_block(self, cols: Mapping[str, FloatArray]) -> None:
        t = cols["t_s"]
        k = t.shape[0]
        if k == 0:
            return

        def get(name: str) -> FloatArray:
            v = cols.get(name)
            if v is None:
                return np.full((k, *TICK_FIELDS[name]), np.nan) if TICK_FIELDS[name] else np.full(k, np.nan)
            return v

        idx = [rr.TimeColumn(P.SIM_TIME, duration=t)]
        if WALL_TIME_FIELD in cols:
            idx.append(rr.TimeColumn(P.WALL_TIME, timestamp=cols[WALL_TIME_FIELD]))

        pos, ref, meas = get("position_ned_m"), get("ref_position_ned_m"), get("meas_position_ned_m")
        for i, a in enumerate(P.AXES_NED):
            self._plot(idx, f"plots/position/{a}", pos[:, i], ref[:, i], meas[:, i])
        eul, eref, esp, emeas = (
            np.rad2deg(get(n)) for n in ("euler_rad", "ref_euler_rad", "euler_sp_rad", "meas_euler_rad")
        )
        for i, a in enumerate(P.AXES_RPY):
            self._plot(idx, f"plots/attitude/{a}", eul[:, i], eref[:, i], esp[:, i], emeas[:, i])
        self._plot(idx, "plots/error/position", *(pos - ref).T)
        target_att = np.where(np.isfinite(esp), esp, eref)
        self._plot(idx, "plots/error/attitude", *_wrap_deg(eul - target_att).T)
        self._plot(idx, "plots/sliding/position", *get("sliding_position").T)
        self._plot(idx, "plots/sliding/attitude", *get("sliding_attitude").T)
        self._plot(idx, "plots/control/thrust", get("thrust_n"))
        self._plot(idx, "plots/control/torque", *get("torque_nm").T)
        self._plot(idx, "plots/control/rates_sp", *np.rad2deg(get("rates_sp_rad_s")).T)
        omega = get("rotor_speed_rad_s")
        self._plot(idx, "plots/rotors/speed", *omega.T)
        dpe, dpt = get("disturbance_est_position"), get("disturbance_true_position")
        dae, dat = get("disturbance_est_attitude"), get("disturbance_true_attitude")
        ve, vt = get("velocity_est_ned_m_s"), get("velocity_ned_m_s")
        for i, a in enumerate(P.AXES_NED):
            self._plot(idx, f"plots/observer/disturbance_position/{a}", dpe[:, i], dpt[:, i])
            self._plot(idx, f"plots/observer/velocity/{a}", ve[:, i], vt[:, i])
        for i, a in enumerate(P.AXES_RPY):
            self._plot(idx, f"plots/observer/disturbance_attitude/{a}", dae[:, i], dat[:, i])
        wind = get("wind_ned_m_s")
        self._plot(idx, "plots/wind", *wind.T)

        sat = get("rotor_saturated")
        sat_mask = np.nan_to_num(sat, nan=0.0) > 0.5
        if sat_mask.any():
            self._style(
                P.ROTOR_SATURATED,
                rr.SeriesPoints(
                    names="saturated", colors=[_SATURATED_RGB], markers="cross", marker_sizes=4.0
                ),
            )
            peak = np.nan_to_num(np.nanmax(np.where(np.isfinite(omega), omega, -np.inf), axis=1), neginf=0.0)
            self.rec.send_columns(
                self.path(P.ROTOR_SATURATED),
                indexes=[rr.TimeColumn(P.SIM_TIME, duration=t[sat_mask])],
                columns=rr.Scalars.columns(scalars=peak[sat_mask]),
            )

        # ---- 3-D scene ----
        pos_f = _fill_forward(pos, self._last_pos)
        self._last_pos = pos_f[-1].copy()
        self.rec.send_columns(
            self.path(P.VEHICLE),
            indexes=idx,
            columns=rr.Transform3D.columns(
                translation=pos_f, quaternion=euler_zyx_to_quat_xyzw(get("euler_rad"))
            ),
        )
        thrust = self.geom.thrust_coeff_n_per_rad2_s2 * np.nan_to_num(omega, nan=0.0) ** 2  # seed eq. (7)
        vectors = np.zeros((k, 4, 3))
        vectors[:, :, 2] = -thrust * self.geom.thrust_arrow_m_per_n  # along body -z (up)
        colors = np.where(sat_mask[:, None, None], _SATURATED_RGB, _ROTOR_RGB).astype(np.uint8)
        colors = np.broadcast_to(colors, (k, 4, 3)).reshape(-1, 3)
        self.rec.send_columns(
            self.path(P.ROTORS),
            indexes=idx,
            columns=rr.Arrows3D.columns(vectors=vectors.reshape(-1, 3), colors=colors).partition([4] * k),
        )
        ref_ok = np.all(np.isfinite(ref), axis=1)
        if ref_ok.any():
            self._style(P.REFERENCE, rr.Points3D.from_fields(colors=[(90, 90, 90)], radii=0.05))
            self.rec.send_columns(
                self.path(P.REFERENCE),
                indexes=[rr.TimeColumn(P.SIM_TIME, duration=t[ref_ok])],
                columns=rr.Points3D.columns(positions=ref[ref_ok]),
            )
        pos_ok = np.all(np.isfinite(pos), axis=1)
        bucket = np.floor(t * 50.0 + 1e-6)  # trail decimated to 50 Hz (tolerant of float tick times)
        prev = np.concatenate([[self._trail_bucket], bucket[:-1]])
        take = pos_ok & (bucket != prev)
        self._trail_bucket = float(bucket[-1])
        if take.any():
            self._style(P.TRAIL, rr.Points3D.from_fields(colors=[(31, 119, 180)], radii=0.02))
            self.rec.send_columns(
                self.path(P.TRAIL),
                indexes=[rr.TimeColumn(P.SIM_TIME, duration=t[take])],
                columns=rr.Points3D.columns(positions=pos[take]),
            )
        wind_ok = np.all(np.isfinite(wind), axis=1)
        if wind_ok.any():
            self._style(P.WIND, rr.Arrows3D.from_fields(colors=[(0, 150, 200)], radii=0.015))
            self.rec.send_columns(
                self.path(P.WIND),
                indexes=[rr.TimeColumn(P.SIM_TIME, duration=t[wind_ok])],
                columns=rr.Arrows3D.columns(
                    origins=pos_f[wind_ok], vectors=wind[wind_ok] * self.geom.wind_arrow_m_per_m_s
                ),
            )

    # ---- events, health, extras ----------------------------------------------------------------
    def log_events(self, events: Sequence[Event]) -> None:
        if not events:
            return
        t = np.array([e.t_s for e in events], dtype=np.float64)
        if not np.all(np.isfinite(t)):
            raise ValueError("event times must be finite")
        with self._lock:
            self.rec.send_columns(
                self.path(P.EVENTS),
                indexes=[rr.TimeColumn(P.SIM_TIME, duration=t)],
                columns=rr.TextLog.columns(
                    text=[f"[{e.kind}] {e.message}" for e in events], level=[_event_level(e) for e in events]
                ),
            )

    def log_health(self, health: HealthSeries) -> None:
        t = np.asarray(health.t_s, dtype=np.float64)
        if t.size == 0:
            return
        lat = np.asarray(health.latency_us, dtype=np.float64)
        missed = np.asarray(health.missed, dtype=bool)
        with self._lock:
            self._plot([rr.TimeColumn(P.SIM_TIME, duration=t)], P.HEALTH_LATENCY, lat)
            if missed.any():
                self._style(
                    P.HEALTH_MISSED,
                    rr.SeriesPoints(names="missed deadline", colors=[_SATURATED_RGB], markers="cross"),
                )
                self.rec.send_columns(
                    self.path(P.HEALTH_MISSED),
                    indexes=[rr.TimeColumn(P.SIM_TIME, duration=t[missed])],
                    columns=rr.Scalars.columns(scalars=np.nan_to_num(lat[missed], nan=0.0)),
                )

    def log_extras(self, t: FloatArray, extras: Mapping[str, ArrayLike]) -> None:
        for name, value in extras.items():
            if not _EXTRA_NAME.match(name):
                raise ValueError(f"extra series name {name!r} must match [A-Za-z0-9_]+")
            arr = np.asarray(value, dtype=np.float64)
            if arr.ndim not in (1, 2) or arr.shape[0] != t.shape[0]:
                raise ValueError(
                    f"extra {name!r} has shape {arr.shape}, expected ({t.shape[0]},) or ({t.shape[0]}, n)"
                )
            path = f"{P.EXTRA_PREFIX}/{name}"
            names = [name] if arr.ndim == 1 else [f"{name}[{j}]" for j in range(arr.shape[1])]
            with self._lock:
                self._style(path, rr.SeriesLines(names=names, colors=series_colors(names)))
                self.rec.send_columns(
                    self.path(path),
                    indexes=[rr.TimeColumn(P.SIM_TIME, duration=t)],
                    columns=rr.Scalars.columns(scalars=np.where(np.isinf(arr), np.nan, arr)),
                )


def _event_level(e: Event) -> str:
    kind = e.kind.lower()
    if kind in ("watchdog", "diverged", "link_lost", "error"):
        return "ERROR"
    if kind in ("saturation", "warning", "missed_deadline"):
        return "WARN"
    if kind == "exit" and "complete" not in e.message.lower():
        return "WARN"
    return "INFO"


def rig_limit_strips(geometry: VehicleGeometry, radius_m: float | None = None) -> rr.LineStrips3D:
    """The gimbal's tilt envelope: where the body up-axis (-z) points at the roll/pitch joint limits.

    A closed loop at ``radius_m`` (default 2 arm lengths) around the pivot (world origin), traced
    along the boundary of the roll x pitch limit box with yaw 0, plus the four corner spokes.
    """
    r = 2.0 * geometry.arm_length_m if radius_m is None else radius_m
    (rlo, rhi), (plo, phi_) = geometry.rig_joint_limits_rad
    n = 24
    edge = np.linspace(0.0, 1.0, n, endpoint=False)
    roll = np.concatenate(
        [rlo + (rhi - rlo) * edge, np.full(n, rhi), rhi - (rhi - rlo) * edge, np.full(n, rlo)]
    )
    pitch = np.concatenate(
        [np.full(n, plo), plo + (phi_ - plo) * edge, np.full(n, phi_), phi_ - (phi_ - plo) * edge]
    )
    # body -z in NED for ZYX Euler with yaw 0: -(third column of R) = (-s_th c_ph, s_ph, -c_th c_ph)
    up = np.stack([-np.sin(pitch) * np.cos(roll), np.sin(roll), -np.cos(pitch) * np.cos(roll)], axis=1) * r
    loop = np.vstack([up, up[:1]])
    spokes = [np.vstack([np.zeros(3), up[i]]) for i in (0, n, 2 * n, 3 * n)]
    return rr.LineStrips3D([loop, *spokes], colors=[(200, 60, 60)], radii=0.006)


def _meta(scenario: str, controller: str, seed: int, target: str, exit_reason: str | None) -> dict[str, Any]:
    return {
        "scenario": scenario,
        "controller": controller,
        "seed": seed,
        "target": target,
        "exit_reason": exit_reason if exit_reason is not None else "(running)",
    }


def _rerun_env_defaults() -> None:
    """Keep Rerun's config (analytics off) inside the project when the caller did not set it."""
    if "XDG_CONFIG_HOME" not in os.environ:
        os.environ["XDG_CONFIG_HOME"] = str(Path(__file__).resolve().parent.parent / ".config")


class RrdStream:
    """Incremental recording for the live recorder: blocks of ticks in, ``.rrd`` (and/or viewer) out.

    The file is flushed to the OS at least every ``flush_period_s`` (after an append, and by a
    background thread when the producer stalls), so a ``kill -9`` of the writer loses at most
    the last ``flush_period_s`` of data; the file written so far stays readable (without footer).

    Parameters
    ----------
    path : Path | str | None
        ``.rrd`` file to write (overwritten), or None for viewer-only streaming.
    target : str
        ``"sim"``, ``"rig"`` or ``"flight"`` (selects the layout).
    scenario, controller : str
        Names stored in the recording properties and the run-info panel.
    seed : int
        Scenario seed (stored likewise).
    application_id : str
        Rerun application id (blueprints are matched by it).
    sinks : Iterable
        Extra Rerun sinks, e.g. ``rr.GrpcServerSink(bind_ip="127.0.0.1", ...)`` (see dashboards.live).
    geometry : VehicleGeometry
        Drawing parameters (rotor thrust coefficient, arm length, rig limits).
    reference_path_ned_m : (M, 3) array, optional
        Whole reference path [m] for the static 3-D polyline (the scenario's, when known ahead).
    flush_period_s : float
        Longest time between flushes [s], in (0, 10]; default 1 s (engineering choice).
    write_footer : bool
        Write the RRD footer (chunk manifest) at ``close()``; keeps per-chunk metadata in memory.
    label : str, optional
        Run root label (entities under ``/<label>/``); None for the normal single-run layout.

    Examples
    --------
    >>> s = RrdStream(tmp_path / "live.rrd", target="sim")           # doctest: +SKIP
    >>> s.append_block({"t_s": t, "position_ned_m": pos})            # doctest: +SKIP
    >>> s.close(exit_reason="completed")                             # doctest: +SKIP
    """

    def __init__(
        self,
        path: Path | str | None,
        *,
        target: str,
        scenario: str = "",
        controller: str = "",
        seed: int = 0,
        application_id: str = APPLICATION_ID,
        sinks: Iterable[Any] = (),
        geometry: VehicleGeometry | None = None,
        reference_path_ned_m: ArrayLike | None = None,
        flush_period_s: float = 1.0,
        write_footer: bool = True,
        label: str | None = None,
        recording_id: str | None = None,
    ) -> None:
        if target not in P.TARGETS:
            raise ValueError(f"target={target!r}; expected one of {P.TARGETS}")
        if not (0.0 < flush_period_s <= 10.0):
            raise ValueError(f"flush_period_s={flush_period_s} outside (0, 10] s")
        _rerun_env_defaults()
        extra_sinks = list(sinks)
        if path is None and not extra_sinks:
            raise ValueError("RrdStream needs a file path and/or at least one sink")
        self.path = Path(path) if path is not None else None
        self._meta = _meta(scenario, controller, seed, target, None)
        self._flush_period_s = flush_period_s
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id or uuid.uuid4().hex)
        all_sinks: list[Any] = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            all_sinks.append(rr.FileSink(self.path, write_footer=write_footer))
        all_sinks += extra_sinks
        self.rec.set_sinks(*all_sinks, default_blueprint=build_blueprint(target))
        self._writer = _Writer(self.rec, geometry or VehicleGeometry(), P.root_for(label))
        ref = None if reference_path_ned_m is None else np.asarray(reference_path_ned_m, dtype=np.float64)
        self._writer.log_static(target=target, meta=self._meta, reference_path=ref)
        self._closed = False
        self._dirty = True
        self._last_flush = time.monotonic()
        self._rows = 0
        self._last_t_s = 0.0
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="rrd-flush", daemon=True)
        self._flusher.start()

    @property
    def rows_written(self) -> int:
        """Number of ticks appended so far."""
        return self._rows

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError("RrdStream is closed")

    def _flush_loop(self) -> None:
        while not self._stop.wait(self._flush_period_s / 2):
            if self._dirty and time.monotonic() - self._last_flush >= self._flush_period_s / 2:
                self.flush()

    def append_block(self, rows: Mapping[str, ArrayLike]) -> None:
        """Log a block of ticks: a dict of arrays keyed by ``RunLog`` field names (``t_s`` required).

        Missing fields are treated as not produced (NaN). An optional ``wall_time_s`` column puts
        the ticks on the ``wall_time`` timeline too. Flushes when ``flush_period_s`` has elapsed.

        Raises
        ------
        ValueError
            Unknown field, wrong shape, or non-finite ``t_s``.
        RecordingError
            The stream is closed.
        """
        self._check_open()
        cols = _coerce_block(rows)
        self._writer.log_block(cols)
        self._rows += int(cols["t_s"].shape[0])
        if cols["t_s"].size:
            self._last_t_s = float(cols["t_s"][-1])
        self._dirty = True
        if time.monotonic() - self._last_flush >= self._flush_period_s:
            self.flush()

    def append_events(self, events: Sequence[Event]) -> None:
        """Log run events (arm, disturbance on, watchdog, ...) at their own sim times."""
        self._check_open()
        self._writer.log_events(events)
        self._dirty = True

    def append_health(self, health: HealthSeries) -> None:
        """Log a block of loop-health samples (latency, missed deadlines)."""
        self._check_open()
        self._writer.log_health(health)
        self._dirty = True

    def append_extras(self, t_s: ArrayLike, extras: Mapping[str, ArrayLike]) -> None:
        """Log extra scalar series ``plots/extra/<name>`` stamped with ``t_s`` [s]."""
        self._check_open()
        t = np.asarray(t_s, dtype=np.float64)
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise ValueError("t_s of extras must be a finite 1-D array")
        self._writer.log_extras(t, extras)
        self._dirty = True

    def flush(self, timeout_s: float = 5.0) -> None:
        """Push everything logged so far to the file / sinks (blocks up to ``timeout_s``)."""
        if self._closed:
            return
        self._dirty = False
        self._last_flush = time.monotonic()
        self.rec.flush(timeout_sec=timeout_s)

    def close(self, exit_reason: str | None = None, *, end_t_s: float | None = None) -> None:
        """Finish the recording: log the exit reason (if given), flush, write the footer, close sinks.

        Parameters
        ----------
        exit_reason : str, optional
            Why the run ended (``RunLog.exit_reason``); logged as the last event at ``end_t_s`` [s]
            (default: time of the last appended tick) and stored in the run properties.
        """
        if self._closed:
            return
        if exit_reason is not None:
            self._meta["exit_reason"] = exit_reason
            self._writer.log_info(self._meta)
            t_end = self._last_t_s if end_t_s is None else end_t_s
            self._writer.log_events([Event(t_end, "exit", exit_reason)])
        self._stop.set()
        self._flusher.join(timeout=5.0)
        self.rec.flush(timeout_sec=30.0)
        self._closed = True
        rr.disconnect(recording=self.rec)

    def __enter__(self) -> RrdStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_rrd(
    log: RunLog,
    path: Path | str,
    *,
    application_id: str = APPLICATION_ID,
    extras: Mapping[str, ArrayLike] | None = None,
    health: HealthSeries | None = None,
    wall_time_s: ArrayLike | None = None,
    geometry: VehicleGeometry | None = None,
    label: str | None = None,
) -> Path:
    """Write a finished flight to ``path`` as one ``.rrd`` with the dashboard blueprint embedded.

    Parameters
    ----------
    log : metrics.runlog.RunLog
        The flight (one vehicle). Its ``t_s`` [s] stamps every sample on ``sim_time``.
    path : Path | str
        Output file; written to ``<path>.partial`` then renamed, so a crash never leaves a
        truncated file under the final name. Parent directories are created.
    application_id : str
        Rerun application id.
    extras : Mapping[str, array], optional
        Extra per-tick scalar series, ``(K,)`` or ``(K, n)``, logged as ``plots/extra/<name>``.
    health : HealthSeries, optional
        Loop latency / missed deadlines from the health topic.
    wall_time_s : (K,) array, optional
        Host wall clock of each tick [s since epoch] -> ``wall_time`` timeline.
    geometry : VehicleGeometry, optional
        Drawing parameters; pass the plant's thrust coefficient and arm length.
    label : str, optional
        Put the run under ``/<label>/`` (normally None; comparison files are merged by ``view``).

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ValueError
        Arrays of the wrong shape, non-finite ``t_s``, bad extras.

    Examples
    --------
    >>> write_rrd(log, "runs/hover/fnhntsmc.rrd")                    # doctest: +SKIP
    """
    out = Path(path)
    rows: dict[str, ArrayLike] = dict(runlog_rows(log))
    if wall_time_s is not None:
        rows[WALL_TIME_FIELD] = wall_time_s
    cols = _coerce_block(rows)  # validate before touching the file system
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".partial")
    stream = RrdStream(
        partial,
        target=log.target,
        scenario=log.scenario,
        controller=log.controller,
        seed=log.seed,
        application_id=application_id,
        geometry=geometry,
        reference_path_ned_m=cols["ref_position_ned_m"] if "ref_position_ned_m" in cols else None,
        flush_period_s=10.0,
        label=label,
    )
    try:
        stream.append_block(cols)
        stream.append_events(log.events)
        if health is not None:
            stream.append_health(health)
        if extras:
            stream.append_extras(cols["t_s"], extras)
        t_end = float(cols["t_s"][-1]) if len(log) else 0.0
        stream.close(exit_reason=log.exit_reason, end_t_s=t_end)
    except BaseException:
        stream.close()
        partial.unlink(missing_ok=True)
        raise
    os.replace(partial, out)
    return out

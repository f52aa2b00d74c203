"""Whole-run recordings: read back through Rerun's own reader (rerun.chunk.RrdReader)."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from dashboards import paths as P
from dashboards.readback import entity_paths, temporal_columns
from dashboards.record import (
    HealthSeries,
    VehicleGeometry,
    euler_zyx_to_quat_xyzw,
    write_rrd,
)
from dashboards.synthetic import synthetic_runlog
from metrics.runlog import RunLog

RATE_HZ = 200.0
DURATION_S = 3.0


@pytest.fixture(scope="module")
def sim_log() -> RunLog:
    return synthetic_runlog(DURATION_S, RATE_HZ, target="sim", seed=1)


@pytest.fixture(scope="module")
def sim_rrd(sim_log: RunLog, tmp_path_factory: pytest.TempPathFactory) -> Path:
    k = len(sim_log)
    health_t = sim_log.t_s[::2]
    health = HealthSeries(
        health_t, np.linspace(100.0, 900.0, len(health_t)), np.arange(len(health_t)) % 50 == 7
    )
    return write_rrd(
        sim_log,
        tmp_path_factory.mktemp("rec") / "run.rrd",
        health=health,
        extras={"throttle": np.linspace(0, 1, k), "pair": np.ones((k, 2))},
        wall_time_s=1.7e9 + sim_log.t_s,
        geometry=VehicleGeometry(thrust_coeff_n_per_rad2_s2=1.2e-5, arm_length_m=0.225),
    )


def _at(series: tuple[np.ndarray, list], t: float) -> list[float]:
    times, values = series
    i = int(np.argmin(np.abs(times - t)))
    assert abs(times[i] - t) < 1e-9
    return values[i]


def test_recording_holds_every_expected_entity_with_one_sample_per_tick(
    sim_rrd: Path, sim_log: RunLog
) -> None:
    cols = temporal_columns(sim_rrd)
    k = len(sim_log)
    expected = [p for p in P.PLOT_SERIES if p not in ("plots/control/rates_sp", P.HEALTH_LATENCY)]
    for path in expected:
        assert "/" + path in cols, path
        assert len(cols["/" + path][0]) == k, path
    assert len(cols["/" + P.HEALTH_LATENCY][0]) == len(sim_log.t_s[::2])
    assert len(cols["/plots/extra/throttle"][0]) == k
    ents = entity_paths(sim_rrd)
    for path in (
        P.VEHICLE,
        P.ROTORS,
        P.TRAIL,
        P.WIND,
        P.REFERENCE,
        P.REFERENCE_PATH,
        P.FRAME,
        P.EVENTS,
        P.INFO,
    ):
        assert "/" + path in ents, path
    assert "/" + P.RIG_LIMITS not in ents


def test_series_that_the_law_does_not_produce_are_not_logged(sim_rrd: Path) -> None:
    # the synthetic sim run has NaN rate set-points (torque mode)
    assert "/plots/control/rates_sp" not in temporal_columns(sim_rrd)


def test_plot_values_match_the_log_at_checked_times(sim_rrd: Path, sim_log: RunLog) -> None:
    cols = temporal_columns(sim_rrd)
    for k in (0, 137, len(sim_log) - 1):
        t = float(sim_log.t_s[k])
        north = _at(cols["/plots/position/north"], t)
        assert north == pytest.approx(
            [
                sim_log.position_ned_m[k, 0],
                sim_log.ref_position_ned_m[k, 0],
                sim_log.meas_position_ned_m[k, 0],
            ]
        )
        pitch = _at(cols["/plots/attitude/pitch"], t)
        assert pitch[0] == pytest.approx(np.rad2deg(sim_log.euler_rad[k, 1]))
        assert pitch[2] == pytest.approx(np.rad2deg(sim_log.euler_sp_rad[k, 1]))
        assert np.isnan(pitch[1])  # position mode: no scenario pitch reference
        err = _at(cols["/plots/error/position"], t)
        assert err == pytest.approx(list(sim_log.position_ned_m[k] - sim_log.ref_position_ned_m[k]))
        assert _at(cols["/plots/control/thrust"], t) == pytest.approx([sim_log.thrust_n[k]])
        assert _at(cols["/plots/sliding/attitude"], t) == pytest.approx(list(sim_log.sliding_attitude[k]))
        d = _at(cols["/plots/observer/disturbance_position/north"], t)
        assert d == pytest.approx(
            [sim_log.disturbance_est_position[k, 0], sim_log.disturbance_true_position[k, 0]]
        )
        v = _at(cols["/plots/observer/velocity/east"], t)
        assert v == pytest.approx([sim_log.velocity_est_ned_m_s[k, 1], sim_log.velocity_ned_m_s[k, 1]])
        assert _at(cols["/plots/rotors/speed"], t) == pytest.approx(list(sim_log.rotor_speed_rad_s[k]))


def test_saturation_marks_sit_exactly_at_saturated_ticks(sim_rrd: Path, sim_log: RunLog) -> None:
    times, _ = temporal_columns(sim_rrd)["/" + P.ROTOR_SATURATED]
    assert sim_log.rotor_saturated.any()
    np.testing.assert_allclose(times, sim_log.t_s[sim_log.rotor_saturated], atol=1e-9)


def test_missed_deadlines_are_marked_on_the_health_plot(sim_rrd: Path, sim_log: RunLog) -> None:
    times, values = temporal_columns(sim_rrd)["/" + P.HEALTH_MISSED]
    health_t = sim_log.t_s[::2]
    np.testing.assert_allclose(times, health_t[np.arange(len(health_t)) % 50 == 7], atol=1e-9)
    assert all(100.0 <= v[0] <= 900.0 for v in values)


def test_vehicle_transform_follows_position_and_attitude(sim_rrd: Path, sim_log: RunLog) -> None:
    trans = temporal_columns(sim_rrd, "Transform3D:translation")["/" + P.VEHICLE]
    quats = temporal_columns(sim_rrd, "Transform3D:quaternion")["/" + P.VEHICLE]
    k = 300
    t = float(sim_log.t_s[k])
    assert np.asarray(_at(trans, t), dtype=float).ravel() == pytest.approx(sim_log.position_ned_m[k])
    q = np.asarray(_at(quats, t), dtype=float).ravel()
    assert q == pytest.approx(euler_zyx_to_quat_xyzw(sim_log.euler_rad[k : k + 1])[0], abs=1e-6)


def test_rotor_arrows_are_thrust_coefficient_times_speed_squared(sim_rrd: Path, sim_log: RunLog) -> None:
    arrows = temporal_columns(sim_rrd, "Arrows3D:vectors")["/" + P.ROTORS]
    k = 50
    vec = np.asarray(_at(arrows, float(sim_log.t_s[k])), dtype=float)
    assert vec.shape == (4, 3)
    expected_len = 1.2e-5 * sim_log.rotor_speed_rad_s[k] ** 2 * VehicleGeometry().thrust_arrow_m_per_n
    np.testing.assert_allclose(-vec[:, 2], expected_len, rtol=1e-5)  # up = body -z
    np.testing.assert_allclose(vec[:, :2], 0.0)


def test_trail_is_decimated_to_fifty_hertz(sim_rrd: Path) -> None:
    times, _ = temporal_columns(sim_rrd, "Points3D:positions")["/" + P.TRAIL]
    assert len(times) == int(DURATION_S * 50)
    assert np.diff(times) == pytest.approx(0.02)


def test_events_and_exit_reason_are_logged_as_text_at_their_times(sim_rrd: Path, sim_log: RunLog) -> None:
    times, rows = temporal_columns(sim_rrd, "TextLog:text")["/" + P.EVENTS]
    texts = [r[0] for r in rows]
    assert [t for t in times[:2]] == pytest.approx([e.t_s for e in sim_log.events])
    assert "[arm]" in texts[0] and "[disturbance_on]" in texts[1]
    assert texts[-1] == "[exit] completed" and times[-1] == pytest.approx(sim_log.t_s[-1])


def test_blueprint_and_run_properties_are_embedded(sim_rrd: Path) -> None:
    reader = RrdReader(sim_rrd)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    assert reader.recordings()[0].application_id == "multirotor-bench"
    assert len(reader.store()) > 0  # the footer/manifest was written


def test_wall_time_timeline_is_written_when_given(sim_rrd: Path) -> None:
    chunks = [c for c in RrdReader(sim_rrd).stream().to_chunks() if c.entity_path == "/plots/position/north"]
    assert any(P.WALL_TIME in c.timeline_names for c in chunks if not c.is_static)


def test_rig_recording_draws_joint_limits_and_keeps_the_pivot_at_the_origin(tmp_path: Path) -> None:
    log = synthetic_runlog(1.0, 100.0, target="rig")
    out = write_rrd(log, tmp_path / "rig.rrd")
    ents = entity_paths(out)
    assert "/" + P.RIG_LIMITS in ents
    cols = temporal_columns(out)
    assert "/plots/position/north" not in cols and "/plots/attitude/roll" in cols
    trans = temporal_columns(out, "Transform3D:translation")["/" + P.VEHICLE][1]
    assert np.all(np.isfinite(np.asarray(trans, dtype=float))) and np.allclose(
        np.asarray(trans, dtype=float), 0.0
    )


def test_nan_positions_hold_the_last_finite_pose(tmp_path: Path) -> None:
    log = synthetic_runlog(1.0, 100.0)
    log.position_ned_m[40:60] = np.nan
    out = write_rrd(log, tmp_path / "gap.rrd")
    trans = np.asarray(temporal_columns(out, "Transform3D:translation")["/" + P.VEHICLE][1], dtype=float)
    trans = trans.reshape(len(log), 3)
    assert np.all(np.isfinite(trans))
    np.testing.assert_allclose(trans[45], log.position_ned_m[39])


def test_quaternion_rotates_body_axes_like_the_zyx_rotation_matrix() -> None:
    phi, th, psi = 0.3, -0.2, 1.1
    x, y, z, w = euler_zyx_to_quat_xyzw(np.array([[phi, th, psi]]))[0]
    rq = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    cz, sz, cy, sy, cx, sx = np.cos(psi), np.sin(psi), np.cos(th), np.sin(th), np.cos(phi), np.sin(phi)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    np.testing.assert_allclose(rq, rz @ ry @ rx, atol=1e-12)


def test_rotor_layout_matches_the_seed_mixer_signs() -> None:
    # seed eq. (8): u_phi ~ (-1, +1, +1, -1), u_theta ~ (+1, -1, +1, -1) for unit thrusts (FRD)
    r = VehicleGeometry(arm_length_m=0.2).rotor_positions_frd_m()
    roll_sign = np.sign(-r[:, 1])  # roll torque of an upward thrust at (x, y) is -y f
    pitch_sign = np.sign(r[:, 0])  # pitch torque is +x f
    assert list(roll_sign) == [-1, 1, 1, -1] and list(pitch_sign) == [1, -1, 1, -1]
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 0.2)


def test_bad_arrays_raise_value_error_and_leave_no_file(tmp_path: Path) -> None:
    log = synthetic_runlog(0.5, 100.0)
    log.thrust_n = log.thrust_n[:-1]
    with pytest.raises(ValueError, match="thrust_n"):
        write_rrd(log, tmp_path / "bad.rrd")
    log = synthetic_runlog(0.5, 100.0)
    log.t_s = log.t_s.copy()
    log.t_s[3] = np.nan
    with pytest.raises(ValueError, match="t_s"):
        write_rrd(log, tmp_path / "bad.rrd")
    with pytest.raises(ValueError, match="extra"):
        write_rrd(synthetic_runlog(0.5, 100.0), tmp_path / "bad.rrd", extras={"a b": np.zeros(50)})
    assert list(tmp_path.iterdir()) == []


def test_vehicle_geometry_rejects_implausible_values() -> None:
    with pytest.raises(ValueError):
        VehicleGeometry(thrust_coeff_n_per_rad2_s2=0.0)
    with pytest.raises(ValueError):
        VehicleGeometry(rig_joint_limits_rad=((0.3, -0.3), (-0.5, 0.5)))


def test_empty_log_writes_a_valid_recording(tmp_path: Path) -> None:
    log = synthetic_runlog(0.05, 100.0)
    for f in fields(RunLog):
        v = getattr(log, f.name)
        if isinstance(v, np.ndarray):
            setattr(log, f.name, v[:0])
    out = write_rrd(log, tmp_path / "empty.rrd")
    assert "/" + P.INFO in entity_paths(out)
    assert "/plots/position/north" not in temporal_columns(out)

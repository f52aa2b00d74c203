"""Closed-loop regressions on the 6-DoF plant (bench runs), one per bug fixed in the fairness pass."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller.gains import CascadeLimits
from controller.interface import Capability, Measurement, NominalModel, Reference
from controller.registry import make_controller
from scenarios.model import load_scenario
from sides.runner import fly, run
from sides.sim import build_sides

ALL = ("fnhntsmc", "finite_time", "pid", "ibsmc", "rbssmc", "cntsmc_ctc", "ranftsmc")


def _final_offset(name: str, overrides: list[str]) -> tuple[str, float]:
    sc = load_scenario("hover_smoke", overrides)
    out = run(sc, name)
    assert out.log is not None
    err = out.log.position_ned_m - out.log.ref_position_ned_m
    last = out.log.t_s >= sc.duration_s - 2.0
    return out.exit_reasons[0], float(np.abs(err[last]).max())


@pytest.mark.parametrize("name", ALL)
def test_every_controller_hovers_from_1m_offset_with_10hz_gps(name: str) -> None:
    # bug 1: the dirty derivative of a 10 Hz sample-and-hold GPS at the tick rate gave velocity
    # spikes; PID flew 37 m away in 5 s, finite_time / ibsmc / cntsmc_ctc drifted metres.
    reason, worst = _final_offset(name, ["duration_s=8"])
    assert reason == "completed"
    assert worst < 0.5, f"{name}: |e| up to {worst:.2f} m over the last 2 s"


def test_pid_velocity_derivative_ignores_held_gps_samples() -> None:
    # bug 1 at unit level: between GPS samples the velocity estimate is held, not zeroed/spiked.
    c = make_controller("pid", NominalModel(), _torque())
    nan3 = np.full((1, 3), np.nan)
    z3 = np.zeros((1, 3))
    ref = Reference(np.array([[0.0, 0.0, -2.0]]), z3, z3, z3, z3, z3)
    pos = np.array([[0.0, 0.0, -2.0]])
    c.reset(0.0, Measurement(pos, nan3, z3, z3))
    dt = 0.002
    vx = []
    for k in range(1, 200):
        t = k * dt
        if k % 50 == 0:  # 10 Hz GPS moving at 1 m/s along x
            pos = np.array([[t * 1.0, 0.0, -2.0]])
        cmd = c.step(t, dt, Measurement(pos, nan3, z3, z3), ref)
        vx.append(float(cmd.velocity_est_ned_m_s[0, 0]))
    v = np.asarray(vx[120:])  # after the second GPS sample
    assert np.all(v > 0.5) and np.all(v < 1.5)


def _torque() -> Capability:
    return Capability.TORQUE_THRUST


def test_prefilter_updates_gps_axes_only_on_gps_samples() -> None:
    # bug 2: the Kalman pre-filter took every lidar (50 Hz) tick as a fresh GPS x/y sample.
    plant, _ = build_sides(load_scenario("seed_5_2_outdoor"), "pid")
    fresh = []
    for k in range(20):
        pm = plant.measure(k * 0.01)
        assert pm.fresh_axes is not None
        fresh.append(pm.fresh_axes[0].copy())
    f = np.asarray(fresh)
    assert f[:, 0].sum() == 2 and f[:, 2].sum() == 10  # 10 Hz x/y, 50 Hz z over 0.2 s at 100 Hz ticks


def test_tilt_setpoint_uses_measured_yaw_so_a_yaw_error_does_not_misdirect_thrust() -> None:
    # bug 3: phi_d, theta_d were built with the reference yaw; with the vehicle yawed 90 deg the
    # thrust then pointed 90 deg off and fnhntsmc left the tuning step scenario by > 10 m.
    c = make_controller("finite_time", NominalModel(), _torque())
    z3 = np.zeros((1, 3))
    nan3 = np.full((1, 3), np.nan)
    eul = np.array([[0.0, 0.0, np.pi / 2]])  # yawed east, reference yaw 0
    pos = np.array([[1.0, 0.0, -2.0]])  # 1 m north of the set-point: must accelerate south
    ref = Reference(np.array([[0.0, 0.0, -2.0]]), z3, z3, z3, z3, z3)
    c.reset(0.0, Measurement(pos, nan3, eul, z3))
    cmd = c.step(0.0, 0.002, Measurement(pos, nan3, eul, z3), ref)
    phi_d, theta_d = cmd.euler_sp_rad[0, 0], cmd.euler_sp_rad[0, 1]
    # facing east, "south" is to the right: roll right (phi > 0), no pitch
    assert phi_d > 0.05 and abs(theta_d) < 1e-6


@pytest.mark.parametrize("name", ("pid", "fnhntsmc"))
def test_rates_thrust_flight_tracks_the_seed_trajectory_within_a_metre(name: str) -> None:
    # bugs 2 + 4 (pre-filter freshness, PID v_dot low-pass MPC_VELD_LP): both laws tracked 1.4-4.7 m off.
    sc = load_scenario("seed_5_2_outdoor", ["duration_s=20", "sensors.noise=false"])
    out = run(sc, name, record=False)
    assert out.exit_reasons[0] == "completed"
    assert float(out.metrics["rmse"][0, 0]) < 1.0


# ----------------------------------------------------------------------------- fnhntsmc attitude EFESO
def test_fnhntsmc_runs_the_seed_gains_except_the_tuned_attitude_observer() -> None:
    # the seed gives every fnhntsmc gain except the attitude EFESO: only that record may differ
    # from the seed's defaults, and it must be the one stored by the tuning procedure
    from controller.laws.fnhntsmc import FnhntsmcGains
    from controller.registry import default_gains, gains_from_knobs, load_tuned

    knobs = load_tuned()["fnhntsmc"]
    g = default_gains("fnhntsmc")
    assert g.observer_attitude == gains_from_knobs("fnhntsmc", knobs).observer_attitude
    assert g == dataclasses.replace(FnhntsmcGains(), observer_attitude=g.observer_attitude)
    seed_obs = FnhntsmcGains().observer_position
    assert (g.observer_attitude.sigma_bar, g.observer_attitude.rho_bar, g.observer_attitude.t_u_s) == (
        seed_obs.sigma_bar,
        seed_obs.rho_bar,
        seed_obs.t_u_s,
    )


def test_fnhntsmc_holds_level_on_the_attitude_loop_without_a_limit_cycle() -> None:
    # Table 3 case 1 (attitude loop alone, 30 ms motor lag in the plant): with the attitude EFESO
    # time-scaled by 3 (d_bar = 270, sigma_3 = 0.1: nearly a sign function) roll cycled +-1-2 deg
    # around the set-point (std 1.3 deg after 2.5 s); with the tuned observer it stays level.
    out = run(load_scenario("seed_4_1_3_case1"), "fnhntsmc")
    assert out.exit_reasons[0] == "completed" and out.log is not None
    late = out.log.t_s > 2.5
    eul = np.degrees(out.log.euler_rad[late])
    assert float(eul[:, 0].std()) < 0.2, f"roll std {eul[:, 0].std():.2f} deg"
    assert float(np.abs(eul[:, 0]).max()) < 0.3
    assert float(eul[:, 1].std()) < 0.2  # pitch starts at zero: it must not be excited either


def _ramp_velocity_estimate(held_sample_injection: bool) -> np.ndarray:
    """EFESO rate estimate r2 [m/s] for a vehicle at 1 m/s along x, GPS 10 Hz sample-and-hold."""
    from controller.registry import default_gains

    g = default_gains("fnhntsmc")
    obs = dataclasses.replace(g.observer_position, held_sample_injection=held_sample_injection)
    c = make_controller(
        "fnhntsmc", NominalModel(), _torque(), gains=dataclasses.replace(g, observer_position=obs)
    )
    nan3 = np.full((1, 3), np.nan)
    z3 = np.zeros((1, 3))
    dt = 0.002
    pos = np.array([[0.0, 0.0, -2.0]])
    c.reset(0.0, Measurement(pos, nan3, z3, z3))
    v = []
    for k in range(1, 2500):
        t = k * dt
        if k % 50 == 0:
            pos = np.array([[t, 0.0, -2.0]])
        ref = Reference(np.array([[t, 0.0, -2.0]]), np.array([[1.0, 0.0, 0.0]]), z3, z3, z3, z3)
        v.append(float(c.step(t, dt, Measurement(pos, nan3, z3, z3), ref).velocity_est_ned_m_s[0, 0]))
    return np.asarray(v[1500:])  # the last 2 s


def test_sample_aware_efeso_removes_the_held_gps_velocity_lag_but_adds_ripple() -> None:
    # finding (controller/README.md): re-injecting a held GPS sample every tick drags the estimate
    # back (rate estimate 4 % low on a 1 m/s ramp); extrapolating the held sample with the observer's
    # rate removes that lag but turns each 10 Hz innovation into a rate step (10x the ripple), and
    # costs more on the tuning scenario, so it is off by default.
    plain = _ramp_velocity_estimate(False)
    aware = _ramp_velocity_estimate(True)
    assert abs(plain.mean() - 1.0) > 0.02
    assert abs(aware.mean() - 1.0) < 0.01
    assert aware.std() > 3.0 * plain.std()


# ----------------------------------------------------------------------------- seed 5.2 (Table 7)
_IDEAL_52 = [
    "sensors.noise=false",
    "disturbances.dryden.enabled=false",
    "prefilter.kind=none",
    "rates.position_xy_hz=100",
    "rates.position_z_hz=100",
]


def _rmse_xy(sc_overrides: list[str], name: str) -> tuple[str, float]:
    out = run(load_scenario("seed_5_2_outdoor", sc_overrides), name, record=False)
    m = out.metrics_for(0)
    return out.exit_reasons[0], max(float(m["x"]["rmse"] or np.inf), float(m["y"]["rmse"] or np.inf))


def test_fnhntsmc_rates_thrust_path_tracks_the_seed_trajectory_as_well_as_torque_mode() -> None:
    # Table 7 diagnosis: with ideal sensing the RATES_THRUST path (attitude -> rate outer loop,
    # thrust normalisation, emulated PX4 rate loop) is not the cause of the 20x gap: it tracks the
    # seed trajectory to a few cm, no worse than the torque path on the same scenario.
    reason_r, rates = _rmse_xy(["duration_s=20", *_IDEAL_52], "fnhntsmc")
    reason_t, torque = _rmse_xy(["duration_s=20", "target=sim", *_IDEAL_52], "fnhntsmc")
    assert reason_r == reason_t == "completed"
    assert rates < 0.1, f"rates+thrust RMSE {rates:.3f} m"
    assert rates < 2.0 * torque + 0.02, f"rates {rates:.3f} m vs torque {torque:.3f} m"


def test_finding_gps_only_kalman_prefilter_lag_makes_fnhntsmc_limit_cycle_in_torque_mode_too() -> None:
    # Table 7 root cause: the GPS-only constant-velocity Kalman pre-filter (10 Hz GPS, 20 m/s^2)
    # has a bandwidth (~0.6 Hz) at the seed-gain position loop's (poles ~1, 2.4, 3.5 rad/s), so even
    # noise-free and in TORQUE mode fnhntsmc limit-cycles (~1 m, +-45 deg tilt). Giving the same filter
    # the specific force of the last command (as EKF2 fuses the accelerometer) removes the lag.
    ovr = ["duration_s=30", "target=sim", "sensors.noise=false", "disturbances.dryden.enabled=false"]
    sc = load_scenario("seed_5_2_outdoor", ovr)
    rmse = {}
    for mode in ("plain", "aided"):
        s = load_scenario(sc.name, [*ovr, f"prefilter.accel_aided={'true' if mode == 'aided' else 'false'}"])
        plant, ctrl = build_sides(s, "fnhntsmc")
        out = fly(s, "fnhntsmc", plant, ctrl, record=False)
        assert out.exit_reasons[0] == "completed"
        rmse[mode] = float(out.metrics_for(0)["x"]["rmse"] or np.inf)
    assert rmse["plain"] > 0.4, rmse
    assert rmse["aided"] < 0.1, rmse


def test_prefilter_known_acceleration_input_is_filterpy_predict_with_b_u_and_removes_the_lag() -> None:
    from filterpy.kalman import KalmanFilter

    from controller.prefilter import PositionPrefilter, PrefilterNoise

    dt = 0.01
    noise = PrefilterNoise(meas_std_m=(0.3, 0.3, 0.03), process_std=(20.0, 20.0, 20.0))
    # equations: predict x = F x + B a, B = [dt^2/2, dt]
    pf = PositionPrefilter(dt, noise)
    pf.update(np.array([[1.0, 2.0, 3.0]]), np.ones((1, 3), dtype=bool))
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x = pf.x[0, 0].copy()
    kf.P = pf.P[0, 0].copy()
    kf.F, kf.Q, kf.R, kf.H = pf.F, pf.Q[0], np.array([[pf.R[0]]]), np.array([[1.0, 0.0]])
    kf.B = np.array([0.5 * dt * dt, dt])
    pf.update(np.array([[1.1, 2.0, 3.0]]), np.ones((1, 3), dtype=bool), np.array([[3.0, 0.0, 0.0]]))
    kf.predict(u=np.array(3.0))
    kf.update(np.array([1.1]))
    np.testing.assert_allclose(pf.x[0, 0], kf.x, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="accel"):
        pf.update(np.zeros((1, 3)), np.ones((1, 3), dtype=bool), np.zeros((2, 3)))
    # lag: 1 m, 0.45 Hz (the limit cycle's frequency) sampled at 10 Hz, noise-free
    t = np.arange(0.0, 20.0, dt)
    w = 2 * np.pi * 0.45
    x, v, a = np.sin(w * t), w * np.cos(w * t), -w * w * np.sin(w * t)
    err = {}
    for aided in (False, True):
        pf = PositionPrefilter(dt, noise)
        z = np.zeros((1, 3))
        ve = []
        for k in range(t.size):
            fresh = np.full((1, 3), k % 10 == 0)
            if fresh[0, 0]:
                z[:] = x[k]
            acc = np.full((1, 3), a[k - 1]) if (aided and k > 0) else None
            ve.append(pf.update(z, fresh, acc)[1][0, 0])
        err[aided] = float(np.sqrt(np.mean((np.asarray(ve) - v)[500:] ** 2)))
    assert err[False] > 1.0 and err[True] < 0.2, err


def test_fnhntsmc_in_rates_thrust_mode_keeps_body_rates_within_px4_limits_and_tilt_below_45_deg() -> None:
    # Table 7 / docs/flight.md: the reaching-law outer loop (68) on e_1 (small-signal gain >= 15 1/s,
    # unbounded at e_1 -> 0) plus the differentiated tilt set-point limit-cycled at PX4's rate limits
    # (noise-free: rate set-points pinned 70 % of the time, |omega| 327 deg/s, tilt 37-43 deg). The
    # default PX4 P outer loop (K_P = 6.5/6.5/2.8 1/s) settles after the t = 0 velocity step.
    sc = load_scenario("seed_5_2_outdoor", ["duration_s=10", "sensors.noise=false"])
    out = run(sc, "fnhntsmc")
    assert out.exit_reasons[0] == "completed" and out.log is not None
    log = out.log
    limits = np.asarray(CascadeLimits().max_rates_rad_s)
    assert np.all(np.abs(log.rates_sp_rad_s) <= limits + 1e-9)
    # the emulated rate loop follows the set-points: 5 % overshoot margin on the measured rates
    assert np.all(np.abs(log.body_rates_rad_s) <= 1.05 * limits)
    tilt = np.degrees(np.arccos(np.cos(log.euler_rad[:, 0]) * np.cos(log.euler_rad[:, 1])))
    assert float(tilt.max()) < 45.0
    settled = log.t_s > 2.0  # after the initial 36 deg pitch / 16 deg roll set-point of the t = 0 step
    pinned = np.abs(log.rates_sp_rad_s[settled, :2]) >= limits[:2] - 1e-6
    assert float(pinned.mean()) < 0.01, f"rate set-points at the limit {pinned.mean():.1%} of the time"
    assert float(tilt[settled].max()) < 15.0


def test_fnhntsmc_reaching_law_outer_loop_is_kept_as_an_option_and_limit_cycles() -> None:
    # the former outer-loop choice stays selectable (rate_outer_loop="reaching_law") and is pinned as the
    # finding: on the same trajectory its rate set-points sit at the PX4 limits long after the t = 0 step
    sc = load_scenario("seed_5_2_outdoor", ["duration_s=6", "sensors.noise=false"])
    plant, ctrl = build_sides(sc, "fnhntsmc")
    c = ctrl.controller
    lim = dataclasses.replace(CascadeLimits(), rate_outer_loop="reaching_law")
    ctrl.controller = type(c)(c.nominal, c.capability, c.gains, 1, limits=lim)
    out = fly(sc, "fnhntsmc", plant, ctrl)
    assert out.log is not None
    settled = out.log.t_s > 2.0
    limits = np.asarray(lim.max_rates_rad_s)
    pinned = np.abs(out.log.rates_sp_rad_s[settled, :2]) >= limits[:2] - 1e-6
    assert float(pinned.mean()) > 0.2


def test_rate_outer_loop_choice_is_validated() -> None:
    with pytest.raises(ValueError, match="rate_outer_loop"):
        CascadeLimits(rate_outer_loop="sliding")

"""Every registered law: interface, robustness to bad/huge inputs, batching; EFESO; prefilter; registry."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from controller.cascade import CascadeController
from controller.efeso import Efeso
from controller.gains import EfesoGains, HomogeneousLoopGains
from controller.interface import Capability, Measurement, NominalModel, Reference
from controller.laws.fnhntsmc import FnhntsmcGains
from controller.prefilter import PositionPrefilter, PrefilterNoise
from controller.registry import CONTROLLERS, GainsError, UnknownControllerError, make_controller
from controller.simmodel import RigidBodyModel, RigidBodyParams, fly, hover_reference

NOM = NominalModel()
CASES = [(name, cap) for name, e in CONTROLLERS.items() for cap in Capability if cap in e.cls.supports]


def _meas(n: int, pos: float = 0.0, eul: float = 0.0, rng: np.random.Generator | None = None) -> Measurement:
    m = Measurement(np.full((n, 3), pos), np.full((n, 3), np.nan), np.full((n, 3), eul), np.zeros((n, 3)))
    if rng is not None:
        m.position_ned_m = m.position_ned_m + rng.normal(0, 0.05, (n, 3))
        m.euler_rad = m.euler_rad + rng.normal(0, 0.01, (n, 3))
        m.body_rates_rad_s = rng.normal(0, 0.05, (n, 3))
    return m


def _ref(pos: float = 0.0) -> Reference:
    z = np.zeros((1, 3))
    return Reference(np.full((1, 3), pos), z, z, z, z, z)


def _assert_finite_command(c: CascadeController, cmd: object, cap: Capability) -> None:
    assert np.all(np.isfinite(cmd.thrust_n)) and np.all(cmd.thrust_n >= 0.0)  # type: ignore[attr-defined]
    if cap == Capability.RATES_THRUST:
        assert np.all(np.isfinite(cmd.rates_sp_rad_s))  # type: ignore[attr-defined]
        assert np.all((cmd.thrust_normalized >= 0) & (cmd.thrust_normalized <= 1))  # type: ignore[attr-defined]
    else:
        assert np.all(np.isfinite(cmd.torque_nm))  # type: ignore[attr-defined]


@pytest.mark.parametrize(("name", "cap"), CASES)
def test_every_law_satisfies_interface_and_survives_zero_noise_huge_errors(
    name: str, cap: Capability
) -> None:
    c = make_controller(name, NOM, cap, n=2)
    assert c.name == name and c.description and cap in c.supports
    rng = np.random.default_rng(0)
    c.reset(0.0, _meas(2))
    cmd = c.step(0.0, 0.002, _meas(2), _ref())
    assert cmd.thrust_n.shape == (2,) and cmd.torque_nm.shape == (2, 3) and cmd.euler_sp_rad.shape == (2, 3)
    _assert_finite_command(c, cmd, cap)
    if cap != Capability.ATTITUDE_ONLY:  # zero error at hover: thrust balances weight
        np.testing.assert_allclose(cmd.thrust_n, NOM.mass_kg * NOM.gravity_m_s2, rtol=1e-6)
    for k in range(200):  # noise
        _assert_finite_command(c, c.step(0.002 * k, 0.002, _meas(2, rng=rng), _ref()), cap)
    for pos, eul in ((1e3, 0.0), (-1e3, 3.0), (0.0, -3.0)):  # huge errors
        c.reset(0.0, _meas(2, pos, eul))
        for k in range(100):
            _assert_finite_command(c, c.step(0.002 * k, 0.002, _meas(2, pos, eul), _ref()), cap)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_saturated_actuators_never_produce_nan(name: str) -> None:
    weak = RigidBodyParams(max_thrust_n=10.0, max_torque_nm=(0.01, 0.01, 0.005))  # cannot even hover
    x0 = np.zeros((1, 12))
    x0[0, 0:3] = (5.0, -5.0, 2.0)
    model = RigidBodyModel(weak, x0)
    ref = hover_reference((0.0, 0.0, -1.0))
    log = fly(make_controller(name, NOM, Capability.TORQUE_THRUST), model, lambda t: ref, 2.0, 0.004)
    assert np.all(np.isfinite(log["thrust"])) and np.all(np.isfinite(log["torque"]))


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_a_batch_gives_each_vehicle_the_bits_of_its_single_run(name: str) -> None:
    # the cascade's observers and FNHNTSMC run on SIMD lanes (controller/_kernel.py: efeso_lanes,
    # fnhntsmc_lanes), the remainder of the vector width scalar: neither a vehicle's lane nor the
    # batch size may touch its bits
    n = 35
    rng = np.random.default_rng(3)
    x0 = np.zeros((n, 12))
    x0[:, 0:3] = rng.uniform(-2, 2, (n, 3))
    x0[:, 6:9] = rng.uniform(-0.3, 0.3, (n, 3))
    ref = hover_reference((0.0, 0.0, -1.0), 0.2)
    batch = fly(
        make_controller(name, NOM, Capability.TORQUE_THRUST, n=n),
        RigidBodyModel(RigidBodyParams(), x0),
        lambda t: ref,
        0.6,
        0.004,
    )
    for i in (0, 7, 8, 31, 32, n - 1):
        one = fly(
            make_controller(name, NOM, Capability.TORQUE_THRUST, n=1),
            RigidBodyModel(RigidBodyParams(), x0[i : i + 1]),
            lambda t: ref,
            0.6,
            0.004,
        )
        np.testing.assert_array_equal(batch["torque"][:, i], one["torque"][:, 0])
        np.testing.assert_array_equal(batch["thrust"][:, i], one["thrust"][:, 0])


def test_nonfinite_measurement_gets_safe_reaction_and_bad_reference_raises() -> None:
    c = make_controller("fnhntsmc", NOM, Capability.TORQUE_THRUST, n=2)
    m = _meas(2)
    c.reset(0.0, m)
    m.position_ned_m[1, 0] = np.nan
    cmd = c.step(0.0, 0.002, m, _ref())
    assert c.safe_reactions == 1
    np.testing.assert_allclose(cmd.thrust_n[1], NOM.mass_kg * NOM.gravity_m_s2)
    np.testing.assert_array_equal(cmd.torque_nm[1], 0.0)
    r = _ref()
    r.position_ned_m[0, 2] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        c.step(0.002, 0.002, _meas(2), r)
    with pytest.raises(ValueError, match="shape"):
        c.step(0.002, 0.002, _meas(3), _ref())
    with pytest.raises(ValueError, match="dt_s"):
        c.step(0.002, 0.0, _meas(2), _ref())


def test_rates_thrust_normalizes_thrust_by_hover_calibration() -> None:
    nom = NominalModel(hover_thrust_normalized=0.4)
    c = make_controller("fnhntsmc", nom, Capability.RATES_THRUST)
    c.reset(0.0, _meas(1))
    cmd = c.step(0.0, 0.002, _meas(1), _ref())
    assert cmd.thrust_normalized[0] == pytest.approx(0.4 * cmd.thrust_n[0] / (nom.mass_kg * nom.gravity_m_s2))
    assert np.all(np.isnan(cmd.torque_nm))


def test_attitude_only_holds_the_constructed_thrust_and_tracks_euler() -> None:
    c = make_controller("fnhntsmc", NOM, Capability.ATTITUDE_ONLY, held_thrust_n=12.0)
    z = np.zeros((1, 3))
    ref = Reference(z, z, z, np.array([[0.2, -0.1, 0.3]]), z, z)
    log = fly(
        c,
        RigidBodyModel(RigidBodyParams(), np.zeros((1, 12))),
        lambda t: ref,
        4.0,
        0.002,
        capability=Capability.ATTITUDE_ONLY,
    )
    np.testing.assert_allclose(log["thrust"], 12.0)
    np.testing.assert_allclose(log["x"][-1, 0, 6:9], ref.euler_rad[0], atol=5e-3)


def test_fnhntsmc_flies_the_rigid_body_to_the_set_point_without_velocity_measurement() -> None:
    x0 = np.zeros((1, 12))
    x0[0, 0:3] = (2.0, -1.0, 0.5)
    ref = hover_reference((0.0, 0.0, -1.0))
    log = fly(
        make_controller("fnhntsmc", NOM, Capability.TORQUE_THRUST),
        RigidBodyModel(RigidBodyParams(), x0),
        lambda t: ref,
        8.0,
        0.002,
    )
    np.testing.assert_allclose(log["x"][-1, 0, 0:3], (0.0, 0.0, -1.0), atol=0.02)


def _disturbed_run(name: str, gains: object = None) -> tuple[float, float]:
    """IADU of thrust [N] and max position error [m] after 2 s, under a constant + sine wind."""

    def dist(t: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([[1.0, -0.5, 0.5 * np.sin(t)]]), np.array([[1.0, 0.0, 0.0]])

    ref = hover_reference((0.0, 0.0, -1.0))
    m = RigidBodyModel(RigidBodyParams(mass_kg=2.0), np.zeros((1, 12)), dist)
    log = fly(make_controller(name, NOM, Capability.TORQUE_THRUST, gains=gains), m, lambda t: ref, 6.0, 0.002)
    iadu = float(np.abs(np.diff(log["thrust"][1000:, 0])).sum())
    return iadu, float(np.abs(log["x"][1000:, 0, 0:3] - (0.0, 0.0, -1.0)).max())


def test_continuous_law_iadu_is_a_fraction_of_sign_based_ibsmc_once_ibsmc_is_robust() -> None:
    from controller.registry import gains_from_knobs

    robust_ibsmc = gains_from_knobs("ibsmc", {"pos": 1.0, "att": 1.0, "robust": 5.0})  # K = 2.5 > |d|
    iadu_fn, err_fn = _disturbed_run("fnhntsmc")
    iadu_ib, _ = _disturbed_run("ibsmc", robust_ibsmc)
    assert iadu_fn < 0.5 * iadu_ib
    assert err_fn < 0.1


def test_finding_tuned_ibsmc_does_not_slide_so_it_does_not_chatter_but_tracks_worse() -> None:
    iadu_fn, err_fn = _disturbed_run("fnhntsmc")
    iadu_ib, err_ib = _disturbed_run("ibsmc")  # tuned: K < |d|, s never reaches 0
    assert iadu_ib < iadu_fn  # the seed's IADU ranking does not hold against the tuned IBSMC
    assert err_fn < 0.7 * err_ib  # but FNHNTSMC tracks better


# ----------------------------------------------------------------------------- EFESO
def _observe(
    g: EfesoGains, d: object, t_end: float = 6.0, dt: float = 0.002
) -> tuple[np.ndarray, np.ndarray]:
    """Double integrator y'' = u + d(t), u a known excitation; returns t, d_hat - d."""
    ob = Efeso(g)
    y, v = np.zeros((1, 3)), np.zeros((1, 3))
    ob.reset(0.0, y)
    ts, err = [], []
    for k in range(int(t_end / dt)):
        t = k * dt
        u = np.full((1, 3), np.sin(2.0 * t))
        dk = d(t)  # type: ignore[operator]
        _, _, dh = ob.step(t, dt, y, u)
        ts.append(t)
        err.append((dh - dk)[0, 0])
        a = u + dk
        y = y + dt * v + 0.5 * dt * dt * a
        v = v + dt * a
    return np.array(ts), np.array(err)


def test_observer_tracks_step_disturbance_after_fixed_time() -> None:
    t, e = _observe(EfesoGains(), lambda t: np.full((1, 3), 2.0 if t > 1.0 else 0.0))
    assert np.abs(e[t > 3.5]).max() < 0.05  # [m/s^2] within 2.5 s of the step


def test_observer_tracks_sinusoidal_disturbance_after_fixed_time() -> None:
    t, e = _observe(EfesoGains(), lambda t: np.full((1, 3), 1.5 * np.sin(1.0 * t)))
    assert np.abs(e[t > 3.0]).max() < 0.25  # [m/s^2], 17 % of the 1.5 m/s^2 amplitude


def test_finding_printed_equivalent_control_term_76_biases_the_estimate() -> None:
    step = lambda t: np.full((1, 3), 2.0 if t > 1.0 else 0.0)  # noqa: E731
    t, e_off = _observe(EfesoGains(), step)
    _, e_on = _observe(EfesoGains(equivalent_control=True), step)
    assert np.abs(e_on[t > 3.5]).max() > 3.0 * np.abs(e_off[t > 3.5]).max()


def test_seed_observer_gains_follow_from_disturbance_bound() -> None:
    g = EfesoGains()
    np.testing.assert_allclose(g.rho_gains, (4.3, 6.96, 11.0), rtol=5e-3)
    np.testing.assert_allclose(g.sigma, (0.7, 0.4, 0.1))
    np.testing.assert_allclose(g.rho_exponents, (1.2, 1.4, 1.6))
    with pytest.raises(ValueError, match="rho_bar_gains"):
        EfesoGains(rho_bar_gains=(1.0, 1.0, 12.0))


# ----------------------------------------------------------------------------- prefilter
def test_prefilter_equals_filterpy_and_updates_only_fresh_axes() -> None:
    dt = 0.01
    noise = PrefilterNoise(meas_std_m=(0.5, 0.5, 0.02), process_std=(1.0, 1.0, 1.0))
    pf = PositionPrefilter(dt, noise, n=1)
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.F = np.array([[1.0, dt], [0.0, 1.0]])
    kf.H = np.array([[1.0, 0.0]])
    kf.Q = Q_discrete_white_noise(2, dt=dt, var=1.0)
    kf.R = np.array([[0.25]])
    rng = np.random.default_rng(1)
    first = True
    for k in range(300):
        z = np.array([[0.3 * k * dt + rng.normal(0, 0.5), 0.0, -1.0]])
        fresh = np.array([[k % 20 == 0, False, True]])  # GPS x at 5 Hz, lidar z every tick
        p, v = pf.update(z, fresh)
        if fresh[0, 0]:
            if first:
                kf.x = np.array([[z[0, 0]], [0.0]])
                kf.P = np.diag([0.25, 10.0])
                first = False
                continue
            kf.predict()
            kf.update(z[0, 0])
        elif not first:
            kf.predict()
        if not first:
            assert p[0, 0] == pytest.approx(float(kf.x[0, 0]), abs=1e-9)
    assert np.isnan(p[0, 1])  # y never fresh
    assert v[0, 0] == pytest.approx(0.3, abs=0.3)


# ----------------------------------------------------------------------------- registry and gains
def test_registry_errors_are_narrow() -> None:
    with pytest.raises(KeyError, match="fnhntsmc") as ei:
        make_controller("nope", NOM, Capability.TORQUE_THRUST)
    assert isinstance(ei.value, UnknownControllerError)
    with pytest.raises(GainsError, match="bogus"):
        make_controller("fnhntsmc", NOM, Capability.TORQUE_THRUST, gains={"bogus": 1.0})
    c = make_controller("fnhntsmc", NOM, Capability.TORQUE_THRUST, gains={"alpha": 1.3})
    assert c.gains.alpha == 1.3
    assert all(e.description and e.source for e in CONTROLLERS.values())


def test_gain_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="beta"):
        FnhntsmcGains(beta=1.5)
    with pytest.raises(ValueError, match="gamma1"):
        FnhntsmcGains(gamma1=0.5)
    with pytest.raises(ValueError, match="k1_s"):
        dataclasses.replace(
            HomogeneousLoopGains((1, 1, 1), (1, 1, 1), (0, 0, 0), (0, 0, 0), (1, 1, 1), (1, 1, 1)),
            k1_s=(1.0, -1.0, 1.0),
        )


def test_fnhntsmc_tuning_knobs_touch_only_the_attitude_observer() -> None:
    from controller.gains import ATTITUDE_EFESO
    from controller.laws.fnhntsmc import FnhntsmcGains
    from controller.registry import base_knobs, gains_from_knobs, space_of

    assert set(space_of("fnhntsmc")) == {"obs_c", "obs_d"}
    assert gains_from_knobs("fnhntsmc", base_knobs("fnhntsmc")) == FnhntsmcGains()
    g = gains_from_knobs("fnhntsmc", {"obs_c": 0.5, "obs_d": 0.1})
    assert g.observer_attitude.d_bar == pytest.approx(27.0)
    assert g.observer_attitude.rho_bar_gains == pytest.approx((7.5, 22.5, 40.5))  # (1.5^i) (5, 10, 12)
    assert g.observer_attitude.sigma_bar == ATTITUDE_EFESO.sigma_bar
    assert dataclasses.replace(g, observer_attitude=ATTITUDE_EFESO) == FnhntsmcGains()
    with pytest.raises(ValueError):
        gains_from_knobs("fnhntsmc", {"obs_c": 0.0, "obs_d": 1.0})

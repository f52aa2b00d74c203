"""Lockstep runner semantics: batched = single, bad commands never reach the rotors, exits."""

from __future__ import annotations

import numpy as np

from controller.interface import Command, Measurement, Reference
from scenarios.model import load_scenario
from sides.runner import fly, run
from sides.sim import build_sides


def test_vehicle_zero_of_a_batch_equals_the_single_run() -> None:
    s = load_scenario("one_of_everything", ["duration_s=1.0"])
    single = run(s, record=False)
    batch = run(s, n=3, vary="seed", record=False)
    for key, arr in single.metrics.items():
        np.testing.assert_array_equal(batch.metrics[key][0], arr[0], err_msg=key)
    # the other vehicles saw other noise and wind
    assert not np.array_equal(batch.metrics["ise"][1], batch.metrics["ise"][0])


def test_varying_only_params_keeps_noise_identical_across_vehicles() -> None:
    s = load_scenario("hover_smoke", ["duration_s=0.5", "sensors.noise=true"])
    plant, _ = build_sides(s, "fnhntsmc", n=2, vary="params")
    m = plant.measure(0.0).measurement
    assert plant.quads[0] != plant.quads[1]
    # same sensor stream on both vehicles: identical noise on identical initial states
    np.testing.assert_array_equal(m.body_rates_rad_s[0], m.body_rates_rad_s[1])


class _NaNController:
    """A broken law: NaN torques every other tick."""

    name = "broken"

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.k = 0

    def reset(self, t_s: float, measurement: Measurement) -> None:
        self.inner.reset(t_s, measurement)  # type: ignore[attr-defined]

    def step(self, t_s: float, dt_s: float, measurement: Measurement, reference: Reference) -> Command:
        cmd: Command = self.inner.step(t_s, dt_s, measurement, reference)  # type: ignore[attr-defined]
        self.k += 1
        if self.k % 2 == 0:
            cmd.torque_nm = np.full_like(cmd.torque_nm, np.nan)
            cmd.thrust_n = np.full_like(cmd.thrust_n, -5.0)
        return cmd


def test_non_finite_commands_are_counted_and_never_reach_the_rotors() -> None:
    s = load_scenario("hover_smoke", ["duration_s=1.0"])
    plant, ctrl = build_sides(s, "fnhntsmc")
    ctrl.controller = _NaNController(ctrl.controller)  # type: ignore[assignment]
    out = fly(s, "broken", plant, ctrl, record=True)
    assert out.rejected_commands == len(out.log) // 2  # type: ignore[arg-type]
    assert out.exit_reasons == ["completed"]
    assert np.all(np.isfinite(out.log.rotor_speed_rad_s))  # type: ignore[union-attr]


def test_diverging_vehicle_ends_with_diverged_and_the_run_stops() -> None:
    s = load_scenario("hover_smoke", ["duration_s=5", "limits.max_distance_m=1.5"])
    out = run(s, "fnhntsmc", record=True)
    assert out.exit_reasons == ["diverged"]
    assert out.sim_s < 5.0
    assert out.log is not None and out.log.exit_reason == "diverged"
    assert any(e.kind == "exit" for e in out.log.events)


def test_the_log_is_stamped_on_the_control_grid_and_holds_the_reference() -> None:
    s = load_scenario("seed_4_2_trajectory", ["duration_s=1"])
    out = run(s, record=True)
    log = out.log
    assert log is not None
    np.testing.assert_allclose(np.diff(log.t_s), 1 / s.rates.controller_hz)
    # seed §4.2 reference at t = 1 s: x = 6 sin 0.2, altitude 8 + 2 sin 0.2
    np.testing.assert_allclose(
        log.ref_position_ned_m[-1], [6 * np.sin(0.2), 1.5 * np.sin(0.4), -(8 + 2 * np.sin(0.2))]
    )
    assert any(e.kind == "exit" for e in log.events)

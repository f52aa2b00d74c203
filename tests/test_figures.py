"""`bench compare`'s figures: seed-style panels that read back as images, and the disturbance figure
compares the observer with what it estimates."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.figures import lumped_position_disturbance, write_figures
from scenarios.model import load_scenario
from sides.runner import run
from sides.sim import nominal_model


def test_the_figures_are_written_one_panel_per_axis_and_read_back(tmp_path: Path) -> None:
    import matplotlib.image

    sc = load_scenario("seed_4_2_trajectory", ["duration_s=3"])
    logs = [run(sc, c, record=True).log for c in ("pid", "fnhntsmc")]
    paths = write_figures(sc, [lg for lg in logs if lg is not None], tmp_path, nominal_model(sc))
    names = {p.name for p in paths}
    assert names == {"tracking.png", "tracking_errors.png", "path_3d.png", "control_inputs.png",
                     "disturbance_estimates.png"}  # fmt: skip
    for p in paths:
        img = matplotlib.image.imread(p)
        assert img.shape[0] > 400 and img.shape[1] > 600, p.name
        assert float(img[..., :3].std()) > 0.05, f"{p.name} looks blank"
    rig = load_scenario("seed_5_1_2_rig_case1", ["duration_s=2"])
    rig_logs = [run(rig, "pid", record=True).log]
    assert {p.name for p in write_figures(rig, rig_logs, tmp_path / "rig", nominal_model(rig))} == {  # type: ignore[arg-type]
        "tracking.png",
        "tracking_errors.png",
        "control_inputs.png",
        "disturbance_estimates.png",
    }


def test_the_z_disturbance_estimate_is_the_lumped_disturbance_not_a_bias() -> None:
    """With +20 % mass the nominal model over-predicts u_z / m: the observer rightly estimates that
    mismatch (about 2 m/s^2 in z) on top of the injected disturbance (#18: 'bias or sign slip')."""
    sc = load_scenario("seed_4_2_trajectory", ["duration_s=20"])
    log = run(sc, "fnhntsmc", record=True).log
    assert log is not None
    lumped = lumped_position_disturbance(log, nominal_model(sc))
    after = log.t_s > 5.0
    d_hat_z = float(np.mean(log.disturbance_est_position[after, 2]))
    assert abs(d_hat_z - float(np.mean(lumped[after, 2]))) < 0.2
    assert abs(d_hat_z - float(np.mean(log.disturbance_true_position[after, 2]))) > 1.5

"""`bench compare`'s PNG figures, in the seed's style: one panel per axis, reference against every
controller's response over time, units on every axis, legends outside the data.

- ``tracking.png``: x, y, altitude against the reference and phi, theta, psi (seed Figs. 12-13,
  31-32); attitude-only scenarios: phi, theta, psi against the reference;
- ``tracking_errors.png``: the same as errors (seed Fig. 17 / 33);
- ``path_3d.png``: the path in space (seed Fig. 14; position scenarios);
- ``control_inputs.png``: u_z and the torques (or the body-rate set-points in rates + thrust mode);
- ``disturbance_estimates.png``: the EFESO estimates of the laws that have one, against the
  *lumped* disturbance they estimate (:func:`lumped_position_disturbance`: the true acceleration
  minus what the nominal model predicts from the command, i.e. the injected disturbance plus the
  model mismatch), and the injected part alone.

Angles are in radians, as in the tables. Every line is drawn thin, with its own colour and dash,
the law with the widest swing first so the calmer ones stay visible on top.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controller.interface import NominalModel
from metrics.runlog import RunLog
from scenarios.model import Scenario

_DASHES = ("-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1)), (0, (1, 2)))


def lumped_position_disturbance(log: RunLog, nominal: NominalModel) -> np.ndarray:
    """(K, 3) [m/s^2] what a position observer of the nominal model should estimate: the true
    acceleration (differentiated true velocity) minus g e3 - (u_z / m_nominal) R e3."""
    t = log.t_s
    a_true = np.gradient(log.velocity_ned_m_s, t, axis=0)
    phi, theta, psi = log.euler_rad[:, 0], log.euler_rad[:, 1], log.euler_rad[:, 2]
    re3 = np.stack(
        [
            np.cos(phi) * np.sin(theta) * np.cos(psi) + np.sin(phi) * np.sin(psi),
            np.cos(phi) * np.sin(theta) * np.sin(psi) - np.sin(phi) * np.cos(psi),
            np.cos(phi) * np.cos(theta),
        ],
        axis=1,
    )
    a_nominal = np.array([0.0, 0.0, nominal.gravity_m_s2]) - (log.thrust_n / nominal.mass_kg)[:, None] * re3
    out: np.ndarray = a_true - a_nominal
    return out


def write_figures(scenario: Scenario, logs: list[RunLog], out: Path, nominal: NominalModel) -> list[Path]:
    """Write the figures of the module docstring for ``logs`` (one per controller) into ``out``."""
    # lazy: matplotlib (~0.4 s) only when figures are written; Agg is chosen before pyplot
    import matplotlib

    matplotlib.use("Agg")
    out.mkdir(parents=True, exist_ok=True)
    att = scenario.attitude_only
    rates = scenario.capability == "rates_thrust"
    paths = [_tracking(scenario, logs, out, att), _errors(scenario, logs, out, att)]
    if not att:
        paths.append(_path_3d(scenario, logs, out))
    paths.append(_inputs(scenario, logs, out, rates))
    paths.append(_disturbances(scenario, logs, out, nominal))
    return paths


def _style(logs: Sequence[RunLog], swing: np.ndarray) -> list[tuple[RunLog, dict[str, Any]]]:
    """Each log with its line style, the widest swing first (drawn underneath)."""
    import matplotlib.pyplot as plt  # lazy: pyplot after the backend is chosen

    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    styled = [
        (
            log,
            {
                "color": colours[i % len(colours)],
                "ls": _DASHES[i % len(_DASHES)],
                "lw": 0.9,
                "label": log.controller,
            },
        )
        for i, log in enumerate(logs)
    ]
    order = np.argsort(-swing, kind="stable")
    return [styled[i] for i in order]


def _swing(arrays: Sequence[np.ndarray]) -> np.ndarray:
    return np.array([float(np.nanstd(a)) if np.isfinite(a).any() else 0.0 for a in arrays])


def _axes(rows: int, cols: int, figsize: tuple[float, float]) -> tuple[Any, Any]:
    import matplotlib.pyplot as plt  # lazy: pyplot after the backend is chosen

    fig, axs = plt.subplots(rows, cols, figsize=figsize, sharex=True, squeeze=False)
    return fig, axs


def _tracking(scenario: Scenario, logs: list[RunLog], out: Path, att: bool) -> Path:
    if att:
        fig, axs = _axes(3, 1, (9, 7))
        panels = [(axs[i, 0], i, f"{n} [rad]", "euler") for i, n in enumerate(("phi", "theta", "psi"))]
    else:
        fig, axs = _axes(3, 2, (12, 7))
        panels = [(axs[i, 0], i, lab, "position") for i, lab in enumerate(("x [m]", "y [m]", "altitude [m]"))]
        panels += [(axs[i, 1], i, f"{n} [rad]", "euler") for i, n in enumerate(("phi", "theta", "psi"))]
    ref0 = logs[0]
    for ax, i, label, kind in panels:
        sign = -1.0 if (kind == "position" and i == 2) else 1.0  # altitude = -z
        actual = [sign * (log.position_ned_m if kind == "position" else log.euler_rad)[:, i] for log in logs]
        for log, st in _style(logs, _swing(actual)):
            y = sign * (log.position_ned_m if kind == "position" else log.euler_rad)[:, i]
            ax.plot(log.t_s, y, **st)
        if kind == "position":
            ax.plot(ref0.t_s, sign * ref0.ref_position_ned_m[:, i], "k--", lw=1.2, label="reference")
        elif att or i == 2:  # the attitude reference (position mode: only yaw is one)
            ax.plot(ref0.t_s, ref0.ref_euler_rad[:, i], "k--", lw=1.2, label="reference")
        ax.set_ylabel(label)
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{scenario.name}: reference and response")
    return _save(fig, axs, out / "tracking.png")


def _errors(scenario: Scenario, logs: list[RunLog], out: Path, att: bool) -> Path:
    fig, axs = _axes(3, 1, (9, 7))
    if att:
        errs = [_wrap(log.euler_rad - log.euler_sp_rad) for log in logs]
        labels = ("e_phi [rad]", "e_theta [rad]", "e_psi [rad]")
    else:
        errs = [(log.position_ned_m - log.ref_position_ned_m) * np.array([1.0, 1.0, -1.0]) for log in logs]
        labels = ("e_x [m]", "e_y [m]", "e_altitude [m]")
    for i in range(3):
        for (log, st), e in zip(_style(logs, _swing([e[:, i] for e in errs])), _order(errs, i), strict=True):
            axs[i, 0].plot(log.t_s, e[:, i], **st)
        axs[i, 0].axhline(0.0, color="k", lw=0.6)
        axs[i, 0].set_ylabel(labels[i])
    axs[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{scenario.name}: tracking errors")
    return _save(fig, axs, out / "tracking_errors.png")


def _order(arrays: list[np.ndarray], i: int) -> list[np.ndarray]:
    """``arrays`` in the order :func:`_style` draws them (widest swing of column ``i`` first)."""
    order = np.argsort(-_swing([a[:, i] for a in arrays]), kind="stable")
    return [arrays[j] for j in order]


def _path_3d(scenario: Scenario, logs: list[RunLog], out: Path) -> Path:
    import matplotlib.pyplot as plt  # lazy: pyplot after the backend is chosen

    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    ref = logs[0].ref_position_ned_m
    ax.plot(ref[:, 0], ref[:, 1], -ref[:, 2], "k--", lw=1.2, label="reference")
    for log, st in _style(logs, np.zeros(len(logs))):
        p = log.position_ned_m
        ax.plot(p[:, 0], p[:, 1], -p[:, 2], **st)
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y east [m]")
    ax.set_zlabel("altitude [m]")
    fig.suptitle(f"{scenario.name}: path")
    fig.legend(*ax.get_legend_handles_labels(), loc="center right", fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 0.82, 1))
    return _write(fig, out / "path_3d.png")


def _inputs(scenario: Scenario, logs: list[RunLog], out: Path, rates: bool) -> Path:
    fig, axs = _axes(4, 1, (9, 8))
    series = [np.column_stack([log.thrust_n, log.rates_sp_rad_s if rates else log.torque_nm]) for log in logs]
    names = (
        ("p_sp [rad/s]", "q_sp [rad/s]", "r_sp [rad/s]")
        if rates
        else ("u_phi [N m]", "u_theta [N m]", "u_psi [N m]")
    )
    for j, label in enumerate(("u_z [N]", *names)):
        for (log, st), u in zip(
            _style(logs, _swing([s[:, j] for s in series])), _order(series, j), strict=True
        ):
            axs[j, 0].plot(log.t_s, u[:, j], **st)
        axs[j, 0].set_ylabel(label)
    axs[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{scenario.name}: control inputs")
    return _save(fig, axs, out / "control_inputs.png")


def _disturbances(scenario: Scenario, logs: list[RunLog], out: Path, nominal: NominalModel) -> Path:
    fig, axs = _axes(2, 3, (13, 6))
    with_est = [log for log in logs if np.isfinite(log.disturbance_est_position).any()]
    truth = logs[0]
    lumped = lumped_position_disturbance(truth, nominal)
    dt = max(float(np.median(np.diff(truth.t_s))), 1e-6) if truth.t_s.size > 1 else 1.0
    smooth = _moving_mean(lumped, max(1, int(round(_MEAN_S / dt))))
    for i in range(3):
        for log, st in _style(with_est, np.zeros(len(with_est))):
            axs[0, i].plot(log.t_s, log.disturbance_est_position[:, i], **st)
            axs[1, i].plot(log.t_s, log.disturbance_est_attitude[:, i], **{**st, "label": None})
        axs[0, i].plot(
            truth.t_s,
            smooth[:, i],
            "k-",
            lw=1.3,
            zorder=5,
            label=f"lumped truth (injected + model mismatch), {_MEAN_S:g} s mean",
        )
        axs[0, i].plot(truth.t_s, truth.disturbance_true_position[:, i], "k:", lw=1.0, label="injected only")
        axs[1, i].plot(truth.t_s, truth.disturbance_true_attitude[:, i], "k:", lw=1.0)
        axs[0, i].set_ylabel(f"d_{'xyz'[i]} [m/s^2]")
        axs[1, i].set_ylabel(f"d_{('phi', 'theta', 'psi')[i]} [rad/s^2]")
        axs[1, i].set_xlabel("t [s]")
    title = f"{scenario.name}: disturbance estimates"
    if not with_est:
        title += " (no law compared here has an observer)"
    fig.suptitle(title)
    return _save(fig, axs, out / "disturbance_estimates.png", legend="bottom")


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _save(fig: Any, axs: Any, path: Path, legend: str = "right") -> Path:
    """One legend for the figure, outside the data (right, or below), from every labelled line."""
    seen: dict[str, Any] = {}
    for ax in np.ravel(axs):
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    if legend == "bottom":
        fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=4, fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0.07, 1, 0.97))
    else:
        fig.legend(list(seen.values()), list(seen), loc="center right", fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0, 0.84, 0.97))
    return _write(fig, path)


#: [s] Window of the mean drawn for the lumped truth (a differentiated velocity: as noisy as the
#: commands that make it).
_MEAN_S = 0.5


def _moving_mean(a: np.ndarray, n: int) -> np.ndarray:
    kernel = np.ones(n) / n
    return np.column_stack([np.convolve(a[:, j], kernel, mode="same") for j in range(a.shape[1])])


def _write(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt  # lazy: pyplot after the backend is chosen

    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path

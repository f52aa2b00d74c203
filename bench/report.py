"""`bench compare` reports: tables laid out like the seed's, our numbers beside the seed's,
and PNG figures like its Figs. 14-25 (tracking errors, 3-D path, inputs, disturbance estimates).

The seed's numbers are printed next to ours, never used to tune anything; where they disagree
the table says so (the ``agrees`` column compares orderings, not values).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bench import seed_tables
from metrics.accumulate import tracked_axes
from scenarios.model import Scenario, true_params
from sides.runner import RunOutcome


def _g(v: float | None) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.4g}"


def _seed_cols(table: str, scenario: Scenario, controller: str) -> dict[str, Any]:
    if table in ("table2", "table3"):
        src = seed_tables.TABLE2 if table == "table2" else seed_tables.TABLE3
        return {"seed_settling_s": src.get(controller, {}).get(scenario.seed_case or scenario.name)}
    if table == "table5":
        row = seed_tables.TABLE5.get(controller)
        if not row:
            return {}
        out: dict[str, float | None] = {f"seed_rmse_{a}": v for a, v in zip("xyz", row["rmse"], strict=True)}
        out |= {f"seed_ise_{a}": v for a, v in zip("xyz", row["ise"], strict=True)}
        out["seed_iadu_z"] = row.get("iadu_uz")
        return out
    if table == "table6":
        row6 = seed_tables.TABLE6.get(controller)
        if not row6:
            return {}
        return {f"seed_ise_{a}": v for a, v in zip(("phi", "theta", "psi"), row6["ise"], strict=True)} | {
            f"seed_iadu_{a}": v for a, v in zip(("phi", "theta", "psi"), row6["iadu"], strict=True)
        }
    if table == "table7":
        row7 = seed_tables.TABLE7.get(controller)
        return {f"seed_ise_{a}": v for a, v in zip("xyz", row7["ise"], strict=True)} if row7 else {}
    return {}


def conditions(s: Scenario) -> list[tuple[str, str, str]]:
    """What the controller flew under, each as (what, value, where it comes from): the seed's
    §4 conditions, or "bench choice" where the seed is silent or the scenario departs from it."""
    r, sen, lim = s.rates, s.sensors, s.control_limits
    lag = true_params(s).motor_time_constant_s
    rows = [("control rate", f"{r.controller_hz:g} Hz", "bench choice (the seed gives none for §4)")]
    if not s.attitude_only:
        if r.position_held:
            pre = {"kalman": "EKF2-like pre-filter", "hold": "raw held samples"}[s.prefilter.kind]
            rows.append(
                (
                    "position sensing",
                    f"GPS {r.sampled_xy_hz:g} Hz, z {r.sampled_z_hz:g} Hz, {pre}",
                    "bench choice (the seed's PIL sees the model's states every period)",
                )
            )
        else:
            rows.append(
                ("position sensing", "every control tick", "seed §4 (PIL against the Simulink model)")
            )
    if not sen.noise:
        rows.append(("sensor noise", "none", "seed §4.1.1 / §4.1.3 (nominal)"))
    elif sen.distribution == "seed_uniform" and sen.attitude_noise_rad == 0.0:
        rows.append(
            (
                "sensor noise",
                f"seed b.1-b.2 models (GPS xi_e {sen.position_noise_xy_m:g} m)",
                "seed §4.1.2(b); values bench choice (the text gives none)",
            )
        )
    else:
        rows.append(
            (
                "sensor noise",
                f"{sen.distribution}, GPS {sen.position_noise_xy_m:g} m, "
                f"attitude {sen.attitude_noise_rad:g} rad",
                "bench choice",
            )
        )
    rows.append(
        (
            "motors",
            "ideal (speed = command)" if lag == 0.0 else f"{lag * 1e3:g} ms first-order lag",
            "seed model (7)-(9)" if lag == 0.0 else "bench choice (the seed's model has none)",
        )
    )
    rows.append(
        (
            "controller tilt limit",
            f"{lim.max_tilt_deg:g} deg",
            "bench choice: a safety bound (the seed states none)"
            if lim.max_tilt_deg >= 80.0
            else "bench choice (PX4 MPC_TILTMAX_AIR = 45 deg; the seed states none)",
        )
    )
    rows.append(
        ("thrust / weight", f"{lim.thrust_to_weight:g}", "bench choice (the seed gives no motor limits)")
    )
    return rows  # fmt: skip


def conditions_markdown(s: Scenario) -> list[str]:
    """The conditions as a Markdown list, for the header of a report."""
    return ["Conditions:"] + [f"- {what}: {value} — {src}" for what, value, src in conditions(s)]


def comparison_table(scenario: Scenario, outcomes: list[RunOutcome]) -> dict[str, Any]:
    """Rows (one per controller) and a Markdown rendering in the seed's table layout."""
    axes = list(tracked_axes(scenario.attitude_only))
    table = scenario.seed_table
    rows: list[dict[str, Any]] = []
    for o in outcomes:
        m = o.metrics_for(0)
        row: dict[str, Any] = {"controller": o.controller, "exit": o.exit_reasons[0]}
        row["exit_t_s"] = float(o.exit_times_s[0])
        row["tilt_limited_s"] = None if o.tilt_limited_s is None else float(o.tilt_limited_s[0])
        for a in axes:
            row[f"rmse_{a}"] = m[a]["rmse"]
            row[f"ise_{a}"] = m[a]["ise"]
            row[f"iadu_{a}"] = m[a]["iadu"]
            row[f"settling_{a}"] = m[a]["settling_time"]
        st = [m[a]["settling_time"] for a in axes]
        row["settling_s"] = None if any(v is None for v in st) else max(st)  # type: ignore[type-var]
        row |= _seed_cols(table, scenario, o.controller)
        rows.append(row)
    if table == "table5":
        ref = next((r for r in rows if r["controller"] == "ibsmc"), None)
        for r in rows:
            r["rpd_iadu_z_vs_ibsmc"] = (
                abs(ref["iadu_z"] - r["iadu_z"]) / ref["iadu_z"] * 100 if ref and ref["iadu_z"] else None
            )
    if table == "table7":
        ref = next((r for r in rows if r["controller"] == "pid"), None)
        for r in rows:
            for a in axes:
                base = ref[f"ise_{a}"] if ref else None
                r[f"rpd_ise_{a}_vs_pid"] = (base - r[f"ise_{a}"]) / base * 100 if base else None
    lines = [f"## {scenario.name}: {scenario.description}", "", *conditions_markdown(scenario), ""]
    if table in ("table2", "table3"):
        head = ["controller", "exit", "settling [s] (ours)", "seed"] + [f"settle {a}" for a in axes]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in rows:
            done = r["exit"] == "completed"
            cells = [r["controller"], _exit_cell(r), _g(r["settling_s"]) if done else NOT_COMPARABLE]
            cells += [_g(r.get("seed_settling_s"))]
            cells += [_g(r[f"settling_{a}"]) if done else NOT_COMPARABLE for a in axes]
            lines.append("| " + " | ".join(cells) + " |")
    else:
        metrics = ("rmse", "ise", "iadu")
        head = ["controller", "exit"] + [f"{k} {a}" for k in metrics for a in axes]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in rows:
            cells = [r["controller"], _exit_cell(r)]
            for k in metrics:
                for a in axes:
                    ours = _g(r[f"{k}_{a}"]) if r["exit"] == "completed" else NOT_COMPARABLE
                    seed = r.get(f"seed_{k}_{a}")
                    cells.append(ours if seed is None else f"{ours} (seed {_g(seed)})")
            lines.append("| " + " | ".join(cells) + " |")
    bound = [f"{r['controller']} {r['tilt_limited_s']:.2f} s" for r in rows if r["tilt_limited_s"]]
    if bound:
        lines += ["", f"The controller tilt limit bound ({scenario.control_limits.max_tilt_deg:g} deg): "
                  + ", ".join(bound) + "."]  # fmt: skip
    if any(r["exit"] != "completed" for r in rows):
        why = f"the run ended before the scenario's {scenario.duration_s:g} s, so its metrics cover"
        lines += [
            "",
            f"{NOT_COMPARABLE}: {why} another window and are not comparable (the JSON rows keep them).",
        ]
    lines += ["", _ordering_note(headline(scenario)[0], rows)]
    return {"rows": rows, "markdown": "\n".join(lines)}


#: What a metric cell of a run that ended early shows.
NOT_COMPARABLE = "—"


def _exit_cell(row: dict[str, Any]) -> str:
    """ "completed", or the exit reason and when it came ("joint_limit at 0.10 s")."""
    return "completed" if row["exit"] == "completed" else f"**{row['exit']}** at {row['exit_t_s']:.2f} s"


def headline(sc: Scenario) -> tuple[str, str]:
    """The row key of a scenario's headline metric and its label, by which laws are ordered: the
    convergence time for Tables 2-3, else the ISE of the first tracked axis."""
    if sc.seed_table in ("table2", "table3"):
        return "settling_s", "convergence time [s]"
    axis = tracked_axes(sc.attitude_only)[0]
    return f"ise_{axis}", f"ISE {axis}"


def _ordering_note(key: str, rows: list[dict[str, Any]]) -> str:
    """The ordering of the laws by ``key`` against the seed's. Only runs that completed the scenario are
    ranked (a run that ended early has no comparable metric); the others are named with their exit."""
    seed_key = f"seed_{key}"
    ended = [f"{r['controller']} ({r['exit']})" for r in rows if r["exit"] != "completed"]
    unranked = f" Not ranked, the run ended early: {', '.join(ended)}." if ended else ""
    done = [r for r in rows if r["exit"] == "completed" and r.get(key) is not None]
    both = [r for r in done if r.get(seed_key) is not None]
    seedless = not any(r.get(seed_key) is not None for r in rows)  # an experiment without a seed table
    if seedless and done:
        ours = [r["controller"] for r in sorted(done, key=lambda r: r[key])]
        return (
            f"Ordering by {key} (best first, completed runs; the seed gives no numbers): {ours}." + unranked
        )
    if len(both) < 2:
        return (
            "Seed comparison: fewer than two completed controllers with both our and the seed's number."
            + unranked
        )
    ours = [r["controller"] for r in sorted(both, key=lambda r: r[key])]
    seed = [r["controller"] for r in sorted(both, key=lambda r: r[seed_key])]
    verdict = "agrees with" if ours == seed else "DISAGREES with"
    return f"Ordering by {key} (best first): ours {ours} {verdict} the seed's {seed}." + unranked

"""Regenerate the seed-table section of docs/results.md: Tables 2, 3, 5, 6 and 7 and the rig runs.

    .venv/bin/python tools/results_tables.py            # all of them (about 3 minutes on 2 cores)
    .venv/bin/python tools/results_tables.py --check    # exit 1 if docs/results.md is not current

Every number is a `bench run` of a shipped scenario with the gains the bench ships (seed §4 for
fnhntsmc / finite_time, PX4 defaults for pid, the one tuning procedure per target for the rest:
controller/README.md "Tuning"). The rules of bench/report.py apply: only runs that completed the
scenario are ranked or compared with the seed, a run that ended early shows its exit and when, and
no metric. The section replaces what stands between ``<!-- seed-tables:begin -->`` and
``<!-- seed-tables:end -->``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from doc_section import section_main  # noqa: E402

from bench.report import NOT_COMPARABLE, comparison_table, conditions_markdown  # noqa: E402
from scenarios.model import Scenario, load_scenario  # noqa: E402
from sides.runner import run  # noqa: E402

RESULTS = ROOT / "docs" / "results.md"
BEGIN, END = "<!-- seed-tables:begin -->", "<!-- seed-tables:end -->"

#: (title, header note, scenarios, controllers): the seed's tables in its order.
CONVERGENCE: tuple[tuple[str, str, tuple[str, ...], tuple[str, ...]], ...] = (
    (
        "Table 2: position convergence time [s]",
        "Convergence = the slowest of x, y, z stays within 2 % of its initial error (floor 0.05 m in 4.1.1, "
        "0.1 m in 4.1.2 with noise), "
        "measured from t = 0 at the 500 Hz control rate. Seed-condition scenarios (`overlays = "
        '["seed_conditions"]`). The seed gives finite_time only for 4.1.1.',
        ("seed_4_1_1_case1", "seed_4_1_1_case2", "seed_4_1_2_case1", "seed_4_1_2_case2"),
        ("finite_time", "fnhntsmc", "pid"),
    ),
    (
        "Table 3: roll convergence time [s] (attitude loop alone, thrust held)",
        "Convergence = roll stays within 2 % of its initial error (floor 0.005 rad), from t = 0 at "
        "500 Hz. Seed-condition scenarios.",
        ("seed_4_1_3_case1", "seed_4_1_3_case2", "seed_4_1_3_case3"),
        ("finite_time", "fnhntsmc", "pid"),
    ),
)
#: (title, header note, scenario): the tables of ISE / RMSE / IADU, one scenario each.
TRACKING: tuple[tuple[str, str, str], ...] = (
    (
        "Table 5: trajectory tracking, 80 s (Dryden from 32 s, uncertainty, noise)",
        "RMSE [m] and ISE [m² s] = ∫ e² dt over the whole 80 s (the seed's own ISE/RMSE² is 80-81 s "
        'in 10 of its 12 cells: docs/results.md "Metric definitions"); IADU x, y = Σ|Δ| of the pitch / '
        "roll set-points [rad], IADU z = Σ|Δu_z| [N], each at the 500 Hz control rate (the seed states "
        "neither unit nor rate for IADU). Seed-condition scenario.",
        "seed_4_2_trajectory",
    ),
    (
        "Table 6: rig, 140 g load on the front-left arm from 2 s, 20 s",
        "RMSE [rad], ISE [rad² s] over the whole 20 s, IADU φ, θ, ψ = Σ|Δτ| [N m] at 500 Hz (the seed "
        'states no unit, window or rate; its "CTC" is our cntsmc_ctc flying its attitude loop). Rig '
        "conditions: 30 ms motor lag, sensor noise (the seed flew real hardware).",
        "seed_5_1_3_1_rig_load",
    ),
    (
        "Table 7: outdoor rates + thrust (emulated PX4 rate loop, 100 Hz offboard), 60 s",
        "RMSE [m], ISE [m² s] over the whole 60 s; IADU x, y = Σ|Δ| of the pitch / roll set-points "
        "[rad], z = Σ|Δu_z| [N], φ, θ, ψ = Σ|Δ| of the body-rate set-points [rad/s], at 100 Hz. GPS "
        "10 Hz / 0.3 m, lidar 50 Hz, GPS-only Kalman pre-filter (the seed's EKF2 is not modelled).",
        "seed_5_2_outdoor",
    ),
    (
        "§5.1.2 case 1: rig stabilisation from (15°, −15°), 6 s (no seed table, Figs. 29-30)",
        "RMSE [rad], ISE [rad² s] over the 6 s, IADU [N m] at 500 Hz.",
        "seed_5_1_2_rig_case1",
    ),
    (
        "§5.1.2 case 2: rig stabilisation from (8°, −8°), 6 s (no seed table)",
        "As case 1.",
        "seed_5_1_2_rig_case2",
    ),
    (
        "§5.1.3.2: rig tracking attitude sinusoids in a fan's wind, 30 s (no seed table)",
        "RMSE [rad], ISE [rad² s] over the 30 s, IADU [N m] at 500 Hz.",
        "seed_5_1_3_2_rig_fan",
    ),
)


def _fly(sc: Scenario, controllers: tuple[str, ...] | list[str]) -> dict[str, Any]:
    return comparison_table(sc, [run(sc, c, record=False) for c in controllers])


def _convergence(title: str, note: str, scenarios: tuple[str, ...], controllers: tuple[str, ...]) -> str:
    """One compact table: a row per scenario, a cell per law (ours, then the seed's in brackets)."""
    head = ["scenario", *controllers]
    lines = [f"### {title}", "", note, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    notes = []
    for name in scenarios:
        sc = load_scenario(name)
        table = _fly(sc, controllers)
        cells = [name]
        for r in table["rows"]:
            if r["exit"] != "completed":
                ours = f"{NOT_COMPARABLE} (**{r['exit']}** at {r['exit_t_s']:.2f} s)"
            elif r["settling_s"] is None:
                ours = "not settled"
            else:
                ours = f"{r['settling_s']:.2f}"
            seed = r.get("seed_settling_s")
            cells.append(ours if seed is None else f"{ours} ({seed:g})")
        lines.append("| " + " | ".join(cells) + " |")
        notes.append(f"- {name}: {table['markdown'].splitlines()[-1]}")
    return "\n".join([*lines, "", "(seed) in brackets. Ranking of completed runs:", *notes])


def _tracking(title: str, note: str, scenario: str) -> str:
    sc = load_scenario(scenario)
    md = _fly(sc, sc.controllers)["markdown"].splitlines()
    body = md[md.index("") + 1 :]  # drop the comparison's own title line
    skip = len(conditions_markdown(sc)) + 1  # and its conditions list, said in the note instead
    return "\n".join([f"### {title}", "", note, "", *body[skip:]])


def tables() -> str:
    parts = [
        "Generated by `.venv/bin/python tools/results_tables.py` (each table is `bench compare "
        "SCENARIO` of the shipped scenario and gains; bench/report.py's ranking rules)."
    ]
    parts += [_convergence(*c) for c in CONVERGENCE]
    parts += [_tracking(*t) for t in TRACKING]
    return "\n\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    return section_main(argv, "tools/results_tables.py", __doc__ or "", RESULTS, (BEGIN, END), tables)


if __name__ == "__main__":
    raise SystemExit(main())

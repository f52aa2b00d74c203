"""`bench compare --isolate`: which bench choice moves which of the seed's claims (issue #15).

The scenario is flown under its own conditions (for a ``seed_4_*`` scenario: the seed's), then with
the realism overlays of ``scenarios/overlays/`` added one at a time, cumulatively: + sensing rates
(GPS 10 Hz, lidar 50 Hz, EKF2-like pre-filter) -> + noise -> + PX4's tilt limit -> + motor lag, which
is the ``*_realistic`` sibling. Every step flies every controller; the table gives each one's
headline number (the seed table's: convergence time for Tables 2-3, ISE of the first tracked axis
otherwise), the ordering of the laws at that step (only runs that completed it are ranked), and whether it is
the seed's ordering of those laws.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from bench.report import comparison_table, conditions, headline
from scenarios.model import load_scenario
from sides.runner import RunOutcome, run

#: The realism steps, in order: (label, overlay). The last row is the ``*_realistic`` sibling.
STEPS: tuple[tuple[str, str | None], ...] = (
    ("scenario's own conditions", None),
    ("+ sensing rates (GPS 10 Hz, z 50 Hz, pre-filter)", "sensing"),
    ("+ noise (0.3 m GPS, Gaussian)", "noise"),
    ("+ tilt limit (45 deg)", "tilt_limit"),
    ("+ motor lag (30 ms) = realistic", "motor_lag"),
)


def isolation(args: argparse.Namespace, controllers: list[str]) -> dict[str, Any]:
    """Fly the steps of :data:`STEPS` for ``controllers``; rows and a Markdown rendering."""
    overlays = list(getattr(args, "overlays", []))
    overrides = list(args.overrides) + ([f"seed={args.seed}"] if args.seed is not None else [])
    rows: list[dict[str, Any]] = []
    seed_order: list[str] | None = None
    for label, overlay in STEPS:
        if overlay is not None:
            overlays.append(overlay)
        sc = load_scenario(args.scenario, overrides, getattr(args, "gains", None), overlays)
        outcomes: list[RunOutcome] = []
        for name in controllers:
            outcomes.append(run(sc, name, record=False))
            print(f"  {label[:40]:40s} {name:12s} exit {outcomes[-1].exit_reasons[0]}", file=sys.stderr)
        table = comparison_table(sc, outcomes)
        key, unit = headline(sc)
        cells = {r["controller"]: r for r in table["rows"]}
        ranked = [r for r in table["rows"] if r["exit"] == "completed" and r.get(key) is not None]
        order = [r["controller"] for r in sorted(ranked, key=lambda r: r[key])]
        with_seed = [r for r in table["rows"] if r.get(f"seed_{key}") is not None]
        if seed_order is None and len(with_seed) >= 2:
            seed_order = [r["controller"] for r in sorted(with_seed, key=lambda r: r[f"seed_{key}"])]
        # the seed's ordering of the laws ranked at this step (a run that ended early is never ranked)
        seed_here = [c for c in seed_order or [] if c in order]
        rows.append(
            {
                "step": label,
                "overlays": list(overlays),
                "metric": unit,
                "values": {c: cells[c].get(key) for c in controllers},
                "exits": {c: cells[c]["exit"] for c in controllers},
                "tilt_limited_s": {c: cells[c]["tilt_limited_s"] for c in controllers},
                "ordering": order,
                "seed_ordering": seed_here if len(seed_here) >= 2 else None,
                "conditions": [list(c) for c in conditions(sc)],
            }
        )
    return {
        "scenario": args.scenario,
        "controllers": controllers,
        "seed_ordering": seed_order,
        "steps": rows,
        "markdown": _markdown(args.scenario, controllers, rows, seed_order),
    }


def _cell(value: float | None, exit_reason: str, tilt_s: float | None) -> str:
    text = "-" if value is None or not np.isfinite(value) else f"{value:.4g}"
    if exit_reason != "completed":
        text += f" ({exit_reason})"
    if tilt_s:
        text += f" [tilt {tilt_s:.1f} s]"
    return text


def _markdown(
    scenario: str, controllers: list[str], rows: list[dict[str, Any]], seed_order: list[str] | None
) -> str:
    metric = rows[0]["metric"]
    head = ["step", *controllers, "ordering (best first)"] + (["seed's ordering?"] if seed_order else [])
    lines = [
        f"### Isolation: {scenario} ({metric}; [tilt s] = time the controller's tilt limit bound)",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:
        cells = [r["step"]]
        cells += [_cell(r["values"][c], r["exits"][c], r["tilt_limited_s"][c]) for c in controllers]
        cells.append(" < ".join(r["ordering"]) or "-")
        if seed_order:
            mine = [c for c in r["ordering"] if c in seed_order]
            here = r["seed_ordering"]
            cells.append("-" if here is None else ("yes" if mine == here else "**no**"))
        lines.append("| " + " | ".join(cells) + " |")
    if seed_order:
        lines += [
            "",
            f"The seed's ordering: {' < '.join(seed_order)}; each step compares the laws that completed it "
            "(a run that ended early is never ranked; '-': fewer than two of the seed's laws completed).",
        ]
    return "\n".join(lines)

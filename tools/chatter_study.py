"""The attitude chatter of a law at hover: amplitude and frequency against control rate, sensing and lag.

    .venv/bin/python tools/chatter_study.py                       # fnhntsmc as printed (~3 min)
    .venv/bin/python tools/chatter_study.py --controllers fnhntsmc,fnhntsmc_lc,pid

Flies ``hover_smoke`` under the seed's conditions (``--overlay seed_conditions``: states every tick,
ideal motors, no noise) for 20 s, and measures the roll limit cycle after 10 s
(``metrics.chatter``): half peak-to-peak [mrad], RMS [mrad] and the strongest spectral line [Hz].
Rows: control rate 100-2000 Hz with ideal motors and with a 30 ms motor lag; then, at 500 Hz, the
position sensed every tick, at 50 Hz and at 10 Hz (both through the EKF2-like pre-filter). Prints a
Markdown table (docs/results.md quotes it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from metrics.chatter import chatter  # noqa: E402
from scenarios.model import load_scenario  # noqa: E402
from sides.runner import run  # noqa: E402

RATES = (100, 250, 500, 1000, 2000)
LAGS = (0.0, 0.03)
SENSING = (("every tick", []), ("50 Hz + pre-filter", [50.0]), ("10 Hz + pre-filter", [10.0]))


def _cases() -> list[tuple[str, list[str]]]:
    out = []
    for lag in LAGS:
        for hz in RATES:
            sets = [f"rates.controller_hz={hz}", f"rates.physics_hz={max(hz, 1000)}"]
            out.append(
                (
                    f"{hz} Hz, lag {lag * 1e3:g} ms, states every tick",
                    sets + [f"vehicle.motor_time_constant_s={lag}"],
                )
            )
        for label, rate in SENSING[1:]:
            sets = [f"vehicle.motor_time_constant_s={lag}", f"rates.position_xy_hz={rate[0]}"]
            sets += [f"rates.position_z_hz={rate[0]}", 'prefilter.kind="kalman"']
            out.append((f"500 Hz, lag {lag * 1e3:g} ms, position {label}", sets))
    return out  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tools/chatter_study.py", description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default="fnhntsmc", help="comma-separated laws (default: fnhntsmc)")
    ap.add_argument(
        "--duration", type=float, default=20.0, help="[s] flight; the cycle is measured after half"
    )
    args = ap.parse_args(argv)
    laws = [c for c in args.controllers.split(",") if c]
    head = ["case"] + [f"{law} roll: amp / rms [mrad], f [Hz]" for law in laws]
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for label, sets in _cases():
        cells = [label]
        for law in laws:
            sc = load_scenario(
                "hover_smoke", [f"duration_s={args.duration}", *sets], overlays=["seed_conditions"]
            )
            o = run(sc, law, record=True)
            if o.exit_reasons[0] != "completed" or o.log is None:
                cells.append(f"ended: {o.exit_reasons[0]}")
                continue
            c = chatter(o.log.t_s, o.log.euler_rad[:, 0], args.duration / 2)
            cells.append(f"{c.amplitude * 1e3:.3g} / {c.rms * 1e3:.3g}, {c.frequency_hz:.3g}")
        print("| " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

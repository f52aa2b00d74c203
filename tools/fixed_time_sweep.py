"""The fixed-time property at scale: settling time against the initial distance, per law (issue #15).

    .venv/bin/python tools/fixed_time_sweep.py --fly          # 6 campaigns of 10^4 ICs (~45 min, 2 cores)
    .venv/bin/python tools/fixed_time_sweep.py                # the figures, table and counterexamples

``--fly`` runs ``bench campaign SCENARIO --vary ic_wide`` (resumable: the same command goes on) for
the seed's FNHNTSMC, its linear-core remedy and the finite-time law (33), on the position loop
(``seed_4_1_1_case1``: 0.1-500 m from the set-point; 30 s so a sample can outlast the bound, and
``limits.max_error_m = 1000`` so a far start is not off track at t = 0) and on the attitude loop
(``seed_4_1_3_case1``: roll 1-80 deg, rate +-300 deg/s; 16 s, no ground: the held thrust of an
attitude-only run loses height while tilted, and a fall is not the attitude law's verdict).

Without ``--fly`` it reads the rows and writes ``docs/figures/fixed_time_sweep_<loop>.png``
(settling time against log distance, one panel per law, with the Theorems 1-3 bound without the
observer term), prints the Markdown table docs/results.md quotes (median / worst per decade), and
keeps the worst sample of each law that exceeds that bound or never settles as
``scenarios/counterexamples/*.toml``.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

LAWS = ("fnhntsmc", "fnhntsmc_lc", "finite_time")
#: loop -> (scenario, --set overrides, distance label)
LOOPS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "position": ("seed_4_1_1_case1", ("duration_s=30", "limits.max_error_m=1000"), "initial distance [m]"),
    "attitude": ("seed_4_1_3_case1", ("duration_s=16", "limits.ground=false"), "initial |roll| [deg]"),
}
COUNTEREXAMPLES = ROOT / "scenarios" / "counterexamples"


def _dir(out: Path, loop: str, law: str) -> Path:
    return out / f"{loop}-{law}"


def fly(out: Path, samples: int) -> None:
    for loop, (scenario, sets, _) in LOOPS.items():
        for law in LAWS:
            cmd = [str(ROOT / "bench.sh"), "campaign", scenario, "--controller", law, "--vary", "ic_wide"]
            cmd += ["--samples", str(samples), "--out", str(_dir(out, loop, law)), "--no-progress"]
            cmd += [a for s in sets for a in ("--set", s)]
            print(" ".join(cmd[1:]), flush=True)
            subprocess.run(cmd, check=False)


def _rows(path: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    t = pq.read_table(path / "samples.parquet")
    return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}


def _distance(loop: str, r: dict[str, np.ndarray]) -> np.ndarray:
    if loop == "position":  # the set-point of seed_4_1_1_case1 is the origin
        return np.sqrt(r["x0_m"] ** 2 + r["y0_m"] ** 2 + r["z0_m"] ** 2)
    return np.abs(r["phi0_deg"])


def analyse(out: Path, figures: Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = []
    for loop, (scenario, sets, label) in LOOPS.items():
        fig, axes = plt.subplots(1, len(LAWS), figsize=(4.2 * len(LAWS), 3.6), sharey=True)
        lines += [
            f"**{loop} loop** (`{scenario}`, `--vary ic_wide`; {label.split(' [')[0]}; "
            "settling of the slowest tracked axis [s], median / worst per decade; `never`: runs that "
            "ended early or never settled)",
            "",
            "| law | samples | " + " | ".join(_decades(loop)) + " | never | worst vs bound |",
            "|---|---|" + "---|" * (len(_decades(loop)) + 2),
        ]
        for ax, law in zip(axes, LAWS, strict=True):
            d = _dir(out, loop, law)
            if not (d / "samples.parquet").exists():
                lines.append(f"| {law} | not flown (`--fly`) |")
                continue
            r = _rows(d)
            summary = json.loads((d / "summary.json").read_text())
            dist = _distance(loop, r)
            conv = np.where(r["exit_reason"] == "completed", r["convergence_time_s"], np.inf)
            ok = np.isfinite(conv)
            bound = summary.get("bound_without_observer_s")
            ax.scatter(dist[ok], conv[ok], s=2, alpha=0.3, color="tab:blue", label="settled")
            if (~ok).any():
                top = float(np.max(conv[ok])) if ok.any() else 1.0
                ax.scatter(dist[~ok], np.full((~ok).sum(), top * 1.05), s=6, marker="x", color="tab:red",
                           label=f"never / ended early ({(~ok).sum()})")  # fmt: skip
            if bound:
                ax.axhline(bound, color="k", ls="--", lw=1, label=f"T_sm + T_r = {bound:.3g} s")
            ax.set_xscale("log")
            ax.set_xlabel(label)
            ax.set_title(f"{law} (n = {dist.size})")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(loc="upper left", fontsize=7)
            cells = []
            for lo, hi in _decade_edges(loop):
                m = (dist >= lo) & (dist < hi)
                c = conv[m & ok]
                text = f"{np.median(c):.3g} / {np.max(c):.3g}" if c.size else "-"
                fails = int(np.count_nonzero(m & ~ok))
                cells.append(text + (f" ({fails} of {int(m.sum())} never)" if fails else ""))
            worst = float(np.max(conv[ok])) if ok.any() else math.nan
            versus = f"{worst:.3g} s vs {bound:.3g} s" if bound else f"{worst:.3g} s (no bound: finite time)"
            lines.append(f"| {law} | {dist.size} | " + " | ".join(cells) + f" | {(~ok).sum()} | {versus} |")
            _keep_counterexample(loop, scenario, sets, law, r, conv, bound, dist)
        axes[0].set_ylabel("settling time [s]")
        fig.suptitle(f"Fixed-time sweep, {loop} loop: settling time against initial distance")
        fig.tight_layout()
        figures.mkdir(parents=True, exist_ok=True)
        fig.savefig(figures / f"fixed_time_sweep_{loop}.png", dpi=110)
        plt.close(fig)
        lines.append("")
    return "\n".join(lines)


def _decade_edges(loop: str) -> list[tuple[float, float]]:
    edges = [0.1, 1.0, 10.0, 100.0, 501.0] if loop == "position" else [1.0, 3.0, 10.0, 30.0, 81.0]
    return list(zip(edges[:-1], edges[1:], strict=True))


def _decades(loop: str) -> list[str]:
    unit = "m" if loop == "position" else "deg"
    return [f"{lo:g}-{min(hi, 500 if loop == 'position' else 80):g} {unit}" for lo, hi in _decade_edges(loop)]


def _keep_counterexample(
    loop: str, scenario: str, sets: tuple[str, ...], law: str, r: dict[str, np.ndarray], conv: np.ndarray,
    bound: float | None, dist: np.ndarray,
) -> None:  # fmt: skip
    """The nearest IC that ended early or never settled, and (a fixed-time law) the slowest sample
    that settled after the bound, each as a scenario file."""
    never = ~np.isfinite(conv)
    if never.any():
        _write_counterexample(
            loop, scenario, sets, law, r, conv, bound, int(np.argmin(np.where(never, dist, np.inf)))
        )
    late = np.isfinite(conv) & (conv > bound) if bound is not None else np.zeros_like(never)
    if late.any():
        _write_counterexample(
            loop, scenario, sets, law, r, conv, bound, int(np.argmax(np.where(late, conv, -1.0)))
        )


def _write_counterexample(
    loop: str, scenario: str, sets: tuple[str, ...], law: str, r: dict[str, np.ndarray], conv: np.ndarray,
    bound: float | None, i: int,
) -> None:  # fmt: skip
    sample = int(r["sample"][i])
    if r["exit_reason"][i] != "completed":
        why = str(r["exit_reason"][i])
    elif not np.isfinite(conv[i]):
        why = "never settled"
    else:
        why = f"settled at {conv[i]:.3g} s > bound {bound:.3g} s"
    COUNTEREXAMPLES.mkdir(parents=True, exist_ok=True)
    name = f"{loop}_{law}_sample{sample}"
    overrides = dict(s.split("=", 1) for s in sets)
    text = [
        f"# Counterexample of the fixed-time sweep (tools/fixed_time_sweep.py): {law}, {why}.",
        f"# Sample {sample} of `bench campaign {scenario} --vary ic_wide --controller {law}`;",
        f"# fly it with `bench run scenarios/counterexamples/{name}.toml --controller {law}`.",
        f'base = "{scenario}"',
        f'name = "{name}"',
        f'description = "Fixed-time sweep counterexample: {law} from sample {sample} ({why})"',
        f'controller = "{law}"',
        f"duration_s = {overrides.get('duration_s', '30')}",
        "",
        "[initial]",
        f"position_ned_m = {_triple(r, ('x0_m', 'y0_m', 'z0_m'), i)}",
        f"euler_deg = {_triple(r, ('phi0_deg', 'theta0_deg', 'psi0_deg'), i)}",
        f"body_rates_deg_s = {_triple(r, ('p0_deg_s', 'q0_deg_s', 'r0_deg_s'), i)}",
    ]
    limits = [f"{k.split('.', 1)[1]} = {v}" for k, v in overrides.items() if k.startswith("limits.")]
    if limits:
        text += ["", "[limits]", *limits]
    (COUNTEREXAMPLES / f"{name}.toml").write_text("\n".join(text) + "\n")
    print(f"counterexample {COUNTEREXAMPLES / name}.toml: {why}", file=sys.stderr)


def _triple(r: dict[str, np.ndarray], keys: tuple[str, str, str], i: int) -> str:
    return "[" + ", ".join(repr(float(r[k][i])) for k in keys) + "]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tools/fixed_time_sweep.py", description=__doc__.splitlines()[0])
    ap.add_argument("--fly", action="store_true", help="fly (or resume) the campaigns first")
    ap.add_argument("--samples", type=int, default=10_000, help="ICs per law and loop (default 10^4)")
    ap.add_argument("--out", default=str(ROOT / "runs" / "fixed_time_sweep"), help="campaign directories")
    ap.add_argument("--figures", default=str(ROOT / "docs" / "figures"), help="where the PNGs go")
    args = ap.parse_args(argv)
    if args.fly:
        fly(Path(args.out), args.samples)
    print(analyse(Path(args.out), Path(args.figures)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

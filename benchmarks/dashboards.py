"""Dashboard recording speed (run by hand; not part of the test suite).

Measures (1) writing a 100 s / 1 kHz synthetic run to .rrd with ``write_rrd`` (wall s, MB) and
(2) the cost of ``RrdStream.append_block`` per 1000-row block with every RunLog field present.
Prints medians over ``--repeat`` runs, and ends with one JSON line.

    XDG_CONFIG_HOME=$PWD/.config .venv/bin/python benchmarks/dashboards.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dashboards.record import RrdStream, runlog_rows, write_rrd  # noqa: E402
from dashboards.synthetic import synthetic_runlog  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration-s", type=float, default=100.0)
    ap.add_argument("--rate-hz", type=float, default=1000.0)
    args = ap.parse_args()
    log = synthetic_runlog(args.duration_s, args.rate_hz)
    rows = runlog_rows(log)
    write_s, sizes, block_ms = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            out = Path(tmp) / f"run{i}.rrd"
            t0 = time.perf_counter()
            write_rrd(log, out)
            write_s.append(time.perf_counter() - t0)
            sizes.append(out.stat().st_size / 1e6)
            s = RrdStream(Path(tmp) / f"stream{i}.rrd", target="sim")
            per_block = []
            for start in range(0, len(log), 1000):
                block = {k: v[start : start + 1000] for k, v in rows.items()}
                t0 = time.perf_counter()
                s.append_block(block)
                per_block.append(time.perf_counter() - t0)
            s.close(exit_reason="completed")
            block_ms.append(1e3 * statistics.median(per_block))
    result = {
        "benchmark": "dashboards",
        "ticks": len(log),
        "write_rrd_wall_s_median": round(statistics.median(write_s), 3),
        "rrd_size_mb": round(statistics.median(sizes), 2),
        "append_block_1000_rows_ms_median": round(statistics.median(block_ms), 3),
        "repeat": args.repeat,
    }
    w = result["write_rrd_wall_s_median"]
    print(f"write_rrd {result['ticks']} ticks: {w} s, {result['rrd_size_mb']} MB")
    print(f"RrdStream.append_block(1000 rows): {result['append_block_1000_rows_ms_median']} ms")
    print(json.dumps(result))


if __name__ == "__main__":
    main()

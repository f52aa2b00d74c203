"""A run's Parquet table round-trips to the same RunLog; the .rrd is written beside it."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np

from bench.recording import read_parquet, write_run
from scenarios.model import load_scenario
from sides.runner import run


def test_parquet_round_trip_preserves_every_array_and_the_events(tmp_path: Path) -> None:
    s = load_scenario("one_of_everything", ["duration_s=2.0"])
    log = run(s, record=True).log
    assert log is not None
    paths = write_run(log, tmp_path)
    back = read_parquet(Path(paths["parquet"]))
    for f in fields(log):
        a, b = getattr(log, f.name), getattr(back, f.name)
        if f.name == "t_s":  # stamped in whole microseconds, as on the bus (metrics/run_table.py)
            np.testing.assert_allclose(a, b, rtol=0, atol=5e-7)
        elif isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert a == b, f.name
    kinds = {e.kind for e in back.events}
    assert {"disturbance_on", "fan_on", "load_attached", "exit"} <= kinds
    assert Path(paths["rrd"]).stat().st_size > 0

"""The outcome of a run as one bus message (``outcome/<node>``, for a plant on another host)."""

from __future__ import annotations

import json
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from bus import OutcomeMsg
from bus.codec import decode_as, encode
from nodes.transport import record_text

STAMP = {"seq": 0, "t_sim_us": 0, "t_mono_ns": 1}


@settings(max_examples=60, deadline=None)
@given(
    n_events=st.integers(0, 3000),
    message=st.text(max_size=40),
)
def test_an_outcome_record_of_any_length_fits_one_message_and_says_what_it_left_out(
    n_events: int, message: str
) -> None:
    events = [
        {"t_s": i * 0.01, "kind": "disturbance_on", "message": f"{message} {i}"} for i in range(n_events)
    ]
    rec = {"exit_reasons": ["completed"], "metrics": {"ise": [math.nan, 1.5]}, "events": events}
    msg = OutcomeMsg(**STAMP, node="plant", kind="outcome", record_json=record_text(rec))
    back = json.loads(decode_as(encode(msg), OutcomeMsg).record_json)
    kept = back["events"]
    assert len(kept) + back.get("events_dropped", 0) == n_events
    if "events_dropped" not in back:
        assert kept == events  # nothing shortened that fit
    else:  # the first and the last events survive; the order is kept
        assert kept[0] == events[0] and kept[-1] == events[-1]
        assert [e["t_s"] for e in kept] == sorted(e["t_s"] for e in kept)
    assert back["exit_reasons"] == ["completed"] and math.isnan(back["metrics"]["ise"][0])

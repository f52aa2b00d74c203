"""The dashboard layout: one blueprint in code, for sim, rig, flight and comparisons."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import rerun.blueprint as rrb

from dashboards import paths as P
from dashboards.blueprint import build_blueprint


def _views(node: object) -> Iterator[rrb.View]:
    if isinstance(node, rrb.View):
        yield node
    for child in getattr(node, "contents", ()) or ():
        yield from _views(child)


def _contents(bp: rrb.Blueprint) -> set[str]:
    out: set[str] = set()
    for v in _views(bp.root_container):
        c = v.contents
        out.update([c] if isinstance(c, str) else list(c))  # type: ignore[arg-type]
    return out


def test_sim_blueprint_has_every_panel_of_the_brief() -> None:
    bp = build_blueprint("sim")
    views = list(_views(bp.root_container))
    kinds = {type(v).__name__ for v in views}
    assert {"Spatial3DView", "TimeSeriesView", "TextLogView", "TextDocumentView"} <= kinds
    contents = _contents(bp)
    for path in (
        "/plots/position/north",
        "/plots/attitude/yaw",
        "/plots/error/position",
        "/plots/sliding/attitude",
        "/plots/sliding/position",
        "/plots/control/thrust",
        "/plots/control/torque",
        "/plots/rotors/speed",
        "/" + P.ROTOR_SATURATED,
        "/plots/observer/disturbance_position/east",
        "/plots/observer/disturbance_attitude/roll",
        "/plots/observer/velocity/down",
        "/" + P.HEALTH_LATENCY,
        "/" + P.HEALTH_MISSED,
        "/" + P.EVENTS,
        "/world/**",
    ):
        assert path in contents, path


def test_every_plotted_entity_of_the_writer_is_in_some_sim_view() -> None:
    contents = _contents(build_blueprint("sim"))
    missing = [p for p in P.PLOT_SERIES if "/" + p not in contents and p != "plots/control/rates_sp"]
    assert missing == []


def test_rig_blueprint_drops_position_panels() -> None:
    contents = _contents(build_blueprint("rig"))
    assert "/plots/attitude/roll" in contents
    assert not any(c.startswith("/plots/position/") for c in contents)
    assert "/plots/sliding/position" not in contents


def test_flight_blueprint_shows_rate_setpoints_instead_of_torques() -> None:
    contents = _contents(build_blueprint("flight"))
    assert "/plots/control/rates_sp" in contents
    assert "/plots/control/torque" not in contents


def test_compare_blueprint_overlays_each_entity_of_both_runs() -> None:
    bp = build_blueprint("sim", compare=True, labels=("fnhntsmc", "pid"))
    for v in _views(bp.root_container):
        c = [v.contents] if isinstance(v.contents, str) else list(v.contents)  # type: ignore[arg-type]
        if isinstance(v, rrb.TextDocumentView):
            continue
        assert any(x.startswith("/fnhntsmc/") for x in c) and any(x.startswith("/pid/") for x in c), c


def test_blueprint_saves_to_rbl(tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "layout.rbl"
    build_blueprint("rig").save("multirotor-bench", out)
    assert out.stat().st_size > 1000


@pytest.mark.parametrize(
    ("target", "compare", "labels"),
    [("drone", False, ()), ("sim", True, ("only",)), ("sim", True, ("a", "a")), ("sim", False, ("a", "b"))],
)
def test_bad_blueprint_arguments_raise_value_error(
    target: str, compare: bool, labels: tuple[str, ...]
) -> None:
    with pytest.raises(ValueError):
        build_blueprint(target, compare, labels=labels)


def test_run_label_with_slash_is_rejected() -> None:
    with pytest.raises(ValueError):
        P.root_for("a/b")

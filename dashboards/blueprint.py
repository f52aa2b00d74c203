"""The one dashboard layout, built in code and shipped inside every recording.

Layout (left to right): a 3-D scene (NED world shown z-down, so "up" is up) above the event log,
run info and loop health; on the right, tabs of time series: Tracking, Errors & sliding, Control,
Observer. ``compare=True`` builds the same layout with every view holding the same entity of
each run label (runs merged under ``/<label>/...`` by :func:`dashboards.view.view`).
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

from bus.targets import target_capability
from dashboards import paths as P

_TRAIL_RANGE = rrb.VisibleTimeRanges(
    [
        rrb.VisibleTimeRange(
            P.SIM_TIME,
            start=rrb.TimeRangeBoundary.infinite(),
            end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0),
        )
    ]
)


def _check_target(target: str) -> None:
    if target not in P.TARGETS:
        raise ValueError(f"target={target!r}; expected one of {P.TARGETS}")


def _series_view(roots: Sequence[str], path: str, name: str) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        origin="/",
        contents=[P.rooted(r, path) for r in roots],
        name=name,
        plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop, visible=True),
    )


def build_blueprint(target: str, compare: bool = False, *, labels: Sequence[str] = ()) -> rrb.Blueprint:
    """Build the dashboard layout for one run, or for several runs overlaid.

    Parameters
    ----------
    target : str
        ``"sim"``, ``"rig"`` or ``"flight"`` (``RunLog.target``). The rig has no position loop,
        so its layout drops the position, position-observer and wind panels and its 3-D view
        shows the gimbal's joint limits.
    compare : bool
        Overlay runs merged under ``/<label>/`` (entity paths prefixed by the run label).
    labels : Sequence[str]
        Run labels when ``compare`` is true (at least two, e.g. ``("fnhntsmc", "pid")``).

    Returns
    -------
    rerun.blueprint.Blueprint
        The layout; panels collapsed except the time panel.

    Raises
    ------
    ValueError
        Unknown ``target``, or ``compare`` with fewer than two distinct labels.

    Examples
    --------
    >>> bp = build_blueprint("sim")
    >>> bp_cmp = build_blueprint("sim", compare=True, labels=("fnhntsmc", "pid"))
    """
    _check_target(target)
    if compare:
        if len(labels) < 2 or len(set(labels)) != len(labels):
            raise ValueError(f"compare needs at least two distinct run labels, got {tuple(labels)}")
        roots = [P.root_for(lb) for lb in labels]
    else:
        if labels:
            raise ValueError("labels are only used with compare=True")
        roots = [""]
    rig = not target_capability(target).measures_position  # no position panels

    def sv(path: str, name: str) -> rrb.TimeSeriesView:
        return _series_view(roots, path, name)

    # --- 3-D scene -----------------------------------------------------------------------
    scene = rrb.Spatial3DView(
        origin="/" if compare else P.rooted("", P.WORLD),
        contents=[f"{P.rooted(r, P.WORLD)}/**" for r in roots],
        name="3-D (NED, z down)",
        overrides={P.rooted(r, P.TRAIL): _TRAIL_RANGE for r in roots},
    )
    side = rrb.Tabs(
        rrb.TextLogView(origin="/", contents=[P.rooted(r, P.EVENTS) for r in roots], name="Events"),
        *[
            rrb.TextDocumentView(origin=P.rooted(r, P.INFO), name=f"Run {r.lstrip('/') or 'info'}")
            for r in roots
        ],
        rrb.TimeSeriesView(
            origin="/",
            contents=[P.rooted(r, p) for r in roots for p in (P.HEALTH_LATENCY, P.HEALTH_MISSED)],
            name="Loop latency / missed deadlines",
        ),
        name="Log",
    )
    left = rrb.Vertical(scene, side, row_shares=[3, 2])

    # --- Tracking ----------------------------------------------------------------------------
    tracking: list[rrb.View] = []
    if not rig:
        tracking += [sv(f"plots/position/{a}", f"Position {a} (NED)") for a in P.AXES_NED]
    tracking += [sv(f"plots/attitude/{a}", f"Attitude {a}") for a in P.AXES_RPY]

    # --- Errors & sliding variables ------------------------------------------------------------
    errors: list[rrb.View] = [sv("plots/error/attitude", "Attitude error (true - set-point)")]
    errors += [sv("plots/sliding/attitude", "Sliding variable s_theta (eq. 64)")]
    if not rig:
        errors = [sv("plots/error/position", "Position error (true - reference)"), *errors]
        errors += [sv("plots/sliding/position", "Sliding variable s_xi")]

    # --- Control inputs and actuators ---------------------------------------------------------
    rotor_view = rrb.TimeSeriesView(
        origin="/",
        contents=[P.rooted(r, p) for r in roots for p in ("plots/rotors/speed", P.ROTOR_SATURATED)],
        name="Rotor speeds (x = saturated)",
    )
    control: list[rrb.View] = [
        sv("plots/control/thrust", "Thrust u_z"),
        sv("plots/control/rates_sp", "Body-rate set-point")
        if target_capability(target).command == "rates_thrust"
        else sv("plots/control/torque", "Torques u_phi, u_theta, u_psi"),
        rotor_view,
    ]
    if not rig:
        control.append(sv("plots/wind", "Wind (NED)"))

    # --- Observer (EFESO) -------------------------------------------------------------------
    observer: list[rrb.View] = [
        sv(f"plots/observer/disturbance_attitude/{a}", f"d_theta {a}: estimate vs injected")
        for a in P.AXES_RPY
    ]
    if not rig:
        observer = [
            *[
                sv(f"plots/observer/disturbance_position/{a}", f"d_xi {a}: estimate vs injected")
                for a in P.AXES_NED
            ],
            *observer,
            *[sv(f"plots/observer/velocity/{a}", f"Velocity {a}: estimate vs true") for a in P.AXES_NED],
        ]

    right = rrb.Tabs(
        rrb.Grid(*tracking, grid_columns=3, name="Tracking"),
        rrb.Grid(*errors, grid_columns=2, name="Errors & sliding"),
        rrb.Grid(*control, grid_columns=2, name="Control"),
        rrb.Grid(*observer, grid_columns=3, name="Observer"),
        rrb.Grid(
            rrb.TimeSeriesView(
                origin="/", contents=[f"{P.rooted(r, P.EXTRA_PREFIX)}/**" for r in roots], name="Extras"
            ),
            name="Extras",
        ),
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[2, 3]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="expanded"),
        auto_layout=False,
        auto_views=False,
    )

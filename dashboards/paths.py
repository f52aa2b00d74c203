"""The entity paths of a bench recording: the one place both the writer and the blueprint read.

Every path here is relative to a run root: ``""`` for a single run, ``"/<label>"`` when two runs
are merged for comparison (:func:`dashboards.view.view` with ``compare=True``). Each plot
entity holds one ``Scalars`` batch per tick whose columns are named by :data:`PLOT_SERIES`.
Units are in the series names. See ``docs/dashboards.md`` for the full table.
"""

from __future__ import annotations

from typing import Final

from bus.targets import TARGET_NAMES

#: Timeline carrying the log's own tick times ``RunLog.t_s`` [s] (duration timeline).
SIM_TIME: Final = "sim_time"
#: Optional timeline with the host wall clock of each tick [s since Unix epoch] (timestamp timeline).
WALL_TIME: Final = "wall_time"

# --- 3-D scene (world frame NED, logged with ViewCoordinates.FRD: x north, y east, z down) ---
WORLD: Final = "world"
VEHICLE: Final = "world/vehicle"  # Transform3D body (FRD) -> world (NED) + TransformAxes3D
FRAME: Final = "world/vehicle/frame"  # static arms of the X frame
ROTORS: Final = "world/vehicle/rotors"  # Arrows3D, thrust c_t * Omega^2 along body -z
REFERENCE_PATH: Final = "world/reference_path"  # static LineStrips3D of the whole reference
REFERENCE: Final = "world/reference"  # Points3D, the reference position at the cursor
TRAIL: Final = "world/trail"  # Points3D decimated, shown from t=0 up to the cursor
WIND: Final = "world/wind"  # Arrows3D from the vehicle, wind velocity * scale
RIG_LIMITS: Final = "world/rig_limits"  # static LineStrips3D (target "rig" only)

# --- text ---
EVENTS: Final = "events"  # TextLog: arm, disturbance on, watchdog, exit reason, ...
INFO: Final = "run/info"  # static TextDocument (markdown) with scenario/controller/seed/exit

# --- rotor saturation markers (SeriesPoints, only at saturated ticks) ---
ROTOR_SATURATED: Final = "plots/rotors/saturated"
# --- health (own time stamps, on the sim_time timeline) ---
HEALTH_LATENCY: Final = "plots/health/latency"
HEALTH_MISSED: Final = "plots/health/missed"  # SeriesPoints, only at missed deadlines
#: Prefix of caller-supplied extra scalar series (``extras={"name": array}``).
EXTRA_PREFIX: Final = "plots/extra"

AXES_NED: Final = ("north", "east", "down")
AXES_RPY: Final = ("roll", "pitch", "yaw")

#: Plot entity -> names of its scalar columns (one column per line), units included.
PLOT_SERIES: Final[dict[str, tuple[str, ...]]] = {
    **{f"plots/position/{a}": ("true [m]", "reference [m]", "measured [m]") for a in AXES_NED},
    **{
        f"plots/attitude/{a}": ("true [deg]", "reference [deg]", "set-point [deg]", "measured [deg]")
        for a in AXES_RPY
    },
    "plots/error/position": ("north [m]", "east [m]", "down [m]"),
    "plots/error/attitude": ("roll [deg]", "pitch [deg]", "yaw [deg]"),
    "plots/sliding/position": ("s_x", "s_y", "s_z"),
    "plots/sliding/attitude": ("s_phi", "s_theta", "s_psi"),
    "plots/control/thrust": ("u_z [N]",),
    "plots/control/torque": ("u_phi [N m]", "u_theta [N m]", "u_psi [N m]"),
    "plots/control/rates_sp": ("p_sp [deg/s]", "q_sp [deg/s]", "r_sp [deg/s]"),
    "plots/rotors/speed": ("Omega_1 [rad/s]", "Omega_2 [rad/s]", "Omega_3 [rad/s]", "Omega_4 [rad/s]"),
    **{f"plots/observer/disturbance_position/{a}": ("estimate [m/s^2]", "true [m/s^2]") for a in AXES_NED},
    **{
        f"plots/observer/disturbance_attitude/{a}": ("estimate [rad/s^2]", "true [rad/s^2]") for a in AXES_RPY
    },
    **{f"plots/observer/velocity/{a}": ("estimate [m/s]", "true [m/s]") for a in AXES_NED},
    "plots/wind": ("north [m/s]", "east [m/s]", "down [m/s]"),
    HEALTH_LATENCY: ("latency [us]",),
}

#: Plot entities that only make sense when the target flies a position loop (not the rig).
POSITION_PLOTS: Final = frozenset(
    p
    for p in PLOT_SERIES
    if p.startswith(("plots/position/", "plots/observer/disturbance_position/", "plots/observer/velocity/"))
    or p in ("plots/error/position", "plots/sliding/position", "plots/wind")
)

TARGETS: Final = TARGET_NAMES


def rooted(root: str, path: str) -> str:
    """Absolute entity path of ``path`` under run root ``root`` (``""`` or ``"/label"``)."""
    return f"{root}/{path}"


def root_for(label: str | None) -> str:
    """The run root for a comparison label (``None`` -> single run, root ``""``).

    Raises
    ------
    ValueError
        If ``label`` is empty or contains characters that would split the entity path.
    """
    if label is None:
        return ""
    if not label or any(c in label for c in "/\\ \t\n*$"):
        raise ValueError(f"run label {label!r} must be non-empty and free of '/', spaces, '*', '$'")
    return f"/{label}"

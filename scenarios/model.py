"""Scenario files: one typed, strict, commented record per experiment.

A scenario is a TOML file under ``scenarios/shipped/`` (or any path). It is parsed into
:class:`Scenario` by :func:`load_scenario`; unknown keys, wrong types and out-of-range
values are rejected with a :class:`~scenarios.schema.SchemaError` naming file and key. The key
reference (``docs/scenarios.md``) is generated from these declarations by
``bench scenarios --keys``.

Frames: NED world (docs/frames.md). Angles in scenario files are in degrees (``_deg``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import tomllib
from dataclasses import MISSING, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from bus.targets import target_capability
from controller.gains import CascadeLimits
from plant import params as pp
from plant.disturbances import DrydenConfig, FanConfig, LoadConfig
from plant.params import QuadrotorParams
from plant.sensors import SensorConfig
from scenarios.schema import SchemaError, apply_override, describe, load, parse_override
from specs import override_of, param

SCENARIO_DIR = Path(__file__).parent / "shipped"
OVERLAY_DIR = Path(__file__).parent / "overlays"

Vec3 = tuple[float, float, float]
Target = Literal["sim", "rig", "flight"]


@dataclass(frozen=True)
class Rates:
    physics_hz: float = param(
        1000.0,
        doc="plant integration rate (fixed-step RK4)",
        unit="Hz",
        min=100,
        max=20000,
        source="bench choice (RK4 at 1 kHz)",
    )
    controller_hz: float = param(
        500.0,
        doc="control loop rate (zero-order hold between ticks)",
        unit="Hz",
        min=10,
        max=5000,
        source="bench choice (the seed gives no control rate for §4)",
    )
    position_xy_hz: float = param(
        0.0,
        doc="GPS x/y sample rate, held between samples; 0: every control tick (a rate below the "
        "control rate needs an explicit prefilter.kind)",
        unit="Hz",
        min=0,
        max=5000,
        source="seed §4 PIL: the controller sees the model's states every control period (#15); "
        "a u-blox M8N GPS gives 5-10 Hz (scenarios/overlays/sensing.toml)",
    )
    position_z_hz: float = param(
        0.0,
        doc="lidar/baro z sample rate, held between samples; 0: every control tick",
        unit="Hz",
        min=0,
        max=5000,
        source="seed §4 PIL (as position_xy_hz); a lidar / baro gives about 50 Hz",
    )

    def __post_init__(self) -> None:
        if self.controller_hz > self.physics_hz:
            raise ValueError("rates.controller_hz must not exceed rates.physics_hz")
        for key, hz in (("position_xy_hz", self.position_xy_hz), ("position_z_hz", self.position_z_hz)):
            if 0.0 < hz < 0.1:
                raise ValueError(f"rates.{key}={hz:g}: 0 (every control tick) or at least 0.1 Hz")
        ratio = self.physics_hz / self.controller_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"rates.physics_hz / rates.controller_hz must be an integer, got {ratio:g} "
                "(the plant takes a whole number of steps per control tick)"
            )

    @property
    def sampled_xy_hz(self) -> float:
        """The GPS x/y rate the sensors run at: :attr:`position_xy_hz`, or the control rate for 0."""
        return self.position_xy_hz or self.controller_hz

    @property
    def sampled_z_hz(self) -> float:
        """The z sensor rate: :attr:`position_z_hz`, or the control rate for 0."""
        return self.position_z_hz or self.controller_hz

    @property
    def position_held(self) -> bool:
        """Some position sensor samples slower than the controller (it would see held values)."""
        return min(self.sampled_xy_hz, self.sampled_z_hz) < self.controller_hz


@dataclass(frozen=True)
class Vehicle:
    """Overrides of the true vehicle's parameters (plant.params.QuadrotorParams field names)."""

    mass_kg: float | None = override_of(QuadrotorParams, "mass_kg")
    inertia_kg_m2: Vec3 | None = override_of(QuadrotorParams, "inertia_kg_m2")
    motor_time_constant_s: float | None = override_of(QuadrotorParams, "motor_time_constant_s")


@dataclass(frozen=True)
class Uncertainty:
    """Seed §4.1.2(a): the true plant differs from the nominal model the controller uses."""

    enabled: bool = param(False, doc="apply the parametric uncertainty to the true plant")
    mass_frac: float = param(
        0.2, doc="m = m_N (1 + mass_frac)", min=-0.5, max=1.0, source="seed §4.1.2(a): +20 %"
    )
    inertia_frac: Vec3 = param(
        (0.3, -0.3, 0.3),
        doc="J_ii = J_N,ii (1 + frac_i)",
        min=-0.6,
        max=1.0,
        source="seed §4.1.2(a): +/-30 %",
    )


@dataclass(frozen=True)
class Initial:
    position_ned_m: Vec3 = param(
        (0.0, 0.0, 0.0), doc="initial position (NED; z = -altitude)", unit="m", min=-1e4, max=1e4
    )
    velocity_ned_m_s: Vec3 = param((0.0, 0.0, 0.0), doc="initial velocity", unit="m/s", min=-100, max=100)
    euler_deg: Vec3 = param((0.0, 0.0, 0.0), doc="initial roll, pitch, yaw", unit="deg", min=-180, max=180)
    body_rates_deg_s: Vec3 = param((0.0, 0.0, 0.0), doc="initial p, q, r", unit="deg/s", min=-2000, max=2000)


@dataclass(frozen=True)
class Reference:
    """The desired motion. ``kind`` selects the family; keys of other families are ignored
    only if left at their defaults (setting one for the wrong kind is an error)."""

    kind: Literal["hover", "seed_trajectory", "lissajous", "waypoints", "attitude_sine", "attitude_hold"] = (
        param("hover", doc="reference family")
    )
    position_ned_m: Vec3 = param(
        (0.0, 0.0, -1.0), doc="hover set-point (kind=hover)", unit="m", min=-1e4, max=1e4
    )
    yaw_deg: float = param(0.0, doc="yaw set-point for position references", unit="deg", min=-180, max=180)
    # lissajous / figure-eight: p_i(t) = offset_i + amplitude_i sin(2 pi f_i t + phase_i)
    amplitude_m: Vec3 = param(
        (0.0, 0.0, 0.0), doc="lissajous amplitudes (x, y, z)", unit="m", min=0, max=1000
    )
    frequency_hz: Vec3 = param((0.0, 0.0, 0.0), doc="lissajous frequencies", unit="Hz", min=0, max=5)
    phase_deg: Vec3 = param((0.0, 0.0, 0.0), doc="lissajous phases", unit="deg", min=-360, max=360)
    offset_ned_m: Vec3 = param((0.0, 0.0, 0.0), doc="lissajous offset", unit="m", min=-1e4, max=1e4)
    # waypoints: rows [t_s, x, y, z], smoothed by a shape-preserving cubic spline (PCHIP, no overshoot)
    waypoints: tuple[tuple[float, float, float, float], ...] = param(
        (), doc="waypoints [[t_s, x_m, y_m, z_m], ...] (kind=waypoints), strictly increasing t"
    )
    # attitude references (rig): a_i sin(2 pi f t) or a_i cos(...) per axis, plus hold values
    attitude_amplitude_deg: Vec3 = param(
        (0.0, 0.0, 0.0), doc="attitude sine amplitudes", unit="deg", min=-60, max=60
    )
    attitude_frequency_hz: float = param(0.0, doc="attitude sine frequency f", unit="Hz", min=0, max=5)
    attitude_wave: tuple[Literal["sin", "cos"], Literal["sin", "cos"], Literal["sin", "cos"]] = param(
        ("sin", "sin", "cos"), doc="per-axis wave of the attitude reference"
    )
    attitude_hold_deg: Vec3 = param(
        (0.0, 0.0, 0.0), doc="attitude_hold set-point", unit="deg", min=-60, max=60
    )


@dataclass(frozen=True)
class Disturbances:
    """The plant's own disturbance configs (``plant/disturbances/``): each section is the record."""

    dryden: DrydenConfig = field(default_factory=DrydenConfig)
    fan: FanConfig = field(default_factory=FanConfig)
    load: LoadConfig = field(default_factory=LoadConfig)


@dataclass(frozen=True)
class Prefilter:
    kind: Literal["none", "hold", "kalman"] = param(
        "none",
        doc="position pre-filter before the controller: 'none' (sensing at the control rate), "
        "'kalman' (EKF2-like, seed §5.2) or 'hold' (the raw held samples, asked for explicitly)",
        source="bench choice: a PX4 vehicle never flies on raw held GPS (#15)",
    )
    process_accel_std_m_s2: float = param(
        2.0,
        doc="Kalman white-acceleration process noise",
        unit="m/s^2",
        min=1e-4,
        max=100,
        source="bench choice",
    )
    accel_aided: bool = param(
        True, doc="predict with the last command's acceleration (as PX4 EKF2 fuses the accelerometer)"
    )


@dataclass(frozen=True)
class Limits:
    """The envelope: leaving it ends the run early with a named exit reason and rc 1 (issue #14).

    On by default on every target; a scenario widens or switches off a check only with a reason
    in its file (the seed's §4.1.1-4.1.2 simulations fly to z = 0 in free space: no ground)."""

    ground: bool = param(
        True,
        doc="a ground plane at z = 0: touching it while descending is a crash (`crashed`); sim only, "
        "hardware has its own land detector",
        source="bench choice (off only for the seed's free-space simulations)",
    )
    max_distance_m: float = param(
        1e4,
        doc="diverged when farther than this from the origin (hardware: the geofence radius, capped)",
        unit="m",
        min=1,
        max=1e6,
        source="bench choice",
    )
    max_error_m: float = param(
        100.0,
        doc="off_track when farther than this from the reference position (position runs only)",
        unit="m",
        min=0.01,
        max=1e6,
        source="bench choice: above the seed's largest initial error, 78.5 m (§4.1.1 case 2)",
    )
    max_tilt_deg: float = param(
        90.0,
        doc="tilt_too_high when body z is farther than this from the vertical (hardware: the "
        "adapter's tilt limit, whichever is tighter)",
        unit="deg",
        min=5,
        max=180,
        source="bench choice: beyond 90 deg the thrust pulls down; PX4's failure detector "
        "FD_FAIL_R/P is 60 deg",
    )
    max_body_rate_deg_s: float = param(
        2000.0,
        doc="spin_too_high above this",
        unit="deg/s",
        min=10,
        max=1e5,
        source="bench choice (well above PX4 MC_*RATE_MAX; the usual MEMS gyro range)",
    )


@dataclass(frozen=True)
class Metrics:
    settling_band: float = param(
        0.02,
        doc="settling: error stays within band x initial error (2 %)",
        min=1e-4,
        max=0.5,
        source="2 % band, the usual settling-time definition (seed Tables 2-3)",
    )
    settling_abs: float = param(0.0, doc="absolute floor of the settling band (m or rad)", min=0, max=10)
    start_s: float = param(
        0.0, doc="metrics (ISE, RMSE, IADU) integrate from this time", unit="s", min=0, max=1e5
    )


@dataclass(frozen=True)
class Scenario:
    name: str = param(doc="scenario name (file stem by convention)")
    description: str = param(doc="one line: what the experiment is and where it comes from")
    duration_s: float = param(doc="simulated duration", unit="s", min=0.01, max=1e5)
    seed: int = param(
        1, doc="random seed for wind and sensor noise (one Generator per run)", min=0, max=2**63 - 1
    )
    target: Target = param(
        "sim", doc="sim | rig | flight (rig/flight: emulated or real hardware via `bench up`)"
    )
    controller: str = param("fnhntsmc", doc="controller used by `bench run` (see `bench controllers`)")
    controllers: tuple[str, ...] = param((), doc="controllers compared by `bench compare` by default")
    seed_table: str = param("", doc="the seed table this scenario reproduces (e.g. 'table5'), for reports")
    seed_case: str = param(
        "",
        doc="the row of seed_table this scenario is compared with (a seed scenario's name; empty: this "
        "scenario's name); a *_realistic sibling inherits it from its base",
    )
    gains: dict[str, Any] = param(
        default_factory=dict,
        doc="gains of the flown law that differ from its defaults, checked by the law's own gains "
        "record (`--gains FILE`, `--set gains.NAME=VALUE`; docs/plugins.md)",
    )
    rates: Rates = field(default_factory=Rates)
    vehicle: Vehicle = field(default_factory=Vehicle)
    uncertainty: Uncertainty = field(default_factory=Uncertainty)
    initial: Initial = field(default_factory=Initial)
    reference: Reference = field(default_factory=Reference)
    disturbances: Disturbances = field(default_factory=Disturbances)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    prefilter: Prefilter = field(default_factory=Prefilter)
    limits: Limits = field(default_factory=Limits)
    control_limits: CascadeLimits = field(default_factory=CascadeLimits)
    metrics: Metrics = field(default_factory=Metrics)

    @property
    def attitude_only(self) -> bool:
        """Attitude references fly the attitude loop alone (rig, or the sim's Table 3 runs)."""
        return self.reference.kind in ("attitude_sine", "attitude_hold")

    @property
    def capability(self) -> str:
        """The controller mode (controller.interface.Capability value) this scenario needs."""
        if self.attitude_only:
            return "attitude_only"
        return target_capability(self.target).command


def scenario_path(name_or_path: str) -> Path:
    """A shipped scenario's name, or a path to a TOML file."""
    return _toml_path(name_or_path, SCENARIO_DIR, "scenario")


def overlay_path(name_or_path: str) -> Path:
    """A shipped overlay's name (``scenarios/overlays/``), or a path to a TOML file."""
    return _toml_path(name_or_path, OVERLAY_DIR, "overlay")


def _toml_path(name_or_path: str, shipped: Path, noun: str) -> Path:
    p = Path(name_or_path)
    cand = shipped / f"{name_or_path}.toml"
    bare = p.suffix != ".toml" and "/" not in name_or_path and os.sep not in name_or_path
    if bare and not p.is_file() and cand.is_file():
        # a shipped name: a directory of that name here (`bench up NAME --out NAME`, whose nodes
        # resolve NAME where they run) never shadows it; a file of that name still does
        return cand
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise SchemaError(str(p), "<file>", f"no such {noun} file")
        if not p.is_file():
            raise SchemaError(str(p), "<file>", f"not a file (a {noun} is one .toml file)")
        return p
    if not cand.exists():
        known = ", ".join(s.stem for s in sorted(shipped.glob("*.toml")))
        raise SchemaError(name_or_path, "<name>", f"no shipped {noun} of that name (known: {known})")
    return cand


def _merge(low: dict[str, Any], high: dict[str, Any]) -> dict[str, Any]:
    """``high`` over ``low``: tables merge key by key, any other value replaces."""
    out = dict(low)
    for k, v in high.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _check_keys(cls: Any, data: dict[str, Any], source: str, prefix: str = "") -> None:
    """Every key of a partial record (an overlay) names a field, so a typo names its own file."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else k
        if k not in fields:
            raise SchemaError(source, key, f"unknown key (known: {', '.join(sorted(fields))})")
        sub = fields[k].default_factory
        if isinstance(v, dict) and sub is not MISSING and dataclasses.is_dataclass(sub):
            _check_keys(sub, v, source, key)


def _names(path: Path, data: dict[str, Any], key: str) -> list[str]:
    raw = data.pop(key, [])
    names = [raw] if key == "base" and isinstance(raw, str) else raw
    if not isinstance(names, list) or not all(isinstance(x, str) for x in names) or len(names) > 16:
        want = "a scenario name or path" if key == "base" else "a list of overlay names or paths"
        raise SchemaError(str(path), key, f"expected {want}, got {raw!r}")
    return names


def _relative(path: Path, name: str) -> str:
    """A ``.toml`` path in a layer file is relative to that file; a bare name is a shipped one."""
    return str(path.parent / name) if name.endswith(".toml") and not Path(name).is_absolute() else name


def _layered(path: Path, chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The data of scenario or overlay file ``path`` with its layers resolved: its ``base`` scenario,
    then its ``overlays`` in order, then its own keys (each wins over the one before)."""
    if path.resolve() in chain:
        loop = " -> ".join(p.name for p in (*chain, path.resolve()))
        raise SchemaError(str(path), "base", f"the layers include themselves: {loop}")
    chain = (*chain, path.resolve())
    data = _read_toml(path)
    merged: dict[str, Any] = {}
    bases, overlays = _names(path, data, "base"), _names(path, data, "overlays")
    _check_keys(Scenario, data, str(path))
    for name in bases:
        merged = _merge(merged, _layered(scenario_path(_relative(path, name)), chain))
    for name in overlays:
        merged = _merge(merged, _layered(overlay_path(_relative(path, name)), chain))
    return _merge(merged, data)


def load_scenario(
    name_or_path: str,
    overrides: list[str] | tuple[str, ...] = (),
    gains_file: str | None = None,
    overlays: list[str] | tuple[str, ...] = (),
) -> Scenario:
    """Read, resolve its layers, apply ``--overlay``, ``--gains FILE`` then ``--set``, validate.

    Raises SchemaError on any problem. A scenario file may name a ``base`` scenario and a list of
    ``overlays`` (partial scenarios under ``scenarios/overlays/``): the base, then each overlay, then
    the file's own keys, then the ``overlays`` argument (``--overlay``), each winning over the one
    before. ``gains_file`` is a TOML file of ``NAME = value`` lines (tables for nested gain records):
    its gains replace the scenario's ``[gains]`` of the same name; ``--set gains.NAME=...`` wins over both.
    """
    path = scenario_path(name_or_path)
    data = _layered(path)
    for name in overlays:
        data = _merge(data, _layered(overlay_path(name)))
    if gains_file is not None:
        gpath = Path(gains_file)
        if not gpath.is_file():
            raise SchemaError(gains_file, "<file>", "no such gains file (--gains)")
        table = data.setdefault("gains", {})
        if not isinstance(table, dict):
            raise SchemaError(str(path), "gains", f"expected a table, got {table!r}")
        table.update(_read_toml(gpath))
    for ov in overrides:
        keys, value = parse_override(ov)
        apply_override(data, keys, value)
    source = str(path) + (f" (with --overlay {' '.join(overlays)})" if overlays else "")
    source += f" (with --gains {gains_file})" if gains_file else ""
    source += f" (with --set {' '.join(overrides)})" if overrides else ""
    scenario = load(Scenario, data, source)
    _check_reference_keys(scenario, data.get("reference", {}), source)
    _check_sensing(scenario, source)
    for key, sc in (("vehicle", replace(scenario, uncertainty=Uncertainty())), ("uncertainty", scenario)):
        try:
            true_params(sc)
        except ValueError as exc:  # each override in range, but the vehicle they make cannot fly
            raise SchemaError(source, key, str(exc)) from None
    return scenario


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise SchemaError(
            str(path), "<file>", f"not UTF-8 text (byte {exc.start}): not a TOML file"
        ) from None
    except OSError as exc:
        raise SchemaError(str(path), "<file>", f"cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SchemaError(str(path), "<syntax>", str(exc)) from exc


def scenario_digest(scenario: Scenario) -> str:
    """A short fingerprint of the resolved scenario (file, ``--set`` overrides and seed applied):
    nodes on different hosts announce it, so ``bench up`` flies only with nodes that loaded the
    same experiment."""
    return hashlib.sha256(repr(scenario).encode("utf-8")).hexdigest()[:16]


def true_params(scenario: Scenario) -> pp.QuadrotorParams:
    """The simulated (true) vehicle: seed Table 1 with the ``[vehicle]`` overrides and, when
    enabled, the ``[uncertainty]`` of seed §4.1.2(a) (the controller keeps the nominal model)."""
    p = pp.nominal()
    v = scenario.vehicle
    if v.mass_kg is not None:
        p = replace(p, mass_kg=v.mass_kg)
    if v.inertia_kg_m2 is not None:
        p = replace(p, inertia_kg_m2=v.inertia_kg_m2)
    if v.motor_time_constant_s is not None:
        p = replace(p, motor_time_constant_s=v.motor_time_constant_s)
    if scenario.uncertainty.enabled:
        u = scenario.uncertainty
        p = pp.with_uncertainty(p, mass_frac=u.mass_frac, inertia_frac=u.inertia_frac)
    return p


_REF_KEYS = {
    "hover": {"position_ned_m", "yaw_deg"},
    "seed_trajectory": {"yaw_deg"},
    "lissajous": {"amplitude_m", "frequency_hz", "phase_deg", "offset_ned_m", "yaw_deg"},
    "waypoints": {"waypoints", "yaw_deg"},
    "attitude_sine": {"attitude_amplitude_deg", "attitude_frequency_hz", "attitude_wave"},
    "attitude_hold": {"attitude_hold_deg"},
}


def _check_reference_keys(s: Scenario, raw: dict[str, Any], source: str) -> None:
    allowed = _REF_KEYS[s.reference.kind] | {"kind"}
    for k in raw:
        if k not in allowed:
            raise SchemaError(source, f"reference.{k}", f"not used by reference kind '{s.reference.kind}'")
    if s.reference.kind == "waypoints":
        ts = [w[0] for w in s.reference.waypoints]
        if len(ts) < 2 or any(b <= a for a, b in zip(ts, ts[1:], strict=False)):
            raise SchemaError(source, "reference.waypoints", "need >= 2 rows with strictly increasing t_s")
    cap = target_capability(s.target)
    if not s.attitude_only and not cap.position_references:
        raise SchemaError(
            source, "reference.kind", f"{cap.noun} (target {s.target}) needs attitude_sine or attitude_hold"
        )
    if s.attitude_only and not cap.attitude_references:
        raise SchemaError(
            source, "reference.kind", f"{cap.noun} (target {s.target}) takes position references"
        )


def _check_sensing(s: Scenario, source: str) -> None:
    """A controller sees held GPS / baro samples only when the scenario says so (issue #15)."""
    r = s.rates
    flies_position = not s.attitude_only and target_capability(s.target).measures_position
    if flies_position and r.position_held and s.prefilter.kind == "none":
        raise SchemaError(
            source,
            "prefilter.kind",
            f"position sensors sample at {r.sampled_xy_hz:g} Hz (x, y) / {r.sampled_z_hz:g} Hz (z), below "
            f"the {r.controller_hz:g} Hz control rate: set prefilter.kind = 'kalman' (EKF2-like, as PX4 "
            "flies) or 'hold' (the controller sees the raw held samples)",
        )


def list_scenarios() -> list[tuple[str, str, Path]]:
    out = []
    for p in sorted(SCENARIO_DIR.glob("*.toml")):
        s = load_scenario(str(p))
        out.append((s.name, s.description, p))
    return out


def keys_markdown() -> str:
    """The scenario key reference (docs/scenarios.md), generated from the declarations above."""

    lines = [
        "# Scenario keys",
        "",
        "Generated by `bench scenarios --keys --markdown > docs/scenarios.md` from `scenarios/model.py`",
        "(a test checks this file is current). Tables are TOML tables (`[rates]`,",
        "`[disturbances.dryden]`, ...); any key can be overridden with `--set key=value`.",
        "",
        'Two top-level keys are layers, not fields: `base = "NAME"` starts from another scenario and',
        '`overlays = ["NAME", ...]` applies partial scenarios from `scenarios/overlays/` (`seed_conditions`,',
        "`sensing`, `noise`, `tilt_limit`, `motor_lag`, `realistic`) in order; the file's own keys win over",
        "both, and `--overlay NAME` (after the file) and `--set` (last) over everything.",
        "",
        "| key | type | default | unit | range | meaning | source |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in describe(Scenario):
        if r.type == "table":
            continue
        doc = r.doc.replace("|", "\\|")
        typ = r.type.replace("|", "\\|")
        src = r.source.replace("|", "\\|")
        lines.append(f"| `{r.key}` | {typ} | `{r.default}` | {r.unit} | {r.range} | {doc} | {src} |")
    return "\n".join(lines) + "\n"

"""Control laws from outside this repository: the user's own controller (docs/plugins.md).

Two ways in, one meaning everywhere (``run``, ``up``, ``node``, ``compare``, ``campaign``, ``tune``):

* a file: ``--controller path/to/law.py:ClassName`` (relative to the working directory);
* an installed package's entry point in the group :data:`ENTRY_POINT_GROUP`
  (``multirotor_bench.controllers``), named like a built-in law: ``--controller NAME``.

A plug-in class implements :class:`controller.interface.Controller` (``reset(t_s, measurement)``,
``step(t_s, dt_s, measurement, reference) -> Command``; time and ``dt`` are arguments, the law
never reads the clock) and declares, as class attributes:

``supports``
    The commands it produces: a set of :class:`~controller.interface.Capability` (or their
    values): ``torque_thrust`` (thrust + body torques: the simulated quadrotor),
    ``attitude_only`` (body torques on the attitude reference: the 3-DoF rig), ``rates_thrust``
    (body rates + normalised thrust: PX4 offboard). A target it cannot fly is refused, exit 2.
``gains_type``
    A dataclass whose fields are declared with :func:`specs.param` (unit, range, source; ``tune=``
    for the knobs of ``bench tune``); ``gains_type()`` gives its defaults.
``batched`` (optional, default False)
    True when one instance steps ``N`` vehicles at once (arrays ``(N, 3)``); otherwise the bench
    builds one instance per vehicle and says so in the campaign output.
``name``, ``description``, ``source`` (optional)
    Label (default: the class name, lower-cased), one line, where it comes from.

It is built as ``cls(nominal, capability, gains, n)``. What the bench flies is a :class:`PluginLaw`:
the user's instance(s) behind the bench's output guard (shapes checked, commands clipped to the
same :class:`~controller.gains.CascadeLimits` the built-in laws obey, thrust held on the
attitude-only rig, and the built-in laws' safe reaction -- hover thrust, zero torque and rates --
for a vehicle whose command came out non-finite), so a plug-in never sends the motors more
than a built-in law could.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import importlib.util
import re
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller.cascade import CommandBounds, check_build
from controller.gains import CascadeLimits
from controller.interface import Capability, Command, FloatArray, Measurement, NominalModel, Reference
from specs import check_ranges

#: The ``importlib.metadata`` entry-point group an installed package registers its laws in.
ENTRY_POINT_GROUP = "multirotor_bench.controllers"
_LABEL = re.compile(r"^[a-z0-9][a-z0-9_.-]{0,39}$")


class PluginError(ValueError):
    """A plug-in cannot be loaded, or does not declare what the bench needs (the message says which)."""


class ControllerOutputError(ValueError):
    """A law returned something that is not a command of the expected shape."""


def is_file_spec(spec: str) -> bool:
    """``path/to/law.py:ClassName``."""
    path, sep, cls = spec.rpartition(":")
    return bool(sep) and path.endswith(".py") and cls.isidentifier()


@dataclass(frozen=True, slots=True)
class Declaration:
    """What a plug-in class declares, checked once when it is loaded."""

    cls: type[Any]
    name: str
    description: str
    source: str
    supports: frozenset[Capability]
    gains_type: type[Any]
    batched: bool
    #: Gain field -> (low, high) log-uniform range (``param(..., tune=...)``); empty = not tunable.
    tuning_space: dict[str, tuple[float, float]]
    #: Where it was loaded from: ``file /abs/law.py:Class`` or ``entry point NAME (dist VERSION)``.
    origin: str
    #: What loads it again in another process (``--controller``): the absolute file spec or the name.
    spec: str


def load_file(spec: str, cwd: Path | None = None) -> Declaration:
    """Import ``path/to/law.py:ClassName`` (relative to ``cwd``, default the working directory).

    Raises
    ------
    PluginError
        No such file, the import raised, no such class, or a missing declaration.
    """
    path_s, _, cls_name = spec.rpartition(":")
    path = Path(path_s).expanduser()
    path = (path if path.is_absolute() else (cwd or Path.cwd()) / path).resolve()
    if not path.is_file():
        raise PluginError(f"no such file {path}")
    stem = re.sub(r"\W", "_", path.stem)
    module_name = f"bench_plugin_{stem}_{hashlib.sha1(str(path).encode()).hexdigest()[:8]}"
    module = sys.modules.get(module_name)
    if module is None:
        loader_spec = importlib.util.spec_from_file_location(module_name, path)
        if loader_spec is None or loader_spec.loader is None:
            raise PluginError(f"{path}: not an importable Python file")
        module = importlib.util.module_from_spec(loader_spec)
        sys.modules[module_name] = module  # dataclasses look their module up while the file runs
        try:
            loader_spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[module_name]
            raise PluginError(f"{path}: importing it raised {type(exc).__name__}: {exc}") from exc
    cls = getattr(module, cls_name, None)
    if not isinstance(cls, type):
        found = sorted(
            k for k, v in vars(module).items() if isinstance(v, type) and v.__module__ == module_name
        )
        raise PluginError(
            f"{path}: no class {cls_name!r} (classes defined there: {', '.join(found) or 'none'})"
        )
    abs_spec = f"{path}:{cls_name}"
    return declaration(cls, f"file {abs_spec}", abs_spec)


def installed() -> list[importlib.metadata.EntryPoint]:
    """The entry points of :data:`ENTRY_POINT_GROUP` of every installed distribution, by name."""
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return sorted(eps, key=lambda e: e.name)


def load_entry_point(ep: importlib.metadata.EntryPoint) -> Declaration:
    """Load one entry point of :data:`ENTRY_POINT_GROUP`; its name is the law's label.

    Raises
    ------
    PluginError
        The import raised, the object is not a class, or a declaration is missing.
    """
    dist = f"{ep.dist.name} {ep.dist.version}" if ep.dist is not None else "unknown distribution"
    where = f"entry point {ep.name} = {ep.value} ({dist})"
    try:
        cls = ep.load()
    except Exception as exc:
        raise PluginError(f"{where}: loading it raised {type(exc).__name__}: {exc}") from exc
    if not isinstance(cls, type):
        raise PluginError(f"{where}: {ep.value} is not a class")
    return declaration(cls, where, ep.name, label=ep.name)


def declaration(cls: type[Any], origin: str, spec: str, *, label: str | None = None) -> Declaration:
    """Check what ``cls`` declares (module docstring) and collect it.

    Raises
    ------
    PluginError
        Naming the class, where it came from and the attribute that is missing or wrong.
    """
    where = f"{cls.__name__} ({origin})"
    for method in ("reset", "step"):
        if not callable(getattr(cls, method, None)):
            raise PluginError(f"{where}: no {method}() method (docs/plugins.md: the interface)")
    supports = _supports(getattr(cls, "supports", None), where)
    gains_type = getattr(cls, "gains_type", None)
    if not (isinstance(gains_type, type) and dataclasses.is_dataclass(gains_type)):
        raise PluginError(f"{where}: gains_type must be a dataclass (fields declared with specs.param)")
    try:
        defaults = gains_type()
        check_ranges(defaults)
    except (TypeError, ValueError) as exc:
        raise PluginError(f"{where}: its default gains {gains_type.__name__}() are invalid: {exc}") from exc
    name = label if label is not None else getattr(cls, "name", None) or cls.__name__.lower()
    if not (isinstance(name, str) and _LABEL.match(name)):
        raise PluginError(
            f"{where}: name {name!r} must be 1-40 characters of a-z, 0-9, '_', '.', '-' "
            "(it names run directories)"
        )
    batched = getattr(cls, "batched", False)
    if not isinstance(batched, bool):
        raise PluginError(f"{where}: batched must be True or False, got {batched!r}")
    doc = (cls.__doc__ or "").strip().splitlines()
    description = getattr(cls, "description", None) or (doc[0] if doc else cls.__name__)
    source = getattr(cls, "source", None) or origin
    return Declaration(
        cls,
        name,
        str(description),
        str(source),
        supports,
        gains_type,
        batched,
        _tuning_space(gains_type, defaults, where),
        origin,
        spec,
    )


def _supports(value: Any, where: str) -> frozenset[Capability]:
    valid = ", ".join(c.value for c in Capability)
    if isinstance(value, str | Capability) or not isinstance(value, Iterable):
        raise PluginError(f"{where}: supports must be a set of capabilities ({valid}), got {value!r}")
    out = set()
    for v in value:
        try:
            out.add(v if isinstance(v, Capability) else Capability(v))
        except ValueError:
            raise PluginError(f"{where}: supports: unknown capability {v!r} (valid: {valid})") from None
    if not out:
        raise PluginError(f"{where}: supports is empty (valid: {valid})")
    return frozenset(out)


def _tuning_space(gains_type: type[Any], defaults: Any, where: str) -> dict[str, tuple[float, float]]:
    space: dict[str, tuple[float, float]] = {}
    for f in dataclasses.fields(gains_type):
        rng = f.metadata.get("tune")
        if rng is None:
            continue
        value = getattr(defaults, f.name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise PluginError(f"{where}: {f.name} has tune= but is not a number (a knob is one scalar gain)")
        if not (rng[0] <= float(value) <= rng[1]):
            raise PluginError(f"{where}: {f.name} = {value!r} lies outside its tune range {rng}")
        space[f.name] = rng
    return space


def knob_gains(decl: Declaration, knobs: Mapping[str, float]) -> Any:
    """The plug-in's default gains with the knobs of ``knobs`` (gain values, in their units) set."""
    unknown = set(knobs) - set(decl.tuning_space)
    if unknown:
        raise KeyError(f"{decl.name}: not tuning knobs: {sorted(unknown)}")
    return dataclasses.replace(decl.gains_type(), **{k: float(v) for k, v in knobs.items()})


# ----------------------------------------------------------------------------- flying it
class PluginLaw:
    """A plug-in law as the bench flies it (module docstring): the user's instance, or one per
    vehicle when it is not batched, behind the output guard."""

    def __init__(
        self,
        decl: Declaration,
        nominal: NominalModel,
        capability: Capability,
        gains: Any = None,
        n: int = 1,
        *,
        limits: CascadeLimits | None = None,
        held_thrust_n: float | None = None,
    ) -> None:
        check_build(decl.name, decl.supports, capability, n)
        self.decl = decl
        self.name = decl.name
        self.capability = capability
        self.gains = gains if gains is not None else decl.gains_type()
        self.n = n
        self.batched = decl.batched
        self.limits = limits if limits is not None else CascadeLimits()
        self._bounds = CommandBounds.of(nominal, self.limits, held_thrust_n)
        per = (n,) if decl.batched else (1,) * n
        self._laws = [decl.cls(nominal, capability, self.gains, k) for k in per]
        #: Vehicles given the safe reaction so far (their law's command came out non-finite).
        self.safe_reactions = 0

    def reset(self, t_s: float, measurement: Measurement) -> None:
        """Reset every instance on its own vehicle's rows of ``measurement``."""
        for i, law in enumerate(self._laws):
            law.reset(t_s, measurement if self.batched else _measurement_row(measurement, i))

    def step(self, t_s: float, dt_s: float, measurement: Measurement, reference: Reference) -> Command:
        """One tick of every instance; the guarded command of all ``n`` vehicles.

        Raises
        ------
        ControllerOutputError
            The law returned no :class:`Command`, or a produced field of the wrong shape.
        """
        if self.batched:
            raw = [self._produced(self._laws[0].step(t_s, dt_s, measurement, reference), self.n)]
        else:
            raw = [
                self._produced(
                    law.step(t_s, dt_s, _measurement_row(measurement, i), _reference_row(reference, i)), 1
                )
                for i, law in enumerate(self._laws)
            ]
        fields = {k: np.concatenate([r[k] for r in raw]) for k in raw[0]}
        return self._guard(fields, reference)

    def _produced(self, cmd: Any, n: int) -> dict[str, FloatArray]:
        if not isinstance(cmd, Command):
            raise ControllerOutputError(
                f"{self.name}.step returned {type(cmd).__name__}, not a controller.interface.Command"
            )
        out: dict[str, FloatArray] = {}
        for f in dataclasses.fields(Command):
            shape = (n,) if f.name in ("thrust_n", "thrust_normalized") else (n, 3)
            value = np.asarray(getattr(cmd, f.name), dtype=np.float64)
            if value.shape == shape:
                out[f.name] = value
            elif f.name in _REQUIRED[self.capability]:
                raise ControllerOutputError(
                    f"{self.name}.step returned {f.name} of shape {value.shape}, expected {shape}"
                )
            else:  # telemetry the law does not give (or gives as the (1, 3) NaN default)
                out[f.name] = np.full(shape, np.nan)
        return out

    def _guard(self, c: dict[str, FloatArray], reference: Reference) -> Command:
        b = self._bounds
        need = _REQUIRED[self.capability]
        bad = np.zeros(self.n, dtype=bool)
        for k in need:
            bad |= ~np.isfinite(c[k]).reshape(self.n, -1).all(axis=1)
        self.safe_reactions += int(bad.sum())
        if self.capability is Capability.RATES_THRUST:
            c["rates_sp_rad_s"] = np.where(
                bad[:, None], 0.0, np.clip(c["rates_sp_rad_s"], -b.rates_max_rad_s, b.rates_max_rad_s)
            )
            c["thrust_normalized"] = np.where(
                bad, b.hover_normalized, np.clip(c["thrust_normalized"], 0.0, 1.0)
            )
        else:
            c["torque_nm"] = np.where(
                bad[:, None], 0.0, np.clip(c["torque_nm"], -b.torque_max_nm, b.torque_max_nm)
            )
            if self.capability is Capability.ATTITUDE_ONLY:
                c["thrust_n"] = np.full(self.n, b.held_thrust_n)
                eul = np.broadcast_to(np.asarray(reference.euler_rad, dtype=np.float64), (self.n, 3))
                c["euler_sp_rad"] = np.where(np.isfinite(c["euler_sp_rad"]), c["euler_sp_rad"], eul)
            else:
                c["thrust_n"] = np.where(bad, b.hover_thrust_n, np.clip(c["thrust_n"], 0.0, b.thrust_max_n))
        if self.capability is not Capability.ATTITUDE_ONLY:  # the safe reaction's set-point is level
            c["euler_sp_rad"] = np.where(bad[:, None], 0.0, c["euler_sp_rad"])
        return Command(**c)


_REQUIRED: dict[Capability, tuple[str, ...]] = {
    Capability.TORQUE_THRUST: ("thrust_n", "torque_nm"),
    Capability.ATTITUDE_ONLY: ("torque_nm",),
    Capability.RATES_THRUST: ("rates_sp_rad_s", "thrust_normalized"),
}


def _row(a: FloatArray, i: int) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    return arr[i : i + 1] if arr.shape[0] > 1 else arr


def _measurement_row(m: Measurement, i: int) -> Measurement:
    return Measurement(
        _row(m.position_ned_m, i),
        _row(m.velocity_ned_m_s, i),
        _row(m.euler_rad, i),
        _row(m.body_rates_rad_s, i),
    )


def _reference_row(r: Reference, i: int) -> Reference:
    return Reference(*(_row(getattr(r, f.name), i) for f in dataclasses.fields(Reference)))

"""Registry of every control law the bench can fly (``bench controllers``).

Three sources, one :class:`Entry` each, resolved by :func:`resolve` from what ``--controller`` says:

* the built-in laws of ``controller/laws/`` (``CONTROLLERS``, by name);
* laws of installed packages, entry points of the group ``multirotor_bench.controllers``
  (by the entry point's name; :func:`available` lists them with their distribution);
* a file outside the repository, ``path/to/law.py:ClassName``; once loaded in a process it is
  also known there by its label (the class's ``name``), so the rest of a run names it that way.

:func:`make_controller` builds any of them; built-in laws without seed gains get the gains of the
ONE tuning procedure (controller/tuning.py) stored in ``controller/tuned_gains.toml``, tuned on
each target's own plant and tuning scenario (section ``[<target>.<law>]``: the knobs depend on the
plant the law flies, not only on its command, so the sim's attitude-loop-alone runs keep the free
vehicle's knobs and the rig has its own); plug-ins
(controller/plugins.py) fly behind the bench's output guard.
"""

from __future__ import annotations

import dataclasses
import inspect
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller import plugins
from controller.cascade import CascadeController, check_build
from controller.gains import CascadeLimits
from controller.interface import Capability, NominalModel
from controller.laws import LAWS
from controller.plugins import Declaration, PluginError, PluginLaw
from controller.tuning import TUNED_PATH
from specs import check_ranges

#: What :func:`make_controller` returns: a built-in law or a guarded plug-in.
Law = CascadeController | PluginLaw


class UnknownControllerError(KeyError):
    """No law of that name; the message lists the valid names."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class GainsError(ValueError):
    """A gains table does not fit the law's gains record (``key`` names the gain)."""

    def __init__(self, key: str, problem: str) -> None:
        self.key = key
        self.problem = problem
        super().__init__(f"gain '{key}': {problem}")


@dataclass(frozen=True, slots=True)
class Entry:
    cls: type[Any]
    description: str
    source: str
    gains_origin: str  # "seed §4", "PX4 defaults", "tuned per target (tuned_gains.toml)", "plug-in defaults"
    name: str = ""
    supports: frozenset[Capability] = frozenset()
    gains_type: type[Any] = object
    #: "built-in", "entry point NAME = module:Class (dist VERSION)" or "file /abs/law.py:Class".
    origin: str = "built-in"
    #: What resolves this law in another process (``--controller`` of the nodes of ``bench up``).
    spec: str = ""
    #: One instance steps N vehicles (built-in laws: always; plug-ins: their ``batched``).
    batched: bool = True
    #: Knob -> (low, high) of the tuning procedure; None = not tunable.
    tuning_space: dict[str, tuple[float, float]] | None = None
    plugin: Declaration | None = None


def _builtin(c: type[CascadeController]) -> Entry:
    return Entry(
        c, c.description, c.source, c.gains_origin, c.name, c.supports, c.gains_type, "built-in", c.name,
        True, c.tuning_space,
    )  # fmt: skip


def _plugin_entry(d: Declaration) -> Entry:
    return Entry(
        d.cls, d.description, d.source, "plug-in defaults", d.name, d.supports, d.gains_type, d.origin,
        d.spec, d.batched, d.tuning_space or None, d,
    )  # fmt: skip


CONTROLLERS: dict[str, Entry] = {c.name: _builtin(c) for c in LAWS}

#: Built-in laws whose default gains come from the one tuning procedure (they declare a ``tuning_space``).
TUNABLE: tuple[str, ...] = tuple(c.name for c in LAWS if c.tuning_space is not None and not c.tuned_as)

#: The target whose tuned knobs a law flies when none is named (the simulated free vehicle).
DEFAULT_TUNED_FOR = "sim"


#: Plug-ins loaded in this process, by label (a file's law is found again by its label).
_LOADED: dict[str, Entry] = {}


def resolve(spec: str) -> Entry:
    """The law ``spec`` names: a built-in name, an installed entry point's name, a label loaded
    before in this process, or ``path/to/law.py:ClassName``.

    Raises
    ------
    UnknownControllerError
        No law of that name (a ``KeyError``; the message lists the known names).
    PluginError
        The plug-in does not load, does not declare what it must, or its label is taken.
    """
    if spec in CONTROLLERS:
        return CONTROLLERS[spec]
    if spec in _LOADED:
        return _LOADED[spec]
    if plugins.is_file_spec(spec):
        return _register(plugins.load_file(spec))
    for ep in plugins.installed():
        if ep.name == spec:
            return _register(plugins.load_entry_point(ep))
    known = sorted({*CONTROLLERS, *_LOADED, *(ep.name for ep in plugins.installed())})
    raise UnknownControllerError(
        f"unknown controller {spec!r}; known: {', '.join(known)} (or a file: path/to/law.py:ClassName)"
    )


def register_class(cls: type[Any]) -> Entry:
    """A plug-in class handed over directly (a user's test: ``bench_run(scenario, MyLaw)``); it is
    known by its label from then on, and other processes load it from the file that defines it.

    Raises
    ------
    PluginError
        As :func:`resolve`.
    """
    try:
        spec = f"{Path(inspect.getfile(cls)).resolve()}:{cls.__name__}"
    except (TypeError, OSError):
        spec = f"{cls.__module__}:{cls.__qualname__}"
    return _register(plugins.declaration(cls, f"class {cls.__module__}.{cls.__qualname__}", spec))


def _register(d: Declaration) -> Entry:
    if d.name in CONTROLLERS:
        raise PluginError(f"{d.origin}: name {d.name!r} is a built-in law's; give the class another `name`")
    old = _LOADED.get(d.name)
    if old is not None and old.spec != d.spec:
        raise PluginError(
            f"{d.origin}: name {d.name!r} is taken by {old.origin}; give the class another `name`"
        )
    _LOADED[d.name] = old or _plugin_entry(d)
    return _LOADED[d.name]


def flyable(
    spec: str, capability: Capability, gains: Mapping[str, Any], tuned_for: str = DEFAULT_TUNED_FOR
) -> Entry:
    """The law ``spec`` names, checked to produce what ``capability`` needs and to take ``gains``.

    Raises
    ------
    UnknownControllerError, PluginError
        As :func:`resolve`.
    UnsupportedCapabilityError
        The law does not produce the commands of ``capability``.
    GainsError
        ``gains`` has a gain the law does not have, or one of the wrong type or range.
    """
    entry = resolve(spec)
    check_build(entry.name, entry.supports, capability, 1)
    if gains:
        gains_record(entry.name, gains, tuned_for)
    return entry


def available() -> list[Entry | PluginError]:
    """Every built-in law, then every installed plug-in (a plug-in that fails to load is listed as
    its :class:`PluginError`), then the file plug-ins loaded in this process."""
    out: list[Entry | PluginError] = list(CONTROLLERS.values())
    seen = set(CONTROLLERS)
    for ep in plugins.installed():
        try:
            e = resolve(ep.name)
        except PluginError as exc:
            out.append(exc)
            continue
        out.append(e)
        seen.add(e.name)
    out += [e for n, e in _LOADED.items() if n not in seen]
    return out


def space_of(name: str) -> dict[str, tuple[float, float]]:
    """Knob -> (low, high) log-uniform range of law ``name``.

    Raises
    ------
    KeyError
        ``name`` is not tunable.
    """
    entry = resolve(name)
    if entry.tuning_space is None:
        tunable = ", ".join(TUNABLE)
        raise KeyError(f"{name!r} is not tunable (built-in: {tunable}; a plug-in declares param(..., tune=))")
    return dict(entry.tuning_space)


def base_knobs(name: str) -> dict[str, float]:
    """The knobs at the law's own gains: 1.0 for a built-in law (= the base gains of its module),
    the default gain values for a plug-in (its knobs are gains)."""
    entry = resolve(name)
    space = space_of(name)
    if entry.plugin is None:
        return {k: 1.0 for k in space}
    base = entry.gains_type()
    return {k: float(getattr(base, k)) for k in space}


def gains_from_knobs(name: str, knobs: Mapping[str, float]) -> Any:
    """The gains record of law ``name`` at knob values ``knobs`` (the keys of :func:`space_of`).

    Raises
    ------
    KeyError
        ``name`` is not tunable, or a knob is missing.
    """
    space_of(name)
    entry = resolve(name)
    if entry.plugin is not None:
        return plugins.knob_gains(entry.plugin, knobs)
    return entry.cls.gains_from_knobs(knobs)


def load_tuned(tuned_for: str = DEFAULT_TUNED_FOR, path: Path = TUNED_PATH) -> dict[str, dict[str, float]]:
    """Knobs per law tuned on target ``tuned_for`` (section ``[<target>.<law>]`` of
    ``tuned_gains.toml``; {} if the file or the section is absent)."""
    if not path.exists():
        return {}
    with path.open("rb") as fh:
        data = tomllib.load(fh).get(tuned_for, {})
    return {
        k: {kk: float(vv) for kk, vv in v.items() if kk in space_of(k)}
        for k, v in data.items()
        if k in TUNABLE
    }


def tuned_key(name: str) -> str:
    """The law whose tuned knobs law ``name`` flies: itself, or the base law of a variant."""
    return getattr(resolve(name).cls, "tuned_as", "") or name


def default_gains(name: str, tuned_for: str = DEFAULT_TUNED_FOR) -> Any:
    """The gains a law flies target ``tuned_for`` with when none are given: where the seed gives
    none, the knobs tuned on that target's tuning scenario (bench/tune.py), else the law's own."""
    entry = resolve(name)
    key = tuned_key(name)
    if key in TUNABLE:
        tuned = load_tuned(tuned_for)
        if key in tuned:
            return gains_from_knobs(name, tuned[key])
    return entry.cls.gains_type()


def gains_record(name: str, table: Mapping[str, Any], tuned_for: str = DEFAULT_TUNED_FOR) -> Any:
    """Law ``name``'s default gains on target ``tuned_for`` with the entries of ``table`` (TOML
    values: numbers, lists, true/false, strings) set, converted to each field's type and checked by
    the record's own declaration (``specs.param`` ranges, ``__post_init__``).

    Raises
    ------
    GainsError
        Naming the gain: unknown, wrong type or length, or out of range.
    """
    base = default_gains(name, tuned_for)
    fields = {f.name: f for f in dataclasses.fields(base)}
    values: dict[str, Any] = {}
    for key, raw in table.items():
        if key not in fields:
            raise GainsError(key, f"{name} has no such gain (gains: {', '.join(sorted(fields))})")
        values[key] = _gain_value(key, getattr(base, key), raw)
    try:
        record = dataclasses.replace(base, **values)
        check_ranges(record)
    except (TypeError, ValueError) as exc:
        key = next((k for k in values if f".{k}=" in str(exc)), next(iter(values), "<record>"))
        raise GainsError(key, str(exc)) from None
    return record


def _gain_value(key: str, default: Any, raw: Any) -> Any:
    """``raw`` as the type of ``default`` (float from an integer, tuple of the same length from a list)."""
    if isinstance(default, bool):
        if not isinstance(raw, bool):
            raise GainsError(key, f"expected true/false, got {raw!r}")
        return raw
    if isinstance(default, int):
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise GainsError(key, f"expected an integer, got {raw!r}")
        return raw
    if isinstance(default, float):
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise GainsError(key, f"expected a number, got {raw!r}")
        return float(raw)
    if isinstance(default, tuple):
        if not isinstance(raw, list | tuple) or len(raw) != len(default):
            raise GainsError(
                key, f"expected a list of {len(default)} values like {list(default)!r}, got {raw!r}"
            )
        return tuple(
            _gain_value(f"{key}[{i}]", d, r) for i, (d, r) in enumerate(zip(default, raw, strict=True))
        )
    if isinstance(default, str):
        if not isinstance(raw, str):
            raise GainsError(key, f"expected a string, got {raw!r}")
        return raw
    if dataclasses.is_dataclass(default):
        if isinstance(raw, type(default)):
            return raw
        if not isinstance(raw, Mapping):
            raise GainsError(key, f"expected a table of {type(default).__name__}, got {raw!r}")
        fields = {f.name for f in dataclasses.fields(default)}
        for k in raw:
            if k not in fields:
                raise GainsError(f"{key}.{k}", f"no such gain (gains of {key}: {', '.join(sorted(fields))})")
        record: Any = default
        return dataclasses.replace(
            record, **{k: _gain_value(f"{key}.{k}", getattr(default, k), v) for k, v in raw.items()}
        )
    raise GainsError(key, f"cannot be set from a gains table ({type(default).__name__})")


def make_controller(
    name: str,
    nominal: NominalModel,
    capability: Capability,
    n: int = 1,
    gains: Any = None,
    *,
    limits: CascadeLimits | None = None,
    held_thrust_n: float | None = None,
    tuned_for: str = DEFAULT_TUNED_FOR,
) -> Law:
    """Build the law ``name`` for ``n`` vehicles.

    Parameters
    ----------
    name : str
        Anything :func:`resolve` takes: built-in name, entry point, label, ``law.py:Class``.
    nominal : NominalModel
        Nominal vehicle (seed Table 1).
    capability : Capability
        Target capability (must be in the law's ``supports``).
    n : int
        Number of vehicles.
    gains : gains record, mapping or None
        A full record, or a mapping of gains applied to the default gains (:func:`gains_record`;
        a bad one -> :class:`GainsError`), or None for the defaults.
    limits, held_thrust_n
        See :class:`controller.cascade.CascadeController`.
    tuned_for : str
        The target (``bus.targets`` name) whose tuned knobs the default gains take.

    Raises
    ------
    UnknownControllerError
        Unknown ``name`` (a ``KeyError``; the message lists the valid names).
    GainsError
        A gain of ``gains`` the law does not have, or of the wrong type or range.
    UnsupportedCapabilityError
        The law does not produce what ``capability`` needs.

    Examples
    --------
    >>> c = make_controller("fnhntsmc", NominalModel(), Capability.TORQUE_THRUST)
    >>> c.name
    'fnhntsmc'
    """
    entry = resolve(name)
    if gains is None:
        g = default_gains(name, tuned_for)
    elif isinstance(gains, Mapping):
        g = gains_record(name, gains, tuned_for)
    else:
        g = gains
    if entry.plugin is not None:
        return PluginLaw(entry.plugin, nominal, capability, g, n, limits=limits, held_thrust_n=held_thrust_n)
    law: CascadeController = entry.cls(nominal, capability, g, n, limits=limits, held_thrust_n=held_thrust_n)
    return law

"""Registry of every control law on the bench (``bench controllers``).

``CONTROLLERS`` maps the registry key to an :class:`Entry` (class, one-line description, source).
:func:`make_controller` builds one; laws without seed gains get the gains of the ONE tuning
procedure (controller/tuning.py) stored in ``controller/tuned_gains.toml``.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.cascade import CascadeController
from controller.gains import CascadeLimits
from controller.interface import Capability, NominalModel
from controller.laws import LAWS
from controller.tuning import TUNED_PATH


class UnknownControllerError(KeyError):
    """No law of that name; the message lists the valid names."""


@dataclass(frozen=True, slots=True)
class Entry:
    cls: type[CascadeController]
    description: str
    source: str
    gains_origin: str  # "seed §4", "PX4 defaults", "tuned (tuned_gains.toml)"


CONTROLLERS: dict[str, Entry] = {c.name: Entry(c, c.description, c.source, c.gains_origin) for c in LAWS}

#: Laws whose default gains come from the one tuning procedure (they declare a ``tuning_space``).
TUNABLE: tuple[str, ...] = tuple(c.name for c in LAWS if c.tuning_space is not None)


def space_of(name: str) -> dict[str, tuple[float, float]]:
    """Knob -> (low, high) log-uniform range of law ``name``.

    Raises
    ------
    KeyError
        ``name`` is not tunable.
    """
    space = CONTROLLERS[name].cls.tuning_space if name in CONTROLLERS else None
    if space is None:
        raise KeyError(f"{name!r} is not tunable; tunable: {', '.join(TUNABLE)}")
    return dict(space)


def base_knobs(name: str) -> dict[str, float]:
    """All knobs of law ``name`` at 1.0 (= the base gains of its module)."""
    return {k: 1.0 for k in space_of(name)}


def gains_from_knobs(name: str, knobs: Mapping[str, float]) -> Any:
    """The gains record of law ``name`` at knob values ``knobs`` (the keys of :func:`space_of`).

    Raises
    ------
    KeyError
        ``name`` is not tunable, or a knob is missing.
    """
    space_of(name)
    return CONTROLLERS[name].cls.gains_from_knobs(knobs)


def load_tuned(path: Path = TUNED_PATH) -> dict[str, dict[str, float]]:
    """Knobs per law from ``tuned_gains.toml`` ({} if the file is absent)."""
    if not path.exists():
        return {}
    with path.open("rb") as fh:
        data = tomllib.load(fh)
    return {
        k: {kk: float(vv) for kk, vv in v.items() if kk in space_of(k)}
        for k, v in data.items()
        if k in TUNABLE
    }


def default_gains(name: str) -> Any:
    """The gains a law runs with when none are given (tuned where the seed gives none)."""
    entry = _entry(name)
    if name in TUNABLE:
        tuned = load_tuned()
        if name in tuned:
            return gains_from_knobs(name, tuned[name])
    return entry.cls.gains_type()


def _entry(name: str) -> Entry:
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise UnknownControllerError(
            f"unknown controller {name!r}; valid: {', '.join(sorted(CONTROLLERS))}"
        ) from None


def make_controller(
    name: str,
    nominal: NominalModel,
    capability: Capability,
    n: int = 1,
    gains: Any = None,
    *,
    limits: CascadeLimits | None = None,
    held_thrust_n: float | None = None,
) -> CascadeController:
    """Build the law ``name`` for ``n`` vehicles.

    Parameters
    ----------
    name : str
        Registry key (see ``CONTROLLERS``).
    nominal : NominalModel
        Nominal vehicle (seed Table 1).
    capability : Capability
        Target capability (must be in the law's ``supports``).
    n : int
        Number of vehicles.
    gains : gains record, mapping or None
        A full record, or a mapping of field overrides applied to the default gains
        (unknown field -> ``TypeError``), or None for the defaults.
    limits, held_thrust_n
        See :class:`controller.cascade.CascadeController`.

    Raises
    ------
    UnknownControllerError
        Unknown ``name`` (a ``KeyError``; the message lists the valid names).
    TypeError
        Unknown gain keyword.

    Examples
    --------
    >>> c = make_controller("fnhntsmc", NominalModel(), Capability.TORQUE_THRUST)
    >>> c.name
    'fnhntsmc'
    """
    entry = _entry(name)
    if gains is None:
        g = default_gains(name)
    elif isinstance(gains, Mapping):
        base = default_gains(name)
        names = {f.name for f in dataclasses.fields(base)}
        unknown = set(gains) - names
        if unknown:
            raise TypeError(f"{name}: unknown gain keyword(s) {sorted(unknown)}; valid: {sorted(names)}")
        g = dataclasses.replace(base, **dict(gains))
    else:
        g = gains
    return entry.cls(nominal, capability, g, n, limits=limits, held_thrust_n=held_thrust_n)

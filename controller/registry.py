"""Registry of every control law on the bench (``bench controllers``).

``CONTROLLERS`` maps the registry key to an :class:`Entry` (class, one-line description, source).
:func:`make_controller` builds one; laws without seed gains get the gains of the ONE tuning
procedure (controller/tuning.py) stored in ``controller/tuned_gains.toml``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from controller.cascade import (
    CascadeController,
    CntsmcCtc,
    FiniteTime,
    Fnhntsmc,
    Ibsmc,
    Pid,
    Ranftsmc,
    Rbssmc,
)
from controller.gains import CascadeLimits
from controller.interface import Capability, NominalModel
from controller.tuning import TUNABLE, gains_from_knobs, load_tuned


class UnknownControllerError(KeyError):
    """No law of that name; the message lists the valid names."""


@dataclass(frozen=True, slots=True)
class Entry:
    cls: type[CascadeController]
    description: str
    source: str
    gains_origin: str  # "seed §4", "PX4 defaults", "tuned (tuned_gains.toml)"


CONTROLLERS: dict[str, Entry] = {
    c.name: Entry(c, c.description, c.source, origin)
    for c, origin in (
        (Fnhntsmc, "seed §4; attitude EFESO (not in the seed) tuned (tuned_gains.toml); position kbar = k"),
        (FiniteTime, "seed §4 k1, k2, k^s (same as fnhntsmc)"),
        (Pid, "PX4 v1.14 defaults"),
        (Ibsmc, "tuned (tuned_gains.toml)"),
        (CntsmcCtc, "tuned (tuned_gains.toml)"),
        (Ranftsmc, "tuned (tuned_gains.toml)"),
        (Rbssmc, "tuned (tuned_gains.toml)"),
    )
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

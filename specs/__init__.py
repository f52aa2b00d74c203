"""How every parameter of the bench is declared: once, with type, unit, range, default, source, doc.

:func:`param` is the one field helper. Scenario keys (``scenarios/model.py``), the plant's
physical parameters (``plant/params.py``) and the disturbance configs (``plant/disturbances/``)
declare their fields with it; the scenario loader, :func:`check_ranges` and the generated key
reference (``docs/scenarios.md``) all read the same metadata. The constants that several layers
share live here too: seed Table 1 (:mod:`specs.seed`) and PX4's hover thrust (:mod:`specs.px4`).
Pure standard library; the bottom layer with ``bus``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import MISSING
from typing import Any


def param(
    default: Any = MISSING,
    *,
    doc: str,
    unit: str = "",
    min: float | None = None,  # noqa: A002 - reads naturally in declarations
    max: float | None = None,  # noqa: A002
    source: str = "",
    open_min: bool = False,
    open_max: bool = False,
    default_factory: Any = MISSING,
    tune: tuple[float, float] | None = None,
) -> Any:
    """Declare a dataclass field with its documentation, unit, range and source.

    The range is ``[min, max]``; ``open_min`` / ``open_max`` exclude an end (a gain that must be
    strictly positive: ``min=0, open_min=True``). ``source`` names the seed equation / table, a
    reference, or says "bench choice". ``tune=(low, high)`` makes a scalar gain a knob of the one
    tuning procedure (``bench tune``), searched log-uniformly in ``[low, high]`` (``0 < low < high``,
    in the field's unit); a plug-in law's gains declare their knobs this way (docs/plugins.md).

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Arm:
    ...     length_m: float = param(0.225, doc="centre to rotor", unit="m", min=0.02, max=2.0,
    ...                             source="seed Table 1")
    >>> check_ranges(Arm(0.3))
    """
    if tune is not None:
        lo_t, hi_t = (float(v) for v in tune)
        if not (0.0 < lo_t < hi_t and math.isfinite(hi_t)):
            raise ValueError(f"tune={tune!r}: a log-uniform range needs 0 < low < high")
        tune = (lo_t, hi_t)
    md = {
        "doc": doc,
        "tune": tune,
        "unit": unit,
        "min": min,
        "max": max,
        "source": source,
        "open_min": open_min,
        "open_max": open_max,
    }
    if default_factory is not MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=md)
    return dataclasses.field(default=default, metadata=md)


def check_ranges(obj: Any) -> None:
    """Every numeric :func:`param` field of dataclass ``obj`` (scalar or tuple) is finite and in range.

    Raises
    ------
    ValueError
        Naming ``Owner.field=value``, the admissible range and the unit.
    """
    owner = type(obj).__name__
    for f in dataclasses.fields(obj):
        lo, hi = f.metadata.get("min"), f.metadata.get("max")
        if lo is None and hi is None:
            continue
        value = getattr(obj, f.name)
        if value is None:
            continue
        values = value if isinstance(value, tuple) else (value,)
        unit = f.metadata.get("unit", "")
        for v in values:
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(float(v)):
                raise ValueError(f"{owner}.{f.name}={value!r}: not a finite number [{unit}]")
            if not in_range(float(v), f.metadata):
                where = f"{range_text(f.metadata)} {unit}".rstrip()
                raise ValueError(f"{owner}.{f.name}={value!r} outside the admissible range {where}")


def in_range(x: float, md: Any) -> bool:
    """``x`` lies in the range of a field's metadata (open or closed ends; no range: True)."""
    lo, hi = md.get("min"), md.get("max")
    below = lo is not None and (x <= lo if md.get("open_min") else x < lo)
    above = hi is not None and (x >= hi if md.get("open_max") else x > hi)
    return not (below or above)


def range_text(md: Any) -> str:
    """``[lo, hi]``, ``(0, inf)`` etc. of a field's metadata ("" when it has no range)."""
    lo, hi = md.get("min"), md.get("max")
    if lo is None and hi is None:
        return ""
    left = "(" if lo is None or md.get("open_min") else "["
    right = ")" if hi is None or md.get("open_max") else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"{left}{lo_s}, {hi_s}{right}"


def shared_with(cls: Any, name: str) -> Any:
    """The field ``cls.name`` declared again in another record: the same default, unit, range, source
    and doc (one law reusing another's parameter does not declare it a second time).

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class A:
    ...     gamma: float = param(0.75, doc="exponent", min=0, max=1, source="seed §4")
    >>> @dataclass(frozen=True)
    ... class B:
    ...     gamma: float = shared_with(A, "gamma")
    >>> B().gamma, dataclasses.fields(B)[0].metadata["source"]
    (0.75, 'seed §4')
    """
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return dataclasses.field(default=f.default, default_factory=f.default_factory, metadata=f.metadata)


def override_of(cls: Any, name: str) -> Any:
    """An optional field overriding ``cls.name``: default None, and the unit, range, source and doc
    of the original declaration (so an override is not a second declaration of the parameter).

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class P:
    ...     mass_kg: float = param(1.8, doc="total mass", unit="kg", min=0.05, max=100)
    >>> @dataclass(frozen=True)
    ... class Overrides:
    ...     mass_kg: float | None = override_of(P, "mass_kg")
    >>> Overrides().mass_kg is None
    True
    """
    md = next(f.metadata for f in dataclasses.fields(cls) if f.name == name)
    return param(
        None,
        doc=f"override of {cls.__name__}.{name}: {md['doc']} (none: keep)",
        unit=md.get("unit", ""),
        min=md.get("min"),
        max=md.get("max"),
        source=md.get("source", ""),
        open_min=bool(md.get("open_min")),
        open_max=bool(md.get("open_max")),
    )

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
    default_factory: Any = MISSING,
) -> Any:
    """Declare a dataclass field with its documentation, unit, inclusive range and source.

    ``source`` names the seed equation / table, a reference, or says "bench choice".

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Arm:
    ...     length_m: float = param(0.225, doc="centre to rotor", unit="m", min=0.02, max=2.0,
    ...                             source="seed Table 1")
    >>> check_ranges(Arm(0.3))
    """
    md = {"doc": doc, "unit": unit, "min": min, "max": max, "source": source}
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
            if (lo is not None and float(v) < lo) or (hi is not None and float(v) > hi):
                lo_s = "-inf" if lo is None else f"{lo:g}"
                hi_s = "inf" if hi is None else f"{hi:g}"
                where = f"[{lo_s}, {hi_s}] {unit}".rstrip()
                raise ValueError(f"{owner}.{f.name}={value!r} outside the admissible range {where}")

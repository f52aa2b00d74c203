"""Fly a scenario from a test: what a controller author asserts on in their own repository.

:func:`fly_scenario` is the ``bench_run`` fixture of the pytest plug-in (``bench.pytest_plugin``,
registered under ``pytest11``, so any environment with this package installed has it):

    def test_my_law_hovers(bench_run):
        flight = bench_run("hover_smoke", MyLaw, duration_s=10.0, gains={"kp_xy": 1.5})
        assert flight.completed
        assert flight.metrics["z"].rmse < 0.2

It is ``bench run`` in-process (lockstep, the simulated plant or the rig / flight models), with
the same scenario checks: a bad key or gain raises :class:`scenarios.schema.SchemaError` or
:class:`bench.output.UsageError` naming it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from bench.output import UsageError, controller_name
from metrics.accumulate import AXES
from scenarios.model import load_scenario
from sides.runner import RunOutcome, run


@dataclass(frozen=True, slots=True)
class AxisMetrics:
    """The paper-style metrics of one axis (docs/results.md); NaN where undefined."""

    ise: float
    rmse: float
    iadu: float
    settling_time: float


@dataclass(frozen=True, slots=True)
class Flight:
    """One flown scenario: how it ended and its metrics per axis (x y z phi theta psi)."""

    exit_reason: str
    metrics: dict[str, AxisMetrics]
    outcome: RunOutcome

    @property
    def completed(self) -> bool:
        return self.exit_reason == "completed"


def fly_scenario(
    scenario: str,
    controller: str | type[Any],
    *,
    gains: Mapping[str, Any] | None = None,
    gains_file: str | None = None,
    seed: int | None = None,
    **overrides: Any,
) -> Flight:
    """Fly ``scenario`` (a shipped name or a .toml path) with ``controller`` in this process.

    Parameters
    ----------
    scenario : str
        Shipped scenario name or path.
    controller : str or class
        A built-in or installed law's name, ``law.py:Class``, or the plug-in class itself.
    gains : mapping, optional
        Gains that differ from the law's defaults (as ``--set gains.NAME=VALUE``).
    gains_file : str, optional
        A gains TOML file (as ``--gains``).
    seed : int, optional
        The scenario's random seed.
    **overrides
        Scenario keys, ``__`` for a dot: ``duration_s=10``, ``rates__controller_hz=250``.

    Raises
    ------
    SchemaError, UsageError
        A bad scenario key, an unknown law, a law that cannot fly this target, a bad gain.
    """
    # lazy: the registry compiles the law kernels (~0.5 s); importing this module stays light
    from controller.registry import register_class

    sets = [f"{k.replace('__', '.')}={_toml(v)}" for k, v in overrides.items()]
    sets += [f"gains.{k}={_toml(v)}" for k, v in (gains or {}).items()]
    if seed is not None:
        sets.append(f"seed={seed}")
    sc = load_scenario(scenario, sets, gains_file)
    spec = register_class(controller).name if isinstance(controller, type) else controller
    args = _Args(scenario, gains_file, sets)
    name = controller_name(spec, sc, args)  # type: ignore[arg-type]  # the fields it reads
    out = run(sc, name, record=False)
    m = out.metrics
    metrics = {
        ax: AxisMetrics(*(float(m[k][0, j]) for k in ("ise", "rmse", "iadu", "settling_time")))
        for j, ax in enumerate(AXES)
    }
    return Flight(out.exit_reasons[0], metrics, out)


@dataclass(frozen=True, slots=True)
class _Args:
    scenario: str
    gains: str | None
    overrides: list[str]


def _toml(v: Any) -> str:
    """A Python value as a TOML value (JSON's numbers, strings, true/false and arrays are TOML's)."""
    return json.dumps(list(v) if isinstance(v, tuple) else v, allow_nan=False)


__all__ = ["AxisMetrics", "Flight", "UsageError", "fly_scenario"]

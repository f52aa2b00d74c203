"""What every bench command shares: exit codes, usage errors, JSON and text output of a run, and the
scenario / controller named on the command line. Imported by ``cli``, ``commands`` and ``up`` alike,
so none of them imports another for these."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

import numpy as np

from metrics.accumulate import AXES
from scenarios.model import Scenario, load_scenario, scenario_path

if TYPE_CHECKING:
    from sides.runner import RunOutcome

EXIT_OK, EXIT_BAD_RUN, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


class UsageError(Exception):
    """Bad command-line input that the schema does not cover (exit code 2)."""


def emit_json(obj: Any) -> None:
    print(json.dumps(obj, indent=None, allow_nan=False, default=_json_default))


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario named by ``args.scenario`` with ``--overlay``, ``--gains``, ``--set`` and ``--seed``."""
    overrides = list(args.overrides)
    if getattr(args, "seed", None) is not None:
        overrides.append(f"seed={args.seed}")
    return load_scenario(
        args.scenario, overrides, getattr(args, "gains", None), getattr(args, "overlays", ())
    )


def controller_name(
    name: str, scenario: Scenario, args: argparse.Namespace, where: str = "--controller"
) -> str:
    """The label of the law ``name`` names (a built-in or installed name, or ``law.py:Class``, which
    is loaded here and known by its label from then on), after checking that it produces the
    commands the scenario's target needs and that the scenario's gains fit its gains record.

    Raises
    ------
    UsageError
        Saying where the name came from (``where``: the flag, or the scenario file and key) and
        what is wrong: unknown (the known ones listed), a plug-in that does not load, a target it
        cannot fly, or a gain it does not have.
    """
    # lazy: the registry compiles the law kernels (numba, ~0.5 s); `bench --help` never needs it
    from controller.cascade import UnsupportedCapabilityError
    from controller.interface import Capability
    from controller.plugins import PluginError
    from controller.registry import GainsError, UnknownControllerError, flyable

    try:
        entry = flyable(name, Capability(scenario.capability), scenario.gains, scenario.target)
    except (UnknownControllerError, PluginError) as exc:
        raise UsageError(f"{where}: {exc}") from None
    except UnsupportedCapabilityError as exc:
        raise UsageError(f"{where}: {exc} (scenario '{scenario.name}', target '{scenario.target}')") from None
    except GainsError as exc:
        raise UsageError(f"{gains_sources(args)}: key 'gains.{exc.key}': {exc.problem}") from None
    return entry.name


def law_spec(name: str) -> str:
    """What loads the law labelled ``name`` in another process (a plug-in file's absolute path)."""
    from controller.registry import resolve  # lazy: the registry compiles the law kernels

    return resolve(name).spec


def gains_sources(args: argparse.Namespace) -> str:
    """Where a run's gains come from: the scenario file, ``--gains FILE``, ``--set gains.*``."""
    out = [str(scenario_path(args.scenario))]
    if getattr(args, "gains", None):
        out.append(f"--gains {args.gains}")
    if any(o.startswith("gains.") for o in args.overrides):
        out.append("--set gains.*")
    return " / ".join(out)


def controller_from_args(args: argparse.Namespace, scenario: Scenario) -> str:
    """``--controller`` if given, else the scenario's ``controller`` key; checked by
    :func:`controller_name` with the flag or the file and key named in the error."""
    if args.controller:
        return controller_name(args.controller, scenario, args)
    where = f"{scenario_path(args.scenario)}: key 'controller'"
    return controller_name(scenario.controller, scenario, args, where)


def controllers_from_args(args: argparse.Namespace, scenario: Scenario) -> list[str]:
    """``--controllers a,b`` if given, else the scenario's ``controllers`` key (each checked)."""
    if args.controllers:
        return [
            controller_name(c.strip(), scenario, args, "--controllers") for c in args.controllers.split(",")
        ]
    where = f"{scenario_path(args.scenario)}: key 'controllers'"
    return [controller_name(c, scenario, args, where) for c in scenario.controllers]


def outcome_json(o: RunOutcome, recording: dict[str, str] | None) -> dict[str, Any]:
    """The documented `bench run --json` object (README: "JSON output")."""
    return {
        "scenario": o.scenario.name,
        "controller": o.controller,
        "seed": o.scenario.seed,
        "target": o.scenario.target,
        "exit_reason": o.exit_reasons[0],
        "metrics": o.metrics_for(0),
        "recording": recording or {},
        "sim_s": round(o.sim_s, 6),
        "wall_s": round(o.wall_s, 3),
        "rejected_commands": o.rejected_commands,
        "tilt_limited_s": None if o.tilt_limited_s is None else round(float(o.tilt_limited_s[0]), 6),
        "events": [{"t_s": e.t_s, "kind": e.kind, "message": e.message} for e in o.events],
    }


def fmt_value(v: float | None, spec: str = ".4g") -> str:
    return "-" if v is None else format(v, spec)


def metric_units(axis: str, rates_mode: bool) -> str:
    """The units of one axis's RMSE, ISE and IADU (and which input the IADU is of: sides/runner.py)."""
    pos = axis in ("x", "y", "z")
    err = "m" if pos else "rad"
    iadu = {
        "x": "pitch set-point [rad]",
        "y": "roll set-point [rad]",
        "z": "thrust [N]",
    }.get(axis, "body-rate set-point [rad/s]" if rates_mode else "torque [N m]")
    return f"{err}; {err}^2 s; {iadu}"


def tilt_limit_note(o: RunOutcome, i: int = 0) -> str:
    """One line when the controller's tilt limit bound during the run ("" when it never did)."""
    if o.tilt_limited_s is None or not o.tilt_limited_s[i] > 0.0:
        return ""
    lim = o.scenario.control_limits.max_tilt_deg
    return (
        f"tilt limit   the controller's {lim:g} deg limit bound for {o.tilt_limited_s[i]:.2f} s of "
        f"{o.sim_s:.2f} s (control_limits.max_tilt_deg): the law did not fly its own demand then"
    )


def print_summary(o: RunOutcome, recording: dict[str, str] | None) -> None:
    s = o.scenario
    print(f"scenario   {s.name}: {s.description}")
    print(f"controller {o.controller}   seed {s.seed}   target {s.target}   exit: {o.exit_reasons[0]}")
    print(
        f"flew {o.sim_s:.2f} s simulated in {o.wall_s:.2f} s wall "
        f"({o.sim_s / max(o.wall_s, 1e-9):.1f}x real time)"
    )
    m = o.metrics_for(0)
    axes = AXES[3:] if s.attitude_only else AXES
    rates = s.capability == "rates_thrust"
    print(f"{'axis':6s} {'RMSE':>10s} {'ISE':>10s} {'IADU':>10s} {'settle':>8s}   units (RMSE; ISE; IADU of)")
    for ax in axes:
        r = m[ax]
        print(
            f"{ax:6s} {fmt_value(r['rmse']):>10s} {fmt_value(r['ise']):>10s} {fmt_value(r['iadu']):>10s} "
            f"{fmt_value(r['settling_time'], '.3f'):>8s}   {metric_units(ax, rates)}"
        )
    print("settle: settling time [s] into the scenario's band ('-': never settled)")
    tilt_note = tilt_limit_note(o)
    if tilt_note:
        print(tilt_note)
    if o.rejected_commands:
        print(f"rejected commands (non-finite / negative thrust, never applied): {o.rejected_commands}")
    for kind, path in (recording or {}).items():
        print(f"recording  {kind}: {path}")

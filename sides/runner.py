"""The lockstep runner: plant steps -> sensors -> controller (zero-order hold) -> plant.

The semantics, shared by ``bench run`` (in-process) and ``bench up`` (Zenoh processes):

* control ticks at ``t_k = k / controller_hz``, ``k = 0 .. K-1`` with ``t_{K-1} <= duration``;
* at tick ``k`` the **plant side** samples its sensors on the current true state and hands a
  measurement to the **controller side**, which returns the command for tick ``k``;
* the plant side validates that command (non-finite rows are replaced by the last valid one and
  counted: they never reach the rotors) and holds it for ``physics_hz / controller_hz`` RK4 steps;
* exit conditions are checked on the true state after each tick.

The two sides are separate objects with no shared state (the controller never sees the truth),
so a node that carries them over Zenoh reproduces this run bit for bit.

In this process, the ticks that need no Python (no disturbance switch, no vehicle to check
exactly, no block to fold) run in one jitted loop over the same kernels, in the same order
(:mod:`sides.fused`); ``fly(..., fuse=False)`` flies every tick through the sides' methods, with
the same bits (tests/test_fused.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from bus.exit import ExitReason
from metrics.accumulate import AXES, MetricAccumulator
from metrics.accumulate import warm_up as warm_up_fold
from metrics.runlog import Event, RunLog
from plant.state import POS, QUAT, RATES, ROTORS, STATE_DIM, VEL
from scenarios.model import Scenario
from sides.block_inputs import BlockInputs
from sides.fused import EXIT, FULL, FusedTicks
from sides.protocol import ControllerSide, PlantSide
from sides.sim import build_sides
from sides.tick_block import LOG3, TickBlock

F = NDArray[np.float64]


@dataclass
class RunOutcome:
    scenario: Scenario
    controller: str
    n: int
    exit_reasons: list[str]  # per vehicle
    exit_times_s: F  # (n,)
    metrics: dict[str, F]  # each (n, 6) over AXES
    sim_s: float
    wall_s: float
    log: RunLog | None = None
    rejected_commands: int = 0
    events: list[Event] = field(default_factory=list)
    #: (n,) simulated time [s] the controller's tilt limit (``control_limits.max_tilt_deg``) bound;
    #: None where it was not measured (runs whose law ran in another process)
    tilt_limited_s: F | None = None

    @property
    def completed(self) -> NDArray[np.bool_]:
        """(n,) True where the vehicle flew to the end of the scenario."""
        return np.asarray([r == ExitReason.COMPLETED.value for r in self.exit_reasons], dtype=bool)

    def metrics_for(self, i: int = 0) -> dict[str, dict[str, float | None]]:
        """Per-axis metrics of vehicle ``i`` as JSON-friendly floats (None for NaN)."""
        out: dict[str, dict[str, float | None]] = {}
        for j, ax in enumerate(AXES):
            out[ax] = {}
            for name, arr in self.metrics.items():
                v = float(arr[i, j])
                out[ax][name] = v if np.isfinite(v) else None
        return out


def warm_up_blocks() -> None:
    """Load (or compile) every jitted kernel :func:`fly` runs at a block of ticks (the errors and
    inputs pass, the metrics' fold) now. A real-time node must not pay for them at its first block
    (tick 256): on an empty JIT cache that compile took the rig past its 0.2 s watchdog."""
    warm_up_fold()
    state = np.zeros((2, 1, STATE_DIM))
    state[..., QUAT.start] = 1.0
    z3 = np.zeros((2, 1, 3))
    BlockInputs(2, 1).compute(
        state, np.zeros((2, 3)), z3, np.zeros((2, 1)), z3, z3, np.ones((2, 1), dtype=bool),
        attitude_only=False, rates_mode=False, max_tilt_rad=0.5,
    )  # fmt: skip


def run(
    scenario: Scenario,
    controller: str | None = None,
    *,
    n: int = 1,
    vary: str | None = None,
    record: bool = True,
) -> RunOutcome:
    """Fly ``scenario`` with ``controller`` for ``n`` vehicles in lockstep, in this process."""
    name = controller or scenario.controller
    plant, ctrl = build_sides(scenario, name, n=n, vary=vary)
    return fly(scenario, name, plant, ctrl, record=record)


def fly(
    scenario: Scenario,
    name: str,
    plant: PlantSide,
    ctrl: ControllerSide,
    *,
    record: bool = True,
    block: int = 256,
    fuse: bool = True,
) -> RunOutcome:
    """Run the lockstep loop. Per-tick work is the measurement, the command and the physics;
    metrics and the log are computed in blocks of ``block`` ticks, vectorised. ``fuse``: fly the
    ticks that need no Python in one jitted loop where it applies (:mod:`sides.fused`; the same
    bits as ``fuse=False``, which flies every tick through the sides' methods)."""
    wall0 = time.perf_counter()
    n = plant.n
    t_ticks = ctrl.t_ticks
    k_total = t_ticks.shape[0]
    acc = MetricAccumulator(
        n, band_frac=scenario.metrics.settling_band, abs_floor=scenario.metrics.settling_abs
    )
    buf = TickBlock(block, n, record)
    rec = LogBuilder(scenario, name, k_total) if record else None
    exit_reason = [ExitReason.COMPLETED.value] * n
    exit_t = np.full(n, t_ticks[-1])
    alive = np.ones(n, dtype=bool)
    metrics_start = scenario.metrics.start_s
    rates_mode = scenario.capability == "rates_thrust"
    k_last = k_total - 1
    tilt_limited = np.zeros(n)
    dt_tick = 1.0 / scenario.rates.controller_hz

    inputs = BlockInputs(block, n)
    max_tilt = scenario.control_limits.max_tilt_rad

    def flush() -> None:
        if buf.size == 0:
            return
        sl = slice(buf.k0, buf.k0 + buf.size)
        b = buf.view()
        active = b["active"].astype(bool, copy=False)
        inputs.compute(
            b["state"], ctrl.ref.position_ned_m[sl], b["euler_sp"], b["thrust"], b["torque"], b["rates_sp"],
            active, attitude_only=ctrl.attitude_only, rates_mode=rates_mode, max_tilt_rad=max_tilt,
        )  # fmt: skip
        if not ctrl.attitude_only:
            tilt_limited[:] += inputs.tilt_count * dt_tick
        k0 = int(np.searchsorted(b["t"], metrics_start - 1e-12))  # the ticks from the metrics' start on
        m = buf.size
        acc.add_block(b["t"][k0:], inputs.e[k0:m], inputs.u[k0:m], active[k0:])
        if rec is not None:
            rec.add_block(sl, b, inputs.euler0[:m], ctrl)
        buf.reset(buf.k0 + buf.size)

    def check_exit(t: float) -> bool:
        """The exit check after the tick at ``t``; True when no vehicle is left."""
        ended = plant.check_exit(t)
        newly = ended.alive_mask_ended & alive
        if np.count_nonzero(newly):  # count_nonzero: ~5x cheaper than .any() on a small mask
            for i in np.flatnonzero(newly):
                exit_reason[i] = ended.reasons[i]
                exit_t[i] = t
            alive[newly] = False
            plant.freeze(newly)
        return not np.count_nonzero(alive)

    # the ticks that need no Python run in one jitted loop (sides/fused.py), the others here
    fused = FusedTicks(plant, ctrl, buf) if fuse and FusedTicks.applies(plant, ctrl) else None
    k = 0
    while k < k_total:
        if fused is not None and 0 < k < k_last:
            k_next, why = fused.run(k, k_last, alive)
            if k_next > k:
                k = k_next
                if why & FULL:
                    flush()
                if why & EXIT and check_exit(float(t_ticks[k - 1])):
                    break
                continue
        t = float(t_ticks[k])
        meas = plant.measure(t)
        cmd = ctrl.step(k, meas)
        buf.add(t, plant.state, cmd, meas, alive)
        info = plant.actuate(t, cmd, advance=k < k_last)
        buf.add_info(info)
        if buf.size == block:
            flush()
        if check_exit(t):
            break
        k += 1
    flush()
    events = plant.events + ctrl.events
    if exit_reason[0] != ExitReason.COMPLETED.value:
        events.append(Event(float(exit_t[0]), "exit", f"vehicle 0: {plant.exit_message(exit_reason[0])}"))
    events.append(Event(float(exit_t[0]), "exit", f"run ended: {exit_reason[0]}"))
    events.sort(key=lambda ev: ev.t_s)
    log = rec.finish(events, exit_reason[0]) if rec is not None else None
    return RunOutcome(
        scenario=scenario,
        controller=name,
        n=n,
        exit_reasons=exit_reason,
        exit_times_s=exit_t,
        metrics=acc.results(),
        sim_s=float(np.max(exit_t)),
        wall_s=time.perf_counter() - wall0,
        log=log,
        rejected_commands=plant.rejected_commands,
        events=events,
        tilt_limited_s=tilt_limited,
    )


class LogBuilder:
    """Pre-allocated per-tick arrays of vehicle 0 -> :class:`RunLog`."""

    def __init__(self, scenario: Scenario, controller: str, k: int) -> None:
        self.scenario, self.controller = scenario, controller
        self.k_used = 0
        names = (
            "position_ned_m velocity_ned_m_s euler_rad body_rates_rad_s ref_position_ned_m ref_euler_rad "
            "euler_sp_rad torque_nm rates_sp_rad_s"
        ).split() + list(LOG3)
        self.a: dict[str, F] = {name: np.full((k, 3), np.nan) for name in names}
        self.a["t_s"] = np.full(k, np.nan)
        self.a["thrust_n"] = np.full(k, np.nan)
        self.a["rotor_speed_rad_s"] = np.full((k, 4), np.nan)
        self.sat = np.zeros(k, dtype=bool)

    def add_block(self, sl: slice, b: dict[str, F], euler0: F, ctrl: ControllerSide) -> None:
        a = self.a
        x = b["state"][:, 0]
        a["t_s"][sl] = b["t"]
        a["position_ned_m"][sl] = x[:, POS]
        a["velocity_ned_m_s"][sl] = x[:, VEL]
        a["euler_rad"][sl] = euler0
        a["body_rates_rad_s"][sl] = x[:, RATES]
        a["rotor_speed_rad_s"][sl] = x[:, ROTORS]
        a["ref_position_ned_m"][sl] = ctrl.ref.position_ned_m[sl]
        a["ref_euler_rad"][sl] = ctrl.ref.euler_rad[sl]
        a["euler_sp_rad"][sl] = b["euler_sp"][:, 0]
        a["thrust_n"][sl] = b["thrust"][:, 0]
        a["torque_nm"][sl] = b["torque"][:, 0]
        a["rates_sp_rad_s"][sl] = b["rates_sp"][:, 0]
        for name in LOG3:
            a[name][sl] = b[name]
        self.sat[sl] = b["sat"]
        self.k_used = sl.stop

    def finish(self, events: list[Event], exit_reason: str) -> RunLog:
        k = self.k_used
        cut = {name: arr[:k] for name, arr in self.a.items()}
        return RunLog(
            scenario=self.scenario.name,
            controller=self.controller,
            seed=self.scenario.seed,
            target=self.scenario.target,
            rotor_saturated=self.sat[:k],
            events=events,
            exit_reason=exit_reason,
            **cut,
        )

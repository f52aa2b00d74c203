"""Many lockstep ticks of an in-process run in one jitted call (issue #17: no per-tick Python).

:func:`sides.runner.fly` steps a run tick by tick through the two sides' Python methods (sensors,
the law, command validation, physics, the exit pre-screen, the block buffers), about 40 us of
interpreter work a tick whatever the batch size. :class:`FusedTicks` runs the same kernels in the
same order inside one jitted loop (:func:`_fly`) for as long as nothing needs Python:

* a disturbance switch (Dryden start, fan on/off, load attached) inside a tick's physics sub-steps,
  whose events and parameter rows :meth:`plant.quadrotor._RigidBodyPlant.step_many` handles;
* a vehicle that the exit pre-screen flags (the exact check and its reasons are Python's);
* a full block of the runner's buffers (the metrics' fold and the log read it);
* the run's first tick (the law's reset) and last one (no physics after it).

The loop hands those ticks back (:class:`sides.runner` flies them as before), so a run gives the
same bits either way (tests/test_fused.py). It applies where the runner's two sides are the
simulated plant and a law of the cascade template, torque-commanded or attitude-only, with or
without the Kalman position pre-filter, below the plant's multi-threaded batch size; anything
else (a plug-in law, the rate-loop autopilot) is flown tick by tick.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from numpy.typing import NDArray

from controller import _kernel as C
from controller.cascade import CascadeController, ControllerInputError
from controller.interface import Capability
from controller.prefilter import commanded_accel, prefilter_step
from metrics.runlog import Event
from plant import _kernels as PK
from plant.exit_screen import _screen, sanitize_inputs, screen_limits
from plant.quadrotor import PARALLEL_MIN_N, _new_info
from plant.sensors import next_sample
from sides.sim import SATURATION_BEGAN, LawControllerSide, SimPlantSide
from sides.tick_block import LOG3, TickBlock

if TYPE_CHECKING:
    from sides.protocol import ControllerSide, PlantSide

F = NDArray[np.float64]

#: Rows of the block's vehicle-0 extras (TickBlock: one per name of LOG3).
_MPOS = LOG3.index("meas_position_ned_m")
_MEUL = LOG3.index("meas_euler_rad")
_MRATES = LOG3.index("meas_body_rates_rad_s")
_SATT = LOG3.index("sliding_attitude")
_SPOS = LOG3.index("sliding_position")
_DATT = LOG3.index("disturbance_est_attitude")
_DPOS = LOG3.index("disturbance_est_position")
_VEST = LOG3.index("velocity_est_ned_m_s")
_WIND = LOG3.index("wind_ned_m_s")
_TPOS = LOG3.index("disturbance_true_position")
_TATT = LOG3.index("disturbance_true_attitude")

#: Why :func:`_fly` returned (bits of its second result).
FULL = 1  # the block buffers are full (flush them)
EXIT = 2  # the pre-screen flagged a vehicle at the last tick flown (check it exactly)
HANDBACK = 4  # the tick returned needs Python: a disturbance switch in its sub-steps
REF_ERROR = 8  # the reference of the tick returned is not finite (its sensors were sampled)


@njit(cache=True)
def _fly(  # type: ignore[no-untyped-def]
    k,
    k_stop,
    t_ticks,
    dt_ctrl,
    srs,
    sc,
    held,
    sched,
    mout,
    mflags,
    rig_meas,
    nan3,
    pf_on,
    pf_aided,
    pf_x,
    pf_P,
    pf_init,
    pf_F,
    pf_Q,
    pf_R,
    pf_fresh,
    pf_acc,
    pf_p,
    pf_v,
    last_thrust,
    mass,
    gravity,
    P,
    S,
    W,
    R,
    rpos,
    rvel,
    racc,
    reul,
    reulr,
    reula,
    cout,
    x,
    u,
    last_u,
    plant_alive,
    Pq,
    dt_phys,
    rig,
    rs,
    ds,
    dc,
    scr,
    steps,
    pcmd,
    b3,
    pflags,
    lo,
    hi,
    lim,
    refpath,
    sus,
    alive,
    bi,
    bt,
    bstate,
    bthrust,
    btorque,
    brates,
    beusp,
    balive,
    log,
    blog,
    bsat,
    counts,
):
    """Ticks ``k .. k_stop - 1`` (each with physics after it) until one needs Python; returns the
    next tick to fly, why it stopped (the flags above, 0: ``k_stop`` reached) and the block's fill.
    ``sched`` = (next x/y sample, next z sample, x/y rate, z rate, eps) of the sensors, updated;
    ``counts`` += (rejected commands, -), ``counts[1]`` = the last tick's safe reactions."""
    n = x.shape[0]
    cap = bt.shape[0]
    nxy, nz = sched[0], sched[1]
    why = 0
    while k < k_stop:
        t = t_ticks[k]
        # the tick's physics sub-steps must all start inside the disturbances' switch-free window
        # (Disturbances.prepare a no-op, one kernel call in step_many: the accumulation of _substeps)
        if not (lo <= t < hi):
            why = HANDBACK
            break
        ts = t + dt_phys
        clean = True
        for _ in range(1, steps):
            if not ts < hi:
                clean = False
                break
            ts = ts + dt_phys
        if not clean:
            why = HANDBACK
            break
        # sensors (Sensors.sample)
        te = t + sched[4]
        fxy = False
        fz = False
        if not (te < nxy and te < nz):
            fxy, nxy = next_sample(t, nxy, sched[2], sched[4])
            fz, nz = next_sample(t, nz, sched[3], sched[4])
        PK.sensor_sample(x, srs, sc, fxy, fz, held, mout, mflags)
        raw = nan3 if rig_meas else mout[0]
        # the pre-filter (LawControllerSide.step), aided by the last command's acceleration
        if pf_on:
            for i in range(n):
                pf_fresh[i, 0] = mflags[1, i]
                pf_fresh[i, 1] = mflags[1, i]
                pf_fresh[i, 2] = mflags[2, i]
            if pf_aided:
                commanded_accel(mout[1], last_thrust, mass, gravity, pf_acc)
            prefilter_step(
                pf_x, pf_P, pf_init, pf_F, pf_Q, pf_R, dt_ctrl, raw, pf_fresh, pf_acc, pf_aided, pf_p, pf_v
            )
            pos = pf_p
            vel = pf_v
        else:
            pos = raw
            vel = nan3
        # the law (CascadeController.step on the tick's reference rows)
        status = C.cascade_step(
            t, dt_ctrl, P, S, pos, vel, mout[1], mout[2], rpos[k : k + 1], rvel[k : k + 1],
            racc[k : k + 1], reul[k : k + 1], reulr[k : k + 1], reula[k : k + 1], cout, W, R,
        )  # fmt: skip
        if status < 0:
            why = REF_ERROR
            break
        counts[1] = status
        for i in range(n):
            last_thrust[i] = cout[i, C.O_THRUST]
        # the runner's block row (TickBlock.add), before the physics
        bt[bi] = t
        for i in range(n):
            for j in range(x.shape[1]):
                bstate[bi, i, j] = x[i, j]
            bthrust[bi, i] = cout[i, C.O_THRUST]
            for j in range(3):
                btorque[bi, i, j] = cout[i, C.O_TAU + j]
                brates[bi, i, j] = cout[i, C.O_RATES + j]
                beusp[bi, i, j] = cout[i, C.O_EUSP + j]
            balive[bi, i] = alive[i]
        if log:
            for j in range(3):
                blog[_MPOS, bi, j] = raw[0, j]
                blog[_MEUL, bi, j] = mout[1, 0, j]
                blog[_MRATES, bi, j] = mout[2, 0, j]
                blog[_SATT, bi, j] = cout[0, C.O_SATT + j]
                blog[_SPOS, bi, j] = cout[0, C.O_SPOS + j]
                blog[_DATT, bi, j] = cout[0, C.O_DATT + j]
                blog[_DPOS, bi, j] = cout[0, C.O_DPOS + j]
                blog[_VEST, bi, j] = cout[0, C.O_VEST + j]
        # the plant's input (SimPlantSide.plant_input) and one control period of physics
        for i in range(n):
            u[i, 0] = cout[i, C.O_THRUST]
            for j in range(3):
                u[i, 1 + j] = cout[i, C.O_TAU + j]
        counts[0] += sanitize_inputs(u, last_u, plant_alive)
        for i in range(n):
            pflags[0, i] = False
            pflags[1, i] = False
        if rig:
            PK.step_serial_rig(x, u, Pq, dt_phys, rs, ds, dc, scr, steps, pcmd, b3, pflags)
        else:
            PK.step_serial(x, u, Pq, dt_phys, rs, ds, dc, scr, steps, pcmd, b3, pflags)
        bsat[bi] = pflags[0, 0]
        if log:
            for j in range(3):
                blog[_WIND, bi, j] = b3[0, 0, j]
                blog[_TPOS, bi, j] = b3[1, 0, j]
                blog[_TATT, bi, j] = b3[2, 0, j]
        bi += 1
        k += 1
        # the exit pre-screen (SimPlantSide.check_exit) on the reference row of the tick
        kr = min(k - 1, refpath.shape[0] - 1)
        _screen(
            x, plant_alive, lim[0], lim[1], lim[2], lim[3], lim[4], lim[5], lim[6], refpath[kr],
            lim[7], lim[8], lim[9], lim[10], sus,
        )  # fmt: skip
        for i in range(n):
            if sus[i]:
                why |= EXIT
                break
        if bi == cap:
            why |= FULL
        if why:
            break
    sched[0] = nxy
    sched[1] = nz
    return k, why, bi


class FusedTicks:
    """The jitted tick loop bound to one run's two sides and block buffers (see the module)."""

    def __init__(self, plant: PlantSide, ctrl: ControllerSide, buf: TickBlock) -> None:
        assert isinstance(plant, SimPlantSide) and isinstance(ctrl, LawControllerSide)
        self.plant, self.ctrl, self.buf = plant, ctrl, buf
        law = ctrl.controller
        assert isinstance(law, CascadeController)
        self.law = law
        n = plant.n
        self._mout = np.empty((3, n, 3))
        self._mflags = np.empty((3, n), dtype=np.bool_)
        self._cout = np.empty((n, C.OW))
        self._pcmd = np.empty((n, 4))
        self._b3 = np.empty((3, n, 3))
        self._pflags = np.zeros((2, n), dtype=np.bool_)
        self._sus = np.zeros(n, dtype=np.bool_)
        self._counts = np.zeros(2, dtype=np.int64)
        self._nan3 = np.full((n, 3), np.nan)  # writable (numba types a read-only array apart)
        pf = ctrl.prefilter
        self._pf = (
            (pf.x, pf.P, pf._initialised, pf.F, pf.Q, pf.R)
            if pf is not None
            else (np.zeros((n, 3, 2)), np.zeros((n, 3, 2, 2)), np.zeros((n, 3), np.bool_), np.eye(2),
                  np.zeros((3, 2, 2)), np.ones(3))
        )  # fmt: skip
        self._pf_on = pf is not None
        self._pf_aided = pf is not None and ctrl.scenario.prefilter.accel_aided
        self._pf_io = (np.zeros((n, 3), np.bool_), np.zeros((n, 3)), np.empty((n, 3)), np.empty((n, 3)))
        self._last_thrust = np.zeros(n)
        s = plant.sensors
        self._sched = np.array([0.0, 0.0, s._rate_xy, s._rate_z, s._eps])
        self._limits = screen_limits(plant.envelope)  # check_exit gives the reference row
        r = ctrl.ref
        self._ref = tuple(
            np.ascontiguousarray(a, dtype=np.float64)
            for a in (
                r.position_ned_m,
                r.velocity_ned_m_s,
                r.acceleration_ned_m_s2,
                r.euler_rad,
                r.euler_rate_rad_s,
                r.euler_accel_rad_s2,
            )
        )
        self._refpath = plant.reference_path.positions

    @staticmethod
    def applies(plant: PlantSide, ctrl: ControllerSide) -> bool:
        """Whether :func:`_fly` reproduces the runner's per-tick path for these two sides."""
        if type(plant) is not SimPlantSide or type(ctrl) is not LawControllerSide:
            return False
        law = ctrl.controller
        return (
            isinstance(law, CascadeController)
            and type(law).step is CascadeController.step
            and plant.autopilot is None
            and ctrl.capability is not Capability.RATES_THRUST
            and plant.n < PARALLEL_MIN_N
            and ctrl.t_ticks.shape[0] == plant.reference_path.positions.shape[0]
        )

    def run(self, k: int, k_stop: int, alive: NDArray[np.bool_]) -> tuple[int, int]:
        """Fly ticks from ``k`` (at most to ``k_stop``, exclusive) into the block buffers; returns the
        next tick and why it stopped (:data:`FULL`, :data:`EXIT`, :data:`HANDBACK`, :data:`REF_ERROR`)."""
        plant, ctrl, buf, law = self.plant, self.ctrl, self.buf, self.law
        sensors, quad = plant.sensors, plant.plant
        dist = quad.disturbances
        lo, hi = (float(v) for v in dist.window)  # a threshold may be an int: one signature
        states = buf.state_buffer(plant.state.shape)
        sched = self._sched
        sched[0], sched[1] = sensors._next_xy, sensors._next_z
        counts = self._counts
        counts[:] = 0
        counts[1] = law.safe_reactions
        bi0 = buf._i
        if self._pf_on:
            assert ctrl._last_thrust is not None  # the first tick (the law's reset) is the runner's
            self._last_thrust[:] = ctrl._last_thrust
        nom = ctrl._nominal
        k_next, why, bi = _fly(  # type: ignore[call-arg]
            k, k_stop, ctrl.t_ticks, ctrl.dt,
            sensors._rs, sensors._c, sensors._held, sched, self._mout, self._mflags, plant.rig, self._nan3,
            self._pf_on, self._pf_aided, *self._pf, *self._pf_io, self._last_thrust, nom.mass_kg,
            nom.gravity_m_s2,
            law._P, law._S, law._W, law._R, *self._ref, self._cout,
            quad.state, plant._u, plant._last_u, plant._alive, quad._P, plant.dt_physics, quad._rig,
            dist.rs, dist.ds, dist.dc, quad._scr, plant.steps_per_tick, self._pcmd, self._b3, self._pflags,
            lo, hi, self._limits, self._refpath, self._sus, alive,
            bi0, buf._t, states, buf._thrust, buf._torque, buf._rates_sp, buf._euler_sp, buf._alive,
            buf.log, buf._log3_all, buf._sat, counts,
        )  # fmt: skip
        sensors._next_xy, sensors._next_z = float(sched[0]), float(sched[1])
        if why & REF_ERROR:
            raise ControllerInputError("reference contains non-finite values")
        if k_next == k:
            return k, why
        buf._i = bi
        plant.rejected_commands += int(counts[0])
        law.safe_reactions = int(counts[1])
        ctrl._last_thrust = self._last_thrust.copy()
        # the saturation events the per-tick path writes (SimPlantSide.actuate), from the block's flags
        prev = bool(plant._saturating[0])
        for j in range(bi0, bi):
            s = bool(buf._sat[j])
            if s and not prev:
                plant.events.append(Event(float(buf._t[j]), "saturation", SATURATION_BEGAN))
            prev = s
        fl = self._pflags
        plant._saturating = fl[0].copy()
        plant.last_info = _new_info(
            fl[0].copy(), self._pcmd.copy(), self._b3[0].copy(), self._b3[1].copy(), self._b3[2].copy(),
            fl[1].copy(), (),
        )  # fmt: skip
        return k_next, why

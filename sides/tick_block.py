"""The runner's buffers of up to one block of ticks (sides/runner.py folds the metrics and the log
from them a block at a time; sides/fused.py writes them from its jitted loop)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller.interface import Command
from plant.quadrotor import StepInfo
from sides.protocol import PlantMeasurement

F = NDArray[np.float64]


TELEMETRY = (
    "sliding_attitude",
    "sliding_position",
    "disturbance_est_attitude",
    "disturbance_est_position",
    "velocity_est_ned_m_s",
)
LOG3 = (
    "meas_position_ned_m",
    "meas_euler_rad",
    "meas_body_rates_rad_s",
    "sliding_attitude",
    "sliding_position",
    "disturbance_est_attitude",
    "disturbance_est_position",
    "velocity_est_ned_m_s",
    "wind_ned_m_s",
    "disturbance_true_position",
    "disturbance_true_attitude",
)


class TickBlock:
    """Up to ``size`` ticks of ``n`` vehicles, written into buffers allocated once (no per-tick list
    of arrays to stack and free per block); :meth:`view` hands out slices of them, which the block's
    consumers copy before :meth:`reset` reuses the buffers. With ``log``, vehicle 0's extras (its
    measurement, the law's telemetry, the plant's disturbances) are copied row by row as they come:
    stacking kept per-tick objects was 17 % of a recorded single flight.
    """

    def __init__(self, size: int, n: int, log: bool) -> None:
        self.cap, self.n, self.log = size, n, log
        self.k0 = 0
        self._i = 0
        self._t = np.empty(size)
        self._state: F | None = None  # (cap, n, state size), allocated at the first tick
        self._thrust = np.empty((size, n))
        self._torque = np.empty((size, n, 3))
        self._rates_sp = np.empty((size, n, 3))
        self._euler_sp = np.empty((size, n, 3))
        self._alive = np.empty((size, n), dtype=bool)
        # vehicle 0's extras, one (size, 3) row block per name of LOG3 (sides/fused.py writes them
        # by index); the saturation flag of every tick (the fused loop's saturation events)
        self._log3_all = np.empty((len(LOG3), size if log else 0, 3))
        self._log3 = {name: self._log3_all[j] for j, name in enumerate(LOG3)} if log else {}
        self._sat = np.empty(size, dtype=bool)

    def state_buffer(self, shape: tuple[int, ...]) -> F:
        """The (cap, n, state size) buffer of the true states, allocated at its first use."""
        if self._state is None:
            self._state = np.empty((self.cap, *shape))
        return self._state

    @property
    def size(self) -> int:
        return self._i

    def add(self, t: float, state: F, cmd: Command, pm: PlantMeasurement, alive: NDArray[np.bool_]) -> None:
        i = self._i
        self._t[i] = t
        self.state_buffer(state.shape)[i] = state  # the plant updates its state in place: this is the copy
        self._thrust[i] = cmd.thrust_n
        self._torque[i] = cmd.torque_nm
        self._rates_sp[i] = cmd.rates_sp_rad_s
        self._euler_sp[i] = cmd.euler_sp_rad
        self._alive[i] = alive
        if self.log:
            lg, m = self._log3, pm.measurement
            lg["meas_position_ned_m"][i] = m.position_ned_m[0]
            lg["meas_euler_rad"][i] = m.euler_rad[0]
            lg["meas_body_rates_rad_s"][i] = m.body_rates_rad_s[0]
            for name in TELEMETRY:
                lg[name][i] = getattr(cmd, name)[0]
        self._i = i + 1

    def add_info(self, info: StepInfo) -> None:
        """The plant's step record of the tick just added (vehicle 0's, when logging)."""
        if self.log:
            i, lg = self._i - 1, self._log3
            lg["wind_ned_m_s"][i] = info.wind_ned_m_s[0]
            lg["disturbance_true_position"][i] = info.disturbance_accel_ned_m_s2[0]
            lg["disturbance_true_attitude"][i] = info.disturbance_ang_accel_rad_s2[0]
            self._sat[i] = info.saturated[0]

    def view(self) -> dict[str, F]:
        k = self._i
        assert self._state is not None
        out: dict[str, F] = {
            "t": self._t[:k],
            "state": self._state[:k],
            "thrust": self._thrust[:k],
            "torque": self._torque[:k],
            "rates_sp": self._rates_sp[:k],
            "euler_sp": self._euler_sp[:k],
            "active": self._alive[:k],
        }
        if self.log:
            out.update({name: a[:k] for name, a in self._log3.items()})
            out["sat"] = self._sat[:k]
        return out

    def reset(self, k0: int) -> None:
        self.k0 = k0
        self._i = 0

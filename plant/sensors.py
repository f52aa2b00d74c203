"""Sensor models of seed Sec. 4.1.2(b): what the controller sees, kept apart from the truth.

* Gyro (every call, i.e. every control step, IMU rate): ``zeta = zeta_true + zeta_mb + N``,
  ``N = N_sd rand()``.
* Position (GPS x, y and barometer/lidar z at their own lower rates, sample-and-hold):
  ``xi = xi_true + rand() xi_e``.
* Euler angles: from the true quaternion plus small zero-mean Gaussian noise. The
  attitude estimator (EKF) of the autopilot is *not* modelled.

The seed's ``rand()`` is uniform on (0, 1), i.e. biased (mean 1/2); ``distribution="seed_uniform"``
implements it as stated, ``"gaussian"`` uses zero-mean unit-variance normals instead.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from plant import _kernels as K
from plant._rng import seed_states, vehicle_generators
from plant.state import STATE_DIM
from specs import check_ranges, param

Vec3 = tuple[float, float, float]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
_F8 = np.dtype(np.float64)


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """The measurement models of seed §4.1.2(b). ``[sensors]`` of a scenario is this record.

    The seed gives the models (b.1 gyro: bias + N_sd rand(); b.2 GPS / barometer: rand() xi_e) but
    no values; the defaults are engineering choices for a MEMS gyro and an M8N GPS with a lidar.
    With ``noise`` off the sensors are ideal (sample-and-hold only) and draw the same variates.
    """

    noise: bool = param(False, doc="add sensor noise and bias (off: ideal sensors, sample-and-hold only)")
    gyro_bias_rad_s: Vec3 = param(
        (0.002, -0.002, 0.001),
        doc="constant gyro bias zeta_mb",
        unit="rad/s",
        min=-1,
        max=1,
        source="seed §4.1.2(b.1) model; value a bench choice (the text gives none)",
    )
    gyro_noise_rad_s: float = param(
        0.005,
        doc="gyro noise level N_sd",
        unit="rad/s",
        min=0,
        max=1,
        source="seed §4.1.2(b.1) model; value a bench choice (the text gives none)",
    )
    position_noise_xy_m: float = param(
        0.05,
        doc="GPS deviation xi_e (x, y)",
        unit="m",
        min=0,
        max=100,
        source="seed §4.1.2(b.2) model; value a bench choice (the text gives none)",
    )
    position_noise_z_m: float = param(
        0.02,
        doc="lidar/baro deviation xi_e (z)",
        unit="m",
        min=0,
        max=100,
        source="seed §4.1.2(b.2) model; value a bench choice (the text gives none)",
    )
    attitude_noise_rad: float = param(
        0.001,
        doc="attitude estimate noise std (zero-mean Gaussian; no estimator modelled)",
        unit="rad",
        min=0,
        max=0.5,
        source="bench choice (the seed lists none)",
    )
    distribution: Literal["seed_uniform", "gaussian"] = param(
        "seed_uniform", doc="seed: N_sd*rand() with rand() uniform on (0,1); or zero-mean Gaussian"
    )

    def __post_init__(self) -> None:
        if len(self.gyro_bias_rad_s) != 3:
            raise ValueError("SensorConfig.gyro_bias_rad_s must have 3 components")
        check_ranges(self)
        if self.distribution not in ("seed_uniform", "gaussian"):
            raise ValueError(
                f"SensorConfig.distribution={self.distribution!r}: expected 'seed_uniform' or 'gaussian'"
            )


@njit(cache=True)
def next_sample(t_s, next_t, rate_hz, eps):  # type: ignore[no-untyped-def]
    """Whether a sensor of ``rate_hz`` whose next sample is due at ``next_t`` samples at ``t_s``
    (``eps`` early counts), and when it is due next: the first call (``next_t`` infinite) samples,
    later ones keep the grid ``next_t + k / rate_hz`` (sample-and-hold between)."""
    if t_s + eps < next_t:
        return False, next_t
    period = 1.0 / rate_hz
    if not math.isfinite(next_t):
        return True, t_s + period
    k = math.floor((t_s + eps - next_t) / period) + 1
    return True, next_t + k * period


@dataclass(frozen=True, slots=True)
class MeasuredState:
    """One sample of the sensors (leading axis N).

    Attributes
    ----------
    position_ned_m : (N, 3)
        Held GPS (x, y) and baro/lidar (z) position [m].
    euler_rad : (N, 3)
        Roll, pitch, yaw [rad] (true + noise; no estimator).
    body_rates_rad_s : (N, 3)
        Gyro p, q, r [rad/s].
    fresh_position : (N,) bool
        A new x, y or z sample arrived at this call.
    fresh_xy, fresh_z : (N,) bool
        Which of the two position sensors sampled at this call.
    """

    position_ned_m: FloatArray
    euler_rad: FloatArray
    body_rates_rad_s: FloatArray
    fresh_position: BoolArray
    fresh_xy: BoolArray
    fresh_z: BoolArray


class Sensors:
    """Gyro, attitude and position sensors of N vehicles with per-vehicle random streams.

    Parameters
    ----------
    cfg : SensorConfig
    n : int
        Number of vehicles.
    rng : numpy.random.Generator or sequence of Generator
        The run's seeded Generator (split per vehicle with ``spawn``) or one per vehicle.
        Every call draws 9 variates per vehicle, whatever sensor is fresh (none with ideal sensors;
        a model whose scale is 0 skips its arithmetic, not its draws).
    position_xy_rate_hz, position_z_rate_hz : float
        GPS and barometer/lidar rates [Hz] (sample-and-hold between samples): the scenario's
        ``rates.position_xy_hz`` / ``rates.position_z_hz``.
    """

    def __init__(
        self,
        cfg: SensorConfig,
        n: int,
        rng: np.random.Generator | Sequence[np.random.Generator],
        *,
        position_xy_rate_hz: float,
        position_z_rate_hz: float,
    ) -> None:
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.cfg = cfg
        self.n = n
        self._rs = seed_states(vehicle_generators(rng, n))
        for name, rate in (
            ("position_xy_rate_hz", position_xy_rate_hz),
            ("position_z_rate_hz", position_z_rate_hz),
        ):
            if not (math.isfinite(rate) and 0.0 < rate <= 1e4):
                raise ValueError(f"Sensors.{name}={rate!r} outside (0, 10000] Hz")
        self._rate_xy, self._rate_z = position_xy_rate_hz, position_z_rate_hz
        on = 1.0 if cfg.noise else 0.0  # ideal sensors: the same draws, scaled to zero
        c = np.zeros(K.NSC)
        c[K.SC_MODE] = 0.0 if cfg.distribution == "seed_uniform" else 1.0
        c[K.SC_BIAS : K.SC_BIAS + 3] = cfg.gyro_bias_rad_s if cfg.noise else (0.0, 0.0, 0.0)
        c[K.SC_GSD] = on * cfg.gyro_noise_rad_s
        c[K.SC_ESD] = on * cfg.attitude_noise_rad
        c[K.SC_EXY] = on * cfg.position_noise_xy_m
        c[K.SC_EZ] = on * cfg.position_noise_z_m
        self._c = c
        self._held = np.full((n, 3), np.nan)
        self._next_xy = -math.inf
        self._next_z = -math.inf
        self._eps = 1e-9
        self._xshape = (n, STATE_DIM)

    def _due(self, t_s: float, next_t: float, rate_hz: float) -> tuple[bool, float]:
        due, nxt = next_sample(t_s, next_t, rate_hz, self._eps)
        return bool(due), float(nxt)

    def sample(self, t_s: float, state: ArrayLike) -> MeasuredState:
        """Measure the true ``state`` (n, 17) at sim time ``t_s`` [s].

        The first call samples every sensor; afterwards x, y refresh at
        ``position_xy_rate_hz`` and z at ``position_z_rate_hz`` (sample-and-hold). Every
        returned array is fresh (never overwritten by a later call).
        """
        if (
            state.__class__ is np.ndarray
            and state.dtype is _F8
            and state.shape == self._xshape
            and state.flags.c_contiguous
        ):
            x: FloatArray = state
        else:
            x = np.ascontiguousarray(state, dtype=np.float64)
            if x.shape != (self.n, STATE_DIM):
                raise ValueError(f"state must have shape ({self.n}, {STATE_DIM}), got {x.shape}")
        if not math.isfinite(t_s):
            raise ValueError(f"t_s={t_s!r} must be finite")
        te = t_s + self._eps
        if te < self._next_xy and te < self._next_z:
            fxy = fz = False  # neither sensor due (most calls)
        else:
            fxy, self._next_xy = self._due(t_s, self._next_xy, self._rate_xy)
            fz, self._next_z = self._due(t_s, self._next_z, self._rate_z)
        out = np.empty((3, self.n, 3))
        flags = np.empty((3, self.n), dtype=np.bool_)
        K.sensor_sample(x, self._rs, self._c, fxy, fz, self._held, out, flags)
        return _new_measured(out[0], out[1], out[2], flags[0], flags[1], flags[2])


_SET_POS, _SET_EUL, _SET_RATES, _SET_FP, _SET_FXY, _SET_FZ = (
    getattr(MeasuredState, f.name).__set__ for f in dataclasses.fields(MeasuredState)
)


def _new_measured(
    pos: FloatArray, eul: FloatArray, rates: FloatArray, fp: BoolArray, fxy: BoolArray, fz: BoolArray
) -> MeasuredState:
    """A :class:`MeasuredState` built without the frozen-dataclass ``__init__`` (one
    ``object.__setattr__`` per field); same fields, same immutability."""
    m: MeasuredState = object.__new__(MeasuredState)
    _SET_POS(m, pos)
    _SET_EUL(m, eul)
    _SET_RATES(m, rates)
    _SET_FP(m, fp)
    _SET_FXY(m, fxy)
    _SET_FZ(m, fz)
    return m

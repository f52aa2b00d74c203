"""External disturbances of the true plant: Dryden turbulence, fan, attached load.

* :class:`DrydenConfig` - continuous Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797
  low-altitude model), the seed's Sec. 4.2(a) wind entering at ``start_s`` (32 s).
  The shaping filters are discretised exactly (zero-order transition + exact discrete
  noise covariance, Van Loan 1978) for the step ``dt``, so the statistics do not depend
  on the step size.
* :class:`FanConfig` - the seed's Sec. 5.1.3.2 industrial fan: a directed wind with a
  first-order spin-up and Gauss-Markov turbulence, switched on/off at given times.
* :class:`LoadConfig` - the seed's Sec. 5.1.3.1 140 g load on the front-left arm,
  attached at a time: it changes mass, inertia and adds a CoG torque (applied by the
  plant, see ``quadrotor.py``).

Wind becomes a force through the seed's ``d = -k_d (v - v_w)^2 sign(v - v_w)`` per NED
axis (``QuadrotorParams.wind_drag_coeff``), evaluated inside the plant's RK4.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from plant import _kernels as K
from plant._rng import seed_states, vehicle_generators

FloatArray = NDArray[np.float64]

_FT = 0.3048  # m per ft
_KT = 0.514444  # m/s per knot


def _finite(name: str, value: float, lo: float, hi: float, unit: str) -> None:
    if not isinstance(value, int | float) or not math.isfinite(float(value)) or not lo <= value <= hi:
        raise ValueError(f"{name}={value!r} outside [{lo:g}, {hi:g}] {unit}")


def dryden_low_altitude(wind_speed_20ft_m_s: float, altitude_m: float) -> tuple[FloatArray, FloatArray]:
    """Low-altitude Dryden intensities and scale lengths (MIL-F-8785C Sec. 3.7.2.3).

    With h in ft clamped to [10, 1000]: ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``,
    ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``.

    Parameters
    ----------
    wind_speed_20ft_m_s : float
        W20, mean wind speed at 20 ft (6.1 m) [m/s]; light 15 kt, moderate 30 kt, severe 45 kt.
    altitude_m : float
        Altitude above ground [m].

    Returns
    -------
    sigma_m_s, scale_length_m : ndarray (3,)
        (longitudinal u, lateral v, vertical w) intensity [m/s] and scale length [m].

    Examples
    --------
    >>> s, L = dryden_low_altitude(7.7, 8.0)
    >>> round(float(s[0]), 2), round(float(L[2]), 1)
    (1.47, 8.0)
    """
    h = min(max(altitude_m / _FT, 10.0), 1000.0)
    base = 0.177 + 0.000823 * h
    sw = 0.1 * wind_speed_20ft_m_s
    su = sw / base**0.4
    lu = h / base**1.2
    return np.array([su, su, sw]), np.array([lu, lu, h]) * _FT


def mean_wind_log_profile(wind_speed_20ft_m_s: float, altitude_m: float, z0_ft: float = 0.15) -> float:
    """Mean wind speed at altitude from W20 (MIL-F-8785C logarithmic profile) [m/s].

    ``u(h) = W20 ln(h / z0) / ln(20 / z0)``, ``z0 = 0.15 ft`` (flight phase C), h >= 3 ft.
    """
    h = max(altitude_m / _FT, 3.0)
    return wind_speed_20ft_m_s * math.log(h / z0_ft) / math.log(20.0 / z0_ft)


@dataclass(frozen=True, slots=True)
class DrydenConfig:
    """Dryden turbulence + mean wind (seed Sec. 4.2(a); defaults give gusts up to ~12 m/s).

    Parameters
    ----------
    start_s : float
        Sim time the vehicle enters the windy area [s]; seed: 32 s. Before it, wind = 0.
    wind_speed_20ft_m_s : float
        W20 [m/s]; default 15 kt (7.7 m/s, "light" in MIL-F-8785C): at 8 m the mean wind
        is 8.1 m/s and sigma_u = 1.47 m/s, so gusts peak near the seed's 12 m/s.
    altitude_m : float
        Altitude at which scale lengths and intensities are evaluated [m]; seed: 8 m
        (reference 8 +/- 2 m). Fixed for the run so the filters are time-invariant.
    mean_wind_ned_m_s : tuple of 3 float, optional
        Mean wind NED [m/s]; default: log-profile speed at ``altitude_m`` toward
        ``mean_wind_toward_deg``.
    mean_wind_toward_deg : float
        Direction the mean wind blows toward, clockwise from north [deg] (default 45).
    sigma_m_s : tuple of 3 float, optional
        Override (sigma_u, sigma_v, sigma_w) [m/s].
    scale_length_m : tuple of 3 float, optional
        Override (L_u, L_v, L_w) [m].
    airspeed_m_s : float, optional
        Convection speed V of the frozen turbulence [m/s]; default |mean wind| (a hovering
        vehicle), at least 0.5 m/s.
    """

    start_s: float = 32.0
    wind_speed_20ft_m_s: float = 15.0 * _KT
    altitude_m: float = 8.0
    mean_wind_ned_m_s: tuple[float, float, float] | None = None
    mean_wind_toward_deg: float = 45.0
    sigma_m_s: tuple[float, float, float] | None = None
    scale_length_m: tuple[float, float, float] | None = None
    airspeed_m_s: float | None = None

    def __post_init__(self) -> None:
        _finite("DrydenConfig.start_s", self.start_s, 0.0, 1e7, "s")
        _finite("DrydenConfig.wind_speed_20ft_m_s", self.wind_speed_20ft_m_s, 0.0, 60.0, "m/s")
        _finite("DrydenConfig.altitude_m", self.altitude_m, 0.0, 1000.0, "m")
        _finite("DrydenConfig.mean_wind_toward_deg", self.mean_wind_toward_deg, -360.0, 360.0, "deg")
        if self.mean_wind_ned_m_s is not None:
            if len(self.mean_wind_ned_m_s) != 3:
                raise ValueError("DrydenConfig.mean_wind_ned_m_s must have 3 components")
            for v in self.mean_wind_ned_m_s:
                _finite("DrydenConfig.mean_wind_ned_m_s", v, -60.0, 60.0, "m/s")
        if self.sigma_m_s is not None:
            if len(self.sigma_m_s) != 3:
                raise ValueError("DrydenConfig.sigma_m_s must have 3 components")
            for v in self.sigma_m_s:
                _finite("DrydenConfig.sigma_m_s", v, 0.0, 30.0, "m/s")
        if self.scale_length_m is not None:
            if len(self.scale_length_m) != 3:
                raise ValueError("DrydenConfig.scale_length_m must have 3 components")
            for v in self.scale_length_m:
                _finite("DrydenConfig.scale_length_m", v, 0.1, 1e4, "m")
        if self.airspeed_m_s is not None:
            _finite("DrydenConfig.airspeed_m_s", self.airspeed_m_s, 0.5, 200.0, "m/s")

    def mean_wind(self) -> FloatArray:
        """Mean wind NED [m/s]."""
        if self.mean_wind_ned_m_s is not None:
            return np.asarray(self.mean_wind_ned_m_s, dtype=np.float64)
        s = mean_wind_log_profile(self.wind_speed_20ft_m_s, self.altitude_m)
        a = math.radians(self.mean_wind_toward_deg)
        return np.array([s * math.cos(a), s * math.sin(a), 0.0])

    def intensities(self) -> tuple[FloatArray, FloatArray]:
        """(sigma (3,), L (3,)) actually used [m/s], [m]."""
        s, L = dryden_low_altitude(self.wind_speed_20ft_m_s, self.altitude_m)
        if self.sigma_m_s is not None:
            s = np.asarray(self.sigma_m_s, dtype=np.float64)
        if self.scale_length_m is not None:
            L = np.asarray(self.scale_length_m, dtype=np.float64)
        return s, L

    def convection_speed(self) -> float:
        """Taylor frozen-turbulence speed V [m/s]."""
        if self.airspeed_m_s is not None:
            return float(self.airspeed_m_s)
        return max(float(np.linalg.norm(self.mean_wind())), 0.5)

    def wind_axes(self) -> FloatArray:
        """(3, 3) columns: longitudinal (along the horizontal mean wind), lateral, down, in NED."""
        m = self.mean_wind()
        hn = math.hypot(float(m[0]), float(m[1]))
        if hn < 1e-9:
            ux, uy = 1.0, 0.0
        else:
            ux, uy = float(m[0]) / hn, float(m[1]) / hn
        return np.array([[ux, -uy, 0.0], [uy, ux, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, slots=True)
class FanConfig:
    """Industrial fan blowing on the vehicle (seed Sec. 5.1.3.2: 140 W, 0.5 m diameter).

    Parameters
    ----------
    speed_m_s : float
        Air speed at the vehicle when fully spun up [m/s]; chosen 5 m/s (0.5 m, 140 W fan
        at ~1.5 m).
    direction_ned : tuple of 3 float
        Direction the air moves, NED (normalised here).
    on_s, off_s : float
        Switch-on / switch-off sim times [s]; seed: on from t = 0.
    spin_up_s : float
        First-order spin-up/-down time constant of the fan [s].
    turbulence_intensity : float
        Turbulence std / mean speed [-] (isotropic, per axis).
    turbulence_time_constant_s : float
        Correlation time of the Gauss-Markov turbulence [s].
    """

    speed_m_s: float = 5.0
    direction_ned: tuple[float, float, float] = (0.0, 1.0, 0.0)
    on_s: float = 0.0
    off_s: float = math.inf
    spin_up_s: float = 1.0
    turbulence_intensity: float = 0.15
    turbulence_time_constant_s: float = 0.3

    def __post_init__(self) -> None:
        _finite("FanConfig.speed_m_s", self.speed_m_s, 0.1, 40.0, "m/s")
        if len(self.direction_ned) != 3 or not all(math.isfinite(v) for v in self.direction_ned):
            raise ValueError(f"FanConfig.direction_ned={self.direction_ned!r}: expected 3 finite numbers")
        if math.hypot(*self.direction_ned) < 1e-6:
            raise ValueError("FanConfig.direction_ned must not be the zero vector")
        _finite("FanConfig.on_s", self.on_s, 0.0, 1e7, "s")
        if not (self.off_s > self.on_s):
            raise ValueError(f"FanConfig.off_s={self.off_s!r} must be > on_s={self.on_s!r}")
        _finite("FanConfig.spin_up_s", self.spin_up_s, 1e-3, 60.0, "s")
        _finite("FanConfig.turbulence_intensity", self.turbulence_intensity, 0.0, 1.0, "-")
        _finite("FanConfig.turbulence_time_constant_s", self.turbulence_time_constant_s, 1e-3, 60.0, "s")


@dataclass(frozen=True, slots=True)
class LoadConfig:
    """A point mass attached to the airframe at a time (seed Sec. 5.1.3.1, Fig. 31).

    Parameters
    ----------
    mass_kg : float
        Load mass [kg]; seed 0.140.
    position_body_m : tuple of 3 float
        Position from the rotor-plane centre, FRD [m]; default under rotor 3, the
        front-left arm tip (l / sqrt(2) forward and left of a DJI-450).
    attach_s : float
        Sim time of attachment [s].
    """

    mass_kg: float = 0.140
    position_body_m: tuple[float, float, float] = field(default=(0.159, -0.159, 0.0))
    attach_s: float = 0.0

    def __post_init__(self) -> None:
        _finite("LoadConfig.mass_kg", self.mass_kg, 0.0, 10.0, "kg")
        if len(self.position_body_m) != 3:
            raise ValueError("LoadConfig.position_body_m must have 3 components")
        for v in self.position_body_m:
            _finite("LoadConfig.position_body_m", v, -2.0, 2.0, "m")
        _finite("LoadConfig.attach_s", self.attach_s, 0.0, 1e7, "s")


def _second_order(T: float, sigma: float, dt: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Exact discretisation of G(s) = K (1 + sqrt3 T s) / (1 + T s)^2, K = sigma sqrt(T).

    Driven by unit-intensity white noise the output has variance sigma^2 and the Dryden
    lateral autocorrelation sigma^2 (1 - tau / (2 T)) exp(-tau / T). Returns (Phi, chol(Qd),
    C, chol(P_inf)).
    """
    A = np.array([[0.0, 1.0], [-1.0 / T**2, -2.0 / T]])
    B = np.array([[0.0], [1.0]])
    C = sigma * math.sqrt(T) / T**2 * np.array([1.0, math.sqrt(3.0) * T])
    # Van Loan: expm([[-A, BB^T], [0, A^T]] dt) = [[., Phi^-1 Qd], [0, Phi^T]]
    M = np.zeros((4, 4))
    M[:2, :2] = -A
    M[:2, 2:] = B @ B.T
    M[2:, 2:] = A.T
    E = scipy.linalg.expm(M * dt)
    phi = E[2:, 2:].T
    qd = phi @ E[:2, 2:]
    qd = 0.5 * (qd + qd.T)
    pinf = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return phi, np.linalg.cholesky(qd), C, np.linalg.cholesky(0.5 * (pinf + pinf.T))


class Disturbances:
    """The run's external disturbances and their random streams (advanced by the plant).

    Parameters
    ----------
    rng : numpy.random.Generator or sequence of Generator, optional
        The run's seeded Generator (split into one stream per vehicle with ``spawn``), or one
        Generator per vehicle. Required when Dryden or the fan is configured.
    dryden : DrydenConfig, optional
    fan : FanConfig, optional
    load : LoadConfig, optional

    Notes
    -----
    The object is bound to a vehicle count by the plant that owns it (``bind``); one
    Disturbances instance serves exactly one plant. Each vehicle draws 5 normals per step
    for Dryden and 3 for the fan when configured, independently of the other vehicles.
    """

    def __init__(
        self,
        rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
        *,
        dryden: DrydenConfig | None = None,
        fan: FanConfig | None = None,
        load: LoadConfig | None = None,
    ) -> None:
        if (dryden is not None or fan is not None) and rng is None:
            raise ValueError("Disturbances: a numpy Generator is required for Dryden or fan turbulence")
        self._rng = rng
        self._dryden = dryden
        self._fan = fan
        self._load = load
        thresholds = [c.start_s for c in (dryden,) if c is not None]
        thresholds += [t for c in (fan,) if c is not None for t in (c.on_s, c.off_s)]
        thresholds += [c.attach_s for c in (load,) if c is not None]
        #: Every switching time: each switch is a function of ``t >= threshold`` only.
        self._thresholds = tuple(sorted(thresholds))
        # [lo, hi): the window of sim times in which nothing switches, around the last
        # prepared time; empty until the first prepare
        self._lo = math.inf
        self._hi = -math.inf
        self.load_on = False
        self.n = 0
        self._dt = -1.0
        self.dc = np.zeros(K.ND)
        self.rs = np.zeros((0, 4), dtype=np.uint64)
        self.ds = np.zeros((0, K.NS))
        self._wind_was_on = False
        self._fan_was_on = False

    @property
    def dryden(self) -> DrydenConfig | None:
        """The Dryden configuration (fixed at construction)."""
        return self._dryden

    @property
    def fan(self) -> FanConfig | None:
        """The fan configuration (fixed at construction)."""
        return self._fan

    @property
    def load(self) -> LoadConfig | None:
        """The load configuration (fixed at construction)."""
        return self._load

    @property
    def valid_until_s(self) -> float:
        """First switching time after the last prepared step start [s] (``inf``: none left).

        Every step starting in ``[t_prepared, valid_until_s)`` sees the same switches, so a plant
        may advance through it without calling :meth:`prepare` again.
        """
        return self._hi

    @property
    def is_bound(self) -> bool:
        return self.n > 0

    def bind(self, n: int) -> None:
        """Create the per-vehicle streams and stationary filter states for ``n`` vehicles."""
        if self.n:
            if n != self.n:
                raise ValueError(f"Disturbances already bound to {self.n} vehicles, not {n}")
            return
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.n = n
        if self._rng is not None:
            self.rs = seed_states(vehicle_generators(self._rng, n))
        else:
            self.rs = np.ones((n, 4), dtype=np.uint64)
        self.ds = np.zeros((n, K.NS))
        self._configure(1e-3)
        K.init_wind_states(self.rs, self.ds, self.dc)

    def _configure(self, dt: float) -> None:
        """(Re)compute the exact discretisation for step ``dt``."""
        self._dt = dt
        dc = self.dc
        if self.dryden is not None:
            cfg = self.dryden
            sig, L = cfg.intensities()
            V = cfg.convection_speed()
            dc[K.D_DRY_EN] = 1.0
            tu = L[0] / V
            a = math.exp(-dt / tu)
            dc[K.D_AU] = a
            dc[K.D_BU] = sig[0] * math.sqrt(max(1.0 - a * a, 0.0))
            dc[K.D_SU0] = sig[0]
            for comp, (phi_i, l_i, c_i, s0_i) in (
                (1, (K.D_PHIV, K.D_LV, K.D_CV, K.D_SV0)),
                (2, (K.D_PHIW, K.D_LW, K.D_CW, K.D_SW0)),
            ):
                phi, lq, c, lp = _second_order(L[comp] / V, float(sig[comp]), dt)
                dc[phi_i : phi_i + 4] = phi.ravel()
                dc[l_i : l_i + 3] = (lq[0, 0], lq[1, 0], lq[1, 1])
                dc[c_i : c_i + 2] = c
                dc[s0_i : s0_i + 3] = (lp[0, 0], lp[1, 0], lp[1, 1])
            dc[K.D_ROT : K.D_ROT + 9] = cfg.wind_axes().ravel()
            dc[K.D_MEAN : K.D_MEAN + 3] = cfg.mean_wind()
        if self.fan is not None:
            f = self.fan
            d = np.asarray(f.direction_ned, dtype=np.float64)
            dc[K.D_FAN_EN] = 1.0
            dc[K.D_FAN_ASPIN] = math.exp(-dt / f.spin_up_s)
            at = math.exp(-dt / f.turbulence_time_constant_s)
            sig_f = f.turbulence_intensity * f.speed_m_s
            dc[K.D_FAN_ATURB] = at
            dc[K.D_FAN_BTURB] = sig_f * math.sqrt(max(1.0 - at * at, 0.0))
            dc[K.D_FAN_DIR : K.D_FAN_DIR + 3] = d / np.linalg.norm(d)
            dc[K.D_FAN_NOM] = f.speed_m_s
            dc[K.D_FAN_SIG] = sig_f

    def prepare(self, t_s: float, dt_s: float) -> list[str]:
        """Set the switches for the step starting at ``t_s``; return new event kinds.

        Also sets :attr:`load_on` (the load is attached at ``t_s``) and :attr:`valid_until_s`.
        """
        if self._lo <= t_s < self._hi and dt_s == self._dt:
            # no switching time since the last call: the switches are already set
            return []
        if not self.n:
            raise RuntimeError("Disturbances.prepare before bind()")
        if dt_s != self._dt:
            self._configure(dt_s)
        if t_s == t_s:
            self._lo = max((th for th in self._thresholds if th <= t_s), default=-math.inf)
            self._hi = min((th for th in self._thresholds if th > t_s), default=math.inf)
        else:  # NaN time: no window, every call takes this path
            self._lo, self._hi = math.inf, -math.inf
        self.load_on = self.load_active(t_s)
        events: list[str] = []
        if self.dryden is not None:
            on = t_s >= self.dryden.start_s
            self.dc[K.D_DRY_ON] = 1.0 if on else 0.0
            if on and not self._wind_was_on:
                events.append("disturbance_on")
            self._wind_was_on = on
        if self.fan is not None:
            on = self.fan.on_s <= t_s < self.fan.off_s
            self.dc[K.D_FAN_TARGET] = self.fan.speed_m_s if on else 0.0
            if on != self._fan_was_on:
                events.append("fan_on" if on else "fan_off")
            self._fan_was_on = on
        return events

    def load_active(self, t_s: float) -> bool:
        """Whether the configured load is attached at ``t_s``."""
        return self.load is not None and t_s >= self.load.attach_s

    def advance(self, t_s: float, dt_s: float) -> FloatArray:
        """Advance the wind alone by one step and return it, (n, 3) NED [m/s].

        For standalone wind studies; a plant owning this object advances it itself, so do
        not call both.
        """
        if dt_s <= 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s={dt_s!r} must be a positive finite step [s]")
        self.prepare(t_s, dt_s)
        out = np.zeros((self.n, K.NO))
        K.wind_only(self.rs, self.ds, self.dc, out)
        return out[:, K.O_WIND : K.O_WIND + 3].copy()

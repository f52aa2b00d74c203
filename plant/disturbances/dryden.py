"""Dryden turbulence + mean wind (MIL-F-8785C / MIL-HDBK-1797 low-altitude model), seed §4.2(a).

The wind enters at ``start_s`` (the seed's 32 s). The shaping filters are discretised exactly
(zero-order transition + exact discrete noise covariance, Van Loan 1978) for the step ``dt``, so
the statistics do not depend on the step size. Wind becomes a force through the seed's
``d = -k_d (v - v_w)^2 sign(v - v_w)`` per NED axis, inside the plant's RK4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant import _kernels as K
from plant.disturbances.base import SEED_REFERENCE_ALTITUDE_M, FloatArray
from specs import check_ranges, param

Vec3 = tuple[float, float, float]
_FT = 0.3048  # m per ft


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
    """Dryden turbulence + mean wind. ``[disturbances.dryden]`` of a scenario is this record."""

    enabled: bool = param(
        False, doc="switch the wind on (the scenario's switch; a plant applies what it gets)"
    )
    start_s: float = param(
        32.0, doc="time the vehicle enters the windy area", unit="s", min=0, max=1e7, source="seed §4.2: 32 s"
    )
    wind_speed_20ft_m_s: float = param(
        7.5,
        doc="wind speed at 20 ft (W20) setting the low-altitude intensities (light: 15 kt = 7.7 m/s)",
        unit="m/s",
        min=0,
        max=60,
        source="MIL-F-8785C §3.7.2.3; bench choice 7.5 m/s (gusts near the seed's 12 m/s at 8 m)",
    )
    mean_wind_ned_m_s: Vec3 | None = param(
        (0.0, 0.0, 0.0),
        doc="steady wind added to the turbulence (none: the log profile at the altitude, toward "
        "mean_wind_toward_deg)",
        unit="m/s",
        min=-60,
        max=60,
        source="bench choice: turbulence only",
    )
    altitude_m: float | None = param(
        None,
        doc="altitude of the intensities and scale lengths (none: the vehicle's initial altitude; "
        "standalone plant: the seed's 8 m)",
        unit="m",
        min=0,
        max=1000,
        source="seed §4.2: 8 +/- 2 m",
    )
    mean_wind_toward_deg: float = param(
        45.0,
        doc="direction the log-profile mean wind blows toward, clockwise from north",
        unit="deg",
        min=-360,
        max=360,
        source="bench choice",
    )
    sigma_m_s: Vec3 | None = param(
        None, doc="override (sigma_u, sigma_v, sigma_w)", unit="m/s", min=0, max=30, source="bench option"
    )
    scale_length_m: Vec3 | None = param(
        None, doc="override (L_u, L_v, L_w)", unit="m", min=0.1, max=1e4, source="bench option"
    )
    airspeed_m_s: float | None = param(
        None,
        doc="convection speed V of the frozen turbulence (none: |mean wind|, at least 0.5 m/s)",
        unit="m/s",
        min=0.5,
        max=200,
        source="Taylor's frozen turbulence",
    )

    def __post_init__(self) -> None:
        for name in ("mean_wind_ned_m_s", "sigma_m_s", "scale_length_m"):
            v = getattr(self, name)
            if v is not None and len(v) != 3:
                raise ValueError(f"DrydenConfig.{name} must have 3 components")
        check_ranges(self)

    @property
    def altitude(self) -> float:
        """The altitude the intensities are evaluated at [m]."""
        return SEED_REFERENCE_ALTITUDE_M if self.altitude_m is None else self.altitude_m

    def mean_wind(self) -> FloatArray:
        """Mean wind NED [m/s]."""
        if self.mean_wind_ned_m_s is not None:
            return np.asarray(self.mean_wind_ned_m_s, dtype=np.float64)
        s = mean_wind_log_profile(self.wind_speed_20ft_m_s, self.altitude)
        a = math.radians(self.mean_wind_toward_deg)
        return np.array([s * math.cos(a), s * math.sin(a), 0.0])

    def intensities(self) -> tuple[FloatArray, FloatArray]:
        """(sigma (3,), L (3,)) actually used [m/s], [m]."""
        s, L = dryden_low_altitude(self.wind_speed_20ft_m_s, self.altitude)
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

    # -- the template (plant/disturbances/base.py)
    def thresholds(self) -> tuple[float, ...]:
        return (self.start_s,)

    def pack(self, dc: FloatArray, dt_s: float) -> None:
        sig, L = self.intensities()
        V = self.convection_speed()
        dc[K.D_DRY_EN] = 1.0
        tu = L[0] / V
        a = math.exp(-dt_s / tu)
        dc[K.D_AU] = a
        dc[K.D_BU] = sig[0] * math.sqrt(max(1.0 - a * a, 0.0))
        dc[K.D_SU0] = sig[0]
        for comp, (phi_i, l_i, c_i, s0_i) in (
            (1, (K.D_PHIV, K.D_LV, K.D_CV, K.D_SV0)),
            (2, (K.D_PHIW, K.D_LW, K.D_CW, K.D_SW0)),
        ):
            phi, lq, c, lp = _second_order(L[comp] / V, float(sig[comp]), dt_s)
            dc[phi_i : phi_i + 4] = phi.ravel()
            dc[l_i : l_i + 3] = (lq[0, 0], lq[1, 0], lq[1, 1])
            dc[c_i : c_i + 2] = c
            dc[s0_i : s0_i + 3] = (lp[0, 0], lp[1, 0], lp[1, 1])
        dc[K.D_ROT : K.D_ROT + 9] = self.wind_axes().ravel()
        dc[K.D_MEAN : K.D_MEAN + 3] = self.mean_wind()

    def switch(self, t_s: float, dc: FloatArray, was_on: bool) -> tuple[bool, list[str]]:
        on = t_s >= self.start_s
        dc[K.D_DRY_ON] = 1.0 if on else 0.0
        return on, (["disturbance_on"] if on and not was_on else [])


def _second_order(T: float, sigma: float, dt: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Exact discretisation of G(s) = K (1 + sqrt3 T s) / (1 + T s)^2, K = sigma sqrt(T).

    Driven by unit-intensity white noise the output has variance sigma^2 and the Dryden
    lateral autocorrelation sigma^2 (1 - tau / (2 T)) exp(-tau / T). Returns (Phi, chol(Qd),
    C, chol(P_inf)).

    Closed forms of the double pole -w = -1/T (x' = A x + B n, A = [[0, 1], [-w^2, -2 w]],
    B = [0, 1]^T), in scalar floating point only: a BLAS/LAPACK call (scipy's expm, a Lyapunov
    solve) takes a CPU-specific kernel and changes the last bits of the wind between machines,
    so a campaign's rows would depend on the worker it ran on. ``e^{As} B = e^{-ws} [s, 1 - ws]^T``
    gives

    * Phi = e^{-w h} [[1 + w h, h], [-w^2 h, 1 - w h]];
    * Qd = int_0^h e^{As} B B^T e^{A^T s} ds from J_n = int_0^h s^n e^{-2ws} ds (n = 0, 1, 2):
      Qd11 = J2, Qd12 = J1 - w J2, Qd22 = J0 - 2 w J1 + w^2 J2;
    * P_inf = diag(T^3 / 4, T / 4) (the same integrals to infinity).
    """
    w = 1.0 / T
    h = dt
    e = math.exp(-w * h)
    phi = np.array([[e * (1.0 + w * h), e * h], [-e * w * w * h, e * (1.0 - w * h)]])
    j0, j1, j2 = (h ** (n + 1) * _moment(n, 2.0 * w * h) for n in range(3))
    q11 = j2
    q12 = j1 - w * j2
    q22 = j0 - 2.0 * w * j1 + w * w * j2
    C = sigma * math.sqrt(T) / T**2 * np.array([1.0, math.sqrt(3.0) * T])
    return phi, _cholesky2(q11, q12, q22), C, _cholesky2(T**3 / 4.0, 0.0, T / 4.0)


def _moment(n: int, x: float) -> float:
    """int_0^1 u^n e^{-x u} du for n in 0, 1, 2 and x >= 0, accurate for every x: the alternating
    series sum_k (-x)^k / (k! (n + k + 1)) below x = 1 (where the closed form cancels), else the
    closed form with expm1."""
    if x < 1.0:
        total, term, k = 0.0, 1.0, 0
        while True:
            add = term / (n + k + 1)
            total += add
            if abs(add) < 1e-17 * abs(total):
                return total
            k += 1
            term *= -x / k
    em = -math.expm1(-x)  # 1 - e^{-x}
    ex = math.exp(-x)
    if n == 0:
        return em / x
    if n == 1:
        return (em - x * ex) / x**2
    return (2.0 * em - ex * (2.0 * x + x * x)) / x**3


def _cholesky2(a: float, b: float, c: float) -> FloatArray:
    """Lower Cholesky factor of [[a, b], [b, c]] (positive definite)."""
    l00 = math.sqrt(a)
    l10 = b / l00
    return np.array([[l00, 0.0], [l10, math.sqrt(c - l10 * l10)]])

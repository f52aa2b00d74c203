"""Settling-time upper bounds of FNHNTSMC + EFESO (seed Theorems 1-3, eqs. (43), (53), (57), (88)).

All matrices come from algebraic Lyapunov equations ``P A + A^T P = -Q`` solved with
``scipy.linalg.solve_continuous_lyapunov``; the default is ``Q = I`` (the seed leaves Q
arbitrary; with Q = I, lambda_min(Q) = 1). See controller/README.md for the (88) derivation.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_continuous_lyapunov

from controller.gains import EfesoGains, HomogeneousLoopGains
from controller.laws.fnhntsmc import FnhntsmcGains

FloatArray = NDArray[np.float64]


def lyapunov_p(a: FloatArray, q: FloatArray | None = None) -> FloatArray:
    """Solve P A + A^T P = -Q (eqs. (43), (53)); ``a`` must be Hurwitz.

    Raises
    ------
    ValueError
        If ``a`` is not Hurwitz (P would not be positive definite).
    """
    a = np.asarray(a, dtype=float)
    if not np.all(np.linalg.eigvals(a).real < 0.0):
        raise ValueError(f"matrix {a.tolist()} is not Hurwitz")
    q = np.eye(a.shape[0]) if q is None else np.asarray(q, dtype=float)
    p = solve_continuous_lyapunov(a.T, -q)
    return np.asarray(0.5 * (p + p.T))


def t_x_max(
    k1: float,
    k2: float,
    k1_bar: float,
    k2_bar: float,
    gamma: float,
    gamma_bar: float,
    q: FloatArray | None = None,
) -> float:
    """T_x^max of Theorem 1, eq. (57), for one double integrator on the manifold (39).

    Parameters
    ----------
    k1, k2 : float
        Gains of nu (35) [A_1 = [[0, 1], [-k1, -k2]]].
    k1_bar, k2_bar : float
        Gains of omega (36) [A_2 = [[0, 1], [-k1_bar, -k2_bar]]].
    gamma : float
        gamma in (1 - eps1, 1) (§2.3; gamma = gamma_2).
    gamma_bar : float
        gammabar in (1, 1 + eps2) (Remark 10; gammabar = gammabar_2).
    q : (2, 2) array or None
        Q_1 = Q_2 of the ALEs (default I).

    Returns
    -------
    float
        The bound [s], exactly as printed in (57).
    """
    q = np.eye(2) if q is None else np.asarray(q, dtype=float)
    lq = float(np.linalg.eigvalsh(q).min())
    p1 = lyapunov_p(np.array([[0.0, 1.0], [-k1, -k2]]), q)
    p2 = lyapunov_p(np.array([[0.0, 1.0], [-k1_bar, -k2_bar]]), q)
    l1 = float(np.linalg.eigvalsh(p1).max())
    l2 = float(np.linalg.eigvalsh(p2).max())
    t0 = gamma / (1.0 - gamma) * l1 / lq * l1 ** ((1.0 - gamma) / gamma)
    t1 = gamma_bar / (gamma_bar - 1.0) * l2 / lq * l2 ** ((gamma_bar - 1.0) / gamma_bar)
    return float(t0 + t1)


def t_r_max(k1_s: float, k2_s: float, alpha: float, beta: float) -> float:
    """Reaching-time bound of Theorem 3, Step 1: 1/(2 k1 (abar - 1)) + 1/(2 k2 (1 - bbar)),
    abar = (alpha + 1)/2, bbar = (beta + 1)/2 (seed, after (93))."""
    abar = (alpha + 1.0) / 2.0
    bbar = (beta + 1.0) / 2.0
    return float(1.0 / (2.0 * k1_s * (abar - 1.0)) + 1.0 / (2.0 * k2_s * (1.0 - bbar)))


def _obs_matrix(g: tuple[float, float, float]) -> FloatArray:
    return np.array([[-g[0], 1.0, 0.0], [-g[1], 0.0, 1.0], [-g[2], 0.0, 0.0]])


def t_ob_max(obs: EfesoGains, q: FloatArray | None = None) -> tuple[float, float, float]:
    """Observer bound (88), corrected (README: derived from (84) and (87)).

    T_ob <= T_u + 2/(c2 (1 - sigma)) [ (rho - 1)/2 c1 T_u ]^((1 - sigma)/(1 - rho)),
    c1 = lambda_min(Q)/(2 lambda_max(P1)) with P1 from A_ob(rho_bar gains) (high-power phase,
    (84)) and c2 likewise with P2 from the rho_i gains (fractional phase, (87)).

    Returns
    -------
    (t_ob_max, c1, c2)
    """
    q = np.eye(3) if q is None else np.asarray(q, dtype=float)
    lq = float(np.linalg.eigvalsh(q).min())
    p1 = lyapunov_p(_obs_matrix(obs.rho_bar_gains), q)
    p2 = lyapunov_p(_obs_matrix(obs.rho_gains), q)
    c1 = lq / (2.0 * float(np.linalg.eigvalsh(p1).max()))
    c2 = lq / (2.0 * float(np.linalg.eigvalsh(p2).max()))
    s, r, tu = obs.sigma_bar, obs.rho_bar, obs.t_u_s
    v_tu = ((r - 1.0) / 2.0 * c1 * tu) ** (2.0 / (1.0 - r))  # bound on V(T_u), from (84)
    t = tu + 2.0 / (c2 * (1.0 - s)) * v_tu ** ((1.0 - s) / 2.0)  # finite-time phase (87)
    return float(t), c1, c2


@dataclass(frozen=True, slots=True)
class LoopBounds:
    """Per-axis bounds [s] of one loop (tuples over the three axes)."""

    t_sm_max: tuple[float, float, float]  # sliding phase: T_x^max (57) with the loop's gains
    t_r_max: tuple[float, float, float]  # reaching phase, Theorem 3 step 1
    t_ob_max: float  # observer (88), corrected
    total: tuple[float, float, float]  # T^max = T_ob + T_r + T_sm (Theorem 3)


@dataclass(frozen=True, slots=True)
class BoundsReport:
    """Every term of the settling-time bounds of FNHNTSMC + EFESO."""

    attitude: LoopBounds
    position: LoopBounds
    observer_c: dict[str, tuple[float, float]]  # (c1, c2) of each observer
    q: str  # description of Q

    def as_dict(self) -> dict[str, Any]:
        """Plain nested dict (for JSON / ``bench bounds``)."""
        return asdict(self)


def _loop(lg: HomogeneousLoopGains, g: FnhntsmcGains, obs: EfesoGains, q3: FloatArray | None) -> LoopBounds:
    tsm = tuple(
        t_x_max(lg.k1[j], lg.k2[j], lg.k1_bar[j], lg.k2_bar[j], g.gamma, g.gamma_bar) for j in range(3)
    )
    tr = tuple(t_r_max(lg.k1_s[j], lg.k2_s[j], g.alpha, g.beta) for j in range(3))
    tob = t_ob_max(obs, q3)[0] if obs.enabled else 0.0
    tot = tuple(tob + tr[j] + tsm[j] for j in range(3))
    return LoopBounds(tsm, tr, tob, tot)  # type: ignore[arg-type]


def settling_time_bounds(gains: FnhntsmcGains | None = None, q3: FloatArray | None = None) -> BoundsReport:
    """T_theta^max and T_xi^max with every term (seed Theorems 1-3, Remark 12).

    Parameters
    ----------
    gains : FnhntsmcGains or None
        Gains (default: the ones fnhntsmc flies with, ``controller.registry.default_gains``:
        seed §4 plus the tuned attitude EFESO).
    q3 : (3, 3) array or None
        Q of the observer ALEs (default I); the 2x2 Q of (43)/(53) is I.

    Examples
    --------
    >>> r = settling_time_bounds()
    >>> r.attitude.total[0] > r.attitude.t_sm_max[0]
    True
    """
    if gains is None:
        # lazy: the registry compiles the law kernels (numba, ~0.5 s); the bounds alone are pure maths
        from controller.registry import default_gains

        gains = default_gains("fnhntsmc")
    g = gains
    att = _loop(g.attitude, g, g.observer_attitude, q3)
    pos = _loop(g.position, g, g.observer_position, q3)
    cs = {}
    for key, o in (("attitude", g.observer_attitude), ("position", g.observer_position)):
        _, c1, c2 = t_ob_max(o, q3)
        cs[key] = (c1, c2)
    return BoundsReport(att, pos, cs, "Q = I (2x2 for (43)/(53), 3x3 for the observer)")

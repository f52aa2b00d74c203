"""The hierarchical position -> attitude cascade of seed Fig. 3, shared by every law.

:class:`CascadeController` is the template of a law: one subclass per law, one module each under
``controller/laws/`` (see its README), declaring its name, sources, gains record, kernel codes and
how it packs its gains. All of them run the same jitted kernel (:mod:`controller._kernel`) so that
limits, thrust/tilt extraction, the RATES_THRUST outer loop and the NaN guards are identical for
every law (fair comparisons).

Capabilities:

* ``TORQUE_THRUST``: position loop -> (u_z, phi_d, theta_d) -> attitude loop -> torques.
* ``ATTITUDE_ONLY``: attitude loop alone on the reference Euler triple; thrust held at the
  value given at construction (``held_thrust_n``, default m g).
* ``RATES_THRUST``: position loop -> (u_z, phi_d, theta_d) -> attitude-to-rate outer loop ->
  body rates (inverse of (3)), clipped to the PX4 rate limits. The outer loop is a design choice
  (the seed only says rates are sent): by default PX4's AttitudeControl P law
  eta_dot_sp = psi_dot_d e_3 - K_P e_1 (``CascadeLimits.rate_p``; PID: ``PidGains.att_p``, same values);
  ``CascadeLimits.rate_outer_loop = "reaching_law"`` keeps the former choice, the reaching law (68)
  on e_1 plus the differentiated tilt set-point, which limit-cycles at the rate limits (README).
  thrust_norm = hover_norm * u_z / (m g), clipped to [0, 1].
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from controller import _kernel as K
from controller.gains import BacksteppingLoopGains, CascadeLimits, EfesoGains, HomogeneousLoopGains
from controller.interface import Capability, Command, FloatArray, Measurement, NominalModel, Reference

_MODE = {
    Capability.TORQUE_THRUST: K.MODE_TORQUE_THRUST,
    Capability.ATTITUDE_ONLY: K.MODE_ATTITUDE_ONLY,
    Capability.RATES_THRUST: K.MODE_RATES_THRUST,
}
ALL_CAPABILITIES = frozenset(Capability)


class UnsupportedCapabilityError(ValueError):
    """The law cannot drive the requested capability."""


class ControllerInputError(ValueError):
    """A measurement/reference has the wrong shape, or a reference is non-finite, or dt is bad."""


def check_build(name: str, supports: frozenset[Capability], capability: Capability, n: int) -> None:
    """What every law checks when it is built: it produces ``capability``'s commands, ``n >= 1``.

    Raises
    ------
    UnsupportedCapabilityError, ValueError
    """
    if capability not in supports:
        have = ", ".join(sorted(c.value for c in supports))
        raise UnsupportedCapabilityError(f"{name} produces {have}; this run needs {capability.value}")
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n={n!r} must be a positive int")


@dataclass(frozen=True, slots=True)
class LawInfo:
    """What ``bench controllers`` says of a law."""

    #: Registry key (``--controller NAME``).
    name: str
    #: One line: what the law is.
    description: str
    #: Where it comes from (seed equations, references).
    source: str
    #: Where its default gains come from ("seed §4", "PX4 v1.14 defaults", "tuned ...").
    gains_origin: str


#: The gains origin of every law whose defaults come from the one tuning procedure.
TUNED_ORIGIN = "tuned per target (tuned_gains.toml)"


@dataclass(frozen=True, slots=True)
class Rows:
    """Packed per-law parameters for the kernel."""

    law_pos: int
    law_att: int
    pos: FloatArray  # (3, PW)
    att: FloatArray  # (3, PW)
    obs_pos: EfesoGains | None
    obs_att: EfesoGains | None


def obs_row(o: EfesoGains | None) -> FloatArray:
    r = np.zeros(K.PW)
    if o is None or not o.enabled:
        r[K.OB_TAU] = 1.0
        r[K.OB_NSUB] = 1.0
        r[K.OB_ELIM] = 1.0
        return r
    r[K.OB_ENABLED] = 1.0
    r[K.OB_DBAR] = o.d_bar
    r[K.OB_SIG : K.OB_SIG + 3] = o.sigma
    r[K.OB_RHOE : K.OB_RHOE + 3] = o.rho_exponents
    r[K.OB_RHOG : K.OB_RHOG + 3] = o.rho_gains
    r[K.OB_RHOBAR : K.OB_RHOBAR + 3] = o.rho_bar_gains
    r[K.OB_TU] = o.t_u_s
    r[K.OB_TAU] = o.tau_bar_s
    r[K.OB_NSUB] = float(o.substeps)
    r[K.OB_ELIM] = o.error_limit
    r[K.OB_EQC] = 1.0 if o.equivalent_control else 0.0
    r[K.OB_HELD] = float(o.held_sample_injection)
    return r


@dataclass(frozen=True, slots=True)
class CommandBounds:
    """What any law may command on this vehicle, from :class:`CascadeLimits`: the kernel's limits row
    and the plug-in guard (controller/plugins.py) read the same numbers."""

    thrust_max_n: float
    torque_max_nm: FloatArray  # (3,)
    rates_max_rad_s: FloatArray  # (3,)
    hover_thrust_n: float
    hover_normalized: float
    held_thrust_n: float

    @classmethod
    def of(cls, nominal: NominalModel, lim: CascadeLimits, held_thrust_n: float | None) -> CommandBounds:
        mg = nominal.mass_kg * nominal.gravity_m_s2
        tmax = lim.thrust_to_weight * nominal.mass_kg * nominal.gravity_m_s2  # the kernel's, bit for bit
        held = mg if held_thrust_n is None else float(held_thrust_n)
        if not (0.0 <= held <= tmax):
            raise ValueError(f"held_thrust_n={held_thrust_n} outside [0, {tmax:.3g}] N")
        tau = np.array([lim.arm_length_m, lim.arm_length_m, lim.yaw_moment_coeff_m]) * tmax / 2.0
        return cls(
            tmax, tau, np.asarray(lim.max_rates_rad_s, float), mg, nominal.hover_thrust_normalized, held
        )


def _limits_row(nominal: NominalModel, lim: CascadeLimits, bounds: CommandBounds) -> FloatArray:
    r = np.zeros(K.PW)
    m, g = nominal.mass_kg, nominal.gravity_m_s2
    tmax = bounds.thrust_max_n
    r[K.L_MASS] = m
    r[K.L_J : K.L_J + 3] = nominal.inertia_kg_m2
    r[K.L_G] = g
    r[K.L_HOVER] = nominal.hover_thrust_normalized
    r[K.L_TMAX] = tmax
    r[K.L_TILT] = lim.max_tilt_rad
    r[K.L_TAUMAX : K.L_TAUMAX + 3] = bounds.torque_max_nm
    r[K.L_AMIN] = lim.min_thrust_fraction * tmax / m
    r[K.L_HELD] = bounds.held_thrust_n
    r[K.L_VTAU] = lim.velocity_derivative_tau_s
    r[K.L_K1R : K.L_K1R + 3] = lim.rate_k1_s
    r[K.L_K2R : K.L_K2R + 3] = lim.rate_k2_s
    r[K.L_ALPHA_R] = lim.rate_alpha
    r[K.L_BETA_R] = lim.rate_beta
    r[K.L_RATEMAX : K.L_RATEMAX + 3] = lim.max_rates_rad_s
    r[K.L_EMAX] = lim.error_limit
    r[K.L_DTAU] = lim.rate_derivative_tau_s
    r[K.L_SPTAU] = lim.setpoint_derivative_tau_s
    r[K.L_RATEP : K.L_RATEP + 3] = lim.rate_p
    r[K.L_RMODE] = K.RMODE_REACHING_LAW if lim.rate_outer_loop == "reaching_law" else K.RMODE_PROPORTIONAL
    return r


def _as_n3(a: FloatArray, n: int | None, what: str) -> FloatArray:
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if not arr.flags.writeable:
        # numba compiles a kernel once per argument type, and a read-only array is another type:
        # the sides' shared NaN rows (no velocity sensor, the rig's position) made cascade_step
        # compile three times (about 20 s each on an empty cache). The kernels never write these.
        arr = arr.copy()
    if arr.ndim != 2 or arr.shape[1] != 3 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(1, 3) or (N, 3)"
        raise ControllerInputError(f"{what} has shape {np.shape(a)}, expected {want}")
    return arr


_F8 = np.dtype(np.float64)
_ROW13 = (1, 3)

# Command fields as pre-built index tuples into the kernel output (n, OW): no slice objects
# are built per tick
_IX_THRUST = (slice(None), K.O_THRUST)
_IX_TAU = (slice(None), slice(K.O_TAU, K.O_TAU + 3))
_IX_RATES = (slice(None), slice(K.O_RATES, K.O_RATES + 3))
_IX_TNORM = (slice(None), K.O_TNORM)
_IX_EUSP = (slice(None), slice(K.O_EUSP, K.O_EUSP + 3))
_IX_SATT = (slice(None), slice(K.O_SATT, K.O_SATT + 3))
_IX_SPOS = (slice(None), slice(K.O_SPOS, K.O_SPOS + 3))
_IX_DATT = (slice(None), slice(K.O_DATT, K.O_DATT + 3))
_IX_DPOS = (slice(None), slice(K.O_DPOS, K.O_DPOS + 3))
_IX_VEST = (slice(None), slice(K.O_VEST, K.O_VEST + 3))


def _meas(a: FloatArray, shape: tuple[int, int], what: str) -> FloatArray:
    """``a`` itself if it is already a C-contiguous float64 array of ``shape``, else validated."""
    if (
        a.__class__ is np.ndarray
        and a.dtype is _F8
        and a.shape == shape
        and a.flags.c_contiguous
        and a.flags.writeable
    ):
        return a
    return _as_n3(a, shape[0], what)


def _refrow(a: FloatArray, shape: tuple[int, int], what: str) -> FloatArray:
    """A reference array: (1, 3) or ``shape`` = (N, 3); fast path as :func:`_meas`."""
    if (
        a.__class__ is np.ndarray
        and a.dtype is _F8
        and (a.shape == _ROW13 or a.shape == shape)
        and a.flags.c_contiguous
        and a.flags.writeable
    ):
        return a
    arr = _as_n3(a, None, what)
    if arr.shape[0] not in (1, shape[0]):
        raise ControllerInputError(f"{what} has {arr.shape[0]} rows, expected 1 or {shape[0]}")
    return arr


class CascadeController:
    """Base of every law: owns the packed parameters and the per-vehicle state.

    Parameters
    ----------
    nominal : NominalModel
        What the controller believes about the vehicle (seed Table 1).
    capability : Capability
        Which loops to close (must be in ``supports``).
    gains : gains record or None
        The law's typed gains (``gains_type``); ``None`` = the law's defaults.
    n : int
        Number of vehicles stepped in lockstep (leading axis of every array).
    limits : CascadeLimits or None
        Shared limits (defaults documented in :class:`CascadeLimits`).
    held_thrust_n : float or None
        ATTITUDE_ONLY thrust [N] (default m g).
    """

    #: Name, description, source and gains origin (``bench controllers``); a law sets only this,
    #: the four ClassVars below are filled from it.
    info: ClassVar[LawInfo]
    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    source: ClassVar[str] = ""
    gains_origin: ClassVar[str] = ""
    supports: ClassVar[frozenset[Capability]] = ALL_CAPABILITIES
    #: The law's gains record (a frozen dataclass; ``gains_type()`` = the defaults).
    gains_type: ClassVar[type[Any]] = object
    #: The kernel's law codes for the position and the attitude loop (``controller._kernel.LAW_*``).
    kernel_laws: ClassVar[tuple[int, int]] = (-1, -1)
    #: Knob -> (low, high) log-uniform range of the one tuning procedure; None = not tuned.
    tuning_space: ClassVar[dict[str, tuple[float, float]] | None] = None
    #: A variant of another law: its tuned knobs (``tuned_gains.toml``) are that law's, so the two
    #: differ only by what the variant adds ("" = tuned under its own name, if at all).
    tuned_as: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        info = cls.__dict__.get("info")
        if info is not None:
            cls.name, cls.description, cls.source = info.name, info.description, info.source
            cls.gains_origin = info.gains_origin

    def __init__(
        self,
        nominal: NominalModel,
        capability: Capability,
        gains: Any = None,
        n: int = 1,
        *,
        limits: CascadeLimits | None = None,
        held_thrust_n: float | None = None,
    ) -> None:
        check_build(self.name, self.supports, capability, n)
        if gains is None:
            gains = self.gains_type()
        if not isinstance(gains, self.gains_type):
            raise TypeError(f"{self.name} needs {self.gains_type.__name__}, got {type(gains).__name__}")
        self.nominal = nominal
        self.capability = capability
        self.gains = gains
        self.n = n
        self.limits = limits if limits is not None else CascadeLimits()
        bounds = CommandBounds.of(nominal, self.limits, held_thrust_n)
        rows = self._rows()
        P = np.zeros((K.P_ROWS, K.PW))
        P[0:3] = rows.pos
        P[3:6] = rows.att
        P[K.ROW_OBS_POS] = obs_row(rows.obs_pos)
        P[K.ROW_OBS_ATT] = obs_row(rows.obs_att)
        P[K.ROW_LIM] = _limits_row(nominal, self.limits, bounds)
        P[K.ROW_IDS, 0:3] = (rows.law_pos, rows.law_att, _MODE[capability])
        self._P = P
        self._S = np.zeros((n, K.SW))
        self._reset_done = False
        self._shape = (n, 3)
        self._out_shape = (n, K.OW)
        self._W = np.zeros((K.W_ROWS, n))  # the kernel's lane-major scratch (K.cascade_step)
        self._R = np.zeros((K.R_ROWS, n))

    # -- per-law packing: what a law module writes
    def pack_position(self, gains: Any) -> FloatArray:
        """(3, PW) kernel parameters of the position loop (one row per axis)."""
        raise NotImplementedError

    def pack_attitude(self, gains: Any) -> FloatArray:
        """(3, PW) kernel parameters of the attitude loop (one row per axis)."""
        raise NotImplementedError

    def observers(self, gains: Any) -> tuple[EfesoGains | None, EfesoGains | None]:
        """EFESO gains of the (position, attitude) loop; None = no observer (the default)."""
        return None, None

    @classmethod
    def gains_from_knobs(cls, knobs: Mapping[str, float]) -> Any:
        """The gains at tuning knobs ``knobs`` (the keys of ``tuning_space``); laws that are tuned
        override this."""
        raise KeyError(f"{cls.name!r} is not tunable")

    def _rows(self) -> Rows:
        g = self.gains
        obs_pos, obs_att = self.observers(g)
        law_pos, law_att = self.kernel_laws
        return Rows(law_pos, law_att, self.pack_position(g), self.pack_attitude(g), obs_pos, obs_att)

    # -- interface
    def reset(self, t_s: float, measurement: Measurement) -> None:
        """Clear integrators and observers; initialise observers on ``measurement``."""
        n = self.n
        K.cascade_reset(
            self._P,
            self._S,
            _as_n3(measurement.position_ned_m, n, "position_ned_m"),
            _as_n3(measurement.velocity_ned_m_s, n, "velocity_ned_m_s"),
            _as_n3(measurement.euler_rad, n, "euler_rad"),
            _as_n3(measurement.body_rates_rad_s, n, "body_rates_rad_s"),
            float(t_s),
        )
        self._reset_done = True

    def step(self, t_s: float, dt_s: float, measurement: Measurement, reference: Reference) -> Command:
        """One control tick of period ``dt_s`` [s] at time ``t_s`` [s]; finite commands always.

        A vehicle whose measurement is non-finite gets the safe reaction (m g thrust, zero
        torque/rates, level attitude set-point) and its controller state is left untouched.
        The returned arrays are fresh views of one new output block (never overwritten later).
        Inputs that are already writable C-contiguous float64 arrays of the right shape are used
        as they are (no copy); anything else is converted and checked (a read-only array is
        copied: one compiled kernel for every caller).
        """
        if not (0.0 < dt_s <= 1.0):  # also rejects NaN
            raise ControllerInputError(f"dt_s={dt_s} must be in (0, 1] s")
        if not math.isfinite(t_s):
            raise ControllerInputError(f"t_s={t_s} must be finite")
        shape = self._shape
        pos = _meas(measurement.position_ned_m, shape, "position_ned_m")
        vel = _meas(measurement.velocity_ned_m_s, shape, "velocity_ned_m_s")
        eul = _meas(measurement.euler_rad, shape, "euler_rad")
        rates = _meas(measurement.body_rates_rad_s, shape, "body_rates_rad_s")
        if not self._reset_done:
            self.reset(t_s, measurement)
        out = np.empty(self._out_shape)
        status = K.cascade_step(
            float(t_s),
            float(dt_s),
            self._P,
            self._S,
            pos,
            vel,
            eul,
            rates,
            _refrow(reference.position_ned_m, shape, "reference.position_ned_m"),
            _refrow(reference.velocity_ned_m_s, shape, "reference.velocity_ned_m_s"),
            _refrow(reference.acceleration_ned_m_s2, shape, "reference.acceleration_ned_m_s2"),
            _refrow(reference.euler_rad, shape, "reference.euler_rad"),
            _refrow(reference.euler_rate_rad_s, shape, "reference.euler_rate_rad_s"),
            _refrow(reference.euler_accel_rad_s2, shape, "reference.euler_accel_rad_s2"),
            out,
            self._W,
            self._R,
        )
        if status < 0:
            raise ControllerInputError("reference contains non-finite values")
        self.safe_reactions = status
        return Command(
            out[_IX_THRUST],
            out[_IX_TAU],
            out[_IX_RATES],
            out[_IX_TNORM],
            out[_IX_EUSP],
            out[_IX_SATT],
            out[_IX_SPOS],
            out[_IX_DATT],
            out[_IX_DPOS],
            out[_IX_VEST],
        )

    safe_reactions: int = 0


# ----------------------------------------------------------------------------- row builders shared by laws
def kernel_rows(*columns: float | Sequence[float]) -> FloatArray:
    """The (3, ``K.PW``) kernel rows of one loop, row j for axis j: column c holds ``columns[c]``, one
    value for every axis or a per-axis triple; the columns after the last stay 0. Every law's
    ``pack_position`` / ``pack_attitude`` is one call of it (controller/laws/README.md)."""
    r = np.zeros((3, K.PW))
    for c, v in enumerate(columns):
        r[:, c] = v
    return r


def homogeneous_rows(
    lg: HomogeneousLoopGains, g1: float, g2: float, gb1: float, gb2: float, alpha: float, beta: float
) -> FloatArray:
    """Kernel rows of a ``LAW_FNHNTSMC`` loop, the printed law: columns 13-15, the linear-core widths
    of the e1, e2 and s terms (``_kernel.signed_power``), stay 0 (``controller/laws/fnhntsmc_lc.py``
    sets them)."""
    return kernel_rows(
        lg.k1, lg.k2, lg.k1_bar, lg.k2_bar, g1, g2, gb1, gb2, lg.k1_s, lg.k2_s, alpha, beta, lg.integral_limit
    )


def backstepping_rows(lg: BacksteppingLoopGains, integral: bool) -> FloatArray:
    if integral:
        return kernel_rows(lg.c1, lg.lam, lg.c2, lg.k_sw, lg.integral_limit)
    return kernel_rows(lg.c1, lg.c2, lg.k_sw)

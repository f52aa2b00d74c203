"""Receiver-side checks beyond decoding: command ranges and tick monotonicity.

The decoder guarantees a well-formed, finite command. Whether its numbers are *safe* for a
given actuator is the receiving node's decision, made here with :func:`validate_command`
against :class:`CommandLimits`; whether it is *fresh* is :class:`TickGuard`'s.
:func:`admit_command` chains decode, range check and tick check, counting every drop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

from bus.codec import decode, decode_as
from bus.errors import CommandRangeError, RejectError, StaleCommandError, WrongMessageError
from bus.messages import CommandMsg, Message, RateCommandMsg, TorqueCommandMsg, Vec3
from bus.rejects import RejectCounter

M = TypeVar("M", bound=Message)


def _positive_triple(name: str, value: float | Vec3) -> Vec3:
    triple = (value, value, value) if isinstance(value, int | float) else tuple(value)
    if len(triple) != 3 or not all(math.isfinite(v) and v > 0.0 for v in triple):
        raise ValueError(f"{name}={value!r} must be a positive finite number or 3 of them")
    return (float(triple[0]), float(triple[1]), float(triple[2]))


@dataclass(frozen=True, slots=True)
class CommandLimits:
    """What the receiving actuator accepts. Set by the target node from its own actuator model.

    Parameters
    ----------
    max_thrust_n : float
        [N] Largest collective thrust (e.g. 4 x max rotor thrust of the plant model, or the
        rig's thrust rating). Commands need ``0 <= thrust_n <= max_thrust_n``.
    max_torque_nm : float or 3 floats
        [N m] Bound on ``|u_phi|, |u_theta|, |u_psi|`` (per axis if three values).
    max_rate_rad_s : float or 3 floats
        [rad/s] Bound on ``|p|, |q|, |r|`` set-points (RateCommandMsg). Engineering default:
        ``math.radians(720)``, above PX4's default acro limits (MC_ACRO_R_MAX = 720 deg/s).
    """

    max_thrust_n: float
    max_torque_nm: float | Vec3
    max_rate_rad_s: float | Vec3 = math.radians(720.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_thrust_n) and self.max_thrust_n > 0.0):
            raise ValueError(f"max_thrust_n={self.max_thrust_n!r} must be positive and finite")
        object.__setattr__(self, "max_torque_nm", _positive_triple("max_torque_nm", self.max_torque_nm))
        object.__setattr__(self, "max_rate_rad_s", _positive_triple("max_rate_rad_s", self.max_rate_rad_s))


def _check_bounded(name: str, values: Vec3, bounds: Vec3) -> None:
    for axis, v, b in zip("xyz", values, bounds, strict=True):
        if not (math.isfinite(v) and abs(v) <= b):
            raise CommandRangeError(f"{name}[{axis}]={v!r} outside [-{b}, {b}]")


def validate_command(msg: CommandMsg, limits: CommandLimits) -> None:
    """Raise :class:`CommandRangeError` unless ``msg`` is within ``limits``.

    A disarmed command (``armed=False``) is range-checked too: it must be a sane record even
    though the receiver will cut the motors.

    Parameters
    ----------
    msg : TorqueCommandMsg or RateCommandMsg
        A decoded command.
    limits : CommandLimits
        The receiving actuator's limits.

    Raises
    ------
    CommandRangeError
        Thrust negative / above ``max_thrust_n``, a torque or rate outside its bound,
        ``thrust_normalized`` outside [0, 1], or any non-finite number.
    TypeError
        ``msg`` is not a command message.
    """
    max_torque: Vec3 = limits.max_torque_nm  # type: ignore[assignment]  # normalised in __post_init__
    max_rate: Vec3 = limits.max_rate_rad_s  # type: ignore[assignment]
    if isinstance(msg, TorqueCommandMsg):
        if not (math.isfinite(msg.thrust_n) and 0.0 <= msg.thrust_n <= limits.max_thrust_n):
            raise CommandRangeError(f"thrust_n={msg.thrust_n!r} outside [0, {limits.max_thrust_n}]")
        _check_bounded("torque_nm", msg.torque_nm, max_torque)
    elif isinstance(msg, RateCommandMsg):
        if not (math.isfinite(msg.thrust_normalized) and 0.0 <= msg.thrust_normalized <= 1.0):
            raise CommandRangeError(f"thrust_normalized={msg.thrust_normalized!r} outside [0, 1]")
        _check_bounded("rates_sp_rad_s", msg.rates_sp_rad_s, max_rate)
    else:
        raise TypeError(f"validate_command needs a command message, got {type(msg).__name__}")


class TickGuard:
    """Accept commands only with a strictly increasing controller tick.

    One guard per command stream (per vehicle, per receiver). Call :meth:`reset` when the
    receiver is (re-)armed, so a restarted controller counting from 0 again is accepted;
    until then an old or duplicated command (same or lower tick) is refused. Not locked:
    use it from the one callback (or loop) that consumes the command stream.

    Examples
    --------
    >>> g = TickGuard()
    >>> g.admit(5); g.admit(6)
    >>> g.last_tick
    6
    """

    __slots__ = ("_last",)

    def __init__(self) -> None:
        self._last: int | None = None

    @property
    def last_tick(self) -> int | None:
        """Tick of the last accepted command (None before the first one / after reset)."""
        return self._last

    def check(self, tick: int) -> None:
        """Raise :class:`StaleCommandError` if ``tick`` is not newer than the last accepted tick."""
        if self._last is not None and tick <= self._last:
            raise StaleCommandError(f"tick {tick} is not newer than the last accepted tick {self._last}")

    def admit(self, tick: int) -> None:
        """:meth:`check` ``tick`` and, if fresh, record it as the last accepted tick."""
        self.check(tick)
        self._last = tick

    def reset(self) -> None:
        """Forget the last tick (on arm)."""
        self._last = None


def admit(data: bytes | bytearray | memoryview, cls: type[M], rejects: RejectCounter) -> M | None:
    """Decode ``data`` as a ``cls``; on any :class:`RejectError` count it and return None.

    Parameters
    ----------
    data : bytes-like
        One received payload.
    cls : type
        Expected message class.
    rejects : RejectCounter
        Where the drop is counted (and logged once per burst).
    """
    try:
        return decode_as(data, cls)
    except RejectError as exc:
        rejects.reject(exc)
        return None


def admit_command(
    data: bytes | bytearray | memoryview,
    limits: CommandLimits,
    guard: TickGuard,
    rejects: RejectCounter,
) -> CommandMsg | None:
    """Decode, range-check and tick-check one command payload; None (counted) if refused.

    The only path by which a receiving node should turn bytes into actuator inputs.

    Parameters
    ----------
    data : bytes-like
        One payload from ``bench/<vehicle>/cmd``.
    limits : CommandLimits
        The actuator's limits (:func:`validate_command`).
    guard : TickGuard
        The stream's tick guard; updated only when the command is accepted.
    rejects : RejectCounter
        Where drops are counted.
    """
    try:
        msg = decode(data)
        if not isinstance(msg, TorqueCommandMsg | RateCommandMsg):
            raise WrongMessageError(f"{type(msg).__name__} is not a command")
        validate_command(msg, limits)
        guard.admit(msg.tick)
    except RejectError as exc:
        rejects.reject(exc)
        return None
    return msg

"""Receiver-side checks beyond decoding: command ranges, command freshness, stream order.

The decoder guarantees a well-formed, finite command. Whether its numbers are *safe* for a
given actuator is the receiving node's decision, made here with :func:`validate_command`
against :class:`CommandLimits`; whether it is *fresh* (answers a recent state this plant
published, newer than the last one answered) is :class:`StateWindow`'s.
:func:`admit_command` chains decode, range check and freshness check, counting every drop.
:class:`SequenceWindow` orders the state stream at the controller the same unpoisonable way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

from bus.codec import decode, decode_as, split_frames
from bus.errors import (
    CommandRangeError,
    FieldError,
    OutOfWindowError,
    RejectError,
    StaleCommandError,
    WrongMessageError,
)
from bus.messages import (
    CommandMsg,
    Message,
    ObserverMsg,
    RateCommandMsg,
    ReferenceMsg,
    TorqueCommandMsg,
    Vec3,
)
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


class StateWindow:
    """The states one plant published recently, to judge the commands that answer them.

    A command is admitted only if its ``(state_seq, state_t_mono_ns)`` pair is one of the last
    ``size`` states this plant published (the echoed stamp must match to the nanosecond) and
    that state is newer than the one the last admitted command answered. The window is
    anchored to the plant's own publications: nothing a received message says moves it, so no
    forged tick or sequence number (``2**63``, a jump ahead) can lock the real stream out; a
    forged answer to the current state costs at most that one tick. :meth:`age_s` gives the
    age of an admitted command's state for the apply-time check (``docs/safety.md``).
    Not locked: use it under the lock that guards the receiver's command slot.

    Examples
    --------
    >>> w = StateWindow()
    >>> w.published(0, 1_000); w.published(1, 3_000)
    >>> w.admit(1, 3_000)
    >>> w.age_s(1, 5_000)
    2e-06
    """

    __slots__ = ("_last", "_seqs", "_stamps", "size")

    def __init__(self, size: int = 64) -> None:
        if size < 1:
            raise ValueError(f"StateWindow size={size} must be >= 1")
        self.size = size
        self._seqs = [-1] * size
        self._stamps = [0] * size
        self._last: int | None = None

    def published(self, seq: int, t_mono_ns: int) -> None:
        """Record that this plant put the state ``seq`` stamped ``t_mono_ns`` (re-sends: same pair)."""
        self._seqs[seq % self.size] = seq
        self._stamps[seq % self.size] = t_mono_ns

    def stamp_of(self, seq: int) -> int | None:
        """The stamp of published state ``seq``, or None if it is not (or no longer) in the window."""
        slot = seq % self.size
        return self._stamps[slot] if self._seqs[slot] == seq else None

    @property
    def last_state_seq(self) -> int | None:
        """The state the last admitted command answered (None before the first / after reset)."""
        return self._last

    def check(self, state_seq: int, state_t_mono_ns: int) -> None:
        """Raise :class:`OutOfWindowError` if the pair is not a recently published state, or
        :class:`StaleCommandError` if it is not newer than the last admitted one."""
        stamp = self.stamp_of(state_seq)
        if stamp is None or stamp != state_t_mono_ns:
            raise OutOfWindowError(
                f"command answers state {state_seq} (stamp {state_t_mono_ns}), "
                f"which is not one of the last {self.size} states this plant published"
            )
        if self._last is not None and state_seq <= self._last:
            raise StaleCommandError(
                f"command answers state {state_seq}, not newer than the last admitted ({self._last})"
            )

    def admit(self, state_seq: int, state_t_mono_ns: int) -> None:
        """:meth:`check` the pair and, if fresh, record it as the last admitted state."""
        self.check(state_seq, state_t_mono_ns)
        self._last = state_seq

    def age_s(self, state_seq: int, now_ns: int) -> float:
        """[s] How old published state ``state_seq`` is at ``now_ns`` (inf once out of the window)."""
        stamp = self.stamp_of(state_seq)
        return math.inf if stamp is None else (now_ns - stamp) / 1e9

    def reset(self) -> None:
        """Forget the last admitted state (on arm: a restarted controller is welcome again)."""
        self._last = None


class SequenceWindow:
    """Order check of a stream whose sender counts 0, 1, 2, ... (the states at a controller).

    :meth:`admit` returns how many messages were skipped since the last one taken. A message
    older than the last one taken, or more than ``ahead`` past it, is refused
    (:class:`StaleCommandError` / :class:`OutOfWindowError`) without moving the window, so one
    forged jump cannot make the receiver drop the real stream. The window re-synchronises on
    ``resync`` consecutive refused messages that count up by one from each other: a sender
    that restarted, or the real stream after a forged in-window jump, is followed again after
    ``resync`` messages. The same sequence again (a re-sent state) is the caller's to handle:
    :meth:`is_repeat` tells it, before :meth:`admit`, so it can answer from its cache.
    """

    __slots__ = ("_cand", "_cand_run", "_last", "ahead", "resync")

    def __init__(self, ahead: int, resync: int = 3) -> None:
        if ahead < 1 or resync < 1:
            raise ValueError(f"SequenceWindow ahead={ahead}, resync={resync} must both be >= 1")
        self.ahead, self.resync = ahead, resync
        self._last: int | None = None
        self._cand: int | None = None
        self._cand_run = 0

    @property
    def last(self) -> int | None:
        return self._last

    def is_repeat(self, seq: int) -> bool:
        return self._last is not None and seq == self._last

    def admit(self, seq: int) -> int:
        """Take ``seq``; return the number of messages skipped before it (0 if it is the next)."""
        last = self._last
        if last is None or last < seq <= last + self.ahead:
            self._last, self._cand, self._cand_run = seq, None, 0
            return 0 if last is None else seq - last - 1
        # refused: does it continue a run of refused messages that count up by one?
        if self._cand is not None and seq == self._cand + 1:
            self._cand_run += 1
        else:
            self._cand_run = 1
        self._cand = seq
        if self._cand_run >= self.resync:
            self._last, self._cand, self._cand_run = seq, None, 0
            return 0
        if seq <= last:
            raise StaleCommandError(f"sequence {seq} is not newer than the last taken ({last})")
        raise OutOfWindowError(f"sequence {seq} is more than {self.ahead} past the last taken ({last})")

    def reset(self) -> None:
        self._last, self._cand, self._cand_run = None, None, 0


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


#: An answer on ``bench/<vehicle>/cmd``: the command, then optionally its observer record and its
#: reference (the telemetry of the same tick), complete messages back to back.
MAX_ANSWER_FRAMES = 3
#: A block on ``bench/<vehicle>/log``: the plant's states and framed answers since its last block
#: (4 frames a tick: ~80 in a 20 ms block at 1 kHz; the plant starts a new block long before this).
LOG_MAX_FRAMES = 4096


@dataclass(frozen=True, slots=True)
class Answer:
    """An admitted answer to one state: the command and, when the controller sent it, the
    observer record of the same tick (set-point and estimates, for the run log)."""

    command: CommandMsg
    observer: ObserverMsg | None


def admit_answer(
    data: bytes | bytearray | memoryview,
    limits: CommandLimits,
    window: StateWindow,
    rejects: RejectCounter,
) -> Answer | None:
    """Decode, range-check and freshness-check one answer payload; None (counted) if refused.

    The only path by which a receiving node should turn bytes into actuator inputs. The payload
    is a command message, optionally followed by the :class:`ObserverMsg` and the
    :class:`ReferenceMsg` of the same tick (``bus.codec.split_frames``). Every frame must
    decode and belong to the command's tick, or the whole answer is refused: nothing of a
    malformed answer is flown.

    Parameters
    ----------
    data : bytes-like
        One payload from ``bench/<vehicle>/cmd``.
    limits : CommandLimits
        The actuator's limits (:func:`validate_command`).
    window : StateWindow
        The plant's window of published states; it records the answered state only when the
        answer is accepted.
    rejects : RejectCounter
        Where drops are counted.
    """
    try:
        frames = split_frames(data, MAX_ANSWER_FRAMES)
    except RejectError as exc:
        rejects.reject(exc)
        return None
    return admit_frames(frames, limits, window, rejects)


def admit_frames(
    frames: list[bytes], limits: CommandLimits, window: StateWindow, rejects: RejectCounter
) -> Answer | None:
    """:func:`admit_answer` of an answer already cut into its frames (``bus.codec.split_frames``
    with :data:`MAX_ANSWER_FRAMES`): for a receiver that needs the framing verdict first, as the
    plant does to log every framed answer for the recorder."""
    try:
        msg = decode(frames[0])
        if not isinstance(msg, TorqueCommandMsg | RateCommandMsg):
            raise WrongMessageError(f"{type(msg).__name__} is not a command")
        observer: ObserverMsg | None = None
        seen: set[type[Message]] = set()
        for frame in frames[1:]:
            t = decode(frame)
            if not isinstance(t, ObserverMsg | ReferenceMsg) or type(t) in seen:
                raise WrongMessageError(f"{type(t).__name__} after a command (an observer, a reference)")
            if t.tick != msg.tick:
                raise FieldError(f"{type(t).__name__} of tick {t.tick} with the command of tick {msg.tick}")
            seen.add(type(t))
            if isinstance(t, ObserverMsg):
                observer = t
        validate_command(msg, limits)
        window.admit(msg.state_seq, msg.state_t_mono_ns)
    except RejectError as exc:
        rejects.reject(exc)
        return None
    return Answer(msg, observer)


def admit_command(
    data: bytes | bytearray | memoryview,
    limits: CommandLimits,
    window: StateWindow,
    rejects: RejectCounter,
) -> CommandMsg | None:
    """:func:`admit_answer`, the command only."""
    answer = admit_answer(data, limits, window, rejects)
    return None if answer is None else answer.command

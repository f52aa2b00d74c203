"""The narrow exceptions of the bus layer.

Every reason a receiver drops a message is a subclass of :class:`RejectError`, whose
``reason`` (a short snake_case string) is the key :class:`bus.rejects.RejectCounter` counts
under. Decoding problems are :class:`DecodeError` subclasses; range problems found by
:func:`bus.validate.validate_command` are :class:`CommandRangeError`; a stale or replayed
command is :class:`StaleCommandError`.
"""

from __future__ import annotations

from typing import ClassVar


class BusError(Exception):
    """Base of every exception raised by ``bus`` (and by ``nodes.transport``)."""


class EncodeError(BusError, ValueError):
    """A message cannot be encoded: a field is out of its documented domain.

    Raised by the sender, so an invalid record never leaves the process.
    """


class RejectError(BusError, ValueError):
    """A received message was dropped. ``reason`` names the counter it is counted under."""

    reason: ClassVar[str] = "rejected"


class DecodeError(RejectError):
    """The bytes are not a valid message of this bus (base of all decoding failures)."""

    reason: ClassVar[str] = "decode"


class SizeError(DecodeError):
    """Too short for a header, or the length disagrees with the header / message layout."""

    reason: ClassVar[str] = "size"


class MagicError(DecodeError):
    """The first two bytes are not the bus magic ``b"MB"`` (not one of our messages)."""

    reason: ClassVar[str] = "magic"


class UnknownTypeError(DecodeError):
    """The message-type byte names no known message."""

    reason: ClassVar[str] = "unknown_type"


class VersionError(DecodeError):
    """The message type is known but its layout version is not the one this build speaks."""

    reason: ClassVar[str] = "version"


class ChecksumError(DecodeError):
    """The CRC-32 trailer does not match (corrupted or truncated-and-padded payload)."""

    reason: ClassVar[str] = "checksum"


class NonFiniteError(DecodeError):
    """A float field is NaN or infinite where that special value is not allowed."""

    reason: ClassVar[str] = "non_finite"


class FieldError(DecodeError):
    """A non-float field is malformed: bad flag bits, boolean byte, enum value or string."""

    reason: ClassVar[str] = "field"


class WrongMessageError(DecodeError):
    """A valid message, but not of the type the caller asked for (:func:`bus.codec.decode_as`)."""

    reason: ClassVar[str] = "wrong_message"


class CommandRangeError(RejectError):
    """A decoded command is outside the configured actuator limits (:class:`bus.validate.CommandLimits`)."""

    reason: ClassVar[str] = "range"


class StaleCommandError(RejectError):
    """A message that answers (or is) an older one than the receiver already took: a duplicate, a
    replay, a reordered or a too-old one (:class:`bus.validate.StateWindow`, ``SequenceWindow``)."""

    reason: ClassVar[str] = "stale"


class OutOfWindowError(RejectError):
    """A message whose sequence lies outside the window around the expected one: a command that
    answers no state this plant published, or a state far from the stream's current sequence.
    Refused without moving the window, so no single forged message can lock the real stream out."""

    reason: ClassVar[str] = "out_of_window"


class TopicError(BusError, ValueError):
    """A vehicle/node name or a key expression does not follow ``bus.topics`` rules."""


class ConfigError(BusError, ValueError):
    """A Zenoh session configuration request is unsafe or inconsistent (``bus.config``)."""


class NobodyListening(BusError):
    """A query got no reply at all: no queryable matches the key (nobody is serving it).

    Under an access-control list this is also what a refused request looks like: the
    router drops the query, so the requester sees nobody.
    """


class RequestTimeout(BusError):
    """A queryable matched the request but did not answer before the timeout."""


class ControlError(BusError):
    """A node answered a control request with an error reply (malformed request, handler fault)."""

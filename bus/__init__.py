"""The bus: typed, versioned messages, their one binary codec, topics and session configs.

Depends on numpy and the standard library only (no zenoh import: ``nodes.transport`` opens
sessions). Typical receiver::

    from bus import StateMsg, RejectCounter, admit
    rejects = RejectCounter("controller")
    msg = admit(sample.payload.to_bytes(), StateMsg, rejects)   # None if dropped (counted)

Documentation of every message, the wire layout and the deployments: ``docs/bus.md``.
"""

from bus.codec import HEADER_SIZE, TRAILER_SIZE, decode, decode_as, encode, encoded_size
from bus.errors import (
    BusError,
    ChecksumError,
    CommandRangeError,
    ConfigError,
    ControlError,
    DecodeError,
    EncodeError,
    FieldError,
    MagicError,
    NobodyListening,
    NonFiniteError,
    OutOfWindowError,
    RejectError,
    RequestTimeout,
    SizeError,
    StaleCommandError,
    TopicError,
    UnknownTypeError,
    VersionError,
    WrongMessageError,
)
from bus.health import LatencyStats, LatencyWindow
from bus.messages import (
    MESSAGE_TYPES,
    CommandMsg,
    ControlReplyMsg,
    ControlRequestMsg,
    ControlVerb,
    EventMsg,
    HealthMsg,
    Message,
    NodeState,
    ObserverMsg,
    OutcomeMsg,
    RateCommandMsg,
    ReferenceMsg,
    StateMsg,
    TorqueCommandMsg,
    TruthState,
)
from bus.rejects import RejectCounter
from bus.topics import VehicleTopics, validate_name
from bus.validate import (
    Answer,
    CommandLimits,
    SequenceWindow,
    StateWindow,
    admit,
    admit_answer,
    admit_command,
    admit_frames,
    validate_command,
)

__all__ = [
    "HEADER_SIZE",
    "MESSAGE_TYPES",
    "TRAILER_SIZE",
    "BusError",
    "ChecksumError",
    "CommandLimits",
    "CommandMsg",
    "CommandRangeError",
    "ConfigError",
    "ControlError",
    "ControlReplyMsg",
    "ControlRequestMsg",
    "ControlVerb",
    "DecodeError",
    "EncodeError",
    "EventMsg",
    "FieldError",
    "HealthMsg",
    "LatencyStats",
    "LatencyWindow",
    "MagicError",
    "Message",
    "NobodyListening",
    "NodeState",
    "NonFiniteError",
    "ObserverMsg",
    "OutcomeMsg",
    "RateCommandMsg",
    "ReferenceMsg",
    "RejectCounter",
    "RejectError",
    "RequestTimeout",
    "SizeError",
    "OutOfWindowError",
    "StaleCommandError",
    "StateMsg",
    "SequenceWindow",
    "StateWindow",
    "TopicError",
    "TorqueCommandMsg",
    "TruthState",
    "UnknownTypeError",
    "VehicleTopics",
    "VersionError",
    "WrongMessageError",
    "admit",
    "Answer",
    "admit_answer",
    "admit_command",
    "admit_frames",
    "decode",
    "decode_as",
    "encode",
    "encoded_size",
    "validate_command",
    "validate_name",
]

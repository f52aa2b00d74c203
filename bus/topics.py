"""Zenoh key expressions of the bench, in one place.

Layout (``<vehicle>`` and ``<node>`` follow :data:`NAME_PATTERN`)::

    bench/<vehicle>/state            StateMsg           plant/rig/flight adapter -> all
    bench/<vehicle>/cmd              one answer a tick  controller -> plant: a Torque- or
                                                        RateCommandMsg, then the ObserverMsg and the
                                                        ReferenceMsg of its tick, back to back
    bench/<vehicle>/log              a block of ticks   plant -> recorder: every state it published
                                                        and every framed answer it received since
                                                        the last block, back to back (<= 20 ms)
    bench/<vehicle>/event            EventMsg           any node -> recorder
    bench/<vehicle>/health/<node>    HealthMsg          each node, heartbeat
    bench/<vehicle>/ctl/<node>       queryable: ControlRequestMsg -> ControlReplyMsg
    bench/<vehicle>/ready/<node>     queryable: any payload -> ControlReplyMsg (state)
    bench/<vehicle>/outcome/<node>   OutcomeMsg         plant -> bench up, once, at the end

Names are validated so a vehicle called ``*`` or ``a/b`` can never widen a subscription or
address somebody else's keys.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from typing import Literal

from bus.errors import TopicError

#: Root of every bench key.
ROOT = "bench"
#: A vehicle or node name: a lower-case letter, then up to 31 of ``[a-z0-9_-]``. No Zenoh
#: wildcard/separator characters (``* $ / ? # @``), no upper case, no spaces.
NAME_PATTERN = r"[a-z][a-z0-9_-]{0,31}"
_NAME_RE = re.compile(NAME_PATTERN)

#: Per-vehicle topics without a node part.
VehicleTopic = Literal["state", "cmd", "log"]
#: Per-node topics (``bench/<vehicle>/<kind>/<node>``).
NodeTopic = Literal["health", "ctl", "ready", "alive", "event", "outcome"]
_VEHICLE_TOPICS: frozenset[str] = frozenset({"state", "cmd", "log"})
_NODE_TOPICS: frozenset[str] = frozenset({"health", "ctl", "ready", "alive", "event", "outcome"})


def validate_name(name: str, what: str = "vehicle") -> str:
    """Return ``name`` if it is a valid vehicle/node name, else raise :class:`TopicError`.

    Parameters
    ----------
    name : str
        Candidate name; must match :data:`NAME_PATTERN` (engineering choice: safe as one
        Zenoh key chunk and as a file name).
    what : str
        What the name is for, used in the error message (``"vehicle"``, ``"node"``).

    Examples
    --------
    >>> validate_name("uav1")
    'uav1'
    """
    if not isinstance(name, str) or _NAME_RE.fullmatch(name) is None:
        raise TopicError(f"invalid {what} name {name!r}: must match {NAME_PATTERN}")
    return name


def name_arg(text: str) -> str:
    """``argparse`` type of ``--vehicle`` / ``--node``: a bad name is a usage error (exit 2)."""
    try:
        return validate_name(text)
    except TopicError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def key(vehicle: str, kind: VehicleTopic) -> str:
    """Key expression of a per-vehicle topic, e.g. ``key("uav1", "state") == "bench/uav1/state"``.

    Parameters
    ----------
    vehicle : str
        Vehicle name (:func:`validate_name`).
    kind : {"state", "cmd", "log"}
        Topic kind.
    """
    validate_name(vehicle)
    if kind not in _VEHICLE_TOPICS:
        raise TopicError(f"unknown vehicle topic {kind!r}; expected one of {sorted(_VEHICLE_TOPICS)}")
    return f"{ROOT}/{vehicle}/{kind}"


def node_key(vehicle: str, kind: NodeTopic, node: str) -> str:
    """Key expression of a per-node topic, e.g. ``bench/uav1/ctl/plant``.

    Parameters
    ----------
    vehicle : str
        Vehicle name (:func:`validate_name`).
    kind : {"health", "ctl", "ready", "alive", "event", "outcome"}
        Topic kind.
    node : str
        Node name (:func:`validate_name`), e.g. ``controller``, ``plant``, ``recorder``.
    """
    validate_name(vehicle)
    validate_name(node, "node")
    if kind not in _NODE_TOPICS:
        raise TopicError(f"unknown node topic {kind!r}; expected one of {sorted(_NODE_TOPICS)}")
    return f"{ROOT}/{vehicle}/{kind}/{node}"


def all_vehicles(kind: VehicleTopic | NodeTopic) -> str:
    """Wildcard key matching ``kind`` for every vehicle (and node): for recorders/dashboards.

    ``all_vehicles("state") == "bench/*/state"``; ``all_vehicles("health") == "bench/*/health/*"``.
    """
    if kind in _VEHICLE_TOPICS:
        return f"{ROOT}/*/{kind}"
    if kind in _NODE_TOPICS:
        return f"{ROOT}/*/{kind}/*"
    raise TopicError(f"unknown topic kind {kind!r}")


@dataclass(frozen=True, slots=True)
class ParsedKey:
    """A concrete bench key split into its parts (``node`` is None for per-vehicle topics)."""

    vehicle: str
    kind: str
    node: str | None = None


def parse_key(key_expr: str) -> ParsedKey:
    """Split a concrete key such as ``bench/uav1/health/plant``; raise :class:`TopicError` otherwise.

    Parameters
    ----------
    key_expr : str
        The key of a received sample (``str(sample.key_expr)``).
    """
    parts = str(key_expr).split("/")
    if len(parts) == 3 and parts[0] == ROOT and parts[2] in _VEHICLE_TOPICS:
        return ParsedKey(validate_name(parts[1]), parts[2])
    if len(parts) == 4 and parts[0] == ROOT and parts[2] in _NODE_TOPICS:
        return ParsedKey(validate_name(parts[1]), parts[2], validate_name(parts[3], "node"))
    raise TopicError(f"not a bench key: {key_expr!r}")


@dataclass(frozen=True, slots=True)
class VehicleTopics:
    """All keys of one vehicle, validated once: ``t = VehicleTopics("uav1"); t.state``."""

    vehicle: str

    def __post_init__(self) -> None:
        validate_name(self.vehicle)

    @property
    def state(self) -> str:
        """``bench/<vehicle>/state``."""
        return key(self.vehicle, "state")

    @property
    def cmd(self) -> str:
        """``bench/<vehicle>/cmd``."""
        return key(self.vehicle, "cmd")

    @property
    def log(self) -> str:
        """``bench/<vehicle>/log``: the plant's blocks of ticks for the recorder (each state it
        published, each framed answer it received), a message every few ticks instead
        of two a tick: the recorder's deliveries were most of its CPU (docs/nodes.md)."""
        return key(self.vehicle, "log")

    @property
    def operator_confirm(self) -> str:
        """``bench/<vehicle>/operator/confirm``: the kind of a scripted operator step the operator
        confirmed, as plain ASCII (``bench up`` puts it; the plant records the moment as its own
        event, so the recorder does not take this key as telemetry)."""
        return f"{ROOT}/{self.vehicle}/operator/confirm"

    def event(self, node: str) -> str:
        """``bench/<vehicle>/event/<node>``: the events one node publishes (its own key, so the
        ACL can let only that node write it; ``every_node("event")`` reads them all)."""
        return node_key(self.vehicle, "event", node)

    def health(self, node: str) -> str:
        """``bench/<vehicle>/health/<node>``."""
        return node_key(self.vehicle, "health", node)

    def alive(self, node: str) -> str:
        """``bench/<vehicle>/alive/<node>``: the node's Zenoh liveliness token (gone when it dies)."""
        return node_key(self.vehicle, "alive", node)

    def outcome(self, node: str) -> str:
        """``bench/<vehicle>/outcome/<node>``: how the run ended, as that plant node wrote it."""
        return node_key(self.vehicle, "outcome", node)

    def ctl(self, node: str) -> str:
        """``bench/<vehicle>/ctl/<node>``."""
        return node_key(self.vehicle, "ctl", node)

    def ready(self, node: str) -> str:
        """``bench/<vehicle>/ready/<node>``."""
        return node_key(self.vehicle, "ready", node)

    def every_node(self, kind: NodeTopic) -> str:
        """``bench/<vehicle>/<kind>/*``: that topic of every node of this vehicle."""
        if kind not in _NODE_TOPICS:
            raise TopicError(f"unknown node topic {kind!r}; expected one of {sorted(_NODE_TOPICS)}")
        return f"{ROOT}/{self.vehicle}/{kind}/*"

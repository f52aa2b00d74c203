"""The job service's wire (``bench serve``): its key expressions and the JSON of its requests.

Layout (``<id>`` is the requester's identity, ``<job>`` a job number)::

    benchsvc/info                queryable: anything -> what the service offers (JSON)
    benchsvc/<id>/<verb>         queryable: a request of <id> (JSON) -> its answer (JSON; ``file``: bytes)
    benchsvc/<id>/job/<job>      put by the service: the job's state changes and log lines (JSON)

The requester's identity is a key chunk so that the router's ACL can bind it to the certificate
that connected (``bus.config.bench_acl``: an identity may only ask under its own name); the
service then decides what that identity may do (``bench/service/rights.py``). Its own root, apart
from ``bench/``, so no vehicle name can collide with it.

Every request is one JSON object, checked here key by key: an unknown key, a wrong type or an
out-of-range value is a :class:`JobError` naming the key, never an exception of another kind.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass
from typing import Any

from bus.errors import BusError
from bus.targets import TARGET_NAMES
from bus.topics import NAME_PATTERN, validate_name

#: Root of every service key.
SERVICE_ROOT = "benchsvc"
#: What an identity may ask the service.
VERBS = ("submit", "jobs", "status", "result", "file", "cancel", "arm", "confirm")
#: Every state a job passes through; the last four end it.
STATES = ("queued", "waiting_operator", "running", "completed", "failed", "cancelled", "aborted")
TERMINAL = frozenset({"completed", "failed", "cancelled", "aborted"})
#: [bytes] Largest request (a scenario file's text travels inside a ``submit``).
MAX_REQUEST_BYTES = 256 * 1024
#: [bytes] Largest piece of a result file in one ``file`` answer.
FILE_CHUNK_BYTES = 1 << 20
#: A ``--controller`` the service accepts: an installed law's name (never a file: that would run
#: the submitter's code on the host), or ``remote`` (the submitter's own controller node flies).
REMOTE = "remote"
_LAW_RE = re.compile(r"[a-z][a-z0-9_]{0,47}")
_OVERRIDE_RE = re.compile(r"[a-z_][a-z0-9_.]{0,95}=.{1,4000}", re.DOTALL)


#: How ``bench up`` asks for a scripted operator step on its stderr (attach the load, switch the fan
#: on: ``>>> OPERATOR: <step>: <what to do>. Press Enter when done.``); ``bench serve`` relays these
#: lines to the operator and writes the step's name to its stdin when ``bench confirm`` says so.
OPERATOR_PROMPT = ">>> OPERATOR: "


class JobError(BusError, ValueError):
    """A request the service refuses; the message names the key."""


def info_key() -> str:
    return f"{SERVICE_ROOT}/info"


def request_key(identity: str, verb: str) -> str:
    validate_name(identity, "identity")
    if verb not in VERBS:
        raise JobError(f"unknown verb {verb!r}: one of {', '.join(VERBS)}")
    return f"{SERVICE_ROOT}/{identity}/{verb}"


def job_events_key(owner: str, job: int | str) -> str:
    validate_name(owner, "identity")
    return f"{SERVICE_ROOT}/{owner}/job/{job}"


_REQUEST_KEY_RE = re.compile(rf"{SERVICE_ROOT}/({NAME_PATTERN})/([a-z]+)")


def parse_request_key(key: str) -> tuple[str, str]:
    """``benchsvc/<id>/<verb>`` -> (identity, verb); anything else is a :class:`JobError`."""
    m = _REQUEST_KEY_RE.fullmatch(str(key))
    if m is None or m.group(2) not in VERBS:
        raise JobError(f"{key!r} is not a service request key ({SERVICE_ROOT}/<identity>/<verb>)")
    return m.group(1), m.group(2)


def parse_json(payload: bytes, what: str = "request") -> dict[str, Any]:
    """One JSON object of at most :data:`MAX_REQUEST_BYTES`, else a :class:`JobError`."""
    if len(payload) > MAX_REQUEST_BYTES:
        raise JobError(f"{what}: {len(payload)} bytes, more than {MAX_REQUEST_BYTES}")
    try:
        obj = json.loads(payload.decode("utf-8")) if payload else {}
    except (UnicodeDecodeError, ValueError) as exc:
        raise JobError(f"{what}: not UTF-8 JSON ({exc})") from None
    if not isinstance(obj, dict):
        raise JobError(f"{what}: a JSON object expected, got {type(obj).__name__}")
    return obj


def only_keys(obj: dict[str, Any], allowed: set[str], what: str) -> None:
    """A :class:`JobError` naming the first key of ``obj`` not in ``allowed``."""
    unknown = sorted(set(obj) - allowed)
    if unknown:
        raise JobError(f"{what}: unknown key {unknown[0]!r} (known: {', '.join(sorted(allowed))})")


def _str(obj: dict[str, Any], key: str, what: str, *, limit: int = 200) -> str | None:
    v = obj.get(key)
    if v is None:
        return None
    if not isinstance(v, str) or not v or len(v) > limit:
        raise JobError(f"{what}: key {key!r} must be a non-empty string of at most {limit} characters")
    _utf8(v, key, what)
    return v


def _utf8(v: str, key: str, what: str) -> None:
    try:
        v.encode("utf-8")
    except UnicodeEncodeError:
        raise JobError(f"{what}: key {key!r} is not valid Unicode text (a lone surrogate)") from None


def _strs(obj: dict[str, Any], key: str, what: str, pattern: re.Pattern[str], hint: str) -> tuple[str, ...]:
    v = obj.get(key, [])
    if not isinstance(v, list) or len(v) > 64:
        raise JobError(f"{what}: key {key!r} must be a list of at most 64 strings")
    for item in v:
        if not isinstance(item, str) or pattern.fullmatch(item) is None:
            raise JobError(f"{what}: key {key!r}: {item!r} is not {hint}")
        _utf8(item, key, what)
        if key == "overrides" and item.partition("=")[0].strip() in JOB_FIELDS_NOT_SET:
            raise JobError(
                f"{what}: key 'overrides': {item.partition('=')[0]!r} is the job's own choice (its "
                "controller, scenario layers), not a --set"
            )
    return tuple(v)


#: Scenario keys a job sets through its own fields (a --set of them could name a file on the host).
JOB_FIELDS_NOT_SET = frozenset({"controller", "controllers", "base", "overlays"})


def job_number(obj: dict[str, Any], what: str) -> int:
    """The ``job`` key of a status/result/file/cancel/arm request."""
    v = obj.get("job")
    if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v < 2**53:
        raise JobError(f"{what}: key 'job' must be a job number (a positive integer), got {v!r}")
    return v


@dataclass(frozen=True, slots=True)
class JobSpec:
    """What a submitter asks the service to fly (``bench submit``).

    Parameters
    ----------
    scenario : str
        A shipped scenario's name, or (with ``scenario_toml``) the submitted file's name.
    scenario_toml : str or None
        The scenario file's text, when it is not a shipped one.
    overrides : tuple of str
        ``KEY=VALUE`` as ``--set``.
    overlays : tuple of str
        Names of shipped overlays (``--overlay``; never a path on the host).
    seed : int or None
        The scenario's random seed, if overridden.
    target : str
        ``sim``, ``rig`` or ``flight``.
    controller : str or None
        An installed law's name, :data:`REMOTE`, or None for the scenario's own.
    realtime : bool
        Pace by the wall clock (hardware always is).
    record : bool
        Run the recorder (Parquet tables, .rrd); False: the result JSON and node logs only.
    """

    scenario: str
    scenario_toml: str | None = None
    overrides: tuple[str, ...] = ()
    overlays: tuple[str, ...] = ()
    seed: int | None = None
    target: str = "sim"
    controller: str | None = None
    realtime: bool = False
    record: bool = True

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["overrides"], d["overlays"] = list(self.overrides), list(self.overlays)
        return d

    @classmethod
    def stored(cls, obj: dict[str, Any]) -> JobSpec:
        """A job as the store kept it (checked when it was submitted; not checked again, so rows
        written by an older version stay readable)."""
        fields = {k: v for k, v in obj.items() if k in cls.__dataclass_fields__}
        for k in ("overrides", "overlays"):
            fields[k] = tuple(fields.get(k, ()))
        return cls(**fields)

    @classmethod
    def from_json(cls, obj: Any, what: str = "job") -> JobSpec:
        """Check every key of a submitted job; a :class:`JobError` names the first bad one."""
        if not isinstance(obj, dict):
            raise JobError(f"{what}: a JSON object expected, got {type(obj).__name__}")
        only_keys(obj, set(cls.__dataclass_fields__), what)
        scenario = _str(obj, "scenario", what, limit=120)
        if scenario is None:
            raise JobError(f"{what}: key 'scenario' is required (a shipped name, or the file's name)")
        if re.fullmatch(r"[A-Za-z0-9_.-]+", scenario) is None or scenario.startswith("."):
            raise JobError(f"{what}: key 'scenario': {scenario!r} is not a scenario name (no paths)")
        toml = obj.get("scenario_toml")
        if toml is not None:
            if not isinstance(toml, str):
                raise JobError(f"{what}: key 'scenario_toml' must be the file's text")
            _utf8(toml, "scenario_toml", what)
            if len(toml.encode()) > MAX_REQUEST_BYTES // 2:
                raise JobError(f"{what}: key 'scenario_toml' must be at most 128 KiB")
        seed = obj.get("seed")
        bad_seed = not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**63
        if seed is not None and bad_seed:
            raise JobError(f"{what}: key 'seed' must be an integer in 0 .. 2**63-1, got {seed!r}")
        target = obj.get("target", "sim")
        if target not in TARGET_NAMES:
            raise JobError(f"{what}: key 'target' must be one of {', '.join(TARGET_NAMES)}, got {target!r}")
        controller = _str(obj, "controller", what, limit=48)
        if controller is not None and _LAW_RE.fullmatch(controller) is None:
            raise JobError(
                f"{what}: key 'controller': {controller!r} is not an installed law's name or {REMOTE!r} "
                "(a plug-in file runs on the host only once installed there)"
            )
        realtime, record = obj.get("realtime", False), obj.get("record", True)
        for key, flag in (("realtime", realtime), ("record", record)):
            if not isinstance(flag, bool):
                raise JobError(f"{what}: key {key!r} must be true or false, got {flag!r}")
        return cls(
            scenario=scenario,
            scenario_toml=toml,
            overrides=_strs(obj, "overrides", what, _OVERRIDE_RE, "KEY=VALUE"),
            overlays=_strs(obj, "overlays", what, re.compile(NAME_PATTERN), "a shipped overlay's name"),
            seed=seed,
            target=target,
            controller=controller,
            realtime=realtime,
            record=record,
        )
